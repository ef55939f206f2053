//! The closed loop shared by the flight tests: the real [`Onboard`] on the
//! TRUE state against the plant's world (RK4 at the scenario's physics
//! rate, motor lag, the scenario's world boxes and contact checks), in
//! lockstep at the control rate, without the network.

// Each test file that includes this module uses part of it.
#![allow(dead_code)]
use nalgebra::{UnitQuaternion, Vector3};
use std::path::Path;
use swarm_agent::onboard::Onboard;
use swarm_core::scenario::{EstimatorKind, Scenario};
use swarm_core::so3;
use swarm_core::vehicle::{default_vehicle_dir, MultirotorParams, VehicleSpec};
use swarm_plant::world::{initial_state, Event, World};
use swarm_proto::agent_to_plant::ActuatorCommand;
use swarm_proto::plant_to_agent::{SensorFrame, TruthSample};

/// A shipped scenario of `deploy/scenarios/`.
pub fn scenario(name: &str) -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// A shipped multirotor of `sim-plant/vehicles/`.
pub fn vehicle(name: &str) -> MultirotorParams {
    match VehicleSpec::resolve(name, &default_vehicle_dir()).expect("shipped vehicle") {
        VehicleSpec::Multirotor(m) => m,
        VehicleSpec::DiffDrive(_) => panic!("{name} is not a multirotor"),
    }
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
pub fn fly_on_truth_with(
    sc: &Scenario,
    mut before_tick: impl FnMut(f64, &mut Onboard),
) -> (Vec<Tick>, Onboard) {
    let mut entry = sc.vehicles[0].clone();
    entry.estimator = EstimatorKind::Truth;
    let params = vehicle(&entry.vehicle);
    let mut onboard = Onboard::new(sc, &entry, params.clone()).unwrap();
    let mut world = World::from_config(&sc.sim, &sc.world);
    world
        .add(entry.id, params.clone(), initial_state(&entry, &params))
        .unwrap();
    let dt_phys = 1.0 / sc.sim.physics_hz;
    let steps = (sc.sim.physics_hz / sc.sim.control_hz).round() as usize;
    let dt = dt_phys * steps as f64;
    let ticks = (sc.duration_s / dt).round() as u64;
    let mut log = Vec::new();
    for tick in 0..ticks {
        let t = tick as f64 * dt;
        let s = world.body(entry.id).unwrap().state;
        let mut frame = SensorFrame::new(entry.id, tick, t, dt);
        frame.truth = Some(TruthSample {
            t,
            p: s.p.into(),
            v: s.v.into(),
            q_wxyz: so3::quat_to_wxyz(&s.q),
            w: s.w.into(),
        });
        before_tick(t, &mut onboard);
        let out = onboard.step(&frame);
        let ActuatorCommand::Rotors { speeds_rad_s } = out.command else {
            panic!(
                "a multirotor onboard sent a non-rotor command: {:?}",
                out.command
            );
        };
        world.set_command(entry.id, speeds_rad_s).unwrap();
        let mut contacts = 0;
        for _ in 0..steps {
            contacts += world
                .step(dt_phys)
                .iter()
                .filter(|e| matches!(e, Event::ObstacleContact { .. }))
                .count();
        }
        log.push(Tick {
            t,
            p: s.p,
            q: s.q,
            mode: out.telemetry.mode.clone(),
            p_ref: out.telemetry.p_ref.map(Vector3::from),
            obstacle_contacts: contacts,
        });
    }
    (log, onboard)
}
