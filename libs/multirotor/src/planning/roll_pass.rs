//! Passing a slot by rolling: the "gather momentum, then twist" manoeuvre of
//! the course notes (sequential composition: trajectory controller →
//! attitude-only controller → recovery), after Mellinger, Michael & Kumar,
//! "Trajectory generation and control for precise aggressive maneuvers with
//! quadrotors" (IJRR 2012): an approach trajectory brings the vehicle to an
//! entry state; an attitude segment rolls it about the direction of travel
//! to `Φ`, holds, and rolls back, with a planned collective thrust and no
//! position loop; the supervisor then recovers to hover.
//!
//! # Attitude segment
//!
//! With heading `ψ` (direction of travel `d = (cos ψ, sin ψ, 0)`) and roll
//! `φ(t)`, `R_d(t) = R_z(ψ) R_x(φ(t))`, so the body rate is `ω_d = (φ̇, 0, 0)`
//! and `ω̇_d = (φ̈, 0, 0)`. The roll follows the quintic smoothstep
//! `β(u) = 10u³ − 15u⁴ + 6u⁵` up over `rise_s`, holds `Φ` for `hold_s` and
//! comes back symmetrically (`φ`, `φ̇`, `φ̈` continuous, zero at both ends);
//! the peak roll acceleration is `(10/√3) Φ / rise²`.
//!
//! Rotor thrusts are non-negative, so a roll moment `M_x = J_xx φ̈` needs a
//! collective thrust of at least `|M_x| / y_max` (`y_max` the largest lateral
//! rotor offset: all thrust on one side). The planned thrust is
//! `T(t) = max(T_floor, k_M J_xx |φ̈| / y_max)` with a margin `k_M` for the
//! feedback and a floor `T_floor` (a fraction of the weight) that keeps some
//! moment authority while the vehicle is on its side. Because the thrust is
//! small there, the flight is nearly ballistic and the lateral push of the
//! tilted thrust is small.
//!
//! # Entry state
//!
//! Under the plan the translation is open loop,
//! `p̈ = T(t)/m · R_d(t) e₃ − g e₃`, so with `V(t) = ∫₀ᵗ p̈` and
//! `D(t) = ∫₀ᵗ V` (integrated numerically) `p(t) = p_a + v_a t + D(t)`.
//! Asking for the pass state at the middle of the hold,
//! `t_c = rise + hold/2`: `p(t_c) = p_c` (the slot's centre) and
//! `v(t_c) = s d` (horizontal, speed `s`: the apex of the arc), gives
//! `v_a = s d − V(t_c)`, `p_a = p_c − v_a t_c − D(t_c)`, and the entry
//! acceleration is `a_a = (T(0)/m − g) e₃ = 0`. The approach is the
//! minimum-snap polynomial (one segment, closed form) from the hover point
//! at rest to `(p_a, v_a, a_a)` with zero jerk, so that the commanded thrust
//! is continuous at the switch.
//!
//! # Required roll
//!
//! A body box of half extents `(h_x, h_y, h_z)` rolled by `φ` about the
//! travel axis occupies `h_y |cos φ| + h_z |sin φ|` on each side of its
//! centre across the slot (the projection of an oriented box on a world
//! axis, the separating-axis radius used by the plant's contact check), so
//! a slot of width `w` is passed without contact only while
//! `h_y |cos φ| + h_z |sin φ| < w/2` (plus the lateral offset); see
//! [`min_roll_for_slot`].

use super::fly::rotor_check;
use super::{plan, BoundaryConditions, EndpointState, PlanError, PlanRequest, Waypoint};
use crate::control::AttitudeSetpoint;
use nalgebra::{Matrix3, Rotation3, Vector3};
use swarm_core::smoothstep::quintic;
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;
use swarm_proto::operator::RollPass;
use swarm_proto::trajectory::Trajectory;

/// Margin `k_M` of the planned thrust over the least that yields the planned roll moment.
pub const MOMENT_THRUST_MARGIN: f64 = 1.5;
/// Thrust floor during the attitude segment, as a fraction of the weight.
pub const THRUST_FLOOR_FRACTION: f64 = 0.2;
/// Integration step of the open-loop prediction, s.
const PREDICTION_DT_S: f64 = 1e-4;

/// Why a roll pass cannot be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RollPassError {
    #[error("roll_pass: {0}")]
    Invalid(String),
    #[error("roll_pass approach: {0}")]
    Plan(#[from] PlanError),
    #[error("roll_pass: the {what} needs rotor thrusts in [{min_n:.3}, {max_n:.3}] N, outside the vehicle's [0, {limit_n:.3}] N")]
    RotorLimits {
        what: &'static str,
        min_n: f64,
        max_n: f64,
        limit_n: f64,
    },
}

/// The planned attitude segment (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSegment {
    /// Start (simulation time), s.
    pub t0_s: f64,
    pub heading_rad: f64,
    pub roll_rad: f64,
    pub rise_s: f64,
    pub hold_s: f64,
    pub mass_kg: f64,
    /// `T_floor`, N.
    pub thrust_floor_n: f64,
    /// `k_M J_xx / y_max`: thrust per unit roll acceleration, N s².
    pub thrust_per_roll_acc: f64,
    /// Planned entry position and velocity (world), m and m/s.
    pub entry_p: Vector3<f64>,
    pub entry_v: Vector3<f64>,
}

/// `β`, `β'`, `β''` of the quintic smoothstep on `[0, 1]`.
fn smoothstep(u: f64) -> [f64; 3] {
    let [_, b, db, ddb, _] = quintic(u);
    [b, db, ddb]
}

impl AttitudeSegment {
    pub fn duration_s(&self) -> f64 {
        2.0 * self.rise_s + self.hold_s
    }

    pub fn t_end_s(&self) -> f64 {
        self.t0_s + self.duration_s()
    }

    /// Time of the pass (middle of the hold) after `t0_s`, s.
    pub fn pass_offset_s(&self) -> f64 {
        self.rise_s + 0.5 * self.hold_s
    }

    /// `(φ, φ̇, φ̈)` at `τ = t − t0` (clamped to the segment).
    pub fn roll(&self, tau: f64) -> [f64; 3] {
        let (r, phi) = (self.rise_s, self.roll_rad);
        let d = self.duration_s();
        if tau <= r {
            let [b, db, ddb] = smoothstep(tau / r);
            [phi * b, phi * db / r, phi * ddb / (r * r)]
        } else if tau < d - r {
            [phi, 0.0, 0.0]
        } else {
            let [b, db, ddb] = smoothstep((d - tau) / r);
            [phi * b, -phi * db / r, phi * ddb / (r * r)]
        }
    }

    /// The thrust base `T_b(τ)`: the weight at both ends, blended down to
    /// `T_floor` over the roll-up and back over the roll-down, N.
    fn thrust_base_n(&self, tau: f64) -> f64 {
        let weight = self.mass_kg * G;
        let d = self.duration_s();
        let [b, _, _] = smoothstep(tau.min(d - tau) / self.rise_s);
        weight + (self.thrust_floor_n - weight) * b
    }

    /// Planned collective thrust at `τ`, N.
    pub fn thrust_n(&self, tau: f64) -> f64 {
        let [_, _, ddphi] = self.roll(tau);
        self.thrust_base_n(tau)
            .max(self.thrust_per_roll_acc * ddphi.abs())
    }

    /// `R_d = R_z(ψ) R_x(φ)`.
    pub fn rotation(&self, phi: f64) -> Matrix3<f64> {
        (Rotation3::from_axis_angle(&Vector3::z_axis(), self.heading_rad)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), phi))
        .into_inner()
    }

    /// The setpoint of the attitude controller at simulation time `t`.
    pub fn setpoint(&self, t: f64) -> AttitudeSetpoint {
        let tau = (t - self.t0_s).clamp(0.0, self.duration_s());
        let [phi, dphi, ddphi] = self.roll(tau);
        AttitudeSetpoint {
            r_des: self.rotation(phi),
            w_des: Vector3::new(dphi, 0.0, 0.0),
            dw_des: Vector3::new(ddphi, 0.0, 0.0),
            thrust_n: self.thrust_n(tau),
        }
    }

    /// Open-loop acceleration `T/m R_d e₃ − g e₃` at `τ`.
    fn acceleration(&self, tau: f64) -> Vector3<f64> {
        let [phi, _, _] = self.roll(tau);
        self.rotation(phi).column(2) * (self.thrust_n(tau) / self.mass_kg)
            - Vector3::new(0.0, 0.0, G)
    }

    /// `(D(τ), V(τ))`: the open-loop displacement and velocity change from
    /// the entry state after `τ` (RK4 on `p̈ = a(t)`, which is exact per
    /// step for the double integral of a smooth `a`).
    pub fn displacement(&self, tau: f64) -> (Vector3<f64>, Vector3<f64>) {
        let n = (tau / PREDICTION_DT_S).ceil().max(1.0) as usize;
        let h = tau / n as f64;
        let (mut d, mut v) = (Vector3::zeros(), Vector3::zeros());
        for k in 0..n {
            let t = k as f64 * h;
            let (a0, a1, a2) = (
                self.acceleration(t),
                self.acceleration(t + 0.5 * h),
                self.acceleration(t + h),
            );
            d += v * h + (a0 + a1 * 2.0) * (h * h / 6.0);
            v += (a0 + a1 * 4.0 + a2) * (h / 6.0);
        }
        (d, v)
    }

    /// Predicted (open-loop) position and velocity at simulation time `t`.
    pub fn predicted(&self, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let tau = (t - self.t0_s).clamp(0.0, self.duration_s());
        let (d, v) = self.displacement(tau);
        (self.entry_p + self.entry_v * tau + d, self.entry_v + v)
    }
}

/// A planned roll pass: the approach trajectory and the attitude segment
/// that starts where it ends.
#[derive(Debug, Clone, PartialEq)]
pub struct RollPassPlan {
    pub approach: Trajectory,
    pub attitude: AttitudeSegment,
}

/// The smallest roll `φ ∈ [0, π/2]` at which a body box of half extents
/// `half_y` (across the slot when level) and `half_z` (height) fits a slot
/// of half width `half_w` centred on it: `half_y cos φ + half_z sin φ ≤
/// half_w`. `None` if it does not fit even at 90° (`half_z ≥ half_w`);
/// 0 if it fits level.
pub fn min_roll_for_slot(half_y: f64, half_z: f64, half_w: f64) -> Option<f64> {
    if half_y <= half_w {
        return Some(0.0);
    }
    if half_z >= half_w {
        return None;
    }
    // h_y cos φ + h_z sin φ = ρ cos(φ − α), ρ = √(h_y² + h_z²), α = atan2(h_z, h_y);
    // it decreases on [α, π/2], so φ = α + acos(w/ρ)
    let rho = half_y.hypot(half_z);
    Some(half_z.atan2(half_y) + (half_w / rho).acos())
}

/// Plan a roll pass from a hover point `(p0, yaw0)` at rest, starting at
/// simulation time `t0` (see the module documentation).
pub fn plan_roll_pass(
    p0: Vector3<f64>,
    yaw0: f64,
    t0: f64,
    cmd: &RollPass,
    params: &MultirotorParams,
) -> Result<RollPassPlan, RollPassError> {
    let bad = |m: String| Err(RollPassError::Invalid(m));
    for (name, v) in [
        ("speed_m_s", cmd.speed_m_s),
        ("rise_s", cmd.rise_s),
        ("approach_s", cmd.approach_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return bad(format!("{name} must be > 0, got {v}"));
        }
    }
    if !(cmd.hold_s.is_finite() && cmd.hold_s >= 0.0) {
        return bad(format!("hold_s must be >= 0, got {}", cmd.hold_s));
    }
    if !(cmd.roll_rad.is_finite() && cmd.roll_rad.abs() <= std::f64::consts::PI) {
        return bad(format!(
            "roll_rad must be in [-pi, pi], got {}",
            cmd.roll_rad
        ));
    }
    let pc = Vector3::from(cmd.through_m);
    if !pc.iter().all(|x| x.is_finite()) {
        return bad("through_m must be finite".into());
    }
    let horizontal = Vector3::new(pc.x - p0.x, pc.y - p0.y, 0.0);
    if horizontal.norm() < 1e-6 {
        return bad("through_m must not be straight above or below the hover point".into());
    }
    let dir = horizontal.normalize();
    let y_max = params
        .rotors
        .iter()
        .map(|r| r.position_m[1].abs())
        .fold(0.0, f64::max);
    if y_max <= 0.0 {
        return bad("the vehicle has no lateral rotor offset".into());
    }
    let mut att = AttitudeSegment {
        t0_s: t0 + cmd.approach_s,
        heading_rad: dir.y.atan2(dir.x),
        roll_rad: cmd.roll_rad,
        rise_s: cmd.rise_s,
        hold_s: cmd.hold_s,
        mass_kg: params.mass_kg,
        thrust_floor_n: THRUST_FLOOR_FRACTION * params.mass_kg * G,
        thrust_per_roll_acc: MOMENT_THRUST_MARGIN * params.inertia_kg_m2[0] / y_max,
        entry_p: Vector3::zeros(),
        entry_v: Vector3::zeros(),
    };
    // The attitude segment's peak rotor thrust: all of T on one side.
    let peak_thrust = (0..=200)
        .map(|k| att.thrust_n(att.duration_s() * k as f64 / 200.0))
        .fold(0.0, f64::max);
    let rotor_limit = params.k_eta_n_per_rad_s2 * params.rotor_speed_max_rad_s.powi(2);
    if peak_thrust / 2.0 > rotor_limit {
        return Err(RollPassError::RotorLimits {
            what: "attitude segment",
            min_n: 0.0,
            max_n: peak_thrust / 2.0,
            limit_n: rotor_limit,
        });
    }
    let tc = att.pass_offset_s();
    let (d, v) = att.displacement(tc);
    att.entry_v = dir * cmd.speed_m_s - v;
    att.entry_p = pc - att.entry_v * tc - d;
    let entry_a = att.acceleration(0.0);

    let mut start = Waypoint::new(p0.into());
    start.yaw_rad = Some(yaw0);
    let mut end = Waypoint::new(att.entry_p.into());
    // the heading, unwrapped to within π of the current yaw
    let dyaw = (att.heading_rad - yaw0 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    end.yaw_rad = Some(yaw0 + dyaw);
    let req = PlanRequest {
        waypoints: vec![start, end],
        segment_times_s: Some(vec![cmd.approach_s]),
        t0_s: t0,
        boundary: BoundaryConditions {
            start: EndpointState::default(),
            end: EndpointState {
                velocity_m_s: att.entry_v.into(),
                acceleration_m_s2: entry_a.into(),
                ..Default::default()
            },
        },
        ..Default::default()
    };
    let approach = plan(&req)?.trajectory;
    let check = rotor_check(&approach, params, 1e-3).map_err(|e| match e {
        super::FlyError::Plan(p) => RollPassError::Plan(p),
        other => RollPassError::Invalid(other.to_string()),
    })?;
    if !check.within_limits() {
        return Err(RollPassError::RotorLimits {
            what: "approach",
            min_n: check.min_rotor_thrust_n,
            max_n: check.max_rotor_thrust_n,
            limit_n: check.rotor_thrust_limit_n,
        });
    }
    Ok(RollPassPlan {
        approach,
        attitude: att,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};

    fn hummingbird() -> MultirotorParams {
        match VehicleSpec::resolve("hummingbird", &default_vehicle_dir()).unwrap() {
            VehicleSpec::Multirotor(m) => m,
            _ => unreachable!(),
        }
    }

    fn pass() -> RollPass {
        RollPass {
            through_m: [3.0, 0.0, 1.5],
            speed_m_s: 3.0,
            roll_rad: std::f64::consts::FRAC_PI_2,
            rise_s: 0.2,
            hold_s: 0.2,
            approach_s: 2.0,
        }
    }

    #[test]
    fn min_roll_solves_the_projection_equation() {
        let (hy, hz, hw) = (0.27, 0.04, 0.07);
        let phi = min_roll_for_slot(hy, hz, hw).unwrap();
        assert!((hy * phi.cos() + hz * phi.sin() - hw).abs() < 1e-12);
        assert!(phi > 80f64.to_radians() && phi < 90f64.to_radians());
        // more roll fits, less does not
        assert!(hy * (phi + 0.01).cos() + hz * (phi + 0.01).sin() < hw);
        assert!(hy * (phi - 0.01).cos() + hz * (phi - 0.01).sin() > hw);
        assert_eq!(min_roll_for_slot(0.05, 0.04, 0.07), Some(0.0));
        assert_eq!(min_roll_for_slot(0.27, 0.08, 0.07), None);
    }

    #[test]
    fn the_roll_profile_is_smooth_and_its_derivatives_agree() {
        let p = plan_roll_pass(
            Vector3::new(0.0, 0.0, 1.5),
            0.0,
            1.0,
            &pass(),
            &hummingbird(),
        )
        .unwrap();
        let a = p.attitude;
        assert_eq!(a.roll(0.0), [0.0, 0.0, 0.0]);
        assert!(a.roll(a.duration_s())[0].abs() < 1e-12);
        assert!((a.roll(a.pass_offset_s())[0] - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        let h = 1e-6;
        for k in 1..60 {
            let t = a.duration_s() * k as f64 / 60.0;
            let [_, d, dd] = a.roll(t);
            let num_d = (a.roll(t + h)[0] - a.roll(t - h)[0]) / (2.0 * h);
            let num_dd = (a.roll(t + h)[1] - a.roll(t - h)[1]) / (2.0 * h);
            assert!((d - num_d).abs() < 1e-5, "t {t}: {d} vs {num_d}");
            assert!((dd - num_dd).abs() < 1e-2, "t {t}: {dd} vs {num_dd}");
        }
    }

    #[test]
    fn the_open_loop_flight_passes_the_point_level_at_the_apex() {
        let params = hummingbird();
        let cmd = pass();
        let p = plan_roll_pass(Vector3::new(0.0, 0.0, 1.5), 0.0, 1.0, &cmd, &params).unwrap();
        let a = p.attitude;
        // the approach ends at the entry state, with the thrust of the segment's start
        let end = p.approach.eval(a.t0_s);
        assert!((end.p - a.entry_p).norm() < 1e-9);
        assert!((end.v - a.entry_v).norm() < 1e-9);
        let thrust = params.mass_kg * (end.a + Vector3::new(0.0, 0.0, G)).norm();
        assert!((thrust - a.thrust_n(0.0)).abs() < 1e-6, "{thrust}");
        // the prediction passes through_m at the pass time, horizontally at speed
        let (pc, vc) = a.predicted(a.t0_s + a.pass_offset_s());
        assert!((pc - Vector3::from(cmd.through_m)).norm() < 1e-6, "{pc}");
        assert!(
            (vc - Vector3::new(cmd.speed_m_s, 0.0, 0.0)).norm() < 1e-6,
            "{vc}"
        );
        // independent check of the prediction: explicit Euler with a fine step
        let (mut x, mut v) = (a.entry_p, a.entry_v);
        let n = 200_000;
        let h = a.pass_offset_s() / n as f64;
        for k in 0..n {
            let t = (k as f64 + 0.5) * h;
            v += a.acceleration(t) * h;
            x += v * h;
        }
        assert!((x - pc).norm() < 1e-4, "{x} vs {pc}");
        // the thrust is planned from the moment the roll needs
        let peak = (0..=400)
            .map(|k| a.thrust_n(a.duration_s() * k as f64 / 400.0))
            .fold(0.0, f64::max);
        let phi_dd = 10.0 / 3f64.sqrt() * cmd.roll_rad / (cmd.rise_s * cmd.rise_s);
        let y_max = params.rotors[0].position_m[1].abs();
        let want = MOMENT_THRUST_MARGIN * params.inertia_kg_m2[0] * phi_dd / y_max;
        assert!((peak - want).abs() < 0.01 * want, "{peak} vs {want}");
    }
}
