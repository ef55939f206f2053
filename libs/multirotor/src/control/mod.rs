//! Quadrotor controllers and motor allocation (pure: no I/O, no clocks; the
//! caller passes the time step).
//!
//! Frames follow `docs/CONTRACT.md`: world z-up, body x forward / y left / z up,
//! rotors thrust along +z body, `q` rotates body to world, body rates `w` in
//! the body frame. All rotation algebra goes through [`swarm_core::so3`].
//!
//! * [`flatness`] — differential flatness (Mellinger & Kumar 2011): flat
//!   outputs ↔ attitude, body rates, angular acceleration, thrust, moments,
//!   rotor speeds.
//! * [`se3_control`] — geometric SE(3) tracking controller (Lee, Leok &
//!   McClamroch 2010) with flatness feed-forward; [`Se3Controller`] is what
//!   the node calls.
//! * [`motor_lag`] — [`MotorLagCompensator`]: predicts the rotor speeds from
//!   the agent's own command history and boosts the command so that the
//!   delivered rotor speeds follow a faster first-order response.
//! * [`allocation`] — prioritised motor allocation with saturation
//!   (thrust, then roll/pitch, then yaw).
//! * [`disturbance`] — external-force observer and integral action with
//!   anti-windup for the position loop (off by default).
//! * [`hover`] — linear near-hover controller; [`attitude`] — attitude-only
//!   controller and the recovery set-point; [`supervisor`] — sequential
//!   composition of `recover`, `hover` and `track` with stated domains.
//!
//! Typical use by the node, at a fixed control rate:
//! ```ignore
//! let mut ctl = Se3Controller::new(&params, Se3Gains::default())?;
//! let out = ctl.update(&state, &reference, dt);   // dt: s since last call
//! send(out.rotor_speeds);                          // rad/s, rotors as in the vehicle file
//! // or, with recovery and mode switching:
//! let mut sup = Supervisor::new(&params, SupervisorConfig::default())?;
//! let (out, mode) = sup.update(&state, Some(&reference), dt); // None: hold position
//! publish_mode(mode.as_str());                    // "recover" | "hover" | "track"
//! ```

pub mod allocation;
pub mod attitude;
pub mod disturbance;
pub mod flatness;
pub mod hover;
pub mod motor_lag;
pub mod se3_control;
pub mod supervisor;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

pub use allocation::{Allocation, Allocator};
pub use attitude::{
    recovery_target, AttitudeController, AttitudeGains, AttitudeSetpoint, AttitudeTarget,
    RecoveryConfig,
};
pub use disturbance::{DisturbanceConfig, ForceObserver, PositionIntegral};
pub use flatness::{flat_to_rotor_speeds, flat_to_state, state_to_flat, FlatState, FlatnessError};
pub use hover::{HoverController, HoverDomain, HoverGains};
pub use motor_lag::{MotorLagCompensator, MotorLagConfig};
pub use se3_control::{attitude_loop_margins, LoopMargins, Se3Controller, Se3Gains, WrenchCommand};
pub use supervisor::{se3_attitude_lyapunov, Mode, Supervisor, SupervisorConfig, TrackDomain};

/// The scenario's `[control]` table as the agents read it (defaults for
/// the keys it leaves out; unknown keys are errors).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ControlConfig {
    /// `[control.disturbance]`: the force observer and integral action.
    pub disturbance: DisturbanceConfig,
}

/// The vehicle state as the controller sees it (an estimate, or the true
/// state in simulation tests). Produced by the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Position of the centre of mass, world frame, m.
    pub p: Vector3<f64>,
    /// Velocity, world frame, m/s.
    pub v: Vector3<f64>,
    /// Attitude, body → world.
    pub q: UnitQuaternion<f64>,
    /// Body angular velocity, body frame, rad/s.
    pub w: Vector3<f64>,
}

impl VehicleState {
    /// At rest at `p` with heading `yaw` (level).
    pub fn at_rest(p: Vector3<f64>, yaw: f64) -> Self {
        Self {
            p,
            v: Vector3::zeros(),
            q: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            w: Vector3::zeros(),
        }
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.p.iter().all(|x| x.is_finite())
            && self.v.iter().all(|x| x.is_finite())
            && self.q.coords.iter().all(|x| x.is_finite())
            && self.w.iter().all(|x| x.is_finite())
    }
}

/// What a controller produced in one call.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlOutput {
    /// Rotor speed commands to send to the motors, rad/s (after allocation
    /// and motor-lag compensation), rotors numbered as in the vehicle file.
    pub rotor_speeds: [f64; 4],
    /// Desired collective thrust, N (before saturation).
    pub thrust_n: f64,
    /// Desired body moments, body frame, N·m (before saturation).
    pub moments: Vector3<f64>,
    /// Collective thrust and moments the allocation could honour
    /// `[T (N), Mx, My, Mz (N·m)]`.
    pub wrench_achieved: [f64; 4],
    /// Desired attitude (body → world rotation matrix).
    pub r_des: Matrix3<f64>,
    /// Desired body rates (feed-forward), rad/s, in the desired body frame.
    pub w_des: Vector3<f64>,
    /// Geometric attitude error `e_R` (Lee et al. 2010, eq. 10), rad.
    pub e_r: Vector3<f64>,
    /// Attitude error function `Ψ = ½ tr(I − R_dᵀ R)` in `[0, 2]`.
    pub psi: f64,
    /// Position error `p − p_d`, m.
    pub e_x: Vector3<f64>,
    /// True if the allocation had to clip thrust or scale moments.
    pub saturated: bool,
}

impl ControlOutput {
    /// The output for the wrench `w`, its allocation and the rotor speeds
    /// commanded after motor-lag compensation.
    pub fn new(w: &WrenchCommand, alloc: &Allocation, rotor_speeds: [f64; 4]) -> Self {
        Self {
            rotor_speeds,
            thrust_n: w.thrust_n,
            moments: w.moments,
            wrench_achieved: alloc.wrench,
            r_des: w.r_des,
            w_des: w.w_des,
            e_r: w.e_r,
            psi: w.psi,
            e_x: w.e_x,
            saturated: alloc.saturated(),
        }
    }
}

/// Errors building a controller.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    #[error("invalid gain {name}: {value} (must be finite and {rule})")]
    BadGain {
        name: &'static str,
        value: f64,
        rule: &'static str,
    },
    #[error("vehicle has {0} rotors; the controllers handle quadrotors only")]
    NotAQuadrotor(usize),
    #[error("the vehicle's allocation matrix is singular")]
    SingularAllocation,
}

/// Check that a gain is finite and positive (or non-negative).
pub(crate) fn check_gain(
    name: &'static str,
    value: f64,
    allow_zero: bool,
) -> Result<(), ControlError> {
    let ok = value.is_finite() && (value > 0.0 || (allow_zero && value == 0.0));
    if ok {
        Ok(())
    } else {
        Err(ControlError::BadGain {
            name,
            value,
            rule: if allow_zero { ">= 0" } else { "> 0" },
        })
    }
}
