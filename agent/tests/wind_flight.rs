//! The wind scenarios (`circle-wind.toml`, `hover-gust.toml`: the agent's
//! model has mass +15 %, thrust coefficient −5 %, rotor drag ×0.5; 3 m/s
//! wind, Dryden turbulence of 1 m/s) flown by the real onboard software on
//! the TRUE state against the plant's own loop, with the disturbance
//! observer and integral action and without them. Print the figures with
//! `-- --nocapture`.

mod common;

use common::{fly_on_truth, scenario, Tick};

/// Scenario `name` with the disturbance rejection `on` or off.
fn flown(name: &str, on: bool) -> Vec<Tick> {
    let mut sc = scenario(name);
    let mut d = toml::Table::new();
    d.insert("enabled".into(), toml::Value::Boolean(on));
    sc.control
        .insert("disturbance".into(), toml::Value::Table(d));
    fly_on_truth(&sc)
}

fn rms(e: &[f64]) -> f64 {
    (e.iter().map(|x| x * x).sum::<f64>() / e.len().max(1) as f64).sqrt()
}

#[test]
fn the_rejection_holds_the_circle_on_a_wrong_model_in_the_wind() {
    let mut figures = Vec::new();
    for on in [true, false] {
        let log = flown("circle-wind", on);
        // the two laps (after the entry ramp) against the circle
        let e: Vec<f64> = log
            .iter()
            .filter(|k| k.t >= 6.0 && k.t < 13.0 && k.mode == "track")
            .map(Tick::err)
            .collect();
        assert!(e.len() > 1000, "{} tracking ticks", e.len());
        figures.push((rms(&e), e.iter().cloned().fold(0.0, f64::max)));
    }
    let [(rms_on, max_on), (rms_off, max_off)] = figures[..] else {
        unreachable!()
    };
    eprintln!(
        "circle-wind on the true state: RMS {:.1} mm (max {:.1}) with the disturbance rejection, {:.1} mm (max {:.1}) without",
        rms_on * 1e3,
        max_on * 1e3,
        rms_off * 1e3,
        max_off * 1e3
    );
    assert!(rms_on <= 0.03, "RMS {rms_on} m");
    assert!(rms_on < 0.5 * rms_off, "{rms_on} vs {rms_off}");
}

#[test]
fn the_rejection_holds_the_hover_and_recovers_from_the_gust() {
    let mut figures = Vec::new();
    for on in [true, false] {
        let log = flown("hover-gust", on);
        let steady: Vec<f64> = log
            .iter()
            .filter(|k| k.t >= 4.0 && k.t < 8.0)
            .map(Tick::err)
            .collect();
        let back_s = log
            .iter()
            .filter(|k| k.t >= 8.0 && k.err() > 0.05)
            .map(|k| k.t - 8.0)
            .fold(0.0, f64::max);
        let peak = log
            .iter()
            .filter(|k| k.t >= 8.0)
            .map(Tick::err)
            .fold(0.0, f64::max);
        figures.push((rms(&steady), peak, back_s));
    }
    let [(rms_on, peak_on, back_on), (rms_off, peak_off, back_off)] = figures[..] else {
        unreachable!()
    };
    eprintln!(
        "hover-gust on the true state: hover RMS {:.1} / {:.1} mm, gust peak {:.1} / {:.1} mm, last outside 5 cm {:.2} / {:.2} s after it (with / without the rejection)",
        rms_on * 1e3,
        rms_off * 1e3,
        peak_on * 1e3,
        peak_off * 1e3,
        back_on,
        back_off
    );
    assert!(rms_on <= 0.05 && back_on <= 1.0, "{figures:?}");
    assert!(rms_on < rms_off, "{figures:?}");
}
