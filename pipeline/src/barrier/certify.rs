//! Certification of one window's barrier against the cells of its window.

use super::Barrier;

/// What a cell of a window is, for the fit and the certificate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CellLabel {
    /// Inflated-occupied: `h < 0` required over the whole cell.
    Occupied,
    /// Known free outside the inflation.
    Free,
    /// Unknown (not inflated-occupied): exempt.
    Unknown,
    /// Where a free cell beyond the tolerance band just outside the window touches it (the
    /// window is closed): `h > 0` required over that edge, so that free space stays free
    /// across the windows' shared edges.
    Edge,
}

/// The outcome of checking a barrier over its window's cells.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Certificate {
    /// The largest upper bound of `h` over an occupied cell (must be < 0).
    pub worst_occupied: f64,
    /// The occupied cells (indices into the checked cells) not proved negative.
    pub missed: Vec<usize>,
    /// Free cells whose centre has `h <= 0`.
    pub false_unsafe: usize,
    pub free_cells: usize,
    /// Free cells of the border strip whose centre has `h <= 0`.
    pub strip_violations: usize,
    /// Start or goal points in the window with `h <= 0`.
    pub point_violations: usize,
    /// `h` at the centre of every free cell, and whether the cell is in the border strip.
    pub free_h: Vec<(f64, bool)>,
    /// `h` at the start and goal points in the window.
    pub point_h: Vec<f64>,
    /// Core cells (free, beyond the tolerance band from the inflated set, or their edges on
    /// the window's boundary) where `h > 0` is not proved over the whole cell.
    pub core_violations: usize,
    /// A lower bound of `h` over each core cell.
    pub core_lo: Vec<f64>,
}

impl Certificate {
    pub fn occupied_ok(&self) -> bool {
        self.worst_occupied < 0.0
    }

    /// What the certificate would say with the offset lowered by `shift`, from the values it
    /// holds, without evaluating the barrier again (a forecast: the lowered barrier itself must
    /// still be certified).
    pub fn lowered_by(&self, shift: f64) -> Certificate {
        let free_h: Vec<(f64, bool)> = self.free_h.iter().map(|&(h, s)| (h - shift, s)).collect();
        let point_h: Vec<f64> = self.point_h.iter().map(|h| h - shift).collect();
        Certificate {
            worst_occupied: self.worst_occupied - shift,
            missed: Vec::new(),
            false_unsafe: free_h.iter().filter(|f| f.0 <= 0.0).count(),
            free_cells: self.free_cells,
            strip_violations: free_h.iter().filter(|f| f.0 <= 0.0 && f.1).count(),
            point_violations: point_h.iter().filter(|&&h| h <= 0.0).count(),
            free_h,
            point_h,
            core_violations: self.core_lo.iter().filter(|&&h| h - shift <= 0.0).count(),
            core_lo: self.core_lo.iter().map(|h| h - shift).collect(),
        }
    }
}

/// One cell to check: its square, its label, whether it is in the border strip, whether it
/// is core (free beyond the tolerance band: `h > 0` required over all of it).
#[derive(Debug, Clone, Copy)]
pub struct CellBox {
    pub lo: [f64; 2],
    pub hi: [f64; 2],
    pub label: CellLabel,
    pub strip: bool,
    pub core: bool,
}

/// Checks `b` over `cells` and the `points` that must be strictly safe.
pub fn certify_window(b: &Barrier, cells: &[CellBox], points: &[[f64; 2]]) -> Certificate {
    let mut c = Certificate {
        worst_occupied: f64::NEG_INFINITY,
        ..Default::default()
    };
    let Some(first) = cells.first() else { return c };
    // Every cell of a window has the same size: one bounder serves them all.
    let cb = b.cell_bounds([first.hi[0] - first.lo[0], first.hi[1] - first.lo[1]]);
    for (k, cell) in cells.iter().enumerate() {
        let mid = [
            (cell.lo[0] + cell.hi[0]) / 2.0,
            (cell.lo[1] + cell.hi[1]) / 2.0,
        ];
        match cell.label {
            CellLabel::Occupied => {
                let upper = b.upper_over_cell(&cb, cell.lo, cell.hi);
                c.worst_occupied = c.worst_occupied.max(upper);
                if upper >= 0.0 {
                    c.missed.push(k);
                }
            }
            CellLabel::Free => {
                c.free_cells += 1;
                let h = b.h_with(&cb, mid);
                if h <= 0.0 {
                    c.false_unsafe += 1;
                    c.strip_violations += usize::from(cell.strip);
                }
                c.free_h.push((h, cell.strip));
                if cell.core {
                    let lower = b.lower_over_cell(&cb, cell.lo, cell.hi);
                    c.core_violations += usize::from(lower <= 0.0);
                    c.core_lo.push(lower);
                }
            }
            CellLabel::Edge => {
                let lower = b.bound(cell.lo, cell.hi).0;
                c.core_violations += usize::from(lower <= 0.0);
                c.core_lo.push(lower);
            }
            CellLabel::Unknown => {}
        }
    }
    c.point_h = points
        .iter()
        .filter(|&&p| b.window.contains(p))
        .map(|&p| b.h(p))
        .collect();
    c.point_violations = c.point_h.iter().filter(|&&h| h <= 0.0).count();
    c
}
