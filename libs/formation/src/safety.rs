//! Safety filter: a reciprocal control barrier function QP on the robot's
//! acceleration, using only relative positions and velocities of neighbours
//! (Wang, Ames & Egerstedt, "Safety barrier certificates for collisions-free
//! multirobot systems", IEEE T-RO 33(3), 2017, §III).
//!
//! **Model.** Each robot is a double integrator `ṗ = v, v̇ = u` with
//! `|u_x|, |u_y|, |u_z| ≤ α` (`a_max_mps2`). For a pair `i, j` write
//! `Δp = p_i − p_j`, `Δv = v_i − v_j`, `d = ‖Δp‖`, `n̂ = Δp / d`.
//!
//! **Barrier** (their eq. 7 with `α_i = α_j = α`):
//! `h_ij = √(4α (d − D_s)) + n̂·Δv`, with `D_s = 2R + margin`. `h ≥ 0` says
//! that the approach speed `−n̂·Δv` is no larger than the speed from which both
//! robots, braking at `α` each, stop before the gap closes to `D_s`.
//!
//! **Condition.** With the linear class-K function `κ h` (`κ` =
//! `cbf_kappa_per_s`, 1/s), `ḣ ≥ −κ h` reads (differentiate `h`;
//! `d/dt n̂ = (Δv − n̂(n̂·Δv))/d`):
//!
//! `−n̂·Δu ≤ B_ij := κ h + (‖Δv‖² − (n̂·Δv)²)/d + 2α (n̂·Δv)/√(4α(d − D_s))`.
//!
//! It is split reciprocally: robot `i` enforces `−n̂·u_i ≤ B_ij / 2` and robot
//! `j` the mirror row; the sum is the pair condition. Robot `i` solves
//!
//! `min ‖u − u_des‖²  s.t.  −n̂_ij·u ≤ B_ij/2 ∀ j,  |u_k| ≤ α`
//!
//! with Clarabel (skipped when `u_des` already satisfies every row).
//!
//! **Guarantee and its assumptions.** If every robot runs this filter, tracks
//! its filtered acceleration exactly, sees every robot within sensing range
//! `r_s ≥ D_s + (2 v_max)²/(4α)` (so the barrier is active before a pair can
//! be on a collision course) and starts with `h_ij ≥ 0`, then `{h ≥ 0}` is
//! forward invariant and therefore `d ≥ D_s > 2R` for all time (Nagumo's
//! theorem; their Thm. 2). For one neighbour the QP is always feasible
//! (full braking along `n̂` satisfies the row, since `h ≥ 0` gives
//! `2α (n̂·Δv)/√(…) ≥ −2α`). With many neighbours on opposite sides the hard
//! QP can be infeasible; the filter then solves the *softened* QP (one slack
//! per row, penalty [`SLACK_WEIGHT`]), which violates the rows least, and as
//! a last resort brakes. Discrete time, tracking lag and one-step-old
//! neighbour states are not covered by the theorem: the margin `D_s − 2R`
//! absorbs them, which the simulation tests check (minimum distance ≥ 2R).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};
use nalgebra::Vector3;

/// Weight of the squared slack in the softened QP.
pub const SLACK_WEIGHT: f64 = 1.0e4;

/// A neighbour as the filter sees it: relative position and velocity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relative {
    /// `p_i − p_j`, m.
    pub dp: Vector3<f64>,
    /// `v_i − v_j`, m/s.
    pub dv: Vector3<f64>,
}

/// How the filter produced its output.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FilterStatus {
    /// `u_des` satisfied every row; returned unchanged.
    Passed,
    /// Hard QP solved; `u` is the closest safe acceleration.
    Modified,
    /// Hard QP infeasible; softened QP solution.
    Softened,
    /// Both QPs failed: braking.
    Braking,
}

/// One half-space `aᵀu ≤ b` of the filter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Row {
    pub a: Vector3<f64>,
    pub b: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyFilter {
    /// `D_s`, m.
    pub safe_distance_m: f64,
    /// `α`, m/s² per axis.
    pub a_max: f64,
    /// `κ`, 1/s.
    pub kappa: f64,
}

impl SafetyFilter {
    /// The barrier value `h_ij` (m/s); negative inside `D_s` or on a course
    /// that cannot be braked in time. Not finite for `d = 0`.
    pub fn barrier(&self, r: &Relative) -> f64 {
        let d = r.dp.norm();
        let gap = (d - self.safe_distance_m).max(0.0);
        (4.0 * self.a_max * gap).sqrt() + r.dp.dot(&r.dv) / d
    }

    /// Robot `i`'s row `−n̂·u ≤ B/2` for one neighbour (`None` for a
    /// coincident or non-finite pair, which no direction can resolve).
    pub fn row(&self, r: &Relative) -> Option<Row> {
        let d = r.dp.norm();
        if !(d.is_finite() && d > 1e-9 && r.dv.iter().all(|x| x.is_finite())) {
            return None;
        }
        let n = r.dp / d;
        let nv = n.dot(&r.dv);
        let s = (4.0 * self.a_max * (d - self.safe_distance_m).max(0.0)).sqrt();
        let h = s + nv;
        // 2α (n̂·Δv)/s; inside the safe set nv ≥ −s, so the ratio is ≥ −1.
        // At s = 0 (on or inside D_s) an approaching pair gets the bound −1
        // (full braking), a separating one no constraint from this term.
        let ratio = if s > 1e-9 {
            (nv / s).clamp(-1.0, 1e6)
        } else if nv < 0.0 {
            -1.0
        } else {
            1e6
        };
        let curv = (r.dv.norm_squared() - nv * nv).max(0.0) / d;
        let b = self.kappa * h + curv + 2.0 * self.a_max * ratio;
        Some(Row { a: -n, b: 0.5 * b })
    }

    /// Filter `u_des` against the neighbours. Never panics; non-finite
    /// neighbours are ignored.
    pub fn filter(
        &self,
        u_des: Vector3<f64>,
        neighbours: &[Relative],
    ) -> (Vector3<f64>, FilterStatus) {
        let a = self.a_max;
        let u_des = if u_des.iter().all(|x| x.is_finite()) {
            u_des.map(|x| x.clamp(-a, a))
        } else {
            Vector3::zeros()
        };
        let rows: Vec<Row> = neighbours.iter().filter_map(|r| self.row(r)).collect();
        let ok = |u: &Vector3<f64>| rows.iter().all(|r| r.a.dot(u) <= r.b + 1e-9);
        if ok(&u_des) {
            return (u_des, FilterStatus::Passed);
        }
        if let Some(u) = self.solve(u_des, &rows, false) {
            if ok(&u) {
                return (u, FilterStatus::Modified);
            }
        }
        if let Some(u) = self.solve(u_des, &rows, true) {
            return (u, FilterStatus::Softened);
        }
        (Vector3::zeros(), FilterStatus::Braking)
    }

    /// `min ½‖u‖² − u_desᵀu (+ ½ w Σ σ²)` subject to the rows and the box.
    fn solve(&self, u_des: Vector3<f64>, rows: &[Row], soft: bool) -> Option<Vector3<f64>> {
        let m = rows.len();
        let nv = if soft { 3 + m } else { 3 };
        let (mut pi, mut pj, mut pv) = (vec![0, 1, 2], vec![0, 1, 2], vec![1.0, 1.0, 1.0]);
        if soft {
            for k in 0..m {
                pi.push(3 + k);
                pj.push(3 + k);
                pv.push(SLACK_WEIGHT);
            }
        }
        let pmat = CscMatrix::new_from_triplets(nv, nv, pi, pj, pv);
        let mut q = vec![-u_des.x, -u_des.y, -u_des.z];
        q.resize(nv, 0.0);
        let (mut ai, mut aj, mut av, mut b) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut r = 0;
        for (k, row) in rows.iter().enumerate() {
            for c in 0..3 {
                ai.push(r);
                aj.push(c);
                av.push(row.a[c]);
            }
            if soft {
                ai.push(r);
                aj.push(3 + k);
                av.push(-1.0);
            }
            b.push(row.b);
            r += 1;
        }
        for c in 0..3 {
            for sign in [1.0, -1.0] {
                ai.push(r);
                aj.push(c);
                av.push(sign);
                b.push(self.a_max);
                r += 1;
            }
        }
        if soft {
            for k in 0..m {
                ai.push(r);
                aj.push(3 + k);
                av.push(-1.0);
                b.push(0.0);
                r += 1;
            }
        }
        let amat = CscMatrix::new_from_triplets(r, nv, ai, aj, av);
        let cones = [SupportedConeT::NonnegativeConeT(r)];
        let settings = DefaultSettings::<f64> {
            verbose: false,
            ..Default::default()
        };
        let mut solver = DefaultSolver::new(&pmat, &q, &amat, &b, &cones, settings).ok()?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = &solver.solution.x;
                let u = Vector3::new(x[0], x[1], x[2]).map(|x| x.clamp(-self.a_max, self.a_max));
                u.iter().all(|x| x.is_finite()).then_some(u)
            }
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn filt() -> SafetyFilter {
        SafetyFilter {
            safe_distance_m: 0.36,
            a_max: 3.0,
            kappa: 3.0,
        }
    }

    #[test]
    fn far_or_separating_neighbours_do_not_change_u() {
        let f = filt();
        let u = Vector3::new(1.0, -0.5, 0.0);
        let far = Relative {
            dp: Vector3::new(2.0, 0.0, 0.0),
            dv: Vector3::zeros(),
        };
        assert_eq!(f.filter(u, &[far]), (u, FilterStatus::Passed));
        let sep = Relative {
            dp: Vector3::new(0.5, 0.0, 0.0),
            dv: Vector3::new(1.0, 0.0, 0.0),
        };
        assert_eq!(f.filter(u, &[sep]).1, FilterStatus::Passed);
    }

    #[test]
    fn head_on_approach_is_braked_minimally() {
        let f = filt();
        // i at +0.6 approaching j at 1 m/s (inside the safe set: h > 0),
        // wanting to accelerate on
        let r = Relative {
            dp: Vector3::new(0.6, 0.0, 0.0),
            dv: Vector3::new(-1.0, 0.0, 0.0),
        };
        assert!(f.barrier(&r) > 0.0);
        let u_des = Vector3::new(-3.0, 1.0, 0.0);
        let (u, st) = f.filter(u_des, &[r]);
        assert_eq!(st, FilterStatus::Modified);
        let row = f.row(&r).unwrap();
        // KKT of a single active half-space: u = u_des − λ a, so the
        // component orthogonal to the row normal is untouched
        assert!(row.a.dot(&u) <= row.b + 1e-6);
        assert!((u.y - 1.0).abs() < 1e-5, "{u:?}");
        assert!(u.x > u_des.x);
    }

    #[test]
    fn nan_inputs_never_panic() {
        let f = filt();
        let bad = Relative {
            dp: Vector3::new(f64::NAN, 0.0, 0.0),
            dv: Vector3::zeros(),
        };
        let same = Relative {
            dp: Vector3::zeros(),
            dv: Vector3::zeros(),
        };
        let (u, _) = f.filter(Vector3::new(f64::NAN, 0.0, 0.0), &[bad, same]);
        assert!(u.iter().all(|x| x.is_finite()));
    }

    /// Closed-loop check of the guarantee for a pair: both robots run the
    /// filter on exact double integrators (small `dt`), aiming straight at
    /// each other; the pair never gets closer than `D_s` (up to O(dt)).
    #[test]
    fn two_robots_head_on_keep_the_safe_distance() {
        let f = filt();
        let dt = 1e-3;
        let (mut p, mut v) = (
            [Vector3::new(-2.0, 0.01, 0.0), Vector3::new(2.0, -0.01, 0.0)],
            [Vector3::new(1.5, 0.0, 0.0), Vector3::new(-1.5, 0.0, 0.0)],
        );
        let mut dmin = f64::INFINITY;
        for _ in 0..4000 {
            let mut u = [Vector3::zeros(); 2];
            for i in 0..2 {
                let j = 1 - i;
                let goal = p[j] * 1.0; // drive into the other robot
                let u_des = 4.0 * (1.5 * (goal - p[i]).normalize() - v[i]);
                u[i] = f
                    .filter(
                        u_des,
                        &[Relative {
                            dp: p[i] - p[j],
                            dv: v[i] - v[j],
                        }],
                    )
                    .0;
            }
            for i in 0..2 {
                p[i] += v[i] * dt + 0.5 * u[i] * dt * dt;
                v[i] += u[i] * dt;
            }
            dmin = dmin.min((p[0] - p[1]).norm());
        }
        assert!(dmin >= f.safe_distance_m - 5e-3, "{dmin}");
        assert!(
            dmin < f.safe_distance_m + 0.2,
            "filter too conservative: {dmin}"
        );
    }

    proptest! {
        /// Whatever the desired acceleration and neighbour set, the output is
        /// finite, within the box, and satisfies every row whenever the hard
        /// QP is feasible (status Passed/Modified).
        #[test]
        fn filter_output_is_safe_and_bounded(
            ux in -10.0f64..10.0, uy in -10.0f64..10.0,
            nb in proptest::collection::vec((-2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0, -2.0f64..2.0), 0..6)
        ) {
            let f = filt();
            let rel: Vec<Relative> = nb.iter().map(|&(x, y, vx, vy)| Relative {
                dp: Vector3::new(x, y, 0.0), dv: Vector3::new(vx, vy, 0.0) }).collect();
            let (u, st) = f.filter(Vector3::new(ux, uy, 0.0), &rel);
            prop_assert!(u.iter().all(|x| x.is_finite() && x.abs() <= f.a_max + 1e-9));
            if matches!(st, FilterStatus::Passed | FilterStatus::Modified) {
                for r in &rel {
                    if let Some(row) = f.row(r) {
                        prop_assert!(row.a.dot(&u) <= row.b + 1e-6);
                    }
                }
            }
            // permuting the neighbours gives the same answer
            let mut rev = rel.clone();
            rev.reverse();
            let (u2, _) = f.filter(Vector3::new(ux, uy, 0.0), &rev);
            prop_assert!((u - u2).norm() < 1e-6);
        }
    }
}
