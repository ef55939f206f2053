//! Initialisation from the first absolute fix (motion capture: full pose;
//! GPS: position, velocity and the tilt from gravity in the latest specific
//! force).

use nalgebra::Vector3;
use swarm_core::so3;

use super::model::{Cov, ImuInput, NominalState, IDX_BA, IDX_BB, IDX_BG, IDX_P, IDX_TH, IDX_V};
use super::out_of_sequence::{BufferedMeas, MeasKind, Node};
use super::{sensor_index, EstimationError, Ukf};

impl Ukf {
    fn initial_cov(&self, pos_sigma: f64, vel_sigma: f64, att_sigma: Vector3<f64>) -> Cov {
        let c = &self.cfg;
        let mut p = Cov::zeros();
        for i in 0..3 {
            p[(IDX_P + i, IDX_P + i)] = pos_sigma.powi(2);
            p[(IDX_V + i, IDX_V + i)] = vel_sigma.powi(2);
            p[(IDX_TH + i, IDX_TH + i)] = att_sigma[i].powi(2);
            p[(IDX_BA + i, IDX_BA + i)] = c.init.accel_bias_sigma_m_s2.powi(2);
            p[(IDX_BG + i, IDX_BG + i)] = c.init.gyro_bias_sigma_rad_s.powi(2);
        }
        p[(IDX_BB, IDX_BB)] = c.baro.init_bias_sigma_m.powi(2);
        p
    }

    /// Try to initialise from `m`; `Ok(true)` on success.
    pub(super) fn try_init(&mut self, m: &BufferedMeas) -> Result<bool, EstimationError> {
        let (x, p) = match m.kind {
            MeasKind::Mocap { p, q } => {
                let x = NominalState {
                    p,
                    q,
                    ..NominalState::identity()
                };
                let cov = self.initial_cov(
                    self.cfg.mocap.pos_sigma_m,
                    self.cfg.init.vel_sigma_m_s,
                    Vector3::repeat(self.cfg.mocap.att_sigma_rad),
                );
                (x, cov)
            }
            MeasKind::Gps { p, v } => {
                // Attitude from the gravity direction in the latest specific
                // force (f ≈ Rᵀ(0, 0, g) at rest), yaw 0.
                let Some((_, u)) = self.last_imu else {
                    return Ok(false);
                };
                let f = u.accel;
                if f.norm().is_nan() || f.norm() <= 1e-3 {
                    return Ok(false);
                }
                let roll = f.y.atan2(f.z);
                let pitch = (-f.x).atan2((f.y * f.y + f.z * f.z).sqrt());
                let x = NominalState {
                    p,
                    v,
                    q: so3::from_rpy(roll, pitch, 0.0),
                    ..NominalState::identity()
                };
                let s = &self.cfg.init;
                let cov = self.initial_cov(
                    self.cfg.gps.pos_sigma_m,
                    self.cfg.gps.vel_sigma_m_s,
                    Vector3::new(s.tilt_sigma_rad, s.tilt_sigma_rad, s.yaw_sigma_rad),
                );
                (x, cov)
            }
            MeasKind::Baro { .. } => return Ok(false),
        };
        self.core.set(x, p);
        self.nodes.clear();
        self.meas.clear();
        let imu = self.last_imu.map(|(_, u)| u);
        self.node0_needs_imu = imu.is_none();
        self.nodes.push_back(Node {
            t: m.t,
            imu: imu.unwrap_or(ImuInput {
                accel: Vector3::zeros(),
                gyro: Vector3::zeros(),
            }),
            x,
            p,
        });
        self.initialised = true;
        self.last_fused_t[sensor_index(m.sensor())] = Some(m.t);
        Ok(true)
    }
}
