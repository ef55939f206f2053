//! SO(3) and unit-quaternion helpers: the only rotation module of the project.
//!
//! Conventions (CONTRACT.md): quaternions rotate **body to world**; on the
//! wire they are written scalar first (`q_wxyz = [w, x, y, z]`). Internally we
//! use `nalgebra::UnitQuaternion<f64>` (whose storage order is `[x, y, z, w]`,
//! which is why conversions go only through [`quat_from_wxyz`] and
//! [`quat_to_wxyz`]). Body angular velocity `ω` is expressed in the body
//! frame, so `q̇ = ½ q ⊗ (0, ω)` and `Ṙ = R ω̂`.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion, Vector3};

/// Skew-symmetric ("hat") matrix: `hat(a) b = a × b`.
#[inline]
pub fn hat(a: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -a.z, a.y, a.z, 0.0, -a.x, -a.y, a.x, 0.0)
}

/// Inverse of [`hat`] for a skew-symmetric matrix; for a general matrix it
/// returns the vee of its skew part `(M - Mᵀ)/2`.
#[inline]
pub fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        0.5 * (m[(2, 1)] - m[(1, 2)]),
        0.5 * (m[(0, 2)] - m[(2, 0)]),
        0.5 * (m[(1, 0)] - m[(0, 1)]),
    )
}

/// Quaternion from the contract's scalar-first array. The input is
/// normalised; a zero or non-finite quaternion yields `None`.
pub fn quat_from_wxyz(q: [f64; 4]) -> Option<UnitQuaternion<f64>> {
    let raw = Quaternion::new(q[0], q[1], q[2], q[3]);
    let n = raw.norm();
    if !n.is_finite() || n < 1e-12 {
        return None;
    }
    Some(UnitQuaternion::new_normalize(raw))
}

/// The contract's scalar-first array of a unit quaternion.
#[inline]
pub fn quat_to_wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Exponential map so(3) → SO(3) as a unit quaternion: rotation by
/// `|φ|` about `φ/|φ|` (Rodrigues). Exact for all angles, stable near zero.
#[inline]
pub fn exp(phi: &Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(*phi)
}

/// Logarithm map SO(3) → so(3): the rotation vector of `q`, with angle in
/// `[0, π]` (the shortest of `q` and `-q`).
#[inline]
pub fn log(q: &UnitQuaternion<f64>) -> Vector3<f64> {
    q.scaled_axis()
}

/// Rotation matrix of a unit quaternion.
#[inline]
pub fn rot(q: &UnitQuaternion<f64>) -> Matrix3<f64> {
    q.to_rotation_matrix().into_inner()
}

/// Unit quaternion of a rotation matrix (re-orthonormalised first).
pub fn quat_from_rot(r: &Matrix3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(r))
}

/// Z-Y-X (yaw-pitch-roll) Euler angles `(roll φ, pitch θ, yaw ψ)` of `q`,
/// with `R = Rz(ψ) Ry(θ) Rx(φ)`.
#[inline]
pub fn euler_rpy(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    q.euler_angles()
}

/// Quaternion from roll, pitch, yaw with `R = Rz(ψ) Ry(θ) Rx(φ)`.
#[inline]
pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll, pitch, yaw)
}

/// Yaw angle ψ of a rotation: heading of the body x axis projected on the
/// horizontal plane (well defined unless the body x axis is vertical).
#[inline]
pub fn yaw_of(q: &UnitQuaternion<f64>) -> f64 {
    let bx = q * Vector3::x();
    bx.y.atan2(bx.x)
}

/// Time derivative of a quaternion for body angular velocity `w`:
/// `q̇ = ½ q ⊗ (0, ω)`, returned as a raw (non-unit) quaternion.
#[inline]
pub fn quat_dot(q: &Quaternion<f64>, w: &Vector3<f64>) -> Quaternion<f64> {
    q * Quaternion::from_imag(*w) * 0.5
}

/// The geometric attitude error of Lee, Leok & McClamroch (2010), eq. (10):
/// `e_R = ½ (R_dᵀ R − Rᵀ R_d)^∨`.
#[inline]
pub fn attitude_error(r: &Matrix3<f64>, r_d: &Matrix3<f64>) -> Vector3<f64> {
    let m = r_d.transpose() * r - r.transpose() * r_d;
    // vee of a skew matrix, times ½
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)]) * 0.5
}

/// The attitude error function of Lee et al. (2010):
/// `Ψ(R, R_d) = ½ tr(I − R_dᵀ R)`, in `[0, 2]`. The SE(3) controller's
/// almost-global basin is `Ψ < 2`.
#[inline]
pub fn attitude_error_function(r: &Matrix3<f64>, r_d: &Matrix3<f64>) -> f64 {
    0.5 * (3.0 - (r_d.transpose() * r).trace())
}

/// Wrap an angle to `(-π, π]`.
#[inline]
pub fn wrap_pi(a: f64) -> f64 {
    let two_pi = std::f64::consts::TAU;
    let mut x = (a + std::f64::consts::PI).rem_euclid(two_pi) - std::f64::consts::PI;
    if x <= -std::f64::consts::PI {
        x += two_pi;
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn v3() -> impl Strategy<Value = Vector3<f64>> {
        (-3.0..3.0f64, -3.0..3.0f64, -3.0..3.0f64).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    proptest! {
        #[test]
        fn hat_is_cross_product(a in v3(), b in v3()) {
            prop_assert!((hat(&a) * b - a.cross(&b)).norm() < 1e-12);
            prop_assert!((vee(&hat(&a)) - a).norm() < 1e-12);
        }

        #[test]
        fn exp_log_round_trip(phi in v3()) {
            prop_assume!(phi.norm() < std::f64::consts::PI - 1e-6);
            prop_assert!((log(&exp(&phi)) - phi).norm() < 1e-9);
        }

        #[test]
        fn wxyz_round_trip(phi in v3()) {
            let q = exp(&phi);
            let back = quat_from_wxyz(quat_to_wxyz(&q)).unwrap();
            prop_assert!(q.angle_to(&back) < 1e-12);
        }

        #[test]
        fn rpy_round_trip(r in -3.0..3.0f64, p in -1.5..1.5f64, y in -3.0..3.0f64) {
            let q = from_rpy(r, p, y);
            let (r2, p2, y2) = euler_rpy(&q);
            prop_assert!(wrap_pi(r - r2).abs() < 1e-9 && (p - p2).abs() < 1e-9 && wrap_pi(y - y2).abs() < 1e-9);
            prop_assert!(wrap_pi(yaw_of(&q) - y).abs() < 1e-9);
        }
    }

    #[test]
    fn scalar_first_order() {
        // 90° about z: w = cos 45°, z = sin 45°.
        let q = quat_from_wxyz([0.5f64.sqrt(), 0.0, 0.0, 0.5f64.sqrt()]).unwrap();
        let x_world = q * Vector3::x();
        assert!((x_world - Vector3::y()).norm() < 1e-12);
        assert!(quat_from_wxyz([0.0; 4]).is_none());
        assert!(quat_from_wxyz([f64::NAN, 0.0, 0.0, 0.0]).is_none());
    }

    #[test]
    fn quat_dot_matches_rotation_derivative() {
        // Ṙ = R ω̂ for body rates.
        let q = from_rpy(0.3, -0.2, 1.0);
        let w = Vector3::new(0.4, -1.1, 0.7);
        let h = 1e-6;
        let q2 = UnitQuaternion::new_normalize(q.into_inner() + quat_dot(q.quaternion(), &w) * h);
        let rdot = (rot(&q2) - rot(&q)) / h;
        assert!((rdot - rot(&q) * hat(&w)).norm() < 1e-5);
    }

    #[test]
    fn attitude_error_small_angle_is_rotation_vector() {
        let r_d = rot(&from_rpy(0.1, 0.2, -0.3));
        let delta = Vector3::new(1e-4, -2e-4, 3e-4);
        let r = r_d * rot(&exp(&delta));
        assert!((attitude_error(&r, &r_d) - delta).norm() < 1e-10);
        assert!(attitude_error_function(&r_d, &r_d).abs() < 1e-15);
        let flipped = r_d * rot(&exp(&Vector3::new(std::f64::consts::PI, 0.0, 0.0)));
        assert!((attitude_error_function(&flipped, &r_d) - 2.0).abs() < 1e-12);
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
    }
}
