//! Minimum-snap planner benchmarks: a 10-segment 3-D solve without
//! inequality constraints (closed form, and Clarabel on the same QP for
//! reference) and with velocity + thrust constraints (Clarabel).
//!
//! `cargo bench -p swarm-multirotor --bench min_snap`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use swarm_multirotor::planning::{plan, PlanRequest, SolverChoice, ThrustLimit, Waypoint};

/// 11 waypoints on a helix-like loop, 10 segments of 1 s.
fn ten_segments() -> PlanRequest {
    let waypoints = (0..=10)
        .map(|j| {
            let a = j as f64 * 0.6;
            let mut w = Waypoint::new([2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.1 * j as f64]);
            if j == 0 {
                w.yaw_rad = Some(0.0);
            }
            w
        })
        .collect();
    PlanRequest {
        waypoints,
        segment_times_s: Some(vec![1.0; 10]),
        ..Default::default()
    }
}

fn bench(c: &mut Criterion) {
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

criterion_group!(benches, bench);
criterion_main!(benches);
