//! The hostile-input flood: a client of a run's router that floods every key an
//! agent, the plant and the coordinator subscribe to, and every queryable, with
//! malformed, truncated, wrong-schema and decodable-but-absurd payloads (NaN,
//! ±1e300, negative and 1e-300 durations, million-point trajectories). Used by
//! the end-to-end test `tests/tests/hostile.rs` (behaviour: nothing changes,
//! every refusal counted) and by the benchmark `benches/flood.rs` (the rate
//! the sender reaches beside the running swarm, a machine figure).

use crate::{scenario_variant, swarm_run_on, swarm_up, Net, Run};
use anyhow::{Context, Result};
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_proto::agent_state::AgentState;
use swarm_proto::agent_to_agent::{NeighbourState, SlotAge};
use swarm_proto::agent_to_plant::{ActuatorCommand, Actuators, AgentToPlant, Join, Telemetry};
use swarm_proto::coordinator::CaptRequest;
use swarm_proto::keys::{CellIndex, Keys};
use swarm_proto::operator::{AgentCommand, CommandKind, CommandWaypoint, FormationShape, Incident};
use swarm_proto::plant::Clock;
use swarm_proto::plant_to_agent::{ImuSample, SensorFrame};
use swarm_proto::trajectory::{Segment, Trajectory};
use swarm_proto::{encode, SCHEMA_VERSION};
use zenoh::bytes::ZBytes;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

pub const AGENTS: u32 = 12;
/// Wall time of the flood, s.
pub const FLOOD_S: f64 = 20.0;
/// Target rate of the flood, messages/s (the acceptance bound is 10,000).
pub const TARGET_RATE: f64 = 12_000.0;
/// Sender threads of the flood.
pub const FLOOD_THREADS: usize = 4;
/// The flood starts once the formation was commanded (at 3 s), sim s.
pub const FLOOD_FROM_SIM_S: f64 = 3.5;
/// Simulation time of the shortened scenario, s (circle at 3 s, hexagon at 18 s).
pub const DURATION: &str = "duration_s = 26.0";
/// The flood stops here, sim s (before the processes exit, so that every
/// message sent has a receiver).
pub const FLOOD_UNTIL_SIM_S: f64 = 25.5;

#[derive(Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Debug)]
pub enum Receiver {
    Plant,
    Coordinator,
    Agent(u32),
    AllAgents,
    /// Agents whose neighbour cells include the key (not known here).
    SomeAgents,
    /// All agents and the coordinator.
    AgentsAndCoordinator,
}

struct Msg {
    key: String,
    query: bool,
    bytes: ZBytes,
    to: Receiver,
}

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 11
    }
    fn bytes(&mut self, n: usize) -> Vec<u8> {
        (0..n).map(|_| self.next() as u8).collect()
    }
}

fn enc<T: serde::Serialize>(x: &T) -> Vec<u8> {
    encode(x).expect("encoding a flood message")
}

fn truncated(b: &[u8]) -> Vec<u8> {
    b[..b.len() / 2].to_vec()
}

fn command(at_t: Option<f64>, c: CommandKind) -> Vec<u8> {
    enc(&AgentCommand {
        schema: SCHEMA_VERSION,
        at_t,
        command: c,
    })
}

fn go_to(p: [f64; 3], duration_s: f64) -> CommandKind {
    CommandKind::GoTo {
        p,
        yaw: 0.0,
        duration_s,
    }
}

fn waypoints(n: usize) -> CommandKind {
    CommandKind::FlyWaypoints {
        waypoints: (0..n)
            .map(|i| CommandWaypoint {
                p_m: [(i % 7) as f64 * 0.1, 0.0, 1.0],
                yaw_rad: None,
            })
            .collect(),
        v_max_m_s: 1.0,
        a_max_m_s2: 1.0,
        max_thrust_fraction: None,
        refine_times: false,
    }
}

/// Decodable commands every one of which breaks a limit.
fn absurd_commands() -> Vec<Vec<u8>> {
    let nan = f64::NAN;
    let circle = |period_s: f64, laps: f64| CommandKind::Circle {
        center: [0.0, 0.0, 1.0],
        radius_m: 1.0,
        period_s,
        laps,
        ramp_s: 1.0,
    };
    vec![
        // the one that crashed a formation
        command(None, go_to([1e300, -1e300, 1e300], 1e-300)),
        command(None, go_to([1.0, 0.0, 1.0], -1.0)),
        command(None, go_to([1.0, 0.0, 1.0], 1e12)),
        command(None, go_to([nan, 0.0, 1.0], 2.0)),
        command(None, go_to([100.0, 0.0, 1.0], 100.0)),
        command(None, go_to([2.5, 0.0, 1.0], 0.06)),
        command(
            None,
            CommandKind::Takeoff {
                height_m: nan,
                duration_s: 2.0,
            },
        ),
        command(None, CommandKind::Land { duration_s: -1.0 }),
        command(None, circle(6.0, 1e9)),
        command(None, circle(1e-300, 1.0)),
        command(Some(nan), CommandKind::Hover),
        command(Some(-5.0), CommandKind::Hover),
        command(Some(1e300), CommandKind::Hover),
        command(
            None,
            CommandKind::Formation {
                shape: FormationShape::Circle,
                scale_m: 1e300,
                center_m: [0.0, 0.0, 1.0],
                yaw_rad: 0.0,
                aspect: 0.5,
                corner: 0.0,
                leaders: vec![],
                path_to_m: None,
                speed_m_s: 1.0,
            },
        ),
        enc(&AgentCommand {
            schema: 99,
            at_t: None,
            command: CommandKind::Hover,
        }),
    ]
}

fn frame(id: u32, tick: u64, t: f64) -> SensorFrame {
    let mut f = SensorFrame::new(id, tick, t, 0.005);
    f.imu.push(ImuSample {
        t,
        accel: [0.0, 0.0, 9.81],
        gyro: [0.0; 3],
    });
    f
}

fn absurd_frames(id: u32) -> Vec<Vec<u8>> {
    let with = |f: &dyn Fn(&mut SensorFrame)| {
        let mut x = frame(id, 3, 0.015);
        f(&mut x);
        enc(&x)
    };
    vec![
        enc(&frame(id, 0, 0.0)),                   // stale
        enc(&frame(id, u64::MAX / 2, 1.0e6)),      // future
        with(&|f| f.t = f64::NAN),                 // non-finite
        with(&|f| f.dt = 1e-300),                  // out of range
        with(&|f| f.imu[0].accel[1] = 1e300),      // out of range
        with(&|f| f.id = id + 100),                // wrong id
        with(&|f| f.schema = 99),                  // schema
        with(&|f| f.imu = vec![f.imu[0]; 20_000]), // too large (samples)
    ]
}

fn telemetry() -> Telemetry {
    Telemetry {
        p_est: [0.0, 0.0, 1.0],
        p_var: [0.0; 3],
        p_ref: None,
        mode: "hover".into(),
        commands_dropped: 0,
        plans_missed: 0,
    }
}

fn absurd_actuators(id: u32) -> Vec<Vec<u8>> {
    let act = |id: u32, speeds: [f64; 4], tel: Telemetry| {
        enc(&AgentToPlant::Actuators(Actuators {
            schema: SCHEMA_VERSION,
            id,
            tick: 0,
            command: ActuatorCommand::Rotors {
                speeds_rad_s: speeds,
            },
            telemetry: tel,
            last_tick_compute_us: None,
        }))
    };
    let mut bad_tel = telemetry();
    bad_tel.p_est[0] = f64::NAN;
    vec![
        act(id, [f64::NAN; 4], telemetry()),
        act(id, [1e300; 4], telemetry()),
        act(id, [-1e300; 4], telemetry()),
        act(id, [-5.0, 0.0, 0.0, 0.0], telemetry()),
        act(id, [1000.0; 4], bad_tel),
        act(id + 1, [1000.0; 4], telemetry()), // another agent's id on this key
        enc(&AgentToPlant::Actuators(Actuators {
            schema: 99,
            id,
            tick: 0,
            command: ActuatorCommand::Rotors {
                speeds_rad_s: [1000.0; 4],
            },
            telemetry: telemetry(),
            last_tick_compute_us: None,
        })),
    ]
}

fn neighbour() -> NeighbourState {
    NeighbourState {
        schema: SCHEMA_VERSION,
        t: 4.0,
        p: [0.5, 0.5, 1.0],
        v: [0.0; 3],
        center_offset: [0.0; 3],
        center_velocity: [0.0; 3],
        center_acceleration: [0.0; 3],
        slot: Some(1),
        slot_error_m: 0.1,
        proposal: None,
        layout_n: 12,
        occupied: vec![],
    }
}

fn absurd_neighbours() -> Vec<Vec<u8>> {
    let with = |f: &dyn Fn(&mut NeighbourState)| {
        let mut m = neighbour();
        f(&mut m);
        enc(&m)
    };
    vec![
        with(&|m| m.p[0] = f64::NAN),
        with(&|m| m.p = [1e300, -1e300, 1e300]),
        with(&|m| m.t = 1.0e6),
        with(&|m| m.t = -1.0),
        with(&|m| m.v = [1e3, 0.0, 0.0]),
        with(&|m| m.schema = 99),
        with(&|m| {
            m.occupied = vec![
                SlotAge {
                    slot: 0,
                    age_s: 0.0,
                    best_age_s: 0.0,
                    p: [0.0; 3],
                    error_m: 0.0
                };
                5000
            ]
        }),
    ]
}

fn incident() -> Incident {
    Incident {
        schema: SCHEMA_VERSION,
        p_m: [2.0, -1.2, 0.0],
        building_min_m: [1.0, -1.0, 0.0],
        building_max_m: [3.0, 1.0, 1.2],
        standoff_m: 0.8,
        altitude_m: 1.6,
        radius_m: 0.15,
    }
}

fn absurd_incidents() -> Vec<Vec<u8>> {
    let with = |f: &dyn Fn(&mut Incident)| {
        let mut i = incident();
        f(&mut i);
        enc(&i)
    };
    vec![
        with(&|i| i.p_m = [1e300, -1e300, 1e300]),
        with(&|i| i.standoff_m = f64::NAN),
        with(&|i| i.radius_m = -1.0),
        with(&|i| i.schema = 99),
    ]
}

fn state(id: u32) -> AgentState {
    AgentState {
        schema: SCHEMA_VERSION,
        t: 0.0,
        id,
        p: [0.0, 0.0, 1.0],
        v: [0.0; 3],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        w: [0.0; 3],
        mode: "hover".into(),
        p_var: [0.0; 3],
        kind: "multirotor".into(),
    }
}

fn absurd_states(id: u32) -> Vec<Vec<u8>> {
    let with = |f: &dyn Fn(&mut AgentState)| {
        let mut s = state(id);
        f(&mut s);
        enc(&s)
    };
    vec![
        with(&|s| s.p[0] = f64::NAN),
        with(&|s| s.p = [1e300, 0.0, 0.0]),
        with(&|s| s.id = id + 1),
        with(&|s| s.q_wxyz = [0.0; 4]),
        with(&|_| {}), // t = 0: older than what the coordinator has
        with(&|s| s.schema = 99),
    ]
}

fn capt(starts: Vec<Vec<f64>>, goals: Vec<Vec<f64>>, radius: f64) -> Vec<u8> {
    enc(&CaptRequest {
        starts,
        goals,
        radius,
        v_max: None,
    })
}

/// Every message of the flood but the huge ones, each refused by its receivers.
fn small_messages(k: &Keys, rng: &mut Rng) -> Vec<Msg> {
    let mut out = Vec::new();
    let mut push = |key: String, query: bool, b: Vec<u8>, to: Receiver| {
        out.push(Msg {
            key,
            query,
            bytes: ZBytes::from(b),
            to,
        })
    };
    let junk = |push: &mut dyn FnMut(Vec<u8>), valid: &[u8], rng: &mut Rng| {
        push(truncated(valid));
        let n = 1 + (rng.next() % 200) as usize;
        push(rng.bytes(n));
    };
    for id in 0..AGENTS {
        for b in absurd_commands() {
            push(k.agent_command(id), false, b, Receiver::Agent(id));
        }
        let valid = command(None, CommandKind::Hover);
        junk(
            &mut |b| push(k.agent_command(id), false, b, Receiver::Agent(id)),
            &valid,
            rng,
        );
        for b in absurd_frames(id) {
            push(k.agent_sensors(id), false, b, Receiver::Agent(id));
        }
        junk(
            &mut |b| push(k.agent_sensors(id), false, b, Receiver::Agent(id)),
            &enc(&frame(id, 0, 0.0)),
            rng,
        );
        for b in absurd_actuators(id) {
            push(k.agent_actuators(id), false, b, Receiver::Plant);
        }
        junk(
            &mut |b| push(k.agent_actuators(id), false, b, Receiver::Plant),
            &absurd_actuators(id)[0],
            rng,
        );
        for b in absurd_states(id) {
            push(k.agent_state(id), false, b, Receiver::Coordinator);
        }
        junk(
            &mut |b| push(k.agent_state(id), false, b, Receiver::Coordinator),
            &enc(&state(id)),
            rng,
        );
    }
    // a join from a robot the scenario does not have, an oversized actuator message
    let join = enc(&AgentToPlant::Join(Join {
        schema: SCHEMA_VERSION,
        id: 999,
        vehicle: "crazyflie".into(),
    }));
    push(k.agent_actuators(999), false, join, Receiver::Plant);
    push(
        k.agent_actuators(5),
        false,
        rng.bytes(100_000),
        Receiver::Plant,
    );
    for b in absurd_commands().into_iter().take(6) {
        push(k.broadcast_command(), false, b, Receiver::AllAgents);
    }
    for i in -2..=1 {
        for j in -2..=1 {
            let key = k.cell_state(CellIndex { i, j, k: 0 });
            for b in absurd_neighbours() {
                push(key.clone(), false, b, Receiver::SomeAgents);
            }
            junk(
                &mut |b| push(key.clone(), false, b, Receiver::SomeAgents),
                &enc(&neighbour()),
                rng,
            );
        }
    }
    for b in absurd_incidents() {
        push(k.incident(), false, b, Receiver::AgentsAndCoordinator);
    }
    junk(
        &mut |b| push(k.incident(), false, b, Receiver::AgentsAndCoordinator),
        &enc(&incident()),
        rng,
    );
    // queries
    let nan = f64::NAN;
    for b in [
        capt(vec![vec![nan, 0.0, 0.0]], vec![vec![1.0; 3]], 0.1),
        capt(vec![vec![1e300, 0.0, 0.0]], vec![vec![1.0; 3]], 0.1),
        capt(vec![vec![0.0; 3]], vec![vec![1.0; 3]], -1.0),
        capt(vec![vec![0.0; 3]; 3], vec![vec![1.0; 3]], 0.1),
        rng.bytes(64),
    ] {
        push(k.coordinator_capt(), true, b, Receiver::Coordinator);
    }
    push(
        k.coordinator_health(),
        true,
        rng.bytes(32),
        Receiver::Coordinator,
    );
    push(k.plant_control(), true, rng.bytes(32), Receiver::Plant);
    out
}

/// A million-point trajectory (waypoints), a 20,000-segment trajectory, a
/// CAPT request of a million robots: refused by size.
fn huge_messages(k: &Keys) -> Vec<Msg> {
    let segments = Trajectory {
        t0_s: 5.0,
        segments: vec![
            Segment {
                duration_s: 0.01,
                x: vec![0.0],
                y: vec![0.0],
                z: vec![1.0],
                yaw: vec![0.0],
            };
            20_000
        ],
    };
    let million = command(None, waypoints(1_000_000));
    let robots = capt(
        vec![vec![0.5; 3]; 1_000_000],
        vec![vec![1.5; 3]; 1_000_000],
        0.1,
    );
    vec![
        Msg {
            key: k.agent_command(0),
            query: false,
            bytes: ZBytes::from(million),
            to: Receiver::Agent(0),
        },
        Msg {
            key: k.coordinator_capt(),
            query: true,
            bytes: ZBytes::from(robots),
            to: Receiver::Coordinator,
        },
        Msg {
            key: k.agent_command(1),
            query: false,
            bytes: ZBytes::from(command(
                None,
                CommandKind::FollowTrajectory {
                    trajectory: segments,
                },
            )),
            to: Receiver::Agent(1),
        },
        Msg {
            key: k.agent_command(2),
            query: false,
            bytes: ZBytes::from(command(None, waypoints(5000))),
            to: Receiver::Agent(2),
        },
    ]
}

/// What the flood sent.
#[derive(Debug, Default)]
pub struct Sent {
    /// Messages and queries sent.
    pub total: u64,
    /// Wall time of the flood, s.
    pub wall_s: f64,
    /// Messages sent, by receiver.
    pub to: BTreeMap<Receiver, u64>,
}

impl Sent {
    /// Messages sent to one receiver.
    pub fn to(&self, r: Receiver) -> u64 {
        self.to.get(&r).copied().unwrap_or(0)
    }

    /// The sender's rate, messages/s.
    pub fn rate(&self) -> f64 {
        self.total as f64 / self.wall_s
    }
}

fn send(session: &zenoh::Session, m: &Msg, sent: &mut Sent) {
    if m.query {
        let _ = session
            .get(&m.key)
            .payload(m.bytes.clone())
            .timeout(Duration::from_secs(5))
            .callback(|_| {})
            .wait();
    } else {
        let _ = session
            .put(&m.key, m.bytes.clone())
            .congestion_control(CongestionControl::Block)
            .wait();
    }
    sent.total += 1;
    *sent.to.entry(m.to).or_insert(0) += 1;
}

/// Flood the run on `net` from the moment its clock passes
/// [`FLOOD_FROM_SIM_S`] for [`FLOOD_S`] of wall time (or until `done`).
fn flood(net: &Net, done: &AtomicBool) -> Sent {
    let keys = Keys::new(&net.ns).expect("namespace");
    let args = swarm_net::NetArgs {
        ns: net.ns.clone(),
        connect: vec![net.endpoint.clone()],
        ..Default::default()
    };
    let config = args.zenoh_config("flood").expect("zenoh config");
    // the launcher's router may not be up yet
    let session = loop {
        match zenoh::open(config.clone()).wait() {
            Ok(s) => break s,
            Err(_) if !done.load(Ordering::Acquire) => {
                std::thread::sleep(Duration::from_millis(200))
            }
            Err(e) => panic!("flood client: cannot connect: {e}"),
        }
    };
    let sim_t = Arc::new(AtomicU64::new(0f64.to_bits()));
    let t2 = sim_t.clone();
    let _clock = session
        .declare_subscriber(keys.plant_clock())
        .callback(move |s| {
            if let Ok(c) = swarm_proto::decode::<Clock>(&s.payload().to_bytes()) {
                t2.store(c.t.to_bits(), Ordering::Release);
            }
        })
        .wait()
        .expect("clock subscriber");
    while f64::from_bits(sim_t.load(Ordering::Acquire)) < FLOOD_FROM_SIM_S {
        assert!(
            !done.load(Ordering::Acquire),
            "the run ended before the flood"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut rng = Rng(2026);
    let small = small_messages(&keys, &mut rng);
    let huge = huge_messages(&keys);
    let mut sent = Sent::default();
    let start = Instant::now();
    for m in &huge {
        send(&session, m, &mut sent);
    }
    let running = || {
        !done.load(Ordering::Acquire)
            && f64::from_bits(sim_t.load(Ordering::Acquire)) < FLOOD_UNTIL_SIM_S
    };
    // several sender threads on the one session: a blocking put waits for
    // its message to be queued, so one thread alone cannot reach the rate
    let per_thread_rate = TARGET_RATE / FLOOD_THREADS as f64;
    let parts: Vec<Sent> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..FLOOD_THREADS)
            .map(|k| {
                let (session, small, huge, running) = (&session, &small, &huge, &running);
                scope.spawn(move || {
                    let mut mine = Sent::default();
                    let mut i = k * 7;
                    let mut next_bulk = 1.0;
                    while start.elapsed().as_secs_f64() < FLOOD_S && running() {
                        for _ in 0..50 {
                            send(session, &small[i % small.len()], &mut mine);
                            i += 1;
                        }
                        let el = start.elapsed().as_secs_f64();
                        if k == 0 && el > next_bulk {
                            // the mid-sized ones (20,000 segments, 5000 waypoints) once a second
                            next_bulk += 1.0;
                            send(session, &huge[2], &mut mine);
                            send(session, &huge[3], &mut mine);
                        }
                        if mine.total as f64 > per_thread_rate * el {
                            std::thread::sleep(Duration::from_micros(500));
                        }
                    }
                    mine
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| h.join().expect("flood thread"))
            .collect()
    });
    for part in parts {
        sent.total += part.total;
        for (to, n) in part.to {
            *sent.to.entry(to).or_insert(0) += n;
        }
    }
    sent.wall_s = start.elapsed().as_secs_f64();
    let _ = session.close().wait();
    sent
}

/// One unflooded and one flooded run of the shortened `formation-shapes`
/// scenario (12 robots, coordinator up), on private ports and namespaces.
pub struct Experiment {
    pub base: Run,
    pub run: Run,
    pub sent: Sent,
    /// Wall time of the unflooded run, s.
    pub base_wall_s: f64,
    /// Wall time of the flooded run, s.
    pub flood_wall_s: f64,
}

/// Run the scenario without and then with the flood.
pub fn experiment(tag: &str) -> Result<Experiment> {
    let scenario = scenario_variant("formation-shapes", &[("duration_s = 58.0", DURATION)], tag)
        .context("scenario variant")?;
    // the binaries first, so that no build is timed as a run
    crate::build();
    let t0 = Instant::now();
    let base = swarm_up(&scenario, &format!("{tag}-base"), &[]).context("unflooded run")?;
    let base_wall_s = t0.elapsed().as_secs_f64();

    let net = Net::new(tag);
    let done = Arc::new(AtomicBool::new(false));
    let (net2, done2) = (net.clone(), done.clone());
    let args: Vec<String> = ["up", "--scenario", &scenario.display().to_string()]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let flood_tag = format!("{tag}-flood");
    let t1 = Instant::now();
    let launcher = std::thread::spawn(move || {
        let r = swarm_run_on(&args, &flood_tag, &net2);
        done2.store(true, Ordering::Release);
        r
    });
    let sent = flood(&net, &done);
    let run = launcher
        .join()
        .map_err(|_| anyhow::anyhow!("the launcher thread panicked"))?
        .context("flooded run")?;
    let flood_wall_s = t1.elapsed().as_secs_f64();
    Ok(Experiment {
        base,
        run,
        sent,
        base_wall_s,
        flood_wall_s,
    })
}
