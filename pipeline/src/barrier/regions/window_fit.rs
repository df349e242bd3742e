//! One window's fit: its samples (every cell as the certificate checks it, labelled rows
//! with balanced class weights), a warm start from the window it was split from, rounds of
//! fit and reweighting, and the decision: keep the best certified candidate, split, or cover.
//! Invariant: a window is kept only with a certificate that no occupied cell is called safe
//! and that its free side passes (`passes_free_side`).

use super::*;

/// A window's samples, as [`Ctx::sample`] makes them.
pub(crate) struct Samples {
    /// The window's polynomial, its coefficients not yet fitted.
    pub(crate) barrier: Barrier,
    /// Every cell (and the ring just outside) as the certificate checks it.
    pub(crate) cells: Vec<CellBox>,
    /// One row of labelled, weighted samples per grid row, then one per point.
    pub(crate) rows: Vec<Row>,
    /// Where each cell's sample is: its row and its place in the row.
    pub(crate) sample_of: Vec<(usize, usize)>,
    pub(crate) n_free: usize,
    /// Labelled cells (occupied and free).
    pub(crate) samples: f64,
    /// The start and goal inside the window.
    pub(crate) points: Vec<[f64; 2]>,
}

/// What the fit-and-refit rounds leave: the best certified candidate (its barrier, its
/// certificate, whether its offset was lowered), the first fit, and the work done.
pub(crate) struct Refit {
    pub(crate) best: Option<(Barrier, Certificate, bool)>,
    pub(crate) first_fit: Option<Barrier>,
    pub(crate) rounds: usize,
    pub(crate) iterations: usize,
}

impl Ctx<'_> {
    /// Fits and certifies window `w`, or splits it, in four steps: split a window too large to
    /// fit; [sample](Self::sample) it; [warm-start](Self::warm_start) from `parent` (a fit over
    /// a window holding `w`, re-expanded for `w`, starts the first fit near its optimum);
    /// [fit and refit](Self::refit); then [keep, split or cover](Self::decide).
    pub(crate) fn process(
        &self,
        w: Rect,
        parent: Option<Arc<Barrier>>,
    ) -> Result<Outcome, BarrierError> {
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

    /// Cell `(c, r)` of window `w` as a box for the certificate: its label, whether it lies
    /// in the border strip beyond the tolerance band, whether it is core (free, beyond it).
    fn cell_box_in(&self, w: Rect, c: usize, r: usize) -> CellBox {
        let label = self.label(c, r);
        let (lo, hi) = self.grid.cell_box(c, r);
        let border = c < w.c0 + self.strip
            || r < w.r0 + self.strip
            || c + self.strip >= w.c1
            || r + self.strip >= w.r1;
        let beyond_band = !self.near_occupied[r * self.grid.width + c];
        CellBox {
            lo,
            hi,
            label,
            strip: border && beyond_band,
            core: label == CellLabel::Free && beyond_band,
        }
    }

    /// The window's samples: every cell as a box for the certificate (the border strip and
    /// the core marked), one row of labelled samples per grid row with class weights that
    /// balance the labels (occupied cells weigh `occupied_weight` times more), and the start
    /// and goal inside, each weighing like a hundred free cells.
    pub(crate) fn sample(&self, w: Rect) -> Samples {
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
                let cell = self.cell_box_in(w, c, r);
                let label = cell.label;
                cells.push(cell);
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
        let (n, w_free) = balance(&mut rows, self.cfg.occupied_weight, n_occ, n_free);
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
    pub(crate) fn warm_start(&self, here: &Barrier, parent: Option<&Barrier>) -> Option<Vec<f64>> {
        parent.map(|p| {
            let a = [
                (here.center[0] - p.center[0]) / p.scale[0],
                (here.center[1] - p.center[1]) / p.scale[1],
            ];
            let b = [here.scale[0] / p.scale[0], here.scale[1] / p.scale[1]];
            poly::reexpand(&p.monomials, &p.coefficients, a, b)
        })
    }

    /// A round's candidate: the fit as it is when no occupied cell comes out safe, else lowered
    /// by the worst such cell's value and the margin (forecast here, certified once the
    /// window has chosen), with whether it is lowered; and whether the rounds are done: the
    /// fit holds as it is, or lowering gives up nothing the fit has not given up already
    /// (refits cannot beat it).
    fn candidate(
        &self,
        barrier: &Barrier,
        cert: &Certificate,
    ) -> ((Barrier, Certificate, bool), bool) {
        if cert.occupied_ok() {
            return ((barrier.clone(), cert.clone(), false), true);
        }
        let shift = cert.worst_occupied + self.cfg.offset_margin;
        let mut low = barrier.clone();
        low.coefficients[0] -= shift;
        let lowered = cert.lowered_by(shift);
        let free_lowering = lowered.false_unsafe <= cert.false_unsafe
            && passes_free_side(&lowered, self.cfg.max_false_unsafe);
        ((low, lowered, true), free_lowering)
    }

    /// How a candidate ranks (less is better): passing on the free side first, then fewer
    /// violations (points, strip, core), then fewer free cells called unsafe.
    fn rank(&self, c: &Certificate) -> (bool, usize, usize) {
        (
            !passes_free_side(c, self.cfg.max_false_unsafe),
            c.point_violations + c.strip_violations + c.core_violations,
            c.false_unsafe,
        )
    }

    /// Fit; where occupied cells come out safe, weigh them more and fit again, a few times:
    /// that costs less free space than lowering the offset. Every round gives a certified
    /// candidate (lowered where it must be), and the window keeps the best.
    pub(crate) fn refit(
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
            let (candidate, done) = self.candidate(&barrier, &cert);
            if out
                .best
                .as_ref()
                .is_none_or(|b| self.rank(&candidate.1) < self.rank(&b.1))
            {
                out.best = Some(candidate);
            }
            if done || round == self.cfg.refits {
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
    pub(crate) fn decide(&self, w: Rect, s: &Samples, refit: Refit, splittable: bool) -> Outcome {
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
    pub(crate) fn recheck(&self, b: &Barrier, w: Rect) -> Option<Vec<(usize, usize)>> {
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
    pub(crate) fn edge_ring(&self, w: Rect, window: &Window) -> Vec<CellBox> {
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
}

/// The free side of a certificate: no strip cell, core cell, start or goal given up, and at most
/// `max_false_unsafe` of the free cells (a couple of cells of slack: in a window with few free
/// cells one cell is many percent).
pub(crate) fn passes_free_side(cert: &Certificate, max_false_unsafe: f64) -> bool {
    let allowed = (max_false_unsafe * cert.free_cells as f64).max(2.0);
    cert.strip_violations == 0
        && cert.point_violations == 0
        && cert.core_violations == 0
        && cert.false_unsafe as f64 <= allowed
}

/// Class weights that balance the labels of `rows` (`n_occ` occupied, `n_free` free; an
/// occupied sample weighs `occupied_weight` times more): the samples' count and a free
/// sample's weight.
fn balance(rows: &mut [Row], occupied_weight: f64, n_occ: usize, n_free: usize) -> (f64, f64) {
    let n = (n_occ + n_free) as f64;
    let w_occ = occupied_weight * n / (2.0 * n_occ.max(1) as f64);
    let w_free = n / (2.0 * n_free.max(1) as f64);
    for row in rows {
        row.w = row
            .y
            .iter()
            .map(|&y| if y == 0.0 { w_occ } else { w_free })
            .collect();
    }
    (n, w_free)
}
