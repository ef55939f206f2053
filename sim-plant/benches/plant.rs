//! Plant benchmarks: one multirotor RK4 step (aero on / off), a 64-vehicle
//! `World::step`, and the sensor models.
//!
//! `cargo bench -p swarm-plant --no-default-features --bench plant`
//! (figures in `docs/bench-plant.md`).

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use nalgebra::Vector3;
use std::time::Instant;
use swarm_core::scenario::{
    BaroConfig, GpsConfig, SensorsConfig, SimConfig, WorldBox, WorldConfig,
};
use swarm_core::so3;
use swarm_core::vehicle::{MultirotorParams, VehicleSpec};
use swarm_plant::multirotor::{ModelOptions, Multirotor, MultirotorState};
use swarm_plant::sensors::{FaultsConfig, SensorSuite};
use swarm_plant::world::World;
use swarm_proto::plant_to_agent::SensorFrame;

fn crazyflie() -> MultirotorParams {
    VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
}

fn moving_state(p: &MultirotorParams) -> MultirotorState {
    let mut s = MultirotorState::hovering(p, Vector3::new(0.0, 0.0, 1.0), 0.2);
    s.v = Vector3::new(0.4, -0.2, 0.1);
    s.w = Vector3::new(0.3, -0.2, 0.1);
    s.q = so3::from_rpy(0.05, -0.03, 0.2);
    s
}

/// CPU time of the calling thread, from `/proc/thread-self/schedstat`
/// (ns on CPU; excludes time the thread waited for a core on this shared
/// machine). `None` where the file does not exist.
fn thread_cpu_ns() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

/// Run `f` for about `seconds` of wall time; returns (wall, CPU) ns per call.
/// The CPU figure excludes time the thread waited for a core (the build
/// machine is shared), at the kernel's accounting granularity — hence the
/// long run.
fn wall_and_cpu<F: FnMut()>(seconds: f64, mut f: F) -> (f64, f64) {
    let (w0, c0) = (Instant::now(), thread_cpu_ns());
    let mut n = 0u64;
    while w0.elapsed().as_secs_f64() < seconds {
        for _ in 0..1000 {
            f();
        }
        n += 1000;
    }
    let wall = w0.elapsed().as_nanos() as f64 / n as f64;
    let cpu = match (c0, thread_cpu_ns()) {
        (Some(a), Some(b)) => b.saturating_sub(a) as f64 / n as f64,
        _ => f64::NAN,
    };
    (wall, cpu)
}

/// Not a criterion measurement: wall and on-CPU time per call over 3 s
/// each, printed to stdout, to tell code cost from CPU contention.
fn cpu_report(_c: &mut Criterion) {
    let params = crazyflie();
    let h = params.hover_rotor_speed();
    let cmd = [h + 5.0, h - 5.0, h + 4.0, h - 4.0];
    for (name, aero) in [("rk4_step_aero_on", true), ("rk4_step_aero_off", false)] {
        let m = Multirotor::new(
            params.clone(),
            ModelOptions {
                aero,
                motor_lag: true,
            },
        );
        let s0 = moving_state(&params);
        let mut s = s0;
        let (wall, cpu) = wall_and_cpu(3.0, || {
            m.step(black_box(&mut s), black_box(&cmd), black_box(1e-3));
            if s.p.norm() > 1e3 {
                s = s0;
            }
        });
        println!("cpu_report {name}: wall {wall:.1} ns, on-CPU {cpu:.1} ns per step");
    }
    let mut w = make_world64(&params);
    let (wall, cpu) = wall_and_cpu(3.0, || {
        black_box(w.step(1e-3));
    });
    println!(
        "cpu_report world_step_64: wall {:.2} us, on-CPU {:.2} us per step ({:.0} ns per vehicle on CPU)",
        wall / 1e3,
        cpu / 1e3,
        cpu / 64.0
    );
}

fn rk4(c: &mut Criterion) {
    let params = crazyflie();
    let h = params.hover_rotor_speed();
    let cmd = [h + 5.0, h - 5.0, h + 4.0, h - 4.0];
    for (name, aero) in [("rk4_step_aero_on", true), ("rk4_step_aero_off", false)] {
        let m = Multirotor::new(
            params.clone(),
            ModelOptions {
                aero,
                motor_lag: true,
            },
        );
        let s0 = moving_state(&params);
        c.bench_function(name, |b| {
            let mut s = s0;
            b.iter(|| {
                m.step(black_box(&mut s), black_box(&cmd), black_box(1e-3));
                // Keep the state bounded over millions of iterations.
                if s.p.norm() > 1e3 {
                    s = s0;
                }
            })
        });
    }
}

fn make_world64(params: &MultirotorParams) -> World {
    let h = params.hover_rotor_speed();
    let boxes = vec![
        WorldBox {
            min_m: [-5.0, -5.0, 0.0],
            max_m: [-4.0, 5.0, 3.0],
        },
        WorldBox {
            min_m: [10.0, -5.0, 0.0],
            max_m: [11.0, 5.0, 3.0],
        },
    ];
    let mut w = World::from_config(&SimConfig::default(), &WorldConfig { boxes });
    for k in 0..64u32 {
        let (i, j) = (k % 8, k / 8);
        let mut s = MultirotorState::hovering(
            params,
            Vector3::new(i as f64 * 0.5, j as f64 * 0.5, 1.0),
            0.0,
        );
        s.v = Vector3::new(0.01 * (k % 3) as f64, -0.01 * (k % 5) as f64, 0.0);
        if w.add(k, params.clone(), s).is_err()
            || w.set_command(k, [h, h * 1.0001, h, h * 0.9999]).is_err()
        {
            panic!("world setup");
        }
    }
    w
}

fn world64(c: &mut Criterion) {
    let params = crazyflie();
    let make = || make_world64(&params);
    c.bench_function("world_step_64", |b| {
        let mut w = make();
        let mut n = 0u32;
        b.iter(|| {
            black_box(w.step(1e-3));
            n += 1;
            if n == 20_000 {
                w = make();
                n = 0;
            }
        })
    });
}

fn sensors(c: &mut Criterion) {
    let params = crazyflie();
    let cfg = SensorsConfig {
        gps: GpsConfig {
            enabled: true,
            ..Default::default()
        },
        baro: BaroConfig {
            enabled: true,
            ..Default::default()
        },
        ..Default::default()
    };
    let s = moving_state(&params);
    let a = Vector3::new(0.1, 0.2, -0.1);
    let faults = FaultsConfig::default();
    let mut frame = SensorFrame::new(0, 0, 0.0, 1e-3);
    c.bench_function("sensors_per_physics_step", |b| {
        let mut suite = match SensorSuite::new(&cfg, &faults, 1, 0, 1e-3) {
            Ok(x) => x,
            Err(e) => panic!("{e}"),
        };
        let mut k = 0u64;
        b.iter(|| {
            k += 1;
            suite.sample(black_box(k), black_box(&s), black_box(&a), &mut frame);
            if frame.imu.len() > 1000 {
                frame.imu.clear();
                frame.mocap.clear();
                frame.gps.clear();
                frame.baro.clear();
            }
        })
    });
    c.bench_function("sensors_all_firing", |b| {
        let mut suite = match SensorSuite::new(&cfg, &faults, 1, 0, 1e-3) {
            Ok(x) => x,
            Err(e) => panic!("{e}"),
        };
        let mut k = 0u64;
        b.iter(|| {
            // Step 0 of every 1000: all four sensors fire.
            k += 1000;
            suite.sample(black_box(k), black_box(&s), black_box(&a), &mut frame);
            if frame.imu.len() > 1000 {
                frame.imu.clear();
                frame.mocap.clear();
                frame.gps.clear();
                frame.baro.clear();
            }
        })
    });
}

criterion_group!(benches, rk4, world64, sensors, cpu_report);
criterion_main!(benches);
