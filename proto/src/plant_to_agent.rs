//! Plant → agent: one sensor frame per control tick, on
//! `swarm/{ns}/agent/{id}/sensors`. In lockstep mode the plant does not
//! advance until it has the agent's [`crate::agent_to_plant::Actuators`] for
//! this `tick` (or the deadline passed). Every sample carries its own
//! simulation time stamp `t` (s); a frame holds every sample produced since
//! the previous frame, oldest first.

use crate::SCHEMA_VERSION;
use serde::{Deserialize, Serialize};

/// Inertial measurement: specific force and angular rate, body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ImuSample {
    pub t: f64,
    /// Specific force `Rᵀ (a − g)`, m/s² (reads +9.81 on z at rest).
    pub accel: [f64; 3],
    /// Angular rate, rad/s.
    pub gyro: [f64; 3],
}

/// Motion-capture pose of the body frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MocapSample {
    pub t: f64,
    pub p: [f64; 3],
    pub q_wxyz: [f64; 4],
}

/// GPS fix in the local world frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GpsSample {
    pub t: f64,
    pub p: [f64; 3],
    pub v: [f64; 3],
}

/// Barometric altitude (world z), m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BaroSample {
    pub t: f64,
    pub z: f64,
}

/// Ground truth, sent only to agents whose scenario selects the `truth`
/// estimator (for controller tests) — never used otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TruthSample {
    pub t: f64,
    pub p: [f64; 3],
    pub v: [f64; 3],
    pub q_wxyz: [f64; 4],
    pub w: [f64; 3],
}

/// One laser-tower edge of a ground robot (report 001 §4.2): the tower
/// angle, relative to the robot heading, at which the beam entered
/// (`rising`) or left a retro-reflector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TowerEdgeSample {
    /// Time of the crossing, s.
    pub t: f64,
    /// Tower angle relative to the heading, `(−π, π]`, rad.
    pub angle_rad: f64,
    pub rising: bool,
}

/// One lockstep tick for one agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SensorFrame {
    pub schema: u16,
    pub id: u32,
    /// Control tick number; the agent answers with the same number.
    pub tick: u64,
    /// Simulation time of this tick, s.
    pub t: f64,
    /// Control period, s (the command applies over `[t, t + dt)`).
    pub dt: f64,
    pub imu: Vec<ImuSample>,
    pub mocap: Vec<MocapSample>,
    pub gps: Vec<GpsSample>,
    pub baro: Vec<BaroSample>,
    pub truth: Option<TruthSample>,
    /// Ground robots: cumulative wheel encoder counts (left, right) at `t`.
    /// Absent for multirotors (and in frames of older plants).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub encoder_ticks: Option<[i64; 2]>,
    /// Ground robots: laser-tower edges crossed since the previous frame,
    /// oldest first.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub tower_edges: Vec<TowerEdgeSample>,
}

impl SensorFrame {
    pub fn new(id: u32, tick: u64, t: f64, dt: f64) -> Self {
        Self {
            schema: SCHEMA_VERSION,
            id,
            tick,
            t,
            dt,
            imu: Vec::new(),
            mocap: Vec::new(),
            gps: Vec::new(),
            baro: Vec::new(),
            truth: None,
            encoder_ticks: None,
            tower_edges: Vec::new(),
        }
    }
}
