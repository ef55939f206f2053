//! Concurrent Assignment and Planning of Trajectories (centralized CAPT,
//! Turpin, Michael & Kumar, "CAPT: Concurrent assignment and planning of
//! trajectories for multiple robots", IJRR 33(1), 2014).
//!
//! `N` interchangeable robots at starts `s_i` and `M >= N` goals `g_j`:
//!
//! 1. the assignment `φ` minimises `Σ_i |s_i - g_φ(i)|²` (exact and
//!    certified, [`crate::assignment`]);
//! 2. every robot flies the synchronised straight line
//!    `x_i(t) = (1 - β(t)) s_i + β(t) g_φ(i)`, with the quintic time scaling
//!    `β(τ) = 10τ³ - 15τ⁴ + 6τ⁵`, `τ = t / T` (zero velocity and acceleration
//!    at both ends), all arriving at the common time `T`.
//!
//! **Separation assumption** (the paper's assumption on the problem statement,
//! under which its Theorem on C-CAPT guarantees a clearance of more than
//! `2R` between robots of radius `R` at all times): starts are pairwise at
//! least `2√2·R` apart and goals are pairwise at least `2√2·R` apart. This
//! is what [`SeparationAssumption`] checks (on all `M` goals, as the paper
//! states it; the weaker check on the assigned goals only, which the proof
//! actually uses, is reported beside it). The external contract words it as
//! "every start-goal distance at least 2·√2·R"; we implement the paper's
//! start-start / goal-goal condition, with `>=` (the contract's "at least";
//! the paper writes `>`). Independently of the assumption,
//! [`min_separation`] computes the exact smallest distance between robot
//! centres along the trajectories.
//!
//! Units: metres, seconds; costs in m².

use crate::assignment::kd_tree::{squared_distance, KdTree};
use crate::assignment::{solve_assignment, AssignmentConfig, AssignmentError, Certificate};

/// `2√2`: the separation factor of the CAPT assumption.
pub const SEPARATION_FACTOR: f64 = 2.0 * std::f64::consts::SQRT_2;

/// Peak of `dβ/dτ` for the quintic, at `τ = 1/2`: `30·(1/4)·(1/4) = 15/8`.
pub const QUINTIC_PEAK_RATE: f64 = 15.0 / 8.0;

/// Speed used for the duration when the request has no `v_max`, m/s.
pub const DEFAULT_SPEED_M_S: f64 = 1.0;

/// Default limit on the number of robots.
pub const DEFAULT_MAX_ROBOTS: usize = 100_000;

/// Default limit on the number of goals.
pub const DEFAULT_MAX_GOALS: usize = 200_000;

/// Limits and tuning of [`solve_with`].
#[derive(Debug, Clone, PartialEq)]
pub struct CaptConfig {
    /// Largest accepted `N`.
    pub max_robots: usize,
    /// Largest accepted `M`.
    pub max_goals: usize,
    /// Speed for the duration when `v_max` is `None`, m/s.
    pub default_speed_m_s: f64,
    /// Tuning of the assignment solver.
    pub assignment: AssignmentConfig,
}

impl Default for CaptConfig {
    fn default() -> Self {
        CaptConfig {
            max_robots: DEFAULT_MAX_ROBOTS,
            max_goals: DEFAULT_MAX_GOALS,
            default_speed_m_s: DEFAULT_SPEED_M_S,
            assignment: AssignmentConfig::default(),
        }
    }
}

/// Invalid CAPT request.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CaptError {
    #[error("{which}[{index}] has {len} coordinates, expected 2 or 3")]
    Dimension {
        which: &'static str,
        index: usize,
        len: usize,
    },
    #[error("{goals} goals for {robots} robots: need at least as many goals as robots")]
    TooFewGoals { robots: usize, goals: usize },
    #[error("{which}[{index}] has a non-finite coordinate")]
    NonFinite { which: &'static str, index: usize },
    #[error("{which}[{index}] has a coordinate beyond ±1e100 m")]
    OutOfRange { which: &'static str, index: usize },
    #[error("internal error: {0}")]
    Internal(String),
    #[error("radius must be a finite number > 0 m, got {0}")]
    InvalidRadius(f64),
    #[error("v_max must be a finite number > 0 m/s, got {0}")]
    InvalidSpeed(f64),
    #[error("request too large: {robots} robots and {goals} goals (limits {max_robots} and {max_goals})")]
    TooLarge {
        robots: usize,
        goals: usize,
        max_robots: usize,
        max_goals: usize,
    },
}

impl From<AssignmentError> for CaptError {
    fn from(e: AssignmentError) -> Self {
        match e {
            AssignmentError::TooFewGoals { robots, goals } => {
                CaptError::TooFewGoals { robots, goals }
            }
            AssignmentError::NonFinite { which, index } => CaptError::NonFinite { which, index },
            AssignmentError::TooLarge { limit } => CaptError::TooLarge {
                robots: 0,
                goals: limit + 1,
                max_robots: limit,
                max_goals: limit,
            },
            AssignmentError::OutOfRange { which, index } => CaptError::OutOfRange { which, index },
            AssignmentError::NoPerfectMatching => CaptError::Internal(e.to_string()),
        }
    }
}

/// Result of the separation-assumption check.
#[derive(Debug, Clone, PartialEq)]
pub struct SeparationAssumption {
    /// `2√2·R`, m.
    pub required_m: f64,
    /// Smallest distance between two starts (`+∞` for fewer than two), m.
    pub min_start_gap_m: f64,
    /// Smallest distance between two goals, all `M` (`+∞` below two), m.
    pub min_goal_gap_m: f64,
    /// Smallest distance between two assigned goals (`+∞` below two), m.
    pub min_assigned_goal_gap_m: f64,
    /// The paper's assumption: starts and all goals pairwise `>= 2√2·R`.
    pub holds: bool,
    /// The same on starts and assigned goals only (sufficient for the
    /// theorem, whose proof compares assigned pairs only).
    pub holds_for_assigned: bool,
}

/// A CAPT plan.
#[derive(Debug, Clone, PartialEq)]
pub struct CaptSolution {
    /// Goal index of each start, all distinct.
    pub assignment: Vec<usize>,
    /// `Σ_i |s_i - g_φ(i)|²`, m².
    pub cost: f64,
    /// Common arrival time `T`, s.
    pub duration_s: f64,
    /// Exact smallest centre-to-centre distance between any two robots at
    /// any time (`+∞` for fewer than two robots), m.
    pub min_separation_m: f64,
    /// The two robots that come that close (`None` below two robots).
    pub closest: Option<ClosestPair>,
    /// Whether the separation assumption of CAPT holds
    /// (`separation.holds`).
    pub safe: bool,
    /// Details of the separation check.
    pub separation: SeparationAssumption,
    /// Optimality certificate of the assignment.
    pub certificate: Certificate,
}

/// Quintic time scaling `β(τ) = 10τ³ - 15τ⁴ + 6τ⁵`, `τ` clamped to `[0, 1]`.
pub fn beta(tau: f64) -> f64 {
    let s = tau.clamp(0.0, 1.0);
    s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
}

/// `dβ/dτ = 30τ²(1 - τ)²` (0 outside `[0, 1]`).
pub fn beta_rate(tau: f64) -> f64 {
    if !(0.0..=1.0).contains(&tau) {
        return 0.0;
    }
    let a = tau * (1.0 - tau);
    30.0 * a * a
}

/// `d²β/dτ² = 60τ(1 - τ)(1 - 2τ)` (0 outside `[0, 1]`).
pub fn beta_accel(tau: f64) -> f64 {
    if !(0.0..=1.0).contains(&tau) {
        return 0.0;
    }
    60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
}

/// Shortest duration keeping the peak speed `15/8 · d / T` of a robot
/// travelling `max_distance_m` at or under `speed_m_s`, s.
pub fn duration_for(max_distance_m: f64, speed_m_s: f64) -> f64 {
    QUINTIC_PEAK_RATE * max_distance_m / speed_m_s
}

/// Position at time `t` (s) on the straight line from `start` to `goal`
/// with duration `duration_s` (before 0: start; after `T`: goal).
pub fn position(start: &[f64; 3], goal: &[f64; 3], t: f64, duration_s: f64) -> [f64; 3] {
    let b = if duration_s > 0.0 {
        beta(t / duration_s)
    } else if t < 0.0 {
        0.0
    } else {
        1.0
    };
    std::array::from_fn(|k| (1.0 - b) * start[k] + b * goal[k])
}

/// Velocity at time `t` (s), m/s.
pub fn velocity(start: &[f64; 3], goal: &[f64; 3], t: f64, duration_s: f64) -> [f64; 3] {
    if duration_s <= 0.0 {
        return [0.0; 3];
    }
    let r = beta_rate(t / duration_s) / duration_s;
    std::array::from_fn(|k| r * (goal[k] - start[k]))
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The pair of robots that come closest along synchronised straight lines.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClosestPair {
    /// Indices of the two robots (into the starts), `i < j`.
    pub i: usize,
    pub j: usize,
    /// Their smallest centre distance, m.
    pub distance_m: f64,
    /// Where along the lines it occurs: `β ∈ [0, 1]` (0 at the starts, 1
    /// at the goals; the time follows from the time scaling).
    pub beta: f64,
}

impl ClosestPair {
    fn new(a: usize, b: usize, distance_m: f64, beta: f64) -> Self {
        ClosestPair {
            i: a.min(b),
            j: a.max(b),
            distance_m,
            beta,
        }
    }
}

/// Exact minimum over time of the distance between robots `i` and `j` on
/// synchronised straight lines: `d(β) = (1-β)(s_i - s_j) + β(g_i - g_j)` is
/// affine in `β ∈ [0, 1]` (and `β(t)` covers `[0, 1]` monotonically), so the
/// minimum is the clamped projection `β* = clamp(-a·b / b·b, 0, 1)` with
/// `a = s_i - s_j`, `b = (g_i - g_j) - a`. Metres.
pub fn pair_min_distance(si: &[f64; 3], gi: &[f64; 3], sj: &[f64; 3], gj: &[f64; 3]) -> f64 {
    pair_closest(si, gi, sj, gj).0
}

/// [`pair_min_distance`] and the `β*` at which it occurs.
pub fn pair_closest(si: &[f64; 3], gi: &[f64; 3], sj: &[f64; 3], gj: &[f64; 3]) -> (f64, f64) {
    let a = sub(si, sj);
    let e = sub(gi, gj);
    let b = sub(&e, &a);
    let bb = dot(&b, &b);
    let beta = if bb > 0.0 {
        (-dot(&a, &b) / bb).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let d = [a[0] + beta * b[0], a[1] + beta * b[1], a[2] + beta * b[2]];
    (dot(&d, &d).sqrt(), beta)
}

/// Smallest distance between two points of the set (`+∞` below two), m.
/// O(n log n) with a k-d tree.
pub fn min_pairwise_gap(points: &[[f64; 3]]) -> f64 {
    closest_points(points).map_or(f64::INFINITY, |(_, _, d)| d)
}

/// The closest two points of the set and their distance, m (`None` below two).
pub fn closest_points(points: &[[f64; 3]]) -> Option<(usize, usize, f64)> {
    if points.len() < 2 {
        return None;
    }
    let tree = KdTree::new(points);
    points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| tree.nearest_excluding(p, i).map(|(j, d2)| (i, j, d2)))
        .min_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(i, j, d2)| (i.min(j), i.max(j), d2.sqrt()))
}

/// [`min_separation`] with the pair that attains it (`None` for fewer than
/// two robots).
pub fn closest_pair(starts: &[[f64; 3]], targets: &[[f64; 3]]) -> Option<ClosestPair> {
    let n = starts.len().min(targets.len());
    if n < 2 {
        return None;
    }
    let at_starts = closest_points(&starts[..n]).map(|(i, j, d)| ClosestPair::new(i, j, d, 0.0));
    let at_goals = closest_points(&targets[..n]).map(|(i, j, d)| ClosestPair::new(i, j, d, 1.0));
    let mut closest = match (at_starts, at_goals) {
        (Some(a), Some(b)) if b.distance_m < a.distance_m => b,
        (Some(a), _) => a,
        (None, b) => b?,
    };
    let mut best = closest.distance_m;
    let boxes: Vec<([f64; 3], [f64; 3])> = (0..n)
        .map(|i| {
            let lo = std::array::from_fn(|k| starts[i][k].min(targets[i][k]));
            let hi = std::array::from_fn(|k| starts[i][k].max(targets[i][k]));
            (lo, hi)
        })
        .collect();
    let mut axis = 0;
    let mut spread = f64::NEG_INFINITY;
    for k in 0..3 {
        let (lo, hi) = boxes
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |acc, b| {
                let c = 0.5 * (b.0[k] + b.1[k]);
                (acc.0.min(c), acc.1.max(c))
            });
        if hi - lo > spread {
            spread = hi - lo;
            axis = k;
        }
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| boxes[a].0[axis].total_cmp(&boxes[b].0[axis]));
    for (pos, &i) in order.iter().enumerate() {
        let (lo_i, hi_i) = &boxes[i];
        for &j in &order[pos + 1..] {
            let (lo_j, hi_j) = &boxes[j];
            if lo_j[axis] - hi_i[axis] > best {
                break;
            }
            let mut gap2 = 0.0;
            for k in 0..3 {
                let g = (lo_j[k] - hi_i[k]).max(lo_i[k] - hi_j[k]).max(0.0);
                gap2 += g * g;
            }
            if gap2 >= best * best {
                continue;
            }
            let (d, beta) = pair_closest(&starts[i], &targets[i], &starts[j], &targets[j]);
            if d < best {
                best = d;
                closest = ClosestPair::new(i, j, d, beta);
            }
        }
    }
    Some(closest)
}

/// Distance from each point to its nearest other point of the set (empty
/// below two points), m. O(n log n) with a k-d tree.
pub fn nearest_neighbour_distances(points: &[[f64; 3]]) -> Vec<f64> {
    if points.len() < 2 {
        return Vec::new();
    }
    let tree = KdTree::new(points);
    points
        .iter()
        .enumerate()
        .filter_map(|(i, p)| tree.nearest_excluding(p, i).map(|(_, d)| d.sqrt()))
        .collect()
}

/// Largest number of time slabs of [`min_separation`].
pub const MAX_SEPARATION_SLABS: usize = 256;

/// Largest grid extent, in cells per axis, of [`min_separation`] (beyond
/// it, the sweep over whole segments is used): far below 2^53, so cell
/// indices are exact integers.
const MAX_CELLS_PER_AXIS: f64 = 1e12;

/// [`min_separation`] by one sweep-and-prune over the bounding boxes of the
/// whole segments ([`closest_pair`]), never above the upper bound `best`:
/// exact, O(N log N + P) for P box pairs close along the sweep axis (O(N²)
/// when all segments overlap along it).
fn min_separation_sweep(starts: &[[f64; 3]], targets: &[[f64; 3]], best: f64) -> f64 {
    closest_pair(starts, targets).map_or(best, |c| c.distance_m.min(best))
}

/// Exact smallest distance between any two robots at any time along the
/// synchronised straight lines from `starts[i]` to `targets[i]` (`+∞` for
/// fewer than two robots), m.
///
/// Exact per pair ([`pair_min_distance`]). Pairs are pruned in time slabs:
/// all robots share the path parameter `β ∈ [0, 1]`, so `[0, 1]` is cut
/// into `K` slabs and, in each, robot `i` stays in the bounding box of its
/// sub-segment `s_i + β (g_i - s_i)`, `β` in the slab. Two robots can come
/// within `D` during a slab only if their boxes are within `D`; boxes are
/// binned in a uniform grid of cells of side (largest box side + `D`), so
/// only the 27 neighbouring cells are looked at. `D` is the best distance
/// so far, initialised with the closest pair of starts and of targets.
/// `K = ⌈longest move / median nearest-neighbour distance of the starts⌉`
/// (at most [`MAX_SEPARATION_SLABS`]) makes the boxes about as small as the
/// spacing, so each robot meets O(1) others per slab: O(K·N log N) overall
/// for CAPT plans (formation changes included, where every robot moves far
/// compared with the spacing), where a single sweep over whole segments was
/// O(N²).
pub fn min_separation(starts: &[[f64; 3]], targets: &[[f64; 3]]) -> f64 {
    let n = starts.len().min(targets.len());
    if n < 2 {
        return f64::INFINITY;
    }
    let (starts, targets) = (&starts[..n], &targets[..n]);
    let mut nn = nearest_neighbour_distances(starts);
    let mut best = nn
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .min(min_pairwise_gap(targets));
    let moves: Vec<[f64; 3]> = (0..n).map(|i| sub(&targets[i], &starts[i])).collect();
    let longest = moves.iter().map(|d| dot(d, d)).fold(0.0, f64::max).sqrt();
    if best <= 0.0 || longest <= 0.0 || !longest.is_finite() {
        return best;
    }
    let mid = nn.len() / 2;
    let (_, median, _) = nn.select_nth_unstable_by(mid, f64::total_cmp);
    let spacing = median.max(best);
    let slabs = ((longest / spacing).ceil() as usize).clamp(1, MAX_SEPARATION_SLABS);
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut lo = vec![[0.0; 3]; n];
    let mut hi = vec![[0.0; 3]; n];
    let mut cell = vec![[0i64; 3]; n];
    for k in 0..slabs {
        let (b0, b1) = (k as f64 / slabs as f64, (k + 1) as f64 / slabs as f64);
        let mut side: f64 = 0.0;
        let mut origin = [f64::INFINITY; 3];
        for i in 0..n {
            for a in 0..3 {
                let p0 = starts[i][a] + b0 * moves[i][a];
                let p1 = starts[i][a] + b1 * moves[i][a];
                lo[i][a] = p0.min(p1);
                hi[i][a] = p0.max(p1);
                side = side.max(hi[i][a] - lo[i][a]);
                origin[a] = origin[a].min(lo[i][a]);
            }
        }
        // Boxes within `best` of each other have their low corners in the
        // same or adjacent cells (box sides <= `side`).
        let size = side + best;
        let mut cells_per_axis: f64 = 0.0;
        for h in hi.iter().take(n) {
            for a in 0..3 {
                cells_per_axis = cells_per_axis.max((h[a] - origin[a]) / size);
            }
        }
        if cells_per_axis.is_nan() || cells_per_axis >= MAX_CELLS_PER_AXIS {
            // Extreme spreads (far-apart groups with tiny gaps): cell
            // indices would lose integer precision.
            return min_separation_sweep(starts, targets, best);
        }
        for i in 0..n {
            cell[i] = std::array::from_fn(|a| ((lo[i][a] - origin[a]) / size).floor() as i64);
        }
        // Nearly sorted from the previous slab: a stable (run-adaptive) sort.
        order.sort_by_key(|&i| cell[i as usize]);
        let key = |p: usize| cell[order[p] as usize];
        // For each of the 9 neighbouring columns (dx, dy), the range of
        // sorted positions with cells (x+dx, y+dy, z-1 ..= z+1); both ends
        // only move forward as the position advances.
        let mut from = [0usize; 9];
        let mut to = [0usize; 9];
        for p in 0..n {
            let c = key(p);
            let i = order[p] as usize;
            for (col, (f, t)) in from.iter_mut().zip(to.iter_mut()).enumerate() {
                let dx = (col / 3) as i64 - 1;
                let dy = (col % 3) as i64 - 1;
                let first = [
                    c[0].saturating_add(dx),
                    c[1].saturating_add(dy),
                    c[2].saturating_sub(1),
                ];
                let last = [first[0], first[1], c[2].saturating_add(1)];
                while *f < n && key(*f) < first {
                    *f += 1;
                }
                if *t < *f {
                    *t = *f;
                }
                while *t < n && key(*t) <= last {
                    *t += 1;
                }
                // an empty range when the window starts past its end
                let window = (*f).max(p + 1)..*t;
                for &oj in order.get(window).unwrap_or(&[]) {
                    let j = oj as usize;
                    let mut gap2 = 0.0;
                    for a in 0..3 {
                        let g = (lo[j][a] - hi[i][a]).max(lo[i][a] - hi[j][a]).max(0.0);
                        gap2 += g * g;
                    }
                    if gap2 >= best * best {
                        continue;
                    }
                    let d = pair_min_distance(&starts[i], &targets[i], &starts[j], &targets[j]);
                    if d < best {
                        best = d;
                    }
                }
            }
        }
    }
    best
}

/// The CAPT separation assumption for radius `radius` (m), see the module
/// documentation. `assigned` is the goal of each start.
pub fn separation_assumption(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    assigned: &[usize],
    radius: f64,
) -> SeparationAssumption {
    let required_m = SEPARATION_FACTOR * radius;
    let min_start_gap_m = min_pairwise_gap(starts);
    let min_goal_gap_m = min_pairwise_gap(goals);
    let assigned_goals: Vec<[f64; 3]> = assigned
        .iter()
        .filter_map(|&j| goals.get(j).copied())
        .collect();
    let min_assigned_goal_gap_m = min_pairwise_gap(&assigned_goals);
    SeparationAssumption {
        required_m,
        min_start_gap_m,
        min_goal_gap_m,
        min_assigned_goal_gap_m,
        holds: min_start_gap_m >= required_m && min_goal_gap_m >= required_m,
        holds_for_assigned: min_start_gap_m >= required_m && min_assigned_goal_gap_m >= required_m,
    }
}

/// Converts rows of 2 or 3 coordinates (2-D rows get z = 0) into points.
pub fn points_from_rows(
    rows: &[Vec<f64>],
    which: &'static str,
) -> Result<Vec<[f64; 3]>, CaptError> {
    rows.iter()
        .enumerate()
        .map(|(index, r)| match r.as_slice() {
            [x, y] => Ok([*x, *y, 0.0]),
            [x, y, z] => Ok([*x, *y, *z]),
            _ => Err(CaptError::Dimension {
                which,
                index,
                len: r.len(),
            }),
        })
        .collect()
}

fn check_finite(points: &[[f64; 3]], which: &'static str) -> Result<(), CaptError> {
    if let Some(index) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(CaptError::NonFinite { which, index });
    }
    match points.iter().position(|p| {
        !p.iter()
            .all(|x| x.abs() <= crate::assignment::MAX_COORDINATE_M)
    }) {
        Some(index) => Err(CaptError::OutOfRange { which, index }),
        None => Ok(()),
    }
}

/// [`solve_with`] with the default [`CaptConfig`].
pub fn solve(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    radius: f64,
    v_max: Option<f64>,
) -> Result<CaptSolution, CaptError> {
    solve_with(starts, goals, radius, v_max, &CaptConfig::default())
}

/// Centralized CAPT: optimal certified assignment, common duration
/// `T = 15/8 · max_i |g_φ(i) - s_i| / v` (with `v = v_max`, or
/// `config.default_speed_m_s` without it), exact minimum separation and the
/// separation-assumption check. Never panics on bad input.
pub fn solve_with(
    starts: &[[f64; 3]],
    goals: &[[f64; 3]],
    radius: f64,
    v_max: Option<f64>,
    config: &CaptConfig,
) -> Result<CaptSolution, CaptError> {
    if !(radius.is_finite() && radius > 0.0) {
        return Err(CaptError::InvalidRadius(radius));
    }
    let speed = match v_max {
        Some(v) if !(v.is_finite() && v > 0.0) => return Err(CaptError::InvalidSpeed(v)),
        Some(v) => v,
        None => config.default_speed_m_s,
    };
    if !(speed.is_finite() && speed > 0.0) {
        return Err(CaptError::InvalidSpeed(speed));
    }
    let (n, m) = (starts.len(), goals.len());
    if n > config.max_robots || m > config.max_goals {
        return Err(CaptError::TooLarge {
            robots: n,
            goals: m,
            max_robots: config.max_robots,
            max_goals: config.max_goals,
        });
    }
    if m < n {
        return Err(CaptError::TooFewGoals {
            robots: n,
            goals: m,
        });
    }
    check_finite(starts, "starts")?;
    check_finite(goals, "goals")?;
    let a = solve_assignment(starts, goals, &config.assignment)?;
    let targets: Vec<[f64; 3]> = a.goal_of.iter().map(|&j| goals[j]).collect();
    let max_d2 = starts
        .iter()
        .zip(&targets)
        .map(|(s, g)| squared_distance(s, g))
        .fold(0.0, f64::max);
    let duration_s = duration_for(max_d2.sqrt(), speed);
    let min_separation_m = min_separation(starts, &targets);
    // the pair is named only where it matters (closer than 2R): the
    // sweep that finds it is O(N²) for formation changes, the slabs above
    // are not
    let closest = if min_separation_m < 2.0 * radius {
        closest_pair(starts, &targets)
    } else {
        None
    };
    let separation = separation_assumption(starts, goals, &a.goal_of, radius);
    Ok(CaptSolution {
        safe: separation.holds,
        assignment: a.goal_of,
        cost: a.cost,
        duration_s,
        min_separation_m,
        closest,
        separation,
        certificate: a.certificate,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute_min_separation(s: &[[f64; 3]], g: &[[f64; 3]]) -> f64 {
        let mut best = f64::INFINITY;
        for i in 0..s.len() {
            for j in i + 1..s.len() {
                best = best.min(pair_min_distance(&s[i], &g[i], &s[j], &g[j]));
            }
        }
        best
    }

    /// Points on a jittered cubic lattice of spacing `h` with jitter
    /// `±jitter` per axis (so gaps are at least `h - 2·jitter·√3`... at
    /// least `h - 2·jitter` along the lattice axis that separates them).
    fn lattice(n: usize, h: f64, jitter: f64, offset: f64, rng: &mut ChaCha8Rng) -> Vec<[f64; 3]> {
        let side = (n as f64).cbrt().ceil() as usize + 1;
        let mut cells: Vec<usize> = (0..side * side * side).collect();
        for i in (1..cells.len()).rev() {
            cells.swap(i, rng.gen_range(0..=i));
        }
        cells[..n]
            .iter()
            .map(|&c| {
                let idx = [c % side, (c / side) % side, c / (side * side)];
                std::array::from_fn(|k| {
                    offset + h * idx[k] as f64 + jitter * (2.0 * rng.gen::<f64>() - 1.0)
                })
            })
            .collect()
    }

    #[test]
    fn quintic_time_scaling() {
        assert_eq!(beta(0.0), 0.0);
        assert_eq!(beta(1.0), 1.0);
        assert_eq!(beta(-1.0), 0.0);
        assert_eq!(beta(2.0), 1.0);
        assert!((beta(0.5) - 0.5).abs() < 1e-15);
        assert_eq!(beta_rate(0.0), 0.0);
        assert_eq!(beta_rate(1.0), 0.0);
        assert_eq!(beta_accel(0.0), 0.0);
        assert_eq!(beta_accel(1.0), 0.0);
        assert!((beta_rate(0.5) - QUINTIC_PEAK_RATE).abs() < 1e-15);
        let h = 1e-6;
        for k in 1..100 {
            let t = k as f64 / 100.0;
            let fd = (beta(t + h) - beta(t - h)) / (2.0 * h);
            assert!((fd - beta_rate(t)).abs() < 1e-8, "rate at {t}");
            let fd2 = (beta_rate(t + h) - beta_rate(t - h)) / (2.0 * h);
            assert!((fd2 - beta_accel(t)).abs() < 1e-6, "accel at {t}");
            assert!(beta_rate(t) <= QUINTIC_PEAK_RATE + 1e-15);
        }
    }

    #[test]
    fn duration_keeps_peak_speed_at_v_max() {
        let starts = [[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]];
        let goals = [[0.0, 3.0, 0.0], [5.0, 1.0, 0.0]];
        let sol = solve(&starts, &goals, 0.1, Some(2.0)).expect("valid");
        assert!((sol.duration_s - 15.0 / 8.0 * 3.0 / 2.0).abs() < 1e-12);
        let mut peak: f64 = 0.0;
        for k in 0..=10_000 {
            let t = sol.duration_s * k as f64 / 10_000.0;
            for (i, s) in starts.iter().enumerate() {
                let v = velocity(s, &goals[sol.assignment[i]], t, sol.duration_s);
                peak = peak.max(dot(&v, &v).sqrt());
            }
        }
        assert!((peak - 2.0).abs() < 1e-6, "peak speed {peak}");
        let p = position(&starts[0], &goals[0], sol.duration_s, sol.duration_s);
        assert_eq!(p, goals[0]);
        // Default speed without v_max.
        let sol = solve(&starts, &goals, 0.1, None).expect("valid");
        assert!((sol.duration_s - 15.0 / 8.0 * 3.0 / DEFAULT_SPEED_M_S).abs() < 1e-12);
        // Nobody moves: zero duration, robots stay put.
        let sol = solve(&starts, &starts, 0.1, Some(1.0)).expect("valid");
        assert_eq!(sol.duration_s, 0.0);
        assert_eq!(position(&starts[1], &starts[1], 0.0, 0.0), starts[1]);
    }

    #[test]
    fn closed_form_pair_distance_matches_dense_sampling() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for case in 0..300 {
            let mut p = || -> [f64; 3] {
                std::array::from_fn(|k| {
                    if case % 3 == 0 && k == 2 {
                        0.0
                    } else {
                        4.0 * rng.gen::<f64>() - 2.0
                    }
                })
            };
            let (si, gi, sj, gj) = (p(), p(), p(), p());
            let exact = pair_min_distance(&si, &gi, &sj, &gj);
            let duration = 3.0;
            let mut sampled = f64::INFINITY;
            for k in 0..=20_000 {
                let t = duration * k as f64 / 20_000.0;
                let a = position(&si, &gi, t, duration);
                let b = position(&sj, &gj, t, duration);
                sampled = sampled.min(squared_distance(&a, &b).sqrt());
            }
            assert!(exact <= sampled + 1e-12, "case {case}: {exact} > {sampled}");
            assert!(sampled - exact < 1e-5, "case {case}: {exact} vs {sampled}");
        }
        // Head-on crossing through the same point: separation 0.
        let d = pair_min_distance(&[0.0; 3], &[2.0, 0.0, 0.0], &[2.0, 0.0, 0.0], &[0.0; 3]);
        assert!(d.abs() < 1e-15);
        // Parallel motion (b = 0): constant distance.
        let d = pair_min_distance(
            &[0.0; 3],
            &[1.0, 0.0, 0.0],
            &[0.0, 1.0, 0.0],
            &[1.0, 1.0, 0.0],
        );
        assert_eq!(d, 1.0);
    }

    #[test]
    fn pruned_min_separation_equals_all_pairs() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for &(n, planar) in &[(2usize, false), (50, true), (300, false), (500, true)] {
            let mut cloud = || -> Vec<[f64; 3]> {
                (0..n)
                    .map(|_| [rng.gen(), rng.gen(), if planar { 0.0 } else { rng.gen() }])
                    .collect()
            };
            let s = cloud();
            let g = cloud();
            // Random (crossing) pairing and the CAPT pairing.
            assert!((min_separation(&s, &g) - brute_min_separation(&s, &g)).abs() < 1e-15);
            let sol = solve(&s, &g, 1e-3, None).expect("valid");
            let t: Vec<[f64; 3]> = sol.assignment.iter().map(|&j| g[j]).collect();
            assert!((sol.min_separation_m - brute_min_separation(&s, &t)).abs() < 1e-15);
        }
        assert_eq!(min_separation(&[[0.0; 3]], &[[1.0; 3]]), f64::INFINITY);
        assert_eq!(closest_pair(&[[0.0; 3]], &[[1.0; 3]]), None);
    }

    /// The closest pair is the pair whose exact distance is the minimum,
    /// with its β where the lines bring them closest; checked against all
    /// pairs on random crossing and CAPT pairings.
    #[test]
    fn closest_pair_names_the_pair_of_the_minimum() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for &n in &[2usize, 3, 40, 200] {
            let mut cloud =
                || -> Vec<[f64; 3]> { (0..n).map(|_| [rng.gen(), rng.gen(), rng.gen()]).collect() };
            let (s, g) = (cloud(), cloud());
            let c = closest_pair(&s, &g).expect("two or more robots");
            assert!(c.i < c.j && c.j < n);
            let (d, beta) = pair_closest(&s[c.i], &g[c.i], &s[c.j], &g[c.j]);
            assert!((d - c.distance_m).abs() < 1e-15, "{c:?}: pair distance {d}");
            assert!((c.distance_m - brute_min_separation(&s, &g)).abs() < 1e-15);
            assert!((0.0..=1.0).contains(&c.beta));
            if c.beta > 0.0 && c.beta < 1.0 {
                assert!((beta - c.beta).abs() < 1e-12);
            }
        }
        // Goals 5 cm apart, starts 1 m apart, parallel lines converging:
        // the pair is the one whose goals are closest, at β = 1.
        let starts = [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [2.0, 0.0, 1.0]];
        let goals = [[0.0, 2.0, 1.0], [0.05, 2.0, 1.0], [2.0, 2.0, 1.0]];
        let c = closest_pair(&starts, &goals).unwrap();
        assert_eq!((c.i, c.j), (0, 1));
        assert!(
            (c.distance_m - 0.05).abs() < 1e-12 && c.beta == 1.0,
            "{c:?}"
        );
        // A head-on crossing half way: β = 1/2, distance 0.
        let c = closest_pair(
            &[[0.0; 3], [2.0, 0.0, 0.0], [9.0, 9.0, 9.0]],
            &[[2.0, 0.0, 0.0], [0.0; 3], [9.0, 9.0, 8.0]],
        )
        .unwrap();
        assert_eq!((c.i, c.j), (0, 1));
        assert!(
            c.distance_m.abs() < 1e-15 && (c.beta - 0.5).abs() < 1e-15,
            "{c:?}"
        );
    }

    #[test]
    fn slabbed_min_separation_equals_all_pairs_on_formation_changes() {
        // Long moves compared with the spacing (every robot travels tens of
        // spacings: many slabs), tight clusters, and two groups 1e13 m
        // apart (more than 1e12 cells per axis: the sweep fallback).
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        for case in 0..4 {
            let n = 700;
            let s: Vec<[f64; 3]> = (0..n)
                .map(|k| {
                    let c = if case == 1 {
                        (k % 5) as f64 * 20.0
                    } else {
                        0.0
                    };
                    std::array::from_fn(|a| {
                        let far = if case == 3 && k % 2 == 0 && a == 0 {
                            1e13
                        } else {
                            0.0
                        };
                        far + c + if case == 1 { 2.0 } else { 30.0 } * rng.gen::<f64>()
                    })
                })
                .collect();
            let g: Vec<[f64; 3]> = s
                .iter()
                .map(|p| {
                    let j = [rng.gen::<f64>(), rng.gen::<f64>(), rng.gen::<f64>()];
                    match case {
                        // Stretched along x, shrunk along y, moved.
                        0 | 1 => [1.5 * p[0] + 40.0, 0.6 * p[1] + 10.0 + j[1], p[2]],
                        3 => [p[0] + 3.0 * j[0], p[1] + 3.0 * j[1], p[2]],
                        // Random crossing goals.
                        _ => [30.0 * j[0], 30.0 * j[1], 30.0 * j[2]],
                    }
                })
                .collect();
            let fast = min_separation(&s, &g);
            let brute = brute_min_separation(&s, &g);
            assert!(
                (fast - brute).abs() <= 1e-12 * brute.max(1.0),
                "case {case}: {fast} vs {brute}"
            );
        }
    }

    #[test]
    fn separation_assumption_check() {
        let r = 0.1;
        let need = SEPARATION_FACTOR * r;
        let starts = [[0.0, 0.0, 0.0], [need, 0.0, 0.0]];
        let goals = [[0.0, 5.0, 0.0], [need * 1.5, 5.0, 0.0], [10.0, 5.0, 0.0]];
        let sol = solve(&starts, &goals, r, None).expect("valid");
        assert!(sol.safe && sol.separation.holds && sol.separation.holds_for_assigned);
        assert!((sol.separation.min_start_gap_m - need).abs() < 1e-15);
        // Starts too close.
        let close = [[0.0, 0.0, 0.0], [need * 0.99, 0.0, 0.0]];
        let sol = solve(&close, &goals, r, None).expect("valid");
        assert!(!sol.safe);
        // An unassigned goal too close to another: the paper's assumption
        // (all goals) fails, the assigned-goal version holds.
        let goals = [
            [0.0, 5.0, 0.0],
            [need * 1.5, 5.0, 0.0],
            [need * 1.5, 5.0, 0.01],
        ];
        let sol = solve(&starts, &goals, r, None).expect("valid");
        assert!(!sol.safe);
        assert!(sol.separation.holds_for_assigned);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]

        /// CAPT theorem (Turpin et al. 2014): under the separation
        /// assumption, the optimal assignment keeps robots more than 2R
        /// apart at all times.
        #[test]
        fn capt_theorem_min_separation_at_least_2r(
            n in 2usize..200,
            extra in 0usize..20,
            seed in any::<u64>(),
            planar in any::<bool>(),
        ) {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let r = 0.05;
            let h = 1.2 * SEPARATION_FACTOR * r;
            let jitter = 0.05 * h;
            let mut s = lattice(n, h, jitter, 0.0, &mut rng);
            let mut g = lattice(n + extra, h, jitter, 0.37, &mut rng);
            if planar {
                for p in s.iter_mut().chain(g.iter_mut()) {
                    p[2] = 0.0;
                }
                // Distinct lattice planes collapse in 2-D: keep one plane.
                s.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
                g.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
                s.dedup_by(|a, b| squared_distance(a, b) < h * h * 0.25);
                g.dedup_by(|a, b| squared_distance(a, b) < h * h * 0.25);
            }
            let sol = solve(&s, &g, r, Some(1.0));
            let sol = match sol { Ok(x) => x, Err(CaptError::TooFewGoals { .. }) => return Ok(()), Err(e) => panic!("{e}") };
            if sol.safe {
                prop_assert!(sol.min_separation_m >= 2.0 * r, "{} < 2R", sol.min_separation_m);
            }
            prop_assert!(sol.certificate.certified);
        }
    }

    #[test]
    fn capt_theorem_on_safe_lattices_is_exercised() {
        // The property above only bites when the assumption holds; make sure
        // it does on these lattices (3-D, no collapse).
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let r = 0.05;
        let h = 1.2 * SEPARATION_FACTOR * r;
        let s = lattice(150, h, 0.05 * h, 0.0, &mut rng);
        let g = lattice(160, h, 0.05 * h, 0.37, &mut rng);
        let sol = solve(&s, &g, r, None).expect("valid");
        assert!(sol.safe);
        assert!(sol.min_separation_m >= 2.0 * r);
        // A crossing (non-optimal) pairing of the same points does collide.
        let crossing: Vec<[f64; 3]> = (0..s.len()).map(|i| s[s.len() - 1 - i]).collect();
        assert!(min_separation(&s, &crossing) < 2.0 * r);
    }

    #[test]
    fn invalid_requests_are_errors() {
        let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        assert_eq!(
            solve(&p, &p[..1], 0.1, None).map(|_| ()),
            Err(CaptError::TooFewGoals {
                robots: 2,
                goals: 1
            })
        );
        for r in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                solve(&p, &p, r, None),
                Err(CaptError::InvalidRadius(_))
            ));
        }
        for v in [0.0, -2.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                solve(&p, &p, 0.1, Some(v)),
                Err(CaptError::InvalidSpeed(_))
            ));
        }
        let bad = [[0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0]];
        assert_eq!(
            solve(&bad, &p, 0.1, None).map(|_| ()),
            Err(CaptError::NonFinite {
                which: "starts",
                index: 1
            })
        );
        assert_eq!(
            solve(&p, &[[0.0; 3], [0.0, f64::NEG_INFINITY, 0.0]], 0.1, None).map(|_| ()),
            Err(CaptError::NonFinite {
                which: "goals",
                index: 1
            })
        );
        let small = CaptConfig {
            max_robots: 1,
            ..CaptConfig::default()
        };
        assert!(matches!(
            solve_with(&p, &p, 0.1, None, &small),
            Err(CaptError::TooLarge {
                robots: 2,
                max_robots: 1,
                ..
            })
        ));
        let small = CaptConfig {
            max_goals: 1,
            ..CaptConfig::default()
        };
        assert!(matches!(
            solve_with(&p[..1], &p, 0.1, None, &small),
            Err(CaptError::TooLarge { .. })
        ));
        assert!(CaptConfig::default().max_robots >= 10_000);
        assert_eq!(
            solve(&p, &[[0.0; 3], [1e200, 0.0, 0.0]], 0.1, None).map(|_| ()),
            Err(CaptError::OutOfRange {
                which: "goals",
                index: 1
            })
        );
        // Large but accepted coordinates stay finite.
        let far = [[1e99, 0.0, 0.0], [-1e99, 0.0, 0.0]];
        let sol = solve(&far, &far, 0.1, None).expect("in range");
        assert!(sol.cost.is_finite() && sol.duration_s == 0.0);
        // Shapes of raw rows.
        assert_eq!(
            points_from_rows(&[vec![1.0, 2.0], vec![1.0, 2.0, 3.0]], "starts"),
            Ok(vec![[1.0, 2.0, 0.0], [1.0, 2.0, 3.0]])
        );
        assert_eq!(
            points_from_rows(&[vec![1.0, 2.0], vec![1.0]], "goals"),
            Err(CaptError::Dimension {
                which: "goals",
                index: 1,
                len: 1
            })
        );
        assert!(points_from_rows(&[vec![0.0; 4]], "starts").is_err());
        // Messages are human-readable.
        let e = solve(&p, &p[..1], 0.1, None).expect_err("too few goals");
        assert!(e.to_string().contains("at least as many goals"));
    }

    #[test]
    fn trivial_requests() {
        let sol = solve(&[], &[], 0.1, None).expect("empty is valid");
        assert!(sol.assignment.is_empty());
        assert_eq!(sol.cost, 0.0);
        assert_eq!(sol.duration_s, 0.0);
        assert_eq!(sol.min_separation_m, f64::INFINITY);
        let sol = solve(
            &[[1.0, 1.0, 0.0]],
            &[[0.0; 3], [1.0, 2.0, 0.0]],
            0.1,
            Some(0.5),
        )
        .expect("one robot");
        assert_eq!(sol.assignment, vec![1]);
        assert!((sol.cost - 1.0).abs() < 1e-15);
        assert!((sol.duration_s - 15.0 / 8.0 / 0.5).abs() < 1e-12);
        assert!(sol.certificate.certified);
    }
}
