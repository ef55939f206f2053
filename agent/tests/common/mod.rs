//! The closed loop shared by the flight tests: the real [`Onboard`] on the
//! TRUE state against the plant's own pure loop ([`Plant`]: RK4 at the
//! scenario's physics rate, motor lag, the scenario's world boxes and
//! contact checks), in lockstep at the control rate, without the network;
//! [`ground`] is the same loop for a ground robot.

// Each test file that includes this module uses part of it.
#![allow(dead_code)]
pub mod ground;

use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;
use swarm_agent::onboard::Onboard;
use swarm_agent::planner::PlannerPort;
use swarm_core::scenario::{EstimatorKind, Scenario};
use swarm_core::vehicle::{default_vehicle_dir, MultirotorParams, VehicleSpec};
use swarm_plant::plant::{load_vehicle_specs, Plant, PlantOptions, TickInput};
use swarm_proto::agent_to_plant::ActuatorCommand;
use swarm_proto::plant::EventKind;

/// A shipped scenario of `deploy/scenarios/`.
pub fn scenario(name: &str) -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// A shipped multirotor of `sim-plant/vehicles/`.
pub fn vehicle(name: &str) -> MultirotorParams {
    VehicleSpec::shipped_multirotor(name).expect("a shipped vehicle")
}

/// One control tick of a run.
pub struct Tick {
    pub t: f64,
    /// True position, m, and attitude.
    pub p: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    /// The published mode.
    pub mode: String,
    /// The reference position, m, when there is one.
    pub p_ref: Option<Vector3<f64>>,
    /// New contacts with world boxes during the physics steps after this tick.
    pub obstacle_contacts: usize,
}

impl Tick {
    /// `|p − p_ref|`, m (NaN without a reference).
    pub fn err(&self) -> f64 {
        self.p_ref.map(|r| (self.p - r).norm()).unwrap_or(f64::NAN)
    }
}

/// Fly the scenario's first vehicle with the onboard software on the true state.
pub fn fly_on_truth(sc: &Scenario) -> Vec<Tick> {
    fly_on_truth_with(sc, |_, _| {}).0
}

/// [`fly_on_truth`], calling `before_tick(t, onboard)` before every tick
/// (to send operator commands as the node would); returns the onboard too.
///
/// The loop is the plant's own ([`Plant::frames`], [`Plant::tick`]) with
/// the scenario cut to its first vehicle, which runs the `truth`
/// estimator: the frames carry the true state at the tick.
pub fn fly_on_truth_with(
    sc: &Scenario,
    mut before_tick: impl FnMut(f64, &mut Onboard),
) -> (Vec<Tick>, Onboard) {
    let mut sc = sc.clone();
    sc.vehicles.truncate(1);
    sc.vehicles[0].estimator = EstimatorKind::Truth;
    let entry = sc.vehicles[0].clone();
    let params = vehicle(&entry.vehicle);
    let mut onboard = Onboard::new(&sc, &entry, params.clone()).unwrap();
    let specs = load_vehicle_specs(&sc, &default_vehicle_dir()).unwrap();
    let mut plant = Plant::new(&sc, &specs, PlantOptions::default()).unwrap();
    plant.admit_join(entry.id, specs[0].name()).unwrap();
    plant.join(entry.id).entered.unwrap();
    let ticks = (sc.duration_s / plant.dt()).round() as u64;
    let mut log = Vec::new();
    // plans off the loop as the node runs them, waiting for each due plan
    // as long as it takes (the run is then the same on any machine)
    let mut planner = PlannerPort::new(std::time::Duration::from_secs(3600));
    for _ in 0..ticks {
        let t = plant.time();
        let s = plant.world().body(entry.id).unwrap().state;
        let frame = plant.frames([entry.id]).pop().expect("a frame");
        assert!(
            frame.truth.is_some(),
            "the truth estimator gets the true state"
        );
        before_tick(t, &mut onboard);
        planner.before_step(&mut onboard, t);
        let out = onboard.step(&frame);
        planner.after_step(&mut onboard);
        assert!(
            matches!(out.command, ActuatorCommand::Rotors { .. }),
            "a multirotor onboard sent a non-rotor command: {:?}",
            out.command
        );
        let (mode, p_ref) = (
            out.telemetry.mode.clone(),
            out.telemetry.p_ref.map(Vector3::from),
        );
        let done = plant.tick(&TickInput::answered([(
            entry.id,
            out.command,
            out.telemetry,
        )]));
        let obstacle_contacts = done
            .events
            .iter()
            .filter(|e| matches!(e.event, EventKind::ObstacleContact { .. }))
            .count();
        log.push(Tick {
            t,
            p: s.p,
            q: s.q,
            mode,
            p_ref,
            obstacle_contacts,
        });
    }
    (log, onboard)
}
