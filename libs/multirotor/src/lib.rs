//! `swarm-multirotor`: guidance, navigation and control of one multirotor,
//! as pure modules (plain structs with `step`-style methods; no I/O, no
//! clocks, no Zenoh).
//!
//! * [`estimation`] — the multi-sensor Unscented Kalman Filter (IMU, motion
//!   capture, GPS, barometer at their own rates) and its health supervision;
//! * [`control`] — the linear hover controller, the geometric SE(3)
//!   controller, the attitude-only controller and the supervisor composing
//!   them, differential flatness, control allocation and motor-lag
//!   compensation;
//! * [`planning`] — minimum-snap trajectories as a constrained QP (Clarabel),
//!   time allocation, the roll pass through a slot;
//! * [`reference`] — what the vehicle tracks next, as one type (hold point,
//!   trajectory, periodic path, roll pass, formation slot) evaluated to one
//!   setpoint; the analytic periodic references (circle, figure eight).

pub mod control;
pub mod estimation;
pub mod planning;
pub mod reference;

/// All three components finite.
pub(crate) fn finite3(a: &[f64; 3]) -> bool {
    a.iter().all(|x| x.is_finite())
}
