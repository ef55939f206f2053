//! Micro-benchmarks of the multi-sensor UKF (`swarm_multirotor::estimation::ukf`).
//!
//! `cargo bench -p swarm-multirotor --bench ukf`
//!
//! * `predict`: one unscented IMU propagation (16-D error state, 32 sigma points).
//! * `update_mocap` / `update_gps` / `update_baro`: one unscented update each.
//! * `push_imu+mocap`: the time-stamped front end for one 200 Hz IMU tick
//!   followed by a mocap sample at the same stamp (node buffer, no replay).
//! * `late_mocap_40ms`: a mocap sample 40 ms late (re-propagates 8 intervals).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{UnitQuaternion, Vector3};
use swarm_multirotor::estimation::ukf::{Cov, ImuInput, NominalState, Ukf, UkfConfig, UkfCore, N};
use swarm_proto::plant_to_agent::{ImuSample, MocapSample};

fn settled_core() -> UkfCore {
    let cfg = UkfConfig::default();
    let x = NominalState {
        p: Vector3::new(1.0, 0.5, 1.0),
        v: Vector3::new(0.3, -0.2, 0.0),
        q: UnitQuaternion::from_euler_angles(0.05, -0.03, 0.7),
        ..NominalState::identity()
    };
    let mut p = Cov::zeros();
    for i in 0..N {
        p[(i, i)] = 1e-5 * (1.0 + i as f64);
    }
    p[(0, 3)] = 2e-6;
    p[(3, 0)] = 2e-6;
    UkfCore::new(&cfg, x, p).expect("core")
}

fn imu() -> ImuInput {
    ImuInput {
        accel: Vector3::new(0.1, -0.2, 9.9),
        gyro: Vector3::new(0.02, 0.01, 0.3),
    }
}

fn bench(c: &mut Criterion) {
    let u = imu();
    c.bench_function("predict", |b| {
        let mut core = settled_core();
        b.iter(|| {
            let mut k = core.clone();
            k.predict(black_box(&u), black_box(0.005)).expect("predict");
            core = k;
        })
    });
    let base = settled_core();
    let pm = base.state().p + Vector3::new(1e-3, -1e-3, 5e-4);
    let qm = base.state().q * UnitQuaternion::from_scaled_axis(Vector3::new(1e-3, 0.0, -1e-3));
    c.bench_function("update_mocap", |b| {
        b.iter(|| {
            let mut k = base.clone();
            black_box(
                k.update_mocap(0.0, black_box(&pm), black_box(&qm), f64::INFINITY)
                    .expect("update"),
            );
        })
    });
    let vm = base.state().v + Vector3::new(0.05, 0.0, -0.05);
    c.bench_function("update_gps", |b| {
        b.iter(|| {
            let mut k = base.clone();
            black_box(
                k.update_gps(0.0, black_box(&pm), black_box(&vm), f64::INFINITY)
                    .expect("update"),
            );
        })
    });
    c.bench_function("update_baro", |b| {
        b.iter(|| {
            let mut k = base.clone();
            black_box(
                k.update_baro(0.0, black_box(1.0), f64::INFINITY)
                    .expect("update"),
            );
        })
    });
    c.bench_function("clone_core (subtract from the above)", |b| {
        b.iter(|| black_box(base.clone()))
    });

    // Front end: a filter running at 200 Hz IMU with mocap at 100 Hz.
    let imu_at = |t: f64| ImuSample {
        t,
        accel: [0.0, 0.0, 9.81],
        gyro: [0.0, 0.0, 0.1],
    };
    let mocap_at = |t: f64| MocapSample {
        t,
        p: [0.0, 0.0, 1.0],
        q_wxyz: [(0.05 * t).cos(), 0.0, 0.0, (0.05 * t).sin()],
    };
    let mut ukf = Ukf::new(UkfConfig::default()).expect("ukf");
    ukf.push_imu(&imu_at(0.0)).expect("imu");
    ukf.push_mocap(&mocap_at(0.0)).expect("init");
    let mut k = 0u64;
    for _ in 0..400 {
        k += 1;
        let t = k as f64 * 0.005;
        ukf.push_imu(&imu_at(t)).expect("imu");
        if k & 1 == 0 {
            ukf.push_mocap(&mocap_at(t)).expect("mocap");
        }
    }
    c.bench_function("push_imu+mocap", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 0.005;
            ukf.push_imu(&imu_at(t)).expect("imu");
            black_box(ukf.push_mocap(&mocap_at(t)).expect("mocap"));
        })
    });
    c.bench_function("late_mocap_40ms (imu + replay of 8 intervals)", |b| {
        b.iter(|| {
            k += 1;
            let t = k as f64 * 0.005;
            ukf.push_imu(&imu_at(t)).expect("imu");
            black_box(ukf.push_mocap(&mocap_at(t - 0.04)).expect("mocap"));
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
