//! The operator's stop-class commands (`land`, `hover`) win over the
//! agent's queue: the real onboard software in closed loop with the plant's
//! physics (true state), operator commands sent through
//! [`Onboard::command`] as the node does when they arrive over the network.
//!
//! The mission of every case: take off to 1 m at 0.5 s (2 s), then a
//! `go_to` 1 m along +x at 6 s (2 s), then a mission `land` at 10 s.

mod common;

use common::{fly_on_truth_with, Tick};
use std::path::Path;
use swarm_agent::onboard::Onboard;
use swarm_core::scenario::Scenario;
use swarm_proto::operator::CommandKind;

/// Ground height below which a robot counts as on the ground, m (the
/// onboard declares `landed` under 0.03 m estimated height).
const ON_GROUND_M: f64 = 0.05;

fn scenario(duration_s: f64) -> Scenario {
    scenario_with(duration_s, "")
}

/// The test mission plus the mission steps `extra` (TOML).
fn scenario_with(duration_s: f64, extra: &str) -> Scenario {
    let text = format!(
        "name = \"priority\"\nduration_s = {duration_s}\n[sim]\naero = false\n[model_error]\nk_drag = 0.0\n\
         [[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\np = [0.0, 0.0, 0.0]\n\
         [[mission]]\nat_s = 0.5\naction = {{ type = \"takeoff\", height_m = 1.0, duration_s = 2.0 }}\n\
         [[mission]]\nat_s = 6.0\naction = {{ type = \"go_to\", p = [1.0, 0.0, 1.0], duration_s = 2.0 }}\n\
         [[mission]]\nat_s = 10.0\naction = {{ type = \"land\", duration_s = 3.0 }}\n{extra}"
    );
    Scenario::from_toml(&text, Path::new("priority.toml")).expect("test scenario")
}

fn land() -> CommandKind {
    CommandKind::Land { duration_s: 2.0 }
}

/// Send `cmd` (live, or due at `at_t`) once, at the first tick at or after `t_send`.
fn at(t_send: f64, at_t: Option<f64>, cmd: CommandKind) -> impl FnMut(f64, &mut Onboard) {
    let mut cmd = Some(cmd);
    move |t, o| {
        if t + 1e-9 >= t_send {
            if let Some(c) = cmd.take() {
                o.command(at_t, c).expect("a valid command");
            }
        }
    }
}

fn first(log: &[Tick], mode: &str) -> Option<f64> {
    log.iter().find(|k| k.mode == mode).map(|k| k.t)
}

/// Largest |x| over the ticks from `t0` on, m (the go_to would take it to 1 m).
fn max_abs_x_from(log: &[Tick], t0: f64) -> f64 {
    log.iter()
        .filter(|k| k.t >= t0)
        .map(|k| k.p.x.abs())
        .fold(0.0, f64::max)
}

/// From touchdown to the end: mode `landed`, on the ground; returns the touchdown time.
fn stays_landed(log: &[Tick], after: f64) -> f64 {
    let td = log
        .iter()
        .find(|k| k.t >= after && k.mode == "landed")
        .map(|k| k.t)
        .expect("the robot touched down");
    for k in log.iter().filter(|k| k.t >= td) {
        assert_eq!(k.mode, "landed", "t = {:.3} s: back in the air", k.t);
        assert!(k.p.z < ON_GROUND_M, "t = {:.3} s: z = {:.3} m", k.t, k.p.z);
    }
    td
}

#[test]
fn a_live_operator_land_drops_the_queued_mission_and_the_robot_stays_down() {
    let (log, onboard) = fly_on_truth_with(&scenario(12.0), at(5.0, None, land()));
    let t_land = first(&log, "land").expect("landing");
    // the live command takes effect at the next tick
    assert!((5.0..=5.0 + 0.006).contains(&t_land), "land at {t_land} s");
    let td = stays_landed(&log, t_land);
    // the go_to at 6 s and the mission land at 10 s were dropped
    assert_eq!(onboard.dropped_commands(), 2);
    assert!(log.iter().all(|k| k.mode != "track"), "the go_to ran");
    let x = max_abs_x_from(&log, 5.0);
    assert!(x < 0.02, "drifted {x} m toward the dropped go_to");
    eprintln!("live land at {t_land:.3} s, touchdown {td:.2} s, |x| <= {x:.4} m, dropped 2");
}

#[test]
fn an_operator_command_queued_before_the_land_is_dropped_too() {
    // at 4 s the operator queues a go_to for 8.5 s; at 5 s it sends a live land
    let mut early = at(
        4.0,
        Some(8.5),
        CommandKind::GoTo {
            p: [0.0, 1.0, 1.0],
            yaw: 0.0,
            duration_s: 2.0,
        },
    );
    let mut stop = at(5.0, None, land());
    let (log, onboard) = fly_on_truth_with(&scenario(12.0), |t, o| {
        early(t, o);
        stop(t, o);
    });
    let td = stays_landed(&log, 5.0);
    assert_eq!(
        onboard.dropped_commands(),
        3,
        "mission go_to, mission land, operator go_to"
    );
    let y = log.iter().map(|k| k.p.y.abs()).fold(0.0, f64::max);
    assert!(y < 0.02, "flew {y} m toward the dropped go_to");
    eprintln!("touchdown {td:.2} s, |y| <= {y:.4} m");
}

#[test]
fn a_command_sent_after_the_land_flies_again() {
    let mut stop = at(5.0, None, land());
    let mut again = at(
        9.0,
        None,
        CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 2.0,
        },
    );
    let (log, onboard) = fly_on_truth_with(&scenario(13.0), |t, o| {
        stop(t, o);
        again(t, o);
    });
    let td = log
        .iter()
        .find(|k| k.t > 5.0 && k.mode == "landed")
        .map(|k| k.t)
        .expect("touchdown");
    assert!(td < 9.0, "touchdown {td} s, after the new takeoff");
    let t_up = log
        .iter()
        .find(|k| k.t > td && k.mode == "takeoff")
        .map(|k| k.t)
        .expect("the takeoff sent after the land runs");
    assert!((9.0..=9.006).contains(&t_up), "takeoff at {t_up} s");
    let z_end = log.last().map(|k| k.p.z).unwrap_or(f64::NAN);
    // 2 s climb to 1 m, then 2 s of hover: within the tracking error
    assert!((z_end - 1.0).abs() < 0.05, "z at the end {z_end} m");
    // the dropped mission land (10 s) did not bring it down again
    assert!(log.iter().filter(|k| k.t > 11.5).all(|k| k.mode == "hover"));
    assert_eq!(onboard.dropped_commands(), 2);
    eprintln!("touchdown {td:.2} s, takeoff {t_up:.3} s, z at the end {z_end:.3} m");
}

#[test]
fn an_operator_hover_holds_the_robot_until_a_later_command() {
    let mut hold = at(5.0, None, CommandKind::Hover);
    let mut later = at(
        8.0,
        None,
        CommandKind::GoTo {
            p: [0.0, 1.0, 1.0],
            yaw: 0.0,
            duration_s: 2.0,
        },
    );
    let (log, onboard) = fly_on_truth_with(&scenario(12.0), |t, o| {
        hold(t, o);
        later(t, o);
    });
    let p5 = log
        .iter()
        .find(|k| k.t >= 5.0)
        .map(|k| k.p)
        .expect("tick at 5 s");
    // held where it was from 5 s to the later command (the go_to at 6 s dropped)
    let drift = log
        .iter()
        .filter(|k| (5.0..8.0).contains(&k.t))
        .map(|k| (k.p - p5).norm())
        .fold(0.0, f64::max);
    assert!(drift < 0.02, "moved {drift} m while holding");
    // the go_to sent after the hover runs; the mission land at 10 s does not
    let end = log.last().map(|k| k.p).expect("ticks");
    assert!(
        (end.y - 1.0).abs() < 0.05 && end.x.abs() < 0.02,
        "end {end:?}"
    );
    assert!(
        log.iter().all(|k| k.mode != "land"),
        "the dropped mission land ran"
    );
    assert_eq!(onboard.dropped_commands(), 2);
    eprintln!(
        "hold drift {drift:.4} m, end ({:.3}, {:.3}, {:.3}) m",
        end.x, end.y, end.z
    );
}

#[test]
fn an_operator_hold_on_the_ground_keeps_the_robot_landed() {
    let (log, onboard) = fly_on_truth_with(&scenario(8.0), at(0.2, None, CommandKind::Hover));
    assert!(log.iter().all(|k| k.mode == "landed"), "left the ground");
    let z = log.iter().map(|k| k.p.z).fold(f64::NEG_INFINITY, f64::max);
    assert!(z < ON_GROUND_M, "z up to {z} m");
    assert_eq!(
        onboard.dropped_commands(),
        3,
        "takeoff, go_to and land dropped"
    );
    assert_eq!(onboard.rejected_commands(), 0);
}

#[test]
fn the_missions_own_hover_and_land_do_not_drop_the_queue() {
    // a mission hover at 4 s sits between the takeoff and the go_to
    let sc = scenario_with(
        14.0,
        "[[mission]]\nat_s = 4.0\naction = { type = \"hover\" }\n",
    );
    let (log, onboard) = fly_on_truth_with(&sc, |_, _| {});
    let x = max_abs_x_from(&log, 8.5);
    assert!(x > 0.95, "the go_to did not run (x = {x} m)");
    assert!(first(&log, "land").is_some_and(|t| t >= 10.0));
    stays_landed(&log, 10.0);
    assert_eq!(onboard.dropped_commands(), 0);
}
