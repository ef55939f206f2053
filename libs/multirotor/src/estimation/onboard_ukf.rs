//! The UKF as the agent's onboard estimator: its configuration from the
//! scenario's sensor models, and one sensor frame fed in time order.
//!
//! The filter's noise model is the plant's sensor model (the same numbers a
//! datasheet would give), with one deliberate inflation: the accelerometer
//! white noise is raised by [`ACCEL_NOISE_INFLATION`], because the filter
//! holds each IMU sample over the sample interval (zero-order hold) while
//! the true specific force of a manoeuvring frame changes within it; the
//! density alone then understates the propagation error and the filter
//! becomes over-confident (NEES above its χ² bound). Measurement noises are
//! floored at small positive values so a noise-free sensor model still
//! gives a well-posed filter.

use super::health::{Health, HealthConfig};
use super::ukf::{Estimate, EstimationError, FilterStats, MeasOutcome, Ukf, UkfConfig};
use swarm_core::scenario::{EstimationConfig, SensorsConfig};
use swarm_proto::plant_to_agent::SensorFrame;

/// Multiplier on the accelerometer noise density (see the module doc).
pub const ACCEL_NOISE_INFLATION: f64 = 10.0;

/// The UKF configuration for a scenario's sensors.
pub fn ukf_config(sensors: &SensorsConfig, est: &EstimationConfig) -> UkfConfig {
    let mut c = UkfConfig::default();
    let imu = &sensors.imu;
    c.imu.accel_noise_density_m_s2_per_sqrt_hz =
        ACCEL_NOISE_INFLATION * imu.accel_noise_density.max(1e-4);
    c.imu.gyro_noise_density_rad_s_per_sqrt_hz = imu.gyro_noise_density.max(1e-5);
    c.imu.accel_bias_random_walk_m_s3_per_sqrt_hz = imu.accel_bias_random_walk.max(1e-5);
    c.imu.gyro_bias_random_walk_rad_s2_per_sqrt_hz = imu.gyro_bias_random_walk.max(1e-6);
    c.init.accel_bias_sigma_m_s2 = (2.0 * imu.accel_bias_init_m_s2).max(1e-3);
    c.init.gyro_bias_sigma_rad_s = (2.0 * imu.gyro_bias_init_rad_s).max(1e-4);
    c.mocap.pos_sigma_m = sensors.mocap.pos_noise_m.max(1e-4);
    c.mocap.att_sigma_rad = sensors.mocap.att_noise_rad.max(1e-4);
    c.gps.pos_sigma_m = sensors.gps.pos_noise_m.max(1e-3);
    c.gps.vel_sigma_m_s = sensors.gps.vel_noise_m_s.max(1e-3);
    c.baro.sigma_m = sensors.baro.noise_m.max(1e-3);
    c.gate_probability = est.gate_probability;
    c
}

/// The onboard UKF and its supervisor bounds.
#[derive(Debug, Clone)]
pub struct UkfEstimator {
    ukf: Ukf,
    health: HealthConfig,
    /// Samples the filter refused (non-finite, out of order), not gated.
    refused: u64,
}

impl UkfEstimator {
    pub fn new(sensors: &SensorsConfig, est: &EstimationConfig) -> Result<Self, EstimationError> {
        Ok(Self {
            ukf: Ukf::new(ukf_config(sensors, est))?,
            health: HealthConfig {
                hold_pos_sigma_m: est.hold_pos_sigma_m,
                land_pos_sigma_m: est.land_pos_sigma_m,
            },
            refused: 0,
        })
    }

    /// Feed one frame's samples in time order; at equal stamps the IMU
    /// propagates first, so a measurement applies to the state at its time.
    /// Late or out-of-sequence measurements are the filter's business
    /// (replay from its state history).
    pub fn feed(&mut self, frame: &SensorFrame) {
        enum Next {
            Imu(usize),
            Mocap(usize),
            Gps(usize),
            Baro(usize),
        }
        let (mut i, mut m, mut g, mut b) = (0, 0, 0, 0);
        loop {
            let mut best: Option<(f64, Next)> = None;
            let mut consider = |t: f64, n: Next| {
                if best.as_ref().is_none_or(|(bt, _)| t < *bt) {
                    best = Some((t, n));
                }
            };
            if let Some(s) = frame.imu.get(i) {
                consider(s.t, Next::Imu(i));
            }
            if let Some(s) = frame.mocap.get(m) {
                consider(s.t, Next::Mocap(m));
            }
            if let Some(s) = frame.gps.get(g) {
                consider(s.t, Next::Gps(g));
            }
            if let Some(s) = frame.baro.get(b) {
                consider(s.t, Next::Baro(b));
            }
            let Some((_, next)) = best else { break };
            let outcome: Result<Option<MeasOutcome>, EstimationError> = match next {
                Next::Imu(k) => {
                    i += 1;
                    self.ukf.push_imu(&frame.imu[k]).map(|_| None)
                }
                Next::Mocap(k) => {
                    m += 1;
                    self.ukf.push_mocap(&frame.mocap[k]).map(Some)
                }
                Next::Gps(k) => {
                    g += 1;
                    self.ukf.push_gps(&frame.gps[k]).map(Some)
                }
                Next::Baro(k) => {
                    b += 1;
                    self.ukf.push_baro(&frame.baro[k]).map(Some)
                }
            };
            if outcome.is_err() {
                self.refused += 1;
            }
        }
    }

    pub fn estimate(&self) -> Option<Estimate> {
        self.ukf.estimate()
    }

    /// Supervisor recommendation from the position covariance.
    pub fn health(&self) -> Health {
        self.ukf.health(&self.health)
    }

    pub fn stats(&self) -> &FilterStats {
        self.ukf.stats()
    }

    pub fn refused(&self) -> u64 {
        self.refused
    }
}
