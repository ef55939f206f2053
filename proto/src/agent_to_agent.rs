//! Agent → neighbouring agents: the anonymous kinematic state each robot
//! publishes for the formation behaviour on
//! `swarm/{ns}/cell/{i}/{j}/{k}/state` (see [`crate::keys::Keys::cell_state`]).
//!
//! The message carries **no identity**: no agent id, no name, no nonce. A
//! receiver knows where a neighbour is and what slot it claims, never who it
//! is. The slot-occupancy table makes the message grow with the formation's
//! size (at most [`MAX_OCCUPANCY`] entries, 12 bytes each), not with the
//! number of robots in the world.

use serde::{Deserialize, Serialize};

/// Largest number of occupancy entries accepted from the wire.
pub const MAX_OCCUPANCY: usize = 1024;
/// Largest slot index accepted from the wire.
pub const MAX_SLOT: u32 = 1023;

/// One entry of the slot-occupancy table: slot `slot` was last claimed by
/// some robot `age_s` seconds before the message's time `t`, as far as the
/// publisher knows. Separately, the best claim known (smallest conflict key
/// `(error_m, p)`) was announced `best_age_s` ago by a robot then at `p`,
/// `error_m` from the slot. Positions, not identities: the receiver can
/// tell a far claimant from itself by distance alone.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SlotAge {
    pub slot: u32,
    /// s, ≥ 0.
    pub age_s: f64,
    /// Age of the best announcement, s, ≥ 0.
    pub best_age_s: f64,
    /// Claimant's position, world, m.
    pub p: [f64; 3],
    /// Claimant's distance to the slot, m, ≥ 0.
    pub error_m: f64,
}

/// The formation state one robot shares with the robots within sensing range.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NeighbourState {
    pub schema: u16,
    /// Simulation time of the state, s.
    pub t: f64,
    /// Estimated position, world, m.
    pub p: [f64; 3],
    /// Estimated velocity, world, m/s.
    pub v: [f64; 3],
    /// The publisher's estimate of the formation centre, *relative to its
    /// own position* (`ĉ − p`), m.
    pub center_offset: [f64; 3],
    /// The publisher's estimate of the formation centre's velocity, m/s.
    pub center_velocity: [f64; 3],
    /// The publisher's estimate of the formation centre's acceleration, m/s².
    pub center_acceleration: [f64; 3],
    /// Slot index it claims in a layout of `layout_n` slots (`None` while it
    /// has none).
    pub slot: Option<u32>,
    /// Distance from its position to its claimed slot, m: the conflict key
    /// (the closer claimant keeps a contested slot).
    pub slot_error_m: f64,
    /// Slot index of the neighbour it proposes to swap goals with (its
    /// current holder must propose this robot's slot back for the swap to
    /// happen).
    pub proposal: Option<u32>,
    /// Number of slots of the layout it uses (its group-size estimate after
    /// hysteresis).
    pub layout_n: u32,
    /// Slots it believes are claimed in its connected group, with ages.
    pub occupied: Vec<SlotAge>,
}

/// Why a received [`NeighbourState`] was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NeighbourError {
    #[error("non-finite or negative field {0}")]
    NonFinite(&'static str),
    #[error("slot index out of range (> {MAX_SLOT})")]
    SlotRange,
    #[error("occupancy table too long (> {MAX_OCCUPANCY})")]
    TooLong,
}

impl NeighbourState {
    /// Check what the decoder cannot: finiteness and ranges.
    pub fn validate(&self) -> Result<(), NeighbourError> {
        let fin = |a: &[f64; 3]| a.iter().all(|x| x.is_finite());
        if !self.t.is_finite() {
            return Err(NeighbourError::NonFinite("t"));
        }
        if !fin(&self.p) {
            return Err(NeighbourError::NonFinite("p"));
        }
        if !fin(&self.v) {
            return Err(NeighbourError::NonFinite("v"));
        }
        if !fin(&self.center_offset) {
            return Err(NeighbourError::NonFinite("center_offset"));
        }
        if !fin(&self.center_velocity) {
            return Err(NeighbourError::NonFinite("center_velocity"));
        }
        if !fin(&self.center_acceleration) {
            return Err(NeighbourError::NonFinite("center_acceleration"));
        }
        if !(self.slot_error_m.is_finite() && self.slot_error_m >= 0.0) {
            return Err(NeighbourError::NonFinite("slot_error_m"));
        }
        let in_range = |s: Option<u32>| s.is_none_or(|s| s <= MAX_SLOT);
        if !in_range(self.slot) || !in_range(self.proposal) || self.layout_n > MAX_SLOT + 1 {
            return Err(NeighbourError::SlotRange);
        }
        if self.occupied.len() > MAX_OCCUPANCY {
            return Err(NeighbourError::TooLong);
        }
        for e in &self.occupied {
            if e.slot > MAX_SLOT {
                return Err(NeighbourError::SlotRange);
            }
            if !(e.age_s.is_finite() && e.age_s >= 0.0) {
                return Err(NeighbourError::NonFinite("occupied.age_s"));
            }
            let best_ok = e.best_age_s.is_finite() && e.best_age_s >= 0.0;
            if !(best_ok && e.error_m.is_finite() && e.error_m >= 0.0 && fin(&e.p)) {
                return Err(NeighbourError::NonFinite("occupied"));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{decode, encode, SCHEMA_VERSION};

    fn sample() -> NeighbourState {
        NeighbourState {
            schema: SCHEMA_VERSION,
            t: 1.5,
            p: [1.0, -2.0, 1.0],
            v: [0.1, 0.0, 0.0],
            center_offset: [-1.0, 2.0, 0.0],
            center_velocity: [0.0; 3],
            center_acceleration: [0.0; 3],
            slot: Some(3),
            slot_error_m: 0.2,
            proposal: None,
            layout_n: 12,
            occupied: vec![SlotAge {
                slot: 3,
                age_s: 0.0,
                best_age_s: 0.0,
                p: [1.0, -2.0, 1.0],
                error_m: 0.2,
            }],
        }
    }

    #[test]
    fn roundtrip_with_named_fields_and_no_identity() {
        let m = sample();
        let bytes = encode(&m).unwrap();
        let back: NeighbourState = decode(&bytes).unwrap();
        assert_eq!(back, m);
        // named fields on the wire, and nothing that identifies the sender
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("center_offset") && text.contains("occupied"));
        assert!(!text.contains("id"), "no identity field may be on the wire");
        m.validate().unwrap();
    }

    #[test]
    fn invalid_contents_rejected() {
        let mut m = sample();
        m.p[1] = f64::NAN;
        assert_eq!(m.validate(), Err(NeighbourError::NonFinite("p")));
        let mut m = sample();
        m.slot = Some(MAX_SLOT + 1);
        assert_eq!(m.validate(), Err(NeighbourError::SlotRange));
        let mut m = sample();
        m.occupied[0].age_s = -1.0;
        assert!(m.validate().is_err());
        let mut m = sample();
        m.occupied = vec![
            SlotAge {
                slot: 0,
                age_s: 0.0,
                best_age_s: 0.0,
                p: [0.0; 3],
                error_m: 0.0
            };
            MAX_OCCUPANCY + 1
        ];
        assert_eq!(m.validate(), Err(NeighbourError::TooLong));
    }
}
