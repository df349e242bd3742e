//! The split rule: a window is the occupied cells' bounding box within its area, grown by
//! the margin and clipped to the area (`Ctx::shrink`); a window that cannot be kept is cut in
//! two across its longer side (rows when square or wider, columns otherwise) and each half
//! shrunk again, a half with no occupied cell dropped (`Ctx::halves`); at the smallest size
//! the inflated cells are covered by constant windows, maximal runs along rows stacked while
//! the rows below repeat them (`Ctx::cover`). Obstacle pieces are the 8-connected components of
//! the occupied labels (`components`). Invariant: every occupied cell of an area lies in
//! exactly one window the rule makes of it (tested).

use super::*;

/// A window in cells: columns `c0..c1`, rows `r0..r1` (ends exclusive).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub(crate) c0: usize,
    pub(crate) r0: usize,
    pub(crate) c1: usize,
    pub(crate) r1: usize,
}

impl Rect {
    pub(crate) fn w(&self) -> usize {
        self.c1 - self.c0
    }
    pub(crate) fn h(&self) -> usize {
        self.r1 - self.r0
    }
}

impl Ctx<'_> {
    pub(crate) fn label(&self, c: usize, r: usize) -> CellLabel {
        self.labels[r * self.grid.width + c]
    }

    /// The occupied cells' bounding box within `area`, grown by the margin and clipped to it.
    pub(crate) fn shrink(&self, area: Rect) -> Option<Rect> {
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

    pub(crate) fn halves(&self, w: Rect) -> Vec<Rect> {
        let (a, b) = if w.w() >= w.h() {
            let m = w.c0 + w.w() / 2;
            (Rect { c1: m, ..w }, Rect { c0: m, ..w })
        } else {
            let m = w.r0 + w.h() / 2;
            (Rect { r1: m, ..w }, Rect { r0: m, ..w })
        };
        [a, b].into_iter().filter_map(|h| self.shrink(h)).collect()
    }

    pub(crate) fn window_of(&self, w: Rect) -> Window {
        let g = self.grid;
        let (lo, _) = g.cell_box(w.c0, w.r0);
        let (_, hi) = g.cell_box(w.c1 - 1, w.r1 - 1);
        Window { min: lo, max: hi }
    }

    /// Constant windows (`h = -1`) covering exactly the inflated cells of `w`: maximal runs
    /// along rows, stacked while the rows below repeat them.
    pub(crate) fn cover(&self, w: Rect) -> Vec<Leaf> {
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

/// 8-connected components of the occupied labels: their bounding boxes (ends exclusive).
pub(crate) fn components(labels: &[CellLabel], w: usize, h: usize) -> Vec<Rect> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// A `w x h` grid's context whose occupied labels are `occupied`, with `margin` cells.
    fn ctx<'a>(
        grid: &'a OccupancyGrid,
        cfg: &'a BarrierConfig,
        occupied: &[(usize, usize)],
        margin: usize,
    ) -> Ctx<'a> {
        let mut labels = vec![CellLabel::Free; grid.width * grid.height];
        for &(c, r) in occupied {
            labels[r * grid.width + c] = CellLabel::Occupied;
        }
        Ctx {
            grid,
            near_occupied: vec![false; labels.len()],
            labels,
            points: &[],
            cfg,
            margin,
            strip: 1,
            min_cells: 2,
            max_cells: 64,
        }
    }

    fn all(w: usize, h: usize) -> Rect {
        Rect {
            c0: 0,
            r0: 0,
            c1: w,
            r1: h,
        }
    }

    /// Shrinking: the occupied cells' box grown by the margin, clipped to the area; none
    /// without an occupied cell.
    #[test]
    fn a_window_is_the_occupied_box_grown_by_the_margin_within_its_area() {
        let g = OccupancyGrid::new([0.0, 0.0], 0.1, 20, 10, Cell::Free);
        let cfg = BarrierConfig::default();
        let x = ctx(&g, &cfg, &[(3, 4), (6, 5), (1, 9)], 2);
        assert_eq!(
            x.shrink(all(20, 10)),
            Some(Rect {
                c0: 0,
                r0: 2,
                c1: 9,
                r1: 10
            })
        );
        let right = Rect {
            c0: 10,
            ..all(20, 10)
        };
        assert_eq!(x.shrink(right), None);
    }

    /// Halving: across the longer side (columns when at least as wide as tall), each half
    /// shrunk; a half with nothing occupied is dropped.
    #[test]
    fn a_window_halves_across_its_longer_side_and_drops_empty_halves() {
        let g = OccupancyGrid::new([0.0, 0.0], 0.1, 20, 10, Cell::Free);
        let cfg = BarrierConfig::default();
        let x = ctx(&g, &cfg, &[(2, 2), (17, 7)], 0);
        let halves = x.halves(all(20, 10));
        assert_eq!(
            halves,
            vec![
                Rect {
                    c0: 2,
                    r0: 2,
                    c1: 3,
                    r1: 3
                },
                Rect {
                    c0: 17,
                    r0: 7,
                    c1: 18,
                    r1: 8
                }
            ]
        );
        let one = ctx(&g, &cfg, &[(2, 2)], 0);
        assert_eq!(one.halves(all(20, 10)).len(), 1);
        // Taller than wide: cut across the rows.
        let tall = OccupancyGrid::new([0.0, 0.0], 0.1, 4, 12, Cell::Free);
        let x = ctx(&tall, &cfg, &[(0, 0), (3, 11)], 0);
        let h = x.halves(all(4, 12));
        assert!(h.iter().all(|w| w.r1 <= 6 || w.r0 >= 6), "{h:?}");
    }

    proptest! {
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(9), cases: 64, ..ProptestConfig::default() })]
        /// Every occupied cell of an area lies in exactly one half (or in the one window
        /// shrinking leaves), and the constant cover holds exactly the occupied cells, each once.
        #[test]
        fn every_occupied_cell_lies_in_exactly_one_window(
            cells in proptest::collection::vec((0usize..24, 0usize..16), 1..40),
            margin in 0usize..3,
        ) {
            let g = OccupancyGrid::new([0.0, 0.0], 0.1, 24, 16, Cell::Free);
            let cfg = BarrierConfig::default();
            let x = ctx(&g, &cfg, &cells, margin);
            let area = x.shrink(all(24, 16)).unwrap();
            let halves = x.halves(area);
            let inside = |w: &Rect, (c, r): (usize, usize)| c >= w.c0 && c < w.c1 && r >= w.r0 && r < w.r1;
            for &p in &cells {
                prop_assert!(inside(&area, p));
                prop_assert_eq!(halves.iter().filter(|w| inside(w, p)).count(), 1, "{:?} in {:?}", p, halves);
            }
            let cover = x.cover(area);
            let mut covered = vec![0u32; 24 * 16];
            for leaf in &cover {
                let w = leaf.barrier.window;
                for r in 0..16 {
                    for c in 0..24 {
                        let q = g.cell_center(c, r);
                        if q[0] > w.min[0] && q[0] < w.max[0] && q[1] > w.min[1] && q[1] < w.max[1] {
                            covered[r * 24 + c] += 1;
                        }
                    }
                }
            }
            for r in 0..16 {
                for c in 0..24 {
                    let want = u32::from(cells.contains(&(c, r)));
                    prop_assert_eq!(covered[r * 24 + c], want, "cell ({}, {})", c, r);
                }
            }
        }
    }
}
