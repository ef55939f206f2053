//! The multirotor world: every vehicle of a run, the ground, world boxes and
//! vehicle–vehicle contacts, advanced together in fixed physics steps
//! (a "world bundle" in the manner of rapier's `PhysicsPipeline`: the caller
//! owns it, sets commands, calls [`World::step`], reads states and events).
//!
//! # Contact model (detection, not response)
//! * **Ground** — the plane z = 0 holds the **centre of mass** (not the
//!   lowest point of the body box: vehicles start at `p.z = 0` in the
//!   scenarios, and the controller's altitude is the CoM's). When a step
//!   ends with `p.z < 0` the vehicle touches down: `p.z = 0`, `v = ω = 0`,
//!   roll and pitch levelled (yaw kept), and it *rests*: while the net
//!   vertical force of rotors + gravity is ≤ 0 (rotors below hover), the
//!   rigid body is not integrated (only the motor lag is), the ground
//!   reaction [`Body::ground_force`] balances the rest of the force and the
//!   acceleration is zero. When the rotors lift it (net vertical force > 0)
//!   it lifts off and is integrated again. Touchdown speed is the
//!   downward speed at the end of the crossing step (error ≤ G·dt).
//!   A touchdown faster than [`WorldOptions::crash_speed_m_s`]
//!   (`SimConfig::crash_speed_m_s`) is a [`Event::Crash`]; faster than
//!   [`WorldOptions::hard_landing_speed_m_s`] (half the crash speed by
//!   default) a [`Event::HardLanding`]; otherwise [`Event::Landed`] (only
//!   after the vehicle had risen ≥ [`LANDED_EVENT_MIN_HEIGHT_M`], so that a
//!   vehicle hopping on its skids does not flood the events). A crashed
//!   vehicle is disarmed (rotor command 0) if [`WorldOptions::disarm_on_crash`].
//! * **Vehicle–vehicle** — spheres of `collision_radius_m` around the CoM.
//!   A [`Event::VehicleContact`] is reported when two spheres *start*
//!   touching (not at every step while they stay in contact). Pairs are
//!   found by sort-and-sweep on x with the cut-off
//!   `max(2 r_max, running minimum separation)`, which also keeps the
//!   running minimum centre distance over the run exact.
//! * **World boxes** — each [`WorldBox`] (axis-aligned) against the vehicle
//!   as an oriented box (`body_box_m`, centred on the CoM, body axes), by
//!   the separating-axis test (15 axes, Gottschalk et al. 1996; Ericson,
//!   *Real-Time Collision Detection* §4.4). [`Event::ObstacleContact`] when
//!   a vehicle starts touching a box.
//!
//! No contact forces are applied between vehicles or against boxes: the
//! events are for the run's statistics.

use crate::multirotor::{Disturbance, ModelOptions, Multirotor, MultirotorState};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use swarm_core::scenario::{SimConfig, VehicleEntry, WorldBox, WorldConfig};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;

/// A gentle touchdown is reported only after the vehicle rose this high, m.
pub const LANDED_EVENT_MIN_HEIGHT_M: f64 = 0.01;

/// A resting vehicle lifts off when rotors + gravity accelerate it upwards
/// by more than this, m/s² (a tolerance so that exactly-hover thrust rests).
pub const LIFTOFF_ACCEL_M_S2: f64 = 1e-9;

/// Something that happened during a step (mapped by [`crate::plant`] onto
/// `swarm_proto::plant::EventKind`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    /// Two collision spheres started touching; `distance_m` is the centre distance.
    VehicleContact { a: u32, b: u32, distance_m: f64 },
    /// Vehicle `id` started touching world box number `obstacle`.
    ObstacleContact { id: u32, obstacle: usize },
    /// Touchdown faster than the crash speed.
    Crash { id: u32, speed_m_s: f64 },
    /// Touchdown faster than the hard-landing speed (but not a crash).
    HardLanding { id: u32, speed_m_s: f64 },
    /// Gentle touchdown: the vehicle now rests on the ground.
    Landed { id: u32, speed_m_s: f64 },
    /// A resting vehicle's rotors lifted it off the ground.
    Liftoff { id: u32 },
}

/// Errors of the world's add/remove/command API.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorldError {
    #[error("vehicle id {0} is already in the world")]
    DuplicateId(u32),
    #[error("no vehicle with id {0}")]
    UnknownId(u32),
    #[error("invalid vehicle for id {id}: {message}")]
    InvalidVehicle { id: u32, message: String },
    #[error("vehicle {0}: initial state must be finite")]
    NonFiniteState(u32),
}

/// World-wide settings (from [`SimConfig`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldOptions {
    pub model: ModelOptions,
    /// Touchdown speed above which a landing is a crash, m/s.
    pub crash_speed_m_s: f64,
    /// Touchdown speed above which a landing is hard, m/s.
    pub hard_landing_speed_m_s: f64,
    /// A crashed vehicle ignores its commands (rotors stop).
    pub disarm_on_crash: bool,
}

impl WorldOptions {
    pub fn from_sim(sim: &SimConfig) -> Self {
        Self {
            model: ModelOptions {
                aero: sim.aero,
                motor_lag: sim.motor_lag,
            },
            crash_speed_m_s: sim.crash_speed_m_s,
            hard_landing_speed_m_s: 0.5 * sim.crash_speed_m_s,
            disarm_on_crash: true,
        }
    }
}

impl Default for WorldOptions {
    fn default() -> Self {
        Self::from_sim(&SimConfig::default())
    }
}

/// One vehicle in the world.
#[derive(Debug, Clone)]
pub struct Body {
    pub id: u32,
    pub model: Multirotor,
    pub state: MultirotorState,
    /// Commanded rotor speeds, rad/s, held until changed.
    pub cmd: [f64; 4],
    /// External world-frame force and wind (held).
    pub disturbance: Disturbance,
    /// Resting on the ground.
    pub landed: bool,
    /// Touched down faster than the crash speed at some point.
    pub crashed: bool,
    /// World linear acceleration at the end of the last step, m/s²
    /// (zero while resting; the IMU's `a`).
    pub accel: Vector3<f64>,
    /// Ground reaction of the last step, world frame, N (zero when airborne).
    pub ground_force: Vector3<f64>,
    /// Highest CoM altitude since the last touchdown, m.
    peak_z: f64,
    /// World boxes currently touched.
    touching_boxes: Vec<usize>,
    /// Bounding-sphere radius of the body box, m.
    box_radius: f64,
}

fn level(q: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), so3::yaw_of(q))
}

impl Body {
    fn new(
        id: u32,
        params: MultirotorParams,
        opts: ModelOptions,
        mut state: MultirotorState,
    ) -> Self {
        let landed = state.p.z <= 0.0;
        if landed {
            state.p.z = 0.0;
            state.v = Vector3::zeros();
            state.w = Vector3::zeros();
            state.q = level(&state.q);
        }
        let box_radius = 0.5 * Vector3::from(params.body_box_m).norm();
        let model = Multirotor::new(params, opts);
        let accel = if landed {
            Vector3::zeros()
        } else {
            model.acceleration(&state)
        };
        Self {
            id,
            model,
            state,
            cmd: [0.0; 4],
            disturbance: Disturbance::default(),
            landed,
            crashed: false,
            accel,
            ground_force: Vector3::zeros(),
            peak_z: state.p.z,
            touching_boxes: Vec::new(),
            box_radius,
        }
    }

    fn advance(&mut self, dt: f64, opts: &WorldOptions, events: &mut Vec<Event>) {
        let cmd = if self.crashed && opts.disarm_on_crash {
            [0.0; 4]
        } else {
            self.cmd
        };
        let m = &self.model;
        let mass = m.params().mass_kg;
        if self.landed {
            let a_free = m.acceleration_with(&self.state, &self.disturbance);
            if a_free.z <= LIFTOFF_ACCEL_M_S2 {
                self.state.rotor_speeds = m.rotor_speeds_after(&self.state.rotor_speeds, &cmd, dt);
                // Reaction (normal + friction) balancing rotors and gravity
                // at the end of the step; the ground only pushes.
                let a_end = m.acceleration_with(&self.state, &self.disturbance);
                self.ground_force = -a_end * mass;
                self.ground_force.z = self.ground_force.z.max(0.0);
                self.accel = Vector3::zeros();
                return;
            }
            self.landed = false;
            self.peak_z = 0.0;
            events.push(Event::Liftoff { id: self.id });
        }
        m.step_with(&mut self.state, &cmd, &self.disturbance, dt);
        self.ground_force = Vector3::zeros();
        if self.state.p.z < 0.0 {
            let speed = (-self.state.v.z).max(0.0);
            // The ground stops the vehicle within this step: the mean
            // acceleration of the step is the velocity change over it (the
            // impulse an integrating IMU measures at touchdown).
            let v_before = self.state.v;
            self.state.p.z = 0.0;
            self.state.v = Vector3::zeros();
            self.state.w = Vector3::zeros();
            self.state.q = level(&self.state.q);
            self.landed = true;
            self.accel = -v_before / dt;
            let id = self.id;
            if speed > opts.crash_speed_m_s {
                self.crashed = true;
                events.push(Event::Crash {
                    id,
                    speed_m_s: speed,
                });
            } else if speed > opts.hard_landing_speed_m_s {
                events.push(Event::HardLanding {
                    id,
                    speed_m_s: speed,
                });
            } else if self.peak_z >= LANDED_EVENT_MIN_HEIGHT_M {
                events.push(Event::Landed {
                    id,
                    speed_m_s: speed,
                });
            }
            self.peak_z = 0.0;
        } else {
            self.peak_z = self.peak_z.max(self.state.p.z);
            self.accel = m.acceleration_with(&self.state, &self.disturbance);
        }
    }
}

/// The initial state of a scenario vehicle: on the ground (`p.z = 0`) at
/// rest, level, rotors stopped; above it at rest with the entry's attitude
/// (`q_wxyz` / `rpy_rad` / `yaw`) and body rates `w_rad_s`, rotors at hover
/// speed ([`VehicleEntry::starts_airborne`]), so [`World::add`] does not
/// put it on the ground.
pub fn initial_state(entry: &VehicleEntry, params: &MultirotorParams) -> MultirotorState {
    let p = Vector3::from(entry.p);
    if !entry.starts_airborne() {
        return MultirotorState::at_rest(p, entry.yaw);
    }
    let mut s = MultirotorState::hovering(params, p, entry.yaw);
    if let Some(q) = so3::quat_from_wxyz(entry.initial_q_wxyz()) {
        s.q = q;
    }
    s.w = Vector3::from(entry.w_rad_s);
    s
}

/// Running statistics of the world.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldStats {
    pub vehicle_contacts: u64,
    pub obstacle_contacts: u64,
    pub crashes: u64,
    pub hard_landings: u64,
    /// Smallest centre distance of any two vehicles seen after any step, m
    /// (`None` with fewer than two vehicles so far).
    pub min_separation_m: Option<f64>,
}

#[derive(Debug, Clone, Copy)]
struct SweepItem {
    x: f64,
    p: Vector3<f64>,
    r: f64,
    id: u32,
}

/// All vehicles, the ground and the world boxes.
#[derive(Debug, Clone)]
pub struct World {
    opts: WorldOptions,
    boxes: Vec<WorldBox>,
    /// Sorted by id.
    bodies: Vec<Body>,
    steps: u64,
    stats: WorldStats,
    /// Vehicle pairs (a < b) whose spheres touched after the last step, sorted.
    touching: Vec<(u32, u32)>,
    scratch_pairs: Vec<(u32, u32)>,
    scratch_boxes: Vec<usize>,
    sweep: Vec<SweepItem>,
    max_radius: f64,
}

impl World {
    pub fn new(opts: WorldOptions, world: &WorldConfig) -> Self {
        Self {
            opts,
            boxes: world.boxes.clone(),
            bodies: Vec::new(),
            steps: 0,
            stats: WorldStats::default(),
            touching: Vec::new(),
            scratch_pairs: Vec::new(),
            scratch_boxes: Vec::new(),
            sweep: Vec::new(),
            max_radius: 0.0,
        }
    }

    /// A world from the scenario's `[sim]` and `[world]` tables.
    pub fn from_config(sim: &SimConfig, world: &WorldConfig) -> Self {
        Self::new(WorldOptions::from_sim(sim), world)
    }

    /// Number of steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    pub fn stats(&self) -> &WorldStats {
        &self.stats
    }

    fn index(&self, id: u32) -> Result<usize, usize> {
        self.bodies.binary_search_by_key(&id, |b| b.id)
    }

    /// Add a vehicle. A state at or below z = 0 starts resting on the ground.
    pub fn add(
        &mut self,
        id: u32,
        params: MultirotorParams,
        state: MultirotorState,
    ) -> Result<(), WorldError> {
        let at = match self.index(id) {
            Ok(_) => return Err(WorldError::DuplicateId(id)),
            Err(at) => at,
        };
        params.validate().map_err(|e| WorldError::InvalidVehicle {
            id,
            message: e.to_string(),
        })?;
        if !state.is_finite() {
            return Err(WorldError::NonFiniteState(id));
        }
        self.max_radius = self.max_radius.max(params.collision_radius_m);
        self.bodies
            .insert(at, Body::new(id, params, self.opts.model, state));
        Ok(())
    }

    /// Remove a vehicle, returning it.
    pub fn remove(&mut self, id: u32) -> Result<Body, WorldError> {
        let i = self.index(id).map_err(|_| WorldError::UnknownId(id))?;
        self.touching.retain(|&(a, b)| a != id && b != id);
        let body = self.bodies.remove(i);
        self.max_radius = self
            .bodies
            .iter()
            .map(|b| b.model.params().collision_radius_m)
            .fold(0.0, f64::max);
        Ok(body)
    }

    /// Hold new commanded rotor speeds (rad/s) for vehicle `id`.
    pub fn set_command(&mut self, id: u32, cmd: [f64; 4]) -> Result<(), WorldError> {
        self.body_mut(id).ok_or(WorldError::UnknownId(id))?.cmd = cmd;
        Ok(())
    }

    pub fn body(&self, id: u32) -> Option<&Body> {
        self.index(id).ok().map(|i| &self.bodies[i])
    }

    pub fn body_mut(&mut self, id: u32) -> Option<&mut Body> {
        match self.index(id) {
            Ok(i) => Some(&mut self.bodies[i]),
            Err(_) => None,
        }
    }

    /// Every vehicle, in id order.
    pub fn bodies(&self) -> impl Iterator<Item = &Body> {
        self.bodies.iter()
    }

    pub fn ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.bodies.iter().map(|b| b.id)
    }

    pub fn len(&self) -> usize {
        self.bodies.len()
    }

    pub fn is_empty(&self) -> bool {
        self.bodies.is_empty()
    }

    /// Advance every vehicle by `dt` seconds with its held command; returns
    /// the events of this step (ground, then vehicle pairs, then boxes; each
    /// in id order). A non-positive or non-finite `dt` does nothing.
    pub fn step(&mut self, dt: f64) -> Vec<Event> {
        let mut events = Vec::new();
        if !(dt.is_finite() && dt > 0.0) {
            return events;
        }
        for b in &mut self.bodies {
            b.advance(dt, &self.opts, &mut events);
        }
        for e in &events {
            match e {
                Event::Crash { .. } => self.stats.crashes += 1,
                Event::HardLanding { .. } => self.stats.hard_landings += 1,
                _ => {}
            }
        }
        self.check_pairs(&mut events);
        self.check_boxes(&mut events);
        self.steps += 1;
        events
    }

    /// Sort-and-sweep on x: new sphere contacts and the running minimum separation.
    fn check_pairs(&mut self, events: &mut Vec<Event>) {
        if self.bodies.len() < 2 {
            self.touching.clear();
            return;
        }
        self.sweep.clear();
        self.sweep.extend(self.bodies.iter().map(|b| SweepItem {
            x: b.state.p.x,
            p: b.state.p,
            r: b.model.params().collision_radius_m,
            id: b.id,
        }));
        self.sweep.sort_unstable_by(|a, b| a.x.total_cmp(&b.x));
        let mut min_d = self.stats.min_separation_m.unwrap_or(f64::INFINITY);
        self.scratch_pairs.clear();
        let reach = 2.0 * self.max_radius;
        for i in 0..self.sweep.len() {
            let a = self.sweep[i];
            for b in &self.sweep[i + 1..] {
                let dx = b.x - a.x;
                if dx > reach.max(min_d) {
                    break;
                }
                let d = (b.p - a.p).norm();
                min_d = min_d.min(d);
                if d <= a.r + b.r {
                    let pair = if a.id < b.id {
                        (a.id, b.id)
                    } else {
                        (b.id, a.id)
                    };
                    self.scratch_pairs.push(pair);
                    if self.touching.binary_search(&pair).is_err() {
                        self.stats.vehicle_contacts += 1;
                        events.push(Event::VehicleContact {
                            a: pair.0,
                            b: pair.1,
                            distance_m: d,
                        });
                    }
                }
            }
        }
        if min_d.is_finite() {
            self.stats.min_separation_m = Some(min_d);
        }
        self.scratch_pairs.sort_unstable();
        std::mem::swap(&mut self.touching, &mut self.scratch_pairs);
    }

    fn check_boxes(&mut self, events: &mut Vec<Event>) {
        if self.boxes.is_empty() {
            return;
        }
        let mut scratch = std::mem::take(&mut self.scratch_boxes);
        for b in &mut self.bodies {
            let half = Vector3::from(b.model.params().body_box_m) * 0.5;
            let rmat = so3::rot(&b.state.q);
            scratch.clear();
            for (k, wb) in self.boxes.iter().enumerate() {
                // Broad phase: bounding sphere of the body box vs the AABB.
                let lo = Vector3::from(wb.min_m);
                let hi = Vector3::from(wb.max_m);
                let closest = b.state.p.sup(&lo).inf(&hi);
                if (closest - b.state.p).norm() > b.box_radius {
                    continue;
                }
                if obb_intersects_aabb(&b.state.p, &rmat, &half, wb) {
                    scratch.push(k);
                    if !b.touching_boxes.contains(&k) {
                        self.stats.obstacle_contacts += 1;
                        events.push(Event::ObstacleContact {
                            id: b.id,
                            obstacle: k,
                        });
                    }
                }
            }
            std::mem::swap(&mut b.touching_boxes, &mut scratch);
        }
        self.scratch_boxes = scratch;
    }
}

/// Separating-axis test of an oriented box (centre `c`, rotation `r` whose
/// columns are the box axes in the world, half extents `half`) against an
/// axis-aligned world box. Touching counts as intersecting.
pub fn obb_intersects_aabb(
    c: &Vector3<f64>,
    r: &Matrix3<f64>,
    half: &Vector3<f64>,
    aabb: &WorldBox,
) -> bool {
    let lo = Vector3::from(aabb.min_m);
    let hi = Vector3::from(aabb.max_m);
    let a_c = (lo + hi) * 0.5;
    let a_h = (hi - lo) * 0.5;
    let t = c - a_c;
    let abs_r = r.map(|x| x.abs()) + Matrix3::repeat(1e-12);
    // World axes e_i: AABB radius a_h[i]; OBB radius Σ_j half_j |R_ij|.
    for i in 0..3 {
        let rb = abs_r.row(i).dot(&half.transpose());
        if t[i].abs() > a_h[i] + rb {
            return false;
        }
    }
    // Box axes b_j = R e_j.
    for j in 0..3 {
        let ra = abs_r.column(j).dot(&a_h);
        if t.dot(&r.column(j)).abs() > ra + half[j] {
            return false;
        }
    }
    // Cross axes e_i × b_j.
    for i in 0..3 {
        for j in 0..3 {
            let axis = Vector3::ith(i, 1.0).cross(&r.column(j).into_owned());
            let n = axis.norm();
            if n < 1e-9 {
                continue; // parallel axes: covered by the face axes
            }
            let ra = a_h.x * axis.x.abs() + a_h.y * axis.y.abs() + a_h.z * axis.z.abs();
            let rb = (0..3)
                .map(|k| half[k] * r.column(k).dot(&axis).abs())
                .sum::<f64>();
            if t.dot(&axis).abs() > ra + rb {
                return false;
            }
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multirotor::tests::vehicle;
    use swarm_core::G;

    fn world(boxes: Vec<WorldBox>) -> World {
        World::new(WorldOptions::default(), &WorldConfig { boxes })
    }

    #[test]
    fn an_airborne_scenario_start_keeps_its_attitude_and_rates() {
        let cf = vehicle("crazyflie");
        let text = r#"
name = "t"
duration_s = 1.0
[[vehicles]]
id = 0
vehicle = "crazyflie"
p = [0.0, 0.0, 2.0]
rpy_rad = [2.9670597283903604, 0.0, 0.0]
w_rad_s = [1.0, -2.0, 0.5]
[[vehicles]]
id = 1
vehicle = "crazyflie"
p = [1.0, 0.0, 0.0]
yaw = 0.3
"#;
        let sc = swarm_core::scenario::Scenario::from_toml(text, std::path::Path::new("t.toml"))
            .unwrap();
        let air = initial_state(sc.vehicle(0).unwrap(), &cf);
        let (roll, pitch, _) = so3::euler_rpy(&air.q);
        assert!((roll - 170f64.to_radians()).abs() < 1e-12 && pitch.abs() < 1e-12);
        assert_eq!(air.w, Vector3::new(1.0, -2.0, 0.5));
        assert_eq!(air.rotor_speeds, [cf.hover_rotor_speed(); 4]);
        let ground = initial_state(sc.vehicle(1).unwrap(), &cf);
        assert_eq!(ground.rotor_speeds, [0.0; 4]);
        assert!((so3::yaw_of(&ground.q) - 0.3).abs() < 1e-12);
        let mut w = World::new(WorldOptions::default(), &WorldConfig::default());
        w.add(0, cf.clone(), air).unwrap();
        w.add(1, cf, ground).unwrap();
        assert!(!w.body(0).unwrap().landed && w.body(1).unwrap().landed);
    }

    #[test]
    fn drop_from_one_metre_is_a_crash_and_never_below_ground() {
        let cf = vehicle("crazyflie");
        let mut w = world(vec![]);
        w.add(
            1,
            cf,
            MultirotorState::at_rest(Vector3::new(0.0, 0.0, 1.0), 0.0),
        )
        .unwrap();
        let mut events = Vec::new();
        for _ in 0..2000 {
            events.extend(w.step(1e-3));
            assert!(w.body(1).unwrap().state.p.z >= 0.0);
        }
        // √(2 g h) ≈ 4.43 m/s > 1 m/s.
        match events.as_slice() {
            [Event::Crash { id: 1, speed_m_s }] => {
                assert!((speed_m_s - (2.0 * G).sqrt()).abs() < 0.02, "{speed_m_s}")
            }
            other => panic!("{other:?}"),
        }
        let b = w.body(1).unwrap();
        assert!(b.landed && b.crashed && b.state.v.norm() == 0.0);
        assert_eq!(w.stats().crashes, 1);
    }

    #[test]
    fn gentle_landing_rests_and_hover_thrust_lifts() {
        let cf = vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let mut w = world(vec![]);
        let mut s = MultirotorState::hovering(&cf, Vector3::new(0.0, 0.0, 0.05), 0.4);
        s.v.z = -0.3;
        w.add(7, cf.clone(), s).unwrap();
        w.set_command(7, [h; 4]).unwrap();
        let mut events = Vec::new();
        for _ in 0..500 {
            events.extend(w.step(1e-3));
        }
        // Induced inflow slows the descent a little (thrust grows with −v_z).
        assert!(
            matches!(events.as_slice(), [Event::Landed { id: 7, speed_m_s }] if *speed_m_s > 0.25 && *speed_m_s <= 0.3),
            "{events:?}"
        );
        // Rotors below hover: it rests, zero velocity, ground reaction carries it.
        w.set_command(7, [0.9 * h; 4]).unwrap();
        for _ in 0..500 {
            assert!(w.step(1e-3).is_empty());
        }
        let b = w.body(7).unwrap();
        assert!(b.landed && !b.crashed);
        assert_eq!(b.state.p, Vector3::new(0.0, 0.0, 0.0));
        assert_eq!(b.state.v, Vector3::zeros());
        assert!(b.accel.norm() == 0.0);
        let weight = cf.mass_kg * G;
        let thrust = 4.0 * cf.k_eta_n_per_rad_s2 * b.state.rotor_speeds[0].powi(2);
        assert!((b.ground_force.z - (weight - thrust)).abs() < 1e-12);
        assert!((so3::yaw_of(&b.state.q) - 0.4).abs() < 1e-9);
        // Above hover: lifts off and climbs.
        w.set_command(7, [1.1 * h; 4]).unwrap();
        let mut events = Vec::new();
        for _ in 0..500 {
            events.extend(w.step(1e-3));
        }
        assert_eq!(events, vec![Event::Liftoff { id: 7 }]);
        assert!(w.body(7).unwrap().state.p.z > 0.05);
    }

    #[test]
    fn hard_landing_is_reported() {
        let cf = vehicle("crazyflie");
        let mut w = world(vec![]);
        let mut s = MultirotorState::hovering(&cf, Vector3::new(0.0, 0.0, 0.01), 0.0);
        s.v.z = -0.7;
        let h = cf.hover_rotor_speed();
        w.add(2, cf, s).unwrap();
        w.set_command(2, [h; 4]).unwrap();
        let ev: Vec<Event> = (0..100).flat_map(|_| w.step(1e-3)).collect();
        assert!(
            matches!(ev.as_slice(), [Event::HardLanding { id: 2, speed_m_s }] if (speed_m_s - 0.7).abs() < 0.01),
            "{ev:?}"
        );
        assert!(!w.body(2).unwrap().crashed);
    }

    #[test]
    fn sphere_contacts_are_counted_once_per_touch() {
        let cf = vehicle("crazyflie");
        let r = cf.collision_radius_m;
        let h = cf.hover_rotor_speed();
        let mut w = world(vec![]);
        // Two hovering vehicles approaching each other along x at 0.2 m/s each.
        let mut a = MultirotorState::hovering(&cf, Vector3::new(-0.3, 0.0, 1.0), 0.0);
        let mut b = MultirotorState::hovering(&cf, Vector3::new(0.3, 0.0, 1.0), 0.0);
        a.v.x = 0.2;
        b.v.x = -0.2;
        w.add(3, cf.clone(), a).unwrap();
        w.add(1, cf.clone(), b).unwrap();
        // A third, far away, never touches.
        w.add(
            9,
            cf.clone(),
            MultirotorState::hovering(&cf, Vector3::new(5.0, 5.0, 1.0), 0.0),
        )
        .unwrap();
        let ids: Vec<u32> = w.ids().collect();
        assert_eq!(ids, [1, 3, 9]);
        for id in [1, 3, 9] {
            w.set_command(id, [h; 4]).unwrap();
        }
        let mut contacts = Vec::new();
        for _ in 0..3000 {
            for e in w.step(1e-3) {
                if let Event::VehicleContact { a, b, distance_m } = e {
                    contacts.push((a, b, distance_m));
                }
            }
        }
        // They pass through each other (no response): one touch, one event.
        assert_eq!(contacts.len(), 1, "{contacts:?}");
        assert_eq!((contacts[0].0, contacts[0].1), (1, 3));
        assert!(contacts[0].2 <= 2.0 * r && contacts[0].2 > 2.0 * r - 0.01);
        assert_eq!(w.stats().vehicle_contacts, 1);
        // Closest approach: they cross (rotor drag slows them a little), ≈ 0.
        assert!(w.stats().min_separation_m.unwrap() < 0.01);
        // Remove / re-add keeps the API consistent.
        assert!(w.remove(9).is_ok());
        assert_eq!(w.remove(9).unwrap_err(), WorldError::UnknownId(9));
        assert!(w.add(1, cf.clone(), a).is_err());
    }

    #[test]
    fn separate_touches_are_separate_contacts() {
        // Two vehicles whose spheres touch, part, and touch again (moved by
        // hand: the world does no collision response).
        let cf = vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let r = cf.collision_radius_m;
        let mut w = world(vec![]);
        for (id, x) in [(0u32, 0.0), (1, 3.0 * r)] {
            w.add(
                id,
                cf.clone(),
                MultirotorState::hovering(&cf, Vector3::new(x, 0.0, 1.0), 0.0),
            )
            .unwrap();
            w.set_command(id, [h; 4]).unwrap();
        }
        let mut n = 0;
        for (k, gap) in [3.0, 1.5, 1.5, 1.9, 3.0, 1.0, 0.5, 2.5]
            .into_iter()
            .enumerate()
        {
            w.body_mut(1).unwrap().state.p.x = gap * r;
            for _ in 0..10 {
                n += w
                    .step(1e-3)
                    .iter()
                    .filter(|e| matches!(e, Event::VehicleContact { .. }))
                    .count();
            }
            let expect = [0, 1, 1, 1, 1, 2, 2, 2][k];
            assert_eq!(n, expect, "phase {k} gap {gap}");
        }
        assert_eq!(w.stats().vehicle_contacts, 2);
        assert!((w.stats().min_separation_m.unwrap() - 0.5 * r).abs() < 1e-9);
    }

    #[test]
    fn min_separation_matches_brute_force_for_a_swarm() {
        let cf = vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let mut w = world(vec![]);
        let mut k = 0u32;
        for i in 0..8 {
            for j in 0..8 {
                let mut s = MultirotorState::hovering(
                    &cf,
                    Vector3::new(i as f64 * 0.5, j as f64 * 0.45, 1.0 + 0.01 * k as f64),
                    0.0,
                );
                s.v = Vector3::new(
                    ((k * 7) % 5) as f64 * 0.1 - 0.2,
                    ((k * 3) % 7) as f64 * 0.05 - 0.15,
                    0.0,
                );
                w.add(k, cf.clone(), s).unwrap();
                w.set_command(k, [h; 4]).unwrap();
                k += 1;
            }
        }
        let mut brute = f64::INFINITY;
        for _ in 0..300 {
            w.step(1e-3);
            let ps: Vec<Vector3<f64>> = w.bodies().map(|b| b.state.p).collect();
            for i in 0..ps.len() {
                for j in i + 1..ps.len() {
                    brute = brute.min((ps[i] - ps[j]).norm());
                }
            }
        }
        let got = w.stats().min_separation_m.unwrap();
        assert!((got - brute).abs() < 1e-15, "{got} vs {brute}");
    }

    #[test]
    fn rolled_box_fits_through_a_slot() {
        let cf = vehicle("crazyflie"); // body box 0.13 × 0.13 × 0.03 m
                                       // A vertical slot in a wall at x ∈ [0, 0.1]: gap y ∈ [−0.04, 0.04]
                                       // (0.08 m: narrower than the 0.13 m span, wider than the 0.03 m height).
        let wall_lo = WorldBox {
            min_m: [0.0, -1.0, 0.0],
            max_m: [0.1, -0.04, 3.0],
        };
        let wall_hi = WorldBox {
            min_m: [0.0, 0.04, 0.0],
            max_m: [0.1, 1.0, 3.0],
        };
        let half = Vector3::from(cf.body_box_m) * 0.5;
        let c = Vector3::new(0.05, 0.0, 1.0);
        let level = Matrix3::identity();
        let rolled = so3::rot(&so3::from_rpy(std::f64::consts::FRAC_PI_2, 0.0, 0.0));
        for wall in [&wall_lo, &wall_hi] {
            assert!(obb_intersects_aabb(&c, &level, &half, wall));
            assert!(!obb_intersects_aabb(&c, &rolled, &half, wall));
        }
        // Rotated 45° in yaw the level box is even wider: still hits.
        let yawed = so3::rot(&so3::from_rpy(0.0, 0.0, 0.785));
        assert!(obb_intersects_aabb(&c, &yawed, &half, &wall_lo));
        // A box rotated about two axes just off a vertical AABB edge.
        let tilted = so3::rot(&so3::from_rpy(0.0, 0.6, 0.6));
        let edge = WorldBox {
            min_m: [0.2, 0.2, -1.0],
            max_m: [1.0, 1.0, 1.0],
        };
        let far = Vector3::new(0.2 - 0.09, 0.2 - 0.09, 0.0);
        assert!(!obb_intersects_aabb(&far, &tilted, &half, &edge));

        // In the world: the events.
        for (roll, expect) in [(0.0, 2usize), (std::f64::consts::FRAC_PI_2, 0)] {
            let mut w = world(vec![wall_lo.clone(), wall_hi.clone()]);
            // Rotors off: it falls, but stays within the wall's height.
            let mut s = MultirotorState::hovering(&cf, Vector3::new(-0.2, 0.0, 2.0), 0.0);
            s.q = so3::from_rpy(roll, 0.0, 0.0);
            s.rotor_speeds = [0.0; 4];
            s.v = Vector3::new(1.0, 0.0, 0.0);
            w.add(0, cf.clone(), s).unwrap();
            let mut n = 0;
            for _ in 0..500 {
                n += w
                    .step(1e-3)
                    .iter()
                    .filter(|e| matches!(e, Event::ObstacleContact { .. }))
                    .count();
            }
            assert_eq!(n, expect, "roll {roll}");
            assert_eq!(w.stats().obstacle_contacts, expect as u64);
        }
    }

    #[test]
    fn sat_agrees_with_sampling() {
        // Random boxes: if a sample point of the OBB lies inside the AABB,
        // SAT must say intersecting; if SAT says separated, no point inside.
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let half = Vector3::new(0.2, 0.1, 0.05);
        let aabb = WorldBox {
            min_m: [0.0, 0.0, 0.0],
            max_m: [0.3, 0.5, 0.2],
        };
        let mut hits = 0;
        for _ in 0..2000 {
            let c = Vector3::new(
                rng.gen_range(-0.4..0.7),
                rng.gen_range(-0.4..0.9),
                rng.gen_range(-0.4..0.6),
            );
            let phi = Vector3::new(
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
                rng.gen_range(-3.0..3.0),
            );
            let r = so3::rot(&so3::exp(&phi));
            let sat = obb_intersects_aabb(&c, &r, &half, &aabb);
            let mut inside = false;
            for a in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                for b in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                    for d in [-1.0, -0.5, 0.0, 0.5, 1.0] {
                        let p = c + r * Vector3::new(a * half.x, b * half.y, d * half.z);
                        if (0..3).all(|k| p[k] >= aabb.min_m[k] && p[k] <= aabb.max_m[k]) {
                            inside = true;
                        }
                    }
                }
            }
            if inside {
                hits += 1;
                assert!(sat, "sample inside but SAT separated: c {c:?} phi {phi:?}");
            }
        }
        assert!(hits > 200);
    }
}
