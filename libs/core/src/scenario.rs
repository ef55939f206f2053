//! Scenario files (TOML): the vehicles, sensors, world and mission of a run.
//! Read by the launcher, the plant and every agent (each agent picks its own
//! entry by id). Every numeric key carries its unit. Errors name the file and
//! the line (from the TOML parser) or the offending entry.
//!
//! ```toml
//! name = "circle"
//! duration_s = 12.0
//! [sim]
//! control_hz = 200.0
//! [sensors.mocap]
//! rate_hz = 100.0
//! [[vehicles]]
//! id = 0
//! vehicle = "crazyflie"
//! p = [0.0, 0.0, 0.0]
//! [[mission]]
//! at_s = 0.5
//! action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
//! ```
//!
//! The full reference is `docs/SCENARIOS.md`.

use crate::command_rules;
use crate::vehicle::MultirotorParams;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use swarm_proto::operator::CommandKind;

pub use crate::mission::{AgentAction, AgentSelector, LauncherStep, MissionAction, MissionStep};

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("scenario {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("scenario {path}: {message}")]
    Invalid { path: PathBuf, message: String },
}

fn default_true() -> bool {
    true
}

/// Simulation settings.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// Physics integration rate (fixed-step RK4), Hz.
    pub physics_hz: f64,
    /// Control (lockstep tick) rate, Hz. Must divide `physics_hz`.
    pub control_hz: f64,
    /// Rotor drag and induced inflow on/off.
    pub aero: bool,
    /// First-order motor lag on/off.
    pub motor_lag: bool,
    /// Seed of every random generator of the run (each component derives its own stream).
    pub seed: u64,
    /// In lockstep, how long the plant waits for an agent's command, wall ms.
    pub tick_timeout_ms: u64,
    /// Vertical speed above which touching the ground counts as a crash, m/s.
    pub crash_speed_m_s: f64,
    /// Count every touchdown of an airborne vehicle (not only crashes) as
    /// a collision in the run summary (e.g. a recovery that must not touch
    /// the ground).
    pub ground_contact_is_collision: bool,
    /// The flight volume (`[sim.geofence]`): every commanded position and
    /// incident must lie inside it. Absent: [`Scenario::geofence`] derives
    /// one from the vehicles' starts and the world's boxes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub geofence: Option<Geofence>,
    /// Bounds on every command an agent accepts (`[sim.limits]`).
    pub limits: CommandLimitsConfig,
    /// The air the multirotors fly in (`[sim.wind]`); absent: still air.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wind: Option<WindConfig>,
}

/// Turbulence of [`WindConfig`].
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum Turbulence {
    /// The mean wind only.
    #[default]
    None,
    /// Dryden turbulence (MIL-F-8785C forms) of intensity `sigma_m_s`.
    Dryden,
}

/// A step change of the wind (`[[sim.wind.gusts]]`): from `at_s` (until
/// `end_s`, if given) the wind is the mean plus `delta_m_s`.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Gust {
    /// Simulation time the gust starts, s.
    pub at_s: f64,
    /// Simulation time it ends, s (absent: it lasts to the end of the run).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub end_s: Option<f64>,
    /// Change of the wind velocity, world frame, m/s.
    pub delta_m_s: [f64; 3],
}

impl Gust {
    /// Whether the gust blows at simulation time `t_s`.
    pub fn blows_at(&self, t_s: f64) -> bool {
        t_s >= self.at_s && self.end_s.is_none_or(|end| t_s < end)
    }
}

/// The wind (`[sim.wind]`): a mean velocity, optional Dryden turbulence and
/// step gusts, the same for every vehicle; each vehicle draws its own
/// turbulence from its own random stream (`seed`, else `sim.seed`). The
/// wind acts through the rotor drag, so it needs `sim.aero = true`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    /// Mean wind velocity, world frame, m/s.
    pub mean_m_s: [f64; 3],
    pub turbulence: Turbulence,
    /// Turbulence intensity (standard deviation of each gust component), m/s.
    pub sigma_m_s: f64,
    /// Seed of the turbulence streams (absent: `sim.seed`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
    /// Step gusts added to the mean.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub gusts: Vec<Gust>,
}

impl WindConfig {
    /// The checks of the loader: finite numbers, `sigma_m_s > 0` with
    /// turbulence and `0` without, gusts with `0 <= at_s < end_s`, and
    /// `aero` (the wind acts only through the rotor drag).
    pub fn validate(&self, aero: bool) -> Result<(), String> {
        if self.mean_m_s.iter().any(|x| !x.is_finite()) {
            return Err(format!(
                "sim.wind.mean_m_s must be finite, got {:?}",
                self.mean_m_s
            ));
        }
        match self.turbulence {
            Turbulence::Dryden if !(self.sigma_m_s.is_finite() && self.sigma_m_s > 0.0) => {
                return Err(format!(
                    "sim.wind: turbulence = \"dryden\" needs sigma_m_s > 0, got {}",
                    self.sigma_m_s
                ))
            }
            Turbulence::None if self.sigma_m_s != 0.0 => {
                return Err(format!(
                    "sim.wind: sigma_m_s = {} has no effect without turbulence = \"dryden\"",
                    self.sigma_m_s
                ))
            }
            _ => {}
        }
        for (i, g) in self.gusts.iter().enumerate() {
            let ok = g.at_s.is_finite()
                && g.at_s >= 0.0
                && g.delta_m_s.iter().all(|x| x.is_finite())
                && g.end_s.is_none_or(|e| e.is_finite() && e > g.at_s);
            if !ok {
                return Err(format!(
                    "sim.wind.gusts[{i}]: need finite delta_m_s and 0 <= at_s < end_s, got {g:?}"
                ));
            }
        }
        if !aero {
            return Err(
                "sim.wind: the wind acts through the rotor drag, which sim.aero = false switches off"
                    .into(),
            );
        }
        Ok(())
    }
}

/// An axis-aligned flight volume, world frame, m.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Geofence {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

impl Geofence {
    /// Whether `p` is inside (boundary included).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|k| p[k] >= self.min_m[k] && p[k] <= self.max_m[k])
    }

    /// The volume grown by `margin_m` on every side.
    pub fn grown(&self, margin_m: f64) -> Self {
        Self {
            min_m: self.min_m.map(|x| x - margin_m),
            max_m: self.max_m.map(|x| x + margin_m),
        }
    }

    /// Length of the diagonal, m.
    pub fn diagonal_m(&self) -> f64 {
        (0..3)
            .map(|k| (self.max_m[k] - self.min_m[k]).powi(2))
            .sum::<f64>()
            .sqrt()
    }
}

/// Horizontal margin of the default flight volume around the vehicles'
/// starts and the world's boxes, m.
pub const DEFAULT_GEOFENCE_MARGIN_M: f64 = 10.0;
/// Height of the default flight volume's ceiling above the highest start
/// or box, m.
pub const DEFAULT_GEOFENCE_CEILING_M: f64 = 10.0;
/// Floor of the default flight volume, m (landings aim a little below the
/// ground).
pub const DEFAULT_GEOFENCE_FLOOR_M: f64 = -1.0;

/// Bounds on operator commands (`[sim.limits]`), beyond the flight volume
/// and the vehicle's thrust.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct CommandLimitsConfig {
    /// Largest speed a command may ask for (mean or peak), m/s.
    pub max_speed_m_s: f64,
    /// Shortest duration of a motion, ramp or period, s.
    pub min_duration_s: f64,
    /// Longest duration of one command's motion, s.
    pub max_duration_s: f64,
    /// Latest `at_t` a command may be queued for, simulation s.
    pub max_start_s: f64,
}

impl Default for CommandLimitsConfig {
    fn default() -> Self {
        Self {
            max_speed_m_s: 10.0,
            min_duration_s: 0.05,
            max_duration_s: 3600.0,
            max_start_s: 1.0e6,
        }
    }
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            physics_hz: 1000.0,
            control_hz: 200.0,
            aero: true,
            motor_lag: true,
            seed: 1,
            tick_timeout_ms: 1000,
            crash_speed_m_s: 1.0,
            ground_contact_is_collision: false,
            geofence: None,
            limits: CommandLimitsConfig::default(),
            wind: None,
        }
    }
}

/// IMU: specific force and angular rate with white noise and bias random walk.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ImuConfig {
    pub rate_hz: f64,
    /// Accelerometer white-noise density, (m/s²)/√Hz.
    pub accel_noise_density: f64,
    /// Gyro white-noise density, (rad/s)/√Hz.
    pub gyro_noise_density: f64,
    /// Accelerometer bias random walk, (m/s³)/√Hz.
    pub accel_bias_random_walk: f64,
    /// Gyro bias random walk, (rad/s²)/√Hz.
    pub gyro_bias_random_walk: f64,
    /// Initial accelerometer bias σ, m/s².
    pub accel_bias_init_m_s2: f64,
    /// Initial gyro bias σ, rad/s.
    pub gyro_bias_init_rad_s: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 200.0,
            accel_noise_density: 2.0e-3,
            gyro_noise_density: 1.7e-4,
            accel_bias_random_walk: 3.0e-3,
            gyro_bias_random_walk: 2.0e-5,
            accel_bias_init_m_s2: 0.02,
            gyro_bias_init_rad_s: 0.002,
        }
    }
}

/// Motion-capture pose.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct MocapConfig {
    #[serde(default = "default_true")]
    pub enabled: bool,
    pub rate_hz: f64,
    /// Position noise σ per axis, m.
    pub pos_noise_m: f64,
    /// Attitude noise σ per axis (rotation vector), rad.
    pub att_noise_rad: f64,
}

impl Default for MocapConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            rate_hz: 100.0,
            pos_noise_m: 0.001,
            att_noise_rad: 0.1f64.to_radians(),
        }
    }
}

/// GPS position and velocity in the local world frame.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GpsConfig {
    pub enabled: bool,
    pub rate_hz: f64,
    pub pos_noise_m: f64,
    pub vel_noise_m_s: f64,
}

impl Default for GpsConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            rate_hz: 10.0,
            pos_noise_m: 0.3,
            vel_noise_m_s: 0.1,
        }
    }
}

/// Barometric altitude.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BaroConfig {
    pub enabled: bool,
    pub rate_hz: f64,
    pub noise_m: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            rate_hz: 50.0,
            noise_m: 0.1,
        }
    }
}

/// Sensor suite of a vehicle.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct SensorsConfig {
    pub imu: ImuConfig,
    pub mocap: MocapConfig,
    pub gps: GpsConfig,
    pub baro: BaroConfig,
}

/// An axis-aligned box in the world (obstacle, building).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct WorldBox {
    pub min_m: [f64; 3],
    pub max_m: [f64; 3],
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, Default)]
#[serde(deny_unknown_fields, default)]
pub struct WorldConfig {
    pub boxes: Vec<WorldBox>,
}

/// A scripted opponent robot on a Eurobot table (report 001 §6.3): it
/// follows the polyline `waypoints_m` at `speed_m_s`, pausing `pause_s[i]`
/// on arriving at waypoint `i`, and never reacts to us. Table coordinates.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct OpponentScript {
    /// Waypoints in table coordinates, m; the opponent starts at the first.
    pub waypoints_m: Vec<[f64; 2]>,
    /// Pause on arrival at each waypoint, s (one per waypoint).
    pub pause_s: Vec<f64>,
    pub speed_m_s: f64,
    /// Radius of the opponent's body (a disc), m.
    #[serde(default = "default_opponent_body_radius")]
    pub body_radius_m: f64,
    /// Radius of the retro-reflective beacon on top of it, m.
    #[serde(default = "default_opponent_beacon_radius")]
    pub beacon_radius_m: f64,
}

fn default_opponent_body_radius() -> f64 {
    0.15
}

fn default_opponent_beacon_radius() -> f64 {
    0.04
}

/// One Eurobot table (3 m × 2 m, the layout of `ArenaLayout::eurobot`) in
/// the world, axis-aligned, its corner `(0, 0)` at `origin_m`. A ground
/// vehicle belongs to the table whose rectangle contains its start `p`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TableConfig {
    /// World position of the table corner `(0, 0)`, m (z = 0).
    #[serde(default)]
    pub origin_m: [f64; 2],
    /// The scripted opponent on this table, if any.
    #[serde(default)]
    pub opponent: Option<OpponentScript>,
    /// Where the robot believes it was put down, table coordinates, m: the
    /// start-up calibration against the base walls corrects it.
    #[serde(default = "default_start_guess")]
    pub start_guess_m: [f64; 2],
    /// Heading the robot believes it was put down with, rad.
    #[serde(default)]
    pub start_guess_yaw_rad: f64,
}

fn default_start_guess() -> [f64; 2] {
    [0.25, 1.70]
}

/// Settings of the differential-drive ground robots (`docs/ground-robot.md`).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GroundConfig {
    pub tables: Vec<TableConfig>,
    /// Match length for the robots' strategy (they must be back in base by
    /// then), s; `None` = the scenario's `duration_s`.
    pub match_duration_s: Option<f64>,
    /// Wheel slip: variance of each wheel's ground displacement per metre
    /// rolled, m²/m.
    pub slip_variance_per_m: f64,
    /// Wheel slip: constant relative scale error of the (left, right) wheel.
    pub slip_scale_error: [f64; 2],
}

impl Default for GroundConfig {
    fn default() -> Self {
        Self {
            tables: Vec::new(),
            match_duration_s: None,
            slip_variance_per_m: 2.0e-5,
            slip_scale_error: [0.002, -0.001],
        }
    }
}

impl GroundConfig {
    /// Size of a Eurobot table, m.
    pub const TABLE_SIZE_M: [f64; 2] = crate::eurobot::SIZE_M;

    /// Index of the table whose rectangle contains the world point `p`.
    pub fn table_of(&self, p: [f64; 3]) -> Option<usize> {
        self.tables.iter().position(|t| {
            let (x, y) = (p[0] - t.origin_m[0], p[1] - t.origin_m[1]);
            (0.0..=Self::TABLE_SIZE_M[0]).contains(&x) && (0.0..=Self::TABLE_SIZE_M[1]).contains(&y)
        })
    }
}

/// Which state estimate the agent flies on.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq, Eq, Default)]
#[serde(rename_all = "snake_case")]
pub enum EstimatorKind {
    /// Ground truth from the plant (controller tests only).
    Truth,
    /// Motion-capture position with an IMU-driven linear velocity filter and
    /// gyro-integrated attitude (the backbone's simple estimator).
    Mocap,
    /// The multi-sensor Unscented Kalman Filter (IMU propagation; motion
    /// capture, GPS and barometer updates as the scenario enables them).
    #[default]
    Ukf,
}

/// The onboard estimator's supervisor bounds and gate (`[estimation]`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct EstimationConfig {
    /// Above this 1-σ position uncertainty (major axis), m, the agent stops
    /// its mission and holds position on its best estimate (mode `hold`).
    pub hold_pos_sigma_m: f64,
    /// Above this 1-σ position uncertainty, m, the agent lands.
    pub land_pos_sigma_m: f64,
    /// χ² gate probability: a measurement whose Mahalanobis distance
    /// squared exceeds the quantile at this probability is rejected.
    pub gate_probability: f64,
}

impl Default for EstimationConfig {
    fn default() -> Self {
        Self {
            hold_pos_sigma_m: 0.25,
            land_pos_sigma_m: 1.0,
            gate_probability: 0.9999,
        }
    }
}

/// The onboard planner's timing (`[planning]`): how long a plan takes to
/// take effect, in simulated time, and how long a lockstep agent may wait
/// for a planner that is slower than that.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PlanningConfig {
    /// Simulated planning latency, s: a plan asked for at `t` (a
    /// `fly_waypoints` or `roll_pass` command) starts at `t + latency_s`
    /// from the reference state at that time, and takes effect at the first
    /// control tick at or after it; until then the robot keeps its current
    /// reference. Fixed, so that lockstep runs stay reproducible.
    pub latency_s: f64,
    /// Longest wall time, s, a lockstep agent waits at the due tick for a
    /// plan its worker has not finished; past it the plan is refused
    /// (counted as missed) and the robot keeps what it was doing. Below the
    /// plant's `sim.tick_timeout_ms`, so that the wait never costs a tick.
    pub lockstep_wait_max_s: f64,
}

impl Default for PlanningConfig {
    fn default() -> Self {
        Self {
            latency_s: 0.2,
            lockstep_wait_max_s: 0.5,
        }
    }
}

impl PlanningConfig {
    /// Bounds: a latency in (0, 10] s and a wait in [0, tick timeout).
    pub fn validate(&self, tick_timeout_ms: u64) -> Result<(), String> {
        if !(self.latency_s.is_finite() && self.latency_s > 0.0 && self.latency_s <= 10.0) {
            return Err(format!(
                "planning.latency_s must be in (0, 10] s, got {}",
                self.latency_s
            ));
        }
        let timeout_s = tick_timeout_ms as f64 / 1000.0;
        if !(self.lockstep_wait_max_s.is_finite()
            && self.lockstep_wait_max_s >= 0.0
            && self.lockstep_wait_max_s < timeout_s)
        {
            return Err(format!(
                "planning.lockstep_wait_max_s must be in [0, sim.tick_timeout_ms = {timeout_s} s), got {}",
                self.lockstep_wait_max_s
            ));
        }
        Ok(())
    }
}

/// One vehicle of the scenario.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleEntry {
    pub id: u32,
    /// Vehicle file name in `sim-plant/vehicles/` (without `.toml`) or a path.
    pub vehicle: String,
    /// Initial position, m.
    #[serde(default)]
    pub p: [f64; 3],
    /// Initial yaw, rad.
    #[serde(default)]
    pub yaw: f64,
    #[serde(default)]
    pub estimator: EstimatorKind,
    /// Initial attitude as a unit quaternion `[w, x, y, z]` (body → world);
    /// overrides `yaw`. At most one of `q_wxyz` and `rpy_rad`.
    #[serde(default)]
    pub q_wxyz: Option<[f64; 4]>,
    /// Initial attitude as roll, pitch, yaw (Z-Y-X), rad; overrides `yaw`.
    #[serde(default)]
    pub rpy_rad: Option<[f64; 3]>,
    /// Initial body angular velocity, body frame, rad/s.
    #[serde(default)]
    pub w_rad_s: [f64; 3],
    /// Whether the launcher starts this agent (and the plant spawns its
    /// vehicle) at the start of the run. `false`: the vehicle joins only
    /// when a `start_agents` step starts its agent.
    #[serde(default = "default_true", skip_serializing_if = "is_true")]
    pub spawn: bool,
    /// How the agent's model differs from the vehicle the plant simulates
    /// (absent: the scenario's `[model_error]`, else none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_error: Option<ModelError>,
}

/// The agent's model of its vehicle is the true vehicle's parameters times
/// these factors (`model_error = { mass = 1.15, k_eta = 0.95, ... }`); the
/// plant always simulates the true vehicle. `k_drag` scales the rotor drag
/// and inflow coefficients `k_d`, `k_z`; `0` is a model without rotor drag
/// (the world of `sim.aero = false`).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ModelError {
    pub mass: f64,
    pub inertia: f64,
    pub k_eta: f64,
    pub k_drag: f64,
    pub motor_tau: f64,
}

impl Default for ModelError {
    fn default() -> Self {
        Self {
            mass: 1.0,
            inertia: 1.0,
            k_eta: 1.0,
            k_drag: 1.0,
            motor_tau: 1.0,
        }
    }
}

impl ModelError {
    /// Every factor finite, `k_drag >= 0`, the others `> 0`.
    pub fn validate(&self) -> Result<(), String> {
        crate::vehicle::check_signs(
            &[
                ("mass", self.mass),
                ("inertia", self.inertia),
                ("k_eta", self.k_eta),
                ("motor_tau", self.motor_tau),
            ],
            &[("k_drag", self.k_drag)],
        )
    }

    /// The model of the true vehicle `truth`.
    pub fn apply(&self, truth: &MultirotorParams) -> MultirotorParams {
        let mut m = truth.clone();
        m.mass_kg *= self.mass;
        m.inertia_kg_m2 = truth.inertia_kg_m2.map(|j| j * self.inertia);
        m.k_eta_n_per_rad_s2 *= self.k_eta;
        m.k_d_kg_per_rad *= self.k_drag;
        m.k_z_kg_per_rad *= self.k_drag;
        m.motor_tau_s *= self.motor_tau;
        m
    }
}

impl VehicleEntry {
    /// A vehicle starting above the ground (`p.z > 0`) starts in the air
    /// with its rotors at hover speed; otherwise it rests on the ground
    /// with its rotors stopped.
    pub fn starts_airborne(&self) -> bool {
        self.p[2] > 0.0
    }

    /// The initial attitude as `[w, x, y, z]`: `q_wxyz` (normalised), else
    /// `rpy_rad`, else level at `yaw`.
    pub fn initial_q_wxyz(&self) -> [f64; 4] {
        let q = match (
            self.q_wxyz.and_then(crate::so3::quat_from_wxyz),
            self.rpy_rad,
        ) {
            (Some(q), _) => q,
            (None, Some([r, p, y])) => crate::so3::from_rpy(r, p, y),
            (None, None) => crate::so3::from_rpy(0.0, 0.0, self.yaw),
        };
        crate::so3::quat_to_wxyz(&q)
    }

    /// True if the initial attitude is not level or the body rates are not zero.
    fn starts_rotated(&self) -> bool {
        let [_, x, y, _] = self.initial_q_wxyz();
        // world z component of the body z axis: 1 − 2(x² + y²)
        1.0 - 2.0 * (x * x + y * y) < 1.0 - 1e-12 || self.w_rad_s.iter().any(|w| *w != 0.0)
    }
}

fn is_true(b: &bool) -> bool {
    *b
}

/// A block of identical vehicles on a grid (expanded into [`VehicleEntry`]s).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct VehicleGroup {
    pub count: u32,
    pub vehicle: String,
    /// First id of the group.
    #[serde(default)]
    pub first_id: u32,
    /// Grid origin, m.
    #[serde(default)]
    pub origin_m: [f64; 3],
    /// Grid spacing, m.
    pub spacing_m: f64,
    /// Vehicles per grid row.
    #[serde(default)]
    pub columns: Option<u32>,
    #[serde(default)]
    pub estimator: EstimatorKind,
}

impl WorldConfig {
    /// The box nearest to `p` (Euclidean distance to the box; 0 inside).
    pub fn nearest_box(&self, p: [f64; 3]) -> Option<&WorldBox> {
        let dist = |b: &WorldBox| {
            (0..3)
                .map(|k| {
                    let d = (b.min_m[k] - p[k]).max(p[k] - b.max_m[k]).max(0.0);
                    d * d
                })
                .sum::<f64>()
        };
        self.boxes.iter().min_by(|a, b| dist(a).total_cmp(&dist(b)))
    }
}

/// A whole scenario file.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    pub name: String,
    /// Simulation time after which the run ends, s.
    pub duration_s: f64,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub sim: SimConfig,
    #[serde(default)]
    pub sensors: SensorsConfig,
    /// Sensor faults the plant injects.
    #[serde(default)]
    pub faults: crate::faults::FaultsConfig,
    #[serde(default)]
    pub estimation: EstimationConfig,
    /// The onboard planner's latency and lockstep wait.
    #[serde(default)]
    pub planning: PlanningConfig,
    #[serde(default)]
    pub world: WorldConfig,
    #[serde(default)]
    pub vehicles: Vec<VehicleEntry>,
    #[serde(default)]
    pub groups: Vec<VehicleGroup>,
    #[serde(default)]
    pub mission: Vec<MissionStep>,
    /// Differential-drive robots' tables, opponents and slip.
    #[serde(default)]
    pub ground: GroundConfig,
    /// The formation behaviour's parameters (`[formation]`), read by the
    /// agents as `agent::formation::FormationConfig` (unknown keys are an
    /// error there); empty: its defaults.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub formation: toml::Table,
    /// The onboard controller's settings (`[control]`), read by the agents
    /// as `swarm_multirotor::control::ControlConfig` (unknown keys are an
    /// error there); empty: its defaults.
    #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
    pub control: toml::Table,
    /// The agents' model error of every vehicle entry without its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_error: Option<ModelError>,
}

impl Scenario {
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ScenarioError> {
        let mut s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        })?;
        s.expand_groups();
        s.validate(origin)?;
        Ok(s)
    }

    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Replace `groups` by the vehicle entries they describe.
    fn expand_groups(&mut self) {
        for g in std::mem::take(&mut self.groups) {
            let cols = g
                .columns
                .unwrap_or_else(|| (g.count as f64).sqrt().ceil().max(1.0) as u32);
            for k in 0..g.count {
                let (r, c) = (k / cols, k % cols);
                self.vehicles.push(VehicleEntry {
                    id: g.first_id + k,
                    vehicle: g.vehicle.clone(),
                    p: [
                        g.origin_m[0] + c as f64 * g.spacing_m,
                        g.origin_m[1] + r as f64 * g.spacing_m,
                        g.origin_m[2],
                    ],
                    yaw: 0.0,
                    estimator: g.estimator,
                    q_wxyz: None,
                    rpy_rad: None,
                    w_rad_s: [0.0; 3],
                    spawn: true,
                    model_error: None,
                });
            }
        }
    }

    /// Reduce the scenario to its first `n` vehicles (the launcher's `--agents`).
    pub fn truncate_vehicles(&mut self, n: usize) {
        self.vehicles.sort_by_key(|v| v.id);
        self.vehicles.truncate(n);
    }

    /// The flight volume: `[sim.geofence]` when given, else the bounding
    /// box of the vehicles' starts and the world's boxes grown by
    /// [`DEFAULT_GEOFENCE_MARGIN_M`] horizontally, from
    /// [`DEFAULT_GEOFENCE_FLOOR_M`] up to [`DEFAULT_GEOFENCE_CEILING_M`]
    /// above the highest of them.
    pub fn geofence(&self) -> Geofence {
        if let Some(g) = self.sim.geofence {
            return g;
        }
        let mut lo = [0.0_f64; 3];
        let mut hi = [0.0_f64; 3];
        let points = self
            .vehicles
            .iter()
            .map(|v| v.p)
            .chain(self.world.boxes.iter().flat_map(|b| [b.min_m, b.max_m]))
            .chain(self.ground.tables.iter().flat_map(|t| {
                let [x, y] = t.origin_m;
                let [sx, sy] = GroundConfig::TABLE_SIZE_M;
                [[x, y, 0.0], [x + sx, y + sy, 0.0]]
            }));
        for (i, p) in points.enumerate() {
            for k in 0..3 {
                if i == 0 {
                    lo[k] = p[k];
                    hi[k] = p[k];
                }
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let m = DEFAULT_GEOFENCE_MARGIN_M;
        Geofence {
            min_m: [lo[0] - m, lo[1] - m, DEFAULT_GEOFENCE_FLOOR_M.min(lo[2])],
            max_m: [
                hi[0] + m,
                hi[1] + m,
                hi[2].max(0.0) + DEFAULT_GEOFENCE_CEILING_M,
            ],
        }
    }

    pub fn vehicle(&self, id: u32) -> Option<&VehicleEntry> {
        self.vehicles.iter().find(|v| v.id == id)
    }

    /// The model error of `entry`'s agent: its own, else the scenario's,
    /// else none.
    pub fn model_error_of(&self, entry: &VehicleEntry) -> ModelError {
        entry.model_error.or(self.model_error).unwrap_or_default()
    }

    fn validate(&self, origin: &Path) -> Result<(), ScenarioError> {
        let checked = self
            .check_sim()
            .and_then(|()| self.planning.validate(self.sim.tick_timeout_ms))
            .and_then(|()| self.check_vehicles())
            .and_then(|()| self.check_ground())
            .and_then(|()| {
                let ids = self.ids();
                self.mission
                    .iter()
                    .enumerate()
                    .try_for_each(|(i, m)| self.check_step(i, m, &ids))
            });
        checked.map_err(|message| ScenarioError::Invalid {
            path: origin.to_path_buf(),
            message,
        })
    }

    /// The vehicle ids, in file order.
    fn ids(&self) -> Vec<u32> {
        self.vehicles.iter().map(|v| v.id).collect()
    }

    /// Duration, rates, sensors, geofence, command limits and faults.
    fn check_sim(&self) -> Result<(), String> {
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return Err(format!("duration_s must be > 0, got {}", self.duration_s));
        }
        let sim = &self.sim;
        if !(sim.physics_hz > 0.0 && sim.control_hz > 0.0 && sim.physics_hz <= 100_000.0) {
            return Err("sim.physics_hz and sim.control_hz must be positive".into());
        }
        let ratio = sim.physics_hz / sim.control_hz;
        if (ratio - ratio.round()).abs() > 1e-9 || ratio < 1.0 {
            return Err(format!(
                "sim.physics_hz ({}) must be an integer multiple of sim.control_hz ({})",
                sim.physics_hz, sim.control_hz
            ));
        }
        for (name, rate, on) in [
            ("imu", self.sensors.imu.rate_hz, true),
            (
                "mocap",
                self.sensors.mocap.rate_hz,
                self.sensors.mocap.enabled,
            ),
            ("gps", self.sensors.gps.rate_hz, self.sensors.gps.enabled),
            ("baro", self.sensors.baro.rate_hz, self.sensors.baro.enabled),
        ] {
            if on && !(rate > 0.0 && rate <= sim.physics_hz) {
                return Err(format!(
                    "sensors.{name}.rate_hz must be in (0, physics_hz], got {rate}"
                ));
            }
        }
        if let Some(g) = &sim.geofence {
            let ok = (0..3).all(|k| {
                g.min_m[k].is_finite() && g.max_m[k].is_finite() && g.min_m[k] < g.max_m[k]
            });
            if !ok {
                return Err(format!(
                    "sim.geofence: need finite min_m < max_m on every axis, got {:?} .. {:?}",
                    g.min_m, g.max_m
                ));
            }
            if let Some(v) = self.vehicles.iter().find(|v| !g.contains(v.p)) {
                return Err(format!(
                    "sim.geofence: vehicle {} starts at {:?}, outside {:?} .. {:?}",
                    v.id, v.p, g.min_m, g.max_m
                ));
            }
        }
        let l = &sim.limits;
        let positive = |x: f64| x.is_finite() && x > 0.0;
        if !(positive(l.max_speed_m_s)
            && positive(l.min_duration_s)
            && positive(l.max_start_s)
            && l.max_duration_s.is_finite()
            && l.max_duration_s > l.min_duration_s)
        {
            return Err(format!(
                "sim.limits: need max_speed_m_s, min_duration_s, max_start_s > 0 and max_duration_s > min_duration_s, got {l:?}"
            ));
        }
        if let Err(e) = self.faults.validate() {
            return Err(e.to_string());
        }
        if let Some(w) = &sim.wind {
            w.validate(sim.aero)?;
        }
        Ok(())
    }

    /// Estimation settings, vehicle ids and start states, world boxes.
    fn check_vehicles(&self) -> Result<(), String> {
        let est = &self.estimation;
        if !(est.hold_pos_sigma_m > 0.0 && est.land_pos_sigma_m >= est.hold_pos_sigma_m) {
            return Err("estimation: need 0 < hold_pos_sigma_m <= land_pos_sigma_m".into());
        }
        if !(est.gate_probability > 0.5 && est.gate_probability < 1.0) {
            return Err("estimation.gate_probability must be in (0.5, 1)".into());
        }
        let mut ids = self.ids();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(format!("vehicle id {} appears twice", w[0]));
        }
        if let Some(e) = &self.model_error {
            e.validate().map_err(|m| format!("model_error: {m}"))?;
        }
        for v in &self.vehicles {
            if let Some(e) = &v.model_error {
                e.validate()
                    .map_err(|m| format!("vehicle {}: model_error: {m}", v.id))?;
            }
            if v.p.iter().any(|x| !x.is_finite()) || v.p[2] < 0.0 {
                return Err(format!("vehicle {}: p must be finite with z >= 0", v.id));
            }
            if v.q_wxyz.is_some() && v.rpy_rad.is_some() {
                return Err(format!(
                    "vehicle {}: give q_wxyz or rpy_rad, not both",
                    v.id
                ));
            }
            if let Some(q) = v.q_wxyz {
                let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
                if !(n.is_finite() && (n - 1.0).abs() < 1e-6) {
                    return Err(format!(
                        "vehicle {}: q_wxyz must be a unit quaternion (norm {n})",
                        v.id
                    ));
                }
            }
            let finite = |xs: &[f64]| xs.iter().all(|x| x.is_finite());
            if !(finite(&v.w_rad_s) && v.rpy_rad.is_none_or(|r| finite(&r)) && v.yaw.is_finite()) {
                return Err(format!(
                    "vehicle {}: yaw, rpy_rad and w_rad_s must be finite",
                    v.id
                ));
            }
            if v.starts_rotated() && !v.starts_airborne() {
                return Err(format!(
                    "vehicle {}: an initial attitude or body rate needs a start above the ground (p z > 0)",
                    v.id
                ));
            }
        }
        for (i, b) in self.world.boxes.iter().enumerate() {
            if (0..3).any(|k| b.min_m[k].partial_cmp(&b.max_m[k]) != Some(std::cmp::Ordering::Less))
            {
                return Err(format!("world.boxes[{i}]: min_m must be below max_m"));
            }
        }
        Ok(())
    }

    /// The ground robots' tables, opponents and slip.
    fn check_ground(&self) -> Result<(), String> {
        let g = &self.ground;
        if !(g.slip_variance_per_m.is_finite() && g.slip_variance_per_m >= 0.0)
            || g.slip_scale_error
                .iter()
                .any(|e| !e.is_finite() || e.abs() >= 0.5)
        {
            return Err(
                "ground.slip_variance_per_m must be >= 0 and |slip_scale_error| < 0.5".into(),
            );
        }
        if let Some(m) = g.match_duration_s {
            if !(m.is_finite() && m > 0.0 && m <= self.duration_s) {
                return Err(format!(
                    "ground.match_duration_s must be in (0, duration_s], got {m}"
                ));
            }
        }
        for (i, t) in g.tables.iter().enumerate() {
            let finite = t
                .origin_m
                .iter()
                .chain(&t.start_guess_m)
                .all(|x| x.is_finite())
                && t.start_guess_yaw_rad.is_finite();
            if !finite {
                return Err(format!("ground.tables[{i}]: non-finite number"));
            }
            if let Some(o) = &t.opponent {
                let ok = !o.waypoints_m.is_empty()
                    && o.pause_s.len() == o.waypoints_m.len()
                    && o.waypoints_m.iter().flatten().all(|x| x.is_finite())
                    && o.pause_s.iter().all(|p| p.is_finite() && *p >= 0.0)
                    && o.speed_m_s.is_finite()
                    && o.speed_m_s > 0.0
                    && o.body_radius_m > 0.0
                    && o.beacon_radius_m > 0.0
                    && o.beacon_radius_m <= o.body_radius_m;
                if !ok {
                    return Err(format!(
                        "ground.tables[{i}].opponent: needs waypoints, one pause_s >= 0 per waypoint, speed_m_s > 0 and 0 < beacon_radius_m <= body_radius_m"
                    ));
                }
            }
        }
        for (i, a) in g.tables.iter().enumerate() {
            for b in &g.tables[i + 1..] {
                let apart = (0..2).any(|k| {
                    (a.origin_m[k] - b.origin_m[k]).abs() >= GroundConfig::TABLE_SIZE_M[k]
                });
                if !apart {
                    return Err(format!("ground.tables[{i}] overlaps another table"));
                }
            }
        }
        Ok(())
    }

    /// Mission step `i`; `ids` are the scenario's vehicle ids. An agent
    /// action must pass the agents' own check ([`command_rules::validate`]).
    fn check_step(&self, i: usize, m: &MissionStep, ids: &[u32]) -> Result<(), String> {
        if !(m.at_s.is_finite() && m.at_s >= 0.0) {
            return Err(format!("mission[{i}].at_s must be >= 0"));
        }
        match &m.action {
            MissionAction::Launcher(step) => self.check_launcher_step(i, step, ids)?,
            MissionAction::Agent(a) => {
                command_rules::validate(&a.command)
                    .map_err(|e| format!("mission[{i}] ({}): {e}", a.type_name()))?;
                if let CommandKind::Formation { leaders, .. } = &a.command {
                    if let Some(x) = leaders.iter().find(|x| !ids.contains(x)) {
                        return Err(format!(
                            "mission[{i}] (formation): leader {x} is not a vehicle"
                        ));
                    }
                }
            }
        }
        if let AgentSelector::Named(s) = &m.agents {
            if s != "all" {
                return Err(format!(
                    "mission[{i}].agents must be \"all\" or a list of ids"
                ));
            }
        }
        if let AgentSelector::Ids(list) = &m.agents {
            if let Some(x) = list.iter().find(|x| !ids.contains(x)) {
                return Err(format!("mission[{i}].agents names unknown vehicle {x}"));
            }
        }
        Ok(())
    }

    /// Launcher step `step` of mission step `i`.
    fn check_launcher_step(
        &self,
        i: usize,
        step: &LauncherStep,
        ids: &[u32],
    ) -> Result<(), String> {
        match step {
            LauncherStep::Capt {
                goals_m,
                radius_m,
                v_max_m_s,
                lead_s,
            } => {
                if goals_m.iter().flatten().any(|x| !x.is_finite()) {
                    return Err(format!("mission[{i}] (capt): goals_m must be finite"));
                }
                if !(radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(format!("mission[{i}] (capt): radius_m must be > 0"));
                }
                if v_max_m_s.is_some_and(|v| !(v.is_finite() && v > 0.0)) {
                    return Err(format!("mission[{i}] (capt): v_max_m_s must be > 0"));
                }
                if !(lead_s.is_finite() && *lead_s > 0.0) {
                    return Err(format!("mission[{i}] (capt): lead_s must be > 0"));
                }
            }
            LauncherStep::KillAgents { ids: list } | LauncherStep::StartAgents { ids: list } => {
                if let Some(x) = list.iter().find(|x| !ids.contains(x)) {
                    return Err(format!("mission[{i}] names unknown vehicle {x}"));
                }
            }
            LauncherStep::Incident {
                p_m,
                standoff_m,
                altitude_m,
                radius_m,
            } => {
                let Some(b) = self.world.nearest_box(*p_m) else {
                    return Err(format!(
                        "mission[{i}] (incident): the scenario has no world box (building)"
                    ));
                };
                if !(p_m.iter().all(|x| x.is_finite()) && radius_m.is_finite() && *radius_m > 0.0) {
                    return Err(format!(
                        "mission[{i}] (incident): p_m must be finite and radius_m > 0"
                    ));
                }
                if let Err(e) =
                    crate::formation_shapes::standoff(b.min_m, b.max_m, *standoff_m, *altitude_m)
                {
                    return Err(format!("mission[{i}] (incident): {e}"));
                }
            }
        }
        Ok(())
    }

    /// The mission's agent actions addressed to `entry`, as the operator
    /// commands it queues, relative positions resolved against its start
    /// ([`AgentAction::command_from`]), in time order (steps of equal
    /// `at_s` in file order).
    pub fn commands_for(&self, entry: &VehicleEntry) -> Vec<(f64, CommandKind)> {
        let mut out: Vec<(f64, CommandKind)> = self
            .mission
            .iter()
            .filter(|m| m.agents.includes(entry.id))
            .filter_map(|m| m.action.agent().map(|a| (m.at_s, a.command_from(entry.p))))
            .collect();
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIN: &str = r#"
name = "t"
duration_s = 5.0
[[vehicles]]
id = 0
vehicle = "crazyflie"
[[groups]]
count = 4
first_id = 10
vehicle = "crazyflie"
spacing_m = 0.5
[[mission]]
at_s = 1.0
action = { type = "takeoff", height_m = 1.0, duration_s = 2.0 }
[[mission]]
at_s = 3.0
agents = [10, 11]
action = { type = "go_to", p = [1.0, 0.0, 0.0], duration_s = 2.0, relative = true }
"#;

    #[test]
    fn the_flight_volume_is_given_or_derived_from_the_world() {
        let s = Scenario::from_toml(MIN, Path::new("t.toml")).unwrap();
        let g = s.geofence();
        // starts span x, y in [0, 0.5] (group of 4 at 0.5 m) and z = 0
        let m = DEFAULT_GEOFENCE_MARGIN_M;
        assert_eq!(g.min_m, [-m, -m, DEFAULT_GEOFENCE_FLOOR_M]);
        assert_eq!(g.max_m, [0.5 + m, 0.5 + m, DEFAULT_GEOFENCE_CEILING_M]);
        let with_box = format!(
            "{MIN}[world]\nboxes = [{{ min_m = [20.0, -1.0, 0.0], max_m = [21.0, 1.0, 3.0] }}]\n"
        );
        let g = Scenario::from_toml(&with_box, Path::new("t.toml"))
            .unwrap()
            .geofence();
        assert_eq!(
            g.max_m,
            [21.0 + m, 1.0 + m, 3.0 + DEFAULT_GEOFENCE_CEILING_M]
        );
        let given = MIN.replace(
            "duration_s = 5.0",
            "duration_s = 5.0\n[sim.geofence]\nmin_m = [-2.0, -2.0, -0.5]\nmax_m = [2.0, 2.0, 3.0]",
        );
        let s = Scenario::from_toml(&given, Path::new("t.toml")).unwrap();
        assert_eq!(s.geofence().max_m, [2.0, 2.0, 3.0]);
        assert!(s.geofence().contains([0.0, 0.0, 1.0]) && !s.geofence().contains([0.0, 0.0, 3.5]));
        for bad in [
            "min_m = [2.0, -2.0, -0.5]\nmax_m = [-2.0, 2.0, 3.0]",
            "min_m = [-2.0, -2.0, 0.5]\nmax_m = [2.0, 2.0, 3.0]",
            "min_m = [-2.0, -2.0, -0.5]\nmax_m = [2.0, 2.0, nan]",
        ] {
            let text = MIN.replace(
                "duration_s = 5.0",
                &format!("duration_s = 5.0\n[sim.geofence]\n{bad}"),
            );
            let e = Scenario::from_toml(&text, Path::new("t.toml")).unwrap_err();
            assert!(e.to_string().contains("sim.geofence"), "{bad}: {e}");
        }
        let text = MIN.replace(
            "duration_s = 5.0",
            "duration_s = 5.0\n[sim.limits]\nmin_duration_s = 0.0",
        );
        let e = Scenario::from_toml(&text, Path::new("t.toml")).unwrap_err();
        assert!(e.to_string().contains("sim.limits"), "{e}");
    }

    #[test]
    fn parses_and_expands_groups() {
        let s = Scenario::from_toml(MIN, Path::new("t.toml")).unwrap();
        assert_eq!(s.vehicles.len(), 5);
        assert_eq!(s.vehicle(13).unwrap().p, [0.5, 0.5, 0.0]);
        assert_eq!(s.sim.control_hz, 200.0);
        assert!(s.mission[0].agents.includes(0));
        assert!(!s.mission[1].agents.includes(0));
    }

    #[test]
    fn errors_name_the_problem() {
        let e = Scenario::from_toml(&MIN.replace("spacing_m", "spacing"), Path::new("t.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("t.toml") && e.contains("line"), "{e}");
        let e = Scenario::from_toml(
            &MIN.replace("first_id = 10", "first_id = 0"),
            Path::new("t.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("appears twice"), "{e}");
        let e = Scenario::from_toml(
            &MIN.replace(
                "duration_s = 5.0",
                "duration_s = 5.0\n[sim]\ncontrol_hz = 300.0",
            ),
            Path::new("t.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("integer multiple"), "{e}");
    }

    #[test]
    fn the_wind_table_is_checked() {
        let with = |sim: &str| {
            let text = MIN.replace("duration_s = 5.0", &format!("duration_s = 5.0\n{sim}"));
            Scenario::from_toml(&text, Path::new("t.toml")).map_err(|e| e.to_string())
        };
        let s = with(
            "[sim.wind]\nmean_m_s = [3.0, 0.0, 0.0]\nturbulence = \"dryden\"\nsigma_m_s = 1.0\nseed = 4\n\
             [[sim.wind.gusts]]\nat_s = 2.0\ndelta_m_s = [5.0, 0.0, 0.0]",
        )
        .unwrap();
        let w = s.sim.wind.unwrap();
        assert_eq!(
            (w.mean_m_s, w.turbulence, w.sigma_m_s, w.seed),
            ([3.0, 0.0, 0.0], Turbulence::Dryden, 1.0, Some(4))
        );
        assert!(w.gusts[0].blows_at(2.0) && !w.gusts[0].blows_at(1.9));
        for (sim, why) in [
            ("[sim.wind]\nturbulence = \"dryden\"", "sigma_m_s > 0"),
            ("[sim.wind]\nsigma_m_s = 1.0", "no effect"),
            ("[sim.wind]\nmean_m_s = [nan, 0.0, 0.0]", "finite"),
            ("[sim.wind]\nturbulence = \"karman\"", "karman"),
            (
                "[sim]\naero = false\n[sim.wind]\nmean_m_s = [1.0, 0.0, 0.0]",
                "sim.aero",
            ),
            (
                "[[sim.wind.gusts]]\nat_s = 2.0\nend_s = 1.0\ndelta_m_s = [5.0, 0.0, 0.0]",
                "gusts[0]",
            ),
        ] {
            let e = with(sim).unwrap_err();
            assert!(e.contains(why), "{sim}: {e}");
        }
    }

    #[test]
    fn the_model_error_scales_the_agents_model() {
        let text = MIN.replace(
            "vehicle = \"crazyflie\"\n[[groups]]",
            "vehicle = \"crazyflie\"\nmodel_error = { mass = 1.15, k_eta = 0.95, k_drag = 0.5 }\n[[groups]]",
        ) + "[model_error]\nk_drag = 0.0\n";
        let s = Scenario::from_toml(&text, Path::new("t.toml")).unwrap();
        let own = s.model_error_of(s.vehicle(0).unwrap());
        assert_eq!((own.mass, own.inertia, own.k_drag), (1.15, 1.0, 0.5));
        // the group's vehicles take the scenario's
        assert_eq!(s.model_error_of(s.vehicle(10).unwrap()).k_drag, 0.0);
        let truth = crate::vehicle::VehicleSpec::resolve(
            "crazyflie",
            &crate::vehicle::default_vehicle_dir(),
        )
        .unwrap();
        let crate::vehicle::VehicleSpec::Multirotor(truth) = truth else {
            panic!("a multirotor")
        };
        let m = own.apply(&truth);
        assert_eq!(m.mass_kg, truth.mass_kg * 1.15);
        assert_eq!(m.k_eta_n_per_rad_s2, truth.k_eta_n_per_rad_s2 * 0.95);
        assert_eq!(m.k_d_kg_per_rad, truth.k_d_kg_per_rad * 0.5);
        assert_eq!(m.k_z_kg_per_rad, truth.k_z_kg_per_rad * 0.5);
        assert_eq!(
            (m.motor_tau_s, m.inertia_kg_m2),
            (truth.motor_tau_s, truth.inertia_kg_m2)
        );
        assert_eq!(ModelError::default().apply(&truth), truth);
        for (bad, why) in [
            ("mass = 0.0", "mass"),
            ("k_drag = -1.0", "k_drag"),
            ("k_eta = nan", "k_eta"),
        ] {
            let e =
                Scenario::from_toml(&format!("{MIN}[model_error]\n{bad}\n"), Path::new("t.toml"))
                    .unwrap_err()
                    .to_string();
            assert!(e.contains("model_error") && e.contains(why), "{e}");
        }
        let e = Scenario::from_toml(
            &format!("{MIN}[model_error]\nthrust = 1.0\n"),
            Path::new("t.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("thrust"), "{e}");
    }

    #[test]
    fn shipped_scenarios_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/scenarios");
        for entry in std::fs::read_dir(dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                Scenario::load(&p).unwrap_or_else(|e| panic!("{e}"));
            }
        }
    }
}
