//! `swarm plan`: the JSON it prints decodes, passes the waypoints and
//! respects the limits; bad input gives a clear error and a non-zero exit.

use serde_json::Value;
use swarm_tests::*;

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or(f64::NAN)
}

fn coeffs(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().map(f).collect())
        .unwrap_or_default()
}

/// Position and derivatives up to `order` of segment `seg` at local time `tau`.
fn eval(seg: &Value, tau: f64, order: usize) -> Vec<[f64; 3]> {
    let axes: Vec<Vec<f64>> = ["x", "y", "z"]
        .iter()
        .map(|k| poly_derivs(&coeffs(&seg[*k]), tau, order))
        .collect();
    (0..=order)
        .map(|d| [axes[0][d], axes[1][d], axes[2][d]])
        .collect()
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

fn plan_json(args: &[&str]) -> Value {
    let out = swarm_cli(args).unwrap();
    assert!(
        out.status.success(),
        "swarm {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("swarm plan prints one JSON document")
}

const WPS: [[f64; 3]; 5] = [
    [0.0, 0.0, 1.0],
    [1.5, 0.0, 1.2],
    [1.5, 1.5, 1.0],
    [0.0, 1.5, 1.4],
    [0.0, 0.0, 1.0],
];

#[test]
fn plan_passes_the_waypoints_and_respects_the_limits() {
    let wps: Vec<String> = WPS
        .iter()
        .map(|p| format!("{},{},{}", p[0], p[1], p[2]))
        .collect();
    let wps = wps.join(";");
    let png = tempdir("planpng").unwrap().join("plan.png");
    let (v_max, a_max, thrust_frac) = (1.5, 3.0, 0.8);
    let v = plan_json(&[
        "plan",
        "--waypoints",
        &wps,
        "--vehicle",
        "crazyflie",
        "--v-max",
        "1.5",
        "--a-max",
        "3",
        "--thrust-limit",
        "0.8",
        "--png",
        png.to_str().unwrap(),
    ]);
    let segs = v["trajectory"]["segments"].as_array().unwrap();
    assert_eq!(segs.len(), WPS.len() - 1);
    assert_eq!(v["segment_times_s"].as_array().unwrap().len(), segs.len());
    assert!(f(&v["cost"]["snap"]) > 0.0);
    // crazyflie: 4 k_eta Ω_max² = 4 · 2.3e-8 · 2500² N
    let vehicle_max = 4.0 * 2.3e-8 * 2500.0_f64.powi(2);
    assert!((f(&v["limits"]["vehicle_max_thrust_n"]) - vehicle_max).abs() < 1e-9);
    assert!((f(&v["limits"]["thrust_bound_n"]) - thrust_frac * vehicle_max).abs() < 1e-9);
    let mass = 0.03;
    let g = 9.81;
    for (i, seg) in segs.iter().enumerate() {
        let t = f(&seg["duration_s"]);
        let a = eval(seg, 0.0, 0)[0];
        let b = eval(seg, t, 0)[0];
        for k in 0..3 {
            assert!((a[k] - WPS[i][k]).abs() < 1e-9, "segment {i} start {a:?}");
            assert!((b[k] - WPS[i + 1][k]).abs() < 1e-9, "segment {i} end {b:?}");
        }
        // limits, sampled densely; between the planner's K = 12 sample
        // points a bound may be exceeded by at most h²/8 · max of the next
        // derivative (h = T/12, the planner's interpolation bound)
        let n = 600;
        let d: Vec<Vec<[f64; 3]>> = (0..=n)
            .map(|j| eval(seg, t * j as f64 / n as f64, 4))
            .collect();
        let h = t / 12.0;
        let jerk = d.iter().map(|x| norm(x[3])).fold(0.0, f64::max);
        let snap = d.iter().map(|x| norm(x[4])).fold(0.0, f64::max);
        let speed = d.iter().map(|x| norm(x[1])).fold(0.0, f64::max);
        let acc = d.iter().map(|x| norm(x[2])).fold(0.0, f64::max);
        let thrust = d
            .iter()
            .map(|x| mass * norm([x[2][0], x[2][1], x[2][2] + g]))
            .fold(0.0, f64::max);
        assert!(
            speed <= v_max + h * h / 8.0 * jerk + 1e-9,
            "segment {i}: speed {speed}"
        );
        assert!(
            acc <= a_max + h * h / 8.0 * snap + 1e-9,
            "segment {i}: accel {acc}"
        );
        assert!(
            thrust <= thrust_frac * vehicle_max + mass * h * h / 8.0 * snap + 1e-9,
            "segment {i}: thrust {thrust}"
        );
    }
    // the peaks the CLI reports agree with the bounds
    assert!(f(&v["peaks"]["max_speed_m_s"]) <= v_max * 1.01);
    assert!(f(&v["peaks"]["max_speed_m_s"]) > 0.5 * v_max);
    assert_eq!(v["rotor_limits_ok"], true);
    assert!(png.is_file() && std::fs::metadata(&png).unwrap().len() > 1000);
}

#[test]
fn plan_reads_json_and_toml_files_with_yaw() {
    let dir = tempdir("planfiles").unwrap();
    let json = dir.join("w.json");
    std::fs::write(
        &json,
        r#"[[0, 0, 1], [1, 0, 1, 1.0], {"p_m": [1, 1, 1], "yaw_rad": 2.0}]"#,
    )
    .unwrap();
    let toml = dir.join("w.toml");
    std::fs::write(
        &toml,
        "v_max_m_s = 1.0\na_max_m_s2 = 2.0\n[[waypoints]]\np_m = [0.0, 0.0, 1.0]\n[[waypoints]]\np_m = [1.0, 0.0, 1.0]\nyaw_rad = 1.0\n[[waypoints]]\np_m = [1.0, 1.0, 1.0]\nyaw_rad = 2.0\n",
    )
    .unwrap();
    for file in [&json, &toml] {
        let v = plan_json(&["plan", file.to_str().unwrap(), "--refine"]);
        let segs = v["trajectory"]["segments"].as_array().unwrap();
        assert_eq!(segs.len(), 2, "{}", file.display());
        // yaw at the end of segment 0 and of segment 1
        let yaw_end = |s: &Value| poly_derivs(&coeffs(&s["yaw"]), f(&s["duration_s"]), 0)[0];
        assert!((yaw_end(&segs[0]) - 1.0).abs() < 1e-9);
        assert!((yaw_end(&segs[1]) - 2.0).abs() < 1e-9);
        assert!(
            v["refinement"].is_object(),
            "--refine reports the refinement"
        );
    }
}

#[test]
fn bad_input_gives_a_clear_error_and_a_nonzero_exit() {
    let dir = tempdir("planbad").unwrap();
    let bad = dir.join("bad.json");
    std::fs::write(&bad, "[[0, 0, 1], [1, 0]").unwrap();
    let out = swarm_cli(&["plan", bad.to_str().unwrap()]).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(out.stdout.is_empty());
    assert!(err.contains("bad.json") && err.contains("JSON"), "{err}");

    let missing = dir.join("missing.toml");
    let out = swarm_cli(&["plan", missing.to_str().unwrap()]).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(
        err.contains("cannot read waypoint file") && err.contains("missing.toml"),
        "{err}"
    );

    // a thrust bound below the weight: 0.4 · 0.575 N < 0.03 kg · 9.81 m/s²
    let out = swarm_cli(&[
        "plan",
        "--waypoints",
        "0,0,1;1,0,1",
        "--thrust-limit",
        "0.4",
    ])
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("thrust bound infeasible"), "{err}");

    // fixed segment times too short for the speed bound: infeasible, named
    let short = dir.join("short.json");
    std::fs::write(
        &short,
        r#"{"waypoints": [{"p_m": [0, 0, 1]}, {"p_m": [3, 0, 1]}], "segment_times_s": [1.0], "v_max_m_s": 1.0}"#,
    )
    .unwrap();
    let out = swarm_cli(&["plan", short.to_str().unwrap()]).unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("velocity bound (v_max_m_s)"), "{err}");
}
