//! Flying on a wrong model in the wind, end to end: `circle-wind.toml` and
//! `hover-gust.toml` (the agent's model: mass +15 %, thrust coefficient
//! −5 %, rotor drag ×0.5; 3 m/s wind with Dryden turbulence of 1 m/s; the
//! UKF on motion capture + IMU), each flown with the disturbance observer
//! and integral action and, in the same test, without them (the baseline).
//! Tracking is the plant's figure against the commanded path it derives
//! from the scenario (`track_rmse_m`), not the agent's own reference.

use std::path::PathBuf;
use swarm_multirotor::estimation::chi2::chi2_quantile;
use swarm_tests::commanded;
use swarm_tests::*;

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// The shipped scenario `name` with the disturbance rejection off.
fn baseline(name: &str, tag: &str) -> PathBuf {
    scenario_variant(
        name,
        &[(
            "[control.disturbance]\nenabled = true",
            "[control.disturbance]\nenabled = false",
        )],
        tag,
    )
    .unwrap()
}

fn run(scenario: &std::path::Path, tag: &str) -> Run {
    swarm_up(scenario, tag, &["--no-coordinator", "--no-plot"]).unwrap()
}

/// Distance of every row of agent 0 in `(t0, t1)` to `p`.
fn distances(tel: &Telemetry, (t0, t1): (f64, f64), p: [f64; 3]) -> Vec<(f64, f64)> {
    tel.rows
        .iter()
        .filter(|r| r.id == 0 && r.t >= t0 && r.t < t1)
        .map(|r| {
            let d = (0..3).map(|k| (r.p[k] - p[k]).powi(2)).sum::<f64>().sqrt();
            (r.t, d)
        })
        .collect()
}

fn rms(xs: &[(f64, f64)]) -> f64 {
    (xs.iter().map(|(_, d)| d * d).sum::<f64>() / xs.len().max(1) as f64).sqrt()
}

/// The position NEES of the agent's estimate against the truth (the
/// telemetry's per-axis σ), sampled every 2 s from `t0` (as the UKF's own
/// consistency test: its error correlation times on motion capture are
/// below 0.7 s, so the samples are taken as independent): the mean and its
/// two-sided 95 % bounds `χ²_{0.025, 3N}/N`, `χ²_{0.975, 3N}/N`
/// (Bar-Shalom, Li & Kirubarajan 2001, §5.4).
fn position_nees(tel: &Telemetry, t0: f64, t1: f64) -> (f64, f64, f64, usize) {
    let samples: Vec<f64> = tel
        .rows
        .iter()
        .filter(|r| r.id == 0 && r.t >= t0 - 1e-9 && r.t <= t1)
        .filter(|r| ((r.t - t0) / 2.0 - ((r.t - t0) / 2.0).round()).abs() < 1e-6)
        .filter_map(|r| {
            let (e, s) = (r.est?, r.sigma?);
            Some(
                (0..3)
                    .map(|k| ((e[k] - r.p[k]) / s[k]).powi(2))
                    .sum::<f64>(),
            )
        })
        .collect();
    let n = samples.len() as f64;
    let mean = samples.iter().sum::<f64>() / n;
    let lo = chi2_quantile(0.025, 3.0 * n) / n;
    let hi = chi2_quantile(0.975, 3.0 * n) / n;
    (mean, lo, hi, samples.len())
}

#[test]
fn the_circle_in_the_wind_on_a_wrong_model_is_tracked_within_3_cm() {
    let with = run(&shipped("circle-wind"), "circlewind");
    let without = run(
        &baseline("circle-wind", "circlewind-base"),
        "circlewind-base",
    );
    for r in [&with, &without] {
        let s = &r.summary;
        assert_eq!(s["ok"], true, "{s}");
        assert_eq!(s["collisions"], 0, "{s}");
    }
    let (rms_with, rms_without) = (
        f(&with.summary["track_rmse_m"]),
        f(&without.summary["track_rmse_m"]),
    );
    let sc = commanded::load(&shipped("circle-wind")).unwrap();
    let tel = with.telemetry().unwrap();
    let (k, radius_m, _) = commanded::flown_circle(&sc, &tel, 0).unwrap();
    let (kb, _, _) = commanded::flown_circle(&sc, &without.telemetry().unwrap(), 0).unwrap();
    eprintln!(
        "circle-wind: against the commanded path RMS {:.1} mm with the disturbance observer, {:.1} mm without (against the agent's reference {:.1} / {:.1} mm); circle radial RMS {:.1} / {:.1} mm, height RMS {:.1} / {:.1} mm",
        rms_with * 1e3,
        rms_without * 1e3,
        f(&with.summary["track_rmse_reported_m"]) * 1e3,
        f(&without.summary["track_rmse_reported_m"]) * 1e3,
        k.radial_rms_m * 1e3,
        kb.radial_rms_m * 1e3,
        k.height_rms_m * 1e3,
        kb.height_rms_m * 1e3,
    );
    assert!(rms_with <= 0.03, "tracking RMS {rms_with} m");
    assert!(rms_with < rms_without, "{rms_with} vs {rms_without}");
    k.within(0.03, radius_m, 300)
        .unwrap_or_else(|m| panic!("flown circle: {m}"));
    // the UKF stays consistent in the wind, in flight
    let (nees, lo, hi, n) = position_nees(&tel, 3.0, 14.5);
    eprintln!(
        "circle-wind: position NEES {nees:.2} over {n} samples, 95 % bounds [{lo:.2}, {hi:.2}]"
    );
    assert!(nees > lo && nees < hi, "NEES {nees} outside [{lo}, {hi}]");
}

#[test]
fn hover_in_the_wind_holds_within_5_cm_and_recovers_from_a_gust_within_1_s() {
    let with = run(&shipped("hover-gust"), "hovergust");
    let without = run(&baseline("hover-gust", "hovergust-base"), "hovergust-base");
    let hover_p = [0.0, 0.0, 1.0];
    let gust_s = 8.0;
    let mut figures = Vec::new();
    for r in [&with, &without] {
        let s = &r.summary;
        assert_eq!(s["ok"], true, "{s}");
        let tel = r.telemetry().unwrap();
        let steady = distances(&tel, (4.0, gust_s), hover_p);
        let after = distances(&tel, (gust_s, 12.0), hover_p);
        let peak = after.iter().map(|(_, d)| *d).fold(0.0, f64::max);
        // the last time the vehicle was farther than 5 cm after the gust
        let back_s = after
            .iter()
            .filter(|(_, d)| *d > 0.05)
            .map(|(t, _)| t - gust_s)
            .fold(0.0, f64::max);
        figures.push((rms(&steady), peak, back_s, s["collisions"].clone()));
    }
    let [(rms_w, peak_w, back_w, coll_w), (rms_b, peak_b, back_b, _)] = &figures[..] else {
        unreachable!()
    };
    eprintln!(
        "hover-gust: hover RMS {:.1} mm with the disturbance observer, {:.1} mm without; 5 m/s gust: peak {:.1} / {:.1} mm, last outside 5 cm {:.2} / {:.2} s after it",
        rms_w * 1e3,
        rms_b * 1e3,
        peak_w * 1e3,
        peak_b * 1e3,
        back_w,
        back_b
    );
    assert!(*rms_w <= 0.05, "hover RMS {rms_w} m");
    assert!(
        *back_w <= 1.0,
        "outside 5 cm until {back_w} s after the gust"
    );
    assert_eq!(*coll_w, 0, "collisions");
    assert_eq!(with.report["agents"][0]["crashes"], 0);
    // the UKF stays consistent in the wind and the gust
    let (nees, lo, hi, n) = position_nees(&with.telemetry().unwrap(), 3.0, 11.5);
    eprintln!(
        "hover-gust: position NEES {nees:.2} over {n} samples, 95 % bounds [{lo:.2}, {hi:.2}]"
    );
    assert!(nees > lo && nees < hi, "NEES {nees} outside [{lo}, {hi}]");
}
