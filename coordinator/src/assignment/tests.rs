//! Tests of the certified sparse solver against the dense oracle and `lsap`.

use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn cloud(n: usize, rng: &mut ChaCha8Rng, planar: bool) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| [rng.gen(), rng.gen(), if planar { 0.0 } else { rng.gen() }])
        .collect()
}

fn sparse_only() -> AssignmentConfig {
    AssignmentConfig {
        dense_max_pairs: 0,
        ..AssignmentConfig::default()
    }
}

#[test]
fn sparse_matches_dense_on_random_clouds() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for &(n, m, planar) in &[
        (50, 50, false),
        (200, 200, true),
        (300, 450, false),
        (1, 5, true),
    ] {
        let s = cloud(n, &mut rng, planar);
        let g = cloud(m, &mut rng, planar);
        let a = solve_assignment(&s, &g, &sparse_only()).expect("valid");
        let cost: Vec<f64> = s
            .iter()
            .flat_map(|p| g.iter().map(move |q| squared_distance(p, q)))
            .collect();
        let d = jonker_volgenant::solve_dense(n, m, &cost).expect("valid");
        assert!(a.certificate.certified, "{:?}", a.certificate);
        assert!(
            (a.cost - d.cost).abs() <= 1e-9 * d.cost.max(1e-300),
            "{} vs {}",
            a.cost,
            d.cost
        );
    }
}
