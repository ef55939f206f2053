//! State estimators.
//!
//! * [`ukf`]: the multi-sensor Unscented Kalman Filter (IMU propagation,
//!   motion capture / GPS / barometer updates, late-measurement replay).
//! * [`health`]: supervisor recommendation from the filter covariance.
//! * [`chi2`]: χ² CDF / quantiles for gating and consistency tests.

pub mod chi2;
pub mod health;
pub mod onboard_ukf;
pub mod ukf;

#[cfg(test)]
mod sim;

pub use health::{Health, HealthConfig};
pub use ukf::{
    BaroConfig, Cov, ErrVec, Estimate, EstimationError, FilterStats, GpsConfig, ImuInput,
    ImuNoiseConfig, InitConfig, MeasOutcome, MocapConfig, NominalState, RecoveryReport, Sensor,
    SensorCounters, Ukf, UkfConfig, UkfCore, UpdateReport,
};
pub mod mocap;
