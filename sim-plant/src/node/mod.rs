//! The plant's runtime shell: owns simulation time and runs the lockstep
//! loop of the pure [`Plant`] over Zenoh (see [`crate::lockstep`]).
//!
//! Per control tick: publish one sensor frame
//! ([`SensorFrame`](swarm_proto::plant_to_agent::SensorFrame)) per member
//! agent, wait for every member's actuators
//! ([`Actuators`](swarm_proto::agent_to_plant::Actuators)) for that tick (or
//! the deadline), then hand
//! the commands to [`Plant::tick`], which scores and logs the tick and
//! advances the physics `physics_hz / control_hz` RK4 steps with the
//! commands held, sampling the sensors at every physics step.
//! `--rate max` runs as fast as the barrier allows; `--rate F` paces the
//! same loop to F times the wall clock: after each tick the loop waits until
//! that tick's simulation time is due (`t / F` after the first tick). Every
//! member gets the same deadline (`sim.tick_timeout_ms`) at any pace, so the
//! pace never changes what is simulated: a slow agent makes a paced run fall
//! behind the wall clock (its `realtime_factor` shows it), never miss ticks.
//!
//! A robot lost without the scenario asking for it (its agent's liveliness
//! went away outside a `kill_agents` step, or it missed
//! [`Barrier::drop_after`] consecutive deadlines) no longer holds up the
//! barrier and stays in the world ([`Plant::lose`]); the healthy agents'
//! lockstep goes on, and the report lists it in `lost_agents`.

mod departures;
mod endpoints;
mod inputs;

use crate::lockstep::Barrier;
use crate::plant::{load_vehicle_specs, Plant, PlantOptions, TickInput, TickOut};
use anyhow::{anyhow, bail, Result};
use departures::AskedDepartures;
use endpoints::{Endpoints, Input, OutFiles};
use std::collections::{BTreeMap, HashMap};
use std::io::Write;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_core::pacing::Rate;
use swarm_core::scenario::Scenario;
use swarm_core::vehicle::default_vehicle_dir;
use swarm_net::NetArgs;
use swarm_proto::agent_to_plant::{ActuatorCommand, Telemetry};
use swarm_proto::keys::Keys;
use swarm_proto::plant::{Clock, PlantEvent, PlantReport};
use swarm_proto::{encode, DecodeStats, SCHEMA_VERSION};
use tokio::sync::mpsc;

/// Wait for the scenario's agents to join before the first tick, wall s.
const JOIN_TIMEOUT_S: f64 = 60.0;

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

/// The plant and the shell's own state: the barrier, the answers of the
/// open tick, the message statistics and the latency sample.
struct Node {
    plant: Plant,
    keys: Keys,
    io: Endpoints,
    files: OutFiles,
    rx: mpsc::UnboundedReceiver<Input>,
    barrier: Barrier<ActuatorCommand>,
    /// Telemetry of the answers to the open tick.
    answers: BTreeMap<u32, Telemetry>,
    stats: DecodeStats,
    /// Sensor frame sent → actuators received, per answered tick, µs.
    sent_at: HashMap<u32, Instant>,
    latencies_us: Vec<f64>,
    /// Every agent tick's compute time the agents reported, wall µs.
    compute_us: Vec<f64>,
    /// The departures the scenario's `kill_agents` steps ask for.
    asked: AskedDepartures,
    stop_requested: bool,
    pending_stop: Vec<zenoh::query::Query>,
    /// Wall time the node came up (mid-run reports count from it).
    started: Instant,
}

pub async fn run(args: RunArgs) -> Result<PlantReport> {
    let rate = Rate::parse(&args.rate).map_err(|e| anyhow!(e))?;
    let scenario = Scenario::load(&args.scenario)?;
    let vdir = args.vehicles.clone().unwrap_or_else(default_vehicle_dir);
    let specs = load_vehicle_specs(&scenario, &vdir)?;
    let plant = Plant::new(&scenario, &specs, PlantOptions::default())?;
    let files = OutFiles::create(args.out.as_deref())?;
    let keys = args.net.keys()?;
    let session = args.net.open("plant").await?;
    let (tx, rx) = mpsc::unbounded_channel::<Input>();
    let io = Endpoints::declare(session, &keys, plant.vehicle_ids(), tx).await?;
    let sim = &scenario.sim;
    tracing::info!(
        vehicles = plant.vehicle_ids().count(),
        physics_hz = sim.physics_hz,
        control_hz = sim.control_hz,
        ?rate,
        "plant up, waiting for agents"
    );
    let mut node = Node {
        plant,
        keys,
        io,
        files,
        rx,
        barrier: Barrier::new(50),
        answers: BTreeMap::new(),
        stats: DecodeStats::default(),
        sent_at: HashMap::new(),
        latencies_us: Vec::new(),
        compute_us: Vec::new(),
        asked: AskedDepartures::of(&scenario),
        stop_requested: false,
        pending_stop: Vec::new(),
        started: Instant::now(),
    };
    node.wait_for_agents(scenario.vehicles.iter().filter(|v| v.spawn).count())
        .await?;
    node.plant.start();
    let run_wall_start = Instant::now();
    let tick_timeout = Duration::from_millis(sim.tick_timeout_ms);
    let mut next_clock_t = 0.0;
    while node.plant.running() && !node.stop_requested {
        // drain whatever arrived
        while let Ok(input) = node.rx.try_recv() {
            node.handle(input).await;
        }
        node.send_frames().await?;
        node.collect_answers(tick_timeout).await?;
        let out = node.close_tick();
        node.write(out).await?;
        let (t, tick) = (node.plant.time(), node.plant.current_tick());
        pace(rate, run_wall_start, t).await;
        if t >= next_clock_t {
            next_clock_t = t + 0.1;
            let agents = node.barrier.ids();
            let c = Clock {
                schema: SCHEMA_VERSION,
                t,
                tick,
                agents,
            };
            let _ = node.io.clock.put(encode(&c)?).await;
        }
    }
    node.finish(run_wall_start).await
}

impl Node {
    /// Start-up: wait until `expected` agents have joined (or the join
    /// timeout passed with at least one).
    async fn wait_for_agents(&mut self, expected: usize) -> Result<()> {
        let join_deadline = Instant::now() + Duration::from_secs_f64(JOIN_TIMEOUT_S);
        loop {
            if self.barrier.len() >= expected {
                break;
            }
            if Instant::now() > join_deadline {
                if self.barrier.is_empty() {
                    bail!("no agent joined within {JOIN_TIMEOUT_S} s");
                }
                let joined = self.barrier.len();
                tracing::warn!(joined, expected, "starting without every agent");
                break;
            }
            match tokio::time::timeout(Duration::from_millis(200), self.rx.recv()).await {
                Ok(Some(input)) => self.handle(input).await,
                Ok(None) => bail!("input channel closed"),
                Err(_) => {}
            }
        }
        tracing::info!(
            agents = self.barrier.len(),
            "all agents in: simulation starts"
        );
        Ok(())
    }

    /// Publish the open tick's sensor frame to every member.
    async fn send_frames(&mut self) -> Result<()> {
        self.answers.clear();
        for frame in self.plant.frames(self.barrier.ids()) {
            let Some(publisher) = self.io.sensors.get(&frame.id) else {
                continue;
            };
            let bytes = encode(&frame)?;
            self.sent_at.insert(frame.id, Instant::now());
            publisher
                .put(bytes)
                .await
                .map_err(|e| anyhow!("publishing sensors: {e}"))?;
        }
        Ok(())
    }

    /// The barrier: every member gets the full tick deadline whatever the
    /// pace, so the pace never changes the run.
    async fn collect_answers(&mut self, tick_timeout: Duration) -> Result<()> {
        let tick = self.plant.current_tick();
        let deadline = tokio::time::Instant::now() + tick_timeout;
        while !self.barrier.complete(tick) {
            match tokio::time::timeout_at(deadline, self.rx.recv()).await {
                Ok(Some(input)) => self.handle(input).await,
                Ok(None) => bail!("input channel closed"),
                Err(_) => break,
            }
        }
        Ok(())
    }

    /// Close the barrier and run the plant's tick on what it holds; a
    /// member that stopped answering (suspended by the barrier) is lost.
    fn close_tick(&mut self) -> TickOut {
        let tick = self.plant.current_tick();
        let missed = self.barrier.close(tick);
        if !missed.is_empty() {
            tracing::debug!(tick, ?missed, "deadline missed");
        }
        let mut lost_events = Vec::new();
        for &id in &missed {
            if self.barrier.member(id).is_some_and(|m| m.suspended) {
                if let Some(e) = self.plant.lose(id, false) {
                    tracing::error!(id, tick, "robot lost: its agent stopped answering");
                    lost_events.push(e);
                }
            }
        }
        let input = TickInput {
            commands: self.barrier.commands().map(|(id, c)| (id, *c)).collect(),
            telemetry: std::mem::take(&mut self.answers),
            missed,
        };
        let mut out = self.plant.tick(&input);
        lost_events.append(&mut out.events);
        out.events = lost_events;
        out
    }

    /// Write the tick's telemetry rows, publish and log its events.
    async fn write(&mut self, out: TickOut) -> Result<()> {
        if let Some(w) = self.files.telemetry.as_mut() {
            for row in &out.rows {
                writeln!(w, "{row}")?;
            }
        }
        for e in &out.events {
            tracing::info!(event = ?e.event, t = e.t, "plant event");
            self.publish_event(e).await;
        }
        Ok(())
    }

    async fn publish_event(&mut self, e: &PlantEvent) {
        if let Some(w) = self.files.events.as_mut() {
            if let Ok(line) = serde_json::to_string(e) {
                let _ = writeln!(w, "{line}");
            }
        }
        if let Ok(bytes) = encode(e) {
            let _ = self.io.events.put(bytes).await;
        }
    }

    /// The final report: answer the stop requests, flush the files, write
    /// `report.json`, close the session.
    async fn finish(mut self, run_wall_start: Instant) -> Result<PlantReport> {
        let mut r = self.plant.report(true);
        r.wall_time_s = run_wall_start.elapsed().as_secs_f64();
        r.malformed = self.stats.total();
        r.latency_us = percentiles(&mut self.latencies_us);
        r.tick_compute_us = percentiles(&mut self.compute_us);
        r.rejected = self.stats.by_class();
        r.clamped_commands = self.plant.clamped_commands();
        swarm_proto::codec::log_rejections(&self.stats);
        if r.clamped_commands > 0 {
            let clamped_commands = r.clamped_commands;
            tracing::warn!(
                clamped_commands,
                "actuator commands clamped to their vehicle's limits"
            );
        }
        for q in std::mem::take(&mut self.pending_stop) {
            reply(q, &r).await;
        }
        self.files.flush()?;
        self.files.write_report(&r)?;
        tracing::info!(
            sim_time_s = r.sim_time_s,
            wall_time_s = r.wall_time_s,
            missed = r.missed_ticks,
            collisions = r.collisions,
            "run complete"
        );
        drop(self.io.token);
        self.io
            .session
            .close()
            .await
            .map_err(|e| anyhow!("closing session: {e}"))?;
        Ok(r)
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
