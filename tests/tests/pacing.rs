//! `swarm up --rate F` holds the lockstep to F times the wall clock
//! (CONTRACT "Pacing and clocks": a 10 s scenario takes 10 s at `1.0`,
//! ±2 %), and the pace does not change what is simulated.

use std::sync::Mutex;
use std::time::Instant;
use swarm_tests::*;

/// The paced runs measure wall time: one at a time, never beside each
/// other (the test harness runs a file's tests in parallel).
static WALL_CLOCK: Mutex<()> = Mutex::new(());

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The shipped hover, cut to 5 s of simulation, with the UKF (the default
/// estimator, the heavier onboard step).
fn hover_5s(tag: &str) -> std::path::PathBuf {
    scenario_variant(
        "hover",
        &[
            ("duration_s = 10.0", "duration_s = 5.0"),
            ("estimator = \"mocap\"", "estimator = \"ukf\""),
        ],
        tag,
    )
    .unwrap()
}

#[test]
fn rate_one_takes_the_scenario_duration_of_wall_time() {
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    let scenario = hover_5s("pace1");
    let started = Instant::now();
    let run = swarm_up(&scenario, "pace1", &["--rate", "1.0", "--no-coordinator"]).unwrap();
    let outer_s = started.elapsed().as_secs_f64();
    let s = &run.summary;
    let (sim, wall) = (f(&s["sim_time_s"]), f(&s["wall_time_s"]));
    eprintln!(
        "--rate 1.0: sim {sim:.3} s, wall {wall:.3} s (first tick to last), rtf {:.4}, process {outer_s:.2} s",
        f(&s["realtime_factor"])
    );
    assert!(
        (sim - 5.0).abs() < 1e-6,
        "simulated {sim} s of a 5 s scenario"
    );
    assert!(
        (wall - 5.0).abs() <= 0.02 * 5.0,
        "--rate 1.0 took {wall:.3} s of wall time for 5 s (±2 %)"
    );
    // the summary's wall time is inside the process's own
    assert!(
        outer_s >= wall,
        "process {outer_s} s < summary wall {wall} s"
    );
    assert_eq!(s["missed_ticks"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
}

#[test]
fn rate_half_takes_twice_and_the_pace_does_not_change_the_run() {
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    // slower than real time, so that the pace, not the machine, sets it
    let scenario = hover_5s("pace05");
    let paced = swarm_up(&scenario, "pace05", &["--rate", "0.5", "--no-coordinator"]).unwrap();
    let wall = f(&paced.summary["wall_time_s"]);
    eprintln!("--rate 0.5: wall {wall:.3} s for 5 s");
    assert!(
        (wall - 10.0).abs() <= 0.02 * 10.0,
        "--rate 0.5 took {wall:.3} s of wall time for 5 s (10 s ±2 %)"
    );
    // lockstep: the same seed gives the same telemetry at any pace
    let fast = swarm_up(&scenario, "pacemax", &["--rate", "max", "--no-coordinator"]).unwrap();
    let a = std::fs::read(paced.dir.join("telemetry.csv")).unwrap();
    let b = std::fs::read(fast.dir.join("telemetry.csv")).unwrap();
    assert!(a.len() > 1000, "telemetry too short");
    assert!(
        a == b,
        "telemetry differs between --rate 0.5 and --rate max"
    );
}

#[test]
fn an_absurd_rate_is_refused_with_its_reason() {
    let _alone = WALL_CLOCK.lock().unwrap_or_else(|e| e.into_inner());
    let scenario = hover_5s("paceabs");
    for bad in ["0", "-1", "1e300", "nan"] {
        let err = match swarm_up(&scenario, "paceabs", &["--rate", bad, "--no-coordinator"]) {
            Ok(run) => panic!("--rate {bad} accepted: {}", run.summary),
            Err(e) => format!("{e:#}"),
        };
        assert!(
            err.contains("--rate"),
            "--rate {bad}: the error does not name the flag:\n{err}"
        );
    }
}
