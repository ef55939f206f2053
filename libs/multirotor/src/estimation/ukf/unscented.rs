//! The scaled unscented transform (Julier & Uhlmann 2004) with the weights
//! of Wan & van der Merwe (2000), and the matrix square root that spreads
//! the sigma points.

use nalgebra::SMatrix;

use super::model::{Cov, N};
use super::EstimationError;

/// Number of non-central sigma points.
pub(super) const NSIG: usize = 2 * N;

/// Unscented-transform weights (Wan & van der Merwe 2000).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct UtWeights {
    /// √(n + λ).
    pub(super) scale: f64,
    pub(super) wm0: f64,
    pub(super) wc0: f64,
    /// Weight of each non-central point (mean and covariance).
    pub(super) wi: f64,
}

impl UtWeights {
    pub(super) fn new(alpha: f64, beta: f64, kappa: f64) -> Self {
        let n = N as f64;
        let lambda = alpha * alpha * (n + kappa) - n;
        let wm0 = lambda / (n + lambda);
        Self {
            scale: (n + lambda).sqrt(),
            wm0,
            wc0: wm0 + 1.0 - alpha * alpha + beta,
            wi: 0.5 / (n + lambda),
        }
    }
}

/// Plain Cholesky–Banachiewicz factorisation `A = L Lᵀ` of a symmetric
/// matrix (only the lower triangle of `a` is read); `None` if not positive
/// definite. Written out because, for 16×16, it is several times faster than
/// the generic nalgebra decomposition.
fn cholesky_lower(a: &Cov) -> Option<Cov> {
    let a = a.as_slice();
    let mut l = [0.0f64; N * N];
    for j in 0..N {
        // Column-major: element (r, c) at c * N + r.
        let mut d = a[j * N + j];
        for k in 0..j {
            let ljk = l[k * N + j];
            d -= ljk * ljk;
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return None;
        }
        let djj = d.sqrt();
        l[j * N + j] = djj;
        let inv = 1.0 / djj;
        for i in j + 1..N {
            let mut s = a[j * N + i];
            for k in 0..j {
                s -= l[k * N + i] * l[k * N + j];
            }
            l[j * N + i] = s * inv;
        }
    }
    Some(Cov::from_column_slice(&l))
}

/// `Σⱼ dⱼ dⱼᵀ` over the columns of `dev`, computing one triangle only.
pub(super) fn gram(dev: &SMatrix<f64, N, NSIG>) -> Cov {
    let d = dev.as_slice();
    let mut p = [0.0f64; N * N];
    for c in d.chunks_exact(N) {
        for b in 0..N {
            let cb = c[b];
            let col = &mut p[b * N..(b + 1) * N];
            for a in b..N {
                col[a] += c[a] * cb;
            }
        }
    }
    for b in 0..N {
        for a in b + 1..N {
            p[a * N + b] = p[b * N + a];
        }
    }
    Cov::from_column_slice(&p)
}

/// Lower Cholesky factor of a (symmetrised) covariance, with a little
/// diagonal jitter as a last resort against round-off.
pub(super) fn chol_lower(p: &Cov) -> Result<Cov, EstimationError> {
    let mut m = 0.5 * (p + p.transpose());
    if m.iter().any(|x| !x.is_finite()) {
        return Err(EstimationError::CovarianceNotPd);
    }
    let max_diag = m.diagonal().max().max(1e-300);
    let mut jitter = 1e-14 * max_diag;
    for _ in 0..4 {
        if let Some(l) = cholesky_lower(&m) {
            return Ok(l);
        }
        for i in 0..N {
            m[(i, i)] += jitter;
        }
        jitter *= 100.0;
    }
    Err(EstimationError::CovarianceNotPd)
}
