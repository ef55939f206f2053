//! Segment-time allocation for minimum-snap trajectories.
//!
//! 1. **Initial times** ([`trapezoidal_time`], [`initial_times`]): each
//!    segment gets the duration of a rest-to-rest trapezoidal velocity
//!    profile over its straight-line length with `v_max`, `a_max`
//!    (a triangle when the segment is too short to reach `v_max`), at
//!    least `T_min`.
//! 2. **Uniform scaling to the limits** ([`required_time_scale`]): scaling
//!    every duration by `α` maps a rest-to-rest solution `p(t)` to
//!    `p(t/α)`, so velocities scale by `1/α` and accelerations by `1/α²`.
//!    From the sampled peaks of the unconstrained solution, `α` is chosen
//!    so the tightest of the speed, acceleration and thrust limits is met
//!    exactly at the samples (for thrust, `‖β a + g e_z‖ ≤ T_max/m` with
//!    `β = 1/α²` is an interval `[0, β*]` per sample, solved in closed
//!    form). With non-zero boundary derivatives the scaling is not exact
//!    and is iterated.
//! 3. **Refinement** ([`super::minco`]): minimise
//!    `F(T) = J(T) + k_T Σ T_i` (`J` the minimum-snap cost for durations
//!    `T`) with the cost and its gradient in closed form from one banded
//!    solve, `O(M)` per evaluation, by L-BFGS; the QP then enforces the
//!    inequality constraints at the chosen times ([`super::request`]). The
//!    numerical-gradient method it replaced is [`super::baseline`].

use super::min_snap::{LimitNorm, ThrustLimit};
use serde::{Deserialize, Serialize};
use swarm_core::G;
use swarm_proto::trajectory::Trajectory;

/// Duration of a rest-to-rest trapezoidal (or triangular) velocity profile
/// covering `distance_m` with `v_max_m_s`, `a_max_m_s2`, s.
pub fn trapezoidal_time(distance_m: f64, v_max_m_s: f64, a_max_m_s2: f64) -> f64 {
    let d = distance_m.abs();
    if d * a_max_m_s2 >= v_max_m_s * v_max_m_s {
        d / v_max_m_s + v_max_m_s / a_max_m_s2
    } else {
        2.0 * (d / a_max_m_s2).sqrt()
    }
}

/// Initial segment times: trapezoidal profile over each straight segment,
/// at least `t_min_s`.
pub fn initial_times(
    points_m: &[[f64; 3]],
    v_max_m_s: f64,
    a_max_m_s2: f64,
    t_min_s: f64,
) -> Vec<f64> {
    points_m
        .windows(2)
        .map(|w| {
            let d = (0..3)
                .map(|a| (w[1][a] - w[0][a]).powi(2))
                .sum::<f64>()
                .sqrt();
            trapezoidal_time(d, v_max_m_s, a_max_m_s2).max(t_min_s)
        })
        .collect()
}

/// The dynamic limits time allocation respects.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DynamicLimits {
    pub v_max_m_s: Option<f64>,
    pub a_max_m_s2: Option<f64>,
    pub norm: LimitNorm,
    pub thrust: Option<ThrustLimit>,
}

/// Points `(t, v, a)` of `traj` at `s = j/K`, `j = 0..=K`, of every segment
/// (the sample points of the QP constraints).
fn samples(traj: &Trajectory, k: usize) -> impl Iterator<Item = ([f64; 3], [f64; 3])> + '_ {
    let k = k.max(1);
    traj.segments.iter().flat_map(move |seg| {
        (0..=k).map(move |j| {
            let f = seg.eval_local(seg.duration_s * j as f64 / k as f64);
            (f.v.into(), f.a.into())
        })
    })
}

/// `|v|` in the limit's norm (Euclidean or largest component).
pub(super) fn norm_of(v: [f64; 3], norm: LimitNorm) -> f64 {
    match norm {
        LimitNorm::Euclidean => (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
        LimitNorm::PerAxis => v[0].abs().max(v[1].abs()).max(v[2].abs()),
    }
}

/// Specific thrust `‖a + g e_z‖` needed for the acceleration `a`, m/s².
pub(super) fn specific_thrust(a: [f64; 3]) -> f64 {
    (a[0] * a[0] + a[1] * a[1] + (a[2] + G).powi(2)).sqrt()
}

/// Uniform time scale `α` that makes the sampled peaks of `traj` meet
/// `limits` exactly (`α > 1`: slow down; `α < 1`: there is slack). Exact
/// for rest-to-rest boundary conditions. Returns 1 without limits.
pub fn required_time_scale(
    traj: &Trajectory,
    limits: &DynamicLimits,
    samples_per_segment: usize,
) -> f64 {
    let mut alpha: f64 = 0.0;
    let mut any = false;
    let r_thrust = limits.thrust.map(|t| t.max_specific_thrust());
    for (v, a) in samples(traj, samples_per_segment) {
        if let Some(vm) = limits.v_max_m_s {
            any = true;
            alpha = alpha.max(norm_of(v, limits.norm) / vm);
        }
        if let Some(am) = limits.a_max_m_s2 {
            any = true;
            alpha = alpha.max((norm_of(a, limits.norm) / am).sqrt());
        }
        if let Some(r) = r_thrust {
            any = true;
            // ‖β a + g e_z‖² = R²  →  β²|a|² + 2β g a_z + g² − R² = 0, positive root.
            let aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
            if aa > 0.0 {
                let bz = G * a[2];
                let disc = bz * bz - aa * (G * G - r * r);
                let beta = (-bz + disc.max(0.0).sqrt()) / aa;
                if beta > 0.0 {
                    alpha = alpha.max((1.0 / beta).sqrt());
                }
            }
        }
    }
    if any && alpha > 0.0 {
        alpha
    } else {
        1.0
    }
}

/// `true` when every sample point of `traj` respects `limits` within the
/// relative tolerance `rel_tol`.
pub fn within_limits(
    traj: &Trajectory,
    limits: &DynamicLimits,
    samples_per_segment: usize,
    rel_tol: f64,
) -> bool {
    let r_thrust = limits.thrust.map(|t| t.max_specific_thrust());
    samples(traj, samples_per_segment).all(|(v, a)| {
        let v_ok = limits
            .v_max_m_s
            .is_none_or(|vm| norm_of(v, limits.norm) <= vm * (1.0 + rel_tol));
        let a_ok = limits
            .a_max_m_s2
            .is_none_or(|am| norm_of(a, limits.norm) <= am * (1.0 + rel_tol));
        let t_ok = r_thrust.is_none_or(|r| {
            let n = specific_thrust(a);
            n <= r * (1.0 + rel_tol)
        });
        v_ok && a_ok && t_ok
    })
}

/// Options of the segment-time refinement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RefineOptions {
    /// `k_T`, weight of the total time, in cost units per second
    /// (m²/s⁸ for the snap cost).
    pub k_t: f64,
    /// Lower bound on every segment time, s.
    pub t_min_s: f64,
    /// Largest number of iterations (quasi-Newton steps of
    /// [`super::minco`]; gradient steps of [`super::baseline`]).
    pub max_iterations: usize,
    /// Stop when an accepted step lowers `F` by less than this fraction.
    pub rel_tol: f64,
}

impl Default for RefineOptions {
    fn default() -> Self {
        Self {
            k_t: 1.0,
            t_min_s: 0.05,
            max_iterations: 50,
            rel_tol: 1e-6,
        }
    }
}

/// What the refinement did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefineReport {
    /// `J + k_T Σ T` at the initial times.
    pub initial_objective: f64,
    /// `J + k_T Σ T` at the final times.
    pub final_objective: f64,
    pub initial_times_s: Vec<f64>,
    pub iterations: usize,
    /// Number of evaluations of `J(T)` (QP solves).
    pub evaluations: usize,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_and_triangle() {
        // long: 10 m at 2 m/s, 1 m/s² → 10/2 + 2/1 = 7 s
        assert!((trapezoidal_time(10.0, 2.0, 1.0) - 7.0).abs() < 1e-12);
        // short: 1 m → 2 sqrt(1) = 2 s (peak speed 1 < 2)
        assert!((trapezoidal_time(1.0, 2.0, 1.0) - 2.0).abs() < 1e-12);
        // continuous at the switch d = v²/a = 4 m: 4/2 + 2 = 4 = 2 sqrt(4)
        assert!((trapezoidal_time(4.0, 2.0, 1.0) - 4.0).abs() < 1e-12);
        let t = initial_times(&[[0.0; 3], [0.0; 3], [3.0, 4.0, 0.0]], 2.0, 1.0, 0.2);
        assert_eq!(t[0], 0.2);
        assert!((t[1] - 4.5).abs() < 1e-12);
    }
}
