//! CAPT solve time (assignment + certificate + separation) against the dense
//! `lsap` solver (scipy's `linear_sum_assignment` port), M = N uniform
//! random points in the unit cube.
//!
//! `cargo bench -p swarm-coordinator --no-default-features --bench capt`
//! (`-- --quick` or `CAPT_BENCH_QUICK=1` skips the ~25 s `lsap` run at
//! N = 10000).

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
        "| N | ours: capt::solve (ms) | of which assignment (ms) | lsap dense (ms) | speed-up | certified | rounds | pairs added | |cost - lsap| / cost |"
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
}
