//! The coordinator's Zenoh service: a liveliness token, the CAPT queryable
//! `swarm/{ns}/coordinator/capt` (docs/CONTRACT.md) and the health queryable
//! `swarm/{ns}/coordinator/health` (uptime, what it serves, the solves
//! running now).
//!
//! Query callbacks only copy the payload and hand it to our own tokio
//! runtime; the solver runs on tokio's blocking pool, at most
//! `--max-concurrent` solves at a time (the rest wait their turn), so a
//! 10,000-robot request never blocks the Zenoh runtime or other queries'
//! replies.

use crate::query::{answer_classed, QueryConfig};
use anyhow::{anyhow, Context, Result};
use std::sync::atomic::{AtomicU32, Ordering};
use std::sync::Arc;
use std::sync::Mutex;
use std::time::Instant;
use swarm_net::NetArgs;
use swarm_proto::coordinator::{CaptReply, ErrorReply, Health};
use swarm_proto::{encode, DecodeStats, RejectClass, SCHEMA_VERSION};
use tokio::sync::Semaphore;
use zenoh::query::Query;

#[derive(clap::Parser, Debug)]
#[command(
    name = "swarm-coordinator",
    version,
    about = "The swarm's optional coordinator: CAPT assignments as a Zenoh query"
)]
pub struct CoordinatorArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Largest number of robots (starts) accepted in a CAPT request.
    #[arg(long, default_value_t = crate::capt::DEFAULT_MAX_ROBOTS)]
    pub max_robots: usize,
    /// Largest number of goals accepted in a CAPT request.
    #[arg(long, default_value_t = crate::capt::DEFAULT_MAX_GOALS)]
    pub max_goals: usize,
    /// Largest CAPT request payload, bytes.
    #[arg(long, default_value_t = crate::query::DEFAULT_MAX_PAYLOAD_BYTES)]
    pub max_payload_bytes: usize,
    /// Solves run at the same time (default: the number of cores, at least
    /// 2, so that a small query never queues behind one big solve).
    #[arg(long)]
    pub max_concurrent: Option<usize>,
}

pub async fn run(args: CoordinatorArgs) -> Result<()> {
    let keys = args.net.keys()?;
    let session = args.net.open("coordinator").await?;
    let started = Instant::now();
    let rt = tokio::runtime::Handle::current();
    let config = Arc::new(query_config(&args));
    let permits = solver_permits(args.max_concurrent);
    let solves = Arc::new(Semaphore::new(permits));
    // solves running now (the health reply reports it)
    let running = Arc::new(AtomicU32::new(0));

    let capt_key = keys.coordinator_capt();
    let health_key = keys.coordinator_health();
    let serves = vec![capt_key.clone(), health_key.clone()];

    // refused queries and messages, by class (logged at exit)
    let stats = Arc::new(Mutex::new(DecodeStats::default()));
    let capt = CaptHandler {
        rt: rt.clone(),
        config,
        solves,
        running: running.clone(),
        stats: stats.clone(),
    };
    let _capt = session
        .declare_queryable(&capt_key)
        .callback(move |q| capt.on_query(q))
        .await
        .map_err(|e| anyhow!("declaring {capt_key}: {e}"))?;

    let health = HealthHandler {
        rt: rt.clone(),
        stats: stats.clone(),
        started,
        serves,
        running,
    };
    let _health = session
        .declare_queryable(&health_key)
        .callback(move |q| health.on_query(q))
        .await
        .map_err(|e| anyhow!("declaring {health_key}: {e}"))?;
    let (_incidents, cache) =
        crate::incident::serve(session.clone(), keys.clone(), stats.clone()).await?;
    let _token = session
        .liveliness()
        .declare_token(keys.coordinator_alive())
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    tracing::info!(capt = %capt_key, health = %health_key, solvers = permits, "coordinator serving");
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = sigterm.recv() => {}
    }
    tracing::info!("coordinator stopping");
    if let Ok(g) = stats.lock() {
        let mut all = DecodeStats::default();
        all.merge(&g);
        all.merge(&cache.rejections());
        swarm_proto::codec::log_rejections(&all);
    }
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing session: {e}"))?;
    Ok(())
}

/// The CAPT query limits of the command line.
fn query_config(args: &CoordinatorArgs) -> QueryConfig {
    let mut config = QueryConfig {
        max_payload_bytes: args.max_payload_bytes,
        ..QueryConfig::default()
    };
    config.capt.max_robots = args.max_robots;
    config.capt.max_goals = args.max_goals;
    config
}

/// Solves at the same time: `--max-concurrent`, else the number of cores
/// (at least 2); never 0.
fn solver_permits(max_concurrent: Option<usize>) -> usize {
    max_concurrent
        .unwrap_or_else(|| {
            std::thread::available_parallelism()
                .map_or(2, |n| n.get())
                .max(2)
        })
        .max(1)
}

/// The CAPT queryable: each query is answered on our runtime, its solve on
/// the blocking pool under the `solves` semaphore.
#[derive(Clone)]
struct CaptHandler {
    rt: tokio::runtime::Handle,
    config: Arc<QueryConfig>,
    solves: Arc<Semaphore>,
    /// Solves running now.
    running: Arc<AtomicU32>,
    stats: Arc<Mutex<DecodeStats>>,
}

impl CaptHandler {
    /// The Zenoh callback: copy the payload and hand the query over.
    fn on_query(&self, q: Query) {
        let bytes = q
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let handler = self.clone();
        let key = q.key_expr().to_string();
        self.rt
            .spawn(async move { handler.answer(q, bytes, key).await });
    }

    /// Solve and reply (an error reply for a refused request).
    async fn answer(self, q: Query, bytes: Vec<u8>, key: String) {
        let received = Instant::now();
        let outcome = self.solve(bytes).await;
        let sent = match outcome {
            Ok(reply) => {
                tracing::info!(
                    robots = reply.assignment.len(),
                    solve_ms = reply.solve_time_s * 1e3,
                    total_ms = received.elapsed().as_secs_f64() * 1e3,
                    certified = reply.certified,
                    safe = reply.safe,
                    "capt query answered"
                );
                match encode(&reply) {
                    Ok(b) => q.reply(q.key_expr().clone(), b).await,
                    Err(e) => {
                        tracing::error!(reason = %e, "encoding the capt reply");
                        return;
                    }
                }
            }
            Err((class, error)) => {
                if let Ok(mut g) = self.stats.lock() {
                    g.reject(&key, class, &format!("capt query refused: {error}"));
                }
                match encode(&ErrorReply { error }) {
                    Ok(b) => q.reply_err(b).await,
                    Err(_) => return,
                }
            }
        };
        if let Err(e) = sent {
            tracing::warn!(reason = %e, "capt reply failed");
        }
    }

    /// Wait for a solver permit, then solve on the blocking pool.
    async fn solve(&self, bytes: Vec<u8>) -> Result<CaptReply, (RejectClass, String)> {
        match self.solves.clone().acquire_owned().await {
            Ok(permit) => {
                let (config, running) = (self.config.clone(), self.running.clone());
                let solved = tokio::task::spawn_blocking(move || {
                    let _permit = permit;
                    running.fetch_add(1, Ordering::SeqCst);
                    let answer = answer_classed(&bytes, &config);
                    running.fetch_sub(1, Ordering::SeqCst);
                    answer
                })
                .await;
                solved.unwrap_or_else(|e| {
                    Err((
                        RejectClass::Invalid,
                        format!("internal error: solver task: {e}"),
                    ))
                })
            }
            Err(e) => Err((RejectClass::Invalid, format!("internal error: {e}"))),
        }
    }
}

/// The health queryable: uptime, what the service serves, solves running.
struct HealthHandler {
    rt: tokio::runtime::Handle,
    stats: Arc<Mutex<DecodeStats>>,
    started: Instant,
    serves: Vec<String>,
    /// Solves running now (shared with [`CaptHandler`]).
    running: Arc<AtomicU32>,
}

impl HealthHandler {
    /// The Zenoh callback: refuse a payload, else reply with the health.
    fn on_query(&self, q: Query) {
        // the health query carries no payload
        if let Some(n) = q.payload().map(|p| p.len()).filter(|n| *n > 0) {
            if let Ok(mut g) = self.stats.lock() {
                g.reject(
                    q.key_expr().as_str(),
                    RejectClass::Malformed,
                    &format!("health query with a {n}-byte payload"),
                );
            }
            self.rt.spawn(async move {
                let msg = ErrorReply {
                    error: "the health query takes no payload".into(),
                };
                if let Ok(b) = encode(&msg) {
                    let _ = q.reply_err(b).await;
                }
            });
            return;
        }
        let h = Health {
            schema: SCHEMA_VERSION,
            service: "swarm-coordinator".into(),
            version: env!("CARGO_PKG_VERSION").into(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            serves: self.serves.clone(),
            solves_in_progress: self.running.load(Ordering::SeqCst),
        };
        let key = q.key_expr().clone();
        self.rt.spawn(async move {
            if let Ok(bytes) = encode(&h) {
                if let Err(e) = q.reply(key, bytes).await {
                    tracing::warn!(reason = %e, "health reply failed");
                }
            }
        });
    }
}
