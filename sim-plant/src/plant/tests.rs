//! Unit tests of the pure tick: free fall, hover, scoring, admission.

use super::*;
use swarm_core::so3;
use swarm_core::vehicle::default_vehicle_dir;
use swarm_core::G;

/// No aerodynamics, no motor lag, a noiseless IMU, no mocap: the numbers
/// below follow from rigid-body physics alone.
const QUIET: &str = r#"
[sim]
aero = false
motor_lag = false
[sensors.imu]
accel_noise_density = 0.0
gyro_noise_density = 0.0
accel_bias_random_walk = 0.0
gyro_bias_random_walk = 0.0
accel_bias_init_m_s2 = 0.0
gyro_bias_init_rad_s = 0.0
[sensors.mocap]
enabled = false
"#;

fn plant(name: &str, duration_s: f64, vehicles: &str) -> Plant {
    let text = format!("name = \"{name}\"\nduration_s = {duration_s:.1}\n{QUIET}\n{vehicles}");
    let sc = Scenario::from_toml(&text, Path::new("t.toml")).unwrap();
    let specs = load_vehicle_specs(&sc, &default_vehicle_dir()).unwrap();
    Plant::new(&sc, &specs, PlantOptions::default()).unwrap()
}

fn crazyflie_at(id: u32, p: [f64; 3], spawn: bool) -> String {
    format!("[[vehicles]]\nid = {id}\nvehicle = \"crazyflie\"\np = {p:?}\nspawn = {spawn}\n")
}

fn telemetry(p_est: [f64; 3], p_ref: Option<[f64; 3]>, mode: &str) -> Telemetry {
    Telemetry {
        p_est,
        p_var: [1e-6; 3],
        p_ref,
        mode: mode.into(),
        commands_dropped: 0,
        plans_missed: 0,
    }
}

fn rotors(speeds_rad_s: [f64; 4]) -> ActuatorCommand {
    ActuatorCommand::Rotors { speeds_rad_s }
}

/// Rotors stopped at 10 m: `z = z0 − g t²/2`, `v_z = −g t` (RK4 is exact
/// for a constant acceleration), and the accelerometer reads zero specific
/// force except in its first sample, taken at the hover thrust the
/// vehicle starts with.
#[test]
fn a_vehicle_with_stopped_rotors_falls_freely() {
    let mut p = plant("fall", 1.0, &crazyflie_at(0, [0.0, 0.0, 10.0], true));
    p.join(0).entered.unwrap();
    p.start();
    let (mut rows, mut imu) = (Vec::new(), Vec::new());
    while !p.done() {
        for f in p.frames([0]) {
            imu.extend(f.imu);
        }
        let tel = telemetry([0.0; 3], None, "fall");
        let out = p.tick(&TickInput::answered([(0, rotors([0.0; 4]), tel)]));
        assert!(out.events.is_empty(), "{:?}", out.events);
        rows.extend(out.rows);
    }
    let t = p.time();
    assert!((t - 1.0).abs() < 1e-12 && p.current_tick() == 200);
    let s = p.world().body(0).unwrap().state;
    assert!(
        (s.p.z - (10.0 - 0.5 * G * t * t)).abs() < 1e-9,
        "z {}",
        s.p.z
    );
    assert!((s.v.z + G * t).abs() < 1e-9, "v_z {}", s.v.z);
    assert!(s.p.xy().norm() < 1e-12 && s.w.norm() < 1e-12);
    // A row every 20 ms of the 1 s, each at the free-fall height of its time.
    assert_eq!(rows.len(), 50);
    for r in &rows {
        assert!(
            (r.p[2] - (10.0 - 0.5 * G * r.t * r.t)).abs() < 1e-9,
            "{r:?}"
        );
        assert!((r.v[2] + G * r.t).abs() < 1e-9 && r.mode == "fall");
    }
    // 200 Hz IMU, samples at steps 0, 5, …, 995.
    assert_eq!(imu.len(), 200);
    assert!((imu[0].accel[2] - G).abs() < 1e-9, "{:?}", imu[0]);
    for x in &imu[1..] {
        assert!(Vector3::from(x.accel).norm() < 1e-9, "{x:?}");
    }
}

/// Hover rotor speed `√(m g / (4 k_η))` on every rotor: thrust equals weight
/// and the rotor torques cancel, so the vehicle stays put and level, and
/// the accelerometer reads `+g` on body z. The estimate is reported 3 mm
/// off in x and 4 mm in z: the scorer's estimation RMSE is 5 mm; the
/// reference is the start, tracked to within the integrator's rounding.
#[test]
fn a_vehicle_at_hover_rotor_speed_stays_level_in_place() {
    let p0 = [0.5, -0.25, 1.0];
    let mut p = plant("hover", 2.0, &crazyflie_at(3, p0, true));
    let hover = p
        .world()
        .body(3)
        .unwrap()
        .model
        .params()
        .hover_rotor_speed();
    p.join(3).entered.unwrap();
    p.start();
    let mut imu = Vec::new();
    while !p.done() {
        for f in p.frames([3]) {
            imu.extend(f.imu);
        }
        let truth = p.observe(3).unwrap().p;
        let est = [truth.x + 0.003, truth.y, truth.z + 0.004];
        let tel = telemetry(est, Some(p0), "track");
        let out = p.tick(&TickInput::answered([(3, rotors([hover; 4]), tel)]));
        assert!(out.events.is_empty());
    }
    let s = p.world().body(3).unwrap().state;
    assert!((s.p - Vector3::from(p0)).norm() < 1e-9, "p {:?}", s.p);
    assert!(s.v.norm() < 1e-9 && s.w.norm() < 1e-9);
    let (roll, pitch, _) = so3::euler_rpy(&s.q);
    assert!(roll.abs() < 1e-9 && pitch.abs() < 1e-9);
    assert_eq!(imu.len(), 400);
    for x in &imu {
        let f = Vector3::from(x.accel) - Vector3::new(0.0, 0.0, G);
        assert!(
            f.norm() < 1e-9 && Vector3::from(x.gyro).norm() < 1e-12,
            "{x:?}"
        );
    }
    let r = p.report(true);
    assert_eq!((r.ticks, r.missed_ticks, r.collisions), (400, 0, 0));
    assert!(
        (r.est_rmse_m.unwrap() - 0.005).abs() < 1e-9,
        "{:?}",
        r.est_rmse_m
    );
    // against the reported reference (mode track); the scenario commands
    // no motion, so there is no commanded path to score against
    assert!(r.track_rmse_reported_m.unwrap() < 1e-9);
    assert_eq!(r.track_rmse_m, None);
    assert_eq!(r.agents[0].final_mode, "track");
    assert!((r.sim_time_s - 2.0).abs() < 1e-12);
}

/// Joins are checked against the scenario, a `spawn = false` vehicle
/// enters at its start on joining, commands beyond the rotor limits are
/// clamped and counted, wheel commands to a multirotor are refused, and a
/// member without an answer is scored as `missed`.
#[test]
fn admission_late_entry_and_missed_ticks() {
    let vehicles =
        crazyflie_at(0, [0.0, 0.0, 0.0], true) + &crazyflie_at(1, [1.0, 0.0, 0.0], false);
    let mut p = plant("admit", 1.0, &vehicles);
    assert_eq!(
        p.admit_join(7, "crazyflie").unwrap_err().class,
        RejectClass::WrongId
    );
    assert_eq!(
        p.admit_join(0, "hummingbird").unwrap_err().class,
        RejectClass::Invalid
    );
    assert!(p.admit_join(1, "crazyflie").is_ok());
    assert!(p.world().body(1).is_none());
    let joined = p.join(1);
    joined.entered.unwrap();
    assert_eq!(joined.event.event, EventKind::AgentJoined { id: 1 });
    assert_eq!(
        p.world().body(1).unwrap().state.p,
        Vector3::new(1.0, 0.0, 0.0)
    );
    assert_eq!(p.idle_command(1), rotors([0.0; 4]));

    let max = p
        .world()
        .body(1)
        .unwrap()
        .model
        .params()
        .rotor_speed_max_rad_s;
    let mut a = Actuators {
        schema: SCHEMA_VERSION,
        id: 1,
        tick: 0,
        command: rotors([1.2 * max; 4]),
        telemetry: telemetry([1.0, 0.0, 0.0], None, "hover"),
        last_tick_compute_us: None,
    };
    p.admit(&mut a).unwrap();
    let max = p
        .world()
        .body(1)
        .unwrap()
        .model
        .params()
        .rotor_speed_max_rad_s;
    assert_eq!(a.command, rotors([max; 4]));
    assert_eq!(p.clamped_commands(), 1);
    a.command = ActuatorCommand::Wheels {
        voltage_v: [1.0; 2],
    };
    assert!(p.admit(&mut a).is_err());

    // Agent 1 answers, agent 0 misses the tick (it holds its idle command).
    let mut input = TickInput::answered([(1, rotors([0.0; 4]), a.telemetry.clone())]);
    input.commands.insert(0, p.idle_command(0));
    input.missed.push(0);
    let out = p.tick(&input);
    let modes: Vec<(u32, &str)> = out.rows.iter().map(|r| (r.id, r.mode.as_str())).collect();
    assert_eq!(modes, vec![(0, "missed"), (1, "hover")]);
    assert_eq!(out.rows[0].estimate, None);
    assert_eq!(out.rows[0].to_string(), "0.0000,0,missed,0.000000,0.000000,0.000000,,,,,,,0.00000,0.00000,0.00000,0.00000,-0.00000,0.00000,,,");
    let r = p.report(false);
    assert_eq!(r.missed_ticks, 1);
    assert_eq!(
        r.agents.iter().map(|a| a.missed_ticks).collect::<Vec<_>>(),
        vec![1, 0]
    );
    let left = p.leave(1);
    assert_eq!(left.event, EventKind::AgentLeft { id: 1 });
    assert!(p.world().body(1).is_none() && p.frames([1]).is_empty());
}

/// A ground robot without slip under equal wheel voltages drives straight:
/// heading and lateral position stay, and the distance travelled is the
/// wheel radius times the wheel angle the encoders count (to one count).
/// A kidnapping moves it sideways without its encoders seeing it.
#[test]
fn a_ground_robot_drives_straight_and_can_be_kidnapped() {
    let text = r#"
name = "drive"
duration_s = 0.5
[sim]
physics_hz = 1000.0
control_hz = 1000.0
[ground]
slip_variance_per_m = 0.0
slip_scale_error = [0.0, 0.0]
[[ground.tables]]
origin_m = [0.0, 0.0]
[[vehicles]]
id = 4
vehicle = "eurobot"
p = [0.5, 0.5, 0.0]
"#;
    let sc = Scenario::from_toml(text, Path::new("drive.toml")).unwrap();
    let specs = load_vehicle_specs(&sc, &default_vehicle_dir()).unwrap();
    let VehicleSpec::DiffDrive(params) = &specs[0] else {
        panic!("eurobot is a ground robot");
    };
    let mut p = Plant::new(&sc, &specs, PlantOptions::default()).unwrap();
    p.join(4).entered.unwrap();
    assert_eq!(
        p.idle_command(4),
        ActuatorCommand::Wheels {
            voltage_v: [0.0; 2]
        }
    );
    let wheels = ActuatorCommand::Wheels {
        voltage_v: [3.0; 2],
    };
    let (mut edges, mut rows) = (0, Vec::new());
    while !p.done() {
        if p.current_tick() == 250 {
            let mut pose = p.ground().drive(4).unwrap().pose();
            pose.y_m += 0.1;
            p.set_ground_pose(4, pose).unwrap();
        }
        let f = p.frames([4]).pop().unwrap();
        assert!(f.encoder_ticks.is_some() && f.imu.is_empty());
        edges += f.tower_edges.len();
        let tel = telemetry([0.0; 3], Some([9.0; 3]), "drive");
        rows.extend(p.tick(&TickInput::answered([(4, wheels, tel)])).rows);
    }
    let o = p.observe(4).unwrap();
    let ticks = p.ground().drive(4).unwrap().encoder_ticks();
    let rolled = ticks[0] as f64 * params.rad_per_tick() * params.wheel_radius_m;
    let quantum = params.rad_per_tick() * params.wheel_radius_m;
    assert_eq!(ticks[0], ticks[1]);
    assert!(rolled > 0.05, "rolled {rolled} m");
    assert!(
        (o.p.x - 0.5 - rolled).abs() <= 2.0 * quantum,
        "x {} rolled {rolled}",
        o.p.x
    );
    assert!((o.p.y - 0.6).abs() < 1e-9 && o.rpy[2].abs() < 1e-9, "{o:?}");
    assert_eq!((o.p.z, o.rpy[0], o.rpy[1]), (0.0, 0.0, 0.0));
    assert!(edges > 0);
    // Ground rows: no reference, level, on the floor.
    let r = &rows[1];
    assert_eq!(r.reference, None);
    let line = r.to_string();
    let cols: Vec<&str> = line.split(',').collect();
    assert_eq!(cols.len(), TELEMETRY_HEADER.split(',').count());
    assert_eq!(&cols[9..12], &["", "", ""]);
    assert_eq!(&cols[14..17], &["0.00000", "0.00000", "0.00000"]);
    let report = p.report(true);
    assert_eq!((report.collisions, report.score), (0, Some(0)));
    assert!(
        report.track_rmse_m.is_none() && report.track_rmse_reported_m.is_none(),
        "ground robots are not scored on a reference"
    );
}

/// A lost robot (its agent left unasked) stays in the world and in the
/// telemetry (mode `lost`): its motors hold the last command, here the
/// hover speed, for [`COMMAND_HOLD_S`] after its last answer, then stop,
/// and it falls freely (`z = z0 − g t²/2` from that moment).
#[test]
fn a_lost_robot_holds_its_last_command_for_the_hold_time_then_falls() {
    let z0 = 5.0;
    let mut p = plant("lost", 1.5, &crazyflie_at(3, [0.0, 0.0, z0], true));
    let hover = p
        .world()
        .body(3)
        .unwrap()
        .model
        .params()
        .hover_rotor_speed();
    p.join(3).entered.unwrap();
    let mut t_last = 0.0;
    while p.time() < 0.2 - 1e-9 {
        p.frames([3]);
        t_last = p.time();
        let tel = telemetry([0.0, 0.0, z0], None, "hover");
        p.tick(&TickInput::answered([(3, rotors([hover; 4]), tel)]));
    }
    let e = p.lose(3, true).expect("an event the first time");
    assert_eq!(e.event, EventKind::AgentLost { id: 3 });
    assert!(p.lose(3, true).is_none(), "lost once");
    let t_stop = t_last + COMMAND_HOLD_S;
    let mut rows = Vec::new();
    while !p.done() {
        let z = p.observe(3).unwrap().p.z;
        if p.time() <= t_stop + 1e-9 {
            assert!(
                (z - z0).abs() < 1e-9,
                "holds hover at t {}: z {z}",
                p.time()
            );
        }
        rows.extend(p.tick(&TickInput::default()).rows);
    }
    let fall_s = p.time() - t_stop;
    let z = p.observe(3).unwrap().p.z;
    assert!(
        (z - (z0 - 0.5 * G * fall_s * fall_s)).abs() < 1e-9,
        "z {z} after {fall_s} s of free fall"
    );
    assert!(!rows.is_empty() && rows.iter().all(|r| r.id == 3 && r.mode == "lost"));
    let r = p.report(true);
    assert_eq!(r.lost_agents, vec![3]);
    assert_eq!(r.agents[0].final_mode, "lost");
}

/// A vehicle at hover rotor speeds, aero on, for 1 s in the air `wind`
/// (a `[sim.wind]` table, or nothing): its final state.
fn hover_in(wind: &str) -> crate::multirotor::MultirotorState {
    let text = format!(
        "name = \"wind\"\nduration_s = 1.0\n[sim]\naero = true\n{wind}\n{}",
        crazyflie_at(0, [0.0, 0.0, 5.0], true)
    );
    let sc = Scenario::from_toml(&text, Path::new("t.toml")).unwrap();
    let specs = load_vehicle_specs(&sc, &default_vehicle_dir()).unwrap();
    let mut p = Plant::new(&sc, &specs, PlantOptions::default()).unwrap();
    p.join(0).entered.unwrap();
    let VehicleSpec::Multirotor(m) = &specs[0] else {
        unreachable!()
    };
    let hover = rotors([m.hover_rotor_speed(); 4]);
    while !p.done() {
        p.frames([0]);
        let tel = telemetry([0.0; 3], None, "hover");
        p.tick(&TickInput::answered([(0, hover, tel)]));
    }
    p.world().body(0).unwrap().state
}

#[test]
fn the_wind_pushes_a_hovering_vehicle_downwind_through_the_rotor_drag() {
    let still = hover_in("");
    // a calm [sim.wind] is still air, bit for bit
    assert_eq!(hover_in("[sim.wind]\nmean_m_s = [0.0, 0.0, 0.0]"), still);
    let windy = hover_in("[sim.wind]\nmean_m_s = [0.0, 3.0, 0.0]");
    // rotor drag −Ω k_d (v − w) per rotor: the vehicle accelerates along +y
    assert!(
        windy.v.y > 0.05 && windy.p.y > still.p.y + 0.01,
        "{windy:?}"
    );
    assert!(windy.v.x.abs() < 0.2 * windy.v.y, "{windy:?}");
    // turbulence: reproducible, and different from the mean alone
    let gusty = "[sim.wind]\nmean_m_s = [0.0, 3.0, 0.0]\nturbulence = \"dryden\"\nsigma_m_s = 1.0";
    assert_eq!(hover_in(gusty), hover_in(gusty));
    assert_ne!(hover_in(gusty), windy);
}
