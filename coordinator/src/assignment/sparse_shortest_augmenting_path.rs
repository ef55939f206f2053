//! Sparse rectangular shortest-augmenting-path solver with warm starts
//! (the sparse variant of Jonker & Volgenant 1987, Computing 38, "LAPJVsp";
//! successive shortest paths with Dijkstra on reduced costs, Edmonds & Karp
//! 1972, JACM 19(2)).
//!
//! Only candidate edges (row, column) are known. The solver keeps duals
//! `(u, v)` with the invariants of a rectangular SAP:
//!
//! 1. `c_ij - u_i - v_j >= 0` on every candidate edge (up to rounding; the
//!    searches clamp negative reduced costs to 0);
//! 2. equality on matched edges;
//! 3. `v_j <= 0` on every column and `v_j = 0` on unmatched columns.
//!
//! Invariant 3 is what makes the result optimal for the *rectangular*
//! problem (see [`super::dual_certificate`]): the Dijkstra search stops at
//! the first unmatched column it pops, and unmatched columns are never
//! scanned before that, so their `v_j` stays 0. It holds from zero duals,
//! where every `M > N` solve starts.
//!
//! Warm start for square problems (`M = N`): [`SparseSap::add_edges`], then
//! [`SparseSap::release`] the rows the certificate found violated (they get
//! `u_i = min_j (c_ij - v_j)` and lose their goal) and re-augment them. `v`
//! may then have any sign, which is harmless because every column ends up
//! matched and the certificate shifts `v` by its maximum. (For `M > N` a
//! freed column would need `v_j = 0` again, which cascades; the caller
//! re-solves from zero duals instead.)

use super::dual_certificate::EDGE_RELATIVE_EPS;
use std::cmp::Ordering;
use std::collections::BinaryHeap;

/// Marker for "no row" / "no column".
pub const NONE: u32 = u32::MAX;

/// Min-heap entry: (distance, column is matched, column).
#[derive(Debug, Clone, PartialEq)]
struct MinItem(f64, bool, u32);

impl Eq for MinItem {}

impl PartialOrd for MinItem {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for MinItem {
    fn cmp(&self, other: &Self) -> Ordering {
        // Reversed for a min-heap; free columns first on ties.
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
            .then_with(|| other.2.cmp(&self.2))
    }
}

/// Sparse assignment state: candidate graph, matching and duals.
#[derive(Debug, Clone)]
pub struct SparseSap {
    /// Candidate edges of each row: (column, cost).
    pub adj: Vec<Vec<(u32, f64)>>,
    /// Row duals.
    pub u: Vec<f64>,
    /// Column duals (`<= 0`, 0 on unmatched columns).
    pub v: Vec<f64>,
    /// Matched column of each row, or [`NONE`].
    pub row_to_col: Vec<u32>,
    /// Matched row of each column, or [`NONE`].
    pub col_to_row: Vec<u32>,
    // Dijkstra scratch.
    dist: Vec<f64>,
    done: Vec<bool>,
    pred: Vec<u32>,
    touched: Vec<u32>,
    scanned_cols: Vec<u32>,
    scanned_rows: Vec<(u32, f64)>,
    heap: BinaryHeap<MinItem>,
    /// Number of Dijkstra searches run so far.
    pub searches: usize,
    /// Number of columns scanned by all searches.
    pub scans: usize,
}

impl SparseSap {
    /// An empty candidate graph with `rows <= cols`, all duals 0.
    pub fn new(rows: usize, cols: usize) -> Self {
        SparseSap {
            adj: vec![Vec::new(); rows],
            u: vec![0.0; rows],
            v: vec![0.0; cols],
            row_to_col: vec![NONE; rows],
            col_to_row: vec![NONE; cols],
            dist: vec![f64::INFINITY; cols],
            done: vec![false; cols],
            pred: vec![NONE; cols],
            touched: Vec::new(),
            scanned_cols: Vec::new(),
            scanned_rows: Vec::new(),
            heap: BinaryHeap::new(),
            searches: 0,
            scans: 0,
        }
    }

    /// Number of candidate edges.
    pub fn edge_count(&self) -> usize {
        self.adj.iter().map(Vec::len).sum()
    }

    /// Adds candidate edges of `row` (duplicates ignored); returns how many
    /// were new. Call [`SparseSap::repair`] afterwards.
    pub fn add_edges(&mut self, row: usize, edges: &[(u32, f64)]) -> usize {
        let mut added = 0;
        for &(j, c) in edges {
            if self.adj[row].iter().any(|&(k, _)| k == j) {
                continue;
            }
            self.adj[row].push((j, c));
            added += 1;
        }
        added
    }

    /// Greedy start from zero column duals: `u_i = min_j c_ij`, and each row
    /// takes its cheapest column if still free.
    pub fn init_greedy(&mut self) {
        for i in 0..self.adj.len() {
            let mut best = (NONE, f64::INFINITY);
            for &(j, c) in &self.adj[i] {
                let r = c - self.v[j as usize];
                if r < best.1 {
                    best = (j, r);
                }
            }
            if best.0 == NONE {
                continue;
            }
            self.u[i] = best.1;
            let j = best.0 as usize;
            if self.col_to_row[j] == NONE && self.row_to_col[i] == NONE {
                self.col_to_row[j] = i as u32;
                self.row_to_col[i] = j as u32;
            }
        }
    }

    /// Augmenting row reduction (Jonker & Volgenant 1987): an
    /// auction-like pass where each free row takes its cheapest column `j1`
    /// at price `v_j1 -= (w2 - w1)` (`w1 <= w2` its two smallest `c_ij - v_j`)
    /// and may displace the column's row. Only decreases `v` of columns that
    /// end up matched, so all invariants hold; `passes` sweeps over the
    /// free rows (JV use 2).
    pub fn augmenting_row_reduction(&mut self, passes: usize) {
        let mut free = self.free_rows();
        for _ in 0..passes {
            let mut next = Vec::new();
            let mut k = 0;
            // Bounded work: price wars (long displacement chains with tiny
            // price steps) are left to the shortest-path phase.
            let mut budget = 4 * free.len() + 16;
            while k < free.len() {
                if budget == 0 {
                    next.extend_from_slice(&free[k..]);
                    break;
                }
                budget -= 1;
                let i = free[k];
                k += 1;
                let mut w1 = f64::INFINITY;
                let mut w2 = f64::INFINITY;
                let mut j1 = NONE;
                let mut j2 = NONE;
                for &(j, c) in &self.adj[i] {
                    let h = c - self.v[j as usize];
                    if h < w2 {
                        if h >= w1 {
                            w2 = h;
                            j2 = j;
                        } else {
                            w2 = w1;
                            j2 = j1;
                            w1 = h;
                            j1 = j;
                        }
                    }
                }
                if j1 == NONE || j2 == NONE || !w2.is_finite() {
                    next.push(i);
                    continue;
                }
                let mut jj = j1 as usize;
                let mut i0 = self.col_to_row[jj];
                let strict = w1 < w2;
                if strict {
                    self.v[jj] -= w2 - w1;
                } else if i0 != NONE {
                    jj = j2 as usize;
                    i0 = self.col_to_row[jj];
                }
                if i0 != NONE {
                    self.row_to_col[i0 as usize] = NONE;
                }
                self.row_to_col[i] = jj as u32;
                self.col_to_row[jj] = i as u32;
                self.u[i] = self.adj[i]
                    .iter()
                    .find(|&&(j, _)| j as usize == jj)
                    .map_or(0.0, |&(_, c)| c)
                    - self.v[jj];
                if i0 != NONE {
                    if strict {
                        k -= 1;
                        free[k] = i0 as usize;
                    } else {
                        next.push(i0 as usize);
                    }
                }
            }
            free = next;
        }
        // Free rows: feasible u for the current v.
        for i in free {
            if self.row_to_col[i] == NONE {
                self.u[i] = self.adj[i]
                    .iter()
                    .map(|&(j, c)| c - self.v[j as usize])
                    .fold(f64::INFINITY, f64::min);
            }
        }
    }

    fn unmatch_row(&mut self, i: usize) {
        let j = self.row_to_col[i];
        if j != NONE {
            self.row_to_col[i] = NONE;
            self.col_to_row[j as usize] = NONE;
        }
    }

    /// Forgets the matching and the duals (keeps the candidate edges).
    pub fn reset(&mut self) {
        self.u.fill(0.0);
        self.v.fill(0.0);
        self.row_to_col.fill(NONE);
        self.col_to_row.fill(NONE);
    }

    /// Restores the invariants after edges were added to `rows`: a row
    /// whose new edges beat its matched one (by more than the relative
    /// tolerance [`super::dual_certificate::EDGE_RELATIVE_EPS`]) gets
    /// `u_i = min_j (c_ij - v_j)` and is unmatched; free rows get the same
    /// `u_i`. Column duals are kept: for `M = N` every column ends up
    /// matched, so freed columns need no `v_j = 0`; `M > N` callers re-solve
    /// from [`SparseSap::reset`] instead.
    pub fn repair(&mut self, rows: &[usize]) {
        for &i in rows {
            let mut best = f64::INFINITY;
            for &(j, c) in &self.adj[i] {
                best = best.min(c - self.v[j as usize]);
            }
            if self.row_to_col[i] == NONE {
                self.u[i] = best;
            } else {
                let u = self.u[i];
                if best < u - EDGE_RELATIVE_EPS * u.abs().max(best.abs()) {
                    self.u[i] = best;
                    self.unmatch_row(i);
                }
            }
        }
    }

    /// Unmatches `rows` (judged violated by the certificate, which is the
    /// single judge of tolerance) and gives them `u_i = min_j (c_ij - v_j)`
    /// over their candidates, the feasible warm start for re-augmenting.
    pub fn release(&mut self, rows: &[usize]) {
        for &i in rows {
            self.u[i] = self.adj[i]
                .iter()
                .map(|&(j, c)| c - self.v[j as usize])
                .fold(f64::INFINITY, f64::min);
            self.unmatch_row(i);
        }
    }

    /// Rows without a column.
    pub fn free_rows(&self) -> Vec<usize> {
        (0..self.row_to_col.len())
            .filter(|&i| self.row_to_col[i] == NONE)
            .collect()
    }

    /// Augments every free row. On failure returns the rows reached by the
    /// search that found no free column (they need more candidates).
    pub fn augment_all(&mut self) -> Result<(), Vec<usize>> {
        for i in self.free_rows() {
            self.augment(i)?;
        }
        Ok(())
    }

    fn reset_scratch(&mut self) {
        for &j in &self.touched {
            self.dist[j as usize] = f64::INFINITY;
            self.done[j as usize] = false;
            self.pred[j as usize] = NONE;
        }
        self.touched.clear();
        self.scanned_cols.clear();
        self.scanned_rows.clear();
        self.heap.clear();
    }

    /// One Dijkstra search from free row `cur_row` over reduced costs, dual
    /// update and augmentation (as in Crouse 2016, over candidate edges only).
    pub fn augment(&mut self, cur_row: usize) -> Result<(), Vec<usize>> {
        self.searches += 1;
        self.reset_scratch();
        let mut row = cur_row;
        let mut d_row = 0.0;
        let sink;
        let min_val;
        loop {
            self.scanned_rows.push((row as u32, d_row));
            let ur = self.u[row];
            for &(j, c) in &self.adj[row] {
                let ju = j as usize;
                if self.done[ju] {
                    continue;
                }
                let nd = d_row + (c - ur - self.v[ju]).max(0.0);
                if nd < self.dist[ju] {
                    if self.dist[ju] == f64::INFINITY {
                        self.touched.push(j);
                    }
                    self.dist[ju] = nd;
                    self.pred[ju] = row as u32;
                    self.heap.push(MinItem(nd, self.col_to_row[ju] != NONE, j));
                }
            }
            let mut next = None;
            while let Some(MinItem(d, _, j)) = self.heap.pop() {
                let ju = j as usize;
                if self.done[ju] || d > self.dist[ju] {
                    continue;
                }
                next = Some((ju, d));
                break;
            }
            let Some((j, d)) = next else {
                let rows = self.scanned_rows.iter().map(|&(r, _)| r as usize).collect();
                self.reset_scratch();
                return Err(rows);
            };
            self.done[j] = true;
            self.scans += 1;
            self.scanned_cols.push(j as u32);
            if self.col_to_row[j] == NONE {
                sink = j;
                min_val = d;
                break;
            }
            row = self.col_to_row[j] as usize;
            d_row = d;
        }
        for &(r, d) in &self.scanned_rows {
            self.u[r as usize] += min_val - d;
        }
        for &j in &self.scanned_cols {
            self.v[j as usize] -= min_val - self.dist[j as usize];
        }
        let mut j = sink;
        loop {
            let r = self.pred[j] as usize;
            self.col_to_row[j] = r as u32;
            let prev = self.row_to_col[r];
            self.row_to_col[r] = j as u32;
            if r == cur_row {
                break;
            }
            j = prev as usize;
        }
        Ok(())
    }
}
