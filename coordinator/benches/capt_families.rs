//! CAPT on the request families it meets in use, in process: goals
//! independent of the starts (uniform, clustered) and goals that are a
//! transformed copy of the starts (a formation change: translated, rotated,
//! stretched / shrunk along rotated axes; uniform or clustered starts).
//!
//! ```text
//! cargo bench -p swarm-coordinator --no-default-features --bench capt_families
//! ```
//!
//! Environment: `CAPT_FAMILY_SIZES` (default `5000,20000,100000`),
//! `CAPT_FAMILIES` (comma-separated names, default all), `CAPT_INSTANCES_DIR`
//! (write every instance there as `{family}-n{N}.f64`: `N` starts then `N`
//! goals, `x y z` little-endian f64, for `docs/examples/capt_scipy.py` and
//! `swarm bench capt-query --instances DIR`), `CAPT_DENSE_CHECK_MAX` (run
//! the dense `lsap` oracle up to this `N`, default 5000; 0 disables),
//! `CAPT_WRITE_ONLY=1` (with `CAPT_INSTANCES_DIR`: write, do not solve),
//! `CAPT_AUCTION=0` (no auction warm start: the solver as it was),
//! `CAPT_AUCTION_FRACTION`, `CAPT_AUCTION_WARM`, `CAPT_AUCTION_THETA`,
//! `CAPT_AUCTION_COARSE_MIN`, `CAPT_AUCTION_RATIO`, `CAPT_AUCTION_LINEAR`, `CAPT_MULTISCALE_TRIGGER`, `CAPT_MULTISCALE_RATIO`
//! (override the assignment configuration).
//!
//! Memory: the peak resident set (`VmHWM` of `/proc/self/status`) is reset
//! before each solve (`/proc/self/clear_refs`, Linux) and read after it.

use std::io::Write;
use std::time::Instant;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use swarm_coordinator::assignment::kd_tree::squared_distance;
use swarm_coordinator::capt;

/// Side of the cube holding the starts, m.
const CUBE_SIDE_M: f64 = 100.0;
/// Number of clusters of the clustered families.
const CLUSTERS: usize = 20;
/// Standard deviation of a cluster along each axis, m.
const CLUSTER_SIGMA_M: f64 = 4.0;
/// Displacement of the formation-change families, m (|t| = 50 m).
const SHIFT_M: [f64; 3] = [30.0, 40.0, 0.0];
/// Rotation angle of the rotated families, rad (40°).
const ROTATION_RAD: f64 = 0.698_131_700_797_731_8;
/// Stretch factors along the rotated axes of the stretched families.
const STRETCH: [f64; 3] = [0.6, 1.1, 1.5];

const FAMILIES: [&str; 8] = [
    "uniform",
    "clustered",
    "translated",
    "rotated",
    "stretched",
    "clustered-translated",
    "clustered-rotated",
    "clustered-stretched",
];

fn uniform(n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| std::array::from_fn(|_| CUBE_SIDE_M * rng.gen::<f64>()))
        .collect()
}

fn gaussian(rng: &mut ChaCha8Rng) -> f64 {
    // Box–Muller.
    let u1: f64 = rng.gen::<f64>().max(f64::MIN_POSITIVE);
    let u2: f64 = rng.gen();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

fn clustered(n: usize, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let centres = uniform(CLUSTERS, rng);
    (0..n)
        .map(|k| {
            let c = centres[k % CLUSTERS];
            std::array::from_fn(|a| c[a] + CLUSTER_SIGMA_M * gaussian(rng))
        })
        .collect()
}

/// Rotation by `angle` about the unit axis `axis` (Rodrigues).
fn rotation(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
    let [x, y, z] = [axis[0] / n, axis[1] / n, axis[2] / n];
    let (s, c) = angle.sin_cos();
    let t = 1.0 - c;
    [
        [c + x * x * t, x * y * t - z * s, x * z * t + y * s],
        [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
        [z * x * t - y * s, z * y * t + x * s, c + z * z * t],
    ]
}

fn mat_vec(a: &[[f64; 3]; 3], v: &[f64; 3]) -> [f64; 3] {
    std::array::from_fn(|r| a[r][0] * v[0] + a[r][1] * v[1] + a[r][2] * v[2])
}

/// Goals = `A (s - c) + c + t` for the centroid `c`, shuffled.
fn transformed(starts: &[[f64; 3]], a: &[[f64; 3]; 3], rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let n = starts.len() as f64;
    let c: [f64; 3] = std::array::from_fn(|k| starts.iter().map(|p| p[k]).sum::<f64>() / n);
    let mut g: Vec<[f64; 3]> = starts
        .iter()
        .map(|p| {
            let d = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
            let q = mat_vec(a, &d);
            std::array::from_fn(|k| q[k] + c[k] + SHIFT_M[k])
        })
        .collect();
    for i in (1..g.len()).rev() {
        g.swap(i, rng.gen_range(0..=i));
    }
    g
}

/// The instance of `family` with `n` robots and `n` goals.
fn instance(family: &str, n: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let seed = n as u64 * 1000 + FAMILIES.iter().position(|&f| f == family).unwrap_or(0) as u64;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let clustered_starts = family.starts_with("clustered");
    let starts = if clustered_starts {
        clustered(n, &mut rng)
    } else {
        uniform(n, &mut rng)
    };
    let axis = [rng.gen::<f64>() + 0.1, rng.gen::<f64>(), rng.gen::<f64>()];
    let r = rotation(axis, ROTATION_RAD);
    let kind = family
        .trim_start_matches("clustered")
        .trim_start_matches('-');
    let goals = match kind {
        "" => clustered(n, &mut rng),
        "uniform" => uniform(n, &mut rng),
        "translated" => transformed(&starts, &rotation(axis, 0.0), &mut rng),
        "rotated" => transformed(&starts, &r, &mut rng),
        _ => {
            // R · diag(STRETCH) · Rᵀ: stretched / shrunk along rotated axes.
            let a: [[f64; 3]; 3] = std::array::from_fn(|i| {
                std::array::from_fn(|j| (0..3).map(|k| r[i][k] * STRETCH[k] * r[j][k]).sum())
            });
            transformed(&starts, &a, &mut rng)
        }
    };
    (starts, goals)
}

fn vm_hwm_kib() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = s.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// CPU time of this process (user + system), s, from `/proc/self/stat`
/// (fields 14 and 15, in clock ticks of 1/100 s on Linux): unlike wall
/// time, it does not grow when other processes share the cores.
fn cpu_s() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is parenthesised and may hold spaces.
    let rest = &s[s.rfind(')')? + 2..];
    let f: Vec<&str> = rest.split_whitespace().collect();
    let ticks = f.get(11)?.parse::<f64>().ok()? + f.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

fn reset_hwm() {
    // "5" resets the peak RSS to the current RSS (Linux >= 4.0).
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

fn write_instance(dir: &str, family: &str, s: &[[f64; 3]], g: &[[f64; 3]]) {
    let path = std::path::Path::new(dir).join(format!("{family}-n{}.f64", s.len()));
    let mut bytes = Vec::with_capacity(48 * s.len());
    for p in s.iter().chain(g) {
        for x in p {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
    }
    if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| std::fs::write(&path, bytes)) {
        eprintln!("writing {}: {e}", path.display());
    }
}

fn main() {
    let sizes: Vec<usize> = std::env::var("CAPT_FAMILY_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![5000, 20000, 100000]);
    let only: Option<Vec<String>> = std::env::var("CAPT_FAMILIES")
        .ok()
        .map(|s| s.split(',').map(|x| x.trim().to_string()).collect());
    let dir = std::env::var("CAPT_INSTANCES_DIR").ok();
    let write_only = std::env::var("CAPT_WRITE_ONLY").is_ok_and(|v| v != "0");
    let dense_max: usize = std::env::var("CAPT_DENSE_CHECK_MAX")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(5000);
    let mut config = capt::CaptConfig {
        max_robots: usize::MAX,
        max_goals: usize::MAX,
        ..capt::CaptConfig::default()
    };
    if let Some(r) = std::env::var("CAPT_MULTISCALE_RATIO")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        config.assignment.multiscale_ratio = r;
    }
    if let Some(t) = std::env::var("CAPT_MULTISCALE_TRIGGER")
        .ok()
        .and_then(|v| v.parse().ok())
    {
        config.assignment.multiscale_trigger = t;
    }
    if let Ok(v) = std::env::var("CAPT_AUCTION") {
        config.assignment.auction = v != "0";
    }
    let env_f64 = |name: &str| std::env::var(name).ok().and_then(|v| v.parse::<f64>().ok());
    let auction = &mut config.assignment.auction_config;
    if let Some(f) = env_f64("CAPT_AUCTION_FRACTION") {
        auction.final_fraction = f;
    }
    if let Some(f) = env_f64("CAPT_AUCTION_WARM") {
        auction.warm_start_fraction = f;
    }
    if let Some(f) = env_f64("CAPT_AUCTION_THETA") {
        auction.scaling = f;
    }
    if let Some(f) = env_f64("CAPT_AUCTION_COARSE_MIN") {
        auction.coarse_min_robots = f as usize;
    }
    if let Some(f) = env_f64("CAPT_AUCTION_LINEAR") {
        auction.linear_bounds = f != 0.0;
    }
    if let Some(f) = env_f64("CAPT_AUCTION_RATIO") {
        auction.coarse_ratio = f as usize;
    }
    println!("| family | N | capt::solve, wall (s) | CPU (s) | assignment alone, 2nd run, wall (s) | peak RSS (MiB) | certified | coarse levels / auction bids | rounds | pairs added | searches / scanned columns | cost (m²) | lsap cost, rel. diff |");
    println!("|---|---:|---:|---:|---:|---:|:---:|---:|---:|---:|---:|---:|---:|");
    for &n in &sizes {
        for family in FAMILIES {
            if only
                .as_ref()
                .is_some_and(|o| !o.iter().any(|f| f == family))
            {
                continue;
            }
            let (s, g) = instance(family, n);
            if let Some(d) = &dir {
                write_instance(d, family, &s, &g);
                if write_only {
                    continue;
                }
            }
            reset_hwm();
            let c0 = cpu_s();
            let t0 = Instant::now();
            let sol = capt::solve_with(&s, &g, 0.001, Some(1.0), &config);
            let total = t0.elapsed().as_secs_f64();
            let cpu = match (c0, cpu_s()) {
                (Some(a), Some(b)) => format!("{:.2}", b - a),
                _ => "-".into(),
            };
            let hwm = vm_hwm_kib().map_or("-".into(), |k| format!("{:.0}", k as f64 / 1024.0));
            let sol = match sol {
                Ok(x) => x,
                Err(e) => {
                    println!("| {family} | {n} | error: {e} | | | | | | | | | | |");
                    continue;
                }
            };
            let t1 = Instant::now();
            let a = swarm_coordinator::assignment::solve_assignment(&s, &g, &config.assignment);
            let assign = t1.elapsed().as_secs_f64();
            assert!(a.is_ok_and(|a| a.cost == sol.cost));
            let dense = if n <= dense_max {
                let c: Vec<f64> = s
                    .iter()
                    .flat_map(|p| g.iter().map(move |q| squared_distance(p, q)))
                    .collect();
                let (rows, cols) = lsap::solve(n, n, &c, false).expect("lsap");
                let opt: f64 = rows.iter().zip(&cols).map(|(&r, &k)| c[r * n + k]).sum();
                format!("{:.1e}", (sol.cost - opt).abs() / opt)
            } else {
                "-".into()
            };
            let c = &sol.certificate;
            println!(
                "| {family} | {n} | {total:.2} | {cpu} | {assign:.2} | {hwm} | {} | {} / {} | {} | {} | {} / {} | {:.6e} | {dense} |",
                if c.certified { "yes" } else { "NO" },
                c.coarse_levels,
                c.auction_bids,
                c.rounds,
                c.pairs_added,
                c.searches,
                c.scanned_columns,
                sol.cost,
            );
            let _ = std::io::stdout().flush();
        }
    }
}
