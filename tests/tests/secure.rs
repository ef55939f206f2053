//! The secured deployment end to end (CONTRACT "Secured deployment",
//! docs/SECURITY.md). `swarm keys init`, then `swarm up --secure` of
//! `hover-six` (six crazyflies hovering at 1 m, the coordinator up, paced
//! at real time so that they hover while the test acts), and from outside
//! the swarm, while they hover:
//!
//! 1. a client without a certificate, and one whose certificate another
//!    authority signed, cannot open a session to the router;
//! 2. a client with `agent-3`'s identity, and one with a certificate of the
//!    right authority whose common name no rule names, each publish a
//!    broadcast `land`, a state under `agent/5/` at a marker position, a
//!    sensor frame for robot 0, and declare the coordinator's CAPT
//!    queryable answering garbage. None of it has any effect: no robot
//!    leaves its hover (telemetry) or lands (plant events), no reader sees
//!    the marker, no receiver refuses anything (nothing forged reached
//!    one), the forged queryables get no query, and the operator's CAPT
//!    query has exactly one reply, the real coordinator's, certified;
//! 3. the Python example in `--secure` mode (operator identity) reads the
//!    state of every agent and gets the CAPT reply;
//! 4. `swarm land --secure` (operator) lands every robot; the run ends ok
//!    with 0 collisions.
//!
//! The Zenoh clients of the test are configured with the standard Zenoh TLS
//! settings (as any outside client would be), not with the swarm's own
//! session code.

use anyhow::{anyhow, bail, ensure, Context, Result};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use swarm_proto::agent_state::AgentState;
use swarm_proto::codec::decode_unversioned;
use swarm_proto::coordinator::{CaptReply, CaptRequest};
use swarm_proto::keys::Keys;
use swarm_proto::operator::{AgentCommand, CommandKind};
use swarm_proto::plant::{Clock, EventKind, PlantEvent};
use swarm_proto::plant_to_agent::{ImuSample, MocapSample, SensorFrame};
use swarm_proto::{decode, encode, SCHEMA_VERSION};
use swarm_tests::python::{python_with_requirements, skip_python, SKIP_PYTHON};
use swarm_tests::*;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, QueryTarget};
use zenoh::sample::Locality;
use zenoh::{Session, Wait};

/// Robots of `hover-six`.
const AGENTS: u32 = 6;
/// Simulation time of the scenario, s.
const DURATION_S: f64 = 22.0;
/// The robots hover from the end of their take-off (0.5 s + 2 s); the
/// forgeries start once they have settled, sim s.
const FORGE_FROM_S: f64 = 3.5;
/// Hover height of the scenario and the band a hovering robot stays in, m.
const HOVER_Z_M: f64 = 1.0;
const HOVER_BAND_M: f64 = 0.05;
/// Simulation time given to any forged message to take effect before the
/// checks, s.
const SETTLE_S: f64 = 2.0;
/// The position of the forged state of agent 5, m.
const MARKER: [f64; 3] = [99.0, 99.0, 99.0];
/// Descent of the operator's land, s.
const LAND_S: f64 = 2.0;
/// The operator's land must leave this much simulation time to touch down
/// and rest before the end, s.
const LAND_MARGIN_S: f64 = 5.0;
/// Height under which a robot is on the ground, m (agents report `landed`
/// under 0.03 m estimated height).
const ON_GROUND_M: f64 = 0.05;
/// A forged queryable's answer.
const GARBAGE: &[u8] = b"\xc1 not a CAPT reply";

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

/// A Zenoh client of one router over TLS, with the standard settings
/// (`transport/link/tls/...`): trusting `ca`; presenting `identity`
/// (certificate, private key) with mutual TLS, or no certificate at all.
fn tls_client(
    endpoint: &str,
    ca: &Path,
    identity: Option<(&Path, &Path)>,
) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let mut set = |key: &str, value: String| {
        c.insert_json5(key, &value)
            .map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"))
    };
    let path = |p: &Path| format!("{:?}", p.display().to_string());
    set("mode", "\"client\"".into())?;
    set("connect/endpoints", format!("[{endpoint:?}]"))?;
    set("listen/endpoints", "[]".into())?;
    set("scouting/multicast/enabled", "false".into())?;
    set("connect/timeout_ms", "3000".into())?;
    set("transport/link/tls/root_ca_certificate", path(ca))?;
    match identity {
        Some((cert, key)) => {
            set("transport/link/tls/enable_mtls", "true".into())?;
            set("transport/link/tls/connect_certificate", path(cert))?;
            set("transport/link/tls/connect_private_key", path(key))?;
        }
        None => set("transport/link/tls/enable_mtls", "false".into())?,
    }
    Ok(c)
}

/// The certificate and key of `name` in a `swarm keys init` directory.
fn identity_of(dir: &Path, name: &str) -> (PathBuf, PathBuf) {
    (
        dir.join(format!("{name}.pem")),
        dir.join(format!("{name}.key")),
    )
}

fn keys_init(dir: &Path, agents: u32) -> Result<()> {
    let out = swarm_cli(&[
        "keys",
        "init",
        &dir.display().to_string(),
        "--agents",
        &agents.to_string(),
    ])?;
    ensure!(
        out.status.success(),
        "swarm keys init {}: {}\n{}",
        dir.display(),
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(())
}

/// A certificate for `common_name` signed by `dir`'s authority (`ca.pem`,
/// `ca.key`), written to `out` as `{common_name}.pem` / `.key`: a valid
/// identity of the deployment that no access-control rule names. The
/// issuer is the authority's subject as its certificate spells it
/// (verifiers match the names byte for byte).
fn sign_unnamed_identity(dir: &Path, out: &Path, common_name: &str) -> Result<(PathBuf, PathBuf)> {
    use rcgen::{
        CertificateParams, DistinguishedName, DnType, DnValue, ExtendedKeyUsagePurpose, IsCa,
        Issuer, KeyPair, KeyUsagePurpose,
    };
    use x509_parser::asn1_rs::Tag;
    let read = |name: &str| {
        std::fs::read_to_string(dir.join(name))
            .with_context(|| format!("reading {}", dir.join(name).display()))
    };
    let ca_pem = read("ca.pem")?;
    let ca_key = KeyPair::from_pem(&read("ca.key")?).context("the authority's key")?;
    let (_, pem) =
        x509_parser::pem::parse_x509_pem(ca_pem.as_bytes()).map_err(|e| anyhow!("ca.pem: {e}"))?;
    let ca = pem.parse_x509().map_err(|e| anyhow!("ca.pem: {e}"))?;
    let mut subject = DistinguishedName::new();
    for rdn in ca.subject().iter() {
        for attr in rdn.iter() {
            let oid: Vec<u64> = attr
                .attr_type()
                .iter()
                .ok_or_else(|| anyhow!("ca.pem: an attribute type beyond 64 bits"))?
                .collect();
            let text = attr.as_str().map_err(|e| anyhow!("ca.pem subject: {e}"))?;
            let value = match attr.attr_value().tag() {
                Tag::Utf8String => DnValue::Utf8String(text.to_string()),
                Tag::PrintableString => DnValue::PrintableString(
                    text.try_into().map_err(|e| anyhow!("ca.pem subject: {e}"))?,
                ),
                t => bail!("ca.pem subject: a {t:?} attribute (the test spells UTF-8 and printable strings)"),
            };
            subject.push(DnType::from_oid(&oid), value);
        }
    }
    let mut ca_params = CertificateParams::default();
    ca_params.distinguished_name = subject;
    let issuer = Issuer::new(ca_params, ca_key);

    let key = KeyPair::generate().context("a key")?;
    let mut params = CertificateParams::default();
    params.distinguished_name = DistinguishedName::new();
    params
        .distinguished_name
        .push(DnType::CommonName, common_name);
    params.is_ca = IsCa::ExplicitNoCa;
    params.key_usages = vec![KeyUsagePurpose::DigitalSignature];
    params.extended_key_usages = vec![ExtendedKeyUsagePurpose::ClientAuth];
    let cert = params.signed_by(&key, &issuer).context("signing")?;
    let (cert_path, key_path) = identity_of(out, common_name);
    std::fs::write(&cert_path, cert.pem())?;
    std::fs::write(&key_path, key.serialize_pem())?;
    Ok((cert_path, key_path))
}

/// The launcher, killed (SIGTERM, then SIGKILL) if the test ends early.
struct Launcher {
    child: Child,
    stdout: PathBuf,
    stderr: PathBuf,
}

impl Launcher {
    fn start(args: &[String], out: &Path) -> Result<Self> {
        let stdout = out.join("launcher.stdout");
        let stderr = out.join("launcher.stderr");
        let child = Command::new(bin("swarm"))
            .args(args)
            .env("SWARM_BIN_DIR", build())
            .stdout(Stdio::from(std::fs::File::create(&stdout)?))
            .stderr(Stdio::from(std::fs::File::create(&stderr)?))
            .spawn()
            .context("starting swarm up")?;
        Ok(Self {
            child,
            stdout,
            stderr,
        })
    }

    fn running(&mut self) -> bool {
        matches!(self.child.try_wait(), Ok(None))
    }

    fn stderr_tail(&self) -> String {
        let text = std::fs::read_to_string(&self.stderr).unwrap_or_default();
        let lines: Vec<&str> = text.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    }

    /// Wait for the end of the run (at most `limit`); its summary.
    fn finish(&mut self, limit: Duration) -> Result<serde_json::Value> {
        let until = Instant::now() + limit;
        let status = loop {
            if let Some(s) = self.child.try_wait()? {
                break s;
            }
            ensure!(
                Instant::now() < until,
                "swarm up still running after {limit:?}:\n{}",
                self.stderr_tail()
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        let stdout = std::fs::read_to_string(&self.stdout)?;
        ensure!(
            status.success(),
            "swarm up failed ({status}):\n{stdout}\n{}",
            self.stderr_tail()
        );
        let last = stdout.lines().last().ok_or_else(|| anyhow!("no summary"))?;
        serde_json::from_str(last).context("summary JSON")
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if self.running() {
            // SAFETY: signalling our own child by its pid.
            unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) };
            let until = Instant::now() + Duration::from_secs(5);
            while self.running() && Instant::now() < until {
                std::thread::sleep(Duration::from_millis(50));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// What the operator's subscribers saw while the run flew.
#[derive(Default)]
struct Seen {
    /// States received per agent id (from the key).
    states: BTreeMap<u32, u64>,
    /// States at the marker position.
    markers: u64,
    /// States whose `id` field is not the key's.
    misaddressed: u64,
    events: Vec<PlantEvent>,
}

/// The operator's session: the run's clock, every state, every plant event.
struct Operator {
    session: Session,
    clock: Arc<AtomicU64>,
    seen: Arc<Mutex<Seen>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Operator {
    fn open(config: zenoh::Config, keys: &Keys, launcher: &mut Launcher) -> Result<Self> {
        // the launcher's router may not listen yet
        let until = Instant::now() + Duration::from_secs(60);
        let session = loop {
            match zenoh::open(config.clone()).wait() {
                Ok(s) => break s,
                Err(e) => {
                    ensure!(
                        launcher.running() && Instant::now() < until,
                        "the operator could not open a session: {e}\n{}",
                        launcher.stderr_tail()
                    );
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
        };
        let clock = Arc::new(AtomicU64::new((-1f64).to_bits()));
        let seen = Arc::new(Mutex::new(Seen::default()));
        let mut subs = Vec::new();
        let c = clock.clone();
        subs.push(
            session
                .declare_subscriber(keys.plant_clock())
                .callback(move |s| {
                    if let Ok(k) = decode::<Clock>(&s.payload().to_bytes()) {
                        c.store(k.t.to_bits(), Ordering::Release);
                    }
                })
                .wait()
                .map_err(|e| anyhow!("clock subscriber: {e}"))?,
        );
        let (k, s2) = (keys.clone(), seen.clone());
        subs.push(
            session
                .declare_subscriber(keys.agent_state_all())
                .callback(move |s| {
                    let Some(id) = k.agent_id_of(s.key_expr().as_str()) else {
                        return;
                    };
                    let state = decode::<AgentState>(&s.payload().to_bytes()).ok();
                    let mut g = s2.lock().expect("seen");
                    *g.states.entry(id).or_insert(0) += 1;
                    if let Some(st) = state {
                        if st.p == MARKER {
                            g.markers += 1;
                        }
                        if st.id != id {
                            g.misaddressed += 1;
                        }
                    }
                })
                .wait()
                .map_err(|e| anyhow!("state subscriber: {e}"))?,
        );
        let s3 = seen.clone();
        subs.push(
            session
                .declare_subscriber(keys.plant_events())
                .callback(move |s| {
                    if let Ok(e) = decode::<PlantEvent>(&s.payload().to_bytes()) {
                        s3.lock().expect("seen").events.push(e);
                    }
                })
                .wait()
                .map_err(|e| anyhow!("event subscriber: {e}"))?,
        );
        Ok(Self {
            session,
            clock,
            seen,
            _subscribers: subs,
        })
    }

    /// The plant's simulation time, s (negative before its first clock).
    fn sim_t(&self) -> f64 {
        f64::from_bits(self.clock.load(Ordering::Acquire))
    }

    fn wait_for_sim(&self, t: f64, launcher: &mut Launcher) -> Result<f64> {
        let until = Instant::now() + Duration::from_secs(120);
        loop {
            let now = self.sim_t();
            if now >= t {
                return Ok(now);
            }
            ensure!(
                launcher.running() && Instant::now() < until,
                "waiting for simulation time {t} s (at {now} s):\n{}",
                launcher.stderr_tail()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The CAPT query of the Python example (4 robots on a line, goals in
    /// reverse order), sent to every queryable: each reply decoded.
    fn capt_replies(&self, keys: &Keys) -> Result<Vec<std::result::Result<CaptReply, String>>> {
        let request = CaptRequest {
            starts: (0..4).map(|i| vec![i as f64, 0.0, 1.0]).collect(),
            goals: (0..4).map(|i| vec![(3 - i) as f64, 2.0, 1.5]).collect(),
            radius: 0.1,
            v_max: Some(1.0),
        };
        let replies = self
            .session
            .get(keys.coordinator_capt())
            .payload(encode(&request)?)
            .target(QueryTarget::All)
            .consolidation(ConsolidationMode::None)
            .timeout(Duration::from_secs(5))
            .wait()
            .map_err(|e| anyhow!("CAPT query: {e}"))?;
        let mut out = Vec::new();
        while let Ok(r) = replies.recv() {
            out.push(match r.result() {
                Ok(s) => decode_unversioned::<CaptReply>(&s.payload().to_bytes())
                    .map_err(|e| format!("undecodable reply: {e}")),
                Err(e) => Err(format!("error reply: {:?}", e.payload().to_bytes())),
            });
        }
        Ok(out)
    }
}

/// One forging client and what it received.
struct Forger {
    name: String,
    session: Session,
    /// Queries its forged CAPT queryable received.
    queries: Arc<AtomicU64>,
    /// States from the swarm its own subscriber received.
    states: Arc<AtomicU64>,
    _queryable: zenoh::query::Queryable<()>,
    _subscriber: zenoh::pubsub::Subscriber<()>,
}

impl Forger {
    /// Open as `name`, subscribe to every state, declare the CAPT queryable
    /// answering [`GARBAGE`].
    fn open(name: &str, config: zenoh::Config, keys: &Keys) -> Result<Self> {
        let session = zenoh::open(config).wait().map_err(|e| {
            anyhow!("{name}: a certificate of the deployment's authority, yet no session: {e}")
        })?;
        let queries = Arc::new(AtomicU64::new(0));
        let q = queries.clone();
        let queryable = session
            .declare_queryable(keys.coordinator_capt())
            .callback(move |query| {
                q.fetch_add(1, Ordering::AcqRel);
                let _ = query.reply(query.key_expr().clone(), GARBAGE).wait();
            })
            .wait()
            .map_err(|e| anyhow!("{name}: declaring the queryable: {e}"))?;
        let states = Arc::new(AtomicU64::new(0));
        let s = states.clone();
        // (remote states only: its own forged one reaches it locally)
        let subscriber = session
            .declare_subscriber(keys.agent_state_all())
            .allowed_origin(Locality::Remote)
            .callback(move |_| {
                s.fetch_add(1, Ordering::AcqRel);
            })
            .wait()
            .map_err(|e| anyhow!("{name}: declaring the subscriber: {e}"))?;
        Ok(Self {
            name: name.to_string(),
            session,
            queries,
            states,
            _queryable: queryable,
            _subscriber: subscriber,
        })
    }

    /// Publish the forgeries (each several times, blocking on congestion):
    /// a broadcast land, agent 5's state at [`MARKER`], a sensor frame for
    /// robot 0 at simulation time `t`. Returns the messages put.
    fn forge(&self, keys: &Keys, t: f64) -> Result<u64> {
        let land = encode(&AgentCommand {
            schema: SCHEMA_VERSION,
            at_t: None,
            command: CommandKind::Land { duration_s: 1.0 },
        })?;
        let state = encode(&AgentState {
            schema: SCHEMA_VERSION,
            t,
            id: 5,
            p: MARKER,
            v: [0.0; 3],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
            w: [0.0; 3],
            mode: "hover".into(),
            p_var: [1e-6; 3],
            kind: "multirotor".into(),
        })?;
        let mut frame = SensorFrame::new(0, (t * 200.0) as u64 + 40, t + 0.2, 0.005);
        frame.imu.push(ImuSample {
            t: t + 0.2,
            accel: [0.0, 0.0, 9.81],
            gyro: [0.0; 3],
        });
        frame.mocap.push(MocapSample {
            t: t + 0.2,
            p: [0.0, 0.0, 0.0],
            q_wxyz: [1.0, 0.0, 0.0, 0.0],
        });
        let frame = encode(&frame)?;
        let mut sent = 0;
        for _ in 0..5 {
            for (key, bytes) in [
                (keys.broadcast_command(), &land),
                (keys.agent_state(5), &state),
                (keys.agent_sensors(0), &frame),
            ] {
                self.session
                    .put(&key, bytes.clone())
                    .congestion_control(CongestionControl::Block)
                    .wait()
                    .map_err(|e| anyhow!("{}: put on {key}: {e}", self.name))?;
                sent += 1;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(sent)
    }
}

/// The Python example with `--secure` as the operator: the states line and
/// the CAPT reply.
fn python_example(
    python: &Path,
    keys_dir: &Path,
    endpoint: &str,
    ns: &str,
) -> Result<(Vec<serde_json::Value>, serde_json::Value)> {
    let example = workspace().join("docs/examples/capt_query.py");
    let out = Command::new(python)
        .arg(&example)
        .args(["--secure", &keys_dir.display().to_string()])
        .args(["--connect", endpoint, "--ns", ns])
        .args(["--states", &AGENTS.to_string(), "--timeout", "10"])
        .output()
        .context("running the Python example")?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    ensure!(
        out.status.success(),
        "capt_query.py --secure: {}\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    let lines: Vec<&str> = stdout.lines().collect();
    ensure!(lines.len() == 2, "capt_query.py printed {lines:?}");
    let states: serde_json::Value = serde_json::from_str(lines[0])?;
    let reply: serde_json::Value = serde_json::from_str(lines[1])?;
    let states = states["states"]
        .as_array()
        .ok_or_else(|| anyhow!("no states in {}", lines[0]))?
        .clone();
    Ok((states, reply))
}

fn check_capt_reply(r: &CaptReply) -> Result<()> {
    ensure!(r.assignment == vec![3, 2, 1, 0], "assignment {r:?}");
    ensure!((r.cost - 17.0).abs() < 1e-9, "cost {r:?}");
    ensure!(r.safe && r.certified, "not safe or not certified: {r:?}");
    Ok(())
}

#[test]
fn a_secured_swarm_obeys_only_its_operator() -> Result<()> {
    build();
    let started = Instant::now();
    let python = if skip_python() {
        eprintln!("{SKIP_PYTHON}=1: the Python step of this test is skipped");
        None
    } else {
        Some(python_with_requirements().unwrap_or_else(|e| panic!("{e:#}")))
    };

    // the keys: the deployment's, another authority's, and a valid
    // certificate of the deployment with a common name no rule names
    let tmp = tempdir("secure")?;
    let keys_dir = tmp.join("keys");
    let other_dir = tmp.join("other-authority");
    let unnamed_dir = tmp.join("unnamed");
    keys_init(&keys_dir, AGENTS)?;
    keys_init(&other_dir, 1)?;
    std::fs::create_dir_all(&unnamed_dir)?;
    let unnamed = sign_unnamed_identity(&keys_dir, &unnamed_dir, "intruder")?;

    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let ns = format!("tsecure{port}");
    let keys = Keys::new(&ns)?;
    let out_dir = tmp.join("runs");
    std::fs::create_dir_all(&out_dir)?;
    let args: Vec<String> = [
        "up",
        "--scenario",
        &shipped("hover-six").display().to_string(),
        "--secure",
        &keys_dir.display().to_string(),
        "--listen",
        &endpoint,
        "--ns",
        &ns,
        "--rate",
        "1.0",
        "--json",
        "--no-build",
        "--no-plot",
        "--out",
        &out_dir.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut launcher = Launcher::start(&args, &out_dir)?;
    let ca = keys_dir.join("ca.pem");
    let (op_cert, op_key) = identity_of(&keys_dir, "operator");
    let operator = Operator::open(
        tls_client(&endpoint, &ca, Some((&op_cert, &op_key)))?,
        &keys,
        &mut launcher,
    )?;
    let t_up = operator.wait_for_sim(FORGE_FROM_S, &mut launcher)?;
    let wall_up = started.elapsed().as_secs_f64();
    eprintln!("{wall_up:.1} s: the robots hover (sim {t_up:.2} s)");

    // 1. no certificate, or one of another authority: no session (both
    // tried at once: each attempt lasts the client's connect timeout)
    let (other_cert, other_key) = identity_of(&other_dir, "operator");
    let refused = [
        ("no certificate", tls_client(&endpoint, &ca, None)?),
        (
            "another authority's operator certificate",
            tls_client(&endpoint, &ca, Some((&other_cert, &other_key)))?,
        ),
    ];
    let outcomes: Vec<(&str, std::result::Result<(), String>, f64)> = std::thread::scope(|scope| {
        let tries: Vec<_> = refused
            .into_iter()
            .map(|(what, config)| {
                scope.spawn(move || {
                    let t0 = Instant::now();
                    let r = match zenoh::open(config).wait() {
                        Ok(s) => {
                            let _ = s.close().wait();
                            Ok(())
                        }
                        Err(e) => Err(e.to_string()),
                    };
                    (what, r, t0.elapsed().as_secs_f64())
                })
            })
            .collect();
        tries
            .into_iter()
            .map(|t| t.join().expect("a connection attempt"))
            .collect()
    });
    for (what, r, wall_s) in outcomes {
        match r {
            Ok(()) => panic!("a client with {what} opened a session to the secured router"),
            Err(e) => eprintln!("{what}: refused ({wall_s:.2} s: {e})"),
        }
    }

    // 2. agent-3's identity and the unnamed one forge commands, a state,
    // a sensor frame and the CAPT service
    let (a3_cert, a3_key) = identity_of(&keys_dir, "agent-3");
    let forgers = [
        Forger::open(
            "agent-3",
            tls_client(&endpoint, &ca, Some((&a3_cert, &a3_key)))?,
            &keys,
        )?,
        Forger::open(
            "intruder",
            tls_client(&endpoint, &ca, Some((&unnamed.0, &unnamed.1)))?,
            &keys,
        )?,
    ];
    let t_forged = operator.sim_t();
    for fg in &forgers {
        let n = fg.forge(&keys, operator.sim_t())?;
        eprintln!("{}: {n} forged messages put", fg.name);
    }
    let t_checked = operator.wait_for_sim(operator.sim_t() + SETTLE_S, &mut launcher)?;
    let replies = operator.capt_replies(&keys)?;
    eprintln!("CAPT replies to the operator: {replies:?}");
    assert_eq!(
        replies.len(),
        1,
        "one reply expected, the real coordinator's: {replies:?}"
    );
    let reply = replies[0].as_ref().map_err(|e| anyhow!("{e}"))?;
    check_capt_reply(reply)?;
    for fg in &forgers {
        let (q, s) = (
            fg.queries.load(Ordering::Acquire),
            fg.states.load(Ordering::Acquire),
        );
        eprintln!(
            "{}: its queryable got {q} queries, its subscriber {s} states",
            fg.name
        );
        assert_eq!(q, 0, "{}'s forged CAPT queryable was queried", fg.name);
    }
    let [agent3, intruder] = &forgers;
    assert!(
        agent3.states.load(Ordering::Acquire) > 0,
        "agent-3 may read states, yet its subscriber got none (is its session connected?)"
    );
    assert_eq!(
        intruder.states.load(Ordering::Acquire),
        0,
        "an identity no rule names read agent states"
    );
    for fg in forgers {
        let _ = fg.session.close().wait();
    }

    // 3. the Python example as the operator
    if let Some(python) = &python {
        let (states, reply) = python_example(python, &keys_dir, &endpoint, &ns)?;
        let ids: BTreeSet<u64> = states.iter().filter_map(|s| s["id"].as_u64()).collect();
        assert_eq!(
            ids,
            (0..AGENTS as u64).collect::<BTreeSet<_>>(),
            "states read by Python: {states:?}"
        );
        for s in &states {
            let z = f(&s["p"][2]);
            assert_eq!(s["mode"], "hover", "{s}");
            assert!(
                (z - HOVER_Z_M).abs() <= HOVER_BAND_M,
                "Python read a state at z = {z} m: {s}"
            );
        }
        let reply: CaptReply = serde_json::from_value(reply)?;
        check_capt_reply(&reply)?;
        eprintln!(
            "Python (--secure, operator): the states of {} agents and the CAPT reply",
            ids.len()
        );
    }

    // 4. the operator's land
    let land_at = operator.sim_t() + 0.3;
    assert!(
        land_at <= DURATION_S - LAND_MARGIN_S,
        "the test reached its land only at {land_at:.2} s of {DURATION_S} s"
    );
    let land = Command::new(bin("swarm"))
        .args(["land", "--secure", &keys_dir.display().to_string()])
        .args(["--ns", &ns, "--connect", &endpoint])
        .args(["--duration", &LAND_S.to_string()])
        .args(["--at-sim-time", &land_at.to_string()])
        .output()?;
    assert!(
        land.status.success(),
        "swarm land --secure: {}",
        String::from_utf8_lossy(&land.stderr)
    );
    let sent: serde_json::Value = serde_json::from_str(
        String::from_utf8_lossy(&land.stdout)
            .lines()
            .last()
            .unwrap_or(""),
    )?;
    let t_land = f(&sent["sim_time_s"]);
    assert!(t_land.is_finite(), "swarm land printed {sent}");
    let summary = launcher.finish(Duration::from_secs_f64(DURATION_S + 90.0))?;
    let wall_total = started.elapsed().as_secs_f64();
    drop(operator.session.close().wait());

    // the run
    eprintln!("summary: {summary}");
    assert_eq!(summary["ok"], true, "{summary}");
    assert_eq!(summary["collisions"], 0, "{summary}");
    assert_eq!(summary["agents"], AGENTS, "{summary}");
    assert_eq!(f(&summary["sim_time_s"]), DURATION_S, "{summary}");
    assert_eq!(summary["lost_agents"], serde_json::json!([]), "{summary}");
    assert_eq!(
        summary["rejected_messages"]["total"], 0,
        "a receiver refused messages: something forged reached it: {summary}"
    );
    let run_dir = PathBuf::from(summary["run_dir"].as_str().unwrap_or(""));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run_dir.join("report.json"))?)?;
    let tel = Telemetry::read(&run_dir.join("telemetry.csv"))?;
    let t_end = tel.rows.iter().map(|r| r.t).fold(0.0, f64::max);

    // every robot hovered from the forgeries to the operator's land, then landed
    let (mut worst_dz, mut hover_rows, mut last_touchdown) = (0.0f64, 0usize, 0.0f64);
    for id in 0..AGENTS {
        let rows: Vec<&Row> = tel.rows.iter().filter(|r| r.id == id).collect();
        let hovering: Vec<&&Row> = rows
            .iter()
            .filter(|r| (t_forged..t_land).contains(&r.t))
            .collect();
        assert!(
            hovering.len() as f64 >= 20.0 * (t_land - t_forged),
            "robot {id}: {} telemetry rows in [{t_forged:.2}, {t_land:.2}) s",
            hovering.len()
        );
        for r in &hovering {
            assert_eq!(r.mode, "hover", "robot {id} at {:.2} s", r.t);
            let dz = (r.p[2] - HOVER_Z_M).abs();
            assert!(
                dz <= HOVER_BAND_M,
                "robot {id} at {:.2} s: z = {:.3} m",
                r.t,
                r.p[2]
            );
            worst_dz = worst_dz.max(dz);
        }
        hover_rows += hovering.len();
        let began = rows
            .iter()
            .find(|r| r.t >= t_land && r.mode == "land")
            .map(|r| r.t)
            .unwrap_or_else(|| panic!("robot {id} never obeyed the operator's land"));
        assert!(
            began - t_land <= 0.5,
            "robot {id} began landing {:.2} s after the land",
            began - t_land
        );
        let touchdown = rows
            .iter()
            .find(|r| r.t > began && r.mode == "landed")
            .map(|r| r.t)
            .unwrap_or_else(|| panic!("robot {id} never touched down"));
        for r in rows.iter().filter(|r| r.t >= touchdown) {
            assert_eq!(r.mode, "landed", "robot {id} at {:.2} s", r.t);
            assert!(
                r.p[2] < ON_GROUND_M,
                "robot {id} at {:.2} s: z = {:.3}",
                r.t,
                r.p[2]
            );
        }
        assert!(
            touchdown < t_end - 1.0,
            "robot {id} touched down at {touchdown:.2} s"
        );
        last_touchdown = last_touchdown.max(touchdown);
        let a = report["agents"]
            .as_array()
            .and_then(|a| a.iter().find(|a| a["id"] == id))
            .unwrap_or_else(|| panic!("robot {id} not in the report"));
        assert_eq!(a["final_mode"], "landed", "{a}");
    }

    // what the operator read: every robot's state, no forged one; the
    // plant's events: no landing before the operator's, one per robot after
    let seen = operator.seen.lock().expect("seen");
    eprintln!(
        "operator read states {:?}, {} at the marker, {} misaddressed; {} plant events",
        seen.states,
        seen.markers,
        seen.misaddressed,
        seen.events.len()
    );
    assert_eq!(seen.markers, 0, "a reader saw the forged state of agent 5");
    assert_eq!(seen.misaddressed, 0);
    for id in 0..AGENTS {
        let n = seen.states.get(&id).copied().unwrap_or(0);
        // 25 Hz of simulation time from the forgeries to the land
        assert!(
            n as f64 >= 20.0 * (t_land - t_forged),
            "the operator read {n} states of agent {id}"
        );
    }
    assert_eq!(
        seen.states.keys().copied().collect::<Vec<_>>(),
        (0..AGENTS).collect::<Vec<_>>()
    );
    let mut landed_after = BTreeSet::new();
    for e in &seen.events {
        match e.event {
            EventKind::Landed { id } if e.t >= t_land => {
                landed_after.insert(id);
            }
            EventKind::Landed { id } if e.t >= t_forged => {
                panic!(
                    "robot {id} landed at {:.2} s, before the operator's land",
                    e.t
                )
            }
            EventKind::Crash { .. }
            | EventKind::HardLanding { .. }
            | EventKind::VehicleContact { .. }
            | EventKind::AgentLost { .. } => panic!("plant event {e:?}"),
            _ => {}
        }
    }
    assert_eq!(
        landed_after,
        (0..AGENTS).collect::<BTreeSet<_>>(),
        "landed after the operator's land"
    );
    eprintln!(
        "forged at {t_forged:.2} s, checked at {t_checked:.2} s, land sent at {t_land:.2} s: \
         {hover_rows} telemetry rows all in hover within {worst_dz:.4} m of {HOVER_Z_M} m, \
         all {AGENTS} robots down by {last_touchdown:.2} s of {t_end:.2} s; \
         test wall time {wall_total:.1} s ({wall_up:.1} s to the first forgery)"
    );
    Ok(())
}
