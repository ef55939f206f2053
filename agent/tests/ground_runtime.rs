//! The runtime's ground wiring without the network: the plant's pure loop
//! (`Plant::frames` / `Plant::tick`, `common::ground`) and the agent's
//! `GroundOnboard` exchanging the real wire types (`SensorFrame` with
//! encoder ticks and tower edges, `ActuatorCommand::Wheels`) in 1 kHz
//! lockstep, on the shipped `eurobot.toml` shortened to 32 s — the same run
//! as the e2e test `tests/tests/ground.rs`, in-process.

mod common;

use common::ground::{diff_drive, GroundLoop};
use std::path::Path;
use swarm_agent::ground_onboard::GroundOnboard;
use swarm_core::scenario::Scenario;
use swarm_proto::agent_to_plant::ActuatorCommand;

fn scenario(duration_s: f64) -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/scenarios/eurobot.toml");
    let text = std::fs::read_to_string(&path).unwrap();
    let text = text.replace(
        "duration_s = 100.0",
        &format!("duration_s = {duration_s:.1}"),
    );
    Scenario::from_toml(&text, &path).unwrap()
}

struct Outcome {
    score: u32,
    contacts: u64,
    in_base: bool,
    final_mode: String,
    est_rms_m: f64,
    est_rms_after_calibration_m: f64,
    calibrating_fraction: f64,
}

fn run(duration_s: f64) -> Outcome {
    let sc = scenario(duration_s);
    let entry = sc.vehicles[0].clone();
    let params = diff_drive(&entry.vehicle);
    let mut run = GroundLoop::new(&sc);
    let mut onboard = GroundOnboard::new(&sc, &entry, params).unwrap();
    let n = (sc.duration_s * sc.sim.control_hz).round() as u64;
    let (mut se, mut se_after, mut n_after, mut n_cal) = (0.0, 0.0, 0u64, 0u64);
    let mut mode = String::new();
    for _ in 0..n {
        let frame = run.frame();
        let out = onboard.step(&frame);
        let truth = run.plant.ground().truth(entry.id).unwrap();
        let e2 = (out.telemetry.p_est[0] - truth.p[0]).powi(2)
            + (out.telemetry.p_est[1] - truth.p[1]).powi(2);
        se += e2;
        if out.telemetry.mode == "calibrate" {
            n_cal += 1;
        } else {
            se_after += e2;
            n_after += 1;
        }
        mode = out.telemetry.mode.clone();
        let ActuatorCommand::Wheels { voltage_v } = out.command else {
            panic!("ground onboard sent {:?}", out.command);
        };
        run.tick(voltage_v, Some(out.telemetry));
    }
    let world = run.plant.ground();
    Outcome {
        score: world.score_of(entry.id).unwrap(),
        contacts: world.contacts(),
        in_base: world.in_base(entry.id).unwrap(),
        final_mode: mode,
        est_rms_m: (se / n as f64).sqrt(),
        est_rms_after_calibration_m: (se_after / n_after.max(1) as f64).sqrt(),
        calibrating_fraction: n_cal as f64 / n as f64,
    }
}

#[test]
fn shortened_match_through_the_wire_types_scores_and_ends_in_base() {
    let o = run(32.0);
    eprintln!(
        "RUNTIME WIRING 32 s: score {} | contacts {} | in base {} | mode {} | est RMS {:.4} m over the run, {:.4} m after calibration | calibrating {:.1} % of ticks",
        o.score,
        o.contacts,
        o.in_base,
        o.final_mode,
        o.est_rms_m,
        o.est_rms_after_calibration_m,
        100.0 * o.calibrating_fraction
    );
    assert!(o.score >= 1, "score {}", o.score);
    assert_eq!(o.contacts, 0);
    assert!(o.in_base);
    assert_eq!(o.final_mode, "end");
    // The pure harness's EKF bound (2 cm) once calibrated.
    assert!(o.est_rms_after_calibration_m <= 0.02);
}
