//! The differential-drive robots of a run, beside the multirotors of
//! [`crate::world::World`] in the same lockstep loop.
//!
//! Each ground robot stands on its own Eurobot table (`[[ground.tables]]`
//! of the scenario, layout [`ArenaLayout::eurobot`], axis-aligned, corner
//! `(0, 0)` at `origin_m`) and is simulated in table coordinates exactly as
//! the pure match harness (`agent/tests/ground_match.rs`) does it, per 1 kHz
//! step: [`DiffDrive::step`] under the held motor voltages (walls,
//! obstacles and the table's [`ScriptedOpponent`] as contacts), the
//! [`LaserTower`] sweep over the step (fixed beacons and the opponent's
//! beacon), then [`ArenaObjects::update`] (pick-up and deposit, the score).
//! World coordinates are table coordinates plus `origin_m`, at z = 0.
//!
//! Contacts counted as collisions (each contact *episode* once, as
//! `DiffDrive` counts them): wall, obstacle, opponent, robot–robot
//! (footprint circles of two ground robots overlapping) and robot–multirotor
//! (a multirotor's collision sphere inside the robot's footprint cylinder of
//! height [`ROBOT_HEIGHT_M`]). A wall contact while the robot's centre is in
//! its own base is the start-up calibration (the robot backs into the base
//! walls on purpose, report §7.1): it is reported (`wall_contact` with
//! `in_base = true`) but is not a collision.
//!
//! One robot per table: the table's objects (targets, score) belong to it.
//! The wheel PI runs in the agent, so the plant integrates ground robots
//! only at `sim.physics_hz = sim.control_hz = 1000` (checked by [`GroundWorld::new`]).

use std::collections::BTreeMap;
use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::geometry::Pose2;
use swarm_core::scenario::{GroundConfig, SimConfig, VehicleEntry};
use swarm_core::so3::wrap_pi;
use swarm_proto::plant::EventKind;
use swarm_proto::plant_to_agent::{SensorFrame, TowerEdgeSample};

use crate::ground::arena::{ArenaLayout, ArenaObjects, ScriptedOpponent};
use crate::ground::diff_drive::{ContactCounts, DiffDrive, Disc, SlipModel};
use crate::ground::laser_tower::LaserTower;
use crate::world::World;

/// Eurobot's height limit for a robot (rules: 350 mm), used as the height of
/// the footprint cylinder against multirotors, m.
pub const ROBOT_HEIGHT_M: f64 = 0.35;
pub use swarm_core::diff_drive::GROUND_CONTROL_HZ;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GroundWorldError {
    #[error(
        "ground robots need sim.physics_hz = sim.control_hz = {GROUND_CONTROL_HZ} (the wheel PI runs in the agent at 1 kHz); got physics {physics_hz} Hz, control {control_hz} Hz"
    )]
    Rate { physics_hz: f64, control_hz: f64 },
    #[error("ground vehicle {0}: its start p is on no [[ground.tables]] table")]
    NoTable(u32),
    #[error(
        "ground vehicle {id}: table {table} already holds vehicle {other} (one robot per table)"
    )]
    TableTaken { id: u32, table: usize, other: u32 },
    #[error("ground vehicle {0}: id already in the ground world")]
    Duplicate(u32),
    #[error("no ground vehicle {0}")]
    Unknown(u32),
}

/// One simulated robot and its table.
#[derive(Debug, Clone)]
struct Robot {
    table: usize,
    origin_m: [f64; 2],
    drive: DiffDrive,
    tower: LaserTower,
    objects: ArenaObjects,
    opponent: Option<ScriptedOpponent>,
    voltage_v: [f64; 2],
    /// Tower edges since the last frame.
    edges: Vec<TowerEdgeSample>,
    counts: ContactCounts,
    /// Velocity (world) and yaw rate from the last step, for telemetry.
    v_m_s: [f64; 2],
    yaw_rate_rad_s: f64,
}

impl Robot {
    fn world_xy(&self) -> [f64; 2] {
        let p = self.drive.pose();
        [self.origin_m[0] + p.x_m, self.origin_m[1] + p.y_m]
    }
}

/// Ground truth of a ground robot in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundTruth {
    pub p: [f64; 3],
    pub v: [f64; 3],
    pub yaw_rad: f64,
    pub yaw_rate_rad_s: f64,
}

/// A contact or scoring event of one step, with the robots it involves.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundEvent {
    pub involved: Vec<u32>,
    pub kind: EventKind,
    /// Whether it counts as a collision in the run summary.
    pub collision: bool,
}

/// Every ground robot of the run.
#[derive(Debug, Clone)]
pub struct GroundWorld {
    config: GroundConfig,
    layout: ArenaLayout,
    robots: BTreeMap<u32, Robot>,
    /// Pairs (robot, other robot or multirotor) currently touching.
    touching: BTreeMap<(u32, u32), ()>,
    min_separation_m: Option<f64>,
    contacts: u64,
}

impl GroundWorld {
    /// An empty ground world; fails if `sim` cannot run ground robots and
    /// the scenario has any (`has_ground`).
    pub fn new(
        config: &GroundConfig,
        sim: &SimConfig,
        has_ground: bool,
    ) -> Result<Self, GroundWorldError> {
        let rate_ok = (sim.physics_hz - GROUND_CONTROL_HZ).abs() < 1e-9
            && (sim.control_hz - GROUND_CONTROL_HZ).abs() < 1e-9;
        if has_ground && !rate_ok {
            return Err(GroundWorldError::Rate {
                physics_hz: sim.physics_hz,
                control_hz: sim.control_hz,
            });
        }
        Ok(Self {
            config: config.clone(),
            layout: ArenaLayout::eurobot(),
            robots: BTreeMap::new(),
            touching: BTreeMap::new(),
            min_separation_m: None,
            contacts: 0,
        })
    }

    pub fn is_empty(&self) -> bool {
        self.robots.is_empty()
    }

    pub fn contains(&self, id: u32) -> bool {
        self.robots.contains_key(&id)
    }

    /// Put a robot on the table that contains its start `entry.p` (true
    /// pose: `entry.p`, `entry.yaw`). `seed` is the run's seed; the robot's
    /// slip and tower noise streams are derived from it and its id.
    pub fn add(
        &mut self,
        entry: &VehicleEntry,
        params: DiffDriveParams,
        seed: u64,
    ) -> Result<(), GroundWorldError> {
        if self.robots.contains_key(&entry.id) {
            return Err(GroundWorldError::Duplicate(entry.id));
        }
        let table = self
            .config
            .table_of(entry.p)
            .ok_or(GroundWorldError::NoTable(entry.id))?;
        if let Some((other, _)) = self.robots.iter().find(|(_, r)| r.table == table) {
            return Err(GroundWorldError::TableTaken {
                id: entry.id,
                table,
                other: *other,
            });
        }
        let tc = &self.config.tables[table];
        let pose = Pose2 {
            x_m: entry.p[0] - tc.origin_m[0],
            y_m: entry.p[1] - tc.origin_m[1],
            theta_rad: wrap_pi(entry.yaw),
        };
        let slip = SlipModel {
            variance_per_m: self.config.slip_variance_per_m,
            scale_error: self.config.slip_scale_error,
        };
        let s = seed ^ (u64::from(entry.id) << 32) ^ 0x6772_6f75_6e64;
        let tower = LaserTower::new(
            params.tower_rate_hz,
            params.tower_angle_noise_rad,
            s ^ 0x5eed,
        );
        let opponent = tc.opponent.as_ref().map(ScriptedOpponent::from);
        self.robots.insert(
            entry.id,
            Robot {
                table,
                origin_m: tc.origin_m,
                drive: DiffDrive::new(params, pose, slip, s),
                tower,
                objects: ArenaObjects::new(&self.layout),
                opponent,
                voltage_v: [0.0; 2],
                edges: Vec::new(),
                counts: ContactCounts::default(),
                v_m_s: [0.0; 2],
                yaw_rate_rad_s: 0.0,
            },
        );
        Ok(())
    }

    /// Remove a robot (its agent left).
    pub fn remove(&mut self, id: u32) -> bool {
        self.touching.retain(|(a, b), _| *a != id && *b != id);
        self.robots.remove(&id).is_some()
    }

    /// Hold motor voltages (left, right), V, until the next command.
    pub fn set_command(&mut self, id: u32, voltage_v: [f64; 2]) -> Result<(), GroundWorldError> {
        let r = self
            .robots
            .get_mut(&id)
            .ok_or(GroundWorldError::Unknown(id))?;
        r.voltage_v = voltage_v;
        Ok(())
    }

    /// Advance every robot over `[t_s − dt, t_s]`. `aerial` lists the
    /// multirotors: (id, world position, collision radius).
    pub fn step(&mut self, t_s: f64, dt: f64, aerial: &[(u32, [f64; 3], f64)]) -> Vec<GroundEvent> {
        let mut events = Vec::new();
        for (&id, r) in self.robots.iter_mut() {
            let opp_xy = r.opponent.as_ref().map(|o| o.position(t_s));
            let disc = |radius: fn(&ScriptedOpponent) -> f64| {
                r.opponent.as_ref().zip(opp_xy).map(|(o, c)| Disc {
                    center_m: c,
                    radius_m: radius(o),
                })
            };
            let body = disc(|o| o.body_radius_m);
            let beacon = disc(|o| o.beacon_radius_m);
            let before = r.drive.pose();
            r.drive.step(r.voltage_v, &self.layout, body, dt);
            let after = r.drive.pose();
            let out = r.tower.step(before, after, &self.layout, beacon, t_s, dt);
            r.edges.extend(out.edges);
            let score_before = r.objects.score;
            r.objects.update(&self.layout, [after.x_m, after.y_m], dt);
            if r.objects.score > score_before {
                events.push(GroundEvent {
                    involved: vec![id],
                    kind: EventKind::Scored {
                        id,
                        score: r.objects.score,
                    },
                    collision: false,
                });
            }
            r.v_m_s = [(after.x_m - before.x_m) / dt, (after.y_m - before.y_m) / dt];
            r.yaw_rate_rad_s = wrap_pi(after.theta_rad - before.theta_rad) / dt;
            let c = r.drive.contact_counts();
            // Backing into the walls of its own base is how the robot
            // calibrates (report §7.1): not a collision.
            let in_base = self.layout.base.contains([after.x_m, after.y_m]);
            for _ in r.counts.wall..c.wall {
                events.push(GroundEvent {
                    involved: vec![id],
                    kind: EventKind::WallContact { id, in_base },
                    collision: !in_base,
                });
            }
            // DiffDrive counts obstacle episodes without naming the box: the
            // one nearest to the robot centre is the one touched.
            let obstacle = nearest_obstacle(&self.layout, [after.x_m, after.y_m]);
            let mut new_contact = |n: u32, old: u32, kind: EventKind| {
                for _ in old..n {
                    events.push(GroundEvent {
                        involved: vec![id],
                        kind: kind.clone(),
                        collision: true,
                    });
                }
            };
            new_contact(
                c.obstacle,
                r.counts.obstacle,
                EventKind::ObstacleContact { id, obstacle },
            );
            new_contact(
                c.opponent,
                r.counts.opponent,
                EventKind::OpponentContact { id },
            );
            r.counts = c;
        }
        self.pair_contacts(aerial, &mut events);
        self.contacts += events.iter().filter(|e| e.collision).count() as u64;
        events
    }

    /// Robot–robot and robot–multirotor contact episodes, and the smallest
    /// centre distance from a ground robot to any other vehicle.
    fn pair_contacts(&mut self, aerial: &[(u32, [f64; 3], f64)], events: &mut Vec<GroundEvent>) {
        let ids: Vec<u32> = self.robots.keys().copied().collect();
        let mut now: Vec<((u32, u32), f64)> = Vec::new();
        for (i, &a) in ids.iter().enumerate() {
            let ra = &self.robots[&a];
            let pa = ra.world_xy();
            let rad_a = ra.drive.params.footprint_radius_m();
            for &b in &ids[i + 1..] {
                let rb = &self.robots[&b];
                let pb = rb.world_xy();
                let d = (pa[0] - pb[0]).hypot(pa[1] - pb[1]);
                self.min_separation_m = Some(self.min_separation_m.map_or(d, |m| m.min(d)));
                if d < rad_a + rb.drive.params.footprint_radius_m() {
                    now.push(((a, b), d));
                }
            }
            for &(q, p, radius) in aerial {
                let d_xy = (pa[0] - p[0]).hypot(pa[1] - p[1]);
                let d = d_xy.hypot(p[2].max(0.0));
                self.min_separation_m = Some(self.min_separation_m.map_or(d, |m| m.min(d)));
                if d_xy < rad_a + radius && p[2] - radius < ROBOT_HEIGHT_M {
                    now.push(((a, q), d));
                }
            }
        }
        let mut next = BTreeMap::new();
        for ((a, b), d) in now {
            if !self.touching.contains_key(&(a, b)) {
                events.push(GroundEvent {
                    involved: vec![a, b],
                    kind: EventKind::VehicleContact {
                        a,
                        b,
                        distance_m: d,
                    },
                    collision: true,
                });
            }
            next.insert((a, b), ());
        }
        self.touching = next;
    }

    /// Move the robot's encoder counts and the tower edges since the last
    /// frame into `frame`.
    pub fn fill_frame(&mut self, id: u32, frame: &mut SensorFrame) {
        if let Some(r) = self.robots.get_mut(&id) {
            frame.encoder_ticks = Some(r.drive.encoder_ticks());
            frame.tower_edges = std::mem::take(&mut r.edges);
        }
    }

    pub fn truth(&self, id: u32) -> Option<GroundTruth> {
        let r = self.robots.get(&id)?;
        let p = r.world_xy();
        Some(GroundTruth {
            p: [p[0], p[1], 0.0],
            v: [r.v_m_s[0], r.v_m_s[1], 0.0],
            yaw_rad: r.drive.pose().theta_rad,
            yaw_rate_rad_s: r.yaw_rate_rad_s,
        })
    }

    /// The drive model of robot `id`: its true pose and footprint corners
    /// in its table's coordinates, its encoders and contact counts.
    pub fn drive(&self, id: u32) -> Option<&DiffDrive> {
        self.robots.get(&id).map(|r| &r.drive)
    }

    /// Move robot `id` to `pose` (its table's coordinates) without its
    /// encoders or tower knowing: a kidnapping, for relocalisation tests.
    pub fn set_pose(&mut self, id: u32, pose: Pose2) -> Result<(), GroundWorldError> {
        let r = self
            .robots
            .get_mut(&id)
            .ok_or(GroundWorldError::Unknown(id))?;
        r.drive.set_pose(pose);
        Ok(())
    }

    /// Whether the robot's centre is inside its base (table coordinates).
    pub fn in_base(&self, id: u32) -> Option<bool> {
        let r = self.robots.get(&id)?;
        let p = r.drive.pose();
        Some(self.layout.base.contains([p.x_m, p.y_m]))
    }

    /// Targets the robot deposited in its base.
    pub fn score_of(&self, id: u32) -> Option<u32> {
        self.robots.get(&id).map(|r| r.objects.score)
    }

    /// Sum of the scores; `None` without ground robots.
    pub fn total_score(&self) -> Option<u32> {
        (!self.robots.is_empty()).then(|| self.robots.values().map(|r| r.objects.score).sum())
    }

    /// Smallest centre distance between a ground robot and another vehicle.
    pub fn min_separation_m(&self) -> Option<f64> {
        self.min_separation_m
    }

    /// Contact episodes so far.
    pub fn contacts(&self) -> u64 {
        self.contacts
    }
}

/// The multirotors of `world` as (id, position, collision radius).
pub fn aerial(world: &World) -> Vec<(u32, [f64; 3], f64)> {
    world
        .bodies()
        .map(|b| (b.id, b.state.p.into(), b.model.params().collision_radius_m))
        .collect()
}

/// The smaller of two optional numbers.
pub fn min_option(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    match (a, b) {
        (Some(a), Some(b)) => Some(a.min(b)),
        (a, None) => a,
        (None, b) => b,
    }
}

/// Index of the obstacle whose box is closest to `p`.
fn nearest_obstacle(layout: &ArenaLayout, p: [f64; 2]) -> usize {
    let d = |i: usize| {
        let c = layout.obstacles[i].aabb.closest_point(p);
        (c[0] - p[0]).hypot(c[1] - p[1])
    };
    (0..layout.obstacles.len())
        .min_by(|&a, &b| d(a).total_cmp(&d(b)))
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::scenario::{EstimatorKind, OpponentScript, TableConfig};
    use swarm_core::vehicle::VehicleSpec;

    fn eurobot() -> DiffDriveParams {
        VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
    }

    fn sim_1khz() -> SimConfig {
        SimConfig {
            physics_hz: 1000.0,
            control_hz: 1000.0,
            ..SimConfig::default()
        }
    }

    fn entry(id: u32, p: [f64; 3], yaw: f64) -> VehicleEntry {
        VehicleEntry {
            id,
            vehicle: "eurobot".into(),
            p,
            yaw,
            estimator: EstimatorKind::default(),
            q_wxyz: None,
            rpy_rad: None,
            w_rad_s: [0.0; 3],
            spawn: true,
            model_error: None,
        }
    }

    fn two_tables() -> GroundConfig {
        GroundConfig {
            tables: vec![
                TableConfig {
                    origin_m: [0.0, 0.0],
                    opponent: None,
                    start_guess_m: [0.25, 1.7],
                    start_guess_yaw_rad: 0.0,
                },
                TableConfig {
                    origin_m: [4.0, 0.0],
                    opponent: Some(OpponentScript {
                        waypoints_m: vec![[2.75, 1.7]],
                        pause_s: vec![0.0],
                        speed_m_s: 0.25,
                        body_radius_m: 0.15,
                        beacon_radius_m: 0.04,
                    }),
                    start_guess_m: [0.25, 1.7],
                    start_guess_yaw_rad: 0.0,
                },
            ],
            ..GroundConfig::default()
        }
    }

    #[test]
    fn rejects_rates_other_than_the_wheel_pi_rate() {
        let sim = SimConfig::default();
        assert!(matches!(
            GroundWorld::new(&two_tables(), &sim, true),
            Err(GroundWorldError::Rate { .. })
        ));
        assert!(GroundWorld::new(&two_tables(), &sim, false).is_ok());
    }

    #[test]
    fn robots_go_on_the_table_under_their_start_one_per_table() {
        let mut g = GroundWorld::new(&two_tables(), &sim_1khz(), true).unwrap();
        g.add(&entry(1, [0.27, 1.68, 0.0], 0.0), eurobot(), 1)
            .unwrap();
        assert_eq!(
            g.add(&entry(2, [0.5, 1.0, 0.0], 0.0), eurobot(), 1),
            Err(GroundWorldError::TableTaken {
                id: 2,
                table: 0,
                other: 1
            })
        );
        assert_eq!(
            g.add(&entry(3, [3.5, 1.0, 0.0], 0.0), eurobot(), 1),
            Err(GroundWorldError::NoTable(3))
        );
        g.add(&entry(4, [4.27, 1.68, 0.0], 0.0), eurobot(), 1)
            .unwrap();
        let t = g.truth(4).unwrap();
        assert!((t.p[0] - 4.27).abs() < 1e-12 && (t.p[1] - 1.68).abs() < 1e-12);
        assert_eq!(g.in_base(4), Some(true));
        assert_eq!(g.total_score(), Some(0));
    }

    /// Full voltage forward for 2 s from the base facing +x: the robot
    /// accelerates to the wheel's no-load speed class (≤ 1.62 m/s), the
    /// encoders count the wheel rotation, the tower sees the three beacons
    /// (two edges each per revolution at 15 rev/s) and the robot ends on the
    /// central obstacle or a wall: a contact is counted once.
    #[test]
    fn open_loop_drive_counts_ticks_edges_and_one_contact_episode() {
        let mut g = GroundWorld::new(&two_tables(), &sim_1khz(), true).unwrap();
        let p = eurobot();
        g.add(&entry(1, [0.3, 1.0, 0.0], 0.0), p.clone(), 1)
            .unwrap();
        g.set_command(1, [12.0, 12.0]).unwrap();
        let dt = 1e-3;
        let mut contacts = 0;
        let mut edges = 0;
        let mut frame = SensorFrame::new(1, 0, 0.0, dt);
        for k in 1..=2000 {
            let ev = g.step(k as f64 * dt, dt, &[]);
            contacts += ev.iter().filter(|e| e.collision).count();
            g.fill_frame(1, &mut frame);
            edges += frame.tower_edges.len();
        }
        let ticks = frame.encoder_ticks.unwrap();
        let t = g.truth(1).unwrap();
        // Wheels rolled at least the distance travelled.
        let rolled = ticks[0] as f64 * p.rad_per_tick() * p.wheel_radius_m;
        assert!(
            rolled >= t.p[0] - 0.3 - 0.01,
            "rolled {rolled}, at {:?}",
            t.p
        );
        // 2 s at 15 rev/s, 3 beacons × 2 edges (minus occlusions by the box).
        assert!((150..=185).contains(&edges), "{edges} edges");
        // The central obstacle spans x 1.3–1.7 at y 0.8–1.2: the robot hits it.
        assert_eq!(contacts, 1, "contact episodes");
        assert_eq!(g.contacts(), 1);
    }

    #[test]
    fn multirotor_low_over_a_robot_is_a_contact_high_above_is_not() {
        let mut g = GroundWorld::new(&two_tables(), &sim_1khz(), true).unwrap();
        g.add(&entry(1, [0.27, 1.68, 0.0], 0.0), eurobot(), 1)
            .unwrap();
        let ev = g.step(0.001, 0.001, &[(9, [0.3, 1.7, 1.0], 0.1)]);
        assert!(ev.is_empty());
        let ev = g.step(0.002, 0.001, &[(9, [0.3, 1.7, 0.3], 0.1)]);
        assert_eq!(ev.len(), 1);
        assert_eq!(ev[0].involved, vec![1, 9]);
        // Still touching: the same episode.
        assert!(g
            .step(0.003, 0.001, &[(9, [0.3, 1.7, 0.3], 0.1)])
            .is_empty());
        assert!((g.min_separation_m().unwrap() - (0.03f64.hypot(0.02)).hypot(0.3)).abs() < 1e-9);
    }
}
