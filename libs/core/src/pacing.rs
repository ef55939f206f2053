//! `--rate`: how a lockstep run is paced against the wall clock.
//!
//! `max` runs as fast as the barrier completes; a factor `F` holds the run
//! to F times real time (`1.0`: a 10 s scenario takes 10 s of wall time).
//! The launcher checks the flag before it spawns anything and the plant
//! applies it, both through [`Rate::parse`].

use std::fmt;

/// Pacing of the simulation loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Rate {
    /// As fast as the lockstep barrier allows.
    Max,
    /// Simulated seconds per wall-clock second.
    Factor(f64),
}

impl Rate {
    /// Slowest accepted factor (times real time).
    pub const MIN_FACTOR: f64 = 1e-3;
    /// Fastest accepted factor (times real time).
    pub const MAX_FACTOR: f64 = 1e3;

    /// `max`, or a factor of real time in [`Rate::MIN_FACTOR`,
    /// `Rate::MAX_FACTOR`]; anything else (zero, negative, NaN, 1e300) is
    /// a named error, since no pace can be kept with it.
    pub fn parse(s: &str) -> Result<Self, String> {
        if s == "max" {
            return Ok(Rate::Max);
        }
        match s.parse::<f64>() {
            Ok(f) if (Self::MIN_FACTOR..=Self::MAX_FACTOR).contains(&f) => Ok(Rate::Factor(f)),
            _ => Err(format!(
                "--rate must be `max` or a factor of real time in [{}, {}], got '{s}'",
                Self::MIN_FACTOR,
                Self::MAX_FACTOR
            )),
        }
    }

    /// Wall-clock seconds after the first tick at which simulation time
    /// `t_s` is due (`None` for [`Rate::Max`]).
    pub fn wall_due_s(&self, t_s: f64) -> Option<f64> {
        match self {
            Rate::Max => None,
            Rate::Factor(f) => Some(t_s / f),
        }
    }
}

impl fmt::Display for Rate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rate::Max => write!(f, "max"),
            Rate::Factor(x) => write!(f, "{x}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_max_and_sane_factors_only() {
        assert_eq!(Rate::parse("max").unwrap(), Rate::Max);
        assert_eq!(Rate::parse("1.0").unwrap(), Rate::Factor(1.0));
        assert_eq!(Rate::parse("0.5").unwrap(), Rate::Factor(0.5));
        for bad in ["0", "-1", "nan", "inf", "1e-300", "1e300", "fast", ""] {
            let e = Rate::parse(bad).unwrap_err();
            assert!(e.contains("--rate") && e.contains(bad), "{bad}: {e}");
        }
    }

    #[test]
    fn a_factor_maps_simulation_time_to_wall_time() {
        assert_eq!(Rate::Factor(2.0).wall_due_s(5.0), Some(2.5));
        assert_eq!(Rate::Factor(1.0).wall_due_s(10.0), Some(10.0));
        assert_eq!(Rate::Max.wall_due_s(10.0), None);
    }
}
