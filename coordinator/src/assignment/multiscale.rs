//! Coarse-to-fine initial duals for the square (`M = N`) assignment: the
//! multiscale strategy of optimal transport (Mérigot 2011, "A multiscale
//! approach to optimal transport", Computer Graphics Forum 30(5);
//! Schmitzer 2016, "A sparse multiscale algorithm for dense optimal
//! transport", J. Math. Imaging Vis. 56; Gerber & Maggioni 2017,
//! "Multiscale strategies for computing optimal transport", JMLR 18).
//!
//! # Why
//!
//! A sparse solver over the `k` nearest goals of each robot is fast when a
//! robot's optimal goal is among its nearest ones. When the goals are a
//! transformed copy of the starts (a swarm stretching, shrinking or turning
//! its formation), the optimal goal of a robot lies many neighbour spacings
//! away: the nearest-goal candidates are the wrong ones, and starting from
//! zero duals the solver has to move the dual prices across the whole
//! cloud, one augmenting path and one certification round at a time
//! (measured: time growing like `N^2.2`).
//!
//! # What
//!
//! The optimal duals of a point-cloud assignment approximate the continuous
//! Kantorovich potentials of the two clouds, which do not depend on how
//! finely the clouds are sampled. So (as the multiscale methods above do
//! with their coarsening) we
//!
//! 1. draw a random subset of `N / r` starts and `N / r` goals ([`subsample`]),
//! 2. solve that smaller square assignment (recursively, the same way), and
//!    take its duals `(u, v)`,
//! 3. prolong them to all goals with the c-transform of `u`,
//!    `v(g) = min_i |s_i - g|² - u_i` over the coarse starts ([`c_transform`];
//!    equal to `v_j` on the coarse goals where the coarse duals are tight),
//!
//! and start the fine solve from these column duals: candidate goals of a
//! robot are then its nearest goals in *reduced* cost `c_ij - v_j`, which
//! points them at their transported position, and the first certificate
//! pass only has local corrections left.
//!
//! Optimality does not depend on any of this: the fine solve is certified
//! over all `N x N` pairs by [`super::dual_certificate`], whatever the
//! initial duals were (they only decide how fast it gets there).

use super::kd_tree::KdTree;

/// SplitMix64 (Steele, Lea & Flood 2014), a small deterministic generator
/// for [`subsample`] (no randomness from the environment: the same request
/// always takes the same path).
fn splitmix64(state: &mut u64) -> u64 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// `k` distinct indices of `0..n` drawn uniformly (partial Fisher–Yates
/// shuffle seeded with `seed`), in increasing order. `k` is clamped to `n`.
pub fn subsample(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let k = k.min(n);
    let mut idx: Vec<usize> = (0..n).collect();
    let mut state = seed;
    for a in 0..k {
        let span = (n - a) as u64;
        let b = a + (splitmix64(&mut state) % span) as usize;
        idx.swap(a, b);
    }
    idx.truncate(k);
    idx.sort_unstable();
    idx
}

/// The c-transform of row duals `u` on `points` for the squared Euclidean
/// cost: `v(t) = min_i |p_i - t|² - u_i` for every `t` of `targets`
/// (a weighted nearest-neighbour query on a k-d tree over `points`). With
/// it, `u_i + v(t) <= |p_i - t|²` for every pair. Empty `points` give
/// `v = 0`.
pub fn c_transform(points: &[[f64; 3]], u: &[f64], targets: &[[f64; 3]]) -> Vec<f64> {
    if points.is_empty() {
        return vec![0.0; targets.len()];
    }
    let u_max = u.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let weights: Vec<f64> = u.iter().map(|&x| u_max - x).collect();
    let mut tree = KdTree::new(points);
    tree.set_weights(&weights);
    targets
        .iter()
        .map(|t| tree.weighted_nearest(t).map_or(0.0, |(_, val)| val - u_max))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::super::kd_tree::squared_distance;
    use super::*;

    #[test]
    fn subsample_is_a_deterministic_uniform_subset() {
        let a = subsample(1000, 100, 7);
        assert_eq!(a, subsample(1000, 100, 7));
        assert_eq!(a.len(), 100);
        assert!(a.windows(2).all(|w| w[0] < w[1]) && a[99] < 1000);
        assert_ne!(a, subsample(1000, 100, 8));
        assert_eq!(subsample(5, 10, 1), vec![0, 1, 2, 3, 4]);
        // Uniform: over many seeds every index is drawn with frequency k/n.
        // 4000 draws of 10 out of 40: each index expects 1000 hits,
        // standard deviation sqrt(4000 · 0.25 · 0.75) ≈ 27; allow 5 sigma.
        let mut hits = [0usize; 40];
        for seed in 0..4000 {
            for i in subsample(40, 10, seed) {
                hits[i] += 1;
            }
        }
        for h in hits {
            assert!((h as f64 - 1000.0).abs() < 5.0 * 27.4, "{hits:?}");
        }
    }

    #[test]
    fn c_transform_is_the_brute_force_minimum_and_feasible() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.5]];
        let u = [0.3, -1.0, 2.0];
        let t = [[0.5, 0.5, 0.0], [3.0, -1.0, 2.0], [0.0, 2.0, 0.5]];
        let v = c_transform(&p, &u, &t);
        for (k, tk) in t.iter().enumerate() {
            let brute = p
                .iter()
                .zip(&u)
                .map(|(pi, ui)| squared_distance(pi, tk) - ui)
                .fold(f64::INFINITY, f64::min);
            assert!((v[k] - brute).abs() < 1e-14, "{} vs {brute}", v[k]);
            for (pi, ui) in p.iter().zip(&u) {
                assert!(ui + v[k] <= squared_distance(pi, tk) + 1e-14);
            }
        }
        assert_eq!(c_transform(&[], &[], &t), vec![0.0; 3]);
    }
}
