//! Windows, the split-until-certified loop and the whole-map check.

use super::certify::{CellBox, CellLabel, Certificate, certify_window};
use super::fit::{FitError, FitOptions, Row, Solver, Start, fit_logistic, reweight};
use super::{Barrier, BarrierSet, Window, poly};
use crate::grid::{Cell, Inflated, OccupancyGrid};
use std::sync::Arc;

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct BarrierConfig {
    pub degree: u32,
    pub solver: Solver,
    /// L2 weight, relative to the total sample weight.
    pub lambda: f64,
    /// Free margin around each obstacle piece (at least one planner extension).
    pub margin_m: f64,
    /// Width of the border strip where `h > 0` must hold on free cells.
    pub strip_m: f64,
    /// Free strip cells this close to an inflated-occupied cell are exempt: where an obstacle
    /// crosses the window's edge no polynomial can change sign exactly on a cell boundary.
    pub strip_exempt_m: f64,
    /// Weight of occupied samples relative to the class balance (above 1 errs on the safe side).
    pub occupied_weight: f64,
    /// Windows are not split below this size.
    pub min_window_m: f64,
    /// Windows larger than this are split before any fit.
    pub max_window_m: f64,
    /// Largest share of a window's free cells the lowered offset may give up.
    pub max_false_unsafe: f64,
    /// How far below zero the worst occupied cell is pushed.
    pub offset_margin: f64,
    /// Refits with heavier weights on the occupied cells that came out safe, before lowering.
    pub refits: usize,
    /// How much heavier each refit weighs the occupied cells that came out safe.
    pub refit_factor: f64,
    /// Solver iterations per refit (the first fit runs to convergence).
    pub refit_iterations: usize,
    /// Worker threads for fitting windows, 1 to 64 (results do not depend on it).
    pub threads: usize,
}

impl Default for BarrierConfig {
    fn default() -> Self {
        BarrierConfig {
            degree: 4,
            solver: Solver::Newton,
            lambda: 1e-4,
            margin_m: 0.5,
            strip_m: 0.4,
            strip_exempt_m: 0.1,
            occupied_weight: 1.0,
            min_window_m: 0.4,
            max_window_m: 1.5,
            max_false_unsafe: 0.05,
            offset_margin: 1e-3,
            refits: 8,
            refit_factor: 4.0,
            refit_iterations: 2,
            threads: 2,
        }
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BarrierError {
    /// A setting the barriers cannot work with (the config's checks refuse it first; this is
    /// for callers that build a `BarrierConfig` by hand).
    #[error("barrier config `{key}`: {why}")]
    Config { key: &'static str, why: String },
    /// A window's logistic fit could not run (a bug: every fitted window has samples).
    #[error(
        "the fit of the window x {:.2}..{:.2} m, y {:.2}..{:.2} m: {why}",
        window.min[0], window.max[0], window.min[1], window.max[1]
    )]
    Fit { window: Window, why: FitError },
    /// The fitting threads could not be had.
    #[error("the barrier fitting threads: {0}")]
    Threads(String),
}

/// The figures of `report.json`'s `barriers` key, and more.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct BarrierStats {
    pub regions: usize,
    pub barriers: usize,
    pub false_safe_cells: usize,
    pub false_unsafe_cells: usize,
    pub free_cells_in_windows: usize,
    /// Logistic fits run (first fits and refits), in kept and in split windows.
    pub fits: usize,
    pub splits: usize,
    pub lowered_offsets: usize,
    /// Solver iterations over all those fits.
    pub solver_iterations: usize,
    /// Free cells beyond the tolerance band (`strip_exempt_m`) from the inflated set, in some
    /// window, that are not barrier-safe over their whole square: passages the barriers close
    /// (0 by construction: where a polynomial would, constant windows cover the inflated cells
    /// instead).
    pub core_cells_given_up: usize,
    pub warnings: Vec<String>,
}

/// A window in cells: columns `c0..c1`, rows `r0..r1` (ends exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Rect {
    pub(super) c0: usize,
    pub(super) r0: usize,
    pub(super) c1: usize,
    pub(super) r1: usize,
}

impl Rect {
    fn w(&self) -> usize {
        self.c1 - self.c0
    }
    fn h(&self) -> usize {
        self.r1 - self.r0
    }
}

pub(super) struct Ctx<'a> {
    pub(super) grid: &'a OccupancyGrid,
    pub(super) labels: Vec<CellLabel>,
    /// Within `strip_exempt_m` of an inflated-occupied cell.
    pub(super) near_occupied: Vec<bool>,
    pub(super) points: &'a [[f64; 2]],
    pub(super) cfg: &'a BarrierConfig,
    pub(super) margin: usize,
    pub(super) strip: usize,
    pub(super) min_cells: usize,
    pub(super) max_cells: usize,
}

/// One kept window.
pub(super) struct Leaf {
    pub(super) barrier: Barrier,
    pub(super) lowered: bool,
}

/// The fitting work done on windows.
#[derive(Debug, Clone, Copy, Default)]
struct Work {
    fits: usize,
    iterations: usize,
    splits: usize,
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

/// A window's samples, as [`Ctx::sample`] makes them.
struct Samples {
    /// The window's polynomial, its coefficients not yet fitted.
    barrier: Barrier,
    /// Every cell (and the ring just outside) as the certificate checks it.
    cells: Vec<CellBox>,
    /// One row of labelled, weighted samples per grid row, then one per point.
    rows: Vec<Row>,
    /// Where each cell's sample is: its row and its place in the row.
    sample_of: Vec<(usize, usize)>,
    n_free: usize,
    /// Labelled cells (occupied and free).
    samples: f64,
    /// The start and goal inside the window.
    points: Vec<[f64; 2]>,
}

/// What the fit-and-refit rounds leave: the best certified candidate (its barrier, its
/// certificate, whether its offset was lowered), the first fit, and the work done.
struct Refit {
    best: Option<(Barrier, Certificate, bool)>,
    first_fit: Option<Barrier>,
    rounds: usize,
    iterations: usize,
}

enum Outcome {
    Leaf(Box<Leaf>, Work),
    /// Constant windows over the inflated cells, where no polynomial would do.
    Cover(Vec<Leaf>, Work),
    /// The halves, with the first fit of the window they came from (to warm-start theirs).
    Split(Vec<Rect>, Option<Arc<Barrier>>, Work),
}

impl Ctx<'_> {
    fn label(&self, c: usize, r: usize) -> CellLabel {
        self.labels[r * self.grid.width + c]
    }

    /// The occupied cells' bounding box within `area`, grown by the margin and clipped to it.
    fn shrink(&self, area: Rect) -> Option<Rect> {
        let mut b = (usize::MAX, usize::MAX, 0, 0);
        for r in area.r0..area.r1 {
            for c in area.c0..area.c1 {
                if self.label(c, r) == CellLabel::Occupied {
                    b = (b.0.min(c), b.1.min(r), b.2.max(c + 1), b.3.max(r + 1));
                }
            }
        }
        (b.0 != usize::MAX).then(|| Rect {
            c0: b.0.saturating_sub(self.margin).max(area.c0),
            r0: b.1.saturating_sub(self.margin).max(area.r0),
            c1: (b.2 + self.margin).min(area.c1),
            r1: (b.3 + self.margin).min(area.r1),
        })
    }

    fn halves(&self, w: Rect) -> Vec<Rect> {
        let (a, b) = if w.w() >= w.h() {
            let m = w.c0 + w.w() / 2;
            (Rect { c1: m, ..w }, Rect { c0: m, ..w })
        } else {
            let m = w.r0 + w.h() / 2;
            (Rect { r1: m, ..w }, Rect { r0: m, ..w })
        };
        [a, b].into_iter().filter_map(|h| self.shrink(h)).collect()
    }

    fn window_of(&self, w: Rect) -> Window {
        let g = self.grid;
        let (lo, _) = g.cell_box(w.c0, w.r0);
        let (_, hi) = g.cell_box(w.c1 - 1, w.r1 - 1);
        Window { min: lo, max: hi }
    }

    /// Fits and certifies window `w`, or splits it, in four steps: split a window too large to
    /// fit; [sample](Self::sample) it; [warm-start](Self::warm_start) from `parent` (a fit over
    /// a window holding `w`, re-expanded for `w`, starts the first fit near its optimum);
    /// [fit and refit](Self::refit); then [keep, split or cover](Self::decide).
    fn process(&self, w: Rect, parent: Option<Arc<Barrier>>) -> Result<Outcome, BarrierError> {
        let splittable = w.w().max(w.h()) >= 2 * self.min_cells;
        if w.w().max(w.h()) > self.max_cells && splittable {
            let split = Work {
                splits: 1,
                ..Work::default()
            };
            return Ok(Outcome::Split(self.halves(w), parent, split));
        }
        let mut s = self.sample(w);
        if s.n_free == 0 && s.points.is_empty() {
            // Nothing free inside to keep safe: constant windows over its inflated cells are
            // the exact answer, no fit needed (and their edges touch no free space beyond the
            // band outside).
            return Ok(Outcome::Cover(self.cover(w), Work::default()));
        }
        let warm = self.warm_start(&s.barrier, parent.as_deref());
        let refit = self.refit(&mut s, warm.as_deref(), splittable)?;
        Ok(self.decide(w, &s, refit, splittable))
    }

    /// The window's samples: every cell as a box for the certificate (the border strip and
    /// the core marked), one row of labelled samples per grid row with class weights that
    /// balance the labels (occupied cells weigh `occupied_weight` times more), and the start
    /// and goal inside, each weighing like a hundred free cells.
    fn sample(&self, w: Rect) -> Samples {
        let g = self.grid;
        let window = self.window_of(w);
        let center = [
            (window.min[0] + window.max[0]) / 2.0,
            (window.min[1] + window.max[1]) / 2.0,
        ];
        let scale = [
            (window.max[0] - window.min[0]) / 2.0,
            (window.max[1] - window.min[1]) / 2.0,
        ];
        let mut cells = Vec::with_capacity(w.w() * w.h());
        // One row of samples per grid row; `sample_of[k]` is where cell k's sample is: its row
        // and its place in the row (unknown cells have none).
        let mut rows: Vec<Row> = Vec::with_capacity(w.h() + self.points.len());
        let mut sample_of: Vec<(usize, usize)> = Vec::with_capacity(w.w() * w.h());
        let (mut n_occ, mut n_free) = (0usize, 0usize);
        for r in w.r0..w.r1 {
            let mut row = Row {
                v: (g.cell_center(0, r)[1] - center[1]) / scale[1],
                ..Default::default()
            };
            for c in w.c0..w.c1 {
                let label = self.label(c, r);
                let (lo, hi) = g.cell_box(c, r);
                let border = c < w.c0 + self.strip
                    || r < w.r0 + self.strip
                    || c + self.strip >= w.c1
                    || r + self.strip >= w.r1;
                let beyond_band = !self.near_occupied[r * g.width + c];
                let strip = border && beyond_band;
                cells.push(CellBox {
                    lo,
                    hi,
                    label,
                    strip,
                    core: label == CellLabel::Free && beyond_band,
                });
                sample_of.push((rows.len(), row.u.len()));
                let y = match label {
                    CellLabel::Occupied => 0.0,
                    CellLabel::Free => 1.0,
                    CellLabel::Unknown | CellLabel::Edge => continue,
                };
                if y == 0.0 {
                    n_occ += 1;
                } else {
                    n_free += 1;
                }
                row.u.push((g.cell_center(c, 0)[0] - center[0]) / scale[0]);
                row.y.push(y);
            }
            rows.push(row);
        }
        // The core cells just outside the window touch its closed edges: `h > 0` there too.
        cells.extend(self.edge_ring(w, &window));
        let n = (n_occ + n_free) as f64;
        let w_occ = self.cfg.occupied_weight * n / (2.0 * n_occ.max(1) as f64);
        let w_free = n / (2.0 * n_free.max(1) as f64);
        for row in &mut rows {
            row.w = row
                .y
                .iter()
                .map(|&y| if y == 0.0 { w_occ } else { w_free })
                .collect();
        }
        let points: Vec<[f64; 2]> = self
            .points
            .iter()
            .copied()
            .filter(|p| window.contains(*p))
            .collect();
        for p in &points {
            let (u, v) = ((p[0] - center[0]) / scale[0], (p[1] - center[1]) / scale[1]);
            rows.push(Row {
                v,
                u: vec![u],
                y: vec![1.0],
                w: vec![100.0 * w_free],
            });
        }
        Samples {
            barrier: Barrier {
                window,
                center,
                scale,
                monomials: poly::monomials(self.cfg.degree),
                coefficients: Vec::new(),
            },
            cells,
            rows,
            sample_of,
            n_free,
            samples: n,
            points,
        }
    }

    /// The parent's polynomial re-expanded in this window's normalised coordinates.
    fn warm_start(&self, here: &Barrier, parent: Option<&Barrier>) -> Option<Vec<f64>> {
        parent.map(|p| {
            let a = [
                (here.center[0] - p.center[0]) / p.scale[0],
                (here.center[1] - p.center[1]) / p.scale[1],
            ];
            let b = [here.scale[0] / p.scale[0], here.scale[1] / p.scale[1]];
            poly::reexpand(&p.monomials, &p.coefficients, a, b)
        })
    }

    /// Fit; where occupied cells come out safe, weigh them more and fit again, a few times:
    /// that costs less free space than lowering the offset. Every round gives a certified
    /// candidate (lowered where it must be), and the window keeps the best.
    fn refit(
        &self,
        s: &mut Samples,
        warm: Option<&[f64]>,
        splittable: bool,
    ) -> Result<Refit, BarrierError> {
        let lambda = self.cfg.lambda * s.samples;
        let mut barrier = s.barrier.clone();
        let mut start = match warm {
            Some(c) => Start::Coefficients(c),
            None => Start::Balance,
        };
        let mut out = Refit {
            best: None,
            first_fit: None,
            rounds: 0,
            iterations: 0,
        };
        for round in 0..=self.cfg.refits {
            out.rounds = round + 1;
            // Refits need not converge: each only moves the boundary off the missed cells,
            // and every round is certified.
            let mut opts = FitOptions::new(self.cfg.solver);
            if round > 0 {
                opts.max_iterations = self.cfg.refit_iterations;
            }
            let mut fit =
                fit_logistic(&s.rows, &barrier.monomials, lambda, start, &opts).map_err(|why| {
                    BarrierError::Fit {
                        window: barrier.window,
                        why,
                    }
                })?;
            out.iterations += fit.iterations;
            barrier.coefficients.clone_from(&fit.beta);
            if round == 0 {
                out.first_fit = Some(barrier.clone());
            }
            let cert = certify_window(&barrier, &s.cells, &s.points);
            let fits_as_is = cert.occupied_ok();
            let candidate = if fits_as_is {
                (barrier.clone(), cert.clone(), false)
            } else {
                // Forecast here, certified below once the window has chosen.
                let shift = cert.worst_occupied + self.cfg.offset_margin;
                let mut low = barrier.clone();
                low.coefficients[0] -= shift;
                (low, cert.lowered_by(shift), true)
            };
            // Lowering gives up nothing the fit has not given up already: refits cannot beat it.
            let free_lowering = candidate.2
                && candidate.1.false_unsafe <= cert.false_unsafe
                && passes_free_side(&candidate.1, self.cfg.max_false_unsafe);
            let rank = |c: &Certificate| {
                (
                    !passes_free_side(c, self.cfg.max_false_unsafe),
                    c.point_violations + c.strip_violations + c.core_violations,
                    c.false_unsafe,
                )
            };
            if out
                .best
                .as_ref()
                .is_none_or(|b| rank(&candidate.1) < rank(&b.1))
            {
                out.best = Some(candidate);
            }
            if fits_as_is || free_lowering || round == self.cfg.refits {
                break;
            }
            // Refits weigh the occupied cells more and so only add to what already fails on the
            // free side: a window that can be split is split now.
            if splittable && !passes_free_side(&cert, self.cfg.max_false_unsafe) {
                break;
            }
            let missed: Vec<(usize, usize)> =
                cert.missed.iter().map(|&ci| s.sample_of[ci]).collect();
            reweight(
                &mut fit,
                &mut s.rows,
                &barrier.monomials,
                &missed,
                self.cfg.refit_factor,
            );
            start = Start::Continue(fit);
        }
        Ok(out)
    }

    /// Keeps the best candidate if it is certified; else splits the window (the first fit
    /// warm-starts the halves), or at the smallest size covers its inflated cells with
    /// constant windows.
    fn decide(&self, w: Rect, s: &Samples, refit: Refit, splittable: bool) -> Outcome {
        let Refit {
            best,
            first_fit,
            rounds,
            iterations,
        } = refit;
        let mut work = Work {
            fits: rounds,
            iterations,
            splits: 0,
        };
        // `refit` runs at least one round, so there is always a best candidate.
        let Some((barrier, mut cert, lowered)) = best else {
            return Outcome::Cover(self.cover(w), work);
        };
        if lowered {
            cert = certify_window(&barrier, &s.cells, &s.points);
        }
        let good = cert.occupied_ok() && passes_free_side(&cert, self.cfg.max_false_unsafe);
        tracing::trace!(
            "window {}x{} cells: {rounds} fits, {iterations} iterations, lowered {lowered}, {} of {} free given up, {} strip, certified {good}",
            w.w(),
            w.h(),
            cert.false_unsafe,
            cert.free_cells,
            cert.strip_violations
        );
        if !good && splittable {
            tracing::debug!(
                "split {}x{} cells: lowered {lowered}, {} of {} free given up, {} strip, {} points",
                w.w(),
                w.h(),
                cert.false_unsafe,
                cert.free_cells,
                cert.strip_violations,
                cert.point_violations
            );
            work.splits = 1;
            return Outcome::Split(self.halves(w), first_fit.map(Arc::new), work);
        }
        if !good {
            // No polynomial of this window keeps its free space free: cover its inflated
            // cells with constant windows instead.
            return Outcome::Cover(self.cover(w), work);
        }
        Outcome::Leaf(Box::new(Leaf { barrier, lowered }), work)
    }

    /// What `b`, a kept window's barrier over `w`, still proves on the cells as they are now:
    /// `None` when it fails the free side a fresh fit of `w` must pass, or proves no occupied
    /// cell negative any more; else the occupied cells (column, row) it does not prove negative
    /// (cells that became occupied where it is positive, for other windows to cover). A
    /// constant window holds only while every cell of it is still inflated-occupied.
    pub(super) fn recheck(&self, b: &Barrier, w: Rect) -> Option<Vec<(usize, usize)>> {
        if b.monomials.len() == 1 {
            let all =
                (w.r0..w.r1).all(|r| (w.c0..w.c1).all(|c| self.label(c, r) == CellLabel::Occupied));
            return all.then(Vec::new);
        }
        let s = self.sample(w);
        let cert = certify_window(b, &s.cells, &s.points);
        let occupied = s
            .cells
            .iter()
            .filter(|c| c.label == CellLabel::Occupied)
            .count();
        if cert.missed.len() == occupied || !passes_free_side(&cert, self.cfg.max_false_unsafe) {
            return None;
        }
        // Only the window's own cells are labelled occupied (its ring holds edges).
        Some(
            cert.missed
                .iter()
                .map(|&k| (w.c0 + k % w.w(), w.r0 + k / w.w()))
                .collect(),
        )
    }

    /// The cells just outside `w` (in the grid) that are free beyond the tolerance band, as
    /// their edges on the closed window.
    fn edge_ring(&self, w: Rect, window: &Window) -> Vec<CellBox> {
        let g = self.grid;
        let mut out = Vec::new();
        let mut add = |c: i64, r: i64| {
            if c < 0 || r < 0 || c as usize >= g.width || r as usize >= g.height {
                return;
            }
            let (c, r) = (c as usize, r as usize);
            let i = r * g.width + c;
            if self.labels[i] != CellLabel::Free || self.near_occupied[i] {
                return;
            }
            let (lo, hi) = g.cell_box(c, r);
            let a = [lo[0].max(window.min[0]), lo[1].max(window.min[1])];
            let b = [hi[0].min(window.max[0]), hi[1].min(window.max[1])];
            if a[0] <= b[0] && a[1] <= b[1] {
                out.push(CellBox {
                    lo: a,
                    hi: b,
                    label: CellLabel::Edge,
                    strip: false,
                    core: true,
                });
            }
        };
        let (c0, r0, c1, r1) = (w.c0 as i64, w.r0 as i64, w.c1 as i64, w.r1 as i64);
        for c in c0 - 1..=c1 {
            add(c, r0 - 1);
            add(c, r1);
        }
        for r in r0..r1 {
            add(c0 - 1, r);
            add(c1, r);
        }
        out
    }

    /// Constant windows (`h = -1`) covering exactly the inflated cells of `w`: maximal runs
    /// along rows, stacked while the rows below repeat them.
    fn cover(&self, w: Rect) -> Vec<Leaf> {
        let g = self.grid;
        let mut taken = vec![false; w.w() * w.h()];
        let at = |c: usize, r: usize| (r - w.r0) * w.w() + (c - w.c0);
        let mut out = Vec::new();
        for r in w.r0..w.r1 {
            for c in w.c0..w.c1 {
                if taken[at(c, r)] || self.label(c, r) != CellLabel::Occupied {
                    continue;
                }
                let mut c1 = c + 1;
                while c1 < w.c1 && !taken[at(c1, r)] && self.label(c1, r) == CellLabel::Occupied {
                    c1 += 1;
                }
                let mut r1 = r + 1;
                while r1 < w.r1
                    && (c..c1)
                        .all(|k| !taken[at(k, r1)] && self.label(k, r1) == CellLabel::Occupied)
                {
                    r1 += 1;
                }
                for rr in r..r1 {
                    for cc in c..c1 {
                        taken[at(cc, rr)] = true;
                    }
                }
                let (lo, _) = g.cell_box(c, r);
                let (_, hi) = g.cell_box(c1 - 1, r1 - 1);
                out.push(Leaf {
                    barrier: Barrier::constant(Window { min: lo, max: hi }),
                    lowered: false,
                });
            }
        }
        out
    }
}

/// The free side of a certificate: no strip cell, core cell, start or goal given up, and at most
/// `max_false_unsafe` of the free cells (a couple of cells of slack: in a window with few free
/// cells one cell is many percent).
fn passes_free_side(cert: &Certificate, max_false_unsafe: f64) -> bool {
    let allowed = (max_false_unsafe * cert.free_cells as f64).max(2.0);
    cert.strip_violations == 0
        && cert.point_violations == 0
        && cert.core_violations == 0
        && cert.false_unsafe as f64 <= allowed
}

/// 8-connected components of the occupied labels: their bounding boxes (ends exclusive).
pub(super) fn components(labels: &[CellLabel], w: usize, h: usize) -> Vec<Rect> {
    let mut seen = vec![false; labels.len()];
    let mut out = Vec::new();
    let mut stack = Vec::new();
    for start in 0..labels.len() {
        if seen[start] || labels[start] != CellLabel::Occupied {
            continue;
        }
        seen[start] = true;
        stack.push(start);
        let mut b = Rect {
            c0: usize::MAX,
            r0: usize::MAX,
            c1: 0,
            r1: 0,
        };
        while let Some(i) = stack.pop() {
            let (c, r) = (i % w, i / w);
            b = Rect {
                c0: b.c0.min(c),
                r0: b.r0.min(r),
                c1: b.c1.max(c + 1),
                r1: b.r1.max(r + 1),
            };
            for dr in -1i64..=1 {
                for dc in -1i64..=1 {
                    let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                    if cc < 0 || rr < 0 || cc >= w as i64 || rr >= h as i64 {
                        continue;
                    }
                    let j = rr as usize * w + cc as usize;
                    if !seen[j] && labels[j] == CellLabel::Occupied {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        out.push(b);
    }
    out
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
pub(super) fn index(barriers: Vec<Barrier>, grid: &OccupancyGrid) -> BarrierSet {
    let (lo, _) = grid.cell_box(0, 0);
    let (_, hi) = grid.cell_box(grid.width.saturating_sub(1), grid.height.saturating_sub(1));
    BarrierSet::new(barriers, lo, hi)
}

/// The settings the windows need, checked.
pub(super) fn check_config(cfg: &BarrierConfig) -> Result<(), BarrierError> {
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
pub(super) fn labels_of(grid: &OccupancyGrid, inflated: &Inflated) -> Vec<CellLabel> {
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
pub(super) fn near_occupied(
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
    pub(super) fn new(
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
    pub(super) fn whole(&self) -> Rect {
        Rect {
            c0: 0,
            r0: 0,
            c1: self.grid.width,
            r1: self.grid.height,
        }
    }

    /// The first windows: each obstacle piece's box grown by the margin, clipped to the map.
    pub(super) fn roots(&self, pieces: Vec<Rect>) -> Vec<Rect> {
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
pub(super) const MAX_THREADS: usize = 64;

/// A rayon pool of `threads` workers, made once per size and kept (spawning threads for every
/// map would cost more than fitting a small one).
pub(super) fn pool(threads: usize) -> Result<Arc<rayon::ThreadPool>, BarrierError> {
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
pub(super) fn run_tree(
    ctx: &Ctx<'_>,
    roots: Vec<Rect>,
    workers: &rayon::ThreadPool,
    stats: &mut BarrierStats,
) -> Result<Vec<Leaf>, BarrierError> {
    use rayon::prelude::*;
    /// The leaves under `rect`, in depth-first order, and the work done on the way.
    fn solve(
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
pub(super) fn check_map(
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
