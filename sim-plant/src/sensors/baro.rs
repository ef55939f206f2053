//! Barometer: world altitude with white noise (see the [module doc](super)).

use super::{check_noise, check_rate, sensor_rng, Schedule, SensorError, SensorKind};
use crate::multirotor::MultirotorState;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_core::faults::FaultsConfig;
use swarm_core::scenario::BaroConfig;
use swarm_proto::plant_to_agent::{BaroSample, SensorFrame};

/// Barometric altitude: world `z + N(0, σ²)`, m.
#[derive(Debug, Clone)]
pub struct Baro {
    schedule: Schedule,
    rng: ChaCha8Rng,
    sigma: f64,
}

impl Baro {
    /// The barometer of vehicle `vehicle_id` for physics step `physics_dt` (s).
    pub fn new(
        b: &BaroConfig,
        sim_seed: u64,
        vehicle_id: u32,
        physics_dt: f64,
    ) -> Result<Self, SensorError> {
        check_rate("baro", b.rate_hz, physics_dt)?;
        check_noise("baro", &[("noise_m", b.noise_m)])?;
        Ok(Self {
            schedule: Schedule::new(b.rate_hz, physics_dt),
            rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Baro),
            sigma: b.noise_m,
        })
    }

    /// Append the altitude of physics step `k` (time `t`, s; true state `s`)
    /// to `frame` when one is due and not dropped.
    pub fn sample(
        &mut self,
        k: u64,
        t: f64,
        s: &MultirotorState,
        faults: &FaultsConfig,
        frame: &mut SensorFrame,
    ) {
        if !self.schedule.fires(k) {
            return;
        }
        let f = faults.noise_factor(SensorKind::Baro, t);
        let n: f64 = StandardNormal.sample(&mut self.rng);
        if !faults.dropped(SensorKind::Baro, t) {
            frame.baro.push(BaroSample {
                t,
                z: s.p.z + n * self.sigma * f,
            });
        }
    }
}
