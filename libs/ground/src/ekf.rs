//! Extended Kalman filter on the pose `X = (x, y, θ)` fusing odometry with
//! the beacon BEARINGS (report §4.3, eqs. 14–20, re-derived).
//!
//! # Prediction (eqs. 14–15)
//! Input `u = (ΔS_R, ΔS_L)` (wheel displacements from the encoders), with
//! `ΔS = (ΔS_R + ΔS_L)/2`, `Δθ = (ΔS_R − ΔS_L)/b`, `φ = θ + Δθ/2`:
//! `F(X, u) = (x + ΔS cos φ, y + ΔS sin φ, θ + Δθ)` and
//!
//! ```text
//! ∇F   = [1 0 −ΔS sin φ; 0 1 ΔS cos φ; 0 0 1]
//! ∇F_u = [½cos φ − ΔS sin φ/(2b)   ½cos φ + ΔS sin φ/(2b);
//!         ½sin φ + ΔS cos φ/(2b)   ½sin φ − ΔS cos φ/(2b);
//!         1/b                       −1/b                 ]     (columns R, L)
//! Q    = diag(k_R |ΔS_R|, k_L |ΔS_L|)                          (report)
//! P   ← ∇F P ∇Fᵀ + ∇F_u Q ∇F_uᵀ
//! ```
//!
//! so the odometry variance grows with the distance each wheel rolls.
//!
//! # Correction with a bearing (eqs. 16–20)
//! For beacon `i` at `(X_i, Y_i)`: `h_i(X) = atan2(Y_i − y, X_i − x) − θ`
//! (atan2, not the report's arctan of a ratio, which loses the quadrant),
//! `H_i = [(Y_i − y)/d², −(X_i − x)/d², −1]`, innovation
//! `ν = wrap_pi(z − h_i)` (on the circle), `S = H P Hᵀ + σ²` (rad²),
//! `K = P Hᵀ / S` (m/rad for the position rows). Measurements are gated on
//! the Mahalanobis distance `ν²/S ≤ γ` and the covariance is updated in
//! Joseph form `(I − KH) P (I − KH)ᵀ + K σ² Kᵀ` (symmetric and positive by
//! construction). Bearings are fused one at a time as they arrive, so each
//! is used at the instant it was measured (no motion distortion over the
//! revolution).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, RowVector3, Vector3};
use swarm_core::geometry::Pose2;
use swarm_core::so3::wrap_pi;

use super::odometry::WheelIncrement;

/// Filter constants.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfConfig {
    /// `k_R = k_L`: variance of a wheel's displacement per metre rolled, m.
    pub wheel_variance_per_m: f64,
    /// Floor on the heading process noise per step, rad² (model errors
    /// while standing still are zero, so this is tiny).
    pub heading_floor_rad2: f64,
    /// Standard deviation of one bearing, rad.
    pub bearing_sigma_rad: f64,
    /// Gate on `ν²/S` (χ²₁: 9 ≈ 3σ, 99.7 %).
    pub gate_chi2: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        Self {
            wheel_variance_per_m: 3.0e-5,
            heading_floor_rad2: 0.0,
            // 0.2° per edge, bearing = mean of two edges: 0.2°/√2, with margin.
            bearing_sigma_rad: 0.18f64.to_radians(),
            gate_chi2: 9.0,
        }
    }
}

/// Result of offering one bearing to the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BearingUpdate {
    /// Normalised innovation squared `ν²/S`.
    pub nis: f64,
    pub accepted: bool,
}

/// The filter.
#[derive(Debug, Clone, PartialEq)]
pub struct Ekf {
    pub config: EkfConfig,
    pub track_m: f64,
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl Ekf {
    pub fn new(config: EkfConfig, track_m: f64, pose: Pose2, covariance: Matrix3<f64>) -> Self {
        Self {
            config,
            track_m,
            x: Vector3::new(pose.x_m, pose.y_m, pose.theta_rad),
            p: covariance,
        }
    }

    pub fn pose(&self) -> Pose2 {
        Pose2::new(self.x[0], self.x[1], self.x[2])
    }

    pub fn covariance(&self) -> Matrix3<f64> {
        self.p
    }

    /// Re-initialise (e.g. after calibration).
    pub fn reset(&mut self, pose: Pose2, covariance: Matrix3<f64>) {
        self.x = Vector3::new(pose.x_m, pose.y_m, pose.theta_rad);
        self.p = covariance;
    }

    /// Prediction with one odometry increment (eqs. 14–15).
    pub fn predict(&mut self, inc: WheelIncrement) {
        let b = self.track_m;
        let (dr, dl) = (inc.right_m, inc.left_m);
        let ds = 0.5 * (dr + dl);
        let dth = (dr - dl) / b;
        let phi = self.x[2] + 0.5 * dth;
        let (s, c) = phi.sin_cos();
        let f = Matrix3::new(1.0, 0.0, -ds * s, 0.0, 1.0, ds * c, 0.0, 0.0, 1.0);
        let fu = Matrix3x2::new(
            0.5 * c - ds * s / (2.0 * b),
            0.5 * c + ds * s / (2.0 * b),
            0.5 * s + ds * c / (2.0 * b),
            0.5 * s - ds * c / (2.0 * b),
            1.0 / b,
            -1.0 / b,
        );
        let k = self.config.wheel_variance_per_m;
        let q = Matrix2::new(k * dr.abs(), 0.0, 0.0, k * dl.abs());
        self.x[0] += ds * c;
        self.x[1] += ds * s;
        self.x[2] = wrap_pi(self.x[2] + dth);
        self.p = f * self.p * f.transpose() + fu * q * fu.transpose();
        self.p[(2, 2)] += self.config.heading_floor_rad2;
        self.symmetrise();
    }

    /// Predicted bearing of a beacon and its Jacobian.
    pub fn bearing_model(&self, beacon_m: [f64; 2]) -> (f64, RowVector3<f64>) {
        let dx = beacon_m[0] - self.x[0];
        let dy = beacon_m[1] - self.x[1];
        let d2 = (dx * dx + dy * dy).max(1e-12);
        (
            wrap_pi(dy.atan2(dx) - self.x[2]),
            RowVector3::new(dy / d2, -dx / d2, -1.0),
        )
    }

    /// Normalised innovation squared of a bearing, without updating.
    pub fn bearing_nis(&self, beacon_m: [f64; 2], bearing_rad: f64) -> f64 {
        let (h, hj) = self.bearing_model(beacon_m);
        let nu = wrap_pi(bearing_rad - h);
        let s = (hj * self.p * hj.transpose())[(0, 0)] + self.config.bearing_sigma_rad.powi(2);
        nu * nu / s
    }

    /// Correction with the bearing of beacon `beacon_m` (eqs. 17–20), gated.
    pub fn update_bearing(&mut self, beacon_m: [f64; 2], bearing_rad: f64) -> BearingUpdate {
        if !bearing_rad.is_finite() {
            return BearingUpdate {
                nis: f64::INFINITY,
                accepted: false,
            };
        }
        let (h, hj) = self.bearing_model(beacon_m);
        let nu = wrap_pi(bearing_rad - h);
        let r = self.config.bearing_sigma_rad.powi(2);
        let s = (hj * self.p * hj.transpose())[(0, 0)] + r;
        let nis = nu * nu / s;
        if nis > self.config.gate_chi2 {
            return BearingUpdate {
                nis,
                accepted: false,
            };
        }
        let k = self.p * hj.transpose() / s;
        self.x += k * nu;
        self.x[2] = wrap_pi(self.x[2]);
        let ikh = Matrix3::identity() - k * hj;
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        self.symmetrise();
        BearingUpdate {
            nis,
            accepted: true,
        }
    }

    fn symmetrise(&mut self) {
        self.p = 0.5 * (self.p + self.p.transpose());
    }
}

/// Normalised estimation error squared of a pose estimate (3 dof).
pub fn nees(estimate: Pose2, covariance: &Matrix3<f64>, truth: Pose2) -> f64 {
    let e = Vector3::new(
        truth.x_m - estimate.x_m,
        truth.y_m - estimate.y_m,
        wrap_pi(truth.theta_rad - estimate.theta_rad),
    );
    match covariance.try_inverse() {
        Some(inv) => (e.transpose() * inv * e)[(0, 0)],
        None => f64::INFINITY,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter() -> Ekf {
        Ekf::new(
            EkfConfig::default(),
            0.25,
            Pose2::new(1.0, 1.0, 0.5),
            Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-3)),
        )
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let mut e = filter();
        let inc = WheelIncrement {
            left_m: 0.01,
            right_m: 0.013,
        };
        let x0 = e.x;
        let step = |x: Vector3<f64>, dr: f64, dl: f64| {
            let mut g = filter();
            g.x = x;
            g.predict(WheelIncrement {
                left_m: dl,
                right_m: dr,
            });
            g.x
        };
        let h = 1e-7;
        let base = step(x0, inc.right_m, inc.left_m);
        // d/dθ column of ∇F.
        let mut xp = x0;
        xp[2] += h;
        let col = (step(xp, inc.right_m, inc.left_m) - base) / h;
        let phi = x0[2] + 0.5 * (inc.right_m - inc.left_m) / 0.25;
        let ds = 0.5 * (inc.right_m + inc.left_m);
        assert!((col[0] + ds * phi.sin()).abs() < 1e-6 && (col[1] - ds * phi.cos()).abs() < 1e-6);
        // ∇F_u via the covariance: P0 = 0 and Q = diag(k|dr|, k|dl|) → P = Fu Q Fuᵀ.
        let du_r = (step(x0, inc.right_m + h, inc.left_m) - base) / h;
        let du_l = (step(x0, inc.right_m, inc.left_m + h) - base) / h;
        e.p = Matrix3::zeros();
        e.predict(inc);
        let k = e.config.wheel_variance_per_m;
        let expect = du_r * du_r.transpose() * (k * inc.right_m)
            + du_l * du_l.transpose() * (k * inc.left_m);
        assert!((e.p - expect).abs().max() < 1e-5 * expect.abs().max());
        // Bearing Jacobian.
        let e = filter();
        let b = [3.05, 1.0];
        let (h0, hj) = e.bearing_model(b);
        for i in 0..3 {
            let mut g = filter();
            g.x[i] += h;
            let (h1, _) = g.bearing_model(b);
            assert!((wrap_pi(h1 - h0) / h - hj[i]).abs() < 1e-5);
        }
    }

    #[test]
    fn bearings_pull_the_estimate_to_the_truth() {
        let truth = Pose2::new(1.02, 0.97, 0.52);
        let mut e = filter();
        let beacons = [[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0]];
        for _ in 0..20 {
            for b in beacons {
                let z = wrap_pi((b[1] - truth.y_m).atan2(b[0] - truth.x_m) - truth.theta_rad);
                e.update_bearing(b, z);
            }
        }
        let p = e.pose();
        // From 2–3 cm and 1.1° off to well under a millimetre and 0.06°.
        assert!((p.x_m - truth.x_m).hypot(p.y_m - truth.y_m) < 1e-3, "{p:?}");
        assert!(wrap_pi(p.theta_rad - truth.theta_rad).abs() < 1e-3, "{p:?}");
    }

    #[test]
    fn outliers_are_gated_and_bearings_near_pi_are_compared_on_the_circle() {
        let mut e = Ekf::new(
            EkfConfig::default(),
            0.25,
            Pose2::new(1.0, 1.0, 0.0),
            Matrix3::from_diagonal(&Vector3::new(1e-4, 1e-4, 1e-4)),
        );
        // Beacon straight behind: predicted bearing = ±π.
        let b = [-0.05, 1.0];
        let u = e.update_bearing(b, -std::f64::consts::PI + 0.001);
        assert!(u.accepted, "{u:?}");
        let u = e.update_bearing(b, std::f64::consts::PI - 0.001);
        assert!(u.accepted, "{u:?}");
        let before = e.pose();
        let u = e.update_bearing(b, 2.0);
        assert!(!u.accepted);
        assert_eq!(e.pose(), before);
    }
}
