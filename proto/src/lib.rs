//! Wire types of the swarm runtime.
//!
//! Every message is a serde type encoded as MessagePack **with named fields**
//! (`rmp_serde::to_vec_named`), so Python, C++ or JavaScript clients decode
//! by field name. Every message carries `schema` = [`SCHEMA_VERSION`].
//! Messages are grouped by who talks to whom (after dora-rs):
//!
//! * [`plant_to_agent`] — sensor frames (the lockstep tick);
//! * [`agent_to_plant`] — join handshake and actuator commands;
//! * [`agent_state`] — the agent's public state (CONTRACT key);
//! * [`agent_to_agent`] — the anonymous neighbour state of the formation behaviour;
//! * [`operator`] — commands from the operator / launcher to agents;
//! * [`plant`] — the plant's clock, report and control service;
//! * [`coordinator`] — the coordinator's queries (CAPT, health);
//! * [`trajectory`] — the piecewise-polynomial trajectory type;
//! * [`plausible`] — range checks of received numbers, by refusal class.
//!
//! [`keys`] builds every key expression; [`codec`] is the single encoder and
//! the single strict decoder. See `docs/KEYS.md` for the key table.

pub mod agent_state;
pub mod agent_to_agent;
pub mod agent_to_plant;
pub mod codec;
pub mod coordinator;
pub mod keys;
pub mod operator;
pub mod plant;
pub mod plant_to_agent;
pub mod plausible;
pub mod trajectory;

pub use codec::{decode, encode, DecodeError, DecodeStats, RejectClass, SCHEMA_VERSION};
pub use keys::Keys;
