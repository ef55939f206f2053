//! End-to-end aggressive flights (real processes over a private Zenoh
//! router): the minimum-snap scenario and the recovery scenario.

use swarm_tests::commanded::{self, CommandKind};
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Start of the `fly_waypoints` step in `deploy/scenarios/minsnap.toml`, s.
const MINSNAP_FLY_AT_S: f64 = 3.0;

#[test]
fn minsnap_on_the_default_estimator_tracks_within_1_cm() {
    let run = swarm_up(&shipped("minsnap"), "minsnap", &["--no-coordinator"]).unwrap();
    let tel = run.telemetry().unwrap();
    let (rms, n) = tel.tracking_rms(|r| r.t >= MINSNAP_FLY_AT_S && r.mode == "track");
    // the agent stays in `track` for the whole plan (it is not refused and
    // the supervisor does not fall back to hover)
    let t_track = tel.first_time_in(0, "track").unwrap_or(f64::NAN);
    let back_in_hover = tel
        .rows
        .iter()
        .find(|r| r.t > MINSNAP_FLY_AT_S + 0.5 && r.mode != "track")
        .map(|r| r.t)
        .unwrap_or(f64::NAN);
    eprintln!(
        "minsnap, default estimator, aero off: tracking RMS {:.2} mm over {n} rows ({t_track:.2} s to {back_in_hover:.2} s), est RMSE {:.2} mm",
        rms * 1e3,
        f(&run.summary["est_rmse_m"]) * 1e3
    );
    assert!(n > 100, "{n} rows in track");
    assert!(back_in_hover - MINSNAP_FLY_AT_S > 5.0, "the plan was flown");
    assert!(rms <= 0.01, "minsnap RMS {rms:.4} m");
    assert_eq!(run.summary["collisions"], 0);
    assert_eq!(run.report["agents"][0]["final_mode"], "landed");

    // The flown path against the scenario file's waypoints (not the
    // agent's plan): each passed, in order, within the tracking bound.
    let sc = commanded::load(&shipped("minsnap")).unwrap();
    let st = commanded::step(&sc, 0, |c| matches!(c, CommandKind::FlyWaypoints { .. })).unwrap();
    assert_eq!(st.at_s, MINSNAP_FLY_AT_S);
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
                "minsnap: waypoint {w:?} passed at {t:.2} s, closest {:.2} mm",
                d * 1e3
            );
        }
    }
    commanded::waypoints_within(&passes, 0.01).unwrap();
    // then at rest at the last waypoint until the landing (hover bound, 5 mm)
    let land = commanded::step(&sc, 0, |c| matches!(c, CommandKind::Land { .. })).unwrap();
    let rest = commanded::rest_point(&sc, 0, land.at_s)
        .unwrap()
        .expect("a rest point");
    let hover = tel.window(0, (st.at_s, land.at_s), Some("hover"));
    let h = commanded::point(&hover, rest);
    eprintln!(
        "minsnap: at the last waypoint {rest:?} after the plan: RMS {:.2} mm over {} rows",
        h.rms_m * 1e3,
        h.n
    );
    h.within(0.005, 25).unwrap();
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
