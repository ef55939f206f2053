//! Anonymous, local, neighbour-relative formation behaviour.
//!
//! Three organising principles are the specification: every
//! robot acts on its own (no robot or server assigns it anything), only on
//! information from neighbours within sensing range, and anonymously (the
//! neighbour message, [`swarm_proto::agent_to_agent::NeighbourState`], has
//! no identity). One concept per module:
//!
//! * [`shapes`] — formation shapes and their slots for `n` robots;
//! * [`assignment`] — slot choice by pairwise goal swaps (decentralised CAPT);
//! * [`group_size`] — the group-size estimate from slot occupancy, with ageing;
//! * [`consensus`] — leader–follower consensus on the formation centre;
//! * [`safety`] — the control-barrier-function safety filter;
//! * [`behaviour`] — [`FormationBehaviour`], which composes them into one
//!   `step(t, dt, own, neighbours) -> (reference, message)`;
//! * [`config`] — [`FormationConfig`], every parameter with its unit;
//! * [`mission`] — [`mission::FormationMission`], the behaviour adapted to
//!   the lockstep tick of one robot (neighbour buffering, the cruise path).
//!
//! The design, the message, the keys and what is and is not guaranteed are
//! in `docs/formation.md`.

pub mod assignment;
pub mod behaviour;
pub mod config;
pub mod consensus;
pub mod group_size;
pub mod mission;
pub mod safety;
pub mod shapes;

#[cfg(test)]
mod sim;
#[cfg(test)]
mod tests;

pub use behaviour::{
    FormationBehaviour, FormationController, FormationOutput, FormationStatus, OwnState, Role,
};
pub use config::{FormationConfig, FormationConfigError};
pub use shapes::{Formation, Shape, ShapeError};
