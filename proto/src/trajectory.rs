//! The trajectory type used across the swarm: piecewise polynomials in the
//! flat outputs `x, y, z, ψ` (Mellinger & Kumar 2011), one set of monomial
//! coefficients per segment in the segment's local time `τ ∈ [0, T_i]`:
//! `x(τ) = Σ_k c_k τ^k`. Evaluation returns derivatives up to snap
//! (position) and up to the second derivative (yaw), which is what
//! differential flatness needs for attitude, body rates and angular
//! acceleration.
//!
//! Before `t0` the trajectory holds its first point, after the last segment
//! its last point, with zero derivatives.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Largest polynomial degree accepted (coefficient vectors up to 12 long).
pub const MAX_COEFFS: usize = 12;
/// Largest number of segments accepted from the wire.
pub const MAX_SEGMENTS: usize = 10_000;

/// One polynomial segment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Segment {
    /// Segment duration, s (> 0).
    pub duration_s: f64,
    /// Monomial coefficients of x, y, z (m) and yaw (rad) in local time, lowest order first.
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    pub yaw: Vec<f64>,
}

/// A piecewise-polynomial trajectory starting at simulation time `t0_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trajectory {
    pub t0_s: f64,
    pub segments: Vec<Segment>,
}

/// Flat outputs and their derivatives at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FlatOutputs {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    pub j: Vector3<f64>,
    pub s: Vector3<f64>,
    pub yaw: f64,
    pub yaw_rate: f64,
    pub yaw_acc: f64,
}

impl FlatOutputs {
    /// A point at rest.
    pub fn hold(p: Vector3<f64>, yaw: f64) -> Self {
        Self {
            p,
            yaw,
            ..Default::default()
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrajectoryError {
    #[error("trajectory has no segments")]
    Empty,
    #[error("too many segments ({0} > {MAX_SEGMENTS})")]
    TooManySegments(usize),
    #[error("segment {0}: duration must be finite and > 0")]
    BadDuration(usize),
    #[error("segment {0}: coefficient vectors must have 1..={MAX_COEFFS} finite entries")]
    BadCoefficients(usize),
    #[error("t0_s must be finite")]
    BadStart,
}

/// Value and the first `N-1` derivatives of `Σ c_k τ^k` at `τ`.
fn poly_derivs<const N: usize>(c: &[f64], tau: f64) -> [f64; N] {
    let mut out = [0.0; N];
    for (d, o) in out.iter_mut().enumerate() {
        // d-th derivative: Σ_{k≥d} c_k k!/(k-d)! τ^{k-d}, evaluated by Horner.
        let mut acc = 0.0;
        for k in (d..c.len()).rev() {
            let mut falling = 1.0;
            for m in 0..d {
                falling *= (k - m) as f64;
            }
            acc = acc * tau + c[k] * falling;
        }
        *o = acc;
    }
    out
}

impl Segment {
    fn check(&self, i: usize) -> Result<(), TrajectoryError> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(TrajectoryError::BadDuration(i));
        }
        for c in [&self.x, &self.y, &self.z, &self.yaw] {
            if c.is_empty() || c.len() > MAX_COEFFS || c.iter().any(|v| !v.is_finite()) {
                return Err(TrajectoryError::BadCoefficients(i));
            }
        }
        Ok(())
    }

    /// Flat outputs at local time `tau` (not clamped).
    pub fn eval_local(&self, tau: f64) -> FlatOutputs {
        let x = poly_derivs::<5>(&self.x, tau);
        let y = poly_derivs::<5>(&self.y, tau);
        let z = poly_derivs::<5>(&self.z, tau);
        let w = poly_derivs::<3>(&self.yaw, tau);
        let v3 = |d: usize| Vector3::new(x[d], y[d], z[d]);
        FlatOutputs {
            p: v3(0),
            v: v3(1),
            a: v3(2),
            j: v3(3),
            s: v3(4),
            yaw: w[0],
            yaw_rate: w[1],
            yaw_acc: w[2],
        }
    }
}

impl Trajectory {
    /// Check what a decoder cannot: durations, coefficient counts, finiteness.
    pub fn validate(&self) -> Result<(), TrajectoryError> {
        if !self.t0_s.is_finite() {
            return Err(TrajectoryError::BadStart);
        }
        if self.segments.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        if self.segments.len() > MAX_SEGMENTS {
            return Err(TrajectoryError::TooManySegments(self.segments.len()));
        }
        for (i, s) in self.segments.iter().enumerate() {
            s.check(i)?;
        }
        Ok(())
    }

    /// Total duration, s.
    pub fn duration(&self) -> f64 {
        self.segments.iter().map(|s| s.duration_s).sum()
    }

    /// End time in simulation time, s.
    pub fn t_end(&self) -> f64 {
        self.t0_s + self.duration()
    }

    /// Flat outputs at simulation time `t`; held constant (at rest) outside
    /// the span `[t0_s, t_end]`. At `t0_s` itself the first segment's
    /// derivatives are returned, so that a trajectory starting in motion
    /// is continuous with what it continues.
    pub fn eval(&self, t: f64) -> FlatOutputs {
        let Some(first) = self.segments.first() else {
            return FlatOutputs::default();
        };
        let mut tau = t - self.t0_s;
        if tau < 0.0 {
            let f = first.eval_local(0.0);
            return FlatOutputs::hold(f.p, f.yaw);
        }
        for seg in &self.segments {
            if tau <= seg.duration_s {
                return seg.eval_local(tau);
            }
            tau -= seg.duration_s;
        }
        let last = self.segments.last().expect("non-empty checked above");
        let f = last.eval_local(last.duration_s);
        FlatOutputs::hold(f.p, f.yaw)
    }

    /// A straight line from `a` to `b` over `duration_s` with the quintic
    /// time scaling `β(s) = 10s³ − 15s⁴ + 6s⁵` (zero velocity and
    /// acceleration at both ends), constant yaw.
    pub fn line(t0_s: f64, a: Vector3<f64>, b: Vector3<f64>, yaw: f64, duration_s: f64) -> Self {
        let t = duration_s;
        let d = b - a;
        let coeffs = |a0: f64, dd: f64| {
            vec![
                a0,
                0.0,
                0.0,
                10.0 * dd / t.powi(3),
                -15.0 * dd / t.powi(4),
                6.0 * dd / t.powi(5),
            ]
        };
        Trajectory {
            t0_s,
            segments: vec![Segment {
                duration_s: t,
                x: coeffs(a.x, d.x),
                y: coeffs(a.y, d.y),
                z: coeffs(a.z, d.z),
                yaw: vec![yaw],
            }],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derivatives_of_a_known_polynomial() {
        // x = 1 + 2τ + 3τ² + 4τ³ + 5τ⁴
        let c = [1.0, 2.0, 3.0, 4.0, 5.0];
        let t: f64 = 0.7;
        let d = poly_derivs::<5>(&c, t);
        let expect = [
            1.0 + 2.0 * t + 3.0 * t * t + 4.0 * t.powi(3) + 5.0 * t.powi(4),
            2.0 + 6.0 * t + 12.0 * t * t + 20.0 * t.powi(3),
            6.0 + 24.0 * t + 60.0 * t * t,
            24.0 + 120.0 * t,
            120.0,
        ];
        for (a, b) in d.iter().zip(expect) {
            assert!((a - b).abs() < 1e-12, "{a} vs {b}");
        }
    }

    #[test]
    fn line_has_rest_to_rest_boundaries() {
        let a = Vector3::new(0.0, 0.0, 1.0);
        let b = Vector3::new(2.0, -1.0, 1.5);
        let tr = Trajectory::line(3.0, a, b, 0.2, 4.0);
        tr.validate().unwrap();
        let s = tr.eval(3.0);
        assert!((s.p - a).norm() < 1e-12 && s.v.norm() < 1e-12 && s.a.norm() < 1e-12);
        let e = tr.eval(7.0);
        assert!((e.p - b).norm() < 1e-12 && e.v.norm() < 1e-12 && e.a.norm() < 1e-12);
        let after = tr.eval(100.0);
        assert!((after.p - b).norm() < 1e-12 && after.v.norm() == 0.0);
        // peak speed of the quintic is 15/8 of the mean
        let mid = tr.eval(5.0);
        assert!((mid.v.norm() - 15.0 / 8.0 * (b - a).norm() / 4.0).abs() < 1e-12);
        // numerical derivative agrees with the analytic one
        let h = 1e-6;
        let fd = (tr.eval(4.2 + h).a - tr.eval(4.2 - h).a) / (2.0 * h);
        assert!((fd - tr.eval(4.2).j).norm() < 1e-6);
    }

    #[test]
    fn invalid_trajectories_are_rejected() {
        let mut tr = Trajectory::line(0.0, Vector3::zeros(), Vector3::x(), 0.0, 1.0);
        tr.segments[0].duration_s = 0.0;
        assert_eq!(tr.validate(), Err(TrajectoryError::BadDuration(0)));
        tr.segments[0].duration_s = 1.0;
        tr.segments[0].x = vec![f64::NAN];
        assert_eq!(tr.validate(), Err(TrajectoryError::BadCoefficients(0)));
        tr.segments.clear();
        assert_eq!(tr.validate(), Err(TrajectoryError::Empty));
    }

    #[test]
    fn at_its_start_a_moving_trajectory_has_its_derivatives_and_before_it_rests() {
        // x = 1 + 2τ (1 m/s² acceleration via the τ² term): moving at τ = 0
        let seg = Segment {
            duration_s: 2.0,
            x: vec![1.0, 2.0, 0.5],
            y: vec![0.0],
            z: vec![1.0],
            yaw: vec![0.0],
        };
        let tr = Trajectory {
            t0_s: 5.0,
            segments: vec![seg],
        };
        tr.validate().unwrap();
        let at = tr.eval(5.0);
        assert_eq!((at.p.x, at.v.x, at.a.x), (1.0, 2.0, 1.0));
        let before = tr.eval(5.0 - 1e-9);
        assert_eq!((before.p.x, before.v.x, before.a.x), (1.0, 0.0, 0.0));
    }
}
