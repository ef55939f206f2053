//! The differential-drive ground robot's onboard stack (report 001,
//! "LMECA2732 Robotics, group 5"), as pure modules: no I/O, no clocks, no
//! Zenoh; time and `dt` are passed in.
//!
//! * [`wheel_pi`] — wheel-speed PI with back-EMF compensation (report §3).
//! * [`odometry`] — midpoint odometry from encoder ticks (report §4.1).
//! * [`total`] — ToTal three-beacon triangulation, edge pairing and
//!   beacon association (report §4.2; Pierlot & Van Droogenbroeck 2014).
//! * [`ekf`] — EKF on (x, y, θ) fusing odometry and beacon bearings (§4.3).
//! * [`calibration`] — start-up calibration against the base walls (§7.1).
//! * [`navigation`] — rotate-then-drive point navigation (§5).
//! * [`astar`] — A* on a node graph (§6).
//! * [`opponent`] — opponent tracking and path blocking (§6.3).
//! * [`strategy`] — the game finite-state machine (§7.2).
//! * [`field`] — what the robot knows of the table.
//! * [`stack`] — everything wired together: the plant's sensor frame
//!   (encoder ticks and tower edges) in, motor voltages and the published
//!   `mode` out, at 1 kHz.
//!
//! Poses are [`swarm_core::geometry::Pose2`] (table frame); tower edges are
//! the wire's [`swarm_proto::plant_to_agent::TowerEdgeSample`], as the
//! plant sends them.

pub mod astar;
pub mod calibration;
pub mod ekf;
pub mod field;
pub mod navigation;
pub mod odometry;
pub mod opponent;
pub mod stack;
pub mod strategy;
pub mod total;
pub mod wheel_pi;

/// Distance between two points, m.
pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}
