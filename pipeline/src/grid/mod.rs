//! The 2D occupancy grid and its ROS map_server form.
//!
//! Cell `(col, row)` covers `[origin + col * res, origin + (col + 1) * res)` in x and likewise
//! in y; row 0 is the bottom of the map (smallest y). `origin` is the lower-left corner of the
//! lower-left cell, as in map_server's YAML.

mod build;
mod inflate;
mod map_io;
mod trace;

pub use build::{Aged, GridBuilder, GridConfig, GridError};
pub use inflate::{
    Inflated, Place, clearance_m, inflate, inflate_capped, inflate_update, squared_distance,
    within_m,
};
pub use map_io::{MAX_COORD_M, MapError, PgmError, parse_map, read_map, write_map};
pub use trace::{floor_i, for_each_cell, key3};

/// The 8-connected steps out of cell `(c, r)` into cells where `open` holds, without corner
/// cutting (a diagonal step needs both cells beside it open): `step(c2, r2, diagonal)`.
pub fn steps8(
    c: i64,
    r: i64,
    mut open: impl FnMut(i64, i64) -> bool,
    mut step: impl FnMut(i64, i64, bool),
) {
    for (dc, dr) in [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ] {
        let diagonal = dc != 0 && dr != 0;
        if open(c + dc, r + dr) && (!diagonal || (open(c + dc, r) && open(c, r + dr))) {
            step(c + dc, r + dr, diagonal);
        }
    }
}

/// What is known about a cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u8)]
pub enum Cell {
    Unknown = 0,
    Free = 1,
    Occupied = 2,
}

/// A row-major occupancy grid in the `map` frame.
#[derive(Debug, Clone, PartialEq)]
pub struct OccupancyGrid {
    pub origin: [f64; 2],
    pub resolution_m: f64,
    pub width: usize,
    pub height: usize,
    pub cells: Vec<Cell>,
}

impl OccupancyGrid {
    pub fn new(
        origin: [f64; 2],
        resolution_m: f64,
        width: usize,
        height: usize,
        fill: Cell,
    ) -> Self {
        OccupancyGrid {
            origin,
            resolution_m,
            width,
            height,
            cells: vec![fill; width * height],
        }
    }

    pub fn get(&self, col: usize, row: usize) -> Cell {
        self.cells[row * self.width + col]
    }

    pub fn set(&mut self, col: usize, row: usize, c: Cell) {
        self.cells[row * self.width + col] = c;
    }

    /// The cell holding a point, if it is on the map.
    pub fn cell_of(&self, p: [f64; 2]) -> Option<(usize, usize)> {
        let c = ((p[0] - self.origin[0]) / self.resolution_m).floor();
        let r = ((p[1] - self.origin[1]) / self.resolution_m).floor();
        (c >= 0.0 && r >= 0.0 && (c as usize) < self.width && (r as usize) < self.height)
            .then_some((c as usize, r as usize))
    }

    /// The upper-right corner of the map (the origin is the lower-left).
    pub fn max_corner(&self) -> [f64; 2] {
        [
            self.origin[0] + self.width as f64 * self.resolution_m,
            self.origin[1] + self.height as f64 * self.resolution_m,
        ]
    }

    /// Lower-left and upper-right corners of a cell.
    pub fn cell_box(&self, col: usize, row: usize) -> ([f64; 2], [f64; 2]) {
        let lo = [
            self.origin[0] + col as f64 * self.resolution_m,
            self.origin[1] + row as f64 * self.resolution_m,
        ];
        (lo, [lo[0] + self.resolution_m, lo[1] + self.resolution_m])
    }

    pub fn cell_center(&self, col: usize, row: usize) -> [f64; 2] {
        let (lo, _) = self.cell_box(col, row);
        [
            lo[0] + self.resolution_m / 2.0,
            lo[1] + self.resolution_m / 2.0,
        ]
    }

    /// The exact distance from `p` to the nearest point of a cell that is not known free
    /// (occupied, unknown, or off the map), looked for within `reach_m` of `p`; `reach_m`
    /// when there is none that close. 0 inside such a cell.
    pub fn clearance_at(&self, p: [f64; 2], reach_m: f64) -> f64 {
        self.distance_to(p, reach_m, |c| c != Some(Cell::Free))
    }

    /// [`clearance_at`](Self::clearance_at) to occupied cells only (what a robot's own
    /// obstacle map holds: unknown and off-map cells are no obstacle to it).
    pub fn obstacle_clearance_at(&self, p: [f64; 2], reach_m: f64) -> f64 {
        self.distance_to(p, reach_m, |c| c == Some(Cell::Occupied))
    }

    /// The exact distance from `p` to the nearest cell that `counts` (given the cell, `None`
    /// off the map), within `reach_m`; `reach_m` when none is that close.
    fn distance_to(&self, p: [f64; 2], reach_m: f64, counts: impl Fn(Option<Cell>) -> bool) -> f64 {
        let res = self.resolution_m;
        if !(p[0].is_finite() && p[1].is_finite() && reach_m > 0.0 && res > 0.0) {
            return 0.0;
        }
        let cell = |v: f64, o: f64| ((v - o) / res).floor() as i64;
        let (c0, c1) = (
            cell(p[0] - reach_m, self.origin[0]),
            cell(p[0] + reach_m, self.origin[0]),
        );
        let (r0, r1) = (
            cell(p[1] - reach_m, self.origin[1]),
            cell(p[1] + reach_m, self.origin[1]),
        );
        let mut best = reach_m;
        for r in r0..=r1 {
            for c in c0..=c1 {
                let on_map =
                    c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height;
                let here = on_map.then(|| self.get(c as usize, r as usize));
                if !counts(here) {
                    continue;
                }
                let lo = [
                    self.origin[0] + c as f64 * res,
                    self.origin[1] + r as f64 * res,
                ];
                let dx = (lo[0] - p[0]).max(p[0] - (lo[0] + res)).max(0.0);
                let dy = (lo[1] - p[1]).max(p[1] - (lo[1] + res)).max(0.0);
                best = best.min(dx.hypot(dy));
            }
        }
        best
    }

    /// The heading (rad) from `p` towards the cells not seen free (unknown, occupied or off
    /// the map) whose centres lie within `reach_m`: the mean of their unit directions; `None`
    /// when there are none, or when they lie all round `p` evenly.
    pub fn towards_unseen(&self, p: [f64; 2], reach_m: f64) -> Option<f64> {
        let res = self.resolution_m;
        if !(p[0].is_finite() && p[1].is_finite() && reach_m > 0.0 && res > 0.0) {
            return None;
        }
        let n = (reach_m / res).ceil() as i64 + 1;
        let c0 = ((p[0] - self.origin[0]) / res).floor() as i64;
        let r0 = ((p[1] - self.origin[1]) / res).floor() as i64;
        let (mut sx, mut sy, mut k) = (0.0, 0.0, 0);
        for r in r0 - n..=r0 + n {
            for c in c0 - n..=c0 + n {
                let on_map =
                    c >= 0 && r >= 0 && (c as usize) < self.width && (r as usize) < self.height;
                if on_map && self.get(c as usize, r as usize) == Cell::Free {
                    continue;
                }
                let dx = self.origin[0] + (c as f64 + 0.5) * res - p[0];
                let dy = self.origin[1] + (r as f64 + 0.5) * res - p[1];
                let d = dx.hypot(dy);
                if d > reach_m || d < 1e-9 {
                    continue;
                }
                (sx, sy, k) = (sx + dx / d, sy + dy / d, k + 1);
            }
        }
        (k > 0 && sx.hypot(sy) > 0.05 * k as f64).then(|| sy.atan2(sx))
    }

    pub fn count(&self, c: Cell) -> usize {
        self.cells.iter().filter(|&&x| x == c).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The heading towards cells not seen free is theirs: one unknown cell to the east, two
    /// to the north-west and south-west (their mean west), none, or a ring all round.
    #[test]
    fn the_heading_towards_unseen_cells_is_their_mean_direction() {
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.1, 21, 21, Cell::Free);
        let p = [1.05, 1.05];
        assert_eq!(g.towards_unseen(p, 0.3), None);
        g.set(12, 10, Cell::Unknown);
        let east = g.towards_unseen(p, 0.3).unwrap();
        assert!(east.abs() < 1e-9, "{east}");
        g.set(12, 10, Cell::Free);
        g.set(8, 12, Cell::Unknown);
        g.set(8, 8, Cell::Occupied);
        let west = g.towards_unseen(p, 0.3).unwrap();
        assert!((west.abs() - std::f64::consts::PI).abs() < 1e-9, "{west}");
        for (c, r) in [(12, 10), (8, 10), (10, 12), (10, 8), (12, 12), (12, 8)] {
            g.set(c, r, Cell::Unknown);
        }
        assert_eq!(g.towards_unseen(p, 0.3), None, "all round");
    }

    /// Distance from `p` to every blocked square of the grid and of a ring of off-map cells
    /// wide enough to hold `p` and `reach` around it (the outside is blocked), by brute force.
    fn brute(g: &OccupancyGrid, p: [f64; 2], reach: f64) -> f64 {
        let ring = 40;
        let mut best = reach;
        for r in -ring..g.height as i64 + ring {
            for c in -ring..g.width as i64 + ring {
                let on = c >= 0 && r >= 0 && c < g.width as i64 && r < g.height as i64;
                if on && g.get(c as usize, r as usize) == Cell::Free {
                    continue;
                }
                let lo = [
                    g.origin[0] + c as f64 * g.resolution_m,
                    g.origin[1] + r as f64 * g.resolution_m,
                ];
                let hi = [lo[0] + g.resolution_m, lo[1] + g.resolution_m];
                let dx = (lo[0] - p[0]).max(p[0] - hi[0]).max(0.0);
                let dy = (lo[1] - p[1]).max(p[1] - hi[1]).max(0.0);
                best = best.min(dx.hypot(dy));
            }
        }
        best
    }

    /// Distance from `p` to every occupied cell of the grid (off the map is free), by brute
    /// force.
    fn brute_on_map(g: &OccupancyGrid, p: [f64; 2], reach: f64) -> f64 {
        let mut best = reach;
        for r in 0..g.height {
            for c in 0..g.width {
                if g.get(c, r) != Cell::Occupied {
                    continue;
                }
                let (lo, hi) = g.cell_box(c, r);
                let dx = (lo[0] - p[0]).max(p[0] - hi[0]).max(0.0);
                let dy = (lo[1] - p[1]).max(p[1] - hi[1]).max(0.0);
                best = best.min(dx.hypot(dy));
            }
        }
        best
    }

    proptest! {
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// The local search finds what a search over every cell finds.
        #[test]
        fn clearance_at_matches_brute_force(
            w in 1usize..20, h in 1usize..20,
            cells in proptest::collection::vec(0u8..3, 400),
            fx in -0.3f64..1.3, fy in -0.3f64..1.3, reach in 0.01f64..0.6,
        ) {
            let mut g = OccupancyGrid::new([-0.4, 0.3], 0.05, w, h, Cell::Free);
            for (i, c) in g.cells.iter_mut().enumerate() {
                *c = match cells[i] { 0 => Cell::Occupied, 1 => Cell::Unknown, _ => Cell::Free };
            }
            let p = [-0.4 + fx * w as f64 * 0.05, 0.3 + fy * h as f64 * 0.05];
            let got = g.clearance_at(p, reach);
            prop_assert!((got - brute(&g, p, reach)).abs() < 1e-12, "{} vs {}", got, brute(&g, p, reach));
            // Occupied cells only: the same search on a grid whose other cells are free.
            let mut occ = g.clone();
            for c in occ.cells.iter_mut() {
                if *c != Cell::Occupied {
                    *c = Cell::Free;
                }
            }
            let got = g.obstacle_clearance_at(p, reach);
            let want = brute_on_map(&occ, p, reach);
            prop_assert!((got - want).abs() < 1e-12, "{} vs {}", got, want);
        }
    }

    #[test]
    fn clearance_at_is_exact_beside_one_obstacle() {
        // A free 20 x 20 map of 0.1 m cells with one occupied cell [1.0, 1.1) x [1.0, 1.1).
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.1, 20, 20, Cell::Free);
        g.set(10, 10, Cell::Occupied);
        assert!((g.clearance_at([0.76, 1.05], 0.5) - 0.24).abs() < 1e-12);
        assert!((g.clearance_at([1.3, 1.4], 0.5) - 0.2f64.hypot(0.3)).abs() < 1e-12);
        assert_eq!(g.clearance_at([1.05, 1.05], 0.5), 0.0);
        // Nothing within reach: the reach itself. The map's edge counts as blocked.
        assert_eq!(g.clearance_at([0.5, 0.5], 0.2), 0.2);
        assert!((g.clearance_at([0.15, 0.5], 0.5) - 0.15).abs() < 1e-12);
    }
}
