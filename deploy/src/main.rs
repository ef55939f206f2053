//! `swarm`: the launcher and operator CLI of the swarm runtime.

mod bench;
mod binaries;
mod children;
mod launcher;
mod plot;
mod summary;

use anyhow::{bail, Result};
use clap::{Parser, Subcommand};
use std::path::{Path, PathBuf};
use swarm_net::NetArgs;

#[derive(Parser, Debug)]
#[command(
    name = "swarm",
    version,
    about = "Launch and operate a simulated robot swarm over Zenoh"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(clap::Args, Debug, Clone)]
struct RunArgs {
    #[command(flatten)]
    net: NetArgs,
    /// Simulation pacing: `max` (as fast as lockstep allows) or a factor of wall time (`1.0` = real time).
    #[arg(long, default_value = "max")]
    rate: String,
    /// Parent folder of the run folder.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Print the CONTRACT run summary as the last line of stdout (JSON).
    #[arg(long)]
    json: bool,
    /// Do not run `cargo build` for the child binaries first.
    #[arg(long)]
    no_build: bool,
    /// Do not start a coordinator.
    #[arg(long)]
    no_coordinator: bool,
    /// Do not draw paths.png.
    #[arg(long)]
    no_plot: bool,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Fly the demo mission (take off, a figure eight, land) with N agents.
    Demo {
        /// Number of agents.
        #[arg(long, default_value_t = 8)]
        agents: usize,
        #[command(flatten)]
        run: RunArgs,
    },
    /// Benchmarks that need the real processes.
    Bench {
        #[command(subcommand)]
        what: BenchCmd,
    },
    /// Run a scenario file (a path, or a name in deploy/scenarios/).
    Up {
        #[arg(long)]
        scenario: String,
        /// Keep only the first N vehicles of the scenario.
        #[arg(long)]
        agents: Option<usize>,
        #[command(flatten)]
        run: RunArgs,
    },
}

#[derive(Subcommand, Debug)]
enum BenchCmd {
    /// Lockstep real-time factor and sensor-to-command latency vs a bare Zenoh ping-pong.
    Lockstep {
        #[command(flatten)]
        net: NetArgs,
        /// Swarm sizes, comma separated.
        #[arg(long, default_value = "1,8,32,64", value_delimiter = ',')]
        agents: Vec<usize>,
        /// Simulated seconds per size.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Control (lockstep) rate, Hz.
        #[arg(long, default_value_t = 200.0)]
        control_hz: f64,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
}

fn scenarios_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios")
}

fn resolve_scenario(s: &str) -> Result<PathBuf> {
    let p = PathBuf::from(s);
    if p.is_file() {
        return Ok(p);
    }
    let named = scenarios_dir().join(format!("{s}.toml"));
    if named.is_file() {
        return Ok(named);
    }
    let mut names: Vec<String> = std::fs::read_dir(scenarios_dir())
        .map(|d| {
            d.filter_map(|e| e.ok())
                .filter_map(|e| {
                    e.path()
                        .file_stem()
                        .map(|s| s.to_string_lossy().to_string())
                })
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    bail!(
        "no scenario '{s}' (not a file; shipped scenarios: {})",
        names.join(", ")
    )
}

fn fmt(x: Option<f64>, scale: f64, digits: usize) -> String {
    x.map(|v| format!("{:.*}", digits, v * scale))
        .unwrap_or_else(|| "-".into())
}

async fn run_and_report(scenario: PathBuf, agents: Option<usize>, run: RunArgs) -> Result<bool> {
    let opts = launcher::RunOptions {
        net: run.net,
        scenario,
        agents,
        rate: run.rate,
        out_root: run.out,
        no_build: run.no_build,
        no_coordinator: run.no_coordinator,
        no_plot: run.no_plot,
        progress: true,
    };
    let result = launcher::run(opts).await?;
    eprintln!();
    eprint!("{}", summary::agent_table(&result.report));
    let s = &result.summary;
    eprintln!(
        "\n{}: {} agents, {:.1} s simulated in {:.1} s (x{:.2}), collisions {}, min separation {} m, est RMSE {} mm, track RMSE {} mm, missed ticks {}",
        s.scenario,
        s.agents,
        s.sim_time_s,
        s.wall_time_s,
        s.realtime_factor,
        s.collisions,
        fmt(s.min_separation_m, 1.0, 3),
        fmt(s.est_rmse_m, 1e3, 2),
        fmt(s.track_rmse_m, 1e3, 2),
        s.missed_ticks
    );
    eprintln!("summary, logs and plot in {}", result.run_dir.display());
    if run.json {
        println!("{}", serde_json::to_string(&result.summary)?);
    }
    Ok(s.ok)
}

fn main() {
    swarm_net::init_logging();
    let cli = Cli::parse();
    let rt = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(rt) => rt,
        Err(e) => {
            eprintln!("error: cannot start the tokio runtime: {e}");
            std::process::exit(2);
        }
    };
    let result = rt.block_on(async move {
        match cli.command {
            Cmd::Demo { agents, run } => {
                run_and_report(scenarios_dir().join("demo.toml"), Some(agents), run).await
            }
            Cmd::Bench {
                what:
                    BenchCmd::Lockstep {
                        net,
                        agents,
                        duration,
                        control_hz,
                        out,
                    },
            } => {
                let table = bench::lockstep(bench::LockstepBench {
                    net,
                    agents,
                    duration_s: duration,
                    control_hz,
                    out_root: out,
                })
                .await?;
                println!("{table}");
                Ok(true)
            }
            Cmd::Up {
                scenario,
                agents,
                run,
            } => run_and_report(resolve_scenario(&scenario)?, agents, run).await,
        }
    });
    match result {
        Ok(true) => {}
        Ok(false) => {
            eprintln!("error: the run finished but not every process exited cleanly");
            std::process::exit(1);
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
    }
}
