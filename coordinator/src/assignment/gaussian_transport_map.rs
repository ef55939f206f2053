//! The optimal transport map between Gaussians (Knott & Smith 1984, "On
//! the optimal mapping of distributions", J. Optim. Theory Appl. 43;
//! Olkin & Pukelsheim 1982; Dowson & Landau 1982): for clouds with means
//! `m_s, m_g` and covariances `Σ_s, Σ_g`,
//!
//! ```text
//! T(x) = m_g + A (x - m_s),   A = Σ_s^{-1/2} (Σ_s^{1/2} Σ_g Σ_s^{1/2})^{1/2} Σ_s^{-1/2},
//! ```
//!
//! symmetric positive definite, the Brenier map (gradient of a convex
//! function, Brenier 1991) of the two Gaussians with those moments.
//!
//! # Use: an equivalent, easier square assignment
//!
//! For `M = N` every goal is used, so `Σ_i |s_i - g_φ(i)|² = Σ|s|² + Σ|g|² −
//! 2 Σ_i s_i·g_φ(i)` and only the cross term depends on `φ`. For any
//! invertible symmetric `B`, `(B s)·(B⁻¹ g) = s·g`, and translating either
//! cloud adds a constant: the problem on `s'_i = B (s_i - m_s)`,
//! `g'_j = B⁻¹ (g_j - m_g)` has **the same optimal assignments**, and its
//! costs are `c'_ij = c_ij + α_i + β_j` (so reduced costs, and with them the
//! dual certificate, carry over with duals shifted by `α`, `β`). With
//! `B = A^{1/2}` a formation change `g = A s + t` (any stretch or shrink
//! along rotated axes, with a translation) becomes `g' = s'`: the goals
//! are the starts, every robot's optimal goal is its nearest one, and the sparse
//! nearest-candidate solver needs no long-range dual adjustment. Other
//! clouds get the best such affine alignment their first two moments give.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Largest ratio of the extreme eigenvalues of `A` kept (beyond it, the
/// smaller ones are raised): keeps `A^{±1/2}` well conditioned on flat or
/// degenerate clouds.
pub const MAX_CONDITION: f64 = 1e6;

fn mean(p: &[[f64; 3]]) -> Vector3<f64> {
    let mut c = Vector3::zeros();
    for q in p {
        c += Vector3::new(q[0], q[1], q[2]);
    }
    c / p.len().max(1) as f64
}

fn covariance(p: &[[f64; 3]], m: &Vector3<f64>) -> Matrix3<f64> {
    let mut c = Matrix3::zeros();
    for q in p {
        let d = Vector3::new(q[0], q[1], q[2]) - m;
        c += d * d.transpose();
    }
    c / p.len().max(1) as f64
}

/// `f(S)` for symmetric `S` through its eigen-decomposition, eigenvalues
/// first clamped to `[λ_max / MAX_CONDITION, λ_max]`; `None` if `S` has no
/// positive eigenvalue or is not finite.
fn sym_fn(s: &Matrix3<f64>, f: impl Fn(f64) -> f64) -> Option<Matrix3<f64>> {
    if !s.iter().all(|x| x.is_finite()) {
        return None;
    }
    let e = SymmetricEigen::new(*s);
    let top = e.eigenvalues.max();
    if !(top > 0.0 && top.is_finite()) {
        return None;
    }
    let d = e.eigenvalues.map(|l| f(l.clamp(top / MAX_CONDITION, top)));
    Some(e.eigenvectors * Matrix3::from_diagonal(&d) * e.eigenvectors.transpose())
}

/// The linear part `A` of the Gaussian optimal transport map from the
/// moments of `starts` to those of `goals` (symmetric positive definite);
/// the identity when a cloud is degenerate (fewer than two distinct
/// points, non-finite moments).
pub fn linear_part(starts: &[[f64; 3]], goals: &[[f64; 3]]) -> Matrix3<f64> {
    let cs = covariance(starts, &mean(starts));
    let cg = covariance(goals, &mean(goals));
    let compute = || -> Option<Matrix3<f64>> {
        let s_half = sym_fn(&cs, f64::sqrt)?;
        let s_inv_half = sym_fn(&cs, |l| 1.0 / l.sqrt())?;
        let middle = sym_fn(&(s_half * cg * s_half), f64::sqrt)?;
        let a = s_inv_half * middle * s_inv_half;
        // Symmetrise against rounding.
        Some(0.5 * (a + a.transpose()))
    };
    compute()
        .filter(|a| a.iter().all(|x| x.is_finite()))
        .unwrap_or_else(Matrix3::identity)
}

/// The aligned clouds `s'_i = A^{1/2} (s_i - m_s)` and
/// `g'_j = A^{-1/2} (g_j - m_g)` with `A` = [`linear_part`]; see the module
/// documentation for why the square assignment problem on them has the
/// same optimal assignments.
pub fn align(starts: &[[f64; 3]], goals: &[[f64; 3]]) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let a = linear_part(starts, goals);
    let half = sym_fn(&a, f64::sqrt).unwrap_or_else(Matrix3::identity);
    let inv_half = sym_fn(&a, |l| 1.0 / l.sqrt()).unwrap_or_else(Matrix3::identity);
    let apply = |p: &[[f64; 3]], b: &Matrix3<f64>| -> Vec<[f64; 3]> {
        let m = mean(p);
        p.iter()
            .map(|q| {
                let x = b * (Vector3::new(q[0], q[1], q[2]) - m);
                [x[0], x[1], x[2]]
            })
            .collect()
    };
    (apply(starts, &half), apply(goals, &inv_half))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize) -> Vec<[f64; 3]> {
        // A deterministic, irregular 3-D cloud.
        (0..n)
            .map(|k| {
                let t = k as f64;
                [
                    (t * 0.618_033_988_7).fract() * 10.0,
                    (t * 0.414_213_562_3).fract() * 4.0,
                    (t * 0.732_050_807_5).fract() * 7.0,
                ]
            })
            .collect()
    }

    #[test]
    fn recovers_a_symmetric_positive_definite_map_and_aligns_exactly() {
        let s = cloud(500);
        let a = Matrix3::new(1.4, 0.2, -0.1, 0.2, 0.7, 0.05, -0.1, 0.05, 1.1);
        let g: Vec<[f64; 3]> = s
            .iter()
            .map(|p| {
                let x = a * Vector3::new(p[0], p[1], p[2]) + Vector3::new(30.0, -4.0, 2.0);
                [x[0], x[1], x[2]]
            })
            .collect();
        let got = linear_part(&s, &g);
        assert!((got - a).norm() < 1e-9 * a.norm(), "{got} vs {a}");
        let (s2, g2) = align(&s, &g);
        for (p, q) in s2.iter().zip(&g2) {
            for k in 0..3 {
                assert!((p[k] - q[k]).abs() < 1e-9, "{p:?} vs {q:?}");
            }
        }
    }

    #[test]
    fn alignment_keeps_cross_terms() {
        // s'·g' = s·g up to the translations: the assignment objective
        // differs by a constant.
        let s = cloud(50);
        let g: Vec<[f64; 3]> = cloud(80)[30..]
            .iter()
            .map(|p| [p[1] * 3.0, p[0], p[2] * 0.2])
            .collect();
        let (s2, g2) = align(&s, &g);
        let ms = mean(&s);
        let mg = mean(&g);
        for i in [0, 7, 49] {
            for j in [0, 13, 49] {
                let a = Vector3::new(s[i][0], s[i][1], s[i][2]) - ms;
                let b = Vector3::new(g[j][0], g[j][1], g[j][2]) - mg;
                let lhs = s2[i][0] * g2[j][0] + s2[i][1] * g2[j][1] + s2[i][2] * g2[j][2];
                assert!((lhs - a.dot(&b)).abs() < 1e-9 * (1.0 + a.norm() * b.norm()));
            }
        }
    }

    #[test]
    fn degenerate_clouds_give_a_usable_map() {
        let flat: Vec<[f64; 3]> = cloud(40).iter().map(|p| [p[0], p[1], 0.0]).collect();
        let a = linear_part(&flat, &flat);
        assert!(a.iter().all(|x| x.is_finite()));
        let one = vec![[1.0, 2.0, 3.0]; 5];
        assert_eq!(linear_part(&one, &one), Matrix3::identity());
        let (s2, g2) = align(&one, &one);
        assert!(s2.iter().chain(&g2).all(|p| p == &[0.0; 3]));
    }
}
