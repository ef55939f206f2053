//! Planar geometry shared by the ground robot's map and the plant's arena:
//! the one planar pose, the one axis-aligned box (with its slab test) and
//! the point–segment distance. Units m, table frame (origin at a table
//! corner, z up).

use serde::{Deserialize, Serialize};

/// Planar pose of a differential-drive robot: the axle midpoint, m, and
/// the heading θ, CCW from +x, rad (report 001 §4.1: the odometry state
/// `(x, y, θ)` of eqs. 9–11). The plant's true pose and the robot's
/// estimates are both of this type.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose2 {
    pub x_m: f64,
    pub y_m: f64,
    pub theta_rad: f64,
}

impl Pose2 {
    pub const fn new(x_m: f64, y_m: f64, theta_rad: f64) -> Self {
        Self {
            x_m,
            y_m,
            theta_rad,
        }
    }

    /// The position `[x, y]`, m.
    pub fn xy(&self) -> [f64; 2] {
        [self.x_m, self.y_m]
    }
}

/// Axis-aligned box `[min, max]` in the plane, m.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Aabb {
    pub min_m: [f64; 2],
    pub max_m: [f64; 2],
}

impl Aabb {
    pub const fn new(min_m: [f64; 2], max_m: [f64; 2]) -> Self {
        Self { min_m, max_m }
    }

    /// The box grown by `r` on every side.
    pub fn inflated(&self, r: f64) -> Self {
        Self::new(
            [self.min_m[0] - r, self.min_m[1] - r],
            [self.max_m[0] + r, self.max_m[1] + r],
        )
    }

    /// Whether `p` is inside or on the border.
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

    /// The point of the box nearest to `p` (`p` itself inside).
    pub fn closest_point(&self, p: [f64; 2]) -> [f64; 2] {
        [
            p[0].clamp(self.min_m[0], self.max_m[0]),
            p[1].clamp(self.min_m[1], self.max_m[1]),
        ]
    }

    /// Whether the segment `a → b` meets the box (the slab method: the
    /// segment's parameter interval inside each axis' slab, intersected).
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

/// Distance from point `p` to the segment `a → b`, m.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_test_meets_crossing_and_misses_passing_segments() {
        let b = Aabb::new([1.0, 1.0], [2.0, 2.0]);
        assert!(b.intersects_segment([0.0, 1.5], [3.0, 1.5]));
        assert!(b.intersects_segment([0.0, 0.0], [3.0, 3.0]));
        assert!(!b.intersects_segment([0.0, 2.5], [3.0, 2.5]));
        assert!(!b.intersects_segment([0.0, 0.0], [0.9, 0.9]));
        // a vertical segment beside the box, and one through it
        assert!(!b.intersects_segment([0.5, 0.0], [0.5, 3.0]));
        assert!(b.intersects_segment([1.5, 0.0], [1.5, 3.0]));
        assert_eq!(b.closest_point([3.0, 1.5]), [2.0, 1.5]);
        assert!(b.inflated(0.5).contains([0.6, 0.6]));
        assert_eq!(b.center(), [1.5, 1.5]);
    }

    #[test]
    fn point_segment_distance_is_perpendicular_or_to_an_end() {
        assert!((point_segment_distance([0.5, 1.0], [0.0, 0.0], [1.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance([2.0, 0.0], [0.0, 0.0], [1.0, 0.0]) - 1.0).abs() < 1e-12);
        assert!((point_segment_distance([3.0, 4.0], [0.0, 0.0], [0.0, 0.0]) - 5.0).abs() < 1e-12);
    }
}
