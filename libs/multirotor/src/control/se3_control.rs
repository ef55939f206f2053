//! Geometric SE(3) tracking controller (Lee, Leok & McClamroch 2010,
//! "Geometric tracking control of a quadrotor UAV on SE(3)"; Mellinger &
//! Kumar 2011), written for the z-up world of `docs/CONTRACT.md`.
//!
//! With `e_x = x − x_d`, `e_v = v − v_d` (Lee eq. 6–7):
//!
//! * `F_des = −k_x e_x − k_v e_v + m g e₃ + m ẍ_d` (+ the rotor-drag
//!   feed-forward below), thrust `f = F_des · R e₃` (Lee eq. 15 with the
//!   sign of gravity flipped for z-up);
//! * `R_d`: `b₃d = F_des/‖F_des‖` and the heading `x_C = [cos ψ_d, sin ψ_d, 0]`
//!   (Lee eq. 16 / Mellinger & Kumar eq. 6–8, [`super::flatness`]);
//! * `ω_d`, `ω̇_d` (feed-forward) by the flatness map applied to the
//!   commanded thrust acceleration `F_des/m` with the reference jerk, snap
//!   and yaw derivatives, so they are consistent with `R_d` exactly and
//!   equal the reference's body rates when the errors vanish;
//! * `e_R = ½(R_dᵀR − RᵀR_d)^∨`, `e_ω = ω − Rᵀ R_d ω_d` (Lee eq. 10–11);
//! * `M = −k_R e_R − k_ω e_ω + ω × Iω − I(ω̂ Rᵀ R_d ω_d − Rᵀ R_d ω̇_d)`
//!   (Lee eq. 16).
//!
//! Gains are given normalised (per unit mass / per unit inertia), so one set
//! flies vehicles of very different size: `k_x = m·pos_kp`,
//! `k_R = I·att_kp` (per axis), as RotorPy does.
//!
//! # Motor lag and the gain/margin analysis
//!
//! Linearised about hover, each attitude axis is `I θ̈ = M_delivered` and the
//! delivered moment lags the command through the motors,
//! `M_delivered = M_cmd / (τ s + 1)` (thrust ∝ Ω², and Ω follows its
//! command with time constant τ), plus the sample-and-hold of the 200 Hz
//! controller (≈ a delay of `dt/2`). With `M = I(−k_p e_R − k_d e_ω)` the
//! loop gain is
//!
//! `L(s) = (k_p + k_d s) e^{−s dt/2} / (s² (τ s + 1))`.
//!
//! RotorPy's crazyflie gains (`k_p = 544 s⁻²`, `k_d = 46.64 s⁻¹`) with
//! τ = 72 ms cross over at 25 rad/s with a phase margin of **0.5°**
//! ([`attitude_loop_margins`]): the attitude loop barely survives. The
//! design here:
//!
//! 1. [`MotorLagCompensator`]: predict Ω from the command history and boost
//!    the command so that the compensated motors act like a first-order lag
//!    with `τ_eff = 20 ms` (boost `g ≈ 3.3` at 200 Hz, bounded by 4 and by the
//!    rotor speed limits);
//! 2. attitude gains `k_p = 256 s⁻²`, `k_d = 32 s⁻¹` (ω_n = 16 rad/s, ζ = 1)
//!    for roll/pitch and `64 s⁻²`, `16 s⁻¹` for yaw.
//!
//! Resulting margins (computed by [`attitude_loop_margins`], checked in the
//! tests): crazyflie roll/pitch crossover 28.8 rad/s, phase margin 40°, gain
//! margin 20.5 dB; without compensation (τ = 72 ms) the same gains give
//! 10° / 14 dB. Hummingbird (τ = 5 ms, no boost needed): 32.6 rad/s, 62°,
//! 22 dB. The position loop (`pos_kp_xy = 12 s⁻²`, `pos_kd_xy = 7 s⁻¹`,
//! ω_n ≈ 3.5 rad/s; z: 20 s⁻², 9 s⁻¹) sits a factor ≈ 6–8 below the attitude
//! crossover, so the cascade assumption of Lee et al. holds.
//!
//! # Rotor drag feed-forward
//!
//! With the plant's aerodynamics on, each rotor drags with
//! `H_i = −Ω_i diag(k_d, k_d, k_z) v_hub,i`, `v_hub,i = Rᵀv + ω × r_i`
//! (body frame). The controller evaluates the same model with the
//! compensator's predicted rotor speeds and subtracts the force `R ΣH_i`
//! from `F_des` and the moment `Σ r_i × H_i` from `M`. The model is the
//! agent's own (its vehicle model's `k_d`, `k_z`); with a model without
//! rotor drag the agent switches it off.
//!
//! # Disturbance rejection
//! With [`Se3Gains::disturbance`] enabled the controller keeps an
//! external-force observer and an integral of the position error
//! ([`super::disturbance`]) and adds `−d̂/m + a_I` to the wanted thrust
//! acceleration: `F_des = … − d̂ + m a_I`. [`Se3Controller::observe`] feeds
//! them once per control period (the supervisor calls it whatever the
//! mode, so the estimate is ready when tracking starts); the integral runs
//! only while tracking and while the feedback is not saturated. The slow
//! change of `d̂` is left out of the rate feed-forward.

use super::allocation::Allocator;
use super::disturbance::{DisturbanceConfig, ForceObserver, PositionIntegral};
use super::flatness::{attitude_from_thrust, kinematics_from_thrust};
use super::motor_lag::{MotorLagCompensator, MotorLagConfig};
use super::{check_gain, ControlError, ControlOutput, VehicleState};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;
use swarm_proto::trajectory::FlatOutputs;

/// Gains of the SE(3) controller, normalised per unit mass (position) and
/// per unit inertia (attitude).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Se3Gains {
    /// Position gain, horizontal, s⁻² (`k_x = m·pos_kp`).
    pub pos_kp_xy_per_s2: f64,
    /// Position gain, vertical, s⁻².
    pub pos_kp_z_per_s2: f64,
    /// Velocity gain, horizontal, s⁻¹.
    pub pos_kd_xy_per_s: f64,
    /// Velocity gain, vertical, s⁻¹.
    pub pos_kd_z_per_s: f64,
    /// Bound on the norm of the feedback acceleration `−kp e_x − kd e_v`,
    /// m/s² (keeps large position errors from demanding extreme tilts).
    pub max_feedback_acc_m_s2: f64,
    /// Attitude gain, roll/pitch, s⁻² (`k_R = I·att_kp`).
    pub att_kp_rp_per_s2: f64,
    /// Attitude gain, yaw, s⁻².
    pub att_kp_yaw_per_s2: f64,
    /// Angular-velocity gain, roll/pitch, s⁻¹.
    pub att_kd_rp_per_s: f64,
    /// Angular-velocity gain, yaw, s⁻¹.
    pub att_kd_yaw_per_s: f64,
    /// Use the flatness feed-forward `ω_d`, `ω̇_d`.
    pub rate_feedforward: bool,
    /// Compensate the modelled rotor drag (see the module documentation).
    pub drag_feedforward: bool,
    /// Motor-lag compensation.
    pub motor: MotorLagConfig,
    /// External-force observer and integral action (off by default).
    pub disturbance: DisturbanceConfig,
}

impl Default for Se3Gains {
    fn default() -> Self {
        Self {
            pos_kp_xy_per_s2: 12.0,
            pos_kp_z_per_s2: 20.0,
            pos_kd_xy_per_s: 7.0,
            pos_kd_z_per_s: 9.0,
            max_feedback_acc_m_s2: 12.0,
            att_kp_rp_per_s2: 256.0,
            att_kp_yaw_per_s2: 64.0,
            att_kd_rp_per_s: 32.0,
            att_kd_yaw_per_s: 16.0,
            rate_feedforward: true,
            drag_feedforward: true,
            motor: MotorLagConfig::default(),
            disturbance: DisturbanceConfig::default(),
        }
    }
}

impl Se3Gains {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_gain("pos_kp_xy_per_s2", self.pos_kp_xy_per_s2, false)?;
        check_gain("pos_kp_z_per_s2", self.pos_kp_z_per_s2, false)?;
        check_gain("pos_kd_xy_per_s", self.pos_kd_xy_per_s, false)?;
        check_gain("pos_kd_z_per_s", self.pos_kd_z_per_s, false)?;
        check_gain("max_feedback_acc_m_s2", self.max_feedback_acc_m_s2, false)?;
        check_gain("att_kp_rp_per_s2", self.att_kp_rp_per_s2, false)?;
        check_gain("att_kp_yaw_per_s2", self.att_kp_yaw_per_s2, false)?;
        check_gain("att_kd_rp_per_s", self.att_kd_rp_per_s, false)?;
        check_gain("att_kd_yaw_per_s", self.att_kd_yaw_per_s, false)?;
        self.disturbance.validate()?;
        self.motor.validate()
    }
}

/// Stability margins of one linearised attitude axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopMargins {
    /// Gain crossover frequency, rad/s.
    pub crossover_rad_s: f64,
    /// Phase margin, degrees.
    pub phase_margin_deg: f64,
    /// Gain margin, dB (infinite if the phase never reaches −180°).
    pub gain_margin_db: f64,
}

/// Margins of `L(s) = (k_p + k_d s) e^{−s·delay} / (s² (τ s + 1))` (one
/// attitude axis, normalised by inertia, motors of time constant `tau_s`,
/// `delay_s` ≈ half the control period for the zero-order hold).
pub fn attitude_loop_margins(kp: f64, kd: f64, tau_s: f64, delay_s: f64) -> LoopMargins {
    let mag = |w: f64| {
        (kp * kp + kd * kd * w * w).sqrt() / (w * w * (1.0 + tau_s * tau_s * w * w).sqrt())
    };
    let phase =
        |w: f64| (kd * w).atan2(kp) - std::f64::consts::PI - (tau_s * w).atan() - w * delay_s;
    // |L| decreases monotonically for these loops: bisect on log ω.
    let bisect = |f: &dyn Fn(f64) -> f64| {
        let (mut lo, mut hi) = (1e-3f64, 1e5f64);
        for _ in 0..200 {
            let mid = (lo * hi).sqrt();
            if f(mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        (lo * hi).sqrt()
    };
    let wc = bisect(&|w| mag(w) - 1.0);
    let pm = (phase(wc) + std::f64::consts::PI).to_degrees();
    // phase crossover: first ω above the phase maximum where phase = −π
    let mut gm = f64::INFINITY;
    let mut prev = phase(1e-3);
    let mut w = 1e-3;
    while w < 1e5 {
        let w2 = w * 1.01;
        let ph = phase(w2);
        if prev > -std::f64::consts::PI && ph <= -std::f64::consts::PI {
            gm = -20.0 * mag(w2).log10();
            break;
        }
        prev = ph;
        w = w2;
    }
    LoopMargins {
        crossover_rad_s: wc,
        phase_margin_deg: pm,
        gain_margin_db: gm,
    }
}

/// Thrust and moments wanted by a controller, before allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WrenchCommand {
    pub thrust_n: f64,
    pub moments: Vector3<f64>,
    pub r_des: Matrix3<f64>,
    pub w_des: Vector3<f64>,
    pub e_r: Vector3<f64>,
    /// Angular-velocity error `e_ω = ω − Rᵀ R_d ω_d`, rad/s.
    pub e_w: Vector3<f64>,
    pub psi: f64,
    pub e_x: Vector3<f64>,
}

/// The geometric SE(3) controller with allocation and motor-lag
/// compensation; the node calls [`Se3Controller::update`] at a fixed rate.
#[derive(Debug, Clone)]
pub struct Se3Controller {
    gains: Se3Gains,
    mass: f64,
    inertia: Matrix3<f64>,
    k_d: f64,
    k_z: f64,
    rotor_pos: [Vector3<f64>; 4],
    allocator: Allocator,
    lag: MotorLagCompensator,
    last_r_des: Matrix3<f64>,
    k_eta: f64,
    /// The observer and the integral, when enabled.
    rejection: Option<(ForceObserver, PositionIntegral)>,
    /// The last wrench's feedback acceleration was clamped.
    feedback_clamped: bool,
}

impl Se3Controller {
    pub fn new(params: &MultirotorParams, gains: Se3Gains) -> Result<Self, ControlError> {
        gains.validate()?;
        if params.rotors.len() != 4 {
            return Err(ControlError::NotAQuadrotor(params.rotors.len()));
        }
        Ok(Self {
            gains,
            mass: params.mass_kg,
            inertia: params.inertia(),
            k_d: params.k_d_kg_per_rad,
            k_z: params.k_z_kg_per_rad,
            rotor_pos: [0, 1, 2, 3].map(|i| params.rotor_position(i)),
            allocator: Allocator::new(params)?,
            lag: MotorLagCompensator::new(params, gains.motor)?,
            last_r_des: Matrix3::identity(),
            k_eta: params.k_eta_n_per_rad_s2,
            rejection: gains.disturbance.enabled.then(|| {
                (
                    ForceObserver::new(params.mass_kg, &gains.disturbance),
                    PositionIntegral::new(&gains.disturbance),
                )
            }),
            feedback_clamped: false,
        })
    }

    /// Feed the disturbance rejection (a no-op when it is off): the
    /// estimate `state`, the rotor speeds the motors deliver now
    /// `rotor_speeds` (rad/s, the motor-lag prediction), `dt` (s) since the
    /// previous call, and the reference when tracking (the integral runs
    /// only then).
    pub fn observe(
        &mut self,
        state: &VehicleState,
        reference: Option<&FlatOutputs>,
        rotor_speeds: &[f64; 4],
        dt: f64,
    ) {
        if self.rejection.is_none() {
            return;
        }
        let r = so3::rot(&state.q);
        let thrust: f64 = rotor_speeds
            .iter()
            .filter(|w| w.is_finite())
            .map(|w| self.k_eta * w * w)
            .sum();
        let mut body = Vector3::new(0.0, 0.0, thrust);
        if self.gains.drag_feedforward {
            body += self.rotor_drag(&r, state, rotor_speeds).0;
        }
        let applied = r * body;
        let clamped = self.feedback_clamped;
        if let Some((observer, integral)) = &mut self.rejection {
            observer.update(&state.v, &applied, dt);
            if let Some(reference) = reference {
                integral.update(&(state.p - reference.p), dt, clamped);
            }
        }
    }

    /// Forget the disturbance estimate and the integral (e.g. while the
    /// vehicle stands on the ground, whose reaction is no disturbance to
    /// reject).
    pub fn reset_disturbance(&mut self) {
        if let Some((observer, integral)) = &mut self.rejection {
            observer.reset();
            integral.reset();
        }
    }

    /// The disturbance estimate `d̂` (world, N) and the integral's
    /// acceleration `a_I` (m/s²), when the rejection is on.
    pub fn disturbance(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        self.rejection
            .as_ref()
            .map(|(o, i)| (o.estimate(), i.accel()))
    }

    pub fn gains(&self) -> &Se3Gains {
        &self.gains
    }

    pub fn allocator(&self) -> &Allocator {
        &self.allocator
    }

    /// The motor-lag compensator (to `reset` the predicted rotor speeds, or
    /// to share it with other controllers).
    pub fn motor_lag(&mut self) -> &mut MotorLagCompensator {
        &mut self.lag
    }

    /// One control step: `state` (estimate), `reference` (flat outputs at
    /// the current time), `dt` (s since the previous call). Returns the
    /// rotor speed commands and diagnostics.
    pub fn update(
        &mut self,
        state: &VehicleState,
        reference: &FlatOutputs,
        dt: f64,
    ) -> ControlOutput {
        let predicted = self.lag.predicted();
        self.observe(state, Some(reference), &predicted, dt);
        let w = self.wrench(state, reference, &predicted);
        let alloc = self.allocator.allocate(w.thrust_n, &w.moments);
        let rotor_speeds = self.lag.command(&alloc.rotor_speeds, dt);
        ControlOutput::new(&w, &alloc, rotor_speeds)
    }

    /// The control law proper (Lee et al. 2010 eq. 15–16), without
    /// allocation: `rotor_speeds` (rad/s, the current estimate) scale the
    /// drag feed-forward.
    pub fn wrench(
        &mut self,
        state: &VehicleState,
        reference: &FlatOutputs,
        rotor_speeds: &[f64; 4],
    ) -> WrenchCommand {
        let g = &self.gains;
        let m = self.mass;
        let j = &self.inertia;
        let r = so3::rot(&state.q);
        let e3 = Vector3::z();
        let e_x = state.p - reference.p;
        let e_v = state.v - reference.v;
        let mut a_fb = -Vector3::new(
            g.pos_kp_xy_per_s2 * e_x.x + g.pos_kd_xy_per_s * e_v.x,
            g.pos_kp_xy_per_s2 * e_x.y + g.pos_kd_xy_per_s * e_v.y,
            g.pos_kp_z_per_s2 * e_x.z + g.pos_kd_z_per_s * e_v.z,
        );
        let n = a_fb.norm();
        self.feedback_clamped = n > g.max_feedback_acc_m_s2;
        if self.feedback_clamped {
            a_fb *= g.max_feedback_acc_m_s2 / n;
        }
        // thrust acceleration wanted, m/s² (F_des / m)
        let mut t_des = a_fb + reference.a + e3 * G;
        if let Some((observer, integral)) = &self.rejection {
            t_des += integral.accel() - observer.estimate() / m;
        }
        let (drag_f, drag_m) = if g.drag_feedforward {
            self.rotor_drag(&r, state, rotor_speeds)
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        t_des -= r * drag_f / m;
        // The drag turns with the velocity: its rate enters the jerk that
        // the rate feed-forward sees. d/dt(R H) for H = −ΣΩ D Rᵀ v,
        // D = diag(k_d, k_d, k_z), with v̇ ≈ ẍ_d and Ṙ = R ω̂:
        // −ΣΩ R (D Rᵀ ẍ_d + (ω̂ D − D ω̂) Rᵀ v).
        let mut jerk = reference.j;
        if g.drag_feedforward {
            let sum: f64 = rotor_speeds.iter().filter(|w| w.is_finite()).sum();
            let d = Matrix3::from_diagonal(&Vector3::new(self.k_d, self.k_d, self.k_z));
            let wh = so3::hat(&state.w);
            let rt = r.transpose();
            let h_dot = -(r * (d * rt * reference.a + (wh * d - d * wh) * rt * state.v)) * sum;
            jerk -= h_dot / m;
        }
        let (r_d, w_d, wd_d) = if g.rate_feedforward {
            match kinematics_from_thrust(
                &t_des,
                &jerk,
                &reference.s,
                reference.yaw,
                reference.yaw_rate,
                reference.yaw_acc,
            ) {
                Ok(k) => (k.r, k.w, k.w_dot),
                Err(_) => (
                    self.fallback_attitude(&t_des, reference.yaw),
                    Vector3::zeros(),
                    Vector3::zeros(),
                ),
            }
        } else {
            (
                self.fallback_attitude(&t_des, reference.yaw),
                Vector3::zeros(),
                Vector3::zeros(),
            )
        };
        self.last_r_des = r_d;
        let thrust_n = m * t_des.dot(&(r * e3));
        let e_r = so3::attitude_error(&r, &r_d);
        let rt_rd = r.transpose() * r_d;
        let w_d_b = rt_rd * w_d; // ω_d expressed in the current body frame
        let e_w = state.w - w_d_b;
        let kr = Vector3::new(g.att_kp_rp_per_s2, g.att_kp_rp_per_s2, g.att_kp_yaw_per_s2);
        let kw = Vector3::new(g.att_kd_rp_per_s, g.att_kd_rp_per_s, g.att_kd_yaw_per_s);
        let fb = j * (-kr.component_mul(&e_r) - kw.component_mul(&e_w));
        let moments = fb + state.w.cross(&(j * state.w))
            - j * (so3::hat(&state.w) * w_d_b - rt_rd * wd_d)
            - drag_m;
        WrenchCommand {
            thrust_n,
            moments,
            r_des: r_d,
            w_des: w_d,
            e_r,
            e_w,
            psi: so3::attitude_error_function(&r, &r_d),
            e_x,
        }
    }

    /// Modelled rotor drag (RotorPy): body force `Σ H_i` and moment
    /// `Σ r_i × H_i`, `H_i = −Ω_i diag(k_d, k_d, k_z)(Rᵀv + ω × r_i)`.
    fn rotor_drag(
        &self,
        r: &Matrix3<f64>,
        state: &VehicleState,
        rotor_speeds: &[f64; 4],
    ) -> (Vector3<f64>, Vector3<f64>) {
        let v_b = r.transpose() * state.v;
        let mut f = Vector3::zeros();
        let mut mom = Vector3::zeros();
        for (ri, om) in self.rotor_pos.iter().zip(rotor_speeds) {
            if !om.is_finite() {
                continue;
            }
            let vi = v_b + state.w.cross(ri);
            let h = -Vector3::new(self.k_d * vi.x, self.k_d * vi.y, self.k_z * vi.z) * *om;
            f += h;
            mom += ri.cross(&h);
        }
        (f, mom)
    }

    /// `R_d` without feed-forward; at the singularities keep the last one.
    fn fallback_attitude(&self, t: &Vector3<f64>, yaw: f64) -> Matrix3<f64> {
        attitude_from_thrust(t, yaw).unwrap_or(self.last_r_des)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;
    use nalgebra::UnitQuaternion;

    #[test]
    fn hover_gives_hover_rotor_speeds() {
        for name in ["crazyflie", "hummingbird"] {
            let p = vehicle(name);
            let mut c = Se3Controller::new(&p, Se3Gains::default()).unwrap();
            let pos = Vector3::new(0.5, -1.0, 1.0);
            let s = VehicleState::at_rest(pos, 0.4);
            let out = c.update(&s, &FlatOutputs::hold(pos, 0.4), 0.005);
            for w in out.rotor_speeds {
                assert!((w - p.hover_rotor_speed()).abs() < 1e-6, "{name}: {w}");
            }
            assert!(out.e_r.norm() < 1e-12 && out.psi.abs() < 1e-12 && !out.saturated);
            assert!((out.thrust_n - p.mass_kg * G).abs() < 1e-12);
        }
    }

    /// e_R sign: a body rolled by +δ about x (relative to R_d) gives
    /// e_R ≈ +δ e₁ and a restoring (negative) roll moment.
    #[test]
    fn attitude_error_signs() {
        let p = vehicle("crazyflie");
        let mut c = Se3Controller::new(&p, Se3Gains::default()).unwrap();
        for (axis, k) in [(Vector3::x(), 0), (Vector3::y(), 1), (Vector3::z(), 2)] {
            let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 1.0), 0.0);
            s.q = UnitQuaternion::from_scaled_axis(axis * 0.05);
            let w = c.wrench(&s, &FlatOutputs::hold(s.p, 0.0), &[0.0; 4]);
            assert!((w.e_r[k] - 0.05).abs() < 1e-3, "{}", w.e_r);
            assert!(w.moments[k] < 0.0, "axis {k}: {}", w.moments);
            // a positive body rate is damped
            let mut s2 = VehicleState::at_rest(s.p, 0.0);
            s2.w = axis * 1.0;
            let w2 = c.wrench(&s2, &FlatOutputs::hold(s.p, 0.0), &[0.0; 4]);
            assert!(w2.moments[k] < 0.0);
        }
        // position error +x → the thrust vector tilts towards −x: R_d pitches
        // nose-up (negative rotation about −… i.e. b3d has negative x)
        let s = VehicleState::at_rest(Vector3::new(0.1, 0.0, 1.0), 0.0);
        let w = c.wrench(
            &s,
            &FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.0),
            &[0.0; 4],
        );
        assert!(w.r_des[(0, 2)] < 0.0);
    }

    /// The reference's flat state is reproduced exactly when the vehicle is
    /// on the reference: R_d = R_ref, ω_d = ω_ref and the moments are the
    /// flatness moments.
    #[test]
    fn feedforward_matches_flatness_on_reference() {
        let p = vehicle("crazyflie");
        let g = Se3Gains {
            drag_feedforward: false,
            ..Default::default()
        };
        let mut c = Se3Controller::new(&p, g).unwrap();
        let reference = FlatOutputs {
            p: Vector3::new(1.0, 0.0, 1.0),
            v: Vector3::new(0.0, 1.57, 0.0),
            a: Vector3::new(-2.47, 0.0, 0.0),
            j: Vector3::new(0.0, -3.87, 0.0),
            s: Vector3::new(6.09, 0.0, 0.0),
            yaw: 0.2,
            yaw_rate: 0.3,
            yaw_acc: -0.1,
        };
        let fs = crate::control::flat_to_state(&reference, p.mass_kg, &p.inertia()).unwrap();
        let s = VehicleState {
            p: reference.p,
            v: reference.v,
            q: so3::quat_from_rot(&fs.r),
            w: fs.w,
        };
        let w = c.wrench(&s, &reference, &[0.0; 4]);
        assert!(w.e_r.norm() < 1e-12 && (w.w_des - fs.w).norm() < 1e-12);
        assert!((w.thrust_n - fs.thrust_n).abs() < 1e-12);
        assert!(
            (w.moments - fs.moments).norm() < 1e-15,
            "{} vs {}",
            w.moments,
            fs.moments
        );
    }

    #[test]
    fn default_gains_have_margins_on_both_vehicles() {
        let g = Se3Gains::default();
        let dt = 0.005;
        for (name, min_pm) in [("crazyflie", 35.0), ("hummingbird", 55.0)] {
            let p = vehicle(name);
            let tau = g.motor.effective_tau(p.motor_tau_s, dt);
            let rp = attitude_loop_margins(g.att_kp_rp_per_s2, g.att_kd_rp_per_s, tau, dt / 2.0);
            let yaw = attitude_loop_margins(g.att_kp_yaw_per_s2, g.att_kd_yaw_per_s, tau, dt / 2.0);
            assert!(
                rp.phase_margin_deg > min_pm && rp.gain_margin_db > 15.0,
                "{name}: {rp:?}"
            );
            assert!(
                yaw.phase_margin_deg > min_pm && yaw.gain_margin_db > 15.0,
                "{name}: {yaw:?}"
            );
            // position loop well below the attitude crossover
            assert!(g.pos_kp_xy_per_s2.sqrt() * 5.0 < rp.crossover_rad_s);
        }
        // RotorPy's gains on the uncompensated crazyflie: almost no margin
        let rotorpy = attitude_loop_margins(544.0, 46.64, 0.072, dt / 2.0);
        assert!(rotorpy.phase_margin_deg < 3.0, "{rotorpy:?}");
    }

    #[test]
    fn bad_gains_are_rejected() {
        let p = vehicle("crazyflie");
        let g = Se3Gains {
            att_kp_rp_per_s2: f64::NAN,
            ..Default::default()
        };
        assert!(matches!(
            Se3Controller::new(&p, g),
            Err(ControlError::BadGain { .. })
        ));
    }
}
