//! The filter's model: nominal and error state, the `⊞`/`⊟` chart, the
//! IMU-driven process model and its discretised noise.
//!
//! # State
//!
//! Nominal state `x = (p, v, q, b_a, b_g, b_b)`: world position (m), world
//! velocity (m/s), attitude quaternion (body → world), accelerometer bias
//! (m/s², body), gyro bias (rad/s, body) and barometer bias (m). The error
//! state is 16-dimensional, ordered as the `IDX_*` constants:
//!
//! ```text
//! δx = [δp (3), δv (3), δθ (3), δb_a (3), δb_g (3), δb_b (1)]
//! p = p̂ + δp,  v = v̂ + δv,  q = q̂ ⊗ Exp(δθ),  b = b̂ + δb             (1)
//! ```
//!
//! **Attitude error parameterisation: the rotation vector δθ, applied on the
//! right (body frame).** Crassidis & Markley use generalised Rodrigues
//! parameters so that their sigma points never need a transcendental map;
//! here the rotation vector is preferred because (a) `Exp`/`Log` are exact and
//! available in `swarm_core::so3`, (b) the error covariance is then directly
//! in radians, i.e. in the same units as the motion-capture attitude noise, so
//! the mocap attitude residual `Log(q̂⁻¹ ⊗ q_m)` is linear in δθ with no
//! Jacobian scaling, and (c) it has no singularity below |δθ| = π (MRPs also
//! reach 2π, but Gibbs parameters blow up at π already). The price is that
//! sigma points must stay inside |δθ| < π: with the default UT scaling the
//! spread is √16·σ = 4σ, so attitude σ must stay below ~0.75 rad (see
//! [`UkfConfig::init`](super::UkfConfig::init)).
//!
//! # Process model (IMU as process input)
//!
//! For one step of length `Δt` with bias-corrected inputs `ω = ω_m − b_g`,
//! `f = f_m − b_a` (midpoint rule for attitude in the velocity increment):
//!
//! ```text
//! q⁺ = q ⊗ Exp(ω Δt)
//! a  = R(q ⊗ Exp(ω Δt/2)) f + g,     g = (0, 0, −9.81)
//! v⁺ = v + a Δt,   p⁺ = p + v Δt + ½ a Δt²,   biases constant            (2)
//! ```
//!
//! The process noise is additive (Julier & Uhlmann's non-augmented form).
//! `Q_d` is the discretisation of the continuous white noises — accelerometer
//! and gyro noise densities σ_a, σ_g and bias random walks σ_ba, σ_bg, σ_bb
//! — through the chains `p ← v ← b_a` and `θ ← b_g` of the error dynamics
//! `δv̇ = −R δb_a − R n_a`, `δθ̇ = −δb_g − n_g`: the leading terms of Van Loan's
//! (1978) series for each block,
//!
//! ```text
//! Q_pp = (σ_a² Δt³/3 + σ_ba² Δt⁵/20) I   Q_pv = (σ_a² Δt²/2 + σ_ba² Δt⁴/8) I
//! Q_vv = (σ_a² Δt + σ_ba² Δt³/3) I       Q_pba = −R σ_ba² Δt³/6   Q_vba = −R σ_ba² Δt²/2
//! Q_θθ = (σ_g² Δt + σ_bg² Δt³/3) I       Q_θbg = −σ_bg² Δt²/2 I                        (4)
//! Q_ba = σ_ba² Δt I,  Q_bg = σ_bg² Δt I,  Q_bb = σ_bb² Δt
//! ```
//!
//! (the `−R ⌊f⌋× δθ` and `−⌊ω⌋× δθ` couplings of the noise are dropped; they
//! contribute at relative order `|f| Δt` and `|ω| Δt`, i.e. < 5 % at 200 Hz).

use nalgebra::{Matrix3, Quaternion, SMatrix, SVector, UnitQuaternion, Vector3};
use swarm_core::so3;
use swarm_proto::plant_to_agent::ImuSample;

use super::UkfCore;

/// Error-state dimension.
pub const N: usize = 16;
/// Error-state index of δp.
pub const IDX_P: usize = 0;
/// Error-state index of δv.
pub const IDX_V: usize = 3;
/// Error-state index of δθ.
pub const IDX_TH: usize = 6;
/// Error-state index of δb_a.
pub const IDX_BA: usize = 9;
/// Error-state index of δb_g.
pub const IDX_BG: usize = 12;
/// Error-state index of δb_b.
pub const IDX_BB: usize = 15;

/// Error-state covariance.
pub type Cov = SMatrix<f64, N, N>;
/// Error-state vector.
pub type ErrVec = SVector<f64, N>;

/// `Exp(φ)` as a unit quaternion, with a Taylor series for |φ| < 0.01 rad
/// (truncation error < 3e-17) and `so3::exp` otherwise. A local helper:
/// `swarm_core::so3::exp` has no small-angle path, and this one removes the
/// sin/cos/sqrt from the per-sigma-point propagation.
#[inline]
pub fn exp_rv(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    let t2 = phi.norm_squared();
    if t2 < 1e-4 {
        // cos(θ/2) = 1 − θ²/8 + θ⁴/384 − …,  sin(θ/2)/θ = ½ − θ²/48 + θ⁴/3840 − …
        let w = 1.0 - t2 / 8.0 + t2 * t2 / 384.0;
        let k = 0.5 - t2 / 48.0 + t2 * t2 / 3840.0;
        UnitQuaternion::new_unchecked(Quaternion::new(w, phi.x * k, phi.y * k, phi.z * k))
    } else {
        so3::exp(phi)
    }
}

/// Nominal (full) state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NominalState {
    /// World position, m.
    pub p: Vector3<f64>,
    /// World velocity, m/s.
    pub v: Vector3<f64>,
    /// Attitude, body → world.
    pub q: UnitQuaternion<f64>,
    /// Accelerometer bias, m/s² (body).
    pub ba: Vector3<f64>,
    /// Gyro bias, rad/s (body).
    pub bg: Vector3<f64>,
    /// Barometer bias, m.
    pub bb: f64,
}

impl NominalState {
    /// A state at rest at the origin, level.
    pub fn identity() -> Self {
        Self {
            p: Vector3::zeros(),
            v: Vector3::zeros(),
            q: UnitQuaternion::identity(),
            ba: Vector3::zeros(),
            bg: Vector3::zeros(),
            bb: 0.0,
        }
    }

    /// `x ⊞ δx`, eq. (1).
    #[inline]
    pub fn boxplus(&self, d: &ErrVec) -> Self {
        Self {
            p: self.p + d.fixed_rows::<3>(IDX_P),
            v: self.v + d.fixed_rows::<3>(IDX_V),
            q: self.q * exp_rv(&d.fixed_rows::<3>(IDX_TH).into_owned()),
            ba: self.ba + d.fixed_rows::<3>(IDX_BA),
            bg: self.bg + d.fixed_rows::<3>(IDX_BG),
            bb: self.bb + d[IDX_BB],
        }
    }

    /// `self ⊟ base`: the δx with `base ⊞ δx = self`.
    #[inline]
    pub fn boxminus(&self, base: &Self) -> ErrVec {
        let mut d = ErrVec::zeros();
        d.fixed_rows_mut::<3>(IDX_P).copy_from(&(self.p - base.p));
        d.fixed_rows_mut::<3>(IDX_V).copy_from(&(self.v - base.v));
        d.fixed_rows_mut::<3>(IDX_TH)
            .copy_from(&so3::log(&(base.q.inverse() * self.q)));
        d.fixed_rows_mut::<3>(IDX_BA)
            .copy_from(&(self.ba - base.ba));
        d.fixed_rows_mut::<3>(IDX_BG)
            .copy_from(&(self.bg - base.bg));
        d[IDX_BB] = self.bb - base.bb;
        d
    }
}

/// One IMU reading as filter input.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuInput {
    /// Specific force, m/s², body.
    pub accel: Vector3<f64>,
    /// Angular rate, rad/s, body.
    pub gyro: Vector3<f64>,
}

impl ImuInput {
    #[inline]
    pub(super) fn lerp(&self, other: &Self, s: f64) -> Self {
        Self {
            accel: self.accel + (other.accel - self.accel) * s,
            gyro: self.gyro + (other.gyro - self.gyro) * s,
        }
    }
}

impl From<&ImuSample> for ImuInput {
    fn from(s: &ImuSample) -> Self {
        Self {
            accel: Vector3::from(s.accel),
            gyro: Vector3::from(s.gyro),
        }
    }
}

/// Squared process-noise densities.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct ProcessNoise {
    pub(super) a2: f64,
    pub(super) g2: f64,
    pub(super) ba2: f64,
    pub(super) bg2: f64,
    pub(super) bb2: f64,
}

impl UkfCore {
    /// Dynamics (2) for one sigma point.
    #[inline]
    pub(super) fn f(&self, x: &NominalState, u: &ImuInput, dt: f64) -> NominalState {
        let w = u.gyro - x.bg;
        let fb = u.accel - x.ba;
        let half = exp_rv(&(w * (0.5 * dt)));
        let q_mid = x.q * half;
        let a = q_mid * fb + self.gravity;
        NominalState {
            p: x.p + x.v * dt + a * (0.5 * dt * dt),
            v: x.v + a * dt,
            q: q_mid * half,
            ba: x.ba,
            bg: x.bg,
            bb: x.bb,
        }
    }

    /// Discretised process noise (4).
    pub(super) fn process_noise(&self, dt: f64) -> Cov {
        let n = &self.noise;
        let dt2 = dt * dt;
        let dt3 = dt2 * dt;
        let i3 = Matrix3::<f64>::identity();
        let r = so3::rot(&self.x.q);
        let mut q = Cov::zeros();
        let pp = n.a2 * dt3 / 3.0 + n.ba2 * dt3 * dt2 / 20.0;
        let pv = n.a2 * dt2 / 2.0 + n.ba2 * dt2 * dt2 / 8.0;
        let vv = n.a2 * dt + n.ba2 * dt3 / 3.0;
        let pba = r * (-n.ba2 * dt3 / 6.0);
        let vba = r * (-n.ba2 * dt2 / 2.0);
        let thth = n.g2 * dt + n.bg2 * dt3 / 3.0;
        let thbg = -n.bg2 * dt2 / 2.0;
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_P).copy_from(&(i3 * pp));
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_V).copy_from(&(i3 * pv));
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_P).copy_from(&(i3 * pv));
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_V).copy_from(&(i3 * vv));
        q.fixed_view_mut::<3, 3>(IDX_P, IDX_BA).copy_from(&pba);
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_P)
            .copy_from(&pba.transpose());
        q.fixed_view_mut::<3, 3>(IDX_V, IDX_BA).copy_from(&vba);
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_V)
            .copy_from(&vba.transpose());
        q.fixed_view_mut::<3, 3>(IDX_BA, IDX_BA)
            .copy_from(&(i3 * (n.ba2 * dt)));
        q.fixed_view_mut::<3, 3>(IDX_TH, IDX_TH)
            .copy_from(&(i3 * thth));
        q.fixed_view_mut::<3, 3>(IDX_TH, IDX_BG)
            .copy_from(&(i3 * thbg));
        q.fixed_view_mut::<3, 3>(IDX_BG, IDX_TH)
            .copy_from(&(i3 * thbg));
        q.fixed_view_mut::<3, 3>(IDX_BG, IDX_BG)
            .copy_from(&(i3 * (n.bg2 * dt)));
        q[(IDX_BB, IDX_BB)] = n.bb2 * dt;
        q
    }
}
