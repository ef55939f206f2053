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
//! (`v̂ = v T_ref/L_ref`, `â = a T_ref²/L_ref`, …). Only the output is
//! converted to the monomial coefficients in physical local time `τ`
//! expected by [`Trajectory`] (`c_k = L_ref ĉ_k / T_i^k`).
//!
//! # Solvers
//!
//! Both solvers use the unconstrained formulation of Richter, Bry & Roy
//! (ISRR 2013, "Polynomial trajectory planning for aggressive quadrotor
//! flight in dense indoor environments", §3): each segment is parametrised
//! by its endpoint derivatives `0..r−1` (shared between neighbours, so
//! continuity up to `r−1` is built in), `J = Σ zᵀ R_i z` with
//! `R_i = T̂^{1−2r} D A₀⁻ᵀ Q_r A₀⁻¹ D` ([`closed_form`]).
//!
//! * **Closed form** (the special case without inequality constraints,
//!   used by [`SolverChoice::Auto`], and always for the yaw, which no
//!   constraint involves): the free derivatives follow from
//!   `R_ff z_f = −R_fF z_F` (Cholesky). Its optimum coincides with the QP
//!   above (continuity of orders `r … 2r−2` is natural at the optimum),
//!   which the tests check against an independent KKT solve.
//! * **Clarabel** (the general problem, [`super::node_qp`]): the free
//!   node derivatives of the three position axes are the decision
//!   variables, measured from the closed-form optimum; snap continuity
//!   goes into a zero cone, box bounds into the nonnegative cone and norm
//!   bounds into second-order cones. The sampled bounds enter by
//!   constraint generation: only those violated or nearly active at the
//!   current solution, so a request whose closed-form optimum already
//!   meets every sampled bound needs no Clarabel solve at all, and the
//!   others a QP with a few rows instead of thousands.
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

use super::basis::OrderData;
use super::error::{ConstraintFamily, PlanError};
use super::minco::OrderProblem;
use super::node_qp::NodeQp;
use nalgebra::DVector;
use serde::{Deserialize, Serialize};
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
    pub(super) fn only(&self, f: ConstraintFamily) -> Self {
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
pub(super) struct Scaling {
    pub t_ref: f64,
    pub l_ref: f64,
    pub center: [f64; 3],
}

impl Scaling {
    pub(super) fn new(p: &MinSnapProblem, times_s: &[f64]) -> Self {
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
pub(super) type NodeTable = Vec<Option<f64>>;

pub(super) fn position_tables(p: &MinSnapProblem, sc: &Scaling) -> [NodeTable; 3] {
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

pub(super) fn yaw_table(p: &MinSnapProblem, sc: &Scaling) -> NodeTable {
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

    // The yaw is decoupled from every constraint (module docs): its QP is
    // equality-only, solved in closed form whichever solver handles the position.
    let yaw = closed_form(&yaw_od, &th, std::slice::from_ref(&yaw_tab))?;
    let yaw_coeffs = yaw.into_iter().next().unwrap_or_default();
    let use_closed = p.solver == SolverChoice::Auto && p.constraints.families().is_empty();
    let (pos_coeffs, stats) = if use_closed {
        let pos = closed_form(&pos_od, &th, &pos_tables)?;
        let stats = SolverStats {
            method: SolveMethod::ClosedForm,
            qp_solves: 1,
            iterations: 0,
            clarabel_solve_time_s: 0.0,
            variables: 3 * pos_od.r * (n_seg + 1) + yaw_od.r * (n_seg + 1),
            equality_rows: 0,
            cone_rows: 0,
        };
        (pos, stats)
    } else {
        NodeQp::new(p, &sc, &th, &pos_od, &pos_tables)?.solve_with_diagnosis(diagnose)?
    };
    let setup = SolveSetup {
        p,
        sc: &sc,
        th: &th,
        times_s,
        t0_s,
        pos_od: &pos_od,
        yaw_od: &yaw_od,
    };
    Ok(assemble(
        &setup,
        Solved {
            pos: pos_coeffs,
            yaw: yaw_coeffs,
            stats,
        },
    ))
}

/// What one solve is about: the problem, its scaling and its durations.
struct SolveSetup<'a> {
    p: &'a MinSnapProblem,
    sc: &'a Scaling,
    /// Nondimensional durations `T̂_i = T_i / T_ref`.
    th: &'a [f64],
    /// Physical durations, s.
    times_s: &'a [f64],
    /// Start time of the trajectory, s.
    t0_s: f64,
    pos_od: &'a OrderData,
    yaw_od: &'a OrderData,
}

/// The scaled coefficients a solver produced and its statistics.
struct Solved {
    /// Per position axis, every segment's `ĉ`, concatenated.
    pos: Vec<Vec<f64>>,
    /// The yaw's `ĉ`, concatenated.
    yaw: Vec<f64>,
    stats: SolverStats,
}

/// Physical cost and [`Trajectory`] from scaled coefficients.
fn assemble(setup: &SolveSetup, solved: Solved) -> MinSnapSolution {
    let SolveSetup {
        p,
        sc,
        th,
        times_s,
        t0_s,
        pos_od,
        yaw_od,
    } = *setup;
    let Solved { pos, yaw, stats } = solved;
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

/// Endpoint-derivative scales of every segment: `d_i[m] = T̂_i^{m mod r}`
/// turns the node derivatives (w.r.t. the nondimensional time `t̂`) of
/// segment `i` into derivatives w.r.t. its local `s = τ/T_i`.
pub(super) fn derivative_scales(od: &OrderData, th: &[f64]) -> Vec<Vec<f64>> {
    th.iter()
        .map(|t| (0..od.nc).map(|m| t.powi((m % od.r) as i32)).collect())
        .collect()
}

/// Scaled monomial coefficients `ĉ_i = A₀⁻¹ D_i z_i` of every segment,
/// concatenated, from the node derivatives `z` of one axis.
pub(super) fn coefficients_from_nodes(od: &OrderData, dscales: &[Vec<f64>], z: &[f64]) -> Vec<f64> {
    let (r, nc) = (od.r, od.nc);
    let mut coeffs = Vec::with_capacity(dscales.len() * nc);
    for (i, d) in dscales.iter().enumerate() {
        let ends = DVector::from_fn(nc, |m, _| d[m] * z[i * r + m]);
        coeffs.extend((&od.a0_inv * ends).iter());
    }
    coeffs
}

/// Closed-form (Richter, Bry & Roy 2013) solution of the equality-only QP
/// for one or more axes sharing the same fixed/free pattern:
/// `H_ff z_f = −H_fF z_F`, with `J = zᵀ H z`,
/// `H = Σ_i T̂_i^{1−2r} D_i A₀⁻ᵀ Q_r A₀⁻¹ D_i` on the segment's `2r` node
/// derivatives (`D_i = diag(d_i)`, see [`derivative_scales`]). `H_ff` couples
/// only neighbouring nodes: it is solved by the band Cholesky factorisation
/// of [`super::minco`], `O(M)`. Returns the scaled coefficients of every
/// segment, concatenated, per axis.
pub(super) fn closed_form(
    od: &OrderData,
    th: &[f64],
    tables: &[NodeTable],
) -> Result<Vec<Vec<f64>>, PlanError> {
    let (_, sol) = OrderProblem::new(od.r, tables.to_vec())
        .optimum(th)
        .map_err(|_| {
            PlanError::Solver(
                "closed-form reduced Hessian is not positive definite (no yaw given?)".into(),
            )
        })?;
    let dscales = derivative_scales(od, th);
    Ok(sol
        .z
        .iter()
        .map(|z| coefficients_from_nodes(od, &dscales, z))
        .collect())
}
