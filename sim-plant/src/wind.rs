//! Wind: a mean velocity plus Dryden turbulence, sampled once per physics
//! step (pure: no clock, the caller passes its seeded RNG).
//!
//! # The Dryden forms (MIL-F-8785C §3.7.2, MIL-HDBK-1797 Appendix B)
//! With the spatial turbulence frozen in the air mass (Taylor's hypothesis)
//! and swept past the vehicle at the airspeed `V`, the spatial scales `L`
//! become the time constants `τ = L / V`. The one-sided spectra of the three
//! gust components, in temporal frequency `ω` (rad/s), normalised so that
//! `∫₀^∞ Φ(ω) dω = σ²`, are
//!
//! ```text
//! Φ_u(ω) = σ_u² (2 τ_u / π) · 1 / (1 + (τ_u ω)²)
//! Φ_v(ω) = σ_v² (τ_v / π)   · (1 + 3 (τ_v ω)²) / (1 + (τ_v ω)²)²     (w alike)
//! ```
//!
//! i.e. the outputs of the forming filters `H_u(s) = σ_u √(2τ_u/π) / (1 + τ_u s)`
//! and `H_v(s) = σ_v √(τ_v/π) (1 + √3 τ_v s) / (1 + τ_v s)²` driven by white
//! noise of intensity `π` (the normalisation of the spectra above). Their
//! autocorrelations are `R_u(r) = σ_u² e^{−r/τ_u}` and
//! `R_v(r) = σ_v² (1 − r / (2τ_v)) e^{−r/τ_v}`.
//!
//! # Exact discretisation
//! Each filter is a linear SDE `dx = A x dt + B dW`, `y = C x`. Sampled every
//! `Δt`, its state obeys exactly `x_{k+1} = Φ x_k + w_k`, `Φ = e^{AΔt}`,
//! `w_k ~ N(0, P − Φ P Φᵀ)` with `P` the stationary covariance
//! (`A P + P Aᵀ + π B Bᵀ = 0`). Started from `N(0, P)`, the samples have the
//! continuous process's autocorrelation at every lag `kΔt`, for any `Δt`
//! (no Euler error, no dependence of the variance on the step).
//!
//! * `u` (first order): `Φ = e^{−Δt/τ}`, `P = σ²`.
//! * `v`, `w` (second order, controllable canonical form of
//!   `(√3/τ s + 1/τ²) / (s² + 2/τ s + 1/τ²)` scaled by `K = σ√(τ/π)`):
//!   `A = [[0, 1], [−1/τ², −2/τ]]`, `B = [0, 1]ᵀ`, `C = K [1/τ², √3/τ]`;
//!   the double pole gives `e^{At} = e^{−t/τ} [[1 + t/τ, t], [−t/τ², 1 − t/τ]]`,
//!   and `P = diag(π τ³/4, π τ/4)` (then `C P Cᵀ = σ²`).
//!
//! # Axes and scales
//! `u` is along the mean wind's horizontal direction (world x when it is
//! calm), `v` horizontal across it, `w` vertical (world z, up). The scales
//! are the MIL-F-8785C low-altitude ones at the flight altitude `h` (in
//! feet, clamped to the model's 10–1000 ft): `L_w = h`,
//! `L_u = L_v = h / (0.177 + 0.000823 h)^1.2`. The intensity `σ` is the same
//! on the three axes (as RotorPy's `DrydenGust` takes it per axis). The
//! airspeed `V` is the mean wind speed, at least [`MIN_AIRSPEED_M_S`] (a
//! hovering vehicle in calm air still sees turbulence pass).
//!
//! # The run's wind ([`WindField`])
//! A scenario's `[sim.wind]` is the same mean and gusts for every vehicle.
//! Each multirotor draws its own turbulence from its own random stream
//! (key `seed`, else `sim.seed`; stream `(id << 8) | 5`, beside the
//! sensors' 1–4), so the vehicles of a swarm see independent gusts: the
//! spatial correlation of one frozen field over the few metres between
//! them is not modelled (Dryden's scales at these heights, 3–23 m, exceed
//! the spacing, so neighbours would in truth see partly the same gusts).
//! The scales are the low-altitude ones at the model's 10 ft floor (every
//! scenario flies below 3 m). Step gusts ([`Gust`]) add to the mean while
//! they blow.

use nalgebra::{Matrix2, Vector2, Vector3};

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::BTreeMap;
use std::f64::consts::PI;
use swarm_core::scenario::{Gust, Turbulence, WindConfig};

/// Smallest airspeed used for `τ = L / V`, m/s.
pub const MIN_AIRSPEED_M_S: f64 = 1.0;
/// Metres per foot (the MIL forms are stated in feet).
const M_PER_FT: f64 = 0.3048;

/// Turbulence of [`Wind`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dryden {
    /// Intensity of each gust component, m/s.
    pub sigma_m_s: f64,
    /// Scales `[L_u, L_v, L_w]`, m.
    pub length_m: [f64; 3],
}

impl Dryden {
    /// The MIL-F-8785C low-altitude scales at altitude `altitude_m`
    /// (clamped to 10–1000 ft), intensity `sigma_m_s`.
    pub fn low_altitude(sigma_m_s: f64, altitude_m: f64) -> Self {
        let h_ft = (altitude_m / M_PER_FT).clamp(10.0, 1000.0);
        let l_uv_ft = h_ft / (0.177 + 0.000823 * h_ft).powf(1.2);
        Self {
            sigma_m_s,
            length_m: [l_uv_ft * M_PER_FT, l_uv_ft * M_PER_FT, h_ft * M_PER_FT],
        }
    }
}

/// Bad wind parameters.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WindError {
    #[error("wind: {0} must be finite")]
    NotFinite(&'static str),
    #[error("wind: {name} must be positive, got {value}")]
    NotPositive { name: &'static str, value: f64 },
}

/// First-order (longitudinal) forming filter, exactly discretised.
#[derive(Debug, Clone)]
struct FirstOrder {
    phi: f64,
    noise: f64,
    x: f64,
}

impl FirstOrder {
    fn new(sigma: f64, tau: f64, dt: f64, rng: &mut impl Rng) -> Self {
        let phi = (-dt / tau).exp();
        let n: f64 = rng.sample(StandardNormal);
        Self {
            phi,
            noise: sigma * (1.0 - phi * phi).max(0.0).sqrt(),
            x: sigma * n,
        }
    }

    fn step(&mut self, rng: &mut impl Rng) -> f64 {
        let n: f64 = rng.sample(StandardNormal);
        self.x = self.phi * self.x + self.noise * n;
        self.x
    }
}

/// Second-order (lateral, vertical) forming filter, exactly discretised.
#[derive(Debug, Clone)]
struct SecondOrder {
    phi: Matrix2<f64>,
    /// Lower Cholesky factor of the step's noise covariance `P − Φ P Φᵀ`.
    noise: Matrix2<f64>,
    c: Vector2<f64>,
    x: Vector2<f64>,
}

/// Lower Cholesky factor of a symmetric 2×2 `m`, with negative pivots
/// (round-off of a nearly singular matrix) taken as zero.
fn cholesky2(m: &Matrix2<f64>) -> Matrix2<f64> {
    let l11 = m[(0, 0)].max(0.0).sqrt();
    let l21 = if l11 > 0.0 { m[(1, 0)] / l11 } else { 0.0 };
    let l22 = (m[(1, 1)] - l21 * l21).max(0.0).sqrt();
    Matrix2::new(l11, 0.0, l21, l22)
}

impl SecondOrder {
    fn new(sigma: f64, tau: f64, dt: f64, rng: &mut impl Rng) -> Self {
        let e = (-dt / tau).exp();
        let r = dt / tau;
        let phi = Matrix2::new(1.0 + r, dt, -r / tau, 1.0 - r) * e;
        let p = Matrix2::new(PI * tau.powi(3) / 4.0, 0.0, 0.0, PI * tau / 4.0);
        let q = p - phi * p * phi.transpose();
        let q = (q + q.transpose()) * 0.5;
        let k = sigma * (tau / PI).sqrt();
        let c = Vector2::new(k / (tau * tau), k * 3f64.sqrt() / tau);
        let x0 =
            cholesky2(&p) * Vector2::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        Self {
            phi,
            noise: cholesky2(&q),
            c,
            x: x0,
        }
    }

    fn step(&mut self, rng: &mut impl Rng) -> f64 {
        let n = Vector2::new(rng.sample(StandardNormal), rng.sample(StandardNormal));
        self.x = self.phi * self.x + self.noise * n;
        self.c.dot(&self.x)
    }
}

/// The wind at one vehicle: the mean plus (optionally) Dryden turbulence,
/// advanced by [`Wind::step`] once per physics step of `dt_s`.
#[derive(Debug, Clone)]
pub struct Wind {
    mean_m_s: Vector3<f64>,
    /// Unit horizontal direction of `u` (the mean wind's, x when calm).
    along: Vector3<f64>,
    gusts: Option<(FirstOrder, SecondOrder, SecondOrder)>,
}

impl Wind {
    /// A steady wind `mean_m_s` (world, m/s), turbulent when `dryden` is set.
    /// The filters start in their stationary distribution, drawn from `rng`.
    pub fn new(
        mean_m_s: [f64; 3],
        dryden: Option<Dryden>,
        dt_s: f64,
        rng: &mut impl Rng,
    ) -> Result<Self, WindError> {
        if mean_m_s.iter().any(|v| !v.is_finite()) {
            return Err(WindError::NotFinite("mean_m_s"));
        }
        positive("dt_s", dt_s)?;
        let mean = Vector3::from(mean_m_s);
        let horizontal = Vector3::new(mean.x, mean.y, 0.0);
        let along = if horizontal.norm() > 1e-9 {
            horizontal.normalize()
        } else {
            Vector3::x()
        };
        let gusts = match dryden {
            None => None,
            Some(d) => {
                if !d.sigma_m_s.is_finite() || d.sigma_m_s < 0.0 {
                    return Err(WindError::NotPositive {
                        name: "sigma_m_s",
                        value: d.sigma_m_s,
                    });
                }
                for l in d.length_m {
                    positive("length_m", l)?;
                }
                let v = mean.norm().max(MIN_AIRSPEED_M_S);
                let [lu, lv, lw] = d.length_m;
                Some((
                    FirstOrder::new(d.sigma_m_s, lu / v, dt_s, rng),
                    SecondOrder::new(d.sigma_m_s, lv / v, dt_s, rng),
                    SecondOrder::new(d.sigma_m_s, lw / v, dt_s, rng),
                ))
            }
        };
        Ok(Self {
            mean_m_s: mean,
            along,
            gusts,
        })
    }

    /// The wind velocity (world, m/s) over the next step. Without
    /// turbulence it is the mean and draws nothing from `rng`.
    pub fn step(&mut self, rng: &mut impl Rng) -> Vector3<f64> {
        match &mut self.gusts {
            None => self.mean_m_s,
            Some((u, v, w)) => {
                let across = Vector3::z().cross(&self.along);
                self.mean_m_s
                    + self.along * u.step(rng)
                    + across * v.step(rng)
                    + Vector3::z() * w.step(rng)
            }
        }
    }
}

/// Stream number kind of the turbulence (the sensors use 1–4).
const WIND_STREAM_KIND: u64 = 5;

/// The wind of every multirotor of a run (see the module doc): one
/// [`Wind`] and one random stream per vehicle, plus the scenario's gusts.
#[derive(Debug, Clone)]
pub struct WindField {
    mean_m_s: [f64; 3],
    dryden: Option<Dryden>,
    gusts: Vec<Gust>,
    seed: u64,
    dt_s: f64,
    vehicles: BTreeMap<u32, (Wind, ChaCha8Rng)>,
}

impl WindField {
    /// The field of `config` for physics steps of `dt_s`; `sim_seed` keys
    /// the streams when the config has no seed of its own.
    pub fn new(config: &WindConfig, sim_seed: u64, dt_s: f64) -> Self {
        let dryden = match config.turbulence {
            Turbulence::None => None,
            Turbulence::Dryden => Some(Dryden::low_altitude(config.sigma_m_s, 0.0)),
        };
        Self {
            mean_m_s: config.mean_m_s,
            dryden,
            gusts: config.gusts.clone(),
            seed: config.seed.unwrap_or(sim_seed),
            dt_s,
            vehicles: BTreeMap::new(),
        }
    }

    /// Give vehicle `id` its wind (its turbulence starts stationary).
    pub fn add(&mut self, id: u32) -> Result<(), WindError> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        rng.set_stream(((id as u64) << 8) | WIND_STREAM_KIND);
        let wind = Wind::new(self.mean_m_s, self.dryden, self.dt_s, &mut rng)?;
        self.vehicles.insert(id, (wind, rng));
        Ok(())
    }

    /// The wind at vehicle `id` (world, m/s) over the physics step that
    /// starts at `t_s`; `None` for a vehicle without wind.
    pub fn step(&mut self, id: u32, t_s: f64) -> Option<Vector3<f64>> {
        let (wind, rng) = self.vehicles.get_mut(&id)?;
        let gusts: Vector3<f64> = self
            .gusts
            .iter()
            .filter(|g| g.blows_at(t_s))
            .map(|g| Vector3::from(g.delta_m_s))
            .sum();
        Some(wind.step(rng) + gusts)
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), WindError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(WindError::NotPositive { name, value })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// The Dryden autocorrelations `R_u` and `R_v` at lag `r` (s).
    fn r_u(sigma: f64, tau: f64, r: f64) -> f64 {
        sigma * sigma * (-r / tau).exp()
    }
    fn r_v(sigma: f64, tau: f64, r: f64) -> f64 {
        sigma * sigma * (1.0 - r / (2.0 * tau)) * (-r / tau).exp()
    }

    /// `n` samples of component `k` (0 u, 1 v, 2 w) of a calm-mean wind
    /// with all three scales `l` (m) at `dt` (s), airspeed 1 m/s (τ = l).
    fn series(k: usize, sigma: f64, l: f64, dt: f64, n: usize, seed: u64) -> Vec<f64> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let d = Dryden {
            sigma_m_s: sigma,
            length_m: [l; 3],
        };
        let mut wind = Wind::new([0.0; 3], Some(d), dt, &mut rng).unwrap();
        (0..n).map(|_| wind.step(&mut rng)[k]).collect()
    }

    fn autocov(x: &[f64], lag: usize) -> f64 {
        let n = x.len() - lag;
        (0..n).map(|i| x[i] * x[i + lag]).sum::<f64>() / n as f64
    }

    /// Variance and autocorrelation at lags 0.25τ … 2τ match the Dryden
    /// forms. Sampling error: a series of length `T` of a process with
    /// correlation time `τ` has about `T / (2τ)` independent samples, so
    /// the variance estimate's relative standard error is about
    /// `√(2 · 2τ / T)`; the bound is five of those.
    #[test]
    fn variance_and_autocorrelation_match_the_dryden_forms() {
        let (sigma, tau, dt) = (1.3, 2.0, 0.04);
        let n = 1_000_000; // T = 40 000 s = 20 000 τ
        let tol = 5.0 * (4.0 * tau / (n as f64 * dt)).sqrt() * sigma * sigma;
        for (k, form) in [
            (0usize, r_u as fn(f64, f64, f64) -> f64),
            (1, r_v),
            (2, r_v),
        ] {
            let x = series(k, sigma, tau, dt, n, 7 + k as u64);
            let mean = x.iter().sum::<f64>() / n as f64;
            assert!(
                mean.abs() < 5.0 * sigma * (2.0 * tau / (n as f64 * dt)).sqrt(),
                "{k}: mean {mean}"
            );
            for lag_tau in [0.0, 0.25, 0.5, 1.0, 2.0] {
                let lag = (lag_tau * tau / dt).round() as usize;
                let got = autocov(&x, lag);
                let want = form(sigma, tau, lag as f64 * dt);
                assert!(
                    (got - want).abs() < tol,
                    "component {k}, lag {lag_tau}τ: {got} vs {want} (±{tol})"
                );
            }
        }
    }

    /// Welch's estimate (Hann window, 50 % overlap) of the one-sided
    /// spectrum matches `Φ(ω)` of the Dryden forms at frequencies from
    /// 0.3/τ to 3/τ. With `K` segments each bin's estimate has a relative
    /// standard deviation of about `1/√K` (a little more with overlap);
    /// averaging three neighbouring bins and allowing 5 σ bounds it.
    #[test]
    fn the_spectra_match_the_dryden_forms() {
        let (sigma, tau, dt) = (1.0, 1.0, 0.05);
        let seg = 1024; // 51.2 s = 51 τ per segment
        let n_seg = 400;
        let n = seg * (n_seg + 1) / 2;
        let phi_u = |w: f64| sigma * sigma * 2.0 * tau / PI / (1.0 + (tau * w).powi(2));
        let phi_v = |w: f64| {
            let a = (tau * w).powi(2);
            sigma * sigma * tau / PI * (1.0 + 3.0 * a) / (1.0 + a).powi(2)
        };
        let hann: Vec<f64> = (0..seg)
            .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos())
            .collect();
        let u2: f64 = hann.iter().map(|h| h * h).sum();
        for k in 0..3 {
            let x = series(k, sigma, tau, dt, n, 100 + k as u64);
            for target in [0.3, 1.0, 3.0] {
                let bin = (target / tau * seg as f64 * dt / (2.0 * PI)).round() as usize;
                let mut est = 0.0;
                let mut want = 0.0;
                for b in bin - 1..=bin + 1 {
                    let w = 2.0 * PI * b as f64 / (seg as f64 * dt);
                    let mut p = 0.0;
                    let mut count = 0;
                    let mut start = 0;
                    while start + seg <= x.len() {
                        let (mut re, mut im) = (0.0, 0.0);
                        for i in 0..seg {
                            let a = -w * i as f64 * dt;
                            let y = x[start + i] * hann[i];
                            re += y * a.cos();
                            im += y * a.sin();
                        }
                        // one-sided density in rad/s: |X|² Δt / (π Σ h²)
                        p += (re * re + im * im) * dt / (PI * u2);
                        count += 1;
                        start += seg / 2;
                    }
                    est += p / count as f64;
                    want += if k == 0 { phi_u(w) } else { phi_v(w) };
                }
                let rel = (est - want).abs() / want;
                let bound = 5.0 * 1.2 / (3.0 * n_seg as f64).sqrt();
                assert!(
                    rel < bound,
                    "component {k} at ω = {target}/τ: {est} vs {want} (rel {rel:.3} > {bound:.3})"
                );
            }
        }
    }

    #[test]
    fn the_variance_does_not_depend_on_the_step() {
        // exact discretisation: the same σ² at a step 20× below τ and 50×
        // above it (an Euler step would give σ² (1 + O(Δt/τ)) or diverge);
        // the estimate's relative standard error is about √(2 (1 + 2τ/Δt) / n)
        let (sigma, tau, n) = (2.0, 0.01, 200_000);
        for dt in [0.0005, 0.5] {
            for k in 0..3 {
                let x = series(k, sigma, tau, dt, n, 3 + k as u64);
                let var = autocov(&x, 0);
                let rel = 5.0 * (2.0 * (1.0 + 2.0 * tau / dt) / n as f64).sqrt();
                assert!(
                    (var / (sigma * sigma) - 1.0).abs() < rel,
                    "dt {dt}, component {k}: var {var} (±{rel})"
                );
            }
        }
    }

    #[test]
    fn without_turbulence_the_wind_is_the_mean_and_draws_nothing() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut wind = Wind::new([3.0, -1.0, 0.0], None, 0.001, &mut rng).unwrap();
        let before = rng.clone();
        for _ in 0..10 {
            assert_eq!(wind.step(&mut rng), Vector3::new(3.0, -1.0, 0.0));
        }
        assert_eq!(rng, before);
    }

    #[test]
    fn u_is_along_the_mean_wind() {
        // mean along +y: the along-wind (first-order) component is world y
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let d = Dryden {
            sigma_m_s: 1.0,
            length_m: [50.0, 1e-3, 1e-3],
        };
        let mut wind = Wind::new([0.0, 4.0, 0.0], Some(d), 0.01, &mut rng).unwrap();
        // v and w decorrelate in a fraction of a millisecond (τ = 0.25 ms),
        // u in 12.5 s: world y (along) stays correlated from step to step
        // (a step's change has σ √(1 − φ²) = 0.04 m/s), world x (across) not
        let y: Vec<f64> = (0..10_000).map(|_| wind.step(&mut rng).y - 4.0).collect();
        let lag1 = autocov(&y, 1) / autocov(&y, 0);
        assert!(lag1 > 0.99, "along-wind lag-1 correlation {lag1}");
        let x: Vec<f64> = (0..10_000).map(|_| wind.step(&mut rng).x).collect();
        let lag1 = autocov(&x, 1) / autocov(&x, 0);
        assert!(lag1.abs() < 0.05, "across-wind lag-1 correlation {lag1}");
    }

    #[test]
    fn low_altitude_scales_follow_mil_f_8785c() {
        // h = 100 ft: L_w = 100 ft, L_u = 100 / (0.177 + 0.0823)^1.2 ft
        let d = Dryden::low_altitude(1.0, 100.0 * M_PER_FT);
        assert!((d.length_m[2] - 30.48).abs() < 1e-9);
        let l_u = 100.0 / 0.2593f64.powf(1.2) * M_PER_FT;
        assert!((d.length_m[0] - l_u).abs() < 1e-6, "{}", d.length_m[0]);
        // below 10 ft the model's floor applies
        assert_eq!(
            Dryden::low_altitude(1.0, 1.0),
            Dryden::low_altitude(1.0, 3.048)
        );
    }

    fn config(turbulence: Turbulence, gusts: Vec<Gust>) -> WindConfig {
        WindConfig {
            mean_m_s: [3.0, 0.0, 0.0],
            turbulence,
            sigma_m_s: if turbulence == Turbulence::Dryden {
                1.0
            } else {
                0.0
            },
            seed: None,
            gusts,
        }
    }

    #[test]
    fn each_vehicle_has_its_own_reproducible_stream() {
        let cfg = config(Turbulence::Dryden, vec![]);
        let series = |id: u32, seed: u64| {
            let mut f = WindField::new(&cfg, seed, 0.001);
            f.add(0).unwrap();
            f.add(1).unwrap();
            (0..200)
                .map(|k| f.step(id, k as f64 * 0.001).unwrap())
                .collect::<Vec<_>>()
        };
        assert_eq!(series(0, 4), series(0, 4));
        assert_ne!(series(0, 4), series(1, 4));
        assert_ne!(series(0, 4), series(0, 5));
        // a config seed replaces the run's
        let seeded = WindConfig {
            seed: Some(9),
            ..cfg.clone()
        };
        let mut a = WindField::new(&seeded, 4, 0.001);
        let mut b = WindField::new(&seeded, 5, 0.001);
        a.add(0).unwrap();
        b.add(0).unwrap();
        assert_eq!(a.step(0, 0.0), b.step(0, 0.0));
        // no wind for a vehicle never added
        assert_eq!(a.step(7, 0.0), None);
    }

    #[test]
    fn a_step_gust_adds_to_the_mean_while_it_blows() {
        let gust = Gust {
            at_s: 1.0,
            end_s: Some(2.0),
            delta_m_s: [0.0, 5.0, 0.0],
        };
        let mut f = WindField::new(&config(Turbulence::None, vec![gust]), 1, 0.001);
        f.add(3).unwrap();
        assert_eq!(f.step(3, 0.999), Some(Vector3::new(3.0, 0.0, 0.0)));
        assert_eq!(f.step(3, 1.0), Some(Vector3::new(3.0, 5.0, 0.0)));
        assert_eq!(f.step(3, 1.999), Some(Vector3::new(3.0, 5.0, 0.0)));
        assert_eq!(f.step(3, 2.0), Some(Vector3::new(3.0, 0.0, 0.0)));
    }

    #[test]
    fn bad_parameters_are_named_errors() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        assert!(Wind::new([f64::NAN, 0.0, 0.0], None, 0.001, &mut rng).is_err());
        let d = Dryden {
            sigma_m_s: 1.0,
            length_m: [1.0, 0.0, 1.0],
        };
        let e = Wind::new([0.0; 3], Some(d), 0.001, &mut rng).unwrap_err();
        assert!(e.to_string().contains("length_m"), "{e}");
        let d = Dryden {
            sigma_m_s: -1.0,
            length_m: [1.0; 3],
        };
        assert!(Wind::new([0.0; 3], Some(d), 0.001, &mut rng).is_err());
        assert!(Wind::new([0.0; 3], None, 0.0, &mut rng).is_err());
    }
}
