//! When a sensor fires, decided on the integer physics-step count so that
//! sample times never drift (see the [module doc](super)).

/// When a sensor fires: every `n` physics steps when `physics_hz / rate_hz`
/// is an integer `n` (within 1e-9), otherwise at every step `k` with
/// `⌊k·rate·dt⌋ > ⌊(k−1)·rate·dt⌋`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// `Some(n)`: every `n` steps.
    every: Option<u64>,
    /// `rate · dt`: samples per physics step (≤ 1).
    per_step: f64,
}

impl Schedule {
    /// The schedule of a sensor at `rate_hz` (Hz) for physics step `physics_dt` (s).
    pub fn new(rate_hz: f64, physics_dt: f64) -> Self {
        let ratio = 1.0 / (rate_hz * physics_dt);
        let n = ratio.round();
        let every = if n >= 1.0 && (ratio - n).abs() <= 1e-9 * n {
            Some(n as u64)
        } else {
            None
        };
        Self {
            every,
            per_step: rate_hz * physics_dt,
        }
    }

    /// Does the sensor fire at physics step `k`?
    // `u64::is_multiple_of` needs Rust 1.87; the workspace's rust-version is 1.85.
    #[allow(clippy::manual_is_multiple_of)]
    pub fn fires(&self, k: u64) -> bool {
        match self.every {
            Some(n) => k % n == 0,
            None => {
                if k == 0 {
                    return true;
                }
                let a = ((k - 1) as f64 * self.per_step + 1e-9).floor();
                let b = (k as f64 * self.per_step + 1e-9).floor();
                b > a
            }
        }
    }
}
