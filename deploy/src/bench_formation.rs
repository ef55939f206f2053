//! `swarm bench formation`: neighbour traffic of the formation behaviour at
//! constant density, local cells vs all-to-all.
//!
//! For each swarm size `N` a scenario puts `N` crazyflies in the air on a
//! circle of `N · 0.8 m` perimeter (so the density along the formation is
//! the same for every `N`), half a slot away from the circle formation's
//! slots, and commands that circle. It runs twice: agents subscribed to
//! the 27 cells around them (the design), and to every cell
//! (`swarm-agent --neighbour-keys all`). Each agent logs at exit how many
//! neighbour messages it received, how long it was in formation mode
//! (simulation time) and its CPU time; the table gives the mean per agent
//! of messages per simulated second and of CPU seconds per simulated second.

use crate::launcher::{self, RunOptions};
use anyhow::{bail, Result};
use std::path::{Path, PathBuf};
use swarm_net::NetArgs;

/// Arc length between neighbouring slots of the benchmark's circle, m.
const SLOT_SPACING_M: f64 = 0.8;

fn scenario(n: usize, duration_s: f64, dir: &Path) -> Result<PathBuf> {
    let r = (n as f64 * SLOT_SPACING_M / std::f64::consts::TAU).max(1.0);
    let mut text = format!(
        "name = \"bench-formation-{n}\"\nduration_s = {duration_s}\n[sim]\naero = false\n[model_error]\nk_drag = 0.0\n\
         [[mission]]\nat_s = 1.0\naction = {{ type = \"formation\", shape = \"circle\", scale_m = {r}, \
         center_m = [0.0, 0.0, 1.0], leaders = [0] }}\n"
    );
    // airborne starts (hover at z = 1 m), half a slot off the slots
    for k in 0..n {
        let th = std::f64::consts::TAU * (k as f64 + 0.5) / n as f64;
        text.push_str(&format!(
            "[[vehicles]]\nid = {k}\nvehicle = \"crazyflie\"\np = [{:.4}, {:.4}, 1.0]\n",
            r * th.cos(),
            r * th.sin()
        ));
    }
    let path = dir.join(format!("bench-formation-{n}.toml"));
    std::fs::write(&path, text)?;
    Ok(path)
}

/// `key=value` from a tracing line.
fn field(line: &str, key: &str) -> Option<f64> {
    let pat = format!("{key}=");
    let at = line.find(&pat)? + pat.len();
    line[at..].split_whitespace().next()?.parse().ok()
}

/// Per agent (received msgs / formation s, CPU s / sim s) from its log.
fn agent_numbers(log: &Path, sim_s: f64) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text
        .lines()
        .rev()
        .find(|l| l.contains("neighbour traffic"))?;
    let received = field(line, "received")?;
    let formation_s = field(line, "formation_s")?;
    let cpu_s = field(line, "cpu_s")?;
    (formation_s > 0.0).then(|| (received / formation_s, cpu_s / sim_s))
}

pub struct FormationBench {
    pub net: NetArgs,
    pub agents: Vec<usize>,
    pub duration_s: f64,
    pub out_root: PathBuf,
}

pub async fn formation(b: FormationBench) -> Result<String> {
    if !(b.duration_s.is_finite() && b.duration_s > 3.0) {
        bail!("--duration must exceed 3 s (the formation starts at 1 s)");
    }
    let dir = std::env::temp_dir().join(format!("swarm-bench-formation-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    for &n in &b.agents {
        let path = scenario(n, b.duration_s, &dir)?;
        let mut row = format!("| {n} |");
        for mode in ["local", "all"] {
            eprintln!("formation bench: {n} agents, neighbour keys {mode} ...");
            let mut net = b.net.clone();
            if net.listen.is_empty() && net.connect.is_empty() {
                net.listen.push(launcher::DEFAULT_LISTEN.into());
            }
            let r = launcher::run(RunOptions {
                net,
                scenario: path.clone(),
                agents: None,
                rate: "max".into(),
                out_root: b.out_root.clone(),
                no_build: false,
                no_coordinator: true,
                no_plot: true,
                progress: false,
                agent_args: vec!["--neighbour-keys".into(), mode.into()],
            })
            .await?;
            let sim_s = r.summary.sim_time_s.max(1e-9);
            let per: Vec<(f64, f64)> = (0..n)
                .filter_map(|id| agent_numbers(&r.run_dir.join(format!("agent-{id}.log")), sim_s))
                .collect();
            if per.is_empty() {
                bail!(
                    "no agent logged its neighbour traffic in {}",
                    r.run_dir.display()
                );
            }
            let k = per.len() as f64;
            let msgs = per.iter().map(|p| p.0).sum::<f64>() / k;
            let cpu = per.iter().map(|p| p.1).sum::<f64>() / k;
            row.push_str(&format!(
                " {msgs:.0} | {:.1} | {:.2} |",
                cpu * 100.0,
                r.summary.realtime_factor
            ));
            eprintln!("  {mode}: {msgs:.0} msg/s per agent, CPU {:.1} % per agent (per simulated s), x{:.2}", cpu * 100.0, r.summary.realtime_factor);
        }
        rows.push(row);
    }
    let mut table = String::from(
        "| agents | local: msgs/agent/s | local: CPU %/agent | local: real-time factor | all-to-all: msgs/agent/s | all-to-all: CPU %/agent | all-to-all: real-time factor |\n|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        table.push_str(&r);
        table.push('\n');
    }
    Ok(table)
}
