//! Finding (and, in a source checkout, building) the swarm binaries.
//!
//! The launcher spawns `swarm-plant`, `swarm-agent` and `swarm-coordinator`
//! as separate processes. It looks for them next to its own executable (the
//! cargo target directory, or an install directory), then on `PATH`. When the
//! launcher runs from a cargo target directory of this workspace it first
//! runs `cargo build` for them with its own profile, so `cargo run -p
//! swarm-deploy -- demo` on a fresh clone builds everything it needs.

use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Directory and profile of the running executable if it lives in
/// `<workspace>/target/<profile>/` (or `$CARGO_TARGET_DIR/<profile>`).
fn cargo_profile_dir() -> Option<(PathBuf, String)> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?.to_path_buf();
    let profile = dir.file_name()?.to_str()?.to_string();
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()?
        .to_path_buf();
    if !workspace.join("Cargo.toml").exists() {
        return None;
    }
    let profile = match profile.as_str() {
        "debug" => "dev".to_string(),
        "release" => "release".to_string(),
        "deps" => return None, // a test harness, not the launcher
        other => other.to_string(),
    };
    Some((dir, profile))
}

/// Build the child binaries with cargo when running from a source checkout.
pub fn ensure_built(skip: bool) -> Result<()> {
    if skip || std::env::var_os("SWARM_BIN_DIR").is_some() {
        return Ok(());
    }
    let Some((_, profile)) = cargo_profile_dir() else {
        return Ok(());
    };
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    eprintln!("building swarm-plant, swarm-agent, swarm-coordinator (profile {profile}) ...");
    let mut cmd = Command::new(cargo);
    // Under `cargo run` this process carries the variables cargo sets for a
    // package (CARGO_PKG_NAME, CARGO_MANIFEST_DIR, ...). Build scripts that
    // watch them (`rerun-if-env-changed`, e.g. ring's) would see them change
    // and the nested build would recompile zenoh's TLS stack, and the next
    // plain build again: build in a plain environment.
    for (k, _) in std::env::vars_os() {
        let k = k.to_string_lossy();
        if k.starts_with("CARGO_PKG_")
            || k.starts_with("CARGO_MANIFEST_")
            || k.starts_with("CARGO_BIN_")
            || k == "CARGO_CRATE_NAME"
            || k == "CARGO_PRIMARY_PACKAGE"
        {
            cmd.env_remove(k.as_ref());
        }
    }
    let status = cmd
        .current_dir(&workspace)
        .args(["build", "--profile", &profile, "--quiet"])
        .args([
            "-p",
            "swarm-plant",
            "-p",
            "swarm-agent",
            "-p",
            "swarm-coordinator",
        ])
        .status()
        .context("running cargo build for the swarm binaries")?;
    if !status.success() {
        bail!("cargo build of the swarm binaries failed ({status})");
    }
    Ok(())
}

/// Path of one child binary.
pub fn locate(name: &str) -> Result<PathBuf> {
    let mut tried = Vec::new();
    if let Some(dir) = std::env::var_os("SWARM_BIN_DIR") {
        let p = PathBuf::from(dir).join(name);
        if p.is_file() {
            return Ok(p);
        }
        tried.push(p);
    }
    if let Ok(exe) = std::env::current_exe() {
        if let Some(dir) = exe.parent() {
            for d in [dir.to_path_buf(), dir.join("..")] {
                let p = d.join(name);
                if p.is_file() {
                    return Ok(p);
                }
                tried.push(p);
            }
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        for d in std::env::split_paths(&path) {
            let p = d.join(name);
            if p.is_file() {
                return Ok(p);
            }
        }
    }
    bail!(
        "cannot find the `{name}` binary (looked in {:?} and PATH); build the workspace with `cargo build --release` or set SWARM_BIN_DIR",
        tried
    )
}
