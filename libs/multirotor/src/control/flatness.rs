//! Differential flatness of the quadrotor (Mellinger & Kumar 2011, §III).
//!
//! The flat outputs `σ = (x, y, z, ψ)` and their derivatives (position up to
//! snap, yaw up to ψ̈) determine the whole state and the inputs. With
//! `m ẍ = f R e₃ − m g e₃` (world z-up) write `c = f/m` (mass-normalised
//! thrust) and `t = ẍ + g e₃ = c z_B`:
//!
//! * **attitude** — `z_B = t/‖t‖`, `x_C = [cos ψ, sin ψ, 0]`,
//!   `y_B = z_B × x_C / ‖z_B × x_C‖`, `x_B = y_B × z_B`, `R = [x_B y_B z_B]`
//!   (M&K eq. 6–8).
//! * **body rates from jerk** — differentiating `t = c z_B` with
//!   `ż_B = R(ω × e₃) = ω_y x_B − ω_x y_B`: `ċ = z_B·x⃛`,
//!   `h_ω = (x⃛ − ċ z_B)/c`, `ω_x = −h_ω·y_B`, `ω_y = h_ω·x_B` (M&K eq. 7
//!   rewritten for z-up). The yaw rate follows from differentiating the
//!   yaw constraint `y_B·x_C = 0` (exact for this construction; M&K's
//!   `ω_z = ψ̇ z_W·z_B` is the Z-X-Y Euler-angle form and only approximate
//!   here): `ω_z = (ω_x z_B·x_C + ψ̇ y_B·y_C) / (x_B·x_C)`, `y_C = e₃ × x_C`.
//! * **angular acceleration from snap** — differentiating once more,
//!   `z̈_B = R(ω×(ω×e₃)) + R(ω̇×e₃)`, so with
//!   `v = (x⁗ − 2ċ ż_B)/c − R(ω×(ω×e₃))`: `c̈ = c v·z_B`, `ω̇_x = −v·y_B`,
//!   `ω̇_y = v·x_B`, and from `d²/dt² (y_B·x_C) = 0`:
//!   `ω̇_z = (ω̇_x z_B·x_C + R(ω×(ω×e₂))·x_C + 2 R(ω×e₂)·ẋ_C + ψ̈ y_B·y_C) / (x_B·x_C)`.
//! * **inputs** — `f = m c` (and `ḟ`, `f̈`), `M = I ω̇ + ω × I ω` (Euler),
//!   rotor thrusts `A⁻¹ [f, M]`, rotor speeds `Ω_i = √(f_i / k_eta)`.
//!
//! **Singularities**: (1) free fall, `‖ẍ + g e₃‖ = 0` (no thrust direction);
//! (2) `z_B ∥ x_C` (the body z axis horizontal and pointing along the yaw
//! heading), where `‖z_B × x_C‖ = x_B·x_C = 0`. The inverse map (state →
//! yaw) also needs `y_B` not vertical, i.e. `z_B` not horizontal.
//! Errors are returned when the relevant quantity falls below
//! [`MIN_THRUST_ACC`] / [`MIN_YAW_CONDITION`].

use nalgebra::{Matrix3, Vector3};
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;
use swarm_proto::trajectory::FlatOutputs;

/// Smallest mass-normalised thrust `‖ẍ + g e₃‖` accepted, m/s².
pub const MIN_THRUST_ACC: f64 = 1e-6;
/// Smallest `‖z_B × x_C‖` (sine of the angle between body z and the yaw
/// heading) accepted.
pub const MIN_YAW_CONDITION: f64 = 1e-6;

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FlatnessError {
    #[error("free fall: the thrust direction is undefined (|a + g e3| = {0:e} m/s^2)")]
    FreeFall(f64),
    #[error("yaw singularity: body z axis parallel to the yaw heading (|z_B x x_C| = {0:e})")]
    YawSingular(f64),
    #[error("non-finite input")]
    NonFinite,
}

/// State and inputs that correspond to a set of flat outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlatState {
    /// Attitude, body → world.
    pub r: Matrix3<f64>,
    /// Body rates, body frame, rad/s.
    pub w: Vector3<f64>,
    /// Body angular acceleration, body frame, rad/s².
    pub w_dot: Vector3<f64>,
    /// Collective thrust, N, and its first two time derivatives.
    pub thrust_n: f64,
    pub thrust_dot_n_per_s: f64,
    pub thrust_ddot_n_per_s2: f64,
    /// Body moments `I ω̇ + ω × I ω`, N·m.
    pub moments: Vector3<f64>,
}

/// Pure kinematics of the flat map, per unit mass.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct FlatKinematics {
    pub r: Matrix3<f64>,
    pub w: Vector3<f64>,
    pub w_dot: Vector3<f64>,
    /// Mass-normalised thrust `c = f/m` and derivatives.
    pub c: f64,
    pub c_dot: f64,
    pub c_ddot: f64,
}

/// Attitude from a thrust direction and a yaw angle (M&K eq. 6–8).
pub(crate) fn attitude_from_thrust(
    t: &Vector3<f64>,
    yaw: f64,
) -> Result<Matrix3<f64>, FlatnessError> {
    let c = t.norm();
    if !c.is_finite() || !yaw.is_finite() {
        return Err(FlatnessError::NonFinite);
    }
    if c < MIN_THRUST_ACC {
        return Err(FlatnessError::FreeFall(c));
    }
    let zb = t / c;
    let xc = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let n = zb.cross(&xc);
    let nn = n.norm();
    if nn < MIN_YAW_CONDITION {
        return Err(FlatnessError::YawSingular(nn));
    }
    let yb = n / nn;
    let xb = yb.cross(&zb);
    Ok(Matrix3::from_columns(&[xb, yb, zb]))
}

/// Attitude, body rates and angular acceleration from the thrust
/// acceleration `t = ẍ + g e₃`, jerk, snap and yaw derivatives.
pub(crate) fn kinematics_from_thrust(
    t: &Vector3<f64>,
    jerk: &Vector3<f64>,
    snap: &Vector3<f64>,
    yaw: f64,
    yaw_rate: f64,
    yaw_acc: f64,
) -> Result<FlatKinematics, FlatnessError> {
    if !(jerk.iter().chain(snap.iter()).all(|x| x.is_finite())
        && yaw_rate.is_finite()
        && yaw_acc.is_finite())
    {
        return Err(FlatnessError::NonFinite);
    }
    let r = attitude_from_thrust(t, yaw)?;
    let (xb, yb, zb) = (
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    );
    let c = t.norm();
    let xc = Vector3::new(yaw.cos(), yaw.sin(), 0.0);
    let yc = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let den = xb.dot(&xc);
    let (zx, yy) = (zb.dot(&xc), yb.dot(&yc));

    // First derivative (jerk → ω).
    let c_dot = zb.dot(jerk);
    let h = (jerk - zb * c_dot) / c; // = ż_B
    let wx = -h.dot(&yb);
    let wy = h.dot(&xb);
    let wz = (wx * zx + yaw_rate * yy) / den;
    let w = Vector3::new(wx, wy, wz);

    // Second derivative (snap → ω̇).
    let e2 = Vector3::y();
    let e3 = Vector3::z();
    let q3 = r * w.cross(&w.cross(&e3));
    let v = (snap - h * (2.0 * c_dot)) / c - q3;
    let c_ddot = c * v.dot(&zb);
    let wdx = -v.dot(&yb);
    let wdy = v.dot(&xb);
    let yb_dot = r * w.cross(&e2);
    let q2 = r * w.cross(&w.cross(&e2));
    let xc_dot = yc * yaw_rate;
    let wdz = (wdx * zx + q2.dot(&xc) + 2.0 * yb_dot.dot(&xc_dot) + yaw_acc * yy) / den;
    Ok(FlatKinematics {
        r,
        w,
        w_dot: Vector3::new(wdx, wdy, wdz),
        c,
        c_dot,
        c_ddot,
    })
}

/// Flat outputs → attitude, body rates, angular acceleration, thrust and
/// its derivatives, moments (Mellinger & Kumar 2011, §III).
pub fn flat_to_state(
    flat: &FlatOutputs,
    mass_kg: f64,
    inertia: &Matrix3<f64>,
) -> Result<FlatState, FlatnessError> {
    let t = flat.a + Vector3::z() * G;
    let k = kinematics_from_thrust(&t, &flat.j, &flat.s, flat.yaw, flat.yaw_rate, flat.yaw_acc)?;
    let moments = inertia * k.w_dot + k.w.cross(&(inertia * k.w));
    Ok(FlatState {
        r: k.r,
        w: k.w,
        w_dot: k.w_dot,
        thrust_n: mass_kg * k.c,
        thrust_dot_n_per_s: mass_kg * k.c_dot,
        thrust_ddot_n_per_s2: mass_kg * k.c_ddot,
        moments,
    })
}

/// Flat outputs → feed-forward rotor speeds (unsaturated allocation, rotor
/// thrusts clipped at zero), rad/s, together with the state.
pub fn flat_to_rotor_speeds(
    flat: &FlatOutputs,
    params: &MultirotorParams,
) -> Result<([f64; 4], FlatState), FlatnessError> {
    let fs = flat_to_state(flat, params.mass_kg, &params.inertia())?;
    let a_inv = params
        .allocation_matrix()
        .try_inverse()
        .ok_or(FlatnessError::NonFinite)?;
    let f = a_inv * nalgebra::Vector4::new(fs.thrust_n, fs.moments.x, fs.moments.y, fs.moments.z);
    let k = params.k_eta_n_per_rad_s2;
    Ok(([0, 1, 2, 3].map(|i| (f[i].max(0.0) / k).sqrt()), fs))
}

/// The inverse map: position, velocity, attitude, body rates, thrust and its
/// derivatives and moments → flat outputs with derivatives up to snap and ψ̈.
///
/// `ẍ = c z_B − g e₃`, `x⃛ = ċ z_B + c ż_B`,
/// `x⁗ = c̈ z_B + 2ċ ż_B + c z̈_B` with `ω̇ = I⁻¹(M − ω × Iω)`; the yaw is
/// that of the construction above: `x_C ∝ ±(y_B × e₃)` with the sign of
/// `z_B·e₃` (so that `x_B·x_C > 0`), and `ψ̇`, `ψ̈` invert the `ω_z`, `ω̇_z`
/// formulas. Fails when `y_B` is vertical (body z horizontal) or the thrust
/// is zero.
pub fn state_to_flat(
    p: &Vector3<f64>,
    v: &Vector3<f64>,
    fs: &FlatState,
    mass_kg: f64,
    inertia: &Matrix3<f64>,
) -> Result<FlatOutputs, FlatnessError> {
    let r = fs.r;
    let w = fs.w;
    let c = fs.thrust_n / mass_kg;
    if !c.is_finite() || !r.iter().chain(w.iter()).all(|x| x.is_finite()) {
        return Err(FlatnessError::NonFinite);
    }
    if c.abs() < MIN_THRUST_ACC {
        return Err(FlatnessError::FreeFall(c.abs()));
    }
    let c_dot = fs.thrust_dot_n_per_s / mass_kg;
    let c_ddot = fs.thrust_ddot_n_per_s2 / mass_kg;
    let inv = inertia.try_inverse().ok_or(FlatnessError::NonFinite)?;
    let w_dot = inv * (fs.moments - w.cross(&(inertia * w)));
    let (xb, yb, zb) = (
        r.column(0).into_owned(),
        r.column(1).into_owned(),
        r.column(2).into_owned(),
    );
    let e2 = Vector3::y();
    let e3 = Vector3::z();
    let zb_dot = r * w.cross(&e3);
    let zb_ddot = r * w.cross(&w.cross(&e3)) + r * w_dot.cross(&e3);
    let a = zb * c - e3 * G;
    let j = zb * c_dot + zb_dot * c;
    let s = zb * c_ddot + zb_dot * (2.0 * c_dot) + zb_ddot * c;

    let n = yb.cross(&e3);
    let nn = n.norm();
    if nn < MIN_YAW_CONDITION {
        return Err(FlatnessError::YawSingular(nn));
    }
    let sign = if zb.z >= 0.0 { 1.0 } else { -1.0 };
    let xc = n * (sign / nn);
    let yaw = xc.y.atan2(xc.x);
    let yc = Vector3::new(-yaw.sin(), yaw.cos(), 0.0);
    let (den, zx, yy) = (xb.dot(&xc), zb.dot(&xc), yb.dot(&yc));
    let yaw_rate = (w.z * den - w.x * zx) / yy;
    let yb_dot = r * w.cross(&e2);
    let q2 = r * w.cross(&w.cross(&e2));
    let xc_dot = yc * yaw_rate;
    let yaw_acc = (w_dot.z * den - w_dot.x * zx - q2.dot(&xc) - 2.0 * yb_dot.dot(&xc_dot)) / yy;
    Ok(FlatOutputs {
        p: *p,
        v: *v,
        a,
        j,
        s,
        yaw,
        yaw_rate,
        yaw_acc,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use swarm_core::so3;

    fn inertia() -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(1.43e-5, 1.43e-5, 2.89e-5))
    }
    const M: f64 = 0.03;

    fn v3(r: f64) -> impl Strategy<Value = Vector3<f64>> {
        (-r..r, -r..r, -r..r).prop_map(|(a, b, c)| Vector3::new(a, b, c))
    }

    /// A random smooth trajectory: a quintic polynomial per axis (and a
    /// cubic in yaw), evaluated with all derivatives at `t`.
    fn poly_flat(
        cx: &[f64; 6],
        cy: &[f64; 6],
        cz: &[f64; 6],
        cyaw: &[f64; 4],
        t: f64,
    ) -> FlatOutputs {
        let d = |c: &[f64], k: usize| -> f64 {
            (k..c.len())
                .map(|i| {
                    let fall: f64 = (0..k).map(|m| (i - m) as f64).product();
                    c[i] * fall * t.powi((i - k) as i32)
                })
                .sum()
        };
        let v = |k: usize| Vector3::new(d(cx, k), d(cy, k), d(cz, k));
        FlatOutputs {
            p: v(0),
            v: v(1),
            a: v(2),
            j: v(3),
            s: v(4),
            yaw: d(cyaw, 0),
            yaw_rate: d(cyaw, 1),
            yaw_acc: d(cyaw, 2),
        }
    }

    fn coeffs6() -> impl Strategy<Value = [f64; 6]> {
        prop::array::uniform6(-1.0..1.0f64)
    }

    fn close(a: &FlatOutputs, b: &FlatOutputs, tol: f64) -> bool {
        (a.p - b.p).norm() < tol
            && (a.v - b.v).norm() < tol
            && (a.a - b.a).norm() < tol
            && (a.j - b.j).norm() < tol
            && (a.s - b.s).norm() < tol
            && so3::wrap_pi(a.yaw - b.yaw).abs() < tol
            && (a.yaw_rate - b.yaw_rate).abs() < tol
            && (a.yaw_acc - b.yaw_acc).abs() < tol
    }

    #[test]
    fn hover_is_level_at_weight() {
        let f = FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.0), 0.7);
        let s = flat_to_state(&f, M, &inertia()).unwrap();
        assert!((s.thrust_n - M * G).abs() < 1e-15);
        assert!(s.w.norm() < 1e-15 && s.moments.norm() < 1e-20);
        let q = so3::quat_from_rot(&s.r);
        assert!((so3::yaw_of(&q) - 0.7).abs() < 1e-12);
        assert!((s.r.column(2) - Vector3::z()).norm() < 1e-15);
    }

    #[test]
    fn singularities_are_reported() {
        let mut f = FlatOutputs::hold(Vector3::zeros(), 0.0);
        f.a = Vector3::new(0.0, 0.0, -G);
        assert!(matches!(
            flat_to_state(&f, M, &inertia()),
            Err(FlatnessError::FreeFall(_))
        ));
        // thrust along +x with yaw 0: z_B ∥ x_C
        f.a = Vector3::new(5.0, 0.0, -G);
        assert!(matches!(
            flat_to_state(&f, M, &inertia()),
            Err(FlatnessError::YawSingular(_))
        ));
        f.a = Vector3::new(f64::NAN, 0.0, 0.0);
        assert!(flat_to_state(&f, M, &inertia()).is_err());
    }

    #[test]
    fn yaw_rate_at_level_is_body_rate() {
        let mut f = FlatOutputs::hold(Vector3::zeros(), 0.3);
        f.yaw_rate = 1.5;
        f.yaw_acc = -0.4;
        let s = flat_to_state(&f, M, &inertia()).unwrap();
        assert!((s.w - Vector3::new(0.0, 0.0, 1.5)).norm() < 1e-12);
        assert!((s.w_dot - Vector3::new(0.0, 0.0, -0.4)).norm() < 1e-12);
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 512, failure_persistence: None, ..ProptestConfig::default() })]

        /// state → flat outputs → state (1e-9).
        #[test]
        fn state_flat_state_round_trip(
            phi in v3(1.2), yaw in -3.1..3.1f64, w in v3(6.0), mom in v3(2e-5),
            thrust in 0.2..2.0f64, td in -2.0..2.0f64, tdd in -20.0..20.0f64,
            p in v3(5.0), v in v3(3.0),
        ) {
            // attitude: a tilt (≤ 1.2 rad about a horizontal axis) composed with a
            // yaw; the conditioning degrades like 1/cos(tilt) towards the
            // yaw singularity (body z horizontal)
            prop_assume!(phi.xy().norm() <= 1.2);
            let tilt = so3::exp(&Vector3::new(phi.x, phi.y, 0.0));
            let r = so3::rot(&(so3::from_rpy(0.0, 0.0, yaw) * tilt));
            let fs = FlatState {
                r, w, w_dot: Vector3::zeros(),
                thrust_n: thrust * M * G, thrust_dot_n_per_s: td * M * G, thrust_ddot_n_per_s2: tdd * M * G,
                moments: mom,
            };
            let flat = state_to_flat(&p, &v, &fs, M, &inertia()).unwrap();
            let back = flat_to_state(&flat, M, &inertia()).unwrap();
            prop_assert!((back.r - fs.r).norm() < 1e-9, "R {} vs {}", back.r, fs.r);
            prop_assert!((back.w - fs.w).norm() < 1e-9, "w {} vs {}", back.w, fs.w);
            let j = inertia();
            let w_dot = j.try_inverse().unwrap() * (mom - w.cross(&(j * w)));
            prop_assert!((back.w_dot - w_dot).norm() < 1e-9 * (1.0 + w_dot.norm()), "{} vs {}", back.w_dot, w_dot);
            prop_assert!((back.moments - fs.moments).norm() < 1e-9 * (1e-5 + fs.moments.norm()));
            prop_assert!((back.thrust_n - fs.thrust_n).abs() < 1e-9);
            prop_assert!((back.thrust_dot_n_per_s - fs.thrust_dot_n_per_s).abs() < 1e-9);
            prop_assert!((back.thrust_ddot_n_per_s2 - fs.thrust_ddot_n_per_s2).abs() < 1e-9);
        }

        /// Random smooth trajectories: flat → state → flat (1e-9), and the
        /// forward map is consistent with the kinematics (Ṙ = R ω̂,
        /// d/dt ω = ω̇, d/dt f = ḟ) by central differences.
        #[test]
        fn smooth_trajectory_round_trip(cx in coeffs6(), cy in coeffs6(), cz in coeffs6(),
                                        cyaw in prop::array::uniform4(-1.0..1.0f64), t in 0.0..1.0f64) {
            let flat = poly_flat(&cx, &cy, &cz, &cyaw, t);
            // stay away from free fall (where every derivative blows up) and
            // from body z horizontal (where the inverse yaw map is singular):
            // tilt ≤ 1.2 rad as in the state → flat test
            let t_acc = flat.a + Vector3::z() * G;
            prop_assume!(t_acc.norm() > 2.0 && t_acc.z >= 1.2f64.cos() * t_acc.norm());
            let fs = flat_to_state(&flat, M, &inertia()).unwrap();
            let back = state_to_flat(&flat.p, &flat.v, &fs, M, &inertia()).unwrap();
            prop_assert!(close(&flat, &back, 1e-9), "{:?}\n{:?}", flat, back);

            let h = 1e-5;
            let sp = flat_to_state(&poly_flat(&cx, &cy, &cz, &cyaw, t + h), M, &inertia()).unwrap();
            let sm = flat_to_state(&poly_flat(&cx, &cy, &cz, &cyaw, t - h), M, &inertia()).unwrap();
            let r_dot = (sp.r - sm.r) / (2.0 * h);
            prop_assert!((r_dot - fs.r * so3::hat(&fs.w)).norm() < 1e-6 * (1.0 + fs.w.norm()));
            let w_dot = (sp.w - sm.w) / (2.0 * h);
            prop_assert!((w_dot - fs.w_dot).norm() < 1e-5 * (1.0 + fs.w_dot.norm()));
            let f_dot = (sp.thrust_n - sm.thrust_n) / (2.0 * h);
            prop_assert!((f_dot - fs.thrust_dot_n_per_s).abs() < 1e-7 * (1.0 + fs.thrust_dot_n_per_s.abs()));
            let f_ddot = (sp.thrust_dot_n_per_s - sm.thrust_dot_n_per_s) / (2.0 * h);
            prop_assert!((f_ddot - fs.thrust_ddot_n_per_s2).abs() < 1e-6 * (1.0 + fs.thrust_ddot_n_per_s2.abs()), "{} vs {}", f_ddot, fs.thrust_ddot_n_per_s2);
        }
    }
}
