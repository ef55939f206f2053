//! End-to-end tests of the formation behaviour with real agent
//! processes: convergence to a circle from random starts, the shape
//! sequence, re-spacing after killed agents and absorption of started ones,
//! and a moving formation. Numbers come from the plant's `telemetry.csv`
//! (true positions, every 20 ms) and the run summary.
//!
//! The runs are serialised (one at a time) so that 12 agents have the two
//! cores to themselves and the lockstep runs near real time.

use nalgebra::Vector3;
use std::sync::Mutex;
use swarm_formation::mission::cruise_path;
use swarm_tests::formation::{
    centroid, commanded as commanded_formations, convergence_time, min_pair_distance, snapshots,
    Formation, Shape,
};
use swarm_tests::*;

static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

/// `2R` of the formation's default configuration, m.
const TWO_R_M: f64 = 0.30;
/// A fit must hold this long to count as converged, s.
const HOLD_S: f64 = 1.0;

fn center() -> Vector3<f64> {
    Vector3::new(0.0, 0.0, 1.0)
}

fn fixed(_t: f64) -> Vector3<f64> {
    center()
}

fn check_safety(run: &Run) {
    let s = &run.summary;
    assert_eq!(s["collisions"], 0, "{s}");
    let min_sep = s["min_separation_m"].as_f64().unwrap_or(0.0);
    assert!(
        min_sep >= TWO_R_M,
        "summary min separation {min_sep} m < 2R: {s}"
    );
    let tel = run.telemetry().expect("telemetry");
    let d = min_pair_distance(&tel);
    assert!(d >= TWO_R_M, "telemetry min pair distance {d} m < 2R");
    eprintln!("min separation: summary {min_sep:.3} m, telemetry {d:.3} m");
}

#[test]
fn twelve_agents_random_to_circle_then_hexagon_ellipse_line_square() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = swarm_up(
        &shipped("formation-shapes"),
        "fshapes",
        &["--no-coordinator"],
    )
    .expect("formation-shapes run");
    check_shapes(&run);

    // The same run secured (CONTRACT "Secured deployment"): every link mutual
    // TLS, the router's access control on. Lockstep makes the two runs the
    // same flight; the spread between two unsecured runs of this scenario is
    // below 1e-6 m in every figure (measured), so 1 mm / 1 % is wide.
    let keys = tempdir("fshapes-keys").unwrap();
    let init = std::process::Command::new(bin("swarm"))
        .args(["keys", "init"])
        .arg(&keys)
        .args(["--agents", "12"])
        .output()
        .expect("swarm keys init");
    assert!(init.status.success(), "swarm keys init: {init:?}");
    let port = free_port();
    let net = Net {
        ns: format!("tfshapessecure{port}"),
        endpoint: format!("tls/127.0.0.1:{port}"),
    };
    let scenario = shipped("formation-shapes").display().to_string();
    let args: Vec<String> = [
        "up",
        "--scenario",
        &scenario,
        "--no-coordinator",
        "--secure",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([keys.display().to_string()])
    .collect();
    let secured =
        swarm_run_on(&args, "fshapes-secure", &net).expect("secured formation-shapes run");
    check_shapes(&secured);
    let (a, b) = (&run.summary, &secured.summary);
    for k in ["collisions", "missed_ticks", "agents", "sim_time_s"] {
        assert_eq!(a[k], b[k], "{k}: unsecured {a}, secured {b}");
    }
    let num = |v: &serde_json::Value, k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let (sa, sb) = (num(a, "min_separation_m"), num(b, "min_separation_m"));
    assert!(
        (sa - sb).abs() <= 1e-3,
        "min separation: unsecured {sa} m, secured {sb} m"
    );
    let (ea, eb) = (num(a, "est_rmse_m"), num(b, "est_rmse_m"));
    assert!(
        (ea - eb).abs() <= 0.01 * ea,
        "est RMSE: unsecured {ea} m, secured {eb} m"
    );
    eprintln!(
        "secured: real-time factor {:.2} (unsecured {:.2}), the same flight",
        num(b, "realtime_factor"),
        num(a, "realtime_factor")
    );
}

/// The shape sequence of `formation-shapes`: safe, and every shape
/// converged within its limit.
fn check_shapes(run: &Run) {
    check_safety(run);
    let tel = run.telemetry().expect("telemetry");
    let c = center();
    let steps = [
        (3.0, 18.0, 15.0, Formation::new(Shape::Circle, c, 2.0, 0.0)),
        (
            18.0,
            28.0,
            10.0,
            Formation::new(Shape::Hexagon, c, 2.0, 0.0),
        ),
        (
            28.0,
            38.0,
            10.0,
            Formation::new(Shape::Ellipse { aspect: 0.6 }, c, 2.5, 0.0),
        ),
        (38.0, 48.0, 10.0, Formation::new(Shape::Line, c, 3.0, 0.0)),
        (48.0, 58.0, 10.0, Formation::new(Shape::Square, c, 1.8, 0.0)),
    ];
    // the shapes judged are the ones the scenario file commands
    let sc = commanded::load(&shipped("formation-shapes")).unwrap();
    let cmd = commanded_formations(&sc);
    assert_eq!(cmd.len(), steps.len(), "{cmd:?}");
    for (c, (t0, _, _, f)) in cmd.iter().zip(&steps) {
        assert_eq!((c.at_s, c.formation), (*t0, *f), "the file commands {c:?}");
    }
    for (t0, t1, limit, f) in steps {
        let got = convergence_time(&tel, &f, fixed, 12, (t0, t1), HOLD_S);
        let Some((t, fit)) = got else {
            panic!("{:?} not converged within [{t0}, {t1}) s", f.shape);
        };
        eprintln!(
            "{:?}: converged {:.2} s after the command (slot error {:.3} m, spacing {:.1} %)",
            f.shape,
            t - t0,
            fit.max_slot_error_m,
            fit.max_spacing_dev * 100.0
        );
        assert!(
            t - t0 <= limit,
            "{:?} took {} s > {limit} s",
            f.shape,
            t - t0
        );
    }
}

#[test]
fn kill_three_of_a_converged_circle_then_start_two() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = swarm_up(&shipped("formation-churn"), "fchurn", &["--no-coordinator"])
        .expect("formation-churn run");
    check_safety(&run);
    let tel = run.telemetry().expect("telemetry");
    let circle = Formation::new(Shape::Circle, center(), 2.0, 0.0);
    let sc = commanded::load(&shipped("formation-churn")).unwrap();
    let cmd = commanded_formations(&sc);
    assert_eq!(cmd.len(), 1, "{cmd:?}");
    assert_eq!((cmd[0].at_s, cmd[0].formation), (3.0, circle), "{cmd:?}");
    let (t12, _) = convergence_time(&tel, &circle, fixed, 12, (3.0, 16.0), HOLD_S)
        .expect("12 converged before the kill");
    eprintln!("12 robots converged {:.2} s after the command", t12 - 3.0);
    // the killed agents are gone from the plant
    let after: Vec<u32> = snapshots(&tel)
        .values()
        .find(|rows| rows[0].t > 17.0)
        .map(|rows| rows.iter().map(|r| r.id).collect())
        .unwrap_or_default();
    assert_eq!(after.len(), 9, "robots after the kill: {after:?}");
    assert!(!after.iter().any(|id| [3, 7, 11].contains(id)), "{after:?}");
    let (t9, f9) = convergence_time(&tel, &circle, fixed, 9, (16.0, 26.0), HOLD_S)
        .expect("9 re-spaced after the kill");
    eprintln!(
        "9 re-spaced {:.2} s after the kill (slot error {:.3} m, spacing {:.1} %)",
        t9 - 16.0,
        f9.max_slot_error_m,
        f9.max_spacing_dev * 100.0
    );
    assert!(t9 - 16.0 <= 8.0, "re-spacing took {} s", t9 - 16.0);
    let (t11, f11) = convergence_time(&tel, &circle, fixed, 11, (26.0, 35.0), HOLD_S)
        .expect("11 absorbed after the start");
    eprintln!(
        "2 started agents absorbed {:.2} s after the start step (slot error {:.3} m, spacing {:.1} %)",
        t11 - 26.0,
        f11.max_slot_error_m,
        f11.max_spacing_dev * 100.0
    );
    assert!(t11 - 26.0 <= 8.0, "absorption took {} s", t11 - 26.0);
    // the kill is not a run failure
    assert_eq!(run.summary["ok"], true, "{}", run.summary);
}

#[test]
fn leader_moves_the_circle_10_m_at_1_mps_shape_error_rms_below_10_cm() {
    let _g = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let run = swarm_up(
        &shipped("formation-moving"),
        "fmoving",
        &["--no-coordinator"],
    )
    .expect("formation-moving run");
    check_safety(&run);
    let tel = run.telemetry().expect("telemetry");
    let circle = Formation::new(Shape::Circle, center(), 2.0, 0.0);
    convergence_time(&tel, &circle, fixed, 12, (3.0, 16.0), HOLD_S).expect("converged at rest");
    let path = cruise_path(16.0, center(), Vector3::new(10.0, 0.0, 1.0), 1.0).expect("path");
    let (mut sum, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    for rows in snapshots(&tel).values() {
        let t = rows[0].t;
        if t < 16.0 || t > path.t_end() {
            continue;
        }
        let mut f = circle;
        f.center_m = path.eval(t).p;
        let p: Vec<[f64; 3]> = rows.iter().map(|r| r.p).collect();
        let slots = f.slots(p.len());
        for q in &p {
            let q = Vector3::from(*q);
            let d = slots
                .iter()
                .map(|s| (q - s).norm())
                .fold(f64::INFINITY, f64::min);
            sum += d * d;
            n += 1;
            worst = worst.max(d);
        }
    }
    let rms = (sum / n.max(1) as f64).sqrt();
    eprintln!(
        "moving: shape error RMS {:.3} m, worst {:.3} m over {n} samples",
        rms, worst
    );
    assert!(n > 1000, "too few samples: {n}");
    assert!(rms <= 0.10, "shape error RMS {rms} m > 0.10 m");
    let end = path.eval(path.t_end()).p;
    assert!((end.x - 10.0).abs() < 1e-9);

    // Against the file alone (not the agents' path code): the circle and
    // the straight segment its centre is commanded along.
    let sc = commanded::load(&shipped("formation-moving")).unwrap();
    let cmd = commanded_formations(&sc);
    assert_eq!(cmd.len(), 2, "{cmd:?}");
    assert_eq!((cmd[0].at_s, cmd[0].formation), (3.0, circle), "{cmd:?}");
    let mv = cmd[1];
    assert_eq!((mv.at_s, mv.formation), (16.0, circle), "{mv:?}");
    let a: [f64; 3] = mv.formation.center_m.into();
    let b = mv.path_to_m.expect("a path_to_m");
    // the shortest time the file allows for the path, s
    let t_arrive = mv.at_s + (Vector3::from(b) - Vector3::from(a)).norm() / mv.speed_m_s;
    // while moving, the swarm's centroid (the centre of the 12 circle
    // slots) stays on the commanded segment, within the shape bound
    let (mut worst_off, mut n_c) = (0.0f64, 0usize);
    for rows in snapshots(&tel).values() {
        let t = rows[0].t;
        if t < mv.at_s || t > t_arrive || rows.len() != 12 {
            continue;
        }
        let c: [f64; 3] = centroid(rows).into();
        worst_off = worst_off.max(commanded::to_segment(c, a, b).0);
        n_c += 1;
    }
    // at the end of the run the circle stands at the end of the segment
    let last = snapshots(&tel)
        .into_values()
        .rev()
        .find(|rows| rows.len() == 12)
        .expect("a snapshot of all 12");
    let mut at_end = circle;
    at_end.center_m = Vector3::from(b);
    let p_last: Vec<[f64; 3]> = last.iter().map(|r| r.p).collect();
    let fit_end = swarm_tests::formation::fit(&at_end, &p_last);
    let c_end = (centroid(&last) - Vector3::from(b)).norm();
    eprintln!(
        "moving vs the file: centroid off the commanded segment ≤ {:.3} m over {n_c} snapshots; at {:.2} s centroid {:.3} m from {b:?}, slot error {:.3} m",
        worst_off, last[0].t, c_end, fit_end.max_slot_error_m
    );
    assert!(n_c > 200, "{n_c} snapshots");
    assert!(worst_off <= 0.10, "centroid {worst_off} m off the segment");
    assert!(c_end <= 0.10, "centroid {c_end} m from the end of the path");
    assert!(
        fit_end.max_slot_error_m <= 0.10,
        "slot error {} m at the end of the path",
        fit_end.max_slot_error_m
    );
}
