//! The CONTRACT's plant open-loop check (`swarm-plant open-loop`): integrate
//! one multirotor with constant commanded rotor speeds and report the final
//! state.
//!
//! The integration is exactly the plant's: [`Multirotor::step`] (RK4 of the
//! RotorPy model, quaternion renormalised after every step) at
//! [`OpenLoopOptions::physics_hz`] (1 kHz by default), the last step
//! shortened so the final time equals the duration. **Ground contact is
//! off** here (RotorPy's free-flight model: nothing stops the vehicle at
//! z = 0), and there is no wind.
//!
//! JSON shapes (field names fixed by CONTRACT.md):
//! * result: `{ "t", "x": [3], "v": [3], "q_wxyz": [4], "w": [3], "rotor_speeds": [4] }`;
//! * `--initial`: the same without `t` (a `t` field is accepted and ignored,
//!   so a result can be fed back); missing fields default to rest
//!   (zero vectors, identity attitude, rotors stopped).

use crate::multirotor::{ModelOptions, Multirotor, MultirotorState};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;

/// Invalid open-loop input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OpenLoopError {
    #[error("--initial is not valid JSON for the open-loop state: {0}")]
    InitialJson(String),
    #[error("{0} must be finite")]
    NonFinite(&'static str),
    #[error("q_wxyz must be a non-zero quaternion")]
    BadQuaternion,
    #[error("duration must be a finite number >= 0 s, got {0}")]
    BadDuration(f64),
    #[error("physics rate must be a finite number > 0 Hz, got {0}")]
    BadRate(f64),
    #[error("rotor speeds must be four comma-separated numbers (rad/s), got '{0}'")]
    BadRotorSpeeds(String),
    #[error("expected 'on' or 'off', got '{0}'")]
    BadSwitch(String),
}

fn identity_wxyz() -> [f64; 4] {
    [1.0, 0.0, 0.0, 0.0]
}

/// Initial state of the open-loop check (CONTRACT `--initial`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OpenLoopInitial {
    /// Position, world frame, m.
    #[serde(default)]
    pub x: [f64; 3],
    /// Velocity, world frame, m/s.
    #[serde(default)]
    pub v: [f64; 3],
    /// Attitude body → world, scalar first (normalised on input).
    #[serde(default = "identity_wxyz")]
    pub q_wxyz: [f64; 4],
    /// Body angular velocity, rad/s.
    #[serde(default)]
    pub w: [f64; 3],
    /// Actual rotor speeds, rad/s.
    #[serde(default)]
    pub rotor_speeds: [f64; 4],
    /// Accepted so that a result can be fed back; ignored.
    #[serde(default, skip_serializing)]
    pub t: Option<f64>,
}

impl Default for OpenLoopInitial {
    fn default() -> Self {
        Self {
            x: [0.0; 3],
            v: [0.0; 3],
            q_wxyz: identity_wxyz(),
            w: [0.0; 3],
            rotor_speeds: [0.0; 4],
            t: None,
        }
    }
}

impl OpenLoopInitial {
    /// Parse the CONTRACT's `--initial JSON`.
    pub fn from_json(text: &str) -> Result<Self, OpenLoopError> {
        serde_json::from_str(text).map_err(|e| OpenLoopError::InitialJson(e.to_string()))
    }

    /// The model state, validated (finite, non-zero quaternion).
    pub fn to_state(&self) -> Result<MultirotorState, OpenLoopError> {
        let finite = |name: &'static str, xs: &[f64]| {
            if xs.iter().all(|x| x.is_finite()) {
                Ok(())
            } else {
                Err(OpenLoopError::NonFinite(name))
            }
        };
        finite("x", &self.x)?;
        finite("v", &self.v)?;
        finite("w", &self.w)?;
        finite("rotor_speeds", &self.rotor_speeds)?;
        let q = so3::quat_from_wxyz(self.q_wxyz).ok_or(OpenLoopError::BadQuaternion)?;
        Ok(MultirotorState {
            p: Vector3::from(self.x),
            v: Vector3::from(self.v),
            q,
            w: Vector3::from(self.w),
            rotor_speeds: self.rotor_speeds,
        })
    }
}

/// Final state printed by `swarm-plant open-loop --json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OpenLoopResult {
    /// Simulation time at the end, s (= the duration).
    pub t: f64,
    pub x: [f64; 3],
    pub v: [f64; 3],
    pub q_wxyz: [f64; 4],
    pub w: [f64; 3],
    pub rotor_speeds: [f64; 4],
}

impl OpenLoopResult {
    pub fn from_state(t: f64, s: &MultirotorState) -> Self {
        Self {
            t,
            x: s.p.into(),
            v: s.v.into(),
            q_wxyz: so3::quat_to_wxyz(&s.q),
            w: s.w.into(),
            rotor_speeds: s.rotor_speeds,
        }
    }
}

/// What to integrate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OpenLoopOptions {
    /// Rotor drag / induced inflow (`--aero on|off`).
    pub aero: bool,
    /// First-order motor lag (`--motor-lag on|off`).
    pub motor_lag: bool,
    /// Integration time, s (`--duration`).
    pub duration_s: f64,
    /// Constant commanded rotor speeds, rad/s, rotors numbered as in the
    /// vehicle file (`--rotor-speeds`); clipped to the vehicle's range.
    pub rotor_speeds_cmd: [f64; 4],
    /// Initial state (`--initial`).
    pub initial: OpenLoopInitial,
    /// RK4 rate, Hz (1000 by default, as the plant).
    pub physics_hz: f64,
}

impl Default for OpenLoopOptions {
    fn default() -> Self {
        Self {
            aero: true,
            motor_lag: true,
            duration_s: 1.0,
            rotor_speeds_cmd: [0.0; 4],
            initial: OpenLoopInitial::default(),
            physics_hz: 1000.0,
        }
    }
}

/// Integrate the open-loop check. Ground contact off (see the module doc).
pub fn run_open_loop(
    params: &MultirotorParams,
    opts: &OpenLoopOptions,
) -> Result<OpenLoopResult, OpenLoopError> {
    if !(opts.duration_s.is_finite() && opts.duration_s >= 0.0) {
        return Err(OpenLoopError::BadDuration(opts.duration_s));
    }
    if !(opts.physics_hz.is_finite() && opts.physics_hz > 0.0) {
        return Err(OpenLoopError::BadRate(opts.physics_hz));
    }
    if opts.rotor_speeds_cmd.iter().any(|x| !x.is_finite()) {
        return Err(OpenLoopError::NonFinite("rotor speed command"));
    }
    let mut s = opts.initial.to_state()?;
    let model = Multirotor::new(
        params.clone(),
        ModelOptions {
            aero: opts.aero,
            motor_lag: opts.motor_lag,
        },
    );
    if !opts.motor_lag {
        // "With --motor-lag off the rotor speeds equal the command at once."
        s.rotor_speeds = model.clip_command(&opts.rotor_speeds_cmd);
    }
    let dt = 1.0 / opts.physics_hz;
    model.advance(&mut s, &opts.rotor_speeds_cmd, opts.duration_s, dt);
    Ok(OpenLoopResult::from_state(opts.duration_s, &s))
}

/// Parse `W1,W2,W3,W4` (rad/s).
pub fn parse_rotor_speeds(text: &str) -> Result<[f64; 4], OpenLoopError> {
    let bad = || OpenLoopError::BadRotorSpeeds(text.to_string());
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    if parts.len() != 4 {
        return Err(bad());
    }
    let mut out = [0.0; 4];
    for (o, p) in out.iter_mut().zip(parts) {
        *o = p.parse::<f64>().map_err(|_| bad())?;
        if !o.is_finite() {
            return Err(bad());
        }
    }
    Ok(out)
}

/// Parse an `on|off` switch (also `true|false`, `1|0`).
pub fn parse_on_off(text: &str) -> Result<bool, OpenLoopError> {
    match text.trim().to_ascii_lowercase().as_str() {
        "on" | "true" | "1" | "yes" => Ok(true),
        "off" | "false" | "0" | "no" => Ok(false),
        _ => Err(OpenLoopError::BadSwitch(text.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multirotor::tests::vehicle;
    use swarm_core::G;

    #[test]
    fn json_shapes_match_the_contract() {
        let cf = vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let init = OpenLoopInitial::from_json(&format!(
            r#"{{"x":[0,0,1],"v":[0,0,0],"q_wxyz":[1,0,0,0],"w":[0,0,0],"rotor_speeds":[{h},{h},{h},{h}]}}"#
        ))
        .unwrap();
        let r = run_open_loop(
            &cf,
            &OpenLoopOptions {
                rotor_speeds_cmd: [h; 4],
                initial: init,
                ..Default::default()
            },
        )
        .unwrap();
        let j: serde_json::Value = serde_json::to_value(r).unwrap();
        let mut keys: Vec<_> = j.as_object().unwrap().keys().cloned().collect();
        keys.sort();
        assert_eq!(keys, ["q_wxyz", "rotor_speeds", "t", "v", "w", "x"]);
        assert_eq!(j["x"].as_array().unwrap().len(), 3);
        assert_eq!(j["q_wxyz"].as_array().unwrap().len(), 4);
        assert_eq!(r.t, 1.0);
        assert!((r.x[2] - 1.0).abs() < 1e-12);
        // A result can be fed back as --initial.
        let back = OpenLoopInitial::from_json(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back.x, r.x);
        // Typos are rejected, partial input defaults to rest.
        assert!(OpenLoopInitial::from_json(r#"{"pos":[0,0,0]}"#).is_err());
        let p = OpenLoopInitial::from_json(r#"{"x":[1,2,3]}"#).unwrap();
        assert_eq!(p.q_wxyz, [1.0, 0.0, 0.0, 0.0]);
        let bad = OpenLoopInitial::from_json(r#"{"q_wxyz":[0,0,0,0]}"#).unwrap();
        assert_eq!(bad.to_state(), Err(OpenLoopError::BadQuaternion));
    }

    #[test]
    fn free_fall_and_no_ground() {
        let cf = vehicle("crazyflie");
        let r = run_open_loop(
            &cf,
            &OpenLoopOptions {
                duration_s: 1.5,
                initial: OpenLoopInitial {
                    x: [0.0, 0.0, 1.0],
                    ..Default::default()
                },
                ..Default::default()
            },
        )
        .unwrap();
        // Falls through z = 0: ground contact is off in the open-loop check.
        assert!((r.x[2] - (1.0 - 0.5 * G * 1.5 * 1.5)).abs() < 1e-12);
        assert!((r.v[2] + G * 1.5).abs() < 1e-12);
    }

    #[test]
    fn duration_not_a_multiple_of_the_step() {
        let cf = vehicle("crazyflie");
        let opts = |d: f64| OpenLoopOptions {
            duration_s: d,
            ..Default::default()
        };
        let r = run_open_loop(&cf, &opts(0.0125)).unwrap();
        assert_eq!(r.t, 0.0125);
        assert!((r.v[2] + G * 0.0125).abs() < 1e-12);
        assert!(run_open_loop(&cf, &opts(-1.0)).is_err());
        assert!(run_open_loop(&cf, &opts(f64::NAN)).is_err());
    }

    #[test]
    fn motor_lag_switch() {
        let cf = vehicle("crazyflie");
        let base = OpenLoopOptions {
            duration_s: 0.01,
            rotor_speeds_cmd: [2000.0, 2100.0, 2000.0, 2100.0],
            initial: OpenLoopInitial {
                x: [0.0, 0.0, 1.0],
                rotor_speeds: [1500.0; 4],
                ..Default::default()
            },
            ..Default::default()
        };
        let off = run_open_loop(
            &cf,
            &OpenLoopOptions {
                motor_lag: false,
                ..base
            },
        )
        .unwrap();
        assert_eq!(off.rotor_speeds, base.rotor_speeds_cmd);
        let on = run_open_loop(&cf, &base).unwrap();
        let expect = 2000.0 + (1500.0 - 2000.0) * (-0.01 / cf.motor_tau_s).exp();
        assert!((on.rotor_speeds[0] - expect).abs() < 1e-9);
    }

    #[test]
    fn parsers() {
        assert_eq!(
            parse_rotor_speeds("1, 2,3,4.5").unwrap(),
            [1.0, 2.0, 3.0, 4.5]
        );
        assert!(parse_rotor_speeds("1,2,3").is_err());
        assert!(parse_rotor_speeds("1,2,x,4").is_err());
        assert!(parse_rotor_speeds("1,2,inf,4").is_err());
        assert!(parse_on_off("ON").unwrap());
        assert!(!parse_on_off("off").unwrap());
        assert!(parse_on_off("maybe").is_err());
    }

    /// Against an independent pure-Python transcription of RotorPy's
    /// `Multirotor._s_dot_fn` / `compute_body_wrench` (scipy `from_quat`
    /// matrix, Graf's `quat_dot`, rotor speeds as ODE states; no parasitic
    /// drag, k_h = k_flap = 0), integrated with RK4 at 50 µs (converged to
    /// ~1e-13), for a tumbling crazyflie: the CONTRACT check's tolerance is
    /// 1e-6 m and 1e-6 rad/s after 1 s.
    #[test]
    fn matches_an_independent_rotorpy_transcription() {
        let cf = vehicle("crazyflie");
        let initial = OpenLoopInitial::from_json(
            r#"{"x": [0, 0, 1], "v": [1.0, -0.5, 0.2],
                "q_wxyz": [0.9785820832247722, 0.09985531461477269, -0.09985531461477269, 0.149782971922159],
                "w": [1.0, -2.0, 0.5], "rotor_speeds": [1788.53, 1788.53, 1788.53, 1788.53]}"#,
        )
        .unwrap();
        let cmd = [1818.53, 1768.53, 1813.53, 1748.53];
        let cases = [
            (
                true,
                true,
                [-0.3745232144894522, -3.410215999322739, -0.6585724288732653],
                [
                    -0.7705370492059136,
                    -0.4678571883482545,
                    -0.19569258950053794,
                    0.3861174918680626,
                ],
                [-0.9393136526278651, 0.43516986867422147, 8.612342133218634],
            ),
            (
                false,
                false,
                [
                    -0.13027782493578222,
                    -3.653530940066374,
                    -0.6187589387066457,
                ],
                [
                    -0.8828911694492168,
                    -0.3779132521900311,
                    0.15248510209948887,
                    -0.2333089161722217,
                ],
                [-0.5679829278065894, -2.3859525549760896, 11.589681038060279],
            ),
        ];
        for (aero, motor_lag, x, q, w) in cases {
            let r = run_open_loop(
                &cf,
                &OpenLoopOptions {
                    aero,
                    motor_lag,
                    duration_s: 1.0,
                    rotor_speeds_cmd: cmd,
                    initial,
                    physics_hz: 1000.0,
                },
            )
            .unwrap();
            let dx = (Vector3::from(r.x) - Vector3::from(x)).norm();
            let dw = (Vector3::from(r.w) - Vector3::from(w)).norm();
            let dq = (nalgebra::Vector4::from(r.q_wxyz) - nalgebra::Vector4::from(q)).norm();
            eprintln!("aero {aero} lag {motor_lag}: |dx| {dx:e} m, |dw| {dw:e} rad/s, |dq| {dq:e}");
            assert!(
                dx < 1e-8 && dw < 1e-8 && dq < 1e-8,
                "aero {aero} lag {motor_lag}: {dx:e} m, {dw:e} rad/s, {dq:e}"
            );
        }
    }

    /// The 1 kHz solution against a 16 kHz one for a tumbling, drifting
    /// crazyflie with aero and lag on: far below the 1e-6 m / 1e-6 rad/s
    /// comparison tolerance.
    #[test]
    fn one_kilohertz_is_accurate_enough() {
        let cf = vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let opts = OpenLoopOptions {
            duration_s: 1.0,
            rotor_speeds_cmd: [h + 30.0, h - 20.0, h + 25.0, h - 40.0],
            initial: OpenLoopInitial {
                x: [0.0, 0.0, 1.0],
                v: [1.0, -0.5, 0.2],
                q_wxyz: [0.98, 0.1, -0.1, 0.15],
                w: [1.0, -2.0, 0.5],
                rotor_speeds: [h; 4],
                t: None,
            },
            ..Default::default()
        };
        let a = run_open_loop(&cf, &opts).unwrap();
        let b = run_open_loop(
            &cf,
            &OpenLoopOptions {
                physics_hz: 16000.0,
                ..opts
            },
        )
        .unwrap();
        let dx = (Vector3::from(a.x) - Vector3::from(b.x)).norm();
        let dw = (Vector3::from(a.w) - Vector3::from(b.w)).norm();
        assert!(dx < 1e-8 && dw < 1e-8, "{dx:e} m, {dw:e} rad/s");
        assert!(Vector3::from(a.w).norm() > 5.0, "case rotates: {:?}", a.w);
    }
}
