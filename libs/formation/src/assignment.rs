//! Anonymous, local slot choice: decentralised CAPT by pairwise goal swaps.
//!
//! Every robot holds a *claim* (a slot index in a layout of `n` slots) and
//! publishes it with its position, the distance to its slot and a swap
//! *proposal*. There is no identity anywhere; every rule below is evaluated
//! by both robots of a pair on the **same published data** (each uses its
//! own last *published* state, not its fresher private one), so both reach
//! the same decision without a further message.
//!
//! Rules, in order, each step:
//!
//! 1. **Swap commit.** If my last proposal was slot `b`, and exactly one
//!    neighbour claims `b` and proposed my slot `a` back, we swap: I claim
//!    `b`, it claims `a` (it evaluates the mirror condition on the same two
//!    messages).
//! 2. **Conflict.** If a neighbour claims my slot and its key
//!    `(slot_error_m, x, y, z)` is smaller (it is closer to the slot; ties by
//!    position, never by identity), I give the slot up and take the nearest
//!    free slot. (2b) The same if the occupancy table's best announcement of
//!    my slot has a smaller key and comes from a position farther than
//!    `r_s + v̄·age` — a claimant out of range, since no old announcement of
//!    mine can be that far from me.
//! 3. **No claim / outside the layout.** A robot without a claim takes the
//!    nearest free slot below `n̂ + 1` (`n̂` the group-size estimate, see
//!    [`super::group_size`]). When the layout is *settled* (its size equals
//!    `n̂`), a robot whose claim is `≥ n̂` takes the nearest free slot below
//!    `n̂` (there is one, by pigeonhole). Claims beyond an unsettled layout
//!    wait.
//! 4. **Free slot.** In a settled layout, if a free slot is nearer than mine
//!    by more than the hysteresis, I move my claim there.
//! 5. **Proposal.** Among neighbours holding a slot `b` of the same layout,
//!    I propose the swap with the largest gain
//!    `G_ij = ‖p_i − s_a‖² + ‖p_j − s_b‖² − ‖p_i − s_b‖² − ‖p_j − s_a‖²
//!          = 2 (p_i − p_j)·(σ_b − σ_a)`
//!    if `G_ij >` hysteresis (ties by the partner's position). The second
//!    form shows the gain uses only the *relative* position and the slot
//!    offsets `σ`: it is translation invariant, so both robots compute the
//!    same number even if their centre estimates differ, and `G_ji = G_ij`.
//!
//! **Convergence (informal).** Hold positions fixed. The pair with the
//! largest gain among all neighbouring pairs is mutually best (each member's
//! best partner is the other, with the deterministic tie-break), so while
//! any swap with `G > ε` exists at least one is committed every two steps,
//! and every committed swap lowers the sum of squared distances
//! `J = Σ_i ‖p_i − s_{c_i}‖²` by more than `ε`. `J ≥ 0`, so swapping stops
//! after at most `J₀/ε` swaps, at an assignment that no neighbouring pair
//! can improve (the local optimum of CAPT's cost, Turpin, Michael & Kumar,
//! "Decentralized formation control with variable shapes for aerial robots",
//! ICRA 2012). Moving along the formation law lowers `J` too (every robot
//! heads to its slot), so the argument carries over to moving robots as long
//! as the safety filter does not push robots away from their slots for long.
//! Conflicts strictly reduce the number of duplicated claims among
//! neighbours each step (the key is a total order: the minimum keeps),
//! duplicated claims between robots out of range make both fly to the same
//! slot, so they meet and resolve; and a slot nobody claims ages out of every
//! table ([`super::group_size`]). When the claims are distinct and dense
//! (`0 … N−1`), `n̂ = N` everywhere and the layout is the one of `N` slots.
//! The two-message handshake can be broken by a lost message (then rule 2
//! repairs the resulting duplicate); in lockstep it is exact.

use super::group_size::Occupancy;
use nalgebra::Vector3;
use std::cmp::Ordering;

/// Distance published by a robot whose claim has no slot in its layout, m.
pub const NO_SLOT_ERROR_M: f64 = 1.0e9;

/// A neighbour's published slot state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Peer {
    /// Published position, m.
    pub p: Vector3<f64>,
    pub slot: Option<u32>,
    pub slot_error_m: f64,
    pub proposal: Option<u32>,
    pub layout_n: u32,
}

/// What this robot published last step (its half of every pair decision).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Published {
    pub p: Vector3<f64>,
    pub slot: Option<u32>,
    pub slot_error_m: f64,
    pub proposal: Option<u32>,
}

/// Everything the rules read in one step.
pub struct SlotContext<'a> {
    /// Slot offsets `σ_k` of the current layout (length = layout n).
    pub offsets: &'a [Vector3<f64>],
    /// Group-size estimate `n̂`.
    pub n_est: usize,
    /// Own centre estimate `ĉ`, m.
    pub center: Vector3<f64>,
    /// Own current position, m.
    pub p: Vector3<f64>,
    pub published: Option<Published>,
    pub peers: &'a [Peer],
    pub occupancy: &'a Occupancy,
    /// m².
    pub hysteresis_m2: f64,
    /// Sensing range, m (claimants farther than this are not neighbours).
    pub sensing_range_m: f64,
    /// Bound on this robot's own speed, m/s (to tell its own old
    /// announcements from another robot's).
    pub speed_bound_mps: f64,
    /// Table announcements older than this are not used for rule 2b, s
    /// (a claimant that moved on leaves a ghost that ages).
    pub remote_max_age_s: f64,
}

/// What changed in a step (for diagnostics and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SlotEvents {
    pub swapped: bool,
    pub lost_conflict: bool,
    pub repicked: bool,
    pub moved_to_free: bool,
}

/// One robot's claim and proposal.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SlotChoice {
    pub claim: Option<u32>,
    pub proposal: Option<u32>,
}

/// Lexicographic order of conflict keys `(error, x, y, z)`.
fn key_cmp(e1: f64, p1: &Vector3<f64>, e2: f64, p2: &Vector3<f64>) -> Ordering {
    e1.total_cmp(&e2)
        .then(p1.x.total_cmp(&p2.x))
        .then(p1.y.total_cmp(&p2.y))
        .then(p1.z.total_cmp(&p2.z))
}

/// The neighbours claiming slot `s`.
fn holders(peers: &[Peer], s: u32) -> impl Iterator<Item = &Peer> {
    peers.iter().filter(move |q| q.slot == Some(s))
}

impl SlotChoice {
    /// Apply the slot rules in order; the first that changes the claim ends
    /// the step.
    pub fn step(&mut self, cx: &SlotContext) -> SlotEvents {
        let layout = cx.offsets.len();
        let layout_u = layout as u32;

        // 1. swap commit, on the two published messages
        if let Some(ev) = self.commit_swap(cx) {
            return ev;
        }

        // 2. conflict: the smaller published key keeps the slot
        if let Some(ev) = self.resolve_conflict(cx) {
            return ev;
        }

        // 3. no claim, or a claim outside a settled layout
        let settled = layout == cx.n_est;
        if let Some(ev) = self.repick(cx, settled) {
            return ev;
        }
        let a = self.claim.unwrap_or(0);
        if a >= layout_u {
            // waiting for the layout to catch up with the group size
            self.proposal = None;
            return SlotEvents::default();
        }

        // 4. a nearer free slot of a settled layout
        if let Some(ev) = self.move_to_free(cx, a, settled) {
            return ev;
        }

        // 5. proposal: the best strictly improving swap with a unique holder
        self.proposal = Self::best_proposal(cx, a);
        SlotEvents::default()
    }

    /// Rule 1: both sides published the swap (each proposes the other's
    /// slot) and nobody else holds either slot: take the proposed slot.
    fn commit_swap(&mut self, cx: &SlotContext) -> Option<SlotEvents> {
        let layout_u = cx.offsets.len() as u32;
        let (Some(me), Some(a)) = (cx.published, self.claim) else {
            return None;
        };
        let (Some(pa), Some(b)) = (me.slot, me.proposal) else {
            return None;
        };
        if pa == a && b < layout_u && a < layout_u {
            let hb: Vec<&Peer> = holders(cx.peers, b).collect();
            if hb.len() == 1
                && hb[0].proposal == Some(a)
                && hb[0].layout_n == layout_u
                && holders(cx.peers, a).next().is_none()
            {
                self.claim = Some(b);
                self.proposal = None;
                return Some(SlotEvents {
                    swapped: true,
                    ..SlotEvents::default()
                });
            }
        }
        None
    }

    /// Rule 2: a neighbour (or, 2b, a remote claimant known from the
    /// tables) holds the own published slot with a smaller key: re-pick.
    fn resolve_conflict(&mut self, cx: &SlotContext) -> Option<SlotEvents> {
        let (Some(a), Some(me)) = (self.claim, cx.published) else {
            return None;
        };
        if me.slot != Some(a) {
            return None;
        }
        let lost = holders(cx.peers, a)
            .any(|q| key_cmp(q.slot_error_m, &q.p, me.slot_error_m, &me.p) == Ordering::Less);
        // 2b. the same for a claimant out of range, known from the
        // tables: its announcement is the best of slot `a` and lies
        // farther than anything this robot could have been at
        let remote = cx.occupancy.best(a).is_some_and(|e| {
            e.age_s <= cx.remote_max_age_s && {
                let reach = cx.sensing_range_m + cx.speed_bound_mps * e.age_s;
                (e.p - cx.p).norm() > reach
                    && key_cmp(e.error_m, &e.p, me.slot_error_m, &me.p) == Ordering::Less
            }
        });
        if lost || remote {
            self.claim = Some(self.pick_free(cx, cx.n_est + 1, Some(a)));
            self.proposal = None;
            return Some(SlotEvents {
                lost_conflict: true,
                ..SlotEvents::default()
            });
        }
        None
    }

    /// Rule 3: no claim, or a claim outside a settled layout: pick a free
    /// slot.
    fn repick(&mut self, cx: &SlotContext, settled: bool) -> Option<SlotEvents> {
        let layout = cx.offsets.len();
        let layout_u = layout as u32;
        let claim = match self.claim {
            None => self.pick_free(cx, cx.n_est + 1, None),
            Some(a) if settled && a >= layout_u => self.pick_free(cx, layout, Some(a)),
            _ => return None,
        };
        self.claim = Some(claim);
        self.proposal = None;
        Some(SlotEvents {
            repicked: true,
            ..SlotEvents::default()
        })
    }

    /// Rule 4: in a settled layout, move to a free slot nearer than the
    /// claim `a` by more than the hysteresis.
    fn move_to_free(&mut self, cx: &SlotContext, a: u32, settled: bool) -> Option<SlotEvents> {
        let layout = cx.offsets.len();
        let d2 = |k: usize| (cx.p - (cx.center + cx.offsets[k])).norm_squared();
        let mine = d2(a as usize);
        let best_free = (0..layout)
            .filter(|&k| k as u32 != a && !cx.occupancy.contains(k as u32))
            .filter(|&k| holders(cx.peers, k as u32).next().is_none())
            .map(|k| (k, d2(k)))
            .min_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
        if let Some((k, dk)) = best_free.filter(|_| settled) {
            if dk < mine - cx.hysteresis_m2 {
                self.claim = Some(k as u32);
                self.proposal = None;
                return Some(SlotEvents {
                    moved_to_free: true,
                    ..SlotEvents::default()
                });
            }
        }
        None
    }

    /// Rule 5: the slot of the best strictly improving swap with a unique
    /// holder of the same layout (`None` before the first publication).
    fn best_proposal(cx: &SlotContext, a: u32) -> Option<u32> {
        let layout_u = cx.offsets.len() as u32;
        let me = cx.published?;
        let sa = cx.offsets[a as usize];
        let mut best: Option<(f64, &Peer)> = None;
        for q in cx.peers {
            let Some(b) = q.slot else { continue };
            if b == a
                || b >= layout_u
                || q.layout_n != layout_u
                || holders(cx.peers, b).count() != 1
            {
                continue;
            }
            let gain = 2.0 * (me.p - q.p).dot(&(cx.offsets[b as usize] - sa));
            if gain <= cx.hysteresis_m2 {
                continue;
            }
            let better = match best {
                None => true,
                Some((g, bq)) => match gain.total_cmp(&g) {
                    Ordering::Greater => true,
                    Ordering::Less => false,
                    Ordering::Equal => key_cmp(0.0, &q.p, 0.0, &bq.p) == Ordering::Less,
                },
            };
            if better {
                best = Some((gain, q));
            }
        }
        best.and_then(|(_, q)| q.slot)
    }

    /// The free slot nearest to the robot among `0 … limit−1` (free: in no
    /// table and claimed by no neighbour, `exclude` excepted); slots outside
    /// the layout rank after those inside, by index.
    fn pick_free(&self, cx: &SlotContext, limit: usize, exclude: Option<u32>) -> u32 {
        let layout = cx.offsets.len();
        let free = (0..limit.max(1) as u32).filter(|&k| {
            Some(k) != exclude
                && !cx.occupancy.contains(k)
                && !cx.peers.iter().any(|q| q.slot == Some(k))
        });
        let mut best: Option<(bool, f64, u32)> = None;
        for k in free {
            let outside = k as usize >= layout;
            let d = if outside {
                k as f64
            } else {
                (cx.p - (cx.center + cx.offsets[k as usize])).norm_squared()
            };
            let cand = (outside, d, k);
            let better = match best {
                None => true,
                Some(b) => (cand.0, cand.1).partial_cmp(&(b.0, b.1)) == Some(Ordering::Less),
            };
            if better {
                best = Some(cand);
            }
        }
        // nothing free (all of 0..limit taken): extend the range
        best.map(|b| b.2).unwrap_or(limit as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes::{Formation, Shape};

    /// Run the slot rules alone on fixed positions, all robots hearing all
    /// (lockstep, one-step-old messages): the claims become a permutation
    /// and no pair can improve it (2-opt local optimum of CAPT's cost).
    #[test]
    fn fixed_positions_reach_a_swap_stable_bijection() {
        let n = 8;
        let f = Formation::new(Shape::Circle, Vector3::zeros(), 2.0, 0.0);
        let offsets = f.offsets(n);
        // robots near the slots but in a scrambled order
        let perm = [3usize, 6, 0, 7, 1, 4, 2, 5];
        let pos: Vec<Vector3<f64>> = perm
            .iter()
            .map(|&k| offsets[k] * 1.2 + Vector3::new(0.01 * k as f64, 0.0, 0.0))
            .collect();
        let mut choice = vec![SlotChoice::default(); n];
        let mut occ = vec![Occupancy::default(); n];
        let mut published: Vec<Option<Published>> = vec![None; n];
        let mut tables: Vec<Vec<swarm_proto::agent_to_agent::SlotAge>> = vec![vec![]; n];
        for _ in 0..300 {
            let peers_all: Vec<Option<Peer>> = published
                .iter()
                .map(|p| {
                    p.map(|p| Peer {
                        p: p.p,
                        slot: p.slot,
                        slot_error_m: p.slot_error_m,
                        proposal: p.proposal,
                        layout_n: n as u32,
                    })
                })
                .collect();
            let old_tables = tables.clone();
            for i in 0..n {
                let peers: Vec<Peer> = (0..n)
                    .filter(|&j| j != i)
                    .filter_map(|j| peers_all[j])
                    .collect();
                let own = published[i].and_then(|m| m.slot.map(|s| (s, m.p, m.slot_error_m)));
                occ[i].step(
                    0.02,
                    0.4,
                    own,
                    (0..n)
                        .filter(|&j| j != i)
                        .filter_map(|j| published[j])
                        .zip(
                            (0..n)
                                .filter(|&j| j != i && published[j].is_some())
                                .map(|j| old_tables[j].as_slice()),
                        )
                        .map(|(m, tab)| (0.02, m.slot.map(|s| (s, m.p, m.slot_error_m)), tab)),
                );
                let cx = SlotContext {
                    offsets: &offsets,
                    n_est: occ[i].count(),
                    center: Vector3::zeros(),
                    p: pos[i],
                    published: published[i],
                    peers: &peers,
                    occupancy: &occ[i],
                    hysteresis_m2: 0.01,
                    sensing_range_m: 10.0,
                    speed_bound_mps: 1.0,
                    remote_max_age_s: 0.2,
                };
                choice[i].step(&cx);
            }
            for i in 0..n {
                let err = choice[i]
                    .claim
                    .filter(|&c| (c as usize) < n)
                    .map(|c| (pos[i] - offsets[c as usize]).norm())
                    .unwrap_or(NO_SLOT_ERROR_M);
                published[i] = Some(Published {
                    p: pos[i],
                    slot: choice[i].claim,
                    slot_error_m: err,
                    proposal: choice[i].proposal,
                });
                tables[i] = occ[i].table();
            }
        }
        let mut claims: Vec<u32> = choice.iter().map(|c| c.claim.unwrap()).collect();
        let assigned = claims.clone();
        claims.sort();
        assert_eq!(claims, (0..n as u32).collect::<Vec<_>>());
        // no improving pair left
        for i in 0..n {
            for j in 0..n {
                let (a, b) = (assigned[i] as usize, assigned[j] as usize);
                let g = 2.0 * (pos[i] - pos[j]).dot(&(offsets[b] - offsets[a]));
                assert!(g <= 0.01 + 1e-12, "pair {i},{j} gain {g}");
            }
        }
        // and with robots at 1.2× their slots, the optimum is the identity of perm
        for i in 0..n {
            assert_eq!(assigned[i] as usize, perm[i]);
        }
    }
}
