//! `swarm-agent`: one robot of the swarm.
//!
//! The library is the functional core — estimators, controllers, planners and
//! formation laws as plain structs with `step(&mut self, input, dt)`-style
//! methods; no I/O, no clocks, no Zenoh (they compile without the `runtime`
//! feature, which is how that is enforced). The `runtime` feature adds
//! [`node`], the tokio + Zenoh shell that feeds them sensor frames and
//! publishes their outputs.

pub mod command_limits;
pub mod command_queue;
pub mod control;
pub mod estimation;
pub mod formation;
pub mod formation_mission;
pub mod ground;
pub mod ground_onboard;
#[cfg(feature = "runtime")]
pub mod node;
pub mod onboard;
pub mod planning;
pub mod rapid_response;
pub mod reference;
pub mod vehicle_onboard;
