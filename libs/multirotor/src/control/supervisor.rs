//! Sequential composition of controllers (Burridge, Rizzi & Koditschek
//! 1999): each controller has a stated domain, the goal set of each lies in
//! the domain of the next, and the supervisor switches only into a
//! controller whose domain contains the current state.
//!
//! | mode | controller | domain |
//! | --- | --- | --- |
//! | `recover` | [`AttitudeController`] with [`recovery_target`] | everything |
//! | `hover` | [`HoverController`] at a hold point | [`HoverDomain`]: upright, small roll/pitch, rates, speed, position error |
//! | `track` | [`Se3Controller`] on the reference | [`TrackDomain`]: Lee's attitude basin (below), bounded position error |
//! | `attitude` | [`AttitudeController::track`] on a planned attitude and thrust (no position loop) | entered only by command ([`Supervisor::update_attitude`]), from `track`; left into `recover` (or `hover` if already inside its domain) |
//!
//! **The SE(3) domain** (Lee, Leok & McClamroch 2010, Prop. 1 and its use in
//! Prop. 2/3). With `M = −k_R e_R − k_Ω e_Ω + …` the attitude error obeys
//! `J ė_Ω = −k_R e_R − k_Ω e_Ω`, and with `Ψ̇ = e_R·e_Ω` the function
//! `V = ½ e_Ωᵀ J e_Ω + k_R Ψ` has `V̇ = −k_Ω ‖e_Ω‖² ≤ 0`. So `Ψ(t) ≤ V(0)/k_R`,
//! and `Ψ` never reaches the antipodal set `Ψ = 2` if `V(0) < 2 k_R`,
//! which `½ λ_max(J) ‖e_Ω(0)‖² + k_R Ψ(0) < 2 k_R` guarantees:
//! `Ψ(0) < 2` and `‖e_Ω(0)‖² < (2/λ_max(J)) k_R (2 − Ψ(0))` (λ_max makes it a
//! sufficient bound; the published statement with λ_min is not implied by
//! the Lyapunov argument). Our gains are normalised, `k_R = J K_p`,
//! `k_Ω = J K_d` with diagonal `K_p`, `K_d`, so the closed loop is
//! `ė_Ω = −K_p e_R − K_d e_Ω` and the same argument with
//! `V = ½ e_Ωᵀ K_p⁻¹ e_Ω + Ψ` (`V̇ = −e_Ωᵀ K_p⁻¹ K_d e_Ω`) gives the exact
//! domain [`se3_attitude_lyapunov`] `= ½ Σ e_Ω,i²/k_p,i + Ψ < 2` (for
//! `K_p = k_p I` this is Lee's bound with `J → I`). The proof ignores motor
//! lag and saturation, so [`TrackDomain`] keeps a margin (`V < 1` by
//! default), bounds the position error (Lee's Prop. 3 needs bounded
//! `e_x` so that `F_des` stays bounded) and requires the SE(3) wrench at
//! the current state to be within the rotors' limits (no saturation).
//!
//! Hysteresis: a mode is *entered* only if the state is inside its domain
//! shrunk by `entry_scale` (0.6), and kept while it is inside the full
//! domain, so the supervisor does not chatter on a boundary. The goal of
//! `recover` (upright, slow) is inside the hover domain; the goal of `hover`
//! (at rest at the hold point) is inside the track domain whenever the
//! reference starts near the hold point. The `attitude` mode is the
//! attitude-only phase of a planned manoeuvre (Mellinger, Michael & Kumar
//! 2012): its goal (level again, rates small after the planned roll back)
//! lies in the domain of `recover`, which is everything.

use super::allocation::Allocator;
use super::attitude::{
    recovery_target, AttitudeController, AttitudeGains, AttitudeSetpoint, RecoveryConfig,
};
use super::hover::{HoverController, HoverDomain, HoverGains};
use super::motor_lag::MotorLagCompensator;
use super::se3_control::{Se3Controller, Se3Gains, WrenchCommand};
use super::{check_gain, ControlError, ControlOutput, VehicleState};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_proto::trajectory::FlatOutputs;

/// Control mode, published in the agent state as a short lowercase string.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    Recover,
    Hover,
    Track,
    Attitude,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Recover => "recover",
            Mode::Hover => "hover",
            Mode::Track => "track",
            Mode::Attitude => "attitude",
        }
    }
}

impl std::fmt::Display for Mode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Domain of the SE(3) tracking mode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackDomain {
    /// Bound on `V = ½ Σ e_Ω,i²/k_p,i + Ψ` (theory: < 2).
    pub max_lyapunov: f64,
    /// Largest position error to the reference, m.
    pub max_pos_err_m: f64,
    /// Also require the SE(3) wrench at the current state to be feasible
    /// (no thrust clipping, no roll/pitch scaling): Lee's argument assumes
    /// the moment is delivered, and on the hummingbird a 74° tilt with
    /// 7 rad/s (V ≈ 0.9) saturates the rotors and diverges.
    pub require_unsaturated: bool,
}

impl Default for TrackDomain {
    fn default() -> Self {
        Self {
            max_lyapunov: 1.0,
            max_pos_err_m: 1.0,
            require_unsaturated: true,
        }
    }
}

/// `V = ½ Σ e_Ω,i² / k_p,i + Ψ` for the normalised gains (see the module
/// documentation); the SE(3) attitude loop converges from `V < 2`.
pub fn se3_attitude_lyapunov(e_w: &Vector3<f64>, psi: f64, kp_rp: f64, kp_yaw: f64) -> f64 {
    0.5 * (e_w.x * e_w.x / kp_rp + e_w.y * e_w.y / kp_rp + e_w.z * e_w.z / kp_yaw) + psi
}

/// Everything the supervisor needs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
pub struct SupervisorConfig {
    pub se3: Se3Gains,
    pub hover: HoverGains,
    pub hover_domain: HoverDomain,
    pub attitude: AttitudeGains,
    pub recovery: RecoveryConfig,
    pub track_domain: TrackDomain,
    /// Entry domains are the stay domains scaled by this (0 < s ≤ 1);
    /// `None`/absent means 0.6.
    pub entry_scale: Option<f64>,
}

/// The mode supervisor; owns the three controllers, one allocator and one
/// motor-lag compensator (so the rotor-speed prediction survives switches).
#[derive(Debug, Clone)]
pub struct Supervisor {
    params: MultirotorParams,
    cfg: SupervisorConfig,
    entry: f64,
    se3: Se3Controller,
    hover: HoverController,
    attitude: AttitudeController,
    allocator: Allocator,
    lag: MotorLagCompensator,
    mode: Mode,
    hold: FlatOutputs,
}

impl Supervisor {
    /// Starts in `recover`; the first [`update`](Self::update) moves to
    /// `hover` (holding the current position) if the state allows.
    pub fn new(params: &MultirotorParams, cfg: SupervisorConfig) -> Result<Self, ControlError> {
        let entry = cfg.entry_scale.unwrap_or(0.6);
        if !(entry > 0.0 && entry <= 1.0) {
            return Err(ControlError::BadGain {
                name: "entry_scale",
                value: entry,
                rule: "in (0, 1]",
            });
        }
        check_gain(
            "track_domain.max_lyapunov",
            cfg.track_domain.max_lyapunov,
            false,
        )?;
        check_gain(
            "track_domain.max_pos_err_m",
            cfg.track_domain.max_pos_err_m,
            false,
        )?;
        Ok(Self {
            params: params.clone(),
            cfg,
            entry,
            se3: Se3Controller::new(params, cfg.se3)?,
            hover: HoverController::new(params, cfg.hover)?,
            attitude: AttitudeController::new(params, cfg.attitude)?,
            allocator: Allocator::new(params)?,
            lag: MotorLagCompensator::new(params, cfg.se3.motor)?,
            mode: Mode::Recover,
            hold: FlatOutputs::default(),
        })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The hold point of `hover` mode.
    pub fn hold_point(&self) -> &FlatOutputs {
        &self.hold
    }

    /// The motor-lag compensator (e.g. to `reset` the rotor speeds).
    pub fn motor_lag(&mut self) -> &mut MotorLagCompensator {
        &mut self.lag
    }

    /// The SE(3) controller's disturbance rejection: forget its estimate
    /// and integral ([`Se3Controller::reset_disturbance`]).
    pub fn reset_disturbance(&mut self) {
        self.se3.reset_disturbance();
    }

    /// The SE(3) controller's disturbance estimate and integral, when on
    /// ([`Se3Controller::disturbance`]).
    pub fn disturbance(&self) -> Option<(Vector3<f64>, Vector3<f64>)> {
        self.se3.disturbance()
    }

    fn in_track_domain(
        &mut self,
        state: &VehicleState,
        reference: &FlatOutputs,
        scale: f64,
    ) -> bool {
        let w = self.se3.wrench(state, reference, &self.lag.predicted());
        let g = &self.cfg.se3;
        let td = self.cfg.track_domain;
        let v = se3_attitude_lyapunov(&w.e_w, w.psi, g.att_kp_rp_per_s2, g.att_kp_yaw_per_s2);
        let feasible = !td.require_unsaturated || {
            let a = self.allocator.allocate(w.thrust_n, &w.moments);
            !a.thrust_clipped && a.roll_pitch_scale >= 1.0
        };
        v < td.max_lyapunov * scale && w.e_x.norm() < td.max_pos_err_m * scale && feasible
    }

    /// Whether `state` is inside the `track` domain for `reference`: the
    /// stay domain (`entry = false`) or the stricter entry domain.
    pub fn track_domain_contains(
        &mut self,
        state: &VehicleState,
        reference: &FlatOutputs,
        entry: bool,
    ) -> bool {
        let scale = if entry { self.entry } else { 1.0 };
        self.in_track_domain(state, reference, scale)
    }

    fn hold_here(&mut self, state: &VehicleState) {
        self.hold = FlatOutputs::hold(state.p, so3::yaw_of(&state.q));
    }

    /// Choose the mode for this state: `reference` is the trajectory to
    /// track (flat outputs now), or `None` to hover.
    fn transition(&mut self, state: &VehicleState, reference: Option<&FlatOutputs>) {
        let entry = self.entry;
        let hd = self.cfg.hover_domain;
        match self.mode {
            Mode::Recover | Mode::Attitude => {
                self.mode = Mode::Recover;
                if hd.contains(state, &state.p, entry) {
                    self.hold_here(state);
                    self.mode = Mode::Hover;
                }
            }
            Mode::Hover => {
                if !hd.contains(state, &self.hold.p, 1.0) {
                    self.mode = Mode::Recover;
                }
            }
            Mode::Track => {
                let keep = reference.is_some_and(|r| self.in_track_domain(state, r, 1.0));
                if !keep {
                    self.hold_here(state);
                    self.mode = if hd.contains(state, &state.p, 1.0) {
                        Mode::Hover
                    } else {
                        Mode::Recover
                    };
                }
            }
        }
        // the goal is tracking: enter it from hover when its domain allows
        if self.mode == Mode::Hover {
            if let Some(r) = reference {
                if self.in_track_domain(state, r, entry) {
                    self.mode = Mode::Track;
                }
            }
        }
        if self.mode == Mode::Recover && hd.contains(state, &state.p, entry) {
            self.hold_here(state);
            self.mode = Mode::Hover;
        }
    }

    /// In hover with a reference out of reach: move the hold point towards
    /// it at `approach_speed_m_s` (a chain of hover funnels whose goals end
    /// inside the tracking domain).
    fn approach(&mut self, reference: Option<&FlatOutputs>, dt: f64) {
        let speed = self.cfg.hover.approach_speed_m_s;
        self.hold.v = Vector3::zeros();
        if let (Mode::Hover, Some(r)) = (self.mode, reference) {
            let d = r.p - self.hold.p;
            let step = speed * dt.max(0.0);
            if d.norm() > step && d.norm() > 1e-9 {
                self.hold.v = d / d.norm() * speed;
                self.hold.p += d / d.norm() * step;
            } else {
                self.hold.p = r.p;
            }
            self.hold.yaw = r.yaw;
        }
    }

    /// One control step: `state` (estimate), `reference` (flat outputs at
    /// the current time, or `None` to hold position), `dt` (s since the
    /// previous call). Returns the output and the mode that produced it.
    pub fn update(
        &mut self,
        state: &VehicleState,
        reference: Option<&FlatOutputs>,
        dt: f64,
    ) -> (ControlOutput, Mode) {
        let tracking = reference.filter(|_| self.mode == Mode::Track);
        self.se3.observe(state, tracking, &self.lag.predicted(), dt);
        self.transition(state, reference);
        self.approach(reference, dt);
        let predicted = self.lag.predicted();
        let w: WrenchCommand = match (self.mode, reference) {
            (Mode::Track, Some(r)) => self.se3.wrench(state, r, &predicted),
            (Mode::Hover, _) | (Mode::Track, None) => self.hover.wrench(state, &self.hold),
            (Mode::Recover | Mode::Attitude, _) => {
                let target = recovery_target(state, &self.params, &self.cfg.recovery);
                let (m, e) = self.attitude.moments(state, &target);
                let r = so3::rot(&state.q);
                WrenchCommand {
                    thrust_n: target.thrust_n,
                    moments: m,
                    r_des: target.r_des,
                    w_des: Vector3::zeros(),
                    e_r: e,
                    e_w: state.w,
                    psi: so3::attitude_error_function(&r, &target.r_des),
                    e_x: Vector3::zeros(),
                }
            }
        };
        (self.output(&w, dt), self.mode)
    }

    /// One control step of the `attitude` mode: track the planned attitude
    /// and thrust `sp` with feed-forward, no position loop. The next
    /// [`update`](Self::update) leaves the mode (into `recover`, or `hover`
    /// when the state is inside its entry domain).
    pub fn update_attitude(
        &mut self,
        state: &VehicleState,
        sp: &AttitudeSetpoint,
        dt: f64,
    ) -> (ControlOutput, Mode) {
        self.se3.observe(state, None, &self.lag.predicted(), dt);
        self.mode = Mode::Attitude;
        let (m, e) = self.attitude.track(state, sp);
        let r = so3::rot(&state.q);
        let w = WrenchCommand {
            thrust_n: sp.thrust_n,
            moments: m,
            r_des: sp.r_des,
            w_des: sp.w_des,
            e_r: e,
            e_w: state.w - r.transpose() * sp.r_des * sp.w_des,
            psi: so3::attitude_error_function(&r, &sp.r_des),
            e_x: Vector3::zeros(),
        };
        (self.output(&w, dt), self.mode)
    }

    /// Allocate a wrench to rotor speeds (through the motor-lag compensator).
    fn output(&mut self, w: &WrenchCommand, dt: f64) -> ControlOutput {
        let alloc = self.allocator.allocate(w.thrust_n, &w.moments);
        let rotor_speeds = self.lag.command(&alloc.rotor_speeds, dt);
        ControlOutput::new(w, &alloc, rotor_speeds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;

    #[test]
    fn modes_are_short_lowercase_strings() {
        assert_eq!(Mode::Recover.as_str(), "recover");
        assert_eq!(serde_json::to_string(&Mode::Track).unwrap(), "\"track\"");
        assert_eq!(Mode::Hover.to_string(), "hover");
    }

    #[test]
    fn switches_only_into_a_containing_domain() {
        let p = vehicle("crazyflie");
        let mut s = Supervisor::new(&p, SupervisorConfig::default()).unwrap();
        let at = Vector3::new(0.0, 0.0, 1.0);
        // at rest: recover → hover at once, then track when a reference nearby is given
        let rest = VehicleState::at_rest(at, 0.0);
        let (_, m) = s.update(&rest, None, 0.005);
        assert_eq!(m, Mode::Hover);
        let r = FlatOutputs::hold(at + Vector3::new(0.1, 0.0, 0.0), 0.0);
        assert_eq!(s.update(&rest, Some(&r), 0.005).1, Mode::Track);
        // a far reference is not entered from hover
        let mut s2 = Supervisor::new(&p, SupervisorConfig::default()).unwrap();
        s2.update(&rest, None, 0.005);
        let far = FlatOutputs::hold(at + Vector3::new(5.0, 0.0, 0.0), 0.0);
        assert_eq!(s2.update(&rest, Some(&far), 0.005).1, Mode::Hover);
        // inverted: recover, whatever the request
        let mut inv = rest;
        inv.q = so3::from_rpy(3.0, 0.0, 0.0);
        assert_eq!(s.update(&inv, Some(&r), 0.005).1, Mode::Recover);
        // spinning fast upright: outside Lee's basin (V ≥ 1) and the hover domain
        let mut spin = rest;
        spin.w = Vector3::new(25.0, 0.0, 0.0);
        let mut s3 = Supervisor::new(&p, SupervisorConfig::default()).unwrap();
        assert_eq!(s3.update(&spin, Some(&r), 0.005).1, Mode::Recover);
    }

    #[test]
    fn lyapunov_domain_matches_lee_for_isotropic_gains() {
        // K_p = k I: ½‖e_Ω‖²/k + Ψ < 2  ⇔  ‖e_Ω‖² < 2k(2 − Ψ)  (Lee with J → I, k_R → k)
        let k: f64 = 256.0;
        let psi = 0.5;
        let bound = (2.0 * k * (2.0 - psi)).sqrt();
        let inside = Vector3::new(bound * 0.999, 0.0, 0.0);
        let outside = Vector3::new(bound * 1.001, 0.0, 0.0);
        assert!(se3_attitude_lyapunov(&inside, psi, k, k) < 2.0);
        assert!(se3_attitude_lyapunov(&outside, psi, k, k) > 2.0);
    }
}
