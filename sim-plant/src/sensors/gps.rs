//! GPS: local-frame position and velocity with white noise and injected
//! outliers (see the [module doc](super)).

use super::{check_noise, check_rate, normal3, sensor_rng, Schedule, SensorError, SensorKind};
use crate::multirotor::MultirotorState;
use nalgebra::Vector3;
use rand_chacha::ChaCha8Rng;
use swarm_core::faults::FaultsConfig;
use swarm_core::scenario::GpsConfig;
use swarm_proto::plant_to_agent::{GpsSample, SensorFrame};

/// GPS in the local world frame: `p + N(0, σ_p²)`, `v + N(0, σ_v²)` per
/// axis, plus the outlier offsets of the vehicle's faults.
#[derive(Debug, Clone)]
pub struct Gps {
    schedule: Schedule,
    rng: ChaCha8Rng,
    pos_sigma: f64,
    vel_sigma: f64,
    /// Outliers not yet applied (single-fix outliers are consumed).
    outlier_next: Vec<f64>,
}

impl Gps {
    /// The GPS of vehicle `vehicle_id` for physics step `physics_dt` (s);
    /// `faults` are the vehicle's own (their outliers are scheduled here).
    pub fn new(
        g: &GpsConfig,
        faults: &FaultsConfig,
        sim_seed: u64,
        vehicle_id: u32,
        physics_dt: f64,
    ) -> Result<Self, SensorError> {
        check_rate("gps", g.rate_hz, physics_dt)?;
        check_noise(
            "gps",
            &[
                ("pos_noise_m", g.pos_noise_m),
                ("vel_noise_m_s", g.vel_noise_m_s),
            ],
        )?;
        Ok(Self {
            schedule: Schedule::new(g.rate_hz, physics_dt),
            rng: sensor_rng(sim_seed, vehicle_id, SensorKind::Gps),
            pos_sigma: g.pos_noise_m,
            vel_sigma: g.vel_noise_m_s,
            outlier_next: faults.gps_outliers.iter().map(|o| o.at_s).collect(),
        })
    }

    /// Append the fix of physics step `k` (time `t`, s; true state `s`) to
    /// `frame` when one is due and not dropped.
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
        let f = faults.noise_factor(SensorKind::Gps, t);
        let mut p = s.p + normal3(&mut self.rng) * (self.pos_sigma * f);
        let v = s.v + normal3(&mut self.rng) * (self.vel_sigma * f);
        for (o, next) in faults.gps_outliers.iter().zip(self.outlier_next.iter_mut()) {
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
