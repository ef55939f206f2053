//! CAPT solve time (assignment + certificate + separation) against the dense
//! `lsap` solver (scipy's `linear_sum_assignment` port), M = N uniform
//! random points in the unit cube.
//!
//! `cargo bench -p swarm-coordinator --no-default-features --bench capt`
//! (`-- --quick` or `CAPT_BENCH_QUICK=1` skips the ~25 s `lsap` run at
//! N = 10000; `CAPT_BENCH_SIZES=1000,5000` picks the sizes and
//! `CAPT_BENCH_STRESS=0` skips the table of harder cases).

use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_coordinator::assignment::kd_tree::squared_distance;
use swarm_coordinator::capt;

fn cloud(n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    (0..n).map(|_| [rng.gen(), rng.gen(), rng.gen()]).collect()
}

fn main() {
    let quick = std::env::args().any(|a| a == "--quick")
        || std::env::var("CAPT_BENCH_QUICK").is_ok_and(|v| v != "0");
    println!(
        "| N | ours: capt::solve (ms) | assignment alone, 2nd run (ms) | lsap dense (ms) | speed-up | certified | rounds | pairs added | |cost - lsap| / cost |"
    );
    println!("|---:|---:|---:|---:|---:|:---:|---:|---:|---:|");
    let sizes: Vec<usize> = std::env::var("CAPT_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![1000, 5000, 10000]);
    for &n in &sizes {
        let mut rng = ChaCha8Rng::seed_from_u64(n as u64);
        let starts = cloud(n, &mut rng);
        let goals = cloud(n, &mut rng);
        let t0 = Instant::now();
        let sol = match capt::solve(&starts, &goals, 0.001, Some(1.0)) {
            Ok(s) => s,
            Err(e) => {
                println!("| {n} | error: {e} | | | | | | | |");
                continue;
            }
        };
        let ours = t0.elapsed().as_secs_f64() * 1e3;
        let t1 = Instant::now();
        let a = swarm_coordinator::assignment::solve_assignment(
            &starts,
            &goals,
            &swarm_coordinator::assignment::AssignmentConfig::default(),
        );
        let assign_ms = t1.elapsed().as_secs_f64() * 1e3;
        assert!(a.is_ok());
        let run_lsap = !(quick && n >= 10000);
        let (lsap_ms, rel) = if run_lsap {
            let cost: Vec<f64> = starts
                .iter()
                .flat_map(|s| goals.iter().map(move |g| squared_distance(s, g)))
                .collect();
            let t2 = Instant::now();
            let (rows, cols) = lsap::solve(n, n, &cost, false).expect("lsap");
            let ms = t2.elapsed().as_secs_f64() * 1e3;
            let opt: f64 = rows.iter().zip(&cols).map(|(&r, &c)| cost[r * n + c]).sum();
            (Some(ms), Some((sol.cost - opt).abs() / opt))
        } else {
            (None, None)
        };
        let fmt =
            |x: Option<f64>, p: usize| x.map_or("skipped".to_string(), |v| format!("{v:.p$}"));
        println!(
            "| {n} | {ours:.1} | {assign_ms:.1} | {} | {} | {} | {} | {} | {} |",
            fmt(lsap_ms, 0),
            lsap_ms.map_or("-".to_string(), |l| format!("{:.0}x", l / ours)),
            if sol.certificate.certified {
                "yes"
            } else {
                "NO"
            },
            sol.certificate.rounds,
            sol.certificate.pairs_added,
            rel.map_or("-".to_string(), |r| format!("{r:.1e}")),
        );
    }

    if std::env::var("CAPT_BENCH_STRESS").is_ok_and(|v| v == "0") {
        return;
    }
    println!();
    println!("| stress case | N | M | ours: capt::solve (ms) | certified | rounds | pairs added | searches / scanned columns | min separation (m) |");
    println!("|---|---:|---:|---:|:---:|---:|---:|---:|---:|");
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    type Case = (&'static str, Vec<[f64; 3]>, Vec<[f64; 3]>);
    let mut cases: Vec<Case> = Vec::new();
    let planar = |n: usize, rng: &mut ChaCha8Rng| -> Vec<[f64; 3]> {
        (0..n).map(|_| [rng.gen(), rng.gen(), 0.0]).collect()
    };
    let s = planar(10000, &mut rng);
    let g = planar(10000, &mut rng);
    cases.push(("2-D unit square", s, g));
    let s = cloud(5000, &mut rng);
    let g = cloud(10000, &mut rng);
    cases.push(("M = 2N, unit cube", s, g));
    let grid = |n: usize, rng: &mut ChaCha8Rng| -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| {
                [
                    rng.gen_range(0..10) as f64,
                    rng.gen_range(0..10) as f64,
                    rng.gen_range(0..10) as f64,
                ]
            })
            .collect()
    };
    let s = grid(10000, &mut rng);
    let g = grid(10000, &mut rng);
    cases.push(("duplicates (10x10x10 integer grid)", s, g));
    let line = |n: usize, rng: &mut ChaCha8Rng| -> Vec<[f64; 3]> {
        (0..n)
            .map(|_| {
                let t: f64 = rng.gen();
                [t, 2.0 * t, 3.0 * t]
            })
            .collect()
    };
    let s = line(5000, &mut rng);
    let g = line(5000, &mut rng);
    cases.push(("collinear", s, g));
    let s = cloud(10000, &mut rng);
    let g: Vec<[f64; 3]> = cloud(10000, &mut rng)
        .into_iter()
        .map(|p| [p[0] + 3.0, p[1], p[2]])
        .collect();
    cases.push(("goals translated by 3 m", s, g));
    let mut config = capt::CaptConfig::default();
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
    if let Some(k) = env("CAPT_K") {
        config.assignment.k_nearest = k;
    }
    if let Some(k) = env("CAPT_KR") {
        config.assignment.k_reverse = k;
    }
    if let Some(k) = env("CAPT_ADD") {
        config.assignment.max_added_per_row = k;
    }
    let only: Option<String> = std::env::var("CAPT_STRESS_ONLY").ok();
    for (name, s, g) in cases {
        if only.as_ref().is_some_and(|o| !name.contains(o.as_str())) {
            continue;
        }
        let t0 = Instant::now();
        match capt::solve_with(&s, &g, 0.001, None, &config) {
            Ok(sol) => println!(
                "| {name} | {} | {} | {:.1} | {} | {} | {} | {} / {} | {:.3e} |",
                s.len(),
                g.len(),
                t0.elapsed().as_secs_f64() * 1e3,
                if sol.certificate.certified {
                    "yes"
                } else {
                    "NO"
                },
                sol.certificate.rounds,
                sol.certificate.pairs_added,
                sol.certificate.searches,
                sol.certificate.scanned_columns,
                sol.min_separation_m,
            ),
            Err(e) => println!(
                "| {name} | {} | {} | error: {e} | | | | |",
                s.len(),
                g.len()
            ),
        }
    }
}
