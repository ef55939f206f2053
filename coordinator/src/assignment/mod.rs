//! Exact minimum-cost rectangular assignment on squared Euclidean costs
//! (the assignment step of centralized CAPT, Turpin, Michael & Kumar 2014,
//! IJRR 33(1), the centralized C-CAPT): `N` robots, `M >= N` goals, points in 3-D (2-D
//! inputs have z = 0).
//!
//! Method ([`solve_assignment`]):
//!
//! 0. for large square problems (`M = N >= multiscale_min_robots`) whose
//!    first zero-dual certificate round finds more than
//!    `multiscale_trigger · N` robots with a better goal (long-range
//!    transport: rotations, independent clusters), initial column duals
//!    `v = -p` from the ε-scaling auction over all goals ([`auction`],
//!    Bertsekas 1988, coarse to fine), or optionally from a coarse level of
//!    the same problem on `N / r` random starts and goals, its duals
//!    prolonged by the c-transform ([`multiscale`]); otherwise `v = 0`;
//! 1. candidate pairs = the `k` goals of each robot of smallest reduced cost
//!    `c_ij - v_j` (its nearest goals when `v = 0`), the robots of smallest
//!    `c_ij - u_i` of each goal, and a greedy matching of each robot to its
//!    cheapest free goal (so the candidate graph has a perfect matching)
//!    ([`kd_tree`], weighted queries);
//! 2. solve the sparse problem: greedy start, augmenting row reduction and
//!    shortest augmenting paths ([`sparse_shortest_augmenting_path`]); as a
//!    safety net, rows whose search finds no free goal get twice as many
//!    candidates (in reduced cost for the current duals);
//! 3. certify optimality over **all** `N x M` pairs with the LP dual
//!    ([`dual_certificate`]); add violating pairs and re-solve (warm-started
//!    for `M = N`, from zero duals for `M > N`) until none remain.
//!
//! Small problems (`N·M <= AssignmentConfig::dense_max_pairs`) go to the
//! dense solver ([`jonker_volgenant`]), which is also the test oracle; its
//! result is certified the same way.
//!
//! Tolerances are relative (scale- and translation-invariant): reduced
//! costs are compared relative to the magnitude of the numbers compared
//! ([`dual_certificate::EDGE_RELATIVE_EPS`] = 1e-12), and the optimality gap
//! relative to the cost ([`dual_certificate::GAP_RELATIVE_EPS`] = 1e-9), see
//! [`dual_certificate::CertificateRound::certified`].

pub mod auction;
pub mod dual_certificate;
pub mod gaussian_transport_map;
pub mod jonker_volgenant;
pub mod kd_tree;
pub mod multiscale;
pub mod sparse_shortest_augmenting_path;

use dual_certificate::{certify, CertificateRound};
use kd_tree::{squared_distance, KdTree};
use sparse_shortest_augmenting_path::{SparseSap, NONE};

/// Tuning of [`solve_assignment`].
#[derive(Debug, Clone, PartialEq)]
pub struct AssignmentConfig {
    /// Initial candidate goals per robot (its nearest goals).
    pub k_nearest: usize,
    /// The same for planar instances (all points in an axis-aligned plane,
    /// e.g. z = 0): 2-D optimal transport is longer-range, so more
    /// candidates pay off (measured: 2-D N = 10000, 1.8 s instead of 3.5 s).
    pub k_nearest_planar: usize,
    /// Initial candidate robots per goal (its nearest robots; used when
    /// `M <= 4N`).
    pub k_reverse: usize,
    /// Augmenting-row-reduction passes before the shortest paths.
    pub row_reduction_passes: usize,
    /// Problems with at most this many pairs use the dense solver.
    pub dense_max_pairs: usize,
    /// Cap on certification rounds (each adds at least one pair).
    pub max_rounds: usize,
    /// Violating pairs added per robot and round.
    pub max_added_per_row: usize,
    /// For `M = N`, solve on centred clouds (same optimum, better
    /// candidates when goals are far from starts).
    pub center_square: bool,
    /// For `M = N`, solve on clouds aligned by the Gaussian optimal
    /// transport map of their moments ([`gaussian_transport_map`]: same
    /// optimum; a formation stretched, shrunk or moved becomes its own
    /// start formation), then certify in the original coordinates.
    /// Implies centring.
    pub align_square: bool,
    /// Coarsening ratio `r` of the coarse-to-fine initial duals
    /// ([`multiscale`], `M = N` only): the coarse level has `N / r` robots
    /// and goals. Below 2, no coarse level.
    pub multiscale_ratio: usize,
    /// Smallest `N` solved through a coarse level (smaller square problems
    /// start from zero duals).
    pub multiscale_min_robots: usize,
    /// Fraction of the robots: a square solve from zero duals whose first
    /// certificate round finds more robots than this with a better goal
    /// restarts from coarse-level duals. 0: always start from the coarse
    /// level.
    pub multiscale_trigger: f64,
    /// Initial column duals of large square problems from the ε-scaling
    /// auction over all goals ([`auction`]) instead of a coarse level
    /// (same size and trigger rules as the coarse level:
    /// `multiscale_min_robots`, `multiscale_trigger`).
    pub auction: bool,
    /// Tuning of that auction.
    pub auction_config: auction::AuctionConfig,
}

impl Default for AssignmentConfig {
    fn default() -> Self {
        AssignmentConfig {
            k_nearest: 8,
            k_nearest_planar: 16,
            k_reverse: 8,
            row_reduction_passes: 2,
            dense_max_pairs: 4096,
            max_rounds: 200,
            max_added_per_row: 16,
            center_square: true,
            align_square: true,
            multiscale_ratio: 0,
            multiscale_min_robots: 1500,
            multiscale_trigger: 0.1,
            auction: true,
            auction_config: auction::AuctionConfig::default(),
        }
    }
}

/// Which solver produced the assignment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverKind {
    /// Dense shortest augmenting path over all pairs.
    Dense,
    /// Sparse candidates with dual certificate rounds.
    Sparse,
}

/// Outcome of the optimality certificate.
#[derive(Debug, Clone, PartialEq)]
pub struct Certificate {
    /// Whether the dual certificate proves optimality over all pairs
    /// (within the documented tolerances).
    pub certified: bool,
    /// Certification passes over all pairs.
    pub rounds: usize,
    /// Candidate pairs added by the certificate (violators).
    pub pairs_added: usize,
    /// Candidate pairs at the end (initial k-nearest, expansions, added).
    pub candidate_pairs: usize,
    /// Largest violation `(c_iφ + p_φ) - min_j (c_ij + p_j)` of the last
    /// pass, m² (≤ edge tolerance when certified).
    pub max_violation: f64,
    /// Dual lower bound on the optimum, m².
    pub lower_bound: f64,
    /// Primal cost minus lower bound, m².
    pub gap: f64,
    /// Solver used.
    pub solver: SolverKind,
    /// Dijkstra searches run by the sparse solver.
    pub searches: usize,
    /// Columns scanned by those searches.
    pub scanned_columns: usize,
    /// Coarse levels solved for the initial duals ([`multiscale`]; 0: the
    /// solve started from zero duals).
    pub coarse_levels: usize,
    /// Bids of the auction behind the initial duals ([`auction`]; 0: no
    /// auction).
    pub auction_bids: usize,
}

/// An optimal assignment.
#[derive(Debug, Clone, PartialEq)]
pub struct Assignment {
    /// Goal index of each robot, all distinct.
    pub goal_of: Vec<usize>,
    /// Sum of squared start-goal distances, m².
    pub cost: f64,
    /// Optimality certificate.
    pub certificate: Certificate,
}

/// Invalid assignment input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssignmentError {
    #[error("{goals} goals for {robots} robots: need at least as many goals as robots")]
    TooFewGoals { robots: usize, goals: usize },
    #[error("{which}[{index}] is not finite")]
    NonFinite { which: &'static str, index: usize },
    #[error("more than {limit} points is not supported")]
    TooLarge { limit: usize },
    #[error("{which}[{index}] has a coordinate beyond ±1e100 m")]
    OutOfRange { which: &'static str, index: usize },
    #[error("the sparse solver found no perfect matching (internal error)")]
    NoPerfectMatching,
}

/// Largest accepted coordinate magnitude, m: keeps every squared distance
/// (and sums of N of them) finite.
pub const MAX_COORDINATE_M: f64 = 1e100;

fn check_finite(points: &[[f64; 3]], which: &'static str) -> Result<(), AssignmentError> {
    if let Some(index) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(AssignmentError::NonFinite { which, index });
    }
    match points
        .iter()
        .position(|p| !p.iter().all(|x| x.abs() <= MAX_COORDINATE_M))
    {
        Some(index) => Err(AssignmentError::OutOfRange { which, index }),
        None => Ok(()),
    }
}

/// Whether all points lie in one axis-aligned plane (zero extent along
/// some axis).
fn is_axis_planar(a: &[[f64; 3]], b: &[[f64; 3]]) -> bool {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in a.iter().chain(b) {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (0..3).any(|k| hi[k] - lo[k] <= 0.0)
}

/// Minimum of `Σ_i |starts_i - goals_φ(i)|²` over injective `φ`, with an
/// optimality certificate over all pairs.
pub fn solve_assignment(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
) -> Result<Assignment, AssignmentError> {
    let (n, m) = (starts.len(), goals.len());
    if m < n {
        return Err(AssignmentError::TooFewGoals {
            robots: n,
            goals: m,
        });
    }
    if m >= NONE as usize {
        return Err(AssignmentError::TooLarge {
            limit: NONE as usize - 1,
        });
    }
    check_finite(starts, "starts")?;
    check_finite(goals, "goals")?;
    if n == m && n > 0 && config.align_square {
        if let Some(a) = solve_aligned(starts, goals, config)? {
            return Ok(a);
        }
        // Not certified in the original coordinates (rounding of the
        // alignment on extreme inputs): solve them directly.
    }
    if n == m && n > 0 && (config.center_square || config.align_square) {
        // M = N: Σ_i |(s_i - a) - (g_φ(i) - b)|² differs from the original
        // cost by a constant for every φ (the cross terms sum over all rows
        // and all columns), so centring both clouds (a, b their centroids)
        // keeps the optimum and makes nearest-goal candidates meaningful
        // when the goal formation is far from the start formation.
        let centred = |p: &[[f64; 3]]| -> Vec<[f64; 3]> {
            let mut c = [0.0; 3];
            for q in p {
                for k in 0..3 {
                    c[k] += q[k] / p.len() as f64;
                }
            }
            p.iter()
                .map(|q| [q[0] - c[0], q[1] - c[1], q[2] - c[2]])
                .collect()
        };
        let (cs, cg) = (centred(starts), centred(goals));
        let (mut a, _) = solve_checked(&cs, &cg, config)?;
        let cost: f64 = a
            .goal_of
            .iter()
            .enumerate()
            .map(|(i, &j)| squared_distance(&starts[i], &goals[j]))
            .sum();
        a.certificate.lower_bound += cost - a.cost;
        a.cost = cost;
        return Ok(a);
    }
    solve_checked(starts, goals, config).map(|(a, _)| a)
}

/// Square problem on the clouds aligned by [`gaussian_transport_map::align`]
/// (same optimal assignments), certified afterwards in the original
/// coordinates with the duals carried over (`v_j = v'_j - β_j`, see
/// below). `None` when that final certificate fails.
fn solve_aligned(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
) -> Result<Option<Assignment>, AssignmentError> {
    let (s2, g2) = gaussian_transport_map::align(starts, goals);
    let (mut a, v2) = solve_checked(&s2, &g2, config)?;
    if !a.certificate.certified {
        return Ok(None);
    }
    // c'_ij = c_ij + α_i + β_j + const with, for the goal means m_g and
    // start means m_s, α_i = |s'_i|² - |s_i|² + 2 s_i·m_g and
    // β_j = |g'_j|² - |g_j|² + 2 m_s·g_j (expand both squares; s'_i·g'_j =
    // (s_i - m_s)·(g_j - m_g)). So u_i + v_j <= c_ij with v_j = v'_j - β_j.
    let n = starts.len() as f64;
    let ms: [f64; 3] = std::array::from_fn(|k| starts.iter().map(|p| p[k]).sum::<f64>() / n);
    let norm2 = |p: &[f64; 3]| p[0] * p[0] + p[1] * p[1] + p[2] * p[2];
    let v: Vec<f64> = goals
        .iter()
        .zip(&g2)
        .zip(&v2)
        .map(|((g, gp), &vp)| {
            let beta = norm2(gp) - norm2(g) + 2.0 * (ms[0] * g[0] + ms[1] * g[1] + ms[2] * g[2]);
            vp - beta
        })
        .collect();
    let mut tree = KdTree::new(goals);
    let round = certify(starts, goals, &mut tree, &a.goal_of, &v, 1);
    if !round.certified() {
        return Ok(None);
    }
    a.cost = round.primal;
    a.certificate.rounds += 1;
    a.certificate.max_violation = round.max_violation;
    a.certificate.lower_bound = round.lower_bound;
    a.certificate.gap = round.gap();
    Ok(Some(a))
}

/// Warm-start column duals of a square problem: from the auction
/// ([`auction`]) or a coarse level ([`coarse_goal_duals`]).
fn initial_goal_duals(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
) -> Result<WarmDuals, AssignmentError> {
    if config.auction {
        let a = auction::auction_prices(starts, goals, &config.auction_config);
        return Ok(WarmDuals {
            v: a.prices.iter().map(|&p| -p).collect(),
            coarse_levels: a.coarse_levels,
            auction_bids: a.bids,
        });
    }
    let (v, coarse_levels) = coarse_goal_duals(starts, goals, config)?;
    Ok(WarmDuals {
        v,
        coarse_levels,
        auction_bids: 0,
    })
}

/// Initial column duals and where they came from.
struct WarmDuals {
    v: Vec<f64>,
    coarse_levels: usize,
    auction_bids: usize,
}

/// Seeds of the coarse-level subsets (any fixed values).
const COARSE_SEED_STARTS: u64 = 0x5EED_0001;
const COARSE_SEED_GOALS: u64 = 0x5EED_0002;

/// Initial column duals for a square problem from a coarse level
/// ([`multiscale`]): solve `N / r` random starts against `N / r` random
/// goals, then prolong the coarse row duals to every goal by the
/// c-transform. Returns the duals and the number of coarse levels used.
fn coarse_goal_duals(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
) -> Result<(Vec<f64>, usize), AssignmentError> {
    let n = starts.len();
    let nc = n / config.multiscale_ratio.max(2);
    let seed = n as u64;
    let cs: Vec<[f64; 3]> = multiscale::subsample(n, nc, COARSE_SEED_STARTS ^ seed)
        .into_iter()
        .map(|i| starts[i])
        .collect();
    let cg: Vec<[f64; 3]> = multiscale::subsample(goals.len(), nc, COARSE_SEED_GOALS ^ seed)
        .into_iter()
        .map(|j| goals[j])
        .collect();
    let (coarse, v) = solve_checked(&cs, &cg, config)?;
    // Row duals of the coarse optimum (tight on its matched pairs).
    let u: Vec<f64> = coarse
        .goal_of
        .iter()
        .enumerate()
        .map(|(i, &j)| squared_distance(&cs[i], &cg[j]) - v[j])
        .collect();
    Ok((
        multiscale::c_transform(&cs, &u, goals),
        coarse.certificate.coarse_levels + 1,
    ))
}

/// `max(shift - v_j, 0)` with `shift = max_j v_j` for square problems and 0
/// otherwise: the non-negative goal prices of the dual certificate.
fn prices_of(v: &[f64], square: bool) -> Vec<f64> {
    let shift = if square {
        v.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    } else {
        0.0
    };
    let shift = if shift.is_finite() { shift } else { 0.0 };
    v.iter().map(|&vj| (shift - vj).max(0.0)).collect()
}

/// The `k` goals of smallest `|s - g_j|² + prices_j` (the tree's weights),
/// as candidate edges `(j, |s - g_j|²)` in `buf`.
fn priced_candidates(
    tree: &KdTree,
    s: &[f64; 3],
    goals: &[[f64; 3]],
    k: usize,
    buf: &mut Vec<(u32, f64)>,
) {
    buf.clear();
    tree.weighted_k_nearest_below(s, k, f64::INFINITY, buf);
    for e in buf.iter_mut() {
        e.1 = squared_distance(s, &goals[e.0 as usize]);
    }
}

/// [`solve_assignment`] on validated input, without centring; also returns
/// the final column duals `v`.
fn solve_checked(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
) -> Result<(Assignment, Vec<f64>), AssignmentError> {
    let (n, m) = (starts.len(), goals.len());
    let mut tree = KdTree::new(goals);
    if n == 0 {
        let certificate = Certificate {
            certified: true,
            rounds: 0,
            pairs_added: 0,
            candidate_pairs: 0,
            max_violation: 0.0,
            lower_bound: 0.0,
            gap: 0.0,
            solver: SolverKind::Dense,
            searches: 0,
            scanned_columns: 0,
            coarse_levels: 0,
            auction_bids: 0,
        };
        let a = Assignment {
            goal_of: Vec::new(),
            cost: 0.0,
            certificate,
        };
        return Ok((a, vec![0.0; m]));
    }
    if n.saturating_mul(m) <= config.dense_max_pairs {
        let cost: Vec<f64> = starts
            .iter()
            .flat_map(|s| goals.iter().map(move |g| squared_distance(s, g)))
            .collect();
        // Shapes and finiteness were checked above.
        let dense =
            jonker_volgenant::solve_dense(n, m, &cost).map_err(|_| AssignmentError::NonFinite {
                which: "cost",
                index: 0,
            })?;
        let round = certify(starts, goals, &mut tree, &dense.row_to_col, &dense.v, 1);
        let gap = round.primal - round.lower_bound;
        let a = Assignment {
            goal_of: dense.row_to_col,
            cost: round.primal,
            certificate: Certificate {
                certified: round.certified(),
                rounds: 1,
                pairs_added: 0,
                candidate_pairs: n * m,
                max_violation: round.max_violation,
                lower_bound: round.lower_bound,
                gap,
                solver: SolverKind::Dense,
                searches: 0,
                scanned_columns: 0,
                coarse_levels: 0,
                auction_bids: 0,
            },
        };
        return Ok((a, dense.v));
    }

    // Initial column duals: zero, or from a coarse level for large square
    // problems, either at once (trigger 0) or when the first certificate
    // round of the zero-dual solve finds too many robots with better goals
    // (a robot's optimal goal is not among its nearest: long-range
    // transport).
    let warm = m == n
        && if config.auction {
            n >= config.multiscale_min_robots
        } else {
            config.multiscale_ratio >= 2
                && n >= config
                    .multiscale_min_robots
                    .max(2 * config.multiscale_ratio)
        };
    let mut probe = warm && config.multiscale_trigger > 0.0;
    let mut initial = if warm && !probe {
        Some(initial_goal_duals(starts, goals, config)?)
    } else {
        None
    };
    loop {
        if let Some(done) = solve_sparse(starts, goals, config, tree, initial.take(), probe)? {
            return Ok(done);
        }
        initial = Some(initial_goal_duals(starts, goals, config)?);
        probe = false;
        tree = KdTree::new(goals);
    }
}

/// The sparse solve of [`solve_checked`] from `initial` column duals (and
/// the number of coarse levels behind them), or zero duals. With `probe`,
/// returns `None` (give up) when the first certificate round finds more
/// than `multiscale_trigger · N` robots with a better goal.
fn solve_sparse(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    config: &AssignmentConfig,
    tree: KdTree,
    initial: Option<WarmDuals>,
    probe: bool,
) -> Result<Option<(Assignment, Vec<f64>)>, AssignmentError> {
    let (n, m) = (starts.len(), goals.len());
    let (initial_v, coarse_levels, auction_bids) = match initial {
        Some(w) => (Some(w.v), w.coarse_levels, w.auction_bids),
        None => (None, 0, 0),
    };
    let mut solve = SparseSolve::new(
        starts,
        goals,
        config,
        tree,
        initial_v.as_deref(),
        coarse_levels,
    );
    solve.auction_bids = auction_bids;
    let row_dual = solve.add_nearest_candidates();
    // Reverse candidates when goals are not much more numerous than robots.
    if config.k_reverse > 0 && m <= 4 * n {
        solve.add_reverse_candidates(&row_dual, initial_v.is_some());
    }
    solve.add_seed_edges();
    solve.start_matching();
    loop {
        solve.augment_widening()?;
        solve.rounds += 1;
        let (goal_of, round) = solve.certify_round();
        if probe
            && solve.rounds == 1
            && round.violators.len() as f64 > config.multiscale_trigger * n as f64
        {
            return Ok(None);
        }
        let done = round.violators.is_empty() || solve.rounds >= config.max_rounds;
        if done {
            return Ok(Some(solve.finish(goal_of, round)));
        }
        solve.add_violators(&round.violators);
    }
}

/// The state of one [`solve_sparse`]: the candidate graph, its matching
/// and duals, and the certificate rounds so far.
struct SparseSolve<'a> {
    starts: &'a [[f64; 3]],
    goals: &'a [[f64; 3]],
    config: &'a AssignmentConfig,
    /// The goals, weighted by their prices for the priced queries.
    tree: KdTree,
    sap: SparseSap,
    /// Candidate goals of each robot's nearest-goal query (doubled for
    /// stuck searches).
    k_row: Vec<usize>,
    /// Scratch candidate list.
    buf: Vec<(u32, f64)>,
    square: bool,
    /// Certificate rounds run.
    rounds: usize,
    /// Candidate pairs added by the certificate.
    pairs_added: usize,
    /// Coarse levels behind the initial duals.
    coarse_levels: usize,
    /// Auction bids behind the initial duals.
    auction_bids: usize,
}

impl<'a> SparseSolve<'a> {
    /// An empty candidate graph with the `initial_v` column duals (or zero
    /// duals), the goal tree weighted by the matching prices.
    fn new(
        starts: &'a [[f64; 3]],
        goals: &'a [[f64; 3]],
        config: &'a AssignmentConfig,
        mut tree: KdTree,
        initial_v: Option<&[f64]>,
        coarse_levels: usize,
    ) -> Self {
        let (n, m) = (starts.len(), goals.len());
        let mut sap = SparseSap::new(n, m);
        let k0 = if is_axis_planar(starts, goals) {
            config.k_nearest_planar
        } else {
            config.k_nearest
        }
        .clamp(1, m);
        let goal_prices = match initial_v {
            Some(v) => {
                sap.v.copy_from_slice(v);
                prices_of(v, true)
            }
            None => vec![0.0; m],
        };
        tree.set_weights(&goal_prices);
        SparseSolve {
            starts,
            goals,
            config,
            tree,
            sap,
            k_row: vec![k0; n],
            buf: Vec::new(),
            square: m == n,
            rounds: 0,
            pairs_added: 0,
            coarse_levels,
            auction_bids: 0,
        }
    }

    /// Candidates: the k goals of smallest reduced cost c_ij - v_j of each
    /// robot (the nearest goals when v = 0). Returns each robot's smallest
    /// reduced cost among them (its row dual).
    fn add_nearest_candidates(&mut self) -> Vec<f64> {
        let mut row_dual = vec![0.0; self.starts.len()];
        for (i, s) in self.starts.iter().enumerate() {
            priced_candidates(&self.tree, s, self.goals, self.k_row[i], &mut self.buf);
            row_dual[i] = self
                .buf
                .iter()
                .map(|&(j, c)| c - self.sap.v[j as usize])
                .fold(f64::INFINITY, f64::min);
            self.sap.add_edges(i, &self.buf);
        }
        row_dual
    }

    /// Reverse candidates: the robots of smallest reduced cost c_ij - u_i
    /// of each goal (`u` the `row_dual` when `warm`, else zero), so that no
    /// goal is left isolated.
    fn add_reverse_candidates(&mut self, row_dual: &[f64], warm: bool) {
        let n = self.starts.len();
        let mut start_tree = KdTree::new(self.starts);
        let row_prices = if warm {
            prices_of(row_dual, true)
        } else {
            vec![0.0; n]
        };
        start_tree.set_weights(&row_prices);
        let kr = self.config.k_reverse.min(n);
        for (j, g) in self.goals.iter().enumerate() {
            priced_candidates(&start_tree, g, self.starts, kr, &mut self.buf);
            for &(i, c) in &self.buf {
                self.sap.add_edges(i as usize, &[(j as u32, c)]);
            }
        }
    }

    /// Seed edges: a greedy matching of each robot to its free goal of
    /// smallest reduced cost, so that the candidate graph always has a
    /// perfect matching (no search gets stuck).
    fn add_seed_edges(&mut self) {
        for (i, s) in self.starts.iter().enumerate() {
            if let Some((j, _)) = self.tree.weighted_nearest(s) {
                self.sap
                    .add_edges(i, &[(j as u32, squared_distance(s, &self.goals[j]))]);
                self.tree.set_weight(j, f64::INFINITY);
            }
        }
    }

    /// Greedy start and augmenting row reduction.
    fn start_matching(&mut self) {
        self.sap.init_greedy();
        self.sap
            .augmenting_row_reduction(self.config.row_reduction_passes);
    }

    /// Forget the matching and duals and start again on the enlarged graph.
    fn restart_matching(&mut self) {
        self.sap.reset();
        self.start_matching();
    }

    /// Augment every free row. Safety net: widen the candidates of stuck
    /// searches (in reduced cost for the current duals) until all are
    /// matched.
    fn augment_widening(&mut self) -> Result<(), AssignmentError> {
        let m = self.goals.len();
        while let Err(stuck) = self.sap.augment_all() {
            let mut added = 0;
            self.tree.set_weights(&prices_of(&self.sap.v, self.square));
            for &r in &stuck {
                self.k_row[r] = (2 * self.k_row[r]).min(m);
                priced_candidates(
                    &self.tree,
                    &self.starts[r],
                    self.goals,
                    self.k_row[r],
                    &mut self.buf,
                );
                added += self.sap.add_edges(r, &self.buf);
            }
            if added == 0 {
                // Cannot happen with M >= N (a row with all M candidates
                // always reaches a free goal); never loop forever.
                return Err(AssignmentError::NoPerfectMatching);
            }
            if self.square {
                self.sap.repair(&stuck);
            } else {
                self.restart_matching();
            }
        }
        Ok(())
    }

    /// The current matching and its certificate over all pairs.
    fn certify_round(&mut self) -> (Vec<usize>, CertificateRound) {
        let goal_of: Vec<usize> = self.sap.row_to_col.iter().map(|&j| j as usize).collect();
        let round = certify(
            self.starts,
            self.goals,
            &mut self.tree,
            &goal_of,
            &self.sap.v,
            self.config.max_added_per_row.max(1),
        );
        (goal_of, round)
    }

    /// Add the certificate's violating pairs and re-solve the rows they
    /// belong to.
    fn add_violators(&mut self, violators: &[(usize, Vec<(u32, f64)>)]) {
        let mut rows = Vec::with_capacity(violators.len());
        for (r, edges) in violators {
            self.pairs_added += self.sap.add_edges(*r, edges);
            rows.push(*r);
        }
        if self.square {
            // Warm start: keep duals and the other rows' matches, release
            // the violated rows.
            self.sap.release(&rows);
        } else {
            // M > N: a warm start would have to raise the duals of freed
            // goals to 0 (cascading); re-solving the enlarged sparse problem
            // from zero duals is simpler and as fast in practice.
            self.restart_matching();
        }
    }

    /// The assignment of the last round, and the final column duals.
    fn finish(self, goal_of: Vec<usize>, round: CertificateRound) -> (Assignment, Vec<f64>) {
        let gap = round.primal - round.lower_bound;
        let a = Assignment {
            goal_of,
            cost: round.primal,
            certificate: Certificate {
                certified: round.certified(),
                rounds: self.rounds,
                pairs_added: self.pairs_added,
                candidate_pairs: self.sap.edge_count(),
                max_violation: round.max_violation,
                lower_bound: round.lower_bound,
                gap,
                solver: SolverKind::Sparse,
                searches: self.sap.searches,
                scanned_columns: self.sap.scans,
                coarse_levels: self.coarse_levels,
                auction_bids: self.auction_bids,
            },
        };
        (a, self.sap.v)
    }
}

#[cfg(test)]
mod tests;
