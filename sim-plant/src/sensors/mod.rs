//! Sensor models of a multirotor: IMU, motion capture, GPS, barometer, and
//! pure fault injection.
//!
//! # Timing
//! Every sensor has a rate from [`SensorsConfig`]. The plant calls
//! [`SensorSuite::sample`] after every physics step `k` (state at
//! `t = k · dt_physics`); a sensor fires at step `k` when its period has
//! elapsed, decided on the integer step count so that sample times never
//! drift: if `physics_hz / rate_hz` is an integer `n` (within 1e-9), at
//! every `k` with `k mod n = 0`; otherwise at every `k` with
//! `⌊k·rate·dt⌋ > ⌊(k−1)·rate·dt⌋` (`rate · 10 s` samples in 10 s either
//! way). Every sample is stamped `t = k · dt_physics`.
//!
//! # Noise
//! * IMU (Kalibr / Furgale discrete model): per sample of period
//!   `Δ = 1/rate`, white noise `σ_d = density / √Δ`, bias random walk
//!   `b ← b + σ_bw √Δ · N(0, 1)` (every sample, also during dropouts),
//!   initial bias `N(0, σ_b0²)` per axis. Accelerometer reads the specific
//!   force `Rᵀ(a − g)` (+9.81 on z at rest), the gyro the body rate `ω`.
//! * Mocap: position `p + N(0, σ_p²)` per axis, attitude `q ⊗ exp(δ)` with
//!   `δ ~ N(0, σ_att²)` per axis — a random rotation vector in the **body**
//!   frame composed on the true attitude.
//! * GPS: local world position and velocity plus white noise.
//! * Baro: world z plus white noise.
//!
//! # Random streams
//! One `ChaCha8Rng` per sensor per vehicle: key from the run's
//! `SimConfig::seed` (`ChaCha8Rng::seed_from_u64(seed)`), stream number
//! `(vehicle_id << 8) | kind` with `kind` = 1 IMU, 2 mocap, 3 GPS, 4 baro
//! ([`sensor_rng`]). Streams never overlap, so adding a vehicle or a sensor
//! does not change any other sensor's noise. Noise is drawn for every
//! sample whether or not a fault drops it, so faults do not shift the
//! streams either.
//!
//! # Faults
//! The scenario's `[faults]` table ([`swarm_core::faults::FaultsConfig`]):
//! dropouts, GPS outliers (once or repeating), gyro bias and extra noise,
//! applied here to the samples of the vehicles they name.

use crate::multirotor::{MultirotorState, GRAVITY};
use crate::world::Body;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_core::scenario::SensorsConfig;
use swarm_core::so3;
use swarm_proto::plant_to_agent::{
    BaroSample, GpsSample, ImuSample, MocapSample, SensorFrame, TruthSample,
};

/// Invalid sensor or fault configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SensorError {
    #[error("physics step must be a finite number > 0 s, got {0}")]
    BadStep(f64),
    #[error(
        "sensors.{sensor}.rate_hz must be in (0, physics rate {physics_hz} Hz], got {rate_hz}"
    )]
    BadRate {
        sensor: &'static str,
        rate_hz: f64,
        physics_hz: f64,
    },
    #[error("sensors.{sensor}: noise parameter {name} must be finite and >= 0, got {value}")]
    BadNoise {
        sensor: &'static str,
        name: &'static str,
        value: f64,
    },
    #[error(transparent)]
    BadFault(#[from] swarm_core::faults::FaultError),
}

/// The random stream of one sensor of one vehicle (see the module doc).
pub fn sensor_rng(sim_seed: u64, vehicle_id: u32, kind: SensorKind) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(sim_seed);
    rng.set_stream(((vehicle_id as u64) << 8) | kind as u64);
    rng
}

// ---------------------------------------------------------------- faults
pub use swarm_core::faults::{
    DropoutFault, FaultsConfig, GpsOutlierFault, GyroBiasFault, NoiseFault, SensorKind,
};

// ---------------------------------------------------------------- schedule

/// When a sensor fires, on the integer physics-step count (module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Schedule {
    /// `Some(n)`: every `n` steps.
    every: Option<u64>,
    /// `rate · dt`: samples per physics step (≤ 1).
    per_step: f64,
}

impl Schedule {
    pub fn new(rate_hz: f64, physics_dt: f64) -> Self {
        let ratio = 1.0 / (rate_hz * physics_dt);
        let n = ratio.round();
        let every = if n >= 1.0 && (ratio - n).abs() <= 1e-9 * n {
            Some(n as u64)
        } else {
            None
        };
        Self {
            every,
            per_step: rate_hz * physics_dt,
        }
    }

    /// Does the sensor fire at physics step `k`?
    // `u64::is_multiple_of` needs Rust 1.87; the workspace's rust-version is 1.85.
    #[allow(clippy::manual_is_multiple_of)]
    pub fn fires(&self, k: u64) -> bool {
        match self.every {
            Some(n) => k % n == 0,
            None => {
                if k == 0 {
                    return true;
                }
                let a = ((k - 1) as f64 * self.per_step + 1e-9).floor();
                let b = (k as f64 * self.per_step + 1e-9).floor();
                b > a
            }
        }
    }
}

// ---------------------------------------------------------------- sensors

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

fn check_noise(sensor: &'static str, items: &[(&'static str, f64)]) -> Result<(), SensorError> {
    for &(name, value) in items {
        if !(value.is_finite() && value >= 0.0) {
            return Err(SensorError::BadNoise {
                sensor,
                name,
                value,
            });
        }
    }
    Ok(())
}

fn check_rate(sensor: &'static str, rate_hz: f64, physics_dt: f64) -> Result<(), SensorError> {
    let physics_hz = 1.0 / physics_dt;
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= physics_hz * (1.0 + 1e-12)) {
        return Err(SensorError::BadRate {
            sensor,
            rate_hz,
            physics_hz,
        });
    }
    Ok(())
}

/// IMU with white noise and bias random walk.
#[derive(Debug, Clone)]
pub struct Imu {
    schedule: Schedule,
    rng: ChaCha8Rng,
    accel_sigma: f64,
    gyro_sigma: f64,
    accel_bias_step: f64,
    gyro_bias_step: f64,
    /// Current accelerometer bias, m/s².
    pub accel_bias: Vector3<f64>,
    /// Current gyro bias, rad/s.
    pub gyro_bias: Vector3<f64>,
    /// Sum of the body-frame specific force over the physics steps since
    /// the last sample, m/s², and their count.
    sf_sum: Vector3<f64>,
    sf_steps: u32,
}

/// Motion capture.
#[derive(Debug, Clone)]
pub struct Mocap {
    schedule: Schedule,
    rng: ChaCha8Rng,
    pos_sigma: f64,
    att_sigma: f64,
}

/// GPS (local frame).
#[derive(Debug, Clone)]
pub struct Gps {
    schedule: Schedule,
    rng: ChaCha8Rng,
    pos_sigma: f64,
    vel_sigma: f64,
    /// Outliers not yet applied (single-fix outliers are consumed).
    outlier_next: Vec<f64>,
}

/// Barometric altitude.
#[derive(Debug, Clone)]
pub struct Baro {
    schedule: Schedule,
    rng: ChaCha8Rng,
    sigma: f64,
}

/// All sensors of one vehicle.
#[derive(Debug, Clone)]
pub struct SensorSuite {
    pub vehicle_id: u32,
    physics_dt: f64,
    pub imu: Imu,
    pub mocap: Option<Mocap>,
    pub gps: Option<Gps>,
    pub baro: Option<Baro>,
    faults: FaultsConfig,
}

impl SensorSuite {
    /// Sensors of vehicle `vehicle_id` for physics step `physics_dt` (s),
    /// random streams from `sim_seed`, faults filtered for this vehicle.
    pub fn new(
        cfg: &SensorsConfig,
        faults: &FaultsConfig,
        sim_seed: u64,
        vehicle_id: u32,
        physics_dt: f64,
    ) -> Result<Self, SensorError> {
        if !(physics_dt.is_finite() && physics_dt > 0.0) {
            return Err(SensorError::BadStep(physics_dt));
        }
        faults.validate()?;
        let ic = &cfg.imu;
        check_rate("imu", ic.rate_hz, physics_dt)?;
        check_noise(
            "imu",
            &[
                ("accel_noise_density", ic.accel_noise_density),
                ("gyro_noise_density", ic.gyro_noise_density),
                ("accel_bias_random_walk", ic.accel_bias_random_walk),
                ("gyro_bias_random_walk", ic.gyro_bias_random_walk),
                ("accel_bias_init_m_s2", ic.accel_bias_init_m_s2),
                ("gyro_bias_init_rad_s", ic.gyro_bias_init_rad_s),
            ],
        )?;
        let period = 1.0 / ic.rate_hz;
        let mut rng = sensor_rng(sim_seed, vehicle_id, SensorKind::Imu);
        let accel_bias = normal3(&mut rng) * ic.accel_bias_init_m_s2;
        let gyro_bias = normal3(&mut rng) * ic.gyro_bias_init_rad_s;
        let imu = Imu {
            schedule: Schedule::new(ic.rate_hz, physics_dt),
            rng,
            accel_sigma: ic.accel_noise_density / period.sqrt(),
            gyro_sigma: ic.gyro_noise_density / period.sqrt(),
            accel_bias_step: ic.accel_bias_random_walk * period.sqrt(),
            gyro_bias_step: ic.gyro_bias_random_walk * period.sqrt(),
            accel_bias,
            gyro_bias,
            sf_sum: Vector3::zeros(),
            sf_steps: 0,
        };
        let mocap = if cfg.mocap.enabled {
            let m = &cfg.mocap;
            check_rate("mocap", m.rate_hz, physics_dt)?;
            check_noise(
                "mocap",
                &[
                    ("pos_noise_m", m.pos_noise_m),
                    ("att_noise_rad", m.att_noise_rad),
                ],
            )?;
            Some(Mocap {
                schedule: Schedule::new(m.rate_hz, physics_dt),
                rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Mocap),
                pos_sigma: m.pos_noise_m,
                att_sigma: m.att_noise_rad,
            })
        } else {
            None
        };
        let vehicle_faults = faults.for_vehicle(vehicle_id);
        let gps = if cfg.gps.enabled {
            let g = &cfg.gps;
            check_rate("gps", g.rate_hz, physics_dt)?;
            check_noise(
                "gps",
                &[
                    ("pos_noise_m", g.pos_noise_m),
                    ("vel_noise_m_s", g.vel_noise_m_s),
                ],
            )?;
            Some(Gps {
                schedule: Schedule::new(g.rate_hz, physics_dt),
                rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Gps),
                pos_sigma: g.pos_noise_m,
                vel_sigma: g.vel_noise_m_s,
                outlier_next: vehicle_faults.gps_outliers.iter().map(|o| o.at_s).collect(),
            })
        } else {
            None
        };
        let baro = if cfg.baro.enabled {
            let b = &cfg.baro;
            check_rate("baro", b.rate_hz, physics_dt)?;
            check_noise("baro", &[("noise_m", b.noise_m)])?;
            Some(Baro {
                schedule: Schedule::new(b.rate_hz, physics_dt),
                rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Baro),
                sigma: b.noise_m,
            })
        } else {
            None
        };
        Ok(Self {
            vehicle_id,
            physics_dt,
            imu,
            mocap,
            gps,
            baro,
            faults: vehicle_faults,
        })
    }

    /// Simulation time of physics step `k`, s.
    pub fn time_of_step(&self, k: u64) -> f64 {
        k as f64 * self.physics_dt
    }

    /// Samples of [`World`](crate::world::World) body `b` after physics step `k`.
    pub fn sample_body(&mut self, k: u64, b: &Body, frame: &mut SensorFrame) {
        self.sample(k, &b.state, &b.accel, frame)
    }

    /// Produce the samples due at physics step `k` (true state `s`, true
    /// world acceleration `accel_world`) and append them to `frame`.
    pub fn sample(
        &mut self,
        k: u64,
        s: &MultirotorState,
        accel_world: &Vector3<f64>,
        frame: &mut SensorFrame,
    ) {
        let t = self.time_of_step(k);
        let faults = &self.faults;

        let imu = &mut self.imu;
        // An integrating accelerometer: it reports the mean specific force
        // over its sample interval (delta-velocity / interval), so short
        // events such as a touchdown impulse are seen in full, not aliased.
        imu.sf_sum += s.q.inverse_transform_vector(&(accel_world - GRAVITY));
        imu.sf_steps += 1;
        if imu.schedule.fires(k) {
            let f = faults.noise_factor(SensorKind::Imu, t);
            let na = normal3(&mut imu.rng) * (imu.accel_sigma * f);
            let ng = normal3(&mut imu.rng) * (imu.gyro_sigma * f);
            let specific = imu.sf_sum / f64::from(imu.sf_steps.max(1));
            imu.sf_sum = Vector3::zeros();
            imu.sf_steps = 0;
            let accel = specific + imu.accel_bias + na;
            let gyro = s.w + imu.gyro_bias + faults.gyro_offset(t) + ng;
            // Bias random walk to the next sample.
            imu.accel_bias += normal3(&mut imu.rng) * imu.accel_bias_step;
            imu.gyro_bias += normal3(&mut imu.rng) * imu.gyro_bias_step;
            if !faults.dropped(SensorKind::Imu, t) {
                frame.imu.push(ImuSample {
                    t,
                    accel: accel.into(),
                    gyro: gyro.into(),
                });
            }
        }

        if let Some(m) = &mut self.mocap {
            if m.schedule.fires(k) {
                let f = faults.noise_factor(SensorKind::Mocap, t);
                let dp = normal3(&mut m.rng) * (m.pos_sigma * f);
                let dth = normal3(&mut m.rng) * (m.att_sigma * f);
                if !faults.dropped(SensorKind::Mocap, t) {
                    frame.mocap.push(MocapSample {
                        t,
                        p: (s.p + dp).into(),
                        q_wxyz: so3::quat_to_wxyz(&(s.q * so3::exp(&dth))),
                    });
                }
            }
        }

        if let Some(g) = &mut self.gps {
            if g.schedule.fires(k) {
                let f = faults.noise_factor(SensorKind::Gps, t);
                let mut p = s.p + normal3(&mut g.rng) * (g.pos_sigma * f);
                let v = s.v + normal3(&mut g.rng) * (g.vel_sigma * f);
                for (o, next) in faults.gps_outliers.iter().zip(g.outlier_next.iter_mut()) {
                    if o.hits(t, next) {
                        p += Vector3::from(o.offset_m);
                    }
                }
                if !faults.dropped(SensorKind::Gps, t) {
                    frame.gps.push(GpsSample {
                        t,
                        p: p.into(),
                        v: v.into(),
                    });
                }
            }
        }

        if let Some(b) = &mut self.baro {
            if b.schedule.fires(k) {
                let f = faults.noise_factor(SensorKind::Baro, t);
                let n: f64 = StandardNormal.sample(&mut b.rng);
                if !faults.dropped(SensorKind::Baro, t) {
                    frame.baro.push(BaroSample {
                        t,
                        z: s.p.z + n * b.sigma * f,
                    });
                }
            }
        }
    }
}

/// Ground-truth sample of a state at time `t` (for `truth`-estimator agents).
pub fn truth_sample(t: f64, s: &MultirotorState) -> TruthSample {
    TruthSample {
        t,
        p: s.p.into(),
        v: s.v.into(),
        q_wxyz: so3::quat_to_wxyz(&s.q),
        w: s.w.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::scenario::{BaroConfig, GpsConfig, ImuConfig};
    use swarm_core::G;

    const DT: f64 = 1e-3;

    fn all_on() -> SensorsConfig {
        SensorsConfig {
            gps: GpsConfig {
                enabled: true,
                ..Default::default()
            },
            baro: BaroConfig {
                enabled: true,
                ..Default::default()
            },
            ..Default::default()
        }
    }

    fn still() -> MultirotorState {
        let mut s = MultirotorState::at_rest(Vector3::new(1.0, 2.0, 3.0), 0.3);
        s.v = Vector3::new(0.1, 0.0, -0.2);
        s
    }

    /// Run `seconds` of samples of a static state; returns the frame.
    fn run(suite: &mut SensorSuite, seconds: f64, s: &MultirotorState) -> SensorFrame {
        let mut f = SensorFrame::new(suite.vehicle_id, 0, 0.0, DT);
        let n = (seconds / DT).round() as u64;
        for k in 1..=n {
            suite.sample(k, s, &Vector3::zeros(), &mut f);
        }
        f
    }

    fn std(xs: &[f64]) -> f64 {
        let m = xs.iter().sum::<f64>() / xs.len() as f64;
        (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (xs.len() - 1) as f64).sqrt()
    }

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs()
    }

    #[test]
    fn rates_over_ten_seconds() {
        let mut cfg = all_on();
        cfg.baro.rate_hz = 30.0; // does not divide 1 kHz: fractional schedule
        let mut suite = SensorSuite::new(&cfg, &FaultsConfig::default(), 1, 0, DT).unwrap();
        let f = run(&mut suite, 10.0, &still());
        assert_eq!(f.imu.len(), 2000);
        assert_eq!(f.mocap.len(), 1000);
        assert_eq!(f.gps.len(), 100);
        assert_eq!(f.baro.len(), 300);
        // Stamps are multiples of the physics step, evenly spaced, no drift.
        assert!((f.imu[0].t - 0.005).abs() < 1e-15);
        assert!((f.imu[1999].t - 10.0).abs() < 1e-12);
        assert!((f.gps[99].t - 10.0).abs() < 1e-12);
        for w in f.baro.windows(2) {
            let d = w[1].t - w[0].t;
            assert!((0.033 - 1e-9..=0.034 + 1e-9).contains(&d), "{d}");
        }
        let mut off = all_on();
        off.mocap.enabled = false;
        off.gps.enabled = false;
        off.baro.enabled = false;
        let mut suite = SensorSuite::new(&off, &FaultsConfig::default(), 1, 0, DT).unwrap();
        let f = run(&mut suite, 1.0, &still());
        assert!(f.mocap.is_empty() && f.gps.is_empty() && f.baro.is_empty());
        assert_eq!(f.imu.len(), 200);
    }

    #[test]
    fn noise_statistics_match_the_configuration() {
        let mut cfg = all_on();
        // No bias random walk / initial bias, to see the white noise alone.
        cfg.imu = ImuConfig {
            accel_bias_random_walk: 0.0,
            gyro_bias_random_walk: 0.0,
            accel_bias_init_m_s2: 0.0,
            gyro_bias_init_rad_s: 0.0,
            ..Default::default()
        };
        cfg.gps.rate_hz = 100.0;
        cfg.baro.rate_hz = 100.0;
        let mut suite = SensorSuite::new(&cfg, &FaultsConfig::default(), 42, 3, DT).unwrap();
        let s = still();
        let f = run(&mut suite, 30.0, &s);
        let tol = 0.05;
        let sig_a = cfg.imu.accel_noise_density * cfg.imu.rate_hz.sqrt();
        let sig_g = cfg.imu.gyro_noise_density * cfg.imu.rate_hz.sqrt();
        for ax in 0..3 {
            let a: Vec<f64> = f.imu.iter().map(|x| x.accel[ax]).collect();
            let g: Vec<f64> = f.imu.iter().map(|x| x.gyro[ax]).collect();
            assert!(
                close(std(&a), sig_a, tol),
                "accel {ax}: {} vs {sig_a}",
                std(&a)
            );
            assert!(
                close(std(&g), sig_g, tol),
                "gyro {ax}: {} vs {sig_g}",
                std(&g)
            );
            let p: Vec<f64> = f.mocap.iter().map(|x| x.p[ax] - s.p[ax]).collect();
            assert!(close(std(&p), cfg.mocap.pos_noise_m, tol), "mocap {ax}");
            let gp: Vec<f64> = f.gps.iter().map(|x| x.p[ax]).collect();
            let gv: Vec<f64> = f.gps.iter().map(|x| x.v[ax]).collect();
            assert!(close(std(&gp), cfg.gps.pos_noise_m, tol), "gps p {ax}");
            assert!(close(std(&gv), cfg.gps.vel_noise_m_s, tol), "gps v {ax}");
        }
        let z: Vec<f64> = f.baro.iter().map(|x| x.z).collect();
        assert!(close(std(&z), cfg.baro.noise_m, tol));
        // Mocap attitude noise: rotation vector of q_true⁻¹ q_meas (body frame).
        for ax in 0..3 {
            let d: Vec<f64> = f
                .mocap
                .iter()
                .map(|m| so3::log(&(s.q.inverse() * so3::quat_from_wxyz(m.q_wxyz).unwrap()))[ax])
                .collect();
            assert!(close(std(&d), cfg.mocap.att_noise_rad, tol), "att {ax}");
        }
    }

    #[test]
    fn bias_random_walk_increments() {
        let mut cfg = all_on();
        cfg.imu = ImuConfig {
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            ..Default::default()
        };
        let mut suite = SensorSuite::new(&cfg, &FaultsConfig::default(), 7, 0, DT).unwrap();
        let f = run(&mut suite, 30.0, &still());
        let period: f64 = 1.0 / cfg.imu.rate_hz;
        let d: Vec<f64> = f
            .imu
            .windows(2)
            .map(|w| w[1].gyro[0] - w[0].gyro[0])
            .collect();
        let expect = cfg.imu.gyro_bias_random_walk * period.sqrt();
        assert!(close(std(&d), expect, 0.05), "{} vs {expect}", std(&d));
        let d: Vec<f64> = f
            .imu
            .windows(2)
            .map(|w| w[1].accel[2] - w[0].accel[2])
            .collect();
        let expect = cfg.imu.accel_bias_random_walk * period.sqrt();
        assert!(close(std(&d), expect, 0.05));
    }

    #[test]
    fn imu_reads_plus_g_at_rest_and_specific_force_in_body() {
        let mut cfg = all_on();
        cfg.imu = ImuConfig {
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            accel_bias_random_walk: 0.0,
            gyro_bias_random_walk: 0.0,
            accel_bias_init_m_s2: 0.0,
            gyro_bias_init_rad_s: 0.0,
            ..Default::default()
        };
        let mut suite = SensorSuite::new(&cfg, &FaultsConfig::default(), 1, 0, DT).unwrap();
        let f = run(&mut suite, 0.1, &still());
        for x in &f.imu {
            assert!((x.accel[0]).abs() < 1e-12 && x.accel[1].abs() < 1e-12);
            assert!((x.accel[2] - G).abs() < 1e-12);
            assert_eq!(x.gyro, [0.0; 3]);
        }
        // Free fall reads zero; rolled 90° at rest reads +g on body y... sign:
        // R = Rx(90°) maps body y to world z, so Rᵀ(0, 0, g) = (0, g, 0).
        let mut fr = SensorFrame::new(0, 0, 0.0, DT);
        let mut s = still();
        s.w = Vector3::new(0.1, -0.2, 0.3);
        suite.sample(5, &s, &GRAVITY, &mut fr);
        assert!(Vector3::from(fr.imu[0].accel).norm() < 1e-12);
        assert_eq!(fr.imu[0].gyro, [0.1, -0.2, 0.3]);
        s.q = so3::from_rpy(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        suite.sample(10, &s, &Vector3::zeros(), &mut fr);
        let a = fr.imu[1].accel;
        assert!(a[0].abs() < 1e-12 && (a[1] - G).abs() < 1e-12 && a[2].abs() < 1e-12);
        // With the default noise the mean still reads +g.
        let mut noisy = SensorSuite::new(&all_on(), &FaultsConfig::default(), 1, 0, DT).unwrap();
        let f = run(&mut noisy, 2.0, &still());
        let mean = f.imu.iter().map(|x| x.accel[2]).sum::<f64>() / f.imu.len() as f64;
        assert!((mean - G).abs() < 0.1, "{mean}");
    }

    #[test]
    fn imu_on_a_world_body_resting_and_hovering() {
        use crate::world::{World, WorldOptions};
        use swarm_core::scenario::WorldConfig;
        let cf = crate::multirotor::tests::vehicle("crazyflie");
        let h = cf.hover_rotor_speed();
        let mut w = World::new(WorldOptions::default(), &WorldConfig::default());
        w.add(
            0,
            cf.clone(),
            MultirotorState::at_rest(Vector3::zeros(), 1.0),
        )
        .unwrap();
        w.add(
            1,
            cf.clone(),
            MultirotorState::hovering(&cf, Vector3::new(2.0, 0.0, 1.0), 0.0),
        )
        .unwrap();
        w.set_command(1, [h; 4]).unwrap();
        let mut cfg = all_on();
        cfg.imu = ImuConfig {
            accel_noise_density: 0.0,
            gyro_noise_density: 0.0,
            accel_bias_random_walk: 0.0,
            gyro_bias_random_walk: 0.0,
            accel_bias_init_m_s2: 0.0,
            gyro_bias_init_rad_s: 0.0,
            ..Default::default()
        };
        let mut suites: Vec<SensorSuite> = (0..2)
            .map(|id| SensorSuite::new(&cfg, &FaultsConfig::default(), 3, id, DT).unwrap())
            .collect();
        let mut frames: Vec<SensorFrame> =
            (0..2).map(|id| SensorFrame::new(id, 0, 0.0, DT)).collect();
        for k in 1..=100u64 {
            w.step(DT);
            for (id, (suite, frame)) in suites.iter_mut().zip(&mut frames).enumerate() {
                let body = w.body(id as u32).unwrap();
                suite.sample_body(k, body, frame);
            }
        }
        // Resting on the ground and hovering (thrust = weight) both read +g.
        for f in &frames {
            assert_eq!(f.imu.len(), 20);
            for x in &f.imu {
                assert!(
                    (Vector3::from(x.accel) - Vector3::new(0.0, 0.0, G)).norm() < 1e-9,
                    "{x:?}"
                );
            }
        }
    }

    #[test]
    fn determinism_and_independent_streams() {
        let cfg = all_on();
        let none = FaultsConfig::default();
        let frame = |seed, id| {
            let mut s = SensorSuite::new(&cfg, &none, seed, id, DT).unwrap();
            run(&mut s, 1.0, &still())
        };
        let a = frame(5, 1);
        assert_eq!(a, frame(5, 1));
        let b = frame(6, 1);
        assert_ne!(a.imu, b.imu);
        assert_ne!(a.mocap, b.mocap);
        let c = frame(5, 2);
        assert_ne!(a.imu, c.imu);
        assert_ne!(a.gps, c.gps);
        // Disabling GPS does not change the other sensors' noise.
        let mut cfg2 = cfg.clone();
        cfg2.gps.enabled = false;
        let mut s = SensorSuite::new(&cfg2, &none, 5, 1, DT).unwrap();
        let d = run(&mut s, 1.0, &still());
        assert_eq!(a.imu, d.imu);
        assert_eq!(a.mocap, d.mocap);
    }

    #[test]
    fn faults_are_applied() {
        let cfg = all_on();
        let toml_text = r#"
[[dropouts]]
sensor = "mocap"
start_s = 1.0
end_s = 1.5
[[dropouts]]
sensor = "imu"
start_s = 0.0
end_s = 10.0
ids = [99]
[[gps_outliers]]
at_s = 2.05
offset_m = [5.0, 0.0, 0.0]
[[gyro_bias]]
start_s = 3.0
offset_rad_s = [0.0, 0.0, 0.5]
[[noise]]
sensor = "baro"
start_s = 0.0
end_s = 2.0
factor = 10.0
"#;
        let faults: FaultsConfig = toml::from_str(toml_text).unwrap();
        let mut clean = SensorSuite::new(&cfg, &FaultsConfig::default(), 9, 4, DT).unwrap();
        let mut faulty = SensorSuite::new(&cfg, &faults, 9, 4, DT).unwrap();
        let s = still();
        let c = run(&mut clean, 4.0, &s);
        let f = run(&mut faulty, 4.0, &s);
        // Mocap dropout: 50 fewer samples, none in [1, 1.5); the rest identical.
        assert_eq!(c.mocap.len() - f.mocap.len(), 50);
        assert!(f.mocap.iter().all(|m| !(1.0..1.5).contains(&m.t)));
        assert_eq!(c.mocap[..99], f.mocap[..99]);
        // The IMU dropout is for vehicle 99 only.
        assert_eq!(c.imu.len(), f.imu.len());
        // One GPS outlier of 5 m at the first fix at or after 2.05 s (t = 2.1).
        let jumps: Vec<(f64, f64)> = c
            .gps
            .iter()
            .zip(&f.gps)
            .filter(|(a, b)| a.p != b.p)
            .map(|(a, b)| (b.t, b.p[0] - a.p[0]))
            .collect();
        assert_eq!(jumps.len(), 1);
        assert!((jumps[0].0 - 2.1).abs() < 1e-12 && (jumps[0].1 - 5.0).abs() < 1e-12);
        // Gyro offset from 3 s.
        for (a, b) in c.imu.iter().zip(&f.imu) {
            let d = b.gyro[2] - a.gyro[2];
            let expect = if a.t >= 3.0 { 0.5 } else { 0.0 };
            assert!((d - expect).abs() < 1e-12, "t {} d {d}", a.t);
        }
        // Baro noise ×10 before 2 s, nominal after.
        let early: Vec<f64> = f
            .baro
            .iter()
            .filter(|b| b.t < 2.0)
            .map(|b| b.z - s.p.z)
            .collect();
        let late: Vec<f64> = f
            .baro
            .iter()
            .filter(|b| b.t >= 2.0)
            .map(|b| b.z - s.p.z)
            .collect();
        assert!(std(&early) > 5.0 * cfg.baro.noise_m && std(&late) < 2.0 * cfg.baro.noise_m);
        // Invalid faults are rejected with the list and index.
        let bad: FaultsConfig = toml::from_str(
            "[[noise]]\nsensor = \"gps\"\nstart_s = 2.0\nend_s = 1.0\nfactor = 2.0\n",
        )
        .unwrap();
        let e = SensorSuite::new(&cfg, &bad, 1, 0, DT).unwrap_err();
        assert!(e.to_string().contains("faults.noise[0]"), "{e}");
        assert!(toml::from_str::<FaultsConfig>(
            "[[dropouts]]\nsensor = \"lidar\"\nstart_s = 0.0\nend_s = 1.0\n"
        )
        .is_err());
    }

    #[test]
    fn bad_configuration_is_rejected() {
        let mut cfg = all_on();
        cfg.gps.rate_hz = 2000.0;
        let e = SensorSuite::new(&cfg, &FaultsConfig::default(), 1, 0, DT).unwrap_err();
        assert!(
            matches!(e, SensorError::BadRate { sensor: "gps", .. }),
            "{e}"
        );
        let mut cfg = all_on();
        cfg.mocap.pos_noise_m = -1.0;
        assert!(SensorSuite::new(&cfg, &FaultsConfig::default(), 1, 0, DT).is_err());
        assert!(SensorSuite::new(&all_on(), &FaultsConfig::default(), 1, 0, 0.0).is_err());
    }

    #[test]
    fn schedule_fractional_and_integer() {
        let s = Schedule::new(200.0, 1e-3);
        assert_eq!((1..=1000).filter(|&k| s.fires(k)).count(), 200);
        let s = Schedule::new(333.0, 1e-3);
        assert_eq!((1..=1000).filter(|&k| s.fires(k)).count(), 333);
        let s = Schedule::new(1000.0, 1e-3);
        assert!((1..=10).all(|k| s.fires(k)));
    }
}
