//! The pure plant loop without the network: the same scenario, seed and
//! command source give the same sensor frames, telemetry rows, events and
//! report, bit for bit; another seed gives other sensor noise.
//!
//! The command source is deterministic and open loop: every multirotor
//! climbs at 1.05 × its hover rotor speed for 0.5 s (thrust 1.1025 × its
//! weight) and then holds hover speed; every ground robot holds 3 V on the
//! left wheel and 2 V on the right. Each agent reports its last motion
//! capture position (or its truth at the tick for ground robots) as its
//! estimate, so the scorer sees the sensor noise too.

use std::collections::BTreeMap;
use std::path::Path;
use swarm_core::scenario::Scenario;
use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};
use swarm_plant::plant::{load_vehicle_specs, Plant, PlantOptions, TickInput, TickOut};
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::plant::{EventKind, PlantReport};
use swarm_proto::plant_to_agent::SensorFrame;

fn shipped(name: &str) -> Scenario {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/scenarios")
        .join(format!("{name}.toml"));
    Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"))
}

/// Everything a run produced.
#[derive(Debug, PartialEq)]
struct Run {
    frames: Vec<SensorFrame>,
    ticks: Vec<TickOut>,
    report: PlantReport,
}

fn command(spec: &VehicleSpec, t: f64) -> ActuatorCommand {
    match spec {
        VehicleSpec::Multirotor(m) => {
            let h = m.hover_rotor_speed();
            let w = if t < 0.5 { 1.05 * h } else { h };
            ActuatorCommand::Rotors {
                speeds_rad_s: [w; 4],
            }
        }
        VehicleSpec::DiffDrive(_) => ActuatorCommand::Wheels {
            voltage_v: [3.0, 2.0],
        },
    }
}

/// Run `seconds` of `sc` with every scenario vehicle's agent joined.
fn run(sc: &Scenario, seconds: f64) -> Run {
    let specs = load_vehicle_specs(sc, &default_vehicle_dir()).unwrap();
    let mut plant = Plant::new(sc, &specs, PlantOptions::default()).unwrap();
    let kinds: BTreeMap<u32, &VehicleSpec> = sc.vehicles.iter().map(|e| e.id).zip(&specs).collect();
    for &id in kinds.keys() {
        plant.admit_join(id, kinds[&id].name()).unwrap();
        plant.join(id).entered.unwrap();
    }
    plant.start();
    let mut estimates: BTreeMap<u32, [f64; 3]> = BTreeMap::new();
    let (mut frames, mut ticks) = (Vec::new(), Vec::new());
    while plant.time() < seconds - 1e-9 && !plant.done() {
        let t = plant.time();
        let mut answers = Vec::new();
        for f in plant.frames(kinds.keys().copied()) {
            let est = match f.mocap.last() {
                Some(m) => m.p,
                None if f.encoder_ticks.is_some() => plant.observe(f.id).unwrap().p.into(),
                None => estimates.get(&f.id).copied().unwrap_or([0.0; 3]),
            };
            estimates.insert(f.id, est);
            let telemetry = Telemetry {
                p_est: est,
                p_var: [1e-6; 3],
                p_ref: Some([0.0, 0.0, 1.0]),
                mode: "track".into(),
                commands_dropped: 0,
                plans_missed: 0,
            };
            answers.push((f.id, command(kinds[&f.id], t), telemetry));
            frames.push(f);
        }
        ticks.push(plant.tick(&TickInput::answered(answers)));
    }
    Run {
        frames,
        ticks,
        report: plant.report(true),
    }
}

#[test]
fn the_same_scenario_and_seed_give_the_same_run() {
    let sc = shipped("circle");
    let a = run(&sc, 2.0);
    assert_eq!(a.frames.len(), 400);
    assert_eq!(a, run(&sc, 2.0));
    // The climb really happened: the vehicle lifted off the ground and is
    // above its start (1.1025 × weight for 0.5 s, less the motor spin-up).
    let events: Vec<&EventKind> = a
        .ticks
        .iter()
        .flat_map(|t| &t.events)
        .map(|e| &e.event)
        .collect();
    assert_eq!(events, vec![&EventKind::Liftoff { id: 0 }]);
    let z = a.report.agents[0].final_p[2];
    assert!((0.05..0.5).contains(&z), "z {z}");
    // Another seed: other sensor noise, the same physics.
    let mut other = sc.clone();
    other.sim.seed ^= 1;
    let b = run(&other, 2.0);
    assert_ne!(a.frames, b.frames);
    assert_eq!(a.report.agents[0].final_p, b.report.agents[0].final_p);
}

#[test]
fn a_mixed_air_and_ground_run_is_reproducible() {
    let sc = shipped("mixed");
    let a = run(&sc, 1.0);
    assert_eq!(a.ticks.len(), 1000);
    assert_eq!(a, run(&sc, 1.0));
    // Both kinds were simulated: the robots' encoders counted wheel turns,
    // the multirotors lifted off.
    let ticks = a.frames.iter().rev().find_map(|f| f.encoder_ticks).unwrap();
    assert!(ticks[0] > ticks[1] && ticks[1] > 0, "{ticks:?}");
    let liftoffs = a
        .ticks
        .iter()
        .flat_map(|t| &t.events)
        .filter(|e| matches!(e.event, EventKind::Liftoff { .. }))
        .count();
    assert_eq!(liftoffs, 2);
}
