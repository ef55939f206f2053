//! Scenario tests of the UKF against the truth simulator in
//! [`crate::estimation::sim`].
//!
//! Run with `--release` (the 60 s scenarios are slow at opt-level 1). Each
//! scenario is seeded, so a failure is reproducible; the tolerances are the
//! task's physical requirements or χ² bounds, not tuned to the implementation.

use nalgebra::{Matrix3, SMatrix, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_core::so3;
use swarm_proto::plant_to_agent::{BaroSample, GpsSample, ImuSample, MocapSample};

use super::*;
use crate::estimation::chi2::chi2_quantile;
use crate::estimation::health::{Health, HealthConfig};
use crate::estimation::sim::{Sensors, SimNoise, Trajectory, Truth, G};

#[derive(Clone)]
struct Scenario {
    traj: Trajectory,
    duration_s: f64,
    imu_hz: f64,
    mocap_hz: Option<f64>,
    gps_hz: Option<f64>,
    baro_hz: Option<f64>,
    /// Mocap silent in `[t0, t1)`.
    mocap_dropout: Option<(f64, f64)>,
    /// GPS silent in `[t0, t1)`.
    gps_dropout: Option<(f64, f64)>,
    /// A 10 m horizontal GPS outlier every this many seconds.
    gps_jump_every_s: Option<f64>,
    /// Mocap delivered late by U(a, b) seconds.
    mocap_delay_s: Option<(f64, f64)>,
    seed: u64,
    cfg: UkfConfig,
    noise: SimNoise,
}

impl Scenario {
    fn new(traj: Trajectory, duration_s: f64, seed: u64) -> Self {
        Self {
            traj,
            duration_s,
            imu_hz: 200.0,
            mocap_hz: None,
            gps_hz: None,
            baro_hz: None,
            mocap_dropout: None,
            gps_dropout: None,
            gps_jump_every_s: None,
            mocap_delay_s: None,
            seed,
            cfg: UkfConfig::default(),
            noise: SimNoise::default(),
        }
    }
}

#[derive(Debug, Clone, Copy)]
struct Row {
    t: f64,
    ep: Vector3<f64>,
    ev: Vector3<f64>,
    eth: Vector3<f64>,
    sig_p: Vector3<f64>,
    nees9: f64,
    health: Health,
    baro_bias_err: f64,
    baro_bias_sigma: f64,
}

struct Run {
    rows: Vec<Row>,
    ukf: Ukf,
    gps_jumps: u64,
    gps_jump_times: Vec<f64>,
    recoveries: Vec<RecoveryReport>,
    /// (sensor, stamp) of every gated measurement.
    rejections: Vec<(Sensor, f64)>,
}

impl Run {
    fn rms_pos(&self, t_from: f64) -> f64 {
        rms(self
            .rows
            .iter()
            .filter(|r| r.t >= t_from)
            .map(|r| r.ep.norm_squared()))
    }
    fn rms_att_deg(&self, t_from: f64) -> f64 {
        rms(self
            .rows
            .iter()
            .filter(|r| r.t >= t_from)
            .map(|r| r.eth.norm_squared()))
        .to_degrees()
    }
}

fn rms(it: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = it.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    (s / n.max(1) as f64).sqrt()
}

/// Upper bound on the number of gate false alarms among `n` good samples:
/// the 99.9 % quantile of Poisson(n (1 − p_gate)).
fn max_false_alarms(n: u64, p_gate: f64) -> u64 {
    let lambda = n as f64 * (1.0 - p_gate);
    let (mut k, mut term) = (0u64, (-lambda).exp());
    let mut cdf = term;
    while cdf < 0.999 {
        k += 1;
        term *= lambda / k as f64;
        cdf += term;
    }
    k
}

fn assert_false_alarms(c: &SensorCounters, name: &str) {
    let bound = max_false_alarms(
        c.fused + c.rejected_gate,
        UkfConfig::default().gate_probability,
    );
    assert!(
        c.rejected_gate <= bound,
        "{name}: {} of {} good samples gated (bound {bound})",
        c.rejected_gate,
        c.fused + c.rejected_gate
    );
}

fn in_window(t: f64, w: Option<(f64, f64)>) -> bool {
    w.is_some_and(|(a, b)| t >= a && t < b)
}

#[allow(clippy::manual_is_multiple_of)] // keeps the workspace MSRV (1.85)
fn every(k: usize, imu_hz: f64, hz: Option<f64>) -> bool {
    hz.is_some_and(|hz| k % ((imu_hz / hz).round() as usize) == 0)
}

fn error_row(ukf: &Ukf, tr: &Truth, t: f64, true_bb: f64) -> Option<Row> {
    let e = ukf.estimate()?;
    let p = ukf.covariance()?;
    let ep = tr.p - e.p;
    let ev = tr.v - e.v;
    let eth = so3::log(&(e.q.inverse() * tr.q));
    let mut e9 = SMatrix::<f64, 9, 1>::zeros();
    e9.fixed_rows_mut::<3>(0).copy_from(&ep);
    e9.fixed_rows_mut::<3>(3).copy_from(&ev);
    e9.fixed_rows_mut::<3>(6).copy_from(&eth);
    let p9: SMatrix<f64, 9, 9> = p.fixed_view::<9, 9>(0, 0).into_owned();
    let nees9 = p9
        .cholesky()
        .map(|c| e9.dot(&c.solve(&e9)))
        .unwrap_or(f64::INFINITY);
    Some(Row {
        t,
        ep,
        ev,
        eth,
        sig_p: e.pos_sigma_m,
        nees9,
        health: ukf.health(&HealthConfig::default()),
        baro_bias_err: true_bb - e.baro_bias_m,
        baro_bias_sigma: p[(IDX_BB, IDX_BB)].sqrt(),
    })
}

fn run(sc: &Scenario) -> Run {
    run_with_flush(sc, false)
}

#[allow(clippy::manual_is_multiple_of)] // keeps the workspace MSRV (1.85)
fn run_with_flush(sc: &Scenario, flush_late: bool) -> Run {
    let mut ukf = Ukf::new(sc.cfg).expect("config");
    let mut sens = Sensors::new(sc.noise, sc.seed);
    let mut delay_rng = ChaCha8Rng::seed_from_u64(sc.seed ^ 0xDE1A_u64);
    let mut late: Vec<(f64, MocapSample)> = Vec::new();
    let n = (sc.duration_s * sc.imu_hz).round() as usize;
    let dt = 1.0 / sc.imu_hz;
    let mut rows = Vec::with_capacity(n + 1);
    let mut gps_jumps = 0;
    let mut gps_jump_times = Vec::new();
    let mut gps_index = 0usize;
    let mut recoveries: Vec<RecoveryReport> = Vec::new();
    let mut rejections: Vec<(Sensor, f64)> = Vec::new();
    let mut note = |s: Sensor, t: f64, o: MeasOutcome| {
        if matches!(o, MeasOutcome::Rejected { .. }) {
            rejections.push((s, t));
        }
    };
    for k in 0..=n {
        let t = k as f64 / sc.imu_hz;
        let tr = sc.traj.truth(t);
        let imu = sens.imu(&tr, t, dt);
        ukf.push_imu(&imu).expect("imu");
        if every(k, sc.imu_hz, sc.mocap_hz) {
            let m = sens.mocap(&tr, t);
            if !in_window(t, sc.mocap_dropout) {
                match sc.mocap_delay_s {
                    Some((a, b)) if ukf.is_initialised() => {
                        late.push((t + delay_rng.gen_range(a..b), m))
                    }
                    _ => note(Sensor::Mocap, m.t, ukf.push_mocap(&m).expect("mocap")),
                }
            }
        }
        if !late.is_empty() {
            late.sort_by(|a, b| a.0.total_cmp(&b.0));
            let due = late.partition_point(|(d, _)| *d <= t);
            for (_, m) in late.drain(..due) {
                note(Sensor::Mocap, m.t, ukf.push_mocap(&m).expect("late mocap"));
            }
        }
        if every(k, sc.imu_hz, sc.gps_hz) {
            let mut g = sens.gps(&tr, t);
            let per = sc
                .gps_jump_every_s
                .zip(sc.gps_hz)
                .map(|(s, hz)| (s * hz).round() as usize);
            if let Some(per) = per {
                if gps_index > 0 && gps_index % per == 0 {
                    let ang = gps_index as f64 * 2.4;
                    g.p[0] += 10.0 * ang.cos();
                    g.p[1] += 10.0 * ang.sin();
                    gps_jumps += 1;
                    gps_jump_times.push(t);
                }
            }
            gps_index += 1;
            if !in_window(t, sc.gps_dropout) {
                note(Sensor::Gps, g.t, ukf.push_gps(&g).expect("gps"));
            }
        }
        if let Some(hz) = sc.baro_hz {
            if every(k, sc.imu_hz, Some(hz)) {
                let b = sens.baro(&tr, t, 1.0 / hz);
                note(Sensor::Baro, b.t, ukf.push_baro(&b).expect("baro"));
            }
        }
        if let Some(r) = ukf.last_recovery() {
            if recoveries.last() != Some(r) {
                recoveries.push(*r);
            }
        }
        if let Some(row) = error_row(&ukf, &tr, t, sens.bb) {
            rows.push(row);
        }
    }
    if flush_late {
        late.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, m) in late.drain(..) {
            note(Sensor::Mocap, m.t, ukf.push_mocap(&m).expect("flush mocap"));
        }
    }
    Run {
        rows,
        ukf,
        gps_jumps,
        gps_jump_times,
        recoveries,
        rejections,
    }
}

fn mocap_circle(seed: u64, duration_s: f64) -> Scenario {
    let mut sc = Scenario::new(Trajectory::test_circle(), duration_s, seed);
    sc.mocap_hz = Some(100.0);
    sc
}

fn gps_circle(seed: u64) -> Scenario {
    let mut sc = Scenario::new(Trajectory::test_circle(), 60.0, seed);
    sc.gps_hz = Some(10.0);
    sc.baro_hz = Some(50.0);
    sc
}

// ---------------------------------------------------------------------------

/// Time-averaged NEES of (p, v, θ), 9 dof, over a 60 s mocap run.
///
/// Samples every 2 s from t = 2 s (N = 30). With mocap at 100 Hz the error
/// correlation times are ≲ 0.7 s (attitude: P/Q ≈ 2e-4² / 6e-8 s), so samples
/// 2 s apart are treated as independent; then `N · NEES̄ ~ χ²(9N)` and the
/// two-sided 95 % bounds on the average are `χ²_{0.025, 9N}/N` and
/// `χ²_{0.975, 9N}/N` (Bar-Shalom, Li & Kirubarajan 2001, §5.4).
#[test]
fn nees_is_consistent_with_mocap() {
    let r = run(&mocap_circle(7, 60.0));
    let samples: Vec<f64> = r
        .rows
        .iter()
        .filter(|row| row.t >= 2.0 - 1e-9 && ((row.t / 2.0).round() * 2.0 - row.t).abs() < 1e-9)
        .map(|row| row.nees9)
        .collect();
    let n = samples.len() as f64;
    assert_eq!(samples.len(), 30);
    let mean = samples.iter().sum::<f64>() / n;
    let lo = chi2_quantile(0.025, 9.0 * n) / n;
    let hi = chi2_quantile(0.975, 9.0 * n) / n;
    // All-steps average for information (correlated samples, not tested).
    let all = r
        .rows
        .iter()
        .filter(|row| row.t >= 2.0)
        .map(|row| row.nees9)
        .sum::<f64>()
        / r.rows.iter().filter(|row| row.t >= 2.0).count() as f64;
    eprintln!("NEES9 mean {mean:.3} over {n} samples, 95% bounds [{lo:.3}, {hi:.3}]; all-step mean {all:.3}");
    assert!(mean > lo && mean < hi, "NEES {mean} outside [{lo}, {hi}]");
}

#[test]
fn mocap_circle_accuracy() {
    let r = run(&mocap_circle(11, 60.0));
    let rp = r.rms_pos(5.0);
    let ra = r.rms_att_deg(5.0);
    let rv = rms(r
        .rows
        .iter()
        .filter(|x| x.t >= 5.0)
        .map(|x| x.ev.norm_squared()));
    eprintln!(
        "mocap circle: pos RMS {:.3} mm, att RMS {ra:.4} deg, vel RMS {:.2} mm/s",
        rp * 1e3,
        rv * 1e3
    );
    assert!(rp <= 2e-3, "position RMS {rp} m");
    assert!(ra <= 0.3, "attitude RMS {ra} deg");
    assert_false_alarms(&r.ukf.stats().mocap, "mocap");
}

/// GPS 10 Hz + baro 50 Hz + IMU. RMS from t = 10 s: yaw starts 0.3 rad off
/// (GPS-only init sets yaw 0) and is observable only under horizontal
/// acceleration, which starts with the ramp at t = 2 s.
#[test]
fn gps_baro_circle_accuracy() {
    let r = run(&gps_circle(3));
    let rp = r.rms_pos(10.0);
    let ra = r.rms_att_deg(10.0);
    let last = r.rows.last().expect("rows");
    eprintln!(
        "GPS+baro circle: pos RMS {rp:.4} m, att RMS {ra:.3} deg, baro bias err {:.3} m (σ {:.3})",
        last.baro_bias_err, last.baro_bias_sigma
    );
    assert!(rp <= 0.15, "position RMS {rp} m");
    assert!(last.baro_bias_err.abs() < 3.0 * last.baro_bias_sigma);
    assert_false_alarms(&r.ukf.stats().gps, "gps");
    assert_false_alarms(&r.ukf.stats().baro, "baro");
}

#[test]
fn gps_jumps_are_always_rejected() {
    let clean = run(&gps_circle(5));
    let mut sc = gps_circle(5);
    sc.gps_jump_every_s = Some(3.0);
    let dirty = run(&sc);
    let (rc, rd) = (clean.rms_pos(10.0), dirty.rms_pos(10.0));
    let st = dirty.ukf.stats().gps;
    eprintln!(
        "GPS jumps: {} injected, {} gated; RMS clean {rc:.4} m, with jumps {rd:.4} m",
        dirty.gps_jumps, st.rejected_gate
    );
    assert!(dirty.gps_jumps >= 19);
    for t in &dirty.gps_jump_times {
        assert!(
            dirty
                .rejections
                .iter()
                .any(|(s, u)| *s == Sensor::Gps && (u - t).abs() < 1e-9),
            "GPS jump at {t} s was fused"
        );
    }
    // Apart from the jumps, only statistical false alarms.
    let good = SensorCounters {
        rejected_gate: st.rejected_gate - dirty.gps_jumps,
        ..st
    };
    assert_false_alarms(&good, "gps (jumps excluded)");
    assert_false_alarms(&clean.ukf.stats().gps, "gps clean");
    assert!(rd <= 1.1 * rc, "RMS {rd} vs clean {rc}");
}

/// 5 s mocap dropout in hover: 3σ bounds the error throughout the dropout,
/// the first update after it is not gated and moves the estimate by a few σ
/// at most, and the error is back under 5 mm within 1 s.
#[test]
fn mocap_dropout_in_hover() {
    let mut sc = Scenario::new(Trajectory::test_hover(), 20.0, 13);
    sc.mocap_hz = Some(100.0);
    sc.mocap_dropout = Some((8.0, 13.0));
    let r = run(&sc);
    let mut max_ratio: f64 = 0.0;
    let mut max_err: f64 = 0.0;
    for row in r.rows.iter().filter(|x| x.t >= 8.0 && x.t < 13.0) {
        for i in 0..3 {
            max_ratio = max_ratio.max(row.ep[i].abs() / row.sig_p[i]);
        }
        max_err = max_err.max(row.ep.norm());
    }
    let rec = r.recoveries.last().expect("recovery report");
    let after = r
        .rows
        .iter()
        .filter(|x| x.t >= 14.0)
        .map(|x| x.ep.norm())
        .fold(0.0, f64::max);
    let sig_end = r
        .rows
        .iter()
        .rfind(|x| x.t < 13.0)
        .map(|x| x.sig_p)
        .expect("row");
    eprintln!(
        "dropout: max |e|/σ {max_ratio:.2}, max |e| {:.1} mm, σ at end {:.1} mm; recovery gap {:.2} s jump {:.1} mm = {:.2} σ (NIS {:.1}); max |e| after 1 s {:.2} mm",
        max_err * 1e3,
        sig_end.norm() * 1e3,
        rec.gap_s,
        rec.update.jump_pos_m * 1e3,
        rec.update.jump_pos_nsigma,
        rec.update.nis,
        after * 1e3
    );
    assert!(max_ratio <= 3.0, "error exceeded 3σ: {max_ratio}");
    assert!(
        r.rejections.iter().all(|(_, t)| *t < 13.0 || *t > 14.0),
        "gated after recovery"
    );
    assert_false_alarms(&r.ukf.stats().mocap, "mocap");
    assert_eq!(rec.sensor, Sensor::Mocap);
    assert!((rec.gap_s - 5.0).abs() < 0.02);
    assert!(rec.update.accepted && rec.update.jump_pos_nsigma <= 4.0);
    assert!(after < 5e-3, "error {after} m more than 1 s after recovery");
}

/// A 30 s mocap dropout: the covariance grows honestly (health goes to Land),
/// the returning measurements are not gated, and the filter recovers.
#[test]
fn long_dropout_widens_gate_and_drives_health() {
    let mut sc = Scenario::new(Trajectory::test_hover(), 45.0, 17);
    sc.mocap_hz = Some(100.0);
    sc.mocap_dropout = Some((5.0, 35.0));
    let r = run(&sc);
    let health_at = |t: f64| {
        r.rows
            .iter()
            .find(|x| x.t >= t)
            .map(|x| x.health)
            .expect("row")
    };
    let worst = r
        .rows
        .iter()
        .filter(|x| x.t < 35.0)
        .map(|x| x.health)
        .max()
        .expect("rows");
    let rec = r.recoveries.last().expect("recovery");
    let err_end = r.rows.last().map(|x| x.ep.norm()).expect("row");
    let after1 = r
        .rows
        .iter()
        .filter(|x| x.t >= 36.0)
        .map(|x| x.ep.norm())
        .fold(0.0, f64::max);
    eprintln!(
        "long dropout: jump {:.3} m = {:.2} σ (NIS {:.1}); max err after 1 s {:.2} mm; end {:.2} mm",
        rec.update.jump_pos_m,
        rec.update.jump_pos_nsigma,
        rec.update.nis,
        after1 * 1e3,
        err_end * 1e3
    );
    assert_eq!(health_at(4.0), Health::Nominal);
    assert_eq!(worst, Health::Land);
    assert_eq!(health_at(36.0), Health::Nominal);
    assert!(
        r.rejections.iter().all(|(_, t)| *t < 35.0 || *t > 36.0),
        "gated after recovery"
    );
    assert_false_alarms(&r.ukf.stats().mocap, "mocap");
    assert!(rec.update.jump_pos_nsigma <= 4.0);
    assert!(err_end < 5e-3);
    // And the GPS gate after a 20 s GPS outage on the circle (baro still on).
    let mut sc = gps_circle(19);
    sc.gps_dropout = Some((20.0, 40.0));
    let r = run(&sc);
    assert!(
        r.rejections
            .iter()
            .all(|(s, t)| *s != Sensor::Gps || *t < 40.0 || *t > 41.0),
        "GPS gated after recovery"
    );
    assert_false_alarms(&r.ukf.stats().gps, "gps");
    assert!(r.rms_pos(45.0) <= 0.15);
}

/// Mocap delivered 20–50 ms late in shuffled order: same accuracy as in
/// order (within the extra error of predicting ≈35 ms ahead, bounded here by
/// 25 % + 0.1 mm), and once everything has arrived the state equals the
/// in-order filter's to round-off.
#[test]
fn out_of_sequence_mocap_matches_in_order() {
    let inorder = run(&mocap_circle(23, 30.0));
    let mut sc = mocap_circle(23, 30.0);
    sc.mocap_delay_s = Some((0.02, 0.05));
    let oos = run_with_flush(&sc, true);
    let (ri, ro) = (inorder.rms_pos(5.0), oos.rms_pos(5.0));
    let (ai, ao) = (inorder.rms_att_deg(5.0), oos.rms_att_deg(5.0));
    let st = oos.ukf.stats();
    eprintln!(
        "OOS: pos RMS in-order {:.3} mm, late {:.3} mm; att {ai:.4} / {ao:.4} deg; replays {}, intervals {}",
        ri * 1e3,
        ro * 1e3,
        st.replays,
        st.replayed_intervals
    );
    assert!(ro <= 1.25 * ri + 1e-4 && ro <= 2e-3);
    assert!(ao <= 1.25 * ai + 0.01);
    assert_false_alarms(&st.mocap, "mocap");
    assert_eq!(st.mocap.rejected_too_old, 0);
    assert_eq!(st.mocap.fused, inorder.ukf.stats().mocap.fused);
    let (xi, xo) = (inorder.ukf.state().expect("x"), oos.ukf.state().expect("x"));
    let dp = (xi.p - xo.p).norm();
    let dq = xi.q.angle_to(&xo.q);
    let dcov = (inorder.ukf.covariance().expect("P") - oos.ukf.covariance().expect("P"))
        .abs()
        .max();
    eprintln!("OOS final: |Δp| {dp:e} m, Δq {dq:e} rad, max|ΔP| {dcov:e}");
    assert!(dp < 1e-9 && dq < 1e-9 && dcov < 1e-12);
}

// ---------------------------------------------------------------------------
// Small deterministic tests
// ---------------------------------------------------------------------------

fn imu_at_rest(t: f64) -> ImuSample {
    ImuSample {
        t,
        accel: [0.0, 0.0, G],
        gyro: [0.0; 3],
    }
}

fn mocap_at(t: f64, p: [f64; 3]) -> MocapSample {
    MocapSample {
        t,
        p,
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
    }
}

#[test]
fn rest_propagation_keeps_state_and_grows_covariance_honestly() {
    let cfg = UkfConfig::default();
    let x = NominalState {
        p: Vector3::new(1.0, 2.0, 3.0),
        ..NominalState::identity()
    };
    let mut p = Cov::zeros();
    for i in 0..N {
        p[(i, i)] = 1e-12;
    }
    let mut core = UkfCore::new(&cfg, x, p).expect("core");
    let u = ImuInput {
        accel: Vector3::new(0.0, 0.0, G),
        gyro: Vector3::zeros(),
    };
    for _ in 0..200 {
        core.predict(&u, 0.005).expect("predict");
    }
    let s = core.state();
    // The UT mean is E[f(x)], not f(E[x]): the tilt uncertainty σ_θ² (from
    // gyro noise, ≈ 6e-8 rad² after 1 s) shortens the mean thrust vector by
    // g σ_θ²/2 ≈ 3e-7 m/s², so allow 1e-6 (a sign error would give ~10 m/s).
    assert!((s.p - x.p).norm() < 1e-6 && s.v.norm() < 1e-6 && s.q.angle() < 1e-12);
    // Velocity variance after 1 s: σ_a² t + σ_ba² t³/3 (+ prior); tilt
    // errors from gyro noise also leak g·δθ into velocity: accept 1.5×.
    let c = core.covariance();
    let na = cfg.imu.accel_noise_density_m_s2_per_sqrt_hz;
    let nba = cfg.imu.accel_bias_random_walk_m_s3_per_sqrt_hz;
    let expect = na * na + nba * nba / 3.0;
    let vzz = c[(IDX_V + 2, IDX_V + 2)];
    assert!(
        vzz > 0.99 * expect && vzz < 1.01 * expect + 1e-12,
        "{vzz} vs {expect}"
    );
    let vxx = c[(IDX_V, IDX_V)];
    assert!(vxx > expect && vxx < 1.5 * expect + 1e-10);
}

#[test]
fn rotation_sign_convention() {
    // Spinning about body z at 1 rad/s for 1 s yaws by +1 rad; a tilted
    // vehicle reading +g along body z accelerates horizontally.
    let cfg = UkfConfig::default();
    let mut core =
        UkfCore::new(&cfg, NominalState::identity(), Cov::identity() * 1e-12).expect("core");
    let u = ImuInput {
        accel: Vector3::new(0.0, 0.0, G),
        gyro: Vector3::new(0.0, 0.0, 1.0),
    };
    for _ in 0..100 {
        core.predict(&u, 0.01).expect("predict");
    }
    assert!((so3::yaw_of(&core.state().q) - 1.0).abs() < 1e-9);
    let x = NominalState {
        q: so3::from_rpy(0.0, 0.1, 0.0),
        ..NominalState::identity()
    };
    let mut core = UkfCore::new(&cfg, x, Cov::identity() * 1e-12).expect("core");
    let u = ImuInput {
        accel: Vector3::new(0.0, 0.0, G),
        gyro: Vector3::zeros(),
    };
    core.predict(&u, 0.1).expect("predict");
    let v = core.state().v;
    assert!((v.x - G * 0.1f64.sin() * 0.1).abs() < 1e-9 && v.x > 0.0);
}

#[test]
fn too_old_measurements_are_rejected_and_counted() {
    let mut ukf = Ukf::new(UkfConfig::default()).expect("ukf");
    assert_eq!(
        ukf.push_baro(&BaroSample { t: 0.0, z: 0.0 }),
        Ok(MeasOutcome::NotInitialised)
    );
    ukf.push_imu(&imu_at_rest(0.0)).expect("imu");
    assert_eq!(
        ukf.push_mocap(&mocap_at(0.0, [0.0; 3])),
        Ok(MeasOutcome::Initialised)
    );
    for k in 1..=200 {
        ukf.push_imu(&imu_at_rest(k as f64 * 0.005)).expect("imu");
    }
    // t_now = 1.0; history 0.5 s.
    assert_eq!(
        ukf.push_mocap(&mocap_at(0.4, [0.0; 3])),
        Ok(MeasOutcome::TooOld)
    );
    assert_eq!(ukf.stats().mocap.rejected_too_old, 1);
    assert!(matches!(
        ukf.push_mocap(&mocap_at(0.7, [0.0; 3])),
        Ok(MeasOutcome::Fused { .. })
    ));
    assert!(matches!(
        ukf.push_mocap(&mocap_at(1.0, [0.0; 3])),
        Ok(MeasOutcome::Fused { .. })
    ));
    assert_eq!(
        ukf.push_mocap(&mocap_at(1.003, [0.0; 3])),
        Ok(MeasOutcome::Pending)
    );
    ukf.push_imu(&imu_at_rest(1.005)).expect("imu");
    assert_eq!(ukf.stats().mocap.fused, 4);
    // A pose 1 m off is gated.
    assert!(matches!(
        ukf.push_mocap(&mocap_at(1.005, [1.0, 0.0, 0.0])),
        Ok(MeasOutcome::Rejected { .. })
    ));
    assert_eq!(ukf.stats().mocap.rejected_gate, 1);
    assert!(ukf.stats().replays >= 1);
}

#[test]
fn bad_inputs_are_errors() {
    let mut ukf = Ukf::new(UkfConfig::default()).expect("ukf");
    // GPS cannot initialise without an IMU sample (no gravity direction).
    let gps = GpsSample {
        t: 0.0,
        p: [0.0; 3],
        v: [0.0; 3],
    };
    assert_eq!(ukf.push_gps(&gps), Ok(MeasOutcome::NotInitialised));
    assert!(ukf
        .push_imu(&ImuSample {
            t: 0.0,
            accel: [f64::NAN, 0.0, 0.0],
            gyro: [0.0; 3]
        })
        .is_err());
    ukf.push_imu(&imu_at_rest(0.0)).expect("imu");
    assert!(matches!(
        ukf.push_imu(&imu_at_rest(0.0)),
        Err(EstimationError::ImuNotMonotonic { .. })
    ));
    let bad_q = MocapSample {
        t: 0.0,
        p: [0.0; 3],
        q_wxyz: [0.0; 4],
    };
    assert_eq!(ukf.push_mocap(&bad_q), Err(EstimationError::BadQuaternion));
    assert!(ukf
        .push_baro(&BaroSample {
            t: f64::INFINITY,
            z: 0.0
        })
        .is_err());
    assert_eq!(ukf.stats().imu_rejected, 2);
    assert!(ukf.estimate().is_none());
    assert_eq!(ukf.health(&HealthConfig::default()), Health::Land);
}

#[test]
fn gps_init_takes_tilt_from_gravity_and_yaw_zero() {
    let mut ukf = Ukf::new(UkfConfig::default()).expect("ukf");
    let q_true = so3::from_rpy(0.2, -0.1, 1.0);
    let f = q_true.inverse() * Vector3::new(0.0, 0.0, G);
    ukf.push_imu(&ImuSample {
        t: 0.0,
        accel: [f.x, f.y, f.z],
        gyro: [0.0; 3],
    })
    .expect("imu");
    let gps = GpsSample {
        t: 0.0,
        p: [1.0, 2.0, 3.0],
        v: [0.1, 0.0, 0.0],
    };
    assert_eq!(ukf.push_gps(&gps), Ok(MeasOutcome::Initialised));
    let e = ukf.estimate().expect("estimate");
    let (r, p, y) = so3::euler_rpy(&e.q);
    assert!((r - 0.2).abs() < 1e-9 && (p + 0.1).abs() < 1e-9 && y.abs() < 1e-12);
    assert!((e.p - Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-12);
    assert!((e.pos_sigma_m.x - 0.3).abs() < 1e-12);
    assert!((e.att_sigma_rad.z - 0.5).abs() < 1e-12);
}

#[test]
fn mocap_update_is_exact_kalman_update_for_linear_model() {
    // The UT is exact for linear h: compare with the closed-form KF update.
    let cfg = UkfConfig::default();
    let mut p0 = Cov::zeros();
    for i in 0..N {
        p0[(i, i)] = 1e-4 * (1.0 + i as f64);
    }
    p0[(0, 3)] = 5e-5;
    p0[(3, 0)] = 5e-5;
    let mut core = UkfCore::new(&cfg, NominalState::identity(), p0).expect("core");
    let zp = Vector3::new(0.01, -0.02, 0.005);
    let rep = core
        .update_gps(0.0, &zp, &Vector3::zeros(), f64::INFINITY)
        .expect("update");
    assert!(rep.accepted);
    let mut h = SMatrix::<f64, 6, N>::zeros();
    h.fixed_view_mut::<3, 3>(0, IDX_P)
        .copy_from(&Matrix3::identity());
    h.fixed_view_mut::<3, 3>(3, IDX_V)
        .copy_from(&Matrix3::identity());
    let mut r = SMatrix::<f64, 6, 6>::zeros();
    for i in 0..3 {
        r[(i, i)] = 0.09;
        r[(i + 3, i + 3)] = 0.01;
    }
    let s = h * p0 * h.transpose() + r;
    let k = p0 * h.transpose() * s.try_inverse().expect("inv");
    let mut z = SMatrix::<f64, 6, 1>::zeros();
    z.fixed_rows_mut::<3>(0).copy_from(&zp);
    let dx = k * z;
    let p1 = p0 - k * h * p0;
    assert!((core.state().p - dx.fixed_rows::<3>(0)).norm() < 1e-14);
    assert!((core.state().v - dx.fixed_rows::<3>(3)).norm() < 1e-14);
    assert!((core.covariance() - p1).abs().max() < 1e-15);
    assert!((rep.nis - z.dot(&(s.try_inverse().expect("inv") * z))).abs() < 1e-10);
}

#[test]
fn small_angle_exp_matches_so3() {
    for phi in [
        Vector3::new(1e-9, -2e-9, 3e-9),
        Vector3::new(3e-3, -4e-3, 5e-3),
        Vector3::new(0.0099, 0.0, 0.0),
        Vector3::new(0.3, -0.2, 0.1),
    ] {
        let a = exp_rv(&phi);
        let b = so3::exp(&phi);
        assert!((a.coords - b.coords).norm() < 5e-16, "{phi:?}");
    }
}

#[test]
fn config_serde_and_validation() {
    let cfg = UkfConfig::default();
    let json = serde_json::to_string(&cfg).expect("ser");
    let back: UkfConfig = serde_json::from_str(&json).expect("de");
    assert_eq!(back, cfg);
    let partial: UkfConfig =
        toml::from_str("gate_probability = 0.999\n[gps]\npos_sigma_m = 2.0\n").expect("toml");
    assert_eq!(partial.gps.pos_sigma_m, 2.0);
    assert_eq!(partial.gps.vel_sigma_m_s, 0.1);
    assert_eq!(partial.mocap, MocapConfig::default());
    let ukf = Ukf::new(partial).expect("ukf");
    assert!((ukf.gate_thresholds()[5] - 22.457_744_484_825_32).abs() < 1e-9);
    let mut bad = cfg;
    bad.gate_probability = 1.0;
    assert!(bad.validate().is_err());
    let mut bad = cfg;
    bad.init.yaw_sigma_rad = 1.0;
    assert!(matches!(Ukf::new(bad), Err(EstimationError::Config(_))));
    let mut bad = cfg;
    bad.mocap.pos_sigma_m = -1.0;
    assert!(bad.validate().is_err());
}

/// Seed sweep of the statistical scenarios (reporting only; run with
/// `--ignored --nocapture`). With 95 % NEES bounds about one seed in twenty
/// is expected outside them.
#[test]
#[ignore]
fn seed_sweep_report() {
    for seed in 100..112 {
        let r = run(&mocap_circle(seed, 60.0));
        let s: Vec<f64> = r
            .rows
            .iter()
            .filter(|row| row.t >= 2.0 - 1e-9 && ((row.t / 2.0).round() * 2.0 - row.t).abs() < 1e-9)
            .map(|row| row.nees9)
            .collect();
        let mean = s.iter().sum::<f64>() / s.len() as f64;
        let g = run(&gps_circle(seed));
        let mut sc = Scenario::new(Trajectory::test_hover(), 20.0, seed);
        sc.mocap_hz = Some(100.0);
        sc.mocap_dropout = Some((8.0, 13.0));
        let d = run(&sc);
        let ratio = d
            .rows
            .iter()
            .filter(|x| x.t >= 8.0 && x.t < 13.0)
            .flat_map(|x| (0..3).map(move |i| x.ep[i].abs() / x.sig_p[i]))
            .fold(0.0, f64::max);
        let after = d
            .rows
            .iter()
            .filter(|x| x.t >= 14.0)
            .map(|x| x.ep.norm())
            .fold(0.0, f64::max);
        // Mean per-axis normalised squared error during the dropout (≈ 1 if
        // the dropout covariance is honest).
        let nz: Vec<f64> = d
            .rows
            .iter()
            .filter(|x| x.t >= 8.0 && x.t < 13.0)
            .flat_map(|x| (0..3).map(move |i| (x.ep[i] / x.sig_p[i]).powi(2)))
            .collect();
        let nz_mean = nz.iter().sum::<f64>() / nz.len() as f64;
        eprintln!(
            "seed {seed}: NEES9 {mean:.2}, mocap pos RMS {:.3} mm att {:.4} deg, gated {}; GPS RMS {:.3} m; dropout max|e|/σ {ratio:.2}, mean (e/σ)² {nz_mean:.2}, after 1 s {:.2} mm",
            r.rms_pos(5.0) * 1e3,
            r.rms_att_deg(5.0),
            r.ukf.stats().mocap.rejected_gate,
            g.rms_pos(10.0),
            after * 1e3
        );
    }
}
