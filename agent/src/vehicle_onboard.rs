//! The onboard software of whichever vehicle kind the agent drives, behind
//! one trait, [`VehicleSoftware`]: [`Onboard`] for multirotors,
//! [`GroundOnboard`] for differential-drive robots, chosen by
//! [`for_vehicle`] from the vehicle file's `kind`. Each answers a sensor
//! frame with one [`TickOutput`].

use crate::ground_onboard::GroundOnboard;
use crate::onboard::Onboard;
use crate::planner::{Collected, PlanTicket};
use swarm_core::scenario::{Scenario, VehicleEntry};
use swarm_core::vehicle::VehicleSpec;
use swarm_formation::mission::FormationMission;
use swarm_multirotor::estimation::FilterStats;
use swarm_proto::agent_state::AgentState;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::operator::{CommandKind, Incident};
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::Refusal;
use swarm_proto::RejectClass;

/// What one tick produced.
#[derive(Debug, Clone)]
pub struct TickOutput {
    pub command: ActuatorCommand,
    pub telemetry: Telemetry,
    /// The public state (CONTRACT key), when an estimate exists.
    pub state: Option<AgentState>,
    /// The anonymous formation message to publish on the own cell's key
    /// (formation mode, behaviour steps only).
    pub neighbour: Option<NeighbourState>,
}

/// The onboard software of one vehicle: pure (no I/O, no clock), stepped by
/// the node once per lockstep tick.
pub trait VehicleSoftware: Send {
    /// One control tick.
    fn step(&mut self, frame: &SensorFrame) -> TickOutput;

    /// An operator command, to run at simulation time `at_t` (now if
    /// `None`); refused with its reason.
    fn command(&mut self, at_t: Option<f64>, cmd: CommandKind) -> Result<(), Refusal>;

    /// The multirotor UKF's counters, when it is the estimator.
    fn filter_stats(&self) -> Option<FilterStats> {
        None
    }

    /// Queued commands dropped by the operator's stop-class commands and
    /// health landings.
    fn dropped_commands(&self) -> u64 {
        0
    }

    /// An incident report.
    fn incident(&mut self, _inc: &Incident, _coordinator_alive: bool) -> Result<(), String> {
        Err("this vehicle does not answer incidents".into())
    }

    /// The formation behaviour, for vehicles that fly formations.
    fn formation(&self) -> Option<&FormationMission> {
        None
    }

    fn formation_mut(&mut self) -> Option<&mut FormationMission> {
        None
    }

    /// Plans asked for in the last step, for the planner worker
    /// ([`crate::planner`]).
    fn take_plan_requests(&mut self) -> Vec<PlanTicket> {
        Vec::new()
    }

    /// The pending plan's ticket, when it is due at simulation time `t`.
    fn plan_due(&self, _t: f64) -> Option<u64> {
        None
    }

    /// The collected outcome of a due plan, before the step of its tick.
    fn deliver_plan(&mut self, _ticket: u64, _outcome: Collected, _t: f64) {}

    /// Plans refused for missing their deadline.
    fn plans_missed(&self) -> u64 {
        0
    }
}

/// The onboard software for `spec`'s kind.
pub fn for_vehicle(
    scenario: &Scenario,
    entry: &VehicleEntry,
    spec: VehicleSpec,
) -> Result<Box<dyn VehicleSoftware>, String> {
    match spec {
        VehicleSpec::Multirotor(m) => Onboard::new(scenario, entry, m)
            .map(|o| Box::new(o) as Box<dyn VehicleSoftware>)
            .map_err(|e| e.to_string()),
        VehicleSpec::DiffDrive(d) => GroundOnboard::new(scenario, entry, d)
            .map(|o| Box::new(o) as Box<dyn VehicleSoftware>)
            .map_err(|e| e.to_string()),
    }
}

impl VehicleSoftware for Onboard {
    fn step(&mut self, frame: &SensorFrame) -> TickOutput {
        Onboard::step(self, frame)
    }

    fn command(&mut self, at_t: Option<f64>, cmd: CommandKind) -> Result<(), Refusal> {
        Onboard::command(self, at_t, cmd)
    }

    fn filter_stats(&self) -> Option<FilterStats> {
        Onboard::filter_stats(self)
    }

    fn dropped_commands(&self) -> u64 {
        Onboard::dropped_commands(self)
    }

    fn incident(&mut self, inc: &Incident, coordinator_alive: bool) -> Result<(), String> {
        Onboard::incident(self, inc, coordinator_alive)
    }

    fn formation(&self) -> Option<&FormationMission> {
        Some(Onboard::formation(self))
    }

    fn formation_mut(&mut self) -> Option<&mut FormationMission> {
        Some(Onboard::formation_mut(self))
    }

    fn take_plan_requests(&mut self) -> Vec<PlanTicket> {
        Onboard::take_plan_requests(self)
    }

    fn plan_due(&self, t: f64) -> Option<u64> {
        Onboard::plan_due(self, t)
    }

    fn deliver_plan(&mut self, ticket: u64, outcome: Collected, t: f64) {
        Onboard::deliver_plan(self, ticket, outcome, t)
    }

    fn plans_missed(&self) -> u64 {
        Onboard::plans_missed(self)
    }
}

/// Ground robots keep to their match strategy: no operator flight commands,
/// no incidents, no formations.
impl VehicleSoftware for GroundOnboard {
    fn step(&mut self, frame: &SensorFrame) -> TickOutput {
        GroundOnboard::step(self, frame)
    }

    fn command(&mut self, at_t: Option<f64>, cmd: CommandKind) -> Result<(), Refusal> {
        GroundOnboard::command(self, at_t, cmd).map_err(|e| Refusal::new(RejectClass::Invalid, e))
    }

    fn incident(&mut self, _inc: &Incident, _coordinator_alive: bool) -> Result<(), String> {
        Err("ground robots do not answer incidents".into())
    }
}
