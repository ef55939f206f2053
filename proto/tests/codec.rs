//! Round trip of every message, and the decoders against random and
//! truncated bytes: decoding must return an error, never panic.

use proptest::prelude::*;
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::fmt::Debug;
use swarm_proto::agent_state::AgentState;
use swarm_proto::agent_to_plant::*;
use swarm_proto::coordinator::*;
use swarm_proto::operator::*;
use swarm_proto::plant::*;
use swarm_proto::plant_to_agent::*;
use swarm_proto::trajectory::Trajectory;
use swarm_proto::{decode, encode, DecodeError, DecodeStats, SCHEMA_VERSION};

fn frame() -> SensorFrame {
    let mut f = SensorFrame::new(3, 17, 0.085, 0.005);
    f.imu.push(ImuSample {
        t: 0.085,
        accel: [0.1, -0.2, 9.81],
        gyro: [0.01, 0.0, -0.3],
    });
    f.mocap.push(MocapSample {
        t: 0.08,
        p: [1.0, 2.0, 0.5],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
    });
    f.gps.push(GpsSample {
        t: 0.08,
        p: [1.0, 2.0, 0.5],
        v: [0.0, 0.1, 0.0],
    });
    f.baro.push(BaroSample { t: 0.08, z: 0.52 });
    f.truth = Some(TruthSample {
        t: 0.085,
        p: [1.0; 3],
        v: [0.0; 3],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        w: [0.0; 3],
    });
    f
}

fn actuators() -> AgentToPlant {
    AgentToPlant::Actuators(Actuators {
        schema: SCHEMA_VERSION,
        id: 3,
        tick: 17,
        command: ActuatorCommand::Rotors {
            speeds_rad_s: [1788.5, 1790.0, 1788.0, 1786.0],
        },
        telemetry: Telemetry {
            p_est: [1.0, 2.0, 0.5],
            p_var: [1e-6; 3],
            p_ref: Some([1.0, 2.0, 0.5]),
            mode: "track".into(),
            commands_dropped: 2,
            plans_missed: 0,
        },
        last_tick_compute_us: Some(41.5),
    })
}

fn join() -> AgentToPlant {
    AgentToPlant::Join(Join {
        schema: SCHEMA_VERSION,
        id: 4,
        vehicle: "crazyflie".into(),
    })
}

fn state() -> AgentState {
    AgentState {
        schema: SCHEMA_VERSION,
        t: 1.5,
        id: 2,
        p: [0.0, 1.0, 1.0],
        v: [0.1, 0.0, 0.0],
        q_wxyz: [1.0, 0.0, 0.0, 0.0],
        w: [0.0; 3],
        mode: "hover".into(),
        p_var: [1e-6; 3],
        kind: "multirotor".into(),
    }
}

fn commands() -> Vec<AgentCommand> {
    let line = Trajectory::line(
        2.0,
        [0.0, 0.0, 1.0].into(),
        [1.0, 1.0, 1.0].into(),
        0.0,
        2.0,
    );
    [
        CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 2.0,
        },
        CommandKind::Land { duration_s: 2.0 },
        CommandKind::Hover,
        CommandKind::GoTo {
            p: [1.0, 2.0, 3.0],
            yaw: 0.5,
            duration_s: 3.0,
        },
        CommandKind::FollowTrajectory { trajectory: line },
        CommandKind::Circle {
            center: [0.0, 0.0, 1.0],
            radius_m: 1.0,
            period_s: 4.0,
            laps: 1.0,
            ramp_s: 1.0,
        },
        CommandKind::FigureEight {
            center: [0.0, 0.0, 1.0],
            size_m: [0.5, 0.3],
            period_s: 6.0,
            laps: 1.0,
            ramp_s: 1.0,
        },
        CommandKind::FlyWaypoints {
            waypoints: vec![
                CommandWaypoint {
                    p_m: [1.0, 0.0, 1.0],
                    yaw_rad: None,
                },
                CommandWaypoint {
                    p_m: [1.0, 1.0, 1.5],
                    yaw_rad: Some(0.5),
                },
            ],
            v_max_m_s: 2.0,
            a_max_m_s2: 3.0,
            max_thrust_fraction: Some(0.8),
            refine_times: true,
        },
        CommandKind::Formation {
            shape: swarm_proto::operator::FormationShape::Ellipse,
            scale_m: 2.5,
            center_m: [0.0, 0.0, 1.0],
            yaw_rad: 0.1,
            aspect: 0.6,
            corner: 0.0,
            leaders: vec![0, 3],
            path_to_m: Some([10.0, 0.0, 1.0]),
            speed_m_s: 1.0,
        },
    ]
    .into_iter()
    .map(|command| AgentCommand {
        schema: SCHEMA_VERSION,
        at_t: Some(1.0),
        command,
    })
    .collect()
}

fn report() -> PlantReport {
    PlantReport {
        schema: SCHEMA_VERSION,
        sim_time_s: 10.0,
        wall_time_s: 1.0,
        ticks: 2000,
        missed_ticks: 0,
        collisions: 0,
        min_separation_m: Some(0.5),
        est_rmse_m: Some(0.001),
        track_rmse_m: None,
        track_rmse_reported_m: None,
        agents: vec![AgentReport {
            id: 0,
            vehicle: "crazyflie".into(),
            ticks: 2000,
            missed_ticks: 0,
            est_rmse_m: Some(0.001),
            track_rmse_m: None,
            track_max_m: 0.0,
            track_rmse_reported_m: None,
            final_p: [0.0; 3],
            final_mode: "landed".into(),
            collisions: 0,
            crashes: 0,
            score: None,
            commands_dropped: 0,
            plans_missed: 0,
        }],
        malformed: 0,
        rejected: [("malformed".to_string(), 3)].into_iter().collect(),
        clamped_commands: 1,
        finished: true,
        latency_us: Some(Percentiles {
            p50: 100.0,
            p90: 150.0,
            p99: 300.0,
            max: 900.0,
            count: 2000,
        }),
        score: None,
        tick_compute_us: Some(Percentiles {
            p50: 30.0,
            p90: 45.0,
            p99: 80.0,
            max: 400.0,
            count: 2000,
        }),
        lost_agents: vec![2],
    }
}

/// A ground robot's frame: encoder counts and tower edges, nothing else.
fn ground_frame() -> SensorFrame {
    let mut f = SensorFrame::new(5, 1000, 1.0, 0.001);
    f.encoder_ticks = Some([123_456, -7]);
    f.tower_edges.push(TowerEdgeSample {
        t: 0.9995,
        angle_rad: -3.1,
        rising: true,
    });
    f
}

fn wheels() -> AgentToPlant {
    AgentToPlant::Actuators(Actuators {
        schema: SCHEMA_VERSION,
        id: 5,
        tick: 1000,
        command: ActuatorCommand::Wheels {
            voltage_v: [3.5, -24.0],
        },
        telemetry: Telemetry {
            p_est: [0.25, 1.7, 0.0],
            p_var: [1e-5, 1e-5, 0.0],
            p_ref: None,
            mode: "collect".into(),
            commands_dropped: 0,
            plans_missed: 0,
        },
        last_tick_compute_us: None,
    })
}

fn round_trip<T: Serialize + DeserializeOwned + PartialEq + Debug>(m: &T) -> Vec<u8> {
    let bytes = encode(m).unwrap();
    let back: T = decode(&bytes).unwrap();
    assert_eq!(&back, m);
    bytes
}

/// Every encoded message of the project.
fn all_encoded() -> Vec<(&'static str, Vec<u8>)> {
    let mut v = vec![
        ("frame", round_trip(&frame())),
        ("actuators", round_trip(&actuators())),
        ("ground_frame", round_trip(&ground_frame())),
        ("wheels", round_trip(&wheels())),
        (
            "ground_report",
            round_trip(&PlantReport {
                score: Some(3),
                ..report()
            }),
        ),
        (
            "scored",
            round_trip(&PlantEvent {
                schema: SCHEMA_VERSION,
                t: 24.0,
                event: EventKind::Scored { id: 5, score: 2 },
            }),
        ),
        ("join", round_trip(&join())),
        ("state", round_trip(&state())),
        ("report", round_trip(&report())),
        (
            "clock",
            round_trip(&Clock {
                schema: SCHEMA_VERSION,
                t: 1.0,
                tick: 200,
                agents: vec![0, 1],
            }),
        ),
        (
            "event",
            round_trip(&PlantEvent {
                schema: SCHEMA_VERSION,
                t: 1.0,
                event: EventKind::VehicleContact {
                    a: 1,
                    b: 2,
                    distance_m: 0.1,
                },
            }),
        ),
        (
            "request",
            round_trip(&PlantRequest::Report {
                schema: SCHEMA_VERSION,
            }),
        ),
        (
            "health",
            round_trip(&Health {
                schema: SCHEMA_VERSION,
                service: "c".into(),
                version: "0".into(),
                uptime_s: 1.0,
                serves: vec![],
                solves_in_progress: 1,
            }),
        ),
    ];
    for c in commands() {
        v.push(("command", round_trip(&c)));
    }
    v
}

/// Decode `bytes` as every message type; none may panic.
fn decode_all(bytes: &[u8]) {
    let _ = decode::<SensorFrame>(bytes);
    let _ = decode::<AgentToPlant>(bytes);
    let _ = decode::<AgentState>(bytes);
    let _ = decode::<AgentCommand>(bytes);
    let _ = decode::<PlantReport>(bytes);
    let _ = decode::<Clock>(bytes);
    let _ = decode::<PlantEvent>(bytes);
    let _ = decode::<PlantRequest>(bytes);
    let _ = decode::<Health>(bytes);
    let _ = swarm_proto::codec::decode_unversioned::<CaptRequest>(bytes);
}

/// Frames of a plant without the ground fields decode with them empty, and
/// multirotor frames do not carry them on the wire.
#[test]
fn ground_fields_are_optional_on_the_wire() {
    #[derive(Serialize)]
    struct OldFrame {
        schema: u16,
        id: u32,
        tick: u64,
        t: f64,
        dt: f64,
        imu: Vec<ImuSample>,
        mocap: Vec<MocapSample>,
        gps: Vec<GpsSample>,
        baro: Vec<BaroSample>,
        truth: Option<TruthSample>,
    }
    let old = OldFrame {
        schema: SCHEMA_VERSION,
        id: 1,
        tick: 2,
        t: 0.01,
        dt: 0.005,
        imu: vec![],
        mocap: vec![],
        gps: vec![],
        baro: vec![],
        truth: None,
    };
    let f: SensorFrame = decode(&encode(&old).unwrap()).unwrap();
    assert_eq!(f.encoder_ticks, None);
    assert!(f.tower_edges.is_empty());
    let bytes = encode(&SensorFrame::new(1, 2, 0.01, 0.005)).unwrap();
    let text = String::from_utf8_lossy(&bytes);
    assert!(!text.contains("encoder_ticks") && !text.contains("tower_edges"));
    let bytes = encode(&ground_frame()).unwrap();
    assert!(String::from_utf8_lossy(&bytes).contains("encoder_ticks"));
}

#[test]
fn every_message_round_trips_with_named_fields() {
    for (name, bytes) in all_encoded() {
        // maps with field names, not positional arrays (CONTRACT.md)
        let first = bytes[0];
        assert!(
            (0x80..=0x8f).contains(&first) || first == 0xde || first == 0xdf,
            "{name}: not a map ({first:#x})"
        );
    }
    let capt = CaptRequest {
        starts: vec![vec![0.0; 3]],
        goals: vec![vec![1.0; 3]],
        radius: 0.1,
        v_max: None,
    };
    let bytes = encode(&capt).unwrap();
    let back: CaptRequest = swarm_proto::codec::decode_unversioned(&bytes).unwrap();
    assert_eq!(back, capt);
}

#[test]
fn truncated_messages_are_errors_not_panics() {
    for (name, bytes) in all_encoded() {
        for cut in 0..bytes.len() {
            decode_all(&bytes[..cut]);
        }
        if name == "frame" {
            for cut in 0..bytes.len() {
                assert!(
                    decode::<SensorFrame>(&bytes[..cut]).is_err(),
                    "cut at {cut}"
                );
            }
        }
    }
}

#[test]
fn wrong_schema_version_is_rejected() {
    let mut s = state();
    s.schema = SCHEMA_VERSION + 1;
    let bytes = encode(&s).unwrap();
    match decode::<AgentState>(&bytes) {
        Err(DecodeError::Version { found, expected }) => {
            assert_eq!((found, expected), (SCHEMA_VERSION + 1, SCHEMA_VERSION))
        }
        other => panic!("expected a version error, got {other:?}"),
    }
}

#[test]
fn decode_stats_count_and_drop() {
    let mut stats = DecodeStats::default();
    assert!(stats.decode::<AgentState>("k/a", &[0xc1]).is_none());
    assert!(stats.decode::<AgentState>("k/a", &[]).is_none());
    assert!(stats.decode::<AgentState>("k/b", b"garbage").is_none());
    assert!(stats
        .decode::<AgentState>("k/a", &encode(&state()).unwrap())
        .is_some());
    assert_eq!(stats.total(), 3);
    assert_eq!(stats.per_key()["k/a"], 2);
}

proptest! {
    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_all(&bytes);
    }

    #[test]
    fn mutated_messages_never_panic(idx in 0usize..16, pos in 0usize..4096, val in any::<u8>()) {
        let all = all_encoded();
        let (_, mut bytes) = all[idx % all.len()].clone();
        let p = pos % bytes.len();
        bytes[p] = val;
        decode_all(&bytes);
    }
}
