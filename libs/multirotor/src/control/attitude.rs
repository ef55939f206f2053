//! Attitude-only controller: tracks a desired attitude and a given
//! collective thrust, with no position loop. Used for recovery from thrown
//! or inverted starts (the "attitude only" controller of the sequential
//! composition in the course notes; cf. Mellinger, Michael & Kumar 2012,
//! aggressive manoeuvres).
//!
//! Large errors are the point here, so the error is the rotation vector
//! `e = log(R_dᵀ R)^∨` (angle in `[0, π]`, proportional to the angle unlike
//! the geometric `e_R` whose norm is `sin θ` and vanishes near 180°). The
//! law is cascaded P-on-angle / P-on-rate with a rate limit:
//! `ω_c = sat_{ω_max}(−(k_p/k_d) e)`, `M = I k_d (ω_c − ω) + ω × Iω`, which is
//! the PD `M = I(−k_p e − k_d ω) + ω × Iω` while `‖ω_c‖ < ω_max`.
//!
//! Domain: every attitude and rate (the only ambiguity is the exactly
//! antipodal attitude, where `log` picks one of the two equivalent axes).
//!
//! [`recovery_target`] builds the recovery set-point: a *reduced* attitude
//! (bring body z to the wanted thrust direction, keep the current heading)
//! and a thrust that arrests vertical speed once upright.

use super::{check_gain, ControlError, VehicleState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;

/// Gains of the attitude-only controller (normalised by inertia).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttitudeGains {
    pub kp_rp_per_s2: f64,
    pub kd_rp_per_s: f64,
    pub kp_yaw_per_s2: f64,
    pub kd_yaw_per_s: f64,
    /// Rate limit of the outer (angle) loop, rad/s.
    pub max_rate_rad_s: f64,
}

impl Default for AttitudeGains {
    fn default() -> Self {
        Self {
            kp_rp_per_s2: 256.0,
            kd_rp_per_s: 32.0,
            kp_yaw_per_s2: 36.0,
            kd_yaw_per_s: 12.0,
            max_rate_rad_s: 12.0,
        }
    }
}

impl AttitudeGains {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_gain("attitude.kp_rp_per_s2", self.kp_rp_per_s2, false)?;
        check_gain("attitude.kd_rp_per_s", self.kd_rp_per_s, false)?;
        check_gain("attitude.kp_yaw_per_s2", self.kp_yaw_per_s2, false)?;
        check_gain("attitude.kd_yaw_per_s", self.kd_yaw_per_s, false)?;
        check_gain("attitude.max_rate_rad_s", self.max_rate_rad_s, false)
    }
}

/// What the attitude controller tracks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeTarget {
    pub r_des: Matrix3<f64>,
    pub thrust_n: f64,
}

/// A planned attitude to track (the attitude segment of a manoeuvre, e.g.
/// [`crate::planning::roll_pass`]): `R_d(t)` with its body rate and body
/// angular acceleration, and the planned collective thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub r_des: Matrix3<f64>,
    /// `ω_d`, body frame of `R_d`, rad/s.
    pub w_des: Vector3<f64>,
    /// `ω̇_d`, body frame of `R_d`, rad/s².
    pub dw_des: Vector3<f64>,
    pub thrust_n: f64,
}

/// The attitude-only controller.
#[derive(Debug, Clone)]
pub struct AttitudeController {
    gains: AttitudeGains,
    inertia: Matrix3<f64>,
}

impl AttitudeController {
    pub fn new(params: &MultirotorParams, gains: AttitudeGains) -> Result<Self, ControlError> {
        gains.validate()?;
        Ok(Self {
            gains,
            inertia: params.inertia(),
        })
    }

    /// Body moments (N·m) tracking `target.r_des`; returns `(M, e)` with `e`
    /// the body-frame rotation-vector error.
    pub fn moments(
        &self,
        state: &VehicleState,
        target: &AttitudeTarget,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let g = &self.gains;
        let r = so3::rot(&state.q);
        let err_q = UnitQuaternion::from_matrix(&(target.r_des.transpose() * r));
        let e = so3::log(&err_q);
        let kp = Vector3::new(g.kp_rp_per_s2, g.kp_rp_per_s2, g.kp_yaw_per_s2);
        let kd = Vector3::new(g.kd_rp_per_s, g.kd_rp_per_s, g.kd_yaw_per_s);
        let mut w_c = -kp.component_div(&kd).component_mul(&e);
        let n = w_c.norm();
        if n > g.max_rate_rad_s {
            w_c *= g.max_rate_rad_s / n;
        }
        let j = &self.inertia;
        let m = j * kd.component_mul(&(w_c - state.w)) + state.w.cross(&(j * state.w));
        (m, e)
    }

    /// Body moments tracking a moving attitude with feed-forward: with the
    /// rotation-vector error `e = log(R_dᵀ R)^∨` and the rate error
    /// `e_Ω = ω − Rᵀ R_d ω_d`,
    /// `M = J(Rᵀ R_d ω̇_d − K_p e − K_d e_Ω) + ω × Jω` (the PD law above,
    /// without the rate limit, plus the planned angular acceleration; for
    /// small `e` this is the attitude loop of Lee, Leok & McClamroch 2010
    /// with `e_R ≈ e`). Returns `(M, e)`.
    pub fn track(
        &self,
        state: &VehicleState,
        sp: &AttitudeSetpoint,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let g = &self.gains;
        let r = so3::rot(&state.q);
        let rt_rd = r.transpose() * sp.r_des;
        let e = so3::log(&UnitQuaternion::from_matrix(&(sp.r_des.transpose() * r)));
        let e_w = state.w - rt_rd * sp.w_des;
        let kp = Vector3::new(g.kp_rp_per_s2, g.kp_rp_per_s2, g.kp_yaw_per_s2);
        let kd = Vector3::new(g.kd_rp_per_s, g.kd_rp_per_s, g.kd_yaw_per_s);
        let acc = rt_rd * sp.dw_des - kp.component_mul(&e) - kd.component_mul(&e_w);
        let j = &self.inertia;
        (j * acc + state.w.cross(&(j * state.w)), e)
    }
}

/// Parameters of the recovery set-point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecoveryConfig {
    /// Thrust while far from upright, as a fraction of the weight (keeps
    /// moment authority, which scales with the collective thrust; close to
    /// the hover speed so the slow motors need not spin down and up again:
    /// on the plant 0.8 lost less altitude than 0.5, 0.3 or 0.15).
    pub flip_thrust_fraction: f64,
    /// Upper bound on the recovery thrust as a fraction of the maximum
    /// (leaves room for roll/pitch: the allocation serves thrust first).
    pub max_thrust_fraction: f64,
    /// Vertical-speed damping once upright, s⁻¹.
    pub kv_z_per_s: f64,
    /// Horizontal-speed damping once upright, s⁻¹.
    pub kv_xy_per_s: f64,
    /// Largest tilt used to brake horizontal speed, rad.
    pub max_brake_tilt_rad: f64,
}

impl Default for RecoveryConfig {
    fn default() -> Self {
        Self {
            flip_thrust_fraction: 0.8,
            max_thrust_fraction: 0.85,
            kv_z_per_s: 4.0,
            kv_xy_per_s: 2.0,
            max_brake_tilt_rad: 0.35,
        }
    }
}

/// Recovery set-point: wanted thrust acceleration
/// `t = (−k_v,xy v_xy (tilt-limited), g − k_v,z v_z)`; `R_d` rotates body z
/// onto `t/‖t‖` by the shortest rotation (heading kept); thrust
/// `m t·R e₃`, clamped to `[flip_fraction·m g, max_fraction·T_max]`.
pub fn recovery_target(
    state: &VehicleState,
    params: &MultirotorParams,
    cfg: &RecoveryConfig,
) -> AttitudeTarget {
    let m = params.mass_kg;
    let mut h = -state.v.xy() * cfg.kv_xy_per_s;
    let h_max = G * cfg.max_brake_tilt_rad.tan();
    if h.norm() > h_max {
        h *= h_max / h.norm();
    }
    let t = Vector3::new(
        h.x,
        h.y,
        G - cfg.kv_z_per_s * state.v.z.min(0.0) - 0.5 * cfg.kv_z_per_s * state.v.z.max(0.0),
    );
    let t = if t.z < 0.2 * G {
        Vector3::new(t.x, t.y, 0.2 * G)
    } else {
        t
    };
    let b3_d = t.normalize();
    let r = so3::rot(&state.q);
    let b3 = r.column(2).into_owned();
    // shortest rotation taking b3 to b3_d (world frame)
    let axis = b3.cross(&b3_d);
    let s = axis.norm();
    let c = b3.dot(&b3_d);
    let rot = if s > 1e-9 {
        UnitQuaternion::from_scaled_axis(axis / s * s.atan2(c))
    } else if c > 0.0 {
        UnitQuaternion::identity()
    } else {
        // exactly inverted: roll about the body x axis
        UnitQuaternion::from_scaled_axis(r.column(0).into_owned() * std::f64::consts::PI)
    };
    let r_des = so3::rot(&rot) * r;
    let lo = cfg.flip_thrust_fraction * m * G;
    let hi = (cfg.max_thrust_fraction * params.max_thrust_n()).max(lo);
    let thrust_n = (m * t.dot(&b3)).clamp(lo, hi);
    AttitudeTarget { r_des, thrust_n }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;

    /// The rotation-vector error keeps full strength near 180° (where the
    /// geometric e_R has norm sin θ ≈ 0), and the torque is restoring.
    #[test]
    fn inverted_error_is_large_and_restoring() {
        let p = vehicle("crazyflie");
        let a = AttitudeController::new(&p, AttitudeGains::default()).unwrap();
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0);
        s.q = so3::from_rpy(170f64.to_radians(), 0.0, 0.0);
        let t = recovery_target(&s, &p, &RecoveryConfig::default());
        // the target is upright with the heading kept
        assert!((t.r_des.column(2) - Vector3::z()).norm() < 1e-9);
        let (m, e) = a.moments(&s, &t);
        assert!((e.norm() - 170f64.to_radians()).abs() < 1e-9, "{e}");
        assert!(m.x < 0.0, "{m}");
        let ge = so3::attitude_error(&so3::rot(&s.q), &t.r_des);
        assert!(ge.norm() < 0.2);
        // inverted: the flip thrust floor (moment authority scales with it)
        let floor = RecoveryConfig::default().flip_thrust_fraction * p.mass_kg * G;
        assert!((t.thrust_n - floor).abs() < 1e-12);
        // upright and falling: more than the weight, under the cap
        let mut f = VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0);
        f.v = Vector3::new(0.0, 0.0, -2.0);
        let t = recovery_target(&f, &p, &RecoveryConfig::default());
        assert!(t.thrust_n > p.mass_kg * G && t.thrust_n <= 0.85 * p.max_thrust_n() + 1e-12);
    }
}
