//! The plant's runtime shell: owns simulation time and runs the lockstep
//! loop over Zenoh (see [`crate::lockstep`]).
//!
//! Per control tick: publish one [`SensorFrame`] per member agent, wait for
//! every member's [`Actuators`] for that tick (or the deadline), score and
//! log the tick, then advance the physics `physics_hz / control_hz` RK4
//! steps with the commands held, sampling the sensors at every physics step.
//! `--rate max` runs as fast as the barrier allows; `--rate F` paces the
//! same loop to F times the wall clock: after each tick the loop waits until
//! that tick's simulation time is due (`t / F` after the first tick). Every
//! member gets the same deadline (`sim.tick_timeout_ms`) at any pace, so the
//! pace never changes what is simulated: a slow agent makes a paced run fall
//! behind the wall clock (its `realtime_factor` shows it), never miss ticks.

use crate::ground_world::{self, GroundWorld};
use crate::lockstep::Barrier;
use crate::multirotor::MultirotorState;
use crate::scoring::Scorer;
use crate::sensors::SensorSuite;
use crate::world::{initial_state, Event as WorldEvent, World};
use anyhow::{anyhow, bail, Context, Result};
use nalgebra::Vector3;
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_core::pacing::Rate;
use swarm_core::scenario::{EstimatorKind, Scenario};
use swarm_core::so3;
use swarm_core::vehicle::{default_vehicle_dir, MultirotorParams, VehicleSpec};
use swarm_net::NetArgs;
use swarm_proto::agent_to_plant::{ActuatorCommand, AgentToPlant, Telemetry};
use swarm_proto::plant::{AgentReport, Clock, EventKind, PlantEvent, PlantReport, PlantRequest};
use swarm_proto::plant_to_agent::{SensorFrame, TruthSample};
use swarm_proto::plausible::{self, ActuatorLimits, MAX_ACTUATOR_BYTES};
use swarm_proto::{encode, DecodeStats, RejectClass, SCHEMA_VERSION};
use tokio::sync::mpsc;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;

/// Wait for the scenario's agents to join before the first tick, wall s.
const JOIN_TIMEOUT_S: f64 = 60.0;
/// Telemetry rows are written every this many s of simulation time.
const TELEMETRY_PERIOD_S: f64 = 0.02;

#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// Scenario file.
    #[arg(long)]
    pub scenario: PathBuf,
    /// `max`, or a wall-clock pacing factor (1.0 = real time).
    #[arg(long, default_value = "max")]
    pub rate: String,
    /// Output folder for telemetry.csv, events.jsonl and report.json.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Folder of vehicle files.
    #[arg(long)]
    pub vehicles: Option<PathBuf>,
}

/// `--rate F`: hold the loop until simulation time `t` is due on the wall
/// clock, `run_wall_start + t / F` (an absolute target, so waits do not
/// accumulate drift). A loop that is behind does not wait; `--rate max`
/// never waits.
async fn pace(rate: Rate, run_wall_start: Instant, t: f64) {
    if let Some(due_s) = rate.wall_due_s(t) {
        let due = run_wall_start + Duration::from_secs_f64(due_s);
        if due > Instant::now() {
            tokio::time::sleep_until(tokio::time::Instant::from_std(due)).await;
        }
    }
}

enum Input {
    Actuators(String, Vec<u8>),
    /// A payload on `key` of this many bytes, too large to be looked at.
    Oversize(String, usize),
    Alive(u32, bool),
    Control(zenoh::query::Query),
}

struct Vehicle {
    name: String,
    truth_to_agent: bool,
    sensors: SensorSuite,
    /// Samples taken since the last frame was sent.
    pending: SensorFrame,
}

struct Answer {
    telemetry: Telemetry,
}

fn event_kind(e: &WorldEvent) -> EventKind {
    match *e {
        WorldEvent::VehicleContact { a, b, distance_m } => {
            EventKind::VehicleContact { a, b, distance_m }
        }
        WorldEvent::ObstacleContact { id, obstacle } => EventKind::ObstacleContact { id, obstacle },
        WorldEvent::Crash { id, speed_m_s } => EventKind::Crash { id, speed_m_s },
        WorldEvent::HardLanding { id, speed_m_s } => EventKind::HardLanding { id, speed_m_s },
        WorldEvent::Landed { id, .. } => EventKind::Landed { id },
        WorldEvent::Liftoff { id } => EventKind::Liftoff { id },
    }
}

pub async fn run(args: RunArgs) -> Result<PlantReport> {
    let rate = Rate::parse(&args.rate).map_err(|e| anyhow!(e))?;
    let scenario = Scenario::load(&args.scenario)?;
    let sim = scenario.sim.clone();
    let dt_phys = 1.0 / sim.physics_hz;
    let steps_per_tick = (sim.physics_hz / sim.control_hz).round() as u64;
    let dt_ctrl = dt_phys * steps_per_tick as f64;
    let vdir = args.vehicles.clone().unwrap_or_else(default_vehicle_dir);
    let mut world = World::from_config(&sim, &scenario.world);
    let faults = scenario.faults.clone();
    let mut vehicles: BTreeMap<u32, Vehicle> = BTreeMap::new();
    // where a vehicle (re-)enters the world when its agent joins after a
    // `spawn = false` or a departure: its scenario start, at rest
    let mut late_bodies: BTreeMap<u32, (MultirotorParams, MultirotorState)> = BTreeMap::new();
    // what each vehicle's actuators can do (commands beyond are clamped or refused)
    let mut actuator_limits: BTreeMap<u32, ActuatorLimits> = BTreeMap::new();
    let initial_agents = scenario.vehicles.iter().filter(|v| v.spawn).count();
    let specs = scenario
        .vehicles
        .iter()
        .map(|e| -> Result<_> { Ok((e, VehicleSpec::resolve(&e.vehicle, &vdir)?)) })
        .collect::<Result<Vec<_>>>()?;
    let has_ground = specs
        .iter()
        .any(|(_, s)| matches!(s, VehicleSpec::DiffDrive(_)));
    let mut ground = GroundWorld::new(&scenario.ground, &sim, has_ground)?;
    for (entry, spec) in specs {
        let params = match spec {
            VehicleSpec::Multirotor(m) => m,
            VehicleSpec::DiffDrive(d) => {
                actuator_limits.insert(
                    entry.id,
                    ActuatorLimits::Wheels {
                        limit_v: d.voltage_limit_v,
                    },
                );
                if !entry.spawn {
                    bail!(
                        "vehicle {}: ground robots cannot join late (spawn = false)",
                        entry.id
                    );
                }
                let name = d.name.clone();
                ground
                    .add(entry, d, sim.seed)
                    .with_context(|| format!("adding ground vehicle {}", entry.id))?;
                vehicles.insert(
                    entry.id,
                    Vehicle {
                        name,
                        truth_to_agent: false,
                        sensors: SensorSuite::new(
                            &scenario.sensors,
                            &faults,
                            sim.seed,
                            entry.id,
                            dt_phys,
                        )
                        .with_context(|| format!("sensors of vehicle {}", entry.id))?,
                        pending: SensorFrame::new(entry.id, 0, 0.0, dt_ctrl),
                    },
                );
                continue;
            }
        };
        actuator_limits.insert(
            entry.id,
            ActuatorLimits::Rotors {
                min_rad_s: params.rotor_speed_min_rad_s,
                max_rad_s: params.rotor_speed_max_rad_s,
            },
        );
        let state = initial_state(entry, &params);
        // vehicles with `spawn = false` enter the world when their agent joins
        if entry.spawn {
            world
                .add(entry.id, params.clone(), state)
                .with_context(|| format!("adding vehicle {}", entry.id))?;
        }
        late_bodies.insert(entry.id, (params.clone(), state));
        vehicles.insert(
            entry.id,
            Vehicle {
                name: params.name.clone(),
                truth_to_agent: entry.estimator == EstimatorKind::Truth,
                sensors: SensorSuite::new(&scenario.sensors, &faults, sim.seed, entry.id, dt_phys)
                    .with_context(|| format!("sensors of vehicle {}", entry.id))?,
                pending: SensorFrame::new(entry.id, 0, 0.0, dt_ctrl),
            },
        );
    }

    let out_dir = args.out.clone();
    if let Some(d) = &out_dir {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    let mut telemetry = match &out_dir {
        Some(d) => {
            let path = d.join("telemetry.csv");
            let f = std::fs::File::create(&path)
                .with_context(|| format!("creating {}", path.display()))?;
            let mut w = std::io::BufWriter::new(f);
            writeln!(
                w,
                "t,id,mode,x,y,z,ex,ey,ez,rx,ry,rz,vx,vy,vz,roll,pitch,yaw,sx,sy,sz"
            )?;
            Some(w)
        }
        None => None,
    };
    let mut events_log = match &out_dir {
        Some(d) => Some(std::io::BufWriter::new(std::fs::File::create(
            d.join("events.jsonl"),
        )?)),
        None => None,
    };

    let keys = args.net.keys()?;
    let session = args.net.open("plant").await?;
    let (tx, mut rx) = mpsc::unbounded_channel::<Input>();
    let t1 = tx.clone();
    let _act = session
        .declare_subscriber(keys.agent_actuators_all())
        .callback(move |s| {
            let n = s.payload().len();
            let _ = t1.send(if n > MAX_ACTUATOR_BYTES {
                Input::Oversize(s.key_expr().to_string(), n)
            } else {
                Input::Actuators(
                    s.key_expr().to_string(),
                    s.payload().to_bytes().into_owned(),
                )
            });
        })
        .await
        .map_err(|e| anyhow!("subscribing to actuators: {e}"))?;
    let t2 = tx.clone();
    let keys2 = keys.clone();
    let _alive = session
        .liveliness()
        .declare_subscriber(keys.agent_alive_all())
        .history(true)
        .callback(move |s| {
            if let Some(id) = keys2.agent_id_of(s.key_expr().as_str()) {
                let _ = t2.send(Input::Alive(id, s.kind() == SampleKind::Put));
            }
        })
        .await
        .map_err(|e| anyhow!("watching agent liveliness: {e}"))?;
    let t3 = tx.clone();
    let _control = session
        .declare_queryable(keys.plant_control())
        .callback(move |q| {
            let _ = t3.send(Input::Control(q));
        })
        .await
        .map_err(|e| anyhow!("declaring the control queryable: {e}"))?;
    let clock_pub = session
        .declare_publisher(keys.plant_clock())
        .await
        .map_err(|e| anyhow!("declaring the clock publisher: {e}"))?;
    let events_pub = session
        .declare_publisher(keys.plant_events())
        .await
        .map_err(|e| anyhow!("declaring the events publisher: {e}"))?;
    let mut sensor_pubs: HashMap<u32, zenoh::pubsub::Publisher<'static>> = HashMap::new();
    for &id in vehicles.keys() {
        let p = session
            .declare_publisher(keys.agent_sensors(id))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(|e| anyhow!("declaring sensor publisher: {e}"))?;
        sensor_pubs.insert(id, p);
    }
    let _token = session
        .liveliness()
        .declare_token(keys.plant_alive())
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    tracing::info!(
        vehicles = vehicles.len(),
        physics_hz = sim.physics_hz,
        control_hz = sim.control_hz,
        ?rate,
        "plant up, waiting for agents"
    );

    let mut barrier: Barrier<ActuatorCommand> = Barrier::new(50);
    let mut alive: BTreeMap<u32, bool> = BTreeMap::new();
    let mut stats = DecodeStats::default();
    // actuator commands clamped to their vehicle's limits
    let mut clamped_commands: u64 = 0;
    let mut scorer = Scorer::default();
    let mut answers: HashMap<u32, Answer> = HashMap::new();
    let mut collisions: u64 = 0;
    let mut per_agent_collisions: BTreeMap<u32, u64> = BTreeMap::new();
    let mut crashes: BTreeMap<u32, u64> = BTreeMap::new();
    let mut missed_per_agent: BTreeMap<u32, u64> = BTreeMap::new();
    // sensor frame sent → actuators received, per answered tick, µs
    let mut sent_at: HashMap<u32, Instant> = HashMap::new();
    let mut latencies_us: Vec<f64> = Vec::new();
    let mut stop_requested = false;
    let mut pending_stop: Vec<zenoh::query::Query> = Vec::new();

    let mut tick: u64 = 0;
    let mut t = 0.0_f64;
    let started = Instant::now();
    let join_deadline = Instant::now() + Duration::from_secs_f64(JOIN_TIMEOUT_S);
    let mut next_clock_t = 0.0;
    let mut next_telemetry_t = 0.0;

    // Helper closures cannot borrow everything mutably; handle inputs inline.
    macro_rules! handle {
        ($input:expr) => {
            match $input {
                Input::Oversize(key, n) => {
                    stats.reject(&key, RejectClass::TooLarge, &format!("payload of {n} bytes"));
                }
                Input::Actuators(key, bytes) => {
                    if let Some(msg) = stats.decode::<AgentToPlant>(&key, &bytes) {
                        let id = match &msg {
                            AgentToPlant::Join(j) => j.id,
                            AgentToPlant::Actuators(a) => a.id,
                        };
                        match msg {
                            _ if keys.agent_id_of(&key) != Some(id) => stats.reject(
                                &key,
                                RejectClass::WrongId,
                                &format!("id = {id} on the key {key}"),
                            ),
                            AgentToPlant::Join(j) => {
                                if !vehicles.contains_key(&j.id) {
                                    stats.reject(
                                        &key,
                                        RejectClass::WrongId,
                                        &format!(
                                            "join from id {} which is not in the scenario",
                                            j.id
                                        ),
                                    );
                                } else if vehicles[&j.id].name != j.vehicle {
                                    stats.record(
                                        &key,
                                        &format!(
                                            "agent {} drives '{}' but the scenario says '{}'",
                                            j.id, j.vehicle, vehicles[&j.id].name
                                        ),
                                    );
                                } else if barrier
                                    .join(j.id, ground_world::idle_command(ground.contains(j.id)))
                                {
                                    if world.body(j.id).is_none() {
                                        if let Some((params, state)) = late_bodies.get(&j.id) {
                                            if let Err(e) =
                                                world.add(j.id, params.clone(), *state)
                                            {
                                                tracing::warn!(id = j.id, error = %e, "cannot add the vehicle");
                                            }
                                        }
                                    }
                                    tracing::info!(id = j.id, tick, "agent joined");
                                    publish_event(
                                        &events_pub,
                                        &mut events_log,
                                        t,
                                        EventKind::AgentJoined { id: j.id },
                                    )
                                    .await;
                                }
                            }
                            AgentToPlant::Actuators(mut a) => {
                                let checked = match actuator_limits.get(&a.id) {
                                    None => Err(plausible::Refusal::new(
                                        RejectClass::WrongId,
                                        format!("actuators from id {}, not in the scenario", a.id),
                                    )),
                                    Some(lim) => plausible::telemetry(&a.telemetry)
                                        .and_then(|()| plausible::actuator_command(&a.command, lim)),
                                };
                                let fits = ground_world::command_fits(ground.contains(a.id), &a.command);
                                let accepted = match checked {
                                    Ok(Some(c)) => {
                                        clamped_commands += 1;
                                        a.command = c;
                                        true
                                    }
                                    Ok(None) => true,
                                    Err(r) => {
                                        stats.reject(&key, r.class, &r.reason);
                                        false
                                    }
                                };
                                if !accepted {
                                } else if !fits {
                                    stats.reject(&key, RejectClass::Invalid, &"command of the wrong vehicle kind");
                                } else if barrier.answer(a.id, a.tick, tick, a.command) {
                                    if let Some(sent) = sent_at.get(&a.id) {
                                        latencies_us.push(sent.elapsed().as_secs_f64() * 1e6);
                                    }
                                    answers.insert(
                                        a.id,
                                        Answer {
                                            telemetry: a.telemetry,
                                        },
                                    );
                                }
                            }
                        }
                    }
                }
                Input::Alive(id, up) => {
                    alive.insert(id, up);
                    if !up && barrier.leave(id).is_some() {
                        tracing::info!(id, tick, "agent left");
                        let _ = world.remove(id);
                        ground.remove(id);
                        publish_event(&events_pub, &mut events_log, t, EventKind::AgentLeft { id })
                            .await;
                    }
                }
                Input::Control(q) => {
                    let req: Option<PlantRequest> = match q.payload() {
                        Some(p) if p.len() > MAX_ACTUATOR_BYTES => {
                            let n = p.len();
                            stats.reject(q.key_expr().as_str(), RejectClass::TooLarge, &format!("request of {n} bytes"));
                            None
                        }
                        Some(p) => match swarm_proto::codec::decode_unversioned(&p.to_bytes()) {
                            Ok(r) => Some(r),
                            Err(e) => {
                                stats.reject(q.key_expr().as_str(), e.class(), &e);
                                None
                            }
                        },
                        None => {
                            stats.reject(q.key_expr().as_str(), RejectClass::Malformed, &"request without payload");
                            None
                        }
                    };
                    match req {
                        Some(PlantRequest::Stop { .. }) => {
                            stop_requested = true;
                            pending_stop.push(q);
                        }
                        Some(PlantRequest::Report { .. }) => {
                            let r = report(
                                t,
                                started,
                                tick,
                                &missed_per_agent,
                                collisions,
                                &world,
                                &scorer,
                                &vehicles,
                                &per_agent_collisions,
                                &crashes,
                                stats.total(),
                                false,
                                &ground,
                            );
                            reply(q, &r).await;
                        }
                        None => {
                            let _ = q
                                .reply_err(
                                    encode(&swarm_proto::coordinator::ErrorReply {
                                        error: "expected a PlantRequest (report or stop)".into(),
                                    })
                                    .unwrap_or_default(),
                                )
                                .await;
                        }
                    }
                }
            }
        };
    }

    // Start-up: wait until every scenario agent has joined.
    loop {
        let expected = initial_agents;
        if barrier.len() >= expected {
            break;
        }
        if Instant::now() > join_deadline {
            if barrier.is_empty() {
                bail!("no agent joined within {JOIN_TIMEOUT_S} s");
            }
            tracing::warn!(
                joined = barrier.len(),
                expected,
                "starting without every agent"
            );
            break;
        }
        match tokio::time::timeout(Duration::from_millis(200), rx.recv()).await {
            Ok(Some(input)) => handle!(input),
            Ok(None) => bail!("input channel closed"),
            Err(_) => {}
        }
    }
    tracing::info!(agents = barrier.len(), "all agents in: simulation starts");
    for (id, v) in vehicles.iter_mut() {
        if let Some(b) = world.body(*id) {
            v.sensors.sample_body(0, b, &mut v.pending);
        }
    }
    let run_wall_start = Instant::now();

    let tick_timeout = Duration::from_millis(sim.tick_timeout_ms);
    while t < scenario.duration_s - 1e-9 && !stop_requested {
        // drain whatever arrived
        while let Ok(input) = rx.try_recv() {
            handle!(input);
        }
        // sensor frames
        answers.clear();
        for id in barrier.ids() {
            if ground.contains(id) {
                if let Some(pubr) = sensor_pubs.get(&id) {
                    let mut frame = SensorFrame::new(id, tick, t, dt_ctrl);
                    ground.fill_frame(id, &mut frame);
                    sent_at.insert(id, Instant::now());
                    pubr.put(encode(&frame)?)
                        .await
                        .map_err(|e| anyhow!("publishing sensors: {e}"))?;
                }
                continue;
            }
            let (Some(v), Some(pubr), Some(state)) = (
                vehicles.get_mut(&id),
                sensor_pubs.get(&id),
                world.body(id).map(|b| &b.state),
            ) else {
                continue;
            };
            let mut frame =
                std::mem::replace(&mut v.pending, SensorFrame::new(id, tick, t, dt_ctrl));
            frame.tick = tick;
            frame.t = t;
            if v.truth_to_agent {
                frame.truth = Some(TruthSample {
                    t,
                    p: state.p.into(),
                    v: state.v.into(),
                    q_wxyz: so3::quat_to_wxyz(&state.q),
                    w: state.w.into(),
                });
            }
            let bytes = encode(&frame)?;
            sent_at.insert(id, Instant::now());
            pubr.put(bytes)
                .await
                .map_err(|e| anyhow!("publishing sensors: {e}"))?;
        }
        // barrier: every member gets the full tick deadline whatever the
        // pace, so the pace never changes the run (see `pace` below)
        let deadline = tokio::time::Instant::now() + tick_timeout;
        while !barrier.complete(tick) {
            match tokio::time::timeout_at(deadline, rx.recv()).await {
                Ok(Some(input)) => handle!(input),
                Ok(None) => bail!("input channel closed"),
                Err(_) => break,
            }
        }
        let missed = barrier.close(tick);
        for id in &missed {
            *missed_per_agent.entry(*id).or_default() += 1;
        }
        if !missed.is_empty() {
            tracing::debug!(tick, ?missed, "deadline missed");
        }
        // score and log the tick (truth at t, estimate and reference at t)
        let write_row = t >= next_telemetry_t - 1e-9;
        if write_row {
            next_telemetry_t = t + TELEMETRY_PERIOD_S;
        }
        for id in barrier.ids() {
            if let Some(gt) = ground.truth(id) {
                let tel = answers.get(&id).map(|a| &a.telemetry);
                let (truth, est) = (Vector3::from(gt.p), tel.map(|a| Vector3::from(a.p_est)));
                let mode = tel.map(|a| a.mode.as_str()).unwrap_or("missed");
                scorer.record(id, &truth, est.as_ref(), None, mode);
                if let (true, Some(w)) = (write_row, telemetry.as_mut()) {
                    writeln!(w, "{}", ground_world::telemetry_row(t, id, mode, &gt, tel))?;
                }
                continue;
            }
            let Some(state) = world.body(id).map(|b| &b.state) else {
                continue;
            };
            let ans = answers.get(&id);
            let est = ans.map(|a| Vector3::from(a.telemetry.p_est));
            let rf = ans.and_then(|a| a.telemetry.p_ref.map(Vector3::from));
            let mode = ans.map(|a| a.telemetry.mode.as_str()).unwrap_or("missed");
            scorer.record(id, &state.p, est.as_ref(), rf.as_ref(), mode);
            if let Some(a) = ans {
                scorer.commands_dropped(id, a.telemetry.commands_dropped);
            }
            if write_row {
                if let Some(w) = telemetry.as_mut() {
                    let (roll, pitch, yaw) = so3::euler_rpy(&state.q);
                    let opt = |v: Option<Vector3<f64>>, k: usize| {
                        v.map(|v| format!("{:.6}", v[k])).unwrap_or_default()
                    };
                    // reported 1-σ of the estimate, m
                    let sig =
                        ans.map(|a| Vector3::from(a.telemetry.p_var).map(|v| v.max(0.0).sqrt()));
                    writeln!(
                        w,
                        "{:.4},{id},{mode},{:.6},{:.6},{:.6},{},{},{},{},{},{},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5},{},{},{}",
                        t, state.p.x, state.p.y, state.p.z,
                        opt(est, 0), opt(est, 1), opt(est, 2),
                        opt(rf, 0), opt(rf, 1), opt(rf, 2),
                        state.v.x, state.v.y, state.v.z, roll, pitch, yaw,
                        opt(sig, 0), opt(sig, 1), opt(sig, 2)
                    )?;
                }
            }
        }
        // physics
        for (id, cmd) in barrier.commands() {
            let _ = match *cmd {
                ActuatorCommand::Rotors { speeds_rad_s } => world
                    .set_command(id, speeds_rad_s)
                    .map_err(|e| e.to_string()),
                ActuatorCommand::Wheels { voltage_v } => {
                    ground.set_command(id, voltage_v).map_err(|e| e.to_string())
                }
            };
        }
        for step in 0..steps_per_tick {
            let events = world.step(dt_phys);
            if !ground.is_empty() {
                let t_step = t + (step + 1) as f64 * dt_phys;
                for e in ground.step(t_step, dt_phys, &ground_world::aerial(&world)) {
                    if e.collision {
                        collisions += 1;
                        for id in &e.involved {
                            *per_agent_collisions.entry(*id).or_default() += 1;
                        }
                    }
                    tracing::info!(event = ?e.kind, t = t_step, "ground event");
                    publish_event(&events_pub, &mut events_log, t_step, e.kind).await;
                }
            }
            let k = world.steps();
            for (id, v) in vehicles.iter_mut() {
                if let Some(b) = world.body(*id) {
                    v.sensors.sample_body(k, b, &mut v.pending);
                }
            }
            for e in events {
                match e {
                    WorldEvent::VehicleContact { a, b, .. } => {
                        collisions += 1;
                        *per_agent_collisions.entry(a).or_default() += 1;
                        *per_agent_collisions.entry(b).or_default() += 1;
                    }
                    WorldEvent::ObstacleContact { id, .. } => {
                        collisions += 1;
                        *per_agent_collisions.entry(id).or_default() += 1;
                    }
                    WorldEvent::Crash { id, .. } => {
                        collisions += 1;
                        *crashes.entry(id).or_default() += 1;
                    }
                    WorldEvent::HardLanding { id, .. } | WorldEvent::Landed { id, .. }
                        if sim.ground_contact_is_collision =>
                    {
                        collisions += 1;
                        *per_agent_collisions.entry(id).or_default() += 1;
                    }
                    WorldEvent::HardLanding { .. }
                    | WorldEvent::Landed { .. }
                    | WorldEvent::Liftoff { .. } => {}
                }
                tracing::info!(event = ?e, t, "world event");
                publish_event(&events_pub, &mut events_log, t, event_kind(&e)).await;
            }
        }
        tick += 1;
        t = tick as f64 * dt_ctrl;
        pace(rate, run_wall_start, t).await;
        if t >= next_clock_t {
            next_clock_t = t + 0.1;
            let c = Clock {
                schema: SCHEMA_VERSION,
                t,
                tick,
                agents: barrier.ids(),
            };
            let _ = clock_pub.put(encode(&c)?).await;
        }
    }

    let mut final_report = report(
        t,
        run_wall_start,
        tick,
        &missed_per_agent,
        collisions,
        &world,
        &scorer,
        &vehicles,
        &per_agent_collisions,
        &crashes,
        stats.total(),
        true,
        &ground,
    );
    final_report.latency_us = percentiles(&mut latencies_us);
    final_report.rejected = stats.by_class();
    final_report.clamped_commands = clamped_commands;
    swarm_proto::codec::log_rejections(&stats);
    if clamped_commands > 0 {
        tracing::warn!(
            clamped_commands,
            "actuator commands clamped to their vehicle's limits"
        );
    }
    for q in pending_stop {
        reply(q, &final_report).await;
    }
    if let Some(mut w) = telemetry {
        w.flush()?;
    }
    if let Some(mut w) = events_log {
        w.flush()?;
    }
    if let Some(d) = &out_dir {
        std::fs::write(
            d.join("report.json"),
            serde_json::to_string_pretty(&final_report)?,
        )?;
    }
    tracing::info!(
        sim_time_s = final_report.sim_time_s,
        wall_time_s = final_report.wall_time_s,
        missed = final_report.missed_ticks,
        collisions = final_report.collisions,
        "run complete"
    );
    drop(_token);
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing session: {e}"))?;
    Ok(final_report)
}

async fn publish_event(
    publisher: &zenoh::pubsub::Publisher<'_>,
    log: &mut Option<std::io::BufWriter<std::fs::File>>,
    t: f64,
    event: EventKind,
) {
    let e = PlantEvent {
        schema: SCHEMA_VERSION,
        t,
        event,
    };
    if let Some(w) = log.as_mut() {
        if let Ok(line) = serde_json::to_string(&e) {
            let _ = writeln!(w, "{line}");
        }
    }
    if let Ok(bytes) = encode(&e) {
        let _ = publisher.put(bytes).await;
    }
}

async fn reply(q: zenoh::query::Query, r: &PlantReport) {
    if let Ok(bytes) = encode(r) {
        let key = q.key_expr().clone();
        if let Err(e) = q.reply(key, bytes).await {
            tracing::warn!(reason = %e, "control reply failed");
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn report(
    t: f64,
    wall_start: Instant,
    ticks: u64,
    missed: &BTreeMap<u32, u64>,
    collisions: u64,
    world: &World,
    scorer: &Scorer,
    vehicles: &BTreeMap<u32, Vehicle>,
    per_agent_collisions: &BTreeMap<u32, u64>,
    crashes: &BTreeMap<u32, u64>,
    malformed: u64,
    finished: bool,
    ground: &GroundWorld,
) -> PlantReport {
    let agents = scorer
        .agents
        .iter()
        .map(|(id, s)| AgentReport {
            id: *id,
            vehicle: vehicles.get(id).map(|v| v.name.clone()).unwrap_or_default(),
            ticks: s.ticks,
            missed_ticks: missed.get(id).copied().unwrap_or(0),
            est_rmse_m: finite(s.est_rmse()),
            track_rmse_m: finite(s.track_rmse()),
            track_max_m: s.track_max_m,
            final_p: s.final_p.into(),
            final_mode: s.final_mode.clone(),
            collisions: per_agent_collisions.get(id).copied().unwrap_or(0),
            crashes: crashes.get(id).copied().unwrap_or(0),
            score: ground.score_of(*id),
            commands_dropped: s.commands_dropped,
        })
        .collect();
    PlantReport {
        schema: SCHEMA_VERSION,
        sim_time_s: t,
        wall_time_s: wall_start.elapsed().as_secs_f64(),
        ticks,
        missed_ticks: missed.values().sum(),
        collisions,
        min_separation_m: ground_world::min_option(
            world.stats().min_separation_m,
            ground.min_separation_m(),
        ),
        est_rmse_m: finite(scorer.est_rmse()),
        track_rmse_m: finite(scorer.track_rmse()),
        agents,
        malformed,
        rejected: BTreeMap::new(),
        clamped_commands: 0,
        finished,
        latency_us: None,
        score: ground.total_score(),
    }
}

/// p50, p90, p99 and max of a sample (sorted in place).
fn percentiles(v: &mut [f64]) -> Option<swarm_proto::plant::Percentiles> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    Some(swarm_proto::plant::Percentiles {
        p50: at(0.5),
        p90: at(0.9),
        p99: at(0.99),
        max: at(1.0),
        count: v.len() as u64,
    })
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}
