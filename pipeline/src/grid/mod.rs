//! The 2D occupancy grid and its ROS map_server form.
//!
//! Cell `(col, row)` covers `[origin + col * res, origin + (col + 1) * res)` in x and likewise
//! in y; row 0 is the bottom of the map (smallest y). `origin` is the lower-left corner of the
//! lower-left cell, as in map_server's YAML.

mod build;
mod inflate;
mod map_io;
mod trace;

pub use build::{GridBuilder, GridConfig};
pub use inflate::{Inflated, Place, clearance_m, inflate, squared_distance, within_m};
pub use map_io::{MAX_COORD_M, MapError, parse_map, read_map, write_map};
pub use trace::for_each_cell;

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

    pub fn count(&self, c: Cell) -> usize {
        self.cells.iter().filter(|&&x| x == c).count()
    }
}
