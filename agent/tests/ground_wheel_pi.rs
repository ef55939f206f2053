//! Wheel-speed step responses: the agent's `WheelPi` on the plant's
//! `LoadedWheel` (motor + gearhead + half the robot), encoder-quantised
//! speed feedback at 1 kHz, as on the robot.

use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::vehicle::VehicleSpec;
use swarm_ground::wheel_pi::{TickSpeed, WheelPi, WheelPiGains};
use swarm_plant::ground::dc_motor::LoadedWheel;

fn eurobot() -> DiffDriveParams {
    VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
}

struct Trace {
    t: Vec<f64>,
    w: Vec<f64>,
    u: Vec<f64>,
}

/// Run `steps` periods of 1 ms with the reference `r(t)`; `lock(t)` blocks the wheel.
fn run(
    gains: WheelPiGains,
    steps: usize,
    r: impl Fn(f64) -> f64,
    lock: impl Fn(f64) -> bool,
) -> Trace {
    run_loaded(gains, steps, r, lock, |_| 0.0)
}

/// As [`run`] with a wheel load torque `load(t)`, N·m.
fn run_loaded(
    gains: WheelPiGains,
    steps: usize,
    r: impl Fn(f64) -> f64,
    lock: impl Fn(f64) -> bool,
    load: impl Fn(f64) -> f64,
) -> Trace {
    let p = eurobot();
    let mut wheel = LoadedWheel::half_robot(&p);
    let mut pi = WheelPi::new(gains);
    let mut enc = TickSpeed::new(p.encoder_ticks_per_rev);
    let dt = 1e-3;
    let k = f64::from(p.encoder_ticks_per_rev) / std::f64::consts::TAU;
    let mut tr = Trace {
        t: vec![],
        w: vec![],
        u: vec![],
    };
    let mut u = 0.0;
    for i in 0..steps {
        let t = i as f64 * dt;
        wheel.locked = lock(t);
        wheel.load_torque_nm = load(t);
        wheel.step(u, dt);
        let ticks = (wheel.angle_rad * k).floor() as i64;
        let meas = enc.update(ticks, dt);
        u = pi.step(r(t), meas, dt);
        tr.t.push(t + dt);
        tr.w.push(wheel.speed_rad_s);
        tr.u.push(u);
    }
    tr
}

fn rise_time(tr: &Trace, from_idx: usize, y0: f64, y1: f64) -> f64 {
    let lo = y0 + 0.1 * (y1 - y0);
    let hi = y0 + 0.9 * (y1 - y0);
    let t10 = (from_idx..tr.t.len())
        .find(|&i| tr.w[i] >= lo)
        .map(|i| tr.t[i]);
    let t90 = (from_idx..tr.t.len())
        .find(|&i| tr.w[i] >= hi)
        .map(|i| tr.t[i]);
    match (t10, t90) {
        (Some(a), Some(b)) => b - a,
        _ => f64::INFINITY,
    }
}

fn overshoot(tr: &Trace, from_idx: usize, y1: f64) -> f64 {
    let peak = tr.w[from_idx..]
        .iter()
        .copied()
        .fold(f64::NEG_INFINITY, f64::max);
    (peak - y1) / y1
}

fn mean_tail(tr: &Trace, n: usize) -> f64 {
    tr.w[tr.w.len() - n..].iter().sum::<f64>() / n as f64
}

#[test]
fn step_response_pole_placement_vs_report_gains() {
    let p = eurobot();
    let r = 10.0; // rad/s of the wheel (0.3 m/s), the report's fig. 2 reference
    let ours = run(WheelPiGains::for_robot(&p), 2000, |_| r, |_| false);
    let report = run(WheelPiGains::report(&p), 2000, |_| r, |_| false);
    let tr_ours = rise_time(&ours, 0, 0.0, r);
    let os_ours = overshoot(&ours, 0, r);
    let ss_ours = (mean_tail(&ours, 500) - r) / r;
    let tr_rep = rise_time(&report, 0, 0.0, r);
    let os_rep = overshoot(&report, 0, r);
    // Load step at 1 s: 0.3 N·m at the wheel (10 N at the tyre, pushing an
    // object); error 0.3 s later.
    let load = |t: f64| if t >= 1.0 { 0.3 } else { 0.0 };
    let ours_l = run_loaded(WheelPiGains::for_robot(&p), 2000, |_| r, |_| false, load);
    let rep_l = run_loaded(WheelPiGains::report(&p), 2000, |_| r, |_| false, load);
    let e1_ours = (ours_l.w[1299] - r) / r;
    let e1_rep = (rep_l.w[1299] - r) / r;
    let dip = |tr: &Trace| (r - tr.w[1000..].iter().copied().fold(f64::INFINITY, f64::min)) / r;
    eprintln!(
        "STEP 10 rad/s: pole placement (ω_n = 60, ζ = 1, β ≈ ½): rise {:.1} ms, overshoot {:.2} %, steady-state error {:.3} %; 0.3 N·m load step: dip {:.1} %, error after 0.3 s {:.2} % | report gains (Kp 1.535, Ki 1.033): rise {:.1} ms, overshoot {:.2} %; load step: dip {:.1} %, error after 0.3 s {:.2} %",
        tr_ours * 1e3,
        os_ours * 100.0,
        ss_ours * 100.0,
        dip(&ours_l) * 100.0,
        e1_ours * 100.0,
        tr_rep * 1e3,
        os_rep * 100.0,
        dip(&rep_l) * 100.0,
        e1_rep * 100.0
    );
    // First-order design: 10–90 % rise time 2.2/ω_n = 37 ms.
    assert!(tr_ours > 0.025 && tr_ours < 0.05, "rise {tr_ours}");
    assert!(os_ours < 0.03, "overshoot {os_ours}");
    assert!(ss_ours.abs() < 0.005, "steady-state error {ss_ours}");
    assert!(
        e1_rep.abs() > 5.0 * e1_ours.abs().max(1e-4),
        "report gains should leave a slow error"
    );
}

#[test]
fn saturated_step_recovers_without_windup() {
    let p = eurobot();
    // 48 rad/s (1.44 m/s, 21 V of back-EMF): the PI asks for more than 24 V
    // for most of the acceleration.
    let r = 48.0;
    let g = WheelPiGains::for_robot(&p);
    assert!(r < g.speed_limit_rad_s);
    let good = run(g, 3000, |_| r, |_| false);
    let sat_ms = good
        .u
        .iter()
        .filter(|u| (u.abs() - p.voltage_limit_v).abs() < 1e-9)
        .count();
    assert!(sat_ms >= 5, "should saturate, only {sat_ms} ms");
    let naive = run(
        WheelPiGains {
            anti_windup: false,
            ..g
        },
        3000,
        |_| r,
        |_| false,
    );
    let os_good = overshoot(&good, 0, r);
    let os_naive = overshoot(&naive, 0, r);
    // Blocked wheel for 1 s (robot against a wall) with the reference held,
    // then released: recovery must not overshoot either.
    let lock = |t: f64| (0.5..1.5).contains(&t);
    let stall = run(g, 3000, |_| 20.0, lock);
    let stall_naive = run(
        WheelPiGains {
            anti_windup: false,
            ..g
        },
        3000,
        |_| 20.0,
        lock,
    );
    let from = 1500;
    let os_stall = overshoot(&stall, from, 20.0);
    let os_stall_naive = overshoot(&stall_naive, from, 20.0);
    eprintln!(
        "SATURATION: step to 48 rad/s ({sat_ms} ms at the 24 V limit) overshoot {:.2} % (no anti-windup {:.1} %); after 1 s stalled at 20 rad/s: overshoot {:.2} % (no anti-windup {:.1} %), final error {:.3} %",
        os_good * 100.0,
        os_naive * 100.0,
        os_stall * 100.0,
        os_stall_naive * 100.0,
        (mean_tail(&stall, 300) - 20.0) / 20.0 * 100.0
    );
    assert!(os_good < 0.03, "overshoot after saturation {os_good}");
    assert!(os_stall < 0.05, "overshoot after stall {os_stall}");
    // The test can fail: without anti-windup it does.
    assert!(os_naive > 2.0 * os_good.max(0.01));
    assert!(os_stall_naive > 0.2);
    assert!(((mean_tail(&stall, 300) - 20.0) / 20.0).abs() < 0.005);
}
