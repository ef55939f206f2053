//! End-to-end tests of the onboard UKF (issue: onboard state estimation):
//! real plant and agent processes, sensor faults injected by the plant from
//! the scenario's `[faults]` table.

use swarm_tests::commanded::{self, CommandKind};
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The `key=value` number of the agent's final "estimator stats" log line.
fn stat(run: &Run, id: u32, key: &str) -> u64 {
    let log = std::fs::read_to_string(run.dir.join(format!("agent-{id}.log"))).unwrap();
    let line = log
        .lines()
        .rev()
        .find(|l| l.contains("estimator stats"))
        .unwrap_or_else(|| panic!("no estimator stats in agent-{id}.log"));
    let at = line
        .find(&format!("{key}="))
        .unwrap_or_else(|| panic!("no {key} in '{line}'"));
    line[at + key.len() + 1..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("bad {key} in '{line}'"))
}

fn err(r: &Row) -> Option<[f64; 3]> {
    let e = r.est?;
    Some([e[0] - r.p[0], e[1] - r.p[1], e[2] - r.p[2]])
}

/// GPS 10 Hz (σ 0.3 m, 0.1 m/s) + baro + IMU: the acceptance bound on the
/// estimate, the circle flown; then the same flight with a 10 m GPS jump
/// every 3 s: every jump gated out, the estimate's RMS within 10%.
#[test]
fn gps_circle_on_the_ukf_and_gps_jumps_are_rejected() {
    let clean = swarm_up(&shipped("gps-circle"), "gpsc", &["--no-plot"]).unwrap();
    let s = &clean.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    let est_clean = f(&s["est_rmse_m"]);
    assert!(est_clean <= 0.15, "GPS est RMSE {s}");
    // it flies the circle: mean radius of the true path while tracking it
    let tel = clean.telemetry().unwrap();
    let circle: Vec<&Row> = tel
        .rows
        .iter()
        .filter(|r| r.mode == "track" && r.t > 8.5 && r.t < 18.5)
        .collect();
    assert!(circle.len() > 100);
    let mean_r = circle.iter().map(|r| r.p[0].hypot(r.p[1])).sum::<f64>() / circle.len() as f64;
    assert!((mean_r - 1.0).abs() < 0.15, "mean radius {mean_r}");
    assert_eq!(stat(&clean, 0, "gps_rejected_gate"), 0);
    // the flown circle against the scenario's circle: the truth is off the
    // commanded path by the estimate's error plus the tracking error, so
    // the bound is the estimate bound plus the circle tracking bound
    let sc = commanded::load(&shipped("gps-circle")).unwrap();
    let (k, radius_m, window) = commanded::flown_circle(&sc, &tel, 0).unwrap();
    eprintln!(
        "gps-circle flown vs commanded ({:.1}–{:.1} s): radial RMS {:.1} mm, height RMS {:.1} mm, swept {:.3} of {:.3} rad",
        window.0,
        window.1,
        k.radial_rms_m * 1e3,
        k.height_rms_m * 1e3,
        k.swept_rad,
        k.commanded_swept_rad
    );
    k.within(0.15 + 0.01, radius_m, 200).unwrap();

    // 10 m jumps at 5, 8, ..., 23 s: 7 jumps while flying
    let jumps = scenario_variant(
        "gps-circle",
        &[(
            "[[vehicles]]",
            "[[faults.gps_outliers]]\nat_s = 5.0\nevery_s = 3.0\noffset_m = [10.0, 0.0, 0.0]\n\n[[vehicles]]",
        )],
        "gpsj",
    )
    .unwrap();
    let jumped = swarm_up(&jumps, "gpsj", &["--no-plot"]).unwrap();
    let s = &jumped.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    let rejected = stat(&jumped, 0, "gps_rejected_gate");
    assert!(
        (7..=8).contains(&rejected),
        "{rejected} GPS fixes gated, 7 jumps"
    );
    let est_jumped = f(&s["est_rmse_m"]);
    eprintln!("GPS est RMSE: clean {est_clean:.4} m, with jumps {est_jumped:.4} m, {rejected} fixes gated");
    assert!(
        est_jumped <= 1.1 * est_clean,
        "jumps moved the estimate: {est_jumped} vs {est_clean}"
    );
}

/// A 5 s motion-capture dropout in hover: no crash, the reported σ bounds
/// the real error (3σ per axis), and 1 s after mocap returns the error is
/// under 5 mm.
#[test]
fn mocap_dropout_in_hover_is_bounded_and_recovers() {
    let run = swarm_up(&shipped("mocap-dropout"), "mdrop", &["--no-plot"]).unwrap();
    let s = &run.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    let a = &run.report["agents"][0];
    assert_eq!(a["crashes"], 0, "{a}");
    assert_eq!(a["final_mode"], "landed", "{a}");
    let tel = run.telemetry().unwrap();
    let (mut worst_ratio, mut worst_drift, mut n) = (0.0f64, 0.0f64, 0);
    for r in tel.rows.iter().filter(|r| r.t >= 6.0 && r.t < 11.0) {
        let (e, sig) = (err(r).unwrap(), r.sigma.unwrap());
        for k in 0..3 {
            worst_ratio = worst_ratio.max(e[k].abs() / sig[k]);
        }
        worst_drift = worst_drift.max((e[0].powi(2) + e[1].powi(2) + e[2].powi(2)).sqrt());
        n += 1;
    }
    assert!(n > 200, "{n} rows in the dropout");
    // the error really grew (the IMU alone cannot hold millimetres) ...
    assert!(worst_drift > 0.005, "drift {worst_drift}");
    // ... and the covariance bounded it
    assert!(worst_ratio <= 3.0, "error reached {worst_ratio:.2} σ");
    let after: Vec<f64> = tel
        .rows
        .iter()
        .filter(|r| r.t >= 12.0 && r.t < 13.5)
        .map(|r| {
            let e = err(r).unwrap();
            (e[0].powi(2) + e[1].powi(2) + e[2].powi(2)).sqrt()
        })
        .collect();
    let worst_after = after.iter().cloned().fold(0.0, f64::max);
    eprintln!(
        "mocap dropout: drift {:.1} mm, worst {worst_ratio:.2} σ, error 1 s after recovery ≤ {:.2} mm",
        worst_drift * 1e3,
        worst_after * 1e3
    );
    assert!(worst_after < 0.005, "error after recovery {worst_after}");
    // the flown position against the take-off point of the file: with
    // motion capture (before the dropout) within the hover bound (5 mm)
    let sc = commanded::load(&shipped("mocap-dropout")).unwrap();
    let dropout = sc.faults.dropouts.first().expect("a dropout");
    let takeoff = commanded::step(&sc, 0, |c| matches!(c, CommandKind::Takeoff { .. })).unwrap();
    let CommandKind::Takeoff { duration_s, .. } = takeoff.command else {
        unreachable!()
    };
    let p = commanded::rest_point(&sc, 0, dropout.start_s)
        .unwrap()
        .expect("a rest point");
    let before = (takeoff.at_s + duration_s + 1.0, dropout.start_s);
    let h = commanded::point(&tel.window(0, before, Some("hover")), p);
    let during = commanded::point(&tel.window(0, (dropout.start_s, dropout.end_s), None), p);
    eprintln!(
        "mocap dropout: at the commanded point {p:?}: RMS {:.2} mm before the dropout ({:.1}–{:.1} s), {:.1} mm (max {:.1} mm) during it",
        h.rms_m * 1e3,
        before.0,
        before.1,
        during.rms_m * 1e3,
        during.max_m * 1e3
    );
    h.within(0.005, 50).unwrap();
}

/// The supervisor's reaction: motion capture lost for good, the position
/// σ passes the hold bound (mode `hold`), then the land bound (`land`), and
/// the vehicle lands without a crash.
#[test]
fn estimator_health_holds_then_lands_without_mocap() {
    let variant = scenario_variant(
        "mocap-dropout",
        &[
            ("end_s = 11.0", "end_s = 1000.0"),
            ("at_s = 13.5", "at_s = 100.0"),
            ("duration_s = 16.0", "duration_s = 28.0"),
            (
                "[[vehicles]]",
                "[estimation]\nhold_pos_sigma_m = 0.03\nland_pos_sigma_m = 0.1\n\n[sensors.baro]\nenabled = true\n\n[[vehicles]]",
            ),
        ],
        "mhold",
    )
    .unwrap();
    let run = swarm_up(&variant, "mhold", &["--no-plot"]).unwrap();
    let tel = run.telemetry().unwrap();
    let hold = tel.first_time_in(0, "hold").expect("never held");
    let land = tel.first_time_in(0, "land").expect("never landed");
    assert!(hold > 6.0 && hold < land, "hold at {hold}, land at {land}");
    let a = &run.report["agents"][0];
    eprintln!("health: hold at {hold:.2} s, land at {land:.2} s, final {a}");
    assert_eq!(a["crashes"], 0, "{a}");
    assert_eq!(a["final_mode"], "landed", "{a}");
    assert_eq!(run.summary["collisions"], 0);
    // it held: while in hold the reported σ was between the bounds
    for r in tel.rows.iter().filter(|r| r.mode == "hold") {
        let smax = r.sigma.unwrap().iter().cloned().fold(0.0, f64::max);
        assert!(smax > 0.02 && smax <= 0.1 + 1e-3, "σ {smax} at {}", r.t);
    }
}
