//! Planning beside the control loop, on the real onboard software and the
//! plant's own loop ([`common::fly_on_truth_with`]): a `fly_waypoints` plan
//! takes effect at the planning latency after the command (the robot
//! hovers meanwhile), a plan that misses its deadline is refused and
//! counted while the robot keeps hovering, and a command given while a
//! plan is pending cancels it.

mod common;

use common::{fly_on_truth_with, scenario};
use swarm_agent::planner::Collected;
use swarm_proto::operator::CommandKind;

/// The minsnap scenario's `fly_waypoints` time, s.
const PLAN_AT_S: f64 = 3.0;

fn modes_between(log: &[common::Tick], t0: f64, t1: f64) -> Vec<&str> {
    let mut m: Vec<&str> = log
        .iter()
        .filter(|k| k.t >= t0 && k.t < t1)
        .map(|k| k.mode.as_str())
        .collect();
    m.dedup();
    m
}

#[test]
fn a_plan_that_misses_its_deadline_is_refused_and_the_robot_keeps_hovering() {
    let sc = scenario("minsnap");
    let due = PLAN_AT_S + sc.planning.latency_s;
    let mut missed_at = None;
    let (log, onboard) = fly_on_truth_with(&sc, |t, o| {
        // the worker did not deliver in time (what the node reports when
        // the lockstep wait runs out, or at once on a wall clock)
        if let Some(ticket) = o.plan_due(t) {
            o.deliver_plan(ticket, Collected::Missed(0.0), t);
            missed_at = Some(t);
        }
    });
    let at = missed_at.expect("the plan fell due");
    assert!((at - due).abs() < 1e-6, "due at {at} s, expected {due} s");
    assert_eq!(onboard.plans_missed(), 1);
    assert_eq!(onboard.rejected_commands(), 1);
    // hover from the take-off's end to the landing, never the plan
    assert_eq!(modes_between(&log, PLAN_AT_S, 13.0), ["hover"]);
    let hover_err = log
        .iter()
        .filter(|k| k.t > PLAN_AT_S && k.t < 13.0)
        .map(|k| k.err())
        .fold(0.0, f64::max);
    assert!(hover_err < 0.01, "hover error {hover_err} m");
}

#[test]
fn a_command_given_while_a_plan_is_pending_cancels_it() {
    let sc = scenario("minsnap");
    let due = PLAN_AT_S + sc.planning.latency_s;
    let mut sent = false;
    let (log, onboard) = fly_on_truth_with(&sc, |t, o| {
        if !sent && t > PLAN_AT_S + 1e-6 && t < due - 0.05 {
            assert!(o.plan_due(due).is_some(), "a plan is pending at {t} s");
            o.command(
                None,
                CommandKind::GoTo {
                    p: [0.5, 0.0, 1.0],
                    yaw: 0.0,
                    duration_s: 2.0,
                },
            )
            .unwrap();
            sent = true;
        }
    });
    assert!(sent);
    assert_eq!(onboard.plans_missed(), 0);
    assert!(onboard.plan_due(f64::INFINITY).is_none(), "nothing pending");
    // the go-to is flown (2 s of track), then hover until the landing:
    // the plan (about 9 s of track) never took effect
    assert_eq!(modes_between(&log, due, 13.0), ["track", "hover"]);
    let track_s = log
        .iter()
        .filter(|k| k.t >= PLAN_AT_S && k.t < 13.0 && k.mode == "track")
        .count() as f64
        * (log[1].t - log[0].t);
    assert!((track_s - 2.0).abs() < 0.05, "{track_s} s of track");
    let end = log.iter().find(|k| k.t >= 12.9).unwrap();
    assert!((end.p - nalgebra::Vector3::new(0.5, 0.0, 1.0)).norm() < 0.01);
}
