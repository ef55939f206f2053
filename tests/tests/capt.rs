//! End-to-end tests of the coordinator's CAPT service: the
//! queryable of docs/CONTRACT.md from the `swarm query` CLI and from Python, and
//! CAPT flights of real agent processes dispatched by the launcher and by
//! `swarm capt`.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use swarm_tests::python::{python_with_requirements, skip_python, SKIP_PYTHON};
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// A coordinator alone on a private endpoint (killed on drop).
struct Coordinator {
    child: Child,
    net: Net,
}

impl Coordinator {
    fn start(tag: &str, extra: &[&str]) -> Self {
        let net = Net::new(tag);
        let child = Command::new(bin("swarm-coordinator"))
            .args(net.args())
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting swarm-coordinator");
        let c = Self { child, net };
        // wait until it answers its health query
        let until = Instant::now() + Duration::from_secs(20);
        loop {
            let out = c
                .swarm(&["query", "health", "--timeout", "1"])
                .output()
                .unwrap();
            if out.status.success() {
                let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
                assert!(h["serves"].to_string().contains("coordinator/capt"), "{h}");
                break;
            }
            assert!(Instant::now() < until, "coordinator never answered");
            std::thread::sleep(Duration::from_millis(200));
        }
        c
    }

    /// `swarm ARGS --ns NS --connect ENDPOINT`.
    fn swarm(&self, args: &[&str]) -> Command {
        let mut cmd = Command::new(bin("swarm"));
        cmd.args(args)
            .args(["--ns", &self.net.ns, "--connect", &self.net.endpoint]);
        cmd
    }

    fn query(&self, request: &Path) -> std::process::Output {
        self.swarm(&["query", "capt", "--request", &request.display().to_string()])
            .output()
            .expect("running swarm query")
    }
}

impl Drop for Coordinator {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn write_request(dir: &Path, name: &str, req: serde_json::Value) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, req.to_string()).unwrap();
    p
}

/// `n` pseudo-random points in the unit cube (64-bit LCG, Knuth's MMIX constants).
fn cloud(n: usize, seed: u64) -> Vec<[f64; 3]> {
    let mut x = seed;
    let mut next = || {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n).map(|_| [next(), next(), next()]).collect()
}

#[test]
fn capt_query_answers_refuses_with_reasons_and_serves_concurrently() {
    build();
    let c = Coordinator::start("capt", &[]);
    let dir = tempdir("captq").unwrap();

    // four robots on a line, goals in reverse order two metres away
    let ok = write_request(
        &dir,
        "ok.json",
        serde_json::json!({
            "starts": [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0], [3.0, 0.0, 1.0]],
            "goals": [[3.0, 2.0, 1.5], [2.0, 2.0, 1.5], [1.0, 2.0, 1.5], [0.0, 2.0, 1.5]],
            "radius": 0.1,
            "v_max": 1.0
        }),
    );
    let out = c.query(&ok);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    // straight across: start i -> goal 3 - i, each 2² + 0.5² = 4.25 m²
    assert_eq!(r["assignment"], serde_json::json!([3, 2, 1, 0]), "{r}");
    assert!((f(&r["cost"]) - 17.0).abs() < 1e-9, "{r}");
    // T = 15/8 · d_max / v_max (quintic peak rate), d_max = √4.25
    assert!(
        (f(&r["duration_s"]) - 15.0 / 8.0 * 4.25f64.sqrt()).abs() < 1e-9,
        "{r}"
    );
    // parallel lines one metre apart, synchronised: the gap stays 1 m
    assert!((f(&r["min_separation_m"]) - 1.0).abs() < 1e-9, "{r}");
    assert_eq!(r["safe"], true, "{r}");
    assert_eq!(r["certified"], true, "{r}");

    // refused requests name the reason, and the service keeps running
    for (name, req, needle) in [
        (
            "fewer_goals.json",
            serde_json::json!({"starts": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], "goals": [[0.0, 1.0, 0.0]], "radius": 0.1}),
            "at least as many goals",
        ),
        (
            "radius.json",
            serde_json::json!({"starts": [[0.0, 0.0, 0.0]], "goals": [[0.0, 1.0, 0.0]], "radius": 0.0}),
            "radius",
        ),
        (
            "shape.json",
            serde_json::json!({"starts": [[0.0, 0.0, 0.0, 0.0]], "goals": [[0.0, 1.0, 0.0]], "radius": 0.1}),
            "4 coordinates",
        ),
    ] {
        let out = c.query(&write_request(&dir, name, req));
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{name} was accepted");
        assert!(
            err.contains(needle),
            "{name}: '{err}' should say '{needle}'"
        );
    }

    // 10,000 robots are accepted and certified
    let n = 10_000;
    let big = write_request(
        &dir,
        "big.json",
        serde_json::json!({"starts": cloud(n, 1), "goals": cloud(n, 2), "radius": 0.001, "v_max": 1.0}),
    );
    let out = c.query(&big);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let a: Vec<u64> = r["assignment"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    let mut seen = vec![false; n];
    for &j in &a {
        assert!(!seen[j as usize], "goal {j} assigned twice");
        seen[j as usize] = true;
    }
    assert_eq!(r["certified"], true, "10,000 robots not certified");
    eprintln!("10,000 robots: solve {:.2} s", f(&r["solve_time_s"]));

    small_query_is_answered_while_a_big_solve_runs(&dir, &ok);

    // beyond the configured limit: a clear refusal
    let c2 = Coordinator::start("captlim", &["--max-robots", "3"]);
    let out = c2.query(&write_request(
        &dir,
        "four.json",
        serde_json::json!({"starts": cloud(4, 3), "goals": cloud(4, 4), "radius": 0.01}),
    ));
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("too large"));
}

/// `solves_in_progress` of the coordinator's health reply.
fn solves_in_progress(c: &Coordinator) -> u64 {
    let out = c
        .swarm(&["query", "health", "--timeout", "2"])
        .output()
        .expect("running swarm query health");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let h: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    h["solves_in_progress"]
        .as_u64()
        .unwrap_or_else(|| panic!("no solves_in_progress in {h}"))
}

/// The solver runs off the Zenoh runtime: a small query sent while a big
/// solve runs is answered before the big one ends. The overlap is
/// established from the coordinator's own account, not from timing: the big
/// solve is seen running (health) before the small query is sent and still
/// running after its reply came back. If the big solve ended too soon on
/// this machine to overlap, the request grows (×2, up to 160,000 robots)
/// until it does, so the check holds on any machine speed.
fn small_query_is_answered_while_a_big_solve_runs(dir: &Path, small: &Path) {
    let c = Coordinator::start(
        "captbig",
        &[
            "--max-robots",
            "200000",
            "--max-goals",
            "200000",
            "--max-payload-bytes",
            "64000000",
        ],
    );
    let mut n = 20_000;
    loop {
        let big = write_request(
            dir,
            &format!("big{n}.json"),
            serde_json::json!({"starts": cloud(n, 11), "goals": cloud(n, 12), "radius": 0.0001}),
        );
        let mut big_child = c
            .swarm(&[
                "query",
                "capt",
                "--request",
                &big.display().to_string(),
                "--timeout",
                "600",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // wait until the coordinator reports the big solve running
        let mut seen_running = false;
        while big_child.try_wait().unwrap().is_none() {
            if solves_in_progress(&c) >= 1 {
                seen_running = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let overlapped = seen_running
            && {
                let t0 = Instant::now();
                let out = c.query(small);
                assert!(
                    out.status.success(),
                    "{}",
                    String::from_utf8_lossy(&out.stderr)
                );
                let small_s = t0.elapsed().as_secs_f64();
                let still = solves_in_progress(&c) >= 1 && big_child.try_wait().unwrap().is_none();
                eprintln!("{n} robots solving: small query answered in {small_s:.3} s, big still running: {still}");
                still
            };
        let out = big_child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{n} robots: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        if overlapped {
            return;
        }
        assert!(
            n < 160_000,
            "a {n}-robot solve ended before a small query could be sent beside it"
        );
        n *= 2;
    }
}

#[test]
fn the_python_example_queries_the_service() {
    build();
    if skip_python() {
        eprintln!("{SKIP_PYTHON}=1: the Python interoperability test is skipped");
        return;
    }
    let python = python_with_requirements().unwrap_or_else(|e| panic!("{e:#}"));
    let c = Coordinator::start("capty", &[]);
    let example = workspace().join("docs/examples/capt_query.py");
    let run = |bad: bool| {
        let mut cmd = Command::new(&python);
        cmd.arg(&example)
            .args(["--connect", &c.net.endpoint, "--ns", &c.net.ns]);
        if bad {
            cmd.arg("--bad");
        }
        cmd.output().expect("running the Python example")
    };
    let out = run(false);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["assignment"], serde_json::json!([3, 2, 1, 0]), "{r}");
    assert!((f(&r["cost"]) - 17.0).abs() < 1e-9, "{r}");
    assert_eq!(r["safe"], true);
    let out = run(true);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("at least as many goals"));
}

/// Quintic time scaling of the CAPT lines.
fn beta(tau: f64) -> f64 {
    let t = tau.clamp(0.0, 1.0);
    t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
}

/// First time after which a robot stays within `eps` of its goal, from the
/// telemetry rows of agent `id` (truth), after `t_from`.
fn arrival(rows: &[&Row], goal: [f64; 3], eps: f64, t_from: f64) -> Option<f64> {
    let mut arrived = None;
    for r in rows.iter().filter(|r| r.t >= t_from) {
        let d = (0..3)
            .map(|k| (r.p[k] - goal[k]).powi(2))
            .sum::<f64>()
            .sqrt();
        if d <= eps {
            arrived.get_or_insert(r.t);
        } else {
            arrived = None;
        }
    }
    arrived
}

/// Arrival of the plan itself: (1 − β(τ))·d ≤ eps, by bisection (β is monotone).
fn planned_arrival(d: f64, eps: f64, t0: f64, duration: f64) -> f64 {
    if d <= eps {
        return t0;
    }
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if (1.0 - beta(mid)) * d <= eps {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    t0 + hi * duration
}

/// Check a dispatched plan against the flight: every robot at its goal
/// when the plan says, within 5% of the common duration.
fn check_arrivals(run: &Run, plan: &serde_json::Value) -> f64 {
    const EPS_M: f64 = 0.02;
    let t0 = f(&plan["t0_s"]);
    let duration = f(&plan["duration_s"]);
    let tel = run.telemetry().unwrap();
    let mut worst: f64 = 0.0;
    let ids = plan["ids"].as_array().unwrap();
    for (k, id) in ids.iter().enumerate() {
        let id = id.as_u64().unwrap() as u32;
        let goal: Vec<f64> = plan["goals"][k].as_array().unwrap().iter().map(f).collect();
        let start: Vec<f64> = plan["starts"][k]
            .as_array()
            .unwrap()
            .iter()
            .map(f)
            .collect();
        let goal = [goal[0], goal[1], goal[2]];
        let d = (0..3)
            .map(|i| (goal[i] - start[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let rows: Vec<&Row> = tel.rows.iter().filter(|r| r.id == id).collect();
        let a = arrival(&rows, goal, EPS_M, t0)
            .unwrap_or_else(|| panic!("agent {id} never reached its goal {goal:?}"));
        let planned = planned_arrival(d, EPS_M, t0, duration);
        let dev = (a - planned).abs() / duration;
        worst = worst.max(dev);
        assert!(
            dev <= 0.05,
            "agent {id}: arrived at {a:.3} s, planned {planned:.3} s (T = {duration:.3} s)"
        );
        assert!(a <= t0 + 1.05 * duration, "agent {id} late: {a:.3} s");
    }
    worst
}

#[test]
fn fifty_robots_fly_their_capt_assignment_without_collision() {
    let run = swarm_up(&shipped("capt50"), "capt50", &["--no-plot"]).unwrap();
    let s = &run.summary;
    assert_eq!(s["agents"], 50, "{s}");
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    let plans: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.dir.join("capt-dispatch.json")).unwrap())
            .unwrap();
    let plan = &plans[0];
    assert_eq!(plan["ids"].as_array().unwrap().len(), 50, "{plan}");
    assert_eq!(plan["certified"], true);
    assert_eq!(plan["safe"], true);
    let r = f(&plan["radius_m"]);
    // CAPT's guarantee, checked in the simulation over the whole run
    assert!(f(&s["min_separation_m"]) >= 2.0 * r, "{s}");
    assert!(f(&plan["min_separation_m"]) > 2.0 * r, "{plan}");
    let worst = check_arrivals(&run, plan);
    eprintln!(
        "capt50: min separation {:.3} m (plan {:.3} m), worst arrival deviation {:.1}% of T = {:.2} s",
        f(&s["min_separation_m"]),
        f(&plan["min_separation_m"]),
        100.0 * worst,
        f(&plan["duration_s"])
    );
}

/// `swarm capt --goals FILE` against a swarm started with `swarm up`.
#[test]
fn swarm_capt_dispatches_a_running_swarm() -> Result<()> {
    build();
    let dir = tempdir("captcli")?;
    let scenario = dir.join("three.toml");
    std::fs::write(
        &scenario,
        "name = \"capt-cli\"\nduration_s = 14.0\n[sim]\naero = false\n[model_error]\nk_drag = 0.0\n\
         [[groups]]\ncount = 3\nvehicle = \"crazyflie\"\nspacing_m = 1.0\ncolumns = 3\n\
         [[mission]]\nat_s = 0.2\naction = { type = \"takeoff\", height_m = 1.0, duration_s = 2.0 }\n",
    )?;
    let goals = dir.join("goals.json");
    std::fs::write(
        &goals,
        "[[0.5, 1.5, 1.5], [1.5, 1.5, 1.2], [-0.5, 1.5, 1.8]]",
    )?;
    let net = Net::new("captcli");
    let out_dir = dir.join("runs");
    let up = Command::new(bin("swarm"))
        .args(["up", "--scenario", &scenario.display().to_string()])
        .args(net.args())
        .args([
            "--rate",
            "1.0",
            "--json",
            "--no-build",
            "--no-plot",
            "--out",
        ])
        .arg(&out_dir)
        .env("SWARM_BIN_DIR", build())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting swarm up")?;
    // retry until the agents hover (the command refuses before that)
    let until = Instant::now() + Duration::from_secs(60);
    let plan: serde_json::Value = loop {
        let out = Command::new(bin("swarm"))
            .args(["capt", "--goals", &goals.display().to_string(), "--json"])
            .args(["--ns", &net.ns, "--connect", &net.endpoint])
            .output()?;
        if out.status.success() {
            let stdout = String::from_utf8_lossy(&out.stdout).to_string();
            break serde_json::from_str(stdout.lines().last().unwrap_or(""))?;
        }
        assert!(
            Instant::now() < until,
            "swarm capt never succeeded: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        std::thread::sleep(Duration::from_millis(500));
    };
    // while they fly, a dispatch to goals 5 cm apart is refused: exit 1,
    // the closest pair named, the refused plan on stdout, nothing sent
    // (the arrivals below are those of the first plan)
    let close = dir.join("close.json");
    std::fs::write(
        &close,
        "[[0.5, 1.5, 1.5], [0.55, 1.5, 1.5], [0.6, 1.5, 1.5]]",
    )?;
    let refused = Command::new(bin("swarm"))
        .args(["capt", "--goals", &close.display().to_string(), "--json"])
        .args(["--ns", &net.ns, "--connect", &net.endpoint])
        .output()?;
    let err = String::from_utf8_lossy(&refused.stderr);
    assert_eq!(refused.status.code(), Some(1), "{err}");
    assert!(
        err.contains("CAPT dispatch refused") && err.contains("2R = 0.300 m"),
        "{err}"
    );
    let shown: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&refused.stdout)
            .lines()
            .last()
            .unwrap_or(""),
    )?;
    assert_eq!(shown["sent"], false, "{shown}");
    assert!(
        (f(&shown["refusal"]["separation_m"]) - 0.05).abs() < 1e-6,
        "{shown}"
    );
    let out = up.wait_with_output()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))?;
    assert_eq!(summary["collisions"], 0, "{summary}");
    assert_eq!(plan["ids"].as_array().map(|a| a.len()), Some(3), "{plan}");
    let run_dir = PathBuf::from(summary["run_dir"].as_str().unwrap());
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("report.json"))?)?;
    let run = Run {
        output: out,
        summary,
        report,
        dir: run_dir,
    };
    check_arrivals(&run, &plan);
    Ok(())
}

/// A `capt` step whose goals are 5 cm apart (closer than 2R = 0.30 m, the
/// robots' own size): the dispatch is refused, naming the closest pair;
/// no line is sent, so the robots keep hovering where they were.
#[test]
fn a_capt_step_with_goals_closer_than_2r_is_refused_and_the_robots_hold() {
    const R_M: f64 = 0.15;
    const T_STEP_S: f64 = 4.0;
    // hovering robots hold their point within the controller's error
    const HOLD_M: f64 = 0.03;
    let dir = tempdir("captclose").unwrap();
    let scenario = dir.join("close.toml");
    let goals = [
        [0.0, 2.0, 1.0],
        [0.05, 2.0, 1.0],
        [0.10, 2.0, 1.0],
        [0.15, 2.0, 1.0],
    ];
    let goals_toml: Vec<String> = goals
        .iter()
        .map(|g| format!("[{}, {}, {}]", g[0], g[1], g[2]))
        .collect();
    std::fs::write(
        &scenario,
        format!(
            "name = \"capt-close\"\nduration_s = 9.0\n[sim]\naero = false\n[model_error]\nk_drag = 0.0\n\
             [[groups]]\ncount = 4\nvehicle = \"crazyflie\"\nspacing_m = 1.0\ncolumns = 4\n\
             [[mission]]\nat_s = 0.2\naction = {{ type = \"takeoff\", height_m = 1.0, duration_s = 2.0 }}\n\
             [[mission]]\nat_s = {T_STEP_S}\naction = {{ type = \"capt\", radius_m = {R_M}, v_max_m_s = 1.0, lead_s = 1.0, goals_m = [{}] }}\n",
            goals_toml.join(", ")
        ),
    )
    .unwrap();
    let run = swarm_up(&scenario, "captclose", &["--no-plot"]).unwrap();
    let s = &run.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    assert_eq!(s["capt_refused"], 1, "{s}");
    assert!(
        run.stderr().contains("CAPT dispatch refused"),
        "{}",
        run.stderr()
    );
    let plans: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.dir.join("capt-dispatch.json")).unwrap())
            .unwrap();
    let plan = &plans[0];
    assert_eq!(plan["sent"], false, "{plan}");
    let r = &plan["refusal"];
    assert_eq!(r["kind"], "goals_too_close", "{r}");
    assert!((f(&r["required_m"]) - 2.0 * R_M).abs() < 1e-12, "{r}");
    let sep = f(&r["separation_m"]);
    // the assigned goals of neighbouring robots are 5 cm apart
    assert!((sep - 0.05).abs() < 1e-6, "{r}");
    let pair: Vec<[f64; 3]> = (0..2)
        .map(|k| std::array::from_fn(|i| f(&r["goals"][k][i])))
        .collect();
    assert!(pair.iter().all(|g| goals.contains(g)), "{r}");
    let ids: Vec<u64> = (0..2).map(|k| r["ids"][k].as_u64().unwrap()).collect();
    assert!(ids[0] != ids[1] && ids.iter().all(|&i| i < 4), "{r}");
    // the robots hold where they hovered at the step
    let tel = run.telemetry().unwrap();
    let mut worst: f64 = 0.0;
    for id in 0..4u32 {
        let rows: Vec<&Row> = tel
            .rows
            .iter()
            .filter(|r| r.id == id && r.t >= T_STEP_S)
            .collect();
        let p0 = rows.first().map(|r| r.p).expect("telemetry after the step");
        for row in &rows {
            let d = (0..3)
                .map(|k| (row.p[k] - p0[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            worst = worst.max(d);
            assert!(
                d < HOLD_M,
                "agent {id} moved {d:.3} m by t = {:.2} s",
                row.t
            );
            assert_ne!(row.mode, "track", "agent {id} got a line");
        }
    }
    eprintln!(
        "refused: robots {ids:?}, separation {sep:.3} m < 2R = {:.2} m; robots held within {worst:.4} m",
        2.0 * R_M
    );
}
