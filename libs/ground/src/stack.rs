//! The whole onboard stack wired together, as the runtime will drive it.
//!
//! Feed [`GroundStack::step`] at the control rate (1 kHz) with the plant's
//! [`SensorFrame`]: the cumulative encoder counts of both wheels and the
//! laser-tower edges detected since the previous frame (in sweep order);
//! its `t` and `dt` are the stack's time and period.
//! It returns the motor voltages and what to publish (mode, pose estimate
//! and covariance, opponent estimate).
//!
//! Per step: odometry from the ticks (and wheel speeds by tick
//! difference) → EKF prediction → each edge through the pairer; every
//! sighting is associated to the beacon of smallest NIS (bearing on the
//! circle + width/range consistency) and fused as a bearing, or, if it fits
//! no beacon, handed to the opponent tracker → strategy FSM (wheel speed
//! references) → wheel PI (voltages). Before calibration has finished the
//! odometry alone is the estimate (the EKF starts from the calibrated pose).
//! When the EKF has accepted no bearing for `lost_after_s` (lost, or
//! kidnapped), the last revolution's sightings are triangulated with ToTal
//! and, if `1/|D|` says the fix is reliable and the beacon widths agree, the
//! EKF is re-seeded from it.

use nalgebra::{Matrix3, Vector3};
use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::geometry::Pose2;
use swarm_proto::plant_to_agent::SensorFrame;

use super::calibration::CalibrationConfig;
use super::ekf::{Ekf, EkfConfig};
use super::field::Field;
use super::navigation::NavConfig;
use super::odometry::Odometry;
use super::opponent::{OpponentConfig, OpponentTracker};
use super::strategy::{Mode, Strategy, StrategyConfig, StrategyInput};
use super::total::{predicted_bearing, total, EdgePairer, Sighting};
use super::wheel_pi::{TickSpeed, WheelPi, WheelPiGains};

/// Everything the stack needs to be built.
#[derive(Debug, Clone)]
pub struct GroundStackConfig {
    pub params: DiffDriveParams,
    pub field: Field,
    /// Where the robot was put down (rough), used until calibration ends.
    pub initial_guess: Pose2,
    pub ekf: EkfConfig,
    pub opponent: OpponentConfig,
    pub strategy: StrategyConfig,
    pub nav: NavConfig,
    pub calibration: CalibrationConfig,
    pub wheel_pi: WheelPiGains,
    /// EKF covariance right after calibration.
    pub calibrated_sigma: [f64; 3],
    /// Reject ToTal fixes with `1/|D|` above this, m⁻² (the median over the
    /// table is 0.03 m⁻², see `tests/ground_total.rs`).
    pub total_max_inv_abs_d: f64,
    /// No bearing accepted for this long: lost, try a ToTal re-seed, s.
    pub lost_after_s: f64,
}

impl GroundStackConfig {
    pub fn new(params: DiffDriveParams, field: Field, initial_guess: Pose2) -> Self {
        let r = params.footprint_radius_m();
        let mut wheel_pi = WheelPiGains::for_robot(&params);
        wheel_pi.accel_limit_rad_s2 = 40.0;
        Self {
            nav: NavConfig::new(params.wheel_radius_m, params.track_width_m),
            calibration: CalibrationConfig::eurobot(
                params.back_offset_m(),
                params.wheel_radius_m,
                field.size_m[1],
            ),
            strategy: StrategyConfig::new(r),
            opponent: OpponentConfig {
                beacon_radius_m: field.opponent_beacon_radius_m,
                edge_sigma_rad: params.tower_angle_noise_rad.max(1e-4),
                ..OpponentConfig::default()
            },
            ekf: EkfConfig::default(),
            wheel_pi,
            calibrated_sigma: [0.003, 0.003, 0.3f64.to_radians()],
            total_max_inv_abs_d: 0.3,
            lost_after_s: 0.5,
            params,
            field,
            initial_guess,
        }
    }
}

/// Output of one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Actuation {
    /// Motor voltages (left, right), V.
    pub voltage_v: [f64; 2],
    /// The strategy state, for the published `mode`.
    pub mode: &'static str,
    pub pose: Pose2,
    pub covariance: Matrix3<f64>,
    pub opponent_m: Option<[f64; 2]>,
    /// Whether the EKF is running (calibration done).
    pub localised: bool,
}

/// Counters for logs and tests.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StackStats {
    pub bearings_accepted: u64,
    pub bearings_rejected: u64,
    pub opponent_sightings: u64,
    pub total_reseeds: u64,
}

/// The stack.
#[derive(Debug, Clone)]
pub struct GroundStack {
    pub config: GroundStackConfig,
    odometry: Odometry,
    speeds: [TickSpeed; 2],
    pis: [WheelPi; 2],
    ekf: Ekf,
    localised: bool,
    pairer: EdgePairer,
    pub opponent: OpponentTracker,
    pub strategy: Strategy,
    /// Sightings of the last revolution, with their time.
    recent: Vec<(f64, Sighting)>,
    last_accept_s: f64,
    time_s: f64,
    /// The cumulative encoder counts (left, right) of the last frame.
    encoder_ticks: [i64; 2],
    pub stats: StackStats,
}

impl GroundStack {
    pub fn new(config: GroundStackConfig) -> Self {
        let p = &config.params;
        let odometry = Odometry::new(
            p.wheel_radius_m,
            p.track_width_m,
            p.encoder_ticks_per_rev,
            config.initial_guess,
        );
        let speeds = [
            TickSpeed::new(p.encoder_ticks_per_rev),
            TickSpeed::new(p.encoder_ticks_per_rev),
        ];
        let pis = [WheelPi::new(config.wheel_pi), WheelPi::new(config.wheel_pi)];
        let ekf = Ekf::new(
            config.ekf,
            p.track_width_m,
            config.initial_guess,
            Matrix3::identity(),
        );
        let strategy = Strategy::new(
            &config.field,
            config.strategy.clone(),
            config.nav,
            config.calibration,
        );
        Self {
            odometry,
            speeds,
            pis,
            ekf,
            localised: false,
            pairer: EdgePairer::new(20f64.to_radians()),
            opponent: OpponentTracker::new(config.opponent),
            strategy,
            recent: Vec::new(),
            last_accept_s: 0.0,
            time_s: 0.0,
            encoder_ticks: [0; 2],
            stats: StackStats::default(),
            config,
        }
    }

    /// Current best pose estimate.
    pub fn pose(&self) -> Pose2 {
        if self.localised {
            self.ekf.pose()
        } else {
            self.odometry.pose()
        }
    }

    pub fn ekf(&self) -> &Ekf {
        &self.ekf
    }

    pub fn odometry(&self) -> &Odometry {
        &self.odometry
    }

    pub fn localised(&self) -> bool {
        self.localised
    }

    /// The cumulative encoder counts (left, right) of the last frame.
    pub fn encoder_ticks(&self) -> [i64; 2] {
        self.encoder_ticks
    }

    /// One control period of `frame.dt` s ending at `frame.t` s. A frame
    /// without encoder counts (not from a ground plant) holds the last ones.
    pub fn step(&mut self, frame: &SensorFrame) -> Actuation {
        let (ticks, dt) = (frame.encoder_ticks.unwrap_or(self.encoder_ticks), frame.dt);
        self.encoder_ticks = ticks;
        let inc = self.odometry.update(ticks);
        let w = [
            self.speeds[0].update(ticks[0], dt),
            self.speeds[1].update(ticks[1], dt),
        ];
        if self.localised {
            self.ekf.predict(inc);
        }
        self.opponent.predict(frame.t);
        self.time_s = frame.t;
        for e in &frame.tower_edges {
            if let Some(s) = self.pairer.push(*e) {
                self.handle_sighting(s);
            }
        }
        let out = self.strategy.step(
            StrategyInput {
                time_s: frame.t,
                pose: self.pose(),
                wheel_speed_rad_s: w,
                opponent_m: self.opponent.position(),
            },
            dt,
        );
        if let Some(p) = out.pose_reset {
            self.odometry.set_pose(p);
        }
        if out.calibrated {
            let s = self.config.calibrated_sigma;
            self.ekf.reset(
                self.odometry.pose(),
                Matrix3::from_diagonal(&Vector3::new(s[0] * s[0], s[1] * s[1], s[2] * s[2])),
            );
            self.localised = true;
            self.last_accept_s = frame.t;
        }
        let stop = out.mode == Mode::End;
        let mut voltage_v = [0.0; 2];
        for j in 0..2 {
            let r = if stop { 0.0 } else { out.wheel_ref_rad_s[j] };
            voltage_v[j] = self.pis[j].step(r, w[j], dt);
        }
        Actuation {
            voltage_v,
            mode: out.mode.name(),
            pose: self.pose(),
            covariance: self.ekf.covariance(),
            opponent_m: self.opponent.position(),
            localised: self.localised,
        }
    }

    fn handle_sighting(&mut self, s: Sighting) {
        let pose = self.pose();
        let f = &self.config.field;
        let sigma_w = std::f64::consts::SQRT_2 * self.config.params.tower_angle_noise_rad.max(1e-4);
        // Sighted minus predicted bearing of beacon `b`, on the circle.
        let residual =
            |b: &[f64; 2]| swarm_core::so3::wrap_pi(s.bearing_rad - predicted_bearing(pose, *b));
        // Best fixed beacon for this sighting: smallest NIS among those whose
        // angular width matches the predicted range.
        let mut best: Option<(f64, usize)> = None;
        for (i, b) in f.beacons_m.iter().enumerate() {
            let d = super::dist(*b, pose.xy());
            if d <= f.beacon_radius_m {
                continue;
            }
            let w_pred = 2.0 * (f.beacon_radius_m / d).asin();
            let width_ok = (s.width_rad - w_pred).abs() < 5.0 * sigma_w + 0.25 * w_pred;
            let nis = if self.localised {
                self.ekf.bearing_nis(*b, s.bearing_rad)
            } else {
                let e = residual(b);
                (e / 5f64.to_radians()).powi(2)
            };
            if width_ok && best.is_none_or(|(n, _)| nis < n) {
                best = Some((nis, i));
            }
        }
        let gate = self.config.ekf.gate_chi2;
        match best {
            Some((nis, i)) if nis <= gate => {
                if self.localised {
                    let u = self.ekf.update_bearing(f.beacons_m[i], s.bearing_rad);
                    if u.accepted {
                        self.stats.bearings_accepted += 1;
                        self.last_accept_s = self.time_s;
                    } else {
                        self.stats.bearings_rejected += 1;
                    }
                }
            }
            _ => {
                // Far from every beacon's prediction: the opponent — unless we
                // are lost, which the run of rejections tells.
                let near_any = f
                    .beacons_m
                    .iter()
                    .any(|b| residual(b).abs() < 3f64.to_radians());
                if !near_any {
                    self.stats.opponent_sightings += 1;
                    self.opponent.update(pose, &s);
                } else if self.localised {
                    self.stats.bearings_rejected += 1;
                }
            }
        }
        let t = self.time_s;
        let rev = 1.05 / self.config.params.tower_rate_hz;
        self.recent.retain(|(ts, _)| t - ts <= rev);
        self.recent.push((t, s));
        if self.recent.len() > 8 {
            self.recent.remove(0);
        }
        if self.localised && t - self.last_accept_s > self.config.lost_after_s {
            self.try_reseed();
        }
    }

    /// Re-seed the EKF from a ToTal fix of the last revolution's sightings
    /// (robot lost or kidnapped): every ordered triple of sightings is
    /// triangulated; fixes off the table or with `1/|D|` above the limit
    /// are rejected; among the rest, the one whose predicted beacon widths
    /// `2 asin(r/d)` best match the measured widths (χ² over 3 widths) wins.
    fn try_reseed(&mut self) {
        let f = &self.config.field;
        let sigma_w = std::f64::consts::SQRT_2 * self.config.params.tower_angle_noise_rad.max(1e-4);
        let n = self.recent.len();
        let mut best: Option<(f64, Pose2)> = None;
        for i in 0..n {
            for j in (0..n).filter(|&j| j != i) {
                for k in (0..n).filter(|&k| k != i && k != j) {
                    let tri = [self.recent[i].1, self.recent[j].1, self.recent[k].1];
                    let Ok(fix) = total(f.beacons_m, tri.map(|s| s.bearing_rad)) else {
                        continue;
                    };
                    let p = fix.pose;
                    let inside = p.x_m > 0.05
                        && p.y_m > 0.05
                        && p.x_m < f.size_m[0] - 0.05
                        && p.y_m < f.size_m[1] - 0.05;
                    if !inside || fix.inv_abs_d > self.config.total_max_inv_abs_d {
                        continue;
                    }
                    let chi2: f64 = tri
                        .iter()
                        .zip(f.beacons_m)
                        .map(|(s, b)| {
                            let d = super::dist(b, p.xy()).max(f.beacon_radius_m * 1.01);
                            ((s.width_rad - 2.0 * (f.beacon_radius_m / d).asin()) / sigma_w).powi(2)
                        })
                        .sum();
                    if best.is_none_or(|(c, _)| chi2 < c) {
                        best = Some((chi2, p));
                    }
                }
            }
        }
        // χ²₃ 99.9 % = 16.3.
        let Some((chi2, pose)) = best else {
            return;
        };
        if chi2 > 16.3 {
            return;
        }
        let p = Matrix3::from_diagonal(&Vector3::new(
            0.02f64.powi(2),
            0.02f64.powi(2),
            1f64.to_radians().powi(2),
        ));
        self.ekf.reset(pose, p);
        self.last_accept_s = self.time_s;
        self.stats.total_reseeds += 1;
    }
}
