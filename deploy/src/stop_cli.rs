//! `swarm land` and `swarm hover`: the operator's stop-class commands, sent
//! live to every agent (`swarm/{ns}/agents/command`) or to one
//! (`--id N`, `swarm/{ns}/agent/{id}/command`). They win over everything
//! the agents have queued before them (their mission's remaining steps
//! included): only a command sent afterwards makes a robot fly again.
//!
//! `--at-sim-time T` waits until the plant's clock (`plant/clock`, 10 Hz of
//! simulation time) reaches `T` s and then sends the command as a live one
//! (no `at_t`), as an operator watching the clock would.

use anyhow::{anyhow, bail, Context, Result};
use std::time::{Duration, Instant};
use swarm_net::NetArgs;
use swarm_proto::operator::{AgentCommand, CommandKind};
use swarm_proto::plant::Clock;
use swarm_proto::{encode, SCHEMA_VERSION};

#[derive(clap::Args, Debug, Clone)]
pub struct StopArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Only this agent (default: every agent, on the broadcast key).
    #[arg(long)]
    pub id: Option<u32>,
    /// Wait until the simulation clock reaches this time, s, then send.
    #[arg(long)]
    pub at_sim_time: Option<f64>,
    /// Wall time allowed for that wait, s.
    #[arg(long, default_value_t = 300.0)]
    pub wait_timeout: f64,
}

/// Descend to the ground and stop the rotors.
#[derive(clap::Args, Debug, Clone)]
pub struct LandArgs {
    #[command(flatten)]
    pub stop: StopArgs,
    /// Duration of the descent, s.
    #[arg(long, default_value_t = 3.0)]
    pub duration: f64,
}

pub fn land_command(a: &LandArgs) -> Result<CommandKind> {
    if !(a.duration.is_finite() && a.duration > 0.0) {
        bail!("--duration must be > 0 s, got {}", a.duration);
    }
    Ok(CommandKind::Land {
        duration_s: a.duration,
    })
}

/// Send `command` as the arguments say; returns it as JSON with the
/// simulation time it was sent at (when the clock was watched).
pub async fn send(net: &NetArgs, a: &StopArgs, command: CommandKind) -> Result<String> {
    if let Some(t) = a.at_sim_time {
        if !t.is_finite() {
            bail!("--at-sim-time must be finite, got {t}");
        }
    }
    if !(a.wait_timeout.is_finite() && a.wait_timeout > 0.0) {
        bail!("--wait-timeout must be > 0 s, got {}", a.wait_timeout);
    }
    let keys = net.keys()?;
    let key = match a.id {
        Some(id) => keys.agent_command(id),
        None => keys.broadcast_command(),
    };
    let msg = AgentCommand {
        schema: SCHEMA_VERSION,
        at_t: None,
        command,
    };
    let bytes = encode(&msg).context("encoding the command")?;
    let session = net.open("swarm-operator").await?;
    let sent_at = match a.at_sim_time {
        Some(t) => Some(wait_for_clock(&session, &keys.plant_clock(), t, a.wait_timeout).await?),
        None => None,
    };
    swarm_net::put_command(&session, &key, bytes).await?;
    // let the router forward it before the session closes
    tokio::time::sleep(Duration::from_millis(200)).await;
    let _ = session.close().await;
    eprintln!("command sent on {key}");
    Ok(serde_json::to_string(&serde_json::json!({
        "key": key,
        "command": msg,
        "sim_time_s": sent_at,
    }))?)
}

/// Wait until the plant's clock reads at least `t` s; returns its reading.
async fn wait_for_clock(
    session: &zenoh::Session,
    key: &str,
    t: f64,
    timeout_s: f64,
) -> Result<f64> {
    let sub = session
        .declare_subscriber(key)
        .await
        .map_err(|e| anyhow!("subscribing to {key}: {e}"))?;
    let until = Instant::now() + Duration::from_secs_f64(timeout_s);
    let mut last = None;
    loop {
        let left = until.saturating_duration_since(Instant::now());
        match tokio::time::timeout(left, sub.recv_async()).await {
            Ok(Ok(s)) => {
                if let Ok(c) = swarm_proto::decode::<Clock>(&s.payload().to_bytes()) {
                    if c.t >= t {
                        return Ok(c.t);
                    }
                    last = Some(c.t);
                }
            }
            Ok(Err(e)) => bail!("the clock subscription on {key} ended: {e}"),
            Err(_) => bail!(
                "the simulation clock did not reach {t} s within {timeout_s} s of wall time (last heard: {})",
                last.map_or("nothing".to_string(), |t| format!("{t:.2} s"))
            ),
        }
    }
}
