//! The onboard software of one differential-drive ground robot: the pure
//! [`GroundStack`] (odometry, bearing EKF, strategy FSM, wheel PI) behind the
//! same [`VehicleSoftware`](crate::vehicle_onboard::VehicleSoftware)
//! trait as the multirotor [`crate::onboard::Onboard`], so the node only
//! moves bytes.
//!
//! Per lockstep tick (1 kHz — the wheel PI runs here, on the agent, and its
//! gains are designed for a 1 ms period, see `ground/wheel_pi.rs`) the frame
//! brings the cumulative encoder counts and the tower edges of the last
//! millisecond; the tick returns the two motor voltages
//! ([`ActuatorCommand::Wheels`]), the telemetry the plant scores
//! (`est_rmse_m` from the EKF estimate) and the public state with the
//! strategy state as `mode` (`calibrate`, `leave_base`, `collect`, `return`,
//! `deposit`, `avoid`, `patrol`, `end`).
//!
//! The stack works in table coordinates (`Field::eurobot`); the robot's
//! table is the `[[ground.tables]]` entry under its scenario start, and
//! world = table + `origin_m`. The robot is *not* told its true start: it
//! starts from the table's `start_guess_m` / `start_guess_yaw_rad` and the
//! calibration against the base walls finds the true pose.

use crate::vehicle_onboard::TickOutput;
use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::geometry::Pose2;
use swarm_core::scenario::{AgentSelector, Scenario, VehicleEntry};
use swarm_ground::field::Field;
use swarm_ground::stack::{GroundStack, GroundStackConfig};
use swarm_proto::agent_state::AgentState;
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::operator::CommandKind;
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::SCHEMA_VERSION;

pub use swarm_core::diff_drive::GROUND_CONTROL_HZ;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GroundOnboardError {
    #[error("ground robots need sim.control_hz = {GROUND_CONTROL_HZ} (wheel PI period 1 ms), got {0} Hz")]
    Rate(f64),
    #[error("ground vehicle {0}: its start p is on no [[ground.tables]] table")]
    NoTable(u32),
    #[error(
        "mission[{0}] addresses ground vehicle {1}: ground robots follow their match strategy, not mission steps"
    )]
    Mission(usize, u32),
}

pub struct GroundOnboard {
    id: u32,
    params: DiffDriveParams,
    origin_m: [f64; 2],
    stack: GroundStack,
}

impl GroundOnboard {
    pub fn new(
        scenario: &Scenario,
        entry: &VehicleEntry,
        params: DiffDriveParams,
    ) -> Result<Self, GroundOnboardError> {
        if (scenario.sim.control_hz - GROUND_CONTROL_HZ).abs() > 1e-9 {
            return Err(GroundOnboardError::Rate(scenario.sim.control_hz));
        }
        for (i, m) in scenario.mission.iter().enumerate() {
            if let AgentSelector::Ids(ids) = &m.agents {
                if ids.contains(&entry.id) {
                    return Err(GroundOnboardError::Mission(i, entry.id));
                }
            }
        }
        let g = &scenario.ground;
        let table = g
            .table_of(entry.p)
            .map(|i| &g.tables[i])
            .ok_or(GroundOnboardError::NoTable(entry.id))?;
        let guess = Pose2::new(
            table.start_guess_m[0],
            table.start_guess_m[1],
            table.start_guess_yaw_rad,
        );
        let mut cfg = GroundStackConfig::new(params.clone(), Field::eurobot(), guess);
        cfg.strategy.match_duration_s = g.match_duration_s.unwrap_or(scenario.duration_s);
        Ok(Self {
            id: entry.id,
            params,
            origin_m: table.origin_m,
            stack: GroundStack::new(cfg),
        })
    }

    pub fn stack(&self) -> &GroundStack {
        &self.stack
    }

    /// Operator flight commands do not apply to a ground robot.
    pub fn command(&mut self, _at_t: Option<f64>, cmd: CommandKind) -> Result<(), String> {
        Err(format!(
            "ground robot {}: follows its match strategy, ignores {cmd:?}",
            self.id
        ))
    }

    /// One control tick.
    pub fn step(&mut self, frame: &SensorFrame) -> TickOutput {
        // This tick's encoder increments (a frame without counts, not from a
        // ground plant, holds the last ones).
        let before = self.stack.encoder_ticks();
        let act = self.stack.step(frame);
        let ticks = self.stack.encoder_ticks();
        let d = [ticks[0] - before[0], ticks[1] - before[1]];
        // Body speeds from this tick's encoder increments (report eqs. 9–11).
        let k = self.params.rad_per_tick() * self.params.wheel_radius_m / frame.dt;
        let (s_l, s_r) = (d[0] as f64 * k, d[1] as f64 * k);
        let v = 0.5 * (s_l + s_r);
        let yaw_rate = (s_r - s_l) / self.params.track_width_m;
        let pose = act.pose;
        let p = [
            self.origin_m[0] + pose.x_m,
            self.origin_m[1] + pose.y_m,
            0.0,
        ];
        let p_var = [act.covariance[(0, 0)], act.covariance[(1, 1)], 0.0];
        let (s, c) = (0.5 * pose.theta_rad).sin_cos();
        let state = AgentState {
            schema: SCHEMA_VERSION,
            t: frame.t,
            id: self.id,
            p,
            v: [v * pose.theta_rad.cos(), v * pose.theta_rad.sin(), 0.0],
            q_wxyz: [c, 0.0, 0.0, s],
            w: [0.0, 0.0, yaw_rate],
            mode: act.mode.to_string(),
            p_var,
            kind: "diff_drive".to_string(),
        };
        TickOutput {
            command: ActuatorCommand::Wheels {
                voltage_v: act.voltage_v,
            },
            telemetry: Telemetry {
                p_est: p,
                p_var,
                p_ref: None,
                mode: act.mode.to_string(),
                commands_dropped: 0,
                plans_missed: 0,
            },
            state: Some(state),
            neighbour: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use swarm_core::vehicle::VehicleSpec;

    const SCENARIO: &str = r#"
name = "g"
duration_s = 10.0
[sim]
physics_hz = 1000.0
control_hz = 1000.0
[[ground.tables]]
origin_m = [5.0, 0.0]
[[vehicles]]
id = 3
vehicle = "eurobot"
p = [5.27, 1.68, 0.0]
"#;

    fn eurobot() -> DiffDriveParams {
        VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
    }

    fn build(text: &str) -> Result<GroundOnboard, GroundOnboardError> {
        let s = Scenario::from_toml(text, Path::new("g.toml")).unwrap();
        let e = s.vehicle(3).unwrap().clone();
        GroundOnboard::new(&s, &e, eurobot())
    }

    #[test]
    fn rejects_a_control_rate_the_wheel_pi_is_not_designed_for() {
        let e = build(&SCENARIO.replace("control_hz = 1000.0", "control_hz = 200.0"));
        assert_eq!(e.err(), Some(GroundOnboardError::Rate(200.0)));
        let e = build(&SCENARIO.replace("origin_m = [5.0, 0.0]", "origin_m = [0.0, 0.0]"));
        assert_eq!(e.err(), Some(GroundOnboardError::NoTable(3)));
    }

    /// At rest in the base the robot starts calibrating (backs into the
    /// walls): negative voltages, mode `calibrate`, the estimate in world
    /// coordinates at the table's start guess, wheel-speed state from ticks.
    #[test]
    fn first_ticks_calibrate_in_world_coordinates() {
        let mut g = build(SCENARIO).unwrap();
        let mut f = SensorFrame::new(3, 0, 0.0, 0.001);
        f.encoder_ticks = Some([0, 0]);
        let out = g.step(&f);
        let st = out.state.unwrap();
        assert_eq!(out.telemetry.mode, "calibrate");
        assert!((st.p[0] - 5.25).abs() < 1e-12 && (st.p[1] - 1.70).abs() < 1e-12);
        assert_eq!(st.kind, "diff_drive");
        // 38000 ticks per turn: +10 ticks on both wheels in 1 ms.
        f.tick = 1;
        f.t = 0.001;
        f.encoder_ticks = Some([10, 10]);
        let out = g.step(&f);
        let v = out.state.unwrap().v;
        let expect = 10.0 * std::f64::consts::TAU / 38000.0 * 0.03 / 0.001;
        assert!((v[0].hypot(v[1]) - expect).abs() < 1e-9, "{v:?}");
        assert!(matches!(out.command, ActuatorCommand::Wheels { .. }));
        assert!(g.command(None, CommandKind::Hover).is_err());
    }
}
