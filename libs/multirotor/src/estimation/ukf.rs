//! Multi-sensor Unscented Kalman Filter on the rotation manifold for a
//! quadrotor: IMU-driven propagation, motion-capture / GPS / barometer
//! updates, time-stamp ordered fusion of late measurements.
//!
//! The architecture follows the multi-sensor UKF of Shen et al., "Multi-sensor
//! fusion for robust autonomous flight in indoor and outdoor environments with
//! a rotorcraft MAV", ICRA 2014 (and S. Shen's PhD thesis, UPenn 2014): the IMU
//! is the process input, the absolute sensors are updates, and delayed
//! measurements are fused at their own time stamp by keeping a short history
//! of states and re-propagating. The manifold treatment follows the
//! unscented quaternion estimator (USQUE) of Crassidis & Markley, "Unscented
//! filtering for spacecraft attitude estimation", JGCD 26(4), 2003; the
//! unscented transform is the scaled one of Julier & Uhlmann ("Unscented
//! filtering and nonlinear estimation", Proc. IEEE 92(3), 2004) with the
//! weights of Wan & van der Merwe (2000).
//!
//! # State
//!
//! Nominal state `x = (p, v, q, b_a, b_g, b_b)`: world position (m), world
//! velocity (m/s), attitude quaternion (body → world), accelerometer bias
//! (m/s², body), gyro bias (rad/s, body) and barometer bias (m). The error
//! state is 16-dimensional, ordered as the `IDX_*` constants:
//!
//! ```text
//! δx = [δp (3), δv (3), δθ (3), δb_a (3), δb_g (3), δb_b (1)]
//! p = p̂ + δp,  v = v̂ + δv,  q = q̂ ⊗ Exp(δθ),  b = b̂ + δb             (1)
//! ```
//!
//! **Attitude error parameterisation: the rotation vector δθ, applied on the
//! right (body frame).** Crassidis & Markley use generalised Rodrigues
//! parameters so that their sigma points never need a transcendental map;
//! here the rotation vector is preferred because (a) `Exp`/`Log` are exact and
//! available in `swarm_core::so3`, (b) the error covariance is then directly
//! in radians, i.e. in the same units as the motion-capture attitude noise, so
//! the mocap attitude residual `Log(q̂⁻¹ ⊗ q_m)` is linear in δθ with no
//! Jacobian scaling, and (c) it has no singularity below |δθ| = π (MRPs also
//! reach 2π, but Gibbs parameters blow up at π already). The price is that
//! sigma points must stay inside |δθ| < π: with the default UT scaling the
//! spread is √16·σ = 4σ, so attitude σ must stay below ~0.75 rad (see
//! [`UkfConfig::init`]).
//!
//! # Propagation (IMU as process input)
//!
//! For one step of length `Δt` with bias-corrected inputs `ω = ω_m − b_g`,
//! `f = f_m − b_a` (midpoint rule for attitude in the velocity increment):
//!
//! ```text
//! q⁺ = q ⊗ Exp(ω Δt)
//! a  = R(q ⊗ Exp(ω Δt/2)) f + g,     g = (0, 0, −9.81)
//! v⁺ = v + a Δt,   p⁺ = p + v Δt + ½ a Δt²,   biases constant            (2)
//! ```
//!
//! Between two IMU samples the input is linearly interpolated and evaluated
//! at the midpoint of each sub-step (trapezoidal rule for whole steps).
//! Every one of the 2n sigma points `χᵢ = x̂ ⊞ (±√(n+λ) Lᵢ)`, `L Lᵀ = P`, is
//! pushed through (2); the propagated centre point `χ₀⁺` is the chart origin,
//! errors are `eᵢ = χᵢ⁺ ⊟ χ₀⁺` (rotation part `Log(q₀⁺⁻¹ ⊗ qᵢ⁺)`), the mean
//! error is `ē = Σ wᵢ eᵢ` and the new nominal is `χ₀⁺ ⊞ ē` (one-step
//! averaging of the error vectors around the nominal, as in USQUE):
//!
//! ```text
//! P⁺ = Σᵢ w꜀ᵢ (eᵢ − ē)(eᵢ − ē)ᵀ + Q_d(Δt)                                (3)
//! ```
//!
//! The process noise is additive (Julier & Uhlmann's non-augmented form).
//! `Q_d` is the discretisation of the continuous white noises — accelerometer
//! and gyro noise densities σ_a, σ_g and bias random walks σ_ba, σ_bg, σ_bb
//! — through the chains `p ← v ← b_a` and `θ ← b_g` of the error dynamics
//! `δv̇ = −R δb_a − R n_a`, `δθ̇ = −δb_g − n_g`: the leading terms of Van Loan's
//! (1978) series for each block,
//!
//! ```text
//! Q_pp = (σ_a² Δt³/3 + σ_ba² Δt⁵/20) I   Q_pv = (σ_a² Δt²/2 + σ_ba² Δt⁴/8) I
//! Q_vv = (σ_a² Δt + σ_ba² Δt³/3) I       Q_pba = −R σ_ba² Δt³/6   Q_vba = −R σ_ba² Δt²/2
//! Q_θθ = (σ_g² Δt + σ_bg² Δt³/3) I       Q_θbg = −σ_bg² Δt²/2 I                        (4)
//! Q_ba = σ_ba² Δt I,  Q_bg = σ_bg² Δt I,  Q_bb = σ_bb² Δt
//! ```
//!
//! (the `−R ⌊f⌋× δθ` and `−⌊ω⌋× δθ` couplings of the noise are dropped; they
//! contribute at relative order `|f| Δt` and `|ω| Δt`, i.e. < 5 % at 200 Hz).
//!
//! # Updates
//!
//! All updates use the same unscented update: sigma points from `(x̂, P)`,
//! predicted measurements `zᵢ = h(χᵢ)`, `ẑ = Σ wᵢ zᵢ`,
//! `S = Σ w꜀ᵢ (zᵢ − ẑ)(zᵢ − ẑ)ᵀ + R`, `C = Σ w꜀ᵢ δxᵢ (zᵢ − ẑ)ᵀ`, `K = C S⁻¹`,
//! `δx = K (z − ẑ)`, `P ← P − K S Kᵀ`, then `x̂ ← x̂ ⊞ δx` and the reset
//! `P ← G P Gᵀ`, `G_θθ = I − ½⌊δθ⌋×` (Solà, "Quaternion kinematics for the
//! error-state Kalman filter", 2017, eq. 287). Measurement models:
//!
//! * motion capture (6-D): `h = [p; Log(q̂⁻¹ ⊗ q)]`, `z = [p_m; Log(q̂⁻¹ ⊗ q_m)]`
//!   (mocap attitude noise is modelled as `q_m = q ⊗ Exp(n)`, n body frame);
//! * GPS (6-D): `h = [p; v]` in the local world frame;
//! * barometer (1-D): `h = p_z + b_b`.
//!
//! Each update is gated by its normalised innovation squared
//! `d² = νᵀ S⁻¹ ν` against the χ² quantile of its dimension at
//! [`UkfConfig::gate_probability`] (tables in [`super::chi2`]). Because `S`
//! contains the propagated `P`, the gate widens honestly during a dropout.
//!
//! # Time stamps and late measurements
//!
//! The filter keeps a ring buffer of IMU nodes `(t, IMU sample, x̂, P)` — the
//! posterior at each IMU time — spanning at most [`UkfConfig::history_s`]
//! (default 0.5 s, and at most `history_s · max_imu_rate_hz + 2` nodes, so the
//! memory is fixed at construction: ≈2.2 kB per node, ≈1.1 MB by default), and
//! a sorted buffer of the measurements inside that window. A measurement with
//! stamp `t_m` inside the interval `(t_{k−1}, t_k]` is fused by restoring node
//! `k−1`, propagating to `t_m`, updating, and re-propagating through all later
//! IMU intervals while re-fusing the buffered measurements in time order. A
//! measurement older than the oldest node is rejected and counted
//! (`rejected_too_old`); one stamped after the latest IMU sample is held and
//! fused when the IMU passes its stamp. Gate decisions are made once, on first
//! fusion, and kept on replay (so counters stay meaningful and the replayed
//! trajectory equals in-order processing exactly).

use std::collections::VecDeque;

use nalgebra::{Cholesky, Matrix3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_proto::plant_to_agent::{BaroSample, GpsSample, ImuSample, MocapSample};
use thiserror::Error;

use super::chi2;
use super::health::{self, Health, HealthConfig};

/// Error-state dimension.
pub const N: usize = 16;
/// Number of non-central sigma points.
const NSIG: usize = 2 * N;
/// Error-state index of δp.
pub const IDX_P: usize = 0;
/// Error-state index of δv.
pub const IDX_V: usize = 3;
/// Error-state index of δθ.
pub const IDX_TH: usize = 6;
/// Error-state index of δb_a.
pub const IDX_BA: usize = 9;
/// Error-state index of δb_g.
pub const IDX_BG: usize = 12;
/// Error-state index of δb_b.
pub const IDX_BB: usize = 15;

/// Two time stamps closer than this (s) are the same instant.
const T_EPS: f64 = 1e-9;

/// Error-state covariance.
pub type Cov = SMatrix<f64, N, N>;
/// Error-state vector.
pub type ErrVec = SVector<f64, N>;

/// Errors of the estimator (bad input or numerical failure). Rejected
/// measurements are not errors; see [`MeasOutcome`].
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EstimationError {
    #[error("non-finite value in {0} sample")]
    NonFinite(&'static str),
    #[error("invalid quaternion in mocap sample")]
    BadQuaternion,
    #[error("IMU sample at t = {t} s is not after the previous one (t = {last} s)")]
    ImuNotMonotonic { t: f64, last: f64 },
    #[error("time step {0} s is not positive and finite")]
    BadTimeStep(f64),
    #[error("error covariance is not positive definite")]
    CovarianceNotPd,
    #[error("invalid configuration: {0}")]
    Config(String),
}

// ---------------------------------------------------------------------------
// Configuration
// ---------------------------------------------------------------------------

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
    /// first fused sample afterwards is reported in [`Ukf::last_recovery`].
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

// ---------------------------------------------------------------------------
// State, inputs, unscented core
// ---------------------------------------------------------------------------

/// `Exp(φ)` as a unit quaternion, with a Taylor series for |φ| < 0.01 rad
/// (truncation error < 3e-17) and `so3::exp` otherwise. A local helper:
/// `swarm_core::so3::exp` has no small-angle path, and this one removes the
/// sin/cos/sqrt from the per-sigma-point propagation.
#[inline]
pub fn exp_rv(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let t2 = phi.norm_squared();
    if t2 < 1e-4 {
        // cos(θ/2) = 1 − θ²/8 + θ⁴/384 − …,  sin(θ/2)/θ = ½ − θ²/48 + θ⁴/3840 − …
        let w = 1.0 - t2 / 8.0 + t2 * t2 / 384.0;
        let k = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0;
        UnitQuaternion::new_unchecked(Quaternion::new(w, phi.x * k, phi.y * k, phi.z * k))
    } else {
        so3::exp(phi)
    }
}

/// Nominal (full) state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalState {
    /// World position, m.
    pub p: Vector3<f64>,
    /// World velocity, m/s.
    pub v: Vector3<f64>,
    /// Attitude, body → world.
    pub q: UnitQuaternion<f64>,
    /// Accelerometer bias, m/s² (body).
    pub ba: Vector3<f64>,
    /// Gyro bias, rad/s (body).
    pub bg: Vector3<f64>,
    /// Barometer bias, m.
    pub bb: f64,
}

impl NominalState {
    /// A state at rest at the origin, level.
    pub fn identity() -> Self {
        Self {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            ba: Vector3::zeros(),
            bg: Vector3::zeros(),
            bb: 0.0,
        }
    }

    /// `x ⊞ δx`, eq. (1).
    #[inline]
    pub fn boxplus(&self, d: &ErrVec) -> Self {
        Self {
            p: self.p + d.fixed_rows::<3>(IDX_P),
            v: self.v + d.fixed_rows::<3>(IDX_V),
            q: self.q * exp_rv(&d.fixed_rows::<3>(IDX_TH).into_owned()),
            ba: self.ba + d.fixed_rows::<3>(IDX_BA),
            bg: self.bg + d.fixed_rows::<3>(IDX_BG),
            bb: self.bb + d[IDX_BB],
        }
    }

    /// `self ⊟ base`: the δx with `base ⊞ δx = self`.
    #[inline]
    pub fn boxminus(&self, base: &Self) -> ErrVec {
        let mut d = ErrVec::zeros();
        d.fixed_rows_mut::<3>(IDX_P).copy_from(&(self.p - base.p));
        d.fixed_rows_mut::<3>(IDX_V).copy_from(&(self.v - base.v));
        d.fixed_rows_mut::<3>(IDX_TH)
            .copy_from(&so3::log(&(base.q.inverse() * self.q)));
        d.fixed_rows_mut::<3>(IDX_BA)
            .copy_from(&(self.ba - base.ba));
        d.fixed_rows_mut::<3>(IDX_BG)
            .copy_from(&(self.bg - base.bg));
        d[IDX_BB] = self.bb - base.bb;
        d
    }
}

/// One IMU reading as filter input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    /// Specific force, m/s², body.
    pub accel: Vector3<f64>,
    /// Angular rate, rad/s, body.
    pub gyro: Vector3<f64>,
}

impl ImuInput {
    #[inline]
    fn lerp(&self, other: &Self, s: f64) -> Self {
        Self {
            accel: self.accel + (other.accel - self.accel) * s,
            gyro: self.gyro + (other.gyro - self.gyro) * s,
        }
    }
}

impl From<&ImuSample> for ImuInput {
    fn from(s: &ImuSample) -> Self {
        Self {
            accel: Vector3::from(s.accel),
            gyro: Vector3::from(s.gyro),
        }
    }
}

/// Which absolute sensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Sensor {
    Mocap,
    Gps,
    Baro,
}

/// Result of one unscented update.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UpdateReport {
    pub sensor: Sensor,
    /// Measurement time stamp, s.
    pub t: f64,
    /// Normalised innovation squared `νᵀ S⁻¹ ν`.
    pub nis: f64,
    /// Gate threshold used (∞ when re-fused on replay).
    pub gate: f64,
    pub accepted: bool,
    /// |δp| of the correction, m (0 if rejected).
    pub jump_pos_m: f64,
    /// |δθ| of the correction, rad.
    pub jump_att_rad: f64,
    /// Size of the position correction in prior σ: `√(δpᵀ P_pp⁻¹ δp)`.
    pub jump_pos_nsigma: f64,
}

/// The first fused sample of a sensor after a dropout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecoveryReport {
    pub sensor: Sensor,
    /// Length of the silence, s.
    pub gap_s: f64,
    pub update: UpdateReport,
}

/// Unscented-transform weights (Wan & van der Merwe 2000).
#[derive(Debug, Clone, Copy, PartialEq)]
struct UtWeights {
    /// √(n + λ).
    scale: f64,
    wm0: f64,
    wc0: f64,
    /// Weight of each non-central point (mean and covariance).
    wi: f64,
}

impl UtWeights {
    fn new(alpha: f64, beta: f64, kappa: f64) -> Self {
        let n = N as f64;
        let lambda = alpha * alpha * (n + kappa) - n;
        let wm0 = lambda / (n + lambda);
        Self {
            scale: (n + lambda).sqrt(),
            wm0,
            wc0: wm0 + 1.0 - alpha * alpha + beta,
            wi: 0.5 / (n + lambda),
        }
    }
}

/// Squared process-noise densities.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ProcessNoise {
    a2: f64,
    g2: f64,
    ba2: f64,
    bg2: f64,
    bb2: f64,
}

/// Plain Cholesky–Banachiewicz factorisation `A = L Lᵀ` of a symmetric
/// matrix (only the lower triangle of `a` is read); `None` if not positive
/// definite. Written out because, for 16×16, it is several times faster than
/// the generic nalgebra decomposition.
fn cholesky_lower(a: &Cov) -> Option<Cov> {
    let a = a.as_slice();
    let mut l = [0.0f64; N * N];
    for j in 0..N {
        // Column-major: element (r, c) at c * N + r.
        let mut d = a[j * N + j];
        for k in 0..j {
            let ljk = l[k * N + j];
            d -= ljk * ljk;
        }
        if d.is_nan() || d <= 0.0 || !d.is_finite() {
            return None;
        }
        let djj = d.sqrt();
        l[j * N + j] = djj;
        let inv = 1.0 / djj;
        for i in j + 1..N {
            let mut s = a[j * N + i];
            for k in 0..j {
                s -= l[k * N + i] * l[k * N + j];
            }
            l[j * N + i] = s * inv;
        }
    }
    Some(Cov::from_column_slice(&l))
}

/// `Σⱼ dⱼ dⱼᵀ` over the columns of `dev`, computing one triangle only.
fn gram(dev: &SMatrix<f64, N, NSIG>) -> Cov {
    let d = dev.as_slice();
    let mut p = [0.0f64; N * N];
    for c in d.chunks_exact(N) {
        for b in 0..N {
            let cb = c[b];
            let col = &mut p[b * N..(b + 1) * N];
            for a in b..N {
                col[a] += c[a] * cb;
            }
        }
    }
    for b in 0..N {
        for a in b + 1..N {
            p[a * N + b] = p[b * N + a];
        }
    }
    Cov::from_column_slice(&p)
}

/// Lower Cholesky factor of a (symmetrised) covariance, with a little
/// diagonal jitter as a last resort against round-off.
fn chol_lower(p: &Cov) -> Result<Cov, EstimationError> {
    let mut m = 0.5 * (p + p.transpose());
    if m.iter().any(|x| !x.is_finite()) {
        return Err(EstimationError::CovarianceNotPd);
    }
    let max_diag = m.diagonal().max().max(1e-300);
    let mut jitter = 1e-14 * max_diag;
    for _ in 0..4 {
        if let Some(l) = cholesky_lower(&m) {
            return Ok(l);
        }
        for i in 0..N {
            m[(i, i)] += jitter;
        }
        jitter *= 100.0;
    }
    Err(EstimationError::CovarianceNotPd)
}

/// The unscented filter proper: nominal state, covariance, propagation and
/// updates, with no notion of time stamps (see [`Ukf`] for those).
#[derive(Debug, Clone, PartialEq)]
pub struct UkfCore {
    x: NominalState,
    p: Cov,
    w: UtWeights,
    noise: ProcessNoise,
    gravity: Vector3<f64>,
    r_mocap: SMatrix<f64, 6, 6>,
    r_gps: SMatrix<f64, 6, 6>,
    r_baro: SMatrix<f64, 1, 1>,
}

impl UkfCore {
    /// A core at state `x` with covariance `p`.
    pub fn new(cfg: &UkfConfig, x: NominalState, p: Cov) -> Result<Self, EstimationError> {
        cfg.validate()?;
        let mut r_mocap = SMatrix::<f64, 6, 6>::zeros();
        let mut r_gps = SMatrix::<f64, 6, 6>::zeros();
        for i in 0..3 {
            r_mocap[(i, i)] = cfg.mocap.pos_sigma_m.powi(2);
            r_mocap[(i + 3, i + 3)] = cfg.mocap.att_sigma_rad.powi(2);
            r_gps[(i, i)] = cfg.gps.pos_sigma_m.powi(2);
            r_gps[(i + 3, i + 3)] = cfg.gps.vel_sigma_m_s.powi(2);
        }
        Ok(Self {
            x,
            p,
            w: UtWeights::new(cfg.ut_alpha, cfg.ut_beta, cfg.ut_kappa),
            noise: ProcessNoise {
                a2: cfg.imu.accel_noise_density_m_s2_per_sqrt_hz.powi(2),
                g2: cfg.imu.gyro_noise_density_rad_s_per_sqrt_hz.powi(2),
                ba2: cfg.imu.accel_bias_random_walk_m_s3_per_sqrt_hz.powi(2),
                bg2: cfg.imu.gyro_bias_random_walk_rad_s2_per_sqrt_hz.powi(2),
                bb2: cfg.baro.bias_random_walk_m_per_sqrt_s.powi(2),
            },
            gravity: Vector3::new(0.0, 0.0, -cfg.gravity_m_s2),
            r_mocap,
            r_gps,
            r_baro: SMatrix::<f64, 1, 1>::new(cfg.baro.sigma_m.powi(2)),
        })
    }

    /// Nominal state.
    pub fn state(&self) -> &NominalState {
        &self.x
    }

    /// Error-state covariance.
    pub fn covariance(&self) -> &Cov {
        &self.p
    }

    /// Overwrite state and covariance.
    pub fn set(&mut self, x: NominalState, p: Cov) {
        self.x = x;
        self.p = p;
    }

    /// Dynamics (2) for one sigma point.
    #[inline]
    fn f(&self, x: &NominalState, u: &ImuInput, dt: f64) -> NominalState {
        let w = u.gyro - x.bg;
        let fb = u.accel - x.ba;
        let half = exp_rv(&(w * (0.5 * dt)));
        let q_mid = x.q * half;
        let a = q_mid * fb + self.gravity;
        NominalState {
            p: x.p + x.v * dt + a * (0.5 * dt * dt),
            v: x.v + a * dt,
            q: q_mid * half,
            ba: x.ba,
            bg: x.bg,
            bb: x.bb,
        }
    }

    /// Discretised process noise (4).
    fn process_noise(&self, dt: f64) -> Cov {
        let n = &self.noise;
        let dt2 = dt * dt;
        let dt3 = dt2 * dt;
        let i3 = Matrix3::<f64>::identity();
        let r = so3::rot(&self.x.q);
        let mut q = Cov::zeros();
        let pp = n.a2 * dt3 / 3.0 + n.ba2 * dt3 * dt2 / 20.0;
        let pv = n.a2 * dt2 / 2.0 + n.ba2 * dt2 * dt2 / 8.0;
        let vv = n.a2 * dt + n.ba2 * dt3 / 3.0;
        let pba = r * (-n.ba2 * dt3 / 6.0);
        let vba = r * (-n.ba2 * dt2 / 2.0);
        let thth = n.g2 * dt + n.bg2 * dt3 / 3.0;
        let thbg = -n.bg2 * dt2 / 2.0;
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_P).copy_from(&(i3 * pp));
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_V).copy_from(&(i3 * pv));
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_P).copy_from(&(i3 * pv));
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_V).copy_from(&(i3 * vv));
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_BA).copy_from(&pba);
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_P)
            .copy_from(&pba.transpose());
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_BA).copy_from(&vba);
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_V)
            .copy_from(&vba.transpose());
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_BA)
            .copy_from(&(i3 * (n.ba2 * dt)));
        q.fixed_view_mut::<3, 3>(IDX_TH, IDX_TH)
            .copy_from(&(i3 * thth));
        q.fixed_view_mut::<3, 3>(IDX_TH, IDX_BG)
            .copy_from(&(i3 * thbg));
        q.fixed_view_mut::<3, 3>(IDX_BG, IDX_TH)
            .copy_from(&(i3 * thbg));
        q.fixed_view_mut::<3, 3>(IDX_BG, IDX_BG)
            .copy_from(&(i3 * (n.bg2 * dt)));
        q[(IDX_BB, IDX_BB)] = n.bb2 * dt;
        q
    }

    /// Unscented propagation over `dt` with IMU input `u`, eqs. (2)–(4).
    pub fn predict(&mut self, u: &ImuInput, dt: f64) -> Result<(), EstimationError> {
        if dt.is_nan() || dt <= 0.0 || !dt.is_finite() {
            return Err(EstimationError::BadTimeStep(dt));
        }
        let l = chol_lower(&self.p)? * self.w.scale;
        let x0 = self.f(&self.x, u, dt);
        let mut dev = SMatrix::<f64, N, NSIG>::zeros();
        let mut mean = ErrVec::zeros();
        for i in 0..N {
            let col: ErrVec = l.column(i).into_owned();
            let ep = self.f(&self.x.boxplus(&col), u, dt).boxminus(&x0);
            let em = self.f(&self.x.boxplus(&(-col)), u, dt).boxminus(&x0);
            mean += ep + em;
            dev.set_column(i, &ep);
            dev.set_column(N + i, &em);
        }
        mean *= self.w.wi;
        for mut c in dev.column_iter_mut() {
            c -= mean;
        }
        let mut p = gram(&dev) * self.w.wi + mean * mean.transpose() * self.w.wc0;
        p += self.process_noise(dt);
        self.x = x0.boxplus(&mean);
        self.p = 0.5 * (p + p.transpose());
        Ok(())
    }

    /// Generic unscented update for an `M`-dimensional measurement `z` with
    /// model `h` and noise `r`; rejected (state untouched) if NIS > `gate`.
    fn ut_update<const M: usize>(
        &mut self,
        sensor: Sensor,
        t: f64,
        h: impl Fn(&NominalState) -> SVector<f64, M>,
        z: &SVector<f64, M>,
        r: &SMatrix<f64, M, M>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let l = chol_lower(&self.p)? * self.w.scale;
        let z0 = h(&self.x);
        let mut zp = SMatrix::<f64, M, NSIG>::zeros();
        let mut zhat = z0 * self.w.wm0;
        for i in 0..N {
            let col: ErrVec = l.column(i).into_owned();
            let a = h(&self.x.boxplus(&col));
            let b = h(&self.x.boxplus(&(-col)));
            zhat += (a + b) * self.w.wi;
            zp.set_column(i, &a);
            zp.set_column(N + i, &b);
        }
        let d0 = z0 - zhat;
        let mut s = d0 * d0.transpose() * self.w.wc0 + r;
        // Cross covariance: the error of sigma point ±i is ±Lᵢ, so
        // C = Σᵢ wᵢ Lᵢ (zᵢ⁺ − zᵢ⁻)ᵀ = wᵢ L Dᵀ (the ẑ terms cancel).
        let mut dz = SMatrix::<f64, M, N>::zeros();
        for i in 0..N {
            dz.set_column(i, &(zp.column(i) - zp.column(N + i)));
        }
        let c = l * dz.transpose() * self.w.wi;
        for mut col in zp.column_iter_mut() {
            col -= zhat;
        }
        s += zp * zp.transpose() * self.w.wi;
        let s = 0.5 * (s + s.transpose());
        let nu = z - zhat;
        let chol_s = Cholesky::new(s).ok_or(EstimationError::CovarianceNotPd)?;
        let nis = nu.dot(&chol_s.solve(&nu));
        if !nis.is_finite() {
            return Err(EstimationError::CovarianceNotPd);
        }
        let mut report = UpdateReport {
            sensor,
            t,
            nis,
            gate,
            accepted: false,
            jump_pos_m: 0.0,
            jump_att_rad: 0.0,
            jump_pos_nsigma: 0.0,
        };
        if nis > gate {
            return Ok(report);
        }
        // K = C S⁻¹  ⇔  Kᵀ = S⁻¹ Cᵀ.
        let k = chol_s.solve(&c.transpose()).transpose();
        let dx = k * nu;
        let dp: Vector3<f64> = dx.fixed_rows::<3>(IDX_P).into_owned();
        let dth: Vector3<f64> = dx.fixed_rows::<3>(IDX_TH).into_owned();
        let ppp: Matrix3<f64> = self.p.fixed_view::<3, 3>(IDX_P, IDX_P).into_owned();
        report.jump_pos_nsigma = Cholesky::new(ppp)
            .map(|ch| dp.dot(&ch.solve(&dp)).max(0.0).sqrt())
            .unwrap_or(f64::INFINITY);
        report.jump_pos_m = dp.norm();
        report.jump_att_rad = dth.norm();
        report.accepted = true;
        // P − K S Kᵀ = P − C Kᵀ.
        let mut p = self.p - c * k.transpose();
        // Reset Jacobian for the right-perturbed rotation vector, applied to
        // the attitude rows and columns only: P ← G P Gᵀ.
        let g = Matrix3::identity() - so3::hat(&dth) * 0.5;
        let rows = g * p.fixed_rows::<3>(IDX_TH);
        p.fixed_rows_mut::<3>(IDX_TH).copy_from(&rows);
        let cols = p.fixed_columns::<3>(IDX_TH) * g.transpose();
        p.fixed_columns_mut::<3>(IDX_TH).copy_from(&cols);
        self.p = 0.5 * (p + p.transpose());
        self.x = self.x.boxplus(&dx);
        Ok(report)
    }

    /// Motion-capture pose update (6-D).
    pub fn update_mocap(
        &mut self,
        t: f64,
        p_m: &Vector3<f64>,
        q_m: &UnitQuaternion<f64>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let q_inv = self.x.q.inverse();
        let h = move |x: &NominalState| {
            let mut z = SVector::<f64, 6>::zeros();
            z.fixed_rows_mut::<3>(0).copy_from(&x.p);
            z.fixed_rows_mut::<3>(3)
                .copy_from(&so3::log(&(q_inv * x.q)));
            z
        };
        let mut z = SVector::<f64, 6>::zeros();
        z.fixed_rows_mut::<3>(0).copy_from(p_m);
        z.fixed_rows_mut::<3>(3)
            .copy_from(&so3::log(&(q_inv * q_m)));
        let r = self.r_mocap;
        self.ut_update(Sensor::Mocap, t, h, &z, &r, gate)
    }

    /// GPS position + velocity update (6-D).
    pub fn update_gps(
        &mut self,
        t: f64,
        p_m: &Vector3<f64>,
        v_m: &Vector3<f64>,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let h = |x: &NominalState| {
            let mut z = SVector::<f64, 6>::zeros();
            z.fixed_rows_mut::<3>(0).copy_from(&x.p);
            z.fixed_rows_mut::<3>(3).copy_from(&x.v);
            z
        };
        let mut z = SVector::<f64, 6>::zeros();
        z.fixed_rows_mut::<3>(0).copy_from(p_m);
        z.fixed_rows_mut::<3>(3).copy_from(v_m);
        let r = self.r_gps;
        self.ut_update(Sensor::Gps, t, h, &z, &r, gate)
    }

    /// Barometric altitude update (1-D).
    pub fn update_baro(
        &mut self,
        t: f64,
        z_m: f64,
        gate: f64,
    ) -> Result<UpdateReport, EstimationError> {
        let h = |x: &NominalState| SVector::<f64, 1>::new(x.p.z + x.bb);
        let r = self.r_baro;
        self.ut_update(Sensor::Baro, t, h, &SVector::<f64, 1>::new(z_m), &r, gate)
    }
}

// ---------------------------------------------------------------------------
// Time-stamped multi-sensor filter
// ---------------------------------------------------------------------------

/// Per-sensor counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SensorCounters {
    pub received: u64,
    pub fused: u64,
    /// Rejected by the χ² gate.
    pub rejected_gate: u64,
    /// Older than the history buffer.
    pub rejected_too_old: u64,
    /// Received before the filter was initialised (and not used to initialise).
    pub before_init: u64,
    /// Evicted from a full measurement buffer before being fused.
    pub dropped_buffer_full: u64,
}

/// All counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FilterStats {
    pub mocap: SensorCounters,
    pub gps: SensorCounters,
    pub baro: SensorCounters,
    /// IMU samples refused (non-monotonic stamps or non-finite values).
    pub imu_rejected: u64,
    /// Re-propagations triggered by late measurements.
    pub replays: u64,
    /// IMU intervals re-propagated in total.
    pub replayed_intervals: u64,
}

impl FilterStats {
    fn sensor_mut(&mut self, s: Sensor) -> &mut SensorCounters {
        match s {
            Sensor::Mocap => &mut self.mocap,
            Sensor::Gps => &mut self.gps,
            Sensor::Baro => &mut self.baro,
        }
    }
}

/// What happened to a pushed measurement.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum MeasOutcome {
    /// The filter was initialised from this sample.
    Initialised,
    /// Filter not initialised yet and this sample cannot initialise it.
    NotInitialised,
    /// Fused (possibly after re-propagation).
    Fused { nis: f64 },
    /// Rejected by the χ² gate.
    Rejected { nis: f64 },
    /// Older than the history buffer; rejected.
    TooOld,
    /// Stamped after the latest IMU sample; held until the IMU passes it.
    Pending,
}

/// Current estimate, at the time of the latest IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of the estimate, s.
    pub t: f64,
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    /// Bias-corrected body rate from the latest gyro sample, rad/s.
    pub omega_body_rad_s: Vector3<f64>,
    pub accel_bias_m_s2: Vector3<f64>,
    pub gyro_bias_rad_s: Vector3<f64>,
    pub baro_bias_m: f64,
    /// 1-σ of position, m (diagonal of P).
    pub pos_sigma_m: Vector3<f64>,
    /// 1-σ of velocity, m/s.
    pub vel_sigma_m_s: Vector3<f64>,
    /// 1-σ of the body-frame attitude error, rad.
    pub att_sigma_rad: Vector3<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum MeasKind {
    Mocap {
        p: Vector3<f64>,
        q: UnitQuaternion<f64>,
    },
    Gps {
        p: Vector3<f64>,
        v: Vector3<f64>,
    },
    Baro {
        z: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Status {
    Pending,
    Accepted,
    Rejected,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct BufferedMeas {
    t: f64,
    kind: MeasKind,
    status: Status,
    nis: f64,
}

impl BufferedMeas {
    fn sensor(&self) -> Sensor {
        match self.kind {
            MeasKind::Mocap { .. } => Sensor::Mocap,
            MeasKind::Gps { .. } => Sensor::Gps,
            MeasKind::Baro { .. } => Sensor::Baro,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Node {
    t: f64,
    imu: ImuInput,
    x: NominalState,
    p: Cov,
}

/// The multi-sensor UKF with time-stamp handling. Feed it samples in
/// arrival order with [`Ukf::push_imu`], [`Ukf::push_mocap`],
/// [`Ukf::push_gps`], [`Ukf::push_baro`]; read [`Ukf::estimate`].
#[derive(Debug, Clone)]
pub struct Ukf {
    cfg: UkfConfig,
    gates: [f64; 6],
    core: UkfCore,
    initialised: bool,
    /// Node 0 was created before any IMU sample; patch its input.
    node0_needs_imu: bool,
    nodes: VecDeque<Node>,
    node_cap: usize,
    meas: VecDeque<BufferedMeas>,
    last_imu: Option<(f64, ImuInput)>,
    last_fused_t: [Option<f64>; 3],
    stats: FilterStats,
    last_update: Option<UpdateReport>,
    last_recovery: Option<RecoveryReport>,
}

fn sensor_index(s: Sensor) -> usize {
    match s {
        Sensor::Mocap => 0,
        Sensor::Gps => 1,
        Sensor::Baro => 2,
    }
}

fn finite3(a: &[f64; 3]) -> bool {
    a.iter().all(|x| x.is_finite())
}

impl Ukf {
    /// A new, uninitialised filter. All buffers are allocated here.
    pub fn new(cfg: UkfConfig) -> Result<Self, EstimationError> {
        cfg.validate()?;
        let node_cap = (cfg.history_s * cfg.max_imu_rate_hz).ceil() as usize + 2;
        Ok(Self {
            gates: chi2::gate_thresholds(cfg.gate_probability),
            core: UkfCore::new(&cfg, NominalState::identity(), Cov::identity())?,
            initialised: false,
            node0_needs_imu: false,
            nodes: VecDeque::with_capacity(node_cap),
            node_cap,
            meas: VecDeque::with_capacity(cfg.measurement_buffer_len),
            last_imu: None,
            last_fused_t: [None; 3],
            stats: FilterStats::default(),
            last_update: None,
            last_recovery: None,
            cfg,
        })
    }

    /// Configuration in use.
    pub fn config(&self) -> &UkfConfig {
        &self.cfg
    }

    /// χ² gate thresholds for innovation dimensions 1..=6.
    pub fn gate_thresholds(&self) -> &[f64; 6] {
        &self.gates
    }

    pub fn is_initialised(&self) -> bool {
        self.initialised
    }

    /// Forget everything (keeps the configuration and counters).
    pub fn reset(&mut self) {
        self.initialised = false;
        self.node0_needs_imu = false;
        self.nodes.clear();
        self.meas.clear();
        self.last_fused_t = [None; 3];
    }

    pub fn stats(&self) -> &FilterStats {
        &self.stats
    }

    /// Report of the latest first-time fusion attempt (accepted or rejected).
    pub fn last_update(&self) -> Option<&UpdateReport> {
        self.last_update.as_ref()
    }

    /// Report of the latest first sample after a sensor dropout.
    pub fn last_recovery(&self) -> Option<&RecoveryReport> {
        self.last_recovery.as_ref()
    }

    /// Time of the current estimate (latest IMU node), if initialised.
    pub fn time(&self) -> Option<f64> {
        self.nodes.back().map(|n| n.t)
    }

    /// Current nominal state.
    pub fn state(&self) -> Option<&NominalState> {
        self.initialised.then(|| self.core.state())
    }

    /// Full 16×16 error-state covariance (order of the `IDX_*` constants).
    pub fn covariance(&self) -> Option<&Cov> {
        self.initialised.then(|| self.core.covariance())
    }

    /// Supervisor recommendation from the current covariance (`Land` if not
    /// initialised).
    pub fn health(&self, cfg: &HealthConfig) -> Health {
        match self.covariance() {
            Some(p) => health::assess(p, cfg),
            None => Health::Land,
        }
    }

    /// Current estimate.
    pub fn estimate(&self) -> Option<Estimate> {
        let t = self.time()?;
        let x = self.state()?;
        let p = self.core.covariance();
        let sig = |i: usize| {
            Vector3::new(
                p[(i, i)].sqrt(),
                p[(i + 1, i + 1)].sqrt(),
                p[(i + 2, i + 2)].sqrt(),
            )
        };
        let omega = self
            .last_imu
            .map(|(_, u)| u.gyro - x.bg)
            .unwrap_or_else(Vector3::zeros);
        Some(Estimate {
            t,
            p: x.p,
            v: x.v,
            q: x.q,
            omega_body_rad_s: omega,
            accel_bias_m_s2: x.ba,
            gyro_bias_rad_s: x.bg,
            baro_bias_m: x.bb,
            pos_sigma_m: sig(IDX_P),
            vel_sigma_m_s: sig(IDX_V),
            att_sigma_rad: sig(IDX_TH),
        })
    }

    /// Feed one IMU sample (stamps strictly increasing). Propagates the
    /// estimate to `s.t`, fusing any held measurements on the way.
    pub fn push_imu(&mut self, s: &ImuSample) -> Result<(), EstimationError> {
        if !s.t.is_finite() || !finite3(&s.accel) || !finite3(&s.gyro) {
            self.stats.imu_rejected += 1;
            return Err(EstimationError::NonFinite("IMU"));
        }
        let last_t = self
            .nodes
            .back()
            .map(|n| n.t)
            .or(self.last_imu.map(|(t, _)| t));
        if let Some(last) = last_t {
            if s.t <= last + T_EPS {
                self.stats.imu_rejected += 1;
                return Err(EstimationError::ImuNotMonotonic { t: s.t, last });
            }
        }
        let u = ImuInput::from(s);
        self.last_imu = Some((s.t, u));
        if !self.initialised {
            return Ok(());
        }
        if self.node0_needs_imu && self.nodes.len() == 1 {
            if let Some(n0) = self.nodes.front_mut() {
                n0.imu = u;
            }
        }
        self.node0_needs_imu = false;
        let Some(prev) = self.nodes.back().map(|n| (n.t, n.imu)) else {
            return Ok(());
        };
        self.run_interval(prev.0, &prev.1, s.t, &u)?;
        if self.nodes.len() >= self.node_cap {
            self.nodes.pop_front();
        }
        self.nodes.push_back(Node {
            t: s.t,
            imu: u,
            x: *self.core.state(),
            p: *self.core.covariance(),
        });
        while self.nodes.len() > 1
            && self
                .nodes
                .front()
                .is_some_and(|n| s.t - n.t > self.cfg.history_s)
        {
            self.nodes.pop_front();
        }
        if let Some(t0) = self.nodes.front().map(|n| n.t) {
            while self.meas.front().is_some_and(|m| m.t <= t0 + T_EPS) {
                self.meas.pop_front();
            }
        }
        Ok(())
    }

    /// Feed a motion-capture pose.
    pub fn push_mocap(&mut self, s: &MocapSample) -> Result<MeasOutcome, EstimationError> {
        if !s.t.is_finite() || !finite3(&s.p) || s.q_wxyz.iter().any(|x| !x.is_finite()) {
            return Err(EstimationError::NonFinite("mocap"));
        }
        let q = so3::quat_from_wxyz(s.q_wxyz).ok_or(EstimationError::BadQuaternion)?;
        let m = BufferedMeas {
            t: s.t,
            kind: MeasKind::Mocap {
                p: Vector3::from(s.p),
                q,
            },
            status: Status::Pending,
            nis: f64::NAN,
        };
        self.push_meas(m)
    }

    /// Feed a GPS fix (local world frame).
    pub fn push_gps(&mut self, s: &GpsSample) -> Result<MeasOutcome, EstimationError> {
        if !s.t.is_finite() || !finite3(&s.p) || !finite3(&s.v) {
            return Err(EstimationError::NonFinite("GPS"));
        }
        let m = BufferedMeas {
            t: s.t,
            kind: MeasKind::Gps {
                p: Vector3::from(s.p),
                v: Vector3::from(s.v),
            },
            status: Status::Pending,
            nis: f64::NAN,
        };
        self.push_meas(m)
    }

    /// Feed a barometric altitude.
    pub fn push_baro(&mut self, s: &BaroSample) -> Result<MeasOutcome, EstimationError> {
        if !s.t.is_finite() || !s.z.is_finite() {
            return Err(EstimationError::NonFinite("baro"));
        }
        let m = BufferedMeas {
            t: s.t,
            kind: MeasKind::Baro { z: s.z },
            status: Status::Pending,
            nis: f64::NAN,
        };
        self.push_meas(m)
    }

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
    fn try_init(&mut self, m: &BufferedMeas) -> Result<bool, EstimationError> {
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

    fn push_meas(&mut self, m: BufferedMeas) -> Result<MeasOutcome, EstimationError> {
        let sensor = m.sensor();
        self.stats.sensor_mut(sensor).received += 1;
        if !self.initialised {
            if self.try_init(&m)? {
                self.stats.sensor_mut(sensor).fused += 1;
                return Ok(MeasOutcome::Initialised);
            }
            self.stats.sensor_mut(sensor).before_init += 1;
            return Ok(MeasOutcome::NotInitialised);
        }
        let (Some(t_front), Some(t_now)) = (
            self.nodes.front().map(|n| n.t),
            self.nodes.back().map(|n| n.t),
        ) else {
            return Ok(MeasOutcome::NotInitialised);
        };
        if m.t <= t_front + T_EPS {
            self.stats.sensor_mut(sensor).rejected_too_old += 1;
            return Ok(MeasOutcome::TooOld);
        }
        if self.meas.len() >= self.cfg.measurement_buffer_len {
            if let Some(old) = self.meas.pop_front() {
                if old.status == Status::Pending {
                    self.stats.sensor_mut(old.sensor()).dropped_buffer_full += 1;
                }
            }
        }
        let idx = self.meas.partition_point(|b| b.t <= m.t);
        self.meas.insert(idx, m);
        if m.t > t_now + T_EPS {
            return Ok(MeasOutcome::Pending);
        }
        if (m.t - t_now).abs() <= T_EPS && idx + 1 == self.meas.len() {
            // At the current instant and last in order: fuse in place.
            let mut b = self.meas[idx];
            self.fuse(&mut b)?;
            self.meas[idx] = b;
            if let Some(n) = self.nodes.back_mut() {
                n.x = *self.core.state();
                n.p = *self.core.covariance();
            }
        } else {
            // Late: restore the node before t_m and re-propagate.
            let k = self.nodes.partition_point(|n| n.t < m.t - T_EPS).max(1);
            self.replay_from(k)?;
        }
        let b = self.meas[idx];
        Ok(match b.status {
            Status::Accepted => MeasOutcome::Fused { nis: b.nis },
            Status::Rejected => MeasOutcome::Rejected { nis: b.nis },
            Status::Pending => MeasOutcome::Pending,
        })
    }

    /// Recompute nodes `k..` from node `k − 1`.
    fn replay_from(&mut self, k: usize) -> Result<(), EstimationError> {
        let Some(start) = self.nodes.get(k - 1).copied() else {
            return Ok(());
        };
        self.stats.replays += 1;
        self.core.set(start.x, start.p);
        for j in k..self.nodes.len() {
            let (t0, u0) = (self.nodes[j - 1].t, self.nodes[j - 1].imu);
            let (t1, u1) = (self.nodes[j].t, self.nodes[j].imu);
            self.run_interval(t0, &u0, t1, &u1)?;
            let n = &mut self.nodes[j];
            n.x = *self.core.state();
            n.p = *self.core.covariance();
            self.stats.replayed_intervals += 1;
        }
        Ok(())
    }

    /// Propagate the core from `t0` to `t1` (IMU `u0` at `t0`, `u1` at `t1`),
    /// fusing buffered measurements stamped in `(t0, t1]` in time order.
    fn run_interval(
        &mut self,
        t0: f64,
        u0: &ImuInput,
        t1: f64,
        u1: &ImuInput,
    ) -> Result<(), EstimationError> {
        let mut t = t0;
        let mut i = self.meas.partition_point(|m| m.t <= t0 + T_EPS);
        while i < self.meas.len() && self.meas[i].t <= t1 + T_EPS {
            let tm = self.meas[i].t.clamp(t, t1);
            self.advance(t, tm, t0, u0, t1, u1)?;
            t = tm;
            let mut b = self.meas[i];
            self.fuse(&mut b)?;
            self.meas[i] = b;
            i += 1;
        }
        self.advance(t, t1, t0, u0, t1, u1)
    }

    /// Propagate from `ta` to `tb` inside the IMU interval `[t0, t1]`, in
    /// sub-steps of at most `max_step_s`, input interpolated at midpoints.
    fn advance(
        &mut self,
        ta: f64,
        tb: f64,
        t0: f64,
        u0: &ImuInput,
        t1: f64,
        u1: &ImuInput,
    ) -> Result<(), EstimationError> {
        let span = tb - ta;
        if span <= T_EPS {
            return Ok(());
        }
        let steps = (span / self.cfg.max_step_s).ceil().max(1.0);
        let h = span / steps;
        let len = (t1 - t0).max(T_EPS);
        for i in 0..steps as usize {
            let mid = ta + (i as f64 + 0.5) * h;
            let u = u0.lerp(u1, ((mid - t0) / len).clamp(0.0, 1.0));
            self.core.predict(&u, h)?;
        }
        Ok(())
    }

    /// Fuse one buffered measurement into the core at the current time.
    fn fuse(&mut self, b: &mut BufferedMeas) -> Result<(), EstimationError> {
        let first = b.status == Status::Pending;
        if b.status == Status::Rejected {
            return Ok(());
        }
        let sensor = b.sensor();
        let dim = match b.kind {
            MeasKind::Baro { .. } => 1,
            _ => 6,
        };
        let gate = if first {
            self.gates[dim - 1]
        } else {
            f64::INFINITY
        };
        let report = match b.kind {
            MeasKind::Mocap { p, q } => self.core.update_mocap(b.t, &p, &q, gate)?,
            MeasKind::Gps { p, v } => self.core.update_gps(b.t, &p, &v, gate)?,
            MeasKind::Baro { z } => self.core.update_baro(b.t, z, gate)?,
        };
        if first {
            b.nis = report.nis;
            let si = sensor_index(sensor);
            if report.accepted {
                b.status = Status::Accepted;
                self.stats.sensor_mut(sensor).fused += 1;
                if let Some(last) = self.last_fused_t[si] {
                    let gap = b.t - last;
                    if gap > self.cfg.dropout_gap_s {
                        self.last_recovery = Some(RecoveryReport {
                            sensor,
                            gap_s: gap,
                            update: report,
                        });
                    }
                }
                self.last_fused_t[si] = Some(self.last_fused_t[si].map_or(b.t, |l| l.max(b.t)));
            } else {
                b.status = Status::Rejected;
                self.stats.sensor_mut(sensor).rejected_gate += 1;
            }
            self.last_update = Some(report);
        }
        Ok(())
    }
}
