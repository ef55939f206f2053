//! The agent's public state on `swarm/{ns}/agent/{id}/state` (CONTRACT.md),
//! published at ≥ 20 Hz of simulation time.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    pub schema: u16,
    /// Simulation time of the estimate, s.
    pub t: f64,
    pub id: u32,
    /// Estimated position, world, m.
    pub p: [f64; 3],
    /// Estimated velocity, world, m/s.
    pub v: [f64; 3],
    /// Attitude, body to world, scalar first.
    pub q_wxyz: [f64; 4],
    /// Body angular velocity, rad/s.
    pub w: [f64; 3],
    /// Short lowercase mode string (`landed`, `takeoff`, `hover`, `track`, `land`).
    pub mode: String,
    /// Diagonal of the position covariance, m².
    pub p_var: [f64; 3],
    /// Vehicle kind (`multirotor`).
    pub kind: String,
}
