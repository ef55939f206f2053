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

/// Build every binary once per test process, in release: the end-to-end
/// tests run the binaries users run (the README's quick start is a release
/// build), and a cold `cargo test --workspace` compiles the release graph
/// once for both (the quick-start test's `cargo run --release` reuses it),
/// while the lockstep runs go about three times faster than on the test
/// profile's binaries. Benchmarks (`cargo bench`) use their own profile.
pub fn build() -> &'static PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| {
        let own = bin_dir();
        let (dir, profile) = match own.file_name().and_then(|s| s.to_str()) {
            Some("debug") | None => (own.with_file_name("release"), "release".to_string()),
            Some(p) => (own.clone(), p.to_string()),
        };
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let status = swarm_core::cargo_env::scrub_package_environment(&mut Command::new(cargo))
            .current_dir(workspace())
            // `--workspace --bins` resolves the features the README's
            // `cargo run --release -p swarm-deploy` resolves for the
            // dependencies, so the two share one release graph.
            .args([
                "build",
                "--profile",
                &profile,
                "--workspace",
                "--bins",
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

pub mod flood;
pub mod python;

/// Formation measures on telemetry, against the slots of the
/// agent's own shape code (`swarm_formation::Formation::slots`).
pub mod formation {
    use super::{Row, Telemetry};
    use nalgebra::Vector3;
    use std::collections::BTreeMap;
    pub use swarm_formation::shapes::standoff;
    pub use swarm_formation::{Formation, Shape};

    pub use swarm_formation::shapes::Fit;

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

    /// A `formation` step of a scenario file, as the file commands it.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub struct CommandedFormation {
        pub at_s: f64,
        pub formation: Formation,
        /// End of the centre's straight path (`path_to_m`), m.
        pub path_to_m: Option<[f64; 3]>,
        pub speed_m_s: f64,
    }

    /// The `formation` steps of a scenario, in time order, read from the
    /// file's own numbers (shape, centre, scale, yaw, aspect, corner).
    pub fn commanded(sc: &crate::commanded::Scenario) -> Vec<CommandedFormation> {
        use swarm_proto::operator::CommandKind;
        let mut v: Vec<CommandedFormation> = sc
            .mission
            .iter()
            .filter_map(|s| match &s.action.agent()?.command {
                CommandKind::Formation {
                    shape,
                    scale_m,
                    center_m,
                    yaw_rad,
                    aspect,
                    corner,
                    path_to_m,
                    speed_m_s,
                    ..
                } => {
                    let shape = Shape::named(*shape, *aspect, *corner);
                    Some(CommandedFormation {
                        at_s: s.at_s,
                        formation: Formation::new(
                            shape,
                            Vector3::from(*center_m),
                            *scale_m,
                            *yaw_rad,
                        ),
                        path_to_m: *path_to_m,
                        speed_m_s: *speed_m_s,
                    })
                }
                _ => None,
            })
            .collect();
        v.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        v
    }

    /// Mean position of the robots of one snapshot, m.
    pub fn centroid(rows: &[&Row]) -> Vector3<f64> {
        let s: Vector3<f64> = rows.iter().map(|r| Vector3::from(r.p)).sum();
        s / rows.len().max(1) as f64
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

impl Row {
    /// A telemetry row with only time, id, mode and true position (synthetic telemetry).
    pub fn synthetic(t: f64, id: u32, mode: &str, p: [f64; 3]) -> Row {
        Row {
            t,
            id,
            mode: mode.to_string(),
            p,
            est: None,
            reference: None,
            sigma: None,
            rpy: None,
        }
    }
}

impl Telemetry {
    /// Rows of agent `id` with `t0 <= t < t1` (and in `mode` if given), in time order.
    pub fn window(&self, id: u32, (t0, t1): (f64, f64), mode: Option<&str>) -> Vec<&Row> {
        let mut v: Vec<&Row> = self
            .rows
            .iter()
            .filter(|r| r.id == id && r.t >= t0 && r.t < t1)
            .filter(|r| mode.is_none_or(|m| r.mode == m))
            .collect();
        v.sort_by(|a, b| a.t.total_cmp(&b.t));
        v
    }
}

/// The flown path (true positions of the telemetry) against the path the
/// scenario file commands, computed here from the scenario's own numbers
/// (loaded with `swarm_core::scenario`), never from the reference the agent
/// reports: one check per kind of commanded path.
///
/// Every check returns its figures and a `within(...)` verdict that names
/// what failed, so that the e2e tests and the unit tests below use the same
/// rule.
pub mod commanded {
    /// `x <= tol`, false for NaN (a measure that is not a number never passes).
    fn within(x: f64, tol: f64) -> bool {
        x <= tol
    }

    use super::Row;
    use anyhow::{anyhow, Result};
    use std::f64::consts::TAU;
    use std::path::Path;
    pub use swarm_core::scenario::{MissionStep, Scenario};
    pub use swarm_proto::operator::CommandKind;

    /// Load a scenario file the way the launcher does.
    pub fn load(path: &Path) -> Result<Scenario> {
        Scenario::load(path).map_err(|e| anyhow!("{e}"))
    }

    /// Initial position of vehicle `id`, m.
    pub fn start(sc: &Scenario, id: u32) -> Result<[f64; 3]> {
        sc.vehicle(id)
            .map(|v| v.p)
            .ok_or_else(|| anyhow!("scenario {} has no vehicle {id}", sc.name))
    }

    /// A position of a mission step: absolute, or an offset from the start.
    pub fn resolve(start: [f64; 3], p: [f64; 3], relative: bool) -> [f64; 3] {
        if relative {
            [start[0] + p[0], start[1] + p[1], start[2] + p[2]]
        } else {
            p
        }
    }

    /// The mission steps addressed to agent `id`, in time order.
    pub fn steps(sc: &Scenario, id: u32) -> Vec<&MissionStep> {
        let mut v: Vec<&MissionStep> = sc
            .mission
            .iter()
            .filter(|s| s.agents.includes(id))
            .collect();
        v.sort_by(|a, b| a.at_s.total_cmp(&b.at_s));
        v
    }

    /// An agent action of the scenario file, as the file writes it
    /// (positions relative to the start if `relative`).
    #[derive(Debug, Clone, PartialEq)]
    pub struct AgentStep {
        pub at_s: f64,
        pub command: CommandKind,
        pub relative: bool,
    }

    /// The first agent action for agent `id` whose command passes `which`.
    pub fn step(sc: &Scenario, id: u32, which: impl Fn(&CommandKind) -> bool) -> Result<AgentStep> {
        steps(sc, id)
            .into_iter()
            .find_map(|s| {
                let a = s.action.agent().filter(|a| which(&a.command))?;
                Some(AgentStep {
                    at_s: s.at_s,
                    command: a.command.clone(),
                    relative: a.relative,
                })
            })
            .ok_or_else(|| anyhow!("scenario {}: no such step for agent {id}", sc.name))
    }

    /// The point agent `id` is commanded to rest at once every step before
    /// `t` has finished: the start, raised by each `takeoff`'s `height_m`,
    /// moved by each `go_to`, or the last waypoint of a `fly_waypoints`.
    /// `None` if the last step before `t` does not end at rest at a point
    /// known from the file (a circle, a figure eight, a roll pass, ...).
    pub fn rest_point(sc: &Scenario, id: u32, t: f64) -> Result<Option<[f64; 3]>> {
        let s0 = start(sc, id)?;
        let mut p = Some(s0);
        for s in steps(sc, id).into_iter().filter(|s| s.at_s < t) {
            let Some(a) = s.action.agent() else {
                p = None;
                continue;
            };
            let relative = a.relative;
            p = match &a.command {
                CommandKind::Takeoff { height_m, .. } => p.map(|q| [q[0], q[1], q[2] + height_m]),
                CommandKind::GoTo { p: g, .. } => Some(resolve(s0, *g, relative)),
                CommandKind::Hover => p,
                CommandKind::FlyWaypoints { waypoints, .. } => {
                    waypoints.last().map(|w| resolve(s0, w.p_m, relative))
                }
                _ => None,
            };
        }
        Ok(p)
    }

    fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
        (0..3).map(|k| (a[k] - b[k]).powi(2)).sum::<f64>().sqrt()
    }

    /// Distance from `q` to the segment `a`–`b`, and the parameter in [0, 1] of the nearest point.
    pub fn to_segment(q: [f64; 3], a: [f64; 3], b: [f64; 3]) -> (f64, f64) {
        let d: Vec<f64> = (0..3).map(|k| b[k] - a[k]).collect();
        let dd: f64 = d.iter().map(|x| x * x).sum();
        let s = if dd > 0.0 {
            ((0..3).map(|k| (q[k] - a[k]) * d[k]).sum::<f64>() / dd).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let p = [a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]];
        (dist(q, p), s)
    }

    fn rms(v: &[f64]) -> f64 {
        (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt()
    }

    /// Hovering at (or resting on) a commanded point.
    #[derive(Debug, Clone, Copy)]
    pub struct PointCheck {
        pub n: usize,
        pub rms_m: f64,
        pub max_m: f64,
    }

    pub fn point(rows: &[&Row], p: [f64; 3]) -> PointCheck {
        let d: Vec<f64> = rows.iter().map(|r| dist(r.p, p)).collect();
        PointCheck {
            n: d.len(),
            rms_m: rms(&d),
            max_m: d.iter().cloned().fold(0.0, f64::max),
        }
    }

    impl PointCheck {
        /// RMS distance to the point at most `tol_m`, over at least `min_rows` rows.
        pub fn within(&self, tol_m: f64, min_rows: usize) -> Result<(), String> {
            if self.n < min_rows {
                return Err(format!("{} rows, need {min_rows}", self.n));
            }
            if !within(self.rms_m, tol_m) {
                return Err(format!(
                    "RMS distance to the commanded point {:.4} m > {tol_m} m",
                    self.rms_m
                ));
            }
            Ok(())
        }
    }

    /// A horizontal circle of centre `c` and radius `r`: radial error
    /// (horizontal distance to `c` minus `r`), height error (z − c.z) and
    /// the angle swept about `c`, beside the angle the commanded angular
    /// speed 2π / period sweeps over the same time (the rows must lie in
    /// the cruise part, after the ramp).
    #[derive(Debug, Clone, Copy)]
    pub struct CircleCheck {
        pub n: usize,
        pub radial_rms_m: f64,
        pub radial_max_m: f64,
        pub height_rms_m: f64,
        pub swept_rad: f64,
        pub commanded_swept_rad: f64,
    }

    /// The first `circle` step of agent `id` in the scenario file, fitted
    /// on the flown rows of `tel` (mode `track`) from 1 s after its entry
    /// ramp to the start of its exit ramp: the check, the commanded radius
    /// (m) and the window (s).
    pub fn flown_circle(
        sc: &Scenario,
        tel: &super::Telemetry,
        id: u32,
    ) -> Result<(CircleCheck, f64, (f64, f64))> {
        let st = step(sc, id, |c| matches!(c, CommandKind::Circle { .. }))?;
        let CommandKind::Circle {
            center,
            radius_m,
            period_s,
            laps,
            ramp_s,
        } = st.command
        else {
            unreachable!("step() returned a circle step")
        };
        let c = resolve(start(sc, id)?, center, st.relative);
        let window = (st.at_s + ramp_s + 1.0, st.at_s + laps * period_s);
        let k = circle(
            &tel.window(id, window, Some("track")),
            c,
            radius_m,
            period_s,
        );
        Ok((k, radius_m, window))
    }

    pub fn circle(rows: &[&Row], c: [f64; 3], r: f64, period_s: f64) -> CircleCheck {
        let radial: Vec<f64> = rows
            .iter()
            .map(|q| (q.p[0] - c[0]).hypot(q.p[1] - c[1]) - r)
            .collect();
        let height: Vec<f64> = rows.iter().map(|q| q.p[2] - c[2]).collect();
        let mut swept = 0.0;
        for w in rows.windows(2) {
            let a0 = (w[0].p[1] - c[1]).atan2(w[0].p[0] - c[0]);
            let a1 = (w[1].p[1] - c[1]).atan2(w[1].p[0] - c[0]);
            // unwrap to (−π, π]
            let mut d = a1 - a0;
            while d > std::f64::consts::PI {
                d -= TAU;
            }
            while d <= -std::f64::consts::PI {
                d += TAU;
            }
            swept += d;
        }
        let span = match (rows.first(), rows.last()) {
            (Some(a), Some(b)) => b.t - a.t,
            _ => 0.0,
        };
        CircleCheck {
            n: rows.len(),
            radial_rms_m: rms(&radial),
            radial_max_m: radial.iter().map(|x| x.abs()).fold(0.0, f64::max),
            height_rms_m: rms(&height),
            swept_rad: swept,
            commanded_swept_rad: TAU * span / period_s,
        }
    }

    impl CircleCheck {
        /// Radial and height RMS each at most `tol_m`; the angle swept
        /// within `2 tol_m / r` of the commanded one (a position error of
        /// `tol_m` at either end of the window); at least `min_rows` rows.
        pub fn within(&self, tol_m: f64, r: f64, min_rows: usize) -> Result<(), String> {
            if self.n < min_rows {
                return Err(format!("{} rows, need {min_rows}", self.n));
            }
            if !within(self.radial_rms_m, tol_m) {
                return Err(format!("radial RMS {:.4} m > {tol_m} m", self.radial_rms_m));
            }
            if !within(self.height_rms_m, tol_m) {
                return Err(format!("height RMS {:.4} m > {tol_m} m", self.height_rms_m));
            }
            let phase_tol = 2.0 * tol_m / r;
            if !within((self.swept_rad - self.commanded_swept_rad).abs(), phase_tol) {
                return Err(format!(
                    "swept {:.3} rad about the centre, commanded {:.3} rad (± {phase_tol:.3})",
                    self.swept_rad, self.commanded_swept_rad
                ));
            }
            Ok(())
        }
    }

    /// The commanded figure eight as a closed polyline: `c + (a sin θ, b
    /// sin 2θ, 0)` for θ over one period (the Lissajous 1:2 of half widths
    /// `size_m = [a, b]` about the centre, as documented for the action).
    fn eight_curve(c: [f64; 3], size: [f64; 2], samples: usize) -> Vec<[f64; 3]> {
        (0..=samples)
            .map(|k| {
                let th = TAU * k as f64 / samples as f64;
                [
                    c[0] + size[0] * th.sin(),
                    c[1] + size[1] * (2.0 * th).sin(),
                    c[2],
                ]
            })
            .collect()
    }

    /// A figure eight, phase-free: each row's distance to the nearest point
    /// of the commanded curve, and how much of the curve the flight covered
    /// (fraction of `COVERAGE_BINS` equal arcs of θ that hold a row's
    /// nearest point).
    #[derive(Debug, Clone, Copy)]
    pub struct EightCheck {
        pub n: usize,
        pub rms_m: f64,
        pub max_m: f64,
        pub coverage: f64,
    }

    /// Arcs of the curve for [`EightCheck::coverage`].
    pub const COVERAGE_BINS: usize = 24;

    pub fn figure_eight(rows: &[&Row], c: [f64; 3], size: [f64; 2]) -> EightCheck {
        const SAMPLES: usize = 2400;
        let curve = eight_curve(c, size, SAMPLES);
        let mut d = Vec::with_capacity(rows.len());
        let mut bins = [false; COVERAGE_BINS];
        for r in rows {
            let (mut best, mut at) = (f64::INFINITY, 0.0);
            for (k, w) in curve.windows(2).enumerate() {
                let (dk, s) = to_segment(r.p, w[0], w[1]);
                if dk < best {
                    best = dk;
                    at = (k as f64 + s) / SAMPLES as f64;
                }
            }
            d.push(best);
            bins[((at * COVERAGE_BINS as f64) as usize).min(COVERAGE_BINS - 1)] = true;
        }
        EightCheck {
            n: d.len(),
            rms_m: rms(&d),
            max_m: d.iter().cloned().fold(0.0, f64::max),
            coverage: bins.iter().filter(|b| **b).count() as f64 / COVERAGE_BINS as f64,
        }
    }

    impl EightCheck {
        /// RMS distance to the curve at most `tol_m`, the whole curve
        /// covered, at least `min_rows` rows.
        pub fn within(&self, tol_m: f64, min_rows: usize) -> Result<(), String> {
            if self.n < min_rows {
                return Err(format!("{} rows, need {min_rows}", self.n));
            }
            if !within(self.rms_m, tol_m) {
                return Err(format!(
                    "RMS distance to the commanded figure eight {:.4} m > {tol_m} m",
                    self.rms_m
                ));
            }
            if self.coverage < 1.0 {
                return Err(format!(
                    "only {:.0} % of the commanded figure eight flown",
                    self.coverage * 100.0
                ));
            }
            Ok(())
        }
    }

    /// Closest approach of the flown path to `p` among rows with `t >=
    /// after`: distance (to the polyline joining consecutive rows, so that
    /// the telemetry's sampling does not count as error) and its time.
    pub fn closest_approach(rows: &[&Row], p: [f64; 3], after: f64) -> Option<(f64, f64)> {
        let rows: Vec<&&Row> = rows.iter().filter(|r| r.t >= after).collect();
        if rows.len() == 1 {
            return Some((dist(rows[0].p, p), rows[0].t));
        }
        rows.windows(2)
            .map(|w| {
                let (d, s) = to_segment(p, w[0].p, w[1].p);
                (d, w[0].t + s * (w[1].t - w[0].t))
            })
            .min_by(|a, b| a.0.total_cmp(&b.0))
    }

    /// Waypoints passed in order: for each, the closest approach after the
    /// previous one was passed (distance m, time s).
    pub fn waypoints(rows: &[&Row], wps: &[[f64; 3]], after: f64) -> Vec<Option<(f64, f64)>> {
        let mut t = after;
        wps.iter()
            .map(|w| {
                let c = closest_approach(rows, *w, t);
                if let Some((_, tc)) = c {
                    t = tc;
                }
                c
            })
            .collect()
    }

    /// Every waypoint passed within `tol_m`, in order.
    pub fn waypoints_within(passes: &[Option<(f64, f64)>], tol_m: f64) -> Result<(), String> {
        for (k, p) in passes.iter().enumerate() {
            match p {
                None => return Err(format!("waypoint {k}: no rows left to pass it")),
                Some((d, t)) if !within(*d, tol_m) => {
                    return Err(format!(
                        "waypoint {k}: closest approach {d:.4} m at {t:.2} s > {tol_m} m"
                    ))
                }
                _ => {}
            }
        }
        Ok(())
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        /// Synthetic telemetry at 50 Hz along `f(t)`.
        fn track(t0: f64, t1: f64, f: impl Fn(f64) -> [f64; 3]) -> Vec<Row> {
            let n = ((t1 - t0) * 50.0).round() as usize;
            (0..=n)
                .map(|k| {
                    let t = t0 + k as f64 / 50.0;
                    Row::synthetic(t, 0, "track", f(t))
                })
                .collect()
        }

        fn refs(v: &[Row]) -> Vec<&Row> {
            v.iter().collect()
        }

        /// A circle flown at centre `c`, radius `r`, angular speed 2π/T.
        fn flown_circle(c: [f64; 3], r: f64, period: f64) -> Vec<Row> {
            track(7.0, 13.0, |t| {
                let a = TAU * t / period;
                [c[0] + r * a.cos(), c[1] + r * a.sin(), c[2]]
            })
        }

        const C: [f64; 3] = [0.0, 0.0, 1.0];

        #[test]
        fn circle_check_passes_the_commanded_circle_and_fails_wrong_ones() {
            let ok = flown_circle(C, 1.0, 4.0);
            let c = circle(&refs(&ok), C, 1.0, 4.0);
            assert!(c.radial_rms_m < 1e-12 && c.height_rms_m < 1e-12, "{c:?}");
            assert!(
                (c.swept_rad - 3.0 * std::f64::consts::PI).abs() < 1e-9,
                "{c:?}"
            );
            c.within(0.01, 1.0, 200).unwrap();
            // wrong radius: 1.02 m instead of 1 m
            let wrong_r = flown_circle(C, 1.02, 4.0);
            let e = circle(&refs(&wrong_r), C, 1.0, 4.0).within(0.01, 1.0, 200);
            assert!(e.as_ref().is_err_and(|m| m.contains("radial")), "{e:?}");
            // wrong centre: 3 cm off in x (radial RMS ≈ 3 cm / √2)
            let wrong_c = flown_circle([0.03, 0.0, 1.0], 1.0, 4.0);
            let c2 = circle(&refs(&wrong_c), C, 1.0, 4.0);
            assert!(
                (c2.radial_rms_m - 0.03 / 2f64.sqrt()).abs() < 1e-3,
                "{c2:?}"
            );
            assert!(c2.within(0.01, 1.0, 200).is_err());
            // wrong height: 2 cm low
            let low = flown_circle([0.0, 0.0, 0.98], 1.0, 4.0);
            let e = circle(&refs(&low), C, 1.0, 4.0).within(0.01, 1.0, 200);
            assert!(e.as_ref().is_err_and(|m| m.contains("height")), "{e:?}");
            // right circle, wrong speed (period 4.4 s instead of 4 s)
            let slow = flown_circle(C, 1.0, 4.4);
            let e = circle(&refs(&slow), C, 1.0, 4.0).within(0.01, 1.0, 200);
            assert!(e.as_ref().is_err_and(|m| m.contains("swept")), "{e:?}");
            // hovering at the circle's start point: no radial error, but no circle
            let parked = track(7.0, 13.0, |_| [1.0, 0.0, 1.0]);
            let e = circle(&refs(&parked), C, 1.0, 4.0).within(0.01, 1.0, 200);
            assert!(e.as_ref().is_err_and(|m| m.contains("swept")), "{e:?}");
            // too few rows
            assert!(circle(&refs(&ok[..10]), C, 1.0, 4.0)
                .within(0.01, 1.0, 200)
                .is_err());
        }

        fn flown_eight(c: [f64; 3], size: [f64; 2], phase0: f64) -> Vec<Row> {
            track(4.0, 10.0, |t| {
                let th = TAU * (t - 4.0) / 6.0 + phase0;
                [
                    c[0] + size[0] * th.sin(),
                    c[1] + size[1] * (2.0 * th).sin(),
                    c[2],
                ]
            })
        }

        #[test]
        fn figure_eight_check_is_phase_free_and_fails_wrong_shapes() {
            let size = [0.45, 0.25];
            // any phase of the right curve passes
            for phase0 in [0.0, 1.0, 2.5] {
                let ok = flown_eight(C, size, phase0);
                let e = figure_eight(&refs(&ok), C, size);
                assert!(e.rms_m < 1e-5 && e.coverage == 1.0, "{e:?}");
                e.within(0.02, 200).unwrap();
            }
            // wrong size: 10 % larger
            let big = flown_eight(C, [0.495, 0.275], 0.0);
            assert!(figure_eight(&refs(&big), C, size)
                .within(0.01, 200)
                .is_err());
            // x and y swapped (the eight lies the other way)
            let swapped = flown_eight(C, [0.25, 0.45], 0.0);
            assert!(figure_eight(&refs(&swapped), C, size)
                .within(0.02, 200)
                .is_err());
            // wrong centre: 5 cm off
            let off = flown_eight([0.05, 0.0, 1.0], size, 0.0);
            assert!(figure_eight(&refs(&off), C, size)
                .within(0.02, 200)
                .is_err());
            // a circle through the centre is not a figure eight
            let circ = track(4.0, 10.0, |t| {
                let a = TAU * (t - 4.0) / 6.0;
                [0.2 * a.cos() - 0.2, 0.2 * a.sin(), 1.0]
            });
            assert!(figure_eight(&refs(&circ), C, size)
                .within(0.02, 200)
                .is_err());
            // hovering at the centre lies on the curve but covers none of it
            let parked = track(4.0, 10.0, |_| C);
            let e = figure_eight(&refs(&parked), C, size);
            assert!(e.rms_m < 1e-9, "{e:?}");
            let msg = e.within(0.02, 200).unwrap_err();
            assert!(msg.contains("flown"), "{msg}");
        }

        #[test]
        fn point_check_fails_the_wrong_point() {
            let at = track(5.0, 10.0, |_| [0.0, 0.0, 1.0]);
            point(&refs(&at), [0.0, 0.0, 1.0])
                .within(0.005, 100)
                .unwrap();
            let high = track(5.0, 10.0, |_| [0.0, 0.0, 1.01]);
            let p = point(&refs(&high), [0.0, 0.0, 1.0]);
            assert!((p.rms_m - 0.01).abs() < 1e-12, "{p:?}");
            assert!(p.within(0.005, 100).is_err());
        }

        #[test]
        fn waypoint_check_fails_a_skipped_or_misordered_waypoint() {
            let wps = [[1.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 0.0, 1.0]];
            // straight lines through the waypoints at 1 m/s, sampled at 50 Hz
            let legs = |pts: &[[f64; 3]]| -> Vec<Row> {
                let mut v = Vec::new();
                let mut t = 0.0;
                let mut prev = [0.0, 0.0, 1.0];
                for q in pts {
                    let len = dist(prev, *q);
                    let n = (len * 50.0).ceil() as usize;
                    for k in 0..n {
                        let s = k as f64 / n as f64;
                        let p = [0, 1, 2].map(|i| prev[i] + s * (q[i] - prev[i]));
                        v.push(Row::synthetic(t, 0, "track", p));
                        t += len / n as f64;
                    }
                    prev = *q;
                }
                v.push(Row::synthetic(t, 0, "track", prev));
                v
            };
            let ok = legs(&wps);
            let passes = waypoints(&refs(&ok), &wps, 0.0);
            waypoints_within(&passes, 0.01).unwrap();
            // cutting the corner at the second waypoint by 10 cm
            let cut = legs(&[wps[0], [0.95, 0.9, 1.0], wps[2]]);
            let e = waypoints_within(&waypoints(&refs(&cut), &wps, 0.0), 0.01);
            assert!(e.as_ref().is_err_and(|m| m.contains("waypoint 1")), "{e:?}");
            // the second and first visited the other way round
            let swapped = legs(&[wps[1], wps[0], wps[2]]);
            let e = waypoints_within(&waypoints(&refs(&swapped), &wps, 0.0), 0.01);
            assert!(e.is_err(), "{e:?}");
        }

        #[test]
        fn rest_points_follow_takeoff_go_to_and_waypoints_of_the_file() {
            let sc = Scenario::from_toml(
                r#"
name = "t"
duration_s = 10.0
[[vehicles]]
id = 0
vehicle = "crazyflie"
p = [1.0, 2.0, 0.0]
[[mission]]
at_s = 0.5
action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
[[mission]]
at_s = 3.0
action = { type = "go_to", p = [0.5, 0.0, 0.2], duration_s = 1.0, relative = true }
[[mission]]
at_s = 5.0
action = { type = "circle", center_m = [0.0, 0.0, 1.0], radius_m = 1.0, period_s = 4.0, laps = 1.0 }
"#,
                Path::new("t.toml"),
            )
            .unwrap();
            assert_eq!(rest_point(&sc, 0, 0.1).unwrap(), Some([1.0, 2.0, 0.0]));
            assert_eq!(rest_point(&sc, 0, 2.9).unwrap(), Some([1.0, 2.0, 1.0]));
            assert_eq!(rest_point(&sc, 0, 4.9).unwrap(), Some([1.5, 2.0, 0.2]));
            assert_eq!(rest_point(&sc, 0, 6.0).unwrap(), None);
            assert!(rest_point(&sc, 7, 1.0).is_err());
        }
    }
}
