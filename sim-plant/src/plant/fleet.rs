//! The two kinds of world of a run behind one interface: the multirotors of
//! [`World`] with their sensor suites ([`AirFleet`]) and the wheeled robots
//! of [`GroundWorld`]. [`Worlds::fleet`] is the one place that decides which
//! of the two simulates a vehicle; the plant loop talks to both through
//! [`Fleet`].

use crate::ground_world::{self, GroundEvent, GroundWorld};
use crate::multirotor::MultirotorState;
use crate::sensors::SensorSuite;
use crate::wind::WindField;
use crate::world::{Event as WorldEvent, World, WorldError};
use nalgebra::Vector3;
use std::collections::BTreeMap;
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_proto::agent_to_plant::ActuatorCommand;
use swarm_proto::plant_to_agent::{SensorFrame, TruthSample};

/// The true state of a vehicle at a tick, as the scorer and the telemetry
/// rows see it (world frame, SI units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Position, m.
    pub p: Vector3<f64>,
    /// Velocity, m/s.
    pub v: [f64; 3],
    /// Roll, pitch, yaw (Z-Y-X Euler angles), rad.
    pub rpy: [f64; 3],
    /// Whether the agent's reference and its dropped-command count are
    /// scored: the multirotor contract; ground robots report neither.
    pub scores_reference: bool,
}

/// What the plant loop needs of the vehicles of one kind of world.
pub trait Fleet {
    /// The command a vehicle holds before its agent's first answer: motors
    /// off (rotors stopped, wheel voltages zero).
    fn idle_command(&self) -> ActuatorCommand;
    /// Whether `cmd` is of the kind this world's vehicles take.
    fn fits(&self, cmd: &ActuatorCommand) -> bool;
    /// Hold `cmd` on vehicle `id` until the next one (a command of the
    /// other kind, or for a vehicle not simulated, is ignored).
    fn hold(&mut self, id: u32, cmd: &ActuatorCommand);
    /// The sensor frame of tick `tick` (time `t`, control period `dt`, s)
    /// for vehicle `id`, holding what its sensors produced since the last
    /// frame; `None` when the vehicle is not simulated.
    fn frame(&mut self, id: u32, tick: u64, t: f64, dt: f64) -> Option<SensorFrame>;
    /// The true state of vehicle `id` now; `None` when it is not simulated.
    fn observe(&self, id: u32) -> Option<Observation>;
}

/// A multirotor's plant-side extras beside its body in the [`World`].
#[derive(Debug, Clone)]
pub struct Flyer {
    /// Its agent runs the `truth` estimator: frames carry the true state.
    pub truth_to_agent: bool,
    pub sensors: SensorSuite,
    /// Samples taken since the last frame was sent.
    pub pending: SensorFrame,
    /// Where the vehicle (re-)enters the world when its agent joins after
    /// a `spawn = false` start or a departure: its scenario start.
    pub start: (MultirotorParams, MultirotorState),
}

/// The multirotors: the rigid-body [`World`], every vehicle's sensors and
/// the wind they fly in.
#[derive(Debug, Clone)]
pub struct AirFleet {
    pub world: World,
    flyers: BTreeMap<u32, Flyer>,
    /// The scenario's wind (`None`: still air, nothing is drawn).
    pub wind: Option<WindField>,
}

impl AirFleet {
    pub fn new(world: World, wind: Option<WindField>) -> Self {
        Self {
            world,
            flyers: BTreeMap::new(),
            wind,
        }
    }

    /// Set every vehicle's wind for the physics step starting at `t_s`.
    fn blow(&mut self, t_s: f64) {
        let Some(field) = &mut self.wind else {
            return;
        };
        for id in self.flyers.keys() {
            if let Some(body) = self.world.body_mut(*id) {
                if let Some(w) = field.step(*id, t_s) {
                    body.disturbance.wind_world = w;
                }
            }
        }
    }

    pub fn insert(&mut self, id: u32, flyer: Flyer) {
        self.flyers.insert(id, flyer);
    }

    /// Put vehicle `id` at its scenario start if it has no body in the world.
    pub fn enter(&mut self, id: u32) -> Result<(), WorldError> {
        if self.world.body(id).is_some() {
            return Ok(());
        }
        match self.flyers.get(&id) {
            Some(f) => self.world.add(id, f.start.0.clone(), f.start.1),
            None => Ok(()),
        }
    }

    /// Sample every vehicle's sensors after physics step `k` (its state
    /// at `t = k · dt_physics`) into its pending frame.
    pub fn sample(&mut self, k: u64) {
        for (id, f) in self.flyers.iter_mut() {
            if let Some(b) = self.world.body(*id) {
                f.sensors.sample_body(k, b, &mut f.pending);
            }
        }
    }
}

impl Fleet for AirFleet {
    fn idle_command(&self) -> ActuatorCommand {
        ActuatorCommand::Rotors {
            speeds_rad_s: [0.0; 4],
        }
    }

    fn fits(&self, cmd: &ActuatorCommand) -> bool {
        matches!(cmd, ActuatorCommand::Rotors { .. })
    }

    fn hold(&mut self, id: u32, cmd: &ActuatorCommand) {
        if let ActuatorCommand::Rotors { speeds_rad_s } = *cmd {
            let _ = self.world.set_command(id, speeds_rad_s);
        }
    }

    fn frame(&mut self, id: u32, tick: u64, t: f64, dt: f64) -> Option<SensorFrame> {
        let f = self.flyers.get_mut(&id)?;
        let state = self.world.body(id)?.state;
        let mut frame = std::mem::replace(&mut f.pending, SensorFrame::new(id, tick, t, dt));
        frame.tick = tick;
        frame.t = t;
        if f.truth_to_agent {
            frame.truth = Some(TruthSample {
                t,
                p: state.p.into(),
                v: state.v.into(),
                q_wxyz: so3::quat_to_wxyz(&state.q),
                w: state.w.into(),
            });
        }
        Some(frame)
    }

    fn observe(&self, id: u32) -> Option<Observation> {
        let s = &self.world.body(id)?.state;
        let (roll, pitch, yaw) = so3::euler_rpy(&s.q);
        Some(Observation {
            p: s.p,
            v: s.v.into(),
            rpy: [roll, pitch, yaw],
            scores_reference: true,
        })
    }
}

impl Fleet for GroundWorld {
    fn idle_command(&self) -> ActuatorCommand {
        ActuatorCommand::Wheels {
            voltage_v: [0.0; 2],
        }
    }

    fn fits(&self, cmd: &ActuatorCommand) -> bool {
        matches!(cmd, ActuatorCommand::Wheels { .. })
    }

    fn hold(&mut self, id: u32, cmd: &ActuatorCommand) {
        if let ActuatorCommand::Wheels { voltage_v } = *cmd {
            let _ = self.set_command(id, voltage_v);
        }
    }

    fn frame(&mut self, id: u32, tick: u64, t: f64, dt: f64) -> Option<SensorFrame> {
        if !self.contains(id) {
            return None;
        }
        let mut frame = SensorFrame::new(id, tick, t, dt);
        self.fill_frame(id, &mut frame);
        Some(frame)
    }

    fn observe(&self, id: u32) -> Option<Observation> {
        let gt = self.truth(id)?;
        Some(Observation {
            p: Vector3::from(gt.p),
            v: gt.v,
            rpy: [0.0, 0.0, gt.yaw_rad],
            scores_reference: false,
        })
    }
}

/// Both worlds of a run.
#[derive(Debug, Clone)]
pub struct Worlds {
    pub air: AirFleet,
    pub ground: GroundWorld,
}

impl Worlds {
    /// The world that simulates vehicle `id`: the ground world for the
    /// ground robots in it, the air world for every other id.
    pub fn fleet(&self, id: u32) -> &dyn Fleet {
        if self.ground.contains(id) {
            &self.ground
        } else {
            &self.air
        }
    }

    /// [`Worlds::fleet`], mutable.
    pub fn fleet_mut(&mut self, id: u32) -> &mut dyn Fleet {
        if self.ground.contains(id) {
            &mut self.ground
        } else {
            &mut self.air
        }
    }

    /// Remove vehicle `id` from whichever world holds it.
    pub fn remove(&mut self, id: u32) {
        let _ = self.air.world.remove(id);
        self.ground.remove(id);
    }

    /// One physics step of `dt` s ending at `t_end` s: the multirotors (RK4,
    /// contacts, in the wind of the step), then the ground robots against
    /// the multirotors' new positions, then the multirotors' sensors.
    /// Returns the ground events and the air events of the step.
    pub fn step(&mut self, t_end: f64, dt: f64) -> (Vec<GroundEvent>, Vec<WorldEvent>) {
        self.air.blow(t_end - dt);
        let air_events = self.air.world.step(dt);
        let ground_events = if self.ground.is_empty() {
            Vec::new()
        } else {
            self.ground
                .step(t_end, dt, &ground_world::aerial(&self.air.world))
        };
        let k = self.air.world.steps();
        self.air.sample(k);
        (ground_events, air_events)
    }
}
