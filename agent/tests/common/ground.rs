//! The ground robot's closed loop on the plant's own pure loop
//! ([`Plant::frames`] / [`Plant::tick`] at the scenario's 1 kHz, the
//! `[[ground.tables]]` of the scenario), without the network: the ground
//! harnesses' counterpart of [`super::fly_on_truth_with`].

use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::scenario::Scenario;
use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};
use swarm_plant::ground::diff_drive::DiffDrive;
use swarm_plant::plant::{load_vehicle_specs, Plant, PlantOptions, TickInput, TickOut};
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::plant_to_agent::SensorFrame;

/// A shipped differential-drive robot of `sim-plant/vehicles/`.
pub fn diff_drive(name: &str) -> DiffDriveParams {
    match VehicleSpec::resolve(name, &default_vehicle_dir()).expect("shipped vehicle") {
        VehicleSpec::DiffDrive(d) => d,
        VehicleSpec::Multirotor(_) => panic!("{name} is not a ground robot"),
    }
}

/// One ground robot of a scenario on the plant loop: per control tick,
/// [`GroundLoop::frame`] (what its encoders and tower produced since the
/// last frame), then [`GroundLoop::tick`] with its motor voltages (one
/// physics step at 1 kHz).
pub struct GroundLoop {
    pub plant: Plant,
    pub id: u32,
}

impl GroundLoop {
    /// The plant of `sc` (its vehicles must be ground robots), with the
    /// agent of its first vehicle joined.
    pub fn new(sc: &Scenario) -> Self {
        let id = sc.vehicles[0].id;
        let specs = load_vehicle_specs(sc, &default_vehicle_dir()).unwrap();
        let mut plant = Plant::new(sc, &specs, PlantOptions::default()).unwrap();
        plant.admit_join(id, specs[0].name()).unwrap();
        plant.join(id).entered.unwrap();
        Self { plant, id }
    }

    /// The robot's sensor frame of the current tick.
    pub fn frame(&mut self) -> SensorFrame {
        self.plant.frames([self.id]).pop().expect("a ground frame")
    }

    /// Close the tick with the robot holding `voltage_v` (left, right), V,
    /// and its `telemetry` when it has one to score.
    pub fn tick(&mut self, voltage_v: [f64; 2], telemetry: Option<Telemetry>) -> TickOut {
        let mut input = TickInput::default();
        input
            .commands
            .insert(self.id, ActuatorCommand::Wheels { voltage_v });
        if let Some(t) = telemetry {
            input.telemetry.insert(self.id, t);
        }
        self.plant.tick(&input)
    }

    /// The robot's drive model: true pose and footprint in its table's
    /// coordinates, encoders, contact counts.
    pub fn drive(&self) -> &DiffDrive {
        self.plant
            .ground()
            .drive(self.id)
            .expect("the ground robot")
    }
}
