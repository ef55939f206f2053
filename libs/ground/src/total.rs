//! Three-beacon triangulation with ToTal (V. Pierlot and M. Van
//! Droogenbroeck, "A New Three Object Triangulation Algorithm for Mobile
//! Robot Positioning", IEEE Trans. Robotics 30(3), 2014, Algorithm 1), plus
//! what turns raw tower edges into bearings: edge pairing and beacon
//! association (report §4.2).
//!
//! # ToTal
//! Beacons `B_i = (x_i, y_i)`, bearings `α_i` (relative to the heading).
//! The robot lies on the three circles through (B_i, B_j) seen under the
//! angle `α_ij = α_j − α_i`; ToTal intersects them with the "power centre"
//! trick, all in coordinates relative to `B_2`:
//!
//! ```text
//! x'_1 = x_1 − x_2, y'_1 = y_1 − y_2, x'_3 = x_3 − x_2, y'_3 = y_3 − y_2
//! T12 = cot(α_2 − α_1), T23 = cot(α_3 − α_2), T31 = (1 − T12 T23)/(T12 + T23)
//! x'12 = x'_1 + T12 y'_1        y'12 = y'_1 − T12 x'_1
//! x'23 = x'_3 − T23 y'_3        y'23 = y'_3 + T23 x'_3
//! x'31 = (x'_3 + x'_1) + T31 (y'_3 − y'_1)
//! y'31 = (y'_3 + y'_1) − T31 (x'_3 − x'_1)
//! k'31 = x'_1 x'_3 + y'_1 y'_3 + T31 (x'_1 y'_3 − x'_3 y'_1)
//! D    = (x'12 − x'23)(y'23 − y'31) − (y'12 − y'23)(x'23 − x'31)
//! x_R  = x_2 + k'31 (y'12 − y'23)/D,   y_R = y_2 + k'31 (x'23 − x'12)/D
//! ```
//!
//! (cotangents of 0 or π are replaced by `±COT_MAX = 1e8`, as in the
//! paper). `D = 0` exactly when the robot is on the circle through the three
//! beacons, where no method can resolve the position; the paper shows the
//! position error scales with `1/|D|`, which [`TotalFix::inv_abs_d`]
//! reports so that callers reject or down-weight such fixes. The heading is
//! the circular mean of `atan2(y_i − y_R, x_i − x_R) − α_i`. The result
//! does not depend on the beacon order.
//!
//! # Edges, pairing, association
//! A beacon seen by the tower gives a rising edge `β − δ` and a falling edge
//! `β + δ` (`δ = asin(r/d)`); the bearing is their CIRCULAR mean
//! `r + wrap(f − r)/2` (the report's raw mean breaks at ±π) and the width
//! `wrap(f − r)` gives the range `d = r / sin(w/2)`. Sightings are
//! associated to beacons by predicted bearing, comparing angles on the
//! circle (`wrap_pi` of the difference) — never as raw numbers near ±π,
//! which is the report's fig. 4 problem.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use swarm_core::geometry::Pose2;
use swarm_core::so3::wrap_pi;
use swarm_proto::plant_to_agent::TowerEdgeSample;

/// Replacement for an infinite cotangent (Pierlot & Van Droogenbroeck).
pub const COT_MAX: f64 = 1e8;

/// A ToTal position fix.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TotalFix {
    pub pose: Pose2,
    /// `1/|D|`, m⁻²: large near the singular circle (unreliable fix).
    pub inv_abs_d: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum TotalError {
    #[error("robot on the circle through the three beacons (D = 0): no fix")]
    Singular,
    #[error("non-finite bearing or beacon coordinate")]
    NonFinite,
}

fn cot(a: f64) -> f64 {
    let s = a.sin();
    if s.abs() < 1.0 / COT_MAX {
        if a.cos() >= 0.0 {
            COT_MAX
        } else {
            -COT_MAX
        }
    } else {
        a.cos() / s
    }
}

/// ToTal: pose from three beacons and their bearings (any order, any sign
/// convention of wrapping).
pub fn total(beacons_m: [[f64; 2]; 3], bearings_rad: [f64; 3]) -> Result<TotalFix, TotalError> {
    if beacons_m
        .iter()
        .flatten()
        .chain(bearings_rad.iter())
        .any(|v| !v.is_finite())
    {
        return Err(TotalError::NonFinite);
    }
    let [[x1, y1], [x2, y2], [x3, y3]] = beacons_m;
    let [a1, a2, a3] = bearings_rad;
    let (x1p, y1p) = (x1 - x2, y1 - y2);
    let (x3p, y3p) = (x3 - x2, y3 - y2);
    let t12 = cot(a2 - a1);
    let t23 = cot(a3 - a2);
    let denom = t12 + t23;
    let t31 = if denom.abs() < 1.0 / COT_MAX {
        COT_MAX
    } else {
        (1.0 - t12 * t23) / denom
    };
    let x12p = x1p + t12 * y1p;
    let y12p = y1p - t12 * x1p;
    let x23p = x3p - t23 * y3p;
    let y23p = y3p + t23 * x3p;
    let x31p = (x3p + x1p) + t31 * (y3p - y1p);
    let y31p = (y3p + y1p) - t31 * (x3p - x1p);
    let k31p = x1p * x3p + y1p * y3p + t31 * (x1p * y3p - x3p * y1p);
    let d = (x12p - x23p) * (y23p - y31p) - (y12p - y23p) * (x23p - x31p);
    if d == 0.0 || !d.is_finite() {
        return Err(TotalError::Singular);
    }
    let xr = x2 + k31p * (y12p - y23p) / d;
    let yr = y2 + k31p * (x23p - x12p) / d;
    if !(xr.is_finite() && yr.is_finite()) {
        return Err(TotalError::Singular);
    }
    let (mut s, mut c) = (0.0, 0.0);
    for (b, a) in beacons_m.iter().zip(bearings_rad) {
        let th = (b[1] - yr).atan2(b[0] - xr) - a;
        s += th.sin();
        c += th.cos();
    }
    Ok(TotalFix {
        pose: Pose2::new(xr, yr, s.atan2(c)),
        inv_abs_d: 1.0 / d.abs(),
    })
}

/// Bearing of a beacon from a pose, relative to the heading, `(−π, π]`.
pub fn predicted_bearing(pose: Pose2, beacon_m: [f64; 2]) -> f64 {
    wrap_pi((beacon_m[1] - pose.y_m).atan2(beacon_m[0] - pose.x_m) - pose.theta_rad)
}

/// A reflector seen by the tower: a rising/falling edge pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sighting {
    /// Circular mean of the two edges, relative to the heading, rad.
    pub bearing_rad: f64,
    /// Angular width `wrap(falling − rising)` > 0, rad.
    pub width_rad: f64,
}

impl Sighting {
    /// Sighting of a rising/falling pair, if the pair is plausible
    /// (`0 < width ≤ max_width_rad`).
    pub fn from_edges(rising_rad: f64, falling_rad: f64, max_width_rad: f64) -> Option<Self> {
        let w = wrap_pi(falling_rad - rising_rad);
        if w > 0.0 && w <= max_width_rad {
            Some(Self {
                bearing_rad: wrap_pi(rising_rad + 0.5 * w),
                width_rad: w,
            })
        } else {
            None
        }
    }

    /// Range to a reflector of radius `radius_m` from the width, m.
    pub fn range_m(&self, radius_m: f64) -> f64 {
        radius_m / (0.5 * self.width_rad).sin()
    }
}

/// Streaming pairing of tower edges into sightings: a falling edge closes
/// the last rising edge if the pair is plausible; a rising edge whose
/// falling edge was lost (occlusion) is replaced by the next one.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgePairer {
    pub max_width_rad: f64,
    pending_rising: Option<f64>,
}

impl EdgePairer {
    pub fn new(max_width_rad: f64) -> Self {
        Self {
            max_width_rad,
            pending_rising: None,
        }
    }

    pub fn push(&mut self, edge: TowerEdgeSample) -> Option<Sighting> {
        if edge.rising {
            self.pending_rising = Some(edge.angle_rad);
            None
        } else {
            let r = self.pending_rising.take()?;
            Sighting::from_edges(r, edge.angle_rad, self.max_width_rad)
        }
    }
}

/// Pair all edges of one revolution (edges in sweep order; the pair may
/// straddle the revolution's start, so the list is treated as circular).
pub fn pair_revolution(edges: &[TowerEdgeSample], max_width_rad: f64) -> Vec<Sighting> {
    let n = edges.len();
    let mut out = Vec::new();
    for i in 0..n {
        if !edges[i].rising {
            continue;
        }
        let next = edges[(i + 1) % n];
        if !next.rising && n > 1 {
            if let Some(s) = Sighting::from_edges(edges[i].angle_rad, next.angle_rad, max_width_rad)
            {
                out.push(s);
            }
        }
    }
    out
}

/// Associate sightings to the three beacons by predicted bearing: the
/// injective assignment minimising the sum of squared CIRCULAR differences,
/// each within `gate_rad`. Returns, per beacon, the sighting index.
pub fn associate(
    sightings: &[Sighting],
    predicted_rad: [f64; 3],
    gate_rad: f64,
) -> Option<[usize; 3]> {
    let n = sightings.len();
    let mut best: Option<(f64, [usize; 3])> = None;
    let err = |s: usize, b: usize| wrap_pi(sightings[s].bearing_rad - predicted_rad[b]).abs();
    for i in 0..n {
        if err(i, 0) > gate_rad {
            continue;
        }
        for j in (0..n).filter(|&j| j != i) {
            if err(j, 1) > gate_rad {
                continue;
            }
            for k in (0..n).filter(|&k| k != i && k != j) {
                if err(k, 2) > gate_rad {
                    continue;
                }
                let c = err(i, 0).powi(2) + err(j, 1).powi(2) + err(k, 2).powi(2);
                if best.is_none_or(|(bc, _)| c < bc) {
                    best = Some((c, [i, j, k]));
                }
            }
        }
    }
    best.map(|(_, a)| a)
}

/// ToTal position error over the table with noisy bearings.
#[derive(Debug, Clone, PartialEq)]
pub struct ErrorField {
    /// Cell-centre abscissae, m.
    pub xs_m: Vec<f64>,
    /// Cell-centre ordinates, m.
    pub ys_m: Vec<f64>,
    /// RMS position error per cell, `errors_m[iy][ix]`, m (NaN if every fix
    /// was singular).
    pub errors_m: Vec<Vec<f64>>,
    /// Mean `1/|D|` per cell, m⁻².
    pub inv_abs_d: Vec<Vec<f64>>,
    /// Median of the cell errors, m.
    pub median_m: f64,
}

/// Error field of ToTal over `[0, size]` on a `step_m` grid: at every cell
/// centre, `samples` random headings, each bearing perturbed by
/// `N(0, sigma_rad²)`; per cell the RMS position error. For plotting.
pub fn error_field(
    beacons_m: [[f64; 2]; 3],
    size_m: [f64; 2],
    step_m: f64,
    sigma_rad: f64,
    samples: usize,
    seed: u64,
) -> ErrorField {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let noise = Normal::new(0.0, sigma_rad.max(0.0)).ok();
    let nx = (size_m[0] / step_m).floor().max(1.0) as usize;
    let ny = (size_m[1] / step_m).floor().max(1.0) as usize;
    let xs_m: Vec<f64> = (0..nx).map(|i| (i as f64 + 0.5) * step_m).collect();
    let ys_m: Vec<f64> = (0..ny).map(|i| (i as f64 + 0.5) * step_m).collect();
    let mut errors_m = vec![vec![f64::NAN; nx]; ny];
    let mut inv_d = vec![vec![f64::NAN; nx]; ny];
    let mut all = Vec::with_capacity(nx * ny);
    let heading = rand_distr::Uniform::new(-std::f64::consts::PI, std::f64::consts::PI);
    for (iy, &y) in ys_m.iter().enumerate() {
        for (ix, &x) in xs_m.iter().enumerate() {
            let (mut se, mut sd, mut k) = (0.0, 0.0, 0usize);
            for _ in 0..samples {
                let pose = Pose2::new(x, y, heading.sample(&mut rng));
                let mut a = [0.0; 3];
                for (ai, b) in a.iter_mut().zip(beacons_m) {
                    let n = noise.map(|d| d.sample(&mut rng)).unwrap_or(0.0);
                    *ai = wrap_pi(predicted_bearing(pose, b) + n);
                }
                if let Ok(fix) = total(beacons_m, a) {
                    se += (fix.pose.x_m - x).powi(2) + (fix.pose.y_m - y).powi(2);
                    sd += fix.inv_abs_d;
                    k += 1;
                }
            }
            if k > 0 {
                let e = (se / k as f64).sqrt();
                errors_m[iy][ix] = e;
                inv_d[iy][ix] = sd / k as f64;
                all.push(e);
            }
        }
    }
    all.sort_by(|a, b| a.total_cmp(b));
    let median_m = if all.is_empty() {
        f64::NAN
    } else {
        all[all.len() / 2]
    };
    ErrorField {
        xs_m,
        ys_m,
        errors_m,
        inv_abs_d: inv_d,
        median_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::Field;
    use rand::seq::SliceRandom;
    use rand::Rng;

    #[test]
    fn exact_bearings_give_the_exact_pose_for_10000_random_poses_in_any_order() {
        let f = Field::eurobot();
        let mut rng = ChaCha8Rng::seed_from_u64(42);
        let mut worst = (0.0f64, 0.0f64);
        let mut n_ok = 0;
        for _ in 0..10_000 {
            let pose = Pose2::new(
                rng.gen_range(0.0..3.0),
                rng.gen_range(0.0..2.0),
                rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
            );
            let mut idx = [0usize, 1, 2];
            idx.shuffle(&mut rng);
            let b = idx.map(|i| f.beacons_m[i]);
            let a = b.map(|bi| predicted_bearing(pose, bi));
            let fix = total(b, a).expect("generic pose is not singular");
            // Far from the singular circle the fix must be exact; within a
            // hair of it, the conditioning 1/|D| (not the algorithm) limits.
            if fix.inv_abs_d > 1e4 {
                continue;
            }
            n_ok += 1;
            worst.0 = worst
                .0
                .max((fix.pose.x_m - pose.x_m).hypot(fix.pose.y_m - pose.y_m));
            worst.1 = worst
                .1
                .max(wrap_pi(fix.pose.theta_rad - pose.theta_rad).abs());
        }
        eprintln!(
            "ToTal exact: {n_ok}/10000 poses with 1/|D| <= 1e4, worst position error {:.2e} m, heading {:.2e} rad",
            worst.0, worst.1
        );
        assert!(n_ok >= 9_990, "only {n_ok} well-conditioned poses");
        assert!(worst.0 < 1e-6, "position error {}", worst.0);
        assert!(worst.1 < 1e-6, "heading error {}", worst.1);
    }

    #[test]
    fn singular_circle_is_flagged_by_inv_abs_d() {
        let f = Field::eurobot();
        // Circumcircle of the three beacons.
        let [[ax, ay], [bx, by], [cx, cy]] = f.beacons_m;
        let d = 2.0 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by));
        let ux = ((ax * ax + ay * ay) * (by - cy)
            + (bx * bx + by * by) * (cy - ay)
            + (cx * cx + cy * cy) * (ay - by))
            / d;
        let uy = ((ax * ax + ay * ay) * (cx - bx)
            + (bx * bx + by * by) * (ax - cx)
            + (cx * cx + cy * cy) * (bx - ax))
            / d;
        let rad = (ax - ux).hypot(ay - uy);
        // A point of that circle on the table (near x = 2.9) and one well inside.
        let y = 0.2;
        let x = ux + (rad * rad - (y - uy).powi(2)).sqrt();
        assert!(x > 0.0 && x < 3.0, "{x}");
        let near = Pose2::new(x - 0.002, y, 0.3);
        let inside = Pose2::new(1.0, 1.0, 0.3);
        let a_near = f.beacons_m.map(|b| predicted_bearing(near, b));
        let a_in = f.beacons_m.map(|b| predicted_bearing(inside, b));
        let r_near = total(f.beacons_m, a_near)
            .map(|x| x.inv_abs_d)
            .unwrap_or(f64::INFINITY);
        let r_in = total(f.beacons_m, a_in).unwrap().inv_abs_d;
        assert!(r_near > 100.0 * r_in, "near {r_near} inside {r_in}");
    }

    #[test]
    fn noisy_error_field_has_a_sane_median() {
        let f = Field::eurobot();
        let field = error_field(f.beacons_m, f.size_m, 0.1, 0.2f64.to_radians(), 20, 3);
        assert_eq!(field.xs_m.len(), 30);
        assert_eq!(field.ys_m.len(), 20);
        // 0.2° at ~2 m is ~7 mm per bearing; the median over the table must
        // be millimetres, and the worst cells (near the circle) much larger.
        assert!(
            field.median_m > 1e-3 && field.median_m < 0.02,
            "median {}",
            field.median_m
        );
        let worst = field
            .errors_m
            .iter()
            .flatten()
            .copied()
            .filter(|e| e.is_finite())
            .fold(0.0, f64::max);
        assert!(worst > 3.0 * field.median_m);
        eprintln!(
            "ToTal 0.2° error field: median {:.4} m, worst cell {:.4} m",
            field.median_m, worst
        );
    }

    #[test]
    fn bearings_are_circular_means_across_the_cut() {
        // Rising at +179°, falling at −179°: the beacon is straight behind.
        let s = Sighting::from_edges(179f64.to_radians(), (-179f64).to_radians(), 0.2).unwrap();
        assert!(wrap_pi(s.bearing_rad - std::f64::consts::PI).abs() < 1e-12);
        assert!((s.width_rad - 2f64.to_radians()).abs() < 1e-12);
        // The raw mean would say 0 (straight ahead).
        assert!(Sighting::from_edges(0.1, 0.05, 0.2).is_none());
    }

    #[test]
    fn association_works_near_pi_and_in_any_order() {
        let pred = [3.1, -3.1, 0.5];
        let sightings = [
            Sighting {
                bearing_rad: 0.51,
                width_rad: 0.04,
            },
            Sighting {
                bearing_rad: -3.12,
                width_rad: 0.04,
            },
            Sighting {
                bearing_rad: 1.8,
                width_rad: 0.05,
            },
            Sighting {
                bearing_rad: 3.13,
                width_rad: 0.04,
            },
        ];
        // The report's raw differences would pair -3.12 with 3.1 as "6.2 away".
        assert_eq!(associate(&sightings, pred, 0.1), Some([3, 1, 0]));
        assert_eq!(associate(&sightings[..2], pred, 0.1), None);
    }

    #[test]
    fn pairing_handles_lost_edges_and_the_revolution_cut() {
        let e = |a: f64, rising| TowerEdgeSample {
            t: 0.0,
            angle_rad: a,
            rising,
        };
        let mut p = EdgePairer::new(0.3);
        assert_eq!(p.push(e(0.1, true)), None);
        assert_eq!(p.push(e(0.5, true)), None); // first one lost its falling edge
        let s = p.push(e(0.54, false)).unwrap();
        assert!((s.bearing_rad - 0.52).abs() < 1e-12);
        assert_eq!(p.push(e(0.9, false)), None);
        // Revolution list starting with the falling edge of a beacon behind.
        let rev = [e(-3.13, false), e(1.0, true), e(1.04, false), e(3.12, true)];
        let s = pair_revolution(&rev, 0.3);
        assert_eq!(s.len(), 2);
    }
}
