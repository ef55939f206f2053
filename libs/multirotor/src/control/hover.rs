//! Linear hover controller (the small-angle near-hover design of the
//! course notes / Michael, Mellinger, Lindsey & Kumar 2010, "The GRASP
//! multiple micro-UAV testbed", §IV-A), z-up world.
//!
//! Linearised about hover (roll φ, pitch θ small, `R = R_z(ψ) R_y(θ) R_x(φ)`):
//! `R e₃ ≈ (θ cos ψ + φ sin ψ, θ sin ψ − φ cos ψ, 1)`, so with the
//! commanded acceleration `a_c = ẍ_d + k_d(ẋ_d − ẋ) + k_p(x_d − x)`:
//!
//! * `u₁ = m (g + a_c,z)`;
//! * `φ_d = (a_c,x sin ψ_d − a_c,y cos ψ_d)/g`, `θ_d = (a_c,x cos ψ_d + a_c,y sin ψ_d)/g`
//!   (clipped to `max_tilt_rad`);
//! * attitude PD on the Euler angles, `M = I (k_p,att (η_d − η) + k_d,att (η̇_d − ω))`
//!   (near hover `η̇ ≈ ω`), plus `ω × Iω`.
//!
//! Its domain is a neighbourhood of hover ([`HoverDomain`]): small roll and
//! pitch, small body rates and velocity, bounded position error. Inside it
//! the linearisation error is second order; outside the supervisor does not
//! use it.

use super::se3_control::WrenchCommand;
use super::{check_gain, ControlError, VehicleState};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;
use swarm_proto::trajectory::FlatOutputs;

/// Gains of the hover controller (normalised per unit mass / inertia).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoverGains {
    pub pos_kp_xy_per_s2: f64,
    pub pos_kd_xy_per_s: f64,
    pub pos_kp_z_per_s2: f64,
    pub pos_kd_z_per_s: f64,
    pub att_kp_rp_per_s2: f64,
    pub att_kd_rp_per_s: f64,
    pub att_kp_yaw_per_s2: f64,
    pub att_kd_yaw_per_s: f64,
    /// Largest commanded roll/pitch, rad.
    pub max_tilt_rad: f64,
    /// Speed at which the supervisor moves the hold point towards a
    /// reference that is outside the tracking entry domain, m/s.
    pub approach_speed_m_s: f64,
}

impl Default for HoverGains {
    fn default() -> Self {
        Self {
            pos_kp_xy_per_s2: 6.0,
            pos_kd_xy_per_s: 4.5,
            pos_kp_z_per_s2: 16.0,
            pos_kd_z_per_s: 8.0,
            att_kp_rp_per_s2: 256.0,
            att_kd_rp_per_s: 32.0,
            att_kp_yaw_per_s2: 64.0,
            att_kd_yaw_per_s: 16.0,
            max_tilt_rad: 0.3,
            approach_speed_m_s: 0.5,
        }
    }
}

impl HoverGains {
    pub fn validate(&self) -> Result<(), ControlError> {
        for (n, v) in [
            ("hover.pos_kp_xy_per_s2", self.pos_kp_xy_per_s2),
            ("hover.pos_kd_xy_per_s", self.pos_kd_xy_per_s),
            ("hover.pos_kp_z_per_s2", self.pos_kp_z_per_s2),
            ("hover.pos_kd_z_per_s", self.pos_kd_z_per_s),
            ("hover.att_kp_rp_per_s2", self.att_kp_rp_per_s2),
            ("hover.att_kd_rp_per_s", self.att_kd_rp_per_s),
            ("hover.att_kp_yaw_per_s2", self.att_kp_yaw_per_s2),
            ("hover.att_kd_yaw_per_s", self.att_kd_yaw_per_s),
            ("hover.max_tilt_rad", self.max_tilt_rad),
            ("hover.approach_speed_m_s", self.approach_speed_m_s),
        ] {
            check_gain(n, v, false)?;
        }
        Ok(())
    }
}

/// The neighbourhood of hover where the linear controller is used.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HoverDomain {
    /// Largest roll and pitch, rad.
    pub max_tilt_rad: f64,
    /// Largest body rate norm, rad/s.
    pub max_rate_rad_s: f64,
    /// Largest speed, m/s.
    pub max_speed_m_s: f64,
    /// Largest distance to the set-point, m.
    pub max_pos_err_m: f64,
}

impl Default for HoverDomain {
    fn default() -> Self {
        Self {
            max_tilt_rad: 0.5,
            max_rate_rad_s: 3.0,
            max_speed_m_s: 1.5,
            max_pos_err_m: 1.0,
        }
    }
}

impl HoverDomain {
    /// Whether `state` lies in the domain shrunk by `scale` (≤ 1 for the
    /// stricter entry test, 1 to stay).
    pub fn contains(&self, state: &VehicleState, setpoint: &Vector3<f64>, scale: f64) -> bool {
        let (roll, pitch, _) = so3::euler_rpy(&state.q);
        let tilt_ok =
            roll.abs() < self.max_tilt_rad * scale && pitch.abs() < self.max_tilt_rad * scale;
        // roll/pitch from Euler angles are only meaningful upright
        let upright = (state.q * Vector3::z()).z > 0.0;
        upright
            && tilt_ok
            && state.w.norm() < self.max_rate_rad_s * scale
            && state.v.norm() < self.max_speed_m_s * scale
            && (state.p - setpoint).norm() < self.max_pos_err_m * scale
    }
}

/// The linear hover controller.
#[derive(Debug, Clone)]
pub struct HoverController {
    gains: HoverGains,
    mass: f64,
    inertia: Matrix3<f64>,
}

impl HoverController {
    pub fn new(params: &MultirotorParams, gains: HoverGains) -> Result<Self, ControlError> {
        gains.validate()?;
        Ok(Self {
            gains,
            mass: params.mass_kg,
            inertia: params.inertia(),
        })
    }

    /// Thrust and moments to hold (or slowly follow) `setpoint` (its
    /// position, velocity, acceleration and yaw are used).
    pub fn wrench(&self, state: &VehicleState, setpoint: &FlatOutputs) -> WrenchCommand {
        let g = &self.gains;
        let e_x = state.p - setpoint.p;
        let e_v = state.v - setpoint.v;
        let a_c = setpoint.a
            - Vector3::new(
                g.pos_kp_xy_per_s2 * e_x.x + g.pos_kd_xy_per_s * e_v.x,
                g.pos_kp_xy_per_s2 * e_x.y + g.pos_kd_xy_per_s * e_v.y,
                g.pos_kp_z_per_s2 * e_x.z + g.pos_kd_z_per_s * e_v.z,
            );
        let (sy, cy) = setpoint.yaw.sin_cos();
        let lim = g.max_tilt_rad;
        let roll_d = ((a_c.x * sy - a_c.y * cy) / G).clamp(-lim, lim);
        let pitch_d = ((a_c.x * cy + a_c.y * sy) / G).clamp(-lim, lim);
        let (roll, pitch, yaw) = so3::euler_rpy(&state.q);
        let e_eta = Vector3::new(
            roll - roll_d,
            pitch - pitch_d,
            so3::wrap_pi(yaw - setpoint.yaw),
        );
        let e_w = state.w - Vector3::new(0.0, 0.0, setpoint.yaw_rate);
        let kp = Vector3::new(g.att_kp_rp_per_s2, g.att_kp_rp_per_s2, g.att_kp_yaw_per_s2);
        let kd = Vector3::new(g.att_kd_rp_per_s, g.att_kd_rp_per_s, g.att_kd_yaw_per_s);
        let j = &self.inertia;
        let moments = j * (-kp.component_mul(&e_eta) - kd.component_mul(&e_w))
            + state.w.cross(&(j * state.w));
        let thrust_n = (self.mass * (G + a_c.z)).max(0.0);
        let q_d = so3::from_rpy(roll_d, pitch_d, setpoint.yaw);
        let r = so3::rot(&state.q);
        let r_des = so3::rot(&q_d);
        WrenchCommand {
            thrust_n,
            moments,
            r_des,
            w_des: Vector3::new(0.0, 0.0, setpoint.yaw_rate),
            e_r: so3::attitude_error(&r, &r_des),
            e_w,
            psi: so3::attitude_error_function(&r, &r_des),
            e_x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;

    #[test]
    fn hover_at_setpoint_is_weight_and_no_moment() {
        let p = vehicle("crazyflie");
        let h = HoverController::new(&p, HoverGains::default()).unwrap();
        let s = VehicleState::at_rest(Vector3::new(1.0, 2.0, 1.0), 0.5);
        let w = h.wrench(&s, &FlatOutputs::hold(s.p, 0.5));
        assert!((w.thrust_n - p.mass_kg * G).abs() < 1e-12);
        assert!(w.moments.norm() < 1e-15 && w.psi.abs() < 1e-12);
    }

    #[test]
    fn small_angle_signs() {
        let p = vehicle("crazyflie");
        let h = HoverController::new(&p, HoverGains::default()).unwrap();
        let sp = FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.0);
        // vehicle at +x of the set-point: thrust must tilt towards −x
        let s = VehicleState::at_rest(Vector3::new(0.05, 0.0, 1.0), 0.0);
        let w = h.wrench(&s, &sp);
        assert!(w.r_des[(0, 2)] < 0.0 && w.moments.y < 0.0, "{}", w.moments);
        // at +y: tilt towards −y (a positive roll about x)
        let s = VehicleState::at_rest(Vector3::new(0.0, 0.05, 1.0), 0.0);
        let w = h.wrench(&s, &sp);
        assert!(w.r_des[(1, 2)] < 0.0 && w.moments.x > 0.0, "{}", w.moments);
        // same with a 90° heading: the tilt direction is in the world frame
        let sp90 = FlatOutputs::hold(sp.p, std::f64::consts::FRAC_PI_2);
        let s = VehicleState::at_rest(Vector3::new(0.05, 0.0, 1.0), std::f64::consts::FRAC_PI_2);
        let w = h.wrench(&s, &sp90);
        assert!(w.r_des[(0, 2)] < 0.0 && w.r_des[(1, 2)].abs() < 1e-12);
        // below the set-point: more thrust
        let s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 0.9), 0.0);
        assert!(h.wrench(&s, &sp).thrust_n > p.mass_kg * G);
    }

    #[test]
    fn domain() {
        let d = HoverDomain::default();
        let sp = Vector3::new(0.0, 0.0, 1.0);
        let mut s = VehicleState::at_rest(sp, 0.0);
        assert!(d.contains(&s, &sp, 0.6));
        s.q = so3::from_rpy(0.4, 0.0, 0.0);
        assert!(d.contains(&s, &sp, 1.0) && !d.contains(&s, &sp, 0.6));
        s.q = so3::from_rpy(3.0, 0.0, 0.0);
        assert!(!d.contains(&s, &sp, 1.0));
    }
}
