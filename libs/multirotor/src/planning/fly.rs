//! Planning for the agent's "fly through these waypoints" command and the
//! plan's actuator check, shared by the agent and `swarm plan`.
//!
//! * [`plan_from_reference`] — a minimum-snap request that starts at the
//!   current reference point with its velocity, acceleration, jerk and yaw
//!   rate (so a plan issued while moving continues smoothly; at rest when
//!   hovering) and ends at rest at the last waypoint; then the
//!   [`rotor_check`] of the result.
//! * [`rotor_check`] — the feed-forward rotor thrusts the plan needs,
//!   through differential flatness (Mellinger & Kumar 2011 §III:
//!   `f = m‖a + g e₃‖`, `M = I ω̇ + ω × I ω`, rotor thrusts `A⁻¹ [f, M]`),
//!   sampled every `dt_s`, against `0 ≤ f_i ≤ k_η Ω_max²`. The collective
//!   thrust bound of the QP does not bound the individual rotors (the
//!   moments need differential thrust), so this is checked after planning.

use super::error::PlanError;
use super::min_snap::{BoundaryConditions, EndpointState, ThrustLimit};
use super::request::{plan, PlanRequest, PlanResult, Waypoint};
use crate::control::flatness::flat_to_state;
use nalgebra::Vector4;
use serde::{Deserialize, Serialize};
use swarm_core::vehicle::MultirotorParams;
use swarm_proto::operator::CommandWaypoint;
use swarm_proto::trajectory::{FlatOutputs, Trajectory};

/// Sample step of the rotor check done before flying a plan, s.
pub const ROTOR_CHECK_DT_S: f64 = 0.002;
/// A leading command waypoint closer than this to the start is dropped
/// (its yaw, if given, is kept for the start), m.
pub const SAME_POINT_M: f64 = 1e-3;

/// Peaks of the actuator demand of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RotorCheck {
    /// Largest collective thrust `m‖a + g e₃‖`, N.
    pub max_thrust_n: f64,
    /// The vehicle's `4 k_η Ω_max²`, N.
    pub thrust_limit_n: f64,
    /// Largest and smallest single-rotor thrust `A⁻¹[f, M]`, N (negative
    /// means the moments cannot be produced).
    pub max_rotor_thrust_n: f64,
    pub min_rotor_thrust_n: f64,
    /// `k_η Ω_max²` and `k_η Ω_min²`, N.
    pub rotor_thrust_limit_n: f64,
    pub rotor_thrust_floor_n: f64,
    /// Largest rotor speed `√(f_i/k_η)`, rad/s, and the limit `Ω_max`.
    pub max_rotor_speed_rad_s: f64,
    pub rotor_speed_max_rad_s: f64,
    /// Time of the largest rotor thrust, s (simulation time).
    pub t_max_s: f64,
}

impl RotorCheck {
    /// True if no sampled rotor thrust leaves `[k_η Ω_min², k_η Ω_max²]`.
    pub fn within_limits(&self) -> bool {
        self.max_rotor_thrust_n <= self.rotor_thrust_limit_n
            && self.min_rotor_thrust_n >= self.rotor_thrust_floor_n
            && self.max_thrust_n <= self.thrust_limit_n
    }
}

/// Why a "fly through waypoints" plan was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlyError {
    #[error(transparent)]
    Plan(#[from] PlanError),
    #[error(
        "rotor limit exceeded by the plan: rotor thrust {max_n:.4} N at t = {t_s:.3} s above \
         k_eta Ω_max² = {limit_n:.4} N (or a rotor thrust below its floor: min {min_n:.4} N); \
         lower v_max_m_s / a_max_m_s2 or set max_thrust_fraction"
    )]
    RotorLimit {
        max_n: f64,
        min_n: f64,
        limit_n: f64,
        t_s: f64,
    },
    #[error("flatness at t = {t_s:.3} s: {message}")]
    Flatness { t_s: f64, message: String },
}

/// Sample times `t0, t0 + dt, …, t_end` (the end included).
fn sample_times(traj: &Trajectory, dt_s: f64) -> impl Iterator<Item = f64> + '_ {
    let d = traj.duration();
    let n = (d / dt_s).ceil().max(1.0) as usize;
    (0..=n).map(move |k| traj.t0_s + (k as f64 * dt_s).min(d))
}

/// Feed-forward single-rotor thrusts `A⁻¹ [f, M]` for the flat outputs
/// `f` (unclipped: a negative entry is a moment the rotors cannot make), N.
pub fn rotor_thrusts(f: &FlatOutputs, params: &MultirotorParams) -> Result<[f64; 4], FlyError> {
    let a_inv = params
        .allocation_matrix()
        .try_inverse()
        .ok_or_else(|| PlanError::InvalidRequest("singular allocation matrix".into()))?;
    let fs =
        flat_to_state(f, params.mass_kg, &params.inertia()).map_err(|e| FlyError::Flatness {
            t_s: f64::NAN,
            message: e.to_string(),
        })?;
    let r = a_inv * Vector4::new(fs.thrust_n, fs.moments.x, fs.moments.y, fs.moments.z);
    Ok([r[0], r[1], r[2], r[3]])
}

/// The actuator demand of `traj` for `params`, sampled every `dt_s`.
pub fn rotor_check(
    traj: &Trajectory,
    params: &MultirotorParams,
    dt_s: f64,
) -> Result<RotorCheck, FlyError> {
    if !(dt_s.is_finite() && dt_s > 0.0) || traj.duration() / dt_s > 1e7 {
        return Err(PlanError::InvalidRequest(format!("rotor check step dt_s = {dt_s} s")).into());
    }
    traj.validate()
        .map_err(|e| PlanError::InvalidRequest(format!("trajectory: {e}")))?;
    let k = params.k_eta_n_per_rad_s2;
    let mut out = RotorCheck {
        max_thrust_n: 0.0,
        thrust_limit_n: params.max_thrust_n(),
        max_rotor_thrust_n: f64::NEG_INFINITY,
        min_rotor_thrust_n: f64::INFINITY,
        rotor_thrust_limit_n: k * params.rotor_speed_max_rad_s.powi(2),
        rotor_thrust_floor_n: k * params.rotor_speed_min_rad_s.powi(2),
        max_rotor_speed_rad_s: 0.0,
        rotor_speed_max_rad_s: params.rotor_speed_max_rad_s,
        t_max_s: traj.t0_s,
    };
    for t in sample_times(traj, dt_s) {
        let f = traj.eval(t);
        let rotors = rotor_thrusts(&f, params).map_err(|e| match e {
            FlyError::Flatness { message, .. } => FlyError::Flatness { t_s: t, message },
            other => other,
        })?;
        let thrust: f64 = rotors.iter().sum();
        out.max_thrust_n = out.max_thrust_n.max(thrust);
        for fi in rotors.iter() {
            if *fi > out.max_rotor_thrust_n {
                out.max_rotor_thrust_n = *fi;
                out.t_max_s = t;
            }
            out.min_rotor_thrust_n = out.min_rotor_thrust_n.min(*fi);
        }
    }
    out.max_rotor_speed_rad_s = (out.max_rotor_thrust_n.max(0.0) / k).sqrt();
    Ok(out)
}

/// Options of [`plan_from_reference`] (the fields of the agent command).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlyOptions {
    pub v_max_m_s: f64,
    pub a_max_m_s2: f64,
    /// Collective-thrust bound as a fraction of `4 k_η Ω_max²`.
    pub max_thrust_fraction: Option<f64>,
    pub refine_times: bool,
}

/// The planning request for flying from the reference state `start` at
/// simulation time `t0_s` through `waypoints`, ending at rest.
pub fn request_from_reference(
    start: &FlatOutputs,
    t0_s: f64,
    waypoints: &[CommandWaypoint],
    opts: &FlyOptions,
    params: &MultirotorParams,
) -> Result<PlanRequest, PlanError> {
    if waypoints.is_empty() {
        return Err(PlanError::InvalidRequest(
            "fly_waypoints needs at least one waypoint".into(),
        ));
    }
    let mut start_yaw = start.yaw;
    let mut rest = waypoints;
    let d0 = (nalgebra::Vector3::from(waypoints[0].p_m) - start.p).norm();
    if d0 < SAME_POINT_M && waypoints.len() > 1 {
        start_yaw = waypoints[0].yaw_rad.unwrap_or(start_yaw);
        rest = &waypoints[1..];
    }
    let mut wps = vec![Waypoint {
        p_m: start.p.into(),
        yaw_rad: Some(start_yaw),
        free: false,
    }];
    wps.extend(rest.iter().map(|w| Waypoint {
        p_m: w.p_m,
        yaw_rad: w.yaw_rad,
        free: false,
    }));
    let thrust = match opts.max_thrust_fraction {
        None => None,
        Some(f) if f.is_finite() && f > 0.0 && f <= 1.0 => {
            let full = ThrustLimit::from_vehicle(params);
            Some(ThrustLimit {
                max_thrust_n: full.max_thrust_n * f,
                ..full
            })
        }
        Some(f) => {
            return Err(PlanError::InvalidRequest(format!(
                "max_thrust_fraction must be in (0, 1], got {f}"
            )))
        }
    };
    Ok(PlanRequest {
        waypoints: wps,
        v_max_m_s: Some(opts.v_max_m_s),
        a_max_m_s2: Some(opts.a_max_m_s2),
        thrust,
        boundary: BoundaryConditions {
            start: EndpointState {
                velocity_m_s: start.v.into(),
                acceleration_m_s2: start.a.into(),
                jerk_m_s3: start.j.into(),
                yaw_rate_rad_s: start.yaw_rate,
            },
            end: EndpointState::default(),
        },
        refine_times: opts.refine_times,
        t0_s,
        ..PlanRequest::default()
    })
}

/// Plan a minimum-snap trajectory from `start` through `waypoints` and
/// check it against the rotor limits of `params`.
pub fn plan_from_reference(
    start: &FlatOutputs,
    t0_s: f64,
    waypoints: &[CommandWaypoint],
    opts: &FlyOptions,
    params: &MultirotorParams,
) -> Result<(PlanResult, RotorCheck), FlyError> {
    let req = request_from_reference(start, t0_s, waypoints, opts, params)?;
    let result = plan(&req)?;
    let check = rotor_check(&result.trajectory, params, ROTOR_CHECK_DT_S)?;
    if !check.within_limits() {
        return Err(FlyError::RotorLimit {
            max_n: check.max_rotor_thrust_n,
            min_n: check.min_rotor_thrust_n,
            limit_n: check.rotor_thrust_limit_n,
            t_s: check.t_max_s,
        });
    }
    Ok((result, check))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::allocation::tests::vehicle;
    use nalgebra::Vector3;

    fn wp(p: [f64; 3]) -> CommandWaypoint {
        CommandWaypoint {
            p_m: p,
            yaw_rad: None,
        }
    }

    #[test]
    fn hover_needs_the_hover_rotor_thrust() {
        let p = vehicle("crazyflie");
        let tr = Trajectory::line(0.0, Vector3::zeros(), Vector3::zeros(), 0.0, 1.0);
        let c = rotor_check(&tr, &p, 0.01).unwrap();
        let hover = p.mass_kg * swarm_core::G / 4.0;
        assert!((c.max_rotor_thrust_n - hover).abs() < 1e-12 * hover.max(1.0));
        assert!((c.min_rotor_thrust_n - hover).abs() < 1e-12 * hover.max(1.0));
        assert!((c.max_rotor_speed_rad_s - p.hover_rotor_speed()).abs() < 1e-6);
        assert!(c.within_limits());
    }

    #[test]
    fn plan_starts_on_the_moving_reference_and_ends_at_rest() {
        let p = vehicle("crazyflie");
        let start = FlatOutputs {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::new(0.5, 0.0, 0.0),
            a: Vector3::new(0.0, 0.3, 0.0),
            yaw: 0.4,
            ..Default::default()
        };
        let opts = FlyOptions {
            v_max_m_s: 2.0,
            a_max_m_s2: 3.0,
            max_thrust_fraction: Some(0.9),
            refine_times: false,
        };
        let wps = [wp([1.0, 0.5, 1.2]), wp([2.0, 0.0, 1.0])];
        let (r, check) = plan_from_reference(&start, 3.0, &wps, &opts, &p).unwrap();
        let tr = &r.trajectory;
        assert_eq!(tr.t0_s, 3.0);
        assert_eq!(tr.segments.len(), 2);
        let s = tr.segments[0].eval_local(0.0);
        assert!((s.p - start.p).norm() < 1e-9 && (s.v - start.v).norm() < 1e-9);
        assert!((s.a - start.a).norm() < 1e-9 && (s.yaw - 0.4).abs() < 1e-9);
        let e = tr.eval(tr.t_end());
        assert!((e.p - Vector3::new(2.0, 0.0, 1.0)).norm() < 1e-9);
        let last = tr.segments[1].eval_local(tr.segments[1].duration_s);
        assert!(last.v.norm() < 1e-9 && last.a.norm() < 1e-9);
        assert!(check.within_limits() && check.max_thrust_n <= 0.9 * check.thrust_limit_n + 1e-9);
    }

    #[test]
    fn a_leading_waypoint_at_the_start_is_dropped() {
        let p = vehicle("crazyflie");
        let start = FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.0);
        let opts = FlyOptions {
            v_max_m_s: 1.0,
            a_max_m_s2: 2.0,
            max_thrust_fraction: None,
            refine_times: false,
        };
        let wps = [wp([0.0, 0.0, 1.0]), wp([1.0, 0.0, 1.0])];
        let req = request_from_reference(&start, 0.0, &wps, &opts, &p).unwrap();
        assert_eq!(req.waypoints.len(), 2);
    }

    #[test]
    fn too_fast_a_start_is_refused_naming_the_velocity_bound() {
        let p = vehicle("crazyflie");
        let start = FlatOutputs {
            p: Vector3::new(0.0, 0.0, 1.0),
            v: Vector3::new(3.0, 0.0, 0.0),
            ..Default::default()
        };
        let opts = FlyOptions {
            v_max_m_s: 2.0,
            a_max_m_s2: 3.0,
            max_thrust_fraction: None,
            refine_times: false,
        };
        let e = plan_from_reference(&start, 0.0, &[wp([2.0, 0.0, 1.0])], &opts, &p)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("velocity bound") && e.contains("v_max_m_s"),
            "{e}"
        );
    }

    #[test]
    fn a_fast_yaw_spin_up_exceeds_the_rotor_limit() {
        // hover at 1 m with ψ = 500 τ² (ψ̈ = 1000 rad/s²): M_z = I_zz ψ̈ =
        // 2.89e-2 N·m needs ±M_z / (4 k_m/k_η) = ±0.213 N per rotor on top of
        // the hover share m g / 4 = 0.074 N, beyond k_η Ω_max² = 0.144 N
        let p = vehicle("crazyflie");
        let tr = Trajectory {
            t0_s: 0.0,
            segments: vec![swarm_proto::trajectory::Segment {
                duration_s: 0.1,
                x: vec![0.0],
                y: vec![0.0],
                z: vec![1.0],
                yaw: vec![0.0, 0.0, 500.0],
            }],
        };
        let c = rotor_check(&tr, &p, 0.01).unwrap();
        let spread =
            p.inertia_kg_m2[2] * 1000.0 / (4.0 * p.k_m_nm_per_rad_s2 / p.k_eta_n_per_rad_s2);
        let hover = p.mass_kg * swarm_core::G / 4.0;
        assert!((c.max_rotor_thrust_n - (hover + spread)).abs() < 1e-6 * spread);
        assert!(c.max_rotor_thrust_n > c.rotor_thrust_limit_n && c.min_rotor_thrust_n < 0.0);
        assert!(!c.within_limits());
    }
}
