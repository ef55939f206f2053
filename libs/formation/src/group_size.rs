//! Group size by local consensus on slot occupancy, with ageing.
//!
//! Robots are anonymous, so they cannot be counted by identity; what can be
//! counted are the *claimed slots*, which the slot rules make distinct.
//! Every robot keeps a table: for each slot `k` believed claimed, the age
//! `a_k` of the freshest announcement of a claim, and the best announcement
//! `(b_k, p_k, e_k)` — its age, the claimant's position and the claimant's
//! distance to the slot (its conflict key). Every step it
//!
//! 1. ages every entry by `dt` and drops slots whose `a_k > T_exp`
//!    (`occupancy_expiry_s`);
//! 2. merges, per slot, the candidates: its own claim (age 0), each
//!    neighbour's claim (age `τ_j`, the message age) and each entry of each
//!    neighbour's table (ages `+ τ_j`): `a_k` is the minimum age, the best
//!    announcement the one with the smallest key `(e, p)` younger than `T_exp`.
//!
//! A flood of announcements, each of which ages at one second per second
//! wherever it is copied — so there is no count-to-infinity: a copy is never
//! younger than the announcement it copies. While a slot's claimant is in
//! the connected group it keeps announcing, so the slot stays in every table
//! (ages ≈ hops × message period); when it disappears (or moves to another
//! slot) its announcements all expire within `T_exp` plus the flood time.
//! The group-size estimate is the table's size `n̂`.
//!
//! Keeping the announcement with the *smallest key* besides the freshest
//! age makes the winning claim of a slot flood the whole group, so two claimants of one
//! slot that are out of each other's range still learn of each other:
//! rule 2b of [`super::assignment`].
//!
//! The *layout* size (how many slots the shape is cut into) follows `n̂`
//! only after `n̂` has been constant for `T_hold > T_exp` ([`Layout`]): a
//! robot moving from slot `a` to `b` leaves `a` in the tables for up to
//! `T_exp`, a transient over-count the hold filters out.

use nalgebra::Vector3;
use std::cmp::Ordering;
use std::collections::BTreeMap;
use swarm_proto::agent_to_agent::SlotAge;

/// The best announcement of a slot: smallest conflict key `(error, p)`
/// among those younger than `T_exp`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Best {
    /// s.
    pub age_s: f64,
    /// Claimant's position when it announced the claim, m.
    pub p: Vector3<f64>,
    /// Claimant's distance to the slot then, m.
    pub error_m: f64,
}

impl Best {
    /// The order of rule 2 of [`super::assignment`]: key, then age.
    fn better_than(&self, o: &Best) -> bool {
        self.error_m
            .total_cmp(&o.error_m)
            .then(self.p.x.total_cmp(&o.p.x))
            .then(self.p.y.total_cmp(&o.p.y))
            .then(self.p.z.total_cmp(&o.p.z))
            .then(self.age_s.total_cmp(&o.age_s))
            == Ordering::Less
    }
}

/// What is known about one claimed slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Age of the freshest announcement, s (decides occupancy).
    pub age_s: f64,
    pub best: Best,
}

/// A claim as announced: slot, claimant position, distance to the slot.
pub type Claim = (u32, Vector3<f64>, f64);

/// The slot-occupancy table.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Occupancy {
    entries: BTreeMap<u32, Entry>,
}

impl Occupancy {
    /// One consensus step. `neighbours` yields, per neighbour, the message
    /// age `τ_j` (s, ≥ 0), its own claim and its table.
    pub fn step<'a>(
        &mut self,
        dt: f64,
        expiry_s: f64,
        own: Option<Claim>,
        neighbours: impl IntoIterator<Item = (f64, Option<Claim>, &'a [SlotAge])>,
    ) {
        for e in self.entries.values_mut() {
            e.age_s += dt;
            e.best.age_s += dt;
        }
        self.entries.retain(|_, e| e.age_s <= expiry_s);
        let mut merge = |k: u32, fresh: f64, cand: Best| {
            if fresh.is_nan() || fresh > expiry_s {
                return;
            }
            match self.entries.get_mut(&k) {
                Some(e) => {
                    e.age_s = e.age_s.min(fresh);
                    if e.best.age_s > expiry_s
                        || (cand.age_s <= expiry_s && cand.better_than(&e.best))
                    {
                        e.best = cand;
                    }
                }
                None => {
                    self.entries.insert(
                        k,
                        Entry {
                            age_s: fresh,
                            best: cand,
                        },
                    );
                }
            }
        };
        for (tau, claim, table) in neighbours {
            let tau = tau.max(0.0);
            if let Some((c, p, error_m)) = claim {
                merge(
                    c,
                    tau,
                    Best {
                        age_s: tau,
                        p,
                        error_m,
                    },
                );
            }
            for e in table {
                let p = Vector3::new(e.p[0], e.p[1], e.p[2]);
                merge(
                    e.slot,
                    e.age_s + tau,
                    Best {
                        age_s: e.best_age_s + tau,
                        p,
                        error_m: e.error_m,
                    },
                );
            }
        }
        if let Some((c, p, error_m)) = own {
            merge(
                c,
                0.0,
                Best {
                    age_s: 0.0,
                    p,
                    error_m,
                },
            );
        }
    }

    /// `n̂`: the number of slots claimed in the group.
    pub fn count(&self) -> usize {
        self.entries.len()
    }

    pub fn contains(&self, slot: u32) -> bool {
        self.entries.contains_key(&slot)
    }

    /// The best announcement of `slot`.
    pub fn best(&self, slot: u32) -> Option<&Best> {
        self.entries.get(&slot).map(|e| &e.best)
    }

    /// The table to publish.
    pub fn table(&self) -> Vec<SlotAge> {
        self.entries
            .iter()
            .map(|(&slot, e)| SlotAge {
                slot,
                age_s: e.age_s,
                best_age_s: e.best.age_s,
                p: [e.best.p.x, e.best.p.y, e.best.p.z],
                error_m: e.best.error_m,
            })
            .collect()
    }

    /// Forget everything.
    pub fn clear(&mut self) {
        self.entries.clear();
    }
}

/// The layout size with hysteresis: follows the estimate once it has held
/// for `hold_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    n: usize,
    candidate: usize,
    held_s: f64,
}

impl Default for Layout {
    fn default() -> Self {
        Self {
            n: 1,
            candidate: 1,
            held_s: 0.0,
        }
    }
}

impl Layout {
    pub fn n(&self) -> usize {
        self.n
    }

    /// Feed the current estimate; returns true when the layout changed.
    pub fn step(&mut self, dt: f64, hold_s: f64, estimate: usize) -> bool {
        let estimate = estimate.max(1);
        if estimate != self.candidate {
            self.candidate = estimate;
            self.held_s = 0.0;
        } else {
            self.held_s += dt;
        }
        if self.candidate != self.n && self.held_s >= hold_s {
            self.n = self.candidate;
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ring of `n` robots, each claiming slot `i` and hearing its two ring
    /// neighbours one step late: every table converges to all `n` slots;
    /// after robot 0 leaves, its slot disappears from every table within
    /// `T_exp` + flood time.
    #[test]
    fn ring_counts_and_forgets_a_departed_slot() {
        let n = 10;
        let (dt, exp) = (0.02, 0.4);
        let mut occ = vec![Occupancy::default(); n];
        let mut alive = vec![true; n];
        let mut t_gone = None;
        let mut counts = Vec::new();
        for step in 0..200 {
            if step == 100 {
                alive[0] = false;
                t_gone = Some(step);
            }
            let tables: Vec<Vec<SlotAge>> = occ.iter().map(|o| o.table()).collect();
            for i in 0..n {
                if !alive[i] {
                    continue;
                }
                let nb: Vec<usize> = [(i + 1) % n, (i + n - 1) % n]
                    .into_iter()
                    .filter(|&j| alive[j])
                    .collect();
                let claim = |j: usize| Some((j as u32, Vector3::new(j as f64, 0.0, 0.0), 0.0));
                occ[i].step(
                    dt,
                    exp,
                    claim(i),
                    nb.iter().map(|&j| (dt, claim(j), tables[j].as_slice())),
                );
            }
            counts.push(occ[5].count());
        }
        // before the departure, everyone counts n after a few flood steps
        assert_eq!(counts[20], n);
        assert!(occ.iter().skip(1).all(|o| o.count() == n - 1));
        // the departed slot vanished from robot 5's table within T_exp + 0.2 s
        let gone = t_gone.unwrap();
        let k = (gone..200).find(|&s| counts[s] == n - 1).unwrap();
        let delay = (k - gone) as f64 * dt;
        assert!(delay <= exp + 0.2, "{delay}");
        assert!(delay >= exp - 0.2, "{delay}");
    }

    #[test]
    fn layout_follows_only_a_held_estimate() {
        let mut l = Layout::default();
        for _ in 0..10 {
            l.step(0.1, 0.6, 12);
        }
        assert_eq!(l.n(), 12);
        // a 0.4 s blip to 13 does not change the layout
        for _ in 0..4 {
            l.step(0.1, 0.6, 13);
        }
        l.step(0.1, 0.6, 12);
        assert_eq!(l.n(), 12);
        for _ in 0..8 {
            l.step(0.1, 0.6, 9);
        }
        assert_eq!(l.n(), 9);
        l.step(0.1, 0.6, 0);
        assert!(l.n() >= 1);
    }
}
