//! The plant's core loop, pure: every vehicle of a run, its sensors, the
//! scorer and the run's counters in one [`Plant`] (a bundle in the manner
//! of rapier's physics pipeline: the caller owns it and drives it). No
//! network, no clock, no files: the Zenoh node (`node`, the `runtime`
//! feature) and the in-process test harnesses feed it commands and carry
//! its outputs.
//!
//! # One control tick
//! With `n = physics_hz / control_hz` physics steps of `dt = 1/physics_hz`
//! per tick and `t = tick · n · dt`:
//! 1. [`Plant::frames`]: one [`SensorFrame`] per member agent, holding
//!    every sample its sensors produced since its last frame (and, for the
//!    `truth` estimator, the true state at `t`);
//! 2. [`Plant::tick`] with every member's command ([`TickInput`]): score
//!    the tick (truth at `t` against the agents' estimates and references,
//!    [`Scorer`]), emit a [`TelemetryRow`] per member every
//!    [`PlantOptions::telemetry_period_s`], hold the commands, and take the
//!    `n` physics steps: multirotors by RK4 with contacts ([`World`]),
//!    ground robots against the multirotors' new positions
//!    ([`GroundWorld`]), then every multirotor's sensors at the step's end.
//!    Events come out in step order ([`TickOut`]).
//!
//! Membership is the caller's: it says who is in ([`Plant::join`],
//! [`Plant::leave`]) and passes the members with every call; vehicles in
//! the world whose agent has not joined are simulated all the same.
//!
//! A robot whose commands stop is simulated as a real one whose flight
//! computer died: its motors hold the last command for
//! [`COMMAND_HOLD_S`], then stop (it falls; its touchdown counts as the
//! contact model says). The caller says which robots are lost
//! ([`Plant::lose`]: left or stopped answering without the scenario
//! asking); they stay in the world and in the telemetry (mode `lost`).

mod fleet;
mod row;
#[cfg(test)]
mod tests;

pub use fleet::Observation;
pub use row::{TelemetryRow, TELEMETRY_HEADER};

use crate::commanded::CommandedPath;
use crate::ground::diff_drive::Pose2;
use crate::ground_world::{self, GroundEvent, GroundWorld, GroundWorldError};
use crate::scoring::Scorer;
use crate::sensors::{SensorError, SensorSuite};
use crate::wind::{WindError, WindField};
use crate::world::{initial_state, Event as WorldEvent, World, WorldError};
use fleet::{AirFleet, Flyer, Worlds};
use nalgebra::Vector3;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::scenario::{EstimatorKind, Scenario, VehicleEntry};
use swarm_core::vehicle::{MultirotorParams, VehicleError, VehicleSpec};
use swarm_proto::agent_to_plant::{ActuatorCommand, Actuators, Telemetry};
use swarm_proto::plant::{AgentReport, EventKind, PlantEvent, PlantReport};
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::{self, ActuatorLimits, Refusal};
use swarm_proto::{RejectClass, SCHEMA_VERSION};

/// How long a vehicle's motors hold its last command once its agent's
/// commands stop, s of simulation time; after it they stop (rotors at zero
/// speed, wheel voltages zero).
pub const COMMAND_HOLD_S: f64 = 0.5;

/// Settings of the loop that are not in the scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantOptions {
    /// A telemetry row per member is produced every this many s of
    /// simulation time (at the first tick at or after it is due).
    pub telemetry_period_s: f64,
}

impl Default for PlantOptions {
    fn default() -> Self {
        Self {
            telemetry_period_s: 0.02,
        }
    }
}

/// A scenario the plant cannot simulate.
#[derive(Debug, thiserror::Error)]
pub enum PlantError {
    #[error("the scenario has {vehicles} vehicles but {specs} vehicle descriptions were given")]
    SpecCount { vehicles: usize, specs: usize },
    #[error("vehicle {0}: ground robots cannot join late (spawn = false)")]
    LateGround(u32),
    #[error(transparent)]
    Ground(#[from] GroundWorldError),
    #[error("adding ground vehicle {id}")]
    AddGround {
        id: u32,
        #[source]
        source: GroundWorldError,
    },
    #[error("adding vehicle {id}")]
    AddVehicle {
        id: u32,
        #[source]
        source: WorldError,
    },
    #[error("sensors of vehicle {id}")]
    Sensors {
        id: u32,
        #[source]
        source: SensorError,
    },
    #[error("wind of vehicle {id}")]
    Wind {
        id: u32,
        #[source]
        source: WindError,
    },
}

/// The vehicle description of every scenario vehicle, in scenario order,
/// read from `dir` (the one function of this module that reads files).
pub fn load_vehicle_specs(
    scenario: &Scenario,
    dir: &Path,
) -> Result<Vec<VehicleSpec>, VehicleError> {
    scenario
        .vehicles
        .iter()
        .map(|e| VehicleSpec::resolve(&e.vehicle, dir))
        .collect()
}

/// What one control tick takes: the members' commands and answers.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TickInput {
    /// The command every member holds over the tick, by agent id: its
    /// answer, or its last command when it missed the tick. The keys are
    /// the tick's members.
    pub commands: BTreeMap<u32, ActuatorCommand>,
    /// The telemetry of the answers to this tick, by agent id.
    pub telemetry: BTreeMap<u32, Telemetry>,
    /// The members that missed the tick's deadline.
    pub missed: Vec<u32>,
}

impl TickInput {
    /// Every member answered in time: `(id, command, telemetry)`.
    pub fn answered(answers: impl IntoIterator<Item = (u32, ActuatorCommand, Telemetry)>) -> Self {
        let mut input = Self::default();
        for (id, command, telemetry) in answers {
            input.commands.insert(id, command);
            input.telemetry.insert(id, telemetry);
        }
        input
    }
}

/// What one control tick produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TickOut {
    /// A row per member at the tick's time, when a row was due.
    pub rows: Vec<TelemetryRow>,
    /// Contacts, landings and scores during the tick's physics steps, in
    /// order: per step the ground robots' (stamped with the step's end),
    /// then the multirotors' (stamped with the tick's time).
    pub events: Vec<PlantEvent>,
}

/// An agent joined: its event, and whether its vehicle could (re-)enter the
/// world at its scenario start.
#[derive(Debug, Clone, PartialEq)]
pub struct Joined {
    pub event: PlantEvent,
    pub entered: Result<(), WorldError>,
}

/// One scenario vehicle, whatever its kind.
#[derive(Debug, Clone)]
struct Vehicle {
    /// The name in its vehicle file (an agent must drive the same).
    name: String,
    /// What its actuators can do (commands beyond are clamped or refused).
    limits: ActuatorLimits,
}

/// Running figures of the run summary.
#[derive(Debug, Clone, Default)]
struct Counters {
    collisions: u64,
    per_agent_collisions: BTreeMap<u32, u64>,
    crashes: BTreeMap<u32, u64>,
    missed: BTreeMap<u32, u64>,
    /// Actuator commands clamped to their vehicle's limits.
    clamped_commands: u64,
}

impl Counters {
    /// Count a multirotor event: vehicle and obstacle contacts and crashes
    /// are collisions, touchdowns too when `ground_contact_is_collision`.
    fn count_air(&mut self, e: &WorldEvent, ground_contact_is_collision: bool) {
        match *e {
            WorldEvent::VehicleContact { a, b, .. } => {
                self.collisions += 1;
                *self.per_agent_collisions.entry(a).or_default() += 1;
                *self.per_agent_collisions.entry(b).or_default() += 1;
            }
            WorldEvent::ObstacleContact { id, .. } => {
                self.collisions += 1;
                *self.per_agent_collisions.entry(id).or_default() += 1;
            }
            WorldEvent::Crash { id, .. } => {
                self.collisions += 1;
                *self.crashes.entry(id).or_default() += 1;
            }
            WorldEvent::HardLanding { id, .. } | WorldEvent::Landed { id, .. }
                if ground_contact_is_collision =>
            {
                self.collisions += 1;
                *self.per_agent_collisions.entry(id).or_default() += 1;
            }
            WorldEvent::HardLanding { .. }
            | WorldEvent::Landed { .. }
            | WorldEvent::Liftoff { .. } => {}
        }
    }

    /// Count a ground event that is a collision against every robot it involves.
    fn count_ground(&mut self, e: &GroundEvent) {
        if e.collision {
            self.collisions += 1;
            for id in &e.involved {
                *self.per_agent_collisions.entry(*id).or_default() += 1;
            }
        }
    }
}

/// The wire form of a multirotor event.
fn event_kind(e: &WorldEvent) -> EventKind {
    match *e {
        WorldEvent::VehicleContact { a, b, distance_m } => {
            EventKind::VehicleContact { a, b, distance_m }
        }
        WorldEvent::ObstacleContact { id, obstacle } => EventKind::ObstacleContact { id, obstacle },
        WorldEvent::Crash { id, speed_m_s } => EventKind::Crash { id, speed_m_s },
        WorldEvent::HardLanding { id, speed_m_s } => EventKind::HardLanding { id, speed_m_s },
        WorldEvent::Landed { id, .. } => EventKind::Landed { id },
        WorldEvent::Liftoff { id } => EventKind::Liftoff { id },
    }
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Every vehicle of a run, its sensors, the scorer and the counters.
#[derive(Debug, Clone)]
pub struct Plant {
    worlds: Worlds,
    vehicles: BTreeMap<u32, Vehicle>,
    scorer: Scorer,
    counters: Counters,
    options: PlantOptions,
    ground_contact_is_collision: bool,
    duration_s: f64,
    /// Physics step, s, and steps per control tick.
    dt_phys: f64,
    steps_per_tick: u64,
    /// Control period, `steps_per_tick · dt_phys`, s.
    dt_ctrl: f64,
    tick: u64,
    t: f64,
    next_telemetry_t: f64,
    started: bool,
    /// Simulation time of each vehicle's last answered command, s.
    last_answer_t: BTreeMap<u32, f64>,
    /// Robots lost without the scenario asking for it.
    lost: BTreeSet<u32>,
    /// Lost robots whose agent is gone (no frames are sent to them).
    departed: BTreeSet<u32>,
    /// Every multirotor's commanded path (from the scenario's mission).
    commanded: BTreeMap<u32, CommandedPath>,
}

impl Plant {
    /// The plant of `scenario`, whose vehicle `i` is described by
    /// `specs[i]` ([`load_vehicle_specs`]). Vehicles with `spawn = true`
    /// are in the world at once (multirotors at [`initial_state`]); the
    /// others enter when their agent joins.
    pub fn new(
        scenario: &Scenario,
        specs: &[VehicleSpec],
        options: PlantOptions,
    ) -> Result<Self, PlantError> {
        if specs.len() != scenario.vehicles.len() {
            return Err(PlantError::SpecCount {
                vehicles: scenario.vehicles.len(),
                specs: specs.len(),
            });
        }
        let sim = &scenario.sim;
        let dt_phys = 1.0 / sim.physics_hz;
        let steps_per_tick = (sim.physics_hz / sim.control_hz).round() as u64;
        let has_ground = specs.iter().any(|s| matches!(s, VehicleSpec::DiffDrive(_)));
        let mut plant = Self {
            worlds: Worlds {
                air: AirFleet::new(
                    World::from_config(sim, &scenario.world),
                    sim.wind
                        .as_ref()
                        .map(|w| WindField::new(w, sim.seed, dt_phys)),
                ),
                ground: GroundWorld::new(&scenario.ground, sim, has_ground)?,
            },
            vehicles: BTreeMap::new(),
            scorer: Scorer::default(),
            counters: Counters::default(),
            options,
            ground_contact_is_collision: sim.ground_contact_is_collision,
            duration_s: scenario.duration_s,
            dt_phys,
            steps_per_tick,
            dt_ctrl: dt_phys * steps_per_tick as f64,
            tick: 0,
            t: 0.0,
            next_telemetry_t: 0.0,
            started: false,
            last_answer_t: BTreeMap::new(),
            lost: BTreeSet::new(),
            departed: BTreeSet::new(),
            commanded: BTreeMap::new(),
        };
        for (entry, spec) in scenario.vehicles.iter().zip(specs) {
            match spec {
                VehicleSpec::Multirotor(m) => plant.add_multirotor(scenario, entry, m)?,
                VehicleSpec::DiffDrive(d) => plant.add_ground_robot(scenario, entry, d)?,
            }
        }
        Ok(plant)
    }

    fn sensors(&self, scenario: &Scenario, id: u32) -> Result<SensorSuite, PlantError> {
        let seed = scenario.sim.seed;
        SensorSuite::new(&scenario.sensors, &scenario.faults, seed, id, self.dt_phys)
            .map_err(|source| PlantError::Sensors { id, source })
    }

    fn add_multirotor(
        &mut self,
        scenario: &Scenario,
        entry: &VehicleEntry,
        params: &MultirotorParams,
    ) -> Result<(), PlantError> {
        let id = entry.id;
        let limits = ActuatorLimits::Rotors {
            min_rad_s: params.rotor_speed_min_rad_s,
            max_rad_s: params.rotor_speed_max_rad_s,
        };
        let state = initial_state(entry, params);
        self.commanded.insert(
            id,
            CommandedPath::new(scenario, entry, params, self.dt_ctrl),
        );
        if let Some(wind) = &mut self.worlds.air.wind {
            wind.add(id)
                .map_err(|source| PlantError::Wind { id, source })?;
        }
        if entry.spawn {
            self.worlds
                .air
                .world
                .add(id, params.clone(), state)
                .map_err(|source| PlantError::AddVehicle { id, source })?;
        }
        let flyer = Flyer {
            truth_to_agent: entry.estimator == EstimatorKind::Truth,
            sensors: self.sensors(scenario, id)?,
            pending: SensorFrame::new(id, 0, 0.0, self.dt_ctrl),
            start: (params.clone(), state),
        };
        self.worlds.air.insert(id, flyer);
        let name = params.name.clone();
        self.vehicles.insert(id, Vehicle { name, limits });
        Ok(())
    }

    fn add_ground_robot(
        &mut self,
        scenario: &Scenario,
        entry: &VehicleEntry,
        params: &DiffDriveParams,
    ) -> Result<(), PlantError> {
        let id = entry.id;
        if !entry.spawn {
            return Err(PlantError::LateGround(id));
        }
        self.worlds
            .ground
            .add(entry, params.clone(), scenario.sim.seed)
            .map_err(|source| PlantError::AddGround { id, source })?;
        // The sensor configuration is checked for every vehicle, although a
        // ground robot's frames carry only its encoders and tower edges.
        self.sensors(scenario, id)?;
        let limits = ActuatorLimits::Wheels {
            limit_v: params.voltage_limit_v,
        };
        self.vehicles.insert(
            id,
            Vehicle {
                name: params.name.clone(),
                limits,
            },
        );
        Ok(())
    }

    /// The ids of every scenario vehicle, ascending.
    pub fn vehicle_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.vehicles.keys().copied()
    }

    /// The current control tick.
    pub fn current_tick(&self) -> u64 {
        self.tick
    }

    /// Simulation time of the current tick, s.
    pub fn time(&self) -> f64 {
        self.t
    }

    /// Control period, s.
    pub fn dt(&self) -> f64 {
        self.dt_ctrl
    }

    /// The current tick is within the scenario's duration (`t < duration − 1 ns`).
    pub fn running(&self) -> bool {
        self.t < self.duration_s - 1e-9
    }

    /// The scenario's duration is simulated.
    pub fn done(&self) -> bool {
        !self.running()
    }

    /// The multirotors' world (bodies, states, statistics).
    pub fn world(&self) -> &World {
        &self.worlds.air.world
    }

    /// The ground robots' world.
    pub fn ground(&self) -> &GroundWorld {
        &self.worlds.ground
    }

    /// Move ground robot `id` to `pose` (its table's coordinates) before
    /// the next tick, unknown to its sensors: a kidnapping
    /// ([`GroundWorld::set_pose`]).
    pub fn set_ground_pose(&mut self, id: u32, pose: Pose2) -> Result<(), GroundWorldError> {
        self.worlds.ground.set_pose(id, pose)
    }

    /// The true state of vehicle `id`, whatever its kind; `None` when it is
    /// not simulated.
    pub fn observe(&self, id: u32) -> Option<Observation> {
        self.worlds.fleet(id).observe(id)
    }

    /// Actuator commands clamped to their vehicle's limits so far.
    pub fn clamped_commands(&self) -> u64 {
        self.counters.clamped_commands
    }

    fn event(&self, kind: EventKind) -> PlantEvent {
        PlantEvent {
            schema: SCHEMA_VERSION,
            t: self.t,
            event: kind,
        }
    }

    /// Whether an agent announcing `vehicle` may join as `id`: `id` is a
    /// scenario vehicle of that name.
    pub fn admit_join(&self, id: u32, vehicle: &str) -> Result<(), Refusal> {
        match self.vehicles.get(&id) {
            None => Err(Refusal::new(
                RejectClass::WrongId,
                format!("join from id {id} which is not in the scenario"),
            )),
            Some(v) if v.name != vehicle => Err(Refusal::new(
                RejectClass::Invalid,
                format!(
                    "agent {id} drives '{vehicle}' but the scenario says '{}'",
                    v.name
                ),
            )),
            Some(_) => Ok(()),
        }
    }

    /// The command vehicle `id` holds until its agent's first answer.
    pub fn idle_command(&self, id: u32) -> ActuatorCommand {
        self.worlds.fleet(id).idle_command()
    }

    /// Agent `id` joined (admitted by [`Plant::admit_join`]): a multirotor
    /// with no body in the world enters it at its scenario start, at rest.
    pub fn join(&mut self, id: u32) -> Joined {
        self.departed.remove(&id);
        Joined {
            entered: self.worlds.air.enter(id),
            event: self.event(EventKind::AgentJoined { id }),
        }
    }

    /// Agent `id` left as the scenario asked: its vehicle leaves the world.
    pub fn leave(&mut self, id: u32) -> PlantEvent {
        self.worlds.remove(id);
        self.last_answer_t.remove(&id);
        self.event(EventKind::AgentLeft { id })
    }

    /// Robot `id` is lost without the scenario asking for it (`gone`: its
    /// agent left; else it stopped answering): its vehicle stays in the
    /// world, holding its last command for [`COMMAND_HOLD_S`] after its
    /// last answer, then with its motors off. The event the first time.
    pub fn lose(&mut self, id: u32, gone: bool) -> Option<PlantEvent> {
        if gone {
            self.departed.insert(id);
        }
        self.lost
            .insert(id)
            .then(|| self.event(EventKind::AgentLost { id }))
    }

    /// The robots lost so far, ascending.
    pub fn lost(&self) -> impl Iterator<Item = u32> + '_ {
        self.lost.iter().copied()
    }

    /// Check an agent's actuators against its vehicle: the telemetry's
    /// plausibility, the command against the vehicle's limits (clamped in
    /// place and counted when beyond them) and its kind.
    pub fn admit(&mut self, a: &mut Actuators) -> Result<(), Refusal> {
        let fits = self.worlds.fleet(a.id).fits(&a.command);
        let checked = match self.vehicles.get(&a.id) {
            None => Err(Refusal::new(
                RejectClass::WrongId,
                format!("actuators from id {}, not in the scenario", a.id),
            )),
            Some(v) => plausible::telemetry(&a.telemetry)
                .and_then(|()| plausible::actuator_command(&a.command, &v.limits)),
        };
        if let Some(c) = checked? {
            self.counters.clamped_commands += 1;
            a.command = c;
        }
        if !fits {
            return Err(Refusal::new(
                RejectClass::Invalid,
                "command of the wrong vehicle kind",
            ));
        }
        Ok(())
    }

    /// The run starts: the multirotors' sensors take their samples of step
    /// 0 (once; also done by the first [`Plant::frames`] or [`Plant::tick`]).
    pub fn start(&mut self) {
        if !self.started {
            self.started = true;
            self.worlds.air.sample(0);
        }
    }

    /// The sensor frames of the current tick for `members` (in their order;
    /// members whose vehicle is not simulated get none).
    pub fn frames(&mut self, members: impl IntoIterator<Item = u32>) -> Vec<SensorFrame> {
        self.start();
        let (tick, t, dt) = (self.tick, self.t, self.dt_ctrl);
        members
            .into_iter()
            .filter_map(|id| self.worlds.fleet_mut(id).frame(id, tick, t, dt))
            .collect()
    }

    /// Close the current tick with `input` (see the [module doc](self)) and
    /// advance to the next one.
    pub fn tick(&mut self, input: &TickInput) -> TickOut {
        self.start();
        for id in &input.missed {
            *self.counters.missed.entry(*id).or_default() += 1;
        }
        let rows = self.score(input);
        for (&id, cmd) in &input.commands {
            self.worlds.fleet_mut(id).hold(id, cmd);
        }
        self.stop_silent_motors(input);
        let events = self.physics();
        self.tick += 1;
        self.t = self.tick as f64 * self.dt_ctrl;
        TickOut { rows, events }
    }

    /// Note the tick's answers; stop the motors of every vehicle whose
    /// last answer is [`COMMAND_HOLD_S`] old (and drop the sensor frames of
    /// departed lost robots, which nobody reads).
    fn stop_silent_motors(&mut self, input: &TickInput) {
        for &id in input.telemetry.keys() {
            self.last_answer_t.insert(id, self.t);
        }
        let silent: Vec<u32> = self
            .last_answer_t
            .iter()
            .filter(|(_, t)| self.t - **t >= COMMAND_HOLD_S - 1e-9)
            .map(|(&id, _)| id)
            .collect();
        for id in silent {
            let idle = self.worlds.fleet(id).idle_command();
            self.worlds.fleet_mut(id).hold(id, &idle);
        }
        let (tick, t, dt) = (self.tick, self.t, self.dt_ctrl);
        for &id in &self.departed {
            let _ = self.worlds.fleet_mut(id).frame(id, tick, t, dt);
        }
    }

    /// Score the tick's members and departed lost robots (truth at `t`
    /// against their telemetry) and return their telemetry rows when a row
    /// is due.
    fn score(&mut self, input: &TickInput) -> Vec<TelemetryRow> {
        let write_row = self.t >= self.next_telemetry_t - 1e-9;
        if write_row {
            self.next_telemetry_t = self.t + self.options.telemetry_period_s;
        }
        let mut rows = Vec::new();
        let ids: BTreeSet<u32> = input
            .commands
            .keys()
            .chain(self.departed.iter())
            .copied()
            .collect();
        for id in ids {
            let Some(o) = self.worlds.fleet(id).observe(id) else {
                continue;
            };
            let tel = input.telemetry.get(&id);
            let est = tel.map(|a| Vector3::from(a.p_est));
            let rf = tel
                .and_then(|a| a.p_ref.map(Vector3::from))
                .filter(|_| o.scores_reference);
            let commanded = self.commanded.get(&id).and_then(|c| c.at(self.t));
            let mode = match tel {
                Some(a) => a.mode.as_str(),
                None if self.lost.contains(&id) => "lost",
                None => "missed",
            };
            self.scorer.record(
                id,
                &o.p,
                est.as_ref(),
                rf.as_ref(),
                commanded.as_ref(),
                mode,
            );
            if let (true, Some(a)) = (o.scores_reference, tel) {
                self.scorer.commands_dropped(id, a.commands_dropped);
                self.scorer.plans_missed(id, a.plans_missed);
            }
            if write_row {
                rows.push(TelemetryRow {
                    t: self.t,
                    id,
                    mode: mode.to_string(),
                    p: o.p.into(),
                    estimate: tel.map(|a| a.p_est),
                    reference: rf.map(Into::into),
                    v: o.v,
                    rpy: o.rpy,
                    sigma: tel.map(|a| a.p_var.map(|v| v.max(0.0).sqrt())),
                });
            }
        }
        rows
    }

    /// The tick's physics steps; returns their events, counted.
    fn physics(&mut self) -> Vec<PlantEvent> {
        let mut events = Vec::new();
        for step in 0..self.steps_per_tick {
            let t_step = self.t + (step + 1) as f64 * self.dt_phys;
            let (ground, air) = self.worlds.step(t_step, self.dt_phys);
            for e in ground {
                self.counters.count_ground(&e);
                events.push(PlantEvent {
                    schema: SCHEMA_VERSION,
                    t: t_step,
                    event: e.kind,
                });
            }
            for e in air {
                self.counters
                    .count_air(&e, self.ground_contact_is_collision);
                events.push(self.event(event_kind(&e)));
            }
        }
        events
    }

    /// The run summary so far. The shell's own figures (wall time,
    /// malformed and refused messages, latency, clamped commands) are left
    /// at zero for the caller to fill in.
    pub fn report(&self, finished: bool) -> PlantReport {
        let c = &self.counters;
        let ground = &self.worlds.ground;
        let agents = self
            .scorer
            .agents
            .iter()
            .map(|(id, s)| AgentReport {
                id: *id,
                vehicle: self
                    .vehicles
                    .get(id)
                    .map(|v| v.name.clone())
                    .unwrap_or_default(),
                ticks: s.ticks,
                missed_ticks: c.missed.get(id).copied().unwrap_or(0),
                est_rmse_m: finite(s.est_rmse()),
                track_rmse_m: finite(s.track_rmse()),
                track_max_m: s.track_max_m,
                track_rmse_reported_m: finite(s.reported_track_rmse()),
                final_p: s.final_p.into(),
                final_mode: s.final_mode.clone(),
                collisions: c.per_agent_collisions.get(id).copied().unwrap_or(0),
                crashes: c.crashes.get(id).copied().unwrap_or(0),
                score: ground.score_of(*id),
                commands_dropped: s.commands_dropped,
                plans_missed: s.plans_missed,
            })
            .collect();
        PlantReport {
            schema: SCHEMA_VERSION,
            sim_time_s: self.t,
            wall_time_s: 0.0,
            ticks: self.tick,
            missed_ticks: c.missed.values().sum(),
            collisions: c.collisions,
            min_separation_m: ground_world::min_option(
                self.worlds.air.world.stats().min_separation_m,
                ground.min_separation_m(),
            ),
            est_rmse_m: finite(self.scorer.est_rmse()),
            track_rmse_m: finite(self.scorer.track_rmse()),
            track_rmse_reported_m: finite(self.scorer.reported_track_rmse()),
            agents,
            malformed: 0,
            rejected: BTreeMap::new(),
            clamped_commands: 0,
            finished,
            latency_us: None,
            score: ground.total_score(),
            tick_compute_us: None,
            lost_agents: self.lost.iter().copied().collect(),
        }
    }
}
