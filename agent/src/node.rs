//! The agent's runtime shell: tokio + Zenoh around the vehicle's onboard
//! software ([`crate::vehicle_onboard::VehicleOnboard`]: the multirotor
//! [`crate::onboard::Onboard`] or the ground robot's
//! [`crate::ground_onboard::GroundOnboard`], chosen by the vehicle file's kind).
//!
//! Keys (see `docs/KEYS.md`): subscribes to its sensor frames and commands,
//! publishes actuator commands (every tick) and its state (50 Hz of
//! simulation time), declares a liveliness token. It joins the plant's
//! lockstep barrier with a `Join` message repeated until the first frame
//! arrives, and exits 0 when the plant leaves after having been seen.

use crate::command_limits::{
    check_frame_order, CommandLimits, MAX_COMMAND_BYTES, MAX_INCIDENT_BYTES, MAX_NEIGHBOUR_BYTES,
};
use crate::vehicle_onboard::VehicleOnboard;
use anyhow::{anyhow, bail, Context, Result};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;
use swarm_core::scenario::Scenario;
use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};
use swarm_net::NetArgs;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::agent_to_plant::{Actuators, AgentToPlant, Join};
use swarm_proto::keys::{CellDims, CellIndex};
use swarm_proto::operator::AgentCommand;
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::{self, MAX_FRAME_BYTES};
use swarm_proto::{encode, DecodeStats, RejectClass, SCHEMA_VERSION};
use tokio::sync::mpsc;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::Wait;

/// State is published every this many seconds of simulation time (25 Hz;
/// the CONTRACT asks for at least 20 Hz).
const STATE_PERIOD_S: f64 = 0.04;

#[derive(clap::Parser, Debug)]
#[command(
    name = "swarm-agent",
    version,
    about = "One robot of the swarm: estimation and control over Zenoh"
)]
pub struct AgentArgs {
    #[command(flatten)]
    pub net: NetArgs,
    /// This agent's id (its vehicle entry in the scenario).
    #[arg(long)]
    pub id: u32,
    /// Scenario file (the agent reads its own vehicle entry and mission).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Folder of vehicle files.
    #[arg(long)]
    pub vehicles: Option<PathBuf>,
    /// Which formation neighbour keys to subscribe to: `local` (the cells
    /// around the robot, the design) or `all` (every cell: the all-to-all
    /// baseline of the traffic benchmark).
    #[arg(long, value_enum, default_value_t = NeighbourKeys::Local)]
    pub neighbour_keys: NeighbourKeys,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum NeighbourKeys {
    Local,
    All,
}

/// Neighbour messages buffered between ticks (oldest dropped first).
const NEIGHBOUR_BUFFER: usize = 512;

/// What the neighbour subscribers fill and the tick drains.
#[derive(Default)]
struct NeighbourInbox {
    msgs: std::collections::VecDeque<NeighbourState>,
    received: u64,
    dropped: u64,
    malformed: u64,
    /// Refused neighbour messages, by class.
    stats: DecodeStats,
}

enum Input {
    Command(String, Vec<u8>),
    /// A payload on `key` of this many bytes, too large to be looked at.
    Oversize(String, usize),
    PlantAlive(bool),
    CoordinatorAlive(bool),
    Incident(String, Vec<u8>),
    /// The first sensor frame was answered (stop sending `join`).
    Joined,
    /// The robot is now in this cell: subscribe to the cells around it.
    Cell(CellIndex),
    Fatal(String),
}

/// What the sensor-frame callback owns: the onboard software and its outputs.
struct Tick {
    onboard: VehicleOnboard,
    stats: DecodeStats,
    joined: bool,
    next_state_t: f64,
    ticks: u64,
    /// The cell the neighbour subscriptions were last requested for.
    cell: Option<CellIndex>,
    /// Simulation times of the first and last formation message sent, s.
    formation_span: Option<(f64, f64)>,
    /// Tick and time of the last sensor frame accepted.
    last_frame: Option<(u64, f64)>,
}

/// CPU time (user + system) of this process so far, s (Linux
/// `/proc/self/stat`, clock ticks of 1/100 s); `None` elsewhere.
fn cpu_time_s() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // fields after the parenthesised command name; utime, stime are 14, 15
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

pub async fn run(args: AgentArgs) -> Result<()> {
    let scenario = Scenario::load(&args.scenario)?;
    let entry = scenario
        .vehicle(args.id)
        .ok_or_else(|| {
            anyhow!(
                "vehicle id {} is not in scenario {}",
                args.id,
                args.scenario.display()
            )
        })?
        .clone();
    let dir = args.vehicles.clone().unwrap_or_else(default_vehicle_dir);
    let spec = VehicleSpec::resolve(&entry.vehicle, &dir)?;
    let vehicle_name = spec.name().to_string();
    let limits = std::sync::Arc::new(CommandLimits::new(
        &scenario,
        match &spec {
            VehicleSpec::Multirotor(m) => Some(m),
            _ => None,
        },
    ));
    // simulation time of the last accepted sensor frame (f64 bits; NaN: none yet)
    let now_bits = std::sync::Arc::new(AtomicU64::new(f64::NAN.to_bits()));
    let onboard = VehicleOnboard::new(&scenario, &entry, spec)
        .map_err(|e| anyhow!("agent {}: building the onboard software: {e}", args.id))?;

    let keys = args.net.keys()?;
    let session = args.net.open(&format!("agent-{}", args.id)).await?;
    let (tx, mut rx) = mpsc::unbounded_channel::<Input>();

    let mut command_subs = Vec::new();
    for key in [keys.agent_command(args.id), keys.broadcast_command()] {
        let t2 = tx.clone();
        let k2 = key.clone();
        command_subs.push(
            session
                .declare_subscriber(&key)
                .callback(move |s| {
                    let n = s.payload().len();
                    let _ = t2.send(if n > MAX_COMMAND_BYTES {
                        Input::Oversize(k2.clone(), n)
                    } else {
                        Input::Command(k2.clone(), s.payload().to_bytes().into_owned())
                    });
                })
                .await
                .map_err(|e| anyhow!("subscribing {key}: {e}"))?,
        );
    }
    let t3 = tx.clone();
    let _plant_alive = session
        .liveliness()
        .declare_subscriber(keys.plant_alive())
        .history(true)
        .callback(move |s| {
            let _ = t3.send(Input::PlantAlive(s.kind() == SampleKind::Put));
        })
        .await
        .map_err(|e| anyhow!("watching plant liveliness: {e}"))?;
    let t4 = tx.clone();
    let _coordinator_alive = session
        .liveliness()
        .declare_subscriber(keys.coordinator_alive())
        .history(true)
        .callback(move |s| {
            let _ = t4.send(Input::CoordinatorAlive(s.kind() == SampleKind::Put));
        })
        .await
        .map_err(|e| anyhow!("watching coordinator liveliness: {e}"))?;
    let (t5, incident_key) = (tx.clone(), keys.incident());
    let k5 = incident_key.clone();
    let _incidents = session
        .declare_subscriber(&incident_key)
        .callback(move |s| {
            let n = s.payload().len();
            let _ = t5.send(if n > MAX_INCIDENT_BYTES {
                Input::Oversize(k5.clone(), n)
            } else {
                Input::Incident(k5.clone(), s.payload().to_bytes().into_owned())
            });
        })
        .await
        .map_err(|e| anyhow!("subscribing {incident_key}: {e}"))?;
    let mut coordinator_alive = false;

    let actuators = session
        .declare_publisher(keys.agent_actuators(args.id))
        .congestion_control(CongestionControl::Block)
        .express(true)
        .await
        .map_err(|e| anyhow!("declaring the actuator publisher: {e}"))?;
    let state_pub = session
        .declare_publisher(keys.agent_state(args.id))
        .await
        .map_err(|e| anyhow!("declaring the state publisher: {e}"))?;
    let actuators = std::sync::Arc::new(actuators);
    let state_pub = std::sync::Arc::new(state_pub);

    // The tick runs in the subscriber callback: decode, step, publish. It is
    // a few tens of µs of pure computation, and saves a thread hand-off on
    // the lockstep's critical path.
    let sensors_key = keys.agent_sensors(args.id);
    let tick = std::sync::Arc::new(std::sync::Mutex::new(Tick {
        onboard,
        stats: DecodeStats::default(),
        joined: false,
        next_state_t: f64::NEG_INFINITY,
        ticks: 0,
        cell: None,
        formation_span: None,
        last_frame: None,
    }));
    let inbox = std::sync::Arc::new(std::sync::Mutex::new(NeighbourInbox::default()));
    let cell_m = tick
        .lock()
        .map(|g| {
            g.onboard.formation().map_or(
                swarm_formation::FormationConfig::default().sensing_range_m,
                |f| f.config().sensing_range_m,
            )
        })
        .map_err(|_| anyhow!("tick state poisoned"))?;
    let (t1, tick1, act1, st1, key1, id) = (
        tx.clone(),
        tick.clone(),
        actuators.clone(),
        state_pub.clone(),
        sensors_key.clone(),
        args.id,
    );
    let (inbox1, session1, keys1) = (inbox.clone(), session.clone(), keys.clone());
    let now1 = now_bits.clone();
    let _sensors = session
        .declare_subscriber(&sensors_key)
        .callback(move |s| {
            let Ok(mut g) = tick1.lock() else { return };
            if s.payload().len() > MAX_FRAME_BYTES {
                let n = s.payload().len();
                g.stats.reject(
                    &key1,
                    RejectClass::TooLarge,
                    &format!("sensor frame of {n} bytes"),
                );
                return;
            }
            let bytes = s.payload().to_bytes();
            let Some(frame) = g.stats.decode::<SensorFrame>(&key1, &bytes) else {
                return;
            };
            let checked = if frame.id != id {
                Err(plausible::Refusal::new(
                    RejectClass::WrongId,
                    format!("sensor frame for id {} on agent {id}'s key", frame.id),
                ))
            } else {
                plausible::sensor_frame(&frame)
                    .and_then(|()| check_frame_order(g.last_frame, &frame))
            };
            if let Err(r) = checked {
                g.stats.reject(&key1, r.class, &r.reason);
                return;
            }
            g.last_frame = Some((frame.tick, frame.t));
            now1.store(frame.t.to_bits(), Ordering::Release);
            g.ticks += 1;
            let fresh: Vec<NeighbourState> = match inbox1.lock() {
                Ok(mut b) => b.msgs.drain(..).collect(),
                Err(_) => Vec::new(),
            };
            if !fresh.is_empty() {
                if let Some(f) = g.onboard.formation_mut() {
                    f.receive(fresh);
                }
            }
            let out = g.onboard.step(&frame);
            // the anonymous formation message, on the own cell's key, before
            // the actuators (same express path: neighbours get it before the
            // plant can start the next tick)
            if let Some(nb) = &out.neighbour {
                let first = g.formation_span.map_or(frame.t, |s| s.0);
                g.formation_span = Some((first, frame.t));
                if let Some(c) = CellIndex::of(nb.p, cell_m) {
                    if let Ok(b) = encode(nb) {
                        let _ = session1
                            .put(keys1.cell_state(c), b)
                            .express(true)
                            .congestion_control(CongestionControl::Block)
                            .wait();
                    }
                    if g.cell != Some(c) {
                        g.cell = Some(c);
                        let _ = t1.send(Input::Cell(c));
                    }
                }
            }
            let msg = AgentToPlant::Actuators(Actuators {
                schema: SCHEMA_VERSION,
                id,
                tick: frame.tick,
                command: out.command,
                telemetry: out.telemetry,
            });
            let sent = encode(&msg)
                .map_err(|e| e.to_string())
                .and_then(|b| act1.put(b).wait().map_err(|e| e.to_string()));
            if let Err(e) = sent {
                let _ = t1.send(Input::Fatal(format!("sending actuators: {e}")));
                return;
            }
            if !g.joined {
                g.joined = true;
                let _ = t1.send(Input::Joined);
            }
            if frame.t >= g.next_state_t {
                g.next_state_t = frame.t + STATE_PERIOD_S - 1e-9;
                if let Some(st) = out.state {
                    if let Ok(b) = encode(&st) {
                        let _ = st1.put(b).wait();
                    }
                }
            }
        })
        .await
        .map_err(|e| anyhow!("subscribing {sensors_key}: {e}"))?;
    // Neighbour subscriptions: the callback only decodes and buffers; the
    // tick judges freshness by the messages' time stamps.
    // Messages are checked here, before buffering, so that a flood of bad
    // ones cannot push the good ones out of the buffer.
    let neighbour_cb = {
        let (inbox, limits, now_bits) = (inbox.clone(), limits.clone(), now_bits.clone());
        move |s: zenoh::sample::Sample| {
            let n = s.payload().len();
            let Ok(mut b) = inbox.lock() else { return };
            b.received += 1;
            let key = s.key_expr().as_str();
            if n > MAX_NEIGHBOUR_BYTES {
                b.malformed += 1;
                b.stats.reject(
                    key,
                    RejectClass::TooLarge,
                    &format!("neighbour message of {n} bytes"),
                );
                return;
            }
            let Some(m) = b
                .stats
                .decode::<NeighbourState>(key, &s.payload().to_bytes())
            else {
                b.malformed += 1;
                return;
            };
            let now = f64::from_bits(now_bits.load(Ordering::Acquire));
            if let Err(r) = limits.check_neighbour(&m, (!now.is_nan()).then_some(now)) {
                b.malformed += 1;
                b.stats.reject(key, r.class, &r.reason);
                return;
            }
            if b.msgs.len() >= NEIGHBOUR_BUFFER {
                b.msgs.pop_front();
                b.dropped += 1;
            }
            b.msgs.push_back(m);
        }
    };
    let mut neighbour_subs = Vec::new();
    let mut neighbour_cell: Option<CellIndex> = None;
    if args.neighbour_keys == NeighbourKeys::All {
        let key = keys.cell_state_all();
        neighbour_subs.push(
            session
                .declare_subscriber(&key)
                .callback(neighbour_cb.clone())
                .await
                .map_err(|e| anyhow!("subscribing {key}: {e}"))?,
        );
        tracing::info!(key, "neighbour keys: all-to-all");
    }
    let _token = session
        .liveliness()
        .declare_token(keys.agent_alive(args.id))
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    tracing::info!(id = args.id, vehicle = %vehicle_name, estimator = ?entry.estimator, "agent up, joining the plant");

    let join = encode(&AgentToPlant::Join(Join {
        schema: SCHEMA_VERSION,
        id: args.id,
        vehicle: vehicle_name.clone(),
    }))?;
    let mut joined = false;
    let mut plant_seen = false;
    let mut join_timer = tokio::time::interval(Duration::from_millis(100));
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let mut failure = None;

    loop {
        tokio::select! {
            _ = join_timer.tick(), if !joined => {
                actuators.put(join.clone()).await.map_err(|e| anyhow!("sending join: {e}"))?;
            }
            _ = tokio::signal::ctrl_c() => { tracing::info!("interrupted"); break; }
            _ = sigterm.recv() => { tracing::info!("terminated"); break; }
            input = rx.recv() => {
                let Some(input) = input else { break };
                match input {
                    Input::Joined => joined = true,
                    Input::Cell(c) => {
                        if args.neighbour_keys == NeighbourKeys::Local && neighbour_cell != Some(c) {
                            let mut subs = Vec::with_capacity(27);
                            for n in c.around(CellDims::Spatial) {
                                let key = keys.cell_state(n);
                                subs.push(
                                    session
                                        .declare_subscriber(&key)
                                        .callback(neighbour_cb.clone())
                                        .await
                                        .map_err(|e| anyhow!("subscribing {key}: {e}"))?,
                                );
                            }
                            // the new set is up before the old one goes: no gap
                            neighbour_subs = subs;
                            tracing::debug!(?c, "neighbour cells re-subscribed");
                            neighbour_cell = Some(c);
                        }
                    }
                    Input::Fatal(e) => { failure = Some(e); break; }
                    Input::Oversize(key, n) => {
                        let Ok(mut g) = tick.lock() else { break };
                        g.stats.reject(&key, RejectClass::TooLarge, &format!("payload of {n} bytes"));
                    }
                    Input::Command(key, bytes) => {
                        let Ok(mut g) = tick.lock() else { break };
                        if let Some(cmd) = g.stats.decode::<AgentCommand>(&key, &bytes) {
                            if let Err(r) = g.onboard.command(cmd.at_t, cmd.command) {
                                g.stats.reject(&key, r.class, &format!("command refused: {}", r.reason));
                            }
                        }
                    }
                    Input::CoordinatorAlive(alive) => coordinator_alive = alive,
                    Input::Incident(key, bytes) => {
                        let Ok(mut g) = tick.lock() else { break };
                        if let Some(inc) = g.stats.decode::<swarm_proto::operator::Incident>(&key, &bytes) {
                            if let Err(r) = limits.check_incident(&inc) {
                                g.stats.reject(&key, r.class, &format!("incident refused: {}", r.reason));
                                continue;
                            }
                            match g.onboard.incident(&inc, coordinator_alive) {
                                Ok(()) => tracing::info!(coordinator_alive, p = ?inc.p_m, "incident received"),
                                Err(e) => tracing::warn!(reason = %e, "incident not answered"),
                            }
                        }
                    }
                    Input::PlantAlive(alive) => {
                        if alive {
                            plant_seen = true;
                        } else if plant_seen {
                            let ticks = tick.lock().map(|g| g.ticks).unwrap_or(0);
                            tracing::info!(ticks, "plant left: run over");
                            break;
                        }
                    }
                }
            }
        }
    }
    drop(_sensors);
    drop(neighbour_subs);
    if let Ok(b) = inbox.lock() {
        let span = tick.lock().ok().and_then(|g| g.formation_span);
        let formation_s = span.map_or(0.0, |(a, z)| z - a);
        // machine-read by `swarm bench formation`
        tracing::info!(
            received = b.received,
            dropped = b.dropped,
            malformed = b.malformed,
            formation_s,
            cpu_s = cpu_time_s().unwrap_or(f64::NAN),
            "neighbour traffic"
        );
    }
    if let Ok(g) = tick.lock() {
        let mut all = DecodeStats::default();
        all.merge(&g.stats);
        if let Ok(b) = inbox.lock() {
            all.merge(&b.stats);
        }
        swarm_proto::codec::log_rejections(&all);
        tracing::info!(
            dropped = g.onboard.dropped_commands(),
            "queued commands dropped by stop-class commands over the run"
        );
        if let Some(f) = g.onboard.filter_stats() {
            tracing::info!(
                mocap_fused = f.mocap.fused,
                mocap_rejected_gate = f.mocap.rejected_gate,
                gps_fused = f.gps.fused,
                gps_rejected_gate = f.gps.rejected_gate,
                baro_fused = f.baro.fused,
                baro_rejected_gate = f.baro.rejected_gate,
                replays = f.replays,
                "estimator stats"
            );
        }
    }
    drop(_token);
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing session: {e}"))?;
    match failure {
        Some(e) => bail!(e),
        None => Ok(()),
    }
}
