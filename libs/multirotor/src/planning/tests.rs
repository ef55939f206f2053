//! Tests of the planner against an independent solution of the same QP and
//! of the constraint handling.

use super::min_snap::{solve, Constraints, MinSnapProblem};
use super::time_allocation::{within_limits, DynamicLimits};
use super::*;
use nalgebra::{DMatrix, DVector, Vector3};
use proptest::prelude::*;
use swarm_core::G;
use swarm_proto::trajectory::Trajectory;

// ---------------------------------------------------------------------------
// Independent reference: the equality-constrained QP in the plain monomial
// basis of physical local time τ, solved through its KKT system.
// ---------------------------------------------------------------------------

fn fall(k: usize, q: usize) -> f64 {
    if q > k {
        0.0
    } else {
        (0..q).map(|m| (k - m) as f64).product()
    }
}

/// `d^q/dτ^q τ^k` at τ.
fn mono(k: usize, q: usize, tau: f64) -> f64 {
    if k < q {
        0.0
    } else {
        fall(k, q) * tau.powi((k - q) as i32)
    }
}

/// Minimise Σ∫ (d^r p)² over degree-(2r−1) pieces with the given values
/// (None = free) at the nodes, boundary derivatives `bc_start/bc_end`
/// (orders 1..r), continuity 0..=r at interior nodes. Returns
/// (cost, coefficients per segment in τ).
fn kkt_reference(
    r: usize,
    times: &[f64],
    node_values: &[Option<f64>],
    bc_start: &[f64],
    bc_end: &[f64],
) -> (f64, Vec<Vec<f64>>) {
    let nc = 2 * r;
    let n = times.len();
    let nv = nc * n;
    let mut h = DMatrix::<f64>::zeros(nv, nv);
    for (i, &t) in times.iter().enumerate() {
        for j in r..nc {
            for k in r..nc {
                let e = (j + k + 1 - 2 * r) as i32;
                h[(i * nc + j, i * nc + k)] = fall(j, r) * fall(k, r) * t.powi(e) / e as f64;
            }
        }
    }
    let mut rows: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
    let at = |i: usize, q: usize, tau: f64, sign: f64| -> Vec<(usize, f64)> {
        (0..nc)
            .map(|k| (i * nc + k, sign * mono(k, q, tau)))
            .collect()
    };
    if let Some(v) = node_values[0] {
        rows.push((at(0, 0, 0.0, 1.0), v));
    }
    if let Some(v) = node_values[n] {
        rows.push((at(n - 1, 0, times[n - 1], 1.0), v));
    }
    for q in 1..r {
        rows.push((at(0, q, 0.0, 1.0), bc_start[q - 1]));
        rows.push((at(n - 1, q, times[n - 1], 1.0), bc_end[q - 1]));
    }
    for j in 1..n {
        let mut q0 = 0;
        if let Some(v) = node_values[j] {
            rows.push((at(j - 1, 0, times[j - 1], 1.0), v));
            rows.push((at(j, 0, 0.0, 1.0), v));
            q0 = 1;
        }
        for q in q0..=r {
            let mut row = at(j - 1, q, times[j - 1], 1.0);
            row.extend(at(j, q, 0.0, -1.0));
            rows.push((row, 0.0));
        }
    }
    let m = rows.len();
    let mut kkt = DMatrix::<f64>::zeros(nv + m, nv + m);
    let mut rhs = DVector::<f64>::zeros(nv + m);
    kkt.view_mut((0, 0), (nv, nv)).copy_from(&(&h * 2.0));
    for (ri, (row, b)) in rows.iter().enumerate() {
        for &(c, v) in row {
            kkt[(nv + ri, c)] += v;
            kkt[(c, nv + ri)] += v;
        }
        rhs[nv + ri] = *b;
    }
    let sol = kkt.lu().solve(&rhs).expect("KKT system is nonsingular");
    let x = sol.rows(0, nv).into_owned();
    let cost = (x.transpose() * &h * &x)[(0, 0)];
    let coeffs = (0..n)
        .map(|i| x.rows(i * nc, nc).iter().copied().collect())
        .collect();
    (cost, coeffs)
}

fn five_waypoints() -> (Vec<[f64; 3]>, Vec<f64>) {
    (
        vec![
            [0.0, 0.0, 1.0],
            [1.0, 2.0, 1.5],
            [3.0, 2.5, 2.0],
            [4.0, 0.5, 1.2],
            [2.0, -1.0, 1.0],
        ],
        vec![1.2, 1.5, 0.9, 2.0],
    )
}

fn request(points: &[[f64; 3]], times: &[f64]) -> PlanRequest {
    PlanRequest {
        waypoints: points.iter().map(|p| Waypoint::new(*p)).collect(),
        segment_times_s: Some(times.to_vec()),
        ..Default::default()
    }
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs().max(1e-300)
}

fn reference_snap_cost(req: &PlanRequest) -> (f64, [Vec<Vec<f64>>; 3]) {
    let times = req.segment_times_s.clone().unwrap();
    let mut total = 0.0;
    let coeffs = [0, 1, 2].map(|a| {
        let vals: Vec<Option<f64>> = req
            .waypoints
            .iter()
            .map(|w| (!w.free).then_some(w.p_m[a]))
            .collect();
        let b = &req.boundary;
        let s = [
            b.start.velocity_m_s[a],
            b.start.acceleration_m_s2[a],
            b.start.jerk_m_s3[a],
        ];
        let e = [
            b.end.velocity_m_s[a],
            b.end.acceleration_m_s2[a],
            b.end.jerk_m_s3[a],
        ];
        let (c, co) = kkt_reference(4, &times, &vals, &s, &e);
        total += c;
        co
    });
    (total, coeffs)
}

#[test]
fn five_waypoint_cost_matches_independent_kkt() {
    let (pts, times) = five_waypoints();
    let mut req = request(&pts, &times);
    req.waypoints[0].yaw_rad = Some(0.0);
    req.waypoints[2].yaw_rad = Some(1.0);
    req.waypoints[4].yaw_rad = Some(-0.5);
    let (ref_cost, ref_coeffs) = reference_snap_cost(&req);
    assert!(ref_cost > 0.0);
    // yaw reference: cubic with C² (order 2), yaw free at waypoints 1 and 3
    let yaw_vals: Vec<Option<f64>> = req.waypoints.iter().map(|w| w.yaw_rad).collect();
    let (ref_yaw, _) = kkt_reference(2, &times, &yaw_vals, &[0.0], &[0.0]);

    for solver in [SolverChoice::Auto, SolverChoice::Clarabel] {
        req.solver = solver;
        let res = plan(&req).unwrap();
        let expect_method = match solver {
            SolverChoice::Auto => SolveMethod::ClosedForm,
            SolverChoice::Clarabel => SolveMethod::Clarabel,
        };
        assert_eq!(res.stats.method, expect_method);
        assert!(
            rel(res.cost.snap, ref_cost) < 1e-6,
            "{solver:?}: {} vs {ref_cost}",
            res.cost.snap
        );
        assert!(
            rel(res.cost.yaw_acc, ref_yaw) < 1e-6,
            "{solver:?}: {} vs {ref_yaw}",
            res.cost.yaw_acc
        );
        // and the polynomials themselves agree
        for (i, seg) in res.trajectory.segments.iter().enumerate() {
            for k in 0..=20 {
                let tau = seg.duration_s * k as f64 / 20.0;
                let p = seg.eval_local(tau).p;
                for a in 0..3 {
                    let r: f64 = ref_coeffs[a][i]
                        .iter()
                        .enumerate()
                        .map(|(k, c)| c * tau.powi(k as i32))
                        .sum();
                    assert!(
                        (p[a] - r).abs() < 1e-6,
                        "{solver:?} seg {i} axis {a}: {} vs {r}",
                        p[a]
                    );
                }
            }
        }
    }
}

#[test]
fn independent_kkt_with_free_waypoint_and_moving_boundaries() {
    let (pts, times) = five_waypoints();
    let mut req = request(&pts, &times);
    req.waypoints[2].free = true;
    req.boundary.start.velocity_m_s = [0.5, -0.2, 0.1];
    req.boundary.end.acceleration_m_s2 = [0.0, 0.3, -0.4];
    req.boundary.start.jerk_m_s3 = [0.2, 0.0, 0.0];
    let (ref_cost, _) = reference_snap_cost(&req);
    let closed = plan(&req).unwrap();
    req.solver = SolverChoice::Clarabel;
    let clar = plan(&req).unwrap();
    assert!(
        rel(closed.cost.snap, ref_cost) < 1e-6,
        "{} vs {ref_cost}",
        closed.cost.snap
    );
    assert!(
        rel(clar.cost.snap, ref_cost) < 1e-6,
        "{} vs {ref_cost}",
        clar.cost.snap
    );
    // the free waypoint is not passed (it is only a continuity point)
    let t2: f64 = times[..2].iter().sum();
    let p = closed.trajectory.eval(t2).p;
    assert!((p - Vector3::from(pts[2])).norm() > 1e-3);
}

/// Largest relative mismatch of derivatives 0..=4 on both sides of each junction.
fn check_solution(req: &PlanRequest, traj: &Trajectory) {
    let segs = &traj.segments;
    let scale = |x: f64| 1e-6 * (1.0 + x.abs());
    for i in 0..segs.len() - 1 {
        let l = segs[i].eval_local(segs[i].duration_s);
        let r = segs[i + 1].eval_local(0.0);
        for (name, a, b) in [
            ("p", l.p, r.p),
            ("v", l.v, r.v),
            ("a", l.a, r.a),
            ("j", l.j, r.j),
            ("s", l.s, r.s),
        ] {
            for k in 0..3 {
                assert!(
                    (a[k] - b[k]).abs() < scale(a[k]),
                    "junction {i} {name}[{k}]: {} vs {}",
                    a[k],
                    b[k]
                );
            }
        }
        for (name, a, b) in [
            ("yaw", l.yaw, r.yaw),
            ("yaw_rate", l.yaw_rate, r.yaw_rate),
            ("yaw_acc", l.yaw_acc, r.yaw_acc),
        ] {
            assert!((a - b).abs() < scale(a), "junction {i} {name}: {a} vs {b}");
        }
    }
    // waypoints
    let mut t = traj.t0_s;
    for (j, w) in req.waypoints.iter().enumerate() {
        let f = if j == 0 {
            segs[0].eval_local(0.0)
        } else {
            segs[j - 1].eval_local(segs[j - 1].duration_s)
        };
        if !w.free {
            let e = (f.p - Vector3::from(w.p_m)).norm();
            assert!(e < 1e-9, "waypoint {j} missed by {e}");
        }
        if j < segs.len() {
            t += segs[j].duration_s;
        }
    }
    assert!((t - traj.t_end()).abs() < 1e-9);
    // boundary conditions
    let s = segs[0].eval_local(0.0);
    let last = segs.last().unwrap();
    let e = last.eval_local(last.duration_s);
    let b = &req.boundary;
    for (f, bc) in [(s, &b.start), (e, &b.end)] {
        assert!(
            (f.v - Vector3::from(bc.velocity_m_s)).norm() < 1e-9,
            "{:?}",
            f.v
        );
        assert!(
            (f.a - Vector3::from(bc.acceleration_m_s2)).norm() < 1e-9,
            "{:?}",
            f.a
        );
        assert!(
            (f.j - Vector3::from(bc.jerk_m_s3)).norm() < 1e-8,
            "{:?}",
            f.j
        );
        assert!((f.yaw_rate - bc.yaw_rate_rad_s).abs() < 1e-9);
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn continuity_waypoints_and_boundaries(
        pts in prop::collection::vec(prop::array::uniform3(-5.0f64..5.0), 2..7),
        times in prop::collection::vec(0.3f64..3.0, 6),
        free in prop::collection::vec(any::<bool>(), 7),
        yaws in prop::collection::vec(prop::option::of(-3.0f64..3.0), 7),
        v0 in prop::array::uniform3(-1.0f64..1.0),
        clarabel in any::<bool>(),
    ) {
        let n = pts.len();
        let mut req = request(&pts, &times[..n - 1]);
        for (j, w) in req.waypoints.iter_mut().enumerate() {
            w.free = free[j] && j > 0 && j + 1 < n;
            w.yaw_rad = yaws[j];
        }
        req.boundary.start.velocity_m_s = v0;
        req.boundary.end.yaw_rate_rad_s = 0.3;
        if clarabel {
            req.solver = SolverChoice::Clarabel;
        }
        let res = plan(&req).unwrap();
        res.trajectory.validate().unwrap();
        check_solution(&req, &res.trajectory);
        // both solvers agree on the cost
        let (ref_cost, _) = reference_snap_cost(&req);
        prop_assert!(rel(res.cost.snap, ref_cost) < 1e-6, "{} vs {}", res.cost.snap, ref_cost);
    }
}

// ---------------------------------------------------------------------------
// Inequality constraints
// ---------------------------------------------------------------------------

/// Max over a dense grid of each segment of `f(flat outputs)`, and the
/// sampling margin `h²/8 · max g` with `h = T_i / K`.
fn dense_max_with_margin(
    traj: &Trajectory,
    k: usize,
    f: impl Fn(&swarm_proto::trajectory::FlatOutputs) -> f64,
    g: impl Fn(&swarm_proto::trajectory::FlatOutputs) -> f64,
) -> Vec<(f64, f64)> {
    traj.segments
        .iter()
        .map(|seg| {
            let (mut fm, mut gm) = (0.0f64, 0.0f64);
            for j in 0..=400 {
                let o = seg.eval_local(seg.duration_s * j as f64 / 400.0);
                fm = fm.max(f(&o));
                gm = gm.max(g(&o));
            }
            let h = seg.duration_s / k as f64;
            (fm, h * h / 8.0 * gm)
        })
        .collect()
}

fn sample_max(
    traj: &Trajectory,
    k: usize,
    f: impl Fn(&swarm_proto::trajectory::FlatOutputs) -> f64,
) -> f64 {
    let mut m = 0.0f64;
    for seg in &traj.segments {
        for j in 0..=k {
            m = m.max(f(&seg.eval_local(seg.duration_s * j as f64 / k as f64)));
        }
    }
    m
}

#[test]
fn velocity_bound_holds_at_samples_and_within_the_sampling_margin() {
    let (pts, times) = five_waypoints();
    let mut req = request(&pts, &times);
    let free = plan(&req).unwrap();
    let speed = |o: &swarm_proto::trajectory::FlatOutputs| o.v.norm();
    let v_free = sample_max(&free.trajectory, 200, speed);
    let v_max = 0.8 * v_free;
    // make the bound bind, but keep it feasible: stretch the times a little
    req.segment_times_s = Some(times.iter().map(|t| t * 1.1).collect());
    req.v_max_m_s = Some(v_max);
    let res = plan(&req).unwrap();
    assert_eq!(res.stats.method, SolveMethod::Clarabel);
    check_solution(&req, &res.trajectory);
    let k = req.samples_per_segment;
    assert!(sample_max(&res.trajectory, k, speed) <= v_max * (1.0 + 1e-6));
    let jerk = |o: &swarm_proto::trajectory::FlatOutputs| o.j.norm();
    for (i, (m, margin)) in dense_max_with_margin(&res.trajectory, k, speed, jerk)
        .into_iter()
        .enumerate()
    {
        assert!(
            m <= v_max * (1.0 + 1e-6) + margin,
            "segment {i}: {m} > {v_max} + {margin}"
        );
    }
    // the bound is active: the constrained solution costs more than the free one at these times
    let mut unconstrained = req.clone();
    unconstrained.v_max_m_s = None;
    let uc = plan(&unconstrained).unwrap();
    assert!(sample_max(&uc.trajectory, k, speed) > v_max * 1.01);
    assert!(res.cost.snap > uc.cost.snap * (1.0 + 1e-6));
}

#[test]
fn per_axis_velocity_and_acceleration_boxes() {
    let (pts, times) = five_waypoints();
    let mut req = request(&pts, &times);
    req.segment_times_s = Some(times.iter().map(|t| t * 1.2).collect());
    let k = req.samples_per_segment;
    let vinf = |o: &swarm_proto::trajectory::FlatOutputs| o.v.amax();
    let ainf = |o: &swarm_proto::trajectory::FlatOutputs| o.a.amax();
    let uc = plan(&req).unwrap();
    let (pv, pa) = (
        sample_max(&uc.trajectory, k, vinf),
        sample_max(&uc.trajectory, k, ainf),
    );
    let (v_max, a_max) = (0.9 * pv, 0.9 * pa);
    req.v_max_m_s = Some(v_max);
    req.a_max_m_s2 = Some(a_max);
    req.limit_norm = LimitNorm::PerAxis;
    let res = plan(&req).unwrap();
    check_solution(&req, &res.trajectory);
    assert!(sample_max(&res.trajectory, k, vinf) <= v_max * (1.0 + 1e-6));
    assert!(sample_max(&res.trajectory, k, ainf) <= a_max * (1.0 + 1e-6));
    assert!(res.cost.snap > uc.cost.snap);
}

fn crazyflie_thrust() -> ThrustLimit {
    let spec = swarm_core::vehicle::VehicleSpec::resolve(
        "crazyflie",
        &swarm_core::vehicle::default_vehicle_dir(),
    )
    .expect("shipped vehicle file");
    let swarm_core::vehicle::VehicleSpec::Multirotor(cf) = spec else {
        panic!("crazyflie is a multirotor");
    };
    ThrustLimit::from_vehicle(&cf)
}

#[test]
fn thrust_bound_respected_at_samples() {
    let th = crazyflie_thrust();
    assert!((th.max_thrust_n - 0.575).abs() < 1e-12);
    let pts = vec![
        [0.0, 0.0, 1.0],
        [1.0, 0.0, 1.0],
        [1.0, 1.0, 0.5],
        [0.0, 1.0, 1.0],
    ];
    let mut req = request(&pts, &[1.0, 1.0, 1.0]);
    let k = req.samples_per_segment;
    // times at which the unconstrained solution just meets the thrust
    // bound (uniform scaling), then 8 % faster: the bound must bind
    let limits = DynamicLimits {
        thrust: Some(th),
        ..Default::default()
    };
    let alpha =
        super::time_allocation::required_time_scale(&plan(&req).unwrap().trajectory, &limits, k);
    let times = vec![0.92 * alpha; 3];
    req.segment_times_s = Some(times);
    let thrust = |o: &swarm_proto::trajectory::FlatOutputs| {
        th.mass_kg * (o.a + Vector3::new(0.0, 0.0, G)).norm()
    };
    let uc = plan(&req).unwrap();
    let peak_free = sample_max(&uc.trajectory, k, thrust);
    assert!(peak_free > th.max_thrust_n * 1.05, "{peak_free}");
    req.thrust = Some(th);
    let res = plan(&req).unwrap();
    check_solution(&req, &res.trajectory);
    assert!(sample_max(&res.trajectory, k, thrust) <= th.max_thrust_n * (1.0 + 1e-6));
    let snap = |o: &swarm_proto::trajectory::FlatOutputs| o.s.norm();
    for (m, margin) in dense_max_with_margin(&res.trajectory, k, thrust, snap) {
        assert!(m <= th.max_thrust_n * (1.0 + 1e-6) + th.mass_kg * margin);
    }
    // the sampled plot helper reports the same thrust
    let samples = sample_trajectory(&res.trajectory, th.mass_kg, 0.01).unwrap();
    let last = samples.last().unwrap();
    assert!((last.t_s - res.trajectory.t_end()).abs() < 1e-12);
    assert!(
        (last.thrust_n - th.mass_kg * G).abs() < 1e-9,
        "rest at the end: {}",
        last.thrust_n
    );
    let peak_plot = samples.iter().map(|s| s.thrust_n).fold(0.0, f64::max);
    assert!(peak_plot > 0.9 * th.max_thrust_n);
}

fn distance_to_line(p: Vector3<f64>, a: Vector3<f64>, b: Vector3<f64>) -> f64 {
    let d = (b - a).normalize();
    let r = p - a;
    (r - d * r.dot(&d)).norm()
}

#[test]
fn corridor_is_respected() {
    let pts = vec![
        [0.0, 0.0, 1.0],
        [2.0, 0.0, 1.0],
        [2.0, 2.0, 1.0],
        [0.0, 2.0, 2.0],
    ];
    let times = vec![2.0, 2.0, 2.0];
    let mut req = request(&pts, &times);
    let w = 0.05;
    let dist = |traj: &Trajectory, i: usize, s: f64| {
        let seg = &traj.segments[i];
        let p = seg.eval_local(seg.duration_s * s).p;
        distance_to_line(p, Vector3::from(pts[i]), Vector3::from(pts[i + 1]))
    };
    let uc = plan(&req).unwrap();
    let worst_free = (0..3)
        .flat_map(|i| (0..=100).map(move |j| (i, j as f64 / 100.0)))
        .map(|(i, s)| dist(&uc.trajectory, i, s))
        .fold(0.0, f64::max);
    assert!(
        worst_free > 2.0 * w,
        "needs a trajectory that cuts corners: {worst_free}"
    );
    req.corridor_half_width_m = Some(w);
    let res = plan(&req).unwrap();
    check_solution(&req, &res.trajectory);
    let k = req.samples_per_segment;
    for i in 0..3 {
        for j in 0..=k {
            let d = dist(&res.trajectory, i, j as f64 / k as f64);
            assert!(d <= w * (1.0 + 1e-6), "sample {i}/{j}: {d}");
        }
        let seg = &res.trajectory.segments[i];
        let amax = (0..=400)
            .map(|j| seg.eval_local(seg.duration_s * j as f64 / 400.0).a.norm())
            .fold(0.0, f64::max);
        let h = seg.duration_s / k as f64;
        for j in 0..=400 {
            let d = dist(&res.trajectory, i, j as f64 / 400.0);
            assert!(
                d <= w * (1.0 + 1e-6) + h * h / 8.0 * amax,
                "segment {i} s={j}/400: {d}"
            );
        }
    }
}

#[test]
fn workspace_box_is_respected_and_checked() {
    let (pts, times) = five_waypoints();
    let mut req = request(&pts, &times);
    let uc = plan(&req).unwrap();
    let zmax_free = sample_max(&uc.trajectory, 50, |o| o.p.z);
    assert!(zmax_free > 2.0);
    req.workspace_box = Some(BoxBounds {
        min_m: [-2.0, -2.0, 0.5],
        max_m: [5.0, 3.0, 2.0],
    });
    let res = plan(&req).unwrap();
    let k = req.samples_per_segment;
    assert!(sample_max(&res.trajectory, k, |o| o.p.z) <= 2.0 + 1e-6);
    req.waypoints[1].p_m[2] = 2.5;
    match plan(&req) {
        Err(PlanError::WaypointOutsideBox { index: 1, .. }) => {}
        other => panic!("expected WaypointOutsideBox, got {other:?}"),
    }
}

#[test]
fn infeasible_requests_name_their_constraint() {
    // 10 m in 2 s with v_max = 2 m/s: impossible
    let mut req = request(&[[0.0, 0.0, 1.0], [10.0, 0.0, 1.0]], &[2.0]);
    req.v_max_m_s = Some(2.0);
    let err = plan(&req).unwrap_err();
    assert_eq!(
        err,
        PlanError::Infeasible {
            families: vec![ConstraintFamily::Velocity],
            jointly: false
        }
    );
    assert!(
        err.to_string().contains("velocity bound (v_max_m_s)"),
        "{err}"
    );
    // a generous velocity bound, but the thrust bound is impossible
    req.v_max_m_s = Some(100.0);
    req.segment_times_s = Some(vec![1.0]);
    req.thrust = Some(crazyflie_thrust());
    let err = plan(&req).unwrap_err();
    assert_eq!(
        err,
        PlanError::Infeasible {
            families: vec![ConstraintFamily::Thrust],
            jointly: false
        },
        "{err}"
    );
    // thrust bound below hover weight
    req.thrust = Some(ThrustLimit {
        mass_kg: 0.5,
        max_thrust_n: 4.0,
    });
    let err = plan(&req).unwrap_err();
    assert!(matches!(err, PlanError::ThrustBelowHover { .. }), "{err}");
    assert!(err.to_string().contains("hover"));
    // boundary velocity above the bound
    let mut req = request(&[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], &[2.0]);
    req.v_max_m_s = Some(1.0);
    req.boundary.start.velocity_m_s = [2.0, 0.0, 0.0];
    let err = plan(&req).unwrap_err();
    assert!(
        matches!(
            err,
            PlanError::BoundaryViolatesLimit {
                family: ConstraintFamily::Velocity,
                end: "start",
                ..
            }
        ),
        "{err}"
    );
    // malformed requests
    let mut req = request(&[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]], &[2.0, 1.0]);
    assert!(
        matches!(plan(&req), Err(PlanError::InvalidRequest(m)) if m.contains("segment_times_s"))
    );
    req.segment_times_s = None;
    assert!(matches!(plan(&req), Err(PlanError::InvalidRequest(m)) if m.contains("v_max_m_s")));
    req.segment_times_s = Some(vec![1.0]);
    req.waypoints[1].free = true;
    assert!(matches!(plan(&req), Err(PlanError::InvalidRequest(m)) if m.contains("free")));
}

#[test]
fn jointly_infeasible_constraints_are_listed() {
    // 4 m in 2 s along a line, with free intermediate waypoints so that the
    // speed profile is flexible. v_max = 2.3 m/s alone and a_max = 6 m/s²
    // alone are feasible, but a trapezoid with both covers at most
    // v (T − v/a) = 3.72 m < 4 m: jointly infeasible.
    let pts: Vec<[f64; 3]> = (0..=6).map(|j| [4.0 * j as f64 / 6.0, 0.0, 1.0]).collect();
    let mut req = request(&pts, &[2.0 / 6.0; 6]);
    for j in 1..6 {
        req.waypoints[j].free = true;
    }
    let mut alone = req.clone();
    alone.v_max_m_s = Some(2.3);
    plan(&alone).expect("velocity bound alone is feasible");
    let mut alone = req.clone();
    alone.a_max_m_s2 = Some(6.0);
    plan(&alone).expect("acceleration bound alone is feasible");
    req.v_max_m_s = Some(2.3);
    req.a_max_m_s2 = Some(6.0);
    let err = plan(&req).unwrap_err();
    match &err {
        PlanError::Infeasible {
            families,
            jointly: true,
        } => {
            assert_eq!(
                families,
                &vec![ConstraintFamily::Velocity, ConstraintFamily::Acceleration]
            );
        }
        other => panic!("expected a joint infeasibility, got {other:?}"),
    }
    assert!(err.to_string().contains("together"), "{err}");
}

// ---------------------------------------------------------------------------
// Time allocation
// ---------------------------------------------------------------------------

#[test]
fn time_allocation_meets_the_limits_exactly_at_samples() {
    let (pts, _) = five_waypoints();
    let mut req = request(&pts, &[1.0; 4]);
    req.segment_times_s = None;
    req.v_max_m_s = Some(1.5);
    req.a_max_m_s2 = Some(2.0);
    req.thrust = Some(crazyflie_thrust());
    req.limit_mode = LimitMode::TimeScaling;
    let res = plan(&req).unwrap();
    assert_eq!(res.stats.method, SolveMethod::ClosedForm);
    let k = req.samples_per_segment;
    let limits = DynamicLimits {
        v_max_m_s: req.v_max_m_s,
        a_max_m_s2: req.a_max_m_s2,
        norm: LimitNorm::Euclidean,
        thrust: req.thrust,
    };
    assert!(within_limits(&res.trajectory, &limits, k, 1e-6));
    // and one of them is tight (no needless slack)
    let v = sample_max(&res.trajectory, k, |o| o.v.norm()) / 1.5;
    let a = sample_max(&res.trajectory, k, |o| o.a.norm()) / 2.0;
    let th = req.thrust.unwrap();
    let t = sample_max(&res.trajectory, k, |o| {
        th.mass_kg * (o.a + Vector3::new(0.0, 0.0, G)).norm()
    }) / th.max_thrust_n;
    let tight = v.max(a).max(t);
    assert!(tight > 0.999 && tight <= 1.0 + 1e-6, "{v} {a} {t}");
}

fn objective(req: &PlanRequest, times: &[f64]) -> f64 {
    let mut r = req.clone();
    r.segment_times_s = Some(times.to_vec());
    r.refine_times = false;
    r.limit_mode = LimitMode::Constraints;
    r.v_max_m_s = None;
    r.a_max_m_s2 = None;
    r.thrust = None;
    plan(&r).unwrap().cost.total + req.refine.k_t * times.iter().sum::<f64>()
}

#[test]
fn refinement_lowers_the_objective_and_respects_limits_time_scaling() {
    let (pts, _) = five_waypoints();
    let mut req = request(&pts, &[1.0; 4]);
    // deliberately poor, uneven initial times
    req.segment_times_s = Some(vec![3.0, 0.8, 2.5, 1.0]);
    req.v_max_m_s = Some(2.0);
    req.a_max_m_s2 = Some(3.0);
    req.limit_mode = LimitMode::TimeScaling;
    req.refine_times = true;
    req.refine.k_t = 5.0;
    req.refine.t_min_s = 0.3;
    let res = plan(&req).unwrap();
    let rep = res.refinement.clone().unwrap();
    assert!(rep.iterations >= 1);
    assert!(
        rep.final_objective < rep.initial_objective * 0.99,
        "{rep:?}"
    );
    // independent evaluation of J + k_T ΣT at the initial (scaled) and final times
    let f_init = objective(&req, &rep.initial_times_s);
    let f_final = objective(&req, &res.segment_times_s);
    assert!(rel(f_init, rep.initial_objective) < 1e-9);
    assert!(rel(f_final, rep.final_objective) < 1e-9);
    assert!(res.segment_times_s.iter().all(|t| *t >= 0.3));
    let limits = DynamicLimits {
        v_max_m_s: req.v_max_m_s,
        a_max_m_s2: req.a_max_m_s2,
        norm: LimitNorm::Euclidean,
        thrust: None,
    };
    assert!(within_limits(
        &res.trajectory,
        &limits,
        req.samples_per_segment,
        1e-6
    ));
    check_solution(&req, &res.trajectory);
}

#[test]
fn refinement_with_clarabel_constraints_respects_them() {
    let pts = vec![[0.0, 0.0, 1.0], [1.5, 0.5, 1.2], [2.0, 2.0, 1.0]];
    let mut req = request(&pts, &[1.0; 2]);
    req.segment_times_s = None;
    req.v_max_m_s = Some(1.0);
    req.a_max_m_s2 = Some(2.0);
    req.thrust = Some(crazyflie_thrust());
    req.refine_times = true;
    req.refine.k_t = 50.0;
    req.refine.max_iterations = 15;
    let res = plan(&req).unwrap();
    assert_eq!(res.stats.method, SolveMethod::Clarabel);
    let rep = res.refinement.clone().unwrap();
    assert!(rep.final_objective < rep.initial_objective, "{rep:?}");
    let k = req.samples_per_segment;
    assert!(sample_max(&res.trajectory, k, |o| o.v.norm()) <= 1.0 * (1.0 + 1e-6));
    assert!(sample_max(&res.trajectory, k, |o| o.a.norm()) <= 2.0 * (1.0 + 1e-6));
    check_solution(&req, &res.trajectory);
}

// ---------------------------------------------------------------------------
// API
// ---------------------------------------------------------------------------

#[test]
fn toml_and_json_requests_parse() {
    let text = r#"
v_max_m_s = 2.0
a_max_m_s2 = 3.0
refine_times = true
thrust = { mass_kg = 0.03, max_thrust_n = 0.575 }
[[waypoints]]
p_m = [0.0, 0.0, 1.0]
yaw_rad = 0.0
[[waypoints]]
p_m = [1.0, 1.0, 1.5]
free = true
[[waypoints]]
p_m = [2.0, 0.0, 1.0]
yaw_rad = 6.0
"#;
    let req = PlanRequest::from_toml_str(text).unwrap();
    assert_eq!(req.waypoints.len(), 3);
    assert!(req.waypoints[1].free);
    let res = plan(&req).unwrap();
    // yaw 6 rad is unwrapped to 6 − 2π ≈ −0.28
    let end = res.trajectory.eval(res.trajectory.t_end());
    assert!(
        (end.yaw - (6.0 - std::f64::consts::TAU)).abs() < 1e-9,
        "{}",
        end.yaw
    );
    let json = serde_json::to_string(&req).unwrap();
    assert_eq!(PlanRequest::from_json_str(&json).unwrap(), req);
    let bad = PlanRequest::from_toml_str("v_max = 2.0").unwrap_err();
    assert!(bad.to_string().contains("v_max"), "{bad}");
}

#[test]
fn solver_core_is_usable_directly() {
    let (pts, times) = five_waypoints();
    let p = MinSnapProblem {
        points_m: pts.clone(),
        fixed: vec![true; 5],
        yaw_rad: vec![Some(0.0), None, None, None, None],
        boundary: BoundaryConditions::default(),
        constraints: Constraints::default(),
        samples_per_segment: 8,
        yaw_weight: 1.0,
        solver: SolverChoice::Auto,
    };
    let sol = solve(&p, &times, 3.0).unwrap();
    assert_eq!(sol.trajectory.t0_s, 3.0);
    assert_eq!(sol.trajectory.segments[0].x.len(), 8);
    assert_eq!(sol.trajectory.segments[0].yaw.len(), 4);
    // yaw fixed only at the start, at rest: stays constant
    assert!(sol.cost.yaw_acc.abs() < 1e-20);
    assert!(solve(&p, &times[..2], 0.0).is_err());
}

/// The benchmark's constrained problem (10 segments, velocity and thrust
/// both active, node-derivative Clarabel QP): both bounds hold at every
/// sample point, continuity and waypoints hold, and it costs more than
/// the unconstrained optimum at the same times.
#[test]
fn ten_segment_velocity_and_thrust_bounds_hold_at_every_sample() {
    let pts: Vec<[f64; 3]> = (0..=10)
        .map(|j| {
            let a = j as f64 * 0.6;
            [2.0 * a.cos(), 2.0 * a.sin(), 1.0 + 0.1 * j as f64]
        })
        .collect();
    let mut req = request(&pts, &[1.0; 10]);
    let free = plan(&req).unwrap();
    let k = req.samples_per_segment;
    let speed = |o: &swarm_proto::trajectory::FlatOutputs| o.v.norm();
    let v_max = 0.9 * sample_max(&free.trajectory, 200, speed);
    let th = crazyflie_thrust();
    req.v_max_m_s = Some(v_max);
    req.thrust = Some(th);
    let res = plan(&req).unwrap();
    assert_eq!(res.stats.method, SolveMethod::Clarabel);
    assert_eq!(res.stats.variables, 81);
    assert_eq!(res.stats.equality_rows, 27);
    check_solution(&req, &res.trajectory);
    let thrust = |o: &swarm_proto::trajectory::FlatOutputs| {
        th.mass_kg * (o.a + Vector3::new(0.0, 0.0, G)).norm()
    };
    assert!(sample_max(&res.trajectory, k, speed) <= v_max * (1.0 + 1e-6));
    assert!(sample_max(&res.trajectory, k, thrust) <= th.max_thrust_n * (1.0 + 1e-6));
    // the velocity bound is active: some sample sits on it
    assert!(sample_max(&res.trajectory, k, speed) > v_max * (1.0 - 1e-4));
    assert!(res.cost.snap > free.cost.snap * (1.0 + 1e-6));
}
