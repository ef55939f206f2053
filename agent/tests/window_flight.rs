//! The roll pass of `deploy/scenarios/window.toml` without the network: the
//! real [`Onboard`] (approach on the SE(3) controller, planned attitude
//! segment, recovery) on the TRUE state against the plant's world (RK4 at
//! 1 kHz, motor lag, the scenario's wall boxes and the oriented-box contact
//! check), in lockstep at 200 Hz. Print the figures with `-- --nocapture`.

mod common;

use common::{fly_on_truth, scenario, vehicle, Tick};
use nalgebra::Vector3;
use swarm_core::scenario::{AgentAction, MissionAction, Scenario};
use swarm_core::so3;
use swarm_multirotor::planning::roll_pass::min_roll_for_slot;
use swarm_proto::operator::CommandKind;

/// The run's log and its number of contacts with the world boxes.
fn fly(sc: &Scenario) -> (Vec<Tick>, usize) {
    let log = fly_on_truth(sc);
    let contacts = log.iter().map(|k| k.obstacle_contacts).sum();
    (log, contacts)
}

/// The slot of the scenario: wall x range, half width, z range.
struct Slot {
    x: [f64; 2],
    half_w: f64,
    z: [f64; 2],
}

fn slot(sc: &Scenario) -> Slot {
    let b = &sc.world.boxes;
    // boxes: left, right, bottom, top (see the scenario file)
    Slot {
        x: [b[0].min_m[0], b[0].max_m[0]],
        half_w: 0.5 * (b[1].min_m[1] - b[0].max_m[1]),
        z: [b[2].max_m[2], b[3].min_m[2]],
    }
}

/// Figures of a run near the wall: (peak |roll| while the box overlaps the
/// wall's x range, smallest roll there, smallest clearance to the slot's
/// edges along y and z (the gap between the box's extent on the axis and
/// the edge), altitude lost from the hover point to the lowest point after).
fn near_wall(log: &[Tick], slot: &Slot, half: Vector3<f64>) -> (f64, f64, f64) {
    let (mut peak, mut least, mut clear) = (0.0f64, f64::INFINITY, f64::INFINITY);
    for k in log {
        let r = so3::rot(&k.q);
        let ext = |axis: usize| (0..3).map(|j| half[j] * r[(axis, j)].abs()).sum::<f64>();
        let ex = ext(0);
        if k.p.x + ex < slot.x[0] || k.p.x - ex > slot.x[1] {
            continue;
        }
        let (roll, _, _) = so3::euler_rpy(&k.q);
        peak = peak.max(roll.abs());
        least = least.min(roll.abs());
        let (ey, ez) = (ext(1), ext(2));
        clear = clear
            .min(slot.half_w - (k.p.y.abs() + ey))
            .min(k.p.z - ez - slot.z[0])
            .min(slot.z[1] - (k.p.z + ez));
    }
    (peak, least, clear)
}

#[test]
fn window_scenario_on_true_state_rolls_through_the_slot_without_contact() {
    let sc = scenario("window");
    let params = vehicle(&sc.vehicles[0].vehicle);
    let s = slot(&sc);
    let half = Vector3::from(params.body_box_m) * 0.5;
    // the geometry needs a roll: the span does not fit, the height does
    let need = min_roll_for_slot(half.y, half.z, s.half_w).expect("the height fits");
    assert!(need > 80f64.to_radians(), "required roll {need}");
    let (log, contacts) = fly(&sc);
    let (peak, least, clear) = near_wall(&log, &s, half);
    let z0 = sc.vehicles[0].p[2];
    let t_end = log
        .iter()
        .filter(|k| k.mode == "attitude")
        .map(|k| k.t)
        .fold(0.0, f64::max);
    let min_z_after = log
        .iter()
        .filter(|k| k.t > t_end)
        .map(|k| k.p.z)
        .fold(f64::INFINITY, f64::min);
    let last = log.last().unwrap();
    let t_hover = log
        .iter()
        .find(|k| k.t > t_end && k.mode == "hover")
        .map(|k| k.t)
        .unwrap_or(f64::NAN);
    println!(
        "window on truth: required roll {:.1}°, roll near the wall {:.1}°..{:.1}°, clearance {:.1} mm, \
         contacts {contacts}, attitude segment ends {t_end:.2} s, hover at {t_hover:.2} s, \
         lowest z after {min_z_after:.3} m (hover at {z0} m), end at {:?} {}",
        need.to_degrees(),
        least.to_degrees(),
        peak.to_degrees(),
        clear * 1e3,
        last.p,
        last.mode
    );
    assert!(
        log.iter().any(|k| k.p.x > s.x[1] + half.x),
        "passed the wall"
    );
    assert!(least >= need, "roll {least} below the required {need}");
    assert!((peak - std::f64::consts::FRAC_PI_2).abs() < 10f64.to_radians());
    assert!(clear > 0.0, "clearance {clear}");
    assert_eq!(contacts, 0);
    assert_eq!(last.mode, "hover");
    assert!(last.p.x > s.x[1] && min_z_after > 0.2);
}

/// The same pass without the roll touches the wall: the oriented-box check
/// is what passes or fails it.
#[test]
fn the_same_pass_without_rolling_hits_the_wall() {
    let mut sc = scenario("window");
    for m in &mut sc.mission {
        if let MissionAction::Agent(AgentAction {
            command: CommandKind::RollPass(r),
            ..
        }) = &mut m.action
        {
            r.roll_rad = 0.0;
        }
    }
    let (_, contacts) = fly(&sc);
    assert!(contacts >= 1, "{contacts} contacts");
}
