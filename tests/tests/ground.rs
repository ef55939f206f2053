//! End-to-end tests of the ground robots: the real `swarm`,
//! `swarm-plant` and `swarm-agent` processes, the differential-drive robot
//! stepped in 1 kHz lockstep over a private Zenoh router on loopback.
//!
//! The e2e match is shortened to 32 s of simulated time (the suite must stay
//! short on two cores); `deploy/scenarios/eurobot.toml` is the full 100 s
//! match, its numbers are in `docs/ground-robot.md`.

use swarm_tests::commanded;
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// Our base on the table, table coordinates (`ArenaLayout::eurobot`), m.
const BASE_MIN_M: [f64; 2] = [0.0, 1.4];
const BASE_MAX_M: [f64; 2] = [0.5, 2.0];
/// Bound of the EKF's position RMS once calibrated, measured by the pure
/// match harness over a 3-minute match with slip (≤ 2 cm).
const EKF_RMS_M: f64 = 0.02;

fn in_base(p: &serde_json::Value, origin: [f64; 2]) -> bool {
    let (x, y) = (f(&p[0]) - origin[0], f(&p[1]) - origin[1]);
    (BASE_MIN_M[0]..=BASE_MAX_M[0]).contains(&x) && (BASE_MIN_M[1]..=BASE_MAX_M[1]).contains(&y)
}

/// Tolerance on a ground robot's `est_rmse_m` over the whole run. Until
/// calibration ends the estimate is odometry from the believed start, off
/// the true one by the placement error `e₀` (guess − truth: 2 cm, 2 cm and
/// 3° → |e₀| = 2.83 cm) plus what backing 10 cm with a 3° heading error adds
/// (0.1 m · sin 3° = 5 mm); afterwards the EKF bound applies. The RMS over
/// the run is then at most `√(f e_cal² + (1 − f) e_ekf²)`, `f` the fraction
/// of ticks spent calibrating.
fn est_tolerance_m(tel: &Telemetry, id: u32) -> f64 {
    let rows: Vec<&Row> = tel.rows.iter().filter(|r| r.id == id).collect();
    let cal = rows.iter().filter(|r| r.mode == "calibrate").count() as f64;
    let frac = cal / rows.len().max(1) as f64;
    let e_cal = 0.02f64.hypot(0.02) + 0.1 * 3f64.to_radians().sin();
    (frac * e_cal * e_cal + (1.0 - frac) * EKF_RMS_M * EKF_RMS_M).sqrt()
}

fn all_exit_zero(s: &serde_json::Value) {
    assert_eq!(s["ok"], true, "{s}");
    for e in s["exit_codes"].as_array().into_iter().flatten() {
        assert_eq!(e[1], 0, "{} exited {}", e[0], e[1]);
    }
}

#[test]
fn eurobot_match_scores_without_contact_and_ends_in_base() {
    let sc = scenario_variant(
        "eurobot",
        &[("duration_s = 100.0", "duration_s = 32.0")],
        "eurobot",
    )
    .unwrap();
    let run = swarm_up(&sc, "eurobot", &["--no-coordinator"]).unwrap();
    let s = &run.summary;
    eprintln!("eurobot 32 s: {s}");
    all_exit_zero(s);
    for k in CONTRACT_SUMMARY_FIELDS.iter().chain(&["score"]) {
        assert!(s.get(k).is_some(), "summary lacks {k}: {s}");
    }
    assert!((f(&s["sim_time_s"]) - 32.0).abs() < 1e-6, "{s}");
    assert_eq!(s["missed_ticks"], 0, "{s}");
    assert!(
        s["score"].as_u64().unwrap_or(0) >= 1,
        "no target scored: {s}"
    );
    assert_eq!(s["collisions"], 0, "contacts: {s}");
    let a = &run.report["agents"][0];
    assert_eq!(a["final_mode"], "end", "{a}");
    assert!(in_base(&a["final_p"], [0.0, 0.0]), "not back in base: {a}");
    let tel = run.telemetry().unwrap();
    let tol = est_tolerance_m(&tel, 0);
    let est = f(&s["est_rmse_m"]);
    eprintln!("est_rmse_m {est:.4} (tolerance {tol:.4})");
    assert!(est <= tol, "est RMSE {est} > {tol}");
    // The strategy's states are what the agent reported as its mode.
    for m in [
        "calibrate",
        "leave_base",
        "collect",
        "return",
        "deposit",
        "end",
    ] {
        assert!(
            tel.rows.iter().any(|r| r.id == 0 && r.mode == m),
            "never in mode {m}"
        );
    }
}

#[test]
fn two_ground_robots_and_two_quadrotors_share_one_plant() {
    let run = swarm_up(&shipped("mixed"), "mixed", &["--no-coordinator"]).unwrap();
    let s = &run.summary;
    eprintln!("mixed: {s}");
    assert_eq!(s["agents"], 4, "{s}");
    all_exit_zero(s);
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["missed_ticks"], 0, "{s}");
    let tel = run.telemetry().unwrap();
    let agents = run.report["agents"].as_array().unwrap();
    for a in agents {
        let id = a["id"].as_u64().unwrap_or(u64::MAX) as u32;
        match a["vehicle"].as_str() {
            Some("eurobot") => {
                let tol = est_tolerance_m(&tel, id);
                let est = f(&a["est_rmse_m"]);
                assert!(est <= tol, "robot {id}: est RMSE {est} > {tol}");
                assert_eq!(a["collisions"], 0, "{a}");
                // It left its base (a 24 s match is too short to fetch a
                // target and be home in time) and is back in it at the end.
                assert!(
                    tel.rows
                        .iter()
                        .any(|r| r.id == id && r.mode == "leave_base"),
                    "robot {id} never left its base"
                );
                assert_eq!(a["final_mode"], "end", "{a}");
                let origin = if id == 0 { [0.0, 0.0] } else { [4.0, 0.0] };
                assert!(in_base(&a["final_p"], origin), "{a}");
            }
            Some("crazyflie") => {
                // Circle r = 0.6 m, T = 5 s (0.75 m/s) on motion capture:
                // the backbone's circle bound (1 cm RMS, 1.57 m/s) holds.
                let rms = f(&a["track_rmse_m"]);
                assert!(rms <= 0.01, "quadrotor {id}: track RMS {rms}");
                // and the flown circle against the file's circle (about
                // each start), the same bound on the radial and height RMS
                let sc = commanded::load(&shipped("mixed")).unwrap();
                let (k, radius_m, _) = commanded::flown_circle(&sc, &tel, id).unwrap();
                eprintln!(
                    "mixed quadrotor {id}: circle radial RMS {:.2} mm, height RMS {:.2} mm, swept {:.3} of {:.3} rad",
                    k.radial_rms_m * 1e3,
                    k.height_rms_m * 1e3,
                    k.swept_rad,
                    k.commanded_swept_rad
                );
                k.within(0.01, radius_m, 200)
                    .unwrap_or_else(|m| panic!("quadrotor {id}: {m}"));
                assert_eq!(a["final_mode"], "landed", "{a}");
                assert_eq!(a["crashes"], 0, "{a}");
            }
            other => panic!("unexpected vehicle {other:?}"),
        }
    }
}

#[test]
fn ground_lockstep_runs_are_reproducible() {
    let sc = scenario_variant(
        "eurobot",
        &[("duration_s = 100.0", "duration_s = 3.0")],
        "gdet",
    )
    .unwrap();
    let a = swarm_up(&sc, "gdeta", &["--no-coordinator", "--no-plot"]).unwrap();
    let b = swarm_up(&sc, "gdetb", &["--no-coordinator", "--no-plot"]).unwrap();
    let ta = std::fs::read_to_string(a.dir.join("telemetry.csv")).unwrap();
    let tb = std::fs::read_to_string(b.dir.join("telemetry.csv")).unwrap();
    assert!(ta.lines().count() > 100);
    assert_eq!(ta, tb, "same seed, same lockstep run: identical telemetry");
}

/// The full 100 s match of `deploy/scenarios/eurobot.toml` against the
/// scripted opponent: most of the five targets scored, no contact (walls
/// outside the base, obstacles, the opponent), back in base at the end.
#[test]
fn full_eurobot_match_scores_most_targets_and_ends_in_base() {
    let run = swarm_up(
        &shipped("eurobot"),
        "eurofull",
        &["--no-coordinator", "--no-plot"],
    )
    .unwrap();
    let s = &run.summary;
    eprintln!("eurobot 100 s: {s}");
    all_exit_zero(s);
    assert!((f(&s["sim_time_s"]) - 100.0).abs() < 1e-6, "{s}");
    assert!(
        s["score"].as_u64().unwrap_or(0) >= 4,
        "scored {}: {s}",
        s["score"]
    );
    assert_eq!(s["collisions"], 0, "contacts: {s}");
    let a = &run.report["agents"][0];
    assert_eq!(a["final_mode"], "end", "{a}");
    assert!(in_base(&a["final_p"], [0.0, 0.0]), "not back in base: {a}");
    let tel = run.telemetry().unwrap();
    let tol = est_tolerance_m(&tel, 0);
    assert!(
        f(&s["est_rmse_m"]) <= tol,
        "est RMSE {} > {tol}",
        s["est_rmse_m"]
    );
}
