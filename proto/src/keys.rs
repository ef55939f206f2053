//! Every key expression of the runtime is built here, and only here.
//!
//! All keys live under `swarm/{ns}/`. The table with publishers, subscribers,
//! rates and types is `docs/KEYS.md`; the tests below check that no two keys
//! of different purpose can ever intersect.

use std::fmt;

/// Error for a namespace or identifier that cannot be a key chunk.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("invalid {what} '{value}': use letters, digits, '-' or '_' (1..=64 characters)")]
pub struct KeyError {
    pub what: &'static str,
    pub value: String,
}

/// Check that `s` is a safe single key chunk (no `/`, wildcards or `$`).
pub fn validate_chunk(what: &'static str, s: &str) -> Result<(), KeyError> {
    let ok = !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
    if ok {
        Ok(())
    } else {
        Err(KeyError {
            what,
            value: s.to_string(),
        })
    }
}

/// Agent identifier: a small unsigned integer, unique within a namespace.
pub type AgentId = u32;

/// Index of a spatial cell: `floor(x / cell)` per axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct CellIndex {
    pub i: i64,
    pub j: i64,
    pub k: i64,
}

/// Whether neighbour cells are searched in 3-D (27) or in the robot's own
/// horizontal layer only (9).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellDims {
    Spatial,
    Planar,
}

/// Largest |coordinate / cell| accepted (keeps the index exact in f64 and
/// the key short).
pub const MAX_CELL_INDEX: f64 = 1.0e9;

impl CellIndex {
    /// The cell containing `p` for cubes of side `cell_m`; `floor` makes it
    /// correct for negative coordinates (−0.1 is in cell −1, not 0). `None`
    /// for non-finite input, a cell size ≤ 0 or a position beyond
    /// [`MAX_CELL_INDEX`] cells.
    pub fn of(p: [f64; 3], cell_m: f64) -> Option<Self> {
        if !(cell_m.is_finite() && cell_m > 0.0) {
            return None;
        }
        let idx = |x: f64| -> Option<i64> {
            let f = (x / cell_m).floor();
            (f.is_finite() && f.abs() <= MAX_CELL_INDEX).then_some(f as i64)
        };
        Some(Self {
            i: idx(p[0])?,
            j: idx(p[1])?,
            k: idx(p[2])?,
        })
    }

    /// This cell and its neighbours (27 in 3-D, 9 in the layer), in a fixed order.
    pub fn around(self, dims: CellDims) -> impl Iterator<Item = CellIndex> {
        let dk: &'static [i64] = match dims {
            CellDims::Spatial => &[-1, 0, 1],
            CellDims::Planar => &[0],
        };
        (-1i64..=1).flat_map(move |di| {
            (-1i64..=1).flat_map(move |dj| {
                dk.iter().map(move |dk| CellIndex {
                    i: self.i + di,
                    j: self.j + dj,
                    k: self.k + dk,
                })
            })
        })
    }
}

/// Key builder for one namespace.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Keys {
    ns: String,
}

impl fmt::Display for Keys {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "swarm/{}", self.ns)
    }
}

impl Keys {
    pub fn new(ns: &str) -> Result<Self, KeyError> {
        validate_chunk("namespace", ns)?;
        Ok(Self { ns: ns.to_string() })
    }

    pub fn ns(&self) -> &str {
        &self.ns
    }

    /// `swarm/{ns}/agent/{id}/state` — the agent's own estimate (CONTRACT).
    pub fn agent_state(&self, id: AgentId) -> String {
        format!("swarm/{}/agent/{id}/state", self.ns)
    }

    /// Subscription to every agent's state.
    pub fn agent_state_all(&self) -> String {
        format!("swarm/{}/agent/*/state", self.ns)
    }

    /// `swarm/{ns}/agent/{id}/sensors` — plant → agent sensor frame (lockstep tick).
    pub fn agent_sensors(&self, id: AgentId) -> String {
        format!("swarm/{}/agent/{id}/sensors", self.ns)
    }

    /// Every agent's sensor frames (the plant's publications, for access control).
    pub fn agent_sensors_all(&self) -> String {
        format!("swarm/{}/agent/*/sensors", self.ns)
    }

    /// `swarm/{ns}/agent/{id}/actuators` — agent → plant join and commands.
    pub fn agent_actuators(&self, id: AgentId) -> String {
        format!("swarm/{}/agent/{id}/actuators", self.ns)
    }

    /// Subscription to every agent's actuator messages (the plant's).
    pub fn agent_actuators_all(&self) -> String {
        format!("swarm/{}/agent/*/actuators", self.ns)
    }

    /// `swarm/{ns}/agent/{id}/command` — operator → one agent.
    pub fn agent_command(&self, id: AgentId) -> String {
        format!("swarm/{}/agent/{id}/command", self.ns)
    }

    /// Every agent's own command key (access control: who may command one robot).
    pub fn agent_command_all(&self) -> String {
        format!("swarm/{}/agent/*/command", self.ns)
    }

    /// `swarm/{ns}/agents/command` — operator → every agent.
    pub fn broadcast_command(&self) -> String {
        format!("swarm/{}/agents/command", self.ns)
    }

    /// Liveliness token of an agent process.
    pub fn agent_alive(&self, id: AgentId) -> String {
        format!("swarm/{}/alive/agent/{id}", self.ns)
    }

    /// Liveliness subscription for every agent.
    pub fn agent_alive_all(&self) -> String {
        format!("swarm/{}/alive/agent/*", self.ns)
    }

    /// Liveliness token of the plant / coordinator.
    pub fn plant_alive(&self) -> String {
        format!("swarm/{}/alive/plant", self.ns)
    }

    pub fn coordinator_alive(&self) -> String {
        format!("swarm/{}/alive/coordinator", self.ns)
    }

    /// `swarm/{ns}/plant/clock` — simulation time, 10 Hz.
    pub fn plant_clock(&self) -> String {
        format!("swarm/{}/plant/clock", self.ns)
    }

    /// `swarm/{ns}/plant/events` — contacts, landings, joins and leaves.
    pub fn plant_events(&self) -> String {
        format!("swarm/{}/plant/events", self.ns)
    }

    /// `swarm/{ns}/plant/control` — queryable: report, spawn, stop.
    pub fn plant_control(&self) -> String {
        format!("swarm/{}/plant/control", self.ns)
    }

    /// `swarm/{ns}/coordinator/capt` — CAPT queryable (CONTRACT).
    pub fn coordinator_capt(&self) -> String {
        format!("swarm/{}/coordinator/capt", self.ns)
    }

    /// `swarm/{ns}/incident` — an operator's incident report (rapid
    /// response): [`crate::operator::Incident`].
    pub fn incident(&self) -> String {
        format!("swarm/{}/incident", self.ns)
    }

    /// `swarm/{ns}/coordinator/health` — health queryable.
    pub fn coordinator_health(&self) -> String {
        format!("swarm/{}/coordinator/health", self.ns)
    }

    /// Every coordinator queryable (`capt`, `health`, ...).
    pub fn coordinator_all(&self) -> String {
        format!("swarm/{}/coordinator/*", self.ns)
    }

    /// Every liveliness token of the namespace.
    pub fn alive_all(&self) -> String {
        format!("swarm/{}/alive/**", self.ns)
    }

    /// The whole namespace.
    pub fn all(&self) -> String {
        format!("swarm/{}/**", self.ns)
    }

    /// `swarm/{ns}/bench/ping` and `.../pong` — the bare ping-pong of `swarm bench lockstep`.
    pub fn bench_ping(&self) -> String {
        format!("swarm/{}/bench/ping", self.ns)
    }

    pub fn bench_pong(&self) -> String {
        format!("swarm/{}/bench/pong", self.ns)
    }

    /// `swarm/{ns}/cell/{i}/{j}/{k}/state` — the anonymous formation state
    /// ([`crate::agent_to_agent::NeighbourState`]) of every robot inside
    /// spatial cell `c`; cells are cubes of the sensing range.
    pub fn cell_state(&self, c: CellIndex) -> String {
        format!("swarm/{}/cell/{}/{}/{}/state", self.ns, c.i, c.j, c.k)
    }

    /// `swarm/{ns}/cell/*/*/*/state` — every cell: the all-to-all baseline
    /// of the neighbour-traffic benchmark (not used by the formation itself).
    pub fn cell_state_all(&self) -> String {
        format!("swarm/{}/cell/*/*/*/state", self.ns)
    }

    /// The keys of the cells around `p` (its own included) that a robot with
    /// sensing range `cell_m` subscribes to: 27 in 3-D, the 9 of its layer
    /// in [`CellDims::Planar`]. Every point within `cell_m` of `p` lies in
    /// one of them. Empty for a non-finite position or cell size.
    pub fn cell_state_around(&self, p: [f64; 3], cell_m: f64, dims: CellDims) -> Vec<String> {
        let Some(c) = CellIndex::of(p, cell_m) else {
            return Vec::new();
        };
        c.around(dims).map(|n| self.cell_state(n)).collect()
    }

    /// Parse the agent id out of a concrete agent key
    /// (`swarm/{ns}/agent/{id}/...` or `swarm/{ns}/alive/agent/{id}`).
    pub fn agent_id_of(&self, key: &str) -> Option<AgentId> {
        let rest = key.strip_prefix("swarm/")?.strip_prefix(self.ns.as_str())?;
        let rest = rest
            .strip_prefix("/agent/")
            .or_else(|| rest.strip_prefix("/alive/agent/"))?;
        rest.split('/').next()?.parse().ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Chunk-wise intersection of two key expressions with `*` wildcards
    /// (enough for the keys built here, which use no `**`).
    fn intersects(a: &str, b: &str) -> bool {
        let (a, b): (Vec<_>, Vec<_>) = (a.split('/').collect(), b.split('/').collect());
        a.len() == b.len()
            && a.iter()
                .zip(&b)
                .all(|(x, y)| x == y || *x == "*" || *y == "*")
    }

    fn all(k: &Keys) -> Vec<(&'static str, String)> {
        vec![
            ("state", k.agent_state(3)),
            ("state_all", k.agent_state_all()),
            ("sensors", k.agent_sensors(3)),
            ("actuators", k.agent_actuators(3)),
            ("actuators_all", k.agent_actuators_all()),
            ("command", k.agent_command(3)),
            ("broadcast", k.broadcast_command()),
            ("alive", k.agent_alive(3)),
            ("alive_all", k.agent_alive_all()),
            ("plant_alive", k.plant_alive()),
            ("coord_alive", k.coordinator_alive()),
            ("clock", k.plant_clock()),
            ("events", k.plant_events()),
            ("control", k.plant_control()),
            ("capt", k.coordinator_capt()),
            ("health", k.coordinator_health()),
            ("incident", k.incident()),
            ("ping", k.bench_ping()),
            ("pong", k.bench_pong()),
            ("cell", k.cell_state(CellIndex { i: 3, j: -1, k: 0 })),
        ]
    }

    #[test]
    fn keys_of_different_purpose_never_intersect() {
        let k = Keys::new("default").unwrap();
        let keys = all(&k);
        // pairs that are meant to match (a wildcard subscription and its keys)
        let meant = [
            ("state", "state_all"),
            ("actuators", "actuators_all"),
            ("alive", "alive_all"),
        ];
        for (i, (na, a)) in keys.iter().enumerate() {
            for (nb, b) in keys.iter().skip(i + 1) {
                let ok = meant.contains(&(na, nb)) || meant.contains(&(nb, na));
                assert_eq!(intersects(a, b), ok, "{na}={a} vs {nb}={b}");
            }
        }
    }

    #[test]
    fn namespaces_are_isolated() {
        let a = Keys::new("a").unwrap();
        let b = Keys::new("b").unwrap();
        for ((_, x), (_, y)) in all(&a).iter().zip(all(&b).iter()) {
            assert!(!intersects(x, y));
        }
    }

    #[test]
    fn bad_namespaces_rejected() {
        for bad in ["", "a/b", "*", "**", "a$b", "x?", "sp ace"] {
            assert!(Keys::new(bad).is_err(), "{bad}");
        }
        assert!(Keys::new("lab-2_test").is_ok());
    }

    #[test]
    fn cell_index_handles_negative_coordinates() {
        let c = |x: f64, y: f64, z: f64| CellIndex::of([x, y, z], 2.0).unwrap();
        assert_eq!(c(0.0, 1.99, 2.0), CellIndex { i: 0, j: 0, k: 1 });
        assert_eq!(
            c(-0.1, -2.0, -2.01),
            CellIndex {
                i: -1,
                j: -1,
                k: -2
            }
        );
        assert!(CellIndex::of([f64::NAN, 0.0, 0.0], 2.0).is_none());
        assert!(CellIndex::of([0.0; 3], 0.0).is_none());
        assert!(CellIndex::of([1e300, 0.0, 0.0], 2.0).is_none());
        let k = Keys::new("default").unwrap();
        assert_eq!(
            k.cell_state(c(-0.1, 3.0, 0.5)),
            "swarm/default/cell/-1/1/0/state"
        );
    }

    #[test]
    fn cells_around_cover_the_sensing_ball() {
        let k = Keys::new("default").unwrap();
        let r = 2.5;
        let p = [-0.3, 4.9, 1.2];
        let keys = k.cell_state_around(p, r, CellDims::Spatial);
        assert_eq!(keys.len(), 27);
        let uniq: std::collections::BTreeSet<_> = keys.iter().collect();
        assert_eq!(uniq.len(), 27);
        assert_eq!(k.cell_state_around(p, r, CellDims::Planar).len(), 9);
        assert!(k
            .cell_state_around([f64::NAN; 3], r, CellDims::Spatial)
            .is_empty());
        // every point within range falls in one of the 27 cells
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        };
        for _ in 0..2000 {
            let d = [rnd(), rnd(), rnd()];
            let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
            let s = r * rnd().abs() / n;
            let q = [p[0] + d[0] * s, p[1] + d[1] * s, p[2] + d[2] * s];
            let key = k.cell_state(CellIndex::of(q, r).unwrap());
            assert!(uniq.contains(&key), "{q:?} -> {key}");
        }
        // cell keys never intersect any other key of the runtime
        for (name, other) in all(&k) {
            if name != "cell" {
                assert!(!keys.iter().any(|c| intersects(c, &other)), "{name}");
            }
        }
    }

    #[test]
    fn agent_id_parsing() {
        let k = Keys::new("default").unwrap();
        assert_eq!(k.agent_id_of(&k.agent_state(17)), Some(17));
        assert_eq!(k.agent_id_of(&k.agent_alive(5)), Some(5));
        assert_eq!(k.agent_id_of("swarm/other/agent/5/state"), None);
        assert_eq!(k.agent_id_of("swarm/default/agent/x/state"), None);
    }
}
