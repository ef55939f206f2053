//! Multi-robot tests of the formation behaviour against the issue's
//! acceptance numbers, in the pure lockstep harness of [`super::sim`].

use super::behaviour::{FormationBehaviour, OwnState, Role};
use super::config::FormationConfig;
use super::safety::{Relative, SafetyFilter};
use super::shapes::{Formation, Shape};
use super::sim::{converged, shape_fit, SwarmSim};
use nalgebra::Vector3;
use proptest::prelude::*;
use swarm_proto::agent_to_agent::NeighbourState;

const Z: f64 = 1.0;

fn circle(r: f64) -> Formation {
    Formation::new(Shape::Circle, Vector3::new(0.0, 0.0, Z), r, 0.0)
}

fn two_r(c: &FormationConfig) -> f64 {
    2.0 * c.robot_radius_m
}

/// 12 robots at random positions (≥ 0.6 m apart in a 6 m square, sensing
/// graph connected), robot 0 the leader holding the centre at (0, 0, 1).
fn random_swarm(seed: u64, f: Formation) -> SwarmSim {
    let mut sim = SwarmSim::new(FormationConfig::default(), seed);
    let pos = sim.random_positions(12, 3.0, Z, 0.6);
    for (i, p) in pos.into_iter().enumerate() {
        let role = if i == 0 {
            Role::Leader { path: None }
        } else {
            Role::Follower
        };
        sim.add(p, f, role);
    }
    sim
}

fn converge(sim: &mut SwarmSim, f: Formation, timeout_s: f64) -> Option<f64> {
    sim.run_until(timeout_s, |s| converged(&f, &s.positions()))
}

#[test]
fn twelve_random_robots_form_a_circle_within_15_s() {
    for seed in [1u64, 2, 3] {
        let f = circle(2.0);
        let mut sim = random_swarm(seed, f);
        let t = converge(&mut sim, f, 15.0);
        let fit = shape_fit(&f, &sim.positions());
        eprintln!(
            "seed {seed}: converged in {t:?} s, fit {fit:?}, min distance {:.3} m, filter active {} robot-steps",
            sim.min_distance, sim.filter_active
        );
        let t = t.expect("converged within 15 s");
        assert!(t <= 15.0);
        // and it stays converged
        sim.run_for(2.0);
        let fit = shape_fit(&f, &sim.positions());
        assert!(fit.bijective && fit.max_slot_error_m < 0.02, "{fit:?}");
        assert!(fit.max_spacing_dev < 0.02, "{fit:?}");
        assert!(
            sim.min_distance >= two_r(&sim.config),
            "{}",
            sim.min_distance
        );
        // every robot agrees on the group size
        for r in &sim.robots {
            assert_eq!(r.behaviour.layout_n(), 12);
        }
    }
}

#[test]
fn shape_sequence_hexagon_ellipse_line_square_each_within_10_s() {
    let center = Vector3::new(0.0, 0.0, Z);
    let shapes = [
        Formation::new(Shape::Hexagon, center, 2.0, 0.0),
        Formation::new(Shape::Ellipse { aspect: 0.6 }, center, 2.5, 0.0),
        Formation::new(Shape::Line, center, 3.0, 0.0),
        Formation::new(Shape::Square, center, 1.8, 0.0),
    ];
    let mut sim = random_swarm(7, shapes[0]);
    let t0 = converge(&mut sim, shapes[0], 15.0);
    eprintln!("hexagon from random: {t0:?} s");
    assert!(t0.is_some());
    for f in &shapes[1..] {
        sim.set_formation(*f);
        let t = converge(&mut sim, *f, 10.0);
        eprintln!(
            "{:?}: {t:?} s, min distance so far {:.3} m, filter active {}",
            f.shape, sim.min_distance, sim.filter_active
        );
        assert!(t.is_some_and(|t| t <= 10.0), "{:?} not converged", f.shape);
    }
    assert!(
        sim.min_distance >= two_r(&sim.config),
        "{}",
        sim.min_distance
    );
}

#[test]
fn churn_remove_three_then_add_two_respace_within_8_s() {
    let f = circle(2.0);
    let mut sim = random_swarm(11, f);
    assert!(converge(&mut sim, f, 15.0).is_some());
    sim.run_for(1.0);
    for i in [3, 7, 10] {
        sim.kill(i);
    }
    let t_rm = converge(&mut sim, f, 8.0);
    eprintln!(
        "9 left re-spaced in {t_rm:?} s; min distance {:.3}",
        sim.min_distance
    );
    assert!(t_rm.is_some_and(|t| t <= 8.0));
    assert!(sim
        .robots
        .iter()
        .filter(|r| r.alive)
        .all(|r| r.behaviour.layout_n() == 9));
    sim.run_for(1.0);
    for p in [Vector3::new(3.3, 0.4, Z), Vector3::new(-0.3, -3.3, Z)] {
        sim.add(p, f, Role::Follower);
    }
    let t_add = converge(&mut sim, f, 8.0);
    eprintln!(
        "2 added, absorbed in {t_add:?} s; min distance {:.3}",
        sim.min_distance
    );
    assert!(t_add.is_some_and(|t| t <= 8.0));
    assert!(sim
        .robots
        .iter()
        .filter(|r| r.alive)
        .all(|r| r.behaviour.layout_n() == 11));
    assert!(sim.min_distance >= two_r(&sim.config));
}

#[test]
fn moving_leader_10_m_at_1_mps_shape_error_rms_below_10_cm() {
    let f = circle(2.0);
    let mut sim = random_swarm(5, f);
    assert!(converge(&mut sim, f, 15.0).is_some());
    sim.run_for(1.0);
    // 10 m along x: 2 s smooth ramps to and from 1 m/s, 8 s of cruise
    let path = crate::mission::cruise_path(
        sim.t,
        f.center_m,
        f.center_m + Vector3::new(10.0, 0.0, 0.0),
        1.0,
    )
    .expect("path");
    assert!((path.eval(path.t_end()).p.x - 10.0).abs() < 1e-9);
    assert!((path.eval(sim.t + 6.0).v.x - 1.0).abs() < 1e-12);
    sim.robots[0].behaviour.set_role(Role::Leader {
        path: Some(path.clone()),
    });
    let (mut sum2, mut count, mut worst) = (0.0, 0usize, 0.0f64);
    while sim.t < path.t_end() {
        sim.step();
        let mut moved = f;
        moved.center_m = path.eval(sim.t).p;
        let slots = moved.slots(12);
        let mut step_max: f64 = 0.0;
        for p in sim.positions() {
            let e = slots
                .iter()
                .map(|s| (p - s).norm())
                .fold(f64::INFINITY, f64::min);
            sum2 += e * e;
            count += 1;
            worst = worst.max(e);
            step_max = step_max.max(e);
        }
        if count % (12 * 25) == 0 {
            let c_err = sim
                .robots
                .iter()
                .filter_map(|r| r.status.map(|s| (s.center - moved.center_m).norm()))
                .fold(0.0f64, f64::max);
            let holding = sim
                .robots
                .iter()
                .filter(|r| r.status.is_some_and(|s| s.target.is_none()))
                .count();
            eprintln!(
                "  t={:.2} v={:.2} max error {step_max:.3} m, worst centre estimate error {c_err:.3} m, {holding} holding",
                sim.t,
                path.eval(sim.t).v.x
            );
        }
    }
    let rms = (sum2 / count as f64).sqrt();
    eprintln!(
        "moving formation: shape error RMS {rms:.4} m, worst {worst:.4} m, min distance {:.3}",
        sim.min_distance
    );
    assert!(rms <= 0.10, "{rms}");
    let mut end = f;
    end.center_m = path.eval(path.t_end()).p;
    assert!(converge(&mut sim, end, 5.0).is_some());
    assert!(sim.min_distance >= two_r(&sim.config));
}

#[test]
fn leaderless_formation_holds_its_shape_around_the_initial_centroid() {
    let f = circle(2.0);
    let mut sim = SwarmSim::new(FormationConfig::default(), 21);
    let pos = sim.random_positions(12, 3.0, Z, 0.6);
    let centroid0 = pos.iter().sum::<Vector3<f64>>() / 12.0;
    for p in pos {
        sim.add(p, f, Role::Follower);
    }
    let t = sim.run_until(15.0, |s| {
        let p = s.positions();
        let mut g = f;
        g.center_m = p.iter().sum::<Vector3<f64>>() / p.len() as f64;
        converged(&g, &p)
    });
    let p = sim.positions();
    let c = p.iter().sum::<Vector3<f64>>() / 12.0;
    eprintln!("leaderless: shape in {t:?} s, centre {c:?} vs initial centroid {centroid0:?}");
    assert!(t.is_some());
    // no absolute reference: the centre ends near the initial centroid, not at f.center_m
    assert!((c - centroid0).norm() < 1.0, "{c:?}");
}

#[test]
fn a_3d_shell_is_reached() {
    let f = Formation::new(Shape::Sphere, Vector3::new(0.0, 0.0, 3.0), 1.5, 0.0);
    let mut sim = random_swarm(4, f);
    let t = sim.run_until(20.0, |s| {
        let fit = shape_fit(&f, &s.positions());
        fit.bijective && fit.max_slot_error_m <= 0.05
    });
    eprintln!("sphere: {t:?} s, min distance {:.3}", sim.min_distance);
    assert!(t.is_some());
    assert!(sim.min_distance >= two_r(&sim.config));
}

#[test]
fn lockstep_runs_are_bit_identical() {
    let run = || {
        let f = circle(2.0);
        let mut sim = random_swarm(9, f);
        sim.run_for(6.0);
        sim.positions()
    };
    assert_eq!(run(), run());
}

/// Desired motions that collide: 8 robots on a circle each flying straight
/// to the antipodal point (through the centre), with the project's safety
/// filter alone (no slot logic), lagged acceleration tracking and
/// one-step-old neighbour states. Without the filter the pairs collide; with
/// it they keep ≥ 2R.
#[test]
fn safety_filter_prevents_collisions_of_crossing_robots() {
    let cfg = FormationConfig::default();
    let run = |filtered: bool| -> f64 {
        let filter = SafetyFilter {
            safe_distance_m: cfg.safe_distance_m(),
            a_max: cfg.a_max_mps2,
            kappa: cfg.cbf_kappa_per_s,
        };
        let n = 8;
        let start: Vec<Vector3<f64>> = circle(2.0).slots(n);
        let goal: Vec<Vector3<f64>> = start
            .iter()
            .map(|s| 2.0 * Vector3::new(0.0, 0.0, Z) - s)
            .collect();
        let (mut p, mut v, mut a) = (
            start.clone(),
            vec![Vector3::zeros(); n],
            vec![Vector3::zeros(); n],
        );
        let (dt, tau): (f64, f64) = (0.02, 0.05);
        let mut dmin = f64::INFINITY;
        for _ in 0..600 {
            let (p_old, v_old) = (p.clone(), v.clone());
            for i in 0..n {
                let to = goal[i] - p[i];
                let v_cmd = if to.norm() > 1e-9 {
                    to * (1.5f64.min(1.5 * to.norm()) / to.norm())
                } else {
                    to
                };
                let u_des = 4.0 * (v_cmd - v[i]);
                let u = if filtered {
                    let rel: Vec<Relative> = (0..n)
                        .filter(|&j| j != i && (p_old[j] - p[i]).norm() <= cfg.sensing_range_m)
                        .map(|j| Relative {
                            dp: p[i] - p_old[j],
                            dv: v[i] - v_old[j],
                        })
                        .collect();
                    filter.filter(u_des, &rel).0
                } else {
                    u_des.map(|x| x.clamp(-cfg.a_max_mps2, cfg.a_max_mps2))
                };
                let da = (1.0 - (-dt / tau).exp()) * (u - a[i]);
                a[i] += da;
                p[i] += v[i] * dt + 0.5 * a[i] * dt * dt;
                v[i] += a[i] * dt;
            }
            for i in 0..n {
                for j in i + 1..n {
                    dmin = dmin.min((p[i] - p[j]).norm());
                }
            }
        }
        dmin
    };
    let (unsafe_d, safe_d) = (run(false), run(true));
    eprintln!(
        "crossing robots: min distance without filter {unsafe_d:.3} m, with filter {safe_d:.3} m"
    );
    assert!(
        unsafe_d < two_r(&cfg),
        "the scenario must actually collide without the filter"
    );
    assert!(safe_d >= two_r(&cfg), "{safe_d}");
}

fn sample_neighbour(p: [f64; 3], v: [f64; 3], slot: Option<u32>, t: f64) -> NeighbourState {
    NeighbourState {
        schema: swarm_proto::SCHEMA_VERSION,
        t,
        p,
        v,
        center_offset: [-p[0], -p[1], 1.0 - p[2]],
        center_velocity: [0.0; 3],
        center_acceleration: [0.0; 3],
        slot,
        slot_error_m: 0.3,
        proposal: None,
        layout_n: 6,
        occupied: slot
            .map(|s| {
                vec![swarm_proto::agent_to_agent::SlotAge {
                    slot: s,
                    age_s: 0.0,
                    best_age_s: 0.0,
                    p,
                    error_m: 0.3,
                }]
            })
            .unwrap_or_default(),
    }
}

#[test]
fn nan_and_stale_neighbours_are_dropped() {
    let mut b = FormationBehaviour::new(FormationConfig::default()).unwrap();
    b.set_formation(circle(2.0)).unwrap();
    let own = OwnState {
        p: Vector3::new(2.0, 0.0, Z),
        v: Vector3::zeros(),
    };
    let good = sample_neighbour([1.5, 0.5, Z], [0.0; 3], Some(1), 1.0);
    let mut nan = good.clone();
    nan.p[0] = f64::NAN;
    let mut stale = good.clone();
    stale.t = 0.0;
    let far = sample_neighbour([20.0, 0.5, Z], [0.0; 3], Some(2), 1.0);
    let out = b.step(1.0, 0.02, &own, &[nan, good, stale, far]);
    assert_eq!(out.status.neighbours_used, 1);
    assert_eq!(out.status.neighbours_dropped, 3);
    assert!(out.reference.a.iter().all(|x| x.is_finite()));
    out.publish.validate().unwrap();
    // a non-finite own state does not poison the output
    let bad = OwnState {
        p: Vector3::new(f64::NAN, 0.0, 0.0),
        v: Vector3::zeros(),
    };
    let out = b.step(1.02, 0.02, &bad, &[]);
    assert!(out
        .reference
        .p
        .iter()
        .chain(out.reference.a.iter())
        .all(|x| x.is_finite()));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]
    /// The behaviour is a function of the *set* of neighbour states: any
    /// permutation of the same messages gives bit-identical references and
    /// messages, over several steps.
    #[test]
    fn permuting_neighbours_changes_nothing(
        nb in proptest::collection::vec(
            (-2.0f64..2.0, -2.0f64..2.0, -0.5f64..0.5, -0.5f64..0.5, proptest::option::of(0u32..8)), 1..8),
        rot in 0usize..8,
        leader in any::<bool>(),
    ) {
        let mk = || {
            let mut b = FormationBehaviour::new(FormationConfig::default()).unwrap();
            b.set_formation(circle(1.5)).unwrap();
            if leader { b.set_role(Role::Leader { path: None }); }
            b
        };
        let (mut b1, mut b2) = (mk(), mk());
        let own = OwnState { p: Vector3::new(0.1, -0.2, Z), v: Vector3::new(0.2, 0.0, 0.0) };
        for step in 0..4 {
            let t = 1.0 + 0.02 * step as f64;
            let msgs: Vec<NeighbourState> = nb.iter()
                .map(|&(x, y, vx, vy, s)| sample_neighbour([x, y, Z], [vx, vy, 0.0], s, t - 0.02))
                .collect();
            let mut perm = msgs.clone();
            perm.rotate_left(rot % msgs.len());
            perm.reverse();
            let o1 = b1.step(t, 0.02, &own, &msgs);
            let o2 = b2.step(t, 0.02, &own, &perm);
            prop_assert_eq!(&o1.reference, &o2.reference);
            prop_assert_eq!(&o1.publish, &o2.publish);
            prop_assert!(o1.reference.a.iter().all(|x| x.is_finite()));
        }
    }
}

/// Traffic at constant density: rings of 16, 32 and 64 robots with the same
/// 1 m spacing. The messages a robot receives per second (within range, and
/// through its 9 cell subscriptions) stay flat, while all-to-all would grow
/// with the swarm, `(n − 1) / dt`.
#[test]
fn traffic_per_robot_is_flat_at_constant_density() {
    let mut rates = Vec::new();
    for n in [16usize, 32, 64] {
        let r = n as f64 * 1.0 / std::f64::consts::TAU;
        let f = circle(r);
        let mut sim = SwarmSim::new(FormationConfig::default(), 3);
        for (i, p) in f.slots(n).into_iter().enumerate() {
            let role = if i == 0 {
                Role::Leader { path: None }
            } else {
                Role::Follower
            };
            sim.add(p, f, role);
        }
        let wall = std::time::Instant::now();
        sim.run_for(4.0);
        let cpu_us = wall.elapsed().as_secs_f64() * 1e6 / sim.robot_steps as f64;
        let per_s = |m: u64| m as f64 / sim.robot_steps as f64 / sim.dt;
        let (local, cells, all) = (
            per_s(sim.delivered),
            per_s(sim.cell_received),
            (n - 1) as f64 / sim.dt,
        );
        eprintln!(
            "n={n}: received {local:.0}/s within range, {cells:.0}/s via cells, all-to-all {all:.0}/s; {cpu_us:.1} µs per robot-step (test build)"
        );
        rates.push((local, cells, all));
    }
    assert!(rates[2].0 <= 1.2 * rates[0].0, "{rates:?}");
    assert!(rates[2].1 <= 1.3 * rates[0].1, "{rates:?}");
    assert!(rates[2].2 >= 4.0 * rates[0].2);
}

#[test]
#[ignore = "diagnostic trace"]
fn trace_random_circle() {
    let seed: u64 = std::env::var("SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let f = circle(2.0);
    let mut sim = random_swarm(seed, f);
    for k in 0..750 {
        sim.step();
        if k % 25 == 0 {
            let fit = shape_fit(&f, &sim.positions());
            eprintln!(
                "t={:.2} err={:.3} bij={}",
                sim.t, fit.max_slot_error_m, fit.bijective
            );
            for r in &sim.robots {
                let b = &r.behaviour;
                eprintln!(
                    "   p=({:6.2},{:6.2}) slot={:?} layout={} n={}",
                    r.p.x,
                    r.p.y,
                    b.slot(),
                    b.layout_n(),
                    b.group_estimate()
                );
            }
        }
    }
}

/// Robustness over 30 more random starts: all converge within 15 s, none
/// closer than 2R.
#[test]
fn thirty_random_starts_all_converge_without_collision() {
    let f = circle(2.0);
    let mut worst: f64 = 0.0;
    let mut failed = Vec::new();
    for seed in 100..130u64 {
        let mut sim = random_swarm(seed, f);
        match converge(&mut sim, f, 15.0) {
            Some(t) => worst = worst.max(t),
            None => failed.push(seed),
        }
        assert!(
            sim.min_distance >= two_r(&sim.config),
            "seed {seed}: {}",
            sim.min_distance
        );
    }
    eprintln!("30 seeds: worst convergence {worst:.2} s, not converged: {failed:?}");
    assert!(failed.is_empty());
}

/// Sweep of the shape sequence and churn over more seeds (run with `--ignored`).
#[test]
#[ignore = "sweep; slow"]
fn sweep_sequence_and_churn_seeds() {
    let center = Vector3::new(0.0, 0.0, Z);
    let shapes = [
        Formation::new(Shape::Hexagon, center, 2.0, 0.0),
        Formation::new(Shape::Ellipse { aspect: 0.6 }, center, 2.5, 0.0),
        Formation::new(Shape::Line, center, 3.0, 0.0),
        Formation::new(Shape::Square, center, 1.8, 0.0),
    ];
    let (mut worst_seq, mut worst_rm, mut worst_add, mut dmin) =
        (0.0f64, 0.0f64, 0.0f64, f64::INFINITY);
    let mut failed = Vec::new();
    for seed in 200..215u64 {
        let mut sim = random_swarm(seed, shapes[0]);
        if converge(&mut sim, shapes[0], 15.0).is_none() {
            failed.push((seed, "hexagon"));
            continue;
        }
        for f in &shapes[1..] {
            sim.set_formation(*f);
            match converge(&mut sim, *f, 10.0) {
                Some(t) => worst_seq = worst_seq.max(t),
                None => failed.push((seed, "sequence")),
            }
        }
        dmin = dmin.min(sim.min_distance);
        let f = circle(2.0);
        let mut sim = random_swarm(seed, f);
        if converge(&mut sim, f, 15.0).is_none() {
            failed.push((seed, "circle"));
            continue;
        }
        sim.run_for(1.0);
        for i in [3, 7, 10] {
            sim.kill(i);
        }
        match converge(&mut sim, f, 8.0) {
            Some(t) => worst_rm = worst_rm.max(t),
            None => failed.push((seed, "remove")),
        }
        sim.run_for(1.0);
        for p in [Vector3::new(3.3, 0.4, Z), Vector3::new(-0.3, -3.3, Z)] {
            sim.add(p, f, Role::Follower);
        }
        match converge(&mut sim, f, 8.0) {
            Some(t) => worst_add = worst_add.max(t),
            None => failed.push((seed, "add")),
        }
        dmin = dmin.min(sim.min_distance);
    }
    eprintln!(
        "15 seeds: worst transition {worst_seq:.2} s, remove {worst_rm:.2} s, add {worst_add:.2} s, min distance {dmin:.3} m, failed {failed:?}"
    );
    assert!(failed.is_empty());
    assert!(dmin >= 0.3);
}

/// With 10 % of the messages lost (per receiver), one-sided swaps and missed
/// announcements happen; the conflict rules repair them and the circle and
/// the churn still converge within the times, without collision.
#[test]
fn ten_percent_message_loss_still_converges() {
    let f = circle(2.0);
    for seed in [31u64, 32, 33] {
        let mut sim = random_swarm(seed, f);
        sim.loss = 0.1;
        let t = converge(&mut sim, f, 15.0);
        sim.run_for(1.0);
        for i in [3, 7, 10] {
            sim.kill(i);
        }
        let t_rm = converge(&mut sim, f, 8.0);
        eprintln!(
            "10 % loss, seed {seed}: circle {t:?} s, 9 re-spaced {t_rm:?} s, min distance {:.3} m",
            sim.min_distance
        );
        assert!(t.is_some() && t_rm.is_some());
        assert!(sim.min_distance >= two_r(&sim.config));
    }
}
