//! Closed-loop tests of the SE(3) controller with the plant model
//! (RotorPy multirotor, RK4 at 1 kHz), controller at 200 Hz on the TRUE
//! state, no network. Print the figures with `-- --nocapture`.

use nalgebra::Vector3;
use swarm_core::vehicle::{MultirotorParams, VehicleSpec};
use swarm_multirotor::control::{flat_to_rotor_speeds, Se3Controller, Se3Gains, VehicleState};
use swarm_plant::multirotor::{ModelOptions, Multirotor, MultirotorState};
use swarm_proto::trajectory::FlatOutputs;

const CTRL_DT: f64 = 0.005;
const PLANT_SUBSTEPS: usize = 5;

fn vehicle(name: &str) -> MultirotorParams {
    VehicleSpec::shipped_multirotor(name).expect("a shipped vehicle")
}

fn seen(s: &MultirotorState) -> VehicleState {
    VehicleState {
        p: s.p,
        v: s.v,
        q: s.q,
        w: s.w,
    }
}

struct Run {
    /// (t, |p − p_ref|)
    err: Vec<(f64, f64)>,
    min_z: f64,
    max_rotor: f64,
}

impl Run {
    fn rms_after(&self, t0: f64) -> f64 {
        let v: Vec<f64> = self
            .err
            .iter()
            .filter(|(t, _)| *t >= t0)
            .map(|(_, e)| e * e)
            .collect();
        (v.iter().sum::<f64>() / v.len() as f64).sqrt()
    }
    fn max_after(&self, t0: f64) -> f64 {
        self.err
            .iter()
            .filter(|(t, _)| *t >= t0)
            .map(|(_, e)| *e)
            .fold(0.0, f64::max)
    }
}

fn simulate(
    params: &MultirotorParams,
    aero: bool,
    gains: Se3Gains,
    mut state: MultirotorState,
    reference: impl Fn(f64) -> FlatOutputs,
    duration: f64,
) -> Run {
    let plant = Multirotor::new(
        params.clone(),
        ModelOptions {
            aero,
            motor_lag: true,
        },
    );
    // the drag feed-forward matches the plant's aero switch
    let gains = Se3Gains {
        drag_feedforward: aero && gains.drag_feedforward,
        ..gains
    };
    let mut ctl = Se3Controller::new(params, gains).expect("valid gains");
    ctl.motor_lag().reset(state.rotor_speeds);
    let steps = (duration / CTRL_DT).round() as usize;
    let mut run = Run {
        err: Vec::with_capacity(steps),
        min_z: f64::INFINITY,
        max_rotor: 0.0,
    };
    for k in 0..steps {
        let t = k as f64 * CTRL_DT;
        let r = reference(t);
        let out = ctl.update(&seen(&state), &r, CTRL_DT);
        run.err.push((t, (state.p - r.p).norm()));
        for _ in 0..PLANT_SUBSTEPS {
            plant.step(
                &mut state,
                &out.rotor_speeds,
                CTRL_DT / PLANT_SUBSTEPS as f64,
            );
            run.min_z = run.min_z.min(state.p.z);
        }
        run.max_rotor = state
            .rotor_speeds
            .iter()
            .fold(run.max_rotor, |m, w| m.max(*w));
        if !state.is_finite() {
            run.err.push((t, f64::INFINITY));
            break;
        }
    }
    run
}

/// Circle of radius `r` at height `h`, period `T`, yaw 0, all derivatives.
fn circle(t: f64, r: f64, h: f64, period: f64) -> FlatOutputs {
    let w = std::f64::consts::TAU / period;
    let (s, c) = (w * t).sin_cos();
    FlatOutputs {
        p: Vector3::new(r * c, r * s, h),
        v: Vector3::new(-r * w * s, r * w * c, 0.0),
        a: Vector3::new(-r * w * w * c, -r * w * w * s, 0.0),
        j: Vector3::new(r * w.powi(3) * s, -r * w.powi(3) * c, 0.0),
        s: Vector3::new(r * w.powi(4) * c, r * w.powi(4) * s, 0.0),
        yaw: 0.0,
        yaw_rate: 0.0,
        yaw_acc: 0.0,
    }
}

/// The plant state exactly on the reference (attitude, body rates and
/// rotor speeds from flatness).
fn on_reference(params: &MultirotorParams, f: &FlatOutputs) -> MultirotorState {
    let (rotors, fs) = flat_to_rotor_speeds(f, params).expect("regular reference");
    let mut s = MultirotorState::hovering(params, f.p, f.yaw);
    s.v = f.v;
    s.q = swarm_core::so3::quat_from_rot(&fs.r);
    s.w = fs.w;
    s.rotor_speeds = rotors;
    s
}

fn hover_case(name: &str) -> f64 {
    let p = vehicle(name);
    let target = Vector3::new(0.0, 0.0, 1.0);
    let start = MultirotorState::hovering(&p, Vector3::new(0.1, -0.1, 0.9), 0.0);
    let run = simulate(
        &p,
        true,
        Se3Gains::default(),
        start,
        |_| FlatOutputs::hold(target, 0.3),
        10.0,
    );
    let rms = run.rms_after(4.0);
    println!(
        "{name} hover (aero on): RMS after 4 s {:.3e} m, max {:.3e} m, min z {:.3} m",
        rms,
        run.max_after(4.0),
        run.min_z
    );
    rms
}

#[test]
fn crazyflie_hover_holds_within_5_mm() {
    let rms = hover_case("crazyflie");
    assert!(rms <= 5e-3, "RMS {rms}");
}

#[test]
fn hummingbird_hover_holds_within_5_mm() {
    let rms = hover_case("hummingbird");
    assert!(rms <= 5e-3, "RMS {rms}");
}

fn circle_case(name: &str, aero: bool, gains: Se3Gains) -> (f64, f64) {
    let p = vehicle(name);
    let reference = |t: f64| circle(t, 1.0, 1.0, 4.0);
    let start = on_reference(&p, &reference(0.0));
    let run = simulate(&p, aero, gains, start, reference, 10.0);
    let rms = run.rms_after(2.0);
    let max = run.max_after(2.0);
    println!(
        "{name} circle r=1 m T=4 s (aero {}): RMS after 2 s {:.3e} m, max {:.3e} m, max rotor {:.0} rad/s",
        if aero { "on" } else { "off" },
        rms,
        max,
        run.max_rotor
    );
    (rms, max)
}

#[test]
fn crazyflie_circle_tracks_within_5_mm() {
    let (rms, _) = circle_case("crazyflie", false, Se3Gains::default());
    assert!(rms <= 5e-3, "RMS {rms}");
    // with the rotor drag on (drag feed-forward on)
    let (rms_aero, _) = circle_case("crazyflie", true, Se3Gains::default());
    assert!(rms_aero <= 5e-3, "aero-on RMS {rms_aero}");
    // reported: aero on, no drag feed-forward
    let no_ff = Se3Gains {
        drag_feedforward: false,
        ..Default::default()
    };
    let _ = circle_case("crazyflie", true, no_ff);
}

#[test]
fn hummingbird_circle_tracks_within_5_mm() {
    let (rms, _) = circle_case("hummingbird", false, Se3Gains::default());
    assert!(rms <= 5e-3, "RMS {rms}");
    let (rms_aero, _) = circle_case("hummingbird", true, Se3Gains::default());
    assert!(rms_aero <= 5e-3, "aero-on RMS {rms_aero}");
    let no_ff = Se3Gains {
        drag_feedforward: false,
        ..Default::default()
    };
    let _ = circle_case("hummingbird", true, no_ff);
}

/// The motor-lag compensation is what makes the crazyflie fly RotorPy-like
/// stiff gains: show the comparison (reported; the uncompensated case is
/// only required not to be better).
#[test]
fn crazyflie_circle_needs_lag_compensation() {
    let mut off = Se3Gains::default();
    off.motor.enabled = false;
    let p = vehicle("crazyflie");
    let reference = |t: f64| circle(t, 1.0, 1.0, 4.0);
    let start = on_reference(&p, &reference(0.0));
    let with = simulate(&p, false, Se3Gains::default(), start, reference, 8.0).rms_after(2.0);
    let without = simulate(&p, false, off, start, reference, 8.0).rms_after(2.0);
    println!("crazyflie circle: RMS with lag compensation {with:.3e} m, without {without:.3e} m");
    assert!(with < without);
    // RotorPy's attitude gains (544 s⁻², 46.64 s⁻¹): phase margin 0.5° on the
    // bare motors, 30° with the compensator.
    let rotorpy = Se3Gains {
        att_kp_rp_per_s2: 544.0,
        att_kd_rp_per_s: 46.64,
        ..Default::default()
    };
    let rotorpy_off = Se3Gains {
        motor: off.motor,
        ..rotorpy
    };
    let with = simulate(&p, false, rotorpy, start, reference, 8.0);
    let without = simulate(&p, false, rotorpy_off, start, reference, 8.0);
    println!(
        "crazyflie circle, RotorPy attitude gains: RMS with compensation {:.3e} m, without {:.3e} m (max {:.3e} m)",
        with.rms_after(2.0),
        without.rms_after(2.0),
        without.max_after(2.0)
    );
    assert!(with.rms_after(2.0) <= 5e-3);
}

/// Attitude kick (20° roll at hover): with RotorPy's attitude gains and the
/// bare 72 ms motors the attitude loop rings (phase margin 0.5°); with the
/// compensator it settles. Default gains settle either way.
#[test]
fn crazyflie_attitude_kick_rings_without_compensation() {
    let p = vehicle("crazyflie");
    let target = Vector3::new(0.0, 0.0, 1.0);
    let mut start = MultirotorState::hovering(&p, target, 0.0);
    start.q = swarm_core::so3::from_rpy(20f64.to_radians(), 0.0, 0.0);
    let rotorpy = Se3Gains {
        att_kp_rp_per_s2: 544.0,
        att_kd_rp_per_s: 46.64,
        ..Default::default()
    };
    let mut rotorpy_off = rotorpy;
    rotorpy_off.motor.enabled = false;
    let mut default_off = Se3Gains::default();
    default_off.motor.enabled = false;
    let mut late = Vec::new();
    for (label, gains) in [
        ("default gains, compensated", Se3Gains::default()),
        ("default gains, bare motors", default_off),
        ("RotorPy gains, compensated", rotorpy),
        ("RotorPy gains, bare motors", rotorpy_off),
    ] {
        let run = simulate(
            &p,
            true,
            gains,
            start,
            |_| FlatOutputs::hold(target, 0.0),
            4.0,
        );
        let e = run.max_after(2.0);
        println!("crazyflie 20° roll kick, {label}: max position error after 2 s {e:.3e} m, min z {:.3} m", run.min_z);
        late.push(e);
    }
    assert!(late[0] < 5e-3 && late[2] < 5e-3, "{late:?}");
    assert!(late[3] > 10.0 * late[2], "{late:?}");
}
