//! `swarm demo` / `swarm up`: host the router, spawn the plant, the
//! coordinator and one agent process per vehicle, watch them, and collect
//! the run summary.

use crate::binaries;
use crate::capt_dispatch::{self, DispatchRequest, Dispatched, Refused, StateCache};
use crate::children::{self, Fleet};
use crate::summary::{agent_table, Summary};
use anyhow::{anyhow, bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use swarm_core::scenario::{MissionAction, Scenario};
use swarm_net::NetArgs;
use swarm_proto::plant::{Clock, PlantReport};
use tokio::io::AsyncReadExt;

/// Default endpoint on which the launcher's router listens (CONTRACT.md).
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub net: NetArgs,
    pub scenario: PathBuf,
    /// Keep only the first N vehicles of the scenario.
    pub agents: Option<usize>,
    /// `max` or a wall-clock pacing factor (`1.0` = real time).
    pub rate: String,
    /// Parent of the run folder (`runs/` by default).
    pub out_root: PathBuf,
    pub no_build: bool,
    pub no_coordinator: bool,
    pub no_plot: bool,
    /// Print progress lines to stderr.
    pub progress: bool,
    /// Extra arguments for every agent process (e.g. `--neighbour-keys all`).
    pub agent_args: Vec<String>,
}

/// A process step of the scenario, run by the launcher.
enum ProcStep {
    Kill(Vec<u32>),
    Start(Vec<u32>),
    Incident(swarm_proto::operator::Incident),
}

/// A finished run.
pub struct RunResult {
    pub summary: Summary,
    pub report: PlantReport,
    pub run_dir: PathBuf,
}

/// `YYYYMMDD-HHMMSS` in UTC (Howard Hinnant's civil-from-days).
fn timestamp() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}{m:02}{d:02}-{:02}{:02}{:02}",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

fn make_run_dir(root: &Path, name: &str) -> Result<PathBuf> {
    let base = root.join(format!("{}-{name}", timestamp()));
    let mut dir = base.clone();
    let mut k = 1;
    while dir.exists() {
        dir = PathBuf::from(format!("{}-{k}", base.display()));
        k += 1;
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    Ok(dir)
}

/// The endpoint children connect to for a router listening on `listen`.
fn connect_endpoint_for(listen: &str) -> String {
    listen
        .replace("0.0.0.0", "127.0.0.1")
        .replace("[::]", "[::1]")
}

pub async fn run(opts: RunOptions) -> Result<RunResult> {
    let mut scenario = Scenario::load(&opts.scenario)?;
    if let Some(n) = opts.agents {
        if n == 0 {
            bail!("--agents must be at least 1");
        }
        if n > scenario.vehicles.len() {
            bail!(
                "--agents {n}: scenario {} has only {} vehicles",
                opts.scenario.display(),
                scenario.vehicles.len()
            );
        }
        scenario.truncate_vehicles(n);
    }
    let run_dir = make_run_dir(&opts.out_root, &scenario.name)?;
    // Children read this effective copy, so every process sees the same scenario.
    let scenario_copy = run_dir.join("scenario.toml");
    std::fs::write(
        &scenario_copy,
        toml::to_string_pretty(&scenario).context("serialising the scenario")?,
    )?;

    // `capt` mission steps are run here, by querying the coordinator.
    let mut capt_steps: Vec<(f64, DispatchRequest)> = scenario
        .mission
        .iter()
        .filter_map(|m| match &m.action {
            MissionAction::Capt {
                goals_m,
                radius_m,
                v_max_m_s,
                lead_s,
            } => Some((
                m.at_s,
                DispatchRequest {
                    goals: capt_dispatch::Goals::Fixed(goals_m.clone()),
                    radius_m: *radius_m,
                    v_max_m_s: *v_max_m_s,
                    lead_s: *lead_s,
                    query_timeout: Duration::from_secs(30),
                    state_timeout: Duration::from_secs(5),
                },
            )),
            _ => None,
        })
        .collect();
    capt_steps.sort_by(|a, b| a.0.total_cmp(&b.0));
    // `kill_agents` / `start_agents` steps are run here too.
    let mut proc_steps: Vec<(f64, ProcStep)> = scenario
        .mission
        .iter()
        .filter_map(|m| match &m.action {
            MissionAction::KillAgents { ids } => Some((m.at_s, ProcStep::Kill(ids.clone()))),
            MissionAction::StartAgents { ids } => Some((m.at_s, ProcStep::Start(ids.clone()))),
            MissionAction::Incident {
                p_m,
                standoff_m,
                altitude_m,
                radius_m,
            } => scenario.world.nearest_box(*p_m).map(|b| {
                (
                    m.at_s,
                    ProcStep::Incident(swarm_proto::operator::Incident {
                        schema: swarm_proto::SCHEMA_VERSION,
                        p_m: *p_m,
                        building_min_m: b.min_m,
                        building_max_m: b.max_m,
                        standoff_m: *standoff_m,
                        altitude_m: *altitude_m,
                        radius_m: *radius_m,
                    }),
                )
            }),
            _ => None,
        })
        .collect();
    proc_steps.sort_by(|a, b| b.0.total_cmp(&a.0)); // pop() gives the earliest
    capt_steps.reverse(); // pop() gives the earliest
    if !capt_steps.is_empty() && opts.no_coordinator {
        bail!(
            "scenario {} has capt steps: it needs the coordinator (drop --no-coordinator)",
            scenario.name
        );
    }

    binaries::ensure_built(opts.no_build)?;
    let plant_bin = binaries::locate("swarm-plant")?;
    let agent_bin = binaries::locate("swarm-agent")?;
    let coord_bin = binaries::locate("swarm-coordinator")?;

    // Topology: our own router unless the user points us at one elsewhere.
    let mut net = opts.net.clone();
    let keys = net.keys()?;
    let host_router = !net.listen.is_empty() || net.connect.is_empty();
    if host_router && net.listen.is_empty() {
        net.listen.push(DEFAULT_LISTEN.to_string());
    }
    let child_endpoint = if host_router {
        connect_endpoint_for(&net.listen[0])
    } else {
        net.connect[0].clone()
    };
    let session = net.open("swarm").await?;
    if host_router {
        eprintln!("router listening on {}", net.listen.join(", "));
    } else {
        eprintln!("using the router at {child_endpoint}");
    }
    eprintln!("run folder {}", run_dir.display());

    let base = NetArgs::child_args(&net.ns, &child_endpoint);
    let scen = scenario_copy.display().to_string();
    let mut fleet = Fleet::default();

    let clock = std::sync::Arc::new(std::sync::Mutex::new(None::<Clock>));
    let clock_sub = {
        let clock = clock.clone();
        session
            .declare_subscriber(keys.plant_clock())
            .callback(move |s| {
                if let Ok(c) = swarm_proto::decode::<Clock>(&s.payload().to_bytes()) {
                    if let Ok(mut g) = clock.lock() {
                        *g = Some(c);
                    }
                }
            })
            .await
            .map_err(|e| anyhow!("subscribing to the plant clock: {e}"))?
    };

    let states = std::sync::Arc::new(StateCache::new(&session, &keys).await?);
    let mut dispatches: Vec<Dispatched> = Vec::new();
    let mut pending: Option<tokio::task::JoinHandle<Result<Dispatched>>> = None;

    let mut plant_args = vec!["run".to_string(), "--scenario".into(), scen.clone()];
    plant_args.extend(["--rate".into(), opts.rate.clone()]);
    plant_args.extend(["--out".into(), run_dir.display().to_string()]);
    plant_args.extend(base.iter().cloned());
    let mut plant = children::spawn(
        "plant",
        &plant_bin,
        &plant_args,
        &run_dir.join("plant.log"),
        true,
    )?;
    let mut plant_stdout = plant
        .child
        .stdout
        .take()
        .ok_or_else(|| anyhow!("plant stdout not captured"))?;
    let stdout_task = tokio::spawn(async move {
        let mut s = String::new();
        let _ = plant_stdout.read_to_string(&mut s).await;
        s
    });
    fleet.push(plant);
    if !opts.no_coordinator {
        fleet.push(children::spawn(
            "coordinator",
            &coord_bin,
            &base,
            &run_dir.join("coordinator.log"),
            false,
        )?);
    }
    let spawn_agent = |id: u32, log: PathBuf| {
        let mut args = vec![
            "--id".to_string(),
            id.to_string(),
            "--scenario".into(),
            scen.clone(),
        ];
        args.extend(base.iter().cloned());
        args.extend(opts.agent_args.iter().cloned());
        children::spawn(&format!("agent-{id}"), &agent_bin, &args, &log, false)
    };
    for v in scenario.vehicles.iter().filter(|v| v.spawn) {
        fleet.push(spawn_agent(
            v.id,
            run_dir.join(format!("agent-{}.log", v.id)),
        )?);
    }
    // processes killed on purpose by a `kill_agents` step (index in the fleet)
    let mut killed: Vec<usize> = Vec::new();
    let mut starts = 0usize;
    eprintln!(
        "spawned plant, {}{} agents ({} s of simulation, rate {})",
        if opts.no_coordinator {
            ""
        } else {
            "coordinator, "
        },
        scenario.vehicles.iter().filter(|v| v.spawn).count(),
        scenario.duration_s,
        opts.rate
    );

    let started = Instant::now();
    let mut last_progress = Instant::now();
    let failure: Option<String> = loop {
        tokio::select! {
            _ = tokio::signal::ctrl_c() => break Some("interrupted (Ctrl-C)".into()),
            _ = tokio::time::sleep(Duration::from_millis(50)) => {}
        }
        let exited = fleet.reap();
        let mut fail = None;
        let mut plant_done = false;
        for i in exited {
            let p = &fleet.procs[i];
            let st = p.status.expect("reaped");
            if p.name == "plant" {
                plant_done = true;
                if !st.success() {
                    fail = Some(format!("plant failed ({})", children::describe(&st)));
                }
            } else if !st.success() && !killed.contains(&i) {
                fail = Some(format!(
                    "{} exited early ({})\n  last log lines of {}:\n    {}",
                    p.name,
                    children::describe(&st),
                    p.log.display(),
                    p.last_log_lines(12).join("\n    ")
                ));
            }
        }
        if fail.is_some() {
            break fail;
        }
        if plant_done {
            break None;
        }
        if pending.as_ref().is_some_and(|h| h.is_finished()) {
            if let Some(h) = pending.take() {
                match h.await {
                    Ok(Ok(d)) => {
                        eprintln!(
                            "  capt: {} agents assigned (certified {}, safe {}), start t = {:.2} s, duration {:.2} s, min separation {:.3} m, query {:.1} ms",
                            d.ids.len(), d.certified, d.safe, d.t0_s, d.duration_s, d.min_separation_m, d.query_wall_s * 1e3
                        );
                        dispatches.push(d);
                    }
                    // a refused plan (robots would come closer than 2R):
                    // nothing was sent, the robots keep hovering, the run goes on
                    Ok(Err(e)) => match e.downcast::<Refused>() {
                        Ok(Refused(plan)) => {
                            if let Some(r) = &plan.refusal {
                                eprintln!("  capt: {r}");
                            }
                            dispatches.push(*plan);
                        }
                        Err(e) => break Some(format!("capt step failed: {e:#}")),
                    },
                    Err(e) => break Some(format!("capt step failed: {e}")),
                }
            }
        }
        let t_now = clock.lock().ok().and_then(|g| g.as_ref().map(|c| c.t));
        if pending.is_none()
            && capt_steps
                .last()
                .is_some_and(|(at, _)| t_now.is_some_and(|t| t >= *at))
        {
            if let Some((_, req)) = capt_steps.pop() {
                let (session, keys, states) = (session.clone(), keys.clone(), states.clone());
                pending = Some(tokio::spawn(async move {
                    capt_dispatch::dispatch(&session, &keys, &states, &req).await
                }));
            }
        }
        while proc_steps
            .last()
            .is_some_and(|(at, _)| t_now.is_some_and(|t| t >= *at))
        {
            let Some((at, step)) = proc_steps.pop() else {
                break;
            };
            match step {
                ProcStep::Kill(ids) => {
                    for id in ids {
                        let name = format!("agent-{id}");
                        for (i, p) in fleet.procs.iter().enumerate() {
                            if p.name == name && p.status.is_none() {
                                p.signal(libc::SIGKILL);
                                killed.push(i);
                            }
                        }
                    }
                    eprintln!("  t = {at:.2} s: killed agents by scenario step");
                }
                ProcStep::Start(ids) => {
                    for id in ids {
                        let running = fleet
                            .procs
                            .iter()
                            .any(|p| p.name == format!("agent-{id}") && p.status.is_none());
                        if running {
                            eprintln!("  start_agents: agent {id} is already running");
                            continue;
                        }
                        starts += 1;
                        let log = run_dir.join(format!("agent-{id}-start{starts}.log"));
                        fleet.push(spawn_agent(id, log)?);
                    }
                    eprintln!("  t = {at:.2} s: started agents by scenario step");
                }
                ProcStep::Incident(inc) => {
                    let key = keys.incident();
                    let bytes = swarm_proto::encode(&inc)?;
                    session
                        .put(&key, bytes)
                        .await
                        .map_err(|e| anyhow!("publishing the incident on {key}: {e}"))?;
                    eprintln!(
                        "  t = {at:.2} s: incident at {:?} published (building {:?}–{:?})",
                        inc.p_m, inc.building_min_m, inc.building_max_m
                    );
                }
            }
        }
        if opts.progress && last_progress.elapsed() > Duration::from_secs(2) {
            last_progress = Instant::now();
            if let Some(c) = clock.lock().ok().and_then(|g| g.clone()) {
                let wall = started.elapsed().as_secs_f64();
                eprintln!(
                    "  t = {:6.2} / {:.1} s   agents {:3}   realtime factor {:.2}",
                    c.t,
                    scenario.duration_s,
                    c.agents.len(),
                    c.t / wall.max(1e-9)
                );
            } else {
                eprintln!(
                    "  waiting for the plant to start ({:.0} s)",
                    started.elapsed().as_secs_f64()
                );
            }
        }
    };
    let wall_time_s = started.elapsed().as_secs_f64();

    if let Some(msg) = failure {
        fleet.shutdown(Duration::from_secs(3)).await;
        let plant = &fleet.procs[0];
        let tail = plant.last_log_lines(8).join("\n    ");
        drop(clock_sub);
        let _ = session.close().await;
        bail!(
            "run failed: {msg}\n  last plant log lines:\n    {tail}\n  logs in {}",
            run_dir.display()
        );
    }

    if !dispatches.is_empty() {
        std::fs::write(
            run_dir.join("capt-dispatch.json"),
            serde_json::to_string_pretty(&dispatches)?,
        )?;
    }
    let capt_refused = dispatches.iter().filter(|d| !d.sent).count();
    if capt_refused > 0 {
        eprintln!(
            "warning: {capt_refused} capt step(s) refused (robots would come closer than 2R), see {}",
            run_dir.join("capt-dispatch.json").display()
        );
    }
    if !capt_steps.is_empty() {
        eprintln!(
            "warning: {} capt step(s) never ran (the run ended first)",
            capt_steps.len()
        );
    }

    // The plant finished: agents leave on their own when it is gone.
    let agents_done = fleet
        .wait_for(|n| n.starts_with("agent-"), Duration::from_secs(10))
        .await;
    fleet.shutdown(Duration::from_secs(5)).await;
    drop(clock_sub);
    let _ = session.close().await;

    let stdout = stdout_task.await.unwrap_or_default();
    let last = stdout
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .ok_or_else(|| {
            anyhow!(
                "the plant printed no report (see {})",
                run_dir.join("plant.log").display()
            )
        })?;
    let report: PlantReport = serde_json::from_str(last).context("parsing the plant's report")?;

    let mut summary = Summary::from_report(
        &scenario.name,
        &report,
        wall_time_s,
        &run_dir.display().to_string(),
    );
    summary.rejected_messages.add("plant", &report.rejected);
    for p in fleet.procs.iter().filter(|p| p.name != "plant") {
        summary.rejected_messages.add_log(&p.name, &p.log);
    }
    if summary.rejected_messages.total > 0 {
        eprintln!(
            "refused messages: {} ({})",
            summary.rejected_messages.total,
            summary
                .rejected_messages
                .by_class
                .iter()
                .map(|(c, n)| format!("{c} {n}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    summary.capt_refused = capt_refused;
    let mut ok = agents_done;
    for (i, p) in fleet.procs.iter().enumerate() {
        let code = p.status.and_then(|s| s.code()).unwrap_or(-1);
        if killed.contains(&i) {
            summary
                .exit_codes
                .push((format!("{} (killed by the scenario)", p.name), code));
            continue;
        }
        if code != 0 {
            ok = false;
            eprintln!(
                "{} ended with {} — last log lines:\n    {}",
                p.name,
                p.status
                    .as_ref()
                    .map(children::describe)
                    .unwrap_or_default(),
                p.last_log_lines(8).join("\n    ")
            );
        }
        summary.exit_codes.push((p.name.clone(), code));
    }
    summary.ok = ok;
    std::fs::write(
        run_dir.join("summary.json"),
        serde_json::to_string_pretty(&summary)?,
    )?;
    std::fs::write(run_dir.join("agents.txt"), agent_table(&report))?;
    if !opts.no_plot {
        let telemetry = run_dir.join("telemetry.csv");
        match crate::plot::plot_paths(&telemetry, &run_dir.join("paths.png"), &scenario.name) {
            Ok(()) => {}
            Err(e) => eprintln!("plot skipped: {e:#}"),
        }
    }
    Ok(RunResult {
        summary,
        report,
        run_dir,
    })
}
