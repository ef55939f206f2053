//! A pure multi-robot lockstep simulation for the formation tests.
//!
//! Robots are double integrators whose acceleration follows the commanded
//! one through a first-order lag `τ` (the attitude loop of a quadrotor):
//! `a_cmd = a_ref + k_p (p_ref − p) + k_d (v_ref − v)`,
//! `ȧ = (a_cmd − a)/τ`. Each step every live robot gets the messages its
//! neighbours published the step before (encoded and decoded through the
//! project's codec), only from robots within sensing range, in a shuffled
//! order; it never gets its own.

use super::behaviour::{FormationBehaviour, OwnState, Role};
use super::config::FormationConfig;
use super::shapes::Formation;
use nalgebra::Vector3;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::keys::{CellDims, CellIndex};

pub struct SimRobot {
    pub behaviour: FormationBehaviour,
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub a: Vector3<f64>,
    pub alive: bool,
    /// What the behaviour reported in the last step.
    pub status: Option<super::behaviour::FormationStatus>,
    outbox: Option<Vec<u8>>,
}

pub struct SwarmSim {
    pub robots: Vec<SimRobot>,
    pub t: f64,
    pub dt: f64,
    pub tau_s: f64,
    pub config: FormationConfig,
    /// Smallest distance between any two live robots so far, m.
    pub min_distance: f64,
    /// Messages delivered, and robot-steps (for the per-robot rate).
    pub delivered: u64,
    pub robot_steps: u64,
    /// Steps in which the safety filter changed the command.
    pub filter_active: u64,
    /// Probability that a message is lost on its way to one receiver.
    pub loss: f64,
    /// Messages a robot would receive through its 9 planar cell
    /// subscriptions (`Keys::cell_state_around`), before the range filter.
    pub cell_received: u64,
    rng: ChaCha8Rng,
}

/// Tracking gains of the simulated robots (the SE(3) outer loop), 1/s², 1/s.
const KP: f64 = 6.0;
const KD: f64 = 4.0;

impl SwarmSim {
    pub fn new(config: FormationConfig, seed: u64) -> Self {
        Self {
            robots: Vec::new(),
            t: 0.0,
            dt: 0.02,
            tau_s: 0.05,
            config,
            min_distance: f64::INFINITY,
            delivered: 0,
            robot_steps: 0,
            filter_active: 0,
            cell_received: 0,
            loss: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    pub fn add(&mut self, p: Vector3<f64>, formation: Formation, role: Role) -> usize {
        let mut b = FormationBehaviour::new(self.config.clone()).expect("valid config");
        b.set_formation(formation).expect("valid formation");
        b.set_role(role);
        self.robots.push(SimRobot {
            behaviour: b,
            p,
            v: Vector3::zeros(),
            a: Vector3::zeros(),
            alive: true,
            status: None,
            outbox: None,
        });
        self.robots.len() - 1
    }

    /// `n` random positions in the square `[−half, half]²` at height `z`,
    /// at least `min_sep` apart, whose sensing graph is connected (a robot
    /// out of everyone's range cannot learn of the formation at all).
    pub fn random_positions(
        &mut self,
        n: usize,
        half: f64,
        z: f64,
        min_sep: f64,
    ) -> Vec<Vector3<f64>> {
        loop {
            let p = self.random_positions_once(n, half, z, min_sep);
            if connected(&p, self.config.sensing_range_m) {
                return p;
            }
        }
    }

    fn random_positions_once(
        &mut self,
        n: usize,
        half: f64,
        z: f64,
        min_sep: f64,
    ) -> Vec<Vector3<f64>> {
        let mut out: Vec<Vector3<f64>> = Vec::new();
        while out.len() < n {
            let p = Vector3::new(
                self.rng.gen_range(-half..half),
                self.rng.gen_range(-half..half),
                z,
            );
            if out.iter().all(|q| (q - p).norm() >= min_sep) {
                out.push(p);
            }
        }
        out
    }

    pub fn set_formation(&mut self, f: Formation) {
        for r in self.robots.iter_mut().filter(|r| r.alive) {
            r.behaviour.set_formation(f).expect("valid formation");
        }
    }

    pub fn kill(&mut self, i: usize) {
        self.robots[i].alive = false;
        self.robots[i].outbox = None;
    }

    pub fn alive(&self) -> Vec<usize> {
        (0..self.robots.len())
            .filter(|&i| self.robots[i].alive)
            .collect()
    }

    pub fn positions(&self) -> Vec<Vector3<f64>> {
        self.alive().into_iter().map(|i| self.robots[i].p).collect()
    }

    pub fn step(&mut self) {
        let range = self.config.sensing_range_m;
        let inbox: Vec<(usize, Vector3<f64>, Vec<u8>)> = self
            .robots
            .iter()
            .enumerate()
            .filter(|(_, r)| r.alive)
            .filter_map(|(i, r)| r.outbox.clone().map(|m| (i, r.p, m)))
            .collect();
        let t = self.t + self.dt;
        let mut active = 0;
        for i in 0..self.robots.len() {
            if !self.robots[i].alive {
                continue;
            }
            let me = self.robots[i].p;
            let mut msgs: Vec<NeighbourState> = Vec::new();
            for (j, pj, bytes) in &inbox {
                if *j == i || (pj - me).norm() > range {
                    continue;
                }
                if self.loss > 0.0 && self.rng.gen_bool(self.loss.min(1.0)) {
                    continue;
                }
                msgs.push(swarm_proto::decode(bytes).expect("own codec"));
            }
            let cell = |p: &Vector3<f64>| CellIndex::of([p.x, p.y, p.z], range);
            if let Some(mine) = cell(&me) {
                let around: Vec<CellIndex> = mine.around(CellDims::Planar).collect();
                self.cell_received += inbox
                    .iter()
                    .filter(|(j, pj, _)| *j != i && cell(pj).is_some_and(|c| around.contains(&c)))
                    .count() as u64;
            }
            msgs.shuffle(&mut self.rng);
            self.delivered += msgs.len() as u64;
            self.robot_steps += 1;
            let r = &mut self.robots[i];
            let own = OwnState { p: r.p, v: r.v };
            let out = r.behaviour.step(t, self.dt, &own, &msgs);
            if out.status.filter != super::safety::FilterStatus::Passed {
                active += 1;
            }
            let f = out.reference;
            let a_cmd = f.a + KP * (f.p - r.p) + KD * (f.v - r.v);
            let alpha = 1.0 - (-self.dt / self.tau_s).exp();
            r.a += alpha * (a_cmd - r.a);
            r.p += r.v * self.dt + 0.5 * r.a * self.dt * self.dt;
            r.v += r.a * self.dt;
            r.status = Some(out.status);
            r.outbox = Some(swarm_proto::encode(&out.publish).expect("encodable"));
        }
        self.filter_active += active;
        self.t = t;
        let p = self.positions();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                self.min_distance = self.min_distance.min((p[i] - p[j]).norm());
            }
        }
    }

    /// Step until `pred` holds (checked every step) or `timeout_s` passes;
    /// returns the time it took.
    pub fn run_until(
        &mut self,
        timeout_s: f64,
        mut pred: impl FnMut(&SwarmSim) -> bool,
    ) -> Option<f64> {
        let t0 = self.t;
        while self.t - t0 < timeout_s - 1e-9 {
            self.step();
            if pred(self) {
                return Some(self.t - t0);
            }
        }
        None
    }

    pub fn run_for(&mut self, s: f64) {
        let steps = (s / self.dt).round() as usize;
        for _ in 0..steps {
            self.step();
        }
    }
}

/// Whether the graph "within `range`" over `p` is connected.
pub fn connected(p: &[Vector3<f64>], range: f64) -> bool {
    if p.is_empty() {
        return true;
    }
    let mut seen = vec![false; p.len()];
    let mut stack = vec![0];
    seen[0] = true;
    while let Some(i) = stack.pop() {
        for j in 0..p.len() {
            if !seen[j] && (p[i] - p[j]).norm() <= range {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    seen.iter().all(|&s| s)
}

/// Convergence measure of a set of positions against the slots of `f` (the
/// true formation, centred where the leader's reference is).
pub fn shape_fit(f: &Formation, p: &[Vector3<f64>]) -> super::shapes::Fit {
    f.fit(p)
}

/// The criterion: every robot within 5 cm of a distinct slot and
/// spacing even within 5 %.
pub fn converged(f: &Formation, p: &[Vector3<f64>]) -> bool {
    f.fit(p).converged()
}
