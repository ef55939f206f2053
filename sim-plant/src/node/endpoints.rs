//! The plant's Zenoh endpoints and output files: what the node reads
//! (actuators, agent liveliness, control queries, forwarded into one
//! channel) and where it writes (sensor frames, events, the clock,
//! `telemetry.csv`, `events.jsonl`).

use anyhow::{anyhow, Context, Result};
use std::collections::HashMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use swarm_proto::keys::Keys;
use swarm_proto::plant::PlantReport;
use swarm_proto::plausible::MAX_ACTUATOR_BYTES;
use tokio::sync::mpsc;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::Session;

use crate::plant::TELEMETRY_HEADER;

/// What the node's callbacks forward (they stay short and non-blocking).
pub enum Input {
    /// A payload on an agent's actuators key.
    Actuators(String, Vec<u8>),
    /// A payload on `key` of this many bytes, too large to be looked at.
    Oversize(String, usize),
    /// An agent's liveliness token appeared (`true`) or went away.
    Alive(u32, bool),
    /// A query on the plant's control key.
    Control(Query),
}

/// The declared publishers, subscribers and the liveliness token.
pub struct Endpoints {
    pub session: Session,
    pub clock: Publisher<'static>,
    pub events: Publisher<'static>,
    /// One sensor-frame publisher per scenario vehicle.
    pub sensors: HashMap<u32, Publisher<'static>>,
    pub token: LivelinessToken,
    _actuators: Subscriber<()>,
    _alive: Subscriber<()>,
    _control: Queryable<()>,
}

impl Endpoints {
    /// Declare every endpoint of the plant on `session`; inputs go to `tx`.
    pub async fn declare(
        session: Session,
        keys: &Keys,
        vehicle_ids: impl Iterator<Item = u32>,
        tx: mpsc::UnboundedSender<Input>,
    ) -> Result<Self> {
        let t1 = tx.clone();
        let _actuators = session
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
        let (t2, keys2) = (tx.clone(), keys.clone());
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
        let _control = session
            .declare_queryable(keys.plant_control())
            .callback(move |q| {
                let _ = tx.send(Input::Control(q));
            })
            .await
            .map_err(|e| anyhow!("declaring the control queryable: {e}"))?;
        let clock = session
            .declare_publisher(keys.plant_clock())
            .await
            .map_err(|e| anyhow!("declaring the clock publisher: {e}"))?;
        let events = session
            .declare_publisher(keys.plant_events())
            .await
            .map_err(|e| anyhow!("declaring the events publisher: {e}"))?;
        let mut sensors = HashMap::new();
        for id in vehicle_ids {
            let p = session
                .declare_publisher(keys.agent_sensors(id))
                .congestion_control(CongestionControl::Block)
                .express(true)
                .await
                .map_err(|e| anyhow!("declaring sensor publisher: {e}"))?;
            sensors.insert(id, p);
        }
        let token = session
            .liveliness()
            .declare_token(keys.plant_alive())
            .await
            .map_err(|e| anyhow!("declaring liveliness: {e}"))?;
        Ok(Self {
            session,
            clock,
            events,
            sensors,
            token,
            _actuators,
            _alive,
            _control,
        })
    }
}

/// `telemetry.csv`, `events.jsonl` and `report.json` of the run folder
/// (none without `--out`).
pub struct OutFiles {
    dir: Option<PathBuf>,
    pub telemetry: Option<BufWriter<File>>,
    pub events: Option<BufWriter<File>>,
}

impl OutFiles {
    /// Create the folder and both files, the telemetry header written.
    pub fn create(dir: Option<&Path>) -> Result<Self> {
        let Some(d) = dir else {
            return Ok(Self {
                dir: None,
                telemetry: None,
                events: None,
            });
        };
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
        let path = d.join("telemetry.csv");
        let f = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut telemetry = BufWriter::new(f);
        writeln!(telemetry, "{TELEMETRY_HEADER}")?;
        let events = BufWriter::new(File::create(d.join("events.jsonl"))?);
        Ok(Self {
            dir: Some(d.to_path_buf()),
            telemetry: Some(telemetry),
            events: Some(events),
        })
    }

    pub fn flush(&mut self) -> Result<()> {
        for w in [&mut self.telemetry, &mut self.events]
            .into_iter()
            .flatten()
        {
            w.flush()?;
        }
        Ok(())
    }

    /// Write the run's final report as `report.json`.
    pub fn write_report(&self, r: &PlantReport) -> Result<()> {
        if let Some(d) = &self.dir {
            std::fs::write(d.join("report.json"), serde_json::to_string_pretty(r)?)?;
        }
        Ok(())
    }
}
