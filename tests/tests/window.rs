//! End to end (real processes over a local Zenoh router): the roll pass of
//! `deploy/scenarios/window.toml` — a hummingbird through a slot narrower
//! than its span, rolled to 90° at a planned attitude, the plant checking
//! its oriented body box against the wall's boxes.

use swarm_core::so3;
use swarm_core::vehicle::VehicleSpec;
use swarm_tests::commanded::{self, CommandKind};
use swarm_tests::*;

/// The wall of `window.toml`: x range, slot half width (y) and z range, m.
const WALL_X_M: [f64; 2] = [3.0, 3.05];
const SLOT_HALF_W_M: f64 = 0.07;
const SLOT_Z_M: [f64; 2] = [0.9, 2.1];
/// Hover height before the manoeuvre (the vehicle's start), m.
const Z0_M: f64 = 1.5;

/// `body_box_m` of a shipped vehicle file, m.
fn body_box(vehicle: &str) -> [f64; 3] {
    match VehicleSpec::resolve(vehicle, &workspace().join("sim-plant/vehicles")) {
        Ok(VehicleSpec::Multirotor(m)) => m.body_box_m,
        other => panic!("{vehicle}: not a multirotor file: {other:?}"),
    }
}

#[test]
fn window_is_passed_rolled_to_90_degrees_without_contact_and_ends_in_hover() {
    let run = swarm_up(&shipped("window"), "window", &["--no-coordinator"]).unwrap();
    let tel = run.telemetry().unwrap();
    let full = body_box("hummingbird");
    let half = [0.5 * full[0], 0.5 * full[1], 0.5 * full[2]];
    // Required roll: the box's extent across the slot, h_y |cos φ| + h_z |sin φ|,
    // must stay under the half width: φ ≥ atan2(h_z, h_y) + acos(w/2 / √(h_y² + h_z²)).
    assert!(half[1] > SLOT_HALF_W_M && half[2] < SLOT_HALF_W_M);
    let need = half[2].atan2(half[1]) + (SLOT_HALF_W_M / half[1].hypot(half[2])).acos();
    // Rows (50 Hz) while the box overlaps the wall's x range.
    let (mut peak, mut least, mut clear, mut n) = (0.0f64, f64::INFINITY, f64::INFINITY, 0);
    for r in tel.rows.iter().filter(|r| r.id == 0) {
        let Some(rpy) = r.rpy else { continue };
        // body → world rotation from the Z-Y-X angles of the telemetry
        let m = so3::rot(&so3::from_rpy(rpy[0], rpy[1], rpy[2]));
        let ext = |a: usize| (0..3).map(|j| half[j] * m[(a, j)].abs()).sum::<f64>();
        if r.p[0] + ext(0) < WALL_X_M[0] || r.p[0] - ext(0) > WALL_X_M[1] {
            continue;
        }
        n += 1;
        peak = peak.max(rpy[0].abs());
        least = least.min(rpy[0].abs());
        clear = clear
            .min(SLOT_HALF_W_M - (r.p[1].abs() + ext(1)))
            .min(r.p[2] - ext(2) - SLOT_Z_M[0])
            .min(SLOT_Z_M[1] - (r.p[2] + ext(2)));
    }
    let t_att = tel.first_time_in(0, "attitude").unwrap_or(f64::NAN);
    let min_z = tel.min_z(0, |r| r.t > t_att);
    let passed = tel
        .rows
        .iter()
        .any(|r| r.id == 0 && r.p[0] - half[0] > WALL_X_M[1]);
    eprintln!(
        "window: required roll {:.1}°, roll near the wall {:.1}°..{:.1}° over {n} rows, \
         clearance {:.1} mm, altitude lost {:.3} m, attitude from {t_att:.2} s, collisions {}, final {}",
        need.to_degrees(),
        least.to_degrees(),
        peak.to_degrees(),
        clear * 1e3,
        Z0_M - min_z,
        run.summary["collisions"],
        run.report["agents"][0]["final_mode"]
    );
    assert!(passed, "never past the wall");
    assert!(n >= 3, "{n} rows at the wall");
    assert!(least >= need, "roll {least} under the required {need}");
    assert!(
        (peak - std::f64::consts::FRAC_PI_2).abs() < 10f64.to_radians(),
        "peak roll {peak}"
    );
    assert!(clear > 0.0, "clearance {clear}");
    // the plant's oriented-box check counts any contact (and touchdown)
    assert_eq!(run.summary["collisions"], 0);
    assert_eq!(run.report["agents"][0]["final_mode"], "hover");
    assert!(min_z > 0.2, "min z {min_z}");
    // The flown path against the file's `through_m` (the slot's centre,
    // passed at the middle of the hold): rolled to 90°, the body's half
    // height must fit in the slot's half width, so the centre may be off
    // it by at most that margin.
    let sc = commanded::load(&shipped("window")).unwrap();
    let st = commanded::step(&sc, 0, |c| matches!(c, CommandKind::RollPass(_))).unwrap();
    let CommandKind::RollPass(roll) = st.command else {
        unreachable!()
    };
    let through = commanded::resolve(
        commanded::start(&sc, 0).unwrap(),
        roll.through_m,
        st.relative,
    );
    let rows = tel.window(0, (st.at_s, f64::INFINITY), None);
    let (d, t) = commanded::closest_approach(&rows, through, st.at_s).expect("rows");
    let margin = SLOT_HALF_W_M - half[2];
    eprintln!(
        "window: closest to the commanded slot centre {through:?}: {:.1} mm at {t:.2} s (margin {:.1} mm)",
        d * 1e3,
        margin * 1e3
    );
    assert!(
        d <= margin,
        "passed {d} m from the slot centre, margin {margin} m"
    );
}
