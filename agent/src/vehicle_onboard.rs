//! The onboard software of whichever vehicle kind the agent drives, chosen
//! from the vehicle file's `kind`: [`Onboard`] for multirotors,
//! [`GroundOnboard`] for differential-drive robots. Both answer a sensor
//! frame with one [`TickOutput`].

use crate::ground_onboard::GroundOnboard;
use crate::onboard::{Onboard, TickOutput};
use swarm_core::scenario::{Scenario, VehicleEntry};
use swarm_core::vehicle::VehicleSpec;
use swarm_formation::mission::FormationMission;
use swarm_multirotor::estimation::FilterStats;
use swarm_proto::operator::CommandKind;
use swarm_proto::plant_to_agent::SensorFrame;

pub enum VehicleOnboard {
    Multirotor(Box<Onboard>),
    Ground(Box<GroundOnboard>),
}

impl VehicleOnboard {
    pub fn new(
        scenario: &Scenario,
        entry: &VehicleEntry,
        spec: VehicleSpec,
    ) -> Result<Self, String> {
        match spec {
            VehicleSpec::Multirotor(m) => Onboard::new(scenario, entry, m)
                .map(|o| Self::Multirotor(Box::new(o)))
                .map_err(|e| e.to_string()),
            VehicleSpec::DiffDrive(d) => GroundOnboard::new(scenario, entry, d)
                .map(|o| Self::Ground(Box::new(o)))
                .map_err(|e| e.to_string()),
        }
    }

    pub fn step(&mut self, frame: &SensorFrame) -> TickOutput {
        match self {
            Self::Multirotor(o) => o.step(frame),
            Self::Ground(o) => o.step(frame),
        }
    }

    /// The multirotor UKF's counters, when it is the estimator.
    pub fn filter_stats(&self) -> Option<FilterStats> {
        match self {
            Self::Multirotor(o) => o.filter_stats(),
            Self::Ground(_) => None,
        }
    }

    pub fn command(
        &mut self,
        at_t: Option<f64>,
        cmd: CommandKind,
    ) -> Result<(), swarm_proto::plausible::Refusal> {
        match self {
            Self::Multirotor(o) => o.command(at_t, cmd),
            Self::Ground(o) => o.command(at_t, cmd).map_err(|e| {
                swarm_proto::plausible::Refusal::new(swarm_proto::RejectClass::Invalid, e)
            }),
        }
    }

    /// Queued commands dropped by the operator's stop-class commands and
    /// health landings (ground robots queue none).
    pub fn dropped_commands(&self) -> u64 {
        match self {
            Self::Multirotor(o) => o.dropped_commands(),
            Self::Ground(_) => 0,
        }
    }

    /// An incident report (multirotors only).
    pub fn incident(
        &mut self,
        inc: &swarm_proto::operator::Incident,
        coordinator_alive: bool,
    ) -> Result<(), String> {
        match self {
            Self::Multirotor(o) => o.incident(inc, coordinator_alive),
            Self::Ground(_) => Err("ground robots do not answer incidents".into()),
        }
    }

    /// The formation behaviour (multirotors only; ground robots keep to
    /// their strategy and take no part in formations).
    pub fn formation(&self) -> Option<&FormationMission> {
        match self {
            Self::Multirotor(o) => Some(o.formation()),
            Self::Ground(_) => None,
        }
    }

    pub fn formation_mut(&mut self) -> Option<&mut FormationMission> {
        match self {
            Self::Multirotor(o) => Some(o.formation_mut()),
            Self::Ground(_) => None,
        }
    }
}
