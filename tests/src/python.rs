//! Python for the interoperability tests: a virtual environment with the
//! packages of `docs/examples/requirements.txt`, made once per target
//! folder. Without Python 3, `venv`, `pip` or a reachable package index the
//! tests that need it fail and say what to install; `SWARM_SKIP_PYTHON=1`
//! skips them explicitly.

use crate::{bin_dir, workspace};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::process::Command;

/// Opt-out for machines without Python: `SWARM_SKIP_PYTHON=1` skips the
/// Python interoperability tests, or their Python steps (each says so on
/// stderr); anything else runs them.
pub const SKIP_PYTHON: &str = "SWARM_SKIP_PYTHON";

/// A virtual environment with the example's requirements, cached in the
/// target folder. Python 3 with `venv` and a reachable package index are
/// required: without them this fails with what to install.
pub fn python_with_requirements() -> Result<PathBuf> {
    let venv = bin_dir().join("py-examples-venv");
    let python = venv.join("bin/python");
    let marker = venv.join("requirements.ok");
    let req = workspace().join("docs/examples/requirements.txt");
    let wanted =
        std::fs::read_to_string(&req).with_context(|| format!("reading {}", req.display()))?;
    if std::fs::read_to_string(&marker).ok().as_deref() == Some(wanted.as_str()) {
        return Ok(python);
    }
    let hint = format!(
        "install Python 3 with venv and pip (Debian: apt-get install python3-venv python3-pip), \
         or set {SKIP_PYTHON}=1 to skip the Python tests"
    );
    let made = Command::new("python3")
        .args(["-m", "venv", "--clear"])
        .arg(&venv)
        .output()
        .with_context(|| format!("python3 not found: {hint}"))?;
    anyhow::ensure!(
        made.status.success(),
        "python3 -m venv failed ({}): {hint}\n{}",
        made.status,
        String::from_utf8_lossy(&made.stderr)
    );
    let installed = Command::new(&python)
        .args([
            "-m",
            "pip",
            "install",
            "--quiet",
            "--disable-pip-version-check",
            "-r",
        ])
        .arg(&req)
        .output()
        .context("running pip in the venv")?;
    anyhow::ensure!(
        installed.status.success(),
        "pip could not install {} ({}); a package index must be reachable, or set {SKIP_PYTHON}=1\n{}",
        req.display(),
        installed.status,
        String::from_utf8_lossy(&installed.stderr)
    );
    std::fs::write(&marker, wanted)?;
    Ok(python)
}

/// Whether [`SKIP_PYTHON`] asks to skip the Python parts (said on stderr by the caller).
pub fn skip_python() -> bool {
    std::env::var(SKIP_PYTHON).is_ok_and(|v| v == "1")
}
