//! Parameters of the formation behaviour, every one with its unit. Meant to
//! be embedded in the scenario file (`[formation]` table); unknown keys are
//! rejected and [`FormationConfig::validate`] refuses values that cannot
//! take effect.

use serde::Deserialize;

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FormationConfig {
    /// Robot radius `R`, m. Pairs must stay ≥ `2R` apart.
    pub robot_radius_m: f64,
    /// Extra distance the safety filter keeps on top of `2R`, m: the barrier
    /// uses `D_s = 2R + safety_margin_m` to absorb tracking lag and message age.
    pub safety_margin_m: f64,
    /// Sensing / communication range, m: neighbours farther away are ignored.
    /// Also the side of the spatial cells of the neighbour keys.
    pub sensing_range_m: f64,
    /// Speed limit of the formation law relative to the centre's velocity, m/s.
    pub v_max_mps: f64,
    /// Acceleration limit, per axis, m/s² (the safety filter's `α`).
    pub a_max_mps2: f64,
    /// Position gain of the formation law (error → velocity), 1/s.
    pub k_p_per_s: f64,
    /// Velocity gain (velocity error → acceleration), 1/s.
    pub k_v_per_s: f64,
    /// Gain of the neighbour-separation term (seed: `S_ij = X_j − X_i` kept
    /// at the desired value), 1/s. 0 disables it.
    pub k_sep_per_s: f64,
    /// Consensus gain of the centre estimate, 1/s.
    pub k_center_per_s: f64,
    /// Consensus gain of the centre-velocity estimate, 1/s.
    pub k_center_vel_per_s: f64,
    /// Class-K gain `κ` of the barrier condition `ḣ ≥ −κ h`, 1/s.
    pub cbf_kappa_per_s: f64,
    /// Smallest decrease of the sum of squared distances for a goal swap or
    /// a move to a free slot, m² (hysteresis against chattering).
    pub swap_hysteresis_m2: f64,
    /// A slot not re-announced by its claimant for this long is free, s.
    pub occupancy_expiry_s: f64,
    /// The layout changes to a new group size only after the estimate has
    /// held it this long, s (must exceed `occupancy_expiry_s`).
    pub layout_hold_s: f64,
    /// Neighbour states older than this are dropped, s.
    pub neighbour_timeout_s: f64,
}

impl Default for FormationConfig {
    fn default() -> Self {
        Self {
            robot_radius_m: 0.15,
            safety_margin_m: 0.06,
            sensing_range_m: 2.5,
            v_max_mps: 1.5,
            a_max_mps2: 3.0,
            k_p_per_s: 1.5,
            k_v_per_s: 4.0,
            k_sep_per_s: 0.5,
            k_center_per_s: 50.0,
            k_center_vel_per_s: 50.0,
            cbf_kappa_per_s: 3.0,
            swap_hysteresis_m2: 0.01,
            occupancy_expiry_s: 0.4,
            layout_hold_s: 0.6,
            neighbour_timeout_s: 0.25,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormationConfigError {
    #[error("{0} must be finite and > 0")]
    NotPositive(&'static str),
    #[error("{0} must be finite and ≥ 0")]
    Negative(&'static str),
    #[error("sensing_range_m must exceed the safe distance 2R + margin")]
    RangeTooShort,
    #[error("layout_hold_s must exceed occupancy_expiry_s (else a goal change flips the layout)")]
    HoldTooShort,
}

impl FormationConfig {
    /// Safe distance of the barrier `D_s = 2R + margin`, m.
    pub fn safe_distance_m(&self) -> f64 {
        2.0 * self.robot_radius_m + self.safety_margin_m
    }

    pub fn validate(&self) -> Result<(), FormationConfigError> {
        use FormationConfigError::*;
        let pos = [
            ("robot_radius_m", self.robot_radius_m),
            ("sensing_range_m", self.sensing_range_m),
            ("v_max_mps", self.v_max_mps),
            ("a_max_mps2", self.a_max_mps2),
            ("k_p_per_s", self.k_p_per_s),
            ("k_v_per_s", self.k_v_per_s),
            ("k_center_per_s", self.k_center_per_s),
            ("k_center_vel_per_s", self.k_center_vel_per_s),
            ("cbf_kappa_per_s", self.cbf_kappa_per_s),
            ("occupancy_expiry_s", self.occupancy_expiry_s),
            ("layout_hold_s", self.layout_hold_s),
            ("neighbour_timeout_s", self.neighbour_timeout_s),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(NotPositive(name));
            }
        }
        for (name, v) in [
            ("safety_margin_m", self.safety_margin_m),
            ("k_sep_per_s", self.k_sep_per_s),
            ("swap_hysteresis_m2", self.swap_hysteresis_m2),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Negative(name));
            }
        }
        if self.sensing_range_m <= self.safe_distance_m() {
            return Err(RangeTooShort);
        }
        if self.layout_hold_s <= self.occupancy_expiry_s {
            return Err(HoldTooShort);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_valid_and_toml_partial() {
        FormationConfig::default().validate().unwrap();
        let c: FormationConfig = toml::from_str("robot_radius_m = 0.2\nv_max_mps = 1.0").unwrap();
        assert_eq!(c.robot_radius_m, 0.2);
        assert_eq!(c.k_p_per_s, FormationConfig::default().k_p_per_s);
        assert!(toml::from_str::<FormationConfig>("radius = 1").is_err());
        let bad = FormationConfig {
            layout_hold_s: 0.1,
            ..Default::default()
        };
        assert_eq!(bad.validate(), Err(FormationConfigError::HoldTooShort));
        let bad = FormationConfig {
            a_max_mps2: f64::NAN,
            ..Default::default()
        };
        assert!(bad.validate().is_err());
    }
}
