//! Disturbance rejection for the position loop (pure: no I/O, no clock):
//! an external-force observer and an integral of the position error with
//! anti-windup. Together they answer what the nominal model does not know:
//! wind on the rotors, a wrong mass, thrust or drag coefficient.
//!
//! # The force observer
//! The controller's model of the translational dynamics is
//!
//! ```text
//! m̂ v̇ = F_u + m̂ g + d,      F_u = R (T̂ e₃ + Ĥ),   T̂ = k̂_η Σ Ω̂ᵢ²
//! ```
//!
//! with `m̂`, `k̂_η` the model's mass and thrust coefficient, `Ω̂` the rotor
//! speeds the motor-lag model predicts, `Ĥ` the modelled rotor drag (zero
//! without the drag feed-forward) and `d` (world frame, N) everything else:
//! the wind's extra drag, the force of a mass or thrust error. The observer
//! of Chen, Ballance, Gawthrop & O'Reilly (2000, "A nonlinear disturbance
//! observer for robotic manipulators", IEEE Trans. Ind. Electron. 47(4),
//! eq. 12–14), written for this point mass (it is also the momentum-based
//! external-force estimator of Tomić, Ott & Haddadin 2017, "External
//! wrench estimation, collision detection, and reflex reaction for flying
//! robots", IEEE T-RO 33(6), eq. 9), is
//!
//! ```text
//! d̂̇ = L (m̂ v̇ − F_u − m̂ g − d̂)
//! ```
//!
//! so that `d̂` is `d` through the first-order low-pass `L / (s + L)`
//! (for constant `d` the error decays as `e^{−L t}`). It needs `v̇` only as
//! the change of the velocity estimate over a control period: with the
//! residual held over the period `Δt`,
//! `r_k = m̂ (v_k − v_{k−1})/Δt − ½(F_u,k + F_u,k−1) − m̂ g`, the exact
//! discretisation is `d̂_k = d̂_{k−1} + (1 − e^{−LΔt}) (r_k − d̂_{k−1})`.
//! The estimate is bounded by `m̂ · max_accel_m_s2`.
//!
//! The controller adds `−d̂` to its desired force. The loop then rejects a
//! disturbance below `L` and leaves what is faster to the PD gains; `L`
//! sits well below the attitude loop's crossover (≈ 29 rad/s, see
//! [`super::se3_control`]), so the cascade argument still holds.
//!
//! # The integral
//! What the observer misses at steady state (a bias of the velocity
//! estimate, the motor model's error) leaves a constant position error;
//! the integral `a_I = −k_I ∫ e_x dt` removes it. With the PD gains the
//! axis' characteristic polynomial is `s³ + k_d s² + k_p s + k_I`, stable
//! by Routh–Hurwitz iff `k_I < k_p k_d` (84 s⁻³ with the default gains;
//! the default `k_I` is far below). Anti-windup (Åström & Murray,
//! *Feedback Systems*, 2nd ed., §11.3 "Integrator windup"): the integrator
//! does not integrate while the feedback is saturated (conditional
//! integration) and each axis of `a_I` is clamped to `±max_integral_m_s2`.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use super::{check_gain, ControlError};

/// Settings of the disturbance rejection (off by default: the nominal
/// controller).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Use the observer and the integral.
    pub enabled: bool,
    /// Observer bandwidth `L`, rad/s.
    pub observer_rad_s: f64,
    /// Bound on `‖d̂‖ / m̂`, m/s².
    pub max_accel_m_s2: f64,
    /// Integral gain `k_I`, s⁻³ (zero: no integral).
    pub integral_per_s3: f64,
    /// Bound on each axis of the integral's acceleration, m/s².
    pub max_integral_m_s2: f64,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            observer_rad_s: 6.0,
            max_accel_m_s2: 6.0,
            integral_per_s3: 4.0,
            max_integral_m_s2: 1.0,
        }
    }
}

impl DisturbanceConfig {
    pub fn validate(&self) -> Result<(), ControlError> {
        check_gain("disturbance.observer_rad_s", self.observer_rad_s, false)?;
        check_gain("disturbance.max_accel_m_s2", self.max_accel_m_s2, false)?;
        check_gain("disturbance.integral_per_s3", self.integral_per_s3, true)?;
        check_gain(
            "disturbance.max_integral_m_s2",
            self.max_integral_m_s2,
            true,
        )
    }
}

/// The external-force observer (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct ForceObserver {
    mass_kg: f64,
    gain_rad_s: f64,
    max_force_n: f64,
    d_hat: Vector3<f64>,
    /// Velocity (m/s) and applied force (N) of the previous call.
    last: Option<(Vector3<f64>, Vector3<f64>)>,
}

impl ForceObserver {
    /// An observer for a vehicle of model mass `mass_kg`.
    pub fn new(mass_kg: f64, cfg: &DisturbanceConfig) -> Self {
        Self {
            mass_kg,
            gain_rad_s: cfg.observer_rad_s,
            max_force_n: mass_kg * cfg.max_accel_m_s2,
            d_hat: Vector3::zeros(),
            last: None,
        }
    }

    /// The estimate `d̂`, world frame, N.
    pub fn estimate(&self) -> Vector3<f64> {
        self.d_hat
    }

    /// Feed the velocity estimate `v` (world, m/s) and the force the
    /// controller applies now `applied` (world, N, without gravity), `dt`
    /// (s) after the previous call; returns the new `d̂`. Non-finite inputs
    /// or a non-positive `dt` leave the estimate as it is.
    pub fn update(&mut self, v: &Vector3<f64>, applied: &Vector3<f64>, dt: f64) -> Vector3<f64> {
        let finite = v.iter().chain(applied.iter()).all(|x| x.is_finite());
        if !finite {
            return self.d_hat;
        }
        if let Some((v0, f0)) = self.last {
            if dt > 0.0 && dt.is_finite() {
                let gravity = Vector3::new(0.0, 0.0, -swarm_core::G) * self.mass_kg;
                let r = (v - v0) * (self.mass_kg / dt) - (applied + f0) * 0.5 - gravity;
                let alpha = 1.0 - (-self.gain_rad_s * dt).exp();
                self.d_hat += (r - self.d_hat) * alpha;
                let n = self.d_hat.norm();
                if n > self.max_force_n {
                    self.d_hat *= self.max_force_n / n;
                }
            }
        }
        self.last = Some((*v, *applied));
        self.d_hat
    }

    /// Forget the history and the estimate.
    pub fn reset(&mut self) {
        self.d_hat = Vector3::zeros();
        self.last = None;
    }
}

/// The integral of the position error with anti-windup (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct PositionIntegral {
    gain_per_s3: f64,
    max_m_s2: f64,
    /// `a_I = −k_I ∫ e_x dt`, m/s².
    accel: Vector3<f64>,
}

impl PositionIntegral {
    pub fn new(cfg: &DisturbanceConfig) -> Self {
        Self {
            gain_per_s3: cfg.integral_per_s3,
            max_m_s2: cfg.max_integral_m_s2,
            accel: Vector3::zeros(),
        }
    }

    /// The integral's acceleration `a_I`, m/s².
    pub fn accel(&self) -> Vector3<f64> {
        self.accel
    }

    /// Integrate the position error `e_x` (m) over `dt` (s), unless the
    /// feedback is `saturated`; returns `a_I`.
    pub fn update(&mut self, e_x: &Vector3<f64>, dt: f64, saturated: bool) -> Vector3<f64> {
        let ok = e_x.iter().all(|x| x.is_finite()) && dt > 0.0 && dt.is_finite();
        if ok && !saturated {
            let m = self.max_m_s2;
            self.accel = (self.accel - e_x * (self.gain_per_s3 * dt)).map(|a| a.clamp(-m, m));
        }
        self.accel
    }

    pub fn reset(&mut self) {
        self.accel = Vector3::zeros();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use swarm_core::G;

    const M: f64 = 0.03;
    const DT: f64 = 0.005;

    fn cfg() -> DisturbanceConfig {
        DisturbanceConfig {
            enabled: true,
            ..DisturbanceConfig::default()
        }
    }

    /// A point mass of true mass `m` under `F_u` plus `d`, observed with
    /// model mass `m_hat`: the observer and its error after each call. The
    /// applied force changes from tick to tick (a manoeuvre) and is taken
    /// as the observer assumes, the mean of its values at the two ends.
    fn observe(m: f64, m_hat: f64, d: Vector3<f64>, n: usize) -> (ForceObserver, Vec<f64>) {
        let f_u = |k: usize| Vector3::new(0.01 * (k as f64 * 0.1).sin(), 0.0, m_hat * G);
        let mut obs = ForceObserver::new(m_hat, &cfg());
        let mut v = Vector3::zeros();
        let mut err = Vec::new();
        for k in 0..n {
            err.push((obs.update(&v, &f_u(k), DT) - d).norm());
            let a = ((f_u(k) + f_u(k + 1)) * 0.5 + d) / m + Vector3::new(0.0, 0.0, -G);
            v += a * DT;
        }
        (obs, err)
    }

    #[test]
    fn a_constant_force_is_found_at_the_observer_rate() {
        let d = Vector3::new(0.004, -0.002, 0.001);
        let (_, err) = observe(M, M, d, 400);
        // first order, exactly: e_k = (1 − α)^k e_0, α = 1 − e^{−L Δt};
        // after 1/L the error is e⁻¹ of the step
        let l = cfg().observer_rad_s;
        let alpha = 1.0 - (-l * DT).exp();
        for (k, e) in err.iter().enumerate() {
            let want = (1.0 - alpha).powi(k as i32) * d.norm();
            assert!((e - want).abs() < 1e-12, "step {k}: {e} vs {want}");
        }
        let k = (1.0 / l / DT).round() as usize;
        assert!((err[k] / d.norm() - (-1.0f64).exp()).abs() < 0.01);
    }

    #[test]
    fn a_mass_error_is_seen_as_the_force_it_costs() {
        // true mass 15 % above the model's, thrust from the model: the
        // model sees d = m̂ v̇ − F_u − m̂ g at steady state (v̇ from the truth)
        let (m, m_hat) = (M * 1.15, M);
        let (obs, _) = observe(m, m_hat, Vector3::zeros(), 2000);
        // v̇_z = F_u,z/m − G with F_u,z = m̂ G
        let want_z = m_hat * (m_hat * G / m - G);
        assert!(
            (obs.estimate().z - want_z).abs() < 1e-3 * want_z.abs(),
            "{} vs {want_z}",
            obs.estimate().z
        );
    }

    #[test]
    fn the_estimate_is_bounded_and_ignores_bad_input() {
        let mut obs = ForceObserver::new(M, &cfg());
        obs.update(&Vector3::zeros(), &Vector3::zeros(), DT);
        // a huge velocity jump: bounded by m̂ · max_accel
        let d = obs.update(&Vector3::new(100.0, 0.0, 0.0), &Vector3::zeros(), DT);
        assert!((d.norm() - M * cfg().max_accel_m_s2).abs() < 1e-12, "{d}");
        let before = obs.clone();
        obs.update(&Vector3::new(f64::NAN, 0.0, 0.0), &Vector3::zeros(), DT);
        assert_eq!(obs, before);
        obs.reset();
        assert_eq!(obs.estimate(), Vector3::zeros());
    }

    #[test]
    fn the_integral_winds_only_while_unsaturated_and_stays_bounded() {
        let mut i = PositionIntegral::new(&cfg());
        let e = Vector3::new(0.1, -0.2, 0.0);
        let a = i.update(&e, DT, false);
        let k = cfg().integral_per_s3;
        assert!((a - (-e * k * DT)).norm() < 1e-15);
        assert_eq!(i.update(&e, DT, true), a, "saturated: no integration");
        for _ in 0..100_000 {
            i.update(&e, DT, false);
        }
        let m = cfg().max_integral_m_s2;
        assert_eq!(i.accel(), Vector3::new(-m, m, 0.0));
        // the clamped integrator comes back at once when the error turns
        let back = i.update(&-e, DT, false);
        assert!(back.x > -m && back.y < m);
    }

    #[test]
    fn bad_settings_are_named() {
        let c = DisturbanceConfig {
            observer_rad_s: 0.0,
            ..cfg()
        };
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("observer_rad_s"), "{e}");
        assert!(cfg().validate().is_ok());
    }

    proptest! {
        /// For any constant force and any mass, the estimate converges to
        /// it (the observer's error obeys e_k = (1 − α) e_{k−1} exactly
        /// once the applied force is constant).
        #[test]
        fn any_constant_force_is_estimated(
            dx in -0.1f64..0.1, dy in -0.1f64..0.1, dz in -0.1f64..0.1,
            m in 0.02f64..1.0,
        ) {
            let d = Vector3::new(dx, dy, dz) * m;
            let mut obs = ForceObserver::new(m, &DisturbanceConfig { max_accel_m_s2: 100.0, ..cfg() });
            let f_u = Vector3::new(0.0, 0.0, m * G);
            let mut v = Vector3::zeros();
            let alpha = 1.0 - (-cfg().observer_rad_s * DT).exp();
            let mut prev = (obs.update(&v, &f_u, DT) - d).norm();
            for _ in 0..50 {
                v += ((f_u + d) / m + Vector3::new(0.0, 0.0, -G)) * DT;
                let e = (obs.update(&v, &f_u, DT) - d).norm();
                prop_assert!((e - (1.0 - alpha) * prev).abs() <= 1e-9 * m + 1e-12);
                prev = e;
            }
        }
    }
}
