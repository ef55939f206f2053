//! Segment-time refinement in linear time: the minimum-snap cost `J(T)` of
//! fixed waypoints, its gradient `∂J/∂T_i` in closed form, and a
//! quasi-Newton minimisation of `F(T) = J(T) + k_T Σ T_i`.
//!
//! # The cost as a function of the times
//!
//! Per axis and cost order `r` (4 for the position, 2 for the yaw) the
//! trajectory is described by its node derivatives `z` (Richter, Bry & Roy,
//! ISRR 2013, §3; the same unknowns as Wang et al., "Alternating
//! Minimization Based Trajectory Generation for Quadrotor Aggressive
//! Flight", RA-L 2020, §III, and the boundary conditions of MINCO, Wang,
//! Gao et al., "Geometrically Constrained Trajectory Optimization for
//! Multicopters", T-RO 2022, Thm. 2), and segment `i` contributes
//!
//! ```text
//! J_i = z_iᵀ R_i(T_i) z_i,   R_i[a][b] = W[a][b] · T_i^{e_ab},
//! e_ab = 1 − 2r + (a mod r) + (b mod r)                          (1)
//! ```
//!
//! with `z_i` the `2r` derivatives of its two nodes and `W = A₀⁻ᵀ Q_r A₀⁻¹`
//! the cost of the Hermite basis on `[0, 1]` ([`super::basis`]; (1) is
//! [`super::min_snap::closed_form`] written entrywise). The optimum over
//! the free derivatives `z_f` solves
//!
//! ```text
//! H_ff z_f = −H_fF z_F,   H = Σ_i R_i (on the entries of z_i)       (2)
//! ```
//!
//! `H` couples only the derivatives of neighbouring nodes, so `H_ff` is a
//! band matrix of half-bandwidth `2r − 1` (the free derivatives in node
//! order): its Cholesky factor has the same band, and (2) costs `O(M r³)`
//! for `M` segments instead of the `O(M³)` of a dense solve (MINCO, §IV-B:
//! the banded system of the minimum-control trajectory).
//!
//! # The gradient
//!
//! `J(T) = min_{z_f} zᵀ H(T) z` with the fixed `z_F` independent of `T`, so
//! by the envelope theorem (the stationarity `∂/∂z_f = 0` of (2) removes
//! the term in `dz_f/dT`; MINCO, Prop. 3 and Eq. (58), derives the same
//! gradient through the coefficients)
//!
//! ```text
//! ∂J/∂T_i = z_iᵀ (∂R_i/∂T_i) z_i = Σ_ab e_ab W[a][b] T_i^{e_ab − 1} z_{i,a} z_{i,b}   (3)
//! ```
//!
//! from the same solve, again `O(M)`. [`evaluate`] returns `F` and `∇F`.
//!
//! # The minimisation
//!
//! `F` is minimised over `T_i > T_min` by L-BFGS (Nocedal & Wright,
//! *Numerical Optimization*, 2nd ed., Alg. 7.4 and 7.5) in the variables
//! `τ_i` of the diffeomorphism `T_i = T_min + e^{τ_i}` (MINCO, §V-A, maps
//! the times the same way to drop the constraint `T > 0`), with
//! `∂F/∂τ_i = (T_i − T_min) ∂F/∂T_i` and an Armijo backtracking line search.
//! Every iteration costs one or a few evaluations of (2)–(3), `O(M)` each.
//! The result is the optimum of the problem without inequality constraints;
//! [`super::request`] then enforces the speed, acceleration, thrust,
//! corridor and box constraints exactly at the samples with the QP at the
//! chosen times. Where they bind it also tries the optimum with the limits
//! as a penalty ([`super::limit_penalty`], carried to the times by the
//! adjoint of (2), [`OrderProblem::adjoint`]) and a few uniform scalings,
//! and keeps the times of lowest constrained `F`.

use super::basis::OrderData;
use super::error::PlanError;
use super::limit_penalty::LimitPenalty;
use super::min_snap::{
    position_tables, yaw_table, MinSnapProblem, NodeTable, Scaling, POSITION_ORDER, YAW_ORDER,
};
use super::time_allocation::RefineOptions;

/// Symmetric positive definite band matrix and its Cholesky factor
/// (`A = L Lᵀ`, `L` lower triangular with the band of `A`; Golub & Van Loan,
/// *Matrix Computations*, 4th ed., Alg. 4.3.5).
#[derive(Debug, Clone)]
pub(super) struct BandCholesky {
    n: usize,
    /// Half-bandwidth `b`: `A[i][j] = 0` for `|i − j| > b`.
    b: usize,
    /// Row `i`, entries `j = i − b … i` at `i·(b+1) + (j + b − i)`.
    band: Vec<f64>,
}

impl BandCholesky {
    pub(super) fn zeros(n: usize, b: usize) -> Self {
        Self {
            n,
            b,
            band: vec![0.0; n * (b + 1)],
        }
    }

    fn at(&self, i: usize, j: usize) -> usize {
        i * (self.b + 1) + (j + self.b - i)
    }

    /// Half-bandwidth `b`.
    pub(super) fn bandwidth(&self) -> usize {
        self.b
    }

    /// `A[i][j]` for `j ≤ i`, `i − j ≤ b` (before [`Self::factor`]; the
    /// factor `L` after it).
    pub(super) fn get(&self, i: usize, j: usize) -> f64 {
        self.band[self.at(i, j)]
    }

    /// `A[i][j] += v` for `j ≤ i`, `i − j ≤ b` (the lower triangle).
    pub(super) fn add_lower(&mut self, i: usize, j: usize, v: f64) {
        let k = self.at(i, j);
        self.band[k] += v;
    }

    /// Factor in place; `false` when `A` is not positive definite.
    pub(super) fn factor(&mut self) -> bool {
        let b = self.b;
        for i in 0..self.n {
            let lo = i.saturating_sub(b);
            for j in lo..=i {
                let mut s = self.band[self.at(i, j)];
                for k in lo.max(j.saturating_sub(b))..j {
                    s -= self.band[self.at(i, k)] * self.band[self.at(j, k)];
                }
                let k_ij = self.at(i, j);
                if i == j {
                    if !(s > 0.0 && s.is_finite()) {
                        return false;
                    }
                    self.band[k_ij] = s.sqrt();
                } else {
                    self.band[k_ij] = s / self.band[self.at(j, j)];
                }
            }
        }
        true
    }

    /// Solve `L Lᵀ x = rhs` in place (after [`Self::factor`]).
    pub(super) fn solve(&self, x: &mut [f64]) {
        let b = self.b;
        for i in 0..self.n {
            let mut s = x[i];
            for (k, xk) in x.iter().enumerate().take(i).skip(i.saturating_sub(b)) {
                s -= self.band[self.at(i, k)] * xk;
            }
            x[i] = s / self.band[self.at(i, i)];
        }
        for i in (0..self.n).rev() {
            let mut s = x[i];
            for (k, xk) in x
                .iter()
                .enumerate()
                .take((i + b + 1).min(self.n))
                .skip(i + 1)
            {
                s -= self.band[self.at(k, i)] * xk;
            }
            x[i] = s / self.band[self.at(i, i)];
        }
    }
}

/// The unconstrained minimum-snap problem of one cost order, for every
/// axis sharing its fixed/free pattern (nondimensional, see
/// [`super::min_snap`]).
pub(super) struct OrderProblem {
    pub(super) od: OrderData,
    /// Fixed node values per axis (the tables of [`super::min_snap`]).
    tables: Vec<NodeTable>,
    /// Index of each node derivative among the free ones.
    var_of: Vec<Option<usize>>,
    n_free: usize,
}

impl OrderProblem {
    pub(super) fn new(r: usize, tables: Vec<NodeTable>) -> Self {
        let mut var_of = vec![None; tables[0].len()];
        let mut n_free = 0;
        for (k, v) in tables[0].iter().enumerate() {
            if v.is_none() {
                var_of[k] = Some(n_free);
                n_free += 1;
            }
        }
        Self {
            od: OrderData::new(r),
            tables,
            var_of,
            n_free,
        }
    }

    /// `H_ff` (unfactored, band) and the right-hand sides `−H_fF z_F` of
    /// every axis (concatenated) of Eq. (2) for the nondimensional
    /// durations `th`.
    fn reduced_system(&self, th: &[f64]) -> (BandCholesky, Vec<f64>) {
        let (r, nc) = (self.od.r, self.od.nc);
        let n_axes = self.tables.len();
        let mut hff = BandCholesky::zeros(self.n_free, nc - 1);
        let mut rhs = vec![0.0; n_axes * self.n_free];
        let mut rmat = vec![0.0; nc * nc];
        let exponent = |a: usize, b: usize| 1 - 2 * r as i32 + (a % r + b % r) as i32;
        for (i, &t) in th.iter().enumerate() {
            segment_matrix(&self.od, t, &exponent, &mut rmat);
            for a in 0..nc {
                let Some(fa) = self.var_of[i * r + a] else {
                    continue;
                };
                for b in 0..nc {
                    let v = rmat[a * nc + b];
                    match self.var_of[i * r + b] {
                        Some(fb) if fb <= fa => hff.add_lower(fa, fb, v),
                        Some(_) => {}
                        None => {
                            for (ax, table) in self.tables.iter().enumerate() {
                                rhs[ax * self.n_free + fa] -= v * table[i * r + b].unwrap_or(0.0);
                            }
                        }
                    }
                }
            }
        }
        (hff, rhs)
    }

    /// The optimum of Eq. (2) for the nondimensional durations `th`, and
    /// `H_ff` before its factorisation (the Hessian of the QP of
    /// [`super::node_qp`]). `O(M r³)`.
    pub(super) fn optimum(&self, th: &[f64]) -> Result<(BandCholesky, NodeSolution), PlanError> {
        let mut grad = vec![0.0; th.len()];
        let (hff, rhs) = self.reduced_system(th);
        let raw = hff.clone();
        let (_, sol) = self.solve_system(th, hff, rhs, &mut grad)?;
        Ok((raw, sol))
    }

    /// `Σ_axes J` and `∂/∂T̂_i` of it, Eqs. (1)–(3), for the
    /// nondimensional durations `th`.
    fn cost_and_gradient(
        &self,
        th: &[f64],
        grad: &mut [f64],
    ) -> Result<(f64, NodeSolution), PlanError> {
        let (hff, rhs) = self.reduced_system(th);
        self.solve_system(th, hff, rhs, grad)
    }

    /// Eqs. (2)–(3) from the assembled system of [`Self::reduced_system`].
    fn solve_system(
        &self,
        th: &[f64],
        mut hff: BandCholesky,
        mut rhs: Vec<f64>,
        grad: &mut [f64],
    ) -> Result<(f64, NodeSolution), PlanError> {
        let (r, nc) = (self.od.r, self.od.nc);
        let n_axes = self.tables.len();
        let exponent = |a: usize, b: usize| 1 - 2 * r as i32 + (a % r + b % r) as i32;
        if self.n_free > 0 && !hff.factor() {
            return Err(PlanError::Solver(
                "reduced Hessian is not positive definite".into(),
            ));
        }
        let mut cost = 0.0;
        grad.iter_mut().for_each(|g| *g = 0.0);
        let mut all_z = Vec::with_capacity(n_axes);
        for (ax, table) in self.tables.iter().enumerate() {
            let zf = &mut rhs[ax * self.n_free..(ax + 1) * self.n_free];
            if self.n_free > 0 {
                hff.solve(zf);
            }
            let mut z = vec![0.0; table.len()];
            for (k, zk) in z.iter_mut().enumerate() {
                *zk = match self.var_of[k] {
                    Some(f) => zf[f],
                    None => table[k].unwrap_or(0.0),
                };
            }
            for (i, &t) in th.iter().enumerate() {
                let zi = &z[i * r..i * r + nc];
                let pw = powers(t, r);
                let (mut j, mut dj) = (0.0, 0.0);
                for a in 0..nc {
                    for b in 0..nc {
                        let e = exponent(a, b);
                        let w = self.od.w[(a, b)] * zi[a] * zi[b];
                        j += w * pw[power_index(e, r)];
                        dj += w * e as f64 * pw[power_index(e - 1, r)];
                    }
                }
                cost += j;
                grad[i] += dj;
            }
            all_z.push(z);
        }
        Ok((cost, NodeSolution { hff, z: all_z }))
    }

    /// Adjoint of the solve (2) (MINCO, Eq. (58), in the node
    /// derivatives): for a function `P(z(T), T)` with partials `dp_dz[axis][k]`
    /// (over every node derivative) the term `(∂P/∂z_f)ᵀ dz_f/dT̂_i` is added to
    /// `grad[i]`. From `H_ff z_f + H_fF z_F = 0`: `dz_f/dT̂_i = −H_ff⁻¹ (∂H/∂T̂_i)_{f,:} z`,
    /// so the term is `−λᵀ (∂R_i/∂T̂_i) z_i` with `H_ff λ = ∂P/∂z_f`.
    pub(super) fn adjoint(
        &self,
        th: &[f64],
        sol: &NodeSolution,
        dp_dz: &[Vec<f64>],
        grad: &mut [f64],
    ) {
        let (r, nc) = (self.od.r, self.od.nc);
        let exponent = |a: usize, b: usize| 1 - 2 * r as i32 + (a % r + b % r) as i32;
        for (ax, dz) in dp_dz.iter().enumerate() {
            let mut lambda: Vec<f64> = (0..dz.len())
                .filter(|&k| self.var_of[k].is_some())
                .map(|k| dz[k])
                .collect();
            if lambda.is_empty() {
                continue;
            }
            sol.hff.solve(&mut lambda);
            let z = &sol.z[ax];
            for (i, &t) in th.iter().enumerate() {
                let pw = powers(t, r);
                for a in 0..nc {
                    let Some(fa) = self.var_of[i * r + a] else {
                        continue;
                    };
                    for b in 0..nc {
                        let e = exponent(a, b);
                        let dr = self.od.w[(a, b)] * e as f64 * pw[power_index(e - 1, r)];
                        grad[i] -= lambda[fa] * dr * z[i * r + b];
                    }
                }
            }
        }
    }
}

/// The optimum of (2): the factor of `H_ff` and every axis's node
/// derivatives (entry `node·r + q`).
pub(super) struct NodeSolution {
    hff: BandCholesky,
    pub(super) z: Vec<Vec<f64>>,
}

/// `t^{−2r}, t^{1−2r}, …, t^{−1}`: every power in Eqs. (1) and (3).
fn powers(t: f64, r: usize) -> [f64; 16] {
    let mut out = [0.0; 16];
    let inv = 1.0 / t;
    let mut x = inv;
    for k in (0..2 * r).rev() {
        out[k] = x;
        x *= inv;
    }
    out
}

/// Index of `t^e` in [`powers`] (`−2r ≤ e ≤ −1`).
fn power_index(e: i32, r: usize) -> usize {
    (e + 2 * r as i32) as usize
}

/// `R_i` of Eq. (1), row-major.
fn segment_matrix(od: &OrderData, t: f64, exponent: &dyn Fn(usize, usize) -> i32, out: &mut [f64]) {
    let nc = od.nc;
    let pw = powers(t, od.r);
    for a in 0..nc {
        for b in 0..nc {
            out[a * nc + b] = od.w[(a, b)] * pw[power_index(exponent(a, b), od.r)];
        }
    }
}

/// `F(T) = J(T) + k_T Σ T` of a [`MinSnapProblem`] without its inequality
/// constraints, in physical units, with its gradient (Eq. (3)).
pub struct TimeObjective {
    scaling: Scaling,
    position: OrderProblem,
    yaw: OrderProblem,
    yaw_weight: f64,
    k_t: f64,
    penalty: Option<LimitPenalty>,
}

impl TimeObjective {
    /// The objective of `p` with the time weight `k_t`; `times_s` fixes the
    /// nondimensionalisation (any positive times give the same `F`).
    pub fn new(p: &MinSnapProblem, times_s: &[f64], k_t: f64) -> Self {
        let scaling = Scaling::new(p, times_s);
        let position = OrderProblem::new(POSITION_ORDER, position_tables(p, &scaling).to_vec());
        let yaw = OrderProblem::new(YAW_ORDER, vec![yaw_table(p, &scaling)]);
        Self {
            scaling,
            position,
            yaw,
            yaw_weight: p.yaw_weight,
            k_t,
            penalty: None,
        }
    }

    /// `F(T)` (the snap cost plus `μ_ψ` times the yaw cost plus `k_T Σ T`,
    /// the objective of [`super::min_snap::Cost::total`]) and `∂F/∂T` into
    /// `grad`.
    pub fn evaluate(&self, times_s: &[f64], grad: &mut [f64]) -> Result<f64, PlanError> {
        let sc = &self.scaling;
        let th: Vec<f64> = times_s.iter().map(|t| t / sc.t_ref).collect();
        let mut g_yaw = vec![0.0; th.len()];
        let (snap, pos) = self.position.cost_and_gradient(&th, grad)?;
        let (yaw, _) = self.yaw.cost_and_gradient(&th, &mut g_yaw)?;
        // back to physical units: J_pos = L²/T_ref⁷ Ĵ, J_yaw = Ĵ/T_ref³, d/dT = (1/T_ref) d/dT̂
        let f_pos = sc.l_ref.powi(2) / sc.t_ref.powi(2 * POSITION_ORDER as i32 - 1);
        let f_yaw = self.yaw_weight / sc.t_ref.powi(2 * YAW_ORDER as i32 - 1);
        let mut g_pen = vec![0.0; th.len()];
        let mut pen = 0.0;
        if let Some(lp) = &self.penalty {
            let (p, dp_dz) = lp.value(&self.position.od, sc, &th, &pos.z, &mut g_pen);
            self.position.adjoint(&th, &pos, &dp_dz, &mut g_pen);
            pen = p;
        }
        for ((g, gy), gp) in grad.iter_mut().zip(&g_yaw).zip(&g_pen) {
            *g = (f_pos * *g + f_yaw * gy + gp) / sc.t_ref + self.k_t;
        }
        Ok(f_pos * snap + f_yaw * yaw + pen + self.k_t * times_s.iter().sum::<f64>())
    }

    /// The same objective plus the penalty `pen` on the sampled limits
    /// (see [`super::limit_penalty`]); `None` removes it.
    pub fn with_penalty(mut self, pen: Option<LimitPenalty>) -> Self {
        self.penalty = pen;
        self
    }
}

/// What [`minimise`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct MincoOutcome {
    pub times_s: Vec<f64>,
    /// `F` at the returned times (without inequality constraints).
    pub objective: f64,
    pub iterations: usize,
    /// Evaluations of `F` and `∇F`.
    pub evaluations: usize,
}

/// Pairs `(s, y)` kept by L-BFGS.
const MEMORY: usize = 8;

/// L-BFGS two-loop recursion: the quasi-Newton direction `−H g`
/// (Nocedal & Wright, Alg. 7.4), with the initial scaling `γ = sᵀy/yᵀy`.
fn lbfgs_direction(g: &[f64], hist: &[(Vec<f64>, Vec<f64>)]) -> Vec<f64> {
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f64>();
    let mut q = g.to_vec();
    let mut alphas = Vec::with_capacity(hist.len());
    for (s, y) in hist.iter().rev() {
        let a = dot(s, &q) / dot(y, s);
        q.iter_mut().zip(y).for_each(|(qk, yk)| *qk -= a * yk);
        alphas.push(a);
    }
    if let Some((s, y)) = hist.last() {
        let gamma = dot(s, y) / dot(y, y);
        q.iter_mut().for_each(|x| *x *= gamma);
    }
    for ((s, y), a) in hist.iter().zip(alphas.iter().rev()) {
        let b = dot(y, &q) / dot(y, s);
        q.iter_mut().zip(s).for_each(|(qk, sk)| *qk += (a - b) * sk);
    }
    q.iter_mut().for_each(|x| *x = -*x);
    q
}

/// Minimise `F` of [`TimeObjective`] over `T > T_min` from `times_s`
/// (module docs: L-BFGS in `τ`, `T = T_min + e^τ`). Stops after
/// `opts.max_iterations` iterations, when a step lowers `F` by less than
/// `opts.rel_tol · |F|`, or when `‖∂F/∂τ‖_∞ ≤ 10⁻¹⁰ |F|`.
pub fn minimise(
    obj: &TimeObjective,
    times_s: &[f64],
    opts: &RefineOptions,
) -> Result<MincoOutcome, PlanError> {
    let t_min = opts.t_min_s;
    let n = times_s.len();
    let to_t = |tau: &[f64]| -> Vec<f64> { tau.iter().map(|u| t_min + u.exp()).collect() };
    // start slightly above T_min so that ∂T/∂τ = T − T_min is not zero
    let mut tau: Vec<f64> = times_s
        .iter()
        .map(|t| (t.max(1.1 * t_min) - t_min).ln())
        .collect();
    let mut g_t = vec![0.0; n];
    let mut t = to_t(&tau);
    let mut f = obj.evaluate(&t, &mut g_t)?;
    let mut evaluations = 1;
    let chain = |g_t: &[f64], t: &[f64]| -> Vec<f64> {
        g_t.iter().zip(t).map(|(g, ti)| g * (ti - t_min)).collect()
    };
    let mut g = chain(&g_t, &t);
    let mut hist: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(MEMORY);
    let mut iterations = 0;
    while iterations < opts.max_iterations {
        let gmax = g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        if gmax.is_nan() || gmax <= 1e-10 * f.abs() {
            break;
        }
        iterations += 1;
        let mut d = lbfgs_direction(&g, &hist);
        let mut slope: f64 = d.iter().zip(&g).map(|(a, b)| a * b).sum();
        if slope.is_nan() || slope >= 0.0 {
            hist.clear();
            d = g.iter().map(|x| -x).collect();
            slope = -g.iter().map(|x| x * x).sum::<f64>();
        }
        // at most a factor e² per time and step
        let dmax = d.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut step = if hist.is_empty() { 0.5 / dmax } else { 1.0 };
        step = step.min(2.0 / dmax);
        let mut accepted = None;
        for _ in 0..40 {
            let trial: Vec<f64> = tau.iter().zip(&d).map(|(u, dk)| u + step * dk).collect();
            let tt = to_t(&trial);
            let mut gt = vec![0.0; n];
            evaluations += 1;
            if let Ok(ft) = obj.evaluate(&tt, &mut gt) {
                if ft.is_finite() && ft <= f + 1e-4 * step * slope {
                    accepted = Some((trial, tt, ft, gt));
                    break;
                }
            }
            step *= 0.5;
        }
        let Some((trial, tt, ft, gt)) = accepted else {
            break;
        };
        let g_new = chain(&gt, &tt);
        let s: Vec<f64> = trial.iter().zip(&tau).map(|(a, b)| a - b).collect();
        let y: Vec<f64> = g_new.iter().zip(&g).map(|(a, b)| a - b).collect();
        let sy: f64 = s.iter().zip(&y).map(|(a, b)| a * b).sum();
        if sy > 1e-12 * s.iter().map(|x| x * x).sum::<f64>().sqrt() {
            if hist.len() == MEMORY {
                hist.remove(0);
            }
            hist.push((s, y));
        }
        let rel = (f - ft) / f.abs().max(f64::MIN_POSITIVE);
        (tau, t, f, g) = (trial, tt, ft, g_new);
        if rel < opts.rel_tol {
            break;
        }
    }
    Ok(MincoOutcome {
        times_s: t,
        objective: f,
        iterations,
        evaluations,
    })
}

#[cfg(test)]
mod tests {
    use super::super::baseline::reference_plan;
    use super::super::min_snap::{self, BoundaryConditions, Constraints, EndpointState};
    use super::super::{plan, LimitMode, PlanRequest, SolverChoice, Waypoint};
    use super::*;
    use nalgebra::DMatrix;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A problem with a free waypoint, a yaw, and moving boundaries.
    fn problem(n_seg: usize, seed: u64) -> MinSnapProblem {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let points_m: Vec<[f64; 3]> = (0..=n_seg)
            .map(|_| [0, 1, 2].map(|_| rng.gen_range(-2.0..2.0)))
            .collect();
        let mut fixed = vec![true; n_seg + 1];
        if n_seg > 2 {
            fixed[n_seg / 2] = false;
        }
        let mut yaw_rad = vec![None; n_seg + 1];
        yaw_rad[0] = Some(0.3);
        yaw_rad[n_seg] = Some(-1.0);
        MinSnapProblem {
            points_m,
            fixed,
            yaw_rad,
            boundary: BoundaryConditions {
                start: EndpointState {
                    velocity_m_s: [0.5, -0.2, 0.1],
                    acceleration_m_s2: [0.3, 0.0, -0.4],
                    jerk_m_s3: [0.0, 1.0, 0.0],
                    yaw_rate_rad_s: 0.2,
                },
                end: EndpointState::default(),
            },
            constraints: Constraints::default(),
            samples_per_segment: 12,
            yaw_weight: 0.7,
            solver: SolverChoice::Auto,
        }
    }

    fn times(n_seg: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
        (0..n_seg).map(|_| rng.gen_range(0.5..2.5)).collect()
    }

    #[test]
    fn band_cholesky_solves_like_a_dense_one() {
        let (n, b) = (23, 5);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut dense = DMatrix::<f64>::zeros(n, n);
        let mut band = BandCholesky::zeros(n, b);
        for i in 0..n {
            for j in i.saturating_sub(b)..i {
                let v = rng.gen_range(-1.0..1.0);
                dense[(i, j)] = v;
                dense[(j, i)] = v;
                band.add_lower(i, j, v);
            }
            dense[(i, i)] = 2.0 * b as f64 + 1.0;
            band.add_lower(i, i, 2.0 * b as f64 + 1.0);
        }
        assert!(band.factor());
        let rhs: Vec<f64> = (0..n).map(|k| (k as f64).sin()).collect();
        let mut x = rhs.clone();
        band.solve(&mut x);
        let reference = dense
            .cholesky()
            .unwrap()
            .solve(&nalgebra::DVector::from_vec(rhs));
        for (a, b) in x.iter().zip(reference.iter()) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn objective_is_the_planners_cost_plus_the_time_penalty() {
        for (n_seg, seed) in [(1, 1), (4, 2), (12, 3)] {
            let p = problem(n_seg, seed);
            let t = times(n_seg, seed);
            let k_t = 3.0;
            let obj = TimeObjective::new(&p, &[1.0; 1].repeat(n_seg), k_t);
            let mut g = vec![0.0; n_seg];
            let f = obj.evaluate(&t, &mut g).unwrap();
            let sol = min_snap::solve(&p, &t, 0.0).unwrap();
            let expected = sol.cost.total + k_t * t.iter().sum::<f64>();
            assert!(
                (f - expected).abs() <= 1e-9 * expected.abs(),
                "{n_seg} segments: {f} vs {expected}"
            );
        }
    }

    #[test]
    fn gradient_matches_central_differences() {
        for (n_seg, seed) in [(1, 4), (3, 5), (8, 6)] {
            let p = problem(n_seg, seed);
            let t = times(n_seg, seed);
            let obj = TimeObjective::new(&p, &t, 0.5);
            assert_gradient(&obj, &t, 1e-5, 1e-6);
        }
    }

    /// `∂F/∂T` of `obj` at `t` against central differences of step
    /// `rel_step · T_i`, to `tol · (|g| + 1)`.
    fn assert_gradient(obj: &TimeObjective, t: &[f64], rel_step: f64, tol: f64) {
        let n_seg = t.len();
        let mut g = vec![0.0; n_seg];
        obj.evaluate(t, &mut g).unwrap();
        let mut scratch = vec![0.0; n_seg];
        for i in 0..n_seg {
            let h = rel_step * t[i];
            let mut tp = t.to_vec();
            tp[i] += h;
            let mut tm = t.to_vec();
            tm[i] -= h;
            let fd = (obj.evaluate(&tp, &mut scratch).unwrap()
                - obj.evaluate(&tm, &mut scratch).unwrap())
                / (2.0 * h);
            assert!(
                (fd - g[i]).abs() <= tol * (g[i].abs() + 1.0),
                "{n_seg} segments, T_{i}: analytic {} vs numerical {fd}",
                g[i]
            );
        }
    }

    #[test]
    fn gradient_with_the_limit_penalty_matches_central_differences() {
        use super::super::limit_penalty::LimitPenalty;
        use super::super::time_allocation::DynamicLimits;
        use super::super::ThrustLimit;
        for (n_seg, seed, norm) in [
            (3, 12, super::super::LimitNorm::Euclidean),
            (6, 13, super::super::LimitNorm::PerAxis),
        ] {
            let p = problem(n_seg, seed);
            // short times: every limit is violated somewhere
            let t: Vec<f64> = times(n_seg, seed).iter().map(|x| 0.4 * x).collect();
            let pen = LimitPenalty {
                limits: DynamicLimits {
                    v_max_m_s: Some(1.0),
                    a_max_m_s2: Some(2.0),
                    norm,
                    thrust: Some(ThrustLimit {
                        mass_kg: 0.03,
                        max_thrust_n: 0.4,
                    }),
                },
                samples_per_segment: 12,
                weight: 10.0,
            };
            let obj = TimeObjective::new(&p, &t, 0.5).with_penalty(Some(pen));
            let plain = TimeObjective::new(&p, &t, 0.5);
            let mut scratch = vec![0.0; n_seg];
            let f = obj.evaluate(&t, &mut scratch).unwrap();
            assert!(
                f > plain.evaluate(&t, &mut scratch).unwrap(),
                "penalty active"
            );
            assert_gradient(&obj, &t, 1e-6, 1e-5);
        }
    }

    #[test]
    fn the_optimum_is_stationary() {
        let p = problem(10, 9);
        let t0 = times(10, 9);
        let opts = RefineOptions {
            k_t: 2.0,
            t_min_s: 0.05,
            max_iterations: 500,
            rel_tol: 0.0,
        };
        let obj = TimeObjective::new(&p, &t0, opts.k_t);
        let mut g0 = vec![0.0; 10];
        let f0 = obj.evaluate(&t0, &mut g0).unwrap();
        let out = minimise(&obj, &t0, &opts).unwrap();
        assert!(out.objective < f0);
        let mut g = vec![0.0; 10];
        let f = obj.evaluate(&out.times_s, &mut g).unwrap();
        assert_eq!(f, out.objective);
        for (gi, ti) in g.iter().zip(&out.times_s) {
            // |T ∂F/∂T| small against F (no time is at T_min here)
            assert!(*ti > 2.0 * opts.t_min_s);
            assert!((gi * ti).abs() < 1e-6 * f, "{g:?}");
        }
    }

    /// The scalar case `F(T) = c T⁻⁷ + k T` (one rest-to-rest segment has
    /// `J = c T⁻⁷`): the optimum is `T* = (7c/k)^{1/8}`.
    #[test]
    fn one_segment_reaches_the_closed_form_optimum() {
        let mut p = problem(1, 11);
        p.boundary = BoundaryConditions::default();
        p.yaw_weight = 0.0;
        let obj = TimeObjective::new(&p, &[1.0], 1.0);
        let mut g = [0.0];
        let c = obj.evaluate(&[1.0], &mut g).unwrap() - 1.0;
        let opts = RefineOptions {
            rel_tol: 0.0,
            max_iterations: 200,
            ..Default::default()
        };
        let out = minimise(&obj, &[4.0], &opts).unwrap();
        let t_star = (7.0 * c).powf(0.125);
        assert!(
            (out.times_s[0] - t_star).abs() < 1e-6 * t_star,
            "{:?} vs {t_star}",
            out.times_s
        );
    }

    /// 10-segment requests in the shape `swarm plan` builds (speed and
    /// acceleration limits enforced as constraints, times allocated).
    pub(in super::super) fn ten_segment_requests() -> Vec<PlanRequest> {
        let mut out = Vec::new();
        for seed in 0..3u64 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let waypoints = (0..=10)
                .map(|j| {
                    let a = j as f64 * 0.6;
                    let r = 2.0 + rng.gen_range(-0.5..0.5);
                    let mut w = Waypoint::new([r * a.cos(), r * a.sin(), 1.0 + 0.1 * j as f64]);
                    if j == 0 {
                        w.yaw_rad = Some(0.0);
                    }
                    w
                })
                .collect();
            out.push(PlanRequest {
                waypoints,
                v_max_m_s: Some(2.0),
                a_max_m_s2: Some(3.0),
                refine_times: true,
                ..Default::default()
            });
        }
        out
    }

    /// `new ≤ reference · (1 + 0.1 %)` for the refined objectives of `req`.
    fn no_higher_than_the_reference(k: usize, req: &PlanRequest) -> (f64, f64) {
        let new = plan(req).unwrap().refinement.unwrap();
        let old = reference_plan(req).unwrap().refinement.unwrap();
        assert!(
            new.final_objective <= old.final_objective * 1.001,
            "request {k}: {} (new) vs {} (reference)",
            new.final_objective,
            old.final_objective
        );
        (new.final_objective, old.final_objective)
    }

    /// The benchmark helix (10 segments 0.6 rad apart on a 2 m radius,
    /// 2 m/s and 3 m/s² as constraints, `k_T = 1`): no limit binds at the
    /// optimum of `J + k_T Σ T`, so the refined plan must be that optimum.
    /// Pins a failure where the QP at those times (every bound inactive)
    /// stopped without a solution, the optimum was dropped as infeasible
    /// and the refinement returned four times the reference's `F`.
    #[test]
    fn helix_refinement_reaches_the_unconstrained_optimum() {
        let waypoints: Vec<Waypoint> = (0..=10)
            .map(|j| {
                let a = j as f64 * 0.6;
                let mut w = Waypoint::new([2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.1 * j as f64]);
                if j == 0 {
                    w.yaw_rad = Some(0.0);
                }
                w
            })
            .collect();
        let req = PlanRequest {
            waypoints: waypoints.clone(),
            v_max_m_s: Some(2.0),
            a_max_m_s2: Some(3.0),
            refine_times: true,
            ..Default::default()
        };
        let rep = plan(&req).unwrap().refinement.unwrap();
        let mut yaw_rad = vec![None; 11];
        yaw_rad[0] = Some(0.0);
        let free = MinSnapProblem {
            points_m: waypoints.iter().map(|w| w.p_m).collect(),
            fixed: vec![true; 11],
            yaw_rad,
            boundary: BoundaryConditions::default(),
            constraints: Constraints::default(),
            samples_per_segment: req.samples_per_segment,
            yaw_weight: req.yaw_weight,
            solver: SolverChoice::Auto,
        };
        let obj = TimeObjective::new(&free, &rep.initial_times_s, req.refine.k_t);
        let opts = RefineOptions {
            max_iterations: 500,
            rel_tol: 0.0,
            ..req.refine
        };
        let optimum = minimise(&obj, &rep.initial_times_s, &opts)
            .unwrap()
            .objective;
        assert!(
            rep.final_objective <= optimum * (1.0 + 1e-5),
            "{} vs the unconstrained optimum {optimum}",
            rep.final_objective
        );
        let old = reference_plan(&req).unwrap().refinement.unwrap();
        assert!(rep.final_objective <= old.final_objective * 1.001);
    }

    /// Time-scaling mode (the reference evaluates `J` in closed form, fast
    /// enough for a debug build): the default time weight, and a heavy one
    /// that makes the limits bind.
    #[test]
    fn refined_objective_is_no_higher_than_the_reference_time_scaling() {
        for (k, mut req) in ten_segment_requests().into_iter().enumerate() {
            req.limit_mode = LimitMode::TimeScaling;
            no_higher_than_the_reference(k, &req);
            req.refine.k_t = 200.0;
            no_higher_than_the_reference(k, &req);
        }
    }

    /// Constraint mode (the reference solves a constrained QP per
    /// evaluation, over a thousand per request; with constraint generation
    /// most need no Clarabel solve): the default time weight, and a heavy
    /// one that makes the limits bind.
    #[test]
    fn refined_objective_is_no_higher_than_the_reference_constraints() {
        for (k, mut req) in ten_segment_requests().into_iter().enumerate() {
            let (new, old) = no_higher_than_the_reference(k, &req);
            eprintln!("request {k}, k_T = 1: new {new:.9} reference {old:.9}");
            req.refine.k_t = 200.0;
            let (new, old) = no_higher_than_the_reference(k, &req);
            eprintln!("request {k}, k_T = 200: new {new:.9} reference {old:.9}");
        }
    }
}
