//! Formation shapes and their slots: the one definition is
//! [`swarm_core::formation_shapes`] (the coordinator places robots on the
//! same slots); re-exported here, where the behaviour uses them.

pub use swarm_core::formation_shapes::*;
