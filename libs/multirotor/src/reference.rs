//! Reference generation: turns operator commands into a flat-output
//! reference `(x, y, z, ψ)` with derivatives up to snap, and the agent's mode.
//!
//! Besides the proto [`Trajectory`], two analytic periodic references are
//! provided (circle and figure eight), entered and left with a smooth phase
//! ramp so that every derivative up to snap is continuous: the phase `s(t)`
//! has `ṡ` rising from 0 to 1 with the quintic smoothstep
//! `β(u) = 10u³ − 15u⁴ + 6u⁵` over `ramp_s`, cruising at 1, and falling back
//! symmetrically; the shape is `f(s)` and the reference `x(t) = f(s(t))`,
//! differentiated by Faà di Bruno's formula up to the fourth order.

use nalgebra::Vector3;
use swarm_core::smoothstep::quintic;
use swarm_proto::trajectory::{FlatOutputs, Trajectory};

/// One harmonic term `a · sin(k·s + φ)` of a periodic shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Harmonic {
    pub amplitude_m: f64,
    /// Angular frequency in the phase variable, rad/s.
    pub k_rad_s: f64,
    pub phase_rad: f64,
}

impl Harmonic {
    /// `d^n/ds^n a sin(k s + φ) = a kⁿ sin(k s + φ + nπ/2)`.
    fn deriv(&self, s: f64, n: i32) -> f64 {
        self.amplitude_m
            * self.k_rad_s.powi(n)
            * (self.k_rad_s * s + self.phase_rad + n as f64 * std::f64::consts::FRAC_PI_2).sin()
    }
}

/// A smooth periodic path: `center + Σ harmonics` per axis, flown for a given
/// phase length with ramps at both ends.
#[derive(Debug, Clone, PartialEq)]
pub struct Periodic {
    pub t0_s: f64,
    pub center: Vector3<f64>,
    pub axes: [Vec<Harmonic>; 3],
    /// Total phase to fly (laps × period), s.
    pub phase_len_s: f64,
    pub ramp_s: f64,
    pub yaw: f64,
}

/// Phase `s` and its first four time derivatives.
fn phase(t: f64, len: f64, ramp: f64) -> [f64; 5] {
    // ramp-up part, u = t/ramp in [0,1]
    let up = |t: f64| -> [f64; 5] {
        let [ib, b, db, ddb, dddb] = quintic(t / ramp);
        [
            ramp * ib,
            b,
            db / ramp,
            ddb / (ramp * ramp),
            dddb / ramp.powi(3),
        ]
    };
    let total = len + ramp;
    if t <= 0.0 {
        return [0.0; 5];
    }
    if t >= total {
        return [len, 0.0, 0.0, 0.0, 0.0];
    }
    if t < ramp {
        return up(t);
    }
    if t <= total - ramp {
        return [0.5 * ramp + (t - ramp), 1.0, 0.0, 0.0, 0.0];
    }
    let m = up(total - t);
    [len - m[0], m[1], -m[2], m[3], -m[4]]
}

impl Periodic {
    /// Horizontal circle starting at `center + (r, 0, 0)`, counter-clockwise.
    pub fn circle(
        t0_s: f64,
        center: Vector3<f64>,
        radius_m: f64,
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    ) -> Self {
        let w = std::f64::consts::TAU / period_s;
        let h = |phase_rad| Harmonic {
            amplitude_m: radius_m,
            k_rad_s: w,
            phase_rad,
        };
        Self {
            t0_s,
            center,
            axes: [vec![h(std::f64::consts::FRAC_PI_2)], vec![h(0.0)], vec![]],
            phase_len_s: laps * period_s,
            ramp_s,
            yaw: 0.0,
        }
    }

    /// Figure eight `x = a sin(ωs)`, `y = b sin(2ωs)` about `center`, starting at the centre.
    pub fn figure_eight(
        t0_s: f64,
        center: Vector3<f64>,
        size_m: [f64; 2],
        period_s: f64,
        laps: f64,
        ramp_s: f64,
    ) -> Self {
        let w = std::f64::consts::TAU / period_s;
        Self {
            t0_s,
            center,
            axes: [
                vec![Harmonic {
                    amplitude_m: size_m[0],
                    k_rad_s: w,
                    phase_rad: 0.0,
                }],
                vec![Harmonic {
                    amplitude_m: size_m[1],
                    k_rad_s: 2.0 * w,
                    phase_rad: 0.0,
                }],
                vec![],
            ],
            phase_len_s: laps * period_s,
            ramp_s,
            yaw: 0.0,
        }
    }

    pub fn t_end(&self) -> f64 {
        self.t0_s + self.phase_len_s + self.ramp_s
    }

    pub fn eval(&self, t: f64) -> FlatOutputs {
        let s = phase(t - self.t0_s, self.phase_len_s, self.ramp_s);
        let mut d = [Vector3::zeros(); 5];
        for (axis, terms) in self.axes.iter().enumerate() {
            let f = |n: i32| terms.iter().map(|h| h.deriv(s[0], n)).sum::<f64>();
            let (f1, f2, f3, f4) = (f(1), f(2), f(3), f(4));
            d[0][axis] = f(0);
            d[1][axis] = f1 * s[1];
            d[2][axis] = f2 * s[1].powi(2) + f1 * s[2];
            d[3][axis] = f3 * s[1].powi(3) + 3.0 * f2 * s[1] * s[2] + f1 * s[3];
            d[4][axis] = f4 * s[1].powi(4)
                + 6.0 * f3 * s[1].powi(2) * s[2]
                + f2 * (3.0 * s[2].powi(2) + 4.0 * s[1] * s[3])
                + f1 * s[4];
        }
        FlatOutputs {
            p: self.center + d[0],
            v: d[1],
            a: d[2],
            j: d[3],
            s: d[4],
            yaw: self.yaw,
            yaw_rate: 0.0,
            yaw_acc: 0.0,
        }
    }
}

/// What the vehicle is currently asked to follow.
#[derive(Debug, Clone, PartialEq)]
pub enum Reference {
    /// On the ground, rotors stopped.
    Idle,
    Hold(FlatOutputs),
    Trajectory(Trajectory),
    Periodic(Periodic),
}

impl Reference {
    /// Flat outputs at `t`, or `None` when idle.
    pub fn eval(&self, t: f64) -> Option<FlatOutputs> {
        match self {
            Reference::Idle => None,
            Reference::Hold(f) => Some(*f),
            Reference::Trajectory(tr) => Some(tr.eval(t)),
            Reference::Periodic(p) => Some(p.eval(t)),
        }
    }

    /// End time of a moving reference.
    pub fn t_end(&self) -> Option<f64> {
        match self {
            Reference::Trajectory(tr) => Some(tr.t_end()),
            Reference::Periodic(p) => Some(p.t_end()),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check_derivatives(p: &Periodic, ts: &[f64]) {
        let h = 1e-5;
        for &t in ts {
            let (a, b, c) = (p.eval(t - h), p.eval(t), p.eval(t + h));
            let fd = |x: Vector3<f64>, y: Vector3<f64>| (y - x) / (2.0 * h);
            assert!((fd(a.p, c.p) - b.v).norm() < 1e-6, "v at {t}");
            assert!((fd(a.v, c.v) - b.a).norm() < 1e-5, "a at {t}");
            assert!((fd(a.a, c.a) - b.j).norm() < 1e-4, "j at {t}");
            assert!((fd(a.j, c.j) - b.s).norm() < 1e-3, "s at {t}");
        }
    }

    #[test]
    fn circle_derivatives_match_finite_differences() {
        let c = Periodic::circle(2.0, Vector3::new(0.0, 0.0, 1.0), 1.0, 4.0, 2.0, 1.5);
        check_derivatives(&c, &[2.3, 3.0, 3.49, 3.51, 5.0, 9.0, 10.9, 11.4]);
        // starts and ends at rest at (r, 0) from the centre
        let s = c.eval(2.0);
        assert!((s.p - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-12 && s.v.norm() < 1e-12);
        let e = c.eval(c.t_end());
        assert!((e.p - Vector3::new(1.0, 0.0, 1.0)).norm() < 1e-9 && e.v.norm() < 1e-12);
        // cruise speed r ω
        let m = c.eval(6.0);
        assert!((m.v.norm() - std::f64::consts::TAU / 4.0).abs() < 1e-12);
        assert!(((m.p - c.center).norm() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn figure_eight_derivatives_match_finite_differences() {
        let f = Periodic::figure_eight(0.0, Vector3::new(1.0, 2.0, 1.0), [0.5, 0.3], 6.0, 1.0, 1.0);
        check_derivatives(&f, &[0.2, 0.9, 1.1, 3.0, 6.5]);
        assert!((f.eval(f.t_end()).p - f.center).norm() < 1e-9);
    }
}
