//! The plant's public outputs and its control queryable.

use serde::{Deserialize, Serialize};

/// `swarm/{ns}/plant/clock`, 10 Hz of simulation time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    pub schema: u16,
    pub t: f64,
    pub tick: u64,
    /// Agents currently in the lockstep barrier.
    pub agents: Vec<u32>,
}

/// Something that happened in the world, on `swarm/{ns}/plant/events`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantEvent {
    pub schema: u16,
    pub t: f64,
    pub event: EventKind,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum EventKind {
    /// Two vehicles' collision spheres touched.
    VehicleContact {
        a: u32,
        b: u32,
        distance_m: f64,
    },
    /// A vehicle touched a world box.
    ObstacleContact {
        id: u32,
        obstacle: usize,
    },
    /// A vehicle hit the ground faster than the landing limit.
    Crash {
        id: u32,
        speed_m_s: f64,
    },
    /// A touchdown slower than the crash speed but faster than a gentle landing.
    HardLanding {
        id: u32,
        speed_m_s: f64,
    },
    /// A vehicle came to rest on the ground.
    Landed {
        id: u32,
    },
    /// A resting vehicle left the ground.
    Liftoff {
        id: u32,
    },
    /// A ground robot touched a wall of its table; `in_base` when its
    /// centre was in its own base (the calibration bumps, not a collision).
    WallContact {
        id: u32,
        in_base: bool,
    },
    /// A ground robot touched the scripted opponent of its table.
    OpponentContact {
        id: u32,
    },
    /// A ground robot deposited targets in its base; `score` is its total.
    Scored {
        id: u32,
        score: u32,
    },
    AgentJoined {
        id: u32,
    },
    AgentLeft {
        id: u32,
    },
    /// A robot was lost without the scenario asking for it: its agent left
    /// or stopped answering. Its vehicle stays in the world, holding its
    /// last command for a bounded time, then with its motors off.
    AgentLost {
        id: u32,
    },
}

/// Request on `swarm/{ns}/plant/control`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum PlantRequest {
    /// The run's statistics so far.
    Report { schema: u16 },
    /// End the run after the current tick; replies with the final report.
    Stop { schema: u16 },
}

/// Per-agent statistics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentReport {
    pub id: u32,
    pub vehicle: String,
    pub ticks: u64,
    pub missed_ticks: u64,
    /// `None` when the agent never reported an estimate.
    pub est_rmse_m: Option<f64>,
    /// True minus commanded position over the commanded motions the plant
    /// derives from the scenario's mission, m; `None` when there are none.
    pub track_rmse_m: Option<f64>,
    /// The largest of those distances, m.
    pub track_max_m: f64,
    /// True minus the agent's reported reference while its mode is
    /// `track`, m; `None` when it never tracked.
    #[serde(default)]
    pub track_rmse_reported_m: Option<f64>,
    pub final_p: [f64; 3],
    pub final_mode: String,
    pub collisions: u64,
    pub crashes: u64,
    /// Ground robots: targets deposited in the base; `None` for multirotors.
    #[serde(default)]
    pub score: Option<u32>,
    /// Queued commands the agent dropped (its last telemetry's
    /// `commands_dropped`).
    #[serde(default)]
    pub commands_dropped: u64,
    /// Plans the agent refused for missing their deadline (its last
    /// telemetry's `plans_missed`).
    #[serde(default)]
    pub plans_missed: u64,
}

/// Reply to a [`PlantRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlantReport {
    pub schema: u16,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub ticks: u64,
    pub missed_ticks: u64,
    pub collisions: u64,
    /// Smallest centre distance between two vehicles over the run; `None` with fewer than two.
    pub min_separation_m: Option<f64>,
    pub est_rmse_m: Option<f64>,
    /// Over all agents: see [`AgentReport::track_rmse_m`].
    pub track_rmse_m: Option<f64>,
    /// Over all agents: see [`AgentReport::track_rmse_reported_m`].
    #[serde(default)]
    pub track_rmse_reported_m: Option<f64>,
    pub agents: Vec<AgentReport>,
    /// Messages the plant dropped as malformed.
    pub malformed: u64,
    /// Messages the plant refused, per class (`proto::RejectClass` names).
    #[serde(default)]
    pub rejected: std::collections::BTreeMap<String, u64>,
    /// Actuator commands the plant clamped to their vehicle's limits.
    #[serde(default)]
    pub clamped_commands: u64,
    pub finished: bool,
    /// Sensor frame published → actuators received, wall µs, over all answered ticks.
    pub latency_us: Option<Percentiles>,
    /// Sum of the ground robots' scores; `None` when the run has none.
    #[serde(default)]
    pub score: Option<u32>,
    /// Wall time an agent spent from receiving a sensor frame to publishing
    /// its command, µs, over all agents and ticks (exact order statistics
    /// of every sample the agents reported); `None` without samples.
    #[serde(default)]
    pub tick_compute_us: Option<Percentiles>,
    /// Robots lost without the scenario asking for it (their agent left or
    /// stopped answering), ascending ids; `[]` when none.
    #[serde(default)]
    pub lost_agents: Vec<u32>,
}

/// Percentiles of a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Percentiles {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub max: f64,
    pub count: u64,
}
