//! Dense rectangular shortest-augmenting-path solver (Jonker & Volgenant
//! 1987, "A shortest augmenting path algorithm for dense and sparse linear
//! assignment problems", Computing 38; rectangular form after Crouse 2016,
//! "On implementing 2D rectangular assignment algorithms", IEEE TAES 52(4),
//! Algorithm 1). O(N²M) worst case; the test oracle of the sparse solver and
//! its fallback for small problems.
//!
//! Rows are robots, columns goals, `N <= M`. The returned duals satisfy the
//! rectangular LP conditions documented in [`super::dual_certificate`]:
//! `c_ij - u_i - v_j >= 0`, equality on assigned pairs, `v_j <= 0`, and
//! `v_j = 0` on unassigned columns (free columns are never scanned before
//! they become the sink, so their `v_j` stays at its initial 0).

/// Result of the dense solver.
#[derive(Debug, Clone, PartialEq)]
pub struct DenseSolution {
    /// Column of each row.
    pub row_to_col: Vec<usize>,
    /// Row duals `u_i`.
    pub u: Vec<f64>,
    /// Column duals `v_j <= 0`.
    pub v: Vec<f64>,
    /// Sum of the assigned costs.
    pub cost: f64,
}

/// Why the dense solver refused its input.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum DenseError {
    #[error("cost matrix has {len} entries, expected {rows} x {cols}")]
    Shape {
        rows: usize,
        cols: usize,
        len: usize,
    },
    #[error("more rows ({rows}) than columns ({cols})")]
    TooFewColumns { rows: usize, cols: usize },
    #[error("cost matrix entry {index} is not finite")]
    NonFinite { index: usize },
}

const NONE: usize = usize::MAX;

/// Minimum-cost assignment of every row of the row-major `rows x cols`
/// matrix `cost` (`rows <= cols`) to a distinct column.
pub fn solve_dense(rows: usize, cols: usize, cost: &[f64]) -> Result<DenseSolution, DenseError> {
    if rows.checked_mul(cols) != Some(cost.len()) {
        return Err(DenseError::Shape {
            rows,
            cols,
            len: cost.len(),
        });
    }
    if rows > cols {
        return Err(DenseError::TooFewColumns { rows, cols });
    }
    if let Some(index) = cost.iter().position(|c| !c.is_finite()) {
        return Err(DenseError::NonFinite { index });
    }
    let mut u = vec![0.0; rows];
    let mut v = vec![0.0; cols];
    let mut col_to_row = vec![NONE; cols];
    let mut row_to_col = vec![NONE; rows];
    let mut path = vec![NONE; cols];
    let mut dist = vec![f64::INFINITY; cols];
    let mut scanned_col = vec![false; cols];
    let mut scanned_rows: Vec<usize> = Vec::with_capacity(rows);
    let mut remaining: Vec<usize> = Vec::with_capacity(cols);

    for cur_row in 0..rows {
        dist.fill(f64::INFINITY);
        scanned_col.fill(false);
        scanned_rows.clear();
        remaining.clear();
        remaining.extend((0..cols).rev());
        let mut min_val = 0.0;
        let mut i = cur_row;
        let sink;
        loop {
            scanned_rows.push(i);
            let row = &cost[i * cols..(i + 1) * cols];
            let mut lowest = f64::INFINITY;
            let mut index = NONE;
            for (it, &j) in remaining.iter().enumerate() {
                let r = min_val + row[j] - u[i] - v[j];
                if r < dist[j] {
                    path[j] = i;
                    dist[j] = r;
                }
                // Prefer a free column on ties (shorter augmenting paths).
                if dist[j] < lowest || (dist[j] == lowest && col_to_row[j] == NONE) {
                    lowest = dist[j];
                    index = it;
                }
            }
            min_val = lowest;
            let j = remaining.swap_remove(index);
            scanned_col[j] = true;
            if col_to_row[j] == NONE {
                sink = j;
                break;
            }
            i = col_to_row[j];
        }
        // Dual update of the shortest-path step (Crouse 2016).
        u[cur_row] += min_val;
        for &r in &scanned_rows {
            if r != cur_row {
                u[r] += min_val - dist[row_to_col[r]];
            }
        }
        for j in 0..cols {
            if scanned_col[j] {
                v[j] -= min_val - dist[j];
            }
        }
        // Augment along the path.
        let mut j = sink;
        loop {
            let r = path[j];
            col_to_row[j] = r;
            let prev = row_to_col[r];
            row_to_col[r] = j;
            if r == cur_row {
                break;
            }
            j = prev;
        }
    }
    let total = row_to_col
        .iter()
        .enumerate()
        .map(|(i, &j)| cost[i * cols + j])
        .sum();
    Ok(DenseSolution {
        row_to_col,
        u,
        v,
        cost: total,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_known_instances() {
        // 3x3 with a unique optimum (0->1, 1->0, 2->2), cost 5.
        let c = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        let s = solve_dense(3, 3, &c).expect("valid");
        assert_eq!(s.row_to_col, vec![1, 0, 2]);
        assert_eq!(s.cost, 5.0);
        // Rectangular: 2 rows, 3 columns.
        let c = [10.0, 1.0, 1.0, 1.0, 10.0, 1.0];
        let s = solve_dense(2, 3, &c).expect("valid");
        assert_eq!(s.cost, 2.0);
        assert_eq!(s.v.iter().filter(|&&v| v > 0.0).count(), 0);
    }

    #[test]
    fn rejects_bad_input() {
        assert!(matches!(
            solve_dense(2, 2, &[0.0; 3]),
            Err(DenseError::Shape { .. })
        ));
        assert!(matches!(
            solve_dense(3, 2, &[0.0; 6]),
            Err(DenseError::TooFewColumns { .. })
        ));
        assert!(matches!(
            solve_dense(1, 2, &[0.0, f64::NAN]),
            Err(DenseError::NonFinite { index: 1 })
        ));
        assert_eq!(solve_dense(0, 0, &[]).map(|s| s.cost), Ok(0.0));
    }
}
