//! The IMU: an integrating accelerometer and a gyro with white noise and a
//! bias random walk (Kalibr / Furgale discrete model, see the
//! [module doc](super)).

use super::{check_noise, check_rate, normal3, sensor_rng, Schedule, SensorError, SensorKind};
use crate::multirotor::{MultirotorState, GRAVITY};
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use swarm_core::faults::FaultsConfig;
use swarm_core::scenario::ImuConfig;
use swarm_proto::plant_to_agent::{ImuSample, SensorFrame};

/// IMU with white noise and bias random walk.
///
/// Per sample of period `Δ = 1/rate`: white noise `σ_d = density / √Δ`,
/// bias `b ← b + σ_bw √Δ · N(0, 1)` after every sample (also during
/// dropouts), initial bias `N(0, σ_b0²)` per axis. The accelerometer reads
/// the mean body-frame specific force `Rᵀ(a − g)` over its sample interval
/// (+9.81 m/s² on z at rest), the gyro the body rate `ω`.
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

impl Imu {
    /// The IMU of vehicle `vehicle_id` for physics step `physics_dt` (s);
    /// the initial biases are the first draws of its random stream.
    pub fn new(
        ic: &ImuConfig,
        sim_seed: u64,
        vehicle_id: u32,
        physics_dt: f64,
    ) -> Result<Self, SensorError> {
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
        Ok(Self {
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
        })
    }

    /// Accumulate physics step `k` (time `t`, s; true state `s`, true world
    /// acceleration `accel_world`, m/s²) and append a sample to `frame`
    /// when one is due and not dropped.
    pub fn sample(
        &mut self,
        k: u64,
        t: f64,
        s: &MultirotorState,
        accel_world: &Vector3<f64>,
        faults: &FaultsConfig,
        frame: &mut SensorFrame,
    ) {
        // An integrating accelerometer: it reports the mean specific force
        // over its sample interval (delta-velocity / interval), so short
        // events such as a touchdown impulse are seen in full, not aliased.
        self.sf_sum += s.q.inverse_transform_vector(&(accel_world - GRAVITY));
        self.sf_steps += 1;
        if !self.schedule.fires(k) {
            return;
        }
        let f = faults.noise_factor(SensorKind::Imu, t);
        let na = normal3(&mut self.rng) * (self.accel_sigma * f);
        let ng = normal3(&mut self.rng) * (self.gyro_sigma * f);
        let specific = self.sf_sum / f64::from(self.sf_steps.max(1));
        self.sf_sum = Vector3::zeros();
        self.sf_steps = 0;
        let accel = specific + self.accel_bias + na;
        let gyro = s.w + self.gyro_bias + faults.gyro_offset(t) + ng;
        // Bias random walk to the next sample.
        self.accel_bias += normal3(&mut self.rng) * self.accel_bias_step;
        self.gyro_bias += normal3(&mut self.rng) * self.gyro_bias_step;
        if !faults.dropped(SensorKind::Imu, t) {
            frame.imu.push(ImuSample {
                t,
                accel: accel.into(),
                gyro: gyro.into(),
            });
        }
    }
}
