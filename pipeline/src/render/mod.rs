//! Figures: the grid, its inflation, barrier curves, tree, path, start and goal as a PNG (like
//! the paper's Fig. 4/6/7), and the same for Foxglove as `plan.mcap` ([`foxglove`]).

mod annotate;
pub mod chart;
pub mod foxglove;
mod raster;
pub use self::annotate::{Title, annotated, side_by_side};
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
    let mut c = Canvas {
        img: RgbImage::new(w.max(1), h.max(1)),
        origin: grid.origin,
        res: grid.resolution_m,
        s: f64::from(s),
        w: i64::from(w),
        h: i64::from(h),
    };
    c.cells(grid, o.inflated, s);
    if let Some(set) = o.barriers {
        for b in &set.barriers {
            c.window(b.window.min, b.window.max);
        }
        // The barriers' zero level, as Foxglove draws it (`barrier::zero_level_segments`).
        let step = grid.resolution_m / f64::from(s);
        for b in &set.barriers {
            for [a, e] in crate::barrier::zero_level_segments(b, step) {
                c.line(a, e, Rgb(palette::ZERO_LEVEL), 0);
            }
        }
    }
    for &(a, b) in o.tree {
        c.line(a, b, Rgb(palette::TREE), 0);
    }
    for p in o.path.windows(2) {
        c.line(p[0], p[1], Rgb(palette::PATH), 1);
    }
    for p in o.trail {
        c.dot(*p, 1, Rgb(palette::TRAIL));
    }
    if let Some(p) = o.start {
        c.dot(p, 3 * i64::from(s), Rgb(palette::START));
    }
    if let Some(p) = o.goal {
        c.dot(p, 3 * i64::from(s), Rgb(palette::GOAL));
    }
    c.img
}

/// A figure being drawn: the image, and where the map's metres fall on it (north up).
struct Canvas {
    img: RgbImage,
    origin: [f64; 2],
    /// The map's cell (m), and pixels per cell.
    res: f64,
    s: f64,
    w: i64,
    h: i64,
}

impl Canvas {
    /// Where `p` falls, in pixels from the top left (fractional).
    fn at(&self, p: [f64; 2]) -> (f64, f64) {
        (
            (p[0] - self.origin[0]) / self.res * self.s,
            self.h as f64 - 1.0 - (p[1] - self.origin[1]) / self.res * self.s,
        )
    }

    fn put(&mut self, x: i64, y: i64, c: Rgb) {
        if x >= 0 && y >= 0 && x < self.w && y < self.h {
            self.img.put_pixel(x as u32, y as u32, c);
        }
    }

    /// Each cell as `s` x `s` pixels in its colour (a free cell within the inflation, or
    /// near unknown space, in theirs).
    fn cells(&mut self, grid: &OccupancyGrid, inflated: Option<&Inflated>, s: u32) {
        for row in 0..grid.height {
            for col in 0..grid.width {
                let i = row * grid.width + col;
                let mut c = match grid.cells[i] {
                    Cell::Occupied => Rgb(palette::OCCUPIED),
                    Cell::Free => Rgb(palette::FREE),
                    Cell::Unknown => Rgb(palette::UNKNOWN),
                };
                if let Some(inf) = inflated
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
                        self.img.put_pixel(col as u32 * s + dx, y0 + dy, c);
                    }
                }
            }
        }
    }

    /// A barrier's window as a rectangle's outline, clamped to the image.
    fn window(&mut self, min: [f64; 2], max: [f64; 2]) {
        let px = |p: [f64; 2]| {
            (
                ((p[0] - self.origin[0]) / self.res * self.s).round() as i64,
                self.h - 1 - ((p[1] - self.origin[1]) / self.res * self.s).round() as i64,
            )
        };
        let ((x0, y1), (x1, y0)) = (px(min), px(max));
        let cx = |x: i64| x.clamp(0, self.w - 1);
        let cy = |y: i64| y.clamp(0, self.h - 1);
        let (x0, x1, y0, y1) = (cx(x0), cx(x1), cy(y0), cy(y1));
        for x in x0..=x1 {
            for y in [y0, y1] {
                self.put(x, y, Rgb(palette::WINDOW));
            }
        }
        for y in y0..=y1 {
            for x in [x0, x1] {
                self.put(x, y, Rgb(palette::WINDOW));
            }
        }
    }

    /// A filled disc of radius `r` pixels at `p`.
    fn dot(&mut self, p: [f64; 2], r: i64, c: Rgb) {
        let px = ((p[0] - self.origin[0]) / self.res * self.s) as i64;
        let py = self.h - 1 - ((p[1] - self.origin[1]) / self.res * self.s) as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                if dx * dx + dy * dy <= r * r {
                    self.put(px + dx, py + dy, c);
                }
            }
        }
    }

    /// A segment from `a` to `b`, `thick` pixels each side.
    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: Rgb, thick: i64) {
        let (pa, pb) = (self.at(a), self.at(b));
        let n = ((pb.0 - pa.0).abs().max((pb.1 - pa.1).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            let (x, y) = (
                (pa.0 + t * (pb.0 - pa.0)) as i64,
                (pa.1 + t * (pb.1 - pa.1)) as i64,
            );
            for dy in -thick..=thick {
                for dx in -thick..=thick {
                    self.put(x + dx, y + dy, c);
                }
            }
        }
    }
}
