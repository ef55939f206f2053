//! Minimum-snap trajectory generation (Mellinger & Kumar, "Minimum snap
//! trajectory generation and control for quadrotors", ICRA 2011).
//!
//! # Problem
//!
//! Given waypoints `w_0 … w_N` and segment durations `T_0 … T_{N−1}`, find
//! piecewise polynomials `p(t) ∈ ℝ³` (degree 7) and `ψ(t)` (degree 3)
//! minimising (M&K §IV, the cost with weights `μ_r`, `μ_ψ`; here `μ_r = 1`)
//!
//! ```text
//! J = Σ_i ∫_0^{T_i} ‖d⁴p/dt⁴‖² dt  +  μ_ψ Σ_i ∫_0^{T_i} (d²ψ/dt²)² dt
//! ```
//!
//! subject to
//! * `p(t_j) = w_j` at every waypoint that is not `free` (a free waypoint
//!   only imposes continuity), `ψ(t_j) = ψ_j` where a yaw is given;
//! * continuity of `p` and its derivatives up to snap (order 4) and of `ψ`
//!   up to its second derivative at every interior waypoint. (With the
//!   cost order `r` — 4 for position, 2 for yaw — the unconstrained optimum
//!   is automatically `C^{2r−2}` at a fixed waypoint; imposing `C^r`
//!   keeps snap/yaw acceleration continuous when inequality constraints
//!   are active. The degrees `2r − 1` are the Euler–Lagrange degrees of
//!   the two costs, so the yaw cubic with `C²` is the clamped cubic spline.);
//! * boundary conditions: velocity, acceleration and jerk at both ends
//!   (default zero: rest to rest) and yaw rate at both ends (default zero);
//! * optional inequality constraints at sample points (see below).
//!
//! The position axes are coupled only through the norm constraints; `μ_ψ`
//! only weights the reported cost (yaw is decoupled from every constraint).
//!
//! # Basis and conditioning
//!
//! Each segment is expressed in its scaled local time `s = τ/T_i ∈ [0, 1]`
//! (see [`super::basis`]), so the cost matrix `Q_r` is a fixed matrix and
//! the duration only enters as the factor `T̂_i^{1−2r}`. Before building the
//! QP the problem is nondimensionalised: time by `T_ref` = mean segment
//! duration (so `T̂_i = T_i/T_ref` is O(1)) and space by the centre and
//! half-diagonal `L_ref` of the waypoints' bounding box (so coefficients are
//! O(1)); boundary derivatives and bounds are scaled consistently
//! (`v̂ = v T_ref/L_ref`, `â = a T_ref²/L_ref`, …). Durations that differ
//! between segments would still spread the Hessian over decades
//! (`T̂^{-7}`: a 10× longer segment weighs 10⁷× less), which lets the
//! solver's regularisation and tolerances distort the long segments, so
//! the Clarabel variables are `y = ĉ / σ_i` with `σ_i = T̂_i^{r−1/2}`:
//! every segment's Hessian block is then exactly `Q_r` (divided by its
//! largest entry). Each equality row is divided by its largest entry, and
//! Clarabel's Ruiz equilibration handles what remains; its gap and
//! feasibility tolerances are tightened to 1e-9. Only the
//! output is converted to the monomial coefficients in physical local
//! time `τ` expected by [`Trajectory`] (`c_k = L_ref ĉ_k / T_i^k`).
//!
//! # Solvers
//!
//! * **Clarabel** (the general problem): the coefficient vectors of all
//!   segments and axes are the decision variables; equalities go into a
//!   zero cone, box bounds into the nonnegative cone and norm bounds into
//!   second-order cones. Because an interior-point solution meets the
//!   equalities only to the solver tolerance, the result is projected onto
//!   the equality set (`x ← x − Aᵀ(AAᵀ)⁻¹(Ax − b)`), so waypoints and
//!   continuity hold to rounding error.
//! * **Closed form** (the special case without inequality constraints,
//!   used by [`SolverChoice::Auto`]): the equality-constrained QP is a
//!   linear system; it is solved in the unconstrained formulation of
//!   Richter, Bry & Roy (ISRR 2013, "Polynomial trajectory planning for
//!   aggressive quadrotor flight in dense indoor environments", §3): each segment is parametrised by
//!   its endpoint derivatives `0..r−1` (shared between neighbours, so
//!   continuity up to `r−1` is built in), `J = Σ zᵀ R_i z` with
//!   `R_i = T̂^{1−2r} D A₀⁻ᵀ Q_r A₀⁻¹ D`, and the free derivatives follow from
//!   `R_ff z_f = −R_fF z_F` (Cholesky). Its optimum coincides with the
//!   Clarabel QP's (continuity of orders `r … 2r−2` is natural at the
//!   optimum), which the tests check against an independent KKT solve.
//!
//! # Sampled constraints
//!
//! Inequalities are imposed at `K = samples_per_segment` uniformly spaced
//! points `s = j/K` of every segment (junctions included; the two
//! trajectory ends are fixed by the boundary conditions and checked
//! before solving). Between samples a bound is *not* guaranteed. A
//! sufficient condition: on an interval of length `h = T_i/K` the linear
//! interpolant of a vector function `f` deviates from it by at most
//! `h²/8 · max‖f''‖`, and the norm of the interpolant is bounded by the
//! sample values, so `‖v(t)‖ ≤ v_max + h²/8 · max‖jerk‖`,
//! `‖a(t)‖ ≤ a_max + h²/8 · max‖snap‖`, thrust
//! `≤ T_max + m h²/8 · max‖snap‖` and corridor distance
//! `≤ w + h²/8 · max‖a‖`. Tightening the bound by that margin (or raising
//! `K`) makes it hold everywhere.

use super::basis::{deriv_row, OrderData};
use super::error::{ConstraintFamily, PlanError};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};
use serde::{Deserialize, Serialize};
use swarm_core::G;
use swarm_proto::trajectory::{Segment, Trajectory};

/// Cost order of the position (snap).
pub const POSITION_ORDER: usize = 4;
/// Cost order of the yaw (angular acceleration).
pub const YAW_ORDER: usize = 2;
/// Polynomial degree of the position segments (`2·4 − 1`).
pub const POSITION_DEGREE: usize = 2 * POSITION_ORDER - 1;
/// Polynomial degree of the yaw segments (`2·2 − 1`).
pub const YAW_DEGREE: usize = 2 * YAW_ORDER - 1;

/// State imposed at one end of the trajectory (the position is the
/// first/last waypoint). Defaults to rest.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EndpointState {
    pub velocity_m_s: [f64; 3],
    pub acceleration_m_s2: [f64; 3],
    pub jerk_m_s3: [f64; 3],
    pub yaw_rate_rad_s: f64,
}

impl EndpointState {
    fn derivative(&self, q: usize) -> [f64; 3] {
        match q {
            1 => self.velocity_m_s,
            2 => self.acceleration_m_s2,
            3 => self.jerk_m_s3,
            _ => [0.0; 3],
        }
    }
}

/// Boundary conditions at both ends (default: rest to rest).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoundaryConditions {
    pub start: EndpointState,
    pub end: EndpointState,
}

/// Shape of the velocity/acceleration bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LimitNorm {
    /// `‖v‖₂ ≤ v_max` — a second-order cone per sample.
    #[default]
    Euclidean,
    /// `|v_x|, |v_y|, |v_z| ≤ v_max` — linear inequalities per sample.
    PerAxis,
}

/// Collective-thrust bound `m ‖a + g e_z‖ ≤ T_max` (differential flatness:
/// the thrust is the mass times the norm of the acceleration the rotors
/// must supply; Mellinger & Kumar §II–III, where `u₁ = m ‖r̈ + g z_W‖`). Convex in `a`: a
/// second-order cone per sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThrustLimit {
    pub mass_kg: f64,
    pub max_thrust_n: f64,
}

impl ThrustLimit {
    /// Bound from a vehicle description (mass and `4 k_η Ω_max²`).
    pub fn from_vehicle(v: &swarm_core::vehicle::MultirotorParams) -> Self {
        Self {
            mass_kg: v.mass_kg,
            max_thrust_n: v.max_thrust_n(),
        }
    }

    /// Largest `‖a + g e_z‖`, m/s².
    pub fn max_specific_thrust(&self) -> f64 {
        self.max_thrust_n / self.mass_kg
    }
}

/// Axis-aligned box, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxBounds {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

impl BoxBounds {
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min_m[a] && p[a] <= self.max_m[a])
    }
}

/// Inequality constraints imposed in the QP (at sample points).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Constraints {
    pub v_max_m_s: Option<f64>,
    pub a_max_m_s2: Option<f64>,
    pub norm: LimitNorm,
    pub thrust: Option<ThrustLimit>,
    /// Radius of the cylinder around the line through consecutive waypoints, m.
    pub corridor_half_width_m: Option<f64>,
    pub workspace_box: Option<BoxBounds>,
}

impl Constraints {
    /// Families present, in stacking order.
    pub fn families(&self) -> Vec<ConstraintFamily> {
        ConstraintFamily::ALL
            .into_iter()
            .filter(|f| self.has(*f))
            .collect()
    }

    pub fn has(&self, f: ConstraintFamily) -> bool {
        match f {
            ConstraintFamily::Velocity => self.v_max_m_s.is_some(),
            ConstraintFamily::Acceleration => self.a_max_m_s2.is_some(),
            ConstraintFamily::Thrust => self.thrust.is_some(),
            ConstraintFamily::Corridor => self.corridor_half_width_m.is_some(),
            ConstraintFamily::WorkspaceBox => self.workspace_box.is_some(),
        }
    }

    /// Only the family `f` of `self`.
    fn only(&self, f: ConstraintFamily) -> Self {
        let mut c = Constraints {
            norm: self.norm,
            ..Default::default()
        };
        match f {
            ConstraintFamily::Velocity => c.v_max_m_s = self.v_max_m_s,
            ConstraintFamily::Acceleration => c.a_max_m_s2 = self.a_max_m_s2,
            ConstraintFamily::Thrust => c.thrust = self.thrust,
            ConstraintFamily::Corridor => c.corridor_half_width_m = self.corridor_half_width_m,
            ConstraintFamily::WorkspaceBox => c.workspace_box = self.workspace_box,
        }
        c
    }
}

/// Which solver handles the QP.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolverChoice {
    /// Closed form when there are no inequality constraints, Clarabel otherwise.
    #[default]
    Auto,
    /// Always Clarabel (the general formulation).
    Clarabel,
}

/// How a QP was solved.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SolveMethod {
    ClosedForm,
    Clarabel,
}

/// Statistics of one QP solve (or, in [`super::PlanResult`], of all the
/// solves of a plan).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SolverStats {
    pub method: SolveMethod,
    /// Number of QPs solved.
    pub qp_solves: usize,
    /// Interior-point iterations (0 for the closed form), summed.
    pub iterations: u32,
    /// Clarabel's own reported solve time, summed, s (0 for the closed form).
    pub clarabel_solve_time_s: f64,
    /// Decision variables of the (last) QP.
    pub variables: usize,
    /// Equality rows of the (last) QP.
    pub equality_rows: usize,
    /// Inequality (cone) rows of the (last) QP.
    pub cone_rows: usize,
}

/// The minimum-snap problem in solver form (physical units). Built and
/// validated by [`super::plan`]; the solver assumes it is valid.
#[derive(Debug, Clone, PartialEq)]
pub struct MinSnapProblem {
    /// Waypoint positions, m (a free waypoint's position is only used for
    /// time allocation and as a corridor vertex).
    pub points_m: Vec<[f64; 3]>,
    /// `false` for a free waypoint.
    pub fixed: Vec<bool>,
    /// Yaw per waypoint (unwrapped), rad; `None` leaves it free.
    pub yaw_rad: Vec<Option<f64>>,
    pub boundary: BoundaryConditions,
    pub constraints: Constraints,
    /// Inequality sample points per segment (≥ 1).
    pub samples_per_segment: usize,
    /// `μ_ψ`, weight of the yaw cost in the reported total, (m/s⁴)²/(rad/s²)².
    pub yaw_weight: f64,
    pub solver: SolverChoice,
}

/// The cost of a solution, split by term.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Cost {
    /// `Σ ∫ ‖snap‖² dt`, m²/s⁷.
    pub snap: f64,
    /// `Σ ∫ ψ''² dt`, rad²/s³.
    pub yaw_acc: f64,
    /// `snap + μ_ψ · yaw_acc`.
    pub total: f64,
}

/// Output of one minimum-snap solve.
#[derive(Debug, Clone, PartialEq)]
pub struct MinSnapSolution {
    pub trajectory: Trajectory,
    pub cost: Cost,
    pub stats: SolverStats,
}

/// Nondimensionalisation of one solve.
#[derive(Debug, Clone, Copy)]
struct Scaling {
    t_ref: f64,
    l_ref: f64,
    center: [f64; 3],
}

impl Scaling {
    fn new(p: &MinSnapProblem, times_s: &[f64]) -> Self {
        let t_ref = times_s.iter().sum::<f64>() / times_s.len() as f64;
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for w in &p.points_m {
            for a in 0..3 {
                lo[a] = lo[a].min(w[a]);
                hi[a] = hi[a].max(w[a]);
            }
        }
        let center = [0, 1, 2].map(|a| 0.5 * (lo[a] + hi[a]));
        let mut l_ref = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt() * 0.5;
        for e in [&p.boundary.start, &p.boundary.end] {
            for q in 1..POSITION_ORDER {
                let d = e.derivative(q);
                let n = d.iter().map(|x| x * x).sum::<f64>().sqrt();
                l_ref = l_ref.max(n * t_ref.powi(q as i32));
            }
        }
        if !l_ref.is_finite() || l_ref <= 1e-9 {
            l_ref = 1.0;
        }
        Self {
            t_ref,
            l_ref,
            center,
        }
    }
}

/// Fixed values of the node derivatives of one axis, nondimensional:
/// entry `node·r + q` is `Some(d^q/dt̂^q)` when fixed.
type NodeTable = Vec<Option<f64>>;

fn position_tables(p: &MinSnapProblem, sc: &Scaling) -> [NodeTable; 3] {
    let r = POSITION_ORDER;
    let n_nodes = p.points_m.len();
    [0, 1, 2].map(|a| {
        let mut t = vec![None; r * n_nodes];
        for (j, w) in p.points_m.iter().enumerate() {
            if p.fixed[j] || j == 0 || j + 1 == n_nodes {
                t[j * r] = Some((w[a] - sc.center[a]) / sc.l_ref);
            }
        }
        for q in 1..r {
            let f = sc.t_ref.powi(q as i32) / sc.l_ref;
            t[q] = Some(p.boundary.start.derivative(q)[a] * f);
            t[(n_nodes - 1) * r + q] = Some(p.boundary.end.derivative(q)[a] * f);
        }
        t
    })
}

fn yaw_table(p: &MinSnapProblem, sc: &Scaling) -> NodeTable {
    let r = YAW_ORDER;
    let n_nodes = p.yaw_rad.len();
    let mut t = vec![None; r * n_nodes];
    for (j, y) in p.yaw_rad.iter().enumerate() {
        t[j * r] = *y;
    }
    t[1] = Some(p.boundary.start.yaw_rate_rad_s * sc.t_ref);
    t[(n_nodes - 1) * r + 1] = Some(p.boundary.end.yaw_rate_rad_s * sc.t_ref);
    t
}

/// Solve the minimum-snap QP for the given segment durations; the
/// trajectory starts at `t0_s`. On infeasibility the constraint families
/// responsible are identified by re-solving with each family alone.
pub fn solve(p: &MinSnapProblem, times_s: &[f64], t0_s: f64) -> Result<MinSnapSolution, PlanError> {
    solve_inner(p, times_s, t0_s, true)
}

/// [`solve`], optionally without the infeasibility diagnosis (time
/// refinement only needs to know that a trial point is infeasible).
pub(crate) fn solve_inner(
    p: &MinSnapProblem,
    times_s: &[f64],
    t0_s: f64,
    diagnose: bool,
) -> Result<MinSnapSolution, PlanError> {
    let n_seg = p.points_m.len().saturating_sub(1);
    if n_seg == 0 || times_s.len() != n_seg {
        return Err(PlanError::InvalidRequest(format!(
            "need one segment time per segment ({n_seg}), got {}",
            times_s.len()
        )));
    }
    if times_s.iter().any(|t| !(t.is_finite() && *t > 0.0)) {
        return Err(PlanError::InvalidRequest(
            "segment_times_s must be finite and > 0".into(),
        ));
    }
    let sc = Scaling::new(p, times_s);
    let th: Vec<f64> = times_s.iter().map(|t| t / sc.t_ref).collect();
    let pos_tables = position_tables(p, &sc);
    let yaw_tab = yaw_table(p, &sc);
    let pos_od = OrderData::new(POSITION_ORDER);
    let yaw_od = OrderData::new(YAW_ORDER);

    let use_closed = p.solver == SolverChoice::Auto && p.constraints.families().is_empty();
    let (pos_coeffs, yaw_coeffs, stats) = if use_closed {
        let pos = closed_form(&pos_od, &th, &pos_tables)?;
        let yaw = closed_form(&yaw_od, &th, std::slice::from_ref(&yaw_tab))?;
        let stats = SolverStats {
            method: SolveMethod::ClosedForm,
            qp_solves: 1,
            iterations: 0,
            clarabel_solve_time_s: 0.0,
            variables: 3 * pos_od.r * (n_seg + 1) + yaw_od.r * (n_seg + 1),
            equality_rows: 0,
            cone_rows: 0,
        };
        let yaw = yaw.into_iter().next().unwrap_or_default();
        (pos, yaw, stats)
    } else {
        let qp = QpBuilder {
            p,
            sc: &sc,
            th: &th,
            pos_od: &pos_od,
            yaw_od: &yaw_od,
            pos_tables: &pos_tables,
            yaw_table: &yaw_tab,
        };
        qp.solve_with_diagnosis(diagnose)?
    };
    Ok(assemble(
        p, &sc, &th, times_s, t0_s, &pos_od, &yaw_od, pos_coeffs, yaw_coeffs, stats,
    ))
}

/// Physical cost and [`Trajectory`] from scaled coefficients.
#[allow(clippy::too_many_arguments)]
fn assemble(
    p: &MinSnapProblem,
    sc: &Scaling,
    th: &[f64],
    times_s: &[f64],
    t0_s: f64,
    pos_od: &OrderData,
    yaw_od: &OrderData,
    pos: Vec<Vec<f64>>,
    yaw: Vec<f64>,
    stats: SolverStats,
) -> MinSnapSolution {
    let n_seg = th.len();
    let seg_cost = |od: &OrderData, c: &[f64], t: f64| {
        let mut acc = 0.0;
        for j in od.r..od.nc {
            for k in od.r..od.nc {
                acc += c[j] * od.q[(j, k)] * c[k];
            }
        }
        acc * t.powi(1 - 2 * od.r as i32)
    };
    let mut snap = 0.0;
    let mut yaw_acc = 0.0;
    let mut segments = Vec::with_capacity(n_seg);
    for i in 0..n_seg {
        let t = times_s[i];
        let mut axes: [Vec<f64>; 3] = Default::default();
        for a in 0..3 {
            let c = &pos[a][i * pos_od.nc..(i + 1) * pos_od.nc];
            snap += seg_cost(pos_od, c, th[i]);
            let mut out: Vec<f64> = c
                .iter()
                .enumerate()
                .map(|(k, ck)| sc.l_ref * ck / t.powi(k as i32))
                .collect();
            out[0] += sc.center[a];
            axes[a] = out;
        }
        let cy = &yaw[i * yaw_od.nc..(i + 1) * yaw_od.nc];
        yaw_acc += seg_cost(yaw_od, cy, th[i]);
        let yaw_c = cy
            .iter()
            .enumerate()
            .map(|(k, ck)| ck / t.powi(k as i32))
            .collect();
        let [x, y, z] = axes;
        segments.push(Segment {
            duration_s: t,
            x,
            y,
            z,
            yaw: yaw_c,
        });
    }
    // Back to physical units: J_pos = L²/T_ref⁷ Ĵ, J_yaw = Ĵ/T_ref³.
    let snap = snap * sc.l_ref.powi(2) / sc.t_ref.powi(2 * POSITION_ORDER as i32 - 1);
    let yaw_acc = yaw_acc / sc.t_ref.powi(2 * YAW_ORDER as i32 - 1);
    MinSnapSolution {
        trajectory: Trajectory { t0_s, segments },
        cost: Cost {
            snap,
            yaw_acc,
            total: snap + p.yaw_weight * yaw_acc,
        },
        stats,
    }
}

/// Closed-form (Richter, Bry & Roy 2013) solution of the equality-only QP
/// for one or more axes sharing the same fixed/free pattern. Returns the
/// scaled coefficients of every segment, concatenated, per axis.
fn closed_form(
    od: &OrderData,
    th: &[f64],
    tables: &[NodeTable],
) -> Result<Vec<Vec<f64>>, PlanError> {
    let (r, nc, n_seg) = (od.r, od.nc, th.len());
    let nz = r * (n_seg + 1);
    let mut h = DMatrix::<f64>::zeros(nz, nz);
    let dscales: Vec<Vec<f64>> = th
        .iter()
        .map(|t| (0..nc).map(|m| t.powi((m % r) as i32)).collect())
        .collect();
    for (i, t) in th.iter().enumerate() {
        let f = t.powi(1 - 2 * r as i32);
        let d = &dscales[i];
        for a in 0..nc {
            for b in 0..nc {
                h[(i * r + a, i * r + b)] += f * d[a] * od.w[(a, b)] * d[b];
            }
        }
    }
    let pattern = &tables[0];
    let free: Vec<usize> = (0..nz).filter(|&k| pattern[k].is_none()).collect();
    let fixed: Vec<usize> = (0..nz).filter(|&k| pattern[k].is_some()).collect();
    let chol = if free.is_empty() {
        None
    } else {
        let hff = h.select_rows(&free).select_columns(&free);
        Some(hff.cholesky().ok_or_else(|| {
            PlanError::Solver(
                "closed-form reduced Hessian is not positive definite (no yaw given?)".into(),
            )
        })?)
    };
    let hf_fixed = h.select_rows(&free).select_columns(&fixed);
    let mut out = Vec::with_capacity(tables.len());
    for table in tables {
        let mut z = DVector::<f64>::zeros(nz);
        let mut zf_fixed = DVector::<f64>::zeros(fixed.len());
        for (m, &k) in fixed.iter().enumerate() {
            let v = table[k].unwrap_or(0.0);
            z[k] = v;
            zf_fixed[m] = v;
        }
        if let Some(ch) = &chol {
            let rhs = -(&hf_fixed * zf_fixed);
            let zf = ch.solve(&rhs);
            for (m, &k) in free.iter().enumerate() {
                z[k] = zf[m];
            }
        }
        let mut coeffs = Vec::with_capacity(n_seg * nc);
        for (i, d) in dscales.iter().enumerate() {
            let ends = DVector::from_fn(nc, |m, _| d[m] * z[i * r + m]);
            coeffs.extend((&od.a0_inv * ends).iter());
        }
        out.push(coeffs);
    }
    Ok(out)
}

/// Sparse row under construction.
#[derive(Debug, Default, Clone)]
struct Row {
    cols: Vec<usize>,
    vals: Vec<f64>,
    rhs: f64,
}

impl Row {
    fn push(&mut self, col: usize, v: f64) {
        if v != 0.0 {
            self.cols.push(col);
            self.vals.push(v);
        }
    }
}

/// One block of variables (a position axis or the yaw): its equality rows
/// and column offset, for the final projection.
struct Block {
    offset: usize,
    len: usize,
    rows: std::ops::Range<usize>,
}

struct QpBuilder<'a> {
    p: &'a MinSnapProblem,
    sc: &'a Scaling,
    th: &'a [f64],
    pos_od: &'a OrderData,
    yaw_od: &'a OrderData,
    pos_tables: &'a [NodeTable; 3],
    yaw_table: &'a NodeTable,
}

type QpOutput = (Vec<Vec<f64>>, Vec<f64>, SolverStats);

enum QpFailure {
    Infeasible(SolverStatus),
    Other(SolverStatus),
    Error(PlanError),
}

impl QpBuilder<'_> {
    fn n_seg(&self) -> usize {
        self.th.len()
    }

    fn pos_col(&self, axis: usize, seg: usize, k: usize) -> usize {
        (axis * self.n_seg() + seg) * self.pos_od.nc + k
    }

    fn yaw_col(&self, seg: usize, k: usize) -> usize {
        3 * self.n_seg() * self.pos_od.nc + seg * self.yaw_od.nc + k
    }

    /// Variable scaling of segment `i`: the QP variables are
    /// `y = ĉ / σ_i` with `σ_i = T̂_i^{r−1/2}`, so that every segment's cost
    /// block is exactly `yᵀ Q_r y` whatever its duration (otherwise the
    /// factor `T̂_i^{1−2r}` spreads the Hessian over many decades and the
    /// solver's regularisation and tolerances distort the long segments).
    fn sigma(&self, od: &OrderData, i: usize) -> f64 {
        self.th[i].powf(od.r as f64 - 0.5)
    }

    fn n_vars(&self) -> usize {
        self.n_seg() * (3 * self.pos_od.nc + self.yaw_od.nc)
    }

    /// Equality rows of one axis: fixed node values and continuity up to `r`.
    fn equality_rows(
        &self,
        od: &OrderData,
        table: &NodeTable,
        col: &dyn Fn(usize, usize) -> usize,
        rows: &mut Vec<Row>,
    ) {
        let (r, nc, n) = (od.r, od.nc, self.n_seg());
        let mut buf = vec![0.0; nc];
        // derivative q of segment i at s, w.r.t. nondimensional time
        let mut add_deriv = |row: &mut Row, i: usize, q: usize, s: f64, sign: f64| {
            deriv_row(nc, q, s, &mut buf);
            let f = sign * self.th[i].powi(-(q as i32)) * self.sigma(od, i);
            for (k, b) in buf.iter().enumerate() {
                row.push(col(i, k), f * b);
            }
        };
        for q in 0..r {
            if let Some(v) = table[q] {
                let mut row = Row {
                    rhs: v,
                    ..Default::default()
                };
                add_deriv(&mut row, 0, q, 0.0, 1.0);
                rows.push(row);
            }
            if let Some(v) = table[n * r + q] {
                let mut row = Row {
                    rhs: v,
                    ..Default::default()
                };
                add_deriv(&mut row, n - 1, q, 1.0, 1.0);
                rows.push(row);
            }
        }
        for j in 1..n {
            let q_start = if let Some(v) = table[j * r] {
                for (i, s) in [(j - 1, 1.0), (j, 0.0)] {
                    let mut row = Row {
                        rhs: v,
                        ..Default::default()
                    };
                    add_deriv(&mut row, i, 0, s, 1.0);
                    rows.push(row);
                }
                1
            } else {
                0
            };
            for q in q_start..=r {
                let mut row = Row::default();
                add_deriv(&mut row, j - 1, q, 1.0, 1.0);
                add_deriv(&mut row, j, q, 0.0, -1.0);
                rows.push(row);
            }
        }
    }

    /// Sample points `(segment, s)` for inequality families. The two ends of
    /// the trajectory are excluded (fixed by the boundary conditions);
    /// `both_ends` also includes `s = 1` of interior segments (for the
    /// corridor, whose line changes at a junction).
    fn samples(&self, both_ends: bool) -> Vec<(usize, f64)> {
        let k = self.p.samples_per_segment.max(1);
        let n = self.n_seg();
        let mut out = Vec::with_capacity(n * (k + 1));
        for i in 0..n {
            for j in 0..=k {
                if (i == 0 && j == 0) || (j == k && (i + 1 == n || !both_ends)) {
                    continue;
                }
                out.push((i, j as f64 / k as f64));
            }
        }
        out
    }

    /// Rows `G_a` (a = 0, 1, 2) of the nondimensional `q`-th derivative of
    /// the position at `(seg, s)`.
    fn pos_deriv_rows(&self, seg: usize, s: f64, q: usize) -> [Row; 3] {
        let nc = self.pos_od.nc;
        let mut buf = vec![0.0; nc];
        deriv_row(nc, q, s, &mut buf);
        let f = self.th[seg].powi(-(q as i32)) * self.sigma(self.pos_od, seg);
        [0, 1, 2].map(|a| {
            let mut row = Row::default();
            for (k, b) in buf.iter().enumerate() {
                row.push(self.pos_col(a, seg, k), f * b);
            }
            row
        })
    }

    /// Build and solve with Clarabel for the inequality set `cons`.
    fn solve_once(&self, cons: &Constraints) -> Result<QpOutput, QpFailure> {
        let n_vars = self.n_vars();
        let n = self.n_seg();
        // ---- equalities
        let mut eq_rows = Vec::new();
        let mut blocks = Vec::new();
        for a in 0..3 {
            let start = eq_rows.len();
            self.equality_rows(
                self.pos_od,
                &self.pos_tables[a],
                &|i, k| self.pos_col(a, i, k),
                &mut eq_rows,
            );
            blocks.push(Block {
                offset: self.pos_col(a, 0, 0),
                len: n * self.pos_od.nc,
                rows: start..eq_rows.len(),
            });
        }
        let start = eq_rows.len();
        self.equality_rows(
            self.yaw_od,
            self.yaw_table,
            &|i, k| self.yaw_col(i, k),
            &mut eq_rows,
        );
        blocks.push(Block {
            offset: self.yaw_col(0, 0),
            len: n * self.yaw_od.nc,
            rows: start..eq_rows.len(),
        });
        for row in &mut eq_rows {
            let m = row.vals.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if m > 0.0 {
                row.vals.iter_mut().for_each(|v| *v /= m);
                row.rhs /= m;
            }
        }
        // ---- inequalities: A x + s = b, s ∈ K
        let mut ineq: Vec<Row> = Vec::new();
        let mut cones: Vec<SupportedConeT<f64>> = vec![SupportedConeT::ZeroConeT(eq_rows.len())];
        let (l, t) = (self.sc.l_ref, self.sc.t_ref);
        let neg = |r: &Row, rhs: f64| Row {
            cols: r.cols.clone(),
            vals: r.vals.iter().map(|v| -v).collect(),
            rhs,
        };
        let pos_rows = |r: &Row, rhs: f64| Row {
            cols: r.cols.clone(),
            vals: r.vals.clone(),
            rhs,
        };
        let samples = self.samples(false);
        let limit = |q: usize, bound_hat: f64, ineq: &mut Vec<Row>, cones: &mut Vec<_>| {
            let mut count = 0;
            for &(i, s) in &samples {
                let g = self.pos_deriv_rows(i, s, q);
                match cons.norm {
                    LimitNorm::Euclidean => {
                        ineq.push(Row {
                            rhs: bound_hat,
                            ..Default::default()
                        });
                        for ga in &g {
                            ineq.push(neg(ga, 0.0));
                        }
                        cones.push(SupportedConeT::SecondOrderConeT(4));
                    }
                    LimitNorm::PerAxis => {
                        for ga in &g {
                            ineq.push(pos_rows(ga, bound_hat));
                            ineq.push(neg(ga, bound_hat));
                            count += 2;
                        }
                    }
                }
            }
            if count > 0 {
                cones.push(SupportedConeT::NonnegativeConeT(count));
            }
        };
        if let Some(v) = cons.v_max_m_s {
            limit(1, v * t / l, &mut ineq, &mut cones);
        }
        if let Some(a) = cons.a_max_m_s2 {
            limit(2, a * t * t / l, &mut ineq, &mut cones);
        }
        if let Some(th) = cons.thrust {
            let bound = th.max_specific_thrust() * t * t / l;
            let g_hat = G * t * t / l;
            for &(i, s) in &samples {
                let g = self.pos_deriv_rows(i, s, 2);
                ineq.push(Row {
                    rhs: bound,
                    ..Default::default()
                });
                ineq.push(neg(&g[0], 0.0));
                ineq.push(neg(&g[1], 0.0));
                ineq.push(neg(&g[2], g_hat));
                cones.push(SupportedConeT::SecondOrderConeT(4));
            }
        }
        if let Some(w) = cons.corridor_half_width_m {
            let w_hat = w / l;
            let pts: Vec<[f64; 3]> = self
                .p
                .points_m
                .iter()
                .map(|p| [0, 1, 2].map(|a| (p[a] - self.sc.center[a]) / l))
                .collect();
            for &(i, s) in &self.samples(true) {
                let g = self.pos_deriv_rows(i, s, 0);
                let a0 = pts[i];
                let d = [0, 1, 2].map(|a| pts[i + 1][a] - a0[a]);
                let basis = perpendicular_basis(d);
                ineq.push(Row {
                    rhs: w_hat,
                    ..Default::default()
                });
                for e in &basis {
                    // s_k = e·(p̂ − â0) = e·G x − e·â0  →  A = −eᵀG, b = −e·â0
                    let mut row = Row {
                        rhs: -(0..3).map(|a| e[a] * a0[a]).sum::<f64>(),
                        ..Default::default()
                    };
                    for (ax, ga) in g.iter().enumerate() {
                        for (c, v) in ga.cols.iter().zip(&ga.vals) {
                            row.push(*c, -e[ax] * v);
                        }
                    }
                    ineq.push(row);
                }
                cones.push(SupportedConeT::SecondOrderConeT(1 + basis.len()));
            }
        }
        if let Some(bx) = cons.workspace_box {
            let mut count = 0;
            for &(i, s) in &samples {
                let g = self.pos_deriv_rows(i, s, 0);
                for (a, ga) in g.iter().enumerate() {
                    let hi = (bx.max_m[a] - self.sc.center[a]) / l;
                    let lo = (bx.min_m[a] - self.sc.center[a]) / l;
                    ineq.push(pos_rows(ga, hi));
                    ineq.push(neg(ga, -lo));
                    count += 2;
                }
            }
            cones.push(SupportedConeT::NonnegativeConeT(count));
        }
        // ---- Hessian (upper triangle): with the σ scaling every segment's
        // block is Q_r; divided by its largest entry.
        let (mut hi, mut hj, mut hv) = (Vec::new(), Vec::new(), Vec::new());
        let pos_scale = self.pos_od.q.max();
        let yaw_scale = self.yaw_od.q.max();
        for i in 0..n {
            for (od, scale, cols) in [
                (
                    self.pos_od,
                    pos_scale,
                    [0usize, 1, 2].map(|a| self.pos_col(a, i, 0)).to_vec(),
                ),
                (self.yaw_od, yaw_scale, vec![self.yaw_col(i, 0)]),
            ] {
                let f = 1.0 / scale;
                for c0 in cols {
                    for j in od.r..od.nc {
                        for k in j..od.nc {
                            hi.push(c0 + j);
                            hj.push(c0 + k);
                            hv.push(2.0 * f * od.q[(j, k)]);
                        }
                    }
                }
            }
        }
        let pmat = CscMatrix::new_from_triplets(n_vars, n_vars, hi, hj, hv);
        let q = vec![0.0; n_vars];
        let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for (ri, row) in eq_rows.iter().chain(ineq.iter()).enumerate() {
            for (c, v) in row.cols.iter().zip(&row.vals) {
                ai.push(ri);
                aj.push(*c);
                av.push(*v);
            }
            b.push(row.rhs);
        }
        let m = b.len();
        let amat = CscMatrix::new_from_triplets(m, n_vars, ai, aj, av);
        // Tighter than Clarabel's defaults (1e-8): the cost is compared
        // across solvers and used in finite differences for time refinement.
        let settings = DefaultSettings::<f64> {
            verbose: false,
            tol_gap_abs: 1e-9,
            tol_gap_rel: 1e-9,
            tol_feas: 1e-9,
            // iterative refinement of each KKT solve dominated the run time
            // at Clarabel's defaults (1e-13 / 1e-12); 1e-10 keeps the cost
            // agreement with the closed form well below 1e-6
            iterative_refinement_reltol: 1e-10,
            iterative_refinement_abstol: 1e-10,
            ..Default::default()
        };
        let mut solver = DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings)
            .map_err(|e| QpFailure::Error(PlanError::Solver(format!("{e:?}"))))?;
        solver.solve();
        let sol = &solver.solution;
        match sol.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                return Err(QpFailure::Infeasible(sol.status))
            }
            s => return Err(QpFailure::Other(s)),
        }
        let mut x = sol.x.clone();
        project_onto_equalities(&mut x, &eq_rows, &blocks);
        let stats = SolverStats {
            method: SolveMethod::Clarabel,
            qp_solves: 1,
            iterations: sol.iterations,
            clarabel_solve_time_s: sol.solve_time,
            variables: n_vars,
            equality_rows: eq_rows.len(),
            cone_rows: m - eq_rows.len(),
        };
        // back from y to the scaled coefficients ĉ = σ y
        let unscale = |od: &OrderData, col: &dyn Fn(usize, usize) -> usize| -> Vec<f64> {
            (0..n)
                .flat_map(|i| {
                    let sg = self.sigma(od, i);
                    (0..od.nc).map(move |k| (i, k, sg))
                })
                .map(|(i, k, sg)| sg * x[col(i, k)])
                .collect()
        };
        let pos = (0..3)
            .map(|a| unscale(self.pos_od, &|i, k| self.pos_col(a, i, k)))
            .collect();
        let yaw = unscale(self.yaw_od, &|i, k| self.yaw_col(i, k));
        Ok((pos, yaw, stats))
    }

    /// Solve; on failure, find the constraint families responsible by
    /// re-solving with each family alone.
    fn solve_with_diagnosis(&self, diagnose: bool) -> Result<QpOutput, PlanError> {
        let cons = self.p.constraints;
        let status = match self.solve_once(&cons) {
            Ok(out) => return Ok(out),
            Err(QpFailure::Error(e)) => return Err(e),
            Err(QpFailure::Infeasible(s)) | Err(QpFailure::Other(s)) => s,
        };
        let families = cons.families();
        if !diagnose {
            return Err(PlanError::Infeasible {
                families,
                jointly: true,
            });
        }
        let mut culprits = Vec::new();
        for f in &families {
            if let Err(QpFailure::Infeasible(_)) = self.solve_once(&cons.only(*f)) {
                culprits.push(*f);
            }
        }
        if !culprits.is_empty() {
            return Err(PlanError::Infeasible {
                families: culprits,
                jointly: false,
            });
        }
        match status {
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                if families.is_empty() {
                    Err(PlanError::Infeasible {
                        families,
                        jointly: false,
                    })
                } else {
                    Err(PlanError::Infeasible {
                        families,
                        jointly: true,
                    })
                }
            }
            s => Err(PlanError::Solver(format!(
                "Clarabel stopped with status {s:?} (active constraints: {})",
                families
                    .iter()
                    .map(|f| f.to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ))),
        }
    }
}

/// Orthonormal basis of the plane perpendicular to `d` (all of ℝ³ if `d`
/// is zero, so that the corridor degenerates to a ball).
fn perpendicular_basis(d: [f64; 3]) -> Vec<[f64; 3]> {
    let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    if n < 1e-12 {
        return vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let u = [d[0] / n, d[1] / n, d[2] / n];
    // pick the axis least aligned with u
    let mut k = 0;
    for a in 1..3 {
        if u[a].abs() < u[k].abs() {
            k = a;
        }
    }
    let mut e = [0.0; 3];
    e[k] = 1.0;
    let dot = u[k];
    let mut e1 = [e[0] - dot * u[0], e[1] - dot * u[1], e[2] - dot * u[2]];
    let n1 = (e1[0] * e1[0] + e1[1] * e1[1] + e1[2] * e1[2]).sqrt();
    e1.iter_mut().for_each(|v| *v /= n1);
    let e2 = [
        u[1] * e1[2] - u[2] * e1[1],
        u[2] * e1[0] - u[0] * e1[2],
        u[0] * e1[1] - u[1] * e1[0],
    ];
    vec![e1, e2]
}

/// Minimal-norm correction of each block onto its equality rows.
fn project_onto_equalities(x: &mut [f64], rows: &[Row], blocks: &[Block]) {
    for b in blocks {
        let m = b.rows.len();
        if m == 0 {
            continue;
        }
        let mut a = DMatrix::<f64>::zeros(m, b.len);
        let mut res = DVector::<f64>::zeros(m);
        for (ri, row) in rows[b.rows.clone()].iter().enumerate() {
            let mut ax = 0.0;
            for (c, v) in row.cols.iter().zip(&row.vals) {
                a[(ri, c - b.offset)] = *v;
                ax += v * x[*c];
            }
            res[ri] = row.rhs - ax;
        }
        let aat = &a * a.transpose();
        if let Some(ch) = aat.cholesky() {
            let y = ch.solve(&res);
            let dx = a.transpose() * y;
            for (k, d) in dx.iter().enumerate() {
                x[b.offset + k] += d;
            }
        }
    }
}
