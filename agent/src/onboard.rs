//! The onboard software of one quadrotor, composed from the pure modules:
//! estimator → mission/reference → controller → motor commands.
//!
//! [`Onboard::step`] is called once per sensor frame (the lockstep tick) and
//! is a pure function of its inputs and its own state: the node only moves
//! bytes. Mission steps of the scenario are queued with their simulation
//! times; operator commands arrive through [`Onboard::command`].

use crate::command_limits::CommandLimits;
use crate::command_queue::{self, CommandQueue, Origin, Queued};
use crate::mission::{self, Built, NotBuilt, PlanJob, Planned, ReferenceContext, Step};
use crate::planner::{Collected, PlanTicket};
use crate::rapid_response::RapidResponse;
use crate::vehicle_onboard::TickOutput;
use nalgebra::Vector3;
use swarm_core::command_rules;
use swarm_core::scenario::{EstimatorKind, PlanningConfig, Scenario, VehicleEntry};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_formation::mission::{FormationMission, FormationRequest};
use swarm_formation::FormationConfig;
use swarm_multirotor::control::{
    ControlConfig, ControlError, Mode as ControlMode, Se3Gains, Supervisor, SupervisorConfig,
    VehicleState,
};
use swarm_multirotor::estimation::mocap::MocapEstimator;
use swarm_multirotor::estimation::onboard_ukf::UkfEstimator;
use swarm_multirotor::estimation::{FilterStats, Health};
use swarm_multirotor::reference::{Reference, RollTransition, Setpoint, Slot};
use swarm_proto::agent_state::AgentState;
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::operator::CommandKind;
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::Refusal;
use swarm_proto::trajectory::FlatOutputs;
use swarm_proto::{RejectClass, SCHEMA_VERSION};

/// Height below the ground the landing trajectory aims at, m, so that the
/// vehicle settles on the ground with a small downward push.
pub(crate) const LAND_TARGET_BELOW_GROUND_M: f64 = 0.05;
/// Below this estimated height after a landing the rotors are stopped, m.
const LANDED_HEIGHT_M: f64 = 0.03;
/// During a take-off the vehicle counts as on the ground (the disturbance
/// rejection is held at zero) until it is this far above its start, m.
const LIFTED_OFF_M: f64 = 0.05;
/// After the landing trajectory has ended, a vehicle whose estimated
/// vertical speed stays under `LANDED_SPEED_M_S` for `LANDED_SETTLE_S` is on
/// the ground even if the estimated height is not under `LANDED_HEIGHT_M`.
const LANDED_SETTLE_S: f64 = 1.0;
const LANDED_SPEED_M_S: f64 = 0.05;
/// Descent speed of a landing the estimator's health forces, m/s.
const HEALTH_LAND_SPEED_M_S: f64 = 0.4;
/// Largest number of operator commands waiting for their `at_t`.
pub const MAX_QUEUED_COMMANDS: usize = 1024;

/// The agent's flight mode. The published `mode` string is this mode's,
/// except while the controller supervisor is not tracking the reference:
/// then it is the supervisor's (`recover` or `hover`), see
/// [`Onboard::mode_str`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Started in the air (thrown, inverted): the supervisor recovers to
    /// hover; then the agent holds where hover was reached.
    Recover,
    Landed,
    Takeoff,
    Hover,
    Track,
    Land,
    /// The estimate became too uncertain for the mission: holding position
    /// on the best estimate (estimator health, [`Health::HoldPosition`]).
    Hold,
    /// Flying the formation behaviour.
    Formation,
    /// Flying the planned attitude segment of a roll pass (no position loop).
    Attitude,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Recover => "recover",
            Mode::Landed => "landed",
            Mode::Takeoff => "takeoff",
            Mode::Hover => "hover",
            Mode::Track => "track",
            Mode::Land => "land",
            Mode::Hold => "hold",
            Mode::Formation => "formation",
            Mode::Attitude => "attitude",
        }
    }
}

enum Estimator {
    Truth(Option<VehicleState>),
    Mocap(Box<MocapEstimator>),
    Ukf(Box<UkfEstimator>),
}

#[derive(Debug, thiserror::Error)]
pub enum OnboardError {
    #[error("controller: {0}")]
    Control(#[from] ControlError),
    #[error("estimator: {0}")]
    Estimation(#[from] swarm_multirotor::estimation::EstimationError),
    #[error("formation: {0}")]
    Formation(#[from] swarm_formation::FormationConfigError),
    #[error("scenario [formation] table: {0}")]
    FormationTable(String),
    #[error("scenario [control] table: {0}")]
    ControlTable(String),
}

pub struct Onboard {
    id: u32,
    params: MultirotorParams,
    start: Vector3<f64>,
    start_yaw: f64,
    estimator: Estimator,
    supervisor: Supervisor,
    control_mode: ControlMode,
    gains: Se3Gains,
    queue: CommandQueue,
    reference: Reference,
    mode: Mode,
    last_estimate: Option<VehicleState>,
    p_var: Vector3<f64>,
    rejected_commands: u64,
    formation: FormationMission,
    rapid: RapidResponse,
    /// Physical limits every operator command is checked against.
    limits: CommandLimits,
    /// The planning latency (`[planning]`).
    planning: PlanningConfig,
    /// The plan being computed off the loop, if any.
    pending_plan: Option<PendingPlan>,
    /// Plans asked for in the last step, for the node's planner worker.
    plan_outbox: Vec<PlanTicket>,
    next_plan_id: u64,
    plans_missed: u64,
}

/// A plan asked for and not yet in effect.
#[derive(Debug, Clone, Copy, PartialEq)]
struct PendingPlan {
    id: u64,
    due_s: f64,
    name: &'static str,
}

/// Time tolerance of a plan's due tick, s (ticks are at `k·dt`).
const PLAN_DUE_TOLERANCE_S: f64 = 1e-9;

/// The mission's commands for this agent, relative positions resolved
/// against its start ([`Scenario::commands_for`]), in time order.
pub fn mission_commands(scenario: &Scenario, entry: &VehicleEntry) -> Vec<(f64, CommandKind)> {
    scenario.commands_for(entry)
}

/// The formation fields of a [`CommandKind::Formation`].
fn formation_request(cmd: &CommandKind) -> Option<FormationRequest> {
    match cmd {
        CommandKind::Formation {
            shape,
            scale_m,
            center_m,
            yaw_rad,
            aspect,
            corner,
            leaders,
            path_to_m,
            speed_m_s,
        } => Some(FormationRequest {
            shape: *shape,
            scale_m: *scale_m,
            center_m: *center_m,
            yaw_rad: *yaw_rad,
            aspect: *aspect,
            corner: *corner,
            leaders: leaders.clone(),
            path_to_m: *path_to_m,
            speed_m_s: *speed_m_s,
        }),
        _ => None,
    }
}

/// The scenario's `[control]` table as a [`ControlConfig`] (defaults for
/// the keys it leaves out).
pub fn control_config(scenario: &Scenario) -> Result<ControlConfig, OnboardError> {
    use serde::Deserialize;
    ControlConfig::deserialize(toml::Value::Table(scenario.control.clone()))
        .map_err(|e| OnboardError::ControlTable(e.to_string()))
}

/// The scenario's `[formation]` table as a [`FormationConfig`] (defaults
/// for the keys it leaves out).
pub fn formation_config(scenario: &Scenario) -> Result<FormationConfig, OnboardError> {
    use serde::Deserialize;
    FormationConfig::deserialize(toml::Value::Table(scenario.formation.clone()))
        .map_err(|e| OnboardError::FormationTable(e.to_string()))
}

impl Onboard {
    pub fn new(
        scenario: &Scenario,
        entry: &VehicleEntry,
        params: MultirotorParams,
    ) -> Result<Self, OnboardError> {
        // The agent knows its vehicle only through its own model: the
        // vehicle file times the scenario's model error (never the plant's
        // switches); the rotor-drag feed-forward runs when that model has
        // rotor drag.
        let params = scenario.model_error_of(entry).apply(&params);
        let gains = Se3Gains {
            drag_feedforward: params.k_d_kg_per_rad > 0.0 || params.k_z_kg_per_rad > 0.0,
            disturbance: control_config(scenario)?.disturbance,
            ..Se3Gains::default()
        };
        let mut supervisor = Supervisor::new(
            &params,
            SupervisorConfig {
                se3: gains,
                ..SupervisorConfig::default()
            },
        )?;
        // a vehicle starting in the air starts with its rotors at hover
        // speed (as the plant does, see `VehicleEntry::starts_airborne`)
        // and in recovery; on the ground it is landed, rotors stopped
        let airborne = entry.starts_airborne();
        if airborne {
            supervisor
                .motor_lag()
                .reset([params.hover_rotor_speed(); 4]);
        }
        let estimator = match entry.estimator {
            EstimatorKind::Truth => Estimator::Truth(None),
            EstimatorKind::Mocap => {
                Estimator::Mocap(Box::new(MocapEstimator::new(&scenario.sensors)))
            }
            EstimatorKind::Ukf => Estimator::Ukf(Box::new(UkfEstimator::new(
                &scenario.sensors,
                &scenario.estimation,
            )?)),
        };
        Ok(Self {
            id: entry.id,
            start: Vector3::from(entry.p),
            start_yaw: entry.yaw,
            estimator,
            supervisor,
            control_mode: ControlMode::Recover,
            gains,
            queue: CommandQueue::with_mission(mission_commands(scenario, entry)),
            reference: Reference::Idle,
            mode: if airborne {
                Mode::Recover
            } else {
                Mode::Landed
            },
            last_estimate: None,
            p_var: Vector3::zeros(),
            rejected_commands: 0,
            formation: FormationMission::new(entry.id, formation_config(scenario)?)?,
            rapid: RapidResponse::default(),
            limits: CommandLimits::new(scenario, Some(&params)),
            params,
            planning: scenario.planning,
            pending_plan: None,
            plan_outbox: Vec::new(),
            next_plan_id: 0,
            plans_missed: 0,
        })
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The published mode: the supervisor's while it is not tracking the
    /// reference (`recover`, or `hover` on its way to the reference),
    /// otherwise the agent's.
    pub fn mode_str(&self) -> &'static str {
        match (self.mode, self.control_mode) {
            (Mode::Landed, _) => Mode::Landed.as_str(),
            (_, ControlMode::Recover) => ControlMode::Recover.as_str(),
            (Mode::Hover | Mode::Recover, ControlMode::Hover) => Mode::Hover.as_str(),
            (_, ControlMode::Hover) => ControlMode::Hover.as_str(),
            (m, ControlMode::Track | ControlMode::Attitude) => m.as_str(),
        }
    }

    /// The supervisor's mode.
    pub fn control_mode(&self) -> ControlMode {
        self.control_mode
    }

    /// The formation mode (the node feeds it neighbour messages).
    pub fn formation_mut(&mut self) -> &mut FormationMission {
        &mut self.formation
    }

    pub fn formation(&self) -> &FormationMission {
        &self.formation
    }

    pub fn rejected_commands(&self) -> u64 {
        self.rejected_commands
    }

    /// Queue an operator command (`at_t` in simulation time; `None` = next
    /// tick) once it passed the physical limits ([`crate::command_limits`],
    /// from where the vehicle is now) and [`command_rules::validate`]; a refused
    /// command changes nothing.
    pub fn command(&mut self, at_t: Option<f64>, cmd: CommandKind) -> Result<(), Refusal> {
        let from: [f64; 3] = self.here().0.into();
        let checked = self
            .limits
            .check_at(at_t)
            .and_then(|()| self.limits.check(&cmd, from))
            .and_then(|()| {
                command_rules::validate(&cmd).map_err(|e| Refusal::new(RejectClass::OutOfRange, e))
            })
            .and_then(|()| {
                if self.queue.len() >= MAX_QUEUED_COMMANDS {
                    Err(Refusal::new(
                        RejectClass::TooLarge,
                        format!("{MAX_QUEUED_COMMANDS} commands already queued"),
                    ))
                } else {
                    Ok(())
                }
            });
        if let Err(e) = checked {
            self.rejected_commands += 1;
            return Err(e);
        }
        if matches!(cmd, CommandKind::FollowTrajectory { .. }) {
            // the coordinator's answer to a pending incident
            self.rapid.on_assignment();
        }
        let at = at_t.unwrap_or(f64::NEG_INFINITY);
        self.queue.push(at, Origin::Operator, cmd);
        Ok(())
    }

    fn update_estimate(&mut self, frame: &SensorFrame) {
        match &mut self.estimator {
            Estimator::Truth(last) => {
                if let Some(tr) = &frame.truth {
                    if let Some(q) = so3::quat_from_wxyz(tr.q_wxyz) {
                        *last = Some(VehicleState {
                            p: tr.p.into(),
                            v: tr.v.into(),
                            q,
                            w: tr.w.into(),
                        });
                    }
                }
                self.last_estimate = *last;
                self.p_var = Vector3::zeros();
            }
            Estimator::Mocap(est) => {
                // merge IMU and mocap samples in time order; at equal stamps
                // propagate first, so the update applies to the state at its time
                let (mut i, mut m) = (0, 0);
                while i < frame.imu.len() || m < frame.mocap.len() {
                    let take_mocap = m < frame.mocap.len()
                        && (i >= frame.imu.len() || frame.mocap[m].t < frame.imu[i].t);
                    if take_mocap {
                        est.mocap(&frame.mocap[m]);
                        m += 1;
                    } else {
                        est.imu(&frame.imu[i]);
                        i += 1;
                    }
                }
                if let Some(e) = est.estimate() {
                    self.last_estimate = Some(VehicleState {
                        p: e.p,
                        v: e.v,
                        q: e.q,
                        w: e.w,
                    });
                    self.p_var = e.p_var;
                }
            }
            Estimator::Ukf(ukf) => {
                ukf.feed(frame);
                if let Some(e) = ukf.estimate() {
                    self.last_estimate = Some(VehicleState {
                        p: e.p,
                        v: e.v,
                        q: e.q,
                        w: e.omega_body_rad_s,
                    });
                    self.p_var = e.pos_sigma_m.component_mul(&e.pos_sigma_m);
                }
            }
        }
    }

    /// The UKF's counters (accepted, gated, late) when it is the estimator.
    pub fn filter_stats(&self) -> Option<FilterStats> {
        match &self.estimator {
            Estimator::Ukf(u) => Some(*u.stats()),
            _ => None,
        }
    }

    /// React to the estimator's health (issue: onboard estimation): hold
    /// position on the best estimate when the position uncertainty passes
    /// the hold bound, land when it passes the land bound, resume hovering
    /// when it is back under the hold bound. Queued mission steps are
    /// dropped on entering `hold`: their times have no meaning any more.
    fn supervise_health(&mut self, t: f64) {
        let Estimator::Ukf(ukf) = &self.estimator else {
            return;
        };
        if ukf.estimate().is_none() || matches!(self.mode, Mode::Landed) {
            return;
        }
        let health = ukf.health();
        match (health, self.mode) {
            (Health::Land, Mode::Land) => {}
            (Health::Land, _) => {
                // the ordinary landing, from the current reference point,
                // at a descent speed of HEALTH_LAND_SPEED_M_S
                let z = self.anchor(t).0.z;
                let duration = ((z + LAND_TARGET_BELOW_GROUND_M) / HEALTH_LAND_SPEED_M_S).max(1.0);
                tracing::warn!(
                    id = self.id,
                    t,
                    sigma_m = self.p_var.max().sqrt(),
                    "position too uncertain: landing"
                );
                self.drop_queue(None, "health landing", t);
                self.apply(
                    CommandKind::Land {
                        duration_s: duration,
                    },
                    t,
                );
            }
            (Health::HoldPosition, Mode::Takeoff | Mode::Hover | Mode::Track) => {
                let (p, yaw) = self.here();
                tracing::warn!(
                    id = self.id,
                    t,
                    sigma_m = self.p_var.max().sqrt(),
                    "position uncertain: holding"
                );
                self.cancel_plan("health hold", t);
                self.reference = Reference::Hold(FlatOutputs::hold(p, yaw));
                self.mode = Mode::Hold;
                self.drop_queue(None, "health hold", t);
            }
            (Health::Nominal, Mode::Hold) => {
                tracing::info!(id = self.id, t, "estimate healthy again: hovering");
                self.mode = Mode::Hover;
            }
            _ => {}
        }
    }

    /// An incident report (rapid response): answered by the coordinator's
    /// CAPT line when it is up, else (or if no line comes) by the local
    /// stand-off formation; see [`crate::rapid_response`].
    pub fn incident(
        &mut self,
        inc: &swarm_proto::operator::Incident,
        coordinator_alive: bool,
    ) -> Result<(), String> {
        if !matches!(
            self.mode,
            Mode::Hover | Mode::Track | Mode::Formation | Mode::Takeoff
        ) {
            return Err(format!("incident ignored in mode {}", self.mode.as_str()));
        }
        self.rapid.on_incident(inc, self.id, coordinator_alive)
    }

    fn respond_to_incident(&mut self, t: f64) {
        if self.mode == Mode::Takeoff {
            return; // finish the takeoff first
        }
        if let Some(cmd) = self.rapid.poll(t) {
            tracing::info!(
                id = self.id,
                t,
                "incident: flying the stand-off positions on the local rules"
            );
            self.apply(cmd, t);
        }
    }

    /// Apply every queued command due at `t`.
    fn run_queue(&mut self, t: f64) {
        while let Some(next) = self.queue.front_due(t) {
            // a formation waits for a running takeoff to finish (an agent
            // started late gets both at once and must leave the ground first)
            if self.mode == Mode::Takeoff && matches!(next.command, CommandKind::Formation { .. }) {
                break;
            }
            let Some(q) = self.queue.pop_due(t) else {
                break;
            };
            if q.is_operator_stop() {
                self.operator_stop(q, t);
            } else {
                self.apply(q.command, t);
            }
        }
    }

    /// The priority rule ([`crate::command_queue`]): the operator's `land`
    /// or `hover` drops everything queued before it (and a pending incident
    /// response), then takes effect. A hold on the ground keeps the robot
    /// landed.
    fn operator_stop(&mut self, q: Queued, t: f64) {
        let why = format!("operator {}", command_queue::command_name(&q.command));
        self.drop_queue(Some(q.seq), &why, t);
        if self.rapid.cancel() {
            tracing::warn!(
                id = self.id,
                t,
                "pending incident response cancelled by the operator"
            );
        }
        if self.mode == Mode::Landed && matches!(q.command, CommandKind::Hover) {
            tracing::info!(
                id = self.id,
                t,
                "operator hold while landed: staying on the ground"
            );
            return;
        }
        self.apply(q.command, t);
    }

    /// Drop the queue (entries queued before `before_seq`, or all of it),
    /// logging what was dropped and why.
    fn drop_queue(&mut self, before_seq: Option<u64>, why: &str, t: f64) {
        let dropped = match before_seq {
            Some(seq) => self.queue.drop_queued_before(seq),
            None => self.queue.drop_all(),
        };
        if !dropped.is_empty() {
            tracing::warn!(
                id = self.id,
                t,
                by = why,
                count = dropped.len(),
                dropped = %command_queue::describe(&dropped),
                "queued commands dropped"
            );
        }
    }

    /// Commands dropped from the queue by the operator's stop-class
    /// commands and by health landings/holds, over the run.
    pub fn dropped_commands(&self) -> u64 {
        self.queue.dropped()
    }

    fn here(&self) -> (Vector3<f64>, f64) {
        match &self.last_estimate {
            Some(e) => (e.p, so3::yaw_of(&e.q)),
            None => (self.start, self.start_yaw),
        }
    }

    /// Where the vehicle is asked to be now: the current reference point, or
    /// the estimate when there is none.
    fn anchor(&self, t: f64) -> (Vector3<f64>, f64) {
        match self.reference.eval(t) {
            Some(f) => (f.p, f.yaw),
            None => self.here(),
        }
    }

    /// Make `cmd` the reference: the mission layer ([`crate::mission`])
    /// builds it from where the vehicle is asked to be now; a command that
    /// builds nothing keeps the current reference. A plan is asked for
    /// instead ([`Self::take_plan_requests`]) and takes effect when it is
    /// due; any other reference set meanwhile cancels it.
    fn apply(&mut self, cmd: CommandKind, t: f64) {
        if self.mode == Mode::Formation && !matches!(cmd, CommandKind::Formation { .. }) {
            self.formation.stop();
        }
        let name = cmd.type_name();
        let ctx = ReferenceContext {
            t_s: t,
            plan_at_s: t + self.planning.latency_s,
            anchor: self.anchor(t),
            here: self.here(),
            current: &self.reference,
            mode: self.mode,
        };
        let formation = &mut self.formation;
        let built = mission::build(cmd, &ctx, |cmd| {
            formation_request(cmd)
                .ok_or_else(|| "not a formation command".to_string())
                .and_then(|req| formation.start(t, &req))
        });
        match built {
            Ok(Step::Now(built)) => {
                self.cancel_plan(name, t);
                self.fly(built)
            }
            Ok(Step::Plan(job)) => self.request_plan(job, t),
            Err(why) => self.refused(&why),
        }
    }

    /// Ask for a plan: it starts at its `t0_s` (now plus the planning
    /// latency), from the reference state there; the vehicle keeps its
    /// current reference until then (a formation, whose slot cannot be
    /// known ahead, is left for a hold at the anchor, where the plan starts).
    fn request_plan(&mut self, job: PlanJob, t: f64) {
        self.cancel_plan(job.name(), t);
        if self.mode == Mode::Formation {
            let (p, yaw) = self.anchor(t);
            self.reference = Reference::Hold(FlatOutputs::hold(p, yaw));
            self.mode = Mode::Hover;
        }
        self.next_plan_id += 1;
        let (id, due_s, name) = (self.next_plan_id, job.t0_s(), job.name());
        tracing::info!(
            id = self.id,
            t,
            due_s,
            plan = name,
            "planning beside the control loop"
        );
        self.pending_plan = Some(PendingPlan { id, due_s, name });
        self.plan_outbox.push(PlanTicket {
            id,
            job,
            params: self.params.clone(),
        });
    }

    /// Drop the pending plan, if any: `by` set another reference first.
    fn cancel_plan(&mut self, by: &str, t: f64) {
        if let Some(p) = self.pending_plan.take() {
            tracing::warn!(
                id = self.id,
                t,
                plan = p.name,
                due_s = p.due_s,
                by,
                "pending plan cancelled"
            );
        }
    }

    /// Plans asked for since the last call, to be run off the loop.
    pub fn take_plan_requests(&mut self) -> Vec<PlanTicket> {
        std::mem::take(&mut self.plan_outbox)
    }

    /// The pending plan's ticket when it is due at `t` (the node collects
    /// it and calls [`Self::deliver_plan`] before the step of this tick).
    pub fn plan_due(&self, t: f64) -> Option<u64> {
        self.pending_plan
            .filter(|p| t + PLAN_DUE_TOLERANCE_S >= p.due_s)
            .map(|p| p.id)
    }

    /// The outcome of plan `ticket` at its due tick `t`: flown from now
    /// if it was made, refused (and counted) if it could not be made or
    /// missed its deadline; a ticket no longer pending is ignored.
    pub fn deliver_plan(&mut self, ticket: u64, outcome: Collected, t: f64) {
        let Some(p) = self.pending_plan.filter(|p| p.id == ticket) else {
            return;
        };
        self.pending_plan = None;
        match outcome {
            Collected::Done(f, waited_us) => {
                tracing::info!(
                    id = self.id,
                    t,
                    plan = p.name,
                    compute_ms = f.compute_us / 1e3,
                    waited_ms = waited_us / 1e3,
                    "plan due"
                );
                match f.result {
                    Ok(built) => self.fly(built),
                    Err(why) => self.refused(&why),
                }
            }
            Collected::Missed(waited_us) => {
                self.plans_missed += 1;
                self.rejected_commands += 1;
                tracing::warn!(
                    id = self.id,
                    t,
                    plan = p.name,
                    waited_ms = waited_us / 1e3,
                    "plan missed its deadline: refused, keeping the current reference"
                );
            }
        }
    }

    /// Plans refused for missing their deadline, over the run.
    pub fn plans_missed(&self) -> u64 {
        self.plans_missed
    }

    /// Fly a built reference.
    fn fly(&mut self, built: Built) {
        match built.planned {
            Some(Planned::Waypoints {
                segments,
                duration_s,
                snap_cost,
                max_rotor_speed_rad_s,
            }) => tracing::info!(
                id = self.id,
                segments,
                duration_s,
                snap_cost,
                max_rotor_speed_rad_s,
                "fly_waypoints planned"
            ),
            Some(Planned::RollPass {
                entry_s,
                entry_p_m,
                entry_v_m_s,
            }) => tracing::info!(
                id = self.id,
                entry_s,
                entry_p = ?entry_p_m,
                entry_v = ?entry_v_m_s,
                "roll_pass planned"
            ),
            None => {}
        }
        if built.motors_from_rest {
            // the rotors are stopped on the ground: restart the motor model from rest
            self.supervisor.motor_lag().reset([0.0; 4]);
        }
        self.reference = built.reference;
        self.mode = built.mode;
    }

    /// Log a command that built no reference, counting the rejections.
    fn refused(&mut self, why: &NotBuilt) {
        if why.is_rejection() {
            self.rejected_commands += 1;
        }
        let id = self.id;
        match why {
            NotBuilt::AlreadyAirborne => {
                tracing::warn!(id, "takeoff ignored: already airborne")
            }
            NotBuilt::OnTheGround => {}
            NotBuilt::Landed => {
                tracing::warn!(id, "command ignored while landed (take off first)")
            }
            NotBuilt::Waypoints(e) => {
                tracing::warn!(id, error = %e, "fly_waypoints rejected, keeping the current reference")
            }
            NotBuilt::Formation(e) => {
                tracing::warn!(id, reason = %e, "formation command rejected")
            }
            NotBuilt::RollPassNeedsHover(mode) => {
                tracing::warn!(id, mode = mode.as_str(), "roll_pass needs hover")
            }
            NotBuilt::RollPass(e) => tracing::warn!(id, error = %e, "roll_pass rejected"),
        }
    }

    /// Sequential composition of a roll pass
    /// ([`Reference::advance_roll_pass`]): at the end of the approach the
    /// attitude segment starts if the supervisor is tracking (the entry
    /// state is then close to the planned one); at its end the supervisor
    /// recovers to hover (agent mode `recover`, then `hover`).
    fn advance_manoeuvre(&mut self, t: f64) {
        let tracking = self.control_mode == ControlMode::Track;
        match self.reference.advance_roll_pass(t, tracking) {
            RollTransition::Rolling => self.mode = Mode::Attitude,
            RollTransition::NotTracked => tracing::warn!(
                id = self.id,
                t,
                "roll_pass: approach not tracked, not rolling"
            ),
            RollTransition::Finished => self.mode = Mode::Recover,
            RollTransition::None => {}
        }
    }

    /// Finished moving references become holds; a finished landing stops the rotors.
    fn advance_mode(&mut self, t: f64) {
        if let Some(t_end) = self.reference.t_end() {
            if t >= t_end {
                match self.mode {
                    Mode::Takeoff | Mode::Track => {
                        if let Some(f) = self.reference.eval(t_end) {
                            self.reference = Reference::Hold(FlatOutputs::hold(f.p, f.yaw));
                        }
                        self.mode = Mode::Hover;
                    }
                    Mode::Land => {
                        // on the ground: low, or (with a coarse estimate such
                        // as GPS) the descent toward the target below the
                        // ground has stopped for a while
                        let low = self
                            .last_estimate
                            .map(|e| {
                                e.p.z < LANDED_HEIGHT_M
                                    || (t > t_end + LANDED_SETTLE_S
                                        && e.v.z.abs() < LANDED_SPEED_M_S)
                            })
                            .unwrap_or(true);
                        if low {
                            self.reference = Reference::Idle;
                            self.mode = Mode::Landed;
                        }
                    }
                    _ => {}
                }
            }
        }
    }

    /// One control tick.
    pub fn step(&mut self, frame: &SensorFrame) -> TickOutput {
        let t = frame.t;
        self.update_estimate(frame);
        self.supervise_health(t);
        self.run_queue(t);
        self.respond_to_incident(t);
        self.advance_manoeuvre(t);
        self.advance_mode(t);
        let mut neighbour = None;
        let (formation, est) = (&mut self.formation, self.last_estimate);
        let setpoint = self.reference.setpoint(t, || {
            let est = est.filter(VehicleState::is_finite)?;
            let (r, msg) = formation.tick(t, est.p, est.v);
            neighbour = msg;
            // a later command (hover, land) starts from here
            Some(Slot {
                reference: r,
                hold: FlatOutputs::hold(est.p, r.yaw),
            })
        });
        let speeds = match &self.last_estimate {
            Some(est) if est.is_finite() && self.mode != Mode::Landed => {
                if self.mode == Mode::Takeoff && est.p.z < self.start.z + LIFTED_OFF_M {
                    // on the ground the ground's reaction is no disturbance
                    self.supervisor.reset_disturbance();
                }
                let (out, mode) = match &setpoint {
                    Some(Setpoint::Attitude(sp)) => {
                        self.supervisor.update_attitude(est, sp, frame.dt)
                    }
                    Some(Setpoint::Flat(f)) => self.supervisor.update(est, Some(f), frame.dt),
                    None => self.supervisor.update(est, None, frame.dt),
                };
                self.control_mode = mode;
                if self.mode == Mode::Recover && mode == ControlMode::Hover {
                    // recovered: hold where the supervisor reached hover
                    let h = self.supervisor.hold_point();
                    self.reference = Reference::Hold(FlatOutputs::hold(h.p, h.yaw));
                    self.mode = Mode::Hover;
                }
                out.rotor_speeds
            }
            _ => [0.0; 4],
        };
        let est = self.last_estimate;
        let p_est = est.map(|e| e.p).unwrap_or(self.start);
        let telemetry = Telemetry {
            p_est: p_est.into(),
            p_var: self.p_var.into(),
            p_ref: setpoint.and_then(|s| s.p_m()).map(Into::into),
            mode: self.mode_str().to_string(),
            commands_dropped: self.queue.dropped(),
            plans_missed: self.plans_missed,
        };
        let state = est.map(|e| AgentState {
            schema: SCHEMA_VERSION,
            t,
            id: self.id,
            p: e.p.into(),
            v: e.v.into(),
            q_wxyz: so3::quat_to_wxyz(&e.q),
            w: e.w.into(),
            mode: self.mode_str().to_string(),
            p_var: self.p_var.into(),
            kind: "multirotor".to_string(),
        });
        TickOutput {
            command: ActuatorCommand::Rotors {
                speeds_rad_s: speeds,
            },
            telemetry,
            state,
            neighbour,
        }
    }

    pub fn params(&self) -> &MultirotorParams {
        &self.params
    }

    pub fn gains(&self) -> &Se3Gains {
        &self.gains
    }
}

#[cfg(test)]
mod formation_table_tests {
    use super::*;
    use std::path::Path;

    fn scenario(extra: &str) -> Scenario {
        let text = format!("name = \"t\"\nduration_s = 1.0\n{extra}\n[[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\n");
        Scenario::from_toml(&text, Path::new("t.toml")).unwrap()
    }

    #[test]
    fn the_formation_table_sets_the_behaviour_parameters() {
        let d = FormationConfig::default();
        assert_eq!(formation_config(&scenario("")).unwrap(), d);
        let c = formation_config(&scenario(
            "[formation]\nsensing_range_m = 3.0\nrobot_radius_m = 0.2",
        ))
        .unwrap();
        assert_eq!((c.sensing_range_m, c.robot_radius_m), (3.0, 0.2));
        assert_eq!(c.v_max_mps, d.v_max_mps);
    }

    #[test]
    fn an_unknown_formation_key_is_a_named_error() {
        let e = formation_config(&scenario("[formation]\nsensing_range = 3.0")).unwrap_err();
        assert!(e.to_string().contains("sensing_range"), "{e}");
    }
}

#[cfg(test)]
mod command_limit_tests {
    use super::*;
    use std::path::Path;
    use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};

    /// A crazyflie hovering at 1 m (started in the air).
    fn onboard() -> Onboard {
        let text = "name = \"t\"\nduration_s = 10.0\n[[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\np = [0.0, 0.0, 1.0]\n";
        let s = Scenario::from_toml(text, Path::new("t.toml")).unwrap();
        let VehicleSpec::Multirotor(params) =
            VehicleSpec::resolve("crazyflie", &default_vehicle_dir()).unwrap()
        else {
            panic!("crazyflie is a multirotor")
        };
        Onboard::new(&s, &s.vehicles[0], params).unwrap()
    }

    #[test]
    fn the_absurd_broadcast_go_to_is_refused_and_changes_nothing() {
        let mut o = onboard();
        let queued = o.queue.len();
        let r = o
            .command(
                None,
                CommandKind::GoTo {
                    p: [1e300, -1e300, 1e300],
                    yaw: 0.0,
                    duration_s: 1e-300,
                },
            )
            .unwrap_err();
        assert_eq!(r.class, RejectClass::OutOfRange, "{r}");
        assert_eq!((o.queue.len(), o.rejected_commands()), (queued, 1));
        // a NaN at_t would sit at the head of the queue for ever
        let r = o.command(Some(f64::NAN), CommandKind::Hover).unwrap_err();
        assert_eq!(r.class, RejectClass::NonFinite);
        // a sane one is queued
        o.command(
            Some(2.0),
            CommandKind::GoTo {
                p: [1.0, 0.0, 1.0],
                yaw: 0.0,
                duration_s: 2.0,
            },
        )
        .unwrap();
        assert_eq!(o.queue.len(), queued + 1);
    }

    #[test]
    fn the_queue_is_bounded() {
        let mut o = onboard();
        while o.queue.len() < MAX_QUEUED_COMMANDS {
            o.command(Some(5.0), CommandKind::Hover).unwrap();
        }
        let r = o.command(Some(5.0), CommandKind::Hover).unwrap_err();
        assert_eq!(r.class, RejectClass::TooLarge);
    }
}
