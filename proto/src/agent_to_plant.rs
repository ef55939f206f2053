//! Agent → plant, on `swarm/{ns}/agent/{id}/actuators`: the join handshake
//! and one actuator command per tick, with the telemetry the plant needs to
//! score the run (estimate and reference at the tick's time).

use serde::{Deserialize, Serialize};

/// What an agent sends to the plant.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum AgentToPlant {
    /// Sent repeatedly after start until the first sensor frame arrives; the
    /// plant adds the agent to the lockstep barrier when it sees it.
    Join(Join),
    /// The command for one tick.
    Actuators(Actuators),
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Join {
    pub schema: u16,
    pub id: u32,
    /// Vehicle name the agent believes it drives (checked by the plant).
    pub vehicle: String,
}

/// Actuator set-points.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ActuatorCommand {
    /// Commanded rotor speeds, rad/s, rotors numbered as in the vehicle file.
    Rotors { speeds_rad_s: [f64; 4] },
    /// Motor terminal voltages of a differential-drive robot (left, right),
    /// V, held over the tick (the plant clamps them to the vehicle's
    /// `voltage_limit_v`). The wheel-speed PI runs in the agent, at the
    /// lockstep rate (1 kHz for ground robots, see `docs/ground-robot.md`).
    Wheels { voltage_v: [f64; 2] },
}

impl ActuatorCommand {
    /// Whether every number of the command is finite.
    pub fn is_finite(&self) -> bool {
        match self {
            ActuatorCommand::Rotors { speeds_rad_s } => speeds_rad_s.iter().all(|w| w.is_finite()),
            ActuatorCommand::Wheels { voltage_v } => voltage_v.iter().all(|v| v.is_finite()),
        }
    }
}

/// Telemetry carried with every command, used only for scoring and logs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    /// Estimated position at the tick's time, m.
    pub p_est: [f64; 3],
    /// Diagonal of the position covariance, m².
    pub p_var: [f64; 3],
    /// Reference position at the tick's time, when tracking one, m.
    pub p_ref: Option<[f64; 3]>,
    /// Current mode (`landed`, `takeoff`, `hover`, `track`, `land`, ...;
    /// for ground robots the strategy state: `calibrate`, `collect`, ...).
    pub mode: String,
    /// Queued commands the agent has dropped so far: the operator's `land`
    /// or `hover` and the agent's health landing win over everything queued
    /// before them. Sent only once non-zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub commands_dropped: u64,
    /// Plans refused so far for missing their deadline (the planner worker
    /// had not finished when the plan was due). Sent only once non-zero.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub plans_missed: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Actuators {
    pub schema: u16,
    pub id: u32,
    /// The tick of the sensor frame this answers.
    pub tick: u64,
    pub command: ActuatorCommand,
    pub telemetry: Telemetry,
    /// Wall time the agent spent on its previous tick, µs: from receiving
    /// that tick's sensor frame to its actuator publication returning (the
    /// summary's `tick_compute_p99_us` / `tick_compute_max_us`). Carried
    /// one tick late because a message cannot time its own publication;
    /// absent on the first answer.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_tick_compute_us: Option<f64>,
}
