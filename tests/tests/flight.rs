//! End-to-end aggressive flights (real processes over a private Zenoh
//! router): the minimum-snap scenario and the recovery scenario.

use swarm_tests::commanded::{self, CommandKind};
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Start of the `fly_waypoints` step in `deploy/scenarios/minsnap.toml`
/// and `minsnap-refined.toml`, s.
const FLY_AT_S: f64 = 3.0;
/// The default planning latency (`[planning] latency_s`), s: the plan,
/// made beside the control loop, takes effect this long after the command.
const PLANNING_LATENCY_S: f64 = 0.2;

/// Fly the shipped waypoint scenario `name`: the plan takes effect at the
/// planning latency, is flown in `track` for at least `min_plan_s`, within
/// `rms_m` of the agent's reference, through every waypoint of the
/// scenario file (not the agent's plan) within `waypoint_m`, and then rests
/// at the last waypoint within 5 mm until the landing.
fn waypoint_flight(name: &str, min_plan_s: f64, rms_m: f64, waypoint_m: f64) -> Run {
    let run = swarm_up(&shipped(name), name, &["--no-coordinator"]).unwrap();
    let tel = run.telemetry().unwrap();
    let (rms, n) = tel.tracking_rms(|r| r.t >= FLY_AT_S && r.mode == "track");
    // the agent stays in `track` for the whole plan (it is not refused and
    // the supervisor does not fall back to hover)
    let t_track = tel
        .rows
        .iter()
        .find(|r| r.t >= FLY_AT_S && r.mode == "track")
        .map(|r| r.t)
        .unwrap_or(f64::NAN);
    let back_in_hover = tel
        .rows
        .iter()
        .find(|r| r.t > t_track + 0.5 && r.mode != "track")
        .map(|r| r.t)
        .unwrap_or(f64::NAN);
    eprintln!(
        "{name}, default estimator, aero off: tracking RMS {:.2} mm over {n} rows ({t_track:.2} s to {back_in_hover:.2} s), est RMSE {:.2} mm, tick compute p99 {} max {} us",
        rms * 1e3,
        f(&run.summary["est_rmse_m"]) * 1e3,
        run.summary["tick_compute_p99_us"],
        run.summary["tick_compute_max_us"]
    );
    // telemetry rows are written at 50 Hz
    let due = FLY_AT_S + PLANNING_LATENCY_S;
    assert!(
        t_track >= due - 1e-6 && t_track <= due + 0.021,
        "the plan took effect at {t_track} s, due at {due} s"
    );
    assert!(n > 100, "{n} rows in track");
    assert!(back_in_hover - t_track > min_plan_s, "the plan was flown");
    assert!(rms <= rms_m, "{name} RMS {rms:.4} m");
    // and against the path the plant derives from the scenario itself
    let honest = f(&run.summary["track_rmse_m"]);
    assert!(
        honest <= rms_m,
        "{name}: plant-side track_rmse_m {honest:.4} m"
    );
    assert_eq!(run.summary["collisions"], 0);
    assert_eq!(run.summary["missed_ticks"], 0);
    assert_eq!(run.summary["ok"], true);
    assert_eq!(run.report["agents"][0]["final_mode"], "landed");

    // The flown path against the scenario file's waypoints (not the
    // agent's plan): each passed, in order, within the bound.
    let sc = commanded::load(&shipped(name)).unwrap();
    let st = commanded::step(&sc, 0, |c| matches!(c, CommandKind::FlyWaypoints { .. })).unwrap();
    assert_eq!(st.at_s, FLY_AT_S);
    let CommandKind::FlyWaypoints { waypoints, .. } = &st.command else {
        unreachable!()
    };
    let start = commanded::start(&sc, 0).unwrap();
    let wps: Vec<[f64; 3]> = waypoints
        .iter()
        .map(|w| commanded::resolve(start, w.p_m, st.relative))
        .collect();
    let rows = tel.window(0, (st.at_s, f64::INFINITY), Some("track"));
    let passes = commanded::waypoints(&rows, &wps, st.at_s);
    for (w, p) in wps.iter().zip(&passes) {
        if let Some((d, t)) = p {
            eprintln!(
                "{name}: waypoint {w:?} passed at {t:.2} s, closest {:.2} mm",
                d * 1e3
            );
        }
    }
    commanded::waypoints_within(&passes, waypoint_m).unwrap();
    // then at rest at the last waypoint until the landing (hover bound, 5 mm)
    let land = commanded::step(&sc, 0, |c| matches!(c, CommandKind::Land { .. })).unwrap();
    let rest = commanded::rest_point(&sc, 0, land.at_s)
        .unwrap()
        .expect("a rest point");
    let hover = tel.window(0, (t_track, land.at_s), Some("hover"));
    let h = commanded::point(&hover, rest);
    eprintln!(
        "{name}: at the last waypoint {rest:?} after the plan: RMS {:.2} mm over {} rows",
        h.rms_m * 1e3,
        h.n
    );
    h.within(0.005, 25).unwrap();
    run
}

#[test]
fn minsnap_on_the_default_estimator_tracks_within_1_cm() {
    waypoint_flight("minsnap", 5.0, 0.01, 0.01);
}

/// Twelve waypoints with refined segment times, planned beside the control
/// loop: flown within 2 cm, no tick missed while the worker planned, and
/// the plan neither refused nor missed.
#[test]
fn twelve_refined_waypoints_are_planned_beside_the_loop_and_flown_within_2_cm() {
    let run = waypoint_flight("minsnap-refined", 20.0, 0.02, 0.02);
    let log = std::fs::read_to_string(run.dir.join("agent-0.log")).unwrap();
    assert!(log.contains("plan due"), "{log}");
    assert!(!log.contains("missed its deadline"), "{log}");
}

#[test]
fn recovery_from_a_170_degree_roll_reaches_hover_without_ground_contact() {
    let run = swarm_up(&shipped("recovery"), "recovery", &["--no-coordinator"]).unwrap();
    let tel = run.telemetry().unwrap();
    let first = tel.rows.iter().find(|r| r.mode != "missed").expect("rows");
    assert_eq!(first.mode, "recover", "starts in recovery, not landed");
    let t_hover = tel.first_time_in(0, "hover").expect("reaches hover");
    let min_z = tel.min_z(0, |_| true);
    let z0 = 2.0;
    eprintln!(
        "recovery (170° roll at {z0} m, at rest, default estimator, aero on): hover at {t_hover:.2} s, altitude lost {:.3} m (min z {min_z:.3} m), collisions {}",
        z0 - min_z,
        run.summary["collisions"]
    );
    assert!(min_z > 0.0, "touched the ground");
    // ground contact counts as a collision in this scenario
    assert_eq!(run.summary["collisions"], 0);
    assert_eq!(run.report["agents"][0]["final_mode"], "hover");
    assert!(t_hover < 3.0, "hover at {t_hover} s");
}
