//! What the vehicle should track next, as one type: [`Reference`] (a hold
//! point, a trajectory, a periodic path, a roll pass, the formation's slot),
//! evaluated in one place ([`Reference::setpoint`]) to one [`Setpoint`]
//! (flat outputs `(x, y, z, ψ)` with derivatives up to snap for the position
//! controllers, or an attitude setpoint for the attitude-only controller).
//! The agent's mission layer builds it from commands.
//!
//! Besides the proto [`Trajectory`], two analytic periodic references are
//! provided (circle and figure eight), entered and left with a smooth phase
//! ramp so that every derivative up to snap is continuous: the phase `s(t)`
//! has `ṡ` rising from 0 to 1 with the quintic smoothstep
//! `β(u) = 10u³ − 15u⁴ + 6u⁵` over `ramp_s`, cruising at 1, and falling back
//! symmetrically; the shape is `f(s)` and the reference `x(t) = f(s(t))`,
//! differentiated by Faà di Bruno's formula up to the fourth order.

use crate::control::AttitudeSetpoint;
use crate::planning::roll_pass::RollPassPlan;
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
    /// On the ground, rotors stopped (or recovering: no reference point).
    Idle,
    Hold(FlatOutputs),
    Trajectory(Trajectory),
    Periodic(Periodic),
    /// A roll pass through a slot (Mellinger, Michael & Kumar, IJRR 2012;
    /// [`crate::planning::roll_pass`]): the approach trajectory, then, once
    /// `rolling`, the attitude segment without a position loop. The
    /// sequential composition is [`Reference::advance_roll_pass`].
    RollPass {
        plan: RollPassPlan,
        rolling: bool,
    },
    /// The formation's slot, which the formation behaviour gives each tick
    /// (see [`Reference::setpoint`]); `hold` is the point a later command
    /// starts from (the last estimate with the slot's yaw) and the setpoint
    /// while no slot is given.
    Formation {
        hold: FlatOutputs,
    },
}

/// What one tick's controller tracks: flat outputs for the hover and SE(3)
/// controllers, or an attitude setpoint for the attitude-only controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    Flat(FlatOutputs),
    Attitude(AttitudeSetpoint),
}

impl Setpoint {
    /// The reference position, m (none for an attitude setpoint).
    pub fn p_m(&self) -> Option<Vector3<f64>> {
        match self {
            Setpoint::Flat(f) => Some(f.p),
            Setpoint::Attitude(_) => None,
        }
    }
}

/// A formation slot as the formation behaviour gives it at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// The slot reference to track.
    pub reference: FlatOutputs,
    /// The point a later command starts from.
    pub hold: FlatOutputs,
}

/// What the sequential composition of a roll pass did at one tick
/// ([`Reference::advance_roll_pass`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RollTransition {
    /// Nothing switched (or the reference is no roll pass).
    None,
    /// The approach ended while tracked: the attitude segment started.
    Rolling,
    /// The approach ended untracked: it is flown on as a plain trajectory.
    NotTracked,
    /// The attitude segment ended: no reference (the supervisor recovers).
    Finished,
}

/// Time tolerance of the roll pass's switches, s.
const SWITCH_TOLERANCE_S: f64 = 1e-9;

impl Reference {
    /// The reference point at `t` (where a new command starts from), or
    /// `None` when idle or rolling.
    pub fn eval(&self, t: f64) -> Option<FlatOutputs> {
        match self {
            Reference::Idle => None,
            Reference::Hold(f) | Reference::Formation { hold: f } => Some(*f),
            Reference::Trajectory(tr) => Some(tr.eval(t)),
            Reference::Periodic(p) => Some(p.eval(t)),
            Reference::RollPass { plan, rolling } => (!rolling).then(|| plan.approach.eval(t)),
        }
    }

    /// The setpoint to track at `t`: the one place every kind is evaluated.
    /// For the formation, `slot` is asked for the slot (it runs the
    /// formation behaviour; `None` when it cannot, e.g. without a usable
    /// estimate, and the hold point is tracked); no other kind calls it.
    pub fn setpoint(&mut self, t: f64, slot: impl FnOnce() -> Option<Slot>) -> Option<Setpoint> {
        match self {
            Reference::Formation { hold } => match slot() {
                Some(s) => {
                    *hold = s.hold;
                    Some(Setpoint::Flat(s.reference))
                }
                None => Some(Setpoint::Flat(*hold)),
            },
            Reference::RollPass {
                plan,
                rolling: true,
            } => Some(Setpoint::Attitude(plan.attitude.setpoint(t))),
            _ => self.eval(t).map(Setpoint::Flat),
        }
    }

    /// End time of a moving reference (a roll pass: of its approach, while
    /// it is flown).
    pub fn t_end(&self) -> Option<f64> {
        match self {
            Reference::Trajectory(tr) => Some(tr.t_end()),
            Reference::Periodic(p) => Some(p.t_end()),
            Reference::RollPass {
                plan,
                rolling: false,
            } => Some(plan.approach.t_end()),
            _ => None,
        }
    }

    /// Sequential composition of a roll pass (trajectory controller →
    /// attitude-only controller → recovery): at the end of the approach the
    /// attitude segment starts if `tracking` (the supervisor tracks the
    /// approach, so the entry state is close to the planned one), else the
    /// approach stays a plain trajectory; at the end of the attitude segment
    /// the reference becomes [`Reference::Idle`].
    pub fn advance_roll_pass(&mut self, t: f64, tracking: bool) -> RollTransition {
        let Reference::RollPass { plan, rolling } = self else {
            return RollTransition::None;
        };
        if !*rolling && t + SWITCH_TOLERANCE_S >= plan.attitude.t0_s {
            if tracking {
                *rolling = true;
                return RollTransition::Rolling;
            }
            *self = Reference::Trajectory(plan.approach.clone());
            return RollTransition::NotTracked;
        }
        if *rolling && t + SWITCH_TOLERANCE_S >= plan.attitude.t_end_s() {
            *self = Reference::Idle;
            return RollTransition::Finished;
        }
        RollTransition::None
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

    /// A roll pass whose approach runs from 1 s to 2 s and whose attitude
    /// segment starts at 2 s.
    fn roll_pass() -> (RollPassPlan, f64) {
        let attitude = crate::planning::roll_pass::AttitudeSegment {
            t0_s: 2.0,
            heading_rad: 0.0,
            roll_rad: 1.0,
            rise_s: 0.2,
            hold_s: 0.1,
            mass_kg: 0.03,
            thrust_floor_n: 0.06,
            thrust_per_roll_acc: 1e-3,
            entry_p: Vector3::new(1.0, 0.0, 1.0),
            entry_v: Vector3::new(1.0, 0.0, 0.0),
        };
        let approach = Trajectory::line(1.0, Vector3::z(), Vector3::new(1.0, 0.0, 1.0), 0.0, 1.0);
        (RollPassPlan { approach, attitude }, attitude.t_end_s())
    }

    #[test]
    fn a_roll_pass_rolls_at_the_end_of_its_tracked_approach_then_ends_idle() {
        let (plan, t_end) = roll_pass();
        let mut r = Reference::RollPass {
            plan,
            rolling: false,
        };
        let no_slot = || -> Option<Slot> { panic!("only the formation asks for a slot") };
        assert_eq!(r.t_end(), Some(2.0));
        assert_eq!(r.advance_roll_pass(1.5, true), RollTransition::None);
        assert!(matches!(r.setpoint(1.5, no_slot), Some(Setpoint::Flat(_))));
        // the switch is 1e-9 s early at the latest
        assert_eq!(r.advance_roll_pass(2.0 - 2e-9, true), RollTransition::None);
        assert_eq!(
            r.advance_roll_pass(2.0 - 5e-10, true),
            RollTransition::Rolling
        );
        assert_eq!((r.eval(2.1), r.t_end()), (None, None));
        let sp = r.setpoint(2.1, no_slot);
        assert!(matches!(sp, Some(Setpoint::Attitude(_))) && sp.and_then(|s| s.p_m()).is_none());
        assert_eq!(
            r.advance_roll_pass(t_end - 2e-9, true),
            RollTransition::None
        );
        assert_eq!(r.advance_roll_pass(t_end, true), RollTransition::Finished);
        assert_eq!(r, Reference::Idle);
    }

    #[test]
    fn an_untracked_roll_pass_approach_is_flown_on_as_a_trajectory() {
        let (plan, _) = roll_pass();
        let approach = plan.approach.clone();
        let mut r = Reference::RollPass {
            plan,
            rolling: false,
        };
        assert_eq!(r.advance_roll_pass(2.0, false), RollTransition::NotTracked);
        assert_eq!(r, Reference::Trajectory(approach));
        assert_eq!(r.advance_roll_pass(2.5, true), RollTransition::None);
    }

    #[test]
    fn the_formation_tracks_its_slot_and_keeps_the_hold_for_the_next_command() {
        let start = FlatOutputs::hold(Vector3::z(), 0.0);
        let mut r = Reference::Formation { hold: start };
        // no slot (no usable estimate): the hold point
        assert_eq!(r.setpoint(0.0, || None), Some(Setpoint::Flat(start)));
        let slot = Slot {
            reference: FlatOutputs::hold(Vector3::new(2.0, 0.0, 1.0), 0.5),
            hold: FlatOutputs::hold(Vector3::new(0.1, 0.0, 1.0), 0.5),
        };
        assert_eq!(
            r.setpoint(0.1, || Some(slot)),
            Some(Setpoint::Flat(slot.reference))
        );
        assert_eq!((r.eval(0.1), r.t_end()), (Some(slot.hold), None));
        // the other kinds never ask for a slot
        let mut hold = Reference::Hold(start);
        assert_eq!(
            hold.setpoint(0.0, || panic!("asked")),
            Some(Setpoint::Flat(start))
        );
        assert_eq!(Reference::Idle.setpoint(0.0, || panic!("asked")), None);
    }

    #[test]
    fn figure_eight_derivatives_match_finite_differences() {
        let f = Periodic::figure_eight(0.0, Vector3::new(1.0, 2.0, 1.0), [0.5, 0.3], 6.0, 1.0, 1.0);
        check_derivatives(&f, &[0.2, 0.9, 1.1, 3.0, 6.5]);
        assert!((f.eval(f.t_end()).p - f.center).norm() < 1e-9);
    }
}
