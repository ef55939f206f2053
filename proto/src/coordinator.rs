//! Coordinator queries. The CAPT request and replies are fixed by
//! CONTRACT.md (no `schema` field in the request: outside clients write it).

use serde::{Deserialize, Serialize};

/// `swarm/{ns}/coordinator/capt` request (CONTRACT.md).
///
/// Points are rows of 3 coordinates `[x, y, z]`, m (rows of 2 are accepted
/// as `z = 0`); the rows are kept as vectors on the wire so that a row of
/// the wrong length gets an error naming it instead of a decode failure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptRequest {
    pub starts: Vec<Vec<f64>>,
    pub goals: Vec<Vec<f64>>,
    /// Robot radius R, m.
    pub radius: f64,
    /// Speed limit, m/s.
    #[serde(default)]
    pub v_max: Option<f64>,
}

/// CAPT reply for a valid request (CONTRACT.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaptReply {
    pub assignment: Vec<usize>,
    pub cost: f64,
    pub duration_s: f64,
    pub min_separation_m: f64,
    pub safe: bool,
    /// Beyond the contract: whether the dual certificate proved the
    /// assignment optimal over all start-goal pairs.
    #[serde(default)]
    pub certified: bool,
    /// Beyond the contract: the solver's wall time on the coordinator, s.
    #[serde(default)]
    pub solve_time_s: f64,
    /// Beyond the contract: the two robots (indices into `starts`) whose
    /// distance is `min_separation_m`, given when that is below `2R` (the
    /// plan is unsafe); absent otherwise.
    #[serde(default)]
    pub closest_pair: Option<[usize; 2]>,
}

/// Error payload of `reply_err` (CONTRACT.md).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorReply {
    pub error: String,
}

/// `swarm/{ns}/coordinator/health` reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Health {
    pub schema: u16,
    pub service: String,
    pub version: String,
    pub uptime_s: f64,
    /// What this coordinator serves (names of its queryables).
    pub serves: Vec<String>,
    /// CAPT solves running at the moment of the reply (absent from older
    /// coordinators: read as 0).
    #[serde(default)]
    pub solves_in_progress: u32,
}
