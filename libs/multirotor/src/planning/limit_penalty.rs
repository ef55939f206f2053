//! A smooth penalty on the sampled speed, acceleration and thrust limits,
//! as a function of the node derivatives and the segment times, for the
//! time refinement of [`super::minco`].
//!
//! At the sample points `s_j = j/K` of every segment (those of
//! [`super::time_allocation::within_limits`]) the `q`-th nondimensional
//! derivative of an axis is (see [`super::basis`])
//!
//! ```text
//! p̂^(q)(s) = Σ_m G_q(s)_m T̂^{(m mod r) − q} z_m,   G_q(s) = row_q(s) · A₀⁻¹      (1)
//! ```
//!
//! (`z` the segment's `2r` node derivatives), linear in `z` and a power of
//! `T̂` per term, so its partials in `z` and `T̂` are explicit. Each limit
//! gives a violation `g = ‖x‖²/x_max² − 1` (speed, acceleration, and
//! `‖a + g e_z‖²/(T_max/m)² − 1` for the thrust; per component with
//! [`LimitNorm::PerAxis`]), and the penalty is
//!
//! ```text
//! P = ρ Σ_samples max(0, g)³                                            (2)
//! ```
//!
//! the cubic penalty of GCOPTER (Wang, Gao et al., T-RO 2022, §VI-B, Eq. (71)),
//! twice continuously differentiable. [`super::minco`] carries `∂P/∂z`
//! back to the times through the adjoint of its banded solve.

use super::basis::{deriv_row, OrderData};
use super::min_snap::{LimitNorm, Scaling};
use super::time_allocation::DynamicLimits;
use swarm_core::G;

/// `ρ Σ max(0, g)³` over the sampled limits (module docs).
#[derive(Debug, Clone)]
pub struct LimitPenalty {
    pub limits: DynamicLimits,
    /// Sample points per segment `K` (the ends included).
    pub samples_per_segment: usize,
    /// `ρ`, in the units of the objective.
    pub weight: f64,
}

/// One penalised quantity at one sample: its nondimensional vector and the
/// factor turning it into physical units.
struct Term {
    q: usize,
    /// `x = unit · x̂`.
    unit: f64,
    bound: f64,
    /// Added to the z component before the norm (gravity, for the thrust).
    lift: f64,
}

impl LimitPenalty {
    fn terms(&self, sc: &Scaling) -> Vec<Term> {
        let (l, t) = (sc.l_ref, sc.t_ref);
        let mut out = Vec::new();
        if let Some(v) = self.limits.v_max_m_s {
            out.push(Term {
                q: 1,
                unit: l / t,
                bound: v,
                lift: 0.0,
            });
        }
        if let Some(a) = self.limits.a_max_m_s2 {
            out.push(Term {
                q: 2,
                unit: l / (t * t),
                bound: a,
                lift: 0.0,
            });
        }
        if let Some(th) = self.limits.thrust {
            out.push(Term {
                q: 2,
                unit: l / (t * t),
                bound: th.max_specific_thrust(),
                lift: G,
            });
        }
        out
    }

    /// `P` of (2) for the node derivatives `z[axis]` at the nondimensional
    /// times `th`; adds `∂P/∂T̂_i` (at fixed `z`) to `grad_th` and returns
    /// `∂P/∂z` per axis.
    pub(super) fn value(
        &self,
        od: &OrderData,
        sc: &Scaling,
        th: &[f64],
        z: &[Vec<f64>],
        grad_th: &mut [f64],
    ) -> (f64, Vec<Vec<f64>>) {
        let (r, nc) = (od.r, od.nc);
        let k = self.samples_per_segment.max(1);
        let terms = self.terms(sc);
        let per_axis = self.limits.norm == LimitNorm::PerAxis;
        // G_q(s_j) of (1) for q = 1, 2
        let mut row = vec![0.0; nc];
        let basis: Vec<[Vec<f64>; 2]> = (0..=k)
            .map(|j| {
                [1, 2].map(|q| {
                    deriv_row(nc, q, j as f64 / k as f64, &mut row);
                    (0..nc)
                        .map(|m| (q..nc).map(|c| row[c] * od.a0_inv[(c, m)]).sum())
                        .collect()
                })
            })
            .collect();
        let mut p = 0.0;
        let mut dz: Vec<Vec<f64>> = z.iter().map(|zz| vec![0.0; zz.len()]).collect();
        let per_axis_groups = [0..1, 1..2, 2..3];
        let all_axes = std::slice::from_ref(&(0..3));
        // T̂^{(m mod r) − q} and its derivative in T̂, per q = 1, 2
        let mut pw = [vec![0.0; nc], vec![0.0; nc]];
        let mut dpw = [vec![0.0; nc], vec![0.0; nc]];
        for (i, &t) in th.iter().enumerate() {
            for q in 1..=2 {
                for m in 0..nc {
                    let e = (m % r) as i32 - q as i32;
                    pw[q - 1][m] = t.powi(e);
                    dpw[q - 1][m] = e as f64 * t.powi(e - 1);
                }
            }
            for gq in &basis {
                for term in &terms {
                    let g = &gq[term.q - 1];
                    let (pw, dpw) = (&pw[term.q - 1], &dpw[term.q - 1]);
                    // x̂_a and ∂x̂_a/∂T̂
                    let mut x = [0.0; 3];
                    let mut dx_dt = [0.0; 3];
                    for a in 0..3 {
                        let za = &z[a][i * r..i * r + nc];
                        for m in 0..nc {
                            x[a] += g[m] * pw[m] * za[m];
                            dx_dt[a] += g[m] * dpw[m] * za[m];
                        }
                    }
                    // physical vector (with the lift on z) and ∂g/∂x̂_a
                    let phys =
                        [0, 1, 2].map(|a| term.unit * x[a] + if a == 2 { term.lift } else { 0.0 });
                    let b2 = term.bound * term.bound;
                    let groups: &[std::ops::Range<usize>] = if per_axis && term.lift == 0.0 {
                        &per_axis_groups
                    } else {
                        all_axes
                    };
                    for axes in groups {
                        let viol = axes.clone().map(|a| phys[a] * phys[a]).sum::<f64>() / b2 - 1.0;
                        if viol <= 0.0 {
                            continue;
                        }
                        p += self.weight * viol.powi(3);
                        let d_viol = 3.0 * self.weight * viol * viol;
                        for a in axes.clone() {
                            // ∂g/∂x̂_a = 2 phys_a unit / b²
                            let c = d_viol * 2.0 * phys[a] * term.unit / b2;
                            grad_th[i] += c * dx_dt[a];
                            for m in 0..nc {
                                dz[a][i * r + m] += c * g[m] * pw[m];
                            }
                        }
                    }
                }
            }
        }
        (p, dz)
    }
}
