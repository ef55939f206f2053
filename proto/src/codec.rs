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

#[derive(Serialize, Deserialize)]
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

/// Why a received message was refused: the class it is counted under (in
/// logs, the plant's report and the run summary's `rejected_messages`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum RejectClass {
    /// Not MessagePack, truncated, or missing / wrongly typed fields.
    Malformed,
    /// A `schema` other than [`SCHEMA_VERSION`].
    Schema,
    /// A NaN or infinite number.
    NonFinite,
    /// A number outside its physical or sane range (durations, magnitudes).
    OutOfRange,
    /// A position outside the scenario's flight volume.
    Geofence,
    /// More speed, acceleration or thrust than the vehicle has.
    VehicleLimit,
    /// Too many bytes, segments, waypoints, coefficients or laps.
    TooLarge,
    /// Older than what was already accepted (time or tick going back).
    Stale,
    /// Time stamped too far ahead of the receiver's clock.
    Future,
    /// An id that is not the sender's key, or not in the scenario.
    WrongId,
    /// Anything else a validator refused (wrong vehicle kind, ...).
    Invalid,
}

impl RejectClass {
    pub const ALL: [RejectClass; 11] = [
        Self::Malformed,
        Self::Schema,
        Self::NonFinite,
        Self::OutOfRange,
        Self::Geofence,
        Self::VehicleLimit,
        Self::TooLarge,
        Self::Stale,
        Self::Future,
        Self::WrongId,
        Self::Invalid,
    ];

    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Malformed => "malformed",
            Self::Schema => "schema",
            Self::NonFinite => "non_finite",
            Self::OutOfRange => "out_of_range",
            Self::Geofence => "geofence",
            Self::VehicleLimit => "vehicle_limit",
            Self::TooLarge => "too_large",
            Self::Stale => "stale",
            Self::Future => "future",
            Self::WrongId => "wrong_id",
            Self::Invalid => "invalid",
        }
    }
}

impl std::fmt::Display for RejectClass {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

impl DecodeError {
    pub fn class(&self) -> RejectClass {
        match self {
            Self::Malformed(_) => RejectClass::Malformed,
            Self::Version { .. } => RejectClass::Schema,
            Self::Invalid(_) => RejectClass::Invalid,
        }
    }
}

/// Keys tracked one by one; refusals on further keys are counted together
/// (a sender inventing keys cannot grow the table without bound).
pub const MAX_TRACKED_KEYS: usize = 1024;
/// The counter name of the refusals beyond [`MAX_TRACKED_KEYS`] keys.
pub const OTHER_KEYS: &str = "(other keys)";

/// Refused-message counters per key and per [`RejectClass`]. A refusal is
/// logged (warn, with its reason: the field and value) the 1st, 10th,
/// 100th, ... time its class occurs on a key, so a flood cannot flood the
/// log.
#[derive(Debug, Default)]
pub struct DecodeStats {
    failures: BTreeMap<String, u64>,
    per_key_class: BTreeMap<(String, RejectClass), u64>,
    classes: BTreeMap<RejectClass, u64>,
}

impl DecodeStats {
    /// Decode `bytes` received on `key`; on failure count it, log it if it is
    /// the first on this key, and return `None` (the sample is dropped).
    pub fn decode<T: DeserializeOwned>(&mut self, key: &str, bytes: &[u8]) -> Option<T> {
        match decode::<T>(bytes) {
            Ok(m) => Some(m),
            Err(e) => {
                self.reject(key, e.class(), &e);
                None
            }
        }
    }

    /// Count a failure (decode or validation) on `key` under
    /// [`RejectClass::Invalid`].
    pub fn record(&mut self, key: &str, err: &dyn std::fmt::Display) {
        self.reject(key, RejectClass::Invalid, err);
    }

    /// Count a refusal of class `class` on `key`, logging it at 1, 10, 100, ...
    pub fn reject(&mut self, key: &str, class: RejectClass, reason: &dyn std::fmt::Display) {
        let tracked = self.failures.contains_key(key) || self.failures.len() < MAX_TRACKED_KEYS;
        let key = if tracked { key } else { OTHER_KEYS };
        *self.failures.entry(key.to_string()).or_insert(0) += 1;
        *self.classes.entry(class).or_insert(0) += 1;
        let n = self
            .per_key_class
            .entry((key.to_string(), class))
            .or_insert(0);
        *n += 1;
        if is_power_of_ten(*n) {
            tracing::warn!(key, class = class.as_str(), count = *n, %reason, "message refused");
        }
    }

    /// Total dropped messages over all keys.
    pub fn total(&self) -> u64 {
        self.failures.values().sum()
    }

    pub fn per_key(&self) -> &BTreeMap<String, u64> {
        &self.failures
    }

    /// Refusals per class name (only the classes that occurred).
    pub fn by_class(&self) -> BTreeMap<String, u64> {
        self.classes
            .iter()
            .map(|(c, n)| (c.as_str().to_string(), *n))
            .collect()
    }

    /// Add another counter set (e.g. one kept by a subscriber callback).
    pub fn merge(&mut self, other: &DecodeStats) {
        for ((key, class), n) in &other.per_key_class {
            *self.failures.entry(key.clone()).or_insert(0) += n;
            *self.classes.entry(*class).or_insert(0) += n;
            *self.per_key_class.entry((key.clone(), *class)).or_insert(0) += n;
        }
    }

    /// The by-class counters as one JSON object (`{"malformed":3,...}`), the
    /// form of the exit log line [`log_rejections`] writes.
    pub fn by_class_json(&self) -> String {
        let fields: Vec<String> = self
            .classes
            .iter()
            .map(|(c, n)| format!("\"{}\":{n}", c.as_str()))
            .collect();
        format!("{{{}}}", fields.join(","))
    }
}

fn is_power_of_ten(mut n: u64) -> bool {
    while n >= 10 && n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

/// The marker of the exit log line that reports a process's refusals; the
/// launcher reads `rejected={...}` from the line that contains it.
pub const REJECTIONS_LOG_MARKER: &str = "rejected messages by class";

/// Log a process's refusal counters at exit (info; machine-read by the
/// launcher into the run summary's `rejected_messages`).
pub fn log_rejections(stats: &DecodeStats) {
    tracing::info!(
        total = stats.total(),
        rejected = %stats.by_class_json(),
        "{}",
        REJECTIONS_LOG_MARKER
    );
}

/// Parse the `rejected={...}` object out of a log line written by
/// [`log_rejections`] (`None` if the line has none or it is not JSON-like).
pub fn parse_rejections_line(line: &str) -> Option<BTreeMap<String, u64>> {
    if !line.contains(REJECTIONS_LOG_MARKER) {
        return None;
    }
    let start = line.find("rejected={")? + "rejected=".len();
    let rest = &line[start..];
    let end = rest.find('}')?;
    let body = &rest[1..end];
    let mut out = BTreeMap::new();
    for kv in body.split(',').filter(|s| !s.is_empty()) {
        let (k, v) = kv.split_once(':')?;
        out.insert(
            k.trim().trim_matches('"').to_string(),
            v.trim().parse().ok()?,
        );
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refusals_are_counted_by_class_and_key_and_read_back_from_the_log_line() {
        let mut s = DecodeStats::default();
        assert!(s.decode::<Header>("k/a", &[0xc1]).is_none());
        assert!(s
            .decode::<Header>("k/a", &encode(&Header { schema: 9 }).unwrap())
            .is_none());
        s.reject("k/b", RejectClass::Geofence, &"p outside");
        s.reject("k/b", RejectClass::Geofence, &"p outside");
        assert_eq!(s.total(), 4);
        let c = s.by_class();
        assert_eq!(c["malformed"], 1);
        assert_eq!(c["schema"], 1);
        assert_eq!(c["geofence"], 2);
        let line = format!(
            "2026-12-18T10:00:00Z  INFO swarm_proto::codec: {REJECTIONS_LOG_MARKER} total=4 rejected={}",
            s.by_class_json()
        );
        assert_eq!(parse_rejections_line(&line), Some(c));
        assert_eq!(parse_rejections_line("rejected={\"a\":1}"), None);
        let mut m = DecodeStats::default();
        m.merge(&s);
        assert_eq!(m.by_class(), s.by_class());
    }

    #[test]
    fn invented_keys_cannot_grow_the_table() {
        let mut s = DecodeStats::default();
        for i in 0..(MAX_TRACKED_KEYS + 500) {
            s.reject(&format!("k/{i}"), RejectClass::Malformed, &"x");
        }
        assert_eq!(s.per_key().len(), MAX_TRACKED_KEYS + 1);
        assert_eq!(s.per_key()[OTHER_KEYS], 500);
        assert!(is_power_of_ten(1) && is_power_of_ten(1000) && !is_power_of_ten(20));
    }
}
