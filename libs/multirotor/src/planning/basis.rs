//! Polynomial basis helpers shared by the minimum-snap solvers.
//!
//! Every segment `i` is written in its *scaled* local time `s = τ / T_i ∈ [0, 1]`
//! as `p(s) = Σ_k ĉ_k s^k` (lowest order first). With `T̂_i` the
//! (nondimensional) duration, the `q`-th time derivative is
//! `d^q p / dt^q = T̂_i^{-q} Σ_{k≥q} ĉ_k k!/(k−q)! s^{k−q}` and the cost of
//! order `r` is
//!
//! ```text
//! ∫_0^{T_i} (d^r p/dt^r)² dt = T̂_i^{1−2r} ĉᵀ Q_r ĉ,
//! Q_r[j][k] = j!/(j−r)! · k!/(k−r)! / (j + k − 2r + 1)   (j, k ≥ r, else 0)
//! ```
//!
//! (the cost matrix of Mellinger & Kumar 2011, §IV, rewritten for `s ∈ [0, 1]` so that
//! `Q_r` is a constant matrix and the duration only enters as a scalar
//! factor — this keeps the Hessian entries O(1) whatever the durations.)

use nalgebra::DMatrix;

/// Falling factorial `k (k−1) … (k−q+1)` (1 for `q = 0`, 0 for `q > k`).
pub(crate) fn falling(k: usize, q: usize) -> f64 {
    if q > k {
        return 0.0;
    }
    ((k - q + 1)..=k).fold(1.0, |acc, m| acc * m as f64)
}

/// Row of the `q`-th derivative with respect to `s` at `s`, for `nc`
/// coefficients: `row[k] = k!/(k−q)! s^{k−q}`.
pub(crate) fn deriv_row(nc: usize, q: usize, s: f64, row: &mut [f64]) {
    for (k, r) in row.iter_mut().enumerate().take(nc) {
        *r = if k < q {
            0.0
        } else {
            falling(k, q) * s.powi((k - q) as i32)
        };
    }
}

/// Cost matrix `Q_r` on `[0, 1]` for `nc` coefficients (see module docs).
pub(crate) fn cost_matrix(nc: usize, r: usize) -> DMatrix<f64> {
    DMatrix::from_fn(nc, nc, |j, k| {
        if j < r || k < r {
            0.0
        } else {
            falling(j, r) * falling(k, r) / (j + k + 1 - 2 * r) as f64
        }
    })
}

/// Hermite map `A₀` for `2r` coefficients: rows are the derivatives
/// `0..r` (w.r.t. `s`) at `s = 0`, then at `s = 1`, so that
/// `[d⁰(0), …, d^{r−1}(0), d⁰(1), …, d^{r−1}(1)] = A₀ ĉ`.
pub(crate) fn hermite_map(r: usize) -> DMatrix<f64> {
    let nc = 2 * r;
    let mut a = DMatrix::zeros(nc, nc);
    let mut row = vec![0.0; nc];
    for q in 0..r {
        deriv_row(nc, q, 0.0, &mut row);
        for k in 0..nc {
            a[(q, k)] = row[k];
        }
        deriv_row(nc, q, 1.0, &mut row);
        for k in 0..nc {
            a[(r + q, k)] = row[k];
        }
    }
    a
}

/// Precomputed per-order data: `Q_r`, `A₀⁻¹` and the endpoint-derivative
/// cost `W = A₀⁻ᵀ Q_r A₀⁻¹` used by the closed-form solver.
#[derive(Debug, Clone)]
pub(crate) struct OrderData {
    /// Cost order `r` (4 = snap, 2 = angular acceleration of yaw).
    pub r: usize,
    /// Number of coefficients `2r` (degree `2r − 1`).
    pub nc: usize,
    pub q: DMatrix<f64>,
    pub a0_inv: DMatrix<f64>,
    pub w: DMatrix<f64>,
}

impl OrderData {
    pub fn new(r: usize) -> Self {
        let nc = 2 * r;
        let q = cost_matrix(nc, r);
        let a0_inv = hermite_map(r)
            .try_inverse()
            .expect("the Hermite map of degree 2r-1 is always invertible");
        let w = a0_inv.transpose() * &q * &a0_inv;
        Self {
            r,
            nc,
            q,
            a0_inv,
            w,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cost_matrix_integrates_snap_squared() {
        // p(s) = s^7 → p'''' = 840 s³ → ∫ (840 s³)² = 840²/7
        let q = cost_matrix(8, 4);
        assert!((q[(7, 7)] - 840.0f64.powi(2) / 7.0).abs() < 1e-9);
        // p = s^4 → 24, ∫ 24 · 840 s³ = 24·840/4
        assert!((q[(4, 7)] - 24.0 * 840.0 / 4.0).abs() < 1e-9);
        assert_eq!(q[(3, 7)], 0.0);
    }

    #[test]
    fn hermite_inverse_reproduces_endpoint_derivatives() {
        let d = OrderData::new(4);
        let ends = nalgebra::DVector::from_vec(vec![1.0, -2.0, 0.5, 3.0, -1.0, 0.0, 2.0, 1.0]);
        let c = &d.a0_inv * &ends;
        let back = hermite_map(4) * c;
        let err = (back - ends).norm();
        assert!(err < 1e-10, "{err}");
    }
}
