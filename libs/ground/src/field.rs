//! What the robot knows of the table (Eurobot, 3 m × 2 m, origin at a
//! corner, x along the 3 m side): fixed obstacles, beacon positions, base,
//! targets and the planning nodes (report §6, fig. 7). Must describe the
//! same table as the plant's `ArenaLayout`.

use serde::{Deserialize, Serialize};

/// Axis-aligned rectangle `[min, max]`, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rect {
    pub min_m: [f64; 2],
    pub max_m: [f64; 2],
}

impl Rect {
    pub fn new(min_m: [f64; 2], max_m: [f64; 2]) -> Self {
        Self { min_m, max_m }
    }

    pub fn inflated(&self, r: f64) -> Self {
        Self::new(
            [self.min_m[0] - r, self.min_m[1] - r],
            [self.max_m[0] + r, self.max_m[1] + r],
        )
    }

    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min_m[0]
            && p[0] <= self.max_m[0]
            && p[1] >= self.min_m[1]
            && p[1] <= self.max_m[1]
    }

    pub fn center(&self) -> [f64; 2] {
        [
            0.5 * (self.min_m[0] + self.max_m[0]),
            0.5 * (self.min_m[1] + self.max_m[1]),
        ]
    }

    /// Whether segment `a → b` meets the rectangle (slab method).
    pub fn intersects_segment(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let mut t0: f64 = 0.0;
        let mut t1: f64 = 1.0;
        for k in 0..2 {
            let d = b[k] - a[k];
            if d.abs() < 1e-15 {
                if a[k] < self.min_m[k] || a[k] > self.max_m[k] {
                    return false;
                }
            } else {
                let (mut ta, mut tb) = ((self.min_m[k] - a[k]) / d, (self.max_m[k] - a[k]) / d);
                if ta > tb {
                    std::mem::swap(&mut ta, &mut tb);
                }
                t0 = t0.max(ta);
                t1 = t1.min(tb);
                if t0 > t1 {
                    return false;
                }
            }
        }
        true
    }
}

/// Distance from point `p` to segment `a → b`, m.
pub fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1]];
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a[0] + t * ab[0] - p[0]).hypot(a[1] + t * ab[1] - p[1])
}

/// The table as the robot knows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Field {
    pub size_m: [f64; 2],
    pub obstacles: Vec<Rect>,
    /// Beacon centres, m (the order is ours; the tower does not tell).
    pub beacons_m: [[f64; 2]; 3],
    pub beacon_radius_m: f64,
    /// Radius of the beacon the opponent carries, m.
    pub opponent_beacon_radius_m: f64,
    pub base: Rect,
    pub targets_m: Vec<[f64; 2]>,
    /// Planning waypoints besides the targets (report fig. 7's green nodes);
    /// the first is the parking node inside the base.
    pub waypoints_m: Vec<[f64; 2]>,
}

impl Field {
    /// The Eurobot table of the plant's `ArenaLayout::eurobot()`.
    pub fn eurobot() -> Self {
        Self {
            size_m: [3.0, 2.0],
            obstacles: vec![
                Rect::new([1.3, 0.8], [1.7, 1.2]),
                Rect::new([2.45, 0.45], [2.55, 0.55]),
            ],
            beacons_m: [[-0.05, -0.05], [-0.05, 2.05], [3.05, 1.0]],
            beacon_radius_m: 0.04,
            opponent_beacon_radius_m: 0.04,
            base: Rect::new([0.0, 1.4], [0.5, 2.0]),
            targets_m: vec![
                [0.75, 1.0],
                [1.0, 0.4],
                [1.5, 1.55],
                [2.2, 0.9],
                [1.9, 0.35],
            ],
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
