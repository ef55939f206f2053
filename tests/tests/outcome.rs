//! An honest run outcome and the onboard compute (CONTRACT "Onboard compute
//! and run outcome"): an agent process killed mid-run without the scenario
//! asking fails the run (`ok: false`, `lost_agents`, a non-zero exit, a
//! loud line) while the rest of the formation flies on to the end with its
//! separation; a normal run reports its per-tick compute.

use anyhow::Context;
use std::time::{Duration, Instant};
use swarm_tests::formation::min_pair_distance;
use swarm_tests::*;

/// `2R` of the formation's default configuration, m (as in `formation.rs`).
const TWO_R_M: f64 = 0.30;
/// The robot whose agent the test kills.
const VICTIM: u32 = 2;
/// Simulation time after which the test kills it, s.
const KILL_AFTER_S: f64 = 5.0;

/// Five crazyflies on motion capture near their slots of a 2 m circle at
/// 1 m, in formation from t = 3 s, 10 s long, no kill step.
fn five_in_a_circle(tag: &str) -> std::path::PathBuf {
    let mut toml = String::from(
        "name = \"outcome-formation\"\n\
         description = \"5 crazyflies in a circle; the test kills one agent\"\n\
         duration_s = 10.0\n\n[sim]\naero = false\n[model_error]\nk_drag = 0.0\n",
    );
    for id in 0..5u32 {
        let a = std::f64::consts::TAU * f64::from(id) / 5.0;
        toml.push_str(&format!(
            "\n[[vehicles]]\nid = {id}\nvehicle = \"crazyflie\"\nestimator = \"mocap\"\np = [{:.3}, {:.3}, 0.0]\n",
            2.2 * a.cos(),
            2.2 * a.sin()
        ));
    }
    toml.push_str(
        "\n[[mission]]\nat_s = 0.5\naction = { type = \"takeoff\", height_m = 1.0, duration_s = 2.0 }\n\
         \n[[mission]]\nat_s = 3.0\naction = { type = \"formation\", shape = \"circle\", scale_m = 2.0, center_m = [0.0, 0.0, 1.0], leaders = [0] }\n",
    );
    let path = tempdir(tag).unwrap().join("outcome-formation.toml");
    std::fs::write(&path, toml).unwrap();
    path
}

#[test]
fn an_agent_sigkilled_mid_run_fails_the_run_and_the_formation_keeps_its_separation() {
    let scenario = five_in_a_circle("okill");
    let (net, out) = (Net::new("okill"), tempdir("okillout").unwrap());
    let args: Vec<String> = ["up", "--scenario", &scenario.display().to_string()]
        .iter()
        .map(|s| s.to_string())
        .chain(["--no-coordinator".to_string(), "--no-plot".to_string()])
        .collect();
    let child = swarm_spawn(&args, &net, &out).unwrap();
    let t0 = Instant::now();
    let killed_at = loop {
        let t = run_dir_in(&out).and_then(|d| telemetry_t(&d));
        if t.is_some_and(|t| t >= KILL_AFTER_S) {
            let pid = agent_pid(&net.ns, VICTIM).expect("agent 2 is running");
            // SAFETY: a signal to a process of this test's own run.
            unsafe { libc::kill(pid as i32, libc::SIGKILL) };
            break t;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(240),
            "the run never reached t = {KILL_AFTER_S} s"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let run = finished_run(child, &out).unwrap();
    let (s, err) = (&run.summary, run.stderr());
    eprintln!("killed agent {VICTIM} at t >= {killed_at:?} s\n{err}");
    assert!(!run.output.status.success(), "swarm up must fail: {s}");
    assert_eq!(s["ok"], false, "{s}");
    assert_eq!(s["lost_agents"], serde_json::json!([VICTIM]), "{s}");
    assert!(
        err.contains("LOST") && err.contains(&format!("[{VICTIM}]")),
        "no loud line naming the robot: {err}"
    );
    let sim = s["sim_time_s"].as_f64().unwrap_or(0.0);
    assert!(sim > 9.9, "the swarm flies on to the end: {s}");

    let tel = run.telemetry().unwrap();
    let victim: Vec<&Row> = tel.rows.iter().filter(|r| r.id == VICTIM).collect();
    let last = victim.last().expect("rows of the lost robot");
    assert_eq!(last.mode, "lost", "the lost robot stays in the telemetry");
    assert!(
        last.p[2] < 0.1 && last.t > 9.9,
        "its motors stopped: it is on the ground at the end, {:?}",
        (last.t, last.p)
    );
    let others = Telemetry {
        rows: tel.rows.into_iter().filter(|r| r.id != VICTIM).collect(),
    };
    let d = min_pair_distance(&others);
    assert!(d >= TWO_R_M, "the other robots came {d} m close (< 2R)");
    for a in run.report["agents"].as_array().unwrap() {
        if a["id"] != VICTIM {
            assert_eq!(a["collisions"], 0, "{a}");
            assert_eq!(a["crashes"], 0, "{a}");
        }
    }
    eprintln!("others' min pair distance {d:.3} m");
}

#[test]
fn a_normal_run_reports_its_per_tick_compute() {
    let scenario = scenario_variant(
        "hover",
        &[("duration_s = 10.0", "duration_s = 3.0")],
        "ocompute",
    )
    .unwrap();
    let run = swarm_up(&scenario, "ocompute", &["--no-coordinator", "--no-plot"]).unwrap();
    let s = &run.summary;
    assert_eq!(s["ok"], true, "{s}");
    assert_eq!(s["lost_agents"], serde_json::json!([]), "{s}");
    let p99 = s["tick_compute_p99_us"].as_f64().unwrap_or(f64::NAN);
    let max = s["tick_compute_max_us"].as_f64().unwrap_or(f64::NAN);
    assert!(p99.is_finite() && max.is_finite(), "{s}");
    assert!(p99 > 0.0 && p99 <= max, "p99 {p99} µs, max {max} µs");
    let count = run.report["tick_compute_us"]["count"].as_u64().unwrap_or(0);
    let ticks = run.report["ticks"].as_u64().unwrap_or(0);
    assert!(
        count + 1 >= ticks && count <= ticks,
        "a sample per answered tick: {count} of {ticks}"
    );
    eprintln!("tick compute p99 {p99:.1} µs, max {max:.1} µs over {count} ticks");
}

/// `swarm ARGS --json` started in the background on `net`, its run folder
/// under `out` (for a test that acts on the run's processes while it runs;
/// read the result with [`finished_run`]).
fn swarm_spawn(
    args: &[String],
    net: &Net,
    out: &std::path::Path,
) -> anyhow::Result<std::process::Child> {
    std::process::Command::new(bin("swarm"))
        .args(args)
        .args(net.args())
        .args(["--json", "--no-build", "--out"])
        .arg(out)
        .env("SWARM_BIN_DIR", build())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .context("starting swarm")
}

/// The run folder the launcher made under `out`, once it exists.
fn run_dir_in(out: &std::path::Path) -> Option<std::path::PathBuf> {
    std::fs::read_dir(out)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .find(|p| p.is_dir())
}

/// Simulation time of the last complete row the plant wrote to
/// `dir/telemetry.csv` so far, s (the file is written in buffered chunks).
fn telemetry_t(dir: &std::path::Path) -> Option<f64> {
    let text = std::fs::read_to_string(dir.join("telemetry.csv")).ok()?;
    let complete = &text[..text.rfind('\n')?];
    complete.lines().last()?.split(',').next()?.parse().ok()
}

/// The pid of the running agent process `id` of the run in namespace `ns`.
fn agent_pid(ns: &str, id: u32) -> Option<u32> {
    let id_arg = format!(" --id {id} ");
    processes_mentioning(ns)
        .into_iter()
        .find(|(_, cmd)| cmd.contains("swarm-agent") && cmd.contains(&id_arg))
        .map(|(pid, _)| pid)
}

/// What a run started by [`swarm_spawn`] left behind once it exited,
/// whether it succeeded or not: its output and the run folder's
/// `summary.json` and `report.json`.
fn finished_run(child: std::process::Child, out: &std::path::Path) -> anyhow::Result<Run> {
    let output = child.wait_with_output().context("waiting for swarm")?;
    let dir =
        run_dir_in(out).ok_or_else(|| anyhow::anyhow!("no run folder in {}", out.display()))?;
    let read = |name: &str| -> anyhow::Result<serde_json::Value> {
        let text = std::fs::read_to_string(dir.join(name))
            .with_context(|| format!("reading {name} of {}", dir.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {name}"))
    };
    Ok(Run {
        summary: read("summary.json")?,
        report: read("report.json")?,
        output,
        dir,
    })
}
