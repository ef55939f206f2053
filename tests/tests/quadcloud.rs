//! Rapid response (after the Quadcloud concept) with real processes: an
//! incident report next to a building; the swarm takes positions around it
//! at the stand-off distance. Run twice: with the coordinator (CAPT lines)
//! and without it (local, anonymous formation rules). Positions are judged
//! on the plant's true positions against the slots of
//! `swarm_core::formation_shapes::standoff`.

use std::sync::Mutex;
use swarm_tests::formation::{convergence_time_in, min_pair_distance, snapshots, standoff};
use swarm_tests::*;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// The scenario's incident step.
const T_INCIDENT_S: f64 = 5.0;
const BUILDING_MIN: [f64; 3] = [1.0, -1.0, 0.0];
const BUILDING_MAX: [f64; 3] = [3.0, 1.0, 1.2];
const STANDOFF_M: f64 = 0.8;
const ALTITUDE_M: f64 = 1.6;
/// 2R of the crazyflie formation / CAPT radius, m.
const TWO_R_M: f64 = 0.30;

/// Distance from a point to the building box, m.
fn to_building(p: [f64; 3]) -> f64 {
    (0..3)
        .map(|k| {
            let d = (BUILDING_MIN[k] - p[k])
                .max(p[k] - BUILDING_MAX[k])
                .max(0.0);
            d * d
        })
        .sum::<f64>()
        .sqrt()
}

/// Runs quadcloud; returns the time to take position (s after the
/// incident) and the modes seen after the incident.
fn respond(tag: &str, extra: &[&str], modes: &[&str]) -> (f64, Vec<String>) {
    let run = swarm_up(&shipped("quadcloud"), tag, extra).expect("quadcloud run");
    let s = &run.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    assert_eq!(s["ok"], true, "{s}");
    let tel = run.telemetry().expect("telemetry");
    let d = min_pair_distance(&tel);
    assert!(d >= TWO_R_M, "min pair distance {d} m < 2R");
    let clearance = tel
        .rows
        .iter()
        .filter(|r| r.t > 3.0)
        .map(|r| to_building(r.p))
        .fold(f64::INFINITY, f64::min);
    // the airframe (crazyflie arm span ≈ 0.1 m) must keep clear of the walls
    assert!(
        clearance > 0.2,
        "closest approach to the building {clearance} m"
    );
    let f = standoff(BUILDING_MIN, BUILDING_MAX, STANDOFF_M, ALTITUDE_M).expect("standoff");
    let (t, fit) = convergence_time_in(
        &tel,
        &f,
        |_| f.center_m,
        10,
        (T_INCIDENT_S, 30.0),
        1.0,
        modes,
    )
    .unwrap_or_else(|| panic!("{tag}: positions not taken by t = 30 s"));
    let mut seen: Vec<String> = snapshots(&tel)
        .values()
        .filter(|rows| rows[0].t > T_INCIDENT_S + 2.5 && rows[0].t < t)
        .flat_map(|rows| rows.iter().map(|r| r.mode.clone()))
        .collect();
    seen.sort();
    seen.dedup();
    eprintln!(
        "{tag}: positions taken {:.2} s after the incident (slot error {:.3} m, spacing {:.1} %), min pair distance {d:.3} m, closest to the building {clearance:.3} m, modes {seen:?}",
        t - T_INCIDENT_S,
        fit.max_slot_error_m,
        fit.max_spacing_dev * 100.0
    );
    (t - T_INCIDENT_S, seen)
}

#[test]
fn with_the_coordinator_capt_places_the_swarm_around_the_building() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dt, modes) = respond("qc-capt", &[], &["track", "hover"]);
    // CAPT lines (quintic, T = 15/8 · d_max / v_max with d_max ≈ 7.8 m at
    // 2 m/s ≈ 7.3 s) start 0.5 s after the newest state
    assert!(dt <= 10.0, "took {dt} s");
    assert_eq!(modes, vec!["track".to_string()], "flew CAPT lines");
}

#[test]
fn without_the_coordinator_the_local_rules_place_the_swarm_around_the_building() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (dt, modes) = respond("qc-local", &["--no-coordinator"], &["formation"]);
    assert!(dt <= 20.0, "took {dt} s");
    assert_eq!(modes, vec!["formation".to_string()], "flew the local rules");
}
