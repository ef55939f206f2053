//! `swarm bench lockstep`: real-time factor and sensor-to-command latency of
//! the lockstep loop for swarms of different sizes, beside a bare Zenoh
//! ping-pong through the same kind of router measured in the same run.

use crate::launcher::{self, RunOptions};
use anyhow::{anyhow, Context, Result};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_net::NetArgs;
use zenoh::qos::CongestionControl;

/// Percentiles of a sample, µs.
fn pct(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99))
}

/// Write a hover scenario with `n` crazyflies on a 1 m grid.
fn hover_scenario(
    n: usize,
    duration_s: f64,
    control_hz: f64,
    dir: &std::path::Path,
) -> Result<PathBuf> {
    let cols = (n as f64).sqrt().ceil() as usize;
    let text = format!(
        "name = \"bench-{n}\"\nduration_s = {duration_s}\n[sim]\ncontrol_hz = {control_hz}\n\
         [[groups]]\ncount = {n}\nvehicle = \"crazyflie\"\nspacing_m = 1.0\ncolumns = {cols}\n\
         [[mission]]\nat_s = 0.1\naction = {{ type = \"takeoff\", height_m = 1.0, duration_s = 1.5 }}\n"
    );
    let path = dir.join(format!("bench-{n}.toml"));
    std::fs::write(&path, text)?;
    Ok(path)
}

/// Bare ping-pong: a client session sends `count` pings through `endpoint`;
/// a second client session echoes them. Returns round-trip µs.
async fn ping_pong(ns: &str, endpoint: &str, count: usize) -> Result<Vec<f64>> {
    let args = NetArgs {
        ns: ns.to_string(),
        connect: vec![endpoint.to_string()],
        ..Default::default()
    };
    let keys = args.keys()?;
    let ping_key = keys.bench_ping();
    let pong_key = keys.bench_pong();
    let echo = args.open("bench-echo").await?;
    let echo_pub = echo
        .declare_publisher(pong_key.clone())
        .congestion_control(CongestionControl::Block)
        .express(true)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let echo_sub = echo
        .declare_subscriber(ping_key.clone())
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let echo_task = tokio::spawn(async move {
        while let Ok(s) = echo_sub.recv_async().await {
            if echo_pub.put(s.payload().clone()).await.is_err() {
                break;
            }
        }
    });
    let pinger = args.open("bench-ping").await?;
    let ping_pub = pinger
        .declare_publisher(ping_key)
        .congestion_control(CongestionControl::Block)
        .express(true)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    let pong_sub = pinger
        .declare_subscriber(pong_key)
        .await
        .map_err(|e| anyhow!("{e}"))?;
    tokio::time::sleep(Duration::from_millis(300)).await;
    // ~ the size of a sensor frame
    let payload = vec![7u8; 200];
    let mut out = Vec::with_capacity(count);
    for k in 0..count + 100 {
        let t0 = Instant::now();
        ping_pub
            .put(payload.clone())
            .await
            .map_err(|e| anyhow!("{e}"))?;
        tokio::time::timeout(Duration::from_secs(2), pong_sub.recv_async())
            .await
            .context("ping-pong timed out")?
            .map_err(|e| anyhow!("{e}"))?;
        if k >= 100 {
            out.push(t0.elapsed().as_secs_f64() * 1e6);
        }
    }
    echo_task.abort();
    let _ = pinger.close().await;
    let _ = echo.close().await;
    Ok(out)
}

pub struct LockstepBench {
    pub net: NetArgs,
    pub agents: Vec<usize>,
    pub duration_s: f64,
    pub control_hz: f64,
    pub out_root: PathBuf,
}

pub async fn lockstep(b: LockstepBench) -> Result<String> {
    let dir = std::env::temp_dir().join(format!("swarm-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut rows = Vec::new();
    for &n in &b.agents {
        let scenario = hover_scenario(n, b.duration_s, b.control_hz, &dir)?;
        eprintln!(
            "lockstep bench: {n} agents, {} s at {} Hz ...",
            b.duration_s, b.control_hz
        );
        let mut net = b.net.clone();
        if net.listen.is_empty() {
            net.listen.push(launcher::DEFAULT_LISTEN.into());
        }
        let endpoint = net.listen[0].clone();
        let opts = RunOptions {
            net: net.clone(),
            scenario,
            agents: None,
            rate: "max".into(),
            out_root: b.out_root.clone(),
            no_build: false,
            no_coordinator: true,
            no_plot: true,
            progress: false,
            agent_args: Vec::new(),
        };
        let r = launcher::run(opts).await?;
        // bare ping-pong through a fresh router on the same endpoint
        let router = net.open("bench-router").await?;
        let mut pp = ping_pong(&net.ns, &endpoint, 2000).await?;
        let _ = router.close().await;
        let (pp50, pp99) = pct(&mut pp);
        let lat = r.report.latency_us.clone();
        rows.push(format!(
            "| {n} | {:.1} | {:.1} | {:.2} | {} | {} | {:.0} | {:.0} | {} |",
            r.summary.sim_time_s,
            r.summary.wall_time_s,
            r.summary.realtime_factor,
            lat.as_ref()
                .map(|l| format!("{:.0}", l.p50))
                .unwrap_or("-".into()),
            lat.as_ref()
                .map(|l| format!("{:.0}", l.p99))
                .unwrap_or("-".into()),
            pp50,
            pp99,
            r.summary.missed_ticks
        ));
        eprintln!("  {}", rows.last().map(String::as_str).unwrap_or(""));
    }
    let mut table = String::from(
        "| agents | sim s | wall s | real-time factor | sensor→command p50 µs | p99 µs | bare ping-pong p50 µs | p99 µs | missed ticks |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        table.push_str(&r);
        table.push('\n');
    }
    Ok(table)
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
