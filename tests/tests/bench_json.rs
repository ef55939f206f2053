//! `swarm bench lockstep --json` (real processes over a private router):
//! one JSON object per swarm size, one a line, with the CONTRACT fields
//! (medians over the repetitions) and the spread beside them.

use std::process::Command;
use swarm_tests::*;

/// The fields CONTRACT.md requires in every line of `swarm bench lockstep --json`.
const CONTRACT_BENCH_FIELDS: [&str; 7] = [
    "agents",
    "realtime_factor",
    "p50_us",
    "p99_us",
    "bare_p50_us",
    "bare_p99_us",
    "missed_ticks",
];

fn num(v: &serde_json::Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} is not a number: {v}"))
}

#[test]
fn lockstep_bench_prints_one_contract_json_line_per_size_with_its_spread() {
    let net = Net::new("bench");
    let out = tempdir("benchout").unwrap();
    let o = Command::new(bin("swarm"))
        .args(["bench", "lockstep", "--agents", "1,2", "--duration", "1"])
        .args(["--repeat", "2", "--json", "--out"])
        .arg(&out)
        .args(net.args())
        .env("SWARM_BIN_DIR", build())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "bench failed:\n{stdout}\n{stderr}");
    let lines: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 2, "one line per size on stdout:\n{stdout}");
    for (line, agents) in lines.iter().zip([1.0, 2.0]) {
        let v: serde_json::Value =
            serde_json::from_str(line).unwrap_or_else(|e| panic!("not JSON ({e}): {line}"));
        for k in CONTRACT_BENCH_FIELDS {
            assert!(v.get(k).is_some(), "{k} missing: {v}");
        }
        eprintln!("{v}");
        assert_eq!(num(&v, "agents"), agents, "{v}");
        assert_eq!(num(&v, "repeat"), 2.0, "{v}");
        // 1 s of simulation: the real-time factor is sim time over the
        // measured wall time of the same run
        let rtf = num(&v, "realtime_factor");
        assert!(rtf.is_finite() && rtf > 0.0, "{v}");
        assert!(
            (rtf * num(&v, "wall_time_s") - 1.0).abs() < 0.5,
            "median real-time factor × median wall time should be near the 1 s simulated: {v}"
        );
        for (lo, hi) in [("p50_us", "p99_us"), ("bare_p50_us", "bare_p99_us")] {
            let (a, b) = (num(&v, lo), num(&v, hi));
            assert!(a > 0.0 && a <= b, "{lo} {a} vs {hi} {b}: {v}");
        }
        // medians lie within their spread
        for k in [
            "realtime_factor",
            "p50_us",
            "p99_us",
            "bare_p50_us",
            "bare_p99_us",
        ] {
            let (m, lo, hi) = (
                num(&v, k),
                num(&v, &format!("{k}_min")),
                num(&v, &format!("{k}_max")),
            );
            assert!(lo <= m && m <= hi, "{k}: {lo} ≤ {m} ≤ {hi} fails: {v}");
        }
        assert_eq!(num(&v, "missed_ticks"), 0.0, "{v}");
    }
    // the table (median and spread) goes to stderr
    assert!(stderr.contains("| agents | runs |"), "{stderr}");
}

#[test]
fn lockstep_bench_secure_adds_the_secured_runs_beside_the_unsecured() {
    let net = Net::new("benchsec");
    let out = tempdir("benchsecout").unwrap();
    let o = Command::new(bin("swarm"))
        .args(["bench", "lockstep", "--agents", "2", "--duration", "1"])
        .args(["--repeat", "2", "--secure", "--json", "--out"])
        .arg(&out)
        .args(net.args())
        .env("SWARM_BIN_DIR", build())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "bench failed:\n{stdout}\n{stderr}");
    let lines: Vec<&str> = stdout.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "one line per size on stdout:\n{stdout}");
    let v: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    // the unsecured figures keep the CONTRACT fields
    for k in CONTRACT_BENCH_FIELDS {
        assert!(v.get(k).is_some(), "{k} missing: {v}");
    }
    let s = &v["secure"];
    assert_eq!(num(s, "repeat"), 2.0, "{v}");
    let rtf = num(s, "realtime_factor");
    assert!(
        (rtf * num(s, "wall_time_s") - 1.0).abs() < 0.5,
        "secured: median real-time factor × median wall time should be near 1 s: {v}"
    );
    let (p50, p99) = (num(s, "p50_us"), num(s, "p99_us"));
    assert!(p50 > 0.0 && p50 <= p99, "{v}");
    assert_eq!(num(s, "missed_ticks"), 0.0, "{v}");
    // the secured runs really ran over TLS, and their throwaway keys are gone
    assert_eq!(
        stderr.matches("router listening on tls/").count(),
        2,
        "{stderr}"
    );
    let keys = stderr
        .lines()
        .find_map(|l| l.split("fresh keys in ").nth(1))
        .unwrap_or_else(|| panic!("no key directory named:\n{stderr}"));
    assert!(
        !std::path::Path::new(keys.trim()).exists(),
        "{keys} left behind"
    );
    assert!(stderr.contains("TLS + access control"), "{stderr}");
}
