//! [`FormationBehaviour`]: the whole formation law of one robot as a pure
//! `step(t, dt, own, neighbours) -> (reference, message)`.
//!
//! Per step, on the robot's own estimate and the **unordered set** of
//! neighbour messages (sorted canonically on entry, so any permutation gives
//! bit-identical output):
//!
//! 1. drop invalid (NaN, out-of-range), stale, own and out-of-range messages;
//! 2. centre estimate ([`super::consensus`]): leaders take the reference,
//!    followers run consensus on the neighbours' estimates;
//! 3. group size and layout ([`super::group_size`]);
//! 4. slot claim ([`super::assignment`]);
//! 5. formation law ([`FormationController`]); a follower hearing nobody, and
//!    every robot while its layout disagrees with its group count, holds;
//! 6. safety filter ([`super::safety`]) on the relative states;
//! 7. the reference for the SE(3) controller and the message to publish.
//!
//! **Reference.** The output is an acceleration-level reference anchored at
//! the own estimate: `p = p̂, v = v̂, a = u_safe`, jerk and snap 0, yaw the
//! formation's. The SE(3) controller's position and velocity errors are then
//! zero and it realises `u_safe` as feed-forward; the formation law is the
//! outer position loop, closed here at the behaviour's rate. Velocities are
//! bounded by `|ĉ̇| + v_max` (approached exponentially), accelerations by
//! `a_max` per axis.

use super::assignment::{Peer, Published, SlotChoice, SlotContext, SlotEvents, NO_SLOT_ERROR_M};
use super::config::{FormationConfig, FormationConfigError};
use super::consensus::CenterEstimate;
use super::group_size::{Layout, Occupancy};
use super::safety::{FilterStatus, Relative, SafetyFilter};
use super::shapes::{Formation, Shape, ShapeError};
use nalgebra::Vector3;
use std::cmp::Ordering;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::trajectory::{FlatOutputs, Trajectory};
use swarm_proto::SCHEMA_VERSION;

/// The robot's own estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OwnState {
    /// Position, world, m.
    pub p: Vector3<f64>,
    /// Velocity, world, m/s.
    pub v: Vector3<f64>,
}

/// Leaders carry the formation's absolute reference; followers do not.
#[derive(Debug, Clone, PartialEq, Default)]
pub enum Role {
    #[default]
    Follower,
    /// The centre follows `path` (evaluated at `t`), or sits at the
    /// formation's `center_m` when `path` is `None`.
    Leader { path: Option<Trajectory> },
}

/// What the behaviour did this step (diagnostics; not part of the law).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationStatus {
    pub slot: Option<u32>,
    pub layout_n: usize,
    /// Group-size estimate `n̂`.
    pub group_estimate: usize,
    /// Target position (centre estimate + slot offset), m.
    pub target: Option<Vector3<f64>>,
    /// Centre estimate, m.
    pub center: Vector3<f64>,
    pub neighbours_used: usize,
    pub neighbours_dropped: usize,
    pub filter: FilterStatus,
    pub events: SlotEvents,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FormationOutput {
    /// Reference for the SE(3) controller.
    pub reference: FlatOutputs,
    /// Message to publish on the own cell's key.
    pub publish: NeighbourState,
    pub status: FormationStatus,
}

/// The formation law proper: velocity-saturated PD towards the slot, plus
/// the neighbour-separation term of leader–follower networks
/// (`S_ij = X_j − X_i` regulated to `σ_j − σ_i`):
///
/// `v_cmd = ĉ̇ + sat_{v_max}( k_p (ĉ + σ_i − p) + k_sep · mean_j[(p_j − p) − (σ_j − σ_i)] )`,
/// `u_des = sat_{a_max}( k_v (v_cmd − v) )`.
///
/// With agreed centre estimates the error `e_i = ĉ + σ_i − p_i` obeys
/// `ė_i = −k_p e_i − k_sep mean_j (e_i − e_j)` away from saturation: a
/// Laplacian-damped stable system, function only of relative vectors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FormationController {
    pub k_p: f64,
    pub k_sep: f64,
    pub k_v: f64,
    pub v_max: f64,
    pub a_max: f64,
}

fn sat(x: Vector3<f64>, limit: f64) -> Vector3<f64> {
    let n = x.norm();
    if n > limit && n > 0.0 {
        x * (limit / n)
    } else {
        x
    }
}

impl FormationController {
    /// `target`: `ĉ + σ_i` (None: hold with the centre's velocity);
    /// `separation`: `mean_j[(p_j − p) − (σ_j − σ_i)]` (zero if none).
    pub fn desired_acceleration(
        &self,
        own: &OwnState,
        target: Option<Vector3<f64>>,
        center_velocity: Vector3<f64>,
        separation: Vector3<f64>,
    ) -> Vector3<f64> {
        let pull = match target {
            Some(x) => self.k_p * (x - own.p) + self.k_sep * separation,
            None => Vector3::zeros(),
        };
        let v_cmd = center_velocity + sat(pull, self.v_max);
        sat(self.k_v * (v_cmd - own.v), self.a_max)
    }
}

/// A validated neighbour, in this robot's terms.
#[derive(Debug, Clone)]
struct Nb {
    /// Published position and position extrapolated to now, m.
    p_pub: Vector3<f64>,
    p_now: Vector3<f64>,
    v: Vector3<f64>,
    center_now: Vector3<f64>,
    center_v: Vector3<f64>,
    center_a: Vector3<f64>,
    age_s: f64,
    msg: NeighbourState,
}

/// The centre estimate of one step (step 2).
#[derive(Debug, Clone, Copy)]
struct Centre {
    /// Estimated formation centre `ĉ`, m.
    c_hat: Vector3<f64>,
    /// Its velocity `ĉ̇`, m/s.
    c_vel: Vector3<f64>,
    /// Its acceleration, the feed-forward, m/s².
    a_ff: Vector3<f64>,
}

/// The slot claim of one step (step 4).
#[derive(Debug, Clone, Copy)]
struct Claim {
    events: SlotEvents,
    /// The claim, if it lies in the current layout.
    slot: Option<u32>,
    /// `ĉ + σ_slot`, m.
    target: Option<Vector3<f64>>,
    /// Distance to `target`, m (`NO_SLOT_ERROR_M` without a slot).
    error_m: f64,
}

fn v3(a: [f64; 3]) -> Vector3<f64> {
    Vector3::new(a[0], a[1], a[2])
}

fn arr(v: Vector3<f64>) -> [f64; 3] {
    [v.x, v.y, v.z]
}

/// Total order on neighbour messages, used to make the input an unordered set.
fn msg_cmp(a: &NeighbourState, b: &NeighbourState) -> Ordering {
    let fl = |x: &NeighbourState| {
        let mut v = Vec::with_capacity(16);
        v.extend_from_slice(&x.p);
        v.extend_from_slice(&x.v);
        v.push(x.t);
        v.extend_from_slice(&x.center_offset);
        v.extend_from_slice(&x.center_velocity);
        v.push(x.slot_error_m);
        v
    };
    let (fa, fb) = (fl(a), fl(b));
    for (x, y) in fa.iter().zip(&fb) {
        match x.total_cmp(y) {
            Ordering::Equal => continue,
            o => return o,
        }
    }
    (a.slot, a.proposal, a.layout_n, a.occupied.len())
        .cmp(&(b.slot, b.proposal, b.layout_n, b.occupied.len()))
        .then_with(|| {
            for (x, y) in a.occupied.iter().zip(&b.occupied) {
                let o = x.slot.cmp(&y.slot).then(x.age_s.total_cmp(&y.age_s));
                if o != Ordering::Equal {
                    return o;
                }
            }
            Ordering::Equal
        })
}

/// One robot's formation behaviour.
#[derive(Debug, Clone)]
pub struct FormationBehaviour {
    config: FormationConfig,
    formation: Formation,
    role: Role,
    center: CenterEstimate,
    occupancy: Occupancy,
    layout: Layout,
    offsets: Vec<Vector3<f64>>,
    slots: SlotChoice,
    controller: FormationController,
    safety: SafetyFilter,
    published: Option<NeighbourState>,
    last_p: Vector3<f64>,
}

impl FormationBehaviour {
    /// A follower holding a unit circle at the origin until
    /// [`set_formation`](Self::set_formation) is called.
    pub fn new(config: FormationConfig) -> Result<Self, FormationConfigError> {
        config.validate()?;
        let formation = Formation::new(Shape::Circle, Vector3::zeros(), 1.0, 0.0);
        let layout = Layout::default();
        Ok(Self {
            controller: FormationController {
                k_p: config.k_p_per_s,
                k_sep: config.k_sep_per_s,
                k_v: config.k_v_per_s,
                v_max: config.v_max_mps,
                a_max: config.a_max_mps2,
            },
            safety: SafetyFilter {
                safe_distance_m: config.safe_distance_m(),
                a_max: config.a_max_mps2,
                kappa: config.cbf_kappa_per_s,
            },
            offsets: formation.offsets(layout.n()),
            config,
            formation,
            role: Role::Follower,
            center: CenterEstimate::default(),
            occupancy: Occupancy::default(),
            layout,
            slots: SlotChoice::default(),
            published: None,
            last_p: Vector3::zeros(),
        })
    }

    pub fn config(&self) -> &FormationConfig {
        &self.config
    }

    pub fn formation(&self) -> &Formation {
        &self.formation
    }

    /// Change shape, scale, yaw (and, for leaders, the centre). Claims are
    /// kept; the swap rules re-sort them for the new shape.
    pub fn set_formation(&mut self, f: Formation) -> Result<(), ShapeError> {
        f.validate()?;
        self.formation = f;
        self.offsets = f.offsets(self.layout.n());
        Ok(())
    }

    pub fn role(&self) -> &Role {
        &self.role
    }

    pub fn set_role(&mut self, role: Role) {
        self.role = role;
    }

    /// The current claim (slot index in a layout of `layout_n()` slots).
    pub fn slot(&self) -> Option<u32> {
        self.slots.claim
    }

    pub fn layout_n(&self) -> usize {
        self.layout.n()
    }

    /// The group-size estimate `n̂` (claimed slots in the table).
    pub fn group_estimate(&self) -> usize {
        self.occupancy.count()
    }

    /// One step at time `t` (s) after `dt` (s). Never panics: a non-finite
    /// own state holds the last good position; invalid neighbours are dropped.
    pub fn step(
        &mut self,
        t: f64,
        dt: f64,
        own: &OwnState,
        neighbours: &[NeighbourState],
    ) -> FormationOutput {
        let dt = if dt.is_finite() && dt > 0.0 { dt } else { 0.0 };
        let own = self.sanitised_own(t, own);

        // 1. neighbours: valid, fresh, not own, within range; canonical order
        let (nbs, dropped) = self.usable_neighbours(t, &own, neighbours);

        // 2. centre estimate
        let centre = self.estimate_center(t, dt, &own, &nbs);

        // 3. group size and layout
        let n_est = self.update_group(dt, &nbs);
        let layout_n = self.layout.n();

        // 4. slot claim
        let claim = self.claim_slot(&own, &centre, n_est, layout_n, &nbs);

        // 5. formation law. A follower that hears nobody has no relative
        // information and hovers; while the layout disagrees with the group
        // count (robots joining, leaving, re-picking) everyone holds, so the
        // group does not scatter towards the slots of a wrong layout.
        let isolated = nbs.is_empty() && matches!(self.role, Role::Follower);
        let settled = layout_n == n_est;
        let target = claim.target.filter(|_| !isolated && settled);
        let separation = self.separation(claim.slot, layout_n, &own, &nbs);
        let u_des = self
            .controller
            .desired_acceleration(&own, target, centre.c_vel, separation)
            + centre.a_ff;

        // 6. safety filter on relative states
        let rel: Vec<Relative> = nbs
            .iter()
            .map(|n| Relative {
                dp: own.p - n.p_now,
                dv: own.v - n.v,
            })
            .collect();
        let (u, filter) = self.safety.filter(u_des, &rel);

        // 7. outputs
        let reference = FlatOutputs {
            p: own.p,
            v: own.v,
            a: u,
            yaw: self.formation.yaw_rad,
            ..Default::default()
        };
        let publish = self.message(t, &own, &centre, claim.error_m, layout_n);
        self.published = Some(publish.clone());
        FormationOutput {
            reference,
            publish,
            status: FormationStatus {
                slot: claim.slot,
                layout_n,
                group_estimate: n_est,
                target,
                center: centre.c_hat,
                neighbours_used: nbs.len(),
                neighbours_dropped: dropped,
                filter,
                events: claim.events,
            },
        }
    }

    /// The own state if finite (remembering its position), else a hover at
    /// the last good position.
    fn sanitised_own(&mut self, t: f64, own: &OwnState) -> OwnState {
        let own_ok = own.p.iter().chain(own.v.iter()).all(|x| x.is_finite()) && t.is_finite();
        if own_ok {
            self.last_p = own.p;
            *own
        } else {
            OwnState {
                p: self.last_p,
                v: Vector3::zeros(),
            }
        }
    }

    /// Step 1: the valid, fresh, foreign, in-range neighbours, extrapolated
    /// to `t` and sorted canonically, and the number dropped.
    fn usable_neighbours(
        &self,
        t: f64,
        own: &OwnState,
        neighbours: &[NeighbourState],
    ) -> (Vec<Nb>, usize) {
        let cfg = &self.config;
        let mut nbs: Vec<Nb> = Vec::with_capacity(neighbours.len());
        let mut dropped = 0;
        for m in neighbours {
            let age = t - m.t;
            let ok = m.validate().is_ok()
                && m.schema == SCHEMA_VERSION
                && age.is_finite()
                && age.abs() <= cfg.neighbour_timeout_s
                && self.published.as_ref() != Some(m);
            if !ok {
                dropped += 1;
                continue;
            }
            let age = age.max(0.0);
            let p_pub = v3(m.p);
            let v = v3(m.v);
            let p_now = p_pub + v * age;
            let d = (p_now - own.p).norm();
            if !(d <= cfg.sensing_range_m && d > 0.0) {
                dropped += 1;
                continue;
            }
            let cv = v3(m.center_velocity);
            let ca = v3(m.center_acceleration);
            nbs.push(Nb {
                p_pub,
                p_now,
                v,
                center_now: p_pub + v3(m.center_offset) + cv * age + 0.5 * ca * age * age,
                center_v: cv + ca * age,
                center_a: ca,
                age_s: age,
                msg: m.clone(),
            });
        }
        nbs.sort_by(|a, b| msg_cmp(&a.msg, &b.msg));
        (nbs, dropped)
    }

    /// Step 2: leaders take the reference, followers run consensus; falls
    /// back to the own position at rest before the first estimate.
    fn estimate_center(&mut self, t: f64, dt: f64, own: &OwnState, nbs: &[Nb]) -> Centre {
        let cfg = &self.config;
        match &self.role {
            Role::Leader { path } => {
                let (c, v, a) = match path {
                    Some(tr) => {
                        let f = tr.eval(t);
                        (f.p, f.v, f.a)
                    }
                    None => (self.formation.center_m, Vector3::zeros(), Vector3::zeros()),
                };
                self.center.set(c, v, a);
            }
            Role::Follower => {
                let est: Vec<_> = nbs
                    .iter()
                    .map(|n| (n.center_now, n.center_v, n.center_a))
                    .collect();
                self.center
                    .follow(dt, cfg.k_center_per_s, cfg.k_center_vel_per_s, own.p, &est);
            }
        }
        let (c_hat, c_vel) = self.center.get().unwrap_or((own.p, Vector3::zeros()));
        let a_ff = self.center.acceleration();
        Centre { c_hat, c_vel, a_ff }
    }

    /// Step 3: the occupancy table and the layout; returns the group-size
    /// estimate `n̂`.
    fn update_group(&mut self, dt: f64, nbs: &[Nb]) -> usize {
        let cfg = &self.config;
        let own_claim = self.published.as_ref().and_then(|m| {
            let c = m.slot.filter(|_| m.slot == self.slots.claim)?;
            Some((c, v3(m.p), m.slot_error_m))
        });
        self.occupancy.step(
            dt,
            cfg.occupancy_expiry_s,
            own_claim,
            nbs.iter().map(|n| {
                let claim = n.msg.slot.map(|c| (c, n.p_pub, n.msg.slot_error_m));
                (n.age_s, claim, n.msg.occupied.as_slice())
            }),
        );
        let n_est = self.occupancy.count();
        if self.layout.step(dt, cfg.layout_hold_s, n_est) {
            self.offsets = self.formation.offsets(self.layout.n());
        }
        n_est
    }

    /// Step 4: run the slot-claim rules and enter the own claim in the
    /// occupancy table.
    fn claim_slot(
        &mut self,
        own: &OwnState,
        centre: &Centre,
        n_est: usize,
        layout_n: usize,
        nbs: &[Nb],
    ) -> Claim {
        let cfg = &self.config;
        let c_hat = centre.c_hat;
        let peers: Vec<Peer> = nbs
            .iter()
            .map(|n| Peer {
                p: n.p_pub,
                slot: n.msg.slot,
                slot_error_m: n.msg.slot_error_m,
                proposal: n.msg.proposal,
                layout_n: n.msg.layout_n,
            })
            .collect();
        let published = self.published.as_ref().map(|m| Published {
            p: v3(m.p),
            slot: m.slot,
            slot_error_m: m.slot_error_m,
            proposal: m.proposal,
        });
        let events = self.slots.step(&SlotContext {
            offsets: &self.offsets,
            n_est,
            center: c_hat,
            p: own.p,
            published,
            peers: &peers,
            occupancy: &self.occupancy,
            hysteresis_m2: cfg.swap_hysteresis_m2,
            sensing_range_m: cfg.sensing_range_m,
            speed_bound_mps: cfg.v_max_mps + centre.c_vel.norm(),
            remote_max_age_s: 0.5 * cfg.occupancy_expiry_s,
        });
        let slot = self.slots.claim.filter(|&c| (c as usize) < layout_n);
        let slot_target = slot.map(|c| c_hat + self.offsets[c as usize]);
        let slot_error_m = slot_target
            .map(|x| (x - own.p).norm())
            .unwrap_or(NO_SLOT_ERROR_M);
        if let Some(c) = self.slots.claim {
            self.occupancy.step(
                0.0,
                cfg.occupancy_expiry_s,
                Some((c, own.p, slot_error_m)),
                std::iter::empty(),
            );
        }
        Claim {
            events,
            slot,
            target: slot_target,
            error_m: slot_error_m,
        }
    }

    /// Step 5: the mean offset error to the neighbours holding other slots
    /// of the same layout (zero without a slot or such neighbours).
    fn separation(
        &self,
        slot: Option<u32>,
        layout_n: usize,
        own: &OwnState,
        nbs: &[Nb],
    ) -> Vector3<f64> {
        match slot {
            Some(c) => {
                let sc = self.offsets[c as usize];
                let terms: Vec<Vector3<f64>> = nbs
                    .iter()
                    .filter(|n| n.msg.layout_n as usize == layout_n)
                    .filter_map(|n| {
                        let cj = n.msg.slot.filter(|&s| s != c && (s as usize) < layout_n)?;
                        Some((n.p_now - own.p) - (self.offsets[cj as usize] - sc))
                    })
                    .collect();
                if terms.is_empty() {
                    Vector3::zeros()
                } else {
                    terms.iter().sum::<Vector3<f64>>() / terms.len() as f64
                }
            }
            None => Vector3::zeros(),
        }
    }

    /// Step 7: the message to publish.
    fn message(
        &self,
        t: f64,
        own: &OwnState,
        centre: &Centre,
        slot_error_m: f64,
        layout_n: usize,
    ) -> NeighbourState {
        NeighbourState {
            schema: SCHEMA_VERSION,
            t,
            p: arr(own.p),
            v: arr(own.v),
            center_offset: arr(centre.c_hat - own.p),
            center_velocity: arr(centre.c_vel),
            center_acceleration: arr(centre.a_ff),
            slot: self.slots.claim,
            slot_error_m,
            proposal: self.slots.proposal,
            layout_n: layout_n as u32,
            occupied: self.occupancy.table(),
        }
    }
}
