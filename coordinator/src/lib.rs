//! `swarm-coordinator`: the optional coordinator of the swarm.
//!
//! A library first (pure assignment and trajectory code), with the Zenoh
//! service in [`service`] behind the `runtime` feature.

pub mod assignment;
pub mod capt;
pub mod query;

#[cfg(feature = "runtime")]
pub mod dispatch;
#[cfg(feature = "runtime")]
pub mod incident;
#[cfg(feature = "runtime")]
pub mod service;
