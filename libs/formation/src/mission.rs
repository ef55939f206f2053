//! The formation mode of one agent: owns the pure
//! [`FormationBehaviour`](crate::FormationBehaviour) and adapts it
//! to the lockstep tick.
//!
//! * The behaviour runs at [`FORMATION_PERIOD_S`] on a grid of simulation
//!   time shared by every agent (`t = k · period`), so all robots of a
//!   lockstep run step it on the same ticks.
//! * Neighbour messages reach [`FormationMission::receive`] from the node's
//!   subscriber buffer. Freshness is judged by the message time stamp, never
//!   by arrival: a step at `t_k` uses the messages stamped within the previous
//!   period (`t_{k-1}`), so each neighbour, publishing once per period,
//!   counts once. Messages stamped `t_k` itself (from neighbours that ticked
//!   first) wait for the next step.
//! * Between steps the reference keeps the last safe acceleration, anchored
//!   at the current estimate (see `docs/formation.md`, "Reference").

use crate::{
    Formation, FormationBehaviour, FormationConfig, FormationConfigError, OwnState, Role, Shape,
};
use nalgebra::Vector3;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::operator::FormationShape;
use swarm_proto::trajectory::{FlatOutputs, Segment, Trajectory};

/// Period of the formation behaviour, s (50 Hz, as in the pure harness).
pub const FORMATION_PERIOD_S: f64 = 0.02;
/// Smooth speed ramp at both ends of a leader's path, s.
const PATH_RAMP_S: f64 = 2.0;
/// Largest number of buffered neighbour messages (oldest dropped first).
pub const INBOX_CAPACITY: usize = 1024;

/// A formation request, as carried by the operator command.
#[derive(Debug, Clone, PartialEq)]
pub struct FormationRequest {
    pub shape: FormationShape,
    pub scale_m: f64,
    pub center_m: [f64; 3],
    pub yaw_rad: f64,
    pub aspect: f64,
    /// Rounded rectangle: corner radius over `scale_m`.
    pub corner: f64,
    pub leaders: Vec<u32>,
    pub path_to_m: Option<[f64; 3]>,
    pub speed_m_s: f64,
}

pub struct FormationMission {
    id: u32,
    behaviour: FormationBehaviour,
    inbox: Vec<NeighbourState>,
    /// Index `k` of the last behaviour step (`t = k · period`).
    last_k: Option<i64>,
    last_t: f64,
    last_reference: Option<FlatOutputs>,
    dropped_inbox: u64,
    neighbours_used: usize,
}

/// Straight path of the centre from `a` to `b`: a smooth ramp (velocity
/// `V β(τ/T_r)`, `β` the quintic smoothstep) to `speed`, cruise, smooth ramp
/// down. Shorter paths shrink the ramps and skip the cruise.
pub fn cruise_path(t0: f64, a: Vector3<f64>, b: Vector3<f64>, speed: f64) -> Option<Trajectory> {
    let d = b - a;
    let len = d.norm();
    if !(len > 1e-9 && speed.is_finite() && speed > 0.0) {
        return None;
    }
    let u = d / len;
    let tr = PATH_RAMP_S.min(len / speed);
    let v = speed;
    let cruise_s = ((len - v * tr) / v).max(0.0);
    // scalar profile s(τ) per segment
    let up = vec![
        0.0,
        0.0,
        0.0,
        0.0,
        2.5 * v / tr.powi(3),
        -3.0 * v / tr.powi(4),
        v / tr.powi(5),
    ];
    let mut down: Vec<f64> = up.iter().map(|c| -c).collect();
    down[0] = 0.5 * tr * v + cruise_s * v;
    down[1] = v;
    let seg = |dur: f64, s: &[f64]| {
        let axis = |k: usize| -> Vec<f64> {
            let mut c: Vec<f64> = s.iter().map(|x| x * u[k]).collect();
            c[0] += a[k];
            c
        };
        Segment {
            duration_s: dur,
            x: axis(0),
            y: axis(1),
            z: axis(2),
            yaw: vec![0.0],
        }
    };
    let mut segments = vec![seg(tr, &up)];
    if cruise_s > 1e-9 {
        segments.push(seg(cruise_s, &[0.5 * tr * v, v]));
    }
    segments.push(seg(tr, &down));
    let traj = Trajectory { t0_s: t0, segments };
    traj.validate().ok()?;
    Some(traj)
}

impl FormationMission {
    pub fn new(id: u32, config: FormationConfig) -> Result<Self, FormationConfigError> {
        Ok(Self {
            id,
            behaviour: FormationBehaviour::new(config)?,
            inbox: Vec::new(),
            last_k: None,
            last_t: 0.0,
            last_reference: None,
            dropped_inbox: 0,
            neighbours_used: 0,
        })
    }

    pub fn config(&self) -> &FormationConfig {
        self.behaviour.config()
    }

    pub fn behaviour(&self) -> &FormationBehaviour {
        &self.behaviour
    }

    /// Messages dropped because the inbox was full.
    pub fn dropped_inbox(&self) -> u64 {
        self.dropped_inbox
    }

    /// Neighbours the last behaviour step used.
    pub fn last_neighbours_used(&self) -> usize {
        self.neighbours_used
    }

    /// Check a request without applying it: the operator command's rules
    /// ([`swarm_core::command_rules::formation`]).
    pub fn validate(req: &FormationRequest) -> Result<(), String> {
        let f = Formation::new(
            Shape::named(req.shape, req.aspect, req.corner),
            Vector3::from(req.center_m),
            req.scale_m,
            req.yaw_rad,
        );
        swarm_core::command_rules::formation(&f, req.path_to_m, req.speed_m_s)
    }

    /// Apply a formation request at time `t`. A non-empty `leaders` sets
    /// this robot's role (leader iff listed); an empty one keeps it.
    pub fn start(&mut self, t: f64, req: &FormationRequest) -> Result<(), String> {
        Self::validate(req)?;
        let center = Vector3::from(req.center_m);
        let f = Formation::new(
            Shape::named(req.shape, req.aspect, req.corner),
            center,
            req.scale_m,
            req.yaw_rad,
        );
        self.behaviour.set_formation(f).map_err(|e| e.to_string())?;
        if !req.leaders.is_empty() {
            let role = if req.leaders.contains(&self.id) {
                let path = req
                    .path_to_m
                    .and_then(|to| cruise_path(t, center, Vector3::from(to), req.speed_m_s));
                Role::Leader { path }
            } else {
                Role::Follower
            };
            self.behaviour.set_role(role);
        }
        Ok(())
    }

    /// Buffer neighbour messages (the node's subscriber drains into this).
    pub fn receive(&mut self, msgs: impl IntoIterator<Item = NeighbourState>) {
        for m in msgs {
            if self.inbox.len() >= INBOX_CAPACITY {
                self.inbox.remove(0);
                self.dropped_inbox += 1;
            }
            self.inbox.push(m);
        }
    }

    /// One control tick in formation mode at time `t` with the own estimate.
    /// Returns the reference for the SE(3) controller and, on behaviour
    /// steps, the message to publish on the own cell's key.
    pub fn tick(
        &mut self,
        t: f64,
        p: Vector3<f64>,
        v: Vector3<f64>,
    ) -> (FlatOutputs, Option<NeighbourState>) {
        let k = (t / FORMATION_PERIOD_S + 1e-6).floor() as i64;
        let mut publish = None;
        if self.last_k != Some(k) || self.last_reference.is_none() {
            let t_k = k as f64 * FORMATION_PERIOD_S;
            // freshness by stamp: the previous period's messages
            let lo = t_k - 1.5 * FORMATION_PERIOD_S;
            let hi = t_k - 0.5 * FORMATION_PERIOD_S;
            let nbs: Vec<NeighbourState> = self
                .inbox
                .iter()
                .filter(|m| m.t > lo && m.t <= hi)
                .cloned()
                .collect();
            self.inbox.retain(|m| m.t > hi);
            let dt = match self.last_k {
                Some(_) => t - self.last_t,
                None => FORMATION_PERIOD_S,
            };
            let out = self.behaviour.step(t, dt, &OwnState { p, v }, &nbs);
            self.last_k = Some(k);
            self.last_t = t;
            self.last_reference = Some(out.reference);
            self.neighbours_used = out.status.neighbours_used;
            publish = Some(out.publish);
        }
        let mut r = self
            .last_reference
            .unwrap_or_else(|| FlatOutputs::hold(p, 0.0));
        r.p = p;
        r.v = v;
        (r, publish)
    }

    /// Leave formation mode (a later formation command starts afresh on
    /// the step grid; claims are kept by the behaviour).
    pub fn stop(&mut self) {
        self.last_reference = None;
        self.inbox.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cruise_path_covers_the_distance_at_the_speed() {
        let a = Vector3::new(0.0, 0.0, 1.0);
        let b = Vector3::new(10.0, 0.0, 1.0);
        let tr = cruise_path(3.0, a, b, 1.0).expect("path");
        assert!((tr.eval(tr.t_end()).p - b).norm() < 1e-9);
        assert!((tr.eval(3.0 + 6.0).v.x - 1.0).abs() < 1e-9);
        assert!(tr.eval(tr.t_end()).v.norm() < 1e-9);
        assert!((tr.t_end() - 3.0 - 12.0).abs() < 1e-9);
        // short path: ramps shrink
        let tr = cruise_path(0.0, a, a + Vector3::new(0.0, 1.0, 0.0), 1.0).expect("path");
        assert!((tr.eval(tr.t_end()).p.y - 1.0).abs() < 1e-9);
        assert!(cruise_path(0.0, a, a, 1.0).is_none());
    }

    fn msg(t: f64, x: f64) -> NeighbourState {
        NeighbourState {
            schema: swarm_proto::SCHEMA_VERSION,
            t,
            p: [x, 0.0, 1.0],
            v: [0.0; 3],
            center_offset: [0.0; 3],
            center_velocity: [0.0; 3],
            center_acceleration: [0.0; 3],
            slot: None,
            slot_error_m: 0.0,
            proposal: None,
            layout_n: 1,
            occupied: Vec::new(),
        }
    }

    #[test]
    fn steps_on_the_grid_and_uses_the_previous_periods_messages_once() {
        let mut m = FormationMission::new(0, FormationConfig::default()).expect("config");
        let p = Vector3::new(0.0, 0.0, 1.0);
        let (_, pubd) = m.tick(0.0, p, Vector3::zeros());
        assert!(pubd.is_some());
        // between grid points: no behaviour step
        let (_, pubd) = m.tick(0.005, p, Vector3::zeros());
        assert!(pubd.is_none());
        // a neighbour's message of t = 0 and a too-new one of t = 0.02
        m.receive([msg(0.0, 1.0), msg(0.02, 1.0)]);
        let (_, pubd) = m.tick(0.02, p, Vector3::zeros());
        let sent = pubd.expect("step at 0.02");
        assert!((sent.t - 0.02).abs() < 1e-12);
        assert_eq!(m.last_neighbours_used(), 1);
        // the 0.02 message was kept for the next step
        assert_eq!(m.inbox.len(), 1);
        let _ = m.tick(0.04, p, Vector3::zeros());
        assert!(m.inbox.is_empty());
    }

    #[test]
    fn inbox_is_bounded() {
        let mut m = FormationMission::new(0, FormationConfig::default()).expect("config");
        m.receive((0..INBOX_CAPACITY + 5).map(|k| msg(k as f64, 1.0)));
        assert_eq!(m.inbox.len(), INBOX_CAPACITY);
        assert_eq!(m.dropped_inbox(), 5);
    }
}
