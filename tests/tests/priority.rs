//! The operator's land wins over the mission queue, end to end: during
//! the formation-shapes scenario (12 crazyflies), a live broadcast `land`
//! sent by `swarm land` one second before the mission's queued ellipse step
//! puts every robot on the ground for good. Numbers come from the plant's
//! `telemetry.csv` (true positions every 20 ms), its report and the summary.

use anyhow::{Context, Result};
use std::process::{Command, Stdio};
use swarm_tests::*;

/// The queued mission step the land must win over (the ellipse), s.
const T_STEP_S: f64 = 28.0;
/// The operator's land, 1 s before it, s.
const T_LAND_S: f64 = 27.0;
/// Height under which a robot is on the ground, m (the agents declare
/// `landed` under 0.03 m estimated height).
const ON_GROUND_M: f64 = 0.05;
/// Mission steps queued after the land: ellipse (28 s), line (38 s) and
/// square (48 s); the scenario's steps stay queued past the shortened end.
const DROPPED_PER_ROBOT: u64 = 3;

#[test]
fn a_live_land_one_second_before_a_queued_formation_step_lands_every_robot_for_good() -> Result<()>
{
    build();
    // the shipped scenario, ended 8 s after the ellipse step would have started
    let scenario = scenario_variant(
        "formation-shapes",
        &[("duration_s = 58.0", "duration_s = 36.0")],
        "prio",
    )?;
    let net = Net::new("prio");
    let out_dir = tempdir("prio")?;
    let up = Command::new(bin("swarm"))
        .args(["up", "--scenario", &scenario.display().to_string()])
        .args(net.args())
        .args([
            "--json",
            "--no-build",
            "--no-plot",
            "--no-coordinator",
            "--out",
        ])
        .arg(&out_dir)
        .env("SWARM_BIN_DIR", build())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("starting swarm up")?;
    // the operator: waits for the simulation clock, then sends a live land
    let land = Command::new(bin("swarm"))
        .args([
            "land",
            "--duration",
            "3.0",
            "--at-sim-time",
            &T_LAND_S.to_string(),
        ])
        .args(["--ns", &net.ns, "--connect", &net.endpoint])
        .output()?;
    let out = up.wait_with_output()?;
    assert!(
        land.status.success(),
        "swarm land: {}",
        String::from_utf8_lossy(&land.stderr)
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&land.stdout)
            .lines()
            .last()
            .unwrap_or(""),
    )?;
    let t_sent = sent["sim_time_s"].as_f64().unwrap_or(f64::NAN);
    assert!(
        (T_LAND_S..T_LAND_S + 0.5).contains(&t_sent),
        "land sent at {t_sent} s: {sent}"
    );
    let stdout = String::from_utf8_lossy(&out.stdout).to_string();
    let summary: serde_json::Value = serde_json::from_str(stdout.lines().last().unwrap_or(""))?;
    assert_eq!(summary["collisions"], 0, "{summary}");
    assert_eq!(summary["ok"], true, "{summary}");
    let run_dir = std::path::PathBuf::from(summary["run_dir"].as_str().unwrap_or(""));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("report.json"))?)?;
    let tel = Telemetry::read(&run_dir.join("telemetry.csv"))?;
    let t_end = tel.rows.iter().map(|r| r.t).fold(0.0, f64::max);
    let (mut first_land, mut last_land, mut last_touchdown, mut z_max) =
        (f64::INFINITY, 0.0f64, 0.0f64, 0.0f64);
    for id in 0..12u32 {
        let rows: Vec<&Row> = tel.rows.iter().filter(|r| r.id == id).collect();
        // in formation before the land (the scenario did what it should)
        assert!(
            rows.iter()
                .any(|r| (T_LAND_S - 1.0..T_LAND_S).contains(&r.t) && r.mode == "formation"),
            "robot {id} was not in formation before the land"
        );
        let t_land = rows
            .iter()
            .find(|r| r.t >= T_LAND_S && r.mode == "land")
            .map(|r| r.t)
            .unwrap_or_else(|| panic!("robot {id} never landed"));
        assert!(t_land < T_STEP_S, "robot {id} began landing at {t_land} s");
        assert!(
            rows.iter().all(|r| r.t < t_land || r.mode != "formation"),
            "robot {id} back in formation after the land"
        );
        let touchdown = rows
            .iter()
            .find(|r| r.t > t_land && r.mode == "landed")
            .map(|r| r.t)
            .unwrap_or_else(|| panic!("robot {id} never touched down"));
        for r in rows.iter().filter(|r| r.t >= touchdown) {
            assert_eq!(r.mode, "landed", "robot {id} at {:.2} s", r.t);
            assert!(
                r.p[2] < ON_GROUND_M,
                "robot {id} at {:.2} s: z = {:.3} m",
                r.t,
                r.p[2]
            );
            z_max = z_max.max(r.p[2]);
        }
        assert!(
            touchdown < t_end - 1.0,
            "robot {id} touched down at {touchdown} s"
        );
        first_land = first_land.min(t_land);
        last_land = last_land.max(t_land);
        last_touchdown = last_touchdown.max(touchdown);
        let a = report["agents"]
            .as_array()
            .and_then(|a| a.iter().find(|a| a["id"] == id))
            .unwrap_or_else(|| panic!("robot {id} not in the report"));
        assert_eq!(a["final_mode"], "landed", "{a}");
        assert_eq!(a["commands_dropped"], DROPPED_PER_ROBOT, "{a}");
    }
    eprintln!(
        "land sent at {t_sent:.2} s; robots landing from {first_land:.2} to {last_land:.2} s \
         (step at {T_STEP_S} s), all down by {last_touchdown:.2} s, z <= {z_max:.3} m on the ground \
         until {t_end:.2} s, {DROPPED_PER_ROBOT} queued steps dropped per robot"
    );
    Ok(())
}
