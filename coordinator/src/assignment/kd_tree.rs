//! A static k-d tree over 3-D points (Bentley 1975, "Multidimensional binary
//! search trees used for associative searching", CACM 18(9)), with the
//! queries the assignment needs:
//!
//! * k nearest neighbours (candidate goals of a robot);
//! * nearest neighbour excluding one index (closest-pair checks);
//! * *weighted* nearest neighbour, `min_j |q - p_j|² + w_j` with per-point
//!   weights `w_j >= 0` (the prices of the dual certificate), pruned with the
//!   smallest weight of each subtree;
//! * all points with `|q - p_j|² + w_j < threshold` (violating pairs).
//!
//! Splits are at the median of the widest box side, so 2-D inputs (z = 0)
//! and collinear inputs are handled without special cases. Leaves hold at
//! most [`LEAF_SIZE`] points.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Largest number of points in a leaf.
pub const LEAF_SIZE: usize = 8;

const NO_CHILD: u32 = u32::MAX;

#[derive(Debug, Clone)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Range into `KdTree::order`.
    start: u32,
    end: u32,
    left: u32,
    right: u32,
}

/// A k-d tree over a fixed set of points (indices refer to the input slice).
#[derive(Debug, Clone)]
pub struct KdTree {
    points: Vec<[f64; 3]>,
    order: Vec<u32>,
    nodes: Vec<Node>,
    /// Smallest weight in each node's subtree (see [`KdTree::set_weights`]).
    node_min_weight: Vec<f64>,
    weights: Vec<f64>,
    /// Parent of each node (root: `NO_CHILD`).
    parent: Vec<u32>,
    /// Leaf holding each point.
    leaf_of: Vec<u32>,
    /// Linear lower models of the weights, one per node (empty: none; see
    /// [`KdTree::fit_linear_bounds`]): `w_j >= a·p_j + m` on the subtree.
    linear_bounds: Vec<([f64; 3], f64)>,
}

/// Squared Euclidean distance, m² (the cost of centralized CAPT, Turpin et al. 2014).
#[inline]
pub fn squared_distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

/// Squared distance from `q` to the axis-aligned box `[lo, hi]`.
#[inline]
fn box_dist2(q: &[f64; 3], lo: &[f64; 3], hi: &[f64; 3]) -> f64 {
    let mut d = 0.0;
    for k in 0..3 {
        let e = if q[k] < lo[k] {
            lo[k] - q[k]
        } else if q[k] > hi[k] {
            q[k] - hi[k]
        } else {
            0.0
        };
        d += e * e;
    }
    d
}

/// Max-heap entry of the k-nearest query (largest distance on top).
#[derive(PartialEq)]
struct HeapItem(f64, u32);

impl Eq for HeapItem {}

impl PartialOrd for HeapItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for HeapItem {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0
            .total_cmp(&other.0)
            .then_with(|| self.1.cmp(&other.1))
    }
}

impl KdTree {
    /// Builds the tree. Points must be finite (checked by the callers).
    pub fn new(points: &[[f64; 3]]) -> Self {
        let n = points.len();
        let mut tree = KdTree {
            points: points.to_vec(),
            order: (0..n as u32).collect(),
            nodes: Vec::with_capacity(2 * n / LEAF_SIZE + 2),
            node_min_weight: Vec::new(),
            weights: vec![0.0; n],
            parent: Vec::new(),
            leaf_of: vec![0; n],
            linear_bounds: Vec::new(),
        };
        if n > 0 {
            tree.build(0, n);
        }
        tree.node_min_weight = vec![0.0; tree.nodes.len()];
        tree.parent = vec![NO_CHILD; tree.nodes.len()];
        for id in 0..tree.nodes.len() {
            let node = &tree.nodes[id];
            if node.left == NO_CHILD {
                for &i in &tree.order[node.start as usize..node.end as usize] {
                    tree.leaf_of[i as usize] = id as u32;
                }
            } else {
                let (l, r) = (node.left as usize, node.right as usize);
                tree.parent[l] = id as u32;
                tree.parent[r] = id as u32;
            }
        }
        tree
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether the tree holds no point.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    fn build(&mut self, start: usize, end: usize) -> u32 {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for &i in &self.order[start..end] {
            let p = &self.points[i as usize];
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let id = self.nodes.len() as u32;
        self.nodes.push(Node {
            lo,
            hi,
            start: start as u32,
            end: end as u32,
            left: NO_CHILD,
            right: NO_CHILD,
        });
        if end - start > LEAF_SIZE {
            let mut axis = 0;
            for k in 1..3 {
                if hi[k] - lo[k] > hi[axis] - lo[axis] {
                    axis = k;
                }
            }
            let mid = start + (end - start) / 2;
            let points = &self.points;
            self.order[start..end].select_nth_unstable_by(mid - start, |&a, &b| {
                points[a as usize][axis].total_cmp(&points[b as usize][axis])
            });
            let left = self.build(start, mid);
            let right = self.build(mid, end);
            self.nodes[id as usize].left = left;
            self.nodes[id as usize].right = right;
        }
        id
    }

    /// Sets the per-point weights `w_j >= 0` used by the weighted queries and
    /// refreshes the subtree minima, O(n), and the linear lower models of
    /// [`KdTree::fit_linear_bounds`], O(n log n).
    pub fn set_weights(&mut self, weights: &[f64]) {
        debug_assert_eq!(weights.len(), self.points.len());
        self.weights.clear();
        self.weights.extend_from_slice(weights);
        // Children have larger ids than their parent: sweep backwards.
        for id in (0..self.nodes.len()).rev() {
            let node = &self.nodes[id];
            let m = if node.left == NO_CHILD {
                self.order[node.start as usize..node.end as usize]
                    .iter()
                    .map(|&i| self.weights[i as usize])
                    .fold(f64::INFINITY, f64::min)
            } else {
                self.node_min_weight[node.left as usize]
                    .min(self.node_min_weight[node.right as usize])
            };
            self.node_min_weight[id] = m;
        }
        self.fit_linear_bounds();
    }

    /// Changes the weight of point `j` (after [`KdTree::set_weights`]),
    /// O(log n).
    /// Lowering a weight drops the linear bounds of
    /// [`KdTree::fit_linear_bounds`]; raising it keeps them (still valid).
    pub fn set_weight(&mut self, j: usize, w: f64) {
        if w < self.weights[j] {
            self.linear_bounds.clear();
        }
        self.weights[j] = w;
        let mut id = self.leaf_of[j];
        let node = &self.nodes[id as usize];
        self.node_min_weight[id as usize] = self.order[node.start as usize..node.end as usize]
            .iter()
            .map(|&i| self.weights[i as usize])
            .fold(f64::INFINITY, f64::min);
        loop {
            id = self.parent[id as usize];
            if id == NO_CHILD {
                break;
            }
            let node = &self.nodes[id as usize];
            self.node_min_weight[id as usize] = self.node_min_weight[node.left as usize]
                .min(self.node_min_weight[node.right as usize]);
        }
    }

    /// The `k` nearest points of `q` (ties broken by index), nearest first,
    /// appended to `out` as `(index, squared distance)`.
    pub fn k_nearest(&self, q: &[f64; 3], k: usize, out: &mut Vec<(u32, f64)>) {
        if k == 0 || self.is_empty() {
            return;
        }
        let mut heap: BinaryHeap<HeapItem> = BinaryHeap::with_capacity(k + 1);
        self.k_nearest_rec(0, q, k, &mut heap);
        let mut items = heap.into_vec();
        items.sort();
        out.extend(items.into_iter().map(|HeapItem(d, i)| (i, d)));
    }

    fn k_nearest_rec(&self, id: u32, q: &[f64; 3], k: usize, heap: &mut BinaryHeap<HeapItem>) {
        let node = &self.nodes[id as usize];
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                let d = squared_distance(q, &self.points[i as usize]);
                let item = HeapItem(d, i);
                if heap.len() < k {
                    heap.push(item);
                } else if heap.peek().is_some_and(|top| item < *top) {
                    heap.pop();
                    heap.push(item);
                }
            }
            return;
        }
        let (l, r) = (node.left, node.right);
        let dl = box_dist2(q, &self.nodes[l as usize].lo, &self.nodes[l as usize].hi);
        let dr = box_dist2(q, &self.nodes[r as usize].lo, &self.nodes[r as usize].hi);
        let (first, df, second, ds) = if dl <= dr {
            (l, dl, r, dr)
        } else {
            (r, dr, l, dl)
        };
        for (child, d) in [(first, df), (second, ds)] {
            if heap.len() < k || heap.peek().is_some_and(|top| d <= top.0) {
                self.k_nearest_rec(child, q, k, heap);
            }
        }
    }

    /// Nearest point of `q` other than index `exclude`: `(index, squared
    /// distance)`, or `None` if there is no other point.
    pub fn nearest_excluding(&self, q: &[f64; 3], exclude: usize) -> Option<(usize, f64)> {
        if self.is_empty() {
            return None;
        }
        let mut best = (usize::MAX, f64::INFINITY);
        self.nearest_excluding_rec(0, q, exclude as u32, &mut best);
        (best.0 != usize::MAX).then_some(best)
    }

    fn nearest_excluding_rec(&self, id: u32, q: &[f64; 3], exclude: u32, best: &mut (usize, f64)) {
        let node = &self.nodes[id as usize];
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                if i == exclude {
                    continue;
                }
                let d = squared_distance(q, &self.points[i as usize]);
                if d < best.1 || best.0 == usize::MAX {
                    *best = (i as usize, d);
                }
            }
            return;
        }
        let (l, r) = (node.left, node.right);
        let dl = box_dist2(q, &self.nodes[l as usize].lo, &self.nodes[l as usize].hi);
        let dr = box_dist2(q, &self.nodes[r as usize].lo, &self.nodes[r as usize].hi);
        let order = if dl <= dr {
            [(l, dl), (r, dr)]
        } else {
            [(r, dr), (l, dl)]
        };
        for (child, d) in order {
            if best.0 == usize::MAX || d < best.1 {
                self.nearest_excluding_rec(child, q, exclude, best);
            }
        }
    }

    /// Weighted nearest point: `argmin_j |q - p_j|² + w_j` with the weights of
    /// [`KdTree::set_weights`]; `(index, value)`. Points of infinite weight
    /// are never returned (`None` if all are infinite).
    pub fn weighted_nearest(&self, q: &[f64; 3]) -> Option<(usize, f64)> {
        if self.is_empty() {
            return None;
        }
        let mut best = (usize::MAX, f64::INFINITY);
        self.weighted_nearest_rec(0, q, &mut best);
        (best.0 != usize::MAX).then_some(best)
    }

    fn weighted_nearest_rec(&self, id: u32, q: &[f64; 3], best: &mut (usize, f64)) {
        let node = &self.nodes[id as usize];
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                let val = squared_distance(q, &self.points[i as usize]) + self.weights[i as usize];
                if val < best.1 {
                    *best = (i as usize, val);
                }
            }
            return;
        }
        let order = self.children_nearer_first(node.left, node.right, q);
        for (child, b) in order {
            if b < best.1 {
                self.weighted_nearest_rec(child, q, best);
            }
        }
    }

    /// Fits, for every node, a linear lower model of the current weights
    /// on its subtree: the least-squares slope `a` of `w` over the points,
    /// and `m = min_j (w_j - a·p_j)`, so `w_j >= a·p_j + m` there. Then
    /// `|q - p|² + w >= |p - (q - a/2)|² + a·q - |a|²/4 + m` bounds the
    /// values of a whole box (complete the square), which is tight when the
    /// weights are locally close to linear, as transport prices are (the
    /// gradient of a Kantorovich potential), where the plain bound
    /// `dist² + min w` is off by `|a|` times the box size. Used by
    /// [`KdTree::weighted_two_nearest`] until [`KdTree::set_weights`] or a
    /// lowered [`KdTree::set_weight`]; raised weights keep the bound valid
    /// (a lower bound of lower weights). O(n log n).
    pub fn fit_linear_bounds(&mut self) {
        let mut bounds = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            let idx = &self.order[node.start as usize..node.end as usize];
            let k = idx.len().max(1) as f64;
            let mut mean = [0.0; 3];
            let mut wm = 0.0;
            for &i in idx {
                let p = &self.points[i as usize];
                for d in 0..3 {
                    mean[d] += p[d] / k;
                }
                wm += self.weights[i as usize] / k;
            }
            let mut cov = nalgebra::Matrix3::<f64>::zeros();
            let mut cw = nalgebra::Vector3::<f64>::zeros();
            for &i in idx {
                let p = &self.points[i as usize];
                let d = nalgebra::Vector3::new(p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]);
                cov += d * d.transpose();
                cw += d * (self.weights[i as usize] - wm);
            }
            // Regularised (flat or collinear boxes): any slope gives a valid
            // bound, since m is computed for it.
            let reg = 1e-9 * cov.trace() + f64::MIN_POSITIVE;
            let a = (cov + nalgebra::Matrix3::identity() * reg)
                .try_inverse()
                .map(|inv| inv * cw)
                .filter(|a| a.iter().all(|x| x.is_finite()))
                .map_or([0.0; 3], |a| [a[0], a[1], a[2]]);
            let m = idx
                .iter()
                .map(|&i| {
                    let p = &self.points[i as usize];
                    self.weights[i as usize] - (a[0] * p[0] + a[1] * p[1] + a[2] * p[2])
                })
                .fold(f64::INFINITY, f64::min);
            bounds.push((a, m));
        }
        self.linear_bounds = bounds;
    }

    /// Lower bound of `|q - p_j|² + w_j` over the subtree of `id`: the
    /// larger of `dist²(q, box) + min w` and the linear bound of
    /// The two children `l`, `r` of a node with their lower bounds
    /// ([`Self::node_bound`]), the smaller bound first: the order the
    /// weighted searches descend in.
    #[inline]
    fn children_nearer_first(&self, l: u32, r: u32, q: &[f64; 3]) -> [(u32, f64); 2] {
        let (bl, br) = (self.node_bound(l, q), self.node_bound(r, q));
        if bl <= br {
            [(l, bl), (r, br)]
        } else {
            [(r, br), (l, bl)]
        }
    }

    /// [`KdTree::fit_linear_bounds`] when fitted.
    #[inline]
    fn node_bound(&self, id: u32, q: &[f64; 3]) -> f64 {
        let node = &self.nodes[id as usize];
        let plain = box_dist2(q, &node.lo, &node.hi) + self.node_min_weight[id as usize];
        match self.linear_bounds.get(id as usize) {
            Some(&(a, m)) if m.is_finite() => {
                let c = [q[0] - 0.5 * a[0], q[1] - 0.5 * a[1], q[2] - 0.5 * a[2]];
                let aq = a[0] * q[0] + a[1] * q[1] + a[2] * q[2];
                let aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
                plain.max(box_dist2(&c, &node.lo, &node.hi) + aq - 0.25 * aa + m)
            }
            _ => plain,
        }
    }

    /// The two points of smallest `|q - p_j|² + w_j` (weights of
    /// [`KdTree::set_weights`]), smallest first, as `(index, value)`;
    /// missing ones are `(u32::MAX, ∞)`. The bid query of the auction
    /// ([`super::auction`]), without the heap of
    /// [`KdTree::weighted_k_nearest_below`].
    pub fn weighted_two_nearest(&self, q: &[f64; 3]) -> [(u32, f64); 2] {
        let mut best = [(u32::MAX, f64::INFINITY); 2];
        if !self.is_empty() {
            self.weighted_two_rec(0, q, &mut best);
        }
        best
    }

    fn weighted_two_rec(&self, id: u32, q: &[f64; 3], best: &mut [(u32, f64); 2]) {
        let node = &self.nodes[id as usize];
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                let val = squared_distance(q, &self.points[i as usize]) + self.weights[i as usize];
                if val < best[1].1 {
                    if val < best[0].1 {
                        best[1] = best[0];
                        best[0] = (i, val);
                    } else {
                        best[1] = (i, val);
                    }
                }
            }
            return;
        }
        let order = self.children_nearer_first(node.left, node.right, q);
        for (child, b) in order {
            if b < best[1].1 {
                self.weighted_two_rec(child, q, best);
            }
        }
    }

    /// The (at most) `k` points with the smallest `|q - p_j|² + w_j` among
    /// those with value `< threshold` (weights of [`KdTree::set_weights`]),
    /// smallest first, appended to `out` as `(index, value)`.
    pub fn weighted_k_nearest_below(
        &self,
        q: &[f64; 3],
        k: usize,
        threshold: f64,
        out: &mut Vec<(u32, f64)>,
    ) {
        if k == 0 || self.is_empty() {
            return;
        }
        let mut heap: BinaryHeap<HeapItem> = BinaryHeap::with_capacity(k + 1);
        self.weighted_k_rec(0, q, k, threshold, &mut heap);
        let mut items = heap.into_vec();
        items.sort();
        out.extend(items.into_iter().map(|HeapItem(d, i)| (i, d)));
    }

    fn weighted_k_rec(
        &self,
        id: u32,
        q: &[f64; 3],
        k: usize,
        threshold: f64,
        heap: &mut BinaryHeap<HeapItem>,
    ) {
        let node = &self.nodes[id as usize];
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                let val = squared_distance(q, &self.points[i as usize]) + self.weights[i as usize];
                if val >= threshold {
                    continue;
                }
                let item = HeapItem(val, i);
                if heap.len() < k {
                    heap.push(item);
                } else if heap.peek().is_some_and(|top| item < *top) {
                    heap.pop();
                    heap.push(item);
                }
            }
            return;
        }
        let order = self.children_nearer_first(node.left, node.right, q);
        for (child, b) in order {
            let bound = if heap.len() < k {
                threshold
            } else {
                heap.peek().map_or(threshold, |top| top.0.min(threshold))
            };
            if b < bound {
                self.weighted_k_rec(child, q, k, threshold, heap);
            }
        }
    }

    /// Appends every `(j, |q - p_j|² + w_j)` with value `< threshold` to
    /// `out` (weights of [`KdTree::set_weights`]).
    pub fn weighted_below(&self, q: &[f64; 3], threshold: f64, out: &mut Vec<(u32, f64)>) {
        if self.is_empty() {
            return;
        }
        self.weighted_below_rec(0, q, threshold, out);
    }

    fn weighted_below_rec(&self, id: u32, q: &[f64; 3], threshold: f64, out: &mut Vec<(u32, f64)>) {
        let node = &self.nodes[id as usize];
        if self.node_bound(id, q) >= threshold {
            return;
        }
        if node.left == NO_CHILD {
            for &i in &self.order[node.start as usize..node.end as usize] {
                let val = squared_distance(q, &self.points[i as usize]) + self.weights[i as usize];
                if val < threshold {
                    out.push((i, val));
                }
            }
            return;
        }
        self.weighted_below_rec(node.left, q, threshold, out);
        self.weighted_below_rec(node.right, q, threshold, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_points(n: usize, seed: u64) -> Vec<[f64; 3]> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..n)
            .map(|_| {
                [
                    rng.gen(),
                    rng.gen(),
                    if n.is_multiple_of(2) { 0.0 } else { rng.gen() },
                ]
            })
            .collect()
    }

    #[test]
    fn k_nearest_matches_brute_force() {
        for (n, seed) in [(1usize, 1u64), (7, 2), (100, 3), (333, 4), (1000, 5)] {
            let pts = random_points(n, seed);
            let tree = KdTree::new(&pts);
            let queries = random_points(50, seed + 100);
            for q in &queries {
                let k = 5.min(n);
                let mut out = Vec::new();
                tree.k_nearest(q, k, &mut out);
                let mut brute: Vec<f64> = pts.iter().map(|p| squared_distance(q, p)).collect();
                brute.sort_by(f64::total_cmp);
                assert_eq!(out.len(), k);
                for (a, (_, d)) in brute.iter().zip(&out) {
                    assert!((a - d).abs() <= 1e-15);
                }
            }
        }
    }

    #[test]
    fn weighted_queries_match_brute_force() {
        let pts = random_points(501, 9);
        let mut tree = KdTree::new(&pts);
        let mut rng = ChaCha8Rng::seed_from_u64(10);
        let w: Vec<f64> = (0..pts.len()).map(|_| rng.gen::<f64>() * 0.1).collect();
        tree.set_weights(&w);
        for q in random_points(40, 11) {
            let brute = pts
                .iter()
                .zip(&w)
                .map(|(p, wj)| squared_distance(&q, p) + wj)
                .fold(f64::INFINITY, f64::min);
            let (_, got) = tree.weighted_nearest(&q).expect("non-empty");
            assert!((got - brute).abs() <= 1e-15);
            let thr = brute + 0.02;
            let mut out = Vec::new();
            tree.weighted_below(&q, thr, &mut out);
            let count = pts
                .iter()
                .zip(&w)
                .filter(|(p, wj)| squared_distance(&q, p) + *wj < thr)
                .count();
            assert_eq!(out.len(), count);
            let mut best = Vec::new();
            tree.weighted_k_nearest_below(&q, 3, thr, &mut best);
            let mut vals: Vec<f64> = out.iter().map(|x| x.1).collect();
            vals.sort_by(f64::total_cmp);
            assert_eq!(best.len(), count.min(3));
            for (a, b) in best.iter().zip(&vals) {
                assert_eq!(a.1, *b);
            }
        }
    }

    #[test]
    fn two_nearest_with_linear_bounds_matches_brute_force() {
        // Weights close to linear (transport prices) plus noise, and a flat
        // cloud (z = 0, singular covariances): the linear bounds must stay
        // lower bounds, also after weights are raised one by one.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for flat in [false, true] {
            let pts: Vec<[f64; 3]> = random_points(700, 13)
                .into_iter()
                .map(|p| if flat { [p[0], p[1], 0.0] } else { p })
                .collect();
            let mut tree = KdTree::new(&pts);
            let mut w: Vec<f64> = pts
                .iter()
                .map(|p| 2.0 + 0.8 * p[0] - 0.5 * p[1] + 0.05 * rng.gen::<f64>())
                .collect();
            tree.set_weights(&w);
            tree.fit_linear_bounds();
            for (step, q) in random_points(60, 14).into_iter().enumerate() {
                let mut vals: Vec<(f64, u32)> = pts
                    .iter()
                    .zip(&w)
                    .enumerate()
                    .map(|(j, (p, wj))| (squared_distance(&q, p) + wj, j as u32))
                    .collect();
                vals.sort_by(|a, b| a.0.total_cmp(&b.0));
                let got = tree.weighted_two_nearest(&q);
                assert_eq!(got[0].1, vals[0].0);
                assert_eq!(got[1].1, vals[1].0);
                // Raise the winner's weight (as a bid does).
                let j = got[0].0 as usize;
                w[j] += 0.1 * (step + 1) as f64;
                tree.set_weight(j, w[j]);
            }
        }
    }

    #[test]
    fn nearest_excluding_handles_duplicates() {
        let pts = vec![[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]];
        let tree = KdTree::new(&pts);
        assert_eq!(tree.nearest_excluding(&pts[0], 0), Some((1, 0.0)));
        assert_eq!(tree.nearest_excluding(&pts[2], 2).map(|x| x.1), Some(1.0));
        let single = KdTree::new(&pts[..1]);
        assert_eq!(single.nearest_excluding(&pts[0], 0), None);
    }
}
