//! `swarm bench lockstep`: real-time factor and sensor-to-command latency of
//! the lockstep loop for swarms of different sizes, beside a bare Zenoh
//! ping-pong over the same hops, repeated and summarised by medians and
//! their spread.
//!
//! The lockstep path is plant process → router → agent process → router →
//! plant process, with the router inside the launcher. The bare ping-pong
//! crosses exactly these hops: the launcher hosts a router on the same
//! endpoint and spawns two processes of its own executable (the hidden
//! `swarm bench-ping-pong` subcommand), a pinger in the plant's place and
//! an echo in an agent's place.
//!
//! With `--secure`, every repetition of every size also runs secured, right
//! after the unsecured run (interleaved, so that both see the same machine):
//! mutual TLS on every link and the router's access control, with a fresh
//! key directory (`swarm keys init`) for the largest size, or `--keys DIR`.
//! The secured runs report the lockstep figures only: the bare ping-pong's
//! bench keys are not in the access-control rules, and it stays a tcp
//! reference.

use crate::children::{self, Fleet};
use crate::launcher::{self, RunOptions};
use anyhow::{anyhow, bail, Context, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use swarm_net::NetArgs;
use tokio::io::AsyncReadExt;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

/// Percentiles of a sample, µs.
fn pct(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// Median, minimum and maximum of the repetitions of one figure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Spread {
    pub median: f64,
    pub min: f64,
    pub max: f64,
}

impl Spread {
    /// `None` for an empty sample or one holding a non-finite value.
    pub fn of(v: &[f64]) -> Option<Spread> {
        if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let mut s = v.to_vec();
        s.sort_by(|a, b| a.total_cmp(b));
        let n = s.len();
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            0.5 * (s[n / 2 - 1] + s[n / 2])
        };
        Some(Spread {
            median,
            min: s[0],
            max: s[n - 1],
        })
    }
}

/// One repetition at one swarm size.
#[derive(Debug, Clone, Copy)]
pub struct Repetition {
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    pub realtime_factor: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub bare_p50_us: f64,
    pub bare_p99_us: f64,
    pub missed_ticks: u64,
}

/// The JSON line of one swarm size: the CONTRACT fields hold medians over
/// the repetitions; `*_min` / `*_max` beside them give the spread.
#[derive(Debug, Clone, Serialize)]
pub struct SizeRow {
    pub agents: usize,
    pub realtime_factor: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub bare_p50_us: f64,
    pub bare_p99_us: f64,
    pub missed_ticks: f64,
    pub repeat: usize,
    pub duration_s: f64,
    pub wall_time_s: f64,
    pub realtime_factor_min: f64,
    pub realtime_factor_max: f64,
    pub p50_us_min: f64,
    pub p50_us_max: f64,
    pub p99_us_min: f64,
    pub p99_us_max: f64,
    pub bare_p50_us_min: f64,
    pub bare_p50_us_max: f64,
    pub bare_p99_us_min: f64,
    pub bare_p99_us_max: f64,
    pub missed_ticks_max: f64,
    /// The secured runs of the same size (`--secure` only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub secure: Option<SecuredRow>,
}

/// One secured repetition: the lockstep figures of [`Repetition`].
#[derive(Debug, Clone, Copy)]
pub struct SecuredRepetition {
    pub wall_time_s: f64,
    pub realtime_factor: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub missed_ticks: u64,
}

/// The secured figures of one swarm size (`"secure"` in its JSON line):
/// medians over the repetitions, `*_min` / `*_max` their spread.
#[derive(Debug, Clone, Serialize)]
pub struct SecuredRow {
    pub realtime_factor: f64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub missed_ticks: f64,
    pub repeat: usize,
    pub wall_time_s: f64,
    pub realtime_factor_min: f64,
    pub realtime_factor_max: f64,
    pub p50_us_min: f64,
    pub p50_us_max: f64,
    pub p99_us_min: f64,
    pub p99_us_max: f64,
    pub missed_ticks_max: f64,
}

impl SecuredRow {
    pub fn of(agents: usize, reps: &[SecuredRepetition]) -> Result<SecuredRow> {
        let col = |name: &str, f: fn(&SecuredRepetition) -> f64| -> Result<Spread> {
            let v: Vec<f64> = reps.iter().map(f).collect();
            Spread::of(&v)
                .ok_or_else(|| anyhow!("{agents} agents, secured: no finite {name} in {v:?}"))
        };
        let rtf = col("real-time factor", |r| r.realtime_factor)?;
        let wall = col("wall time", |r| r.wall_time_s)?;
        let p50 = col("p50", |r| r.p50_us)?;
        let p99 = col("p99", |r| r.p99_us)?;
        let missed = col("missed ticks", |r| r.missed_ticks as f64)?;
        Ok(SecuredRow {
            realtime_factor: rtf.median,
            p50_us: p50.median,
            p99_us: p99.median,
            missed_ticks: missed.median,
            repeat: reps.len(),
            wall_time_s: wall.median,
            realtime_factor_min: rtf.min,
            realtime_factor_max: rtf.max,
            p50_us_min: p50.min,
            p50_us_max: p50.max,
            p99_us_min: p99.min,
            p99_us_max: p99.max,
            missed_ticks_max: missed.max,
        })
    }
}

/// `median (min–max)` with `d` decimals.
fn spread_cell(m: f64, lo: f64, hi: f64, d: usize) -> String {
    format!("{m:.d$} ({lo:.d$}–{hi:.d$})")
}

fn missed_cell(median: f64, max: f64) -> String {
    if max == 0.0 {
        "0".to_string()
    } else {
        format!("{median} (max {max})")
    }
}

impl SizeRow {
    pub fn of(agents: usize, duration_s: f64, reps: &[Repetition]) -> Result<SizeRow> {
        let col = |name: &str, f: fn(&Repetition) -> f64| -> Result<Spread> {
            let v: Vec<f64> = reps.iter().map(f).collect();
            Spread::of(&v).ok_or_else(|| anyhow!("{agents} agents: no finite {name} in {v:?}"))
        };
        let rtf = col("real-time factor", |r| r.realtime_factor)?;
        let wall = col("wall time", |r| r.wall_time_s)?;
        let p50 = col("p50", |r| r.p50_us)?;
        let p99 = col("p99", |r| r.p99_us)?;
        let b50 = col("bare p50", |r| r.bare_p50_us)?;
        let b99 = col("bare p99", |r| r.bare_p99_us)?;
        let missed = col("missed ticks", |r| r.missed_ticks as f64)?;
        Ok(SizeRow {
            agents,
            realtime_factor: rtf.median,
            p50_us: p50.median,
            p99_us: p99.median,
            bare_p50_us: b50.median,
            bare_p99_us: b99.median,
            missed_ticks: missed.median,
            repeat: reps.len(),
            duration_s,
            wall_time_s: wall.median,
            realtime_factor_min: rtf.min,
            realtime_factor_max: rtf.max,
            p50_us_min: p50.min,
            p50_us_max: p50.max,
            p99_us_min: p99.min,
            p99_us_max: p99.max,
            bare_p50_us_min: b50.min,
            bare_p50_us_max: b50.max,
            bare_p99_us_min: b99.min,
            bare_p99_us_max: b99.max,
            missed_ticks_max: missed.max,
            secure: None,
        })
    }

    /// One row of the secured-vs-unsecured table (`None` without secured runs).
    pub fn secure_markdown(&self) -> Option<String> {
        let s = self.secure.as_ref()?;
        let r = spread_cell;
        Some(format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} / {} |",
            self.agents,
            self.repeat,
            r(
                self.realtime_factor,
                self.realtime_factor_min,
                self.realtime_factor_max,
                2
            ),
            r(
                s.realtime_factor,
                s.realtime_factor_min,
                s.realtime_factor_max,
                2
            ),
            r(self.p50_us, self.p50_us_min, self.p50_us_max, 0),
            r(s.p50_us, s.p50_us_min, s.p50_us_max, 0),
            r(self.p99_us, self.p99_us_min, self.p99_us_max, 0),
            r(s.p99_us, s.p99_us_min, s.p99_us_max, 0),
            missed_cell(self.missed_ticks, self.missed_ticks_max),
            missed_cell(s.missed_ticks, s.missed_ticks_max),
        ))
    }

    /// One Markdown table row: median (min–max) per figure.
    pub fn markdown(&self) -> String {
        let r = |m: f64, lo: f64, hi: f64, d: usize| format!("{m:.d$} ({lo:.d$}–{hi:.d$})");
        format!(
            "| {} | {} | {:.1} | {} | {} | {} | {} | {} | {} |",
            self.agents,
            self.repeat,
            self.wall_time_s,
            r(
                self.realtime_factor,
                self.realtime_factor_min,
                self.realtime_factor_max,
                2
            ),
            r(self.p50_us, self.p50_us_min, self.p50_us_max, 0),
            r(self.p99_us, self.p99_us_min, self.p99_us_max, 0),
            r(
                self.bare_p50_us,
                self.bare_p50_us_min,
                self.bare_p50_us_max,
                0
            ),
            r(
                self.bare_p99_us,
                self.bare_p99_us_min,
                self.bare_p99_us_max,
                0
            ),
            if self.missed_ticks_max == 0.0 {
                "0".to_string()
            } else {
                format!("{} (max {})", self.missed_ticks, self.missed_ticks_max)
            }
        )
    }
}

const SECURE_TABLE_HEAD: &str = "| agents | runs each | real-time factor, tcp | real-time factor, TLS + access control | sensor→command p50 µs, tcp | p50 µs, TLS | p99 µs, tcp | p99 µs, TLS | missed ticks tcp / TLS |\n|---|---|---|---|---|---|---|---|---|\n";

const TABLE_HEAD: &str = "| agents | runs | wall s (median) | real-time factor | sensor→command p50 µs | p99 µs | bare ping-pong p50 µs | p99 µs | missed ticks |\n|---|---|---|---|---|---|---|---|---|\n";

/// Write a hover scenario with `n` crazyflies on a 1 m grid.
fn hover_scenario(n: usize, duration_s: f64, control_hz: f64, dir: &Path) -> Result<PathBuf> {
    let cols = (n as f64).sqrt().ceil() as usize;
    let text = format!(
        "name = \"bench-{n}\"\nduration_s = {duration_s}\n[sim]\ncontrol_hz = {control_hz}\n\
         [[groups]]\ncount = {n}\nvehicle = \"crazyflie\"\nspacing_m = 1.0\ncolumns = {cols}\n\
         [[mission]]\nat_s = 0.1\naction = {{ type = \"takeoff\", height_m = 1.0, duration_s = 1.5 }}\n"
    );
    let path = dir.join(format!("bench-{n}.toml"));
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// Which side of the bare ping-pong a `swarm bench-ping-pong` process plays.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum PingPongRole {
    /// In an agent's place: answer every ping from inside the Zenoh
    /// callback, as the agent answers its sensor frame.
    Echo,
    /// In the plant's place: send pings, wait for each pong, print the
    /// round-trip percentiles as JSON on stdout.
    Ping,
}

/// What the pinger prints.
#[derive(Debug, Clone, Serialize, serde::Deserialize)]
pub struct PingReport {
    pub round_trips: usize,
    pub p50_us: f64,
    pub p99_us: f64,
}

/// Round trips discarded before measuring (connection warm-up).
const WARM_UP: usize = 100;
/// How long the pinger waits for the echo process to come up, s.
const ECHO_STARTUP_S: f64 = 10.0;

/// Body of the hidden `swarm bench-ping-pong` subcommand.
pub async fn ping_pong_process(
    net: &NetArgs,
    role: PingPongRole,
    count: usize,
    payload_bytes: usize,
) -> Result<()> {
    if count == 0 {
        bail!("--count must be at least 1");
    }
    let keys = net.keys()?;
    let (ping_key, pong_key) = (keys.bench_ping(), keys.bench_pong());
    match role {
        PingPongRole::Echo => {
            let session = net.open("bench-echo").await?;
            let publisher = session
                .declare_publisher(pong_key)
                .congestion_control(CongestionControl::Block)
                .express(true)
                .await
                .map_err(|e| anyhow!("declaring the pong publisher: {e}"))?;
            let _sub = session
                .declare_subscriber(ping_key)
                .callback(move |s| {
                    let _ = publisher.put(s.payload().clone()).wait();
                })
                .await
                .map_err(|e| anyhow!("subscribing to the pings: {e}"))?;
            // answer until stopped (SIGTERM from the launcher)
            let mut term =
                tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
                    .context("installing the SIGTERM handler")?;
            term.recv().await;
            let _ = session.close().await;
            Ok(())
        }
        PingPongRole::Ping => {
            let session = net.open("bench-ping").await?;
            let publisher = session
                .declare_publisher(ping_key)
                .congestion_control(CongestionControl::Block)
                .express(true)
                .await
                .map_err(|e| anyhow!("declaring the ping publisher: {e}"))?;
            // as the plant: the callback hands the sample to the loop over
            // an unbounded channel, the loop awaits it with a deadline
            let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Vec<u8>>();
            let _sub = session
                .declare_subscriber(pong_key)
                .callback(move |s| {
                    let _ = tx.send(s.payload().to_bytes().into_owned());
                })
                .await
                .map_err(|e| anyhow!("subscribing to the pongs: {e}"))?;
            let payload = vec![7u8; payload_bytes];
            // wait for the echo process: ping until the first pong comes back
            let t0 = Instant::now();
            loop {
                publisher
                    .put(payload.clone())
                    .await
                    .map_err(|e| anyhow!("{e}"))?;
                if let Ok(Some(_)) =
                    tokio::time::timeout(Duration::from_millis(100), rx.recv()).await
                {
                    break;
                }
                if t0.elapsed().as_secs_f64() > ECHO_STARTUP_S {
                    bail!("no echo within {ECHO_STARTUP_S} s");
                }
            }
            // late answers to the start-up pings
            tokio::time::sleep(Duration::from_millis(200)).await;
            while rx.try_recv().is_ok() {}
            let mut out = Vec::with_capacity(count);
            for k in 0..count + WARM_UP {
                let t = Instant::now();
                publisher
                    .put(payload.clone())
                    .await
                    .map_err(|e| anyhow!("{e}"))?;
                match tokio::time::timeout(Duration::from_secs(2), rx.recv()).await {
                    Ok(Some(_)) => {}
                    _ => bail!("pong {k} not received within 2 s"),
                }
                if k >= WARM_UP {
                    out.push(t.elapsed().as_secs_f64() * 1e6);
                }
            }
            let _ = session.close().await;
            let (p50_us, p99_us) = pct(&mut out);
            let report = PingReport {
                round_trips: out.len(),
                p50_us,
                p99_us,
            };
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
    }
}

/// Bare ping-pong between two processes through a router hosted here on
/// `net.listen[0]`: the lockstep's hops without the simulation.
async fn bare_ping_pong(net: &NetArgs, count: usize, logs: &Path) -> Result<PingReport> {
    let endpoint = net
        .listen
        .first()
        .ok_or_else(|| anyhow!("no endpoint to listen on"))?
        .replace("0.0.0.0", "127.0.0.1");
    let me = std::env::current_exe().context("locating the swarm executable")?;
    let router = net.open("bench-router").await?;
    let base = net.child_args(&endpoint);
    let args = |role: &str| -> Vec<String> {
        let mut a = vec!["bench-ping-pong".to_string(), "--role".into(), role.into()];
        a.extend(["--count".into(), count.to_string()]);
        a.extend(base.iter().cloned());
        a
    };
    let mut fleet = Fleet::default();
    let result: Result<PingReport> = async {
        fleet.push(children::spawn(
            "echo",
            &me,
            &args("echo"),
            &logs.join("bench-echo.log"),
            false,
        )?);
        let mut ping = children::spawn(
            "ping",
            &me,
            &args("ping"),
            &logs.join("bench-ping.log"),
            true,
        )?;
        let mut stdout = ping
            .child
            .stdout
            .take()
            .ok_or_else(|| anyhow!("pinger stdout not captured"))?;
        let mut text = String::new();
        let read =
            tokio::time::timeout(Duration::from_secs(60), stdout.read_to_string(&mut text)).await;
        let status = ping.child.wait().await.context("waiting for the pinger")?;
        if read.is_err() || !status.success() {
            bail!(
                "bare ping-pong failed ({}): {}",
                children::describe(&status),
                ping.last_log_lines(5).join(" | ")
            );
        }
        let line = text
            .lines()
            .last()
            .ok_or_else(|| anyhow!("the pinger printed nothing"))?;
        serde_json::from_str(line).with_context(|| format!("pinger output '{line}'"))
    }
    .await;
    fleet.shutdown(Duration::from_secs(3)).await;
    let _ = router.close().await;
    result
}

pub struct LockstepBench {
    pub net: NetArgs,
    pub agents: Vec<usize>,
    pub duration_s: f64,
    pub control_hz: f64,
    pub repeat: usize,
    pub out_root: PathBuf,
    /// Also run every repetition secured (keys of `net.secure`, or fresh).
    pub secure: bool,
}

/// Round trips of each bare ping-pong.
const BARE_ROUND_TRIPS: usize = 2000;

/// The flags of the secured runs: `net` with the key directory `keys`,
/// listening on the `tls/` twin of each `tcp/` endpoint (the secured default
/// endpoint without `--listen`).
fn secured_net(net: &NetArgs, keys: &Path) -> Result<NetArgs> {
    if !net.connect.is_empty() {
        bail!("--secure: the benchmark hosts its own router (drop --connect)");
    }
    let mut s = net.clone();
    s.secure = Some(keys.to_path_buf());
    s.listen = net
        .listen
        .iter()
        .map(|e| {
            e.strip_prefix("tcp/")
                .map(|addr| format!("tls/{addr}"))
                .ok_or_else(|| anyhow!("--secure: --listen {e} is not a tcp/ endpoint"))
        })
        .collect::<Result<_>>()?;
    if s.listen.is_empty() {
        s.listen.push(s.default_endpoint().into());
    }
    Ok(s)
}

/// One lockstep run of `scenario` on `net` (no coordinator, no plot).
async fn lockstep_run(
    net: &NetArgs,
    scenario: &Path,
    out_root: &Path,
    no_build: bool,
) -> Result<(launcher::RunResult, swarm_proto::plant::Percentiles)> {
    let opts = RunOptions {
        net: net.clone(),
        scenario: scenario.to_path_buf(),
        agents: None,
        rate: "max".into(),
        out_root: out_root.to_path_buf(),
        no_build,
        no_coordinator: true,
        no_plot: true,
        progress: false,
        agent_args: Vec::new(),
    };
    let r = launcher::run(opts).await?;
    let lat = r
        .report
        .latency_us
        .clone()
        .ok_or_else(|| anyhow!("{}: the plant measured no latency", scenario.display()))?;
    Ok((r, lat))
}

/// Run the benchmark; one [`SizeRow`] per swarm size.
pub async fn lockstep(b: LockstepBench) -> Result<Vec<SizeRow>> {
    if b.repeat == 0 {
        bail!("--repeat must be at least 1");
    }
    let dir = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut net = b.net.clone();
    let given_keys = net.secure.take();
    if given_keys.is_some() && !b.secure {
        bail!("--keys DIR is for the secured runs of --secure");
    }
    if net.listen.is_empty() {
        net.listen.push(launcher::DEFAULT_LISTEN.into());
    }
    let mut fresh_keys = None;
    let secure_net = if b.secure {
        let keys = match given_keys {
            Some(k) => k,
            None => {
                let k = dir.join("keys");
                let agents = b.agents.iter().copied().max().unwrap_or(0);
                let init = crate::keys::InitArgs {
                    dir: k.clone(),
                    agents: u32::try_from(agents).context("--agents")?,
                    hosts: Vec::new(),
                    force: true,
                };
                let now = time::OffsetDateTime::now_utc();
                crate::keys::init(&init, now).context("creating the benchmark's keys")?;
                eprintln!(
                    "lockstep bench: secured runs with fresh keys in {}",
                    k.display()
                );
                fresh_keys = Some(k.clone());
                k
            }
        };
        Some(secured_net(&b.net, &keys)?)
    } else {
        None
    };
    let mut rows = Vec::new();
    for &n in &b.agents {
        let scenario = hover_scenario(n, b.duration_s, b.control_hz, &dir)?;
        let mut reps = Vec::new();
        let mut secured = Vec::new();
        for k in 0..b.repeat {
            eprintln!(
                "lockstep bench: {n} agents, {} s at {} Hz, run {}/{} ...",
                b.duration_s,
                b.control_hz,
                k + 1,
                b.repeat
            );
            let no_build = k > 0 || !rows.is_empty();
            let (r, lat) = lockstep_run(&net, &scenario, &b.out_root, no_build).await?;
            let bare = bare_ping_pong(&net, BARE_ROUND_TRIPS, &r.run_dir).await?;
            let rep = Repetition {
                sim_time_s: r.summary.sim_time_s,
                wall_time_s: r.summary.wall_time_s,
                realtime_factor: r.summary.realtime_factor,
                p50_us: lat.p50,
                p99_us: lat.p99,
                bare_p50_us: bare.p50_us,
                bare_p99_us: bare.p99_us,
                missed_ticks: r.summary.missed_ticks,
            };
            eprintln!(
                "  sim {:.1} s, wall {:.2} s, x{:.2}, sensor→command p50 {:.0} µs p99 {:.0} µs, bare p50 {:.0} µs p99 {:.0} µs, missed {}",
                rep.sim_time_s,
                rep.wall_time_s,
                rep.realtime_factor,
                rep.p50_us,
                rep.p99_us,
                rep.bare_p50_us,
                rep.bare_p99_us,
                rep.missed_ticks
            );
            reps.push(rep);
            if let Some(snet) = &secure_net {
                let (r, lat) = lockstep_run(snet, &scenario, &b.out_root, true).await?;
                let rep = SecuredRepetition {
                    wall_time_s: r.summary.wall_time_s,
                    realtime_factor: r.summary.realtime_factor,
                    p50_us: lat.p50,
                    p99_us: lat.p99,
                    missed_ticks: r.summary.missed_ticks,
                };
                eprintln!(
                    "  secured: sim {:.1} s, wall {:.2} s, x{:.2}, sensor→command p50 {:.0} µs p99 {:.0} µs, missed {}",
                    r.summary.sim_time_s,
                    rep.wall_time_s,
                    rep.realtime_factor,
                    rep.p50_us,
                    rep.p99_us,
                    rep.missed_ticks
                );
                secured.push(rep);
            }
        }
        let mut row = SizeRow::of(n, b.duration_s, &reps)?;
        if secure_net.is_some() {
            row.secure = Some(SecuredRow::of(n, &secured)?);
        }
        eprintln!("  {}", row.markdown());
        if let Some(line) = row.secure_markdown() {
            eprintln!("  {line}");
        }
        rows.push(row);
    }
    if let Some(k) = fresh_keys {
        // throwaway keys: no private key outlives the benchmark
        std::fs::remove_dir_all(&k).with_context(|| format!("removing {}", k.display()))?;
    }
    Ok(rows)
}

/// The Markdown table of [`lockstep`]'s rows: median (min–max) over the runs.
pub fn lockstep_table(rows: &[SizeRow]) -> String {
    let mut table = String::from(TABLE_HEAD);
    for r in rows {
        table.push_str(&r.markdown());
        table.push('\n');
    }
    let secured: Vec<String> = rows.iter().filter_map(SizeRow::secure_markdown).collect();
    if !secured.is_empty() {
        table.push_str(
            "\nsecured (mutual TLS and access control) vs unsecured, runs interleaved:\n\n",
        );
        table.push_str(SECURE_TABLE_HEAD);
        for line in secured {
            table.push_str(&line);
            table.push('\n');
        }
    }
    table
}

/// `swarm bench capt-query`: the CAPT query round trip through Zenoh to a
/// coordinator child on loopback, beside the same solve in this process, on
/// `M = N` uniform random points in the unit cube (the instances of
/// `coordinator/benches/capt.rs`). Medians over `reps`.
pub async fn capt_query(sizes: &[usize], reps: usize) -> Result<String> {
    use rand::{Rng, SeedableRng};
    use swarm_proto::coordinator::CaptRequest;
    let reps = reps.max(1);
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .context("finding a free port")?;
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let ns = format!("bench-capt-{}", std::process::id());
    crate::binaries::ensure_built(false)?;
    let coord_bin = crate::binaries::locate("swarm-coordinator")?;
    let log = std::env::temp_dir().join(format!("{ns}-coordinator.log"));
    let args: Vec<String> = ["--ns", &ns, "--listen", &endpoint]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut fleet = crate::children::Fleet::default();
    fleet.push(crate::children::spawn(
        "coordinator",
        &coord_bin,
        &args,
        &log,
        false,
    )?);
    let net = NetArgs {
        ns: ns.clone(),
        connect: vec![endpoint.clone()],
        ..Default::default()
    };
    let keys = net.keys()?;
    // the coordinator may take a moment to listen: retry the session
    let mut session = None;
    for _ in 0..50 {
        match net.open("bench-capt").await {
            Ok(s) => {
                session = Some(s);
                break;
            }
            Err(_) => tokio::time::sleep(Duration::from_millis(100)).await,
        }
    }
    let session = session.ok_or_else(|| anyhow!("cannot reach the coordinator at {endpoint}"))?;
    let mut table = String::from(
        "| N | solve in process, median ms | coordinator's solve, median ms | query round trip, median ms | round trip / in-process solve | certified |\n|---:|---:|---:|---:|---:|:---:|\n",
    );
    let result: Result<()> = async {
        for &n in sizes {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(n as u64);
            let mut cloud =
                || -> Vec<[f64; 3]> { (0..n).map(|_| [rng.gen(), rng.gen(), rng.gen()]).collect() };
            let (starts, goals) = (cloud(), cloud());
            let req = CaptRequest {
                starts: starts.iter().map(|p| p.to_vec()).collect(),
                goals: goals.iter().map(|p| p.to_vec()).collect(),
                radius: 0.001,
                v_max: Some(1.0),
            };
            let mut local = Vec::new();
            for _ in 0..reps {
                let t = Instant::now();
                let s = swarm_coordinator::capt::solve(&starts, &goals, 0.001, Some(1.0))
                    .map_err(|e| anyhow!("{e}"))?;
                local.push(t.elapsed().as_secs_f64() * 1e3);
                std::hint::black_box(s);
            }
            let (mut trip, mut remote, mut certified) = (Vec::new(), Vec::new(), true);
            for _ in 0..reps {
                let t = Instant::now();
                let r = crate::capt_dispatch::query(&session, &keys, &req, Duration::from_secs(60))
                    .await?;
                trip.push(t.elapsed().as_secs_f64() * 1e3);
                remote.push(r.solve_time_s * 1e3);
                certified &= r.certified;
            }
            let (l, _) = pct(&mut local);
            let (rm, _) = pct(&mut remote);
            let (tr, _) = pct(&mut trip);
            let row = format!(
                "| {n} | {l:.1} | {rm:.1} | {tr:.1} | {:.2} | {certified} |",
                tr / l
            );
            eprintln!("  {row}");
            table.push_str(&row);
            table.push('\n');
        }
        Ok(())
    }
    .await;
    let _ = session.close().await;
    fleet.shutdown(Duration::from_secs(3)).await;
    result?;
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spread_is_median_min_max_and_refuses_empty_or_non_finite() {
        let s = Spread::of(&[3.0, 1.0, 2.0]).unwrap();
        assert_eq!((s.median, s.min, s.max), (2.0, 1.0, 3.0));
        let s = Spread::of(&[4.0, 1.0, 2.0, 10.0]).unwrap();
        assert_eq!((s.median, s.min, s.max), (3.0, 1.0, 10.0));
        assert!(Spread::of(&[]).is_none());
        assert!(Spread::of(&[1.0, f64::NAN]).is_none());
    }

    #[test]
    fn size_row_holds_the_medians_in_the_contract_fields() {
        let rep = |rtf: f64, p50: f64, missed: u64| Repetition {
            sim_time_s: 5.0,
            wall_time_s: 5.0 / rtf,
            realtime_factor: rtf,
            p50_us: p50,
            p99_us: 2.0 * p50,
            bare_p50_us: 100.0,
            bare_p99_us: 300.0,
            missed_ticks: missed,
        };
        let row = SizeRow::of(
            32,
            5.0,
            &[
                rep(0.7, 2000.0, 0),
                rep(0.5, 2600.0, 2),
                rep(0.9, 1800.0, 0),
            ],
        )
        .unwrap();
        assert_eq!(row.realtime_factor, 0.7);
        assert_eq!(
            (row.realtime_factor_min, row.realtime_factor_max),
            (0.5, 0.9)
        );
        assert_eq!(row.p50_us, 2000.0);
        assert_eq!(row.p99_us, 4000.0);
        assert_eq!((row.missed_ticks, row.missed_ticks_max), (0.0, 2.0));
        let v = serde_json::to_value(&row).unwrap();
        for k in [
            "agents",
            "realtime_factor",
            "p50_us",
            "p99_us",
            "bare_p50_us",
            "bare_p99_us",
            "missed_ticks",
        ] {
            assert!(v.get(k).is_some(), "{k} missing: {v}");
        }
        assert!(
            row.markdown().contains("0.70 (0.50–0.90)"),
            "{}",
            row.markdown()
        );
        // without --secure: no "secure" object, no second table
        assert!(v.get("secure").is_none(), "{v}");
        assert!(row.secure_markdown().is_none());
        assert!(!lockstep_table(&[row]).contains("TLS"));
    }

    #[test]
    fn secured_figures_sit_beside_the_unsecured_ones() {
        let rep = |rtf: f64, p50: f64| Repetition {
            sim_time_s: 5.0,
            wall_time_s: 5.0 / rtf,
            realtime_factor: rtf,
            p50_us: p50,
            p99_us: 2.0 * p50,
            bare_p50_us: 100.0,
            bare_p99_us: 300.0,
            missed_ticks: 0,
        };
        let srep = |rtf: f64, p50: f64, missed: u64| SecuredRepetition {
            wall_time_s: 5.0 / rtf,
            realtime_factor: rtf,
            p50_us: p50,
            p99_us: 3.0 * p50,
            missed_ticks: missed,
        };
        let mut row = SizeRow::of(1, 5.0, &[rep(4.0, 300.0), rep(5.0, 280.0)]).unwrap();
        row.secure = Some(SecuredRow::of(1, &[srep(3.0, 400.0, 0), srep(3.5, 360.0, 4)]).unwrap());
        let v = serde_json::to_value(&row).unwrap();
        assert_eq!(v["realtime_factor"], 4.5, "{v}");
        assert_eq!(v["secure"]["realtime_factor"], 3.25, "{v}");
        assert_eq!(v["secure"]["p50_us"], 380.0, "{v}");
        assert_eq!(v["secure"]["p99_us"], 1140.0, "{v}");
        assert_eq!(v["secure"]["missed_ticks_max"], 4.0, "{v}");
        let line = row.secure_markdown().unwrap();
        assert!(
            line.contains(
                "| 4.50 (4.00–5.00) | 3.25 (3.00–3.50) | 290 (280–300) | 380 (360–400) |"
            ),
            "{line}"
        );
        assert!(line.ends_with("| 0 / 2 (max 4) |"), "{line}");
        let table = lockstep_table(&[row]);
        assert!(table.starts_with(TABLE_HEAD), "{table}");
        assert!(table.contains(SECURE_TABLE_HEAD), "{table}");
    }

    #[test]
    fn secured_runs_listen_on_the_tls_twin_of_each_endpoint() {
        let keys = Path::new("/k");
        let net = NetArgs {
            listen: vec!["tcp/127.0.0.1:7500".into()],
            ..Default::default()
        };
        let s = secured_net(&net, keys).unwrap();
        assert_eq!(s.listen, ["tls/127.0.0.1:7500"]);
        assert_eq!(s.secure.as_deref(), Some(keys));
        let s = secured_net(&NetArgs::default(), keys).unwrap();
        assert_eq!(s.listen, [swarm_net::DEFAULT_SECURE_ENDPOINT]);
        let udp = NetArgs {
            listen: vec!["udp/127.0.0.1:7500".into()],
            ..Default::default()
        };
        assert!(secured_net(&udp, keys).is_err());
        let client = NetArgs {
            connect: vec!["tcp/127.0.0.1:7447".into()],
            ..Default::default()
        };
        assert!(secured_net(&client, keys).is_err());
    }
}
