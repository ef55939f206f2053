//! Controller cost per call: SE(3) control law + prioritised allocation +
//! motor-lag compensation (what the node runs at 200 Hz), and the pieces.
//! `cargo bench -p swarm-multirotor --bench control`

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use swarm_core::vehicle::{MultirotorParams, VehicleSpec};
use swarm_multirotor::control::{flat_to_state, Allocator, Se3Controller, Se3Gains, VehicleState};
use swarm_proto::trajectory::FlatOutputs;

fn crazyflie() -> MultirotorParams {
    VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
}

fn reference() -> FlatOutputs {
    FlatOutputs {
        p: Vector3::new(1.0, 0.0, 1.0),
        v: Vector3::new(0.0, 1.57, 0.0),
        a: Vector3::new(-2.47, 0.0, 0.0),
        j: Vector3::new(0.0, -3.87, 0.0),
        s: Vector3::new(6.09, 0.0, 0.0),
        yaw: 0.1,
        yaw_rate: 0.2,
        yaw_acc: 0.0,
    }
}

fn bench(c: &mut Criterion) {
    let p = crazyflie();
    let r = reference();
    let state = VehicleState {
        p: Vector3::new(1.01, -0.02, 0.98),
        v: Vector3::new(0.05, 1.5, 0.01),
        q: swarm_core::so3::from_rpy(0.05, 0.2, 0.12),
        w: Vector3::new(0.3, -0.2, 0.1),
    };
    let mut ctl = Se3Controller::new(&p, Se3Gains::default()).expect("default gains");
    c.bench_function("se3_update (control + allocation + motor lag)", |b| {
        b.iter(|| ctl.update(black_box(&state), black_box(&r), black_box(0.005)))
    });
    let al = Allocator::new(&p).expect("quadrotor");
    let m = Vector3::new(1e-4, -2e-4, 1e-5);
    c.bench_function("allocation", |b| {
        b.iter(|| al.allocate(black_box(0.3), black_box(&m)))
    });
    let j = p.inertia();
    c.bench_function("flatness flat_to_state", |b| {
        b.iter(|| flat_to_state(black_box(&r), black_box(p.mass_kg), black_box(&j)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
