//! The certified barriers of a map with a bucket index, and the safe-set queries the planner
//! asks of them: at a point, along a segment (exact), over a grid cell.

use super::Barrier;

/// The barriers with a bucket index, so a query costs the same however many barriers there are.
#[derive(Debug, Clone, Default)]
pub struct BarrierSet {
    pub barriers: Vec<Barrier>,
    origin: [f64; 2],
    bucket_m: f64,
    cols: usize,
    rows: usize,
    buckets: Vec<Vec<u32>>,
}

impl BarrierSet {
    pub fn new(barriers: Vec<Barrier>, lo: [f64; 2], hi: [f64; 2]) -> Self {
        let bucket_m = 0.5;
        let cols = (((hi[0] - lo[0]) / bucket_m).ceil().max(1.0) as usize).min(100_000);
        let rows = (((hi[1] - lo[1]) / bucket_m).ceil().max(1.0) as usize).min(100_000);
        let mut buckets = vec![Vec::new(); cols * rows];
        let clamp = |v: f64, n: usize| (v.floor().max(0.0) as usize).min(n - 1);
        for (k, b) in barriers.iter().enumerate() {
            let c0 = clamp((b.window.min[0] - lo[0]) / bucket_m, cols);
            let c1 = clamp((b.window.max[0] - lo[0]) / bucket_m, cols);
            let r0 = clamp((b.window.min[1] - lo[1]) / bucket_m, rows);
            let r1 = clamp((b.window.max[1] - lo[1]) / bucket_m, rows);
            for r in r0..=r1 {
                for c in c0..=c1 {
                    buckets[r * cols + c].push(k as u32);
                }
            }
        }
        BarrierSet {
            barriers,
            origin: lo,
            bucket_m,
            cols,
            rows,
            buckets,
        }
    }

    /// Indices (into `barriers`) of the barriers whose window contains `p`.
    pub fn active_ids(&self, p: [f64; 2]) -> impl Iterator<Item = usize> + '_ {
        let c = ((p[0] - self.origin[0]) / self.bucket_m).floor();
        let r = ((p[1] - self.origin[1]) / self.bucket_m).floor();
        // Off the indexed area the nearest bucket still lists every window reaching that far.
        let c = c.clamp(0.0, self.cols.saturating_sub(1) as f64) as usize;
        let r = r.clamp(0.0, self.rows.saturating_sub(1) as f64) as usize;
        let list: &[u32] = self
            .buckets
            .get(r * self.cols + c)
            .map_or(&[], |v| v.as_slice());
        list.iter()
            .map(|&k| k as usize)
            .filter(move |&k| self.barriers[k].window.contains(p))
    }

    /// Whether `f` holds for every barrier whose window may meet the box `[lo, hi]` (each
    /// visited once: in the first bucket, in scan order, that both the box and its window
    /// reach; no allocation).
    fn all_near_box(
        &self,
        lo: [f64; 2],
        hi: [f64; 2],
        mut f: impl FnMut(usize, &Barrier) -> bool,
    ) -> bool {
        let at = |v: f64, o: f64, n: usize| {
            (((v - o) / self.bucket_m).floor().max(0.0) as usize).min(n.saturating_sub(1))
        };
        let (c0, c1) = (
            at(lo[0], self.origin[0], self.cols),
            at(hi[0], self.origin[0], self.cols),
        );
        let (r0, r1) = (
            at(lo[1], self.origin[1], self.rows),
            at(hi[1], self.origin[1], self.rows),
        );
        for r in r0..=r1 {
            for c in c0..=c1 {
                let Some(list) = self.buckets.get(r * self.cols + c) else {
                    continue;
                };
                for &k in list {
                    let b = &self.barriers[k as usize];
                    let wc = at(b.window.min[0], self.origin[0], self.cols).max(c0);
                    let wr = at(b.window.min[1], self.origin[1], self.rows).max(r0);
                    if (wc, wr) == (c, r) && !f(k as usize, b) {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// In the safe set all along the segment `[a, b]`: every barrier is `>= 0` wherever it is
    /// active on it, decided exactly (the restriction to the segment is a univariate
    /// polynomial, bounded by subdivision in the Bernstein basis), not at samples.
    pub fn segment_safe(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let lo = [a[0].min(b[0]), a[1].min(b[1])];
        let hi = [a[0].max(b[0]), a[1].max(b[1])];
        self.all_near_box(lo, hi, |_, k| k.safe_on_segment(a, b))
    }

    /// Bounders for grid cells of side `res_m`, one per barrier, for [`Self::cell_safe`].
    pub fn cell_bounders(&self, res_m: f64) -> Vec<super::poly::CellBounds> {
        self.barriers
            .iter()
            .map(|b| b.cell_bounds([res_m, res_m]))
            .collect()
    }

    /// In the safe set over the whole grid cell `[lo, hi]`: every barrier whose closed window
    /// meets it is `>= 0` over the intersection (box bounds: conservative, never sampled; the
    /// cheap bound of `bounders`, from [`Self::cell_bounders`], where the window holds the
    /// whole cell and it suffices).
    pub fn cell_safe(
        &self,
        bounders: &[super::poly::CellBounds],
        lo: [f64; 2],
        hi: [f64; 2],
    ) -> bool {
        self.all_near_box(lo, hi, |k, b| {
            let w = &b.window;
            if w.contains(lo) && w.contains(hi) {
                return b.lower_over_cell(&bounders[k], lo, hi) >= 0.0;
            }
            let a = [lo[0].max(w.min[0]), lo[1].max(w.min[1])];
            let c = [hi[0].min(w.max[0]), hi[1].min(w.max[1])];
            a[0] > c[0] || a[1] > c[1] || b.bound(a, c).0 >= 0.0
        })
    }

    /// The smallest `h` of any barrier where it is active along `[a, b]` (a lower bound
    /// within `1e-9`; `None`: no barrier is active on it).
    pub fn min_h_on_segment(&self, a: [f64; 2], b: [f64; 2]) -> Option<f64> {
        let lo = [a[0].min(b[0]), a[1].min(b[1])];
        let hi = [a[0].max(b[0]), a[1].max(b[1])];
        let mut m: Option<f64> = None;
        self.all_near_box(lo, hi, |_, k| {
            if let Some(v) = k.min_on_segment(a, b) {
                m = Some(m.map_or(v, |x| x.min(v)));
            }
            true
        });
        m
    }

    /// Barriers whose window contains `p`.
    pub fn active(&self, p: [f64; 2]) -> impl Iterator<Item = &Barrier> + '_ {
        self.active_ids(p).map(|k| &self.barriers[k])
    }

    /// The smallest `h` of the active barriers (`None`: no barrier is active).
    pub fn min_h(&self, p: [f64; 2]) -> Option<f64> {
        self.active(p).map(|b| b.h(p)).reduce(f64::min)
    }

    /// In the safe set: every active barrier has `h >= 0`.
    pub fn is_safe(&self, p: [f64; 2]) -> bool {
        self.active(p).all(|b| b.h(p) >= 0.0)
    }
}
