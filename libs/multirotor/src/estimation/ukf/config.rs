//! Configuration of the filter: IMU, motion-capture, GPS and barometer noise
//! models, initial uncertainty, gating, history and unscented-transform
//! scaling.

use serde::{Deserialize, Serialize};

use super::model::N;
use super::EstimationError;

/// IMU noise model (continuous-time densities).
///
/// Defaults are Crazyflie-class (Bosch BMI088): accelerometer noise
/// 175 µg/√Hz ≈ 1.7e-3, rounded up to 2e-3 m/s²/√Hz; gyro noise
/// 0.014 °/s/√Hz ≈ 2.4e-4 → 2.5e-4 rad/s/√Hz; bias random walks chosen a bit
/// pessimistic for an uncalibrated MEMS part over minutes of flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ImuNoiseConfig {
    pub accel_noise_density_m_s2_per_sqrt_hz: f64,
    pub gyro_noise_density_rad_s_per_sqrt_hz: f64,
    pub accel_bias_random_walk_m_s3_per_sqrt_hz: f64,
    pub gyro_bias_random_walk_rad_s2_per_sqrt_hz: f64,
}

impl Default for ImuNoiseConfig {
    fn default() -> Self {
        Self {
            accel_noise_density_m_s2_per_sqrt_hz: 2.0e-3,
            gyro_noise_density_rad_s_per_sqrt_hz: 2.5e-4,
            accel_bias_random_walk_m_s3_per_sqrt_hz: 1.0e-3,
            gyro_bias_random_walk_rad_s2_per_sqrt_hz: 5.0e-5,
        }
    }
}

/// Motion-capture pose noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MocapConfig {
    pub pos_sigma_m: f64,
    pub att_sigma_rad: f64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            pos_sigma_m: 1.0e-3,
            att_sigma_rad: 0.1f64.to_radians(),
        }
    }
}

/// GPS noise (local world frame).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct GpsConfig {
    pub pos_sigma_m: f64,
    pub vel_sigma_m_s: f64,
}

impl Default for GpsConfig {
    fn default() -> Self {
        Self {
            pos_sigma_m: 0.3,
            vel_sigma_m_s: 0.1,
        }
    }
}

/// Barometer noise and bias model (bias is a state, random walk).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct BaroConfig {
    pub sigma_m: f64,
    pub bias_random_walk_m_per_sqrt_s: f64,
    pub init_bias_sigma_m: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        Self {
            sigma_m: 0.1,
            bias_random_walk_m_per_sqrt_s: 0.01,
            init_bias_sigma_m: 1.0,
        }
    }
}

/// Initial uncertainty of the states a first fix does not measure.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct InitConfig {
    /// Velocity σ when initialising from mocap (velocity is not measured).
    pub vel_sigma_m_s: f64,
    /// Roll/pitch σ when the attitude comes from the accelerometer.
    pub tilt_sigma_rad: f64,
    /// Yaw σ when the attitude comes from the accelerometer (yaw set to 0).
    /// Must stay below ~0.75 rad (sigma points at 4σ must not reach π).
    pub yaw_sigma_rad: f64,
    pub accel_bias_sigma_m_s2: f64,
    pub gyro_bias_sigma_rad_s: f64,
}

impl Default for InitConfig {
    fn default() -> Self {
        Self {
            vel_sigma_m_s: 1.0,
            tilt_sigma_rad: 0.1,
            yaw_sigma_rad: 0.5,
            accel_bias_sigma_m_s2: 0.1,
            gyro_bias_sigma_rad_s: 0.02,
        }
    }
}

/// Configuration of the UKF. All fields have defaults (`#[serde(default)]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct UkfConfig {
    pub imu: ImuNoiseConfig,
    pub mocap: MocapConfig,
    pub gps: GpsConfig,
    pub baro: BaroConfig,
    pub init: InitConfig,
    /// Gate probability: a measurement whose NIS exceeds the χ² quantile at
    /// this probability for its dimension is rejected.
    pub gate_probability: f64,
    /// Length of the state history for late measurements, s.
    pub history_s: f64,
    /// Highest IMU rate the history is sized for, Hz (memory bound).
    pub max_imu_rate_hz: f64,
    /// Longest single propagation step, s (longer IMU gaps are sub-stepped).
    pub max_step_s: f64,
    /// Capacity of the late-measurement buffer (all sensors).
    pub measurement_buffer_len: usize,
    /// A sensor silent for longer than this, s, counts as a dropout; its
    /// first fused sample afterwards is reported in
    /// [`Ukf::last_recovery`](super::Ukf::last_recovery).
    pub dropout_gap_s: f64,
    /// Magnitude of gravity, m/s² (world z-up, g = (0, 0, −g)).
    pub gravity_m_s2: f64,
    /// Scaled-UT spread α (dimensionless).
    pub ut_alpha: f64,
    /// Scaled-UT prior-distribution parameter β (2 is optimal for Gaussians).
    pub ut_beta: f64,
    /// Scaled-UT secondary scaling κ.
    pub ut_kappa: f64,
}

impl Default for UkfConfig {
    fn default() -> Self {
        Self {
            imu: ImuNoiseConfig::default(),
            mocap: MocapConfig::default(),
            gps: GpsConfig::default(),
            baro: BaroConfig::default(),
            init: InitConfig::default(),
            gate_probability: 0.9999,
            history_s: 0.5,
            max_imu_rate_hz: 1000.0,
            max_step_s: 0.01,
            measurement_buffer_len: 512,
            dropout_gap_s: 0.5,
            gravity_m_s2: 9.81,
            ut_alpha: 1.0,
            ut_beta: 2.0,
            ut_kappa: 0.0,
        }
    }
}

impl UkfConfig {
    /// Check ranges; returns the first problem found.
    pub fn validate(&self) -> Result<(), EstimationError> {
        let pos = |name: &str, x: f64| {
            if x > 0.0 && x.is_finite() {
                Ok(())
            } else {
                Err(EstimationError::Config(format!(
                    "{name} must be > 0, got {x}"
                )))
            }
        };
        let nonneg = |name: &str, x: f64| {
            if x >= 0.0 && x.is_finite() {
                Ok(())
            } else {
                Err(EstimationError::Config(format!(
                    "{name} must be ≥ 0, got {x}"
                )))
            }
        };
        nonneg(
            "imu.accel_noise_density",
            self.imu.accel_noise_density_m_s2_per_sqrt_hz,
        )?;
        nonneg(
            "imu.gyro_noise_density",
            self.imu.gyro_noise_density_rad_s_per_sqrt_hz,
        )?;
        nonneg(
            "imu.accel_bias_random_walk",
            self.imu.accel_bias_random_walk_m_s3_per_sqrt_hz,
        )?;
        nonneg(
            "imu.gyro_bias_random_walk",
            self.imu.gyro_bias_random_walk_rad_s2_per_sqrt_hz,
        )?;
        pos("mocap.pos_sigma_m", self.mocap.pos_sigma_m)?;
        pos("mocap.att_sigma_rad", self.mocap.att_sigma_rad)?;
        pos("gps.pos_sigma_m", self.gps.pos_sigma_m)?;
        pos("gps.vel_sigma_m_s", self.gps.vel_sigma_m_s)?;
        pos("baro.sigma_m", self.baro.sigma_m)?;
        nonneg(
            "baro.bias_random_walk",
            self.baro.bias_random_walk_m_per_sqrt_s,
        )?;
        pos("baro.init_bias_sigma_m", self.baro.init_bias_sigma_m)?;
        pos("init.vel_sigma_m_s", self.init.vel_sigma_m_s)?;
        pos("init.tilt_sigma_rad", self.init.tilt_sigma_rad)?;
        pos("init.yaw_sigma_rad", self.init.yaw_sigma_rad)?;
        pos(
            "init.accel_bias_sigma_m_s2",
            self.init.accel_bias_sigma_m_s2,
        )?;
        pos(
            "init.gyro_bias_sigma_rad_s",
            self.init.gyro_bias_sigma_rad_s,
        )?;
        if !(self.gate_probability > 0.0 && self.gate_probability < 1.0) {
            return Err(EstimationError::Config(format!(
                "gate_probability must be in (0, 1), got {}",
                self.gate_probability
            )));
        }
        pos("history_s", self.history_s)?;
        pos("max_imu_rate_hz", self.max_imu_rate_hz)?;
        pos("max_step_s", self.max_step_s)?;
        pos("dropout_gap_s", self.dropout_gap_s)?;
        pos("gravity_m_s2", self.gravity_m_s2)?;
        if self.measurement_buffer_len == 0 {
            return Err(EstimationError::Config(
                "measurement_buffer_len must be ≥ 1".into(),
            ));
        }
        let n = N as f64;
        let lambda = self.ut_alpha * self.ut_alpha * (n + self.ut_kappa) - n;
        if n + lambda <= 0.0 || !lambda.is_finite() {
            return Err(EstimationError::Config(
                "ut_alpha/ut_kappa give n + λ ≤ 0".into(),
            ));
        }
        let att_spread =
            (n + lambda).sqrt() * self.init.yaw_sigma_rad.max(self.init.tilt_sigma_rad);
        if att_spread >= std::f64::consts::PI {
            return Err(EstimationError::Config(format!(
                "initial attitude σ too large for the rotation-vector chart: sigma points at {att_spread:.2} rad ≥ π"
            )));
        }
        Ok(())
    }
}
