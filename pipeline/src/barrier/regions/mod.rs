//! Windows, the split-until-certified loop and the whole-map check.
//!
//! `build_barriers` labels the cells, finds the obstacle pieces and runs a tree of windows
//! over each (`run_tree`): a window is fitted (`window_fit`) and kept, split (`split`) or
//! covered, until every occupied cell lies under a certified barrier; `check_map` checks the
//! whole set against the grid.

use super::certify::{CellBox, CellLabel, Certificate, certify_window};
use super::fit::{FitError, FitOptions, Row, Solver, Start, fit_logistic, reweight};
use super::{Barrier, BarrierSet, Window, poly};
use crate::grid::{Cell, Inflated, OccupancyGrid};
use std::sync::Arc;

mod config;
mod split;
mod window_fit;

pub use config::{BarrierConfig, BarrierError, BarrierStats};
pub(crate) use split::{Rect, components};

pub(crate) struct Ctx<'a> {
    pub(crate) grid: &'a OccupancyGrid,
    pub(crate) labels: Vec<CellLabel>,
    /// Within `strip_exempt_m` of an inflated-occupied cell.
    pub(crate) near_occupied: Vec<bool>,
    pub(crate) points: &'a [[f64; 2]],
    pub(crate) cfg: &'a BarrierConfig,
    pub(crate) margin: usize,
    pub(crate) strip: usize,
    pub(crate) min_cells: usize,
    pub(crate) max_cells: usize,
}

/// One kept window.
pub(crate) struct Leaf {
    pub(crate) barrier: Barrier,
    pub(crate) lowered: bool,
}

/// The fitting work done on windows.
#[derive(Debug, Clone, Copy, Default)]
pub(crate) struct Work {
    pub(crate) fits: usize,
    pub(crate) iterations: usize,
    pub(crate) splits: usize,
}

impl std::ops::Add for Work {
    type Output = Work;
    fn add(self, o: Work) -> Work {
        Work {
            fits: self.fits + o.fits,
            iterations: self.iterations + o.iterations,
            splits: self.splits + o.splits,
        }
    }
}

pub(crate) enum Outcome {
    Leaf(Box<Leaf>, Work),
    /// Constant windows over the inflated cells, where no polynomial would do.
    Cover(Vec<Leaf>, Work),
    /// The halves, with the first fit of the window they came from (to warm-start theirs).
    Split(Vec<Rect>, Option<Arc<Barrier>>, Work),
}

/// Builds and certifies the barriers of a map. `points` (start and goal, where traversable)
/// come out strictly safe: a window whose polynomial cannot keep them (or its free space
/// beyond the tolerance band) safe is split, and at the smallest size covered by constant
/// windows over its inflated cells, which hold no free point.
pub fn build_barriers(
    grid: &OccupancyGrid,
    inflated: &Inflated,
    points: &[[f64; 2]],
    cfg: &BarrierConfig,
) -> Result<(BarrierSet, BarrierStats), BarrierError> {
    check_config(cfg)?;
    let t_start = std::time::Instant::now();
    let labels = labels_of(grid, inflated);
    let workers = pool(cfg.threads.clamp(1, MAX_THREADS))?;
    // The strip exemptions and the obstacle pieces do not depend on each other.
    let (near_occupied, pieces) = workers.install(|| {
        rayon::join(
            || near_occupied(&labels, grid, cfg),
            || components(&labels, grid.width, grid.height),
        )
    });
    let ctx = Ctx::new(grid, labels, near_occupied, points, cfg);
    let roots = ctx.roots(pieces);
    let mut stats = BarrierStats {
        regions: roots.len(),
        ..Default::default()
    };
    // Depth-first over the split tree, in a fixed order: the output does not depend on threads.
    let t0 = std::time::Instant::now();
    let t_prep = t0 - t_start;
    let leaves = run_tree(&ctx, roots, &workers, &mut stats)?;
    let t_tree = t0.elapsed();
    let mut barriers = Vec::with_capacity(leaves.len());
    for leaf in leaves {
        stats.lowered_offsets += usize::from(leaf.lowered);
        barriers.push(leaf.barrier);
    }
    stats.barriers = barriers.len();
    let set = index(barriers, grid);
    let t1 = std::time::Instant::now();
    check_map(&ctx, ctx.whole(), &set, &workers, &mut stats);
    tracing::debug!(
        "labels and roots {t_prep:?}, windows {t_tree:?}, whole-map check {:?}",
        t1.elapsed()
    );
    for w in &stats.warnings {
        tracing::info!("{w}");
    }
    Ok((set, stats))
}

/// The barriers of `grid` with their index.
pub(crate) fn index(barriers: Vec<Barrier>, grid: &OccupancyGrid) -> BarrierSet {
    let (lo, _) = grid.cell_box(0, 0);
    let (_, hi) = grid.cell_box(grid.width.saturating_sub(1), grid.height.saturating_sub(1));
    BarrierSet::new(barriers, lo, hi)
}

/// The settings the windows need, checked.
pub(crate) fn check_config(cfg: &BarrierConfig) -> Result<(), BarrierError> {
    if !(1..=poly::MAX_DEGREE as u32).contains(&cfg.degree) {
        return Err(BarrierError::Config {
            key: "barrier.degree",
            why: format!("must be 1..={}, got {}", poly::MAX_DEGREE, cfg.degree),
        });
    }
    if !(cfg.margin_m >= 0.0
        && cfg.strip_m >= 0.0
        && cfg.min_window_m > 0.0
        && cfg.max_window_m >= cfg.min_window_m
        && cfg.lambda > 0.0)
    {
        return Err(BarrierError::Config {
            key: "barrier",
            why: "margin_m, strip_m >= 0, 0 < min_window_m <= max_window_m, lambda > 0".into(),
        });
    }
    Ok(())
}

/// Each cell as the windows see it: inflated-occupied, known free, or unknown.
pub(crate) fn labels_of(grid: &OccupancyGrid, inflated: &Inflated) -> Vec<CellLabel> {
    grid.cells
        .iter()
        .zip(&inflated.occupied)
        .map(|(&c, &occ)| match (occ, c) {
            (true, _) => CellLabel::Occupied,
            (false, Cell::Free) => CellLabel::Free,
            _ => CellLabel::Unknown,
        })
        .collect()
}

/// The cells within `strip_exempt_m` of an inflated-occupied cell.
pub(crate) fn near_occupied(
    labels: &[CellLabel],
    grid: &OccupancyGrid,
    cfg: &BarrierConfig,
) -> Vec<bool> {
    let occ: Vec<bool> = labels.iter().map(|&l| l == CellLabel::Occupied).collect();
    crate::grid::within_m(
        &occ,
        grid.width,
        grid.height,
        grid.resolution_m,
        cfg.strip_exempt_m,
    )
}

impl<'a> Ctx<'a> {
    pub(crate) fn new(
        grid: &'a OccupancyGrid,
        labels: Vec<CellLabel>,
        near_occupied: Vec<bool>,
        points: &'a [[f64; 2]],
        cfg: &'a BarrierConfig,
    ) -> Self {
        let cells = |m: f64| (m / grid.resolution_m).ceil() as usize;
        Ctx {
            near_occupied,
            grid,
            points,
            cfg,
            margin: cells(cfg.margin_m),
            strip: cells(cfg.strip_m),
            min_cells: cells(cfg.min_window_m).max(2),
            max_cells: cells(cfg.max_window_m).max(2),
            labels,
        }
    }

    /// The whole grid as a rectangle.
    pub(crate) fn whole(&self) -> Rect {
        Rect {
            c0: 0,
            r0: 0,
            c1: self.grid.width,
            r1: self.grid.height,
        }
    }

    /// The first windows: each obstacle piece's box grown by the margin, clipped to the map.
    pub(crate) fn roots(&self, pieces: Vec<Rect>) -> Vec<Rect> {
        pieces
            .into_iter()
            .map(|b| Rect {
                c0: b.c0.saturating_sub(self.margin),
                r0: b.r0.saturating_sub(self.margin),
                c1: (b.c1 + self.margin).min(self.grid.width),
                r1: (b.r1 + self.margin).min(self.grid.height),
            })
            .collect()
    }
}

/// More fitting threads than this are not started, whatever the config says.
pub(crate) const MAX_THREADS: usize = 64;

/// A rayon pool of `threads` workers, made once per size and kept (spawning threads for every
/// map would cost more than fitting a small one).
pub(crate) fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, BarrierError> {
    static POOLS: std::sync::Mutex<Vec<(usize, Arc<rayon::ThreadPool>)>> =
        std::sync::Mutex::new(Vec::new());
    let mut pools = POOLS
        .lock()
        .map_err(|_| BarrierError::Threads("the pool list is poisoned".into()))?;
    if let Some((_, p)) = pools.iter().find(|(n, _)| *n == threads) {
        return Ok(p.clone());
    }
    let p = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("barrier-{i}"))
            .build()
            .map_err(|e| BarrierError::Threads(e.to_string()))?,
    );
    pools.push((threads, p.clone()));
    Ok(p)
}

/// Processes the split tree on the pool's workers: the two halves of a split are processed in
/// parallel (`rayon::join`), and the leaves come back in the tree's depth-first order, so the
/// output does not depend on the number of threads or on timing.
pub(crate) fn run_tree(
    ctx: &Ctx<'_>,
    roots: Vec<Rect>,
    workers: &rayon::ThreadPool,
    stats: &mut BarrierStats,
) -> Result<Vec<Leaf>, BarrierError> {
    use rayon::prelude::*;
    /// The leaves under `rect`, in depth-first order, and the work done on the way.
    pub(crate) fn solve(
        ctx: &Ctx<'_>,
        rect: Rect,
        parent: Option<Arc<Barrier>>,
    ) -> Result<(Vec<Leaf>, Work), BarrierError> {
        match ctx.process(rect, parent)? {
            Outcome::Leaf(l, work) => Ok((vec![*l], work)),
            Outcome::Cover(l, work) => Ok((l, work)),
            Outcome::Split(halves, fit, work) => {
                let parts = match halves.as_slice() {
                    [a, b] => {
                        let (pa, pb) = rayon::join(
                            || solve(ctx, *a, fit.clone()),
                            || solve(ctx, *b, fit.clone()),
                        );
                        vec![pa?, pb?]
                    }
                    _ => halves
                        .iter()
                        .map(|h| solve(ctx, *h, fit.clone()))
                        .collect::<Result<_, _>>()?,
                };
                let work = parts.iter().fold(work, |a, p| a + p.1);
                Ok((parts.into_iter().flat_map(|p| p.0).collect(), work))
            }
        }
    }
    // Even one thread runs in its own pool: `rayon::join` outside a pool would use rayon's
    // global one.
    let trees: Vec<(Vec<Leaf>, Work)> = workers.install(|| {
        roots
            .into_par_iter()
            .map(|r| solve(ctx, r, None))
            .collect::<Result<_, _>>()
    })?;
    let mut leaves = Vec::new();
    for (l, work) in trees {
        stats.splits += work.splits;
        stats.fits += work.fits;
        stats.solver_iterations += work.iterations;
        leaves.extend(l);
    }
    Ok(leaves)
}

/// The whole-map check over `region` (the whole map, or where a refit changed it),
/// independent of how the windows were made: an occupied cell is safe only if some barrier's
/// window holds all of it and that barrier is proved negative over it. Rows are checked on the
/// pool's workers.
pub(crate) fn check_map(
    ctx: &Ctx<'_>,
    region: Rect,
    set: &BarrierSet,
    workers: &rayon::ThreadPool,
    stats: &mut BarrierStats,
) {
    let (grid, labels, near_band) = (ctx.grid, &ctx.labels, &ctx.near_occupied);
    let res = [grid.resolution_m, grid.resolution_m];
    let bounders: Vec<_> = set.barriers.iter().map(|b| b.cell_bounds(res)).collect();
    // (false safe, free cells in windows, false unsafe, core cells given up) in row `r`.
    let row = |r: usize| {
        let mut n = (0, 0, 0, 0);
        for c in region.c0..region.c1 {
            let (lo, hi) = grid.cell_box(c, r);
            let mid = grid.cell_center(c, r);
            match labels[r * grid.width + c] {
                CellLabel::Occupied => {
                    let covered = set.active_ids(mid).any(|k| {
                        let b = &set.barriers[k];
                        b.window.contains(lo)
                            && b.window.contains(hi)
                            && b.upper_over_cell(&bounders[k], lo, hi) < 0.0
                    });
                    n.0 += usize::from(!covered);
                }
                CellLabel::Free => {
                    let mut any = false;
                    let mut unsafe_ = false;
                    for k in set.active_ids(mid) {
                        any = true;
                        unsafe_ |= set.barriers[k].h_with(&bounders[k], mid) < 0.0;
                    }
                    n.1 += usize::from(any);
                    n.2 += usize::from(unsafe_);
                    if any && !near_band[r * grid.width + c] {
                        n.3 += usize::from(!set.cell_safe(&bounders, lo, hi));
                    }
                }
                CellLabel::Unknown | CellLabel::Edge => {}
            }
        }
        n
    };
    let (a, b, c, d) = workers.install(|| {
        use rayon::prelude::*;
        (region.r0..region.r1).into_par_iter().map(row).reduce(
            || (0, 0, 0, 0),
            |x, y| (x.0 + y.0, x.1 + y.1, x.2 + y.2, x.3 + y.3),
        )
    });
    stats.false_safe_cells += a;
    stats.free_cells_in_windows += b;
    stats.false_unsafe_cells += c;
    stats.core_cells_given_up += d;
}
