use super::*;
use proptest::prelude::*;
use std::path::Path;
use swarm_core::vehicle::VehicleSpec;
use swarm_proto::agent_to_agent::SlotAge;
use swarm_proto::operator::{CommandWaypoint, FormationShape, RollPass};
use swarm_proto::plant_to_agent::ImuSample;
use swarm_proto::trajectory::Segment;
use swarm_proto::SCHEMA_VERSION;

fn crazyflie() -> MultirotorParams {
    VehicleSpec::shipped_multirotor("crazyflie").expect("a shipped vehicle")
}

/// One crazyflie at the origin, flight volume [-5, 5] × [-5, 5] × [-1, 4] m.
fn limits() -> CommandLimits {
    let text = "name = \"t\"\nduration_s = 10.0\n[sim.geofence]\nmin_m = [-5.0, -5.0, -1.0]\nmax_m = [5.0, 5.0, 4.0]\n[[vehicles]]\nid = 0\nvehicle = \"crazyflie\"\n";
    let s = Scenario::from_toml(text, Path::new("t.toml")).unwrap();
    CommandLimits::new(&s, Some(&crazyflie()))
}

const HOVER: [f64; 3] = [0.0, 0.0, 1.0];

fn class(r: Checked) -> RejectClass {
    r.expect_err("expected a refusal").class
}

fn go_to(p: [f64; 3], duration_s: f64) -> CommandKind {
    CommandKind::GoTo {
        p,
        yaw: 0.0,
        duration_s,
    }
}

/// One command of every kind, each within every limit.
fn sane_commands() -> Vec<CommandKind> {
    vec![
        CommandKind::Hover,
        CommandKind::Takeoff {
            height_m: 1.0,
            duration_s: 2.0,
        },
        CommandKind::Land { duration_s: 2.0 },
        go_to([2.0, 1.0, 1.5], 3.0),
        CommandKind::FollowTrajectory {
            trajectory: Trajectory::line(1.0, HOVER.into(), Vector3::new(2.0, 0.0, 1.0), 0.0, 2.0),
        },
        CommandKind::Circle {
            center: HOVER,
            radius_m: 1.0,
            period_s: 6.0,
            laps: 2.0,
            ramp_s: 1.0,
        },
        CommandKind::FigureEight {
            center: HOVER,
            size_m: [1.0, 0.6],
            period_s: 8.0,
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
                    p_m: [1.0, 1.0, 1.2],
                    yaw_rad: Some(0.5),
                },
            ],
            v_max_m_s: 2.0,
            a_max_m_s2: 3.0,
            max_thrust_fraction: Some(0.8),
            refine_times: false,
        },
        CommandKind::Formation {
            shape: FormationShape::Circle,
            scale_m: 2.0,
            center_m: HOVER,
            yaw_rad: 0.0,
            aspect: 0.5,
            corner: 0.0,
            leaders: vec![0],
            path_to_m: Some([2.0, 0.0, 1.0]),
            speed_m_s: 1.0,
        },
        CommandKind::RollPass(RollPass {
            through_m: [1.5, 0.0, 1.0],
            speed_m_s: 2.0,
            roll_rad: 1.57,
            rise_s: 0.1,
            hold_s: 0.05,
            approach_s: 2.0,
        }),
    ]
}

#[test]
fn the_limits_follow_the_vehicle_and_the_scenario() {
    let l = limits();
    // crazyflie: 4 · 2.3e-8 · 2500² N over 0.03 kg = 19.17 m/s², minus g
    assert!((l.max_thrust_accel_m_s2 - 4.0 * 2.3e-8 * 2500.0_f64.powi(2) / 0.03).abs() < 1e-9);
    assert!((l.max_accel_m_s2 - (l.max_thrust_accel_m_s2 - 9.81)).abs() < 1e-12);
    assert_eq!(l.max_speed_m_s, 10.0);
    assert_eq!(l.geofence.max_m, [5.0, 5.0, 4.0]);
}

#[test]
fn sane_commands_of_every_kind_are_accepted() {
    let l = limits();
    for c in sane_commands() {
        assert_eq!(l.check(&c, HOVER), Ok(()), "{c:?}");
    }
    assert_eq!(l.check_at(None), Ok(()));
    assert_eq!(l.check_at(Some(12.5)), Ok(()));
}

#[test]
fn the_reported_go_to_is_refused() {
    // the broadcast that crashed a formation: finite, so it passed decoding
    let l = limits();
    let c = go_to([1e300, -1e300, 1e300], 1e-300);
    let r = l.check(&c, HOVER).unwrap_err();
    assert_eq!(r.class, RejectClass::OutOfRange);
    assert!(
        r.reason.contains("duration_s") && r.reason.contains("1e-300"),
        "{r}"
    );
    // with a sane duration the target is outside the flight volume
    let r = l
        .check(&go_to([1e300, -1e300, 1e300], 10.0), HOVER)
        .unwrap_err();
    assert_eq!(r.class, RejectClass::Geofence);
    assert!(r.reason.contains("go_to target"), "{r}");
}

#[test]
fn absurd_values_of_every_kind_are_refused_with_their_class() {
    let l = limits();
    let nan = f64::NAN;
    let cases: Vec<(CommandKind, RejectClass)> = vec![
        (
            CommandKind::Takeoff {
                height_m: nan,
                duration_s: 2.0,
            },
            RejectClass::NonFinite,
        ),
        (
            CommandKind::Takeoff {
                height_m: 10.0,
                duration_s: 20.0,
            },
            RejectClass::Geofence,
        ),
        (
            CommandKind::Land { duration_s: -1.0 },
            RejectClass::OutOfRange,
        ),
        (
            CommandKind::Land { duration_s: 1e12 },
            RejectClass::OutOfRange,
        ),
        (go_to([1.0, 0.0, 1.0], 1e-300), RejectClass::OutOfRange),
        (go_to([1.0, 0.0, 1.0], 1e12), RejectClass::OutOfRange),
        (go_to([nan, 0.0, 1.0], 2.0), RejectClass::NonFinite),
        (go_to([0.0, 0.0, 5.0], 20.0), RejectClass::Geofence),
        // 4 m in 0.5 s: peak 15 m/s
        (go_to([4.0, 0.0, 1.0], 0.5), RejectClass::VehicleLimit),
        // 2 m in 0.5 s: 7.5 m/s peak (fine) but 46 m/s² peak acceleration
        (go_to([2.0, 0.0, 1.0], 0.5), RejectClass::VehicleLimit),
        (
            CommandKind::FollowTrajectory {
                trajectory: Trajectory::line(
                    1.0,
                    HOVER.into(),
                    Vector3::new(4.0, 0.0, 1.0),
                    0.0,
                    0.6,
                ),
            },
            RejectClass::VehicleLimit,
        ),
        (
            CommandKind::FollowTrajectory {
                trajectory: Trajectory::line(
                    1.0,
                    HOVER.into(),
                    Vector3::new(40.0, 0.0, 1.0),
                    0.0,
                    30.0,
                ),
            },
            RejectClass::Geofence,
        ),
        (
            CommandKind::FollowTrajectory {
                trajectory: Trajectory {
                    t0_s: 0.0,
                    segments: vec![
                        Segment {
                            duration_s: 0.01,
                            x: vec![0.0],
                            y: vec![0.0],
                            z: vec![1.0],
                            yaw: vec![0.0],
                        };
                        MAX_SEGMENTS + 1
                    ],
                },
            },
            RejectClass::TooLarge,
        ),
        (
            CommandKind::FollowTrajectory {
                trajectory: Trajectory {
                    t0_s: 0.0,
                    segments: vec![Segment {
                        duration_s: 1.0,
                        x: vec![0.0; 40],
                        y: vec![0.0],
                        z: vec![1.0],
                        yaw: vec![0.0],
                    }],
                },
            },
            RejectClass::TooLarge,
        ),
        (
            CommandKind::Circle {
                center: HOVER,
                radius_m: 1.0,
                period_s: 6.0,
                laps: 1e9,
                ramp_s: 1.0,
            },
            RejectClass::TooLarge,
        ),
        (
            CommandKind::Circle {
                center: HOVER,
                radius_m: 5.5,
                period_s: 6.0,
                laps: 1.0,
                ramp_s: 1.0,
            },
            RejectClass::Geofence,
        ),
        (
            // 2 m radius in 1 s: 12.6 m/s
            CommandKind::Circle {
                center: HOVER,
                radius_m: 2.0,
                period_s: 1.0,
                laps: 1.0,
                ramp_s: 1.0,
            },
            RejectClass::VehicleLimit,
        ),
        (
            CommandKind::FigureEight {
                center: HOVER,
                size_m: [1.0, 1e300],
                period_s: 8.0,
                laps: 1.0,
                ramp_s: 1.0,
            },
            RejectClass::OutOfRange,
        ),
        (
            CommandKind::FigureEight {
                center: HOVER,
                size_m: [1.0, 0.5],
                period_s: 1.0,
                laps: 1.0,
                ramp_s: 1.0,
            },
            RejectClass::VehicleLimit,
        ),
        (
            CommandKind::FlyWaypoints {
                waypoints: vec![
                    CommandWaypoint {
                        p_m: HOVER,
                        yaw_rad: None
                    };
                    MAX_WAYPOINTS + 1
                ],
                v_max_m_s: 1.0,
                a_max_m_s2: 1.0,
                max_thrust_fraction: None,
                refine_times: false,
            },
            RejectClass::TooLarge,
        ),
        (
            CommandKind::FlyWaypoints {
                waypoints: vec![CommandWaypoint {
                    p_m: [1.0, 0.0, 1.0],
                    yaw_rad: None,
                }],
                v_max_m_s: 1.0,
                a_max_m_s2: 100.0,
                max_thrust_fraction: None,
                refine_times: false,
            },
            RejectClass::VehicleLimit,
        ),
        (
            CommandKind::Formation {
                shape: FormationShape::Circle,
                scale_m: 1e300,
                center_m: HOVER,
                yaw_rad: 0.0,
                aspect: 0.5,
                corner: 0.0,
                leaders: vec![],
                path_to_m: None,
                speed_m_s: 1.0,
            },
            RejectClass::OutOfRange,
        ),
        (
            CommandKind::Formation {
                shape: FormationShape::Circle,
                scale_m: 2.0,
                center_m: HOVER,
                yaw_rad: 0.0,
                aspect: 0.5,
                corner: 0.0,
                leaders: vec![],
                path_to_m: Some([100.0, 0.0, 1.0]),
                speed_m_s: 1.0,
            },
            RejectClass::Geofence,
        ),
        (
            CommandKind::RollPass(RollPass {
                through_m: [1.5, 0.0, 1.0],
                speed_m_s: 1e300,
                roll_rad: 1.57,
                rise_s: 0.1,
                hold_s: 0.05,
                approach_s: 2.0,
            }),
            RejectClass::VehicleLimit,
        ),
    ];
    for (c, want) in cases {
        assert_eq!(class(l.check(&c, HOVER)), want, "{c:?}");
    }
    assert_eq!(class(l.check_at(Some(f64::NAN))), RejectClass::NonFinite);
    assert_eq!(class(l.check_at(Some(-1.0))), RejectClass::OutOfRange);
    assert_eq!(class(l.check_at(Some(1e300))), RejectClass::OutOfRange);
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

#[test]
fn incidents_are_checked_against_the_flight_volume() {
    let l = limits();
    assert_eq!(l.check_incident(&incident()), Ok(()));
    let with = |f: &dyn Fn(&mut Incident)| {
        let mut i = incident();
        f(&mut i);
        class(l.check_incident(&i))
    };
    assert_eq!(with(&|i| i.p_m = [1e300, 0.0, 0.0]), RejectClass::Geofence);
    assert_eq!(with(&|i| i.p_m[1] = f64::NAN), RejectClass::NonFinite);
    assert_eq!(with(&|i| i.standoff_m = -1.0), RejectClass::OutOfRange);
    assert_eq!(with(&|i| i.altitude_m = 1e300), RejectClass::OutOfRange);
    assert_eq!(
        with(&|i| i.radius_m = 1e-300 * 0.0),
        RejectClass::OutOfRange
    );
    assert_eq!(
        with(&|i| std::mem::swap(&mut i.building_min_m, &mut i.building_max_m)),
        RejectClass::OutOfRange
    );
}

fn neighbour() -> NeighbourState {
    NeighbourState {
        schema: SCHEMA_VERSION,
        t: 5.0,
        p: [1.0, 0.0, 1.0],
        v: [0.5, 0.0, 0.0],
        center_offset: [-1.0, 0.0, 0.0],
        center_velocity: [0.0; 3],
        center_acceleration: [0.0; 3],
        slot: Some(2),
        slot_error_m: 0.1,
        proposal: None,
        layout_n: 12,
        occupied: vec![SlotAge {
            slot: 2,
            age_s: 0.0,
            best_age_s: 0.0,
            p: [1.0, 0.0, 1.0],
            error_m: 0.1,
        }],
    }
}

#[test]
fn neighbour_messages_are_checked_for_values_and_time() {
    let l = limits();
    assert_eq!(l.check_neighbour(&neighbour(), Some(5.0)), Ok(()));
    assert_eq!(l.check_neighbour(&neighbour(), None), Ok(()));
    // what a robot publishes before it has claimed a slot
    let unclaimed = NeighbourState {
        slot: None,
        slot_error_m: swarm_formation::assignment::NO_SLOT_ERROR_M,
        occupied: vec![],
        ..neighbour()
    };
    assert_eq!(l.check_neighbour(&unclaimed, Some(5.0)), Ok(()));
    let with = |f: &dyn Fn(&mut NeighbourState), now: Option<f64>| {
        let mut m = neighbour();
        f(&mut m);
        class(l.check_neighbour(&m, now))
    };
    assert_eq!(with(&|m| m.p[0] = f64::NAN, None), RejectClass::NonFinite);
    assert_eq!(with(&|m| m.p[0] = 1e300, None), RejectClass::Geofence);
    assert_eq!(
        with(&|m| m.v = [1e3, 0.0, 0.0], None),
        RejectClass::VehicleLimit
    );
    assert_eq!(with(&|m| m.t = 100.0, Some(5.0)), RejectClass::Future);
    assert_eq!(with(&|m| m.t = 0.0, Some(50.0)), RejectClass::Stale);
    assert_eq!(with(&|m| m.t = -1.0, None), RejectClass::OutOfRange);
    assert_eq!(
        with(&|m| m.center_offset[2] = 1e300, None),
        RejectClass::OutOfRange
    );
    assert_eq!(
        with(&|m| m.slot_error_m = 1e300, None),
        RejectClass::OutOfRange
    );
    assert_eq!(
        with(&|m| m.occupied = vec![m.occupied[0]; 5000], None),
        RejectClass::TooLarge
    );
}

#[test]
fn sensor_frames_must_move_forward() {
    let frame = |tick: u64, t: f64| {
        let mut f = SensorFrame::new(0, tick, t, 0.005);
        f.imu.push(ImuSample {
            t,
            accel: [0.0, 0.0, 9.81],
            gyro: [0.0; 3],
        });
        f
    };
    assert_eq!(check_frame_order(None, &frame(7, 0.035)), Ok(()));
    assert_eq!(check_frame_order(Some((6, 0.03)), &frame(7, 0.035)), Ok(()));
    assert_eq!(
        class(check_frame_order(Some((7, 0.035)), &frame(7, 0.035))),
        RejectClass::Stale
    );
    assert_eq!(
        class(check_frame_order(Some((7, 0.035)), &frame(8, 0.0))),
        RejectClass::Stale
    );
    assert_eq!(
        class(check_frame_order(Some((7, 0.035)), &frame(u64::MAX, 0.04))),
        RejectClass::Future
    );
    assert_eq!(
        class(check_frame_order(Some((7, 0.035)), &frame(8, 1e6))),
        RejectClass::Future
    );
}

proptest! {
    /// Any go_to inside the flight volume whose quintic line stays within
    /// the speed and thrust limits is accepted; any other is refused with
    /// the class of the limit it breaks.
    #[test]
    fn go_to_is_accepted_exactly_within_the_limits(
        x in -8.0f64..8.0, y in -8.0f64..8.0, z in -2.0f64..6.0,
        duration_s in 0.01f64..20.0,
    ) {
        let l = limits();
        let d = (Vector3::new(x, y, z) - Vector3::from(HOVER)).norm();
        let inside = l.geofence.contains([x, y, z]);
        let fast = 15.0 / 8.0 * d / duration_s > l.max_speed_m_s * (1.0 + 1e-6)
            || 10.0 / 3f64.sqrt() * d / (duration_s * duration_s) > l.max_accel_m_s2 * (1.0 + 1e-6);
        let r = l.check(&go_to([x, y, z], duration_s), HOVER);
        if duration_s < l.min_duration_s {
            prop_assert_eq!(r.unwrap_err().class, RejectClass::OutOfRange);
        } else if !inside {
            prop_assert_eq!(r.unwrap_err().class, RejectClass::Geofence);
        } else if fast {
            prop_assert_eq!(r.unwrap_err().class, RejectClass::VehicleLimit);
        } else {
            prop_assert_eq!(r, Ok(()));
            // and the line really stays within them (sampled)
            let tr = Trajectory::line(0.0, HOVER.into(), Vector3::new(x, y, z), 0.0, duration_s);
            for k in 0..=100 {
                let f = tr.eval(duration_s * k as f64 / 100.0);
                prop_assert!(f.v.norm() <= l.max_speed_m_s * (1.0 + 1e-6));
                prop_assert!(f.a.norm() <= l.max_accel_m_s2 * (1.0 + 1e-6));
            }
        }
    }

    /// No number, however absurd, makes a check panic, and anything
    /// non-finite is refused.
    #[test]
    fn no_input_panics_and_non_finite_is_refused(
        v in prop_oneof![
            Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY),
            Just(1e300), Just(-1e300), Just(1e-300), Just(-1e-300), Just(0.0),
            any::<f64>(),
        ],
        which in 0usize..6,
    ) {
        let l = limits();
        let cmd = match which {
            0 => go_to([v, 0.0, 1.0], 2.0),
            1 => go_to([1.0, 0.0, 1.0], v),
            2 => CommandKind::Circle { center: HOVER, radius_m: v, period_s: 6.0, laps: 1.0, ramp_s: 1.0 },
            3 => CommandKind::Circle { center: HOVER, radius_m: 1.0, period_s: 6.0, laps: v, ramp_s: 1.0 },
            4 => CommandKind::Takeoff { height_m: 1.0, duration_s: v },
            _ => CommandKind::FollowTrajectory {
                trajectory: Trajectory::line(1.0, HOVER.into(), Vector3::new(1.0, v, 1.0), 0.0, 2.0),
            },
        };
        let r = l.check(&cmd, HOVER);
        if !v.is_finite() {
            prop_assert!(r.is_err());
        }
        let mut inc = incident();
        inc.standoff_m = v;
        let r = l.check_incident(&inc);
        prop_assert!(v.is_finite() || r.is_err());
        let mut m = neighbour();
        m.v[1] = v;
        let r = l.check_neighbour(&m, Some(5.0));
        prop_assert!(v.is_finite() || r.is_err());
    }
}
