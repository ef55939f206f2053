//! The agent's runtime shell: tokio + Zenoh around the vehicle's onboard
//! software ([`crate::vehicle_onboard::VehicleSoftware`]: the multirotor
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
use crate::planner::PlannerPort;
use crate::vehicle_onboard::{self, TickOutput, VehicleSoftware};
use anyhow::{anyhow, bail, Context, Result};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarm_core::scenario::{Scenario, VehicleEntry};
use swarm_core::vehicle::{default_vehicle_dir, VehicleSpec};
use swarm_net::NetArgs;
use swarm_proto::agent_to_agent::NeighbourState;
use swarm_proto::agent_to_plant::{Actuators, AgentToPlant, Join};
use swarm_proto::keys::{CellDims, CellIndex, Keys};
use swarm_proto::operator::AgentCommand;
use swarm_proto::plant_to_agent::SensorFrame;
use swarm_proto::plausible::{self, MAX_FRAME_BYTES};
use swarm_proto::{encode, DecodeStats, RejectClass, SCHEMA_VERSION};
use tokio::sync::mpsc;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait};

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
    onboard: Box<dyn VehicleSoftware>,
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
    /// Wall time of the last tick, from its sensor frame's arrival in the
    /// callback to its actuator publication returning, µs (sent with the
    /// next answer as `last_tick_compute_us`).
    last_compute_us: Option<f64>,
    /// The planner worker beside the loop.
    planner: PlannerPort,
}

impl Tick {
    fn new(onboard: Box<dyn VehicleSoftware>, plan_wait: Duration) -> Self {
        Self {
            onboard,
            planner: PlannerPort::new(plan_wait),
            stats: DecodeStats::default(),
            joined: false,
            next_state_t: f64::NEG_INFINITY,
            ticks: 0,
            cell: None,
            formation_span: None,
            last_frame: None,
            last_compute_us: None,
        }
    }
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

/// What [`run`] builds from the command line before it opens the network.
struct Setup {
    entry: VehicleEntry,
    vehicle_name: String,
    limits: Arc<CommandLimits>,
    onboard: Box<dyn VehicleSoftware>,
    /// `[planning] lockstep_wait_max_s`.
    plan_wait: Duration,
}

impl Setup {
    fn load(args: &AgentArgs) -> Result<Self> {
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
        let limits = Arc::new(CommandLimits::new(
            &scenario,
            match &spec {
                VehicleSpec::Multirotor(m) => Some(m),
                _ => None,
            },
        ));
        let onboard = vehicle_onboard::for_vehicle(&scenario, &entry, spec)
            .map_err(|e| anyhow!("agent {}: building the onboard software: {e}", args.id))?;
        Ok(Self {
            entry,
            vehicle_name,
            limits,
            onboard,
            plan_wait: Duration::from_secs_f64(scenario.planning.lockstep_wait_max_s),
        })
    }
}

/// The subscribers that only forward to the event loop: commands (own and
/// broadcast), the plant's and the coordinator's liveliness, incidents.
async fn declare_inputs(
    session: &Session,
    keys: &Keys,
    id: u32,
    tx: &mpsc::UnboundedSender<Input>,
) -> Result<Vec<Subscriber<()>>> {
    let mut subs = Vec::new();
    for key in [keys.agent_command(id), keys.broadcast_command()] {
        let t2 = tx.clone();
        let k2 = key.clone();
        subs.push(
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
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.plant_alive())
            .history(true)
            .callback(move |s| {
                let _ = t3.send(Input::PlantAlive(s.kind() == SampleKind::Put));
            })
            .await
            .map_err(|e| anyhow!("watching plant liveliness: {e}"))?,
    );
    let t4 = tx.clone();
    subs.push(
        session
            .liveliness()
            .declare_subscriber(keys.coordinator_alive())
            .history(true)
            .callback(move |s| {
                let _ = t4.send(Input::CoordinatorAlive(s.kind() == SampleKind::Put));
            })
            .await
            .map_err(|e| anyhow!("watching coordinator liveliness: {e}"))?,
    );
    let (t5, incident_key) = (tx.clone(), keys.incident());
    let k5 = incident_key.clone();
    subs.push(
        session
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
            .map_err(|e| anyhow!("subscribing {incident_key}: {e}"))?,
    );
    Ok(subs)
}

/// The lockstep's critical path: the sensor-frame subscriber's callback
/// decodes and checks the frame, steps the onboard software, and publishes
/// the formation message, the actuators and (at [`STATE_PERIOD_S`]) the
/// state. It is a few tens of µs of pure computation, and running it in the
/// callback saves a thread hand-off.
struct SensorPath {
    id: u32,
    key: String,
    tick: Arc<Mutex<Tick>>,
    inbox: Arc<Mutex<NeighbourInbox>>,
    /// Simulation time of the last accepted frame (f64 bits; NaN: none yet).
    now_bits: Arc<AtomicU64>,
    session: Session,
    keys: Keys,
    actuators: Arc<Publisher<'static>>,
    state_pub: Publisher<'static>,
    tx: mpsc::UnboundedSender<Input>,
    /// Side of the neighbour cells, m.
    cell_m: f64,
}

impl SensorPath {
    fn on_sample(&self, s: &Sample) {
        let received = Instant::now();
        let Ok(mut g) = self.tick.lock() else { return };
        let Some(frame) = self.accept(&mut g, s) else {
            return;
        };
        g.last_frame = Some((frame.tick, frame.t));
        self.now_bits.store(frame.t.to_bits(), Ordering::Release);
        g.ticks += 1;
        let fresh: Vec<NeighbourState> = match self.inbox.lock() {
            Ok(mut b) => b.msgs.drain(..).collect(),
            Err(_) => Vec::new(),
        };
        if !fresh.is_empty() {
            if let Some(f) = g.onboard.formation_mut() {
                f.receive(fresh);
            }
        }
        let g = &mut *g;
        g.planner.before_step(g.onboard.as_mut(), frame.t);
        let out = g.onboard.step(&frame);
        g.planner.after_step(g.onboard.as_mut());
        self.publish(g, &frame, out, received);
    }

    /// The frame in `s` if it is small enough, decodes, is for this robot,
    /// is plausible and comes after the last one; else counted as refused.
    fn accept(&self, g: &mut Tick, s: &Sample) -> Option<SensorFrame> {
        let key = &self.key;
        if s.payload().len() > MAX_FRAME_BYTES {
            let n = s.payload().len();
            g.stats.reject(
                key,
                RejectClass::TooLarge,
                &format!("sensor frame of {n} bytes"),
            );
            return None;
        }
        let bytes = s.payload().to_bytes();
        let frame = g.stats.decode::<SensorFrame>(key, &bytes)?;
        let id = self.id;
        let checked = if frame.id != id {
            Err(plausible::Refusal::new(
                RejectClass::WrongId,
                format!("sensor frame for id {} on agent {id}'s key", frame.id),
            ))
        } else {
            plausible::sensor_frame(&frame).and_then(|()| check_frame_order(g.last_frame, &frame))
        };
        if let Err(r) = checked {
            g.stats.reject(key, r.class, &r.reason);
            return None;
        }
        Some(frame)
    }

    /// Publish the tick's messages; the tick's compute time runs from
    /// `received` (the frame's arrival) to the actuators' publication.
    fn publish(&self, g: &mut Tick, frame: &SensorFrame, out: TickOutput, received: Instant) {
        // the anonymous formation message, on the own cell's key, before
        // the actuators (same express path: neighbours get it before the
        // plant can start the next tick)
        if let Some(nb) = &out.neighbour {
            let first = g.formation_span.map_or(frame.t, |s| s.0);
            g.formation_span = Some((first, frame.t));
            if let Some(c) = CellIndex::of(nb.p, self.cell_m) {
                if let Ok(b) = encode(nb) {
                    let _ = self
                        .session
                        .put(self.keys.cell_state(c), b)
                        .express(true)
                        .congestion_control(CongestionControl::Block)
                        .wait();
                }
                if g.cell != Some(c) {
                    g.cell = Some(c);
                    let _ = self.tx.send(Input::Cell(c));
                }
            }
        }
        let msg = AgentToPlant::Actuators(Actuators {
            schema: SCHEMA_VERSION,
            id: self.id,
            tick: frame.tick,
            command: out.command,
            telemetry: out.telemetry,
            last_tick_compute_us: g.last_compute_us,
        });
        let sent = encode(&msg)
            .map_err(|e| e.to_string())
            .and_then(|b| self.actuators.put(b).wait().map_err(|e| e.to_string()));
        g.last_compute_us = Some(received.elapsed().as_secs_f64() * 1e6);
        if let Err(e) = sent {
            let _ = self
                .tx
                .send(Input::Fatal(format!("sending actuators: {e}")));
            return;
        }
        if !g.joined {
            g.joined = true;
            let _ = self.tx.send(Input::Joined);
        }
        if frame.t >= g.next_state_t {
            g.next_state_t = frame.t + STATE_PERIOD_S - 1e-9;
            if let Some(st) = out.state {
                if let Ok(b) = encode(&st) {
                    let _ = self.state_pub.put(b).wait();
                }
            }
        }
    }
}

/// The neighbour subscribers' callback: it only checks, decodes and
/// buffers; the tick judges freshness by the messages' time stamps.
/// Messages are checked here, before buffering, so that a flood of bad ones
/// cannot push the good ones out of the buffer.
#[derive(Clone)]
struct NeighbourFilter {
    inbox: Arc<Mutex<NeighbourInbox>>,
    limits: Arc<CommandLimits>,
    now_bits: Arc<AtomicU64>,
}

impl NeighbourFilter {
    fn on_sample(&self, s: &Sample) {
        let n = s.payload().len();
        let Ok(mut b) = self.inbox.lock() else { return };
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
        let now = f64::from_bits(self.now_bits.load(Ordering::Acquire));
        if let Err(r) = self
            .limits
            .check_neighbour(&m, (!now.is_nan()).then_some(now))
        {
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

    async fn subscribe(&self, session: &Session, key: &str) -> Result<Subscriber<()>> {
        let f = self.clone();
        session
            .declare_subscriber(key)
            .callback(move |s| f.on_sample(&s))
            .await
            .map_err(|e| anyhow!("subscribing {key}: {e}"))
    }
}

/// What the event loop does after an input.
enum Flow {
    Continue,
    Stop,
    Fail(String),
}

/// The agent's event loop: everything but the sensor path (commands,
/// incidents, liveliness, the neighbour cells to listen to).
struct EventLoop {
    session: Session,
    keys: Keys,
    neighbour_keys: NeighbourKeys,
    filter: NeighbourFilter,
    neighbour_subs: Vec<Subscriber<()>>,
    neighbour_cell: Option<CellIndex>,
    tick: Arc<Mutex<Tick>>,
    limits: Arc<CommandLimits>,
    coordinator_alive: bool,
    plant_seen: bool,
    joined: bool,
}

impl EventLoop {
    async fn handle(&mut self, input: Input) -> Result<Flow> {
        match input {
            Input::Joined => self.joined = true,
            Input::Cell(c) => self.follow_cell(c).await?,
            Input::Fatal(e) => return Ok(Flow::Fail(e)),
            Input::Oversize(key, n) => {
                let Ok(mut g) = self.tick.lock() else {
                    return Ok(Flow::Stop);
                };
                g.stats.reject(
                    &key,
                    RejectClass::TooLarge,
                    &format!("payload of {n} bytes"),
                );
            }
            Input::Command(key, bytes) => {
                let Ok(mut g) = self.tick.lock() else {
                    return Ok(Flow::Stop);
                };
                if let Some(cmd) = g.stats.decode::<AgentCommand>(&key, &bytes) {
                    if let Err(r) = g.onboard.command(cmd.at_t, cmd.command) {
                        g.stats
                            .reject(&key, r.class, &format!("command refused: {}", r.reason));
                    }
                }
            }
            Input::CoordinatorAlive(alive) => self.coordinator_alive = alive,
            Input::Incident(key, bytes) => return Ok(self.incident(&key, &bytes)),
            Input::PlantAlive(alive) => {
                if alive {
                    self.plant_seen = true;
                } else if self.plant_seen {
                    let ticks = self.tick.lock().map(|g| g.ticks).unwrap_or(0);
                    tracing::info!(ticks, "plant left: run over");
                    return Ok(Flow::Stop);
                }
            }
        }
        Ok(Flow::Continue)
    }

    /// The robot is now in cell `c`: listen to the cells around it.
    async fn follow_cell(&mut self, c: CellIndex) -> Result<()> {
        if self.neighbour_keys == NeighbourKeys::Local && self.neighbour_cell != Some(c) {
            let mut subs = Vec::with_capacity(27);
            for n in c.around(CellDims::Spatial) {
                let key = self.keys.cell_state(n);
                subs.push(self.filter.subscribe(&self.session, &key).await?);
            }
            // the new set is up before the old one goes: no gap
            self.neighbour_subs = subs;
            tracing::debug!(?c, "neighbour cells re-subscribed");
            self.neighbour_cell = Some(c);
        }
        Ok(())
    }

    fn incident(&mut self, key: &str, bytes: &[u8]) -> Flow {
        let Ok(mut g) = self.tick.lock() else {
            return Flow::Stop;
        };
        if let Some(inc) = g
            .stats
            .decode::<swarm_proto::operator::Incident>(key, bytes)
        {
            if let Err(r) = self.limits.check_incident(&inc) {
                g.stats
                    .reject(key, r.class, &format!("incident refused: {}", r.reason));
                return Flow::Continue;
            }
            match g.onboard.incident(&inc, self.coordinator_alive) {
                Ok(()) => tracing::info!(
                    coordinator_alive = self.coordinator_alive,
                    p = ?inc.p_m,
                    "incident received"
                ),
                Err(e) => tracing::warn!(reason = %e, "incident not answered"),
            }
        }
        Flow::Continue
    }
}

/// The run's figures logged at exit (the neighbour traffic line is
/// machine-read by `swarm bench formation`).
fn log_run_stats(tick: &Mutex<Tick>, inbox: &Mutex<NeighbourInbox>) {
    if let Ok(b) = inbox.lock() {
        let span = tick.lock().ok().and_then(|g| g.formation_span);
        let formation_s = span.map_or(0.0, |(a, z)| z - a);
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
        if let Some(s) = g.planner.stats() {
            tracing::info!(
                submitted = s.submitted,
                taken_effect_or_refused = s.collected,
                missed = s.missed,
                superseded = s.superseded,
                compute_max_ms = s.compute_max_us / 1e3,
                wait_max_ms = s.wait_max_us / 1e3,
                "planner stats"
            );
        }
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
}

pub async fn run(args: AgentArgs) -> Result<()> {
    let setup = Setup::load(&args)?;
    let now_bits = Arc::new(AtomicU64::new(f64::NAN.to_bits()));
    let keys = args.net.keys()?;
    let session = args.net.open(&format!("agent-{}", args.id)).await?;
    let (tx, mut rx) = mpsc::unbounded_channel::<Input>();
    let _inputs = declare_inputs(&session, &keys, args.id, &tx).await?;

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
    let actuators = Arc::new(actuators);

    let cell_m = setup.onboard.formation().map_or(
        swarm_formation::FormationConfig::default().sensing_range_m,
        |f| f.config().sensing_range_m,
    );
    let tick = Arc::new(Mutex::new(Tick::new(setup.onboard, setup.plan_wait)));
    let inbox = Arc::new(Mutex::new(NeighbourInbox::default()));
    let sensors_key = keys.agent_sensors(args.id);
    let path = SensorPath {
        id: args.id,
        key: sensors_key.clone(),
        tick: tick.clone(),
        inbox: inbox.clone(),
        now_bits: now_bits.clone(),
        session: session.clone(),
        keys: keys.clone(),
        actuators: actuators.clone(),
        state_pub,
        tx: tx.clone(),
        cell_m,
    };
    let sensors = session
        .declare_subscriber(&sensors_key)
        .callback(move |s| path.on_sample(&s))
        .await
        .map_err(|e| anyhow!("subscribing {sensors_key}: {e}"))?;
    let filter = NeighbourFilter {
        inbox: inbox.clone(),
        limits: setup.limits.clone(),
        now_bits,
    };
    let mut events = EventLoop {
        session: session.clone(),
        keys: keys.clone(),
        neighbour_keys: args.neighbour_keys,
        filter,
        neighbour_subs: Vec::new(),
        neighbour_cell: None,
        tick: tick.clone(),
        limits: setup.limits,
        coordinator_alive: false,
        plant_seen: false,
        joined: false,
    };
    if args.neighbour_keys == NeighbourKeys::All {
        let key = keys.cell_state_all();
        events
            .neighbour_subs
            .push(events.filter.subscribe(&session, &key).await?);
        tracing::info!(key, "neighbour keys: all-to-all");
    }
    let token = session
        .liveliness()
        .declare_token(keys.agent_alive(args.id))
        .await
        .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
    tracing::info!(id = args.id, vehicle = %setup.vehicle_name, estimator = ?setup.entry.estimator, "agent up, joining the plant");

    let join = encode(&AgentToPlant::Join(Join {
        schema: SCHEMA_VERSION,
        id: args.id,
        vehicle: setup.vehicle_name.clone(),
    }))?;
    let mut join_timer = tokio::time::interval(Duration::from_millis(100));
    let mut sigterm = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        .context("installing the SIGTERM handler")?;
    let mut failure = None;
    loop {
        tokio::select! {
            _ = join_timer.tick(), if !events.joined => {
                actuators.put(join.clone()).await.map_err(|e| anyhow!("sending join: {e}"))?;
            }
            _ = tokio::signal::ctrl_c() => { tracing::info!("interrupted"); break; }
            _ = sigterm.recv() => { tracing::info!("terminated"); break; }
            input = rx.recv() => {
                let Some(input) = input else { break };
                match events.handle(input).await? {
                    Flow::Continue => {}
                    Flow::Stop => break,
                    Flow::Fail(e) => { failure = Some(e); break; }
                }
            }
        }
    }
    drop(sensors);
    drop(events);
    log_run_stats(&tick, &inbox);
    drop(token);
    session
        .close()
        .await
        .map_err(|e| anyhow!("closing session: {e}"))?;
    match failure {
        Some(e) => bail!(e),
        None => Ok(()),
    }
}
