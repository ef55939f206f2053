//! What the robot knows of the table (Eurobot, 3 m × 2 m, origin at a
//! corner, x along the 3 m side): fixed obstacles, beacon positions, base,
//! targets and the planning nodes (report §6, fig. 7). The table itself is
//! [`swarm_core::eurobot`], the same numbers the plant's arena is built from.

use serde::{Deserialize, Serialize};
use swarm_core::eurobot;
use swarm_core::geometry::Aabb;

pub use swarm_core::geometry::point_segment_distance;

/// The table as the robot knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Field {
    pub size_m: [f64; 2],
    pub obstacles: Vec<Aabb>,
    /// Beacon centres, m (the order is ours; the tower does not tell).
    pub beacons_m: [[f64; 2]; 3],
    pub beacon_radius_m: f64,
    /// Radius of the beacon the opponent carries, m.
    pub opponent_beacon_radius_m: f64,
    pub base: Aabb,
    pub targets_m: Vec<[f64; 2]>,
    /// Planning waypoints besides the targets (report fig. 7's green nodes);
    /// the first is the parking node inside the base.
    pub waypoints_m: Vec<[f64; 2]>,
}

impl Field {
    /// The Eurobot table ([`swarm_core::eurobot`]) with the robot's own
    /// planning nodes.
    pub fn eurobot() -> Self {
        Self {
            size_m: eurobot::SIZE_M,
            obstacles: eurobot::OBSTACLES.iter().map(|o| o.footprint).collect(),
            beacons_m: eurobot::BEACONS_M,
            beacon_radius_m: eurobot::BEACON_RADIUS_M,
            opponent_beacon_radius_m: 0.04,
            base: eurobot::BASE,
            targets_m: eurobot::TARGETS_M.to_vec(),
            waypoints_m: vec![
                [0.25, 1.7],
                [0.65, 1.5],
                [1.05, 1.55],
                [1.05, 0.5],
                [0.5, 0.6],
                [1.95, 1.55],
                [1.95, 0.55],
                [2.3, 1.25],
                [1.5, 0.4],
                [2.6, 1.0],
            ],
        }
    }

    /// Whether a disc of radius `r` at `p` is clear of walls and obstacles.
    pub fn is_free(&self, p: [f64; 2], r: f64) -> bool {
        p[0] >= r
            && p[1] >= r
            && p[0] <= self.size_m[0] - r
            && p[1] <= self.size_m[1] - r
            && self.obstacles.iter().all(|o| !o.inflated(r).contains(p))
    }

    /// Whether a disc of radius `r` can sweep from `a` to `b` (obstacles
    /// inflated by `r` as squares — conservative; the table is convex so
    /// free endpoints imply a free segment with respect to the walls).
    pub fn segment_is_free(&self, a: [f64; 2], b: [f64; 2], r: f64) -> bool {
        self.is_free(a, r)
            && self.is_free(b, r)
            && self
                .obstacles
                .iter()
                .all(|o| !o.inflated(r).intersects_segment(a, b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nodes_and_targets_are_free_for_the_robot() {
        let f = Field::eurobot();
        let r = 0.2;
        for p in f.targets_m.iter().chain(f.waypoints_m.iter()) {
            assert!(f.is_free(*p, r), "{p:?} not free");
        }
        assert!(f.base.contains(f.waypoints_m[0]));
    }

    #[test]
    fn segments_through_obstacles_are_not_free() {
        let f = Field::eurobot();
        assert!(!f.segment_is_free([1.0, 1.0], [2.0, 1.0], 0.2));
        assert!(f.segment_is_free([1.05, 0.5], [1.95, 0.55], 0.01));
        assert!((point_segment_distance([0.5, 1.0], [0.0, 0.0], [1.0, 0.0]) - 1.0).abs() < 1e-12);
    }
}
