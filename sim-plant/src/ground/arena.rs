//! The Eurobot table: 3 m × 2 m with walls, fixed obstacles (axis-aligned
//! boxes), three retro-reflective beacons just outside the border, target
//! objects, the base zone, and a scripted opponent. The table's numbers are
//! [`swarm_core::eurobot`], the same the ground robot's map is built from.

use serde::{Deserialize, Serialize};
use swarm_core::eurobot;
use swarm_core::scenario::OpponentScript;

pub use swarm_core::geometry::Aabb;

/// A fixed obstacle on the table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    pub aabb: Aabb,
    /// Tall enough to hide beacons from the laser tower.
    pub occludes_laser: bool,
}

/// A retro-reflective beacon (cylinder) at a known position.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Beacon {
    pub position_m: [f64; 2],
    pub radius_m: f64,
}

/// Static description of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ArenaLayout {
    /// Inner size of the table between the walls, m.
    pub size_m: [f64; 2],
    pub obstacles: Vec<Obstacle>,
    pub beacons: [Beacon; 3],
    /// Where the target objects start.
    pub targets_m: Vec<[f64; 2]>,
    /// Our base (start and deposit zone).
    pub base: Aabb,
    /// The opponent's base.
    pub opponent_base: Aabb,
}

impl ArenaLayout {
    /// The Eurobot table of [`swarm_core::eurobot`] (the layout used by the
    /// tests and the shipped scenario).
    pub fn eurobot() -> Self {
        Self {
            size_m: eurobot::SIZE_M,
            obstacles: eurobot::OBSTACLES
                .iter()
                .map(|o| Obstacle {
                    aabb: o.footprint,
                    occludes_laser: o.occludes_laser,
                })
                .collect(),
            beacons: eurobot::BEACONS_M.map(|position_m| Beacon {
                position_m,
                radius_m: eurobot::BEACON_RADIUS_M,
            }),
            targets_m: eurobot::TARGETS_M.to_vec(),
            base: eurobot::BASE,
            opponent_base: eurobot::OPPONENT_BASE,
        }
    }
}

/// Where a target object is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum TargetState {
    OnTable,
    Carried,
    Scored,
}

/// The movable objects of a match and the score.
#[derive(Debug, Clone, PartialEq)]
pub struct ArenaObjects {
    pub positions_m: Vec<[f64; 2]>,
    pub states: Vec<TargetState>,
    /// Time the robot has spent within `pickup_radius_m` of each target, s.
    dwell_s: Vec<f64>,
    /// The robot centre must stay this close to a target...
    pub pickup_radius_m: f64,
    /// ... for this long to grab it.
    pub pickup_dwell_s: f64,
    /// How many targets the robot can carry at once.
    pub capacity: usize,
    /// Targets deposited in the base.
    pub score: u32,
}

impl ArenaObjects {
    pub fn new(layout: &ArenaLayout) -> Self {
        let n = layout.targets_m.len();
        Self {
            positions_m: layout.targets_m.clone(),
            states: vec![TargetState::OnTable; n],
            dwell_s: vec![0.0; n],
            pickup_radius_m: 0.06,
            pickup_dwell_s: 0.2,
            capacity: 2,
            score: 0,
        }
    }

    pub fn carried(&self) -> usize {
        self.states
            .iter()
            .filter(|s| **s == TargetState::Carried)
            .count()
    }

    /// Pick up targets the robot dwells on, deposit carried ones when its
    /// centre is inside the base.
    pub fn update(&mut self, layout: &ArenaLayout, robot_xy: [f64; 2], dt: f64) {
        for i in 0..self.positions_m.len() {
            if self.states[i] != TargetState::OnTable {
                continue;
            }
            let p = self.positions_m[i];
            if (p[0] - robot_xy[0]).hypot(p[1] - robot_xy[1]) <= self.pickup_radius_m {
                self.dwell_s[i] += dt;
                if self.dwell_s[i] >= self.pickup_dwell_s && self.carried() < self.capacity {
                    self.states[i] = TargetState::Carried;
                }
            } else {
                self.dwell_s[i] = 0.0;
            }
        }
        if layout.base.contains(robot_xy) {
            for s in self.states.iter_mut() {
                if *s == TargetState::Carried {
                    *s = TargetState::Scored;
                    self.score += 1;
                }
            }
        }
    }
}

/// An opponent that follows a scripted polyline at constant speed, pausing
/// at each waypoint; it does not react to us. Position is a pure function
/// of time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScriptedOpponent {
    /// Waypoints, m; the opponent starts at the first one.
    pub waypoints_m: Vec<[f64; 2]>,
    /// Pause at each waypoint on arrival, s (same length as `waypoints_m`).
    pub pause_s: Vec<f64>,
    pub speed_m_s: f64,
    /// Radius of its body (contact), m.
    pub body_radius_m: f64,
    /// Radius of the beacon it carries (seen by our tower, occludes), m.
    pub beacon_radius_m: f64,
}

impl From<&OpponentScript> for ScriptedOpponent {
    /// The opponent a scenario's `[ground.tables.opponent]` describes.
    fn from(o: &OpponentScript) -> Self {
        Self {
            waypoints_m: o.waypoints_m.clone(),
            pause_s: o.pause_s.clone(),
            speed_m_s: o.speed_m_s,
            body_radius_m: o.body_radius_m,
            beacon_radius_m: o.beacon_radius_m,
        }
    }
}

impl ScriptedOpponent {
    /// Position at time `t_s` (stays at the last waypoint at the end).
    pub fn position(&self, t_s: f64) -> [f64; 2] {
        let Some(first) = self.waypoints_m.first() else {
            return [f64::NAN, f64::NAN];
        };
        let mut t = t_s.max(0.0);
        let mut here = *first;
        for (i, next) in self.waypoints_m.iter().enumerate().skip(1) {
            let pause = self.pause_s.get(i - 1).copied().unwrap_or(0.0);
            if t <= pause {
                return here;
            }
            t -= pause;
            let len = (next[0] - here[0]).hypot(next[1] - here[1]);
            let dur = if self.speed_m_s > 0.0 {
                len / self.speed_m_s
            } else {
                f64::INFINITY
            };
            if t <= dur {
                let s = if dur > 0.0 { t / dur } else { 1.0 };
                return [
                    here[0] + s * (next[0] - here[0]),
                    here[1] + s * (next[1] - here[1]),
                ];
            }
            t -= dur;
            here = *next;
        }
        here
    }

    /// Velocity at `t_s` by central difference, m/s.
    pub fn velocity(&self, t_s: f64) -> [f64; 2] {
        let h = 1e-3;
        let a = self.position(t_s - h);
        let b = self.position(t_s + h);
        [(b[0] - a[0]) / (2.0 * h), (b[1] - a[1]) / (2.0 * h)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn segment_box_intersection() {
        let b = Aabb::new([1.0, 1.0], [2.0, 2.0]);
        assert!(b.intersects_segment([0.0, 1.5], [3.0, 1.5]));
        assert!(!b.intersects_segment([0.0, 0.5], [3.0, 0.5]));
        assert!(b.intersects_segment([0.0, 0.0], [3.0, 3.0]));
        assert!(!b.intersects_segment([0.0, 0.9], [0.9, 0.0]));
        assert!(b.intersects_segment([1.5, 1.5], [1.6, 1.6]));
        assert!(!b.intersects_segment([1.5, 0.0], [1.5, 0.9]));
    }

    #[test]
    fn layout_is_eurobot() {
        let a = ArenaLayout::eurobot();
        // Two beacons at the corners of x = 0, one mid-side of x = 3, outside the table.
        assert!(a.beacons[0].position_m[0] < 0.0 && a.beacons[1].position_m[0] < 0.0);
        assert!((a.beacons[2].position_m[1] - 1.0).abs() < 1e-12);
        assert!(a.beacons[2].position_m[0] > a.size_m[0]);
        for t in &a.targets_m {
            assert!(a.obstacles.iter().all(|o| !o.aabb.contains(*t)));
        }
    }

    #[test]
    fn objects_are_picked_after_dwell_and_scored_in_base() {
        let a = ArenaLayout::eurobot();
        let mut o = ArenaObjects::new(&a);
        let t0 = a.targets_m[0];
        o.update(&a, t0, 0.1);
        assert_eq!(o.carried(), 0);
        o.update(&a, t0, 0.15);
        assert_eq!(o.carried(), 1);
        o.update(&a, [0.2, 1.7], 0.001);
        assert_eq!(o.score, 1);
        assert_eq!(o.carried(), 0);
    }

    #[test]
    fn opponent_follows_script() {
        let op = ScriptedOpponent {
            waypoints_m: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]],
            pause_s: vec![1.0, 0.5, 0.0],
            speed_m_s: 0.5,
            body_radius_m: 0.15,
            beacon_radius_m: 0.04,
        };
        assert_eq!(op.position(0.5), [0.0, 0.0]);
        assert!((op.position(2.0)[0] - 0.5).abs() < 1e-12);
        assert_eq!(op.position(3.2), [1.0, 0.0]);
        assert!((op.position(4.5)[1] - 0.5).abs() < 1e-12);
        assert_eq!(op.position(100.0), [1.0, 1.0]);
        assert!((op.velocity(2.0)[0] - 0.5).abs() < 1e-9);
    }
}
