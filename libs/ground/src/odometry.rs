//! Odometry from wheel-encoder tick increments (report §4.1, eqs. 7–11).
//!
//! With wheel radius `R`, track `b` and wheel angle increments `Δφ_L`,
//! `Δφ_R` over one period, the wheel displacements are `ΔS_j = R Δφ_j` and
//!
//! ```text
//! ΔS = (ΔS_R + ΔS_L)/2                      (eq. 7)
//! Δθ = (ΔS_R − ΔS_L)/b = R (Δφ_R − Δφ_L)/b   (eq. 8 — a DIFFERENCE; the
//!                                            report's text has a sum)
//! x ← x + ΔS cos(θ + Δθ/2)                   (eq. 9, midpoint rule)
//! y ← y + ΔS sin(θ + Δθ/2)                   (eq. 10)
//! θ ← θ + Δθ                                 (eq. 11)
//! ```
//!
//! Feed it the cumulative encoder counts at every control period (1 kHz).

use swarm_core::geometry::Pose2;
use swarm_core::so3::wrap_pi;

/// Wheel displacements over one period, m (left, right).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WheelIncrement {
    pub left_m: f64,
    pub right_m: f64,
}

impl WheelIncrement {
    /// `ΔS` of eq. 7, m.
    pub fn distance_m(&self) -> f64 {
        0.5 * (self.left_m + self.right_m)
    }

    /// `Δθ` of eq. 8 (corrected), rad.
    pub fn rotation_rad(&self, track_m: f64) -> f64 {
        (self.right_m - self.left_m) / track_m
    }
}

/// Midpoint integration of one increment (eqs. 9–11).
pub fn integrate(pose: Pose2, inc: WheelIncrement, track_m: f64) -> Pose2 {
    let ds = inc.distance_m();
    let dth = inc.rotation_rad(track_m);
    let mid = pose.theta_rad + 0.5 * dth;
    Pose2 {
        x_m: pose.x_m + ds * mid.cos(),
        y_m: pose.y_m + ds * mid.sin(),
        theta_rad: wrap_pi(pose.theta_rad + dth),
    }
}

/// Encoder-tick odometry.
#[derive(Debug, Clone, PartialEq)]
pub struct Odometry {
    pub wheel_radius_m: f64,
    pub track_m: f64,
    /// Wheel angle per tick, rad.
    pub rad_per_tick: f64,
    last_ticks: Option<[i64; 2]>,
    pose: Pose2,
    distance_m: f64,
}

impl Odometry {
    pub fn new(wheel_radius_m: f64, track_m: f64, ticks_per_rev: u32, pose: Pose2) -> Self {
        Self {
            wheel_radius_m,
            track_m,
            rad_per_tick: std::f64::consts::TAU / f64::from(ticks_per_rev.max(1)),
            last_ticks: None,
            pose,
            distance_m: 0.0,
        }
    }

    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Overwrite the pose (calibration, or re-seeding from the EKF).
    pub fn set_pose(&mut self, pose: Pose2) {
        self.pose = pose;
    }

    /// Total distance rolled by the axle midpoint (sum of |ΔS|), m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }

    /// Consume the cumulative encoder counts (left, right); returns the
    /// wheel displacements since the previous call (zero on the first call)
    /// and advances the pose.
    pub fn update(&mut self, ticks: [i64; 2]) -> WheelIncrement {
        let inc = match self.last_ticks {
            None => WheelIncrement::default(),
            Some(prev) => {
                let k = self.wheel_radius_m * self.rad_per_tick;
                WheelIncrement {
                    left_m: ticks[0].wrapping_sub(prev[0]) as f64 * k,
                    right_m: ticks[1].wrapping_sub(prev[1]) as f64 * k,
                }
            }
        };
        self.last_ticks = Some(ticks);
        self.pose = integrate(self.pose, inc, self.track_m);
        self.distance_m += inc.distance_m().abs();
        inc
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn heading_increment_is_the_difference_of_the_wheels() {
        // Right wheel ahead: CCW turn (+θ), as eq. 8 with a difference says.
        let inc = WheelIncrement {
            left_m: 0.0,
            right_m: 0.01,
        };
        assert!((inc.rotation_rad(0.25) - 0.04).abs() < 1e-15);
        // Equal wheels: no rotation (the transcribed sum would give 2ΔS/b).
        let inc = WheelIncrement {
            left_m: 0.01,
            right_m: 0.01,
        };
        assert_eq!(inc.rotation_rad(0.25), 0.0);
    }

    #[test]
    fn a_circle_closes_on_itself() {
        // Drive a circle of radius 0.5 m in 1000 increments: the midpoint rule
        // is exact for constant-curvature arcs up to O(Δθ³).
        let b = 0.25;
        let rad = 0.5;
        let n = 1000;
        let dth = std::f64::consts::TAU / n as f64;
        let inc = WheelIncrement {
            left_m: (rad - b / 2.0) * dth,
            right_m: (rad + b / 2.0) * dth,
        };
        let mut p = Pose2::new(1.0, 1.0, 0.0);
        for _ in 0..n {
            p = integrate(p, inc, b);
        }
        assert!((p.x_m - 1.0).abs() < 1e-6 && (p.y_m - 1.0).abs() < 1e-6);
        assert!(p.theta_rad.abs() < 1e-9);
    }

    #[test]
    fn ticks_become_metres() {
        let mut o = Odometry::new(0.03, 0.25, 38000, Pose2::new(0.0, 0.0, 0.0));
        assert_eq!(o.update([100, 100]), WheelIncrement::default());
        let inc = o.update([100 + 38000, 100 + 38000]);
        let lap = std::f64::consts::TAU * 0.03;
        assert!((inc.left_m - lap).abs() < 1e-12);
        assert!((o.pose().x_m - lap).abs() < 1e-12);
        assert!((o.distance_m() - lap).abs() < 1e-12);
    }
}
