//! LP-duality optimality certificate of a rectangular assignment over ALL
//! `N x M` pairs.
//!
//! # The rectangular LP and its dual
//!
//! With `N <= M`, the assignment LP is
//!
//! ```text
//! min  Σ_ij c_ij x_ij   s.t.  Σ_j x_ij = 1 (each robot i),
//!                             Σ_i x_ij <= 1 (each goal j),  x >= 0,
//! ```
//!
//! and its dual (one free `u_i` per equality, one `v_j <= 0` per `<=` row)
//!
//! ```text
//! max  Σ_i u_i + Σ_j v_j   s.t.  u_i + v_j <= c_ij,  v_j <= 0.
//! ```
//!
//! An assignment `φ` is optimal iff some dual-feasible `(u, v)` satisfies
//! complementary slackness: reduced costs `c_ij - u_i - v_j >= 0` on all
//! pairs, `= 0` on assigned pairs, `v_j <= 0` on all goals, and `v_j = 0`
//! on every *unassigned* goal (its `<=` constraint is slack). A positive
//! `v_j` would be wrong in sign; a negative `v_j` on an unassigned goal means
//! robots "pay" for a goal nobody takes, and the bound is not tight.
//!
//! # What is checked
//!
//! Writing prices `p_j = max(-v_j, 0) >= 0` (the solver's `v` clamped to the
//! feasible sign; for square problems, `M = N`, `v` is first shifted by its
//! maximum, which changes neither reduced costs nor the dual objective
//! because every goal is then assigned), the best dual-feasible `u` for these prices is
//! `u_i = min_j (c_ij + p_j)`, computed over **all** goals with a k-d tree
//! pruned by subtree minimum price. Weak duality then gives the lower bound
//! `D = Σ_i u_i - Σ_j p_j <= OPT <= P = Σ_i c_iφ(i)`, with `P - D` the
//! optimality gap. The certificate holds when no goal beats the assigned one
//! by more than the edge tolerance (pairs that do are *violators*, returned
//! so that the caller adds them to the candidate set) and `P - D` is within
//! the gap tolerance ([`CertificateRound::certified`]).

use super::kd_tree::{squared_distance, KdTree};

/// Outcome of one certification pass.
#[derive(Debug, Clone, PartialEq)]
pub struct CertificateRound {
    /// For each row with violators: the row and its most violating
    /// candidates `(column, cost)`.
    pub violators: Vec<(usize, Vec<(u32, f64)>)>,
    /// Primal cost `P`, m².
    pub primal: f64,
    /// Dual lower bound `D`, m².
    pub lower_bound: f64,
    /// Largest `(c_iφ + p_φ) - min_j (c_ij + p_j)` over rows, m² (0 when
    /// every robot's assigned goal is its best priced goal).
    pub max_violation: f64,
    /// `Σ_i (t_i + V)`, m² (scale of the sums, for the gap tolerance).
    pub sum_t: f64,
}

/// Relative tolerance on the optimality gap.
pub const GAP_RELATIVE_EPS: f64 = 1e-9;

/// Relative tolerance of the violation test: goal `j` beats robot `i`'s
/// assigned goal when `c_ij + p_j < t_i - EDGE_RELATIVE_EPS · (t_i + V)`,
/// with `t_i = c_iφ(i) + p_φ(i) >= 0` and `V = max_j |v_j|`. The tolerance
/// is on the scale of the numbers compared (the row's own value and the
/// duals, whose rounding it covers), not of the instance's diameter, so
/// tiny costs in a large instance are still resolved.
pub const EDGE_RELATIVE_EPS: f64 = 1e-12;

impl CertificateRound {
    /// Optimality gap `P - D`, m².
    pub fn gap(&self) -> f64 {
        self.primal - self.lower_bound
    }

    /// The certificate holds: no violator, and
    /// `P - D <= GAP_RELATIVE_EPS · P + EDGE_RELATIVE_EPS · Σ_i (t_i + V)`
    /// (the second term covers rounding in the sums).
    pub fn certified(&self) -> bool {
        self.violators.is_empty()
            && self.gap() <= GAP_RELATIVE_EPS * self.primal + EDGE_RELATIVE_EPS * self.sum_t
    }
}

/// Checks assignment `goal_of` (column of each row) with column duals `v`
/// against all goals of `tree` (built on the goals). Keeps at most
/// `max_per_row` (at least 1) violators per row, the most violating first.
pub fn certify(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    tree: &mut KdTree,
    goal_of: &[usize],
    v: &[f64],
    max_per_row: usize,
) -> CertificateRound {
    // Square problems (M = N): every column is full, so the column
    // constraints may be read as equalities and `v` shifted by a constant;
    // shift so that max v = 0.
    let shift = if goals.len() == starts.len() {
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    } else {
        0.0
    };
    let shift = if shift.is_finite() { shift } else { 0.0 };
    let prices: Vec<f64> = v.iter().map(|&vj| (shift - vj).max(0.0)).collect();
    let v_scale = v.iter().fold(0.0f64, |a, &x| a.max(x.abs()));
    tree.set_weights(&prices);
    let mut violators = Vec::new();
    let mut primal = 0.0;
    let mut sum_u = 0.0;
    let mut max_violation: f64 = 0.0;
    let mut sum_t = 0.0;
    let mut found = Vec::new();
    for (i, s) in starts.iter().enumerate() {
        let phi = goal_of[i];
        let c = squared_distance(s, &goals[phi]);
        primal += c;
        let t = c + prices[phi];
        let tol = EDGE_RELATIVE_EPS * (t + v_scale);
        sum_t += t + v_scale;
        found.clear();
        // The smallest values below t, smallest first (the assigned goal
        // itself has value t and is never among them).
        tree.weighted_k_nearest_below(s, max_per_row.max(1), t, &mut found);
        let best = found.first().map_or(t, |&(_, val)| val.min(t));
        sum_u += best;
        max_violation = max_violation.max(t - best);
        found.retain(|&(j, val)| j as usize != phi && val < t - tol);
        if !found.is_empty() {
            let edges = found
                .iter()
                .map(|&(j, _)| (j, squared_distance(s, &goals[j as usize])))
                .collect();
            violators.push((i, edges));
        }
    }
    let sum_p: f64 = prices.iter().sum();
    CertificateRound {
        violators,
        primal,
        lower_bound: sum_u - sum_p,
        max_violation,
        sum_t,
    }
}
