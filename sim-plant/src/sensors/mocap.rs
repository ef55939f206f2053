//! Motion capture: position and attitude with white noise (see the
//! [module doc](super)).

use super::{check_noise, check_rate, normal3, sensor_rng, Schedule, SensorError, SensorKind};
use crate::multirotor::MultirotorState;
use rand_chacha::ChaCha8Rng;
use swarm_core::faults::FaultsConfig;
use swarm_core::scenario::MocapConfig;
use swarm_core::so3;
use swarm_proto::plant_to_agent::{MocapSample, SensorFrame};

/// Motion capture: position `p + N(0, σ_p²)` per axis, attitude
/// `q ⊗ exp(δ)` with `δ ~ N(0, σ_att²)` per axis, a random rotation vector
/// in the **body** frame composed on the true attitude.
#[derive(Debug, Clone)]
pub struct Mocap {
    schedule: Schedule,
    rng: ChaCha8Rng,
    pos_sigma: f64,
    att_sigma: f64,
}

impl Mocap {
    /// The motion capture of vehicle `vehicle_id` for physics step `physics_dt` (s).
    pub fn new(
        m: &MocapConfig,
        sim_seed: u64,
        vehicle_id: u32,
        physics_dt: f64,
    ) -> Result<Self, SensorError> {
        check_rate("mocap", m.rate_hz, physics_dt)?;
        check_noise(
            "mocap",
            &[
                ("pos_noise_m", m.pos_noise_m),
                ("att_noise_rad", m.att_noise_rad),
            ],
        )?;
        Ok(Self {
            schedule: Schedule::new(m.rate_hz, physics_dt),
            rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Mocap),
            pos_sigma: m.pos_noise_m,
            att_sigma: m.att_noise_rad,
        })
    }

    /// Append the sample of physics step `k` (time `t`, s; true state `s`)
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
        let f = faults.noise_factor(SensorKind::Mocap, t);
        let dp = normal3(&mut self.rng) * (self.pos_sigma * f);
        let dth = normal3(&mut self.rng) * (self.att_sigma * f);
        if !faults.dropped(SensorKind::Mocap, t) {
            frame.mocap.push(MocapSample {
                t,
                p: (s.p + dp).into(),
                q_wxyz: so3::quat_to_wxyz(&(s.q * so3::exp(&dth))),
            });
        }
    }
}
