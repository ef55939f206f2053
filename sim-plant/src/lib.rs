//! `swarm-plant`: the physics and sensors of every robot.
//!
//! The library is pure (dynamics, contacts, sensor models, and the core
//! loop [`plant::Plant`] that runs them per control tick); the `runtime`
//! feature adds the lockstep Zenoh node around it.
pub mod commanded;
pub mod ground;
pub mod ground_world;
pub mod lockstep;
pub mod multirotor;
pub mod open_loop;
pub mod plant;
pub mod scoring;
pub mod sensors;
pub mod wind;
pub mod world;

/// The lockstep Zenoh node (the `runtime` feature).
#[cfg(feature = "runtime")]
pub mod node;
