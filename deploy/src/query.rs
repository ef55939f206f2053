//! `swarm query ...`: ask the coordinator's queryables from the command line
//! and print the reply as JSON on stdout (CONTRACT.md field names).

use crate::capt_dispatch;
use anyhow::{anyhow, bail, Context, Result};
use std::path::Path;
use std::time::Duration;
use swarm_net::NetArgs;
use swarm_proto::coordinator::{CaptRequest, Health};

/// `swarm query capt --request FILE`: FILE is JSON
/// `{ "starts": [[x,y,z], ...], "goals": [...], "radius": R, "v_max": V? }`.
pub async fn capt(net: &NetArgs, request: &Path, timeout: Duration) -> Result<String> {
    let text = std::fs::read_to_string(request)
        .with_context(|| format!("reading {}", request.display()))?;
    let req: CaptRequest = serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected {{\"starts\": [[x,y,z], ...], \"goals\": [...], \"radius\": R, \"v_max\": V}}",
            request.display()
        )
    })?;
    let keys = net.keys()?;
    let session = net.open("swarm-query").await?;
    let reply = capt_dispatch::query(&session, &keys, &req, timeout).await;
    let _ = session.close().await;
    Ok(serde_json::to_string(&reply?)?)
}

/// `swarm query health`.
pub async fn health(net: &NetArgs, timeout: Duration) -> Result<String> {
    let keys = net.keys()?;
    let session = net.open("swarm-query").await?;
    let replies = session
        .get(keys.coordinator_health())
        .timeout(timeout)
        .await
        .map_err(|e| anyhow!("querying {}: {e}", keys.coordinator_health()))?;
    let out = match replies.recv_async().await {
        Ok(r) => match r.result() {
            Ok(s) => {
                let h: Health = swarm_proto::decode(&s.payload().to_bytes())
                    .context("decoding the health reply")?;
                Ok(serde_json::to_string(&h)?)
            }
            Err(_) => Err(anyhow!("the coordinator answered with an error")),
        },
        Err(_) => Err(anyhow!(
            "no coordinator answered on {} within {timeout:?}",
            keys.coordinator_health()
        )),
    };
    let _ = session.close().await;
    match out {
        Ok(s) => Ok(s),
        Err(e) => bail!(e),
    }
}
