//! Closed-loop match harness: the plant's pure loop (`Plant::frames` /
//! `Plant::tick` through `common::ground`: diff drive with slip, encoders,
//! laser tower, arena, scripted opponent) and the agent's `ground` stack,
//! in lockstep at 1 kHz, no network.
//!
//! Run the long ones with
//! `cargo test -p swarm-agent --no-default-features --release --test ground_match -- --nocapture`.

mod common;

use common::ground::{diff_drive, GroundLoop};
use swarm_core::geometry::Pose2;
use swarm_core::scenario::{OpponentScript, Scenario};
use swarm_core::so3::wrap_pi;
use swarm_ground::ekf::nees;
use swarm_ground::field::Field;
use swarm_ground::odometry::Odometry;
use swarm_ground::stack::{GroundStack, GroundStackConfig};
use swarm_plant::ground::arena::ScriptedOpponent;
use swarm_plant::ground::diff_drive::{ContactCounts, SlipModel};

struct Setup {
    seed: u64,
    duration_s: f64,
    opponent: Option<OpponentScript>,
    patrol: bool,
    slip: SlipModel,
    /// Teleport the robot at this time by (dx, dy, dθ).
    kidnap: Option<(f64, [f64; 3])>,
}

#[derive(Debug, Default)]
struct Report {
    score: u32,
    contacts: ContactCounts,
    final_true: Pose2,
    in_base: bool,
    ekf_pos_rms_m: f64,
    ekf_heading_rms_rad: f64,
    ekf_pos_max_m: f64,
    odo_pos_rms_m: f64,
    odo_final_pos_err_m: f64,
    odo_final_heading_err_rad: f64,
    distance_m: f64,
    nees: Vec<f64>,
    min_opponent_gap_m: f64,
    avoid_count: u32,
    transitions: Vec<(f64, &'static str)>,
    calibration_error: (f64, f64),
    accepted: u64,
    rejected: u64,
    opponent_track_rms_m: f64,
    ekf_pos_rms_last_60s_m: f64,
    reseeds: u64,
}

/// The opponent of the tests: waits in its base, then at t = 25.5 s drives
/// into the upper lane and stops at (1.8, 1.62), next to the target at
/// (1.5, 1.55), for 15 s — just after we have planned our second trip
/// toward that target (planned at ≈ 27.6 s) — then goes home.
fn opponent_script() -> OpponentScript {
    OpponentScript {
        waypoints_m: vec![[2.75, 1.7], [1.8, 1.62], [2.75, 1.7]],
        pause_s: vec![25.5, 15.0, 0.0],
        speed_m_s: 0.25,
        body_radius_m: 0.15,
        beacon_radius_m: 0.04,
    }
}

/// The shipped Eurobot scenario cut to the match of `setup`: one table
/// with `setup`'s opponent and slip, `setup.duration_s` long, and the
/// seed for which the plant's ground robot draws its slip from
/// `setup.seed` and its tower noise from `setup.seed ^ 0x5eed`
/// (`GroundWorld::add` derives `sim.seed ^ (id << 32) ^ 0x6772_6f75_6e64`,
/// which undoes itself).
fn match_scenario(setup: &Setup) -> Scenario {
    let mut sc = common::scenario("eurobot");
    sc.vehicles.truncate(1);
    let id = sc.vehicles[0].id;
    sc.duration_s = setup.duration_s;
    sc.sim.seed = setup.seed ^ (u64::from(id) << 32) ^ 0x6772_6f75_6e64;
    sc.ground.slip_variance_per_m = setup.slip.variance_per_m;
    sc.ground.slip_scale_error = setup.slip.scale_error;
    sc.ground.tables.truncate(1);
    sc.ground.tables[0].opponent = setup.opponent.clone();
    sc
}

fn run(setup: &Setup) -> Report {
    let p = diff_drive("eurobot");
    let mut run = GroundLoop::new(&match_scenario(setup));
    let id = run.id;
    let dt = run.plant.dt();
    // Put down by hand in the base: 2 cm and 3° off the nominal start.
    let truth0 = Pose2::new(0.27, 1.68, 3f64.to_radians());
    run.plant.set_ground_pose(id, truth0).unwrap();
    let guess = Pose2::new(0.25, 1.70, 0.0);
    let opponent = setup.opponent.as_ref().map(ScriptedOpponent::from);
    let mut cfg = GroundStackConfig::new(p.clone(), Field::eurobot(), guess);
    cfg.strategy.patrol = setup.patrol;
    cfg.strategy.match_duration_s = setup.duration_s;
    let mut stack = GroundStack::new(cfg);
    let mut voltage = [0.0; 2];
    let mut rep = Report {
        min_opponent_gap_m: f64::INFINITY,
        ..Report::default()
    };
    let mut odo_only: Option<Odometry> = None;
    let (mut se_p, mut se_h, mut n_err, mut se_o) = (0.0, 0.0, 0usize, 0.0);
    let (mut se_opp, mut n_opp) = (0.0, 0usize);
    let (mut se_last, mut n_last) = (0.0, 0usize);
    let steps = (setup.duration_s / dt).round() as usize;
    // Per tick: the plant's physics step (ending at t) under the last
    // voltages, then the stack on the frame of what it produced.
    for k in 0..steps {
        let t = run.plant.time() + dt;
        if let Some((tk, d)) = setup.kidnap {
            if (t - tk).abs() < 0.5 * dt {
                let p0 = run.drive().pose();
                let moved = Pose2::new(p0.x_m + d[0], p0.y_m + d[1], wrap_pi(p0.theta_rad + d[2]));
                run.plant.set_ground_pose(id, moved).unwrap();
            }
        }
        run.tick(voltage, None);
        let frame = run.frame();
        let ticks = frame
            .encoder_ticks
            .expect("a ground robot's frame has encoder counts");
        let after = run.drive().pose();
        let opp_xy = opponent.as_ref().map(|o| o.position(t));
        let was_localised = stack.localised();
        let act = stack.step(&frame);
        voltage = act.voltage_v;
        if let (Some(c), Some(o)) = (opp_xy, opponent.as_ref()) {
            // Gap between our footprint's circumscribed circle... use the
            // exact footprint: distance from the opponent centre to the rectangle.
            let corners = run.drive().corners();
            let gap = rect_distance(&corners, c) - o.body_radius_m;
            rep.min_opponent_gap_m = rep.min_opponent_gap_m.min(gap);
            if let Some(e) = act.opponent_m {
                se_opp += (e[0] - c[0]).powi(2) + (e[1] - c[1]).powi(2);
                n_opp += 1;
            }
        }
        if act.localised && !was_localised {
            let e = stack.pose();
            rep.calibration_error = (
                (e.x_m - after.x_m).hypot(e.y_m - after.y_m),
                wrap_pi(e.theta_rad - after.theta_rad),
            );
            let mut o = Odometry::new(
                p.wheel_radius_m,
                p.track_width_m,
                p.encoder_ticks_per_rev,
                after,
            );
            o.update(ticks);
            odo_only = Some(o);
        }
        if let Some(o) = odo_only.as_mut() {
            if act.localised && was_localised {
                o.update(ticks);
                let e = stack.pose();
                let ep = (e.x_m - after.x_m).hypot(e.y_m - after.y_m);
                if t > setup.duration_s - 60.0 {
                    se_last += ep * ep;
                    n_last += 1;
                }
                se_p += ep * ep;
                rep.ekf_pos_max_m = rep.ekf_pos_max_m.max(ep);
                se_h += wrap_pi(e.theta_rad - after.theta_rad).powi(2);
                let op = o.pose();
                se_o += (op.x_m - after.x_m).powi(2) + (op.y_m - after.y_m).powi(2);
                n_err += 1;
                if k % 100 == 0 {
                    rep.nees.push(nees(e, &act.covariance, after));
                }
            }
        }
    }
    let n = n_err.max(1) as f64;
    rep.ekf_pos_rms_m = (se_p / n).sqrt();
    rep.ekf_heading_rms_rad = (se_h / n).sqrt();
    rep.odo_pos_rms_m = (se_o / n).sqrt();
    rep.ekf_pos_rms_last_60s_m = (se_last / n_last.max(1) as f64).sqrt();
    rep.reseeds = stack.stats.total_reseeds;
    rep.opponent_track_rms_m = (se_opp / n_opp.max(1) as f64).sqrt();
    let fin = run.drive().pose();
    if let Some(o) = &odo_only {
        let op = o.pose();
        rep.odo_final_pos_err_m = (op.x_m - fin.x_m).hypot(op.y_m - fin.y_m);
        rep.odo_final_heading_err_rad = wrap_pi(op.theta_rad - fin.theta_rad);
        rep.distance_m = o.distance_m();
    }
    rep.final_true = fin;
    rep.in_base = run.plant.ground().in_base(id).unwrap();
    rep.score = run.plant.ground().score_of(id).unwrap();
    rep.contacts = run.drive().contact_counts();
    rep.avoid_count = stack.strategy.avoid_count;
    rep.transitions = stack.strategy.transitions.clone();
    rep.accepted = stack.stats.bearings_accepted;
    rep.rejected = stack.stats.bearings_rejected;
    rep
}

fn rect_distance(corners: &[[f64; 2]; 4], p: [f64; 2]) -> f64 {
    // Distance from p to the convex quadrilateral (0 inside).
    let mut inside = true;
    let mut best = f64::INFINITY;
    for i in 0..4 {
        let a = corners[i];
        let b = corners[(i + 1) % 4];
        let cross = (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]);
        if cross > 0.0 {
            inside = false;
        }
        best = best.min(swarm_ground::field::point_segment_distance(p, a, b));
    }
    if inside {
        0.0
    } else {
        best
    }
}

fn chi2_3_bounds_95() -> (f64, f64) {
    (0.2158, 9.3484)
}

#[test]
fn localisation_over_a_three_minute_match_with_slip() {
    let rep = run(&Setup {
        seed: 11,
        duration_s: 180.0,
        opponent: Some(opponent_script()),
        patrol: true,
        slip: SlipModel::default(),
        kidnap: None,
    });
    let (lo, hi) = chi2_3_bounds_95();
    let inside =
        rep.nees.iter().filter(|e| **e >= lo && **e <= hi).count() as f64 / rep.nees.len() as f64;
    let mean_nees = rep.nees.iter().sum::<f64>() / rep.nees.len() as f64;
    eprintln!(
        "LOCALISATION 180 s: distance {:.1} m | EKF pos RMS {:.4} m (max {:.4}), heading RMS {:.3}° | odometry alone: pos RMS {:.3} m, final {:.3} m / {:.2}° | NEES mean {:.2}, {:.1}% in [{lo}, {hi}] | bearings accepted {} rejected {} | calibration error {:.4} m / {:.3}°",
        rep.distance_m,
        rep.ekf_pos_rms_m,
        rep.ekf_pos_max_m,
        rep.ekf_heading_rms_rad.to_degrees(),
        rep.odo_pos_rms_m,
        rep.odo_final_pos_err_m,
        rep.odo_final_heading_err_rad.to_degrees(),
        mean_nees,
        100.0 * inside,
        rep.accepted,
        rep.rejected,
        rep.calibration_error.0,
        rep.calibration_error.1.to_degrees()
    );
    assert!(
        rep.distance_m > 20.0,
        "robot barely moved: {} m",
        rep.distance_m
    );
    assert!(
        rep.ekf_pos_rms_m <= 0.02,
        "EKF position RMS {}",
        rep.ekf_pos_rms_m
    );
    assert!(
        rep.ekf_heading_rms_rad <= 1f64.to_radians(),
        "EKF heading RMS {}",
        rep.ekf_heading_rms_rad
    );
    assert!(
        rep.odo_pos_rms_m > 2.0 * rep.ekf_pos_rms_m,
        "odometry alone should drift"
    );
    assert!(
        inside >= 0.90,
        "only {:.1}% of NEES samples inside the 95% bounds",
        100.0 * inside
    );
    assert!(mean_nees > 1.0 && mean_nees < 6.0, "mean NEES {mean_nees}");
}

#[test]
fn full_match_scores_avoids_the_opponent_and_ends_in_base() {
    let rep = run(&Setup {
        seed: 3,
        duration_s: 100.0,
        opponent: Some(opponent_script()),
        patrol: false,
        slip: SlipModel::default(),
        kidnap: None,
    });
    eprintln!(
        "MATCH 100 s: score {} | contacts {:?} | min gap to opponent {:.3} m | avoidances {} | final {:?} in base {} | opponent track RMS {:.3} m | EKF pos RMS {:.4} m\n{:?}",
        rep.score, rep.contacts, rep.min_opponent_gap_m, rep.avoid_count, rep.final_true, rep.in_base, rep.opponent_track_rms_m, rep.ekf_pos_rms_m, rep.transitions
    );
    assert!(rep.score >= 3, "score {}", rep.score);
    assert_eq!(rep.contacts.opponent, 0, "touched the opponent");
    assert!(rep.min_opponent_gap_m > 0.0);
    assert_eq!(rep.contacts.obstacle, 0, "touched an obstacle");
    assert!(
        rep.avoid_count >= 1,
        "the opponent never blocked us: the test does not test avoidance"
    );
    assert!(rep.in_base, "not in base at the end: {:?}", rep.final_true);
    assert!(rep.transitions.iter().any(|(_, m)| *m == "avoid"));
    assert_eq!(rep.transitions.last().map(|x| x.1), Some("end"));
}

/// Seed sweep (not run by default): `-- --ignored --nocapture seed_sweep`.
#[test]
#[ignore]
fn seed_sweep() {
    for seed in 1..=8u64 {
        let loc = run(&Setup {
            seed,
            duration_s: 180.0,
            opponent: Some(opponent_script()),
            patrol: true,
            slip: SlipModel::default(),
            kidnap: None,
        });
        let (lo, hi) = chi2_3_bounds_95();
        let inside = loc.nees.iter().filter(|e| **e >= lo && **e <= hi).count() as f64
            / loc.nees.len() as f64;
        let mean = loc.nees.iter().sum::<f64>() / loc.nees.len() as f64;
        let m = run(&Setup {
            seed,
            duration_s: 100.0,
            opponent: Some(opponent_script()),
            patrol: false,
            slip: SlipModel::default(),
            kidnap: None,
        });
        eprintln!(
            "SEED {seed}: loc pos {:.4} m head {:.3}° odo {:.3} m NEES {:.2} {:.1}% | match score {} opp contacts {} gap {:.3} avoid {} in base {}",
            loc.ekf_pos_rms_m,
            loc.ekf_heading_rms_rad.to_degrees(),
            loc.odo_pos_rms_m,
            mean,
            100.0 * inside,
            m.score,
            m.contacts.opponent,
            m.min_opponent_gap_m,
            m.avoid_count,
            m.in_base
        );
    }
}

#[test]
fn kidnapped_robot_relocalises_with_total() {
    // While it deposits in the base (t ≈ 24 s) the robot is picked up and put
    // down 12 cm and 25° away: every bearing then fails the gate, and after
    // 0.5 s the stack re-seeds the EKF from a ToTal fix.
    let rep = run(&Setup {
        seed: 3,
        duration_s: 100.0,
        opponent: Some(opponent_script()),
        patrol: false,
        slip: SlipModel::default(),
        kidnap: Some((24.2, [0.1, -0.07, 25f64.to_radians()])),
    });
    eprintln!(
        "KIDNAP: ToTal re-seeds {} | EKF pos RMS over the last 60 s {:.4} m | score {} | opponent contacts {} | in base {}",
        rep.reseeds, rep.ekf_pos_rms_last_60s_m, rep.score, rep.contacts.opponent, rep.in_base
    );
    assert!(rep.reseeds >= 1, "never re-seeded");
    assert!(
        rep.ekf_pos_rms_last_60s_m < 0.01,
        "{}",
        rep.ekf_pos_rms_last_60s_m
    );
    assert_eq!(rep.contacts.opponent, 0);
}
