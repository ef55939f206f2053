//! Differential-drive robot on the table: two DC-motor-driven wheels,
//! rigid-body planar dynamics, wheel slip noise, quantised encoders and
//! wall/obstacle/opponent contact.
//!
//! # Dynamics
//! Generalised velocity `q̇ = (ω_L, ω_R)` (wheel speeds, rad/s). With rolling
//! wheels, `v = R (ω_R + ω_L)/2`, `Ω = R (ω_R − ω_L)/b`. Newton–Euler for the
//! body (`M v̇ = F_L + F_R`, `I_z Ω̇ = (b/2)(F_R − F_L)`) and for each wheel
//! (`J_w ω̇_j = τ_j − F_j R`, `J_w = J_m ρ² η`, `τ_j` the gear output torque
//! of [`super::dc_motor`]) eliminate the traction forces:
//!
//! ```text
//! [J_w + a + c   a − c      ] [ω̇_L]   [τ_L]      a = M R² / 4
//! [a − c         J_w + a + c] [ω̇_R] = [τ_R],     c = I_z R² / b²
//! ```
//!
//! # Integration
//! Semi-implicit (symplectic) Euler at 1 kHz with `substeps` sub-steps
//! (default 10, i.e. 0.1 ms): armature currents first (exact RL update at
//! frozen speed), then wheel speeds from the new torques, Coulomb friction as
//! a non-reversing impulse, contact impulses, and finally the pose from the
//! new speeds (midpoint rule, as the odometry of report eqs. 9–11).
//!
//! # Slip
//! The encoders measure wheel rotation `Δφ_j`; the ground displacement of
//! wheel `j` is `R Δφ_j (1 + ε_j) + n_j`, `n_j ~ N(0, k_slip |R Δφ_j|)`
//! with a constant per-wheel scale error `ε_j` (tyre/radius mismatch) — the
//! variance grows with the distance rolled, so odometry drifts as on a real
//! table and as the EKF's `Q = diag(k |ΔS_R|, k |ΔS_L|)` (report eq. 15)
//! assumes.
//!
//! # Contact
//! Walls act on the four corners of the rectangular footprint, boxes on the
//! corners that enter them and on box corners that enter the footprint, the
//! opponent (a disc) on the footprint's closest point. Each contact is a
//! unilateral velocity constraint `n · v_point ≥ 0` resolved by sequential
//! inelastic impulses in `q̇` coordinates (so pushing the back plate against
//! a wall turns the robot flat against it, then stalls the motors), plus a
//! positional projection out of the penetration. Contact episodes are
//! counted per kind.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use swarm_core::diff_drive::DiffDriveParams;
use swarm_core::so3::wrap_pi;

use super::arena::ArenaLayout;
use super::dc_motor::{apply_coulomb, DcMotor, DcMotorParams};

/// The robot's planar pose (axle midpoint, heading), the one of core.
pub use swarm_core::geometry::Pose2;

/// Wheel–floor interaction (the non-deterministic part of odometry).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlipModel {
    /// Variance of the ground displacement per metre rolled, m²/m (= m).
    pub variance_per_m: f64,
    /// Constant relative scale error of the left / right wheel displacement.
    pub scale_error: [f64; 2],
}

impl Default for SlipModel {
    fn default() -> Self {
        Self {
            variance_per_m: 2.0e-5,
            scale_error: [0.002, -0.001],
        }
    }
}

/// A disc that blocks the robot (the opponent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disc {
    pub center_m: [f64; 2],
    pub radius_m: f64,
}

/// Contact episodes counted so far (rising edges, evaluated each step).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ContactCounts {
    pub wall: u32,
    pub obstacle: u32,
    pub opponent: u32,
}

/// What the robot touches at the end of a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ContactFlags {
    pub wall: bool,
    pub obstacle: bool,
    pub opponent: bool,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum ContactKind {
    Wall,
    Obstacle,
    Opponent,
}

/// Contacts closer than this are active (velocity constraint, "touching").
const CONTACT_MARGIN_M: f64 = 1e-4;

#[derive(Debug, Clone, Copy)]
struct Contact {
    point: [f64; 2],
    /// Unit normal pushing the robot out.
    normal: [f64; 2],
    depth: f64,
    kind: ContactKind,
}

/// The simulated robot.
#[derive(Debug, Clone)]
pub struct DiffDrive {
    pub params: DiffDriveParams,
    /// Left, right.
    motors: [DcMotor; 2],
    wheel_speed_rad_s: [f64; 2],
    wheel_angle_rad: [f64; 2],
    pose: Pose2,
    pub slip: SlipModel,
    pub substeps: u32,
    rng: ChaCha8Rng,
    counts: ContactCounts,
    touching: ContactFlags,
}

impl DiffDrive {
    pub fn new(params: DiffDriveParams, pose: Pose2, slip: SlipModel, seed: u64) -> Self {
        let mp = DcMotorParams::from(&params);
        Self {
            params,
            motors: [DcMotor::new(mp), DcMotor::new(mp)],
            wheel_speed_rad_s: [0.0; 2],
            wheel_angle_rad: [0.0; 2],
            pose,
            slip,
            substeps: 10,
            rng: ChaCha8Rng::seed_from_u64(seed),
            counts: ContactCounts::default(),
            touching: ContactFlags::default(),
        }
    }

    /// True pose (ground truth).
    pub fn pose(&self) -> Pose2 {
        self.pose
    }

    /// Teleport the robot ("kidnapping", for relocalisation tests).
    pub fn set_pose(&mut self, pose: Pose2) {
        self.pose = pose;
    }

    /// Wheel speeds (left, right), rad/s.
    pub fn wheel_speeds(&self) -> [f64; 2] {
        self.wheel_speed_rad_s
    }

    /// Armature currents (left, right), A.
    pub fn currents(&self) -> [f64; 2] {
        [self.motors[0].current_a(), self.motors[1].current_a()]
    }

    /// Encoder counts (left, right): wheel angle quantised to
    /// `encoder_ticks_per_rev` per revolution (floor, like a counter).
    pub fn encoder_ticks(&self) -> [i64; 2] {
        let k = 1.0 / self.params.rad_per_tick();
        [
            (self.wheel_angle_rad[0] * k).floor() as i64,
            (self.wheel_angle_rad[1] * k).floor() as i64,
        ]
    }

    pub fn contact_counts(&self) -> ContactCounts {
        self.counts
    }

    pub fn touching(&self) -> ContactFlags {
        self.touching
    }

    /// Footprint corners in the world frame (front-left, front-right,
    /// back-right, back-left).
    pub fn corners(&self) -> [[f64; 2]; 4] {
        footprint_corners(&self.params, self.pose)
    }

    /// Advance by `dt` under the voltage commands (left, right), V.
    pub fn step(
        &mut self,
        voltage_cmd_v: [f64; 2],
        arena: &ArenaLayout,
        opponent: Option<Disc>,
        dt: f64,
    ) {
        let n = self.substeps.max(1);
        let h = dt / f64::from(n);
        let p = &self.params;
        let r = p.wheel_radius_m;
        let b = p.track_width_m;
        let jw = DcMotorParams::from(p).wheel_side_rotor_inertia();
        let a = 0.25 * p.mass_kg * r * r;
        let c = p.yaw_inertia_kg_m2 * r * r / (b * b);
        let m_diag = jw + a + c;
        let m_off = a - c;
        let det = m_diag * m_diag - m_off * m_off;
        let minv = [[m_diag / det, -m_off / det], [-m_off / det, m_diag / det]];
        let coulomb = DcMotorParams::from(p).wheel_side_coulomb_nm();
        let mut flags = ContactFlags::default();
        for _ in 0..n {
            // 1. Currents and drive torques.
            let mut tau = [0.0; 2];
            for j in 0..2 {
                self.motors[j].update_current(voltage_cmd_v[j], self.wheel_speed_rad_s[j], h);
                tau[j] = self.motors[j].wheel_torque_nm(self.wheel_speed_rad_s[j]);
            }
            // 2. Wheel accelerations (semi-implicit: new speeds drive the pose).
            let acc = [
                minv[0][0] * tau[0] + minv[0][1] * tau[1],
                minv[1][0] * tau[0] + minv[1][1] * tau[1],
            ];
            for (w, a) in self.wheel_speed_rad_s.iter_mut().zip(acc) {
                *w = apply_coulomb(*w + h * a, coulomb, m_diag, h);
            }
            // 3. Contacts: velocity impulses then positional projection.
            let contacts = self.contacts(arena, opponent, CONTACT_MARGIN_M);
            if !contacts.is_empty() {
                self.resolve_velocity(&contacts, &minv);
            }
            // 4. Pose from the new wheel speeds, with slip on the ground displacement.
            let mut ds = [0.0; 2];
            for (j, dsj) in ds.iter_mut().enumerate() {
                let dphi = h * self.wheel_speed_rad_s[j];
                self.wheel_angle_rad[j] += dphi;
                let roll = r * dphi;
                let sd = (self.slip.variance_per_m * roll.abs()).sqrt();
                let noise: f64 = StandardNormal.sample(&mut self.rng);
                *dsj = roll * (1.0 + self.slip.scale_error[j]) + sd * noise;
            }
            let d_s = 0.5 * (ds[0] + ds[1]);
            let d_theta = (ds[1] - ds[0]) / b;
            let mid = self.pose.theta_rad + 0.5 * d_theta;
            self.pose.x_m += d_s * mid.cos();
            self.pose.y_m += d_s * mid.sin();
            self.pose.theta_rad = wrap_pi(self.pose.theta_rad + d_theta);
            for _ in 0..4 {
                let contacts = self.contacts(arena, opponent, CONTACT_MARGIN_M);
                let Some(deepest) = contacts
                    .iter()
                    .copied()
                    .max_by(|u, v| u.depth.total_cmp(&v.depth))
                else {
                    break;
                };
                for ct in &contacts {
                    match ct.kind {
                        ContactKind::Wall => flags.wall = true,
                        ContactKind::Obstacle => flags.obstacle = true,
                        ContactKind::Opponent => flags.opponent = true,
                    }
                }
                if deepest.depth <= 1e-9 {
                    break;
                }
                self.pose.x_m += deepest.normal[0] * deepest.depth;
                self.pose.y_m += deepest.normal[1] * deepest.depth;
            }
        }
        if flags.wall && !self.touching.wall {
            self.counts.wall += 1;
        }
        if flags.obstacle && !self.touching.obstacle {
            self.counts.obstacle += 1;
        }
        if flags.opponent && !self.touching.opponent {
            self.counts.opponent += 1;
        }
        self.touching = flags;
    }

    /// Sequential impulses on `n · v_point ≥ 0`, accumulated and clamped.
    fn resolve_velocity(&mut self, contacts: &[Contact], minv: &[[f64; 2]; 2]) {
        let r = self.params.wheel_radius_m;
        let b = self.params.track_width_m;
        let (s, co) = self.pose.theta_rad.sin_cos();
        let jac: Vec<[f64; 2]> = contacts
            .iter()
            .map(|ct| {
                let px = ct.point[0] - self.pose.x_m;
                let py = ct.point[1] - self.pose.y_m;
                let n_h = ct.normal[0] * co + ct.normal[1] * s;
                let n_perp = ct.normal[0] * (-py) + ct.normal[1] * px;
                [
                    0.5 * r * n_h - r / b * n_perp,
                    0.5 * r * n_h + r / b * n_perp,
                ]
            })
            .collect();
        let mut lambda = vec![0.0; contacts.len()];
        for _ in 0..10 {
            for (k, jk) in jac.iter().enumerate() {
                let q = self.wheel_speed_rad_s;
                let vn = jk[0] * q[0] + jk[1] * q[1];
                let mj = [
                    minv[0][0] * jk[0] + minv[0][1] * jk[1],
                    minv[1][0] * jk[0] + minv[1][1] * jk[1],
                ];
                let eff = jk[0] * mj[0] + jk[1] * mj[1];
                if eff <= 1e-15 {
                    continue;
                }
                let new_l = (lambda[k] - vn / eff).max(0.0);
                let dl = new_l - lambda[k];
                lambda[k] = new_l;
                self.wheel_speed_rad_s[0] += mj[0] * dl;
                self.wheel_speed_rad_s[1] += mj[1] * dl;
            }
        }
    }

    fn contacts(&self, arena: &ArenaLayout, opponent: Option<Disc>, margin: f64) -> Vec<Contact> {
        let mut out = Vec::new();
        let corners = self.corners();
        let [w, hgt] = arena.size_m;
        for c in corners {
            let walls = [
                (-c[0], [1.0, 0.0]),
                (c[0] - w, [-1.0, 0.0]),
                (-c[1], [0.0, 1.0]),
                (c[1] - hgt, [0.0, -1.0]),
            ];
            for (depth, normal) in walls {
                if depth > -margin {
                    out.push(Contact {
                        point: c,
                        normal,
                        depth,
                        kind: ContactKind::Wall,
                    });
                }
            }
        }
        for ob in &arena.obstacles {
            let bx = ob.aabb;
            for c in corners {
                if bx.inflated(margin).contains(c) {
                    // Least-penetration face of the box.
                    let cand = [
                        (c[0] - bx.min_m[0], [-1.0, 0.0]),
                        (bx.max_m[0] - c[0], [1.0, 0.0]),
                        (c[1] - bx.min_m[1], [0.0, -1.0]),
                        (bx.max_m[1] - c[1], [0.0, 1.0]),
                    ];
                    let (depth, normal) = cand
                        .into_iter()
                        .min_by(|u, v| u.0.total_cmp(&v.0))
                        .unwrap_or((0.0, [1.0, 0.0]));
                    out.push(Contact {
                        point: c,
                        normal,
                        depth,
                        kind: ContactKind::Obstacle,
                    });
                }
            }
            let box_corners = [
                bx.min_m,
                [bx.max_m[0], bx.min_m[1]],
                bx.max_m,
                [bx.min_m[0], bx.max_m[1]],
            ];
            for q in box_corners {
                if let Some((depth, normal)) = self.inside_footprint(q, margin) {
                    out.push(Contact {
                        point: q,
                        normal,
                        depth,
                        kind: ContactKind::Obstacle,
                    });
                }
            }
        }
        if let Some(d) = opponent {
            let q = self.closest_footprint_point(d.center_m);
            let dx = q[0] - d.center_m[0];
            let dy = q[1] - d.center_m[1];
            let dist = dx.hypot(dy);
            if dist < d.radius_m + margin {
                let normal = if dist > 1e-9 {
                    [dx / dist, dy / dist]
                } else {
                    let ex = self.pose.x_m - d.center_m[0];
                    let ey = self.pose.y_m - d.center_m[1];
                    let n = ex.hypot(ey).max(1e-12);
                    [ex / n, ey / n]
                };
                out.push(Contact {
                    point: q,
                    normal,
                    depth: d.radius_m - dist,
                    kind: ContactKind::Opponent,
                });
            }
        }
        out
    }

    /// Body-frame coordinates of a world point.
    fn to_body(&self, q: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.pose.theta_rad.sin_cos();
        let dx = q[0] - self.pose.x_m;
        let dy = q[1] - self.pose.y_m;
        [c * dx + s * dy, -s * dx + c * dy]
    }

    fn to_world_dir(&self, v: [f64; 2]) -> [f64; 2] {
        let (s, c) = self.pose.theta_rad.sin_cos();
        [c * v[0] - s * v[1], s * v[0] + c * v[1]]
    }

    /// If world point `q` is inside the footprint: penetration depth and the
    /// normal (world) that pushes the robot away from it.
    fn inside_footprint(&self, q: [f64; 2], margin: f64) -> Option<(f64, [f64; 2])> {
        let l = 0.5 * self.params.body_length_m + margin;
        let w = 0.5 * self.params.body_width_m + margin;
        let pb = self.to_body(q);
        if pb[0].abs() >= l || pb[1].abs() >= w {
            return None;
        }
        // Face of the footprint the point is closest to; the robot moves away
        // from the point, i.e. opposite that face's outward normal.
        let cand = [
            (l - pb[0], [-1.0, 0.0]),
            (l + pb[0], [1.0, 0.0]),
            (w - pb[1], [0.0, -1.0]),
            (w + pb[1], [0.0, 1.0]),
        ];
        let (depth, nb) = cand.into_iter().min_by(|u, v| u.0.total_cmp(&v.0))?;
        Some((depth - margin, self.to_world_dir(nb)))
    }

    fn closest_footprint_point(&self, q: [f64; 2]) -> [f64; 2] {
        let l = 0.5 * self.params.body_length_m;
        let w = 0.5 * self.params.body_width_m;
        let pb = self.to_body(q);
        let cb = [pb[0].clamp(-l, l), pb[1].clamp(-w, w)];
        let d = self.to_world_dir(cb);
        [self.pose.x_m + d[0], self.pose.y_m + d[1]]
    }
}

/// Footprint corners in the world frame (front-left, front-right,
/// back-right, back-left).
pub fn footprint_corners(p: &DiffDriveParams, pose: Pose2) -> [[f64; 2]; 4] {
    let l = 0.5 * p.body_length_m;
    let w = 0.5 * p.body_width_m;
    let (s, c) = pose.theta_rad.sin_cos();
    let local = [[l, w], [l, -w], [-l, -w], [-l, w]];
    local.map(|[bx, by]| [pose.x_m + c * bx - s * by, pose.y_m + s * bx + c * by])
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_core::vehicle::VehicleSpec;

    fn eurobot() -> DiffDriveParams {
        VehicleSpec::shipped_diff_drive("eurobot").expect("a shipped vehicle")
    }

    fn no_slip() -> SlipModel {
        SlipModel {
            variance_per_m: 0.0,
            scale_error: [0.0, 0.0],
        }
    }

    #[test]
    fn equal_voltages_drive_straight_at_the_predicted_speed() {
        let p = eurobot();
        let arena = ArenaLayout::eurobot();
        let start = Pose2 {
            x_m: 0.5,
            y_m: 1.0,
            theta_rad: 0.0,
        };
        let mut r = DiffDrive::new(p.clone(), start, no_slip(), 1);
        for _ in 0..500 {
            r.step([6.0, 6.0], &arena, None, 1e-3);
        }
        let pose = r.pose();
        assert!(pose.theta_rad.abs() < 1e-9 && (pose.y_m - 1.0).abs() < 1e-9);
        let w = r.wheel_speeds()[0];
        // Steady state of the loaded motor (same balance as the dc_motor test).
        let kt = p.motor_torque_constant_nm_per_a;
        let om = (kt * 6.0 / p.motor_resistance_ohm - p.motor_coulomb_friction_nm)
            / (kt * p.motor_back_emf_v_s_per_rad / p.motor_resistance_ohm
                + p.motor_viscous_friction_nm_s_per_rad);
        assert!((w - om / p.gear_ratio).abs() < 0.01 * w, "{w}");
        // Encoders agree with the integrated angle to a tick.
        let t = r.encoder_ticks();
        assert_eq!(t[0], t[1]);
        let dist = f64::from(t[0] as i32) * p.rad_per_tick() * p.wheel_radius_m;
        assert!((dist - (pose.x_m - 0.5)).abs() < 1e-5);
    }

    #[test]
    fn opposite_voltages_turn_in_place() {
        let p = eurobot();
        let arena = ArenaLayout::eurobot();
        let start = Pose2 {
            x_m: 1.0,
            y_m: 0.5,
            theta_rad: 0.0,
        };
        let mut r = DiffDrive::new(p, start, no_slip(), 1);
        for _ in 0..200 {
            r.step([-3.0, 3.0], &arena, None, 1e-3);
        }
        let pose = r.pose();
        assert!(pose.theta_rad > 0.1);
        assert!((pose.x_m - 1.0).abs() < 1e-9 && (pose.y_m - 0.5).abs() < 1e-9);
    }

    #[test]
    fn backing_into_a_wall_aligns_and_stalls() {
        let p = eurobot();
        let arena = ArenaLayout::eurobot();
        // Slightly rotated, backing toward x = 0.
        let start = Pose2 {
            x_m: 0.3,
            y_m: 1.0,
            theta_rad: 0.12,
        };
        let mut r = DiffDrive::new(p.clone(), start, no_slip(), 1);
        for _ in 0..3000 {
            r.step([-4.0, -4.0], &arena, None, 1e-3);
        }
        let pose = r.pose();
        assert!(pose.theta_rad.abs() < 0.01, "not flat: {}", pose.theta_rad);
        assert!(
            (pose.x_m - p.back_offset_m()).abs() < 2e-3,
            "x = {}",
            pose.x_m
        );
        let w = r.wheel_speeds();
        assert!(w[0].abs() < 1e-3 && w[1].abs() < 1e-3, "{w:?}");
        assert_eq!(r.contact_counts().wall, 1);
        assert!(r.touching().wall);
        // Stall current.
        let i = r.currents();
        assert!((i[0] + 4.0 / p.motor_resistance_ohm).abs() < 0.05);
    }

    #[test]
    fn slip_makes_odometry_drift_with_distance() {
        let p = eurobot();
        let arena = ArenaLayout::eurobot();
        let start = Pose2 {
            x_m: 0.3,
            y_m: 0.3,
            theta_rad: 0.0,
        };
        let mut drifts = Vec::new();
        for seed in 0..8 {
            let slip = SlipModel {
                variance_per_m: 2e-5,
                scale_error: [0.0, 0.0],
            };
            let mut r = DiffDrive::new(p.clone(), start, slip, seed);
            for _ in 0..1500 {
                r.step([12.0, 12.0], &arena, None, 1e-3);
            }
            drifts.push(r.pose().theta_rad);
        }
        let rms = (drifts.iter().map(|d| d * d).sum::<f64>() / drifts.len() as f64).sqrt();
        assert!(rms > 1e-3 && rms < 0.1, "heading drift rms {rms}");
    }

    #[test]
    fn the_opponent_blocks_and_is_counted() {
        let p = eurobot();
        let arena = ArenaLayout::eurobot();
        let start = Pose2 {
            x_m: 0.5,
            y_m: 0.5,
            theta_rad: 0.0,
        };
        let mut r = DiffDrive::new(p, start, no_slip(), 1);
        let opp = Disc {
            center_m: [1.0, 0.5],
            radius_m: 0.15,
        };
        for _ in 0..2000 {
            r.step([6.0, 6.0], &arena, Some(opp), 1e-3);
        }
        assert!(r.pose().x_m < 1.0 - 0.15 - 0.13 + 1e-3);
        assert_eq!(r.contact_counts().opponent, 1);
        assert_eq!(r.contact_counts().wall, 0);
    }
}
