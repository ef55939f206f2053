//! Rigid-body multirotor model after RotorPy (Folk, Paulos & Kumar 2023,
//! `rotorpy/vehicles/multirotor.py`), integrated with fixed-step RK4.
//!
//! # Model
//! With `R = R(q)` (body → world), per rotor `i` at hub `r_i` (body frame):
//!
//! * local airspeed `v_i = Rᵀ (v − v_wind) + ω × r_i`;
//! * thrust `T_i = k_eta Ω_i² e_z` (body);
//! * with aero on, rotor drag and induced inflow, a force at the hub,
//!   `H_i = −Ω_i · diag(k_d, k_d, k_z) · v_i` (no parasitic frame drag, no
//!   translational lift, no blade flapping in our vehicle files);
//! * body force `F = Σ (T_i + H_i)`, body moment
//!   `M = Σ r_i × (T_i + H_i) + Σ dir_i k_m Ω_i² e_z`.
//!
//! Equations of motion (RotorPy `_s_dot_fn`):
//! `ṗ = v`, `v̇ = (R F + F_ext)/m + g` with `g = (0, 0, −G)`,
//! `q̇ = ½ q ⊗ (0, ω)`, `ω̇ = I⁻¹ (M − ω × I ω)`, and the first-order motor
//! lag `Ω̇_i = (Ω_cmd,i − Ω_i)/τ_m` with `Ω_cmd` clipped to
//! `[rotor_speed_min, rotor_speed_max]` (with the lag off, `Ω = Ω_cmd` at once).
//!
//! # Integration
//! One [`Multirotor::step`] is one classical RK4 step of `(p, v, q, ω)` with
//! the command held. The motor-lag ODE is linear and does not depend on the
//! rest of the state, so the rotor speeds are evaluated *exactly*,
//! `Ω(τ) = Ω_cmd + (Ω₀ − Ω_cmd) e^{−τ/τ_m}`, at the RK4 stage times
//! (0, dt/2, dt); this is the same as integrating the coupled 17-state
//! system with the motor states solved exactly. The quaternion is integrated
//! as a 4-vector and renormalised after every step (RotorPy renormalises
//! after each `solve_ivp` step); inside a step the rotation matrix is taken
//! of the normalised stage quaternion (as `scipy.spatial.transform` does).
//! RotorPy adds a `−(|q|²−1)·2q` stabilisation term to `q̇`; with the
//! per-step renormalisation it is below 1e-15 and is left out.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use swarm_core::so3;
use swarm_core::vehicle::MultirotorParams;
use swarm_core::G;

/// Gravity vector of the world frame (z up), m/s².
pub const GRAVITY: Vector3<f64> = Vector3::new(0.0, 0.0, -G);

/// Full state of one multirotor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MultirotorState {
    /// Position of the centre of mass, world frame, m.
    pub p: Vector3<f64>,
    /// Velocity, world frame, m/s.
    pub v: Vector3<f64>,
    /// Attitude, body → world.
    pub q: UnitQuaternion<f64>,
    /// Angular velocity, body frame, rad/s.
    pub w: Vector3<f64>,
    /// Actual rotor speeds, rad/s (the motor-lag states).
    pub rotor_speeds: [f64; 4],
}

impl MultirotorState {
    /// At rest at `p`, level, heading `yaw` (rad), rotors stopped.
    pub fn at_rest(p: Vector3<f64>, yaw: f64) -> Self {
        Self {
            p,
            v: Vector3::zeros(),
            q: UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw),
            w: Vector3::zeros(),
            rotor_speeds: [0.0; 4],
        }
    }

    /// At rest at `p`, level, heading `yaw`, every rotor at the hover speed
    /// `√(m G / (4 k_eta))`, so that thrust equals weight.
    pub fn hovering(params: &MultirotorParams, p: Vector3<f64>, yaw: f64) -> Self {
        let mut s = Self::at_rest(p, yaw);
        s.rotor_speeds = [params.hover_rotor_speed(); 4];
        s
    }

    /// True if every component is finite.
    pub fn is_finite(&self) -> bool {
        self.p.iter().all(|x| x.is_finite())
            && self.v.iter().all(|x| x.is_finite())
            && self.q.coords.iter().all(|x| x.is_finite())
            && self.w.iter().all(|x| x.is_finite())
            && self.rotor_speeds.iter().all(|x| x.is_finite())
    }
}

/// Model switches (RotorPy's `aero` flag and the motor dynamics).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ModelOptions {
    /// Rotor drag and induced inflow `H_i` on/off.
    pub aero: bool,
    /// First-order motor lag on/off (off: rotor speeds follow the clipped command at once).
    pub motor_lag: bool,
}

impl Default for ModelOptions {
    fn default() -> Self {
        Self {
            aero: true,
            motor_lag: true,
        }
    }
}

/// External influences held constant over a step.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Disturbance {
    /// Extra force at the centre of mass, world frame, N (e.g. ground reaction).
    pub force_world: Vector3<f64>,
    /// Wind velocity, world frame, m/s (enters the rotor airspeeds).
    pub wind_world: Vector3<f64>,
}

/// Time derivative of the rigid-body part of the state.
#[derive(Debug, Clone, Copy)]
struct Deriv {
    p: Vector3<f64>,
    v: Vector3<f64>,
    q: Quaternion<f64>,
    w: Vector3<f64>,
}

/// A multirotor model: parameters plus quantities precomputed for speed.
#[derive(Debug, Clone)]
pub struct Multirotor {
    params: MultirotorParams,
    options: ModelOptions,
    rotor_pos: [Vector3<f64>; 4],
    rotor_dir: [f64; 4],
    inertia: Vector3<f64>,
    inv_inertia: Vector3<f64>,
    inv_mass: f64,
}

impl Multirotor {
    /// Build the model. `params` should have passed
    /// [`MultirotorParams::validate`] (four rotors); missing rotors are
    /// treated as absent (zero position, no yaw moment) rather than panicking.
    pub fn new(params: MultirotorParams, options: ModelOptions) -> Self {
        let mut rotor_pos = [Vector3::zeros(); 4];
        let mut rotor_dir = [0.0; 4];
        for (i, r) in params.rotors.iter().take(4).enumerate() {
            rotor_pos[i] = Vector3::from(r.position_m);
            rotor_dir[i] = r.direction;
        }
        let inertia = Vector3::from(params.inertia_kg_m2);
        let inv_inertia = inertia.map(|x| 1.0 / x);
        let inv_mass = 1.0 / params.mass_kg;
        Self {
            params,
            options,
            rotor_pos,
            rotor_dir,
            inertia,
            inv_inertia,
            inv_mass,
        }
    }

    pub fn params(&self) -> &MultirotorParams {
        &self.params
    }

    /// Commanded rotor speeds clipped to `[rotor_speed_min, rotor_speed_max]`
    /// (a NaN command is treated as the minimum).
    pub fn clip_command(&self, cmd: &[f64; 4]) -> [f64; 4] {
        let (lo, hi) = (
            self.params.rotor_speed_min_rad_s,
            self.params.rotor_speed_max_rad_s,
        );
        cmd.map(|c| if c.is_nan() { lo } else { c.clamp(lo, hi) })
    }

    /// Body-frame force and moment (RotorPy `compute_body_wrench`) for rotor
    /// speeds `omega`, body airspeed `v_body = Rᵀ(v − wind)` and body rates `w`.
    #[inline]
    fn wrench(
        &self,
        omega: &[f64; 4],
        v_body: &Vector3<f64>,
        w: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let k_eta = self.params.k_eta_n_per_rad_s2;
        let k_m = self.params.k_m_nm_per_rad_s2;
        let k_d = self.params.k_d_kg_per_rad;
        let k_z = self.params.k_z_kg_per_rad;
        let mut f = Vector3::zeros();
        let mut m = Vector3::zeros();
        for ((&om, r), &dir) in omega.iter().zip(&self.rotor_pos).zip(&self.rotor_dir) {
            let mut fi = Vector3::new(0.0, 0.0, k_eta * om * om);
            if self.options.aero {
                // Local airspeed of hub i: v_i = v_body + ω × r_i.
                let vi = v_body + w.cross(r);
                fi -= Vector3::new(k_d * vi.x, k_d * vi.y, k_z * vi.z) * om;
            }
            f += fi;
            m += r.cross(&fi);
            m.z += dir * k_m * om * om;
        }
        (f, m)
    }

    #[inline]
    fn deriv(
        &self,
        p_v: (&Vector3<f64>, &Vector3<f64>),
        q: &Quaternion<f64>,
        w: &Vector3<f64>,
        omega: &[f64; 4],
        ext: &Disturbance,
    ) -> Deriv {
        let (_p, v) = p_v;
        let rmat = so3::rot(&UnitQuaternion::new_normalize(*q));
        let v_body = rmat.transpose() * (v - ext.wind_world);
        let (f, m) = self.wrench(omega, &v_body, w);
        let v_dot = (rmat * f + ext.force_world) * self.inv_mass + GRAVITY;
        let iw = self.inertia.component_mul(w);
        let w_dot = (m - w.cross(&iw)).component_mul(&self.inv_inertia);
        Deriv {
            p: *v,
            v: v_dot,
            q: so3::quat_dot(q, w),
            w: w_dot,
        }
    }

    /// Body-frame wrench `(F, M)` of state `s` (its actual rotor speeds, no wind).
    pub fn body_wrench(&self, s: &MultirotorState) -> (Vector3<f64>, Vector3<f64>) {
        self.body_wrench_with(s, &Vector3::zeros())
    }

    /// Body-frame wrench `(F, M)` of state `s` in wind `wind_world` (m/s).
    pub fn body_wrench_with(
        &self,
        s: &MultirotorState,
        wind_world: &Vector3<f64>,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let v_body = s.q.inverse_transform_vector(&(s.v - wind_world));
        self.wrench(&s.rotor_speeds, &v_body, &s.w)
    }

    /// World-frame linear acceleration `v̇ = R F / m + g` at state `s`.
    pub fn acceleration(&self, s: &MultirotorState) -> Vector3<f64> {
        self.acceleration_with(s, &Disturbance::default())
    }

    /// World-frame linear acceleration with an external force / wind.
    pub fn acceleration_with(&self, s: &MultirotorState, ext: &Disturbance) -> Vector3<f64> {
        self.deriv((&s.p, &s.v), s.q.quaternion(), &s.w, &s.rotor_speeds, ext)
            .v
    }

    /// Body angular acceleration `ω̇ = I⁻¹ (M − ω × I ω)` at state `s`.
    pub fn angular_acceleration(&self, s: &MultirotorState) -> Vector3<f64> {
        self.deriv(
            (&s.p, &s.v),
            s.q.quaternion(),
            &s.w,
            &s.rotor_speeds,
            &Disturbance::default(),
        )
        .w
    }

    /// Rotor speeds at the RK4 stage times `(0, dt/2, dt)` from `rs0` under
    /// the (clipped) command: the exact first-order response
    /// `Ω(τ) = Ω_cmd + (Ω₀ − Ω_cmd) e^{−τ/τ_m}`, or the command at once with
    /// the lag off (or `τ_m = 0`).
    pub fn rotor_speed_profile(
        &self,
        rs0: &[f64; 4],
        cmd: &[f64; 4],
        dt: f64,
    ) -> ([f64; 4], [f64; 4], [f64; 4]) {
        let cmd = self.clip_command(cmd);
        if self.options.motor_lag && self.params.motor_tau_s > 0.0 {
            let e_half = (-0.5 * dt / self.params.motor_tau_s).exp();
            let e_full = e_half * e_half;
            let at = |e: f64| std::array::from_fn(|i| cmd[i] + (rs0[i] - cmd[i]) * e);
            (*rs0, at(e_half), at(e_full))
        } else {
            (cmd, cmd, cmd)
        }
    }

    /// Rotor speeds after `dt` from `rs0` under the command (see
    /// [`Multirotor::rotor_speed_profile`]); used for a vehicle resting on the ground.
    pub fn rotor_speeds_after(&self, rs0: &[f64; 4], cmd: &[f64; 4], dt: f64) -> [f64; 4] {
        self.rotor_speed_profile(rs0, cmd, dt).2
    }

    /// One fixed RK4 step of length `dt` (s) with the commanded rotor speeds
    /// held constant, quaternion renormalised.
    pub fn step(&self, s: &mut MultirotorState, cmd_rotor_speeds: &[f64; 4], dt: f64) {
        self.step_with(s, cmd_rotor_speeds, &Disturbance::default(), dt)
    }

    /// [`Multirotor::step`] with an external world-frame force and wind held
    /// constant over the step.
    pub fn step_with(
        &self,
        s: &mut MultirotorState,
        cmd_rotor_speeds: &[f64; 4],
        ext: &Disturbance,
        dt: f64,
    ) {
        let (om0, om_half, om1) = self.rotor_speed_profile(&s.rotor_speeds, cmd_rotor_speeds, dt);
        let (p0, v0, q0, w0) = (s.p, s.v, *s.q.quaternion(), s.w);
        let h = 0.5 * dt;
        let k1 = self.deriv((&p0, &v0), &q0, &w0, &om0, ext);
        let k2 = self.deriv(
            (&(p0 + k1.p * h), &(v0 + k1.v * h)),
            &(q0 + k1.q * h),
            &(w0 + k1.w * h),
            &om_half,
            ext,
        );
        let k3 = self.deriv(
            (&(p0 + k2.p * h), &(v0 + k2.v * h)),
            &(q0 + k2.q * h),
            &(w0 + k2.w * h),
            &om_half,
            ext,
        );
        let k4 = self.deriv(
            (&(p0 + k3.p * dt), &(v0 + k3.v * dt)),
            &(q0 + k3.q * dt),
            &(w0 + k3.w * dt),
            &om1,
            ext,
        );
        let c = dt / 6.0;
        s.p = p0 + (k1.p + (k2.p + k3.p) * 2.0 + k4.p) * c;
        s.v = v0 + (k1.v + (k2.v + k3.v) * 2.0 + k4.v) * c;
        s.q = UnitQuaternion::new_normalize(q0 + (k1.q + (k2.q + k3.q) * 2.0 + k4.q) * c);
        s.w = w0 + (k1.w + (k2.w + k3.w) * 2.0 + k4.w) * c;
        s.rotor_speeds = om1;
    }

    /// Advance `duration` seconds in steps of at most `dt` (the last step
    /// shortened so the end time is exact), command held.
    pub fn advance(&self, s: &mut MultirotorState, cmd: &[f64; 4], duration: f64, dt: f64) {
        if !(duration > 0.0 && dt > 0.0) {
            return;
        }
        let n = (duration / dt).floor();
        let full = n as u64;
        for _ in 0..full {
            self.step(s, cmd, dt);
        }
        let rest = duration - n * dt;
        if rest > 1e-12 * dt.max(1.0) {
            self.step(s, cmd, rest);
        }
    }

    /// Rotational kinetic energy `½ ωᵀ I ω`, J.
    pub fn rotational_energy(&self, s: &MultirotorState) -> f64 {
        0.5 * s.w.dot(&self.inertia.component_mul(&s.w))
    }

    /// Angular momentum about the centre of mass in the world frame, `R I ω`, kg·m²/s.
    pub fn angular_momentum_world(&self, s: &MultirotorState) -> Vector3<f64> {
        s.q * self.inertia.component_mul(&s.w)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use swarm_core::vehicle::VehicleSpec;

    pub(crate) fn vehicle(name: &str) -> MultirotorParams {
        VehicleSpec::shipped_multirotor(name).expect("a shipped vehicle")
    }

    fn model(name: &str, aero: bool, motor_lag: bool) -> Multirotor {
        Multirotor::new(vehicle(name), ModelOptions { aero, motor_lag })
    }

    fn run(m: &Multirotor, s0: MultirotorState, cmd: [f64; 4], t: f64, dt: f64) -> MultirotorState {
        let mut s = s0;
        m.advance(&mut s, &cmd, t, dt);
        s
    }

    fn state_diff(a: &MultirotorState, b: &MultirotorState) -> (f64, f64) {
        ((a.p - b.p).norm(), (a.w - b.w).norm())
    }

    #[test]
    fn hover_is_an_equilibrium() {
        for name in ["crazyflie", "hummingbird"] {
            for aero in [false, true] {
                let m = model(name, aero, true);
                let p0 = Vector3::new(0.3, -1.0, 1.5);
                let s0 = MultirotorState::hovering(m.params(), p0, 0.7);
                assert!(m.acceleration(&s0).norm() < 1e-12, "{name}");
                assert!(m.angular_acceleration(&s0).norm() < 1e-12, "{name}");
                let h = s0.rotor_speeds;
                let s = run(&m, s0, h, 1.0, 1e-3);
                assert!((s.p - p0).norm() < 1e-12, "{name}: {:?}", s.p - p0);
                assert!(s.v.norm() < 1e-12 && s.w.norm() < 1e-12);
                assert!(s.q.angle_to(&s0.q) < 1e-12);
            }
        }
    }

    #[test]
    fn free_fall_with_rotors_off() {
        let m = model("crazyflie", true, true);
        let z0 = 10.0;
        let s0 = MultirotorState::at_rest(Vector3::new(0.0, 0.0, z0), 0.0);
        let mut s = s0;
        for k in 1..=1000 {
            m.step(&mut s, &[0.0; 4], 1e-3);
            let t = k as f64 * 1e-3;
            assert!((s.p.z - (z0 - 0.5 * G * t * t)).abs() < 1e-12, "t = {t}");
            assert!((s.v.z + G * t).abs() < 1e-12);
            assert!(s.p.xy().norm() < 1e-15 && s.w.norm() < 1e-15);
        }
    }

    #[test]
    fn unbalanced_spin_gives_pure_yaw_torque() {
        let m = model("crazyflie", false, false);
        let pr = m.params().clone();
        let h = pr.hover_rotor_speed();
        // Rotors 1 and 3 (index 0, 2; direction +1) faster, 2 and 4 slower,
        // with the total thrust unchanged: Ω₁² + Ω₂² constant.
        let d = 50.0;
        let fast = h + d;
        let slow = (2.0 * h * h - fast * fast).sqrt();
        let mut s = MultirotorState::hovering(&pr, Vector3::zeros(), 0.0);
        s.rotor_speeds = [fast, slow, fast, slow];
        let wd = m.angular_acceleration(&s);
        let expect: f64 = pr
            .rotors
            .iter()
            .zip(s.rotor_speeds)
            .map(|(r, o)| r.direction * pr.k_m_nm_per_rad_s2 * o * o)
            .sum::<f64>()
            / pr.inertia_kg_m2[2];
        assert!(expect > 1.0, "sign: {expect}");
        assert!(
            (wd.z - expect).abs() < 1e-9 * expect,
            "{} vs {expect}",
            wd.z
        );
        assert!(wd.x.abs() < 1e-9 && wd.y.abs() < 1e-9, "{wd:?}");
        assert!(m.acceleration(&s).norm() < 1e-10);
        // Integrated: constant yaw acceleration, no roll/pitch, no drift.
        let cmd = s.rotor_speeds;
        let s1 = run(&m, s, cmd, 0.5, 1e-3);
        assert!((s1.w.z - expect * 0.5).abs() < 1e-9 * expect);
        assert!(s1.w.xy().norm() < 1e-9 && s1.p.norm() < 1e-9);
        assert!((so3::yaw_of(&s1.q) - so3::wrap_pi(0.5 * expect * 0.25)).abs() < 1e-6);
    }

    #[test]
    fn angular_momentum_and_energy_conserved_when_tumbling() {
        // Hummingbird: unequal inertia, rotors off, rotation near the
        // intermediate axis (unstable: tumbles).
        let m = model("hummingbird", true, true);
        let mut s0 = MultirotorState::at_rest(Vector3::new(0.0, 0.0, 100.0), 0.0);
        s0.w = Vector3::new(0.3, 6.0, 0.4);
        let l0 = m.angular_momentum_world(&s0);
        let e0 = m.rotational_energy(&s0);
        let s = run(&m, s0, [0.0; 4], 5.0, 1e-3);
        // It did tumble: body rates changed a lot.
        assert!((s.w - s0.w).norm() > 1.0, "{:?}", s.w);
        let l = m.angular_momentum_world(&s);
        let e = m.rotational_energy(&s);
        eprintln!(
            "tumble w {:?} dL {:e} dE {:e}",
            s.w,
            (l - l0).norm() / l0.norm(),
            (e - e0).abs() / e0
        );
        assert!(
            (l - l0).norm() < 1e-9 * l0.norm(),
            "{:e}",
            (l - l0).norm() / l0.norm()
        );
        assert!((e - e0).abs() < 1e-9 * e0, "{:e}", (e - e0).abs() / e0);
        // ... and the check can fail: a coarse step breaks conservation.
        let coarse = run(&m, s0, [0.0; 4], 5.0, 0.05);
        let lc = m.angular_momentum_world(&coarse);
        assert!((lc - l0).norm() > 1e-6 * l0.norm());
    }

    #[test]
    fn rotor_drag_opposes_motion_and_inflow_reduces_thrust() {
        let m = model("crazyflie", true, false);
        let pr = m.params().clone();
        let h = pr.hover_rotor_speed();
        let mut s = MultirotorState::hovering(&pr, Vector3::zeros(), 0.0);
        let vx = 2.0;
        s.v = Vector3::new(vx, 0.0, 0.0);
        let (f, mo) = m.body_wrench(&s);
        let weight = pr.mass_kg * G;
        assert!((f.x - (-4.0 * h * pr.k_d_kg_per_rad * vx)).abs() < 1e-15);
        assert!(f.x < 0.0 && f.y.abs() < 1e-15);
        assert!((f.z - weight).abs() < 1e-12);
        // The drag acts at the hubs (in the rotor plane, z = 0): no pitching moment.
        assert!(mo.norm() < 1e-15);
        // Climbing: induced inflow reduces thrust by Ω k_z v_z per rotor.
        s.v = Vector3::new(0.0, 0.0, 1.0);
        let (f, _) = m.body_wrench(&s);
        assert!((f.z - (weight - 4.0 * h * pr.k_z_kg_per_rad)).abs() < 1e-15);
        // Rotated body (yaw 90°): drag still opposes the world velocity.
        let mut s = MultirotorState::hovering(&pr, Vector3::zeros(), std::f64::consts::FRAC_PI_2);
        s.v = Vector3::new(vx, 0.0, 0.0);
        let a = m.acceleration(&s);
        assert!(a.x < 0.0 && a.y.abs() < 1e-12);
        // Spinning body: hub airspeed ω × r gives a moment opposing the rate.
        let mut s = MultirotorState::hovering(&pr, Vector3::zeros(), 0.0);
        s.w = Vector3::new(0.0, 0.0, 3.0);
        let (_, mo) = m.body_wrench(&s);
        assert!(mo.z < 0.0);
        // Aero off: no drag.
        let m0 = model("crazyflie", false, false);
        s.v = Vector3::new(vx, 0.0, 0.0);
        assert!(m0.body_wrench(&s).0.x == 0.0);
    }

    #[test]
    fn motor_lag_is_first_order() {
        let m = model("crazyflie", false, true);
        let pr = m.params().clone();
        let tau = pr.motor_tau_s;
        let mut s = MultirotorState::at_rest(Vector3::new(0.0, 0.0, 10.0), 0.0);
        let cmd = [1000.0; 4];
        let steps = (tau / 1e-3).round() as usize; // 72
        for _ in 0..steps {
            m.step(&mut s, &cmd, 1e-3);
        }
        let frac = s.rotor_speeds[0] / cmd[0];
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-9, "{frac}");
        assert!((frac - 0.632).abs() < 1e-3);
        // Command clipped to the rotor-speed range.
        let mut s = MultirotorState::at_rest(Vector3::zeros(), 0.0);
        let big = [1e6, -5.0, f64::NAN, 3000.0];
        let m_nolag = model("crazyflie", false, false);
        m_nolag.step(&mut s, &big, 1e-3);
        assert_eq!(s.rotor_speeds, [2500.0, 0.0, 0.0, 2500.0]);
        // Lag off: the command at once.
        let mut s = MultirotorState::at_rest(Vector3::zeros(), 0.0);
        m_nolag.step(&mut s, &cmd, 1e-3);
        assert_eq!(s.rotor_speeds, cmd);
    }

    /// A demanding open-loop case: unbalanced rotors, aero and lag on,
    /// moving and rotating initial state.
    fn tumbling_case() -> (Multirotor, MultirotorState, [f64; 4]) {
        let m = model("crazyflie", true, true);
        let h = m.params().hover_rotor_speed();
        let mut s = MultirotorState::hovering(m.params(), Vector3::new(0.0, 0.0, 1.0), 0.3);
        s.v = Vector3::new(0.5, -0.2, 0.1);
        s.w = Vector3::new(0.2, -0.1, 0.5);
        s.q = so3::from_rpy(0.1, -0.05, 0.3);
        (m, s, [h + 20.0, h - 10.0, h + 15.0, h - 25.0])
    }

    #[test]
    fn rk4_is_fourth_order() {
        let (m, s0, cmd) = tumbling_case();
        let t = 1.0;
        let a = run(&m, s0, cmd, t, 4e-3);
        let b = run(&m, s0, cmd, t, 2e-3);
        let c = run(&m, s0, cmd, t, 1e-3);
        let d = run(&m, s0, cmd, t, 5e-4);
        let (e1, _) = state_diff(&a, &b);
        let (e2, _) = state_diff(&b, &c);
        let (e3, w3) = state_diff(&c, &d);
        let r1 = e1 / e2;
        let r2 = e2 / e3;
        assert!(
            (r1 - 16.0).abs() < 2.0 && (r2 - 16.0).abs() < 2.0,
            "ratios {r1} {r2}"
        );
        // Richardson: the error of the 1 kHz solution is ≈ (c − d)·16/15.
        let err_p = e3 * 16.0 / 15.0;
        let err_w = w3 * 16.0 / 15.0;
        eprintln!(
            "ratios {r1:.2} {r2:.2}; 1 kHz error {err_p:e} m {err_w:e} rad/s; |w| {}",
            c.w.norm()
        );
        assert!(
            err_p < 1e-8 && err_w < 1e-8,
            "1 kHz error {err_p:e} m, {err_w:e} rad/s"
        );
        assert!(c.w.norm() > 1.0, "the case does rotate: {:?}", c.w);
    }
}
