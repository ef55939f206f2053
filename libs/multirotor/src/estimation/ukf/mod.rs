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
//! # Layout
//!
//! The derivations are documented beside the code that implements them; the
//! equation numbers (1)–(4) run through the modules in this order:
//!
//! * [`model`]: nominal and error state, `⊞`/`⊟` (1), the IMU-driven process
//!   model (2) and its discretised noise (4);
//! * [`propagation`]: the unscented propagation of the sigma points (3) and
//!   the sub-stepping between IMU samples;
//! * [`update`]: the measurement models (motion capture, GPS, barometer) and
//!   the gated unscented update;
//! * [`out_of_sequence`]: time stamps, the state history and the replay that
//!   fuses late measurements at their own stamp;
//! * [`config`]: noise models and tuning.
//!
//! This module holds the public filters, [`UkfCore`] (no time stamps) and
//! [`Ukf`] (time-stamped multi-sensor fusion), and re-exports every public
//! type at `estimation::ukf::*`.

use std::collections::VecDeque;

use nalgebra::{SMatrix, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_proto::plant_to_agent::{BaroSample, GpsSample, ImuSample, MocapSample};
use thiserror::Error;

use super::chi2;
use super::health::{self, Health, HealthConfig};
use crate::finite3;

pub mod config;
mod init;
pub mod model;
pub mod out_of_sequence;
pub mod propagation;
mod unscented;
pub mod update;

#[cfg(test)]
mod tests;

pub use config::{BaroConfig, GpsConfig, ImuNoiseConfig, InitConfig, MocapConfig, UkfConfig};
pub use model::{
    exp_rv, Cov, ErrVec, ImuInput, NominalState, IDX_BA, IDX_BB, IDX_BG, IDX_P, IDX_TH, IDX_V, N,
};
pub use update::{Sensor, UpdateReport};

use model::ProcessNoise;
use out_of_sequence::{BufferedMeas, MeasKind, Node, Status};
use unscented::UtWeights;

/// Two time stamps closer than this (s) are the same instant.
const T_EPS: f64 = 1e-9;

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

/// The first fused sample of a sensor after a dropout.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecoveryReport {
    pub sensor: Sensor,
    /// Length of the silence, s.
    pub gap_s: f64,
    pub update: UpdateReport,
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
}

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
}
