//! The search tree: nodes with their parent, cost and children, the k-d indexes of `T_all`
//! and `T_tree`, and reparenting that passes a cost change to every descendant.

use super::super::cbf::State;
use super::super::index::NodeIndex;

#[derive(Debug, Clone)]
pub(super) struct Node {
    pub(super) s: State,
    pub(super) parent: Option<u32>,
    pub(super) cost: f64,
    pub(super) children: Vec<u32>,
}

pub(super) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

pub(super) struct Tree {
    pub(super) nodes: Vec<Node>,
    pub(super) all: NodeIndex,
    pub(super) tree: NodeIndex,
}

impl Tree {
    pub(super) fn is_ancestor(&self, anc: u32, mut n: u32) -> bool {
        loop {
            if n == anc {
                return true;
            }
            match self.nodes[n as usize].parent {
                Some(p) => n = p,
                None => return false,
            }
        }
    }

    pub(super) fn reparent(&mut self, n: u32, new_parent: u32, new_cost: f64) {
        if let Some(old) = self.nodes[n as usize].parent {
            self.nodes[old as usize].children.retain(|&c| c != n);
        }
        self.nodes[n as usize].parent = Some(new_parent);
        self.nodes[new_parent as usize].children.push(n);
        let delta = new_cost - self.nodes[n as usize].cost;
        let mut stack = vec![n];
        while let Some(k) = stack.pop() {
            self.nodes[k as usize].cost += delta;
            stack.extend(self.nodes[k as usize].children.iter().copied());
        }
    }
}
