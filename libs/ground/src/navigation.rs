//! Point-to-point navigation (report §5, eqs. 21–27): rotate in place until
//! the target is within ±15° of the heading, then drive toward it with
//! heading correction, stop inside the arrival radius.
//!
//! With `ρ = |Δ|`, `α = wrap(atan2(Δy, Δx) − θ)` (eqs. 21–23; atan2 and
//! wrapping instead of the report's arctan of a ratio), `ω = K_α α` (eq. 24)
//! and the unicycle-to-wheel map `v_{L,R} = v ∓ (b/2) ω` (eqs. 25–26; the
//! report writes `l·ω` with `l` the whole wheel distance, which doubles the
//! turn rate — the rigid-body relation `v_R − v_L = b ω` needs `b/2`).
//! Wheel speed references are `v_j / R` (rad/s).
//!
//! While rotating `v = 0`; once aligned `v = min(v_max, k_ρ ρ, ...)` with a
//! floor so the robot does arrive; hysteresis (re-align only above
//! `realign_rad`) avoids chattering between the two modes.

use swarm_core::geometry::Pose2;
use swarm_core::so3::wrap_pi;

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavConfig {
    /// Start driving when `|α|` is below this (report: 15°), rad.
    pub align_rad: f64,
    /// Stop and rotate again when `|α|` exceeds this while driving, rad.
    pub realign_rad: f64,
    /// `K_α` of eq. 24, 1/s.
    pub k_alpha_per_s: f64,
    pub omega_max_rad_s: f64,
    pub v_max_m_s: f64,
    /// Slow-down gain near the target, 1/s.
    pub k_rho_per_s: f64,
    pub v_min_m_s: f64,
    pub arrival_radius_m: f64,
    pub wheel_radius_m: f64,
    pub track_m: f64,
}

impl NavConfig {
    pub fn new(wheel_radius_m: f64, track_m: f64) -> Self {
        Self {
            align_rad: 15f64.to_radians(),
            realign_rad: 35f64.to_radians(),
            k_alpha_per_s: 4.0,
            omega_max_rad_s: 3.0,
            v_max_m_s: 0.5,
            k_rho_per_s: 1.5,
            v_min_m_s: 0.04,
            arrival_radius_m: 0.02,
            wheel_radius_m,
            track_m,
        }
    }

    /// Wheel speed references (left, right), rad/s, of a body twist.
    pub fn wheel_refs(&self, v_m_s: f64, omega_rad_s: f64) -> [f64; 2] {
        let half = 0.5 * self.track_m * omega_rad_s;
        [
            (v_m_s - half) / self.wheel_radius_m,
            (v_m_s + half) / self.wheel_radius_m,
        ]
    }
}

/// Output of one navigation step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavOutput {
    /// Wheel speed references (left, right), rad/s.
    pub wheel_ref_rad_s: [f64; 2],
    pub arrived: bool,
    /// Whether the robot is in the driving (not rotating) phase.
    pub driving: bool,
}

/// The navigator (its only state is the rotate/drive phase).
#[derive(Debug, Clone, PartialEq)]
pub struct Navigator {
    pub config: NavConfig,
    driving: bool,
}

impl Navigator {
    pub fn new(config: NavConfig) -> Self {
        Self {
            config,
            driving: false,
        }
    }

    /// Back to the rotate phase (new target).
    pub fn reset(&mut self) {
        self.driving = false;
    }

    /// One step toward `target_m` from `pose`, with speed cap `v_cap_m_s`.
    pub fn step(&mut self, pose: Pose2, target_m: [f64; 2], v_cap_m_s: f64) -> NavOutput {
        let c = self.config;
        let dx = target_m[0] - pose.x_m;
        let dy = target_m[1] - pose.y_m;
        let rho = dx.hypot(dy);
        if rho <= c.arrival_radius_m || !rho.is_finite() {
            self.driving = false;
            return NavOutput {
                wheel_ref_rad_s: [0.0; 2],
                arrived: true,
                driving: false,
            };
        }
        let alpha = wrap_pi(dy.atan2(dx) - pose.theta_rad);
        // Overshot by a hair: behind us and within twice the radius.
        if self.driving
            && alpha.abs() > std::f64::consts::FRAC_PI_2
            && rho < 2.0 * c.arrival_radius_m
        {
            self.driving = false;
            return NavOutput {
                wheel_ref_rad_s: [0.0; 2],
                arrived: true,
                driving: false,
            };
        }
        if self.driving && alpha.abs() > c.realign_rad {
            self.driving = false;
        } else if !self.driving && alpha.abs() < c.align_rad {
            self.driving = true;
        }
        let omega = (c.k_alpha_per_s * alpha).clamp(-c.omega_max_rad_s, c.omega_max_rad_s);
        let v = if self.driving {
            (c.k_rho_per_s * rho)
                .min(c.v_max_m_s)
                .min(v_cap_m_s.max(0.0))
                .max(c.v_min_m_s)
                * alpha.cos().max(0.0)
        } else {
            0.0
        };
        NavOutput {
            wheel_ref_rad_s: c.wheel_refs(v, omega),
            arrived: false,
            driving: self.driving,
        }
    }

    /// Rotate in place to `heading_rad`; returns refs and whether within `tol_rad`.
    pub fn rotate_to(&self, pose: Pose2, heading_rad: f64, tol_rad: f64) -> ([f64; 2], bool) {
        let c = self.config;
        let e = wrap_pi(heading_rad - pose.theta_rad);
        if e.abs() <= tol_rad {
            return ([0.0; 2], true);
        }
        let omega = (c.k_alpha_per_s * e).clamp(-c.omega_max_rad_s, c.omega_max_rad_s);
        let omega = if omega.abs() < 0.15 {
            0.15 * omega.signum()
        } else {
            omega
        };
        (c.wheel_refs(0.0, omega), false)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unicycle integration of the wheel references (perfect wheels).
    fn integrate(p: Pose2, w: [f64; 2], c: &NavConfig, dt: f64) -> Pose2 {
        let v = 0.5 * c.wheel_radius_m * (w[0] + w[1]);
        let om = c.wheel_radius_m * (w[1] - w[0]) / c.track_m;
        let mid = p.theta_rad + 0.5 * om * dt;
        Pose2::new(
            p.x_m + v * dt * mid.cos(),
            p.y_m + v * dt * mid.sin(),
            wrap_pi(p.theta_rad + om * dt),
        )
    }

    #[test]
    fn rotates_first_then_drives_and_arrives() {
        let c = NavConfig::new(0.03, 0.25);
        let mut n = Navigator::new(c);
        let mut p = Pose2::new(0.5, 0.5, std::f64::consts::PI);
        let target = [1.5, 0.8];
        let first = n.step(p, target, 1.0);
        // Target behind: pure rotation, CCW or CW but no translation.
        assert!((first.wheel_ref_rad_s[0] + first.wheel_ref_rad_s[1]).abs() < 1e-12);
        let mut arrived = false;
        for _ in 0..20_000 {
            let o = n.step(p, target, 1.0);
            if o.arrived {
                arrived = true;
                break;
            }
            if o.driving {
                let a = wrap_pi((target[1] - p.y_m).atan2(target[0] - p.x_m) - p.theta_rad);
                assert!(a.abs() < c.realign_rad + 1e-9);
            }
            p = integrate(p, o.wheel_ref_rad_s, &c, 1e-3);
        }
        assert!(arrived);
        assert!((p.x_m - target[0]).hypot(p.y_m - target[1]) <= c.arrival_radius_m + 1e-3);
    }

    #[test]
    fn wheel_map_is_the_rigid_body_relation() {
        let c = NavConfig::new(0.03, 0.25);
        let w = c.wheel_refs(0.2, 1.0);
        let v = 0.5 * 0.03 * (w[0] + w[1]);
        let om = 0.03 * (w[1] - w[0]) / 0.25;
        assert!((v - 0.2).abs() < 1e-12 && (om - 1.0).abs() < 1e-12);
    }
}
