//! Edge checks: a straight segment against the traversability grid (every crossed cell) and
//! the barriers (`h >= 0` at every point where a barrier is active, decided exactly by
//! [`BarrierSet::segment_safe`]).

use crate::barrier::BarrierSet;
use crate::grid::{OccupancyGrid, for_each_cell};

/// Planning through unknown space at a cost: the map as seen (the same shape as the world's
/// grid), and what a metre through its unknown cells costs beyond a metre.
#[derive(Debug, Clone, Copy)]
pub struct UnknownCost<'a> {
    pub seen: &'a OccupancyGrid,
    pub extra_per_m: f64,
}

/// What edges are checked against.
#[derive(Debug)]
pub struct World<'a> {
    pub grid: &'a OccupancyGrid,
    /// Known free and clear of every obstacle and unknown cell by the inflation radius.
    pub traversable: &'a [bool],
    pub barriers: &'a BarrierSet,
    /// Clearance of each cell to raw occupied cells (metres): reported along the path.
    pub clearance_m: &'a [f64],
    /// Clearance of each cell to occupied and unknown cells: escape edges never lower it.
    pub clearance_blocked_m: &'a [f64],
    /// What planning through unknown cells costs, where the world lets it (else `None`: an
    /// edge costs its length).
    pub unknown_cost: Option<UnknownCost<'a>>,
}

impl<'a> World<'a> {
    /// What edges are checked against, from the grid, its inflation and its barriers.
    pub fn new(
        grid: &'a OccupancyGrid,
        inflated: &'a crate::grid::Inflated,
        barriers: &'a BarrierSet,
    ) -> Self {
        World {
            grid,
            traversable: &inflated.traversable,
            barriers,
            clearance_m: &inflated.clearance_to_occupied_m,
            clearance_blocked_m: &inflated.clearance_to_blocked_m,
            unknown_cost: None,
        }
    }

    /// What the planner pays for the straight edge from `a` to `b` beyond its length `len`:
    /// with an unknown cost, `extra_per_m` times the length through unknown cells (the share
    /// of its cells that are unknown); else 0. Never negative, so the length stays a lower
    /// bound of an edge's cost.
    pub fn extra_cost(&self, a: [f64; 2], b: [f64; 2], len: f64) -> f64 {
        match self.unknown_cost.filter(|u| u.extra_per_m > 0.0) {
            Some(u) => len * u.extra_per_m * self.unknown_share(u.seen, a, b),
            None => 0.0,
        }
    }

    /// The share of the cells from `a` to `b` that are unknown in `seen`.
    fn unknown_share(&self, seen: &OccupancyGrid, a: [f64; 2], b: [f64; 2]) -> f64 {
        let (mut n, mut unknown) = (0usize, 0usize);
        for_each_cell(a, b, seen.origin, seen.resolution_m, |c, r| {
            n += 1;
            let inside =
                c >= 0 && r >= 0 && (c as usize) < seen.width && (r as usize) < seen.height;
            unknown += usize::from(
                inside && seen.get(c as usize, r as usize) == crate::grid::Cell::Unknown,
            );
        });
        unknown as f64 / n.max(1) as f64
    }

    /// Whether the cell at (`c`, `r`) costs extra (unknown, with an unknown cost).
    pub fn costs_extra(&self, c: usize, r: usize) -> Option<f64> {
        self.unknown_cost
            .filter(|u| u.extra_per_m > 0.0 && u.seen.get(c, r) == crate::grid::Cell::Unknown)
            .map(|u| u.extra_per_m)
    }

    fn cell_ok(&self, c: i64, r: i64) -> bool {
        c >= 0
            && r >= 0
            && (c as usize) < self.grid.width
            && (r as usize) < self.grid.height
            && self.traversable[r as usize * self.grid.width + c as usize]
    }

    /// Every cell the segment crosses is traversable.
    pub fn segment_on_grid(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let mut ok = true;
        for_each_cell(a, b, self.grid.origin, self.grid.resolution_m, |c, r| {
            ok &= self.cell_ok(c, r)
        });
        ok
    }

    /// `h >= 0` for every barrier at every point of the segment where it is active (exact).
    pub fn segment_safe(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.barriers.segment_safe(a, b)
    }

    /// The full edge check.
    pub fn edge_ok(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        self.segment_on_grid(a, b) && self.segment_safe(a, b)
    }

    pub fn point_ok(&self, p: [f64; 2]) -> bool {
        self.grid
            .cell_of(p)
            .is_some_and(|(c, r)| self.traversable[r * self.grid.width + c])
            && self.barriers.is_safe(p)
    }

    /// Clearance to raw obstacles of the cell holding `p` (a lower bound for `p` itself).
    pub fn clearance(&self, p: [f64; 2]) -> f64 {
        self.grid
            .cell_of(p)
            .map_or(0.0, |(c, r)| self.clearance_m[r * self.grid.width + c])
    }

    /// An escape edge out of the inflated margin: every crossed cell is known free and the
    /// clearance to occupied and unknown cells never decreases from `a` to `b` (sampled every
    /// quarter cell), so the edge only ever moves away from what it must not touch.
    pub fn escape_ok(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let g = self.grid;
        let mut raw_free = true;
        for_each_cell(a, b, g.origin, g.resolution_m, |c, r| {
            raw_free &= c >= 0
                && r >= 0
                && (c as usize) < g.width
                && (r as usize) < g.height
                && g.get(c as usize, r as usize) == crate::grid::Cell::Free;
        });
        if !raw_free {
            return false;
        }
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let n = (len / (g.resolution_m / 4.0)).ceil().max(1.0) as usize;
        let blocked = |p: [f64; 2]| {
            g.cell_of(p)
                .map_or(0.0, |(c, r)| self.clearance_blocked_m[r * g.width + c])
        };
        let mut last = blocked(a);
        for k in 1..=n {
            let s = k as f64 / n as f64;
            let c = blocked([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])]);
            if c < last {
                return false;
            }
            last = c;
        }
        true
    }
}

/// Whether `to` can be reached from `from` through traversable cells (4-connected, so no
/// diagonal squeezes between two blocked cells).
pub fn reachable(
    grid: &OccupancyGrid,
    traversable: &[bool],
    from: (usize, usize),
    to: (usize, usize),
) -> bool {
    let w = grid.width;
    let (s, t) = (from.1 * w + from.0, to.1 * w + to.0);
    if !traversable[s] || !traversable[t] {
        return false;
    }
    let mut seen = vec![false; traversable.len()];
    let mut stack = vec![s];
    seen[s] = true;
    while let Some(i) = stack.pop() {
        if i == t {
            return true;
        }
        let (c, r) = (i % w, i / w);
        let mut push = |j: usize| {
            if traversable[j] && !seen[j] {
                seen[j] = true;
                stack.push(j);
            }
        };
        if c > 0 {
            push(i - 1);
        }
        if c + 1 < w {
            push(i + 1);
        }
        if r > 0 {
            push(i - w);
        }
        if r + 1 < grid.height {
            push(i + w);
        }
    }
    false
}
