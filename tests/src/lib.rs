//! Helpers for the end-to-end tests in `tests/tests/`: build the workspace
//! binaries once (with cargo, in the test's own profile), run the launcher
//! on a private port and namespace, and read what a run wrote.

use anyhow::{anyhow, bail, Context, Result};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

/// The workspace root.
pub fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Folder of the binaries built for this test profile (`target/debug`, ...).
pub fn bin_dir() -> PathBuf {
    // The test executable lives in target/<profile>/deps/.
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .to_path_buf()
}

/// Build every binary once per test process.
pub fn build() -> &'static PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| {
        let dir = bin_dir();
        let profile = match dir.file_name().and_then(|s| s.to_str()) {
            Some("debug") => "dev".to_string(),
            Some(p) => p.to_string(),
            None => "dev".to_string(),
        };
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = swarm_core::cargo_env::scrub_package_environment(&mut Command::new(cargo))
            .current_dir(workspace())
            // `--workspace --all-targets` resolves features exactly as
            // `cargo test --workspace` does (dev-dependencies included), so
            // the binaries reuse the dependencies that run just compiled; a
            // `--bins -p ...` build resolves a different feature set and
            // rebuilds zenoh and its whole graph a second time.
            .args([
                "build",
                "--profile",
                &profile,
                "--workspace",
                "--all-targets",
                "--quiet",
            ])
            .status()
            .expect("running cargo build");
        assert!(status.success(), "cargo build of the binaries failed");
        dir
    })
}

pub fn bin(name: &str) -> PathBuf {
    build().join(name)
}

/// The fields CONTRACT.md requires in every run summary.
pub const CONTRACT_SUMMARY_FIELDS: [&str; 10] = [
    "scenario",
    "agents",
    "sim_time_s",
    "wall_time_s",
    "realtime_factor",
    "collisions",
    "min_separation_m",
    "est_rmse_m",
    "track_rmse_m",
    "missed_ticks",
];

/// A free TCP port on loopback (bound then released).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .expect("a free port")
}

/// A private namespace and endpoint for one test run.
#[derive(Debug, Clone)]
pub struct Net {
    pub ns: String,
    pub endpoint: String,
}

impl Net {
    pub fn new(tag: &str) -> Self {
        let port = free_port();
        Self {
            ns: format!("t{tag}{port}"),
            endpoint: format!("tcp/127.0.0.1:{port}"),
        }
    }

    pub fn args(&self) -> Vec<String> {
        vec![
            "--ns".into(),
            self.ns.clone(),
            "--listen".into(),
            self.endpoint.clone(),
        ]
    }
}

/// What a finished `swarm up` run left behind.
pub struct Run {
    pub output: Output,
    pub summary: serde_json::Value,
    pub report: serde_json::Value,
    pub dir: PathBuf,
}

impl Run {
    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.output.stderr).to_string()
    }
    pub fn telemetry(&self) -> Result<Telemetry> {
        Telemetry::read(&self.dir.join("telemetry.csv"))
    }
}

/// Run `swarm up --scenario S --json` on a private port; `extra` flags appended.
pub fn swarm_up(scenario: &Path, tag: &str, extra: &[&str]) -> Result<Run> {
    let mut args = vec![
        "up".to_string(),
        "--scenario".into(),
        scenario.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    swarm_run(&args, tag)
}

/// Run `swarm ARGS --json` (e.g. `demo --agents 4`) on a private port and namespace.
pub fn swarm_run(args: &[String], tag: &str) -> Result<Run> {
    swarm_run_on(args, tag, &Net::new(tag))
}

/// [`swarm_run`] on a given namespace and endpoint (for a test that talks
/// to the run's router while it runs).
pub fn swarm_run_on(args: &[String], tag: &str, net: &Net) -> Result<Run> {
    let out = tempdir(tag)?;
    let mut cmd = Command::new(bin("swarm"));
    cmd.args(args)
        .args(net.args())
        .args(["--json", "--no-build", "--out"])
        .arg(&out)
        .env("SWARM_BIN_DIR", build());
    let output = cmd.output().context("running swarm")?;
    let stdout = String::from_utf8_lossy(&output.stdout).to_string();
    if !output.status.success() {
        bail!(
            "swarm {args:?} failed ({}):\n{}\n{}",
            output.status,
            stdout,
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let last = stdout.lines().last().ok_or_else(|| anyhow!("no stdout"))?;
    let summary: serde_json::Value = serde_json::from_str(last).context("summary JSON")?;
    let dir = PathBuf::from(
        summary["run_dir"]
            .as_str()
            .ok_or_else(|| anyhow!("no run_dir"))?,
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json"))?)?;
    Ok(Run {
        output,
        summary,
        report,
        dir,
    })
}

/// A fresh temporary directory under the system temp folder.
pub fn tempdir(tag: &str) -> Result<PathBuf> {
    let d = std::env::temp_dir().join(format!(
        "swarm-test-{tag}-{}-{}",
        std::process::id(),
        free_port()
    ));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}

/// Write a variant of a shipped scenario with text replacements applied.
pub fn scenario_variant(name: &str, replacements: &[(&str, &str)], tag: &str) -> Result<PathBuf> {
    let src = workspace()
        .join("deploy/scenarios")
        .join(format!("{name}.toml"));
    let mut text = std::fs::read_to_string(&src)?;
    for (from, to) in replacements {
        if !text.contains(from) {
            bail!("scenario {name} has no '{from}' to replace");
        }
        text = text.replace(from, to);
    }
    let path = tempdir(tag)?.join(format!("{name}.toml"));
    std::fs::write(&path, text)?;
    Ok(path)
}

pub fn shipped(name: &str) -> PathBuf {
    workspace()
        .join("deploy/scenarios")
        .join(format!("{name}.toml"))
}

/// One row of `telemetry.csv`.
#[derive(Debug, Clone)]
pub struct Row {
    pub t: f64,
    pub id: u32,
    pub mode: String,
    pub p: [f64; 3],
    pub est: Option<[f64; 3]>,
    pub reference: Option<[f64; 3]>,
    /// Reported 1-σ of the estimate per axis (columns sx, sy, sz), m.
    pub sigma: Option<[f64; 3]>,
    /// True roll, pitch, yaw (Z-Y-X), rad (multirotors).
    pub rpy: Option<[f64; 3]>,
}

pub struct Telemetry {
    pub rows: Vec<Row>,
}

impl Telemetry {
    pub fn read(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header: Vec<&str> = lines
            .next()
            .ok_or_else(|| anyhow!("empty"))?
            .split(',')
            .collect();
        let idx: BTreeMap<&str, usize> = header.iter().enumerate().map(|(i, h)| (*h, i)).collect();
        let mut rows = Vec::new();
        for l in lines {
            let f: Vec<&str> = l.split(',').collect();
            let num = |k: &str| idx.get(k).and_then(|&i| f.get(i)?.parse::<f64>().ok());
            let tri = |a: &str, b: &str, c: &str| Some([num(a)?, num(b)?, num(c)?]);
            rows.push(Row {
                t: num("t").unwrap_or(f64::NAN),
                id: f[idx["id"]].parse().unwrap_or(u32::MAX),
                mode: f[idx["mode"]].to_string(),
                p: tri("x", "y", "z").unwrap_or([f64::NAN; 3]),
                est: tri("ex", "ey", "ez"),
                reference: tri("rx", "ry", "rz"),
                sigma: tri("sx", "sy", "sz"),
                rpy: tri("roll", "pitch", "yaw"),
            });
        }
        Ok(Self { rows })
    }

    /// RMS of |truth − reference| over the rows passing `filter`, and the count.
    pub fn tracking_rms(&self, filter: impl Fn(&Row) -> bool) -> (f64, usize) {
        let mut s = 0.0;
        let mut n = 0;
        for r in self.rows.iter().filter(|r| filter(r)) {
            if let Some(rf) = r.reference {
                s += (0..3).map(|k| (r.p[k] - rf[k]).powi(2)).sum::<f64>();
                n += 1;
            }
        }
        ((s / n.max(1) as f64).sqrt(), n)
    }

    /// First time an agent entered `mode`.
    pub fn first_time_in(&self, id: u32, mode: &str) -> Option<f64> {
        self.rows
            .iter()
            .find(|r| r.id == id && r.mode == mode)
            .map(|r| r.t)
    }
}

/// Processes whose command line mentions `needle` (to find leftovers).
pub fn processes_mentioning(needle: &str) -> Vec<(u32, String)> {
    let mut out = Vec::new();
    let me = std::process::id();
    if let Ok(entries) = std::fs::read_dir("/proc") {
        for e in entries.flatten() {
            let Ok(pid) = e.file_name().to_string_lossy().parse::<u32>() else {
                continue;
            };
            if pid == me {
                continue;
            }
            if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
                let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
                if cmd.contains(needle) {
                    out.push((pid, cmd));
                }
            }
        }
    }
    out
}

/// Run `swarm ARGS` (no network) and return its output, e.g. `swarm plan …`.
pub fn swarm_cli(args: &[&str]) -> Result<Output> {
    Command::new(bin("swarm"))
        .args(args)
        .output()
        .context("running swarm")
}

/// Value and derivatives `0..=order` of `Σ c_k τ^k` at `τ` (the monomial
/// segments of `swarm_proto::trajectory::Segment`, read from JSON).
pub fn poly_derivs(c: &[f64], tau: f64, order: usize) -> Vec<f64> {
    (0..=order)
        .map(|d| {
            let mut acc = 0.0;
            for k in (d..c.len()).rev() {
                let falling: f64 = (0..d).map(|m| (k - m) as f64).product();
                acc = acc * tau + c[k] * falling;
            }
            acc
        })
        .collect()
}

impl Telemetry {
    /// Lowest true altitude of an agent over the rows passing `filter`, m.
    pub fn min_z(&self, id: u32, filter: impl Fn(&Row) -> bool) -> f64 {
        self.rows
            .iter()
            .filter(|r| r.id == id && filter(r))
            .map(|r| r.p[2])
            .fold(f64::INFINITY, f64::min)
    }
}

/// Formation measures on telemetry, against the slots of the
/// agent's own shape code (`swarm_agent::formation::Formation::slots`).
pub mod formation {
    use super::{Row, Telemetry};
    use nalgebra::Vector3;
    use std::collections::BTreeMap;
    pub use swarm_agent::formation::shapes::standoff;
    pub use swarm_agent::formation::{Formation, Shape};

    pub use swarm_agent::formation::shapes::Fit;

    /// [`Formation::fit`] of positions given as arrays.
    pub fn fit(f: &Formation, p: &[[f64; 3]]) -> Fit {
        let p: Vec<Vector3<f64>> = p.iter().map(|q| Vector3::from(*q)).collect();
        f.fit(&p)
    }

    /// Telemetry rows grouped by time stamp (every robot of one row time).
    pub fn snapshots(tel: &Telemetry) -> BTreeMap<i64, Vec<&Row>> {
        let mut m: BTreeMap<i64, Vec<&Row>> = BTreeMap::new();
        for r in &tel.rows {
            if r.t.is_finite() {
                m.entry((r.t * 1e4).round() as i64).or_default().push(r);
            }
        }
        m
    }

    /// First time in `[t0, t1)` from which the robots in `mode` (and only
    /// those, `n` of them) fit `f` and keep fitting for `hold_s`; with the
    /// fit at that time. `center` gives the formation centre at time t.
    pub fn convergence_time(
        tel: &Telemetry,
        f: &Formation,
        center: impl Fn(f64) -> Vector3<f64>,
        n: usize,
        window: (f64, f64),
        hold_s: f64,
    ) -> Option<(f64, Fit)> {
        convergence_time_in(tel, f, center, n, window, hold_s, &["formation"])
    }

    /// [`convergence_time`] over the robots in any of `modes`.
    pub fn convergence_time_in(
        tel: &Telemetry,
        f: &Formation,
        center: impl Fn(f64) -> Vector3<f64>,
        n: usize,
        (t0, t1): (f64, f64),
        hold_s: f64,
        modes: &[&str],
    ) -> Option<(f64, Fit)> {
        let mut since: Option<(f64, Fit)> = None;
        for rows in snapshots(tel).values() {
            let t = rows[0].t;
            if t < t0 || t >= t1 {
                continue;
            }
            let p: Vec<[f64; 3]> = rows
                .iter()
                .filter(|r| modes.contains(&r.mode.as_str()))
                .map(|r| r.p)
                .collect();
            let mut g = *f;
            g.center_m = center(t);
            let fit = fit(&g, &p);
            if p.len() == n && fit.converged() {
                let s = *since.get_or_insert((t, fit));
                if t - s.0 >= hold_s {
                    return Some(s);
                }
            } else {
                since = None;
            }
        }
        None
    }

    /// Smallest distance between any two robots over all snapshots, m.
    pub fn min_pair_distance(tel: &Telemetry) -> f64 {
        let mut d = f64::INFINITY;
        for rows in snapshots(tel).values() {
            for (i, a) in rows.iter().enumerate() {
                for b in &rows[i + 1..] {
                    let dd = (0..3)
                        .map(|k| (a.p[k] - b.p[k]).powi(2))
                        .sum::<f64>()
                        .sqrt();
                    d = d.min(dd);
                }
            }
        }
        d
    }
}
