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
//! `J = zᵀ H z` ([`super::min_snap::node_hessian`]), `z_f = S (y₀ + δ)`,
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
//! Because an interior-point solution meets the equalities only to the
//! solver tolerance, `δ` is projected onto the snap-continuity rows
//! (`δ ← δ − Aᵀ(AAᵀ)⁻¹(Aδ − b)`); waypoints and lower-order continuity hold
//! exactly by construction.

use super::basis::{deriv_row, OrderData};
use super::error::PlanError;
use super::min_snap::{
    coefficients_from_nodes, derivative_scales, node_hessian, Constraints, LimitNorm,
    MinSnapProblem, NodeTable, Scaling, SolveMethod, SolverStats,
};
use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, DVector};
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
    h: DMatrix<f64>,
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
        let h = node_hessian(od, th, &dscales);
        let nz = h.nrows();
        let free: Vec<usize> = (0..nz).filter(|&k| tables[0][k].is_none()).collect();
        let mut var_of = vec![None; nz];
        for (m, &k) in free.iter().enumerate() {
            var_of[k] = Some(m);
        }
        let scale = free
            .iter()
            .map(|&k| {
                let d = h[(k, k)];
                if d > 0.0 {
                    1.0 / d.sqrt()
                } else {
                    1.0
                }
            })
            .collect::<Vec<f64>>();
        // y₀ = S⁻¹ z_f*, z_f* = −H_ff⁻¹ H_fF z_F (the closed form)
        let mut y0 = Vec::with_capacity(3 * free.len());
        if !free.is_empty() {
            let fixed: Vec<usize> = (0..nz).filter(|&k| tables[0][k].is_some()).collect();
            let chol = h
                .select_rows(&free)
                .select_columns(&free)
                .cholesky()
                .ok_or_else(|| {
                    PlanError::Solver("reduced Hessian is not positive definite".into())
                })?;
            let h_ff_fixed = h.select_rows(&free).select_columns(&fixed);
            for table in tables {
                let z_fixed = DVector::from_iterator(
                    fixed.len(),
                    fixed.iter().map(|&k| table[k].unwrap_or(0.0)),
                );
                let z_free = chol.solve(&(-(&h_ff_fixed * z_fixed)));
                y0.extend(z_free.iter().zip(&scale).map(|(z, s)| z / s));
            }
        }
        Ok(Self {
            p,
            sc,
            th,
            od,
            tables,
            dscales,
            h,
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

    /// Inequality rows and their cones for the set `cons`.
    fn inequality_rows(&self, cons: &Constraints) -> (Vec<Row>, Vec<SupportedConeT<f64>>) {
        let mut rows: Vec<Row> = Vec::new();
        let mut cones = Vec::new();
        let (l, t) = (self.sc.l_ref, self.sc.t_ref);
        let samples = self.samples(false);
        let limit = |q: usize, bound: f64, rows: &mut Vec<Row>, cones: &mut Vec<_>| {
            let mut count = 0;
            for &(i, s) in &samples {
                let g = self.derivative3(i, s, q);
                match cons.norm {
                    LimitNorm::Euclidean => {
                        rows.push(Row::constant(bound));
                        rows.extend(g.iter().map(Row::slack_is));
                        cones.push(SupportedConeT::SecondOrderConeT(4));
                    }
                    LimitNorm::PerAxis => {
                        for ga in &g {
                            rows.push(Row::at_most(ga, bound));
                            rows.push(Row::at_least(ga, -bound));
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
            limit(1, v * t / l, &mut rows, &mut cones);
        }
        if let Some(a) = cons.a_max_m_s2 {
            limit(2, a * t * t / l, &mut rows, &mut cones);
        }
        if let Some(th) = cons.thrust {
            // ‖â + ĝ e_z‖ ≤ T_max/m (nondimensional)
            let bound = th.max_specific_thrust() * t * t / l;
            let g_hat = G * t * t / l;
            for &(i, s) in &samples {
                let [ax, ay, mut az] = self.derivative3(i, s, 2);
                az.off += g_hat;
                rows.push(Row::constant(bound));
                rows.extend([&ax, &ay, &az].map(Row::slack_is));
                cones.push(SupportedConeT::SecondOrderConeT(4));
            }
        }
        if let Some(w) = cons.corridor_half_width_m {
            let pts: Vec<[f64; 3]> = self
                .p
                .points_m
                .iter()
                .map(|p| [0, 1, 2].map(|a| (p[a] - self.sc.center[a]) / l))
                .collect();
            for &(i, s) in &self.samples(true) {
                let g = self.derivative3(i, s, 0);
                let a0 = pts[i];
                let d = [0, 1, 2].map(|a| pts[i + 1][a] - a0[a]);
                let basis = perpendicular_basis(d);
                rows.push(Row::constant(w / l));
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
                cones.push(SupportedConeT::SecondOrderConeT(1 + basis.len()));
            }
        }
        if let Some(bx) = cons.workspace_box {
            let mut count = 0;
            for &(i, s) in &samples {
                for (a, ga) in self.derivative3(i, s, 0).iter().enumerate() {
                    rows.push(Row::at_most(ga, (bx.max_m[a] - self.sc.center[a]) / l));
                    rows.push(Row::at_least(ga, (bx.min_m[a] - self.sc.center[a]) / l));
                    count += 2;
                }
            }
            cones.push(SupportedConeT::NonnegativeConeT(count));
        }
        (rows, cones)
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
        for a in 0..3 {
            let c0 = a * nf;
            for (m, &km) in self.free.iter().enumerate() {
                for (n, &kn) in self.free.iter().enumerate().skip(m) {
                    let v = self.h[(km, kn)];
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

    /// Build and solve with Clarabel for the inequality set `cons`.
    fn solve_once(&self, cons: &Constraints) -> Result<QpOutput, QpFailure> {
        let n_vars = self.n_vars();
        let (eq_rows, eq_ranges) = self.equality_rows();
        let (ineq, ineq_cones) = self.inequality_rows(cons);
        let mut cones = Vec::with_capacity(ineq_cones.len() + 1);
        if !eq_rows.is_empty() {
            cones.push(SupportedConeT::ZeroConeT(eq_rows.len()));
        }
        cones.extend(ineq_cones);
        let pmat = self.hessian();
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
        let mut delta = sol.x.clone();
        let nf = self.nf();
        for (a, range) in eq_ranges.iter().enumerate() {
            let x = &mut delta[a * nf..(a + 1) * nf];
            project_onto_equalities(x, a * nf, &eq_rows[range.clone()]);
        }
        let stats = SolverStats {
            method: SolveMethod::Clarabel,
            qp_solves: 1,
            iterations: sol.iterations,
            clarabel_solve_time_s: sol.solve_time,
            variables: n_vars,
            equality_rows: eq_rows.len(),
            cone_rows: m - eq_rows.len(),
        };
        let pos = (0..3)
            .map(|a| {
                let mut z: Vec<f64> = self.tables[a].iter().map(|v| v.unwrap_or(0.0)).collect();
                for (m, &k) in self.free.iter().enumerate() {
                    z[k] = self.scale[m] * (self.y0[a * nf + m] + delta[a * nf + m]);
                }
                coefficients_from_nodes(self.od, &self.dscales, &z)
            })
            .collect();
        Ok((pos, stats))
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
/// offset + x.len()` of the rows) onto the equality rows `A x = b`.
fn project_onto_equalities(x: &mut [f64], offset: usize, rows: &[Row]) {
    let m = rows.len();
    if m == 0 {
        return;
    }
    let mut a = DMatrix::<f64>::zeros(m, x.len());
    let mut res = DVector::<f64>::zeros(m);
    for (ri, row) in rows.iter().enumerate() {
        let mut ax = 0.0;
        for (c, v) in row.cols.iter().zip(&row.vals) {
            a[(ri, c - offset)] = *v;
            ax += v * x[c - offset];
        }
        res[ri] = row.rhs - ax;
    }
    if let Some(ch) = (&a * a.transpose()).cholesky() {
        let dx = a.transpose() * ch.solve(&res);
        for (xk, d) in x.iter_mut().zip(dx.iter()) {
            *xk += d;
        }
    }
}
