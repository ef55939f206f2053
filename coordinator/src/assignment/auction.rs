//! Near-optimal goal prices for the square (`M = N`) assignment by the
//! ε-scaling forward auction (Bertsekas 1988, "The auction algorithm: a
//! distributed relaxation method for the assignment problem", Annals of
//! Operations Research 14; Bertsekas & Eckstein 1988, "Dual coordinate
//! step methods for linear network flow problems", Math. Programming 42,
//! for ε-scaling), with every bid evaluated over **all** goals by a
//! price-weighted k-d tree query instead of a candidate list.
//!
//! # Why
//!
//! The sparse solver of [`super`] is fast when each robot's optimal goal
//! is among its `k` goals of smallest reduced cost `c_ij - v_j`. From zero
//! duals those are its nearest goals, which is wrong whenever the transport
//! is long-range and not affine (a rotated formation, whose optimal map is
//! not the rotation but the gradient of a convex function, Brenier 1991;
//! independent clustered clouds): the certificate then adds wrong pairs
//! round after round while the dual prices crawl across the cloud. The
//! auction moves the prices across the cloud directly: a bid looks at all
//! goals at once.
//!
//! # What
//!
//! Prices `p_j >= 0`, robot `i`'s value of goal `j` is `c_ij + p_j`
//! (to be minimised). A free robot finds its best goal `j1` and the two
//! smallest values `w1 <= w2` (a 2-nearest weighted query), takes `j1`,
//! displacing its holder, and raises `p_j1` by `w2 - w1 + ε`. Every assigned
//! robot then holds a goal within `ε` of its best value (ε-complementary
//! slackness), so the assignment costs at most `OPT + N ε` and the prices,
//! as column duals `v = -p`, are within `ε` per row of dual optimality.
//! ε-scaling runs phases `ε_0 > ε_0/θ > ...`; a phase keeps the previous
//! prices and the robots still within the new `ε` of their best value.
//!
//! # Coarse to fine
//!
//! From zero prices the first phases must move prices across the whole
//! cloud (`ε_0 ~ D²`). Above [`AuctionConfig::coarse_min_robots`], the
//! auction first runs on `N / r` random starts and goals (recursively),
//! and its row values `u_i = c_iφ(i) + p_φ(i)` are prolonged to all goals
//! by the c-transform, `p(g) = max_i (u_i - |s_i - g|²)` (the multiscale
//! strategy of Mérigot 2011 and Schmitzer 2016, see [`super::multiscale`]);
//! the fine auction then starts at `ε_0` = a few fine point spacings²
//! and only corrects the coarse level's sampling noise.
//!
//! The result is only a warm start: the caller's sparse solve from
//! `v = -p` and its certificate over all pairs decide optimality.

use super::kd_tree::{squared_distance, KdTree};
use super::multiscale::{c_transform, subsample};

/// Tuning of [`auction_prices`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AuctionConfig {
    /// ε-scaling factor `θ > 1`: `ε_{k+1} = ε_k / θ`.
    pub scaling: f64,
    /// Final `ε` as a fraction of the squared mean point spacing
    /// `D² N^{-2/3}` (`D` the diameter of the bounding box of both clouds).
    pub final_fraction: f64,
    /// Bids allowed per robot and phase before the phase is cut short (a
    /// bound on the work on degenerate inputs; the prices stay valid).
    pub max_bids_per_robot: usize,
    /// Smallest `N` solved through a coarse level (see the module
    /// documentation); 0 or below 2 · `coarse_ratio`: never.
    pub coarse_min_robots: usize,
    /// Coarsening ratio `r` of that level (at least 2).
    pub coarse_ratio: usize,
    /// Starting `ε` of a fine level after a coarse one, as a multiple of
    /// the squared mean point spacing `D² N^{-2/3}`.
    pub warm_start_fraction: f64,
    /// Refit the linear lower models of the prices that prune the bid
    /// queries ([`KdTree::fit_linear_bounds`]) at every phase (otherwise
    /// they are those of the initial prices, still valid since prices
    /// only rise).
    pub linear_bounds: bool,
}

impl Default for AuctionConfig {
    fn default() -> Self {
        AuctionConfig {
            scaling: 4.0,
            final_fraction: 0.005,
            max_bids_per_robot: 64,
            coarse_min_robots: 4000,
            coarse_ratio: 8,
            warm_start_fraction: 1.0,
            linear_bounds: false,
        }
    }
}

/// Outcome of [`auction_prices`].
#[derive(Debug, Clone, PartialEq)]
pub struct AuctionPrices {
    /// Goal prices `p_j >= 0` (column duals `v_j = -p_j`), m².
    pub prices: Vec<f64>,
    /// Goal of each robot at the end of the last phase.
    pub goal_of: Vec<usize>,
    /// ε of the last phase, m².
    pub epsilon: f64,
    /// Phases run.
    pub phases: usize,
    /// Bids made (all levels).
    pub bids: usize,
    /// Coarse levels solved first.
    pub coarse_levels: usize,
    /// Whether every phase ended with every robot assigned (not cut short).
    pub complete: bool,
}

/// Seeds of the coarse-level subsets (any fixed values).
const SEED_STARTS: u64 = 0xA0C7_0001;
const SEED_GOALS: u64 = 0xA0C7_0002;

/// ε-scaling forward auction for `starts.len() == goals.len() = N > 0`
/// finite points (checked by the callers), through coarse levels when `N`
/// is large. See the module documentation.
pub fn auction_prices(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AuctionConfig,
) -> AuctionPrices {
    let n = starts.len();
    let r = config.coarse_ratio.max(2);
    if config.coarse_min_robots == 0 || n < config.coarse_min_robots.max(2 * r) {
        return auction_from(starts, goals, config, vec![0.0; goals.len()], None);
    }
    let seed = n as u64;
    let nc = n / r;
    let cs: Vec<[f64; 3]> = subsample(n, nc, SEED_STARTS ^ seed)
        .into_iter()
        .map(|i| starts[i])
        .collect();
    let cg: Vec<[f64; 3]> = subsample(goals.len(), nc, SEED_GOALS ^ seed)
        .into_iter()
        .map(|j| goals[j])
        .collect();
    let coarse = auction_prices(&cs, &cg, config);
    // Row values of the coarse level (within its ε of the best ones), then
    // p(g) = -v(g) with v the c-transform, shifted to be >= 0.
    let u: Vec<f64> = coarse
        .goal_of
        .iter()
        .enumerate()
        .map(|(i, &j)| {
            if j == usize::MAX {
                0.0
            } else {
                squared_distance(&cs[i], &cg[j]) + coarse.prices[j]
            }
        })
        .collect();
    let v = c_transform(&cs, &u, goals);
    let v_max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let prices: Vec<f64> = v.iter().map(|&x| (v_max - x).max(0.0)).collect();
    let mut fine = auction_from(
        starts,
        goals,
        config,
        prices,
        Some(config.warm_start_fraction),
    );
    fine.bids += coarse.bids;
    fine.coarse_levels = coarse.coarse_levels + 1;
    fine
}

/// The auction from `prices` (`>= 0`): ε-scaling from `ε_0 = D² / θ`, or,
/// with `warm = Some(f)`, from `f` squared mean point spacings.
fn auction_from(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AuctionConfig,
    mut prices: Vec<f64>,
    warm: Option<f64>,
) -> AuctionPrices {
    let n = starts.len();
    let mut goal_of = vec![usize::MAX; n];
    let mut robot_of = vec![usize::MAX; goals.len()];
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in starts.iter().chain(goals) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let diameter2 = squared_distance(&lo, &hi);
    let theta = config.scaling.max(1.5);
    let spacing2 = diameter2 * (n as f64).powf(-2.0 / 3.0);
    let eps_final = (config.final_fraction * spacing2).max(f64::MIN_POSITIVE);
    let mut eps = match warm {
        Some(f) => f * spacing2,
        None => diameter2 / theta,
    }
    .max(eps_final);
    let mut tree = KdTree::new(goals);
    tree.set_weights(&prices);
    let mut free: Vec<usize> = Vec::with_capacity(n);
    let mut phases = 0;
    let mut bids = 0;
    let mut complete = true;
    loop {
        phases += 1;
        // Keep the robots within ε of their best value; free the others.
        if config.linear_bounds {
            tree.fit_linear_bounds();
        }
        free.clear();
        for (i, s) in starts.iter().enumerate() {
            let j = goal_of[i];
            if j == usize::MAX {
                free.push(i);
                continue;
            }
            let own = squared_distance(s, &goals[j]) + prices[j];
            let best = tree.weighted_two_nearest(s)[0].1.min(own);
            if own > best + eps {
                goal_of[i] = usize::MAX;
                robot_of[j] = usize::MAX;
                free.push(i);
            }
        }
        let mut budget = config.max_bids_per_robot.max(1) * n;
        while let Some(i) = free.pop() {
            if budget == 0 {
                free.push(i);
                break;
            }
            budget -= 1;
            bids += 1;
            let [(j1, w1), (_, w2)] = tree.weighted_two_nearest(&starts[i]);
            if j1 == u32::MAX {
                break;
            }
            let w2 = if w2.is_finite() { w2 } else { w1 };
            let j1 = j1 as usize;
            prices[j1] += (w2 - w1) + eps;
            tree.set_weight(j1, prices[j1]);
            let previous = robot_of[j1];
            if previous != usize::MAX {
                goal_of[previous] = usize::MAX;
                free.push(previous);
            }
            robot_of[j1] = i;
            goal_of[i] = j1;
        }
        if !free.is_empty() {
            complete = false;
            break;
        }
        if eps <= eps_final {
            break;
        }
        eps = (eps / theta).max(eps_final);
    }
    AuctionPrices {
        prices,
        goal_of,
        epsilon: eps,
        phases,
        bids,
        coarse_levels: 0,
        complete,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut state = seed;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..n).map(|_| [next(), next(), next()]).collect()
    }

    #[test]
    fn auction_ends_in_epsilon_complementary_slackness() {
        let through_coarse = AuctionConfig {
            coarse_min_robots: 100,
            coarse_ratio: 3,
            ..AuctionConfig::default()
        };
        for seed in 0..4 {
            let s = cloud(300, 2 * seed + 1);
            let g = cloud(300, 2 * seed + 2);
            let b = auction_prices(&s, &g, &through_coarse);
            assert!(b.complete && b.coarse_levels >= 1, "{b:?}");
            check_epsilon_cs(&s, &g, &b);
            let linear = AuctionConfig {
                linear_bounds: true,
                ..through_coarse
            };
            let l = auction_prices(&s, &g, &linear);
            assert!(l.complete, "{l:?}");
            check_epsilon_cs(&s, &g, &l);
            let a = auction_prices(&s, &g, &AuctionConfig::default());
            assert!(a.complete && a.phases > 1 && a.coarse_levels == 0);
            check_epsilon_cs(&s, &g, &a);
        }
    }

    fn check_epsilon_cs(s: &[[f64; 3]], g: &[[f64; 3]], a: &AuctionPrices) {
        {
            // A permutation.
            let mut seen = vec![false; g.len()];
            for &j in &a.goal_of {
                assert!(!seen[j]);
                seen[j] = true;
            }
            // Every robot holds a goal within ε of its best value
            // (brute force over all goals), up to rounding.
            for (i, si) in s.iter().enumerate() {
                let own = squared_distance(si, &g[a.goal_of[i]]) + a.prices[a.goal_of[i]];
                let best = g
                    .iter()
                    .zip(&a.prices)
                    .map(|(gj, p)| squared_distance(si, gj) + p)
                    .fold(f64::INFINITY, f64::min);
                assert!(own <= best + a.epsilon * (1.0 + 1e-9), "{own} vs {best}");
            }
        }
    }
}
