//! Opponent tracking from the laser tower (report §6.3) and the test of
//! whether it blocks our path.
//!
//! The opponent carries a beacon of known radius `r`; a sighting of it
//! (bearing `β`, angular width `w`) gives the range `d = r / sin(w/2)` and,
//! with our pose, the position `p + d (cos(θ+β), sin(θ+β))`. The width is the
//! difference of two noisy edges (σ_w = √2 σ_edge), so
//! `σ_d = |∂d/∂w| σ_w = d cot(w/2)/2 · σ_w ≈ d²/(2r) σ_w` — decimetres at
//! 2 m: the "lot of noise" the report low-passed. We use a constant-velocity
//! Kalman filter (state `(x, y, v_x, v_y)`, white-acceleration process noise
//! `q`) with the measurement covariance rotated from (range, bearing), and a
//! Mahalanobis gate (χ²₂).

use nalgebra::{Matrix2, Matrix2x4, Matrix4, Vector2, Vector4};
use swarm_core::geometry::Pose2;

use super::field::point_segment_distance;
use super::total::Sighting;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpponentConfig {
    pub beacon_radius_m: f64,
    /// Standard deviation of one tower edge, rad.
    pub edge_sigma_rad: f64,
    /// White-acceleration spectral density, m²/s³.
    pub accel_psd_m2_s3: f64,
    /// Gate on the squared Mahalanobis distance (χ²₂ 99.9 % = 13.8).
    pub gate_chi2: f64,
    /// Forget the track after this long without a measurement, s.
    pub timeout_s: f64,
}

impl Default for OpponentConfig {
    fn default() -> Self {
        Self {
            beacon_radius_m: 0.04,
            edge_sigma_rad: 0.2f64.to_radians(),
            accel_psd_m2_s3: 0.5,
            gate_chi2: 13.8,
            timeout_s: 0.5,
        }
    }
}

/// Position measurement (and its covariance) of a sighting of the opponent.
pub fn measure(pose: Pose2, s: &Sighting, cfg: &OpponentConfig) -> (Vector2<f64>, Matrix2<f64>) {
    let d = s.range_m(cfg.beacon_radius_m);
    let a = pose.theta_rad + s.bearing_rad;
    let (sa, ca) = a.sin_cos();
    let z = Vector2::new(pose.x_m + d * ca, pose.y_m + d * sa);
    let sw = std::f64::consts::SQRT_2 * cfg.edge_sigma_rad;
    let sd = 0.5 * d * (0.5 * s.width_rad).cos() / (0.5 * s.width_rad).sin() * sw;
    let sb = cfg.edge_sigma_rad / std::f64::consts::SQRT_2;
    let rot = Matrix2::new(ca, -sa, sa, ca);
    let polar = Matrix2::new(sd * sd, 0.0, 0.0, (d * sb).powi(2) + 1e-6);
    (z, rot * polar * rot.transpose())
}

/// Constant-velocity Kalman filter on the opponent.
#[derive(Debug, Clone, PartialEq)]
pub struct OpponentTracker {
    pub config: OpponentConfig,
    x: Vector4<f64>,
    p: Matrix4<f64>,
    t_s: f64,
    last_update_s: f64,
    initialised: bool,
}

impl OpponentTracker {
    pub fn new(config: OpponentConfig) -> Self {
        Self {
            config,
            x: Vector4::zeros(),
            p: Matrix4::identity(),
            t_s: 0.0,
            last_update_s: f64::NEG_INFINITY,
            initialised: false,
        }
    }

    /// Propagate to time `t_s`.
    pub fn predict(&mut self, t_s: f64) {
        let dt = t_s - self.t_s;
        self.t_s = t_s;
        if !self.initialised || dt <= 0.0 {
            return;
        }
        let f = Matrix4::new(
            1.0, 0.0, dt, 0.0, 0.0, 1.0, 0.0, dt, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
        );
        let q = self.config.accel_psd_m2_s3;
        let (a, b, c) = (dt.powi(3) / 3.0, dt.powi(2) / 2.0, dt);
        let qm = Matrix4::new(
            a, 0.0, b, 0.0, 0.0, a, 0.0, b, b, 0.0, c, 0.0, 0.0, b, 0.0, c,
        ) * q;
        self.x = f * self.x;
        self.p = f * self.p * f.transpose() + qm;
        if t_s - self.last_update_s > self.config.timeout_s {
            self.initialised = false;
        }
    }

    /// Offer a sighting believed to be the opponent; returns whether used.
    pub fn update(&mut self, pose: Pose2, s: &Sighting) -> bool {
        let (z, r) = measure(pose, s, &self.config);
        if !(z[0].is_finite() && z[1].is_finite()) {
            return false;
        }
        if !self.initialised {
            self.x = Vector4::new(z[0], z[1], 0.0, 0.0);
            self.p = Matrix4::zeros();
            self.p.fixed_view_mut::<2, 2>(0, 0).copy_from(&r);
            self.p[(2, 2)] = 0.25;
            self.p[(3, 3)] = 0.25;
            self.initialised = true;
            self.last_update_s = self.t_s;
            return true;
        }
        let h = Matrix2x4::new(1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0);
        let nu = z - h * self.x;
        let s_m = h * self.p * h.transpose() + r;
        let Some(s_inv) = s_m.try_inverse() else {
            return false;
        };
        if (nu.transpose() * s_inv * nu)[(0, 0)] > self.config.gate_chi2 {
            return false;
        }
        let k = self.p * h.transpose() * s_inv;
        self.x += k * nu;
        let ikh = Matrix4::identity() - k * h;
        self.p = ikh * self.p * ikh.transpose() + k * r * k.transpose();
        self.last_update_s = self.t_s;
        true
    }

    /// Estimated position, if tracked.
    pub fn position(&self) -> Option<[f64; 2]> {
        self.initialised.then(|| [self.x[0], self.x[1]])
    }

    pub fn velocity(&self) -> Option<[f64; 2]> {
        self.initialised.then(|| [self.x[2], self.x[3]])
    }
}

/// Whether an opponent at `opp_m` blocks the segment `from → to` for a
/// robot passing with `clearance_m` (sum of radii plus margin); only the
/// part within `lookahead_m` of `from` counts.
pub fn blocks_segment(
    opp_m: [f64; 2],
    from_m: [f64; 2],
    to_m: [f64; 2],
    clearance_m: f64,
    lookahead_m: f64,
) -> bool {
    let len = super::dist(from_m, to_m);
    let end = if len > lookahead_m && len > 0.0 {
        let s = lookahead_m / len;
        [
            from_m[0] + s * (to_m[0] - from_m[0]),
            from_m[1] + s * (to_m[1] - from_m[1]),
        ]
    } else {
        to_m
    };
    point_segment_distance(opp_m, from_m, end) < clearance_m
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};
    use swarm_core::so3::wrap_pi;

    #[test]
    fn tracker_filters_the_width_range_noise() {
        let cfg = OpponentConfig::default();
        let mut t = OpponentTracker::new(cfg);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let n = Normal::new(0.0, cfg.edge_sigma_rad).unwrap();
        let pose = Pose2::new(0.5, 1.0, 0.2);
        let mut raw_err = Vec::new();
        let mut filt_err = Vec::new();
        // Opponent moving at 0.3 m/s along x, 1.5–2 m away; 15 sightings/s.
        for k in 0..150 {
            let time = k as f64 / 15.0;
            let truth = [1.5 + 0.3 * time * 0.1, 0.3 + 0.3 * time];
            t.predict(time);
            let dx = truth[0] - pose.x_m;
            let dy = truth[1] - pose.y_m;
            let d = dx.hypot(dy);
            let beta = wrap_pi(dy.atan2(dx) - pose.theta_rad);
            let half = (cfg.beacon_radius_m / d).asin();
            let s = Sighting::from_edges(
                beta - half + n.sample(&mut rng),
                beta + half + n.sample(&mut rng),
                0.5,
            )
            .unwrap();
            let (z, _) = measure(pose, &s, &cfg);
            t.update(pose, &s);
            if k > 30 {
                raw_err.push((z[0] - truth[0]).hypot(z[1] - truth[1]));
                let p = t.position().unwrap();
                filt_err.push((p[0] - truth[0]).hypot(p[1] - truth[1]));
            }
        }
        let rms = |v: &[f64]| (v.iter().map(|e| e * e).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            rms(&filt_err) < 0.5 * rms(&raw_err),
            "filtered {} raw {}",
            rms(&filt_err),
            rms(&raw_err)
        );
    }

    #[test]
    fn blocking_test() {
        assert!(blocks_segment(
            [1.0, 0.05],
            [0.0, 0.0],
            [2.0, 0.0],
            0.4,
            2.0
        ));
        assert!(!blocks_segment(
            [1.0, 0.5],
            [0.0, 0.0],
            [2.0, 0.0],
            0.4,
            2.0
        ));
        assert!(!blocks_segment(
            [1.9, 0.0],
            [0.0, 0.0],
            [2.0, 0.0],
            0.4,
            1.0
        ));
    }
}
