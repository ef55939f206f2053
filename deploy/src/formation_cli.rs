//! `swarm formation SHAPE [--scale S] [--center X,Y,Z] ...`: send the
//! formation command to every agent of a running swarm on the broadcast
//! command key (`swarm/{ns}/agents/command`).

use anyhow::{bail, Context, Result};
use swarm_net::NetArgs;
use swarm_proto::operator::{AgentCommand, CommandKind, FormationShape};
use swarm_proto::{encode, SCHEMA_VERSION};

#[derive(clap::Args, Debug)]
pub struct FormationArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// circle, ellipse, line, square, hexagon, sphere or rounded_rectangle.
    pub shape: FormationShape,
    /// Size of the shape, m (radius, half side, circumradius, half length).
    #[arg(long, default_value_t = 2.0)]
    pub scale: f64,
    /// Centre `X,Y,Z`, m (taken by the leaders).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.0, 0.0, 1.0])]
    pub center: Vec<f64>,
    /// Rotation of the shape about z, rad.
    #[arg(long, default_value_t = 0.0)]
    pub yaw: f64,
    /// Ellipse and rounded rectangle: y semi-axis (half side) over x.
    #[arg(long, default_value_t = 0.5)]
    pub aspect: f64,
    /// Rounded rectangle: corner radius over the scale, in [0, min(1, aspect)].
    #[arg(long, default_value_t = 0.0)]
    pub corner: f64,
    /// Leader ids, comma separated (none: keep the current roles).
    #[arg(long, value_delimiter = ',')]
    pub leaders: Vec<u32>,
    /// Leaders move the centre from `--center` to `X,Y,Z`, m.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub path_to: Option<Vec<f64>>,
    /// Cruise speed of that path, m/s.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
}

fn xyz(v: &[f64], what: &str) -> Result<[f64; 3]> {
    match v {
        [x, y, z] if v.iter().all(|a| a.is_finite()) => Ok([*x, *y, *z]),
        _ => bail!("{what} needs three finite numbers X,Y,Z"),
    }
}

/// The command the arguments describe (validated as the agents will).
pub fn command_of(a: &FormationArgs) -> Result<CommandKind> {
    if !(a.scale.is_finite() && a.scale > 0.0) {
        bail!("--scale must be > 0, got {}", a.scale);
    }
    if !(a.aspect.is_finite() && a.aspect > 0.0) {
        bail!("--aspect must be > 0, got {}", a.aspect);
    }
    if !(a.speed.is_finite() && a.speed > 0.0) {
        bail!("--speed must be > 0, got {}", a.speed);
    }
    if !(a.corner.is_finite() && a.corner >= 0.0 && a.corner <= a.aspect.min(1.0)) {
        bail!("--corner must be in [0, min(1, aspect)], got {}", a.corner);
    }
    if !a.yaw.is_finite() {
        bail!("--yaw must be finite");
    }
    Ok(CommandKind::Formation {
        shape: a.shape,
        scale_m: a.scale,
        center_m: xyz(&a.center, "--center")?,
        yaw_rad: a.yaw,
        aspect: a.aspect,
        corner: a.corner,
        leaders: a.leaders.clone(),
        path_to_m: a
            .path_to
            .as_deref()
            .map(|v| xyz(v, "--path-to"))
            .transpose()?,
        speed_m_s: a.speed,
    })
}

/// Open a session named `who`, put `bytes` on `key` once, and close it
/// after the router has had time to forward the sample.
pub async fn publish_once(net: &NetArgs, who: &str, key: &str, bytes: Vec<u8>) -> Result<()> {
    let session = net.open(who).await?;
    swarm_net::put_command(&session, key, bytes).await?;
    // let the router forward it before the session closes
    tokio::time::sleep(std::time::Duration::from_millis(200)).await;
    let _ = session.close().await;
    Ok(())
}

/// Publish the command once on the broadcast key; print it as JSON.
pub async fn send(net: &NetArgs, a: &FormationArgs) -> Result<String> {
    let command = command_of(a)?;
    let key = net.keys()?.broadcast_command();
    let msg = AgentCommand {
        schema: SCHEMA_VERSION,
        at_t: None,
        command,
    };
    let bytes = encode(&msg).context("encoding the formation command")?;
    publish_once(net, "swarm-formation", &key, bytes).await?;
    eprintln!("formation command sent on {key}");
    Ok(serde_json::to_string(&msg)?)
}
