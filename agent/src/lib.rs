//! `swarm-agent`: one robot of the swarm.
//!
//! The domain libraries hold the algorithms: `swarm-multirotor`
//! (estimation, control, planning), `swarm-formation` (the anonymous
//! formation behaviour) and `swarm-ground` (the differential-drive robot).
//! This crate wires them per vehicle kind into one onboard step (pure: no
//! I/O, no clocks, no Zenoh; it compiles without the `runtime` feature,
//! which is how that is enforced), and the `runtime` feature adds [`node`],
//! the tokio + Zenoh shell that feeds it sensor frames and publishes its
//! outputs.

pub mod command_limits;
pub mod command_queue;
pub mod ground_onboard;
pub mod mission;
#[cfg(feature = "runtime")]
pub mod node;
pub mod onboard;
pub mod planner;
pub mod rapid_response;
pub mod vehicle_onboard;
