//! The one encoder and the one strict decoder of the project.
//!
//! Decoding never panics: malformed bytes, a missing field or a schema
//! version other than [`SCHEMA_VERSION`] are errors. [`DecodeStats`] counts
//! failures per key and logs the first one of each key (with the reason), so
//! a misbehaving publisher cannot flood the log.

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Version of every message schema in this crate. Bumped on any change that
/// an older decoder could misread.
pub const SCHEMA_VERSION: u16 = 1;

#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("malformed MessagePack: {0}")]
    Malformed(String),
    #[error("schema version {found}, this build understands {expected}")]
    Version { found: u16, expected: u16 },
    #[error("invalid content: {0}")]
    Invalid(String),
}

#[derive(Debug, thiserror::Error)]
#[error("cannot encode message: {0}")]
pub struct EncodeError(String);

/// Encode as MessagePack with named fields (maps, not arrays).
pub fn encode<T: Serialize>(msg: &T) -> Result<Vec<u8>, EncodeError> {
    rmp_serde::to_vec_named(msg).map_err(|e| EncodeError(e.to_string()))
}

#[derive(Deserialize)]
struct Header {
    schema: u16,
}

/// Decode a message, checking its `schema` field first.
pub fn decode<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    let header: Header =
        rmp_serde::from_slice(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))?;
    if header.schema != SCHEMA_VERSION {
        return Err(DecodeError::Version {
            found: header.schema,
            expected: SCHEMA_VERSION,
        });
    }
    rmp_serde::from_slice(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))
}

/// Decode a payload that carries no `schema` field (the CONTRACT's CAPT
/// request, written by outside clients).
pub fn decode_unversioned<T: DeserializeOwned>(bytes: &[u8]) -> Result<T, DecodeError> {
    rmp_serde::from_slice(bytes).map_err(|e| DecodeError::Malformed(e.to_string()))
}

/// Per-key decode failure counters; the first failure of each key is logged.
#[derive(Debug, Default)]
pub struct DecodeStats {
    failures: BTreeMap<String, u64>,
}

impl DecodeStats {
    /// Decode `bytes` received on `key`; on failure count it, log it if it is
    /// the first on this key, and return `None` (the sample is dropped).
    pub fn decode<T: DeserializeOwned>(&mut self, key: &str, bytes: &[u8]) -> Option<T> {
        match decode::<T>(bytes) {
            Ok(m) => Some(m),
            Err(e) => {
                self.record(key, &e);
                None
            }
        }
    }

    /// Count a failure (decode or validation) on `key`, logging the first.
    pub fn record(&mut self, key: &str, err: &dyn std::fmt::Display) {
        let n = self.failures.entry(key.to_string()).or_insert(0);
        *n += 1;
        if *n == 1 {
            tracing::warn!(key, reason = %err, "dropping malformed message (logged once per key)");
        }
    }

    /// Total dropped messages over all keys.
    pub fn total(&self) -> u64 {
        self.failures.values().sum()
    }

    pub fn per_key(&self) -> &BTreeMap<String, u64> {
        &self.failures
    }
}

/// Check that every value is finite; used by validators of decoded messages.
pub fn all_finite(values: &[f64]) -> bool {
    values.iter().all(|v| v.is_finite())
}
