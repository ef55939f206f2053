//! Estimator health for the agent's supervisor: from the filter covariance
//! decide whether the vehicle may keep flying its mission, should hold
//! position, or should land.
//!
//! The criterion is the 1-σ length of the major axis of the position
//! uncertainty ellipsoid, `σ_max = √λ_max(P_pp)`, compared with two bounds.
//! Pure and stateless: the supervisor adds any hysteresis it wants.

use nalgebra::Matrix3;
use serde::{Deserialize, Serialize};

use super::ukf::{Cov, IDX_P};

/// Position-uncertainty bounds for the supervisor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct HealthConfig {
    /// Above this position σ (m) the agent should stop its mission and hold.
    pub hold_pos_sigma_m: f64,
    /// Above this position σ (m) the agent should land.
    pub land_pos_sigma_m: f64,
}

impl Default for HealthConfig {
    fn default() -> Self {
        Self {
            hold_pos_sigma_m: 0.25,
            land_pos_sigma_m: 1.0,
        }
    }
}

/// Supervisor recommendation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub enum Health {
    Nominal,
    HoldPosition,
    Land,
}

/// The 1-σ length of the major axis of a 3×3 position covariance (m);
/// `+∞` if it is not finite.
pub fn max_position_sigma_m(p_pos: &Matrix3<f64>) -> f64 {
    if p_pos.iter().any(|x| !x.is_finite()) {
        return f64::INFINITY;
    }
    let sym = 0.5 * (p_pos + p_pos.transpose());
    let eig = sym.symmetric_eigenvalues();
    eig.max().max(0.0).sqrt()
}

/// Health from a position covariance block.
pub fn assess_position(p_pos: &Matrix3<f64>, cfg: &HealthConfig) -> Health {
    let s = max_position_sigma_m(p_pos);
    if s.is_nan() || s > cfg.land_pos_sigma_m {
        Health::Land
    } else if s > cfg.hold_pos_sigma_m {
        Health::HoldPosition
    } else {
        Health::Nominal
    }
}

/// Health from the full filter error covariance.
pub fn assess(cov: &Cov, cfg: &HealthConfig) -> Health {
    let block: Matrix3<f64> = cov.fixed_view::<3, 3>(IDX_P, IDX_P).into_owned();
    assess_position(&block, cfg)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_and_major_axis() {
        let cfg = HealthConfig::default();
        let iso = |s: f64| Matrix3::identity() * s * s;
        assert_eq!(assess_position(&iso(0.01), &cfg), Health::Nominal);
        assert_eq!(assess_position(&iso(0.3), &cfg), Health::HoldPosition);
        assert_eq!(assess_position(&iso(1.5), &cfg), Health::Land);
        // Correlated x/y: diagonals 0.2² each, but the major axis is longer.
        let mut m = iso(0.2);
        m[(0, 1)] = 0.039;
        m[(1, 0)] = 0.039;
        assert!(max_position_sigma_m(&m) > 0.27);
        assert_eq!(assess_position(&m, &cfg), Health::HoldPosition);
        let mut bad = iso(0.01);
        bad[(2, 2)] = f64::NAN;
        assert_eq!(assess_position(&bad, &cfg), Health::Land);
    }
}
