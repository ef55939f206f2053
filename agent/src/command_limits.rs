//! Physical limits on everything an agent accepts from the network:
//! operator commands, incidents and neighbour messages. Pure: the node and
//! [`crate::onboard::Onboard`] call these checks before a message can change
//! what the robot does; a refused message leaves the robot as it was.
//!
//! The limits come from the scenario and the vehicle
//! ([`CommandLimits::new`]):
//! * the flight volume ([`Scenario::geofence`], `[sim.geofence]`): every
//!   position a command asks for (targets, centres, waypoints, sampled
//!   trajectory points, the extremes of a circle or figure eight);
//! * speed: `[sim.limits] max_speed_m_s`, for the peak speed of the motion
//!   (a `go_to`, `takeoff` or `land` is the quintic rest-to-rest line of
//!   [`Trajectory::line`], whose peak speed is 15/8 of its mean);
//! * acceleration from thrust: the vehicle can accelerate by
//!   `a_max = F_max / m − g` in every direction (`F_max = n k_η Ω_max²`);
//!   a line's peak acceleration is `10/√3 · d / T²`; trajectories are
//!   sampled and must keep `‖a + g e₃‖ ≤ F_max / m`;
//! * durations in `[min_duration_s, max_duration_s]` (`[sim.limits]`);
//!   `at_t` in `[0, max_start_s]`;
//! * sizes: [`MAX_SEGMENTS`], [`MAX_WAYPOINTS`], [`MAX_LAPS`],
//!   [`MAX_LEADERS`], [`MAX_COMMAND_BYTES`] (coefficients: the wire
//!   type's `MAX_COEFFS`).
//!
//! A command that asks for more than the vehicle can do is refused, not
//! stretched: the sender learns from the log that it must ask for a longer
//! duration, and the robot never flies something other than what was asked.

use nalgebra::Vector3;
use swarm_core::scenario::{Geofence, Scenario};
use swarm_core::vehicle::MultirotorParams;
use swarm_formation::assignment::NO_SLOT_ERROR_M;
use swarm_proto::agent_to_agent::{NeighbourError, NeighbourState};
use swarm_proto::operator::{CommandKind, CommandWaypoint, Incident, RollPass};
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::{bounded, within, Checked, Refusal};
use swarm_proto::trajectory::Trajectory;
use swarm_proto::RejectClass;

/// Gravity, m/s².
const G_M_S2: f64 = 9.81;
/// Largest number of trajectory segments of one command.
pub const MAX_SEGMENTS: usize = 1000;
/// Largest number of waypoints of one `fly_waypoints` command (the rule
/// every command satisfies, [`swarm_core::command_rules`]).
pub use swarm_core::command_rules::MAX_WAYPOINTS;
/// Largest number of laps of a circle or figure eight.
pub const MAX_LAPS: f64 = 1000.0;
/// Largest leader list of a formation command.
pub const MAX_LEADERS: usize = 1024;
/// Largest command payload, bytes (a 1000-segment trajectory is ~0.5 MB).
pub const MAX_COMMAND_BYTES: usize = 2 << 20;
/// Largest incident payload, bytes.
pub const MAX_INCIDENT_BYTES: usize = 4096;
/// Largest neighbour message, bytes (the full occupancy table is ~90 kB).
pub const MAX_NEIGHBOUR_BYTES: usize = 256 * 1024;
/// Largest incident agent radius, m.
pub const MAX_INCIDENT_RADIUS_M: f64 = 10.0;
/// Neighbours may be reported this far outside the flight volume, m (a
/// robot pushed out of it must still be seen by the others).
pub const NEIGHBOUR_MARGIN_M: f64 = 10.0;
/// A neighbour message stamped more than this after the receiver's last
/// sensor frame is from the future, s.
pub const NEIGHBOUR_FUTURE_S: f64 = 1.0;
/// A neighbour message older than this (receiver's time) is stale, s.
pub const NEIGHBOUR_STALE_S: f64 = 10.0;
/// Largest jump of simulation time between two sensor frames, s.
pub const MAX_FRAME_GAP_S: f64 = 10.0;
/// Relative tolerance of the speed and thrust checks (the planners work
/// to their bounds exactly).
const TOL: f64 = 1e-6;
/// Points per trajectory segment at which speed, thrust and position are checked.
const SAMPLES_PER_SEGMENT: usize = 8;
/// Peak speed of the quintic line over its mean speed.
const LINE_PEAK_SPEED: f64 = 15.0 / 8.0;
/// Peak acceleration of the quintic line times T² / d (10/√3).
const LINE_PEAK_ACCEL: f64 = 5.773_502_691_896_258;

/// The limits one agent applies.
#[derive(Debug, Clone, PartialEq)]
pub struct CommandLimits {
    pub geofence: Geofence,
    /// Largest commanded speed, m/s.
    pub max_speed_m_s: f64,
    /// Acceleration the vehicle can reach in every direction, m/s².
    pub max_accel_m_s2: f64,
    /// Largest collective thrust over mass, m/s².
    pub max_thrust_accel_m_s2: f64,
    pub min_duration_s: f64,
    pub max_duration_s: f64,
    pub max_start_s: f64,
}

/// A slot error, m: within the flight volume's diagonal, or exactly the
/// formation's "no slot" sentinel ([`NO_SLOT_ERROR_M`]) that a robot
/// publishes before it has claimed one.
fn slot_error(field: &str, x: f64, diagonal_m: f64) -> Checked {
    if x == NO_SLOT_ERROR_M {
        return Ok(());
    }
    bounded(field, &[x], diagonal_m)
}

fn refuse<T>(class: RejectClass, reason: String) -> Result<T, Refusal> {
    Err(Refusal::new(class, reason))
}

impl CommandLimits {
    /// Limits of `params` in `scenario`; without multirotor parameters
    /// (ground robots) the acceleration bound is 1 g.
    pub fn new(scenario: &Scenario, params: Option<&MultirotorParams>) -> Self {
        let thrust = params
            .map(|p| p.max_thrust_n() / p.mass_kg)
            .filter(|a| a.is_finite() && *a > G_M_S2)
            .unwrap_or(2.0 * G_M_S2);
        let l = &scenario.sim.limits;
        Self {
            geofence: scenario.geofence(),
            max_speed_m_s: l.max_speed_m_s,
            max_accel_m_s2: thrust - G_M_S2,
            max_thrust_accel_m_s2: thrust,
            min_duration_s: l.min_duration_s,
            max_duration_s: l.max_duration_s,
            max_start_s: l.max_start_s,
        }
    }

    fn inside(&self, field: &str, p: [f64; 3]) -> Checked {
        bounded(field, &p, f64::MAX)?;
        if !self.geofence.contains(p) {
            return refuse(
                RejectClass::Geofence,
                format!(
                    "{field} = {p:?} outside the flight volume {:?} .. {:?}",
                    self.geofence.min_m, self.geofence.max_m
                ),
            );
        }
        Ok(())
    }

    fn duration(&self, field: &str, d: f64) -> Checked {
        within(field, d, self.min_duration_s, self.max_duration_s)
    }

    fn speed(&self, field: &str, v: f64) -> Checked {
        if !v.is_finite() {
            return refuse(
                RejectClass::NonFinite,
                format!("{field} = {v} is not finite"),
            );
        }
        if v > self.max_speed_m_s * (1.0 + TOL) {
            return refuse(
                RejectClass::VehicleLimit,
                format!(
                    "{field}: {v:.3} m/s exceeds max_speed_m_s = {}",
                    self.max_speed_m_s
                ),
            );
        }
        Ok(())
    }

    fn accel(&self, field: &str, a: f64) -> Checked {
        if !a.is_finite() {
            return refuse(
                RejectClass::NonFinite,
                format!("{field} = {a} is not finite"),
            );
        }
        if a > self.max_accel_m_s2 * (1.0 + TOL) {
            return refuse(
                RejectClass::VehicleLimit,
                format!(
                    "{field}: {a:.3} m/s² exceeds the vehicle's {:.3} m/s² (thrust)",
                    self.max_accel_m_s2
                ),
            );
        }
        Ok(())
    }

    /// A rest-to-rest line from `from` to `to` in `duration_s`.
    fn line(&self, kind: &str, from: [f64; 3], to: [f64; 3], duration_s: f64) -> Checked {
        self.duration(&format!("{kind}.duration_s"), duration_s)?;
        self.inside(&format!("{kind} target"), to)?;
        let d = (Vector3::from(to) - Vector3::from(from)).norm();
        self.speed(
            &format!("{kind} peak speed ({d:.3} m in {duration_s} s)"),
            LINE_PEAK_SPEED * d / duration_s,
        )?;
        self.accel(
            &format!("{kind} peak acceleration ({d:.3} m in {duration_s} s)"),
            LINE_PEAK_ACCEL * d / (duration_s * duration_s),
        )
    }

    /// `at_t` of a command: none, or a time in `[0, max_start_s]`.
    pub fn check_at(&self, at_t: Option<f64>) -> Checked {
        match at_t {
            None => Ok(()),
            Some(t) => within("at_t", t, 0.0, self.max_start_s),
        }
    }

    /// Check a command for a vehicle that is now at (or asked to be at)
    /// `from` (m).
    pub fn check(&self, cmd: &CommandKind, from: [f64; 3]) -> Checked {
        match cmd {
            CommandKind::Hover => Ok(()),
            CommandKind::Takeoff {
                height_m,
                duration_s,
            } => {
                within(
                    "takeoff.height_m",
                    *height_m,
                    0.0,
                    self.geofence.diagonal_m(),
                )?;
                let to = [from[0], from[1], from[2] + height_m];
                self.line("takeoff", from, to, *duration_s)
            }
            CommandKind::Land { duration_s } => {
                let to = [from[0], from[1], from[2].min(0.0)];
                self.duration("land.duration_s", *duration_s)?;
                let d = (from[2] - to[2]).abs();
                self.speed("land peak speed", LINE_PEAK_SPEED * d / duration_s)?;
                self.accel(
                    "land peak acceleration",
                    LINE_PEAK_ACCEL * d / (duration_s * duration_s),
                )
            }
            CommandKind::GoTo { p, yaw, duration_s } => {
                bounded("go_to.yaw", &[*yaw], 1e3)?;
                self.line("go_to", from, *p, *duration_s)
            }
            CommandKind::FollowTrajectory { trajectory } => self.trajectory(trajectory),
            CommandKind::Circle {
                center,
                radius_m,
                period_s,
                laps,
                ramp_s,
            } => self.circle(*center, *radius_m, *period_s, *laps, *ramp_s),
            CommandKind::FigureEight {
                center,
                size_m,
                period_s,
                laps,
                ramp_s,
            } => self.figure_eight(*center, *size_m, *period_s, *laps, *ramp_s),
            CommandKind::FlyWaypoints {
                waypoints,
                v_max_m_s,
                a_max_m_s2,
                max_thrust_fraction,
                refine_times: _,
            } => self.fly_waypoints(waypoints, *v_max_m_s, *a_max_m_s2, *max_thrust_fraction),
            CommandKind::Formation { .. } => self.formation(cmd),
            CommandKind::RollPass(r) => self.roll_pass(r),
        }
    }

    fn circle(&self, c: [f64; 3], r: f64, period_s: f64, laps: f64, ramp_s: f64) -> Checked {
        within("circle.radius_m", r, 0.0, self.geofence.diagonal_m())?;
        self.periodic("circle", c, [r, r], period_s, laps, ramp_s)?;
        let w = std::f64::consts::TAU / period_s;
        self.speed("circle speed", r * w)?;
        self.accel("circle centripetal acceleration", r * w * w)
    }

    fn figure_eight(
        &self,
        center: [f64; 3],
        size_m: [f64; 2],
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    ) -> Checked {
        let diag = self.geofence.diagonal_m();
        bounded("figure_eight.size_m", &size_m, diag)?;
        let [a, b] = size_m.map(f64::abs);
        self.periodic("figure_eight", center, [a, b], period_s, laps, ramp_s)?;
        // x = a sin(ωt), y = b sin(2ωt)
        let w = std::f64::consts::TAU / period_s;
        self.speed("figure_eight peak speed", (a * w).hypot(2.0 * b * w))?;
        self.accel(
            "figure_eight peak acceleration",
            (a * w * w).hypot(4.0 * b * w * w),
        )
    }

    fn fly_waypoints(
        &self,
        waypoints: &[CommandWaypoint],
        v_max_m_s: f64,
        a_max_m_s2: f64,
        max_thrust_fraction: Option<f64>,
    ) -> Checked {
        if waypoints.is_empty() || waypoints.len() > MAX_WAYPOINTS {
            return refuse(
                RejectClass::TooLarge,
                format!(
                    "fly_waypoints: {} waypoints (1..={MAX_WAYPOINTS})",
                    waypoints.len()
                ),
            );
        }
        for (i, w) in waypoints.iter().enumerate() {
            self.inside(&format!("fly_waypoints[{i}].p_m"), w.p_m)?;
            if let Some(y) = w.yaw_rad {
                bounded(&format!("fly_waypoints[{i}].yaw_rad"), &[y], 1e3)?;
            }
        }
        within("fly_waypoints.v_max_m_s", v_max_m_s, 0.0, f64::MAX)?;
        self.speed("fly_waypoints.v_max_m_s", v_max_m_s)?;
        within("fly_waypoints.a_max_m_s2", a_max_m_s2, 0.0, f64::MAX)?;
        self.accel("fly_waypoints.a_max_m_s2", a_max_m_s2)?;
        if let Some(f) = max_thrust_fraction {
            within("fly_waypoints.max_thrust_fraction", f, 0.0, 1.0)?;
        }
        Ok(())
    }

    fn formation(&self, cmd: &CommandKind) -> Checked {
        let CommandKind::Formation {
            scale_m,
            center_m,
            yaw_rad,
            aspect,
            corner,
            leaders,
            path_to_m,
            speed_m_s,
            ..
        } = cmd
        else {
            return Ok(());
        };
        self.inside("formation.center_m", *center_m)?;
        within(
            "formation.scale_m",
            *scale_m,
            0.0,
            self.geofence.diagonal_m(),
        )?;
        bounded("formation.yaw_rad", &[*yaw_rad], 1e3)?;
        bounded("formation.aspect", &[*aspect], 1e3)?;
        bounded("formation.corner", &[*corner], 1e3)?;
        if leaders.len() > MAX_LEADERS {
            return refuse(
                RejectClass::TooLarge,
                format!("formation: {} leaders (> {MAX_LEADERS})", leaders.len()),
            );
        }
        if let Some(to) = path_to_m {
            self.inside("formation.path_to_m", *to)?;
        }
        within("formation.speed_m_s", *speed_m_s, 0.0, f64::MAX)?;
        self.speed("formation.speed_m_s", *speed_m_s)
    }

    fn roll_pass(&self, r: &RollPass) -> Checked {
        self.inside("roll_pass.through_m", r.through_m)?;
        within("roll_pass.speed_m_s", r.speed_m_s, 0.0, f64::MAX)?;
        self.speed("roll_pass.speed_m_s", r.speed_m_s)?;
        within(
            "roll_pass.roll_rad",
            r.roll_rad,
            -std::f64::consts::PI,
            std::f64::consts::PI,
        )?;
        self.duration("roll_pass.rise_s", r.rise_s)?;
        self.duration("roll_pass.approach_s", r.approach_s)?;
        within("roll_pass.hold_s", r.hold_s, 0.0, self.max_duration_s)
    }

    /// The extremes of a periodic motion around `center` with half-extents
    /// `half_m` (x, y), its period, laps and ramp.
    fn periodic(
        &self,
        kind: &str,
        center: [f64; 3],
        half_m: [f64; 2],
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    ) -> Checked {
        self.inside(&format!("{kind}.center"), center)?;
        for (sx, sy) in [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)] {
            let p = [
                center[0] + sx * half_m[0],
                center[1] + sy * half_m[1],
                center[2],
            ];
            self.inside(&format!("{kind} extreme"), p)?;
        }
        self.duration(&format!("{kind}.period_s"), period_s)?;
        self.duration(&format!("{kind}.ramp_s"), ramp_s)?;
        if !laps.is_finite() {
            return refuse(RejectClass::NonFinite, format!("{kind}.laps = {laps}"));
        }
        if laps > MAX_LAPS {
            return refuse(
                RejectClass::TooLarge,
                format!("{kind}.laps = {laps} (> {MAX_LAPS})"),
            );
        }
        within(&format!("{kind}.laps"), laps, 0.0, MAX_LAPS)?;
        self.duration(
            &format!("{kind} duration (laps × period_s)"),
            laps * period_s,
        )
    }

    /// A trajectory: its size, its start time and duration, and at
    /// [`SAMPLES_PER_SEGMENT`] points per segment its position (flight
    /// volume), speed and thrust.
    pub fn trajectory(&self, tr: &Trajectory) -> Checked {
        if tr.segments.len() > MAX_SEGMENTS {
            return refuse(
                RejectClass::TooLarge,
                format!(
                    "follow_trajectory: {} segments (> {MAX_SEGMENTS})",
                    tr.segments.len()
                ),
            );
        }
        if let Some(i) = tr.segments.iter().position(|s| {
            [&s.x, &s.y, &s.z, &s.yaw]
                .iter()
                .any(|c| c.len() > swarm_proto::trajectory::MAX_COEFFS)
        }) {
            return refuse(
                RejectClass::TooLarge,
                format!(
                    "follow_trajectory segment {i}: more than {} coefficients",
                    swarm_proto::trajectory::MAX_COEFFS
                ),
            );
        }
        if let Err(e) = tr.validate() {
            let class = match e {
                swarm_proto::trajectory::TrajectoryError::TooManySegments(_) => {
                    RejectClass::TooLarge
                }
                _ => RejectClass::OutOfRange,
            };
            return refuse(class, format!("follow_trajectory: {e}"));
        }
        within("follow_trajectory.t0_s", tr.t0_s, 0.0, self.max_start_s)?;
        self.duration("follow_trajectory duration", tr.duration())?;
        let mut t = tr.t0_s;
        for (i, s) in tr.segments.iter().enumerate() {
            for k in 0..=SAMPLES_PER_SEGMENT {
                let f = s.eval_local(s.duration_s * k as f64 / SAMPLES_PER_SEGMENT as f64);
                let at = t + s.duration_s * k as f64 / SAMPLES_PER_SEGMENT as f64;
                let field = format!("follow_trajectory segment {i} at t = {at:.3} s");
                self.inside(&field, f.p.into())?;
                self.speed(&field, f.v.norm())?;
                let thrust = (f.a + Vector3::new(0.0, 0.0, G_M_S2)).norm();
                if thrust.is_nan() || thrust > self.max_thrust_accel_m_s2 * (1.0 + TOL) {
                    return refuse(
                        RejectClass::VehicleLimit,
                        format!(
                            "{field}: needs {thrust:.3} m/s² of thrust over mass, the vehicle has {:.3}",
                            self.max_thrust_accel_m_s2
                        ),
                    );
                }
            }
            t += s.duration_s;
        }
        Ok(())
    }

    /// An incident report.
    pub fn check_incident(&self, inc: &Incident) -> Checked {
        self.inside("incident.p_m", inc.p_m)?;
        self.inside("incident.building_min_m", inc.building_min_m)?;
        self.inside("incident.building_max_m", inc.building_max_m)?;
        if (0..3).any(|k| inc.building_min_m[k] > inc.building_max_m[k]) {
            return refuse(
                RejectClass::OutOfRange,
                format!(
                    "incident: building_min_m {:?} above building_max_m {:?}",
                    inc.building_min_m, inc.building_max_m
                ),
            );
        }
        within(
            "incident.standoff_m",
            inc.standoff_m,
            0.0,
            self.geofence.diagonal_m(),
        )?;
        within(
            "incident.altitude_m",
            inc.altitude_m,
            self.geofence.min_m[2],
            self.geofence.max_m[2],
        )?;
        within(
            "incident.radius_m",
            inc.radius_m,
            f64::MIN_POSITIVE,
            MAX_INCIDENT_RADIUS_M,
        )
    }

    /// A neighbour message received when the receiver's last sensor frame
    /// was at `now_s` (none before the first frame).
    pub fn check_neighbour(&self, m: &NeighbourState, now_s: Option<f64>) -> Checked {
        if let Err(e) = m.validate() {
            let class = match e {
                NeighbourError::NonFinite(_) => RejectClass::NonFinite,
                NeighbourError::SlotRange => RejectClass::OutOfRange,
                NeighbourError::TooLong => RejectClass::TooLarge,
            };
            return refuse(class, format!("neighbour: {e}"));
        }
        within("neighbour.t", m.t, 0.0, swarm_proto::plausible::MAX_TIME_S)?;
        if let Some(now) = now_s {
            if m.t > now + NEIGHBOUR_FUTURE_S {
                return refuse(
                    RejectClass::Future,
                    format!("neighbour.t = {} s, receiver at {now} s", m.t),
                );
            }
            if m.t < now - NEIGHBOUR_STALE_S {
                return refuse(
                    RejectClass::Stale,
                    format!("neighbour.t = {} s, receiver at {now} s", m.t),
                );
            }
        }
        let fence = self.geofence.grown(NEIGHBOUR_MARGIN_M);
        let near = |field: &str, p: [f64; 3]| -> Checked {
            if fence.contains(p) {
                Ok(())
            } else {
                refuse(
                    RejectClass::Geofence,
                    format!("{field} = {p:?} outside the flight volume"),
                )
            }
        };
        near("neighbour.p", m.p)?;
        let fast = 2.0 * self.max_speed_m_s;
        for (field, v) in [
            ("neighbour.v", m.v),
            ("neighbour.center_velocity", m.center_velocity),
        ] {
            if Vector3::from(v).norm() > fast {
                return refuse(
                    RejectClass::VehicleLimit,
                    format!("{field} = {v:?} faster than {fast} m/s"),
                );
            }
        }
        bounded(
            "neighbour.center_offset",
            &m.center_offset,
            fence.diagonal_m(),
        )?;
        bounded(
            "neighbour.center_acceleration",
            &m.center_acceleration,
            10.0 * self.max_thrust_accel_m_s2,
        )?;
        slot_error("neighbour.slot_error_m", m.slot_error_m, fence.diagonal_m())?;
        for e in &m.occupied {
            near("neighbour.occupied.p", e.p)?;
            within("neighbour.occupied.age_s", e.age_s, 0.0, self.max_start_s)?;
            within(
                "neighbour.occupied.best_age_s",
                e.best_age_s,
                0.0,
                self.max_start_s,
            )?;
            slot_error("neighbour.occupied.error_m", e.error_m, fence.diagonal_m())?;
        }
        Ok(())
    }
}

/// The order of sensor frames: each must be a later tick and time than the
/// last one accepted (`last`: its tick and time), and no more than
/// [`MAX_FRAME_GAP_S`] later.
pub fn check_frame_order(last: Option<(u64, f64)>, f: &SensorFrame) -> Checked {
    let Some((tick, t)) = last else {
        return Ok(());
    };
    if f.tick <= tick || f.t < t {
        return refuse(
            RejectClass::Stale,
            format!(
                "sensor frame tick {} at {} s after tick {tick} at {t} s",
                f.tick, f.t
            ),
        );
    }
    let max_ticks = (MAX_FRAME_GAP_S / f.dt).ceil() as u64 + 1;
    if f.t - t > MAX_FRAME_GAP_S || f.tick - tick > max_ticks {
        return refuse(
            RejectClass::Future,
            format!(
                "sensor frame tick {} at {} s jumps from tick {tick} at {t} s",
                f.tick, f.t
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests;
