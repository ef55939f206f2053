//! The Eurobot table, defined once: the plant's arena and the ground
//! robot's map are both built from these numbers.
//!
//! Frame: origin at a table corner, x along the 3 m side, y along the 2 m
//! side, z up, m. Beacon layout (Eurobot rules of the era of the robot this
//! models): two beacons at the corners of the short side `x = 0` and one in
//! the middle of the opposite short side `x = 3`, each centred 50 mm outside
//! the border. Our base is the corner zone at `x = 0, y = 2`; the
//! opponent's is the mirror corner at `x = 3`.

use crate::geometry::Aabb;

/// Inner size of the table between the walls, m.
pub const SIZE_M: [f64; 2] = [3.0, 2.0];

/// A fixed obstacle: its footprint, and whether it is tall enough to hide
/// beacons from the laser tower.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TableObstacle {
    pub footprint: Aabb,
    pub occludes_laser: bool,
}

/// The fixed obstacles.
pub const OBSTACLES: [TableObstacle; 2] = [
    TableObstacle {
        footprint: Aabb::new([1.3, 0.8], [1.7, 1.2]),
        occludes_laser: false,
    },
    TableObstacle {
        footprint: Aabb::new([2.45, 0.45], [2.55, 0.55]),
        occludes_laser: true,
    },
];

/// Centres of the three retro-reflective beacons, m.
pub const BEACONS_M: [[f64; 2]; 3] = [[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0]];

/// Radius of each beacon (cylinder), m.
pub const BEACON_RADIUS_M: f64 = 0.04;

/// Where the target objects start, m.
pub const TARGETS_M: [[f64; 2]; 5] = [
    [0.75, 1.0],
    [1.0, 0.4],
    [1.5, 1.55],
    [2.2, 0.9],
    [1.9, 0.35],
];

/// Our base (start and deposit zone).
pub const BASE: Aabb = Aabb::new([0.0, 1.4], [0.5, 2.0]);

/// The opponent's base.
pub const OPPONENT_BASE: Aabb = Aabb::new([2.5, 1.4], [3.0, 2.0]);
