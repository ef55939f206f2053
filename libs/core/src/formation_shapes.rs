//! Formation shapes and their slots for the current number of robots.
//!
//! A [`Formation`] is a shape with a pose and a scale. Its slots are
//! `s_k = c + R_z(ψ) · ρ · σ_k(n)` for `k = 0 … n−1`, where `c` is the centre
//! (`center_m`), `ψ` the yaw (`yaw_rad`), `ρ` the scale (`scale_m`) and
//! `σ_k(n)` the unit-scale slot of the shape:
//!
//! * planar closed curves (circle, ellipse, square, hexagon): `n` points
//!   evenly spaced **by arc length** along the perimeter, the first at the
//!   curve's parameter 0 (`(1, 0)` for the conics, a corner for polygons);
//! * line: `n` points evenly spaced from `(−1, 0)` to `(1, 0)` (both ends
//!   occupied), the centre for `n = 1`;
//! * sphere: the Fibonacci (golden-angle) lattice on the unit sphere,
//!   `z_k = 1 − 2(k + ½)/n`, `φ_k = k·π(3 − √5)` (González 2010, "Measurement
//!   of areas on a sphere using Fibonacci and latitude–longitude lattices").
//!
//! Followers never use `center_m` (it is absolute information): they use the
//! slot *offsets* `R_z(ψ) ρ σ_k(n)` ([`Formation::offsets`]) relative to
//! their own estimate of the centre; only leaders place the centre.

use nalgebra::{Rotation3, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use std::f64::consts::{PI, TAU};
use swarm_proto::operator::FormationShape;

/// Vertices of the ellipse's polyline used for arc-length spacing.
const ELLIPSE_POLYLINE: usize = 2048;

/// Shape of a formation, at unit scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Shape {
    /// Circle of radius `scale_m`.
    Circle,
    /// Ellipse with semi-axes `scale_m` (x) and `aspect · scale_m` (y).
    Ellipse { aspect: f64 },
    /// Segment of length `2 · scale_m` along x.
    Line,
    /// Square of half side `scale_m` (side `2 · scale_m`).
    Square,
    /// Regular hexagon of circumradius `scale_m`, a corner on +x.
    Hexagon,
    /// 3-D shell: sphere of radius `scale_m`, Fibonacci lattice.
    Sphere,
    /// Rectangle of half sides `scale_m` (x) and `aspect · scale_m` (y)
    /// with corners rounded to radius `corner · scale_m`: the curve at a
    /// constant distance around a rectangular footprint ([`standoff`]).
    RoundedRectangle { aspect: f64, corner: f64 },
}

impl Shape {
    /// The shape a formation command names, with its parameters (`aspect`
    /// for the ellipse and the rounded rectangle, `corner` for the latter).
    pub fn named(name: FormationShape, aspect: f64, corner: f64) -> Self {
        match name {
            FormationShape::Circle => Shape::Circle,
            FormationShape::Ellipse => Shape::Ellipse { aspect },
            FormationShape::Line => Shape::Line,
            FormationShape::Square => Shape::Square,
            FormationShape::Hexagon => Shape::Hexagon,
            FormationShape::Sphere => Shape::Sphere,
            FormationShape::RoundedRectangle => Shape::RoundedRectangle { aspect, corner },
        }
    }
}

/// A shape with a pose and a scale.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Formation {
    pub shape: Shape,
    /// Centre, world, m (used by leaders only).
    pub center_m: Vector3<f64>,
    /// Size of the shape, m (see [`Shape`] for what it measures).
    pub scale_m: f64,
    /// Rotation of the shape about world z, rad.
    pub yaw_rad: f64,
}

/// How well a set of positions fits the slots of a formation
/// ([`Formation::fit`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fit {
    /// Largest distance of a robot to its nearest slot, m.
    pub max_slot_error_m: f64,
    /// Every robot's nearest slot is a different one.
    pub bijective: bool,
    /// Largest relative deviation of a gap between robots on consecutive
    /// slots from the gap between those slots (closed shapes include the
    /// gap from the last slot to the first).
    pub max_spacing_dev: f64,
}

impl Fit {
    /// The issue's criterion: every robot within 5 cm of a distinct slot,
    /// spacing even within 5 %.
    pub fn converged(&self) -> bool {
        self.bijective && self.max_slot_error_m <= 0.05 && self.max_spacing_dev <= 0.05
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ShapeError {
    #[error("scale_m must be finite and > 0 (got {0})")]
    Scale(f64),
    #[error("center_m and yaw_rad must be finite")]
    Pose,
    #[error("ellipse aspect must be finite and in (0, 1000] (got {0})")]
    Aspect(f64),
    #[error("rounded rectangle: aspect in (0, 1000] and corner in [0, min(1, aspect)] (got aspect {aspect}, corner {corner})")]
    RoundedRectangle { aspect: f64, corner: f64 },
    #[error("stand-off: the building box must be finite with min < max, the stand-off distance > 0 and the altitude finite")]
    Standoff,
    #[error("stand-off: the altitude {altitude_m} m must be above the building's roof ({roof_m} m): the responders fly straight to the positions")]
    BelowRoof { altitude_m: f64, roof_m: f64 },
}

impl Formation {
    pub fn new(shape: Shape, center_m: Vector3<f64>, scale_m: f64, yaw_rad: f64) -> Self {
        Self {
            shape,
            center_m,
            scale_m,
            yaw_rad,
        }
    }

    pub fn validate(&self) -> Result<(), ShapeError> {
        if !(self.scale_m.is_finite() && self.scale_m > 0.0) {
            return Err(ShapeError::Scale(self.scale_m));
        }
        if !(self.center_m.iter().all(|x| x.is_finite()) && self.yaw_rad.is_finite()) {
            return Err(ShapeError::Pose);
        }
        match self.shape {
            Shape::Ellipse { aspect }
                if !(aspect.is_finite() && aspect > 0.0 && aspect <= 1000.0) =>
            {
                return Err(ShapeError::Aspect(aspect));
            }
            Shape::RoundedRectangle { aspect, corner }
                if !(aspect.is_finite()
                    && aspect > 0.0
                    && aspect <= 1000.0
                    && corner.is_finite()
                    && corner >= 0.0
                    && corner <= aspect.min(1.0)) =>
            {
                return Err(ShapeError::RoundedRectangle { aspect, corner });
            }
            _ => {}
        }
        Ok(())
    }

    /// Slot offsets from the centre, world frame, m: `R_z(ψ) ρ σ_k(n)`.
    pub fn offsets(&self, n: usize) -> Vec<Vector3<f64>> {
        let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), self.yaw_rad);
        unit_slots(self.shape, n)
            .into_iter()
            .map(|u| rot * (u * self.scale_m))
            .collect()
    }

    /// How well the positions `p` fit the slots of this formation for
    /// `p.len()` robots: the convergence measure of the pure harness and of
    /// the end-to-end tests.
    pub fn fit(&self, p: &[Vector3<f64>]) -> Fit {
        let n = p.len();
        let slots = self.slots(n);
        let mut nearest = Vec::with_capacity(n);
        let mut max_err: f64 = 0.0;
        for q in p {
            let (k, d) = slots
                .iter()
                .enumerate()
                .map(|(k, s)| (k, (q - s).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap_or((0, f64::INFINITY));
            nearest.push(k);
            max_err = max_err.max(d);
        }
        let mut seen = nearest.clone();
        seen.sort_unstable();
        seen.dedup();
        let bijective = seen.len() == n;
        let mut max_dev: f64 = if bijective { 0.0 } else { f64::INFINITY };
        if bijective && n >= 2 {
            let mut by_slot = vec![Vector3::zeros(); n];
            for (i, &k) in nearest.iter().enumerate() {
                by_slot[k] = p[i];
            }
            let gaps = if matches!(self.shape, Shape::Line) {
                n - 1
            } else {
                n
            };
            for k in 0..gaps {
                let k1 = (k + 1) % n;
                let g = (by_slot[k1] - by_slot[k]).norm();
                let g0 = (slots[k1] - slots[k]).norm();
                max_dev = max_dev.max((g - g0).abs() / g0);
            }
        }
        Fit {
            max_slot_error_m: max_err,
            bijective,
            max_spacing_dev: max_dev,
        }
    }

    /// Absolute slot positions, world, m: `c + R_z(ψ) ρ σ_k(n)`.
    pub fn slots(&self, n: usize) -> Vec<Vector3<f64>> {
        self.offsets(n)
            .into_iter()
            .map(|o| self.center_m + o)
            .collect()
    }
}

/// The formation that places robots around a building (the world box
/// `[min_m, max_m]`) at a horizontal stand-off distance `standoff_m` from
/// its walls, at `altitude_m`: the rounded rectangle at constant distance
/// `d` around the footprint of half sides `(h_x, h_y)`, i.e. scale
/// `h_x + d`, aspect `(h_y + d)/(h_x + d)`, corner `d/(h_x + d)` (the
/// rapid-response "positions outside the building", Quadcloud).
/// Every slot is exactly `d` from the footprint. The altitude must be
/// above the roof: both responders (CAPT lines, the formation law) fly
/// straight towards the positions and do not route around the building.
pub fn standoff(
    min_m: [f64; 3],
    max_m: [f64; 3],
    standoff_m: f64,
    altitude_m: f64,
) -> Result<Formation, ShapeError> {
    let ok = min_m.iter().chain(&max_m).all(|x| x.is_finite())
        && (0..3).all(|k| min_m[k] < max_m[k])
        && standoff_m.is_finite()
        && standoff_m > 0.0
        && altitude_m.is_finite();
    if !ok {
        return Err(ShapeError::Standoff);
    }
    if altitude_m <= max_m[2] {
        return Err(ShapeError::BelowRoof {
            altitude_m,
            roof_m: max_m[2],
        });
    }
    let hx = 0.5 * (max_m[0] - min_m[0]);
    let hy = 0.5 * (max_m[1] - min_m[1]);
    let scale = hx + standoff_m;
    let f = Formation::new(
        Shape::RoundedRectangle {
            aspect: (hy + standoff_m) / scale,
            corner: standoff_m / scale,
        },
        Vector3::new(
            0.5 * (min_m[0] + max_m[0]),
            0.5 * (min_m[1] + max_m[1]),
            altitude_m,
        ),
        scale,
        0.0,
    );
    f.validate()?;
    Ok(f)
}

/// Unit-scale slots `σ_k(n)` of a shape.
pub fn unit_slots(shape: Shape, n: usize) -> Vec<Vector3<f64>> {
    if n == 0 {
        return Vec::new();
    }
    let planar =
        |v: Vec<Vector2<f64>>| v.into_iter().map(|p| Vector3::new(p.x, p.y, 0.0)).collect();
    match shape {
        Shape::Circle => (0..n)
            .map(|k| {
                let th = TAU * k as f64 / n as f64;
                Vector3::new(th.cos(), th.sin(), 0.0)
            })
            .collect(),
        Shape::Ellipse { aspect } => {
            let poly: Vec<Vector2<f64>> = (0..ELLIPSE_POLYLINE)
                .map(|i| {
                    let th = TAU * i as f64 / ELLIPSE_POLYLINE as f64;
                    Vector2::new(th.cos(), aspect * th.sin())
                })
                .collect();
            planar(even_on_closed_polyline(&poly, n))
        }
        Shape::Line => (0..n)
            .map(|k| {
                let x = if n == 1 {
                    0.0
                } else {
                    -1.0 + 2.0 * k as f64 / (n - 1) as f64
                };
                Vector3::new(x, 0.0, 0.0)
            })
            .collect(),
        Shape::Square => {
            let v = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)]
                .map(|(x, y)| Vector2::new(x, y))
                .to_vec();
            planar(even_on_closed_polyline(&v, n))
        }
        Shape::Hexagon => {
            let v: Vec<Vector2<f64>> = (0..6)
                .map(|i| {
                    let th = PI / 3.0 * i as f64;
                    Vector2::new(th.cos(), th.sin())
                })
                .collect();
            planar(even_on_closed_polyline(&v, n))
        }
        Shape::RoundedRectangle { aspect, corner } => planar(even_on_closed_polyline(
            &rounded_rectangle(aspect, corner),
            n,
        )),
        Shape::Sphere => {
            let golden = PI * (3.0 - 5f64.sqrt());
            (0..n)
                .map(|k| {
                    let z = 1.0 - 2.0 * (k as f64 + 0.5) / n as f64;
                    let r = (1.0 - z * z).max(0.0).sqrt();
                    let phi = golden * k as f64;
                    Vector3::new(r * phi.cos(), r * phi.sin(), z)
                })
                .collect()
        }
    }
}

/// Vertices of the closed polyline of a rounded rectangle (half sides 1 and
/// `aspect`, corner radius `c`), counter-clockwise from `(1, 0)`; each
/// quarter arc is [`ARC_VERTICES`] chords (arc-length error ≈ c·θ³/24 per
/// chord of angle θ, below 1e-6 c).
fn rounded_rectangle(aspect: f64, c: f64) -> Vec<Vector2<f64>> {
    let (ax, ay) = (1.0 - c, aspect - c);
    let mut v = vec![Vector2::new(1.0, 0.0)];
    // corner centres, counter-clockwise from the first quadrant
    for (q, (cx, cy)) in [(ax, ay), (-ax, ay), (-ax, -ay), (ax, -ay)]
        .into_iter()
        .enumerate()
    {
        for i in 0..=ARC_VERTICES {
            let th = PI / 2.0 * (q as f64 + i as f64 / ARC_VERTICES as f64);
            let p = Vector2::new(cx + c * th.cos(), cy + c * th.sin());
            if (p - v[v.len() - 1]).norm() > 1e-12 {
                v.push(p);
            }
        }
    }
    if (v[v.len() - 1] - v[0]).norm() < 1e-12 {
        v.pop();
    }
    v
}

/// Chords per quarter arc of [`Shape::RoundedRectangle`].
const ARC_VERTICES: usize = 64;

/// `n` points evenly spaced by arc length along the closed polyline through
/// `v` (the first at `v[0]`): point `k` is at arc length `k·L/n`.
fn even_on_closed_polyline(v: &[Vector2<f64>], n: usize) -> Vec<Vector2<f64>> {
    let m = v.len();
    let seg: Vec<f64> = (0..m).map(|i| (v[(i + 1) % m] - v[i]).norm()).collect();
    let total: f64 = seg.iter().sum();
    let mut out = Vec::with_capacity(n);
    let (mut i, mut s0) = (0usize, 0.0);
    for k in 0..n {
        let s = total * k as f64 / n as f64;
        while i + 1 < m && s0 + seg[i] < s {
            s0 += seg[i];
            i += 1;
        }
        let f = if seg[i] > 0.0 {
            ((s - s0) / seg[i]).clamp(0.0, 1.0)
        } else {
            0.0
        };
        out.push(v[i] + (v[(i + 1) % m] - v[i]) * f);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed_gaps(p: &[Vector3<f64>]) -> Vec<f64> {
        (0..p.len())
            .map(|i| (p[(i + 1) % p.len()] - p[i]).norm())
            .collect()
    }

    #[test]
    fn circle_slots_are_on_the_circle_and_even() {
        let f = Formation::new(Shape::Circle, Vector3::new(1.0, -2.0, 1.5), 2.0, 0.3);
        let s = f.slots(12);
        assert_eq!(s.len(), 12);
        for p in &s {
            assert!(((p - f.center_m).norm() - 2.0).abs() < 1e-12);
            assert!((p.z - 1.5).abs() < 1e-12);
        }
        let chord = 2.0 * 2.0 * (PI / 12.0).sin();
        for g in closed_gaps(&s) {
            assert!((g - chord).abs() < 1e-12);
        }
        // yaw rotates slot 0
        let s0 = s[0] - f.center_m;
        assert!((s0.y.atan2(s0.x) - 0.3).abs() < 1e-12);
    }

    #[test]
    fn polygons_spaced_by_arc_length_with_corners() {
        // 12 on a square: 3 per side, corners included, gaps 2/3 along the sides
        let s = unit_slots(Shape::Square, 12);
        for g in closed_gaps(&s) {
            assert!((g - 8.0 / 12.0).abs() < 1e-12, "{g}");
        }
        assert!((s[0] - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((s[3] - Vector3::new(-1.0, 1.0, 0.0)).norm() < 1e-12);
        // 12 on a hexagon: corners and side midpoints, perimeter 6 → gaps 0.5
        let h = unit_slots(Shape::Hexagon, 12);
        for g in closed_gaps(&h) {
            assert!((g - 0.5).abs() < 1e-12, "{g}");
        }
        // 7 on a hexagon: equal arc length although not equal chords at corners
        let h7 = unit_slots(Shape::Hexagon, 7);
        assert_eq!(h7.len(), 7);
        for p in &h7 {
            // on the boundary: apothem ≤ |p| ≤ 1
            assert!(p.norm() <= 1.0 + 1e-12 && p.norm() >= 3f64.sqrt() / 2.0 - 1e-12);
        }
    }

    #[test]
    fn ellipse_slots_even_in_arc_length() {
        let a = 0.5;
        let s = unit_slots(Shape::Ellipse { aspect: a }, 10);
        for p in &s {
            assert!((p.x * p.x + p.y * p.y / (a * a) - 1.0).abs() < 1e-5);
        }
        // arc length between consecutive slots, measured on a fine polyline
        let arc = |p: &Vector3<f64>, q: &Vector3<f64>| {
            let t0 = (p.y / a).atan2(p.x).rem_euclid(TAU);
            let mut t1 = (q.y / a).atan2(q.x).rem_euclid(TAU);
            if t1 <= t0 {
                t1 += TAU;
            }
            let m = 4000;
            (0..m)
                .map(|i| {
                    let u0 = t0 + (t1 - t0) * i as f64 / m as f64;
                    let u1 = t0 + (t1 - t0) * (i + 1) as f64 / m as f64;
                    Vector2::new(u1.cos() - u0.cos(), a * (u1.sin() - u0.sin())).norm()
                })
                .sum::<f64>()
        };
        let arcs: Vec<f64> = (0..10).map(|i| arc(&s[i], &s[(i + 1) % 10])).collect();
        let mean = arcs.iter().sum::<f64>() / 10.0;
        for x in arcs {
            assert!((x - mean).abs() / mean < 1e-3, "{x} vs {mean}");
        }
    }

    #[test]
    fn line_and_sphere() {
        let l = unit_slots(Shape::Line, 5);
        assert!((l[0].x + 1.0).abs() < 1e-12 && (l[4].x - 1.0).abs() < 1e-12);
        assert!((l[2].x).abs() < 1e-12);
        assert_eq!(unit_slots(Shape::Line, 1), vec![Vector3::zeros()]);
        let s = unit_slots(Shape::Sphere, 50);
        let mut dmin = f64::INFINITY;
        for (i, p) in s.iter().enumerate() {
            assert!((p.norm() - 1.0).abs() < 1e-12);
            for q in &s[i + 1..] {
                dmin = dmin.min((p - q).norm());
            }
        }
        // near-uniform: nearest pair ≥ 0.6 × the ideal √(4π/n) spacing
        assert!(dmin > 0.6 * (4.0 * PI / 50.0).sqrt(), "{dmin}");
        for shape in [Shape::Circle, Shape::Square, Shape::Sphere] {
            assert!(unit_slots(shape, 0).is_empty());
            assert_eq!(unit_slots(shape, 1).len(), 1);
        }
    }

    #[test]
    fn invalid_formations_rejected() {
        let ok = Formation::new(Shape::Circle, Vector3::zeros(), 1.0, 0.0);
        assert!(ok.validate().is_ok());
        let mut f = ok;
        f.scale_m = f64::NAN;
        assert!(f.validate().is_err());
        f = ok;
        f.center_m.x = f64::INFINITY;
        assert_eq!(f.validate(), Err(ShapeError::Pose));
        f = ok;
        f.shape = Shape::Ellipse { aspect: 0.0 };
        assert!(f.validate().is_err());
        let parsed: Formation = serde_json::from_str(
            r#"{"shape":{"kind":"ellipse","aspect":0.5},"center_m":[0,0,1],"scale_m":2,"yaw_rad":0}"#,
        )
        .unwrap();
        assert_eq!(parsed.shape, Shape::Ellipse { aspect: 0.5 });
    }

    /// Distance from a point to the axis-aligned rectangle `[−h, h]` (2-D).
    fn dist_to_rect(p: Vector3<f64>, c: Vector3<f64>, hx: f64, hy: f64) -> f64 {
        let dx = ((p.x - c.x).abs() - hx).max(0.0);
        let dy = ((p.y - c.y).abs() - hy).max(0.0);
        (dx * dx + dy * dy).sqrt()
    }

    #[test]
    fn standoff_slots_are_at_the_standoff_distance_and_even() {
        // a 4 m × 2 m × 1.2 m building at (5, 1), 1 m stand-off, at 1.6 m
        let f = standoff([3.0, 0.0, 0.0], [7.0, 2.0, 1.2], 1.0, 1.6).unwrap();
        let c = Vector3::new(5.0, 1.0, 1.6);
        assert!((f.center_m - c).norm() < 1e-12);
        for n in [1, 5, 10, 17] {
            let s = f.slots(n);
            assert_eq!(s.len(), n);
            for p in &s {
                let d = dist_to_rect(*p, c, 2.0, 1.0);
                // on the arcs the chords cut inside by ≤ c(1 − cos(θ/2)), θ = π/128
                assert!((d - 1.0).abs() < 1e-3, "n {n}: distance {d}");
                assert!((p.z - 1.6).abs() < 1e-12);
            }
        }
        // perimeter 2·(4 + 2) + 2π·1 (the polyline is 1.6e-4 m shorter); 10 slots → arc gaps L/10; chords on
        // the straight parts equal the arc gap exactly
        let l = 12.0 + TAU;
        let s = f.slots(10);
        let gaps = closed_gaps(&s);
        let straight = gaps
            .iter()
            .filter(|g| (**g - l / 10.0).abs() < 1e-4)
            .count();
        assert!(straight >= 2, "{gaps:?}"); // two slots on each 4 m side
        for g in gaps {
            // a chord across a corner is shorter than its arc, never longer
            assert!(g <= l / 10.0 + 1e-4 && g > 0.8 * l / 10.0, "{g}");
        }
    }

    #[test]
    fn rounded_rectangle_limits_are_the_square_and_the_circle() {
        // corner 0: the square's slots
        let a = unit_slots(
            Shape::RoundedRectangle {
                aspect: 1.0,
                corner: 0.0,
            },
            8,
        );
        let b: Vec<Vector3<f64>> = [
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (-1.0, 1.0),
            (-1.0, 0.0),
            (-1.0, -1.0),
            (0.0, -1.0),
            (1.0, -1.0),
        ]
        .iter()
        .map(|&(x, y)| Vector3::new(x, y, 0.0))
        .collect();
        for (p, q) in a.iter().zip(&b) {
            assert!((p - q).norm() < 1e-9, "{p} vs {q}");
        }
        // corner 1, aspect 1: the unit circle
        for p in unit_slots(
            Shape::RoundedRectangle {
                aspect: 1.0,
                corner: 1.0,
            },
            12,
        ) {
            assert!((p.norm() - 1.0).abs() < 1e-3);
        }
    }

    #[test]
    fn bad_standoff_and_rounded_rectangle_are_named_errors() {
        assert_eq!(
            standoff([0.0; 3], [0.0, 1.0, 1.0], 1.0, 1.0),
            Err(ShapeError::Standoff)
        );
        assert_eq!(
            standoff([0.0; 3], [1.0; 3], -1.0, 1.0),
            Err(ShapeError::Standoff)
        );
        assert_eq!(
            standoff([0.0; 3], [1.0, 1.0, 1.2], 0.5, 1.2),
            Err(ShapeError::BelowRoof {
                altitude_m: 1.2,
                roof_m: 1.2
            })
        );
        let f = Formation::new(
            Shape::RoundedRectangle {
                aspect: 0.5,
                corner: 0.8,
            },
            Vector3::zeros(),
            1.0,
            0.0,
        );
        assert!(matches!(
            f.validate(),
            Err(ShapeError::RoundedRectangle { .. })
        ));
    }
}
