//! Motor-lag compensation.
//!
//! The plant's rotors follow their commands through a first-order lag
//! `Ω̇ = (Ω_cmd − Ω)/τ` (RotorPy; τ = 72 ms on the crazyflie, 5 ms on the
//! hummingbird). The rotor speeds are not measured, but the agent knows
//! every command it sent and τ, so it can *predict* them: over a hold of
//! `dt` with constant command the exact solution is
//! `Ω(t+dt) = α Ω(t) + (1 − α) Ω_cmd`, `α = e^{−dt/τ}`.
//!
//! The compensator then commands
//! `Ω_cmd = Ω_pred + g (Ω_des − Ω_pred)`, `g = (1 − e^{−dt/τ_eff}) / (1 − e^{−dt/τ})`
//! clipped to `[1, max_boost]` and the command to the rotor speed limits, so
//! that — while unsaturated — the delivered speeds at the sample instants
//! obey `Ω_{k+1} = Ω_k + (1 − e^{−dt/τ_eff})(Ω_des,k − Ω_k)`: a first-order
//! response with the faster time constant `τ_eff` (a discrete
//! pole-placement of the motor pole; it is the "Ω_cmd = Ω_pred +
//! (Ω_des − Ω_pred)·g with bounded boost" design). The prediction uses the
//! clipped command that was actually sent, so saturation does not corrupt
//! it, and its error decays like `e^{−t/τ}` if the model is off.
//!
//! With `τ ≤ τ_eff` (fast motors) the gain is 1 and the compensator passes
//! the desired speeds through.

use super::{check_gain, ControlError};
use serde::{Deserialize, Serialize};
use swarm_core::vehicle::MultirotorParams;

/// Configuration of the [`MotorLagCompensator`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorLagConfig {
    /// Whether to compensate at all (if false, commands = desired speeds).
    pub enabled: bool,
    /// Time constant the compensated motors should show, s.
    pub target_tau_s: f64,
    /// Upper bound of the boost gain `g` (dimensionless, ≥ 1).
    pub max_boost: f64,
}

impl Default for MotorLagConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            target_tau_s: 0.02,
            max_boost: 4.0,
        }
    }
}

impl MotorLagConfig {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_gain("motor.target_tau_s", self.target_tau_s, true)?;
        check_gain("motor.max_boost", self.max_boost, false)?;
        if self.max_boost < 1.0 {
            return Err(ControlError::BadGain {
                name: "motor.max_boost",
                value: self.max_boost,
                rule: ">= 1",
            });
        }
        Ok(())
    }

    /// Effective motor time constant with this compensation at control
    /// period `dt` for motors of time constant `tau_s`, s (the `τ_eff` of
    /// the loop analysis; equals `tau_s` when disabled).
    pub fn effective_tau(&self, tau_s: f64, dt: f64) -> f64 {
        if !self.enabled || tau_s <= 0.0 || dt <= 0.0 {
            return tau_s.max(0.0);
        }
        let g = boost(tau_s, self.target_tau_s, self.max_boost, dt);
        // 1 − e^{−dt/τ_eff} = g (1 − e^{−dt/τ})
        let pole = 1.0 - g * (1.0 - (-dt / tau_s).exp());
        if pole <= 0.0 {
            0.0
        } else {
            -dt / pole.ln()
        }
    }
}

fn boost(tau: f64, target: f64, max_boost: f64, dt: f64) -> f64 {
    if tau <= 0.0 || dt <= 0.0 {
        return 1.0;
    }
    let a = 1.0 - (-dt / tau).exp();
    let a_eff = if target <= 0.0 {
        1.0
    } else {
        1.0 - (-dt / target).exp()
    };
    (a_eff / a).clamp(1.0, max_boost)
}

/// Predicts the rotor speeds from the command history and boosts commands
/// (see the module documentation).
#[derive(Debug, Clone)]
pub struct MotorLagCompensator {
    cfg: MotorLagConfig,
    tau_s: f64,
    w_min: f64,
    w_max: f64,
    predicted: [f64; 4],
    last_cmd: [f64; 4],
}

impl MotorLagCompensator {
    /// Starts with the rotors (predicted) at hover speed.
    pub fn new(params: &MultirotorParams, cfg: MotorLagConfig) -> Result<Self, ControlError> {
        cfg.validate()?;
        let h = params.hover_rotor_speed();
        Ok(Self {
            cfg,
            tau_s: params.motor_tau_s,
            w_min: params.rotor_speed_min_rad_s,
            w_max: params.rotor_speed_max_rad_s,
            predicted: [h; 4],
            last_cmd: [h; 4],
        })
    }

    /// Declare the current rotor speeds (e.g. 0 on the ground, or measured).
    pub fn reset(&mut self, rotor_speeds: [f64; 4]) {
        self.predicted = rotor_speeds;
        self.last_cmd = rotor_speeds;
    }

    /// Rotor speeds predicted at the last call, rad/s.
    pub fn predicted(&self) -> [f64; 4] {
        self.predicted
    }

    /// Boost gain at control period `dt`.
    pub fn gain(&self, dt: f64) -> f64 {
        if self.cfg.enabled {
            boost(self.tau_s, self.cfg.target_tau_s, self.cfg.max_boost, dt)
        } else {
            1.0
        }
    }

    /// Advance the prediction by `dt` (s since the previous call, during
    /// which the previous command was held), then compute the command for
    /// the desired rotor speeds `desired` (rad/s), assuming it will be held
    /// for about `dt` as well. Non-finite desired speeds hold the previous
    /// command.
    pub fn command(&mut self, desired: &[f64; 4], dt: f64) -> [f64; 4] {
        let dt = if dt.is_finite() { dt.max(0.0) } else { 0.0 };
        let alpha = if self.tau_s > 0.0 {
            (-dt / self.tau_s).exp()
        } else {
            0.0
        };
        for i in 0..4 {
            self.predicted[i] = alpha * self.predicted[i] + (1.0 - alpha) * self.last_cmd[i];
        }
        let g = self.gain(dt);
        let mut cmd = [0.0; 4];
        for i in 0..4 {
            let d = if desired[i].is_finite() {
                desired[i]
            } else {
                self.last_cmd[i]
            };
            let c = if self.cfg.enabled {
                self.predicted[i] + g * (d - self.predicted[i])
            } else {
                d
            };
            cmd[i] = c.clamp(self.w_min, self.w_max);
        }
        self.last_cmd = cmd;
        cmd
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;

    /// Against an exact first-order motor, the compensated step response
    /// at the samples is a first-order lag with `τ_eff` (unsaturated).
    #[test]
    fn compensated_motor_is_faster() {
        let p = vehicle("crazyflie");
        let cfg = MotorLagConfig::default();
        let mut c = MotorLagCompensator::new(&p, cfg).unwrap();
        let dt = 0.005;
        let h = p.hover_rotor_speed();
        let mut w = h; // true motor
        let target = h + 100.0;
        let tau_eff = cfg.effective_tau(p.motor_tau_s, dt);
        assert!((tau_eff - 0.02).abs() < 1e-12, "{tau_eff}");
        for k in 1..=40 {
            let cmd = c.command(&[target; 4], dt);
            assert!(cmd[0] <= p.rotor_speed_max_rad_s);
            let a = (-dt / p.motor_tau_s).exp();
            w = a * w + (1.0 - a) * cmd[0];
            let expect = target - 100.0 * (-(k as f64) * dt / tau_eff).exp();
            assert!((w - expect).abs() < 1e-9, "k={k}: {w} vs {expect}");
        }
        // the predictor agrees with the true motor (one step behind)
        let _ = c.command(&[target; 4], dt);
        assert!((c.predicted()[0] - w).abs() < 1e-9);
        // disabled: pass-through, effective τ is the motor's
        let off = MotorLagConfig {
            enabled: false,
            ..cfg
        };
        assert_eq!(off.effective_tau(p.motor_tau_s, dt), p.motor_tau_s);
        // fast motors (hummingbird) get no boost
        let hb = vehicle("hummingbird");
        let c2 = MotorLagCompensator::new(&hb, cfg).unwrap();
        assert_eq!(c2.gain(dt), 1.0);
    }

    #[test]
    fn bad_config_is_rejected() {
        let p = vehicle("crazyflie");
        let cfg = MotorLagConfig {
            max_boost: 0.5,
            ..Default::default()
        };
        assert!(MotorLagCompensator::new(&p, cfg).is_err());
    }
}
