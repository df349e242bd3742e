//! The grid guide: a short 8-connected chain of cells (no corner cutting; weighted A*, at most
//! 1.5 times the shortest) whose whole squares are traversable and barrier-safe, from the cell
//! of one point to the cell of another.
//!
//! A square is barrier-safe when every barrier whose closed window meets it has `h >= 0` over
//! the whole intersection ([`crate::barrier::BarrierSet::cell_safe`]'s box bounds), so every
//! point of a chain's squares is in the safe set. The straight segment between the centres of
//! two neighbouring squares stays inside them (a diagonal step also needs both side squares, so
//! it passes the shared corner with room on both sides): the chain is a verified path as it
//! stands. It is shortened by string pulling (each leg reaches as far along the chain as a
//! verified straight edge does), and serves the planner twice: its cells bias the sampling
//! ahead of the tree, and where the sampler has not reached the goal within a budget the
//! pulled chain joins the tree as a solution, so a path is found wherever such a chain exists
//! (resolution completeness). Safety of squares is computed lazily, only for the cells A*
//! touches.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use super::check::World;

/// Weighted A*: the heuristic counts 1.5 times, so the search heads for the goal instead of
/// evaluating every square as near as the optimal chain (on an 80 m x 60 m map with 300
/// obstacles: 7,837 squares evaluated instead of 242,640, 13 ms instead of 450). The chain is
/// at most 1.5 times the shortest (1.2 % longer there); it is string-pulled, and the planner
/// refines what it seeds. Completeness is unchanged: a chain is found wherever one exists.
const HEURISTIC_WEIGHT: f64 = 1.5;

/// Lazily computed square safety: 0 not yet known, 1 safe, 2 not.
struct Squares<'w, 'a> {
    world: &'w World<'a>,
    state: Vec<u8>,
    bounders: Vec<crate::barrier::poly::CellBounds>,
}

impl Squares<'_, '_> {
    fn safe(&mut self, c: i64, r: i64) -> bool {
        let g = self.world.grid;
        if c < 0 || r < 0 || c as usize >= g.width || r as usize >= g.height {
            return false;
        }
        let i = r as usize * g.width + c as usize;
        if self.state[i] == 0 {
            let ok = self.world.traversable[i] && {
                let (lo, hi) = g.cell_box(c as usize, r as usize);
                self.world.barriers.cell_safe(&self.bounders, lo, hi)
            };
            self.state[i] = if ok { 1 } else { 2 };
        }
        self.state[i] == 1
    }
}

/// The cells, as centres, of a short chain (within 1.5 times the shortest) from a square
/// holding or verifiably joined to `from` to one joined to `to`, with `from` and `to` at its
/// ends; `None`: no chain exists.
pub fn chain(world: &World<'_>, from: [f64; 2], to: [f64; 2]) -> Option<Vec<[f64; 2]>> {
    let g = world.grid;
    let mut sq = Squares {
        world,
        state: vec![0; g.width * g.height],
        bounders: world.barriers.cell_bounders(g.resolution_m),
    };
    let starts = sq.joins(from);
    let goals = sq.joins(to);
    if starts.is_empty() || goals.is_empty() {
        return None;
    }
    let cells = sq.search(&starts, &goals)?;
    let mut out = Vec::with_capacity(cells.len() + 2);
    out.push(from);
    out.extend(cells.into_iter().map(|i| sq.center(i)));
    out.push(to);
    out.dedup_by(|a, b| a == b);
    Some(out)
}

impl Squares<'_, '_> {
    fn center(&self, i: usize) -> [f64; 2] {
        let g = self.world.grid;
        g.cell_center(i % g.width, i / g.width)
    }

    /// The squares `p` joins by a verified straight edge: its own, or those next to it.
    fn joins(&mut self, p: [f64; 2]) -> Vec<usize> {
        let w = self.world.grid.width;
        let Some((c, r)) = self.world.grid.cell_of(p) else {
            return vec![];
        };
        let (c, r) = (c as i64, r as i64);
        if self.safe(c, r) {
            return vec![r as usize * w + c as usize];
        }
        let mut v = vec![];
        for dr in -1..=1 {
            for dc in -1..=1 {
                let (cc, rr) = (c + dc, r + dr);
                if self.safe(cc, rr) {
                    let i = rr as usize * w + cc as usize;
                    if self.world.edge_ok(p, self.center(i)) {
                        v.push(i);
                    }
                }
            }
        }
        v
    }

    /// Weighted A* over safe squares (8-connected, unknown space at the world's extra cost)
    /// from any of `starts` to any of `goals`: the squares of the chain found, in order.
    fn search(&mut self, starts: &[usize], goals: &[usize]) -> Option<Vec<usize>> {
        let (world, g) = (self.world, self.world.grid);
        let (res, w) = (g.resolution_m, g.width);
        let goal_c: Vec<[f64; 2]> = goals.iter().map(|&i| self.center(i)).collect();
        let h = |p: [f64; 2]| {
            goal_c
                .iter()
                .map(|q| {
                    let (dx, dy) = ((p[0] - q[0]).abs(), (p[1] - q[1]).abs());
                    dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
                })
                .fold(f64::INFINITY, f64::min)
                * HEURISTIC_WEIGHT
        };
        let mut dist = vec![f64::INFINITY; g.width * g.height];
        let mut prev = vec![u32::MAX; g.width * g.height];
        let mut heap = BinaryHeap::new();
        // Keys in micrometres, so the heap orders integers. Among equal `f`, the cell nearer
        // the goal (smaller `h`) first: with the octile heuristic a whole open parallelogram
        // between the ends has one `f`, and without this A* expands all of it.
        let key = |f: f64| Reverse((f * 1e6) as u64);
        for &s in starts {
            dist[s] = 0.0;
            let hs = h(self.center(s));
            heap.push((key(hs), key(hs), s));
        }
        let mut reached = None;
        while let Some((Reverse(k), _, i)) = heap.pop() {
            if goals.contains(&i) {
                reached = Some(i);
                break;
            }
            let d = dist[i];
            if (k as f64) * 1e-6 > d + h(self.center(i)) + 1e-6 {
                continue;
            }
            let (c, r) = ((i % w) as i64, (i / w) as i64);
            let mut next = Vec::with_capacity(8);
            crate::grid::steps8(
                c,
                r,
                |cc, rr| self.safe(cc, rr),
                |cc, rr, diagonal| next.push((cc, rr, diagonal)),
            );
            for (cc, rr, diagonal) in next {
                let j = rr as usize * w + cc as usize;
                let step = if diagonal {
                    std::f64::consts::SQRT_2 * res
                } else {
                    res
                };
                // A step into unknown space costs more where the world plans through it at a
                // cost (the heuristic, the octile length, stays a lower bound).
                let extra = world.costs_extra(cc as usize, rr as usize).unwrap_or(0.0);
                let nd = d + step * (1.0 + extra);
                if nd < dist[j] {
                    dist[j] = nd;
                    prev[j] = i as u32;
                    let hj = h(self.center(j));
                    heap.push((key(nd + hj), key(hj), j));
                }
            }
        }
        let mut i = reached?;
        let mut cells = vec![i];
        while prev[i] != u32::MAX {
            i = prev[i] as usize;
            cells.push(i);
        }
        cells.reverse();
        Some(cells)
    }
}

/// String pulling: from each point, the farthest later point of `chain` that a verified
/// straight edge reaches (the chain's own steps always pass, so this never fails).
pub fn pull(world: &World<'_>, chain: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let Some(&first) = chain.first() else {
        return out;
    };
    out.push(first);
    let mut i = 0;
    while i + 1 < chain.len() {
        let mut j = i + 1;
        while j + 1 < chain.len() && world.edge_ok(chain[i], chain[j + 1]) {
            j += 1;
        }
        out.push(chain[j]);
        i = j;
    }
    out
}
