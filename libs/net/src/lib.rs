//! The one place where Zenoh sessions are configured and opened.
//!
//! Every binary takes the CONTRACT's flags (`--ns`, `--connect`, `--listen`,
//! `--config`) through [`NetArgs`]. Topology (see `docs/ARCHITECTURE.md` and
//! its "Measured Zenoh facts"): one router — the launcher, or a
//! `swarm-coordinator --listen E` — and every other process a client of it.
//! Multicast scouting is always off unless the user's `--config` turns it
//! on; listeners bind only what `--listen` names; the endpoints are logged at
//! start-up.

pub mod secure;

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::time::Duration;
use swarm_proto::Keys;
use zenoh::Session;

/// Endpoint used when a process is given neither `--connect` nor `--listen`.
pub const DEFAULT_ENDPOINT: &str = "tcp/127.0.0.1:7447";

/// The same with `--secure` (CONTRACT "Secured deployment").
pub const DEFAULT_SECURE_ENDPOINT: &str = "tls/127.0.0.1:7447";

/// The CONTRACT's network flags, shared by every binary.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct NetArgs {
    /// Namespace: every key lives under `swarm/{ns}/`.
    #[arg(long, default_value = "default")]
    pub ns: String,
    /// Zenoh endpoint to connect to (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long)]
    pub connect: Vec<String>,
    /// Zenoh endpoint to listen on (repeatable); makes this process a router.
    #[arg(long)]
    pub listen: Vec<String>,
    /// A Zenoh JSON5 configuration file (flags override its endpoints).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Secured deployment: mutual TLS with the keys of this directory
    /// (`swarm keys init DIR`); a router also enforces the access control
    /// generated from its identities (docs/SECURITY.md).
    #[arg(long, value_name = "DIR")]
    pub secure: Option<PathBuf>,
    /// The identity (certificate `DIR/NAME.pem`) presented with `--secure`;
    /// by default the process's role: `agent-{id}`, `plant`, `coordinator`,
    /// `router` for the launcher's router, `operator` for the operator's commands.
    #[arg(long, value_name = "NAME", requires = "secure")]
    pub identity: Option<String>,
}

/// The Zenoh mode a process runs in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    Client,
    Router,
}

impl NetArgs {
    pub fn keys(&self) -> Result<Keys> {
        Keys::new(&self.ns).with_context(|| format!("--ns {}", self.ns))
    }

    /// The mode these flags ask for: a router when listening, else a client.
    pub fn mode(&self) -> Mode {
        if self.listen.is_empty() {
            Mode::Client
        } else {
            Mode::Router
        }
    }

    /// Flags for a child process that should connect to `endpoint` (with
    /// the same key directory when secured; the child presents its own role's
    /// identity).
    pub fn child_args(&self, endpoint: &str) -> Vec<String> {
        let mut args = vec![
            "--ns".into(),
            self.ns.clone(),
            "--connect".into(),
            endpoint.into(),
        ];
        if let Some(dir) = &self.secure {
            args.push("--secure".into());
            args.push(dir.display().to_string());
        }
        args
    }

    /// The endpoint used when none is given: TCP, or TLS with `--secure`.
    pub fn default_endpoint(&self) -> &'static str {
        if self.secure.is_some() {
            DEFAULT_SECURE_ENDPOINT
        } else {
            DEFAULT_ENDPOINT
        }
    }

    /// The identity this process presents with `--secure`: `--identity`, else
    /// `router` when it hosts the router under the name `swarm` (the
    /// launcher), else `who` when that is a role with its own certificate
    /// (`plant`, `coordinator`, `agent-{id}`), else `operator`.
    pub fn identity(&self, who: &str) -> String {
        if let Some(id) = &self.identity {
            return id.clone();
        }
        let role = who == secure::PLANT
            || who == secure::COORDINATOR
            || who
                .strip_prefix("agent-")
                .is_some_and(|n| n.parse::<u32>().is_ok());
        if role {
            who.to_string()
        } else if self.mode() == Mode::Router {
            secure::ROUTER.to_string()
        } else {
            secure::OPERATOR.to_string()
        }
    }

    /// Build the Zenoh configuration for these flags, as the process `who`
    /// (its identity under `--secure`, see [`NetArgs::identity`]).
    pub fn zenoh_config(&self, who: &str) -> Result<zenoh::Config> {
        let mut config = match &self.config {
            Some(path) => zenoh::Config::from_file(path)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?,
            None => zenoh::Config::default(),
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| -> Result<()> {
            c.insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("zenoh config {key} = {value}: {e}"))
        };
        let mode = self.mode();
        let user_config = self.config.is_some();
        if !user_config {
            set(&mut config, "scouting/multicast/enabled", "false".into())?;
            set(&mut config, "scouting/delay", "0".into())?;
        }
        match mode {
            Mode::Router => {
                set(&mut config, "mode", "\"router\"".into())?;
                set(&mut config, "listen/endpoints", json_list(&self.listen))?;
                if !self.connect.is_empty() {
                    set(&mut config, "connect/endpoints", json_list(&self.connect))?;
                }
            }
            Mode::Client => {
                if !user_config {
                    set(&mut config, "mode", "\"client\"".into())?;
                    // No listener of our own: a client needs none.
                    set(&mut config, "listen/endpoints", "[]".into())?;
                }
                let connect = if self.connect.is_empty() && !user_config {
                    vec![self.default_endpoint().to_string()]
                } else {
                    self.connect.clone()
                };
                if !connect.is_empty() {
                    set(&mut config, "connect/endpoints", json_list(&connect))?;
                }
                // Wait up to 10 s for the router at start-up, then fail loudly.
                set(&mut config, "connect/timeout_ms", "10000".into())?;
            }
        }
        if let Some(dir) = &self.secure {
            self.secure_config(&mut config, dir, who)?;
        }
        Ok(config)
    }

    /// Mutual TLS with `dir`'s keys as `who`; a router adds the access control.
    fn secure_config(&self, config: &mut zenoh::Config, dir: &Path, who: &str) -> Result<()> {
        for e in self.listen.iter().chain(self.connect.iter()) {
            if !e.starts_with("tls/") {
                bail!("--secure: endpoint '{e}' is not TLS (use tls/HOST:PORT, e.g. {DEFAULT_SECURE_ENDPOINT})");
            }
        }
        let identity = self.identity(who);
        let files = secure::IdentityFiles::of(dir, &identity)?;
        let path = |p: &Path| -> Result<String> {
            let abs =
                std::fs::canonicalize(p).with_context(|| format!("--secure {}", p.display()))?;
            let s = abs
                .to_str()
                .with_context(|| format!("--secure: {} is not UTF-8", abs.display()))?;
            Ok(format!("{s:?}"))
        };
        let set = |c: &mut zenoh::Config, key: &str, value: String| -> Result<()> {
            c.insert_json5(key, &value)
                .map_err(|e| anyhow::anyhow!("zenoh config {key}: {e}"))
        };
        let tls = "transport/link/tls";
        set(
            config,
            &format!("{tls}/root_ca_certificate"),
            path(&files.ca)?,
        )?;
        set(config, &format!("{tls}/enable_mtls"), "true".into())?;
        set(
            config,
            &format!("{tls}/connect_certificate"),
            path(&files.certificate)?,
        )?;
        set(
            config,
            &format!("{tls}/connect_private_key"),
            path(&files.private_key)?,
        )?;
        if self.mode() == Mode::Router {
            set(
                config,
                &format!("{tls}/listen_certificate"),
                path(&files.certificate)?,
            )?;
            set(
                config,
                &format!("{tls}/listen_private_key"),
                path(&files.private_key)?,
            )?;
            let keys = self.keys()?;
            let acl = secure::access_control(&keys, &secure::agent_ids_in(dir)?);
            set(config, "access_control", acl.to_string())?;
        }
        tracing::info!(identity, dir = %dir.display(), "secured: mutual TLS");
        Ok(())
    }

    /// Open the session, logging the mode and endpoints.
    pub async fn open(&self, who: &str) -> Result<Session> {
        for e in self.listen.iter().chain(self.connect.iter()) {
            if e.parse::<zenoh::config::EndPoint>().is_err() {
                bail!("invalid Zenoh endpoint '{e}' (expected e.g. tcp/127.0.0.1:7447)");
            }
        }
        let config = self.zenoh_config(who)?;
        let mode = self.mode();
        let session = tokio::time::timeout(Duration::from_secs(15), zenoh::open(config))
            .await
            .map_err(|_| anyhow::anyhow!("{who}: timed out opening the Zenoh session"))?
            .map_err(|e| {
                anyhow::anyhow!(
                    "{who}: cannot open Zenoh session ({mode:?}, connect {:?}, listen {:?}): {e}",
                    self.connect,
                    self.listen
                )
            })?;
        tracing::info!(
            who,
            ?mode,
            connect = ?self.connect,
            listen = ?self.listen,
            zid = %session.zid(),
            ns = %self.ns,
            "zenoh session open"
        );
        Ok(session)
    }
}

fn json_list(items: &[String]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("{s:?}")).collect();
    format!("[{}]", quoted.join(","))
}

/// Publish a command (an operator's, the launcher's mission incident, the
/// coordinator's assignment): it must reach every subscriber, so the put
/// blocks on a full queue instead of being dropped (`CongestionControl::Drop`,
/// the default for a put, lets a router discard it for a subscriber whose
/// link is momentarily busy with sensor traffic: one robot of twelve then
/// never hears a broadcast `land`), at the priority above the data.
pub async fn put_command(session: &Session, key: &str, bytes: Vec<u8>) -> Result<()> {
    session
        .put(key, bytes)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .priority(zenoh::qos::Priority::InteractiveHigh)
        .await
        .map_err(|e| anyhow::anyhow!("publishing on {key}: {e}"))
}

/// Logs to stderr through tracing, `RUST_LOG` respected (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,zenoh=warn"));
    use std::io::IsTerminal;
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .with_target(false)
        .try_init();
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mode_follows_flags() {
        let mut a = NetArgs {
            ns: "t".into(),
            ..Default::default()
        };
        assert_eq!(a.mode(), Mode::Client);
        let c = a.zenoh_config("t").unwrap();
        assert!(c.get_json("connect/endpoints").unwrap().contains("7447"));
        assert_eq!(c.get_json("scouting/multicast/enabled").unwrap(), "false");
        a.listen.push("tcp/127.0.0.1:7999".into());
        assert_eq!(a.mode(), Mode::Router);
        let c = a.zenoh_config("t").unwrap();
        assert!(c.get_json("listen/endpoints").unwrap().contains("7999"));
    }
}
