//! A* over a node graph (report §6, fig. 7) with the `pathfinding` crate.
//!
//! Nodes are the planning waypoints and targets; two nodes are adjacent when
//! the straight segment between them is clear of the obstacles inflated by
//! the robot radius (and of the walls). Edge cost `g` is the Euclidean
//! length (report eq. 28). The heuristic is the Euclidean distance to the
//! goal, which never exceeds the remaining cost of any path (triangle
//! inequality), so A* returns the optimum. The report's Manhattan heuristic
//! (eq. 29) can exceed the true remaining cost by up to √2 with Euclidean
//! costs; it is not admissible and A* may then return a longer path (see
//! the test `manhattan_is_not_admissible_with_euclidean_costs`).
//!
//! Costs are integers (micrometres, what `pathfinding` needs): edges round
//! UP and the heuristic rounds DOWN, which keeps the heuristic admissible
//! and consistent after rounding.

use pathfinding::prelude::astar;

use super::dist;
use super::field::Field;

/// Heuristic used by [`NodeGraph::plan_with`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heuristic {
    /// Straight-line distance: admissible with Euclidean edge costs.
    Euclidean,
    /// `|Δx| + |Δy|` (report eq. 29): NOT admissible with Euclidean costs.
    Manhattan,
}

const UM_PER_M: f64 = 1e6;

fn cost_um(len_m: f64) -> u64 {
    (len_m * UM_PER_M).ceil() as u64
}

/// The planning graph.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeGraph {
    pub nodes_m: Vec<[f64; 2]>,
    /// `adjacency[i]` = neighbours of `i` with their cost in µm.
    pub adjacency: Vec<Vec<(usize, u64)>>,
}

impl NodeGraph {
    /// Explicit graph (nodes and undirected edges).
    pub fn from_edges(nodes_m: Vec<[f64; 2]>, edges: &[(usize, usize)]) -> Self {
        let mut adjacency = vec![Vec::new(); nodes_m.len()];
        for &(a, b) in edges {
            if a < nodes_m.len() && b < nodes_m.len() && a != b {
                let c = cost_um(dist(nodes_m[a], nodes_m[b]));
                adjacency[a].push((b, c));
                adjacency[b].push((a, c));
            }
        }
        Self { nodes_m, adjacency }
    }

    /// Visibility graph of `nodes_m`: every pair whose segment a disc of
    /// radius `robot_radius_m` can sweep without touching an obstacle, and
    /// no longer than `max_edge_m`.
    pub fn build(
        nodes_m: Vec<[f64; 2]>,
        field: &Field,
        robot_radius_m: f64,
        max_edge_m: f64,
    ) -> Self {
        let mut edges = Vec::new();
        for i in 0..nodes_m.len() {
            for j in (i + 1)..nodes_m.len() {
                let (a, b) = (nodes_m[i], nodes_m[j]);
                if dist(a, b) <= max_edge_m && field.segment_is_free(a, b, robot_radius_m) {
                    edges.push((i, j));
                }
            }
        }
        Self::from_edges(nodes_m, &edges)
    }

    pub fn len(&self) -> usize {
        self.nodes_m.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes_m.is_empty()
    }

    /// Index of the node nearest to `p`.
    pub fn nearest(&self, p: [f64; 2]) -> Option<usize> {
        (0..self.nodes_m.len())
            .min_by(|&a, &b| dist(self.nodes_m[a], p).total_cmp(&dist(self.nodes_m[b], p)))
    }

    /// Shortest path `start → goal` (node indices, length in m) with the
    /// Euclidean heuristic; `blocked(a, b)` removes edges (e.g. near the
    /// opponent).
    pub fn plan(
        &self,
        start: usize,
        goal: usize,
        blocked: impl Fn(usize, usize) -> bool,
    ) -> Option<(Vec<usize>, f64)> {
        self.plan_with(start, goal, Heuristic::Euclidean, blocked)
    }

    /// A* with a chosen heuristic.
    pub fn plan_with(
        &self,
        start: usize,
        goal: usize,
        heuristic: Heuristic,
        blocked: impl Fn(usize, usize) -> bool,
    ) -> Option<(Vec<usize>, f64)> {
        if start >= self.len() || goal >= self.len() {
            return None;
        }
        let g = self.nodes_m[goal];
        let h = |&n: &usize| {
            let p = self.nodes_m[n];
            let d = match heuristic {
                Heuristic::Euclidean => dist(p, g),
                Heuristic::Manhattan => (p[0] - g[0]).abs() + (p[1] - g[1]).abs(),
            };
            (d * UM_PER_M).floor() as u64
        };
        let succ = |&n: &usize| {
            self.adjacency[n]
                .iter()
                .filter(|(m, _)| !blocked(n, *m))
                .copied()
                .collect::<Vec<_>>()
        };
        let (path, c) = astar(&start, succ, h, |&n| n == goal)?;
        Some((path, c as f64 / UM_PER_M))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manhattan_is_not_admissible_with_euclidean_costs() {
        // S = (0,0), G = (10,10). Optimal: S → A(5,5) → G, 14.14. Alternative:
        // S → B(6,10) → G, 15.66. Manhattan rates A at 7.07 + 10 = 17.07 (it
        // overestimates the diagonal by 41 %) and B at 11.66 + 4 = 15.66, so
        // G is reached through B and popped before A is expanded.
        let nodes = vec![[0.0, 0.0], [5.0, 5.0], [6.0, 10.0], [10.0, 10.0]];
        let g = NodeGraph::from_edges(nodes, &[(0, 1), (1, 3), (0, 2), (2, 3)]);
        let (pm, cm) = g
            .plan_with(0, 3, Heuristic::Manhattan, |_, _| false)
            .unwrap();
        let (pe, ce) = g.plan(0, 3, |_, _| false).unwrap();
        assert_eq!(pe, vec![0, 1, 3]);
        assert!((ce - 200f64.sqrt()).abs() < 1e-5);
        assert_eq!(pm, vec![0, 2, 3], "Manhattan found {pm:?}");
        assert!(cm > ce + 1.0);
    }

    #[test]
    fn euclidean_a_star_matches_dijkstra_on_the_field_graph() {
        let f = Field::eurobot();
        let mut nodes = f.waypoints_m.clone();
        nodes.extend(f.targets_m.iter().copied());
        let g = NodeGraph::build(nodes, &f, 0.2, 1.5);
        for s in 0..g.len() {
            let dij = pathfinding::prelude::dijkstra_all(&s, |&n| g.adjacency[n].clone());
            for t in 0..g.len() {
                if s == t {
                    continue;
                }
                let a = g.plan(s, t, |_, _| false).map(|(_, c)| c);
                let d = dij.get(&t).map(|(_, c)| *c as f64 / 1e6);
                match (a, d) {
                    (Some(a), Some(d)) => assert!((a - d).abs() < 1e-9, "{s}->{t}: {a} vs {d}"),
                    (None, None) => {}
                    other => panic!("{s}->{t}: {other:?}"),
                }
            }
        }
        // Connected, and no edge crosses the central obstacle.
        for t in 1..g.len() {
            assert!(g.plan(0, t, |_, _| false).is_some(), "node {t} unreachable");
        }
        for (i, adj) in g.adjacency.iter().enumerate() {
            for (j, _) in adj {
                assert!(f.segment_is_free(g.nodes_m[i], g.nodes_m[*j], 0.2));
            }
        }
    }

    #[test]
    fn blocked_edges_force_a_detour() {
        let nodes = vec![[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]];
        let g = NodeGraph::from_edges(nodes, &[(0, 1), (0, 2), (2, 1)]);
        let (p, _) = g
            .plan(0, 1, |a, b| (a, b) == (0, 1) || (a, b) == (1, 0))
            .unwrap();
        assert_eq!(p, vec![0, 2, 1]);
        assert!(g.plan(0, 1, |_, _| true).is_none());
    }
}
