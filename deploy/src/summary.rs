//! The run summary of CONTRACT.md and the per-agent table.

use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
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
    /// The tracking error against the agents' own reported references
    /// (`track_rmse_m` is against the commanded path the plant derives
    /// from the scenario's mission).
    pub track_rmse_reported_m: Option<f64>,
    pub missed_ticks: u64,
    /// Targets the ground robots deposited in their bases (sum); `null`
    /// without ground robots.
    pub score: Option<u32>,
    /// Exit status of every child, `0` when all is well.
    pub exit_codes: Vec<(String, i32)>,
    pub run_dir: String,
    pub ok: bool,
    /// Messages refused by the processes (wrong, absurd or over-limit
    /// input), by class and by process.
    pub rejected_messages: Rejected,
    /// Actuator commands the plant clamped to their vehicle's limits.
    pub clamped_commands: u64,
    /// Scenario `capt` steps refused because two robots would have come
    /// closer than `2R` (the plans are in `capt-dispatch.json`); omitted
    /// when none.
    #[serde(skip_serializing_if = "is_zero")]
    pub capt_refused: usize,
    /// Wall time an agent spent from receiving a sensor frame to publishing
    /// its command, over all agents and ticks: the 99th percentile and the
    /// largest, µs (exact order statistics); `null` without samples.
    pub tick_compute_p99_us: Option<f64>,
    pub tick_compute_max_us: Option<f64>,
    /// Robots lost without the scenario asking for it (left, stopped
    /// answering or died); any makes `ok` false.
    pub lost_agents: Vec<u32>,
}

/// Refused messages of a run: each process logs its counters at exit
/// (`proto::codec::log_rejections`); the plant's are also in its report.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Rejected {
    pub total: u64,
    /// Summed over the processes, per `proto::RejectClass` name.
    pub by_class: BTreeMap<String, u64>,
    /// Per process (`plant`, `coordinator`, `agent-3`, ...), per class;
    /// processes that refused nothing are left out.
    pub by_process: BTreeMap<String, BTreeMap<String, u64>>,
}

impl Rejected {
    pub fn add(&mut self, process: &str, counts: &BTreeMap<String, u64>) {
        for (class, n) in counts.iter().filter(|(_, n)| **n > 0) {
            self.total += n;
            *self.by_class.entry(class.clone()).or_insert(0) += n;
            *self
                .by_process
                .entry(process.to_string())
                .or_default()
                .entry(class.clone())
                .or_insert(0) += n;
        }
    }

    /// Add the counters of the last rejection line of `log` (if any).
    pub fn add_log(&mut self, process: &str, log: &Path) {
        let Ok(text) = std::fs::read_to_string(log) else {
            return;
        };
        if let Some(c) = text
            .lines()
            .rev()
            .find_map(swarm_proto::codec::parse_rejections_line)
        {
            self.add(process, &c);
        }
    }
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl Summary {
    /// The summary of the plant's report `r`. `wall_time_s` is the
    /// plant's own figure, first simulated tick to last (CONTRACT: start-up
    /// and shutdown excluded); `launcher_wall_s` (the launcher's span from
    /// spawning to the plant's end, which includes the agents' start-up) is
    /// used only when the report has none.
    pub fn from_report(
        scenario: &str,
        r: &PlantReport,
        launcher_wall_s: f64,
        run_dir: &str,
    ) -> Self {
        let wall_time_s = if r.wall_time_s.is_finite() && r.wall_time_s > 0.0 {
            r.wall_time_s
        } else {
            launcher_wall_s
        };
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
            track_rmse_reported_m: r.track_rmse_reported_m,
            missed_ticks: r.missed_ticks,
            score: r.score,
            exit_codes: Vec::new(),
            run_dir: run_dir.to_string(),
            ok: true,
            rejected_messages: Rejected::default(),
            clamped_commands: r.clamped_commands,
            capt_refused: 0,
            tick_compute_p99_us: r.tick_compute_us.as_ref().map(|p| p.p99),
            tick_compute_max_us: r.tick_compute_us.as_ref().map(|p| p.max),
            lost_agents: r.lost_agents.clone(),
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
    let missed: Vec<(u32, u64)> = r
        .agents
        .iter()
        .filter(|a| a.plans_missed > 0)
        .map(|a| (a.id, a.plans_missed))
        .collect();
    if !missed.is_empty() {
        out.push_str(&format!(
            "!!! plans refused for missing their deadline (agent id, count): {missed:?}\n"
        ));
    }
    if !r.lost_agents.is_empty() {
        out.push_str(&format!(
            "!!! RUN FAILED: {} robot(s) LOST (left, stopped answering or died without the scenario asking): {:?}\n",
            r.lost_agents.len(),
            r.lost_agents
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rejections_add_up_over_processes_and_classes() {
        let dir = std::env::temp_dir().join(format!("swarm-summary-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let log = dir.join("agent-3.log");
        std::fs::write(
            &log,
            "x INFO agent up\nx INFO swarm_proto::codec: rejected messages by class total=5 rejected={\"malformed\":2,\"geofence\":3}\n",
        )
        .unwrap();
        let mut r = Rejected::default();
        r.add_log("agent-3", &log);
        r.add_log("agent-4", &dir.join("missing.log"));
        r.add(
            "plant",
            &[("malformed".to_string(), 4)].into_iter().collect(),
        );
        assert_eq!(r.total, 9);
        assert_eq!(r.by_class["malformed"], 6);
        assert_eq!(r.by_class["geofence"], 3);
        assert_eq!(r.by_process.len(), 2);
        assert_eq!(r.by_process["agent-3"]["geofence"], 3);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn the_wall_time_is_the_plants_first_tick_to_last() {
        let mut r = PlantReport {
            schema: swarm_proto::SCHEMA_VERSION,
            sim_time_s: 5.0,
            wall_time_s: 5.0009,
            ticks: 1000,
            missed_ticks: 0,
            collisions: 0,
            min_separation_m: None,
            est_rmse_m: None,
            track_rmse_m: None,
            track_rmse_reported_m: None,
            agents: Vec::new(),
            malformed: 0,
            rejected: Default::default(),
            clamped_commands: 0,
            finished: true,
            latency_us: None,
            score: None,
            tick_compute_us: None,
            lost_agents: Vec::new(),
        };
        // the launcher's span includes the agents' start-up (130 ms here)
        let s = Summary::from_report("hover", &r, 5.130, "d");
        assert_eq!(s.wall_time_s, 5.0009);
        assert_eq!(s.realtime_factor, 5.0 / 5.0009);
        // a report without the figure falls back to the launcher's
        r.wall_time_s = 0.0;
        assert_eq!(
            Summary::from_report("hover", &r, 5.130, "d").wall_time_s,
            5.130
        );
    }
}
