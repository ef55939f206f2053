//! The minimum-snap QP with inequality constraints, solved with Clarabel,
//! in the node-derivative parametrisation of Richter, Bry & Roy (ISRR 2013,
//! "Polynomial trajectory planning for aggressive quadrotor flight in dense
//! indoor environments", §3).
//!
//! # Formulation
//!
//! Every position axis is described by its node derivatives
//! `z_{j,q} = d^q p/dt̂^q (t_j)`, `q = 0 … r−1` (`r` = 4), shared by the two
//! segments meeting at node `j`; segment `i` is the Hermite polynomial
//! `ĉ_i = A₀⁻¹ D_i (z_i, z_{i+1})` (see [`super::basis`]). Continuity of
//! position, velocity, acceleration and jerk is therefore built in, and the
//! fixed values (waypoints, boundary conditions) are not variables at all:
//! the decision variables are only the free node derivatives `z_f` of the
//! three axes (27 per axis for 11 fixed waypoints at rest at both ends),
//! instead of all `2r` monomial coefficients of every segment with
//! explicit waypoint and continuity rows. With the cost
//! `J = zᵀ H z` ([`super::min_snap::closed_form`]), `z_f = S (y₀ + δ)`,
//! `S = diag(H_ff)^{−1/2}` (Jacobi scaling: a unit diagonal whatever the
//! segment durations) and `y₀` the unconstrained optimum
//! (`H_ff z_f* = −H_fF z_F`, the closed form), the QP is
//!
//! ```text
//! minimise   ½ δᵀ (S H_ff S) δ                         (= (J − J*)/2)
//! subject to snap continuity at every interior node   (zero cone)
//!            sampled bounds                           (nonnegative, second-order cones)
//! ```
//!
//! Measuring from `y₀` matters: in `y` the linear term `S H_fF z_F` of
//! short segments (weight `T̂^{−7}`) makes the objective a difference of
//! two large numbers (−1.8·10⁷ against an optimum cost of 420 in one
//! proptest case), which the solver's tolerances cannot resolve; in `δ`
//! the objective is the cost increase over the unconstrained optimum,
//! zero when no bound is active. The snap-continuity rows keep the problem
//! identical to the one in the module documentation of [`super::min_snap`]
//! (`C⁴` at every junction: with inequalities active it is not implied by
//! optimality; `y₀` meets them). Each derivative at a sample point is an
//! affine function of `δ` (the fixed node values and `y₀` enter as a
//! constant) touching only the free derivatives of the segment's two
//! nodes, so the constraint matrix stays sparse.
//!
//! The yaw is not part of this QP: it is decoupled from every constraint
//! and solved in closed form by the caller.
//!
//! # Constraint generation
//!
//! Of the `K` samples per segment and family only a few bind at the
//! optimum, so the rows enter the QP on demand (constraint generation, the
//! outer approximation of Kelley's cutting-plane method, "The cutting-plane
//! method for solving convex programs", J. SIAM 8(4), 1960; close to the
//! working set of the active-set methods of Nocedal & Wright, *Numerical
//! Optimization*, 2nd ed., ch. 16, which also only grows): every sampled bound
//! is evaluated directly at the current solution (the unconstrained optimum
//! `δ = 0` first, in `O(M)`); when none is violated that solution is the
//! optimum of the full QP and Clarabel is not called at all. Otherwise the
//! violated samples, and those within 2 % of their bound, join the QP and
//! Clarabel solves it; repeat until no sample outside the QP is violated
//! (relative `10⁻⁹`). Each QP is a relaxation of the full one: its cost is
//! a lower bound and its infeasibility proves the full problem infeasible,
//! and the final solution satisfies every sample, so it is the optimum of
//! the full QP with a fraction of its rows. Every round adds at least one
//! sample, so the loop ends; after 12 rounds every sample joins (a bound on
//! the work, not a tolerance).
//!
//! `H_ff` couples only neighbouring nodes; it is built as a band matrix
//! ([`super::minco::BandCholesky`]) and `y₀` comes from its band Cholesky
//! factor, `O(M)`, as does the projection onto the snap-continuity rows.
//!
//! Because an interior-point solution meets the equalities only to the
//! solver tolerance, `δ` is projected onto the snap-continuity rows
//! (`δ ← δ − Aᵀ(AAᵀ)⁻¹(Aδ − b)`); waypoints and lower-order continuity hold
//! exactly by construction.

use super::basis::{deriv_row, OrderData};
use super::error::{ConstraintFamily, PlanError};
use super::min_snap::{
    coefficients_from_nodes, derivative_scales, BoxBounds, Constraints, LimitNorm, MinSnapProblem,
    NodeTable, Scaling, SolveMethod, SolverChoice, SolverStats,
};
use super::minco::{BandCholesky, OrderProblem};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use swarm_core::G;

/// Affine function `Σ_k vals_k · y[cols_k] + off` of the QP variables.
#[derive(Debug, Default, Clone)]
struct Affine {
    cols: Vec<usize>,
    vals: Vec<f64>,
    off: f64,
}

impl Affine {
    /// Add `f · (v at col)`, merging with an existing entry of the column.
    fn add_term(&mut self, col: usize, v: f64) {
        if v == 0.0 {
            return;
        }
        match self.cols.iter().position(|&c| c == col) {
            Some(k) => self.vals[k] += v,
            None => {
                self.cols.push(col);
                self.vals.push(v);
            }
        }
    }

    /// `self += f · other`.
    fn add_scaled(&mut self, other: &Affine, f: f64) {
        for (c, v) in other.cols.iter().zip(&other.vals) {
            self.add_term(*c, f * v);
        }
        self.off += f * other.off;
    }
}

/// One row of Clarabel's `A y + s = b`, `s ∈ K`.
#[derive(Debug, Default, Clone)]
struct Row {
    cols: Vec<usize>,
    vals: Vec<f64>,
    rhs: f64,
}

impl Row {
    /// The slack equals `f` (`A = −∇f`, `b = f(0)`): a cone entry, or `f = 0`
    /// in the zero cone.
    fn slack_is(f: &Affine) -> Self {
        Self {
            cols: f.cols.clone(),
            vals: f.vals.iter().map(|v| -v).collect(),
            rhs: f.off,
        }
    }

    /// The slack is `hi − f` (nonnegative: `f ≤ hi`).
    fn at_most(f: &Affine, hi: f64) -> Self {
        Self {
            cols: f.cols.clone(),
            vals: f.vals.clone(),
            rhs: hi - f.off,
        }
    }

    /// The slack is `f − lo` (nonnegative: `f ≥ lo`).
    fn at_least(f: &Affine, lo: f64) -> Self {
        Self {
            rhs: f.off - lo,
            ..Self::slack_is(f)
        }
    }

    /// A constant slack (the bound of a second-order cone).
    fn constant(v: f64) -> Self {
        Self {
            rhs: v,
            ..Default::default()
        }
    }
}

/// Relative violation (of the bound) above which a sampled constraint left
/// out of the QP counts as violated.
const FEASIBILITY_TOL: f64 = 1e-9;
/// Relative margin below which a sampled constraint joins the QP once a
/// violation was found (nearly active ones join too: fewer rounds).
const NEAR_ACTIVE: f64 = 0.02;
/// Rounds of constraint generation before every sample joins the QP.
const MAX_ROUNDS: usize = 12;

/// The cone of an [`Item`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ItemCone {
    /// Every slack nonnegative (per-axis bounds, the box).
    Nonnegative,
    /// `s₀ ≥ ‖(s₁, …)‖` (norm bounds, thrust, corridor).
    SecondOrder,
}

/// The rows and the cone of one [`Sample`].
#[derive(Debug, Clone)]
struct Item {
    rows: Vec<Row>,
    cone: ItemCone,
}

impl Item {
    fn soc(rows: Vec<Row>) -> Self {
        Self {
            rows,
            cone: ItemCone::SecondOrder,
        }
    }

    fn nonnegative(rows: Vec<Row>) -> Self {
        Self {
            rows,
            cone: ItemCone::Nonnegative,
        }
    }
}

/// One sampled inequality: `family` at `s = j/K` of segment `seg`.
#[derive(Debug, Clone, Copy)]
struct Sample {
    family: ConstraintFamily,
    seg: usize,
    j: usize,
}

/// Result of one Clarabel solve: scaled monomial coefficients per axis.
type QpOutput = (Vec<Vec<f64>>, SolverStats);

enum QpFailure {
    Infeasible(SolverStatus),
    Other(SolverStatus),
    Error(PlanError),
}

/// The QP of one set of segment times (nondimensional, see
/// [`super::min_snap`]): its variables and how derivatives depend on them.
pub(super) struct NodeQp<'a> {
    p: &'a MinSnapProblem,
    sc: &'a Scaling,
    th: &'a [f64],
    od: &'a OrderData,
    tables: &'a [NodeTable; 3],
    dscales: Vec<Vec<f64>>,
    /// `H_ff` of one axis (band, unfactored; the same for the three axes).
    hff: BandCholesky,
    /// Node-derivative index (`node·r + q`) of each free variable of an
    /// axis; the pattern is the same for the three axes.
    free: Vec<usize>,
    /// Variable of each node derivative (`None` where fixed).
    var_of: Vec<Option<usize>>,
    /// `z_f = S (y₀ + δ)`: the Jacobi scale of each free variable.
    scale: Vec<f64>,
    /// `y₀`, the unconstrained optimum of the three axes (scaled).
    y0: Vec<f64>,
}

impl<'a> NodeQp<'a> {
    pub(super) fn new(
        p: &'a MinSnapProblem,
        sc: &'a Scaling,
        th: &'a [f64],
        od: &'a OrderData,
        tables: &'a [NodeTable; 3],
    ) -> Result<Self, PlanError> {
        let dscales = derivative_scales(od, th);
        // H_ff (band) and z* = the closed form, O(M) (super::minco)
        let (hff, opt) = OrderProblem::new(od.r, tables.to_vec()).optimum(th)?;
        let nz = tables[0].len();
        let free: Vec<usize> = (0..nz).filter(|&k| tables[0][k].is_none()).collect();
        let mut var_of = vec![None; nz];
        for (m, &k) in free.iter().enumerate() {
            var_of[k] = Some(m);
        }
        let scale = (0..free.len())
            .map(|m| {
                let d = hff.get(m, m);
                if d > 0.0 {
                    1.0 / d.sqrt()
                } else {
                    1.0
                }
            })
            .collect::<Vec<f64>>();
        // y₀ = S⁻¹ z_f*
        let mut y0 = Vec::with_capacity(3 * free.len());
        for z in &opt.z {
            y0.extend(free.iter().zip(&scale).map(|(&k, s)| z[k] / s));
        }
        Ok(Self {
            p,
            sc,
            th,
            od,
            tables,
            dscales,
            hff,
            free,
            var_of,
            scale,
            y0,
        })
    }

    fn n_seg(&self) -> usize {
        self.th.len()
    }

    /// Free variables per axis.
    fn nf(&self) -> usize {
        self.free.len()
    }

    /// Decision variables: the free node derivatives of the three axes, or
    /// one dummy variable when every node derivative is fixed (Clarabel
    /// then only decides whether the fixed trajectory is feasible).
    fn n_vars(&self) -> usize {
        (3 * self.nf()).max(1)
    }

    /// The nondimensional `q`-th derivative of axis `a` at `(seg, s)` as an
    /// affine function of the variables `δ`.
    fn derivative(&self, a: usize, seg: usize, s: f64, q: usize) -> Affine {
        let (r, nc) = (self.od.r, self.od.nc);
        let mut row = vec![0.0; nc];
        deriv_row(nc, q, s, &mut row);
        let f = self.th[seg].powi(-(q as i32));
        let mut out = Affine::default();
        for k in 0..nc {
            let hermite: f64 = (q..nc).map(|j| row[j] * self.od.a0_inv[(j, k)]).sum();
            let b = f * self.dscales[seg][k] * hermite;
            let z = seg * r + k;
            match self.var_of[z] {
                Some(m) => out.add_term(a * self.nf() + m, b * self.scale[m]),
                None => out.off += b * self.tables[a][z].unwrap_or(0.0),
            }
        }
        // in the variables δ = y − y₀
        out.off += out
            .cols
            .iter()
            .zip(&out.vals)
            .map(|(c, v)| v * self.y0[*c])
            .sum::<f64>();
        out
    }

    /// The three axes of the `q`-th derivative at `(seg, s)`.
    fn derivative3(&self, seg: usize, s: f64, q: usize) -> [Affine; 3] {
        [0, 1, 2].map(|a| self.derivative(a, seg, s, q))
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

    /// Snap continuity `d⁴p/dt̂⁴` at every interior node, per axis (each
    /// row divided by its largest entry), and the row range of each axis.
    fn equality_rows(&self) -> (Vec<Row>, [std::ops::Range<usize>; 3]) {
        let r = self.od.r;
        let mut rows = Vec::new();
        let mut ranges: [std::ops::Range<usize>; 3] = Default::default();
        for (a, range) in ranges.iter_mut().enumerate() {
            let start = rows.len();
            for j in 1..self.n_seg() {
                let mut f = self.derivative(a, j - 1, 1.0, r);
                f.add_scaled(&self.derivative(a, j, 0.0, r), -1.0);
                let m = f.vals.iter().fold(0.0f64, |m, v| m.max(v.abs()));
                if m > 0.0 {
                    f.vals.iter_mut().for_each(|v| *v /= m);
                    f.off /= m;
                    rows.push(Row::slack_is(&f));
                }
            }
            *range = start..rows.len();
        }
        (rows, ranges)
    }

    /// Every sampled inequality of `cons`, family by family.
    fn sample_list(&self, cons: &Constraints) -> Vec<Sample> {
        let k = self.p.samples_per_segment.max(1);
        let mut out = Vec::new();
        for family in cons.families() {
            let both_ends = family == ConstraintFamily::Corridor;
            for (seg, s) in self.samples(both_ends) {
                let j = (s * k as f64).round() as usize;
                out.push(Sample { family, seg, j });
            }
        }
        out
    }

    /// Nondimensional bounds of `cons`: speed, acceleration, specific
    /// thrust and gravity, corridor radius.
    fn bounds(&self, cons: &Constraints) -> [f64; 5] {
        let (l, t) = (self.sc.l_ref, self.sc.t_ref);
        [
            cons.v_max_m_s.unwrap_or(0.0) * t / l,
            cons.a_max_m_s2.unwrap_or(0.0) * t * t / l,
            cons.thrust.map_or(0.0, |th| th.max_specific_thrust()) * t * t / l,
            G * t * t / l,
            cons.corridor_half_width_m.unwrap_or(0.0) / l,
        ]
    }

    /// The corridor's segment `seg`: its start (nondimensional) and the
    /// basis of the plane perpendicular to it.
    fn corridor_line(&self, seg: usize) -> ([f64; 3], Vec<[f64; 3]>) {
        let l = self.sc.l_ref;
        let at = |p: [f64; 3]| [0, 1, 2].map(|a| (p[a] - self.sc.center[a]) / l);
        let a0 = at(self.p.points_m[seg]);
        let a1 = at(self.p.points_m[seg + 1]);
        (a0, perpendicular_basis([0, 1, 2].map(|a| a1[a] - a0[a])))
    }

    /// The rows and cone of `smp` (Clarabel's `A δ + s = b`, `s ∈ K`).
    fn item(&self, cons: &Constraints, smp: &Sample) -> Item {
        let k = self.p.samples_per_segment.max(1);
        let s = smp.j as f64 / k as f64;
        let [v_b, a_b, t_b, g_hat, w] = self.bounds(cons);
        let limit = |q: usize, bound: f64| {
            let g = self.derivative3(smp.seg, s, q);
            match cons.norm {
                LimitNorm::Euclidean => {
                    let mut rows = vec![Row::constant(bound)];
                    rows.extend(g.iter().map(Row::slack_is));
                    Item::soc(rows)
                }
                LimitNorm::PerAxis => {
                    let mut rows = Vec::with_capacity(6);
                    for ga in &g {
                        rows.push(Row::at_most(ga, bound));
                        rows.push(Row::at_least(ga, -bound));
                    }
                    Item::nonnegative(rows)
                }
            }
        };
        match smp.family {
            ConstraintFamily::Velocity => limit(1, v_b),
            ConstraintFamily::Acceleration => limit(2, a_b),
            ConstraintFamily::Thrust => {
                // ‖â + ĝ e_z‖ ≤ T_max/m (nondimensional)
                let [ax, ay, mut az] = self.derivative3(smp.seg, s, 2);
                az.off += g_hat;
                let mut rows = vec![Row::constant(t_b)];
                rows.extend([&ax, &ay, &az].map(Row::slack_is));
                Item::soc(rows)
            }
            ConstraintFamily::Corridor => {
                let g = self.derivative3(smp.seg, s, 0);
                let (a0, basis) = self.corridor_line(smp.seg);
                let mut rows = vec![Row::constant(w)];
                for e in &basis {
                    // e·(p̂ − â₀)
                    let mut f = Affine {
                        off: -(0..3).map(|a| e[a] * a0[a]).sum::<f64>(),
                        ..Default::default()
                    };
                    for (ax, ga) in g.iter().enumerate() {
                        f.add_scaled(ga, e[ax]);
                    }
                    rows.push(Row::slack_is(&f));
                }
                Item::soc(rows)
            }
            ConstraintFamily::WorkspaceBox => {
                let bx = cons.workspace_box.unwrap_or(BoxBounds {
                    min_m: [f64::NEG_INFINITY; 3],
                    max_m: [f64::INFINITY; 3],
                });
                let (l, c) = (self.sc.l_ref, self.sc.center);
                let mut rows = Vec::with_capacity(6);
                for (a, ga) in self.derivative3(smp.seg, s, 0).iter().enumerate() {
                    rows.push(Row::at_most(ga, (bx.max_m[a] - c[a]) / l));
                    rows.push(Row::at_least(ga, (bx.min_m[a] - c[a]) / l));
                }
                Item::nonnegative(rows)
            }
        }
    }

    /// Every node derivative of the three axes (nondimensional) at `δ`.
    fn nodes(&self, delta: &[f64]) -> [Vec<f64>; 3] {
        let nf = self.nf();
        [0, 1, 2].map(|a| {
            let mut z: Vec<f64> = self.tables[a].iter().map(|v| v.unwrap_or(0.0)).collect();
            for (m, &k) in self.free.iter().enumerate() {
                z[k] = self.scale[m] * (self.y0[a * nf + m] + delta[a * nf + m]);
            }
            z
        })
    }

    /// The `q`-th nondimensional derivative of the three axes at
    /// `s = j/K` of segment `seg`, from the node derivatives `z`
    /// (`hermite[q][j]`: the Hermite row of [`Self::hermite_rows`]).
    fn value(
        &self,
        hermite: &[Vec<Vec<f64>>],
        z: &[Vec<f64>; 3],
        seg: usize,
        j: usize,
        q: usize,
    ) -> [f64; 3] {
        let (r, nc) = (self.od.r, self.od.nc);
        let f = self.th[seg].powi(-(q as i32));
        let h = &hermite[q][j];
        [0, 1, 2].map(|a| {
            (0..nc)
                .map(|k| h[k] * self.dscales[seg][k] * z[a][seg * r + k])
                .sum::<f64>()
                * f
        })
    }

    /// `hermite[q][j][k] = Σ_c row_q(j/K)[c] A₀⁻¹[c][k]`, `q = 0, 1, 2`.
    fn hermite_rows(&self) -> Vec<Vec<Vec<f64>>> {
        let k = self.p.samples_per_segment.max(1);
        let nc = self.od.nc;
        let mut row = vec![0.0; nc];
        (0..3)
            .map(|q| {
                (0..=k)
                    .map(|j| {
                        deriv_row(nc, q, j as f64 / k as f64, &mut row);
                        (0..nc)
                            .map(|m| (q..nc).map(|c| row[c] * self.od.a0_inv[(c, m)]).sum())
                            .collect()
                    })
                    .collect()
            })
            .collect()
    }

    /// How far inside its bound `smp` is at the node derivatives `z`,
    /// relative to the bound (negative: violated). The same quantities as
    /// the rows of [`Self::item`], evaluated directly.
    fn margin(
        &self,
        cons: &Constraints,
        hermite: &[Vec<Vec<f64>>],
        z: &[Vec<f64>; 3],
        smp: &Sample,
    ) -> f64 {
        let [v_b, a_b, t_b, g_hat, w] = self.bounds(cons);
        let norm = |x: [f64; 3]| match cons.norm {
            LimitNorm::Euclidean => (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]).sqrt(),
            LimitNorm::PerAxis => x[0].abs().max(x[1].abs()).max(x[2].abs()),
        };
        let rel = |bound: f64, x: f64| (bound - x) / bound.abs().max(f64::MIN_POSITIVE);
        let (seg, j) = (smp.seg, smp.j);
        match smp.family {
            ConstraintFamily::Velocity => rel(v_b, norm(self.value(hermite, z, seg, j, 1))),
            ConstraintFamily::Acceleration => rel(a_b, norm(self.value(hermite, z, seg, j, 2))),
            ConstraintFamily::Thrust => {
                let [x, y, zz] = self.value(hermite, z, seg, j, 2);
                rel(t_b, (x * x + y * y + (zz + g_hat).powi(2)).sqrt())
            }
            ConstraintFamily::Corridor => {
                let p = self.value(hermite, z, seg, j, 0);
                let (a0, basis) = self.corridor_line(seg);
                let d2: f64 = basis
                    .iter()
                    .map(|e| (0..3).map(|a| e[a] * (p[a] - a0[a])).sum::<f64>().powi(2))
                    .sum();
                rel(w, d2.sqrt())
            }
            ConstraintFamily::WorkspaceBox => {
                let Some(bx) = cons.workspace_box else {
                    return f64::INFINITY;
                };
                let (l, c) = (self.sc.l_ref, self.sc.center);
                let p = self.value(hermite, z, seg, j, 0);
                let half = (0..3)
                    .map(|a| 0.5 * (bx.max_m[a] - bx.min_m[a]) / l)
                    .fold(f64::INFINITY, f64::min);
                let inside = (0..3)
                    .map(|a| ((bx.max_m[a] - c[a]) / l - p[a]).min(p[a] - (bx.min_m[a] - c[a]) / l))
                    .fold(f64::INFINITY, f64::min);
                inside / half
            }
        }
    }

    /// `P = S H_ff S` (upper triangle, the same block for every axis); the
    /// linear term vanishes in `δ` (`y₀` is the unconstrained optimum).
    fn hessian(&self) -> CscMatrix<f64> {
        let n_vars = self.n_vars();
        let nf = self.nf();
        if nf == 0 {
            return CscMatrix::new_from_triplets(1, 1, vec![0], vec![0], vec![1.0]);
        }
        let (mut pi, mut pj, mut pv) = (Vec::new(), Vec::new(), Vec::new());
        let b = self.hff.bandwidth();
        for a in 0..3 {
            let c0 = a * nf;
            for n in 0..nf {
                for m in n.saturating_sub(b)..=n {
                    let v = self.hff.get(n, m);
                    if v != 0.0 {
                        pi.push(c0 + m);
                        pj.push(c0 + n);
                        pv.push(self.scale[m] * v * self.scale[n]);
                    }
                }
            }
        }
        CscMatrix::new_from_triplets(n_vars, n_vars, pi, pj, pv)
    }

    /// Solve for the inequality set `cons` by constraint generation
    /// (module docs): the unconstrained optimum `δ = 0` when it meets every
    /// sampled bound, otherwise Clarabel on the items found violated or
    /// nearly active so far, until no item is violated.
    fn solve_once(&self, cons: &Constraints) -> Result<QpOutput, QpFailure> {
        self.solve_generating(cons, true)
    }

    /// [`Self::solve_once`]; `generate = false` puts every sample into
    /// the first QP (the formulation without constraint generation, for the
    /// tests).
    fn solve_generating(&self, cons: &Constraints, generate: bool) -> Result<QpOutput, QpFailure> {
        let samples = self.sample_list(cons);
        let hermite = self.hermite_rows();
        let (eq_rows, eq_ranges) = self.equality_rows();
        let nf = self.nf();
        // the items in the QP so far, by sample
        let mut items: Vec<Option<Item>> = vec![None; samples.len()];
        let mut delta = vec![0.0; self.n_vars()];
        let mut stats = SolverStats {
            method: SolveMethod::ClosedForm,
            qp_solves: 1,
            iterations: 0,
            clarabel_solve_time_s: 0.0,
            variables: self.n_vars(),
            equality_rows: eq_rows.len(),
            cone_rows: 0,
        };
        // the general formulation always goes through Clarabel once
        let mut force = self.p.solver == SolverChoice::Clarabel || !generate;
        let mut round = if generate { 0 } else { MAX_ROUNDS };
        loop {
            let z = self.nodes(&delta);
            let margins: Vec<f64> = samples
                .iter()
                .map(|smp| self.margin(cons, &hermite, &z, smp))
                .collect();
            let violated = margins
                .iter()
                .zip(&items)
                .any(|(m, it)| it.is_none() && *m < -FEASIBILITY_TOL);
            if !violated && !force {
                break;
            }
            force = false;
            // after MAX_ROUNDS: every sample
            let threshold = if round < MAX_ROUNDS {
                NEAR_ACTIVE
            } else {
                f64::INFINITY
            };
            for ((smp, m), it) in samples.iter().zip(&margins).zip(items.iter_mut()) {
                if it.is_none() && *m < threshold {
                    *it = Some(self.item(cons, smp));
                }
            }
            let chosen: Vec<&Item> = items.iter().flatten().collect();
            let (x, iterations, time_s, cone_rows) = self.clarabel(&eq_rows, &chosen)?;
            delta = x;
            for (a, range) in eq_ranges.iter().enumerate() {
                let x = &mut delta[a * nf..(a + 1) * nf];
                project_onto_equalities(x, a * nf, &eq_rows[range.clone()]);
            }
            stats.method = SolveMethod::Clarabel;
            stats.iterations += iterations;
            stats.clarabel_solve_time_s += time_s;
            stats.cone_rows = cone_rows;
            if threshold.is_infinite() {
                break;
            }
            round += 1;
        }
        let dscales = &self.dscales;
        let pos = self
            .nodes(&delta)
            .iter()
            .map(|z| coefficients_from_nodes(self.od, dscales, z))
            .collect();
        Ok((pos, stats))
    }

    /// One Clarabel solve with the snap-continuity rows and the rows of
    /// `items`: `δ`, iterations, Clarabel's solve time and the cone rows.
    fn clarabel(
        &self,
        eq_rows: &[Row],
        items: &[&Item],
    ) -> Result<(Vec<f64>, u32, f64, usize), QpFailure> {
        let n_vars = self.n_vars();
        let mut cones: Vec<SupportedConeT<f64>> = Vec::with_capacity(items.len() + 1);
        if !eq_rows.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(eq_rows.len()));
        }
        for it in items {
            let n = it.rows.len();
            match (it.cone, cones.last_mut()) {
                (ItemCone::Nonnegative, Some(SupportedConeT::NonnegativeConeT(k))) => *k += n,
                (ItemCone::Nonnegative, _) => cones.push(SupportedConeT::NonnegativeConeT(n)),
                (ItemCone::SecondOrder, _) => cones.push(SupportedConeT::SecondOrderConeT(n)),
            }
        }
        let pmat = self.hessian();
        let q = vec![0.0; n_vars];
        let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let all_rows = eq_rows
            .iter()
            .chain(items.iter().flat_map(|it| it.rows.iter()));
        for (ri, row) in all_rows.enumerate() {
            for (c, v) in row.cols.iter().zip(&row.vals) {
                ai.push(ri);
                aj.push(*c);
                av.push(*v);
            }
            b.push(row.rhs);
        }
        let m = b.len();
        let amat = CscMatrix::new_from_triplets(m, n_vars, ai, aj, av);
        let settings = DefaultSettings::<f64> {
            verbose: false,
            // Tighter than Clarabel's defaults (1e-8): the cost is compared
            // across solvers and used in finite differences for time refinement.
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
        Ok((
            sol.x.clone(),
            sol.iterations,
            sol.solve_time,
            m - eq_rows.len(),
        ))
    }

    /// Solve; on failure, find the constraint families responsible by
    /// re-solving with each family alone.
    pub(super) fn solve_with_diagnosis(&self, diagnose: bool) -> Result<QpOutput, PlanError> {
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
                Err(PlanError::Infeasible {
                    jointly: !families.is_empty(),
                    families,
                })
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

/// Minimal-norm correction of the variables `x` (columns `offset ..
/// offset + x.len()` of the rows) onto the equality rows `A x = b`:
/// `x ← x + Aᵀ (AAᵀ)⁻¹ (b − A x)`. The rows (snap continuity, in node
/// order) touch only the free derivatives of neighbouring nodes, so `AAᵀ`
/// is a band matrix, factored by [`BandCholesky`] in `O(M)`.
fn project_onto_equalities(x: &mut [f64], offset: usize, rows: &[Row]) {
    let m = rows.len();
    if m == 0 {
        return;
    }
    let span = |row: &Row| {
        let lo = row.cols.iter().copied().min().unwrap_or(usize::MAX);
        let hi = row.cols.iter().copied().max().unwrap_or(0);
        (lo, hi)
    };
    let spans: Vec<(usize, usize)> = rows.iter().map(span).collect();
    // half-bandwidth of AAᵀ: the farthest earlier row whose columns overlap
    let mut b = 0;
    for (i, &(lo, _)) in spans.iter().enumerate() {
        for (k, &(_, hi)) in spans.iter().enumerate().take(i) {
            if hi >= lo {
                b = b.max(i - k);
                break;
            }
        }
    }
    let dot = |r: &Row, q: &Row| -> f64 {
        let mut acc = 0.0;
        for (c, v) in r.cols.iter().zip(&r.vals) {
            if let Some(k) = q.cols.iter().position(|d| d == c) {
                acc += v * q.vals[k];
            }
        }
        acc
    };
    let mut aat = BandCholesky::zeros(m, b);
    let mut res = vec![0.0; m];
    for (i, row) in rows.iter().enumerate() {
        let lo = i.saturating_sub(b);
        for (k, other) in rows.iter().enumerate().take(i + 1).skip(lo) {
            aat.add_lower(i, k, dot(row, other));
        }
        let ax: f64 = row
            .cols
            .iter()
            .zip(&row.vals)
            .map(|(c, v)| v * x[c - offset])
            .sum();
        res[i] = row.rhs - ax;
    }
    if aat.factor() {
        aat.solve(&mut res);
        for (row, w) in rows.iter().zip(&res) {
            for (c, v) in row.cols.iter().zip(&row.vals) {
                x[c - offset] += v * w;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::basis::OrderData;
    use super::super::min_snap::{
        position_tables, BoundaryConditions, Constraints, LimitNorm, MinSnapProblem, Scaling,
        SolverChoice, ThrustLimit, POSITION_ORDER,
    };
    use super::*;

    /// 10 segments of 1 s on the helix of the benchmarks.
    fn helix(constraints: Constraints) -> (MinSnapProblem, Vec<f64>) {
        let points_m: Vec<[f64; 3]> = (0..=10)
            .map(|j| {
                let a = j as f64 * 0.6;
                [2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.1 * j as f64]
            })
            .collect();
        let mut yaw_rad = vec![None; 11];
        yaw_rad[0] = Some(0.0);
        let p = MinSnapProblem {
            points_m,
            fixed: vec![true; 11],
            yaw_rad,
            boundary: BoundaryConditions::default(),
            constraints,
            samples_per_segment: 12,
            yaw_weight: 1.0,
            solver: SolverChoice::Auto,
        };
        (p, vec![1.0; 10])
    }

    /// Nondimensional snap cost `Σ T̂^{−7} ĉᵀ Q ĉ` of the coefficients.
    fn cost(od: &OrderData, th: &[f64], pos: &[Vec<f64>]) -> f64 {
        let nc = od.nc;
        let mut j = 0.0;
        for c in pos {
            for (i, t) in th.iter().enumerate() {
                let ci = &c[i * nc..(i + 1) * nc];
                let mut acc = 0.0;
                for a in 0..nc {
                    for b in 0..nc {
                        acc += ci[a] * od.q[(a, b)] * ci[b];
                    }
                }
                j += acc * t.powi(1 - 2 * od.r as i32);
            }
        }
        j
    }

    /// Constraint generation reaches the optimum of the QP with every
    /// sample's rows, with far fewer rows (that every sample holds at the
    /// result is checked on the trajectories in `planning::tests`).
    #[test]
    fn constraint_generation_matches_the_full_qp() {
        let crazyflie = ThrustLimit {
            mass_kg: 0.03,
            max_thrust_n: 0.575,
        };
        let cases = [
            Constraints {
                v_max_m_s: Some(2.1),
                a_max_m_s2: Some(4.25),
                thrust: Some(crazyflie),
                ..Default::default()
            },
            Constraints {
                v_max_m_s: Some(1.8),
                a_max_m_s2: Some(4.5),
                norm: LimitNorm::PerAxis,
                ..Default::default()
            },
            Constraints {
                v_max_m_s: Some(2.1),
                corridor_half_width_m: Some(0.1),
                ..Default::default()
            },
        ];
        for (n, cons) in cases.into_iter().enumerate() {
            let (p, times) = helix(cons);
            let sc = Scaling::new(&p, &times);
            let th: Vec<f64> = times.iter().map(|t| t / sc.t_ref).collect();
            let od = OrderData::new(POSITION_ORDER);
            let tables = position_tables(&p, &sc);
            let qp = NodeQp::new(&p, &sc, &th, &od, &tables).unwrap();
            let Ok((gen, gen_stats)) = qp.solve_generating(&cons, true) else {
                panic!("case {n}: generation failed");
            };
            let Ok((full, full_stats)) = qp.solve_generating(&cons, false) else {
                panic!("case {n}: full QP failed");
            };
            let (j_gen, j_full) = (cost(&od, &th, &gen), cost(&od, &th, &full));
            // a bound binds: the cost exceeds the unconstrained optimum's
            let j_free = cost(
                &od,
                &th,
                &qp.solve_generating(&Constraints::default(), true)
                    .ok()
                    .unwrap()
                    .0,
            );
            assert!(
                j_full > j_free * (1.0 + 1e-4),
                "case {n}: {j_full} vs free {j_free}"
            );
            assert!(
                (j_gen - j_full).abs() <= 1e-7 * j_full,
                "case {n}: generation {j_gen} vs full {j_full}"
            );
            assert_eq!(gen_stats.method, SolveMethod::Clarabel);
            assert!(
                4 * gen_stats.cone_rows < full_stats.cone_rows,
                "case {n}: {} rows of {}",
                gen_stats.cone_rows,
                full_stats.cone_rows
            );
        }
    }
}
