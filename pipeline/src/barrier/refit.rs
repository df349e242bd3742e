//! Refitting where the map changed: a live map changes a few cells per frame, and a window
//! whose cells (and the ring and tolerance band its certificate reads) did not change keeps
//! its certificate. A window that reads a changed cell is certified again on the new cells,
//! by the test a fresh fit of it must pass, and dropped only if it fails; the inflated cells
//! no kept window holds are split into pieces and fitted as [`build_barriers`] fits a map
//! (the same windows, splits, covers and certificate), and the whole-map check runs over the
//! region that changed. Outside that region every occupied cell lies in a kept window, which
//! was proved negative over it on the same cells, so the certificate is that of a full fit:
//! no false-safe cell anywhere, window edges included.
//!
//! [`build_barriers`]: super::build_barriers

use super::certify::CellLabel;
use super::regions::{
    BarrierConfig, BarrierError, BarrierStats, Ctx, Leaf, MAX_THREADS, Rect, check_config,
    check_map, components, index, labels_of, near_occupied, pool, run_tree,
};
use super::{Barrier, BarrierSet, Window};
use crate::grid::{Inflated, OccupancyGrid};

/// Barriers with what they were certified on, so that the next version of the map is refitted
/// only where it differs.
#[derive(Debug, Clone)]
pub struct Certified {
    pub set: BarrierSet,
    labels: Vec<CellLabel>,
    points: Vec<[f64; 2]>,
    /// Origin, resolution, width and height of the grid.
    geometry: ([f64; 2], f64, usize, usize),
}

/// What a refit did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RefitStats {
    /// Cells whose label (inflated-occupied, free, unknown) changed, start and goal included.
    pub changed_cells: usize,
    /// Windows kept as they were.
    pub kept: usize,
    /// Windows that read a changed cell, certified again on the new cells and kept (counted in
    /// `kept` too).
    pub rechecked: usize,
    /// Windows that read a changed cell and failed that test: dropped.
    pub dropped: usize,
    /// Windows fitted anew.
    pub fitted: usize,
    /// Cells of the region checked again.
    pub region_cells: usize,
    /// Whether the whole map was fitted (the first map, or a grid of another shape).
    pub full: bool,
    /// The fit's figures; its cell counts cover the region checked again.
    pub barriers: BarrierStats,
}

fn geometry(grid: &OccupancyGrid) -> ([f64; 2], f64, usize, usize) {
    (grid.origin, grid.resolution_m, grid.width, grid.height)
}

/// The barriers of a whole map, kept for refits.
pub fn certify_map(
    grid: &OccupancyGrid,
    inflated: &Inflated,
    points: &[[f64; 2]],
    cfg: &BarrierConfig,
) -> Result<(Certified, BarrierStats), BarrierError> {
    let (set, stats) = super::build_barriers(grid, inflated, points, cfg)?;
    Ok((
        Certified {
            set,
            labels: labels_of(grid, inflated),
            points: points.to_vec(),
            geometry: geometry(grid),
        },
        stats,
    ))
}

/// The changed cells, counted over rectangles in O(1) (a summed-area table over the box that
/// holds them).
struct Changes {
    /// The box holding every changed cell.
    at: Rect,
    sums: Vec<u32>,
    /// Distinct changed cells.
    count: usize,
}

impl Changes {
    /// `None` when no cell changed.
    fn new(cells: &[(usize, usize)]) -> Option<Self> {
        let at = cells.iter().fold(None, |b: Option<Rect>, &(c, r)| {
            let cell = Rect {
                c0: c,
                r0: r,
                c1: c + 1,
                r1: r + 1,
            };
            Some(b.map_or(cell, |b| union(b, cell)))
        })?;
        let (w, h) = (at.c1 - at.c0, at.r1 - at.r0);
        let mut mask = vec![false; w * h];
        for &(c, r) in cells {
            mask[(r - at.r0) * w + (c - at.c0)] = true;
        }
        let mut sums = vec![0u32; (w + 1) * (h + 1)];
        for r in 0..h {
            let mut run = 0u32;
            for c in 0..w {
                run += u32::from(mask[r * w + c]);
                sums[(r + 1) * (w + 1) + c + 1] = sums[r * (w + 1) + c + 1] + run;
            }
        }
        let count = sums[h * (w + 1) + w] as usize;
        Some(Changes { at, sums, count })
    }

    /// Whether a changed cell lies in `r`.
    fn any(&self, r: Rect) -> bool {
        let (c0, r0) = (r.c0.max(self.at.c0), r.r0.max(self.at.r0));
        let (c1, r1) = (r.c1.min(self.at.c1), r.r1.min(self.at.r1));
        if c0 >= c1 || r0 >= r1 {
            return false;
        }
        let w = self.at.c1 - self.at.c0 + 1;
        let s = |c: usize, row: usize| self.sums[(row - self.at.r0) * w + (c - self.at.c0)];
        s(c1, r1) + s(c0, r0) > s(c0, r1) + s(c1, r0)
    }
}

/// The cells of a window (windows are unions of whole cells).
fn rect_of(window: &Window, grid: &OccupancyGrid) -> Rect {
    let res = grid.resolution_m;
    let at = |v: f64, o: f64, n: usize| (((v - o) / res).round().max(0.0) as usize).min(n);
    Rect {
        c0: at(window.min[0], grid.origin[0], grid.width),
        r0: at(window.min[1], grid.origin[1], grid.height),
        c1: at(window.max[0], grid.origin[0], grid.width),
        r1: at(window.max[1], grid.origin[1], grid.height),
    }
}

fn grow(r: Rect, by: usize, w: usize, h: usize) -> Rect {
    Rect {
        c0: r.c0.saturating_sub(by),
        r0: r.r0.saturating_sub(by),
        c1: (r.c1 + by).min(w),
        r1: (r.r1 + by).min(h),
    }
}

fn union(a: Rect, b: Rect) -> Rect {
    Rect {
        c0: a.c0.min(b.c0),
        r0: a.r0.min(b.r0),
        c1: a.c1.max(b.c1),
        r1: a.r1.max(b.r1),
    }
}

fn overlaps(a: Rect, b: Rect) -> bool {
    a.c0 < b.c1 && b.c0 < a.c1 && a.r0 < b.r1 && b.r0 < a.r1
}

/// Refits `prev` for a new version of its map (`grid` and `inflated`, same shape): only the
/// windows that read a changed cell are fitted again. A grid of another shape is fitted whole.
pub fn refit(
    prev: &Certified,
    grid: &OccupancyGrid,
    inflated: &Inflated,
    points: &[[f64; 2]],
    cfg: &BarrierConfig,
) -> Result<(Certified, RefitStats), BarrierError> {
    check_config(cfg)?;
    if prev.geometry != geometry(grid) {
        return full_refit(grid, inflated, points, cfg);
    }
    let (w, h, res) = (grid.width, grid.height, grid.resolution_m);
    let labels = labels_of(grid, inflated);
    let Some(changes) = Changes::new(&changed(prev, &labels, grid, points)) else {
        let kept = prev.set.barriers.len();
        return Ok((
            prev.clone(),
            RefitStats {
                kept,
                ..Default::default()
            },
        ));
    };
    let (changed_box, changed_cells) = (changes.at, changes.count);
    // A window's certificate reads its cells, the ring just outside, and the tolerance band
    // (`strip_exempt_m`) around both: a window that reads no changed cell keeps it as it is.
    let band = (cfg.strip_exempt_m / res).ceil() as usize + 1;
    let (mut kept, touched, reach) = partition(prev, grid, &changes, band);
    let ctx_cells = |m: f64| (m / res).ceil() as usize;
    // New windows reach `margin` beyond what is refitted; their strips, rings and bands lie
    // within this (and so do the rings of the windows that read a change).
    let context = |r: Rect| grow(r, ctx_cells(cfg.margin_m) + 1 + band + 1, w, h);
    let near = near_over(&labels, grid, context(reach), band, cfg);
    let workers = pool(cfg.threads.clamp(1, MAX_THREADS))?;
    let ctx = Ctx::new(grid, labels, near, points, cfg);
    // A window that reads a changed cell is certified again on the cells as they are now, as
    // a fresh fit of it would be judged. Most pass: a box put down beside a window changes its
    // ring and band, and one put down inside it only adds occupied cells where it is positive,
    // which a new window covers (a cell is safe only where every active barrier is). Those
    // that fail are dropped and their inflated cells fitted again.
    let rechecked = workers.install(|| {
        use rayon::prelude::*;
        touched
            .par_iter()
            .map(|(b, rect)| ctx.recheck(b, *rect))
            .collect()
    });
    let (dirty, dropped, n_rechecked) = settle(&mut kept, touched, rechecked, changed_box);
    let region = context(dirty);
    let roots = ctx.roots(uncovered(&ctx.labels, w, &kept, dirty));
    let mut stats = BarrierStats {
        regions: roots.len(),
        ..Default::default()
    };
    let leaves = run_tree(&ctx, roots, &workers, &mut stats)?;
    let (fitted, n_kept) = (leaves.len(), kept.len());
    let barriers: Vec<Barrier> = kept.into_iter().map(|(b, _, _)| b).collect();
    let set = index(with_leaves(barriers, leaves, &mut stats), grid);
    let reaching = index(reaching(&set.barriers, grid, region), grid);
    check_map(&ctx, region, &reaching, &workers, &mut stats);
    Ok((
        Certified {
            set,
            labels: ctx.labels,
            points: points.to_vec(),
            geometry: geometry(grid),
        },
        RefitStats {
            changed_cells,
            kept: n_kept,
            rechecked: n_rechecked,
            dropped,
            fitted,
            region_cells: (region.c1 - region.c0) * (region.r1 - region.r0),
            full: false,
            barriers: stats,
        },
    ))
}

/// A refit of a map whose geometry changed: a fresh fit of it all.
fn full_refit(
    grid: &OccupancyGrid,
    inflated: &Inflated,
    points: &[[f64; 2]],
    cfg: &BarrierConfig,
) -> Result<(Certified, RefitStats), BarrierError> {
    let (c, stats) = certify_map(grid, inflated, points, cfg)?;
    let stats = RefitStats {
        full: true,
        fitted: stats.barriers,
        changed_cells: grid.cells.len(),
        region_cells: grid.cells.len(),
        barriers: stats,
        ..Default::default()
    };
    Ok((c, stats))
}

/// The kept barriers and the new leaves' (counting the leaves' lowered offsets and the
/// barriers in `stats`).
fn with_leaves(
    mut barriers: Vec<Barrier>,
    leaves: Vec<Leaf>,
    stats: &mut BarrierStats,
) -> Vec<Barrier> {
    for leaf in leaves {
        stats.lowered_offsets += usize::from(leaf.lowered);
        barriers.push(leaf.barrier);
    }
    stats.barriers = barriers.len();
    barriers
}

/// A window kept by a refit: its barrier, its cells, and the inflated cells of it its
/// recheck found not negative (none for a window that read no change).
type Kept = Vec<(Barrier, Rect, Vec<(usize, usize)>)>;

/// The cells whose label differs from `prev`'s, and the cells of a start or goal that came or
/// went (a change where it lies).
fn changed(
    prev: &Certified,
    labels: &[CellLabel],
    grid: &OccupancyGrid,
    points: &[[f64; 2]],
) -> Vec<(usize, usize)> {
    let w = grid.width;
    let mut changes: Vec<(usize, usize)> = Vec::new();
    for (r, (new, old)) in labels
        .chunks_exact(w)
        .zip(prev.labels.chunks_exact(w))
        .enumerate()
    {
        for (c, (a, b)) in new.iter().zip(old).enumerate() {
            if a != b {
                changes.push((c, r));
            }
        }
    }
    for p in points
        .iter()
        .filter(|p| !prev.points.contains(p))
        .chain(prev.points.iter().filter(|p| !points.contains(p)))
    {
        changes.extend(grid.cell_of(*p));
    }
    changes
}

/// `prev`'s windows split by whether their certificate reads a change (their cells, the ring
/// just outside and `band` around both): those kept as they are, those to recheck, and the
/// box that holds the changes and the windows to recheck.
fn partition(
    prev: &Certified,
    grid: &OccupancyGrid,
    changes: &Changes,
    band: usize,
) -> (Kept, Vec<(Barrier, Rect)>, Rect) {
    let (w, h) = (grid.width, grid.height);
    let (mut kept, mut touched) = (Vec::new(), Vec::new());
    let mut reach = changes.at;
    for b in &prev.set.barriers {
        let rect = rect_of(&b.window, grid);
        if changes.any(grow(rect, 1 + band, w, h)) {
            reach = union(reach, rect);
            touched.push((b.clone(), rect));
        } else {
            kept.push((b.clone(), rect, Vec::new()));
        }
    }
    (kept, touched, reach)
}

/// `near_occupied` over `area` (false elsewhere), from the labels `band + 1` cells around it.
fn near_over(
    labels: &[CellLabel],
    grid: &OccupancyGrid,
    area: Rect,
    band: usize,
    cfg: &BarrierConfig,
) -> Vec<bool> {
    let (w, h) = (grid.width, grid.height);
    let mut near = vec![false; w * h];
    let around = grow(area, band + 1, w, h);
    let (aw, ah) = (around.c1 - around.c0, around.r1 - around.r0);
    let sub: Vec<CellLabel> = (around.r0..around.r1)
        .flat_map(|r| labels[r * w + around.c0..r * w + around.c1].iter().copied())
        .collect();
    let sub_grid = OccupancyGrid {
        origin: grid.origin,
        resolution_m: grid.resolution_m,
        width: aw,
        height: ah,
        cells: Vec::new(),
    };
    let sub_near = near_occupied(&sub, &sub_grid, cfg);
    for r in area.r0..area.r1 {
        for c in area.c0..area.c1 {
            near[r * w + c] = sub_near[(r - around.r0) * aw + (c - around.c0)];
        }
    }
    near
}

/// The rechecked windows into `kept` (with their misses) or dropped; the box `dirty` that
/// holds every inflated cell no kept window proves negative (a dropped window's, a miss, a
/// change), and how many were dropped and rechecked.
fn settle(
    kept: &mut Kept,
    touched: Vec<(Barrier, Rect)>,
    rechecked: Vec<Option<Vec<(usize, usize)>>>,
    changed: Rect,
) -> (Rect, usize, usize) {
    let (mut dirty, mut dropped, mut n_rechecked) = (changed, 0usize, 0usize);
    for ((b, rect), recheck) in touched.into_iter().zip(rechecked) {
        match recheck {
            Some(missed) => {
                n_rechecked += 1;
                kept.push((b, rect, missed));
            }
            None => {
                dropped += 1;
                dirty = union(dirty, rect);
            }
        }
    }
    for (_, _, missed) in kept.iter() {
        for &(c, r) in missed {
            let cell = Rect {
                c0: c,
                r0: r,
                c1: c + 1,
                r1: r + 1,
            };
            dirty = union(dirty, cell);
        }
    }
    (dirty, dropped, n_rechecked)
}

/// The inflated cells of `dirty` that no kept window proves negative (its cells less its
/// misses), as pieces in the map's cells; `w` is the map's width.
fn uncovered(labels: &[CellLabel], w: usize, kept: &Kept, dirty: Rect) -> Vec<Rect> {
    let (dw, dh) = (dirty.c1 - dirty.c0, dirty.r1 - dirty.r0);
    let mut uncovered: Vec<CellLabel> = (dirty.r0..dirty.r1)
        .flat_map(|r| labels[r * w + dirty.c0..r * w + dirty.c1].iter().copied())
        .collect();
    let mut proving = vec![0u32; dw * dh];
    let at = |c: usize, r: usize| (r - dirty.r0) * dw + (c - dirty.c0);
    for (_, rect, missed) in kept.iter().filter(|(_, r, _)| overlaps(*r, dirty)) {
        for r in rect.r0.max(dirty.r0)..rect.r1.min(dirty.r1) {
            for c in rect.c0.max(dirty.c0)..rect.c1.min(dirty.c1) {
                proving[at(c, r)] += 1;
            }
        }
        for &(c, r) in missed {
            proving[at(c, r)] -= 1;
        }
    }
    for (u, n) in uncovered.iter_mut().zip(&proving) {
        if *n > 0 {
            *u = CellLabel::Free;
        }
    }
    components(&uncovered, dw, dh)
        .into_iter()
        .map(|p| Rect {
            c0: p.c0 + dirty.c0,
            r0: p.r0 + dirty.r0,
            c1: p.c1 + dirty.c0,
            r1: p.r1 + dirty.r0,
        })
        .collect()
}

/// The barriers whose windows reach into `region`: only they can be active at its cells.
fn reaching(barriers: &[Barrier], grid: &OccupancyGrid, region: Rect) -> Vec<Barrier> {
    let (lo, _) = grid.cell_box(region.c0, region.r0);
    let (_, hi) = grid.cell_box(region.c1 - 1, region.r1 - 1);
    barriers
        .iter()
        .filter(|b| {
            b.window.min[0] <= hi[0]
                && b.window.max[0] >= lo[0]
                && b.window.min[1] <= hi[1]
                && b.window.max[1] >= lo[1]
        })
        .cloned()
        .collect()
}

/// The whole-map check of `set` on `grid` and `inflated` (what [`build_barriers`] reports):
/// for tests and audits of refitted barriers.
///
/// [`build_barriers`]: super::build_barriers
pub fn check_whole_map(
    grid: &OccupancyGrid,
    inflated: &Inflated,
    set: &BarrierSet,
    cfg: &BarrierConfig,
) -> Result<BarrierStats, BarrierError> {
    let labels = labels_of(grid, inflated);
    let near = near_occupied(&labels, grid, cfg);
    let workers = pool(cfg.threads.clamp(1, MAX_THREADS))?;
    let ctx = Ctx::new(grid, labels, near, &[], cfg);
    let mut stats = BarrierStats {
        barriers: set.barriers.len(),
        ..Default::default()
    };
    check_map(&ctx, ctx.whole(), set, &workers, &mut stats);
    Ok(stats)
}
