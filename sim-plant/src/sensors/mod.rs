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
//!
//! # Layout
//! One sensor per file ([`imu`], [`mocap`], [`gps`], [`baro`]), the firing
//! [`Schedule`] in `schedule.rs`, the per-vehicle [`SensorSuite`] here.

pub mod baro;
pub mod gps;
pub mod imu;
pub mod mocap;
mod schedule;

pub use baro::Baro;
pub use gps::Gps;
pub use imu::Imu;
pub use mocap::Mocap;
pub use schedule::Schedule;

use crate::multirotor::MultirotorState;
use crate::world::Body;
use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_core::scenario::SensorsConfig;
use swarm_proto::plant_to_agent::SensorFrame;

pub use swarm_core::faults::{
    DropoutFault, FaultsConfig, GpsOutlierFault, GyroBiasFault, NoiseFault, SensorKind,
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

/// Three independent standard normal draws, x then y then z.
fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
        StandardNormal.sample(rng),
    )
}

/// Every noise parameter `(name, value)` of `sensor` is finite and ≥ 0.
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

/// The rate of `sensor` is in `(0, physics rate]`, Hz.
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
    /// The configuration is checked in the order IMU, mocap, GPS, baro.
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
        let imu = Imu::new(&cfg.imu, sim_seed, vehicle_id, physics_dt)?;
        let mocap = if cfg.mocap.enabled {
            Some(Mocap::new(&cfg.mocap, sim_seed, vehicle_id, physics_dt)?)
        } else {
            None
        };
        let vehicle_faults = faults.for_vehicle(vehicle_id);
        let gps = if cfg.gps.enabled {
            let g = Gps::new(&cfg.gps, &vehicle_faults, sim_seed, vehicle_id, physics_dt)?;
            Some(g)
        } else {
            None
        };
        let baro = if cfg.baro.enabled {
            Some(Baro::new(&cfg.baro, sim_seed, vehicle_id, physics_dt)?)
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
    /// world acceleration `accel_world`, m/s²) and append them to `frame`,
    /// in the order IMU, mocap, GPS, baro.
    pub fn sample(
        &mut self,
        k: u64,
        s: &MultirotorState,
        accel_world: &Vector3<f64>,
        frame: &mut SensorFrame,
    ) {
        let t = self.time_of_step(k);
        let faults = &self.faults;
        self.imu.sample(k, t, s, accel_world, faults, frame);
        if let Some(m) = &mut self.mocap {
            m.sample(k, t, s, faults, frame);
        }
        if let Some(g) = &mut self.gps {
            g.sample(k, t, s, faults, frame);
        }
        if let Some(b) = &mut self.baro {
            b.sample(k, t, s, faults, frame);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::multirotor::GRAVITY;
    use swarm_core::scenario::{BaroConfig, GpsConfig, ImuConfig};
    use swarm_core::so3;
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
