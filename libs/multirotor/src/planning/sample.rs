//! Sampling of a trajectory for plotting and checks: time, position,
//! velocity, acceleration, yaw and the collective thrust the flatness map
//! requires, `T = m ‖a + g e_z‖` (Mellinger & Kumar 2011, §III).

use super::error::PlanError;
use serde::{Deserialize, Serialize};
use swarm_core::G;
use swarm_proto::trajectory::Trajectory;

/// Largest number of samples [`sample_trajectory`] returns.
pub const MAX_SAMPLES: usize = 1_000_000;

/// One sample of a trajectory.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrajectorySample {
    pub t_s: f64,
    pub p_m: [f64; 3],
    pub v_m_s: [f64; 3],
    pub a_m_s2: [f64; 3],
    pub yaw_rad: f64,
    /// `m ‖a + g e_z‖`, N.
    pub thrust_n: f64,
}

/// Samples every `dt_s` from `t0_s` to the end (the end included) for a
/// vehicle of mass `mass_kg`.
pub fn sample_trajectory(
    traj: &Trajectory,
    mass_kg: f64,
    dt_s: f64,
) -> Result<Vec<TrajectorySample>, PlanError> {
    if !(dt_s.is_finite() && dt_s > 0.0) {
        return Err(PlanError::InvalidRequest(
            "dt_s must be finite and > 0".into(),
        ));
    }
    if !(mass_kg.is_finite() && mass_kg > 0.0) {
        return Err(PlanError::InvalidRequest(
            "mass_kg must be finite and > 0".into(),
        ));
    }
    traj.validate()
        .map_err(|e| PlanError::InvalidRequest(format!("trajectory: {e}")))?;
    let duration = traj.duration();
    let steps = (duration / dt_s).ceil();
    if !steps.is_finite() || steps >= MAX_SAMPLES as f64 {
        return Err(PlanError::InvalidRequest(format!(
            "dt_s = {dt_s} s gives more than {MAX_SAMPLES} samples"
        )));
    }
    let steps = steps as usize;
    Ok((0..=steps)
        .map(|k| {
            let t = traj.t0_s + (k as f64 * dt_s).min(duration);
            let f = traj.eval(t);
            let thrust = mass_kg * (f.a + nalgebra::Vector3::new(0.0, 0.0, G)).norm();
            TrajectorySample {
                t_s: t,
                p_m: f.p.into(),
                v_m_s: f.v.into(),
                a_m_s2: f.a.into(),
                yaw_rad: f.yaw,
                thrust_n: thrust,
            }
        })
        .collect())
}
