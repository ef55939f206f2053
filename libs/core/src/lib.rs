//! Pure foundations shared by every crate of the swarm runtime.
//!
//! * [`so3`] — the one SO(3) / unit-quaternion helper module of the project
//!   (hat/vee, exponential and logarithm maps, the contract's scalar-first
//!   quaternion order).
//! * [`vehicle`] — vehicle description files (TOML, SI units in key names).
//! * [`formation_shapes`] — formation shapes and their slots for `n` robots.
//! * [`geometry`] — the one planar box (slab test) and point–segment distance.
//! * [`eurobot`] — the Eurobot table, defined once for the plant and the robot.
//! * [`mission`] — a scenario's mission steps: the agents' operator commands
//!   and the launcher's steps; [`command_rules`] — the rules every command
//!   must satisfy, checked by the scenario loader and the agent.
//! * [`smoothstep`] — the quintic smoothstep of every smooth ramp.
//!
//! Nothing here does I/O except the explicit `load` functions that read a
//! file the caller names.

pub mod cargo_env;
pub mod command_rules;
pub mod diff_drive;
pub mod eurobot;
pub mod faults;
pub mod formation_shapes;
pub mod geometry;
pub mod mission;
pub mod pacing;
pub mod scenario;
pub mod smoothstep;
pub mod so3;
pub mod vehicle;

/// Standard gravity, m/s². World frame is z-up, gravity is `(0, 0, -G)`.
pub const G: f64 = 9.81;
