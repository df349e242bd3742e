//! Nearest and radius queries over tree nodes, through kiddo's k-d tree (distances squared).

use kiddo::{MutableKdTree, SquaredEuclidean};

/// Node positions by id.
#[derive(Debug, Default)]
pub struct NodeIndex {
    tree: MutableKdTree<f64, 2>,
    len: usize,
}

impl NodeIndex {
    /// Adds a node; callers drop nodes that coincide with existing ones first (kiddo refuses
    /// more than a bucket's worth of equal coordinates).
    pub fn add(&mut self, p: [f64; 2], id: u32) -> bool {
        let ok = self.tree.add(&p, id).is_ok();
        self.len += usize::from(ok);
        ok
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The nearest node and its squared distance.
    pub fn nearest(&self, p: [f64; 2]) -> Option<(u32, f64)> {
        if self.len == 0 {
            return None;
        }
        let r = self
            .tree
            .query(&p)
            .nearest_one::<SquaredEuclidean<f64>>()
            .execute();
        Some((r.item, r.distance))
    }

    /// Every node within `radius` (not squared), with squared distances, nearest first.
    pub fn within(&self, p: [f64; 2], radius: f64) -> Vec<(u32, f64)> {
        if self.len == 0 {
            return Vec::new();
        }
        self.tree
            .query(&p)
            .within::<SquaredEuclidean<f64>>(radius * radius)
            .execute()
            .into_iter()
            .map(|r| (r.item, r.distance))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    /// kiddo against brute force, growing the tree one node at a time as the planner does
    /// (kiddo logs an internal "leaf array should be contiguous" warning on some rebuilds;
    /// this checks the answers stay exact through them).
    #[test]
    fn nearest_and_within_match_brute_force_while_growing() {
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(9);
        let mut idx = NodeIndex::default();
        let mut pts: Vec<[f64; 2]> = Vec::new();
        for id in 0..6000u32 {
            // Clustered points, like a tree's small steps.
            let base = pts
                .get(rng.random_range(0..pts.len().max(1)))
                .copied()
                .unwrap_or([5.0, 4.0]);
            let p = [
                base[0] + rng.random_range(-0.3..0.3),
                base[1] + rng.random_range(-0.3..0.3),
            ];
            assert!(idx.add(p, id));
            pts.push(p);
            if id % 97 == 0 {
                let q = [rng.random_range(0.0..10.0), rng.random_range(0.0..8.0)];
                let d2 = |a: [f64; 2]| (a[0] - q[0]).powi(2) + (a[1] - q[1]).powi(2);
                let best = pts.iter().map(|&a| d2(a)).fold(f64::INFINITY, f64::min);
                let (_, got) = idx.nearest(q).unwrap();
                assert!(
                    (got - best).abs() < 1e-12,
                    "nearest {got} vs {best} at {id}"
                );
                let within = idx.within(q, 0.7).len();
                assert_eq!(
                    within,
                    pts.iter().filter(|&&a| d2(a) <= 0.49).count(),
                    "within at {id}"
                );
            }
        }
    }
}
