//! Refitting where the map changed: a live map changes a few cells per frame, and a window
//! whose cells (and the ring and tolerance band its certificate reads) did not change keeps
//! its certificate. Only the windows that read a changed cell are dropped; the inflated cells
//! no kept window holds are split into pieces and fitted as [`build_barriers`] fits a map
//! (the same windows, splits, covers and certificate), and the whole-map check runs over the
//! region that changed. Outside that region every occupied cell lies in a kept window, which
//! was proved negative over it on the same cells, so the certificate is that of a full fit:
//! no false-safe cell anywhere, window edges included.
//!
//! [`build_barriers`]: super::build_barriers

use super::certify::CellLabel;
use super::regions::{
    BarrierConfig, BarrierError, BarrierStats, Ctx, MAX_THREADS, Rect, check_config, check_map,
    components, index, labels_of, near_occupied, pool, run_tree,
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
    /// Windows dropped because they read a changed cell.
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

/// Counts of a boolean mask over rectangles in O(1) (a summed-area table).
struct SummedArea {
    w: usize,
    sums: Vec<u32>,
}

impl SummedArea {
    fn new(mask: &[bool], w: usize, h: usize) -> Self {
        let mut sums = vec![0u32; (w + 1) * (h + 1)];
        for r in 0..h {
            let mut run = 0u32;
            for c in 0..w {
                run += u32::from(mask[r * w + c]);
                sums[(r + 1) * (w + 1) + c + 1] = sums[r * (w + 1) + c + 1] + run;
            }
        }
        SummedArea { w, sums }
    }

    fn any(&self, r: Rect) -> bool {
        let s = |c: usize, row: usize| self.sums[row * (self.w + 1) + c];
        s(r.c1, r.r1) + s(r.c0, r.r0) > s(r.c0, r.r1) + s(r.c1, r.r0)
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

fn union(a: Option<Rect>, b: Rect) -> Rect {
    match a {
        None => b,
        Some(a) => Rect {
            c0: a.c0.min(b.c0),
            r0: a.r0.min(b.r0),
            c1: a.c1.max(b.c1),
            r1: a.r1.max(b.r1),
        },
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
        let (c, stats) = certify_map(grid, inflated, points, cfg)?;
        return Ok((
            c,
            RefitStats {
                full: true,
                fitted: stats.barriers,
                changed_cells: grid.cells.len(),
                region_cells: grid.cells.len(),
                barriers: stats,
                ..Default::default()
            },
        ));
    }
    let (w, h, res) = (grid.width, grid.height, grid.resolution_m);
    let labels = labels_of(grid, inflated);
    let mut changed: Vec<bool> = labels
        .iter()
        .zip(&prev.labels)
        .map(|(a, b)| a != b)
        .collect();
    // A start or goal that came or went is a change where it lies.
    for p in points
        .iter()
        .filter(|p| !prev.points.contains(p))
        .chain(prev.points.iter().filter(|p| !points.contains(p)))
    {
        if let Some((c, r)) = grid.cell_of(*p) {
            changed[r * w + c] = true;
        }
    }
    let changed_cells = changed.iter().filter(|&&c| c).count();
    if changed_cells == 0 {
        let kept = prev.set.barriers.len();
        return Ok((
            prev.clone(),
            RefitStats {
                kept,
                ..Default::default()
            },
        ));
    }
    let mut region: Option<Rect> = None;
    for r in 0..h {
        for c in 0..w {
            if changed[r * w + c] {
                region = Some(union(
                    region,
                    Rect {
                        c0: c,
                        r0: r,
                        c1: c + 1,
                        r1: r + 1,
                    },
                ));
            }
        }
    }
    // A window's certificate reads its cells, the ring just outside, and the tolerance band
    // (`strip_exempt_m`) around both.
    let band = (cfg.strip_exempt_m / res).ceil() as usize + 1;
    let sat = SummedArea::new(&changed, w, h);
    let (mut kept, mut dropped) = (Vec::new(), 0usize);
    for b in &prev.set.barriers {
        let rect = rect_of(&b.window, grid);
        if sat.any(grow(rect, 1 + band, w, h)) {
            dropped += 1;
            region = Some(union(region, rect));
        } else {
            kept.push((b.clone(), rect));
        }
    }
    // Every inflated cell no kept window holds lies in `dirty`: it was in a dropped window, or
    // it changed.
    let Some(dirty) = region else {
        // No changed cell after all (cannot happen: `changed_cells` > 0): nothing to refit.
        return Ok((
            prev.clone(),
            RefitStats {
                kept: prev.set.barriers.len(),
                ..Default::default()
            },
        ));
    };
    let ctx_cells = |m: f64| (m / res).ceil() as usize;
    // New windows reach `margin` beyond `dirty`; their strips, rings and bands lie within this.
    let region = grow(dirty, ctx_cells(cfg.margin_m) + 1 + band + 1, w, h);
    let mut near = vec![false; w * h];
    {
        // The band over the region, from the labels around it.
        let around = grow(region, band + 1, w, h);
        let (aw, ah) = (around.c1 - around.c0, around.r1 - around.r0);
        let sub: Vec<CellLabel> = (around.r0..around.r1)
            .flat_map(|r| labels[r * w + around.c0..r * w + around.c1].iter().copied())
            .collect();
        let sub_grid = OccupancyGrid {
            origin: grid.origin,
            resolution_m: res,
            width: aw,
            height: ah,
            cells: Vec::new(),
        };
        let sub_near = near_occupied(&sub, &sub_grid, cfg);
        for r in region.r0..region.r1 {
            for c in region.c0..region.c1 {
                near[r * w + c] = sub_near[(r - around.r0) * aw + (c - around.c0)];
            }
        }
    }
    // The inflated cells of `dirty` that no kept window holds, as pieces.
    let (dw, dh) = (dirty.c1 - dirty.c0, dirty.r1 - dirty.r0);
    let mut uncovered: Vec<CellLabel> = (dirty.r0..dirty.r1)
        .flat_map(|r| labels[r * w + dirty.c0..r * w + dirty.c1].iter().copied())
        .collect();
    for (_, rect) in kept.iter().filter(|(_, r)| overlaps(*r, dirty)) {
        for r in rect.r0.max(dirty.r0)..rect.r1.min(dirty.r1) {
            for c in rect.c0.max(dirty.c0)..rect.c1.min(dirty.c1) {
                uncovered[(r - dirty.r0) * dw + (c - dirty.c0)] = CellLabel::Free;
            }
        }
    }
    let pieces: Vec<Rect> = components(&uncovered, dw, dh)
        .into_iter()
        .map(|p| Rect {
            c0: p.c0 + dirty.c0,
            r0: p.r0 + dirty.r0,
            c1: p.c1 + dirty.c0,
            r1: p.r1 + dirty.r0,
        })
        .collect();
    let workers = pool(cfg.threads.clamp(1, MAX_THREADS))?;
    let ctx = Ctx::new(grid, labels, near, points, cfg);
    let roots = ctx.roots(pieces);
    let mut stats = BarrierStats {
        regions: roots.len(),
        ..Default::default()
    };
    let leaves = run_tree(&ctx, roots, &workers, &mut stats)?;
    let fitted = leaves.len();
    let n_kept = kept.len();
    let mut barriers: Vec<Barrier> = kept.into_iter().map(|(b, _)| b).collect();
    for leaf in leaves {
        stats.lowered_offsets += usize::from(leaf.lowered);
        barriers.push(leaf.barrier);
    }
    stats.barriers = barriers.len();
    let set = index(barriers, grid);
    // Only the barriers that reach into the region can be active at its cells.
    let (lo, _) = grid.cell_box(region.c0, region.r0);
    let (_, hi) = grid.cell_box(region.c1 - 1, region.r1 - 1);
    let reaching: Vec<Barrier> = set
        .barriers
        .iter()
        .filter(|b| {
            b.window.min[0] <= hi[0]
                && b.window.max[0] >= lo[0]
                && b.window.min[1] <= hi[1]
                && b.window.max[1] >= lo[1]
        })
        .cloned()
        .collect();
    check_map(&ctx, region, &index(reaching, grid), &workers, &mut stats);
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
            dropped,
            fitted,
            region_cells: (region.c1 - region.c0) * (region.r1 - region.r0),
            full: false,
            barriers: stats,
        },
    ))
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
