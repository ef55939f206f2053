//! The coordinator's Zenoh service: a liveliness token and the health
//! queryable `swarm/{ns}/coordinator/health`.
//!
//! Queries are answered from callbacks that only decode and hand the work to
//! tokio, so a slow request never blocks the Zenoh runtime.

use anyhow::{anyhow, Context, Result};
use std::time::Instant;
use swarm_net::NetArgs;
use swarm_proto::coordinator::Health;
use swarm_proto::{encode, SCHEMA_VERSION};

#[derive(clap::Parser, Debug)]
#[command(
    name = "swarm-coordinator",
    version,
    about = "The swarm's optional coordinator (health query)"
)]
pub struct CoordinatorArgs {
    #[command(flatten)]
    pub net: NetArgs,
}

pub async fn run(args: CoordinatorArgs) -> Result<()> {
    let keys = args.net.keys()?;
    let session = args.net.open("coordinator").await?;
    let started = Instant::now();
    let health_key = keys.coordinator_health();
    let serves = vec![health_key.clone()];
    let _health = session
        .declare_queryable(&health_key)
        .callback(move |q| {
            let h = Health {
                schema: SCHEMA_VERSION,
                service: "swarm-coordinator".into(),
                version: env!("CARGO_PKG_VERSION").into(),
                uptime_s: started.elapsed().as_secs_f64(),
                serves: serves.clone(),
            };
            let key = q.key_expr().clone();
            tokio::spawn(async move {
                if let Ok(bytes) = encode(&h) {
                    if let Err(e) = q.reply(key, bytes).await {
                        tracing::warn!(reason = %e, "health reply failed");
                    }
                }
            });
        })
        .await
        .map_err(|e| anyhow!("declaring {health_key}: {e}"))?;
    let _token = session
        .liveliness()
        .declare_token(keys.coordinator_alive())
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    tracing::info!(health = %health_key, "coordinator serving");
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = sigterm.recv() => {}
    }
    tracing::info!("coordinator stopping");
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing session: {e}"))?;
    Ok(())
}
