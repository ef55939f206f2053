//! End-to-end tests of the backbone: real `swarm`, `swarm-plant`,
//! `swarm-agent` and `swarm-coordinator` processes over a private Zenoh
//! router on loopback.

use std::process::Command;
use std::time::{Duration, Instant};
use swarm_tests::commanded::{self, CommandKind};
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

#[test]
fn four_agents_take_off_fly_the_figure_and_land() {
    let args: Vec<String> = ["demo", "--agents", "4"].map(String::from).to_vec();
    let run = swarm_run(&args, "demo4").unwrap();
    let s = &run.summary;
    assert_eq!(s["agents"], 4, "{s}");
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["missed_ticks"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    for (name, code) in s["exit_codes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| (e[0].clone(), e[1].clone()))
    {
        assert_eq!(code, 0, "{name} exited {code}");
    }
    // the CONTRACT fields are all there
    for k in CONTRACT_SUMMARY_FIELDS {
        assert!(s.get(k).is_some(), "summary lacks {k}: {s}");
    }
    // figure eight at 0.5 m/s peak on mocap, aero on: centimetre tracking
    assert!(f(&s["track_rmse_m"]) < 0.02, "track RMSE {s}");
    assert!(f(&s["est_rmse_m"]) < 0.005, "est RMSE {s}");
    // everyone landed back near its start
    for a in run.report["agents"].as_array().unwrap() {
        assert_eq!(a["final_mode"], "landed", "{a}");
        assert!(f(&a["final_p"][2]) < 0.05, "{a}");
        assert_eq!(a["crashes"], 0, "{a}");
    }
    assert!(run.dir.join("summary.json").is_file());
    assert!(run.dir.join("paths.png").is_file());
    assert!(run.dir.join("agent-3.log").is_file());
    // the flown paths against the scenario file's figure eight about each
    // start and the point each returns to (not the agents' own reference),
    // with the summary's tracking bound
    let sc = commanded::load(&workspace().join("deploy/scenarios/demo.toml")).unwrap();
    let tel = run.telemetry().unwrap();
    for id in 0..4 {
        let st =
            commanded::step(&sc, id, |c| matches!(c, CommandKind::FigureEight { .. })).unwrap();
        let CommandKind::FigureEight {
            center,
            size_m,
            period_s,
            laps,
            ramp_s,
        } = st.command
        else {
            unreachable!()
        };
        let start = commanded::start(&sc, id).unwrap();
        let c = commanded::resolve(start, center, st.relative);
        // the whole eight (the ramps keep the path on the curve)
        let t_end = st.at_s + laps * period_s + ramp_s;
        let rows = tel.window(id, (st.at_s, t_end), Some("track"));
        let e = commanded::figure_eight(&rows, c, size_m);
        eprintln!(
            "demo agent {id}: distance to the commanded figure eight RMS {:.2} mm, max {:.2} mm, {:.0} % of the curve flown, {} rows",
            e.rms_m * 1e3,
            e.max_m * 1e3,
            e.coverage * 100.0,
            e.n
        );
        e.within(0.02, 200)
            .unwrap_or_else(|m| panic!("agent {id}: {m}"));
        // back over the start: the go_to's point, from its end to the landing
        let go = commanded::step(&sc, id, |c| matches!(c, CommandKind::GoTo { .. })).unwrap();
        let CommandKind::GoTo { duration_s, .. } = go.command else {
            unreachable!()
        };
        let land = commanded::step(&sc, id, |c| matches!(c, CommandKind::Land { .. })).unwrap();
        let t0 = go.at_s + duration_s;
        let p = commanded::rest_point(&sc, id, t0)
            .unwrap()
            .expect("a rest point");
        let h = commanded::point(&tel.window(id, (t0, land.at_s), None), p);
        eprintln!(
            "demo agent {id}: at the commanded return point RMS {:.2} mm",
            h.rms_m * 1e3
        );
        h.within(0.02, 25)
            .unwrap_or_else(|m| panic!("agent {id} back over its start: {m}"));
    }
}

#[test]
fn hover_on_motion_capture_holds_within_5_mm() {
    let run = swarm_up(&shipped("hover"), "hover", &["--no-coordinator"]).unwrap();
    let tel = run.telemetry().unwrap();
    let (rms, n) = tel.tracking_rms(|r| r.t > 5.0 && r.mode == "hover");
    assert!(n > 100, "{n} rows");
    assert!(rms <= 0.005, "hover RMS {rms:.4} m");
    assert_eq!(run.summary["collisions"], 0);
    // the flown position against the scenario's take-off point, same bound
    let sc = commanded::load(&shipped("hover")).unwrap();
    let p = commanded::rest_point(&sc, 0, 5.0)
        .unwrap()
        .expect("a rest point");
    let h = commanded::point(&tel.window(0, (5.0, f64::INFINITY), Some("hover")), p);
    eprintln!(
        "hover: RMS distance to the commanded point {p:?} {:.2} mm",
        h.rms_m * 1e3
    );
    h.within(0.005, 100).unwrap();
}

fn circle_rms(run: &Run) -> f64 {
    let tel = run.telemetry().unwrap();
    // the circle command starts at 5 s; judge after its first 2 s, while tracking
    let (rms, n) = tel.tracking_rms(|r| r.t > 7.0 && r.mode == "track");
    assert!(n > 200, "{n} rows");
    rms
}

/// The flown circle against the circle of the scenario file (centre, radius,
/// angular speed from the file): radial and height RMS within `tol_m`,
/// from 1 s after the entry ramp to the start of the exit ramp.
fn check_flown_circle(run: &Run, scenario: &std::path::Path, tol_m: f64) {
    let sc = commanded::load(scenario).unwrap();
    let tel = run.telemetry().unwrap();
    let (k, radius_m, window) = commanded::flown_circle(&sc, &tel, 0).unwrap();
    eprintln!(
        "circle flown vs commanded ({:.1}–{:.1} s): radial RMS {:.2} mm (max {:.2} mm), height RMS {:.2} mm, swept {:.4} rad of {:.4} rad",
        window.0,
        window.1,
        k.radial_rms_m * 1e3,
        k.radial_max_m * 1e3,
        k.height_rms_m * 1e3,
        k.swept_rad,
        k.commanded_swept_rad
    );
    k.within(tol_m, radius_m, 200).unwrap();
}

#[test]
fn circle_on_motion_capture_tracks_within_1_cm() {
    let run = swarm_up(&shipped("circle"), "circle", &["--no-coordinator"]).unwrap();
    let rms = circle_rms(&run);
    eprintln!("circle, mocap, aero off: tracking RMS {:.2} mm", rms * 1e3);
    assert!(rms <= 0.01, "circle RMS {rms:.4} m");
    check_flown_circle(&run, &shipped("circle"), 0.01);
}

#[test]
fn circle_on_true_state_tracks_within_5_mm() {
    let sc = scenario_variant(
        "circle",
        &[("estimator = \"mocap\"", "estimator = \"truth\"")],
        "circtruth",
    )
    .unwrap();
    let run = swarm_up(&sc, "circtruth", &["--no-coordinator"]).unwrap();
    let rms = circle_rms(&run);
    eprintln!(
        "circle, true state, aero off: tracking RMS {:.2} mm",
        rms * 1e3
    );
    assert!(rms <= 0.005, "circle RMS {rms:.4} m");
    check_flown_circle(&run, &sc, 0.005);
}

#[test]
fn lockstep_runs_are_reproducible() {
    let sc =
        scenario_variant("hover", &[("duration_s = 10.0", "duration_s = 3.0")], "det").unwrap();
    let a = swarm_up(&sc, "deta", &["--no-coordinator", "--no-plot"]).unwrap();
    let b = swarm_up(&sc, "detb", &["--no-coordinator", "--no-plot"]).unwrap();
    let ta = std::fs::read_to_string(a.dir.join("telemetry.csv")).unwrap();
    let tb = std::fs::read_to_string(b.dir.join("telemetry.csv")).unwrap();
    assert!(ta.lines().count() > 100);
    assert_eq!(ta, tb, "same seed, same lockstep run: identical telemetry");
}

#[test]
fn open_loop_hover_stays_put() {
    // hover: 4 k_eta Ω² = m g for the crazyflie file (m 0.03 kg, k_eta 2.3e-8)
    let w = (0.03_f64 * 9.81 / (4.0 * 2.3e-8)).sqrt();
    let speeds = format!("{w:.12},{w:.12},{w:.12},{w:.12}");
    let initial = format!(
        r#"{{"x":[0,0,1],"v":[0,0,0],"q_wxyz":[1,0,0,0],"w":[0,0,0],"rotor_speeds":[{speeds}]}}"#
    );
    let out = Command::new(bin("swarm-plant"))
        .args([
            "open-loop",
            "--vehicle",
            "crazyflie",
            "--aero",
            "off",
            "--motor-lag",
            "off",
        ])
        .args(["--duration", "1.0", "--rotor-speeds", &speeds])
        .args(["--initial", &initial])
        .arg("--json")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((f(&v["t"]) - 1.0).abs() < 1e-9);
    assert!((f(&v["x"][2]) - 1.0).abs() < 1e-9, "{v}");
    assert!(f(&v["v"][2]).abs() < 1e-9, "{v}");
    assert!(
        f(&v["x"][0]).abs() < 1e-9 && f(&v["x"][1]).abs() < 1e-9,
        "{v}"
    );
}

/// Fake binaries: the real plant and coordinator, a scripted agent.
fn bin_dir_with_fake_agent(tag: &str, script: &str) -> std::path::PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let d = tempdir(tag).unwrap();
    for b in ["swarm-plant", "swarm-coordinator"] {
        std::os::unix::fs::symlink(bin(b), d.join(b)).unwrap();
    }
    let agent = d.join("swarm-agent");
    std::fs::write(&agent, format!("#!/bin/bash\n{script}\n")).unwrap();
    std::fs::set_permissions(&agent, std::fs::Permissions::from_mode(0o755)).unwrap();
    d
}

#[test]
fn an_agent_that_crashes_fails_the_run_with_its_exit_status_and_log() {
    let d = bin_dir_with_fake_agent("crash", "echo 'agent: simulated fault' >&2; exit 3");
    let net = Net::new("crash");
    let out = tempdir("crashout").unwrap();
    let o = Command::new(bin("swarm"))
        .args(["up", "--scenario"])
        .arg(shipped("hover"))
        .args(net.args())
        .args(["--no-build", "--out"])
        .arg(&out)
        .env("SWARM_BIN_DIR", &d)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    assert!(err.contains("agent-0 exited early (exit code 3)"), "{err}");
    assert!(err.contains("simulated fault"), "{err}");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        processes_mentioning(&net.ns).is_empty(),
        "left behind: {:?}",
        processes_mentioning(&net.ns)
    );
}

#[test]
fn ctrl_c_stops_every_child_even_one_that_ignores_sigterm() {
    // The fake agent ignores SIGTERM and sleeps: the launcher must SIGKILL it.
    let d = bin_dir_with_fake_agent(
        "stubborn",
        "trap '' TERM\nexec -a \"fake-agent $*\" sleep 600",
    );
    let net = Net::new("sigint");
    let out = tempdir("sigintout").unwrap();
    let mut child = Command::new(bin("swarm"))
        .args(["up", "--scenario"])
        .arg(shipped("demo"))
        .args(["--agents", "3"])
        .args(net.args())
        .args(["--no-build", "--out"])
        .arg(&out)
        .env("SWARM_BIN_DIR", &d)
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // wait for the children to be up
    let t0 = Instant::now();
    while processes_mentioning(&net.ns).len() < 5 && t0.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(100));
    }
    assert!(
        processes_mentioning(&net.ns).len() >= 5,
        "children did not start"
    );
    unsafe {
        libc::kill(child.id() as i32, libc::SIGINT);
    }
    let t1 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().unwrap() {
            break st;
        }
        assert!(
            t1.elapsed() < Duration::from_secs(15),
            "launcher did not stop"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(!status.success());
    std::thread::sleep(Duration::from_millis(300));
    let left = processes_mentioning(&net.ns);
    assert!(left.is_empty(), "left behind: {left:?}");
}
