//! The commanded path of a multirotor, derived by the plant from the
//! scenario's mission alone (pure): what the vehicle was asked to fly, not
//! what its agent reports. The plant scores tracking against it
//! (`track_rmse_m`), beside the error against the agent's own reference.
//!
//! The mission's agent actions for the vehicle ([`Scenario::commands_for`],
//! relative positions resolved) are replayed as the agent's mission layer
//! builds them, each taking effect at the first control tick at or after
//! its `at_s` (the agent's queue releases a command at the first tick `t`
//! with `at_s ≤ t + 1 ns`):
//! * `takeoff` (from the ground only): the line from the start up by
//!   `height_m`; `land`: the line from the current point to 5 cm below the
//!   ground; `hover`: hold the current point; commands on the ground other
//!   than `takeoff` are ignored, as the agent ignores them;
//! * `go_to`: the line from the current point; `circle`, `figure_eight`:
//!   the periodic paths; `fly_waypoints`: the minimum-snap plan from the
//!   reference state `[planning] latency_s` later (in effect from the first
//!   tick at or after it, cancelled by a command before then, as the
//!   agent's planner does), planned with the true vehicle's parameters;
//!   `follow_trajectory`: its trajectory;
//! * anything else (formation, roll pass), and every command after a
//!   launcher step that moves the vehicles (CAPT, incident), has no
//!   commanded path the plant can derive.
//!
//! The *scored* motions are the `track` kinds (`go_to`, the periodic paths,
//! the plan, a trajectory), from their start to their end: the time-indexed
//! point of the commanded path at each tick; hold, take-off and landing
//! phases are not scored. A vehicle that joins late (`spawn = false`) has
//! no commanded path (its agent applies the commands due at its first
//! tick, whenever that is).

use nalgebra::Vector3;
use swarm_core::scenario::{LauncherStep, MissionAction, Scenario, VehicleEntry};
use swarm_core::vehicle::MultirotorParams;
use swarm_multirotor::planning::fly::{plan_from_reference, FlyOptions};
use swarm_multirotor::reference::{Periodic, Reference};
use swarm_proto::operator::CommandKind;
use swarm_proto::trajectory::{FlatOutputs, Trajectory};

/// A landing aims this far below the ground, m (as the agent's landing).
const LAND_BELOW_GROUND_M: f64 = 0.05;
/// A command is due at the first tick `t` with `at_s ≤ t + DUE_TOLERANCE_S`.
const DUE_TOLERANCE_S: f64 = 1e-9;

/// One replayed command: from `t0_s`, `reference` (`None`: not derivable).
#[derive(Debug, Clone)]
struct Leg {
    t0_s: f64,
    reference: Option<Reference>,
    scored: bool,
}

/// The commanded path of one vehicle over the run.
#[derive(Debug, Clone, Default)]
pub struct CommandedPath {
    /// In time order.
    legs: Vec<Leg>,
}

/// The first tick time `k · dt_s` at which a command of `at_s` is due.
fn due_tick(at_s: f64, dt_s: f64) -> f64 {
    ((at_s - DUE_TOLERANCE_S) / dt_s).ceil().max(0.0) * dt_s
}

impl CommandedPath {
    /// The path of `entry` (true parameters `params`) in `scenario`, with
    /// control ticks every `dt_s`.
    pub fn new(
        scenario: &Scenario,
        entry: &VehicleEntry,
        params: &MultirotorParams,
        dt_s: f64,
    ) -> Self {
        if !entry.spawn {
            return Self::default();
        }
        // the first launcher step that moves vehicles: nothing is derivable after it
        let moved_at = scenario
            .mission
            .iter()
            .filter(|m| {
                matches!(
                    m.action,
                    MissionAction::Launcher(
                        LauncherStep::Capt { .. } | LauncherStep::Incident { .. }
                    )
                )
            })
            .map(|m| due_tick(m.at_s, dt_s))
            .fold(f64::INFINITY, f64::min);
        let start = Vector3::from(entry.p);
        let mut airborne = entry.starts_airborne();
        let initial = if airborne {
            Reference::Hold(FlatOutputs::hold(start, entry.yaw))
        } else {
            Reference::Idle
        };
        let mut legs = vec![Leg {
            t0_s: f64::NEG_INFINITY,
            reference: Some(initial),
            scored: false,
        }];
        for (at_s, cmd) in scenario.commands_for(entry) {
            let t = due_tick(at_s, dt_s);
            if t >= moved_at {
                break;
            }
            // a plan not yet in effect is cancelled by the next command
            legs.retain(|l| l.t0_s <= t + DUE_TOLERANCE_S);
            let current = legs.last().and_then(|l| l.reference.as_ref());
            // where the vehicle is asked to be at `t` (the start while idle)
            let anchor_at = |t: f64| {
                current.map(|r| {
                    r.eval(t)
                        .unwrap_or_else(|| FlatOutputs::hold(start, entry.yaw))
                })
            };
            let anchor = anchor_at(t);
            let mut t0 = t;
            let (reference, scored) = match cmd {
                CommandKind::Takeoff {
                    height_m,
                    duration_s,
                } => {
                    if airborne {
                        continue;
                    }
                    airborne = true;
                    let to = start + Vector3::new(0.0, 0.0, height_m);
                    let line = Trajectory::line(t, start, to, entry.yaw, duration_s);
                    (Some(Reference::Trajectory(line)), false)
                }
                _ if !airborne => continue,
                CommandKind::Land { duration_s } => {
                    airborne = false;
                    let line = anchor.map(|a| {
                        let to = Vector3::new(a.p.x, a.p.y, -LAND_BELOW_GROUND_M);
                        Reference::Trajectory(Trajectory::line(t, a.p, to, a.yaw, duration_s))
                    });
                    (line, false)
                }
                CommandKind::Hover => (
                    anchor.map(|a| Reference::Hold(FlatOutputs::hold(a.p, a.yaw))),
                    false,
                ),
                CommandKind::GoTo { p, yaw, duration_s } => (
                    anchor.map(|a| {
                        Reference::Trajectory(Trajectory::line(t, a.p, p.into(), yaw, duration_s))
                    }),
                    true,
                ),
                CommandKind::FollowTrajectory { trajectory } => {
                    (Some(Reference::Trajectory(trajectory)), true)
                }
                CommandKind::Circle {
                    center,
                    radius_m,
                    period_s,
                    laps,
                    ramp_s,
                } => (
                    Some(Reference::Periodic(Periodic::circle(
                        t,
                        center.into(),
                        radius_m,
                        period_s,
                        laps,
                        ramp_s,
                    ))),
                    true,
                ),
                CommandKind::FigureEight {
                    center,
                    size_m,
                    period_s,
                    laps,
                    ramp_s,
                } => (
                    Some(Reference::Periodic(Periodic::figure_eight(
                        t,
                        center.into(),
                        size_m,
                        period_s,
                        laps,
                        ramp_s,
                    ))),
                    true,
                ),
                CommandKind::FlyWaypoints {
                    waypoints,
                    v_max_m_s,
                    a_max_m_s2,
                    max_thrust_fraction,
                    refine_times,
                } => {
                    let opts = FlyOptions {
                        v_max_m_s,
                        a_max_m_s2,
                        max_thrust_fraction,
                        refine_times,
                    };
                    // planned from the reference state a planning latency
                    // ahead, in effect from the first tick at or after it
                    let t_plan = t + scenario.planning.latency_s;
                    t0 = due_tick(t_plan, dt_s);
                    let plan = anchor_at(t_plan).and_then(|a| {
                        plan_from_reference(&a, t_plan, &waypoints, &opts, params)
                            .ok()
                            .map(|(plan, _)| Reference::Trajectory(plan.trajectory))
                    });
                    (plan, true)
                }
                _ => (None, false),
            };
            legs.push(Leg {
                t0_s: t0,
                reference,
                scored,
            });
        }
        if moved_at.is_finite() {
            legs.retain(|l| l.t0_s < moved_at);
            legs.push(Leg {
                t0_s: moved_at,
                reference: None,
                scored: false,
            });
        }
        Self { legs }
    }

    /// The commanded position at tick time `t_s` while a scored motion
    /// runs (from its start to its end), else `None`.
    pub fn at(&self, t_s: f64) -> Option<Vector3<f64>> {
        let leg = self
            .legs
            .iter()
            .rev()
            .find(|l| l.t0_s <= t_s + DUE_TOLERANCE_S)?;
        let r = leg.reference.as_ref().filter(|_| leg.scored)?;
        let running = r.t_end().is_some_and(|end| t_s <= end + DUE_TOLERANCE_S);
        running.then(|| r.eval(t_s).map(|f| f.p)).flatten()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;
    use swarm_core::vehicle::VehicleSpec;

    fn crazyflie() -> MultirotorParams {
        VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
    }

    fn path(mission: &str, vehicle: &str) -> CommandedPath {
        let text = format!(
            "name = \"t\"\nduration_s = 20.0\n[[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\n{vehicle}\n{mission}"
        );
        let sc = Scenario::from_toml(&text, Path::new("t.toml")).unwrap();
        CommandedPath::new(&sc, &sc.vehicles[0], &crazyflie(), 0.005)
    }

    const CIRCLE: &str = r#"
[[mission]]
at_s = 0.2
action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
[[mission]]
at_s = 2.5
action = { type = "go_to", p = [1.0, 0.0, 1.0], duration_s = 2.0 }
[[mission]]
at_s = 5.0
action = { type = "circle", center_m = [0.0, 0.0, 1.0], radius_m = 1.0, period_s = 4.0, laps = 2.0, ramp_s = 1.0 }
[[mission]]
at_s = 14.5
action = { type = "land", duration_s = 2.5 }
"#;

    #[test]
    fn the_circle_mission_scores_the_go_to_and_the_circle_only() {
        let p = path(CIRCLE, "p = [0.0, 0.0, 0.0]");
        // take-off and the hold after it are not scored
        assert_eq!(p.at(1.0), None);
        assert_eq!(p.at(2.4), None);
        // the go-to: from the take-off's end (0, 0, 1) to (1, 0, 1)
        assert!((p.at(2.5).unwrap() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
        assert!((p.at(3.5).unwrap() - Vector3::new(0.5, 0.0, 1.0)).norm() < 1e-12);
        assert_eq!(p.at(4.6), None);
        // the circle of radius 1 about (0, 0, 1), from its start to its end
        // (8 s of laps plus the 1 s ramp), starting at (1, 0, 1)
        assert!((p.at(5.0).unwrap() - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-12);
        for t in [6.0, 9.3, 13.9] {
            let q = p.at(t).unwrap();
            let r = (q - Vector3::new(0.0, 0.0, 1.0)).norm();
            assert!((r - 1.0).abs() < 1e-12 && q.z == 1.0, "t {t}: {q}");
        }
        assert_eq!(p.at(14.2), None);
        assert_eq!(p.at(15.0), None, "landing is not scored");
    }

    #[test]
    fn a_command_starts_at_the_first_tick_at_or_after_it() {
        // at_s = 2.5023 falls between ticks: the go-to starts at 2.505
        let mission = CIRCLE.replace("at_s = 2.5\n", "at_s = 2.5023\n");
        let p = path(&mission, "p = [0.0, 0.0, 0.0]");
        assert_eq!(p.at(2.503), None);
        assert!((p.at(2.505).unwrap() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn what_the_plant_cannot_derive_is_not_scored() {
        // airborne start: the take-off is ignored (as the agent ignores it),
        // the go-to starts from the start point
        let p = path(CIRCLE, "p = [0.0, 0.0, 2.0]");
        assert!((p.at(2.5).unwrap() - Vector3::new(0.0, 0.0, 2.0)).norm() < 1e-12);
        // a late joiner has no commanded path
        let late = path(CIRCLE, "p = [0.0, 0.0, 0.0]\nspawn = false");
        assert_eq!(late.at(6.0), None);
        // a formation leaves no derivable point: the go-to after it neither
        let formation = r#"
[[mission]]
at_s = 0.2
action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
[[mission]]
at_s = 3.0
action = { type = "formation", shape = "circle", scale_m = 1.0, center_m = [0.0, 0.0, 1.0], leaders = [0] }
[[mission]]
at_s = 8.0
action = { type = "go_to", p = [1.0, 0.0, 1.0], duration_s = 2.0 }
"#;
        let f = path(formation, "p = [0.0, 0.0, 0.0]");
        assert_eq!(f.at(5.0), None);
        assert_eq!(f.at(9.0), None);
    }

    #[test]
    fn the_waypoint_plan_starts_after_the_planning_latency_and_ends_at_the_last_waypoint() {
        let mission = r#"
[[mission]]
at_s = 0.2
action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
[[mission]]
at_s = 3.0
action = { type = "fly_waypoints", v_max_m_s = 1.0, a_max_m_s2 = 2.0, waypoints = [{ p_m = [1.0, 0.0, 1.0] }, { p_m = [1.0, 1.0, 1.5] }] }
"#;
        let p = path(mission, "p = [0.0, 0.0, 0.0]");
        // in effect a planning latency (0.2 s by default) after the command
        assert_eq!(p.at(3.1), None);
        assert!((p.at(3.2).unwrap() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-9);
        let Some(Leg {
            reference: Some(r), ..
        }) = p.legs.last()
        else {
            panic!("a plan")
        };
        let end = r.t_end().unwrap();
        assert!((p.at(end).unwrap() - Vector3::new(1.0, 1.0, 1.5)).norm() < 1e-6);
        assert_eq!(p.at(end + 0.01), None);
    }
}
