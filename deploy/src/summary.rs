//! The run summary of CONTRACT.md and the per-agent table.

use serde::Serialize;
use swarm_proto::plant::PlantReport;

/// CONTRACT.md run summary (the last line of `--json` output and `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub agents: usize,
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub realtime_factor: f64,
    pub collisions: u64,
    /// `null` when undefined (fewer than two vehicles, nothing estimated or tracked).
    pub min_separation_m: Option<f64>,
    pub est_rmse_m: Option<f64>,
    pub track_rmse_m: Option<f64>,
    pub missed_ticks: u64,
    /// Targets the ground robots deposited in their bases (sum); `null`
    /// without ground robots.
    pub score: Option<u32>,
    /// Exit status of every child, `0` when all is well.
    pub exit_codes: Vec<(String, i32)>,
    pub run_dir: String,
    pub ok: bool,
    /// Scenario `capt` steps refused because two robots would have come
    /// closer than `2R` (the plans are in `capt-dispatch.json`); omitted
    /// when none.
    #[serde(skip_serializing_if = "is_zero")]
    pub capt_refused: usize,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Summary {
    pub fn from_report(scenario: &str, r: &PlantReport, wall_time_s: f64, run_dir: &str) -> Self {
        Self {
            scenario: scenario.to_string(),
            agents: r.agents.len(),
            sim_time_s: r.sim_time_s,
            wall_time_s,
            realtime_factor: if wall_time_s > 0.0 {
                r.sim_time_s / wall_time_s
            } else {
                0.0
            },
            collisions: r.collisions,
            min_separation_m: r.min_separation_m,
            est_rmse_m: r.est_rmse_m,
            track_rmse_m: r.track_rmse_m,
            missed_ticks: r.missed_ticks,
            score: r.score,
            exit_codes: Vec::new(),
            run_dir: run_dir.to_string(),
            ok: true,
            capt_refused: 0,
        }
    }
}

/// A fixed-width table, one row per agent.
pub fn agent_table(r: &PlantReport) -> String {
    let mut out = String::new();
    out.push_str(&format!(
        "{:>4} {:<12} {:>7} {:>6} {:>9} {:>10} {:>9} {:>7} {:>7} {:>22} {:<8}\n",
        "id",
        "vehicle",
        "ticks",
        "missed",
        "est[mm]",
        "track[mm]",
        "max[mm]",
        "contact",
        "dropped",
        "final p [m]",
        "mode"
    ));
    let mm = |x: Option<f64>| match x {
        Some(x) if x.is_finite() => format!("{:.2}", x * 1e3),
        _ => "-".to_string(),
    };
    for a in &r.agents {
        out.push_str(&format!(
            "{:>4} {:<12} {:>7} {:>6} {:>9} {:>10} {:>9} {:>7} {:>7} {:>22} {:<8}\n",
            a.id,
            a.vehicle,
            a.ticks,
            a.missed_ticks,
            mm(a.est_rmse_m),
            mm(a.track_rmse_m),
            mm(Some(a.track_max_m)),
            a.collisions + a.crashes,
            a.commands_dropped,
            format!(
                "({:.2}, {:.2}, {:.2})",
                a.final_p[0], a.final_p[1], a.final_p[2]
            ),
            a.final_mode
        ));
    }
    out
}
