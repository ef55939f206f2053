//! Start-up calibration against the walls of the base (report §7.1, §4.1:
//! "to calibrate the robot, we have to use two axes that are perpendicular
//! to each other").
//!
//! The robot is put down in the base roughly facing a known direction. For
//! each of two perpendicular walls it backs slowly into the wall; the flat
//! back plate turns it flush against the wall and the wheels stall. A stall
//! is declared when both measured wheel speeds stay below
//! `stall_fraction × |reference|` for `stall_time_s` while backing: then the
//! coordinate normal to the wall is `wall ± back_offset` and the heading is
//! the wall's normal direction — exactly, whatever the initial guess. It
//! then drives out by `clearance_m`, rotates (odometry) toward the next
//! wall, and repeats. Outputs are wheel speed references and pose resets;
//! the caller owns the odometry.

use std::f64::consts::FRAC_PI_2;
use swarm_core::geometry::Pose2;

use super::navigation::Navigator;

/// Which coordinate a wall fixes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Axis {
    X,
    Y,
}

/// A wall to bump: after the stall, `axis` coordinate =
/// `wall_m + sign · back_offset` and θ = `heading_rad` (facing away from it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallBump {
    pub axis: Axis,
    pub wall_m: f64,
    pub heading_rad: f64,
}

impl WallBump {
    fn pose_after(&self, current: Pose2, back_offset_m: f64) -> Pose2 {
        // Facing away from the wall: the centre is back_offset in front of it.
        let (s, c) = self.heading_rad.sin_cos();
        match self.axis {
            Axis::X => Pose2::new(
                self.wall_m + c.signum() * back_offset_m,
                current.y_m,
                self.heading_rad,
            ),
            Axis::Y => Pose2::new(
                current.x_m,
                self.wall_m + s.signum() * back_offset_m,
                self.heading_rad,
            ),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationConfig {
    pub bumps: [WallBump; 2],
    pub back_offset_m: f64,
    /// Backing speed, m/s (> 0).
    pub back_speed_m_s: f64,
    /// Drive-out distance after each bump, m.
    pub clearance_m: f64,
    pub stall_fraction: f64,
    pub stall_time_s: f64,
    /// Give up after this long on one wall, s.
    pub timeout_s: f64,
    pub wheel_radius_m: f64,
}

impl CalibrationConfig {
    /// Our base is the corner `x = 0, y = 2`: bump `x = 0` facing +x, then
    /// `y = 2` facing −y.
    pub fn eurobot(back_offset_m: f64, wheel_radius_m: f64, table_height_m: f64) -> Self {
        Self {
            bumps: [
                WallBump {
                    axis: Axis::X,
                    wall_m: 0.0,
                    heading_rad: 0.0,
                },
                WallBump {
                    axis: Axis::Y,
                    wall_m: table_height_m,
                    heading_rad: -FRAC_PI_2,
                },
            ],
            back_offset_m,
            back_speed_m_s: 0.08,
            clearance_m: 0.12,
            stall_fraction: 0.2,
            stall_time_s: 0.15,
            timeout_s: 8.0,
            wheel_radius_m,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    Rotate(usize),
    Back(usize),
    Out(usize, Pose2),
    Done,
    Failed,
}

/// Output of one calibration step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationOutput {
    pub wheel_ref_rad_s: [f64; 2],
    /// Set the odometry/estimate to this pose now.
    pub pose_reset: Option<Pose2>,
    pub done: bool,
    pub failed: bool,
}

/// The calibration sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    pub config: CalibrationConfig,
    phase: Phase,
    phase_time_s: f64,
    stall_time_s: f64,
}

impl Calibration {
    pub fn new(config: CalibrationConfig) -> Self {
        Self {
            config,
            phase: Phase::Rotate(0),
            phase_time_s: 0.0,
            stall_time_s: 0.0,
        }
    }

    fn go(&mut self, p: Phase) {
        self.phase = p;
        self.phase_time_s = 0.0;
        self.stall_time_s = 0.0;
    }

    /// One step: `pose` is the current odometry pose, `wheel_speed_rad_s` the
    /// measured wheel speeds, `nav` provides the in-place rotation law.
    pub fn step(
        &mut self,
        pose: Pose2,
        wheel_speed_rad_s: [f64; 2],
        nav: &Navigator,
        dt: f64,
    ) -> CalibrationOutput {
        let c = self.config;
        self.phase_time_s += dt;
        let mut out = CalibrationOutput {
            wheel_ref_rad_s: [0.0; 2],
            pose_reset: None,
            done: false,
            failed: false,
        };
        match self.phase {
            Phase::Rotate(i) => {
                let (w, ok) = nav.rotate_to(pose, c.bumps[i].heading_rad, 2f64.to_radians());
                out.wheel_ref_rad_s = w;
                if ok {
                    self.go(Phase::Back(i));
                }
            }
            Phase::Back(i) => {
                let w = -c.back_speed_m_s / c.wheel_radius_m;
                out.wheel_ref_rad_s = [w, w];
                let slow = wheel_speed_rad_s
                    .iter()
                    .all(|m| m.abs() < c.stall_fraction * w.abs());
                if slow && self.phase_time_s > 0.3 {
                    self.stall_time_s += dt;
                } else {
                    self.stall_time_s = 0.0;
                }
                if self.stall_time_s >= c.stall_time_s {
                    let fixed = c.bumps[i].pose_after(pose, c.back_offset_m);
                    out.pose_reset = Some(fixed);
                    out.wheel_ref_rad_s = [0.0; 2];
                    self.go(Phase::Out(i, fixed));
                } else if self.phase_time_s > c.timeout_s {
                    self.go(Phase::Failed);
                }
            }
            Phase::Out(i, from) => {
                let w = c.back_speed_m_s / c.wheel_radius_m;
                out.wheel_ref_rad_s = [w, w];
                if super::dist(pose.xy(), from.xy()) >= c.clearance_m {
                    out.wheel_ref_rad_s = [0.0; 2];
                    if i + 1 < c.bumps.len() {
                        self.go(Phase::Rotate(i + 1));
                    } else {
                        self.go(Phase::Done);
                    }
                }
            }
            Phase::Done => out.done = true,
            Phase::Failed => out.failed = true,
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::navigation::NavConfig;

    #[test]
    fn pose_after_a_bump_sits_back_offset_from_the_wall() {
        let c = CalibrationConfig::eurobot(0.13, 0.03, 2.0);
        let p = c.bumps[0].pose_after(Pose2::new(0.2, 1.7, 0.1), 0.13);
        assert_eq!(p, Pose2::new(0.13, 1.7, 0.0));
        let p = c.bumps[1].pose_after(Pose2::new(0.25, 1.8, -1.5), 0.13);
        assert!((p.y_m - 1.87).abs() < 1e-12 && p.theta_rad == -FRAC_PI_2 && p.x_m == 0.25);
    }

    #[test]
    fn stall_is_detected_only_when_both_wheels_stop() {
        let c = CalibrationConfig::eurobot(0.13, 0.03, 2.0);
        let nav = Navigator::new(NavConfig::new(0.03, 0.25));
        let mut cal = Calibration::new(c);
        let pose = Pose2::new(0.2, 1.7, 0.0);
        // Aligned already: goes straight to backing.
        let _ = cal.step(pose, [0.0; 2], &nav, 1e-3);
        let w = -c.back_speed_m_s / c.wheel_radius_m;
        for _ in 0..1000 {
            let o = cal.step(pose, [w, 0.0], &nav, 1e-3);
            assert!(o.pose_reset.is_none());
        }
        let mut reset = None;
        for _ in 0..200 {
            if let Some(p) = cal.step(pose, [0.0, 0.0], &nav, 1e-3).pose_reset {
                reset = Some(p);
                break;
            }
        }
        assert_eq!(reset, Some(Pose2::new(0.13, 1.7, 0.0)));
    }
}
