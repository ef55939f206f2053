//! The motion-capture estimator (`estimator = "mocap"`): pose from motion
//! capture, velocity from an IMU-driven Kalman filter.
//!
//! Per world axis a linear Kalman filter on `[p, v, b]` (position, velocity,
//! accelerometer bias expressed in the world frame) is propagated at the IMU
//! rate with the measured specific force rotated to the world, `a = R f − g
//! − b` (`g` = (0, 0, −9.81)), and corrected by each motion-capture position.
//! Process noise is the accelerometer white-noise density `σ_a` (velocity
//! random walk, `Q_vv = σ_a² dt`) and the bias random walk. Attitude is the
//! latest motion-capture attitude propagated between samples with the gyro
//! (`q ← q ⊗ exp(ω dt)`); the body rate is the gyro. Samples are processed
//! in time-stamp order; samples older than the filter time are ignored (the
//! UKF handles out-of-sequence data properly).

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use swarm_core::scenario::SensorsConfig;
use swarm_core::so3;
use swarm_proto::plant_to_agent::{ImuSample, MocapSample};

/// Estimate of the vehicle state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseVelocityEstimate {
    pub t: f64,
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    pub w: Vector3<f64>,
    /// Position variance per axis, m².
    pub p_var: Vector3<f64>,
}

/// One axis: state `[p, v, b]`, covariance `P`.
#[derive(Debug, Clone, Copy)]
struct Axis {
    x: Vector3<f64>,
    p: Matrix3<f64>,
}

impl Axis {
    fn new(pos: f64, pos_var: f64, bias_var: f64) -> Self {
        Self {
            x: Vector3::new(pos, 0.0, 0.0),
            p: Matrix3::from_diagonal(&Vector3::new(pos_var, 1.0, bias_var)),
        }
    }

    /// `x⁺ = F x + B a`, `F = [[1, dt, −dt²/2], [0, 1, −dt], [0, 0, 1]]`.
    fn predict(&mut self, a: f64, dt: f64, q_v: f64, q_b: f64) {
        let f = Matrix3::new(1.0, dt, -0.5 * dt * dt, 0.0, 1.0, -dt, 0.0, 0.0, 1.0);
        self.x = f * self.x + Vector3::new(0.5 * dt * dt, dt, 0.0) * a;
        // white acceleration noise enters through B = [dt²/2, dt, 0]
        let g = Vector3::new(0.5 * dt, 1.0, 0.0);
        self.p = f * self.p * f.transpose() + g * g.transpose() * q_v;
        self.p[(2, 2)] += q_b;
    }

    fn update(&mut self, z: f64, r: f64) {
        let s = self.p[(0, 0)] + r;
        let k = self.p.column(0) / s;
        let innov = z - self.x[0];
        self.x += k * innov;
        let kh = k * Vector3::new(1.0, 0.0, 0.0).transpose();
        // Joseph form keeps P symmetric positive definite.
        let i_kh = Matrix3::identity() - kh;
        self.p = i_kh * self.p * i_kh.transpose() + k * k.transpose() * r;
    }
}

/// The motion-capture + IMU estimator.
#[derive(Debug, Clone)]
pub struct MocapEstimator {
    axes: Option<[Axis; 3]>,
    q: UnitQuaternion<f64>,
    w: Vector3<f64>,
    t: f64,
    last_imu: Option<ImuSample>,
    sigma_a: f64,
    sigma_b: f64,
    r_pos: f64,
    bias_var0: f64,
}

impl MocapEstimator {
    pub fn new(cfg: &SensorsConfig) -> Self {
        Self {
            axes: None,
            q: UnitQuaternion::identity(),
            w: Vector3::zeros(),
            t: f64::NEG_INFINITY,
            last_imu: None,
            // The density understates the real specific-force error of a
            // rotating, vibrating frame; 10× keeps the filter consistent.
            sigma_a: 10.0 * cfg.imu.accel_noise_density.max(1e-4),
            sigma_b: cfg.imu.accel_bias_random_walk.max(1e-5),
            r_pos: cfg.mocap.pos_noise_m.max(1e-5).powi(2),
            bias_var0: cfg.imu.accel_bias_init_m_s2.max(1e-3).powi(2) * 4.0,
        }
    }

    /// Propagate with one IMU sample.
    pub fn imu(&mut self, s: &ImuSample) {
        if s.t < self.t {
            return;
        }
        if let (Some(prev), Some(axes)) = (self.last_imu, self.axes.as_mut()) {
            let dt = s.t - prev.t;
            if dt > 0.0 && dt < 0.5 {
                // attitude: integrate the gyro (mid-point rate)
                let w_mid = (Vector3::from(prev.gyro) + Vector3::from(s.gyro)) * 0.5;
                self.q *= so3::exp(&(w_mid * dt));
                let f = Vector3::from(prev.accel);
                let a = self.q * f - Vector3::new(0.0, 0.0, swarm_core::G);
                for (k, ax) in axes.iter_mut().enumerate() {
                    ax.predict(
                        a[k],
                        dt,
                        self.sigma_a.powi(2) * dt,
                        self.sigma_b.powi(2) * dt,
                    );
                }
            }
        }
        self.w = Vector3::from(s.gyro);
        self.last_imu = Some(*s);
        self.t = s.t;
    }

    /// Correct with one motion-capture pose.
    pub fn mocap(&mut self, m: &MocapSample) {
        let Some(q) = so3::quat_from_wxyz(m.q_wxyz) else {
            return;
        };
        if m.p.iter().any(|x| !x.is_finite()) {
            return;
        }
        match self.axes.as_mut() {
            None => {
                self.axes = Some([0, 1, 2].map(|k| Axis::new(m.p[k], self.r_pos, self.bias_var0)));
            }
            Some(axes) => {
                for (k, ax) in axes.iter_mut().enumerate() {
                    ax.update(m.p[k], self.r_pos);
                }
            }
        }
        self.q = q;
        self.t = self.t.max(m.t);
    }

    /// The current estimate, once a first pose has arrived.
    pub fn estimate(&self) -> Option<PoseVelocityEstimate> {
        let axes = self.axes.as_ref()?;
        Some(PoseVelocityEstimate {
            t: self.t,
            p: Vector3::new(axes[0].x[0], axes[1].x[0], axes[2].x[0]),
            v: Vector3::new(axes[0].x[1], axes[1].x[1], axes[2].x[1]),
            q: self.q,
            w: self.w,
            p_var: Vector3::new(axes[0].p[(0, 0)], axes[1].p[(0, 0)], axes[2].p[(0, 0)]),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// Constant-acceleration flight along x with noisy mocap: velocity error
    /// far below what finite differences of 1 mm noise at 100 Hz give.
    #[test]
    fn velocity_from_imu_and_mocap() {
        let cfg = SensorsConfig::default();
        let mut est = MocapEstimator::new(&cfg);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let n = Normal::new(0.0, 1e-3).unwrap();
        let a = 0.5;
        let mut err2 = 0.0;
        let mut count = 0;
        for k in 0..2000 {
            let t = k as f64 * 0.005;
            est.imu(&ImuSample {
                t,
                accel: [a, 0.0, swarm_core::G],
                gyro: [0.0; 3],
            });
            if k % 2 == 0 {
                let x = 0.5 * a * t * t;
                est.mocap(&MocapSample {
                    t,
                    p: [
                        x + n.sample(&mut rng),
                        n.sample(&mut rng),
                        1.0 + n.sample(&mut rng),
                    ],
                    q_wxyz: [1.0, 0.0, 0.0, 0.0],
                });
            }
            if t > 3.0 {
                let e = est.estimate().unwrap();
                err2 += (e.v.x - a * t).powi(2) + e.v.y.powi(2) + e.v.z.powi(2);
                count += 1;
            }
        }
        let rms = (err2 / count as f64).sqrt();
        assert!(rms < 0.02, "velocity RMS {rms}");
    }
}
