//! Minimum-snap planner benchmarks: a 10-segment 3-D solve without
//! inequality constraints (closed form, and Clarabel on the same QP for
//! reference) and with velocity + thrust constraints (Clarabel); plans of
//! 10, 100 and 200 segments in the shape `swarm plan` builds (times
//! allocated, speed and acceleration limits as constraints), without and
//! with the segment-time refinement (the default time weight, and a heavy
//! one that makes the limits bind), the reference refinement
//! (`planning::baseline`) on the same 10-segment requests, and 200 segments
//! at fixed times with speed, acceleration and thrust bounds that bind.
//!
//! `cargo bench -p swarm-multirotor --bench min_snap`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use std::time::Duration;
use swarm_multirotor::planning::baseline::reference_plan;
use swarm_multirotor::planning::{plan, PlanRequest, SolverChoice, ThrustLimit, Waypoint};

/// `n + 1` waypoints on a helix-like loop (0.6 rad apart, radius 2 m).
fn helix(n: usize) -> Vec<Waypoint> {
    (0..=n)
        .map(|j| {
            let a = j as f64 * 0.6;
            let mut w = Waypoint::new([2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.1 * j as f64]);
            if j == 0 {
                w.yaw_rad = Some(0.0);
            }
            w
        })
        .collect()
}

/// 11 waypoints on the helix, 10 segments of 1 s.
fn ten_segments() -> PlanRequest {
    PlanRequest {
        waypoints: helix(10),
        segment_times_s: Some(vec![1.0; 10]),
        ..Default::default()
    }
}

/// `n` segments with times allocated from 2 m/s and 3 m/s², both enforced
/// as constraints (the request `swarm plan` builds by default).
fn limited(n: usize, refine: bool) -> PlanRequest {
    PlanRequest {
        waypoints: helix(n),
        v_max_m_s: Some(2.0),
        a_max_m_s2: Some(3.0),
        refine_times: refine,
        ..Default::default()
    }
}

/// `n` segments of 1 s with speed, acceleration and thrust bounds that bind
/// (0.9 of the free solution's peak speed, 0.97 of its peak acceleration,
/// the crazyflie's 0.575 N for 30 g).
fn binding(n: usize) -> PlanRequest {
    let free = PlanRequest {
        waypoints: helix(n),
        segment_times_s: Some(vec![1.0; n]),
        ..Default::default()
    };
    let traj = plan(&free).expect("free plan").trajectory;
    let peak = |f: &dyn Fn(&swarm_proto::trajectory::FlatOutputs) -> f64| {
        traj.segments
            .iter()
            .flat_map(|s| (0..=20).map(move |k| s.eval_local(s.duration_s * k as f64 / 20.0)))
            .map(|o| f(&o))
            .fold(0.0f64, f64::max)
    };
    PlanRequest {
        v_max_m_s: Some(0.9 * peak(&|o| o.v.norm())),
        a_max_m_s2: Some(0.97 * peak(&|o| o.a.norm())),
        thrust: Some(ThrustLimit {
            mass_kg: 0.03,
            max_thrust_n: 0.575,
        }),
        ..free
    }
}

fn bench_fixed_times(c: &mut Criterion) {
    let free = ten_segments();
    plan(&free).expect("equality-only plan");
    c.bench_function("min_snap_10seg_equality_closed_form", |b| {
        b.iter(|| plan(black_box(&free)).expect("plan"))
    });

    let mut clarabel = free.clone();
    clarabel.solver = SolverChoice::Clarabel;
    c.bench_function("min_snap_10seg_equality_clarabel", |b| {
        b.iter(|| plan(black_box(&clarabel)).expect("plan"))
    });

    // Velocity (SOC) and crazyflie thrust (SOC) bounds, 12 samples per segment.
    let mut constrained = free.clone();
    let peak = plan(&free)
        .expect("plan")
        .trajectory
        .segments
        .iter()
        .flat_map(|s| (0..=20).map(move |k| s.eval_local(s.duration_s * k as f64 / 20.0).v.norm()))
        .fold(0.0f64, f64::max);
    constrained.v_max_m_s = Some(0.9 * peak);
    constrained.thrust = Some(ThrustLimit {
        mass_kg: 0.03,
        max_thrust_n: 0.575,
    });
    let res = plan(&constrained).expect("constrained plan");
    eprintln!(
        "constrained: v_max = {:.3} m/s, {} variables, {} equality rows, {} cone rows, {} IPM iterations",
        0.9 * peak,
        res.stats.variables,
        res.stats.equality_rows,
        res.stats.cone_rows,
        res.stats.iterations
    );
    eprintln!(
        "clarabel solve() time: {:.3} ms",
        res.stats.clarabel_solve_time_s * 1e3
    );
    let r2 = plan(&clarabel).expect("plan");
    eprintln!(
        "equality-only clarabel: {} iterations, solve() {:.3} ms",
        r2.stats.iterations,
        r2.stats.clarabel_solve_time_s * 1e3
    );
    c.bench_function("min_snap_10seg_velocity_thrust_clarabel", |b| {
        b.iter(|| plan(black_box(&constrained)).expect("plan"))
    });
}

fn bench_scaling(c: &mut Criterion) {
    for n in [10, 100, 200] {
        let req = limited(n, false);
        let res = plan(&req).expect("plan");
        eprintln!(
            "{n} segments: {} QPs, {} IPM iterations, clarabel solve() {:.3} ms",
            res.stats.qp_solves,
            res.stats.iterations,
            res.stats.clarabel_solve_time_s * 1e3
        );
        c.bench_function(&format!("min_snap_{n}seg_limits"), |b| {
            b.iter(|| plan(black_box(&req)).expect("plan"))
        });
    }
    // The limits binding: 200 segments of 1 s on the helix with the speed
    // (0.9 of the free peak), the acceleration (0.97 of it) and the
    // crazyflie thrust bound, all as constraints.
    let bound = binding(200);
    let res = plan(&bound).expect("binding plan");
    eprintln!(
        "200 segments, limits binding: {} solves, {} IPM iterations, {} cone rows in the last QP, clarabel solve() {:.3} ms",
        res.stats.qp_solves,
        res.stats.iterations,
        res.stats.cone_rows,
        res.stats.clarabel_solve_time_s * 1e3
    );
    c.bench_function("min_snap_200seg_binding_limits", |b| {
        b.iter(|| plan(black_box(&bound)).expect("plan"))
    });
    let mut closed = limited(200, false);
    closed.segment_times_s = Some(vec![1.0; 200]);
    closed.v_max_m_s = None;
    closed.a_max_m_s2 = None;
    c.bench_function("min_snap_200seg_equality_closed_form", |b| {
        b.iter(|| plan(black_box(&closed)).expect("plan"))
    });
}

fn bench_refine(c: &mut Criterion) {
    for n in [10, 100] {
        let req = limited(n, true);
        let rep = plan(&req).expect("plan").refinement.expect("refined");
        eprintln!(
            "refine {n} segments: F {:.6} -> {:.6}, {} iterations, {} evaluations",
            rep.initial_objective, rep.final_objective, rep.iterations, rep.evaluations
        );
        c.bench_function(&format!("refine_{n}seg_minco"), |b| {
            b.iter(|| plan(black_box(&req)).expect("plan"))
        });
    }
    // a heavy time weight: the limits bind at the refined times
    for n in [10, 100] {
        let mut req = limited(n, true);
        req.refine.k_t = 200.0;
        let res = plan(&req).expect("plan");
        let rep = res.refinement.expect("refined");
        eprintln!(
            "refine {n} segments, k_T = 200: F {:.6} -> {:.6}, {} iterations, {} evaluations, {} QPs",
            rep.initial_objective, rep.final_objective, rep.iterations, rep.evaluations, res.stats.qp_solves
        );
        c.bench_function(&format!("refine_{n}seg_minco_kt200"), |b| {
            b.iter(|| plan(black_box(&req)).expect("plan"))
        });
    }
}

fn bench_reference(c: &mut Criterion) {
    for k_t in [1.0, 200.0] {
        let mut req = limited(10, true);
        req.refine.k_t = k_t;
        let rep = reference_plan(&req)
            .expect("plan")
            .refinement
            .expect("refined");
        eprintln!(
            "reference refine 10 segments, k_T = {k_t}: F {:.6} -> {:.6}, {} iterations, {} evaluations",
            rep.initial_objective, rep.final_objective, rep.iterations, rep.evaluations
        );
        let name = if k_t == 1.0 {
            "refine_10seg_reference".to_string()
        } else {
            format!("refine_10seg_reference_kt{k_t}")
        };
        c.bench_function(&name, |b| {
            b.iter(|| reference_plan(black_box(&req)).expect("plan"))
        });
    }
}

criterion_group!(fixed, bench_fixed_times);
criterion_group!(scaling, bench_scaling);
criterion_group!(refine, bench_refine);
criterion_group! {
    name = reference;
    config = Criterion::default().sample_size(10).measurement_time(Duration::from_secs(1));
    targets = bench_reference
}
criterion_main!(fixed, scaling, refine, reference);
