//! `swarm plan`: a minimum-snap trajectory through waypoints (the planner of
//! `swarm_multirotor::planning`), printed as JSON on stdout and optionally
//! plotted (position, velocity and thrust vs time) into a PNG.
//!
//! Waypoints come from a file or from `--waypoints "x,y,z[,yaw];…"`:
//! * JSON: a list of waypoints (`[x, y, z]`, `[x, y, z, yaw]` or
//!   `{"p_m": [x, y, z], "yaw_rad": ψ}`), or a whole planning request
//!   (`swarm_multirotor::planning::PlanRequest`, the same fields as TOML);
//! * TOML: a planning request, the waypoints as `[[waypoints]]` tables.
//!
//! Command-line options override the file's fields.

use anyhow::{anyhow, bail, Context, Result};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use swarm_core::vehicle::{default_vehicle_dir, MultirotorParams, VehicleSpec};
use swarm_multirotor::planning::{
    plan, rotor_check, sample_trajectory, Cost, LimitMode, PlanRequest, RefineReport, RotorCheck,
    SolverStats, ThrustLimit, TrajectorySample, Waypoint,
};
use swarm_proto::trajectory::Trajectory;

/// Speed bound used when neither the file nor the command line gives one, m/s.
pub const DEFAULT_V_MAX_M_S: f64 = 1.0;
/// Acceleration bound used when neither the file nor the command line gives one, m/s².
pub const DEFAULT_A_MAX_M_S2: f64 = 2.0;

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum ThrustPlot {
    /// Collective thrust `m‖a + g e₃‖` with the limit `4 k_η Ω_max²`.
    Collective,
    /// Each rotor's feed-forward thrust `A⁻¹[f, M]` with `k_η Ω_max²`.
    Rotors,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitModeArg {
    /// Velocity, acceleration and thrust bounds as QP constraints at sample points.
    Constraints,
    /// Bounds met only by stretching the segment times (closed-form solve).
    TimeScaling,
}

#[derive(clap::Args, Debug, Clone)]
pub struct PlanArgs {
    /// Waypoint file: JSON (a list of waypoints or a planning request) or
    /// TOML (a planning request with `[[waypoints]]`).
    pub file: Option<PathBuf>,
    /// Waypoints inline, `x,y,z[,yaw];x,y,z[,yaw];…` (m, rad); replaces the file's.
    #[arg(long, allow_hyphen_values = true)]
    pub waypoints: Option<String>,
    /// Vehicle file name in sim-plant/vehicles/ (without .toml) or a path.
    #[arg(long, default_value = "crazyflie")]
    pub vehicle: String,
    /// Speed bound, m/s (default 1 if the file gives none).
    #[arg(long = "v-max")]
    pub v_max_m_s: Option<f64>,
    /// Acceleration bound, m/s² (default 2 if the file gives none).
    #[arg(long = "a-max")]
    pub a_max_m_s2: Option<f64>,
    /// Impose the collective-thrust bound `m‖a + g e₃‖ ≤ F · 4 k_η Ω_max²`
    /// derived through flatness, with the fraction F (default 1).
    #[arg(long = "thrust-limit", value_name = "F", num_args = 0..=1, default_missing_value = "1.0")]
    pub thrust_fraction: Option<f64>,
    /// Corridor: largest distance from the straight line between consecutive waypoints, m.
    #[arg(long = "corridor")]
    pub corridor_half_width_m: Option<f64>,
    /// Refine the segment times (minimise snap cost + time penalty).
    #[arg(long, overrides_with = "no_refine")]
    pub refine: bool,
    /// Do not refine the segment times (overrides the file).
    #[arg(long, overrides_with = "refine")]
    pub no_refine: bool,
    /// How the dynamic bounds are enforced.
    #[arg(long, value_enum)]
    pub limit_mode: Option<LimitModeArg>,
    /// Sample step of the reported peaks and of the plot, s.
    #[arg(long = "dt", default_value_t = 0.005)]
    pub dt_s: f64,
    /// Plot position, velocity and thrust vs time into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Thrust panel of the plot.
    #[arg(long, value_enum, default_value = "collective")]
    pub thrust_plot: ThrustPlot,
    /// Indent the JSON.
    #[arg(long)]
    pub pretty: bool,
}

/// Peaks of the sampled plan.
#[derive(Debug, Clone, Serialize)]
pub struct Peaks {
    pub max_speed_m_s: f64,
    pub max_acceleration_m_s2: f64,
    pub max_thrust_n: f64,
    pub max_rotor_thrust_n: f64,
    pub min_rotor_thrust_n: f64,
    pub max_rotor_speed_rad_s: f64,
}

/// The bounds the plan was asked to respect and the vehicle's own.
#[derive(Debug, Clone, Serialize)]
pub struct Limits {
    pub v_max_m_s: Option<f64>,
    pub a_max_m_s2: Option<f64>,
    /// The requested collective-thrust bound, N.
    pub thrust_bound_n: Option<f64>,
    pub corridor_half_width_m: Option<f64>,
    /// The vehicle's `4 k_η Ω_max²`, N.
    pub vehicle_max_thrust_n: f64,
    /// The vehicle's `k_η Ω_max²`, N, and `Ω_max`, rad/s.
    pub rotor_thrust_limit_n: f64,
    pub rotor_speed_max_rad_s: f64,
}

/// What `swarm plan` prints.
#[derive(Debug, Clone, Serialize)]
pub struct PlanOutput {
    pub vehicle: String,
    pub waypoints: Vec<Waypoint>,
    pub trajectory: Trajectory,
    pub cost: Cost,
    pub segment_times_s: Vec<f64>,
    pub duration_s: f64,
    pub limits: Limits,
    pub peaks: Peaks,
    /// The plan's feed-forward rotor thrusts stay within the vehicle's rotor limits.
    pub rotor_limits_ok: bool,
    pub refinement: Option<RefineReport>,
    pub stats: SolverStats,
}

/// A waypoint of a JSON list.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
enum ListedWaypoint {
    Xyz([f64; 3]),
    XyzYaw([f64; 4]),
    Full(Waypoint),
}

impl From<ListedWaypoint> for Waypoint {
    fn from(w: ListedWaypoint) -> Self {
        match w {
            ListedWaypoint::Xyz(p) => Waypoint::new(p),
            ListedWaypoint::XyzYaw([x, y, z, yaw]) => Waypoint {
                yaw_rad: Some(yaw),
                ..Waypoint::new([x, y, z])
            },
            ListedWaypoint::Full(w) => w,
        }
    }
}

/// Parse `x,y,z[,yaw];…`.
pub fn parse_waypoints(text: &str) -> Result<Vec<Waypoint>> {
    let mut out = Vec::new();
    for (i, item) in text.split(';').map(str::trim).enumerate() {
        if item.is_empty() {
            continue;
        }
        let nums: Vec<f64> = item
            .split(',')
            .map(|s| {
                s.trim()
                    .parse::<f64>()
                    .map_err(|e| anyhow!("--waypoints item {i} ('{item}'): '{}': {e}", s.trim()))
            })
            .collect::<Result<_>>()?;
        let w = match nums.as_slice() {
            [x, y, z] => Waypoint::new([*x, *y, *z]),
            [x, y, z, yaw] => Waypoint {
                yaw_rad: Some(*yaw),
                ..Waypoint::new([*x, *y, *z])
            },
            _ => bail!(
                "--waypoints item {i} ('{item}'): expected x,y,z or x,y,z,yaw, got {} numbers",
                nums.len()
            ),
        };
        out.push(w);
    }
    Ok(out)
}

/// Read a waypoint file into a request.
pub fn read_request(path: &Path) -> Result<PlanRequest> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read waypoint file {}", path.display()))?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .unwrap_or("")
        .to_ascii_lowercase();
    let json = |text: &str| -> Result<PlanRequest> {
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| anyhow!("JSON: {e}"))?;
        if v.is_array() {
            let list: Vec<ListedWaypoint> = serde_json::from_value(v).map_err(|e| {
                anyhow!(
                    "JSON list: {e} (each waypoint is [x, y, z], [x, y, z, yaw] or {{\"p_m\": [x, y, z], \"yaw_rad\": yaw}})"
                )
            })?;
            Ok(PlanRequest {
                waypoints: list.into_iter().map(Waypoint::from).collect(),
                ..PlanRequest::default()
            })
        } else {
            Ok(PlanRequest::from_json_str(text)?)
        }
    };
    let req = match ext.as_str() {
        "json" => json(&text),
        "toml" => PlanRequest::from_toml_str(&text).map_err(anyhow::Error::from),
        _ => json(&text).or_else(|je| {
            PlanRequest::from_toml_str(&text)
                .map_err(|te| anyhow!("neither JSON ({je}) nor TOML ({te})"))
        }),
    };
    req.with_context(|| format!("waypoint file {}", path.display()))
}

fn load_vehicle(name: &str) -> Result<MultirotorParams> {
    match VehicleSpec::resolve(name, &default_vehicle_dir())
        .with_context(|| format!("vehicle '{name}'"))?
    {
        VehicleSpec::Multirotor(m) => Ok(m),
        other => bail!("vehicle '{}' is not a multirotor", other.name()),
    }
}

/// Build the request from the file and the options.
pub fn build_request(args: &PlanArgs, params: &MultirotorParams) -> Result<PlanRequest> {
    let mut req = match &args.file {
        Some(p) => read_request(p)?,
        None => PlanRequest::default(),
    };
    if let Some(w) = &args.waypoints {
        req.waypoints = parse_waypoints(w)?;
    }
    if req.waypoints.is_empty() {
        bail!("no waypoints: give a waypoint file or --waypoints \"x,y,z;x,y,z;…\"");
    }
    if args.v_max_m_s.is_some() {
        req.v_max_m_s = args.v_max_m_s;
    }
    if args.a_max_m_s2.is_some() {
        req.a_max_m_s2 = args.a_max_m_s2;
    }
    if req.segment_times_s.is_none() {
        req.v_max_m_s = req.v_max_m_s.or(Some(DEFAULT_V_MAX_M_S));
        req.a_max_m_s2 = req.a_max_m_s2.or(Some(DEFAULT_A_MAX_M_S2));
    }
    if let Some(f) = args.thrust_fraction {
        if !(f.is_finite() && f > 0.0 && f <= 1.0) {
            bail!("--thrust-limit must be a fraction in (0, 1], got {f}");
        }
        let full = ThrustLimit::from_vehicle(params);
        req.thrust = Some(ThrustLimit {
            max_thrust_n: f * full.max_thrust_n,
            ..full
        });
    }
    if args.corridor_half_width_m.is_some() {
        req.corridor_half_width_m = args.corridor_half_width_m;
    }
    if args.refine {
        req.refine_times = true;
    }
    if args.no_refine {
        req.refine_times = false;
    }
    match args.limit_mode {
        Some(LimitModeArg::Constraints) => req.limit_mode = LimitMode::Constraints,
        Some(LimitModeArg::TimeScaling) => req.limit_mode = LimitMode::TimeScaling,
        None => {}
    }
    Ok(req)
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Plan and sample; the error names the violated constraint.
pub fn run(args: &PlanArgs) -> Result<(PlanOutput, Vec<TrajectorySample>)> {
    if !(args.dt_s.is_finite() && args.dt_s > 0.0) {
        bail!("--dt must be > 0 s, got {}", args.dt_s);
    }
    let params = load_vehicle(&args.vehicle)?;
    let req = build_request(args, &params)?;
    let result = plan(&req)?;
    let traj = result.trajectory;
    let samples = sample_trajectory(&traj, params.mass_kg, args.dt_s)?;
    let check: RotorCheck = rotor_check(&traj, &params, args.dt_s)?;
    let peaks = Peaks {
        max_speed_m_s: samples.iter().map(|s| norm(s.v_m_s)).fold(0.0, f64::max),
        max_acceleration_m_s2: samples.iter().map(|s| norm(s.a_m_s2)).fold(0.0, f64::max),
        max_thrust_n: samples.iter().map(|s| s.thrust_n).fold(0.0, f64::max),
        max_rotor_thrust_n: check.max_rotor_thrust_n,
        min_rotor_thrust_n: check.min_rotor_thrust_n,
        max_rotor_speed_rad_s: check.max_rotor_speed_rad_s,
    };
    let out = PlanOutput {
        vehicle: params.name.clone(),
        waypoints: req.waypoints.clone(),
        duration_s: traj.duration(),
        trajectory: traj,
        cost: result.cost,
        segment_times_s: result.segment_times_s,
        limits: Limits {
            v_max_m_s: req.v_max_m_s,
            a_max_m_s2: req.a_max_m_s2,
            thrust_bound_n: req.thrust.map(|t| t.max_thrust_n),
            corridor_half_width_m: req.corridor_half_width_m,
            vehicle_max_thrust_n: check.thrust_limit_n,
            rotor_thrust_limit_n: check.rotor_thrust_limit_n,
            rotor_speed_max_rad_s: check.rotor_speed_max_rad_s,
        },
        peaks,
        rotor_limits_ok: check.within_limits(),
        refinement: result.refinement,
        stats: result.stats,
    };
    if let Some(png) = &args.png {
        plot(&out, &samples, &params, args.thrust_plot, png)?;
    }
    Ok((out, samples))
}

/// `swarm plan`: print the JSON; warn on stderr if a rotor limit is exceeded.
pub fn main(args: &PlanArgs) -> Result<()> {
    let (out, _) = run(args)?;
    if !out.rotor_limits_ok {
        eprintln!(
            "warning: the plan exceeds the {} rotor limits: rotor thrust in [{:.4}, {:.4}] N, \
             allowed [{:.4}, {:.4}] N (lower --v-max / --a-max or use --thrust-limit F < 1)",
            out.vehicle,
            out.peaks.min_rotor_thrust_n,
            out.peaks.max_rotor_thrust_n,
            0.0,
            out.limits.rotor_thrust_limit_n
        );
    }
    let text = if args.pretty {
        serde_json::to_string_pretty(&out)?
    } else {
        serde_json::to_string(&out)?
    };
    println!("{text}");
    Ok(())
}

fn pe(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow!("plot: {e}")
}

/// One line of a panel: its legend, colour and `(t, value)` points.
type Series = Vec<(String, RGBColor, Vec<(f64, f64)>)>;

/// The time axis shared by the panels, and whether text can be drawn.
struct Panels {
    labels: bool,
    t0: f64,
    t1: f64,
}

/// Three panels against time: position, velocity (with `v_max`), thrust
/// (collective with its limit, or per rotor with `k_η Ω_max²`).
fn plot(
    out: &PlanOutput,
    samples: &[TrajectorySample],
    params: &MultirotorParams,
    thrust_plot: ThrustPlot,
    png: &Path,
) -> Result<()> {
    let labels = crate::plot::font_available();
    let root = BitMapBackend::new(png, (1200, 1100)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let root = if labels {
        root.titled(
            &format!(
                "min-snap plan, {}: {} waypoints, {:.2} s, snap cost {:.3e}",
                out.vehicle,
                out.waypoints.len(),
                out.duration_s,
                out.cost.snap
            ),
            ("sans-serif", 22),
        )
        .map_err(pe)?
    } else {
        root
    };
    let panels = root.split_evenly((3, 1));
    let t0 = samples.first().map(|s| s.t_s).unwrap_or(0.0);
    let t1 = samples.last().map(|s| s.t_s).unwrap_or(1.0).max(t0 + 1e-6);
    let axes = Panels { labels, t0, t1 };

    axes.draw(
        &panels[0],
        "position [m]",
        per_axis(samples, |s| s.p_m),
        None,
    )?;
    let mut vel = per_axis(samples, |s| s.v_m_s);
    vel.push((
        "|v|".into(),
        BLACK,
        samples.iter().map(|s| (s.t_s, norm(s.v_m_s))).collect(),
    ));
    axes.draw(
        &panels[1],
        "velocity [m/s]",
        vel,
        out.limits.v_max_m_s.map(|v| ("v_max".to_string(), v)),
    )?;
    match thrust_plot {
        ThrustPlot::Collective => {
            let limit = out
                .limits
                .thrust_bound_n
                .unwrap_or(out.limits.vehicle_max_thrust_n);
            axes.draw(
                &panels[2],
                "collective thrust m|a + g e3| [N]",
                vec![(
                    "thrust".into(),
                    MAGENTA,
                    samples.iter().map(|s| (s.t_s, s.thrust_n)).collect(),
                )],
                Some(("thrust limit".into(), limit)),
            )?;
        }
        ThrustPlot::Rotors => {
            axes.draw(
                &panels[2],
                "rotor thrust A^-1 [f, M] [N]",
                rotor_series(&out.trajectory, samples, params)?,
                Some(("k_eta Ω_max²".into(), out.limits.rotor_thrust_limit_n)),
            )?;
        }
    }
    root.present()
        .map_err(|e| anyhow!("writing {}: {e}", png.display()))?;
    Ok(())
}

/// The x, y and z components of `f` against time.
fn per_axis(samples: &[TrajectorySample], f: fn(&TrajectorySample) -> [f64; 3]) -> Series {
    let axis_colors = [RED, RGBColor(0, 150, 0), BLUE];
    let names = ["x", "y", "z"];
    (0..3)
        .map(|k| {
            (
                names[k].to_string(),
                axis_colors[k],
                samples.iter().map(|s| (s.t_s, f(s)[k])).collect(),
            )
        })
        .collect()
}

/// Each rotor's feed-forward thrust along the trajectory.
fn rotor_series(
    traj: &Trajectory,
    samples: &[TrajectorySample],
    params: &MultirotorParams,
) -> Result<Series> {
    let mut rotors: Vec<Vec<(f64, f64)>> = vec![Vec::new(); 4];
    for s in samples {
        let f = swarm_multirotor::planning::fly::rotor_thrusts(&traj.eval(s.t_s), params)
            .map_err(|e| anyhow!("rotor thrusts at t = {:.3} s: {e}", s.t_s))?;
        for (k, r) in rotors.iter_mut().enumerate() {
            r.push((s.t_s, f[k]));
        }
    }
    let colors = [RED, RGBColor(0, 150, 0), BLUE, MAGENTA];
    Ok(rotors
        .into_iter()
        .enumerate()
        .map(|(k, pts)| (format!("rotor {k}"), colors[k], pts))
        .collect())
}

/// The value range of a panel: its series and its limit line.
fn value_range(series: &Series, limit: &Option<(String, f64)>) -> (f64, f64) {
    let vals = series
        .iter()
        .flat_map(|s| s.2.iter().map(|p| p.1))
        .chain(limit.iter().map(|l| l.1));
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        (lo, hi) = (-1.0, 1.0);
    }
    (lo, hi)
}

impl Panels {
    /// One panel: the series, and the limit as a dashed line.
    fn draw(
        &self,
        panel: &DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>,
        caption: &str,
        series: Series,
        limit: Option<(String, f64)>,
    ) -> Result<()> {
        let (labels, t0, t1) = (self.labels, self.t0, self.t1);
        let (lo, hi) = value_range(&series, &limit);
        let pad = ((hi - lo) * 0.08).max(1e-3);
        let mut b = ChartBuilder::on(panel);
        b.margin(12);
        if labels {
            b.caption(caption, ("sans-serif", 18))
                .x_label_area_size(30)
                .y_label_area_size(60);
        }
        let mut chart = b
            .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
            .map_err(pe)?;
        if labels {
            chart.configure_mesh().x_desc("t [s]").draw().map_err(pe)?;
        }
        for (name, color, pts) in series {
            let s = chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(pe)?;
            if labels {
                s.label(name).legend(move |(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2))
                });
            }
        }
        if let Some((name, v)) = limit {
            let s = chart
                .draw_series(DashedLineSeries::new(
                    [(t0, v), (t1, v)],
                    8,
                    5,
                    BLACK.stroke_width(2),
                ))
                .map_err(pe)?;
            if labels {
                s.label(name).legend(|(x, y)| {
                    PathElement::new([(x, y), (x + 18, y)], BLACK.stroke_width(2))
                });
            }
        }
        if labels {
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(pe)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inline_waypoints_parse_with_optional_yaw() {
        let w = parse_waypoints("0,0,1; 1,0,1,1.57;2, -1, 1.5").unwrap();
        assert_eq!(w.len(), 3);
        assert_eq!(w[1].p_m, [1.0, 0.0, 1.0]);
        assert_eq!(w[1].yaw_rad, Some(1.57));
        assert_eq!(w[2].p_m, [2.0, -1.0, 1.5]);
        assert!(w[0].yaw_rad.is_none());
        let e = parse_waypoints("0,0,1;1,0").unwrap_err().to_string();
        assert!(e.contains("item 1") && e.contains("2 numbers"), "{e}");
        let e = parse_waypoints("0,0,x").unwrap_err().to_string();
        assert!(e.contains("'x'"), "{e}");
    }
}
