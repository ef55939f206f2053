//! Truth simulator for the estimator tests (test-only).
//!
//! Trajectories are analytic: position, velocity and acceleration in closed
//! form; the attitude follows from differential flatness (Mellinger & Kumar,
//! ICRA 2011): thrust axis `z_b = (a − g)/|a − g|`, heading
//! `x_c = (cos ψ, sin ψ, 0)`, `y_b = z_b × x_c / |·|`, `x_b = y_b × z_b`.
//! The IMU sees the exact specific force `f = Rᵀ(a − g)` and the body rate
//! `ω = Log(R(t−h)ᵀ R(t+h)) / 2h` with `h = 1e-4 s`, a central difference
//! of the analytic attitude with error `O(h² |ω̈|) ≈ 1e-8 rad/s` — four
//! orders of magnitude below the gyro noise.
//!
//! Sensor models (each with its own ChaCha stream so that changing one
//! sensor's schedule does not change another sensor's noise):
//! * IMU: white noise of density σ (per-sample std σ/√Δt) plus bias random
//!   walk (per-sample increment std σ_rw √Δt), on accel and gyro;
//! * mocap: `p + n_p`, `q ⊗ Exp(n_θ)`;
//! * GPS: `p + n_p`, `v + n_v` (white);
//! * baro: `z + b_b + n`, `b_b` a random walk.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_core::so3;
use swarm_proto::plant_to_agent::{BaroSample, GpsSample, ImuSample, MocapSample};

pub const G: f64 = 9.81;

/// Exact state at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    pub q: UnitQuaternion<f64>,
    pub w: Vector3<f64>,
    /// Specific force in body frame.
    pub f: Vector3<f64>,
}

#[derive(Debug, Clone, Copy)]
pub enum Trajectory {
    /// Hover at `p` with constant yaw.
    Hover { p: Vector3<f64>, yaw: f64 },
    /// Hover at (r, 0, h) until `t_start`, smooth quintic ramp of the phase
    /// rate over `ramp_s`, then a circle of radius `r` at height `h` with
    /// period `period_s`. Yaw `ψ = yaw0 + yaw_amp sin(yaw_rate t)`.
    Circle {
        r: f64,
        h: f64,
        period_s: f64,
        t_start: f64,
        ramp_s: f64,
        yaw0: f64,
        yaw_amp: f64,
        yaw_rate: f64,
    },
}

impl Trajectory {
    /// The standard test circle: r = 1 m, h = 1 m, T = 4 s, hover 2 s, ramp 2 s.
    pub fn test_circle() -> Self {
        Trajectory::Circle {
            r: 1.0,
            h: 1.0,
            period_s: 4.0,
            t_start: 2.0,
            ramp_s: 2.0,
            yaw0: 0.3,
            yaw_amp: 0.5,
            yaw_rate: 0.8,
        }
    }

    pub fn test_hover() -> Self {
        Trajectory::Hover {
            p: Vector3::new(0.0, 0.0, 1.0),
            yaw: 0.3,
        }
    }

    /// Position, velocity, acceleration (world).
    pub fn pva(&self, t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        match *self {
            Trajectory::Hover { p, .. } => (p, Vector3::zeros(), Vector3::zeros()),
            Trajectory::Circle {
                r,
                h,
                period_s,
                t_start,
                ramp_s,
                ..
            } => {
                let w = std::f64::consts::TAU / period_s;
                // Phase φ, rate φ', acceleration φ''.
                let (phi, dphi, ddphi) = if t <= t_start {
                    (0.0, 0.0, 0.0)
                } else if t < t_start + ramp_s {
                    let [int_s, s, ds, _, _] =
                        swarm_core::smoothstep::quintic((t - t_start) / ramp_s);
                    (w * ramp_s * int_s, w * s, w * ds / ramp_s)
                } else {
                    (w * ramp_s * 0.5 + w * (t - t_start - ramp_s), w, 0.0)
                };
                let (s, c) = phi.sin_cos();
                let p = Vector3::new(r * c, r * s, h);
                let v = Vector3::new(-r * s, r * c, 0.0) * dphi;
                let a = Vector3::new(-r * s, r * c, 0.0) * ddphi
                    - Vector3::new(r * c, r * s, 0.0) * dphi * dphi;
                (p, v, a)
            }
        }
    }

    pub fn yaw(&self, t: f64) -> f64 {
        match *self {
            Trajectory::Hover { yaw, .. } => yaw,
            Trajectory::Circle {
                yaw0,
                yaw_amp,
                yaw_rate,
                ..
            } => yaw0 + yaw_amp * (yaw_rate * t).sin(),
        }
    }

    /// Flat-output attitude.
    pub fn attitude(&self, t: f64) -> UnitQuaternion<f64> {
        let (_, _, a) = self.pva(t);
        let zb = (a + Vector3::new(0.0, 0.0, G)).normalize();
        let psi = self.yaw(t);
        let xc = Vector3::new(psi.cos(), psi.sin(), 0.0);
        let yb = zb.cross(&xc).normalize();
        let xb = yb.cross(&zb);
        let r = Matrix3::from_columns(&[xb, yb, zb]);
        so3::quat_from_rot(&r)
    }

    pub fn truth(&self, t: f64) -> Truth {
        let (p, v, a) = self.pva(t);
        let q = self.attitude(t);
        let h = 1e-4;
        let w = so3::log(&(self.attitude(t - h).inverse() * self.attitude(t + h))) / (2.0 * h);
        let f = q.inverse() * (a + Vector3::new(0.0, 0.0, G));
        Truth { p, v, q, w, f }
    }
}

/// Sensor noise of the simulated vehicle.
#[derive(Debug, Clone, Copy)]
pub struct SimNoise {
    pub accel_nd: f64,
    pub gyro_nd: f64,
    pub accel_rw: f64,
    pub gyro_rw: f64,
    pub accel_bias0: Vector3<f64>,
    pub gyro_bias0: Vector3<f64>,
    pub mocap_pos: f64,
    pub mocap_att: f64,
    pub gps_pos: f64,
    pub gps_vel: f64,
    pub baro: f64,
    pub baro_rw: f64,
    pub baro_bias0: f64,
}

impl Default for SimNoise {
    /// Same numbers as the filter defaults (BMI088-class IMU); turn-on
    /// biases of about half the filter's initial σ.
    fn default() -> Self {
        Self {
            accel_nd: 2.0e-3,
            gyro_nd: 2.5e-4,
            accel_rw: 1.0e-3,
            gyro_rw: 5.0e-5,
            accel_bias0: Vector3::new(0.05, -0.04, 0.06),
            gyro_bias0: Vector3::new(0.01, -0.008, 0.005),
            mocap_pos: 1.0e-3,
            mocap_att: 0.1f64.to_radians(),
            gps_pos: 0.3,
            gps_vel: 0.1,
            baro: 0.1,
            baro_rw: 0.01,
            baro_bias0: 0.4,
        }
    }
}

pub struct Sensors {
    pub noise: SimNoise,
    pub ba: Vector3<f64>,
    pub bg: Vector3<f64>,
    pub bb: f64,
    rng_imu: ChaCha8Rng,
    rng_mocap: ChaCha8Rng,
    rng_gps: ChaCha8Rng,
    rng_baro: ChaCha8Rng,
}

fn gauss(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

fn gauss3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::new(gauss(rng), gauss(rng), gauss(rng))
}

impl Sensors {
    pub fn new(noise: SimNoise, seed: u64) -> Self {
        let mk = |k: u64| {
            ChaCha8Rng::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(k))
        };
        Self {
            ba: noise.accel_bias0,
            bg: noise.gyro_bias0,
            bb: noise.baro_bias0,
            noise,
            rng_imu: mk(1),
            rng_mocap: mk(2),
            rng_gps: mk(3),
            rng_baro: mk(4),
        }
    }

    /// IMU sample at `t`; the biases first take a random-walk step of `dt`.
    pub fn imu(&mut self, tr: &Truth, t: f64, dt: f64) -> ImuSample {
        let n = self.noise;
        let r = &mut self.rng_imu;
        self.ba += gauss3(r) * (n.accel_rw * dt.sqrt());
        self.bg += gauss3(r) * (n.gyro_rw * dt.sqrt());
        let a = tr.f + self.ba + gauss3(r) * (n.accel_nd / dt.sqrt());
        let g = tr.w + self.bg + gauss3(r) * (n.gyro_nd / dt.sqrt());
        ImuSample {
            t,
            accel: [a.x, a.y, a.z],
            gyro: [g.x, g.y, g.z],
        }
    }

    pub fn mocap(&mut self, tr: &Truth, t: f64) -> MocapSample {
        let n = self.noise;
        let r = &mut self.rng_mocap;
        let p = tr.p + gauss3(r) * n.mocap_pos;
        let q = tr.q * so3::exp(&(gauss3(r) * n.mocap_att));
        MocapSample {
            t,
            p: [p.x, p.y, p.z],
            q_wxyz: so3::quat_to_wxyz(&q),
        }
    }

    pub fn gps(&mut self, tr: &Truth, t: f64) -> GpsSample {
        let n = self.noise;
        let r = &mut self.rng_gps;
        let p = tr.p + gauss3(r) * n.gps_pos;
        let v = tr.v + gauss3(r) * n.gps_vel;
        GpsSample {
            t,
            p: [p.x, p.y, p.z],
            v: [v.x, v.y, v.z],
        }
    }

    /// Baro sample at `t`; the bias first takes a random-walk step of `dt`.
    pub fn baro(&mut self, tr: &Truth, t: f64, dt: f64) -> BaroSample {
        let n = self.noise;
        let r = &mut self.rng_baro;
        self.bb += gauss(r) * n.baro_rw * dt.sqrt();
        BaroSample {
            t,
            z: tr.p.z + self.bb + gauss(r) * n.baro,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truth_is_self_consistent() {
        // Integrating the truth ω and specific force reproduces the analytic
        // attitude and velocity (checks the flatness map and signs).
        let tr = Trajectory::test_circle();
        let dt = 1e-4;
        let mut q = tr.truth(0.0).q;
        let mut v = tr.truth(0.0).v;
        let g = Vector3::new(0.0, 0.0, -G);
        let mut t = 0.0;
        while t < 6.0 - 0.5 * dt {
            let a = tr.truth(t);
            let b = tr.truth(t + dt);
            let w = 0.5 * (a.w + b.w);
            let qm = q * so3::exp(&(w * 0.5 * dt));
            let f = 0.5 * (a.f + b.f);
            v += (qm * f + g) * dt;
            q = qm * so3::exp(&(w * 0.5 * dt));
            t += dt;
        }
        let end = tr.truth(t);
        assert!(
            q.angle_to(&end.q) < 1e-6,
            "attitude drift {}",
            q.angle_to(&end.q)
        );
        assert!(
            (v - end.v).norm() < 1e-5,
            "velocity drift {}",
            (v - end.v).norm()
        );
        // Circle speed and specific force magnitude.
        let c = tr.truth(10.0);
        let w = std::f64::consts::TAU / 4.0;
        assert!((c.v.norm() - w).abs() < 1e-9);
        assert!((c.f.norm() - (G * G + w.powi(4)).sqrt()).abs() < 1e-9);
        assert!(c.f.x.abs() < 1e-9 && c.f.y.abs() < 1e-9);
        // Hover: accelerometer reads +g on z.
        let h = Trajectory::test_hover().truth(1.0);
        assert!((h.f - Vector3::new(0.0, 0.0, G)).norm() < 1e-12);
        assert!(h.w.norm() < 1e-9);
    }
}
