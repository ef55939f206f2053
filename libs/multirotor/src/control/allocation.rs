//! Prioritised motor allocation with saturation.
//!
//! The allocation matrix `A` of [`MultirotorParams::allocation_matrix`] maps
//! rotor thrusts `f_i = k_eta Ω_i²` to `[T, Mx, My, Mz]`. With the rotor
//! speed limits every `f_i` lives in `[f_min, f_max]`, and not every wrench
//! is feasible. The priorities (a standard choice for multirotors: yaw
//! authority is the weakest and the least important for staying in the air):
//!
//! 1. clip the collective thrust `T` into `[Σ f_min, Σ f_max]`;
//! 2. scale the roll/pitch moments `(Mx, My)` by the largest `s ∈ [0, 1]`
//!    that keeps every rotor thrust feasible (direction preserved);
//! 3. give the yaw moment `Mz` the largest scale `s_z ∈ [0, 1]` that still
//!    fits on top of that;
//! 4. rotor speeds `Ω_i = √(f_i / k_eta)`, clipped to `[Ω_min, Ω_max]`.
//!
//! Each step is a one-dimensional interval intersection, so the cost is a
//! handful of multiply-adds (no optimisation problem).

use super::ControlError;
use nalgebra::{Matrix4, Vector3, Vector4};
use swarm_core::vehicle::MultirotorParams;

/// Result of one allocation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Allocation {
    /// Rotor speeds, rad/s, in `[Ω_min, Ω_max]`.
    pub rotor_speeds: [f64; 4],
    /// Rotor thrusts `k_eta Ω_i²`, N.
    pub rotor_thrusts_n: [f64; 4],
    /// The wrench the rotor speeds produce: `[T (N), Mx, My, Mz (N·m)]`.
    pub wrench: [f64; 4],
    /// True if the requested thrust was outside the feasible range.
    pub thrust_clipped: bool,
    /// Scale applied to the roll/pitch moments, in `[0, 1]`.
    pub roll_pitch_scale: f64,
    /// Scale applied to the yaw moment, in `[0, 1]`.
    pub yaw_scale: f64,
}

impl Allocation {
    /// True if anything was clipped or scaled.
    pub fn saturated(&self) -> bool {
        self.thrust_clipped || self.roll_pitch_scale < 1.0 || self.yaw_scale < 1.0
    }
}

/// Prioritised allocator for one quadrotor.
#[derive(Debug, Clone)]
pub struct Allocator {
    a: Matrix4<f64>,
    a_inv: Matrix4<f64>,
    k_eta: f64,
    f_min: f64,
    f_max: f64,
    w_min: f64,
    w_max: f64,
}

impl Allocator {
    pub fn new(params: &MultirotorParams) -> Result<Self, ControlError> {
        if params.rotors.len() != 4 {
            return Err(ControlError::NotAQuadrotor(params.rotors.len()));
        }
        let a = params.allocation_matrix();
        let a_inv = a.try_inverse().ok_or(ControlError::SingularAllocation)?;
        let k_eta = params.k_eta_n_per_rad_s2;
        Ok(Self {
            a,
            a_inv,
            k_eta,
            f_min: k_eta * params.rotor_speed_min_rad_s.powi(2),
            f_max: k_eta * params.rotor_speed_max_rad_s.powi(2),
            w_min: params.rotor_speed_min_rad_s,
            w_max: params.rotor_speed_max_rad_s,
        })
    }

    /// Feasible collective thrust range `[Σ f_min, Σ f_max]`, N.
    pub fn thrust_range(&self) -> (f64, f64) {
        (4.0 * self.f_min, 4.0 * self.f_max)
    }

    /// Wrench `[T, Mx, My, Mz]` produced by the given rotor speeds.
    pub fn wrench(&self, rotor_speeds: &[f64; 4]) -> [f64; 4] {
        let f = Vector4::from_iterator(rotor_speeds.iter().map(|w| self.k_eta * w * w));
        let u = self.a * f;
        [u[0], u[1], u[2], u[3]]
    }

    /// Largest `s ∈ [0, 1]` with `f_min ≤ base_i + s·dir_i ≤ f_max` for all i.
    fn fit(&self, base: &Vector4<f64>, dir: &Vector4<f64>) -> f64 {
        let mut s: f64 = 1.0;
        for i in 0..4 {
            let (b, d) = (base[i], dir[i]);
            if d > 0.0 {
                s = s.min((self.f_max - b) / d);
            } else if d < 0.0 {
                s = s.min((self.f_min - b) / d);
            }
        }
        s.clamp(0.0, 1.0)
    }

    /// Prioritised allocation of the wrench `(thrust, moments)`; non-finite
    /// inputs are treated as zero.
    pub fn allocate(&self, thrust: f64, moments: &Vector3<f64>) -> Allocation {
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let t_req = finite(thrust);
        let (t_lo, t_hi) = self.thrust_range();
        let t = t_req.clamp(t_lo, t_hi);
        let thrust_clipped = t != t_req;
        let col = |k: usize| self.a_inv.column(k).into_owned();
        let base = col(0) * t;
        // A non-uniform thrust column (centre of mass off the rotor centroid)
        // could leave `base` infeasible; pull it back into the box.
        let base = base.map(|f| f.clamp(self.f_min, self.f_max));
        let rp = col(1) * finite(moments.x) + col(2) * finite(moments.y);
        let s_rp = self.fit(&base, &rp);
        let with_rp = base + rp * s_rp;
        let yaw = col(3) * finite(moments.z);
        let s_y = self.fit(&with_rp, &yaw);
        let f = with_rp + yaw * s_y;
        let mut rotor_speeds = [0.0; 4];
        let mut rotor_thrusts_n = [0.0; 4];
        for i in 0..4 {
            let w = (f[i].max(0.0) / self.k_eta)
                .sqrt()
                .clamp(self.w_min, self.w_max);
            rotor_speeds[i] = w;
            rotor_thrusts_n[i] = self.k_eta * w * w;
        }
        Allocation {
            rotor_speeds,
            rotor_thrusts_n,
            wrench: self.wrench(&rotor_speeds),
            thrust_clipped,
            roll_pitch_scale: s_rp,
            yaw_scale: s_y,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use proptest::prelude::*;
    use swarm_core::vehicle::VehicleSpec;

    pub(crate) fn vehicle(name: &str) -> MultirotorParams {
        VehicleSpec::shipped_multirotor(name).expect("a shipped vehicle")
    }

    #[test]
    fn hover_wrench_gives_hover_speeds() {
        for name in ["crazyflie", "hummingbird"] {
            let p = vehicle(name);
            let al = Allocator::new(&p).unwrap();
            let a = al.allocate(p.mass_kg * swarm_core::G, &Vector3::zeros());
            for w in a.rotor_speeds {
                assert!((w - p.hover_rotor_speed()).abs() < 1e-9 * w, "{name}: {w}");
            }
            assert!(!a.saturated());
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::default() })]

        /// Feasible wrenches round-trip exactly through allocate → wrench.
        #[test]
        fn feasible_round_trip(t in 0.6..1.4f64, mx in -1.0..1.0f64, my in -1.0..1.0f64, mz in -1.0..1.0f64) {
            for name in ["crazyflie", "hummingbird"] {
                let p = vehicle(name);
                let al = Allocator::new(&p).unwrap();
                let w_h = p.mass_kg * swarm_core::G;
                // moments small enough to stay feasible: 10 % of hover rotor thrust at the arm
                let arm = p.rotors[0].position_m[0].abs();
                let k = p.k_m_nm_per_rad_s2 / p.k_eta_n_per_rad_s2;
                let m = Vector3::new(mx * 0.1 * w_h * arm, my * 0.1 * w_h * arm, mz * 0.1 * w_h * k);
                let a = al.allocate(t * w_h, &m);
                prop_assert!(!a.saturated());
                let u = a.wrench;
                prop_assert!((u[0] - t * w_h).abs() < 1e-9 * w_h);
                for (k, mk) in m.iter().enumerate() {
                    prop_assert!((u[k + 1] - mk).abs() < 1e-9 * w_h * arm);
                }
            }
        }

        /// Saturation never violates the rotor limits and keeps priorities.
        #[test]
        fn saturation_priorities(t in -0.5..3.0f64, mx in -5.0..5.0f64, my in -5.0..5.0f64, mz in -5.0..5.0f64) {
            let p = vehicle("crazyflie");
            let al = Allocator::new(&p).unwrap();
            let w_h = p.mass_kg * swarm_core::G;
            let arm = p.rotors[0].position_m[0].abs();
            let m = Vector3::new(mx * w_h * arm, my * w_h * arm, mz * w_h * arm);
            let a = al.allocate(t * w_h, &m);
            for w in a.rotor_speeds {
                prop_assert!(w >= p.rotor_speed_min_rad_s - 1e-9 && w <= p.rotor_speed_max_rad_s + 1e-9);
            }
            let (lo, hi) = al.thrust_range();
            // 1. thrust is the clipped request
            prop_assert!((a.wrench[0] - (t * w_h).clamp(lo, hi)).abs() < 1e-9 * w_h);
            // 2. roll/pitch keep their direction, scaled by s_rp
            prop_assert!((a.wrench[1] - a.roll_pitch_scale * m.x).abs() < 1e-9 * w_h * arm);
            prop_assert!((a.wrench[2] - a.roll_pitch_scale * m.y).abs() < 1e-9 * w_h * arm);
            // 3. yaw only gets something if roll/pitch are fully served
            prop_assert!((a.wrench[3] - a.yaw_scale * m.z).abs() < 1e-9 * w_h * arm);
            // roll/pitch never give way to yaw: same scale without any yaw request
            let no_yaw = al.allocate(t * w_h, &Vector3::new(m.x, m.y, 0.0));
            prop_assert!((no_yaw.roll_pitch_scale - a.roll_pitch_scale).abs() < 1e-12);
            // each scale is maximal: if below 1, some rotor sits on a bound
            // (for roll/pitch: before yaw is added, i.e. in `no_yaw`)
            let (f_lo, f_hi) = (lo / 4.0, hi / 4.0);
            let on_bound = |al: &Allocation| al.rotor_thrusts_n.iter()
                .any(|f| (f - f_lo).abs() < 1e-9 * w_h || (f - f_hi).abs() < 1e-9 * w_h);
            if a.roll_pitch_scale < 1.0 - 1e-9 {
                prop_assert!(on_bound(&no_yaw), "{:?}", no_yaw);
            }
            if a.yaw_scale < 1.0 - 1e-9 {
                prop_assert!(on_bound(&a), "{:?}", a);
            }
        }
    }

    #[test]
    fn yaw_is_sacrificed_before_roll() {
        let p = vehicle("crazyflie");
        let al = Allocator::new(&p).unwrap();
        let w_h = p.mass_kg * swarm_core::G;
        let arm = p.rotors[0].position_m[0].abs();
        // roll needs half the hover thrust difference, yaw asks for a lot
        let m = Vector3::new(0.5 * w_h * arm, 0.0, 1.0);
        let a = al.allocate(w_h, &m);
        assert!((a.roll_pitch_scale - 1.0).abs() < 1e-12);
        assert!(a.yaw_scale < 0.5, "{}", a.yaw_scale);
        assert!((a.wrench[1] - m.x).abs() < 1e-12);
        // thrust above the maximum is clipped, roll/pitch then have no room
        let a = al.allocate(10.0 * w_h, &m);
        assert!(a.thrust_clipped && a.roll_pitch_scale < 1e-12);
        assert!((a.wrench[0] - p.max_thrust_n()).abs() < 1e-9);
        // non-finite requests are treated as zero
        let a = al.allocate(f64::NAN, &Vector3::new(f64::INFINITY, 0.0, 0.0));
        assert!(a.rotor_speeds.iter().all(|w| w.is_finite()));
    }
}
