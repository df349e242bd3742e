//! Figures: the grid, its inflation, barrier curves, tree, path, start and goal as a PNG (like
//! the paper's Fig. 4/6/7), and the same for Foxglove as `plan.mcap` ([`foxglove`]).

mod annotate;
pub mod chart;
pub mod foxglove;
mod raster;
pub use self::annotate::{Title, annotated};
pub use self::foxglove::{GRID_COLOURS, Scene, SceneInfo, write_plan_mcap};
pub use self::raster::{PngError, Rgb, RgbImage};

/// The figure's colours, in one place for the drawing and its legend.
pub mod palette {
    pub const FREE: [u8; 3] = [250, 250, 250];
    pub const OCCUPIED: [u8; 3] = [20, 20, 20];
    pub const UNKNOWN: [u8; 3] = [170, 180, 200];
    pub const INFLATED: [u8; 3] = [240, 170, 160];
    pub const NEAR_UNKNOWN: [u8; 3] = [225, 215, 235];
    pub const WINDOW: [u8; 3] = [150, 150, 150];
    pub const ZERO_LEVEL: [u8; 3] = [30, 60, 220];
    pub const TREE: [u8; 3] = [120, 190, 120];
    pub const PATH: [u8; 3] = [220, 30, 30];
    pub const TRAIL: [u8; 3] = [90, 140, 90];
    pub const START: [u8; 3] = [30, 160, 30];
    pub const GOAL: [u8; 3] = [200, 30, 30];

    /// How a legend row shows its colour.
    #[derive(Debug, Clone, Copy)]
    pub enum Mark {
        Area,
        Line,
        Dot,
    }

    /// Every colour `figure` draws, with its name.
    pub const LEGEND: &[([u8; 3], &str, Mark)] = &[
        (FREE, "free", Mark::Area),
        (OCCUPIED, "occupied", Mark::Area),
        (UNKNOWN, "unknown", Mark::Area),
        (INFLATED, "inflated (obstacle)", Mark::Area),
        (NEAR_UNKNOWN, "inflated (unknown)", Mark::Area),
        (WINDOW, "barrier window", Mark::Line),
        (ZERO_LEVEL, "barrier h = 0", Mark::Line),
        (TREE, "search tree", Mark::Line),
        (PATH, "path", Mark::Line),
        (TRAIL, "recorded trajectory", Mark::Dot),
        (START, "start", Mark::Dot),
        (GOAL, "goal", Mark::Dot),
    ];
}

use crate::barrier::BarrierSet;
use crate::grid::{Cell, Inflated, OccupancyGrid};

/// What to draw over the grid.
#[derive(Debug, Clone, Default)]
pub struct Overlay<'a> {
    pub inflated: Option<&'a Inflated>,
    /// Zero-level curves (blue) and windows (thin grey) of the barriers.
    pub barriers: Option<&'a BarrierSet>,
    pub start: Option<[f64; 2]>,
    pub goal: Option<[f64; 2]>,
    /// Poses to mark small (the recorded trajectory).
    pub trail: &'a [[f64; 2]],
    /// The search tree's edges (thin green) and the path (thick red).
    pub tree: &'a [([f64; 2], [f64; 2])],
    pub path: &'a [[f64; 2]],
}

/// Renders `scale` pixels per cell, north up.
pub fn figure(grid: &OccupancyGrid, o: &Overlay<'_>, scale: u32) -> RgbImage {
    let s = scale.max(1);
    let (w, h) = (grid.width as u32 * s, grid.height as u32 * s);
    let mut img = RgbImage::new(w.max(1), h.max(1));
    for row in 0..grid.height {
        for col in 0..grid.width {
            let i = row * grid.width + col;
            let mut c = match grid.cells[i] {
                Cell::Occupied => Rgb(palette::OCCUPIED),
                Cell::Free => Rgb(palette::FREE),
                Cell::Unknown => Rgb(palette::UNKNOWN),
            };
            if let Some(inf) = o.inflated
                && grid.cells[i] == Cell::Free
            {
                if inf.occupied[i] {
                    c = Rgb(palette::INFLATED);
                } else if !inf.traversable[i] {
                    c = Rgb(palette::NEAR_UNKNOWN);
                }
            }
            let y0 = (grid.height - 1 - row) as u32 * s;
            for dy in 0..s {
                for dx in 0..s {
                    img.put_pixel(col as u32 * s + dx, y0 + dy, c);
                }
            }
        }
    }
    if let Some(set) = o.barriers {
        let to_px = |p: [f64; 2]| {
            (
                ((p[0] - grid.origin[0]) / grid.resolution_m * f64::from(s)).round() as i64,
                h as i64
                    - 1
                    - ((p[1] - grid.origin[1]) / grid.resolution_m * f64::from(s)).round() as i64,
            )
        };
        for b in &set.barriers {
            let (x0, y1) = to_px(b.window.min);
            let (x1, y0) = to_px(b.window.max);
            let (x0, x1) = (
                x0.clamp(0, w as i64 - 1) as u32,
                x1.clamp(0, w as i64 - 1) as u32,
            );
            let (y0, y1) = (
                y0.clamp(0, h as i64 - 1) as u32,
                y1.clamp(0, h as i64 - 1) as u32,
            );
            for x in x0..=x1 {
                for y in [y0, y1] {
                    img.put_pixel(x, y, Rgb(palette::WINDOW));
                }
            }
            for y in y0..=y1 {
                for x in [x0, x1] {
                    img.put_pixel(x, y, Rgb(palette::WINDOW));
                }
            }
        }
    }
    let dot = |img: &mut RgbImage, p: [f64; 2], r: i64, c: Rgb| {
        let px = ((p[0] - grid.origin[0]) / grid.resolution_m * f64::from(s)) as i64;
        let py = h as i64 - 1 - ((p[1] - grid.origin[1]) / grid.resolution_m * f64::from(s)) as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (px + dx, py + dy);
                if dx * dx + dy * dy <= r * r && x >= 0 && y >= 0 && x < w as i64 && y < h as i64 {
                    img.put_pixel(x as u32, y as u32, c);
                }
            }
        }
    };
    let to_px = |p: [f64; 2]| {
        (
            (p[0] - grid.origin[0]) / grid.resolution_m * f64::from(s),
            h as f64 - 1.0 - (p[1] - grid.origin[1]) / grid.resolution_m * f64::from(s),
        )
    };
    let line = |img: &mut RgbImage, a: [f64; 2], b: [f64; 2], c: Rgb, thick: i64| {
        let (pa, pb) = (to_px(a), to_px(b));
        let n = ((pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (
                (pa.0 + t * (pb.0 - pa.0)) as i64,
                (pa.1 + t * (pb.1 - pa.1)) as i64,
            );
            for dy in -thick..=thick {
                for dx in -thick..=thick {
                    let (xx, yy) = (x + dx, y + dy);
                    if xx >= 0 && yy >= 0 && xx < w as i64 && yy < h as i64 {
                        img.put_pixel(xx as u32, yy as u32, c);
                    }
                }
            }
        }
    };
    // The barriers' zero level, as Foxglove draws it (`barrier::zero_level_segments`).
    if let Some(set) = o.barriers {
        let step = grid.resolution_m / f64::from(s);
        for b in &set.barriers {
            for [a, c] in crate::barrier::zero_level_segments(b, step) {
                line(&mut img, a, c, Rgb(palette::ZERO_LEVEL), 0);
            }
        }
    }
    for &(a, b) in o.tree {
        line(&mut img, a, b, Rgb(palette::TREE), 0);
    }
    for p in o.path.windows(2) {
        line(&mut img, p[0], p[1], Rgb(palette::PATH), 1);
    }
    for p in o.trail {
        dot(&mut img, *p, 1, Rgb(palette::TRAIL));
    }
    if let Some(p) = o.start {
        dot(&mut img, p, 3 * i64::from(s), Rgb(palette::START));
    }
    if let Some(p) = o.goal {
        dot(&mut img, p, 3 * i64::from(s), Rgb(palette::GOAL));
    }
    img
}
