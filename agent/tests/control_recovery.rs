//! Recovery with the supervisor (sequential composition) on the plant model:
//! inverted and thrown starts back to hover without touching the ground.
//! Controller at 200 Hz on the true state, plant RK4 at 1 kHz, aero on.
//! Print the figures with `-- --nocapture`.

use nalgebra::Vector3;
use swarm_core::so3;
use swarm_core::vehicle::{MultirotorParams, VehicleSpec};
use swarm_multirotor::control::{Mode, Supervisor, SupervisorConfig, VehicleState};
use swarm_plant::multirotor::{ModelOptions, Multirotor, MultirotorState};
use swarm_proto::trajectory::FlatOutputs;

const CTRL_DT: f64 = 0.005;
const SUBSTEPS: usize = 5;

fn vehicle(name: &str) -> MultirotorParams {
    VehicleSpec::shipped_multirotor(name).expect("a shipped vehicle")
}

struct Recovery {
    min_z: f64,
    /// first time the supervisor is in `hover`, s
    t_hover: Option<f64>,
    /// first time after which it stays in hover, at rest (|v| < 0.1 m/s,
    /// |ω| < 0.2 rad/s) until the end, s
    t_settled: Option<f64>,
    modes: Vec<Mode>,
    final_speed: f64,
    final_tilt: f64,
}

fn recover(
    name: &str,
    mut s: MultirotorState,
    duration: f64,
    reference: Option<FlatOutputs>,
) -> Recovery {
    let p = vehicle(name);
    let plant = Multirotor::new(p.clone(), ModelOptions::default());
    let mut sup = Supervisor::new(&p, SupervisorConfig::default()).expect("default config");
    sup.motor_lag().reset(s.rotor_speeds);
    let mut out = Recovery {
        min_z: s.p.z,
        t_hover: None,
        t_settled: None,
        modes: Vec::new(),
        final_speed: 0.0,
        final_tilt: 0.0,
    };
    let steps = (duration / CTRL_DT).round() as usize;
    let mut calm_since: Option<f64> = None;
    for k in 0..steps {
        let t = k as f64 * CTRL_DT;
        let seen = VehicleState {
            p: s.p,
            v: s.v,
            q: s.q,
            w: s.w,
        };
        let (cmd, mode) = sup.update(&seen, reference.as_ref(), CTRL_DT);
        if out.modes.last() != Some(&mode) {
            out.modes.push(mode);
        }
        if mode == Mode::Hover && out.t_hover.is_none() {
            out.t_hover = Some(t);
        }
        let calm = mode != Mode::Recover && s.v.norm() < 0.1 && s.w.norm() < 0.2;
        calm_since = if calm { calm_since.or(Some(t)) } else { None };
        for _ in 0..SUBSTEPS {
            plant.step(&mut s, &cmd.rotor_speeds, CTRL_DT / SUBSTEPS as f64);
            out.min_z = out.min_z.min(s.p.z);
        }
        assert!(s.is_finite(), "diverged at {t}");
    }
    out.t_settled = calm_since;
    out.final_speed = s.v.norm();
    out.final_tilt = (s.q * Vector3::z()).z.clamp(-1.0, 1.0).acos();
    out
}

fn report(label: &str, start_z: f64, r: &Recovery) {
    println!(
        "{label}: altitude lost {:.3} m (min z {:.3} m), first hover at {:?} s, at rest from {:?} s, modes {:?}, final speed {:.1e} m/s, tilt {:.1e} rad",
        start_z - r.min_z,
        r.min_z,
        r.t_hover,
        r.t_settled,
        r.modes.iter().map(|m| m.as_str()).collect::<Vec<_>>(),
        r.final_speed,
        r.final_tilt
    );
}

fn inverted_start(name: &str, roll: f64) -> MultirotorState {
    let p = vehicle(name);
    let mut s = MultirotorState::hovering(&p, Vector3::new(0.0, 0.0, 2.0), 0.0);
    s.q = so3::from_rpy(roll, 0.0, 0.0);
    s
}

#[test]
fn crazyflie_recovers_from_170_degree_roll() {
    let s = inverted_start("crazyflie", 170f64.to_radians());
    let r = recover("crazyflie", s, 6.0, None);
    report("crazyflie 170° roll at 2 m", 2.0, &r);
    assert!(r.min_z > 0.0, "touched the ground: {}", r.min_z);
    assert_eq!(r.modes.first(), Some(&Mode::Recover));
    assert!(r.t_hover.is_some() && r.t_settled.is_some());
    assert!(r.final_speed < 0.05 && r.final_tilt < 0.02);
}

#[test]
fn hummingbird_recovers_from_170_degree_roll() {
    let s = inverted_start("hummingbird", 170f64.to_radians());
    let r = recover("hummingbird", s, 6.0, None);
    report("hummingbird 170° roll at 2 m", 2.0, &r);
    assert!(r.min_z > 0.0, "touched the ground: {}", r.min_z);
    assert!(r.t_hover.is_some() && r.t_settled.is_some());
}

#[test]
fn crazyflie_recovers_from_a_throw() {
    let p = vehicle("crazyflie");
    let mut s = MultirotorState::hovering(&p, Vector3::new(0.0, 0.0, 2.0), 0.0);
    s.q = so3::from_rpy(2.0, -0.6, 1.0);
    s.w = Vector3::new(6.0, -4.0, 3.0);
    s.v = Vector3::new(2.0, -1.0, 1.0);
    let r = recover("crazyflie", s, 6.0, None);
    report(
        "crazyflie thrown (roll 115°, pitch −34°, ω = (6, −4, 3) rad/s, v = (2, −1, 1) m/s) at 2 m",
        2.0,
        &r,
    );
    assert!(r.min_z > 0.0, "touched the ground: {}", r.min_z);
    assert!(r.t_settled.is_some());
}

#[test]
fn hummingbird_recovers_from_a_throw() {
    let p = vehicle("hummingbird");
    let mut s = MultirotorState::hovering(&p, Vector3::new(0.0, 0.0, 2.0), 0.0);
    s.q = so3::from_rpy(2.0, -0.6, 1.0);
    s.w = Vector3::new(6.0, -4.0, 3.0);
    s.v = Vector3::new(2.0, -1.0, 1.0);
    let r = recover("hummingbird", s, 6.0, None);
    report("hummingbird thrown at 2 m", 2.0, &r);
    assert!(r.min_z > 0.0, "touched the ground: {}", r.min_z);
    assert!(r.t_settled.is_some());
}

/// Recovery, then hover, then track a nearby reference (the full chain).
#[test]
fn crazyflie_recover_hover_track_chain() {
    let s = inverted_start("crazyflie", 170f64.to_radians());
    let reference = FlatOutputs::hold(Vector3::new(0.0, 0.0, 1.5), 0.0);
    let r = recover("crazyflie", s, 8.0, Some(reference));
    report("crazyflie 170° roll, reference at 1.5 m", 2.0, &r);
    assert_eq!(r.modes.first(), Some(&Mode::Recover));
    assert_eq!(r.modes.last(), Some(&Mode::Track), "{:?}", r.modes);
    assert!(r.min_z > 0.0);
}

/// The stated SE(3) domain is honest on the real plant (motor lag,
/// saturation, aero): from states in the supervisor's `track` domain
/// (`V = ½ Σ e_Ω,i²/k_p,i + Ψ < 1` and a feasible wrench), the SE(3)
/// controller alone converges. (Without the feasibility condition a
/// hummingbird state with V0 = 0.91 — 74° tilt, 7 rad/s — diverges.)
#[test]
fn se3_converges_from_its_stated_domain() {
    use rand::{Rng, SeedableRng};
    use swarm_multirotor::control::{se3_attitude_lyapunov, Se3Controller, Se3Gains};
    let mut checked = 0;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    for name in ["crazyflie", "hummingbird"] {
        let p = vehicle(name);
        let g = Se3Gains::default();
        let plant = Multirotor::new(p.clone(), ModelOptions::default());
        let mut worst_v0: f64 = 0.0;
        for _ in 0..20 {
            let target = Vector3::new(0.0, 0.0, 2.0);
            let reference = FlatOutputs::hold(target, 0.0);
            // Ψ = 1 − cos θ for a rotation by θ from R_d = I: pick θ, axis, rates
            let (v0, s) = loop {
                let axis = Vector3::new(
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                    rng.gen_range(-1.0..1.0),
                );
                if axis.norm() < 0.1 {
                    continue;
                }
                let theta: f64 = rng.gen_range(0.0..1.5);
                let w = Vector3::new(
                    rng.gen_range(-15.0..15.0),
                    rng.gen_range(-15.0..15.0),
                    rng.gen_range(-6.0..6.0),
                );
                let mut s = MultirotorState::hovering(&p, target, 0.0);
                s.q = so3::exp(&(axis.normalize() * theta));
                s.w = w;
                let v0 = se3_attitude_lyapunov(
                    &w,
                    1.0 - theta.cos(),
                    g.att_kp_rp_per_s2,
                    g.att_kp_yaw_per_s2,
                );
                let seen = VehicleState {
                    p: s.p,
                    v: s.v,
                    q: s.q,
                    w: s.w,
                };
                let mut sup = Supervisor::new(&p, SupervisorConfig::default()).unwrap();
                sup.motor_lag().reset(s.rotor_speeds);
                if sup.track_domain_contains(&seen, &reference, false) {
                    assert!(v0 < 1.0);
                    break (v0, s);
                }
            };
            worst_v0 = worst_v0.max(v0);
            let mut s = s;
            let mut ctl = Se3Controller::new(&p, g).unwrap();
            ctl.motor_lag().reset(s.rotor_speeds);
            let mut min_z = s.p.z;
            for _ in 0..1200 {
                let seen = VehicleState {
                    p: s.p,
                    v: s.v,
                    q: s.q,
                    w: s.w,
                };
                let out = ctl.update(&seen, &reference, CTRL_DT);
                for _ in 0..SUBSTEPS {
                    plant.step(&mut s, &out.rotor_speeds, CTRL_DT / SUBSTEPS as f64);
                }
                min_z = min_z.min(s.p.z);
            }
            let tilt = (s.q * Vector3::z()).z.clamp(-1.0, 1.0).acos();
            assert!(
                tilt < 1e-3 && s.w.norm() < 1e-2 && (s.p - target).norm() < 0.02,
                "{name}: from V0 = {v0:.2} ended tilt {tilt}, |w| {}, |e_x| {}",
                s.w.norm(),
                (s.p - target).norm()
            );
            assert!(min_z > 1.0, "{name}: dropped to {min_z}");
        }
        println!(
            "{name}: SE(3) converged from 20 random states of its domain (largest V0 {worst_v0:.2})"
        );
        checked += 1;
    }
    assert_eq!(checked, 2);
}
