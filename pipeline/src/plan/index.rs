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
