//! Range checks of the numbers a process accepts from the network, beyond
//! "it decodes": finite, within magnitudes a robot of this runtime can
//! have, sizes bounded. Each refusal carries its [`RejectClass`] and a
//! reason naming the field and the value. Pure functions, no I/O.
//!
//! The scenario-dependent limits of operator commands (flight volume,
//! vehicle speed and thrust) are the agent's `command_limits` module; these
//! are the limits every receiver applies whatever the scenario.

use crate::agent_state::AgentState;
use crate::agent_to_plant::{ActuatorCommand, Telemetry};
use crate::plant_to_agent::SensorFrame;
use crate::RejectClass;

/// Largest |coordinate| of any position accepted, m (1,000 km).
pub const MAX_POSITION_M: f64 = 1.0e6;
/// Largest speed accepted in any state or sample, m/s.
pub const MAX_SPEED_M_S: f64 = 1.0e3;
/// Largest specific force of an IMU sample, m/s² (100 g).
pub const MAX_ACCEL_M_S2: f64 = 1.0e3;
/// Largest angular rate, rad/s.
pub const MAX_RATE_RAD_S: f64 = 1.0e3;
/// Largest simulation time stamp, s (about 31 years).
pub const MAX_TIME_S: f64 = 1.0e9;
/// Largest control period of a sensor frame, s.
pub const MAX_FRAME_DT_S: f64 = 1.0;
/// Smallest control period of a sensor frame, s (1 MHz).
pub const MIN_FRAME_DT_S: f64 = 1.0e-6;
/// Largest number of samples of one kind in one frame.
pub const MAX_FRAME_SAMPLES: usize = 10_000;
/// Largest sensor frame, bytes.
pub const MAX_FRAME_BYTES: usize = 1 << 20;
/// Largest actuator message, bytes.
pub const MAX_ACTUATOR_BYTES: usize = 64 * 1024;
/// Largest agent state message, bytes.
pub const MAX_STATE_BYTES: usize = 64 * 1024;
/// Longest mode or kind string.
pub const MAX_NAME_CHARS: usize = 32;
/// A unit quaternion's norm must be within this of 1.
pub const QUAT_NORM_TOL: f64 = 1.0e-3;
/// Largest wall time of one agent tick accepted, µs (one hour).
pub const MAX_TICK_COMPUTE_US: f64 = 3.6e9;

/// A refusal: its class and a reason naming the field and value.
#[derive(Debug, Clone, PartialEq)]
pub struct Refusal {
    pub class: RejectClass,
    pub reason: String,
}

impl Refusal {
    pub fn new(class: RejectClass, reason: impl Into<String>) -> Self {
        Self {
            class,
            reason: reason.into(),
        }
    }
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.reason, self.class)
    }
}

pub type Checked = Result<(), Refusal>;

/// Every entry finite, and each |entry| ≤ `max`.
pub fn bounded(field: &str, xs: &[f64], max: f64) -> Checked {
    for x in xs {
        if !x.is_finite() {
            return Err(Refusal::new(
                RejectClass::NonFinite,
                format!("{field} = {xs:?} is not finite"),
            ));
        }
        if x.abs() > max {
            return Err(Refusal::new(
                RejectClass::OutOfRange,
                format!("{field} = {xs:?} beyond ±{max}"),
            ));
        }
    }
    Ok(())
}

/// A finite number in `[lo, hi]`.
pub fn within(field: &str, x: f64, lo: f64, hi: f64) -> Checked {
    if !x.is_finite() {
        return Err(Refusal::new(
            RejectClass::NonFinite,
            format!("{field} = {x:?} is not finite"),
        ));
    }
    if x < lo || x > hi {
        return Err(Refusal::new(
            RejectClass::OutOfRange,
            format!("{field} = {x:?} outside [{lo:?}, {hi:?}]"),
        ));
    }
    Ok(())
}

/// A simulation time stamp in `[0, MAX_TIME_S]`.
pub fn time_stamp(field: &str, t: f64) -> Checked {
    within(field, t, 0.0, MAX_TIME_S)
}

fn unit_quaternion(field: &str, q: &[f64; 4]) -> Checked {
    bounded(field, q, 2.0)?;
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (n - 1.0).abs() > QUAT_NORM_TOL {
        return Err(Refusal::new(
            RejectClass::OutOfRange,
            format!("{field} = {q:?} has norm {n}, not 1"),
        ));
    }
    Ok(())
}

fn name(field: &str, s: &str) -> Checked {
    if s.chars().count() > MAX_NAME_CHARS {
        return Err(Refusal::new(
            RejectClass::TooLarge,
            format!(
                "{field} has {} characters (> {MAX_NAME_CHARS})",
                s.chars().count()
            ),
        ));
    }
    Ok(())
}

/// An agent's public state as received on `agent/{key_id}/state`.
pub fn agent_state(st: &AgentState, key_id: Option<u32>) -> Checked {
    if key_id.is_some_and(|k| k != st.id) {
        return Err(Refusal::new(
            RejectClass::WrongId,
            format!("id = {} on the key of agent {key_id:?}", st.id),
        ));
    }
    time_stamp("t", st.t)?;
    bounded("p", &st.p, MAX_POSITION_M)?;
    bounded("v", &st.v, MAX_SPEED_M_S)?;
    unit_quaternion("q_wxyz", &st.q_wxyz)?;
    bounded("w", &st.w, MAX_RATE_RAD_S)?;
    for v in st.p_var {
        within("p_var", v, 0.0, MAX_POSITION_M * MAX_POSITION_M)?;
    }
    name("mode", &st.mode)?;
    name("kind", &st.kind)
}

/// The numbers of a sensor frame (header and every sample). The receiver
/// checks the frame's id and its tick/time order against its own state.
pub fn sensor_frame(f: &SensorFrame) -> Checked {
    time_stamp("t", f.t)?;
    within("dt", f.dt, MIN_FRAME_DT_S, MAX_FRAME_DT_S)?;
    let n = f
        .imu
        .len()
        .max(f.mocap.len())
        .max(f.gps.len())
        .max(f.baro.len());
    if n.max(f.tower_edges.len()) > MAX_FRAME_SAMPLES {
        return Err(Refusal::new(
            RejectClass::TooLarge,
            format!("a frame with {n} samples of one kind (> {MAX_FRAME_SAMPLES})"),
        ));
    }
    for s in &f.imu {
        time_stamp("imu.t", s.t)?;
        bounded("imu.accel", &s.accel, MAX_ACCEL_M_S2)?;
        bounded("imu.gyro", &s.gyro, MAX_RATE_RAD_S)?;
    }
    for s in &f.mocap {
        time_stamp("mocap.t", s.t)?;
        bounded("mocap.p", &s.p, MAX_POSITION_M)?;
        unit_quaternion("mocap.q_wxyz", &s.q_wxyz)?;
    }
    for s in &f.gps {
        time_stamp("gps.t", s.t)?;
        bounded("gps.p", &s.p, MAX_POSITION_M)?;
        bounded("gps.v", &s.v, MAX_SPEED_M_S)?;
    }
    for s in &f.baro {
        time_stamp("baro.t", s.t)?;
        bounded("baro.z", &[s.z], MAX_POSITION_M)?;
    }
    if let Some(s) = &f.truth {
        time_stamp("truth.t", s.t)?;
        bounded("truth.p", &s.p, MAX_POSITION_M)?;
        bounded("truth.v", &s.v, MAX_SPEED_M_S)?;
        unit_quaternion("truth.q_wxyz", &s.q_wxyz)?;
        bounded("truth.w", &s.w, MAX_RATE_RAD_S)?;
    }
    for s in &f.tower_edges {
        time_stamp("tower_edges.t", s.t)?;
        bounded(
            "tower_edges.angle_rad",
            &[s.angle_rad],
            std::f64::consts::PI + 1e-9,
        )?;
    }
    Ok(())
}

/// The telemetry of an actuator message (used for scoring).
pub fn telemetry(t: &Telemetry) -> Checked {
    bounded("telemetry.p_est", &t.p_est, MAX_POSITION_M)?;
    for v in t.p_var {
        within("telemetry.p_var", v, 0.0, MAX_POSITION_M * MAX_POSITION_M)?;
    }
    if let Some(r) = &t.p_ref {
        bounded("telemetry.p_ref", r, MAX_POSITION_M)?;
    }
    name("telemetry.mode", &t.mode)
}

/// The agent's reported wall time of its previous tick
/// (`Actuators::last_tick_compute_us`), µs, when present.
pub fn tick_compute(last_tick_compute_us: Option<f64>) -> Checked {
    match last_tick_compute_us {
        Some(us) => within("last_tick_compute_us", us, 0.0, MAX_TICK_COMPUTE_US),
        None => Ok(()),
    }
}

/// What the plant does with an actuator command against the vehicle's
/// limits: rotor speeds in `[min, max]` (rad/s) or wheel voltages within
/// ±`limit` (V) are taken as they are; a value up to [`CLAMP_FACTOR`]
/// beyond the limit is clamped to it (and counted); a non-finite,
/// negative-rotor or absurd value refuses the message.
pub const CLAMP_FACTOR: f64 = 1.5;

/// Limits of one vehicle's actuators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ActuatorLimits {
    /// Rotor speed range, rad/s.
    Rotors { min_rad_s: f64, max_rad_s: f64 },
    /// Largest |voltage| of a wheel motor, V.
    Wheels { limit_v: f64 },
}

/// Check a command against its vehicle's limits; `Ok(Some(clamped))` when a
/// value had to be clamped, `Ok(None)` when it is within them.
pub fn actuator_command(
    cmd: &ActuatorCommand,
    limits: &ActuatorLimits,
) -> Result<Option<ActuatorCommand>, Refusal> {
    match (cmd, limits) {
        (
            ActuatorCommand::Rotors { speeds_rad_s },
            ActuatorLimits::Rotors {
                min_rad_s,
                max_rad_s,
            },
        ) => {
            bounded("speeds_rad_s", speeds_rad_s, CLAMP_FACTOR * max_rad_s)?;
            if let Some(w) = speeds_rad_s.iter().find(|w| **w < 0.0) {
                return Err(Refusal::new(
                    RejectClass::OutOfRange,
                    format!("speeds_rad_s = {speeds_rad_s:?}: negative rotor speed {w}"),
                ));
            }
            let c = speeds_rad_s.map(|w| w.clamp(*min_rad_s, *max_rad_s));
            Ok((c != *speeds_rad_s).then_some(ActuatorCommand::Rotors { speeds_rad_s: c }))
        }
        (ActuatorCommand::Wheels { voltage_v }, ActuatorLimits::Wheels { limit_v }) => {
            bounded("voltage_v", voltage_v, CLAMP_FACTOR * limit_v)?;
            let c = voltage_v.map(|v| v.clamp(-limit_v, *limit_v));
            Ok((c != *voltage_v).then_some(ActuatorCommand::Wheels { voltage_v: c }))
        }
        _ => Err(Refusal::new(
            RejectClass::Invalid,
            "command of the wrong vehicle kind",
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant_to_agent::ImuSample;
    use crate::SCHEMA_VERSION;

    fn state() -> AgentState {
        AgentState {
            schema: SCHEMA_VERSION,
            t: 3.0,
            id: 4,
            p: [1.0, 2.0, 1.0],
            v: [0.5, 0.0, 0.0],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            w: [0.0; 3],
            mode: "hover".into(),
            p_var: [1e-6; 3],
            kind: "multirotor".into(),
        }
    }

    #[test]
    fn sane_states_pass_and_absurd_ones_are_classed() {
        assert_eq!(agent_state(&state(), Some(4)), Ok(()));
        let class = |f: &dyn Fn(&mut AgentState), key: Option<u32>| {
            let mut s = state();
            f(&mut s);
            agent_state(&s, key).unwrap_err().class
        };
        assert_eq!(class(&|_| {}, Some(5)), RejectClass::WrongId);
        assert_eq!(class(&|s| s.p[0] = f64::NAN, None), RejectClass::NonFinite);
        assert_eq!(class(&|s| s.p[2] = 1e300, None), RejectClass::OutOfRange);
        assert_eq!(class(&|s| s.t = -1.0, None), RejectClass::OutOfRange);
        assert_eq!(
            class(&|s| s.q_wxyz = [2.0, 0.0, 0.0, 0.0], None),
            RejectClass::OutOfRange
        );
        assert_eq!(
            class(&|s| s.mode = "x".repeat(100), None),
            RejectClass::TooLarge
        );
    }

    #[test]
    fn frames_with_absurd_numbers_are_refused() {
        let mut f = SensorFrame::new(1, 10, 0.05, 0.005);
        f.imu.push(ImuSample {
            t: 0.05,
            accel: [0.0, 0.0, 9.81],
            gyro: [0.0; 3],
        });
        assert_eq!(sensor_frame(&f), Ok(()));
        let mut g = f.clone();
        g.dt = 1e-300;
        assert_eq!(sensor_frame(&g).unwrap_err().class, RejectClass::OutOfRange);
        let mut g = f.clone();
        g.imu[0].accel[1] = f64::NAN;
        assert_eq!(sensor_frame(&g).unwrap_err().class, RejectClass::NonFinite);
        let mut g = f.clone();
        g.t = 1e300;
        assert_eq!(sensor_frame(&g).unwrap_err().class, RejectClass::OutOfRange);
        let mut g = f;
        g.imu = vec![g.imu[0]; MAX_FRAME_SAMPLES + 1];
        assert_eq!(sensor_frame(&g).unwrap_err().class, RejectClass::TooLarge);
    }

    #[test]
    fn rotor_commands_are_taken_clamped_or_refused() {
        let lim = ActuatorLimits::Rotors {
            min_rad_s: 0.0,
            max_rad_s: 2500.0,
        };
        let rotors = |w: [f64; 4]| ActuatorCommand::Rotors { speeds_rad_s: w };
        assert_eq!(actuator_command(&rotors([1000.0; 4]), &lim), Ok(None));
        assert_eq!(
            actuator_command(&rotors([2600.0, 0.0, 0.0, 0.0]), &lim),
            Ok(Some(rotors([2500.0, 0.0, 0.0, 0.0])))
        );
        for (w, class) in [
            (f64::NAN, RejectClass::NonFinite),
            (1e300, RejectClass::OutOfRange),
            (-1e300, RejectClass::OutOfRange),
            (-1.0, RejectClass::OutOfRange),
        ] {
            let r = actuator_command(&rotors([w, 0.0, 0.0, 0.0]), &lim).unwrap_err();
            assert_eq!(r.class, class, "{w}");
        }
        let wheels = ActuatorCommand::Wheels {
            voltage_v: [13.0, -100.0],
        };
        let wl = ActuatorLimits::Wheels { limit_v: 12.0 };
        assert_eq!(
            actuator_command(&wheels, &wl).unwrap_err().class,
            RejectClass::OutOfRange
        );
        let wheels = ActuatorCommand::Wheels {
            voltage_v: [13.0, -1.0],
        };
        assert_eq!(
            actuator_command(&wheels, &wl),
            Ok(Some(ActuatorCommand::Wheels {
                voltage_v: [12.0, -1.0]
            }))
        );
        assert_eq!(
            actuator_command(&wheels, &lim).unwrap_err().class,
            RejectClass::Invalid
        );
    }
}
