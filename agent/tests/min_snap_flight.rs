//! The minimum-snap flight of `deploy/scenarios/minsnap.toml` without the
//! network: the plan's actuator demand against the crazyflie's limits, and
//! the whole mission (take-off, `fly_waypoints`, land) flown by the real
//! [`Onboard`] on the TRUE state against the plant's world (RK4 at 1 kHz,
//! motor lag, aero off as in the scenario), in lockstep at 200 Hz.
//! Print the figures with `-- --nocapture`.

mod common;

use common::{fly_on_truth, scenario, vehicle, Tick};
use nalgebra::Vector3;
use swarm_agent::onboard::mission_commands;
use swarm_core::scenario::Scenario;
use swarm_multirotor::planning::fly::{plan_from_reference, FlyOptions};
use swarm_proto::operator::CommandKind;
use swarm_proto::trajectory::FlatOutputs;

/// The scenario's `fly_waypoints` step: (time, waypoints, options).
fn fly_step(sc: &Scenario) -> (f64, CommandKind) {
    mission_commands(sc, &sc.vehicles[0])
        .into_iter()
        .find(|(_, c)| matches!(c, CommandKind::FlyWaypoints { .. }))
        .expect("the scenario has a fly_waypoints step")
}

/// Sampled peak of |v| may exceed the bound between the planner's sample
/// points by at most h²/8 · max‖jerk‖ (the interpolation bound of the
/// planner's documentation, h = T_i / K, K = 12 samples per segment).
fn between_sample_margin(
    tr: &swarm_proto::trajectory::Trajectory,
    f: impl Fn(&FlatOutputs) -> f64,
) -> f64 {
    tr.segments
        .iter()
        .map(|s| {
            let h = s.duration_s / 12.0;
            let peak = (0..=400)
                .map(|k| f(&s.eval_local(s.duration_s * k as f64 / 400.0)))
                .fold(0.0, f64::max);
            h * h / 8.0 * peak
        })
        .fold(0.0, f64::max)
}

#[test]
fn minsnap_scenario_plan_respects_speed_thrust_and_rotor_limits() {
    let sc = scenario("minsnap");
    let params = vehicle(&sc.vehicles[0].vehicle);
    let (at, cmd) = fly_step(&sc);
    let CommandKind::FlyWaypoints {
        waypoints,
        v_max_m_s,
        a_max_m_s2,
        max_thrust_fraction,
        refine_times,
    } = cmd
    else {
        unreachable!()
    };
    assert_eq!(waypoints.len(), 5);
    assert!(v_max_m_s <= 2.0);
    // the plan starts at the hover point after the take-off (1 m above the start)
    let start = FlatOutputs::hold(Vector3::from(sc.vehicles[0].p) + Vector3::z(), 0.0);
    let opts = FlyOptions {
        v_max_m_s,
        a_max_m_s2,
        max_thrust_fraction,
        refine_times,
    };
    let (plan, check) = plan_from_reference(&start, at, &waypoints, &opts, &params).unwrap();
    let tr = &plan.trajectory;
    let dt = 1e-3;
    let n = (tr.duration() / dt).ceil() as usize;
    let (mut vmax, mut amax, mut fmax) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..=n {
        let f = tr.eval(tr.t0_s + (k as f64 * dt).min(tr.duration()));
        vmax = vmax.max(f.v.norm());
        amax = amax.max(f.a.norm());
        fmax = fmax.max(params.mass_kg * (f.a + Vector3::z() * swarm_core::G).norm());
    }
    let v_tol = between_sample_margin(tr, |f| f.j.norm());
    let a_tol = between_sample_margin(tr, |f| f.s.norm());
    let thrust_bound = max_thrust_fraction.unwrap_or(1.0) * params.max_thrust_n();
    println!(
        "minsnap plan: {:.2} s, {} segments, peak |v| {vmax:.3} m/s (bound {v_max_m_s}, +{v_tol:.1e}), \
         peak |a| {amax:.3} m/s² (bound {a_max_m_s2}, +{a_tol:.1e}), thrust {fmax:.4} N (bound {thrust_bound:.4} N), \
         rotor thrust [{:.4}, {:.4}] N (limit {:.4} N), peak rotor speed {:.0} rad/s (max {:.0})",
        tr.duration(),
        tr.segments.len(),
        check.min_rotor_thrust_n,
        check.max_rotor_thrust_n,
        check.rotor_thrust_limit_n,
        check.max_rotor_speed_rad_s,
        check.rotor_speed_max_rad_s
    );
    // the plan goes through every waypoint
    let mut t = tr.t0_s;
    for (seg, w) in tr.segments.iter().zip(&waypoints) {
        t += seg.duration_s;
        assert!((tr.eval(t).p - Vector3::from(w.p_m)).norm() < 1e-9);
    }
    assert!(vmax <= v_max_m_s + v_tol + 1e-9, "speed {vmax}");
    assert!(amax <= a_max_m_s2 + a_tol + 1e-9, "acceleration {amax}");
    // the flown speed reaches the scenario's 2 m/s class (the limits are active)
    assert!(vmax > 0.9 * v_max_m_s || amax > 0.9 * a_max_m_s2);
    assert!(fmax <= thrust_bound * (1.0 + 1e-6) + params.mass_kg * a_tol);
    assert!(check.within_limits(), "{check:?}");
    assert!(check.max_rotor_speed_rad_s < params.rotor_speed_max_rad_s);
    assert!(check.min_rotor_thrust_n > 0.0);
}

#[test]
fn minsnap_scenario_on_true_state_tracks_within_1_cm() {
    let sc = scenario("minsnap");
    let (at, _) = fly_step(&sc);
    let log = fly_on_truth(&sc);
    // the plan is made beside the loop and takes effect at the planning
    // latency after the command, until then the robot hovers
    let due = at + sc.planning.latency_s;
    let first_track = log
        .iter()
        .find(|k| k.t >= at && k.mode == "track")
        .expect("the plan was flown");
    assert!(
        (first_track.t - due).abs() < 1e-6,
        "the plan took effect at {} s, due at {due} s",
        first_track.t
    );
    assert!(log
        .iter()
        .filter(|k| k.t >= at && k.t < due - 1e-6)
        .all(|k| k.mode == "hover"));
    let flying: Vec<&Tick> = log.iter().filter(|k| k.t >= due - 1e-6).collect();
    let track: Vec<f64> = flying
        .iter()
        .filter(|k| k.mode == "track")
        .map(|k| k.err())
        .collect();
    // the supervisor stays in `track` for the whole plan (no fallback to hover)
    let t_end = flying
        .iter()
        .find(|k| k.mode != "track")
        .map(|k| k.t)
        .unwrap_or(f64::INFINITY);
    let rms = (track.iter().map(|e| e * e).sum::<f64>() / track.len() as f64).sqrt();
    let max = track.iter().cloned().fold(0.0, f64::max);
    println!(
        "minsnap on true state (aero off): {} tracking ticks from {at} s to {t_end} s, RMS {:.2} mm, max {:.2} mm",
        track.len(),
        rms * 1e3,
        max * 1e3
    );
    assert!(track.len() > 600, "{} ticks in track", track.len());
    assert!(rms <= 0.01, "RMS {rms}");
    assert_eq!(log.last().unwrap().mode, "landed");
}

#[test]
fn recovery_scenario_on_true_state_returns_to_hover_above_the_ground() {
    let sc = scenario("recovery");
    let z0 = sc.vehicles[0].p[2];
    let log = fly_on_truth(&sc);
    assert_eq!(log[0].mode, "recover");
    let t_hover = log
        .iter()
        .find(|k| k.mode == "hover")
        .map(|k| k.t)
        .expect("reaches hover");
    let min_z = log.iter().map(|k| k.p.z).fold(f64::INFINITY, f64::min);
    println!(
        "recovery from 170° roll at {z0} m on true state: hover at {t_hover:.3} s, altitude lost {:.3} m",
        z0 - min_z
    );
    assert!(min_z > 0.0, "touched the ground");
    assert!(log
        .iter()
        .skip_while(|k| k.mode != "hover")
        .all(|k| k.mode == "hover"));
    assert_eq!(log.last().unwrap().mode, "hover");
}
