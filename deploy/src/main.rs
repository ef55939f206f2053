//! `swarm`: the launcher and operator CLI of the swarm runtime.

mod bench;
mod bench_formation;
mod binaries;
mod capt_dispatch;
mod children;
mod formation_cli;
mod incident_cli;
mod keys;
mod launcher;
mod plan;
mod plot;
mod query;
mod stop_cli;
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
    #[arg(long, default_value = "max", value_parser = checked_rate)]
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
    /// Assign the live airborne agents of a running swarm to goals with the
    /// coordinator's CAPT service and send each its trajectory.
    Capt {
        #[command(flatten)]
        net: NetArgs,
        /// Goals: JSON `[[x,y,z], ...]` (or `{"goals": ...}`) or TOML `goals = [...]`, m.
        #[arg(long)]
        goals: PathBuf,
        /// Robot radius R of the CAPT separation guarantee, m.
        #[arg(long, default_value_t = 0.15)]
        radius: f64,
        /// Speed limit, m/s (the coordinator's default, 1 m/s, without it).
        #[arg(long)]
        v_max: Option<f64>,
        /// Simulation time from now to the common start, s.
        #[arg(long, default_value_t = 1.0)]
        lead: f64,
        /// Print the dispatched plan as JSON on stdout.
        #[arg(long)]
        json: bool,
    },
    /// Put every agent of a running swarm into a formation (anonymous,
    /// neighbour-relative; leaders carry the absolute pose).
    Formation(formation_cli::FormationArgs),
    /// Land every agent of a running swarm (or `--id N`): wins over all
    /// they have queued, their mission's remaining steps included.
    Land(stop_cli::LandArgs),
    /// Hold every agent of a running swarm where it is (or `--id N`): wins
    /// over all they have queued, their mission's remaining steps included.
    Hover(stop_cli::StopArgs),
    /// Report an incident next to a building: the swarm takes positions
    /// around it (CAPT by the coordinator when up, else the local rules).
    Incident(incident_cli::IncidentArgs),
    /// Ask the coordinator (CAPT or health) and print the reply as JSON.
    Query {
        #[command(subcommand)]
        what: QueryCmd,
    },
    /// The keys of a secured deployment (`swarm keys init DIR`).
    Keys {
        #[command(subcommand)]
        what: keys::KeysCmd,
    },
    /// Plan a minimum-snap trajectory through waypoints and print it as JSON
    /// (optionally plotting position, velocity and thrust into a PNG).
    Plan(plan::PlanArgs),
    /// One side of the bare ping-pong of `swarm bench lockstep`, run as its
    /// own process like the plant and an agent (spawned by the benchmark).
    #[command(hide = true)]
    BenchPingPong {
        #[command(flatten)]
        net: NetArgs,
        #[arg(long, value_enum)]
        role: bench::PingPongRole,
        /// Measured round trips (after 100 of warm-up).
        #[arg(long, default_value_t = 2000)]
        count: usize,
        /// Payload size, bytes (about a sensor frame).
        #[arg(long, default_value_t = 200)]
        payload_bytes: usize,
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
enum QueryCmd {
    /// CAPT assignment: `--request FILE` with `{"starts", "goals", "radius", "v_max"}` (JSON).
    Capt {
        #[command(flatten)]
        net: NetArgs,
        #[arg(long)]
        request: PathBuf,
        /// Reply timeout, s.
        #[arg(long, default_value_t = 30.0)]
        timeout: f64,
    },
    /// The coordinator's health.
    Health {
        #[command(flatten)]
        net: NetArgs,
        /// Reply timeout, s.
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
}

/// Operator commands talk to a running swarm: `swarm up`'s router by default.
fn operator_net(mut net: NetArgs) -> NetArgs {
    if net.connect.is_empty() && net.listen.is_empty() {
        net.connect.push(net.default_endpoint().to_string());
    }
    net
}

fn timeout_of(s: f64) -> Result<std::time::Duration> {
    std::time::Duration::try_from_secs_f64(s)
        .map_err(|_| anyhow::anyhow!("--timeout must be a positive number of seconds, got {s}"))
}

/// `swarm bench lockstep` renames the key-directory flag of [`NetArgs`]
/// (`--secure DIR`) to `--keys DIR`: its own `--secure` asks for the secured runs.
const LOCKSTEP_KEYS_HELP: &str = "With --secure: the key directory of the secured runs \
     (`swarm keys init DIR --agents N`, N the largest size) instead of fresh keys";

#[derive(Subcommand, Debug)]
enum BenchCmd {
    /// Lockstep real-time factor and sensor-to-command latency vs a bare Zenoh ping-pong
    /// (with `--secure`, each run also secured: mutual TLS and access control).
    #[command(mut_arg("secure", |a| a.long("keys").help(LOCKSTEP_KEYS_HELP)))]
    Lockstep {
        #[command(flatten)]
        net: NetArgs,
        /// Run every repetition of every size twice, unsecured and then
        /// secured (mutual TLS on every link, the router's access control;
        /// fresh keys in a temporary directory), and report both side by side.
        #[arg(long = "secure")]
        compare_secure: bool,
        /// Swarm sizes, comma separated.
        #[arg(long, default_value = "1,8,32,64", value_delimiter = ',')]
        agents: Vec<usize>,
        /// Simulated seconds per size.
        #[arg(long, default_value_t = 10.0)]
        duration: f64,
        /// Control (lockstep) rate, Hz.
        #[arg(long, default_value_t = 200.0)]
        control_hz: f64,
        /// Repetitions per size (lockstep run and bare ping-pong each);
        /// medians and min/max are reported.
        #[arg(long, default_value_t = 3)]
        repeat: usize,
        /// Print one JSON object per swarm size, one a line, on stdout (the
        /// table goes to stderr).
        #[arg(long)]
        json: bool,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
    /// Neighbour traffic of the formation behaviour at constant density:
    /// local cells vs all-to-all (messages and CPU per agent).
    Formation {
        #[command(flatten)]
        net: NetArgs,
        /// Swarm sizes, comma separated.
        #[arg(long, default_value = "16,32,64", value_delimiter = ',')]
        agents: Vec<usize>,
        /// Simulated seconds per run (the formation starts at 1 s).
        #[arg(long, default_value_t = 6.0)]
        duration: f64,
        #[arg(long, default_value = "runs")]
        out: PathBuf,
    },
    /// CAPT query round trip through Zenoh (a coordinator child on loopback) beside the same solve in process.
    CaptQuery {
        /// Robot counts (M = N goals, unit cube), comma separated.
        #[arg(long, default_value = "1000", value_delimiter = ',')]
        robots: Vec<usize>,
        /// Repetitions per size (the median is reported).
        #[arg(long, default_value_t = 7)]
        reps: usize,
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

/// `--rate` is checked before anything is spawned (the plant applies it).
fn checked_rate(s: &str) -> Result<String, String> {
    swarm_core::pacing::Rate::parse(s).map(|_| s.to_string())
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
        agent_args: Vec::new(),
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
    if let Cmd::Plan(args) = &cli.command {
        // pure computation: no runtime, no network
        if let Err(e) = plan::main(args) {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
        return;
    }
    if let Cmd::Keys { what } = &cli.command {
        // local files only: no runtime, no network
        if let Err(e) = keys::main(what) {
            eprintln!("error: {e:#}");
            std::process::exit(1);
        }
        return;
    }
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
    match rt.block_on(run_command(cli.command)) {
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

/// Run one subcommand (all but `plan`); `Ok(false)` when a run finished
/// but not every process exited cleanly.
async fn run_command(command: Cmd) -> Result<bool> {
    match command {
        Cmd::Demo { agents, run } => {
            run_and_report(scenarios_dir().join("demo.toml"), Some(agents), run).await
        }
        Cmd::Up {
            scenario,
            agents,
            run,
        } => run_and_report(resolve_scenario(&scenario)?, agents, run).await,
        Cmd::Query { what } => query_command(what).await,
        Cmd::Incident(args) => {
            let net = operator_net(args.net.clone());
            println!("{}", incident_cli::send(&net, &args).await?);
            Ok(true)
        }
        Cmd::Formation(args) => {
            let net = operator_net(args.net.clone());
            println!("{}", formation_cli::send(&net, &args).await?);
            Ok(true)
        }
        Cmd::Land(args) => {
            let net = operator_net(args.stop.net.clone());
            let cmd = stop_cli::land_command(&args)?;
            println!("{}", stop_cli::send(&net, &args.stop, cmd).await?);
            Ok(true)
        }
        Cmd::Hover(args) => {
            let net = operator_net(args.net.clone());
            let cmd = swarm_proto::operator::CommandKind::Hover;
            println!("{}", stop_cli::send(&net, &args, cmd).await?);
            Ok(true)
        }
        Cmd::Capt {
            net,
            goals,
            radius,
            v_max,
            lead,
            json,
        } => {
            let request = CaptStep {
                radius,
                v_max,
                lead,
            };
            capt_command(operator_net(net), &goals, request, json).await
        }
        Cmd::Bench { what } => bench_command(what).await,
        Cmd::BenchPingPong {
            net,
            role,
            count,
            payload_bytes,
        } => {
            bench::ping_pong_process(&net, role, count, payload_bytes).await?;
            Ok(true)
        }
        Cmd::Plan(_) | Cmd::Keys { .. } => unreachable!("handled before the runtime starts"),
    }
}

/// `swarm query capt` / `swarm query health`.
async fn query_command(what: QueryCmd) -> Result<bool> {
    match what {
        QueryCmd::Capt {
            net,
            request,
            timeout,
        } => {
            println!(
                "{}",
                query::capt(&operator_net(net), &request, timeout_of(timeout)?).await?
            );
        }
        QueryCmd::Health { net, timeout } => {
            println!(
                "{}",
                query::health(&operator_net(net), timeout_of(timeout)?).await?
            );
        }
    }
    Ok(true)
}

/// The numbers of a `swarm capt` request (`--radius`, `--v-max`, `--lead`).
struct CaptStep {
    radius: f64,
    v_max: Option<f64>,
    lead: f64,
}

/// `swarm capt`: dispatch the live agents to the goals of `goals_file`.
async fn capt_command(net: NetArgs, goals_file: &Path, step: CaptStep, json: bool) -> Result<bool> {
    let goals = capt_dispatch::read_goals(goals_file)?;
    let keys = net.keys()?;
    let session = net.open("swarm-capt").await?;
    let cache = capt_dispatch::StateCache::new(&session, &keys).await?;
    let d = capt_dispatch::dispatch(
        &session,
        &keys,
        &cache,
        &capt_dispatch::DispatchRequest {
            goals: capt_dispatch::Goals::Fixed(goals),
            radius_m: step.radius,
            v_max_m_s: step.v_max,
            lead_s: step.lead,
            query_timeout: std::time::Duration::from_secs(30),
            state_timeout: std::time::Duration::from_secs(5),
        },
    )
    .await;
    let d = match d {
        Ok(d) => d,
        Err(e) => {
            // a refused plan is still shown (with its refusal)
            if let (true, Some(r)) = (json, e.downcast_ref::<capt_dispatch::Refused>()) {
                println!("{}", serde_json::to_string(&r.0)?);
            }
            drop(cache);
            let _ = session.close().await;
            return Err(e);
        }
    };
    eprintln!(
        "capt: {} agents assigned (certified {}, safe {}), start t = {:.2} s, duration {:.2} s, min separation {:.3} m",
        d.ids.len(), d.certified, d.safe, d.t0_s, d.duration_s, d.min_separation_m
    );
    if json {
        println!("{}", serde_json::to_string(&d)?);
    }
    drop(cache);
    let _ = session.close().await;
    Ok(true)
}

/// `swarm bench ...`.
async fn bench_command(what: BenchCmd) -> Result<bool> {
    match what {
        BenchCmd::Formation {
            net,
            agents,
            duration,
            out,
        } => {
            let table = bench_formation::formation(bench_formation::FormationBench {
                net,
                agents,
                duration_s: duration,
                out_root: out,
            })
            .await?;
            println!("{table}");
        }
        BenchCmd::CaptQuery { robots, reps } => {
            println!("{}", bench::capt_query(&robots, reps).await?);
        }
        BenchCmd::Lockstep {
            net,
            compare_secure,
            agents,
            duration,
            control_hz,
            repeat,
            json,
            out,
        } => {
            let bench = bench::LockstepBench {
                net,
                agents,
                duration_s: duration,
                control_hz,
                repeat,
                out_root: out,
                secure: compare_secure,
            };
            bench_lockstep(bench, json).await?;
        }
    }
    Ok(true)
}

/// `swarm bench lockstep`: the table on stdout, or with `json` the table on
/// stderr and one JSON object per swarm size on stdout.
async fn bench_lockstep(bench: bench::LockstepBench, json: bool) -> Result<()> {
    let rows = bench::lockstep(bench).await?;
    let table = bench::lockstep_table(&rows);
    if json {
        eprintln!("{table}");
        for r in &rows {
            println!("{}", serde_json::to_string(r)?);
        }
    } else {
        println!("{table}");
    }
    Ok(())
}
