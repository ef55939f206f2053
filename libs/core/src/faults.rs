//! Sensor faults injected by the plant (a scenario's `[faults]` table):
//! dropouts for a time window, GPS outliers (jumps), a biased gyro and extra
//! white noise, each for all vehicles or a list of ids. Pure data and
//! queries; the plant's sensor models apply them.
//!
//! ```toml
//! [[faults.dropouts]]      # no samples of `sensor` for t in [start_s, end_s)
//! sensor = "mocap"         # imu | mocap | gps | baro
//! start_s = 3.0
//! end_s = 4.5
//! ids = [0, 2]             # vehicles (empty or absent: every vehicle)
//! [[faults.gps_outliers]]  # GPS position jumps by offset_m at at_s
//! at_s = 5.0
//! offset_m = [4.0, -3.0, 0.0]
//! duration_s = 0.0         # 0: only the first fix at or after at_s
//! every_s = 0.0            # > 0: repeat the jump every every_s seconds
//! [[faults.gyro_bias]]     # constant gyro offset from start_s (to end_s)
//! start_s = 2.0
//! offset_rad_s = [0.05, 0.0, 0.0]
//! [[faults.noise]]         # white-noise σ times factor in [start_s, end_s)
//! sensor = "imu"
//! start_s = 1.0
//! end_s = 2.0
//! factor = 5.0
//! ```

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// An invalid entry of the `[faults]` table.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("faults.{list}[{index}]: {message}")]
pub struct FaultError {
    pub list: &'static str,
    pub index: usize,
    pub message: String,
}

/// Which sensor (also the RNG stream tag).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Imu = 1,
    Mocap = 2,
    Gps = 3,
    Baro = 4,
}

fn infinity() -> f64 {
    f64::INFINITY
}

/// No samples of `sensor` for `t ∈ [start_s, end_s)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DropoutFault {
    /// Vehicles affected; empty = all.
    #[serde(default)]
    pub ids: Vec<u32>,
    pub sensor: SensorKind,
    pub start_s: f64,
    pub end_s: f64,
}

/// GPS position outlier: `offset_m` added to the fix(es) at `at_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsOutlierFault {
    #[serde(default)]
    pub ids: Vec<u32>,
    pub at_s: f64,
    /// World-frame jump, m.
    pub offset_m: [f64; 3],
    /// 0: only the first fix at or after `at_s`; otherwise every fix in
    /// `[at_s, at_s + duration_s]`, s.
    #[serde(default)]
    pub duration_s: f64,
    /// Greater than 0: the outlier repeats every `every_s` seconds from `at_s`
    /// (each repetition as above); `0`: once.
    #[serde(default)]
    pub every_s: f64,
}

impl GpsOutlierFault {
    /// Whether the fix at `t` carries the jump. `next_s` is the caller's
    /// state for single-fix outliers (start it at `at_s`).
    pub fn hits(&self, t: f64, next_s: &mut f64) -> bool {
        if t < self.at_s {
            return false;
        }
        if self.duration_s > 0.0 {
            let phase = if self.every_s > 0.0 {
                (t - self.at_s) % self.every_s
            } else {
                t - self.at_s
            };
            return phase <= self.duration_s;
        }
        if t < *next_s {
            return false;
        }
        if self.every_s > 0.0 {
            while *next_s <= t {
                *next_s += self.every_s;
            }
        } else {
            *next_s = f64::INFINITY;
        }
        true
    }
}

/// Constant gyro offset for `t ∈ [start_s, end_s)` (on top of the modelled bias).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GyroBiasFault {
    #[serde(default)]
    pub ids: Vec<u32>,
    pub start_s: f64,
    #[serde(default = "infinity")]
    pub end_s: f64,
    /// Body-frame offset, rad/s.
    pub offset_rad_s: [f64; 3],
}

/// White-noise σ of `sensor` multiplied by `factor` for `t ∈ [start_s, end_s)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseFault {
    #[serde(default)]
    pub ids: Vec<u32>,
    pub sensor: SensorKind,
    pub start_s: f64,
    #[serde(default = "infinity")]
    pub end_s: f64,
    /// Dimensionless multiplier (≥ 0).
    pub factor: f64,
}

/// Sensor faults of a run (pure: applied by the sensor models).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    pub dropouts: Vec<DropoutFault>,
    pub gps_outliers: Vec<GpsOutlierFault>,
    pub gyro_bias: Vec<GyroBiasFault>,
    pub noise: Vec<NoiseFault>,
}

fn applies(ids: &[u32], id: u32) -> bool {
    ids.is_empty() || ids.contains(&id)
}

fn in_window(t: f64, start: f64, end: f64) -> bool {
    t >= start && t < end
}

impl FaultsConfig {
    /// Check times and values (finite, `start_s ≤ end_s`, factor ≥ 0).
    pub fn validate(&self) -> Result<(), FaultError> {
        let bad = |list: &'static str, index: usize, message: &str| {
            Err(FaultError {
                list,
                index,
                message: message.to_string(),
            })
        };
        let window_ok = |s: f64, e: f64| s.is_finite() && !e.is_nan() && s <= e;
        for (i, d) in self.dropouts.iter().enumerate() {
            if !window_ok(d.start_s, d.end_s) {
                return bad("dropouts", i, "need finite start_s <= end_s");
            }
        }
        for (i, o) in self.gps_outliers.iter().enumerate() {
            if !(o.at_s.is_finite() && o.duration_s.is_finite() && o.duration_s >= 0.0) {
                return bad("gps_outliers", i, "need finite at_s and duration_s >= 0");
            }
            if !(o.every_s.is_finite() && o.every_s >= 0.0)
                || (o.every_s > 0.0 && o.duration_s >= o.every_s)
            {
                return bad(
                    "gps_outliers",
                    i,
                    "need 0 <= every_s, and duration_s < every_s when repeating",
                );
            }
            if o.offset_m.iter().any(|x| !x.is_finite()) {
                return bad("gps_outliers", i, "offset_m must be finite");
            }
        }
        for (i, g) in self.gyro_bias.iter().enumerate() {
            if !window_ok(g.start_s, g.end_s) {
                return bad("gyro_bias", i, "need finite start_s <= end_s");
            }
            if g.offset_rad_s.iter().any(|x| !x.is_finite()) {
                return bad("gyro_bias", i, "offset_rad_s must be finite");
            }
        }
        for (i, n) in self.noise.iter().enumerate() {
            if !window_ok(n.start_s, n.end_s) {
                return bad("noise", i, "need finite start_s <= end_s");
            }
            if !(n.factor.is_finite() && n.factor >= 0.0) {
                return bad("noise", i, "factor must be finite and >= 0");
            }
        }
        Ok(())
    }

    /// The faults that apply to vehicle `id`.
    pub fn for_vehicle(&self, id: u32) -> FaultsConfig {
        FaultsConfig {
            dropouts: self
                .dropouts
                .iter()
                .filter(|f| applies(&f.ids, id))
                .cloned()
                .collect(),
            gps_outliers: self
                .gps_outliers
                .iter()
                .filter(|f| applies(&f.ids, id))
                .cloned()
                .collect(),
            gyro_bias: self
                .gyro_bias
                .iter()
                .filter(|f| applies(&f.ids, id))
                .cloned()
                .collect(),
            noise: self
                .noise
                .iter()
                .filter(|f| applies(&f.ids, id))
                .cloned()
                .collect(),
        }
    }

    pub fn dropped(&self, kind: SensorKind, t: f64) -> bool {
        self.dropouts
            .iter()
            .any(|d| d.sensor == kind && in_window(t, d.start_s, d.end_s))
    }

    pub fn noise_factor(&self, kind: SensorKind, t: f64) -> f64 {
        self.noise
            .iter()
            .filter(|n| n.sensor == kind && in_window(t, n.start_s, n.end_s))
            .map(|n| n.factor)
            .product()
    }

    pub fn gyro_offset(&self, t: f64) -> Vector3<f64> {
        self.gyro_bias
            .iter()
            .filter(|g| in_window(t, g.start_s, g.end_s))
            .map(|g| Vector3::from(g.offset_rad_s))
            .sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeating_single_fix_outliers_hit_once_per_period() {
        let o = GpsOutlierFault {
            ids: vec![],
            at_s: 1.0,
            offset_m: [10.0, 0.0, 0.0],
            duration_s: 0.0,
            every_s: 2.0,
        };
        let mut next = o.at_s;
        // GPS at 10 Hz for 8 s: jumps at 1, 3, 5, 7 s
        let hits: Vec<f64> = (0..80)
            .map(|k| k as f64 * 0.1)
            .filter(|&t| o.hits(t + 1e-9, &mut next))
            .collect();
        assert_eq!(hits.len(), 4, "{hits:?}");
        for (h, want) in hits.iter().zip([1.0, 3.0, 5.0, 7.0]) {
            assert!((h - want).abs() < 1e-6, "{hits:?}");
        }
        let once = GpsOutlierFault {
            every_s: 0.0,
            ..o.clone()
        };
        let mut next = once.at_s;
        assert_eq!(
            (0..80)
                .filter(|&k| once.hits(k as f64 * 0.1 + 1e-9, &mut next))
                .count(),
            1
        );
    }

    #[test]
    fn bad_fault_tables_are_named() {
        let mut f = FaultsConfig::default();
        f.gps_outliers.push(GpsOutlierFault {
            ids: vec![],
            at_s: 1.0,
            offset_m: [1.0, 0.0, 0.0],
            duration_s: 3.0,
            every_s: 2.0,
        });
        let e = f.validate().unwrap_err().to_string();
        assert!(e.contains("faults.gps_outliers[0]"), "{e}");
    }
}
