//! Rotating laser tower (report §4.2): a laser turning counter-clockwise at
//! `tower_rate_hz` on top of the robot sees retro-reflective beacons. A
//! beacon of radius `r` at distance `d` and bearing `β` (relative to the
//! robot heading) spans `β ± asin(r/d)`; the tower reports a RISING edge
//! when the beam enters it and a FALLING edge when it leaves, at the angle
//! the tower has when the edge is crossed, relative to the robot heading, in
//! `(−π, π]`, with Gaussian angular noise.
//!
//! Edges are detected by sweeping the beam over each 1 kHz step (the robot
//! pose is interpolated linearly across the step), so a moving robot sees
//! each beacon at a different instant of the revolution, as a real tower
//! does. A revolution starts with the beam pointing backwards (−π).
//!
//! An edge is lost when the ray to it crosses an occluder: the opponent's
//! beacon (a disc at tower height) or an obstacle flagged `occludes_laser`.
//! The opponent's beacon is itself a reflector and produces edges too; the
//! tower does not say which edge belongs to which beacon.
//! Edges come out as the wire's [`TowerEdgeSample`], as the agent receives
//! them in its sensor frame.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use swarm_core::geometry::{point_segment_distance, Pose2};
use swarm_core::so3::wrap_pi;
use swarm_proto::plant_to_agent::TowerEdgeSample;

use super::arena::ArenaLayout;
use super::diff_drive::Disc;

/// All edges of one revolution.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TowerRevolution {
    pub edges: Vec<TowerEdgeSample>,
    /// Time at which the revolution ended, s.
    pub end_time_s: f64,
}

/// What the tower produces in one step.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TowerOutput {
    /// Edges crossed during this step, in time order.
    pub edges: Vec<TowerEdgeSample>,
    /// The revolution that ended during this step, if any.
    pub revolution: Option<TowerRevolution>,
}

/// The tower.
#[derive(Debug, Clone)]
pub struct LaserTower {
    pub rate_hz: f64,
    pub noise_rad: f64,
    /// Beam angle relative to the heading, `(−π, π]`.
    beam_rad: f64,
    current: Vec<TowerEdgeSample>,
    rng: ChaCha8Rng,
}

impl LaserTower {
    pub fn new(rate_hz: f64, noise_rad: f64, seed: u64) -> Self {
        Self {
            rate_hz,
            noise_rad,
            beam_rad: -std::f64::consts::PI,
            current: Vec::new(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Sweep the beam over `[t_s − dt, t_s]` while the robot moves from
    /// `pose_start` to `pose_end`. `opponent_beacon` is the opponent's beacon
    /// disc (seen and occluding) if an opponent is on the table.
    pub fn step(
        &mut self,
        pose_start: Pose2,
        pose_end: Pose2,
        arena: &ArenaLayout,
        opponent_beacon: Option<Disc>,
        t_s: f64,
        dt: f64,
    ) -> TowerOutput {
        let sweep = std::f64::consts::TAU * self.rate_hz * dt;
        let psi0 = self.beam_rad;
        let mut reflectors: Vec<(Disc, bool)> = arena
            .beacons
            .iter()
            .map(|b| {
                (
                    Disc {
                        center_m: b.position_m,
                        radius_m: b.radius_m,
                    },
                    false,
                )
            })
            .collect();
        if let Some(o) = opponent_beacon {
            reflectors.push((o, true));
        }
        let mut found: Vec<(f64, TowerEdgeSample)> = Vec::new();
        for (disc, is_opponent) in &reflectors {
            let e0 = edge_angles(pose_start, disc);
            let e1 = edge_angles(pose_end, disc);
            let (Some(e0), Some(e1)) = (e0, e1) else {
                continue;
            };
            for (k, rising) in [(0usize, true), (1usize, false)] {
                let de = wrap_pi(e1[k] - e0[k]);
                let rel = sweep - de;
                if rel <= 0.0 {
                    continue;
                }
                let g0 = (e0[k] - psi0).rem_euclid(std::f64::consts::TAU);
                let s = g0 / rel;
                if !(0.0..1.0).contains(&s) {
                    continue;
                }
                // Pose at the crossing, and the ray to the edge.
                let pose = lerp_pose(pose_start, pose_end, s);
                let angle = wrap_pi(psi0 + s * sweep);
                let world = pose.theta_rad + angle;
                let d = (disc.center_m[0] - pose.x_m).hypot(disc.center_m[1] - pose.y_m);
                let reach = (d * d - disc.radius_m * disc.radius_m).max(0.0).sqrt();
                let from = [pose.x_m, pose.y_m];
                let to = [
                    pose.x_m + reach * world.cos(),
                    pose.y_m + reach * world.sin(),
                ];
                let blocked_by_opponent = !is_opponent
                    && opponent_beacon.is_some_and(|o| segment_hits_disc(from, to, &o));
                let blocked_by_obstacle = arena
                    .obstacles
                    .iter()
                    .any(|o| o.occludes_laser && o.aabb.intersects_segment(from, to));
                if blocked_by_opponent || blocked_by_obstacle {
                    continue;
                }
                let noise = if self.noise_rad > 0.0 {
                    Normal::new(0.0, self.noise_rad)
                        .map(|n| n.sample(&mut self.rng))
                        .unwrap_or(0.0)
                } else {
                    0.0
                };
                found.push((
                    s,
                    TowerEdgeSample {
                        t: t_s - dt + s * dt,
                        angle_rad: wrap_pi(angle + noise),
                        rising,
                    },
                ));
            }
        }
        found.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut out = TowerOutput::default();
        let end_unwrapped = psi0 + sweep;
        let crossing = end_unwrapped > std::f64::consts::PI;
        let s_end = if crossing {
            (std::f64::consts::PI - psi0) / sweep
        } else {
            f64::INFINITY
        };
        for (s, e) in found {
            if crossing && s > s_end {
                // Belongs to the next revolution: close this one first.
                if out.revolution.is_none() {
                    out.revolution = Some(TowerRevolution {
                        edges: std::mem::take(&mut self.current),
                        end_time_s: t_s - dt + s_end * dt,
                    });
                }
            }
            self.current.push(e);
            out.edges.push(e);
        }
        if crossing && out.revolution.is_none() {
            out.revolution = Some(TowerRevolution {
                edges: std::mem::take(&mut self.current),
                end_time_s: t_s - dt + s_end * dt,
            });
        }
        self.beam_rad = wrap_pi(end_unwrapped);
        out
    }
}

/// Rising and falling edge angles `β ∓ asin(r/d)` relative to the heading;
/// `None` when the robot is inside the beacon.
pub fn edge_angles(pose: Pose2, disc: &Disc) -> Option<[f64; 2]> {
    let dx = disc.center_m[0] - pose.x_m;
    let dy = disc.center_m[1] - pose.y_m;
    let d = dx.hypot(dy);
    if d <= disc.radius_m {
        return None;
    }
    let beta = dy.atan2(dx) - pose.theta_rad;
    let half = (disc.radius_m / d).asin();
    Some([wrap_pi(beta - half), wrap_pi(beta + half)])
}

fn lerp_pose(a: Pose2, b: Pose2, s: f64) -> Pose2 {
    Pose2 {
        x_m: a.x_m + s * (b.x_m - a.x_m),
        y_m: a.y_m + s * (b.y_m - a.y_m),
        theta_rad: a.theta_rad + s * wrap_pi(b.theta_rad - a.theta_rad),
    }
}

/// Whether segment `a → b` passes within the disc.
pub fn segment_hits_disc(a: [f64; 2], b: [f64; 2], d: &Disc) -> bool {
    point_segment_distance(d.center_m, a, b) < d.radius_m
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(x: f64, y: f64, th: f64) -> Pose2 {
        Pose2 {
            x_m: x,
            y_m: y,
            theta_rad: th,
        }
    }

    fn one_revolution(
        tower: &mut LaserTower,
        pose: Pose2,
        arena: &ArenaLayout,
        opp: Option<Disc>,
    ) -> TowerRevolution {
        let mut t = 0.0;
        loop {
            t += 1e-3;
            if let Some(r) = tower.step(pose, pose, arena, opp, t, 1e-3).revolution {
                if t > 0.5 / tower.rate_hz {
                    return r;
                }
            }
            assert!(t < 10.0);
        }
    }

    #[test]
    fn edges_bracket_the_bearing_by_asin_r_over_d() {
        let arena = ArenaLayout::eurobot();
        let pose = still(1.0, 0.7, 0.4);
        let mut tower = LaserTower::new(15.0, 0.0, 1);
        let _ = one_revolution(&mut tower, pose, &arena, None);
        let rev = one_revolution(&mut tower, pose, &arena, None);
        assert_eq!(rev.edges.len(), 6, "{rev:?}");
        for b in &arena.beacons {
            let disc = Disc {
                center_m: b.position_m,
                radius_m: b.radius_m,
            };
            let [lo, hi] = edge_angles(pose, &disc).unwrap();
            for (want, rising) in [(lo, true), (hi, false)] {
                let hit = rev
                    .edges
                    .iter()
                    .any(|e| e.rising == rising && wrap_pi(e.angle_rad - want).abs() < 1e-9);
                assert!(hit, "missing edge {want} (rising {rising}) in {rev:?}");
            }
        }
    }

    #[test]
    fn the_opponent_is_seen_and_occludes() {
        let arena = ArenaLayout::eurobot();
        let pose = still(1.0, 1.0, 0.0);
        // Opponent beacon right on the line to beacon 3 at (3.05, 1.0).
        let opp = Disc {
            center_m: [2.0, 1.0],
            radius_m: 0.04,
        };
        let mut tower = LaserTower::new(15.0, 0.0, 1);
        let _ = one_revolution(&mut tower, pose, &arena, Some(opp));
        let rev = one_revolution(&mut tower, pose, &arena, Some(opp));
        // Beacons 1, 2 and the opponent; beacon 3 hidden.
        assert_eq!(rev.edges.len(), 6, "{rev:?}");
        let half = (0.04f64 / 1.0).asin();
        assert!(rev
            .edges
            .iter()
            .any(|e| e.rising && (e.angle_rad + half).abs() < 1e-9));
    }

    #[test]
    fn noise_has_the_configured_spread() {
        let arena = ArenaLayout::eurobot();
        let pose = still(1.2, 0.6, -0.3);
        let sigma = 0.2f64.to_radians();
        let mut tower = LaserTower::new(15.0, sigma, 7);
        let disc = Disc {
            center_m: arena.beacons[2].position_m,
            radius_m: arena.beacons[2].radius_m,
        };
        let [lo, _] = edge_angles(pose, &disc).unwrap();
        let mut errs = Vec::new();
        for _ in 0..300 {
            let rev = one_revolution(&mut tower, pose, &arena, None);
            for e in rev.edges.iter().filter(|e| e.rising) {
                let d = wrap_pi(e.angle_rad - lo);
                if d.abs() < 0.02 {
                    errs.push(d);
                }
            }
        }
        let n = errs.len() as f64;
        let sd = (errs.iter().map(|e| e * e).sum::<f64>() / n).sqrt();
        assert!(
            errs.len() >= 290 && (sd - sigma).abs() < 0.15 * sigma,
            "{sd} vs {sigma}"
        );
    }

    #[test]
    fn revolutions_last_one_period() {
        let arena = ArenaLayout::eurobot();
        let pose = still(1.0, 1.0, 0.0);
        let mut tower = LaserTower::new(15.0, 0.0, 1);
        let mut ends = Vec::new();
        let mut t = 0.0;
        for _ in 0..1000 {
            t += 1e-3;
            if let Some(r) = tower.step(pose, pose, &arena, None, t, 1e-3).revolution {
                ends.push(r.end_time_s);
            }
        }
        assert!(ends.len() >= 14);
        for w in ends.windows(2) {
            assert!((w[1] - w[0] - 1.0 / 15.0).abs() < 1e-9);
        }
    }
}
