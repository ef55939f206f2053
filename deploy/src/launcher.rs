//! `swarm demo` / `swarm up`: host the router, spawn the plant, the
//! coordinator and one agent process per vehicle, watch them, and collect
//! the run summary.

use crate::binaries;
use crate::capt_dispatch::{self, DispatchRequest, Dispatched, Refused, StateCache};
use crate::children::{self, Fleet};
use crate::summary::{agent_table, Summary};
use anyhow::{anyhow, bail, Context, Result};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarm_core::scenario::{LauncherStep, Scenario};
use swarm_net::NetArgs;
use swarm_proto::keys::Keys;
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
    let scenario = load_scenario(&opts)?;
    let run_dir = make_run_dir(&opts.out_root, &scenario.name)?;
    // Children read this effective copy, so every process sees the same scenario.
    let scenario_copy = run_dir.join("scenario.toml");
    std::fs::write(
        &scenario_copy,
        toml::to_string_pretty(&scenario).context("serialising the scenario")?,
    )?;
    if let Some(dir) = &opts.net.secure {
        check_keys(dir, &opts, &scenario)?;
    }
    let steps = Steps::of(&scenario);
    if !steps.capt.is_empty() && opts.no_coordinator {
        bail!(
            "scenario {} has capt steps: it needs the coordinator (drop --no-coordinator)",
            scenario.name
        );
    }

    binaries::ensure_built(opts.no_build)?;
    let plant_bin = binaries::locate("swarm-plant")?;
    let agent_bin = binaries::locate("swarm-agent")?;
    let coord_bin = binaries::locate("swarm-coordinator")?;
    let (link, child_endpoint) = Link::open(&opts.net, &run_dir).await?;
    let spawner = Spawner {
        plant: plant_bin,
        agent: agent_bin,
        coordinator: coord_bin,
        net_args: opts.net.child_args(&child_endpoint),
        scenario: scenario_copy.display().to_string(),
        agent_args: opts.agent_args.clone(),
    };
    let mut run = Run::new(opts, scenario, run_dir, steps, link, spawner);
    let plant_stdout = run.spawn_all()?;

    let started = Instant::now();
    let failure = run.run_loop(started).await?;
    let wall_time_s = started.elapsed().as_secs_f64();
    if let Some(msg) = failure {
        return Err(run.abort(msg).await);
    }
    run.finish(plant_stdout, wall_time_s).await
}

/// The scenario of `opts`, cut to `--agents` vehicles.
fn load_scenario(opts: &RunOptions) -> Result<Scenario> {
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
    Ok(scenario)
}

/// Before anything starts: every identity the run needs has its files in
/// the key directory (a missing one would otherwise be one child failing to
/// connect among many).
fn check_keys(dir: &Path, opts: &RunOptions, scenario: &Scenario) -> Result<()> {
    use swarm_net::secure::{self, IdentityFiles};
    let mut names = vec![secure::PLANT.to_string()];
    // The launcher hosts the router unless it connects elsewhere (Link::open).
    let hosts_router = opts.net.connect.is_empty() || !opts.net.listen.is_empty();
    names.push(match (&opts.net.identity, hosts_router) {
        (Some(n), _) => n.clone(),
        (None, true) => secure::ROUTER.to_string(),
        (None, false) => secure::OPERATOR.to_string(),
    });
    if !opts.no_coordinator {
        names.push(secure::COORDINATOR.to_string());
    }
    names.extend(
        scenario
            .vehicles
            .iter()
            .map(|v| secure::agent_identity(v.id)),
    );
    for n in &names {
        IdentityFiles::of(dir, n).with_context(|| format!("identity {n}"))?;
    }
    Ok(())
}

/// The mission steps the launcher runs itself, each list latest first (so
/// that `pop()` gives the earliest).
struct Steps {
    /// `capt` steps, run by querying the coordinator.
    capt: Vec<(f64, DispatchRequest)>,
    /// `kill_agents` / `start_agents` / `incident` steps.
    procs: Vec<(f64, ProcStep)>,
}

impl Steps {
    fn of(scenario: &Scenario) -> Steps {
        let mut capt = capt_steps(scenario);
        let mut procs = proc_steps(scenario);
        procs.sort_by(|a, b| b.0.total_cmp(&a.0)); // pop() gives the earliest
        capt.reverse(); // pop() gives the earliest
        Steps { capt, procs }
    }
}

/// The scenario's `capt` steps, earliest first.
fn capt_steps(scenario: &Scenario) -> Vec<(f64, DispatchRequest)> {
    let mut steps: Vec<(f64, DispatchRequest)> = scenario
        .mission
        .iter()
        .filter_map(|m| match m.action.launcher()? {
            LauncherStep::Capt {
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
    steps.sort_by(|a, b| a.0.total_cmp(&b.0));
    steps
}

/// The scenario's process and incident steps, in mission order.
fn proc_steps(scenario: &Scenario) -> Vec<(f64, ProcStep)> {
    scenario
        .mission
        .iter()
        .filter_map(|m| match m.action.launcher()? {
            LauncherStep::KillAgents { ids } => Some((m.at_s, ProcStep::Kill(ids.clone()))),
            LauncherStep::StartAgents { ids } => Some((m.at_s, ProcStep::Start(ids.clone()))),
            LauncherStep::Incident {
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
        .collect()
}

/// Pop the earliest step of `steps` if the simulation time `t_now` has reached it.
fn pop_due<T>(steps: &mut Vec<(f64, T)>, t_now: Option<f64>) -> Option<(f64, T)> {
    if steps
        .last()
        .is_some_and(|(at, _)| t_now.is_some_and(|t| t >= *at))
    {
        steps.pop()
    } else {
        None
    }
}

/// The launcher's own Zenoh session, the plant clock and the agents' states.
struct Link {
    session: zenoh::Session,
    keys: Keys,
    clock: Arc<Mutex<Option<Clock>>>,
    /// The plant clock's subscriber (taken when the link closes).
    clock_sub: Option<zenoh::pubsub::Subscriber<()>>,
    states: Arc<StateCache>,
}

impl Link {
    /// Open the session (hosting the router unless `net` points at one
    /// elsewhere) and subscribe; also returns the endpoint children connect to.
    async fn open(net: &NetArgs, run_dir: &Path) -> Result<(Link, String)> {
        let mut net = net.clone();
        let keys = net.keys()?;
        let host_router = !net.listen.is_empty() || net.connect.is_empty();
        if host_router && net.listen.is_empty() {
            net.listen.push(net.default_endpoint().to_string());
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

        let clock = Arc::new(Mutex::new(None::<Clock>));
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
        let states = Arc::new(StateCache::new(&session, &keys).await?);
        let link = Link {
            session,
            keys,
            clock,
            clock_sub: Some(clock_sub),
            states,
        };
        Ok((link, child_endpoint))
    }

    /// The plant's latest clock message.
    fn clock(&self) -> Option<Clock> {
        self.clock.lock().ok().and_then(|g| g.clone())
    }

    /// The plant's simulation time, s (`None` before its first tick).
    fn sim_time(&self) -> Option<f64> {
        self.clock.lock().ok().and_then(|g| g.as_ref().map(|c| c.t))
    }

    async fn close(&mut self) {
        drop(self.clock_sub.take());
        let _ = self.session.close().await;
    }
}

/// How the children are started: their binaries and shared arguments.
struct Spawner {
    plant: PathBuf,
    agent: PathBuf,
    coordinator: PathBuf,
    /// `--ns` and `--connect` of every child.
    net_args: Vec<String>,
    /// The run's effective scenario file.
    scenario: String,
    /// Extra arguments of every agent.
    agent_args: Vec<String>,
}

impl Spawner {
    fn agent(&self, id: u32, log: PathBuf) -> Result<children::Proc> {
        let mut args = vec![
            "--id".to_string(),
            id.to_string(),
            "--scenario".into(),
            self.scenario.clone(),
        ];
        args.extend(self.net_args.iter().cloned());
        args.extend(self.agent_args.iter().cloned());
        children::spawn(&format!("agent-{id}"), &self.agent, &args, &log, false)
    }
}

/// What the exits seen by one poll of the fleet mean for the run.
enum Exits {
    Running,
    PlantDone,
    Failed(String),
}

/// A run in progress.
struct Run {
    opts: RunOptions,
    scenario: Scenario,
    run_dir: PathBuf,
    steps: Steps,
    link: Link,
    spawner: Spawner,
    fleet: Fleet,
    /// Processes killed on purpose by a `kill_agents` step (index in the fleet).
    killed: Vec<usize>,
    /// Agent processes that died mid-run unasked (index in the fleet): lost
    /// robots; the run goes on and fails at the end.
    lost: Vec<usize>,
    /// Agents started by `start_agents` steps so far.
    starts: usize,
    dispatches: Vec<Dispatched>,
    /// The capt step being dispatched.
    pending: Option<tokio::task::JoinHandle<Result<Dispatched>>>,
}

impl Run {
    fn new(
        opts: RunOptions,
        scenario: Scenario,
        run_dir: PathBuf,
        steps: Steps,
        link: Link,
        spawner: Spawner,
    ) -> Run {
        Run {
            opts,
            scenario,
            run_dir,
            steps,
            link,
            spawner,
            fleet: Fleet::default(),
            killed: Vec::new(),
            lost: Vec::new(),
            starts: 0,
            dispatches: Vec::new(),
            pending: None,
        }
    }

    /// Spawn the plant, the coordinator and the scenario's agents; returns
    /// the task collecting the plant's stdout.
    fn spawn_all(&mut self) -> Result<tokio::task::JoinHandle<String>> {
        let mut plant_args = vec![
            "run".to_string(),
            "--scenario".into(),
            self.spawner.scenario.clone(),
        ];
        plant_args.extend(["--rate".into(), self.opts.rate.clone()]);
        plant_args.extend(["--out".into(), self.run_dir.display().to_string()]);
        plant_args.extend(self.spawner.net_args.iter().cloned());
        let mut plant = children::spawn(
            "plant",
            &self.spawner.plant,
            &plant_args,
            &self.run_dir.join("plant.log"),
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
        self.fleet.push(plant);
        if !self.opts.no_coordinator {
            self.fleet.push(children::spawn(
                "coordinator",
                &self.spawner.coordinator,
                &self.spawner.net_args,
                &self.run_dir.join("coordinator.log"),
                false,
            )?);
        }
        for v in self.scenario.vehicles.iter().filter(|v| v.spawn) {
            self.fleet.push(
                self.spawner
                    .agent(v.id, self.run_dir.join(format!("agent-{}.log", v.id)))?,
            );
        }
        eprintln!(
            "spawned plant, {}{} agents ({} s of simulation, rate {})",
            if self.opts.no_coordinator {
                ""
            } else {
                "coordinator, "
            },
            self.scenario.vehicles.iter().filter(|v| v.spawn).count(),
            self.scenario.duration_s,
            self.opts.rate
        );
        Ok(stdout_task)
    }

    /// Watch the children and run the due steps every 50 ms until the plant
    /// is done; returns the failure that ended the run early, if any.
    async fn run_loop(&mut self, started: Instant) -> Result<Option<String>> {
        let mut last_progress = Instant::now();
        loop {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => return Ok(Some("interrupted (Ctrl-C)".into())),
                _ = tokio::time::sleep(Duration::from_millis(50)) => {}
            }
            match self.reap() {
                Exits::Failed(msg) => return Ok(Some(msg)),
                Exits::PlantDone => return Ok(None),
                Exits::Running => {}
            }
            if let Some(msg) = self.collect_capt().await {
                return Ok(Some(msg));
            }
            let t_now = self.link.sim_time();
            if self.pending.is_none() {
                if let Some((_, req)) = pop_due(&mut self.steps.capt, t_now) {
                    self.start_capt(req);
                }
            }
            while let Some((at, step)) = pop_due(&mut self.steps.procs, t_now) {
                self.run_proc_step(at, step).await?;
            }
            if self.opts.progress && last_progress.elapsed() > Duration::from_secs(2) {
                last_progress = Instant::now();
                self.progress(started);
            }
        }
    }

    /// Poll the fleet once: the plant's end, or a child that failed.
    fn reap(&mut self) -> Exits {
        let exited = self.fleet.reap();
        let mut fail = None;
        let mut plant_done = false;
        for i in exited {
            let p = &self.fleet.procs[i];
            let st = p.status.expect("reaped");
            if p.name == "plant" {
                plant_done = true;
                if !st.success() {
                    fail = Some(format!("plant failed ({})", children::describe(&st)));
                }
            } else if !st.success() && !self.killed.contains(&i) {
                if p.name.starts_with("agent-") && self.link.sim_time().is_some() {
                    eprintln!(
                        "!!! {} died mid-run ({}): its robot is LOST, the run goes on and FAILS",
                        p.name,
                        children::describe(&st)
                    );
                    self.lost.push(i);
                    continue;
                }
                fail = Some(format!(
                    "{} exited early ({})\n  last log lines of {}:\n    {}",
                    p.name,
                    children::describe(&st),
                    p.log.display(),
                    p.last_log_lines(12).join("\n    ")
                ));
            }
        }
        match (fail, plant_done) {
            (Some(msg), _) => Exits::Failed(msg),
            (None, true) => Exits::PlantDone,
            (None, false) => Exits::Running,
        }
    }

    /// Collect the pending capt dispatch if it has finished; returns the
    /// failure that ends the run, if any.
    async fn collect_capt(&mut self) -> Option<String> {
        if !self.pending.as_ref().is_some_and(|h| h.is_finished()) {
            return None;
        }
        let h = self.pending.take()?;
        match h.await {
            Ok(Ok(d)) => {
                eprintln!(
                    "  capt: {} agents assigned (certified {}, safe {}), start t = {:.2} s, duration {:.2} s, min separation {:.3} m, query {:.1} ms",
                    d.ids.len(), d.certified, d.safe, d.t0_s, d.duration_s, d.min_separation_m, d.query_wall_s * 1e3
                );
                self.dispatches.push(d);
                None
            }
            // a refused plan (robots would come closer than 2R):
            // nothing was sent, the robots keep hovering, the run goes on
            Ok(Err(e)) => match e.downcast::<Refused>() {
                Ok(Refused(plan)) => {
                    if let Some(r) = &plan.refusal {
                        eprintln!("  capt: {r}");
                    }
                    self.dispatches.push(*plan);
                    None
                }
                Err(e) => Some(format!("capt step failed: {e:#}")),
            },
            Err(e) => Some(format!("capt step failed: {e}")),
        }
    }

    /// Dispatch a capt step in the background.
    fn start_capt(&mut self, req: DispatchRequest) {
        let (session, keys, states) = (
            self.link.session.clone(),
            self.link.keys.clone(),
            self.link.states.clone(),
        );
        self.pending = Some(tokio::spawn(async move {
            capt_dispatch::dispatch(&session, &keys, &states, &req).await
        }));
    }

    /// Run a `kill_agents`, `start_agents` or `incident` step due at `at`.
    async fn run_proc_step(&mut self, at: f64, step: ProcStep) -> Result<()> {
        match step {
            ProcStep::Kill(ids) => {
                for id in ids {
                    let name = format!("agent-{id}");
                    for (i, p) in self.fleet.procs.iter().enumerate() {
                        if p.name == name && p.status.is_none() {
                            p.signal(libc::SIGKILL);
                            self.killed.push(i);
                        }
                    }
                }
                eprintln!("  t = {at:.2} s: killed agents by scenario step");
            }
            ProcStep::Start(ids) => {
                for id in ids {
                    let running = self
                        .fleet
                        .procs
                        .iter()
                        .any(|p| p.name == format!("agent-{id}") && p.status.is_none());
                    if running {
                        eprintln!("  start_agents: agent {id} is already running");
                        continue;
                    }
                    self.starts += 1;
                    let log = self
                        .run_dir
                        .join(format!("agent-{id}-start{}.log", self.starts));
                    self.fleet.push(self.spawner.agent(id, log)?);
                }
                eprintln!("  t = {at:.2} s: started agents by scenario step");
            }
            ProcStep::Incident(inc) => {
                let key = self.link.keys.incident();
                let bytes = swarm_proto::encode(&inc)?;
                swarm_net::put_command(&self.link.session, &key, bytes)
                    .await
                    .context("publishing the incident")?;
                eprintln!(
                    "  t = {at:.2} s: incident at {:?} published (building {:?}–{:?})",
                    inc.p_m, inc.building_min_m, inc.building_max_m
                );
            }
        }
        Ok(())
    }

    /// One progress line on stderr.
    fn progress(&self, started: Instant) {
        if let Some(c) = self.link.clock() {
            let wall = started.elapsed().as_secs_f64();
            eprintln!(
                "  t = {:6.2} / {:.1} s   agents {:3}   realtime factor {:.2}",
                c.t,
                self.scenario.duration_s,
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

    /// Stop everything after a failure; the error to return.
    async fn abort(mut self, msg: String) -> anyhow::Error {
        self.fleet.shutdown(Duration::from_secs(3)).await;
        let plant = &self.fleet.procs[0];
        let tail = plant.last_log_lines(8).join("\n    ");
        self.link.close().await;
        anyhow!(
            "run failed: {msg}\n  last plant log lines:\n    {tail}\n  logs in {}",
            self.run_dir.display()
        )
    }

    /// The plant finished: write the capt dispatches, let the agents leave,
    /// stop the rest and write the summary.
    async fn finish(
        mut self,
        plant_stdout: tokio::task::JoinHandle<String>,
        wall_time_s: f64,
    ) -> Result<RunResult> {
        let capt_refused = self.write_dispatches()?;
        // The plant finished: agents leave on their own when it is gone.
        let agents_done = self
            .fleet
            .wait_for(|n| n.starts_with("agent-"), Duration::from_secs(10))
            .await;
        self.fleet.shutdown(Duration::from_secs(5)).await;
        self.link.close().await;

        let stdout = plant_stdout.await.unwrap_or_default();
        let mut report = parse_report(&stdout, &self.run_dir)?;
        self.add_lost(&mut report);
        let mut summary = Summary::from_report(
            &self.scenario.name,
            &report,
            wall_time_s,
            &self.run_dir.display().to_string(),
        );
        self.count_rejections(&mut summary, &report);
        summary.capt_refused = capt_refused;
        summary.ok = self.exit_codes(&mut summary, agents_done) && summary.lost_agents.is_empty();
        std::fs::write(
            self.run_dir.join("summary.json"),
            serde_json::to_string_pretty(&summary)?,
        )?;
        std::fs::write(self.run_dir.join("agents.txt"), agent_table(&report))?;
        if !self.opts.no_plot {
            let telemetry = self.run_dir.join("telemetry.csv");
            let png = self.run_dir.join("paths.png");
            match crate::plot::plot_paths(&telemetry, &png, &self.scenario.name) {
                Ok(()) => {}
                Err(e) => eprintln!("plot skipped: {e:#}"),
            }
        }
        Ok(RunResult {
            summary,
            report,
            run_dir: self.run_dir,
        })
    }

    /// The robots the plant lost and those whose agent process died mid-run
    /// into `report.lost_agents` (ascending, each once).
    fn add_lost(&self, report: &mut PlantReport) {
        let died = self.lost.iter().filter_map(|&i| {
            let name = &self.fleet.procs[i].name;
            name.strip_prefix("agent-")?.parse::<u32>().ok()
        });
        let mut ids: Vec<u32> = report.lost_agents.iter().copied().chain(died).collect();
        ids.sort_unstable();
        ids.dedup();
        report.lost_agents = ids;
    }

    /// Write `capt-dispatch.json` and warn about refused or unrun capt
    /// steps; returns the number refused.
    fn write_dispatches(&self) -> Result<usize> {
        if !self.dispatches.is_empty() {
            std::fs::write(
                self.run_dir.join("capt-dispatch.json"),
                serde_json::to_string_pretty(&self.dispatches)?,
            )?;
        }
        let capt_refused = self.dispatches.iter().filter(|d| !d.sent).count();
        if capt_refused > 0 {
            eprintln!(
                "warning: {capt_refused} capt step(s) refused (robots would come closer than 2R), see {}",
                self.run_dir.join("capt-dispatch.json").display()
            );
        }
        if !self.steps.capt.is_empty() {
            eprintln!(
                "warning: {} capt step(s) never ran (the run ended first)",
                self.steps.capt.len()
            );
        }
        Ok(capt_refused)
    }

    /// Messages refused by the plant and (from their logs) by the other processes.
    fn count_rejections(&self, summary: &mut Summary, report: &PlantReport) {
        summary.rejected_messages.add("plant", &report.rejected);
        for p in self.fleet.procs.iter().filter(|p| p.name != "plant") {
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
    }

    /// Every process's exit code into the summary; whether all ended
    /// cleanly (those killed by the scenario aside) and `agents_done`.
    fn exit_codes(&self, summary: &mut Summary, agents_done: bool) -> bool {
        let mut ok = agents_done;
        for (i, p) in self.fleet.procs.iter().enumerate() {
            let code = p.status.and_then(|s| s.code()).unwrap_or(-1);
            if self.killed.contains(&i) {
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
        ok
    }
}

/// The plant's report: the last JSON line of its stdout.
fn parse_report(stdout: &str, run_dir: &Path) -> Result<PlantReport> {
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
    serde_json::from_str(last).context("parsing the plant's report")
}
