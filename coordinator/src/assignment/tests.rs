//! Tests of the certified sparse solver against the dense oracle and the
//! `lsap` crate (scipy's `linear_sum_assignment`).

use super::*;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn sparse_only() -> AssignmentConfig {
    AssignmentConfig {
        dense_max_pairs: 0,
        ..AssignmentConfig::default()
    }
}

/// Point clouds of several kinds: 0 uniform, 1 small integer grid (many
/// duplicates), 2 collinear (with duplicates), 3 two tight clusters.
fn cloud(n: usize, kind: u8, planar: bool, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let z = |rng: &mut ChaCha8Rng, v: f64| if planar { 0.0 } else { v * rng.gen::<f64>() };
    (0..n)
        .map(|_| match kind {
            0 => [rng.gen(), rng.gen(), z(rng, 1.0)],
            1 => [
                rng.gen_range(0..4) as f64,
                rng.gen_range(0..4) as f64,
                if planar {
                    0.0
                } else {
                    rng.gen_range(0..3) as f64
                },
            ],
            2 => {
                let t = rng.gen_range(0..20) as f64 * 0.5;
                [1.0 + t, -2.0 + 2.0 * t, if planar { 0.0 } else { 0.5 * t }]
            }
            _ => {
                let c = if rng.gen::<bool>() { 0.0 } else { 10.0 };
                [c + 1e-3 * rng.gen::<f64>(), c, z(rng, 1e-3)]
            }
        })
        .collect()
}

fn cost_matrix(s: &[[f64; 3]], g: &[[f64; 3]]) -> Vec<f64> {
    s.iter()
        .flat_map(|p| g.iter().map(move |q| squared_distance(p, q)))
        .collect()
}

fn lsap_cost(n: usize, m: usize, c: &Vec<f64>) -> f64 {
    let (rows, cols) = lsap::solve(n, m, c, false).expect("lsap accepts finite costs");
    rows.iter().zip(&cols).map(|(&r, &k)| c[r * m + k]).sum()
}

fn assert_valid(a: &Assignment, s: &[[f64; 3]], g: &[[f64; 3]]) {
    assert_eq!(a.goal_of.len(), s.len());
    let mut seen = vec![false; g.len()];
    for &j in &a.goal_of {
        assert!(j < g.len());
        assert!(!seen[j], "goal {j} assigned twice");
        seen[j] = true;
    }
    let recomputed: f64 = a
        .goal_of
        .iter()
        .enumerate()
        .map(|(i, &j)| squared_distance(&s[i], &g[j]))
        .sum();
    assert!((recomputed - a.cost).abs() <= 1e-12 * recomputed.max(1.0));
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-12)
}

#[test]
fn sparse_matches_dense_on_random_clouds() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for &(n, m, planar) in &[
        (50, 50, false),
        (200, 200, true),
        (300, 450, false),
        (1, 5, true),
        (400, 400, false),
    ] {
        let s = cloud(n, 0, planar, &mut rng);
        let g = cloud(m, 0, planar, &mut rng);
        let a = solve_assignment(&s, &g, &sparse_only()).expect("valid");
        let c = cost_matrix(&s, &g);
        let d = jonker_volgenant::solve_dense(n, m, &c).expect("valid");
        assert_valid(&a, &s, &g);
        assert!(a.certificate.certified, "{:?}", a.certificate);
        assert_eq!(a.certificate.solver, SolverKind::Sparse);
        assert!(close(a.cost, d.cost), "{} vs {}", a.cost, d.cost);
        assert!(close(a.cost, lsap_cost(n, m, &c)));
    }
}

#[test]
fn trivial_sizes() {
    let g = [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]];
    for config in [AssignmentConfig::default(), sparse_only()] {
        let a = solve_assignment(&[], &g, &config).expect("N = 0 is valid");
        assert!(a.goal_of.is_empty() && a.cost == 0.0 && a.certificate.certified);
        let a = solve_assignment(&[], &[], &config).expect("N = M = 0 is valid");
        assert!(a.goal_of.is_empty());
        let a = solve_assignment(&[[0.1, 0.0, 0.0]], &g, &config).expect("N = 1");
        assert_eq!(a.goal_of, vec![1]);
        assert!(close(a.cost, 0.01));
        assert!(a.certificate.certified);
        // All points identical: any assignment is optimal, cost 0.
        let same = vec![[5.0, 5.0, 5.0]; 30];
        let a = solve_assignment(&same, &same, &config).expect("duplicates");
        assert_valid(&a, &same, &same);
        assert_eq!(a.cost, 0.0);
        assert!(a.certificate.certified);
    }
}

#[test]
fn invalid_input_is_an_error() {
    let p = [[0.0; 3]; 2];
    assert_eq!(
        solve_assignment(&p, &p[..1], &AssignmentConfig::default()),
        Err(AssignmentError::TooFewGoals {
            robots: 2,
            goals: 1
        })
    );
    let bad = [[0.0, f64::NAN, 0.0]];
    assert_eq!(
        solve_assignment(&bad, &p, &AssignmentConfig::default()),
        Err(AssignmentError::NonFinite {
            which: "starts",
            index: 0
        })
    );
    let inf = [[0.0, 0.0, 0.0], [f64::INFINITY, 0.0, 0.0]];
    assert_eq!(
        solve_assignment(&p[..1], &inf, &AssignmentConfig::default()),
        Err(AssignmentError::NonFinite {
            which: "goals",
            index: 1
        })
    );
}

#[test]
fn certificate_rejects_a_suboptimal_assignment() {
    // Two robots swapped against the obvious optimum.
    let s = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
    let g = s;
    let mut tree = kd_tree::KdTree::new(&g);
    let round = dual_certificate::certify(&s, &g, &mut tree, &[1, 0], &[0.0, 0.0], 4);
    assert!(!round.violators.is_empty());
    assert!(round.max_violation > 0.5);
    assert!(round.primal - round.lower_bound > 1.0);
    // The optimum with zero duals is certified with zero gap.
    let round = dual_certificate::certify(&s, &g, &mut tree, &[0, 1], &[0.0, 0.0], 4);
    assert!(round.violators.is_empty());
    assert_eq!(round.primal - round.lower_bound, 0.0);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    #[test]
    fn cost_equals_lsap_and_dense_jv(
        n in 1usize..300,
        extra in prop_oneof![Just(0usize), 0usize..80],
        start_kind in 0u8..4,
        goal_kind in 0u8..4,
        planar in any::<bool>(),
        sparse in any::<bool>(),
        seed in any::<u64>(),
    ) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let m = n + extra;
        let s = cloud(n, start_kind, planar, &mut rng);
        let g = cloud(m, goal_kind, planar, &mut rng);
        let config = if sparse { sparse_only() } else { AssignmentConfig::default() };
        let a = solve_assignment(&s, &g, &config).expect("valid input");
        assert_valid(&a, &s, &g);
        prop_assert!(a.certificate.certified, "{:?}", a.certificate);
        let c = cost_matrix(&s, &g);
        let d = jonker_volgenant::solve_dense(n, m, &c).expect("valid");
        let l = lsap_cost(n, m, &c);
        prop_assert!(close(d.cost, l), "dense {} lsap {}", d.cost, l);
        prop_assert!(close(a.cost, l), "ours {} lsap {} ({:?})", a.cost, l, a.certificate);
    }
}

#[test]
fn tiny_costs_in_a_large_instance_are_resolved() {
    // Two tight clusters 10 m apart (planar): optimal costs ~1e-7 m² while
    // the diameter² is ~200 m², so an absolute tolerance tied to the
    // diameter would certify a suboptimal answer (found by proptest).
    let mut rng = ChaCha8Rng::seed_from_u64(3347349083746393016);
    for _ in 0..5 {
        let s = cloud(218, 3, true, &mut rng);
        let mut g = cloud(218, 3, true, &mut rng);
        // Same cluster counts so nobody crosses.
        let left = s.iter().filter(|p| p[0] < 5.0).count();
        for (k, p) in g.iter_mut().enumerate() {
            let c = if k < left { 0.0 } else { 10.0 };
            p[0] = c + (p[0] - if p[0] < 5.0 { 0.0 } else { 10.0 });
            p[1] = c;
        }
        let a = solve_assignment(&s, &g, &sparse_only()).expect("valid");
        assert!(a.certificate.certified);
        let l = lsap_cost(218, 218, &cost_matrix(&s, &g));
        assert!(close(a.cost, l), "ours {} lsap {}", a.cost, l);
    }
}

#[test]
fn collinear_matches_sorted_order_at_scale() {
    // On a line, the sorted matching is optimal for squared (convex) costs:
    // an oracle independent of any LP code, usable at N = 2000.
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for n in [500usize, 2000] {
        let line = |rng: &mut ChaCha8Rng| -> Vec<[f64; 3]> {
            (0..n)
                .map(|_| {
                    let t: f64 = rng.gen();
                    [t, 2.0 * t, 3.0 * t]
                })
                .collect()
        };
        let s = line(&mut rng);
        let g = line(&mut rng);
        let a = solve_assignment(&s, &g, &sparse_only()).expect("valid");
        assert_valid(&a, &s, &g);
        assert!(a.certificate.certified, "{:?}", a.certificate);
        let mut sx: Vec<[f64; 3]> = s.clone();
        let mut gx: Vec<[f64; 3]> = g.clone();
        sx.sort_by(|p, q| p[0].total_cmp(&q[0]));
        gx.sort_by(|p, q| p[0].total_cmp(&q[0]));
        let sorted: f64 = sx
            .iter()
            .zip(&gx)
            .map(|(p, q)| squared_distance(p, q))
            .sum();
        assert!(close(a.cost, sorted), "ours {} sorted {}", a.cost, sorted);
    }
}

/// Coarse-to-fine at small sizes, so that tests reach the coarse levels.
fn multiscale_small() -> AssignmentConfig {
    AssignmentConfig {
        dense_max_pairs: 0,
        align_square: false,
        multiscale_ratio: 4,
        multiscale_min_robots: 40,
        multiscale_trigger: 0.0,
        auction: false,
        ..AssignmentConfig::default()
    }
}

/// Rotation by `angle` rad about `axis` (Rodrigues).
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

/// `R · diag(d) · Rᵀ`: symmetric positive definite for `d > 0`.
fn stretch(r: &[[f64; 3]; 3], d: [f64; 3]) -> [[f64; 3]; 3] {
    std::array::from_fn(|i| std::array::from_fn(|j| (0..3).map(|k| r[i][k] * d[k] * r[j][k]).sum()))
}

fn apply(a: &[[f64; 3]; 3], t: [f64; 3], p: &[[f64; 3]]) -> Vec<[f64; 3]> {
    p.iter()
        .map(|q| std::array::from_fn(|r| a[r][0] * q[0] + a[r][1] * q[1] + a[r][2] * q[2] + t[r]))
        .collect()
}

/// Starts of the families: uniform in a 100 m cube or in 6 clusters.
fn family_starts(n: usize, clustered: bool, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
    let centres: Vec<[f64; 3]> = (0..6)
        .map(|_| std::array::from_fn(|_| 100.0 * rng.gen::<f64>()))
        .collect();
    (0..n)
        .map(|k| {
            if clustered {
                let c = centres[k % 6];
                std::array::from_fn(|a| c[a] + 4.0 * (rng.gen::<f64>() - 0.5))
            } else {
                std::array::from_fn(|_| 100.0 * rng.gen::<f64>())
            }
        })
        .collect()
}

/// A random permutation of `0..n` and `goals[perm[i]] = image[i]`.
fn shuffled(image: Vec<[f64; 3]>, rng: &mut ChaCha8Rng) -> (Vec<[f64; 3]>, Vec<usize>) {
    let n = image.len();
    let mut perm: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        perm.swap(i, rng.gen_range(0..=i));
    }
    let mut goals = vec![[0.0; 3]; n];
    for (i, p) in image.into_iter().enumerate() {
        goals[perm[i]] = p;
    }
    (goals, perm)
}

#[test]
fn formation_changes_with_a_known_optimum_are_solved_exactly() {
    // Goals = A s + t with A symmetric positive definite (a stretch / shrink
    // along rotated axes, or A = I: a translation): the map s ↦ A s + t is
    // the gradient of the convex x ↦ xᵀAx/2 + t·x, hence cyclically
    // monotone, so sending every robot to its own image is optimal
    // (Brenier 1991; for points, Rockafellar's cyclical monotonicity). With
    // points in general position the optimum is unique: we must return
    // exactly that permutation.
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let r = rotation([0.3, -0.5, 0.8], 0.7);
    for (n, clustered, a) in [
        (3000usize, false, stretch(&r, [0.6, 1.1, 1.5])),
        (3000, true, stretch(&r, [1.5, 0.7, 0.6])),
        (2500, false, stretch(&r, [1.0, 1.0, 1.0])),
    ] {
        let s = family_starts(n, clustered, &mut rng);
        let (g, perm) = shuffled(apply(&a, [30.0, 40.0, -5.0], &s), &mut rng);
        // The default (Gaussian alignment, certified in the original
        // coordinates) and, without alignment, the coarse-to-fine duals.
        let coarse_to_fine = AssignmentConfig {
            align_square: false,
            multiscale_ratio: 8,
            multiscale_min_robots: 1500,
            multiscale_trigger: 0.0,
            auction: false,
            ..AssignmentConfig::default()
        };
        // Without alignment, from the auction's prices (one coarse level).
        let auction = AssignmentConfig {
            align_square: false,
            multiscale_min_robots: 1500,
            multiscale_trigger: 0.0,
            auction_config: auction::AuctionConfig {
                coarse_min_robots: 2000,
                ..auction::AuctionConfig::default()
            },
            ..AssignmentConfig::default()
        };
        for config in [AssignmentConfig::default(), coarse_to_fine, auction] {
            let sol = solve_assignment(&s, &g, &config).expect("valid");
            assert_valid(&sol, &s, &g);
            assert!(sol.certificate.certified, "{:?}", sol.certificate);
            if config.align_square {
                // Aligned, the goals are the starts: nothing to add.
                assert_eq!(sol.certificate.pairs_added, 0, "{:?}", sol.certificate);
            } else if config.auction {
                assert!(sol.certificate.auction_bids >= n, "{:?}", sol.certificate);
            } else {
                assert!(sol.certificate.coarse_levels >= 1, "{:?}", sol.certificate);
            }
            let wrong = (0..n).filter(|&i| sol.goal_of[i] != perm[i]).count();
            assert_eq!(
                wrong, 0,
                "{wrong} robots off their image ({:?})",
                sol.certificate
            );
            let known: f64 = (0..n).map(|i| squared_distance(&s[i], &g[perm[i]])).sum();
            assert!(close(sol.cost, known), "{} vs {known}", sol.cost);
        }
    }
}

#[test]
fn coarse_to_fine_matches_lsap_on_every_family() {
    // Small instances of every family against the dense oracle `lsap`:
    // through coarse levels (ratio 4 from N = 40), through the Gaussian
    // alignment, and through both.
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let r = rotation([0.9, 0.2, -0.4], 0.7);
    for clustered in [false, true] {
        for kind in 0..5 {
            let n = 150 + 60 * kind;
            let s = family_starts(n, clustered, &mut rng);
            let g = match kind {
                0 => family_starts(n, false, &mut rng),
                1 => family_starts(n, true, &mut rng),
                2 => apply(&rotation([1.0, 0.0, 0.0], 0.0), [30.0, 40.0, 0.0], &s),
                3 => apply(&r, [30.0, 40.0, 0.0], &s),
                _ => apply(&stretch(&r, [0.6, 1.1, 1.5]), [30.0, 40.0, 0.0], &s),
            };
            // A little noise, so that the optimum is not the image map.
            let g: Vec<[f64; 3]> = g
                .into_iter()
                .map(|p| std::array::from_fn(|k| p[k] + 2.0 * (rng.gen::<f64>() - 0.5)))
                .collect();
            let (g, _) = shuffled(g, &mut rng);
            let l = lsap_cost(n, n, &cost_matrix(&s, &g));
            let aligned = AssignmentConfig {
                dense_max_pairs: 0,
                multiscale_ratio: 0,
                ..AssignmentConfig::default()
            };
            let both = AssignmentConfig {
                align_square: true,
                ..multiscale_small()
            };
            // The ε-scaling auction's warm start, through one coarse
            // auction level from N = 200.
            let auction = AssignmentConfig {
                dense_max_pairs: 0,
                align_square: kind == 3,
                multiscale_min_robots: 40,
                multiscale_trigger: 0.0,
                auction_config: auction::AuctionConfig {
                    coarse_min_robots: 200,
                    coarse_ratio: 4,
                    ..auction::AuctionConfig::default()
                },
                ..AssignmentConfig::default()
            };
            for config in [multiscale_small(), aligned, both, auction] {
                let a = solve_assignment(&s, &g, &config).expect("valid");
                assert_valid(&a, &s, &g);
                assert!(a.certificate.certified, "{:?}", a.certificate);
                if config.auction && n >= config.multiscale_min_robots {
                    assert!(a.certificate.auction_bids >= n, "{:?}", a.certificate);
                    assert_eq!(a.certificate.coarse_levels >= 1, n >= 200);
                } else {
                    assert_eq!(a.certificate.auction_bids, 0);
                    assert_eq!(
                        a.certificate.coarse_levels >= 1,
                        config.multiscale_ratio >= 2
                    );
                }
                assert!(
                    close(a.cost, l),
                    "clustered {clustered} kind {kind} {config:?}: ours {} lsap {l}",
                    a.cost
                );
            }
        }
    }
}

#[test]
fn coarse_to_fine_collinear_matches_sorted_order() {
    // 1-D: the sorted matching is optimal for convex costs; goals are the
    // starts stretched by 1.5 and moved along the line, plus fresh points.
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let n = 1500;
    let s: Vec<[f64; 3]> = (0..n)
        .map(|_| {
            let t: f64 = rng.gen();
            [t, 2.0 * t, 3.0 * t]
        })
        .collect();
    let g: Vec<[f64; 3]> = s
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let t = if k % 2 == 0 {
                1.5 * p[0] + 0.3
            } else {
                rng.gen::<f64>()
            };
            [t, 2.0 * t, 3.0 * t]
        })
        .collect();
    let (g, _) = shuffled(g, &mut rng);
    let config = AssignmentConfig {
        multiscale_ratio: 8,
        multiscale_trigger: 0.0,
        auction: false,
        ..AssignmentConfig::default()
    };
    let a = solve_assignment(&s, &g, &config).expect("valid");
    assert!(a.certificate.certified && a.certificate.coarse_levels >= 1);
    let mut sx = s.clone();
    let mut gx = g.clone();
    sx.sort_by(|p, q| p[0].total_cmp(&q[0]));
    gx.sort_by(|p, q| p[0].total_cmp(&q[0]));
    let sorted: f64 = sx
        .iter()
        .zip(&gx)
        .map(|(p, q)| squared_distance(p, q))
        .sum();
    assert!(close(a.cost, sorted), "ours {} sorted {}", a.cost, sorted);
}

#[test]
fn certificate_rejects_a_swapped_pair_of_a_formation_change() {
    // The certified optimum of a stretched formation, then two robots'
    // goals swapped: with the same duals the certificate must find the
    // violation and a positive gap of at least the cost increase.
    let mut rng = ChaCha8Rng::seed_from_u64(24);
    let r = rotation([0.3, 0.5, 0.8], 0.5);
    let n = 400;
    let s = family_starts(n, false, &mut rng);
    let (g, perm) = shuffled(apply(&stretch(&r, [0.6, 1.0, 1.5]), [5.0; 3], &s), &mut rng);
    let c = cost_matrix(&s, &g);
    let d = jonker_volgenant::solve_dense(n, n, &c).expect("valid");
    assert_eq!(d.row_to_col, perm);
    let mut tree = kd_tree::KdTree::new(&g);
    let ok = dual_certificate::certify(&s, &g, &mut tree, &d.row_to_col, &d.v, 4);
    assert!(ok.certified(), "the optimum must be certified: {ok:?}");
    let mut bad = d.row_to_col.clone();
    bad.swap(0, 1);
    let increase = squared_distance(&s[0], &g[bad[0]]) + squared_distance(&s[1], &g[bad[1]])
        - squared_distance(&s[0], &g[perm[0]])
        - squared_distance(&s[1], &g[perm[1]]);
    assert!(increase > 0.0);
    let round = dual_certificate::certify(&s, &g, &mut tree, &bad, &d.v, 4);
    assert!(!round.certified());
    assert!(round.violators.iter().any(|(i, _)| *i == 0 || *i == 1));
    assert!(
        round.gap() >= increase * (1.0 - 1e-9),
        "gap {} < {increase}",
        round.gap()
    );
}

#[test]
fn long_range_transport_switches_to_coarse_duals() {
    // Starts and goals in different clusters: many robots' optimal goals
    // are far from their nearest ones, so the first zero-dual round has
    // many violators and the solve restarts from a coarse level; a
    // translated copy (aligned: goals = starts) does not.
    let mut rng = ChaCha8Rng::seed_from_u64(25);
    let config = AssignmentConfig {
        multiscale_ratio: 4,
        multiscale_min_robots: 1500,
        multiscale_trigger: 0.02,
        auction: false,
        ..AssignmentConfig::default()
    };
    let n = 2000;
    let s = family_starts(n, true, &mut rng);
    let g = family_starts(n, true, &mut rng);
    let a = solve_assignment(&s, &g, &config).expect("valid");
    assert!(
        a.certificate.certified && a.certificate.coarse_levels >= 1,
        "{:?}",
        a.certificate
    );
    let l = lsap_cost(n, n, &cost_matrix(&s, &g));
    assert!(close(a.cost, l), "ours {} lsap {l}", a.cost);
    let (g, _) = shuffled(
        apply(&rotation([1.0, 0.0, 0.0], 0.0), [9.0, 0.0, 0.0], &s),
        &mut rng,
    );
    let a = solve_assignment(&s, &g, &config).expect("valid");
    assert!(
        a.certificate.certified && a.certificate.coarse_levels == 0,
        "{:?}",
        a.certificate
    );
}
