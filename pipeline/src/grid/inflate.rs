//! Inflation by an exact Euclidean distance transform (Felzenszwalb and Huttenlocher's
//! separable lower-envelope algorithm, linear in the cells).
//!
//! Distances are between cell *squares*, not centres: a free cell is kept only if every point
//! of it is at least `radius` from every point of every blocked cell. The square-to-square
//! distance for an offset of (dx, dy) cells is `res * hypot(max(|dx| - 1, 0), max(|dy| - 1, 0))`,
//! which is the centre distance to the blocked set grown by one cell in each direction (3x3):
//! so the transform runs on that grown set. Cells off the map count as blocked when asked.

use super::{Cell, OccupancyGrid};

/// Squared distance (in cells, between centres) from each cell to the nearest `true` cell;
/// `f64::INFINITY` where there is none.
pub fn squared_distance(blocked: &[bool], w: usize, h: usize) -> Vec<f64> {
    let mut d: Vec<f64> = blocked
        .iter()
        .map(|&b| if b { 0.0 } else { f64::INFINITY })
        .collect();
    let mut buf = vec![0.0; w.max(h)];
    let mut out = vec![0.0; w.max(h)];
    let mut v = vec![0usize; w.max(h)];
    let mut z = vec![0.0; w.max(h) + 1];
    for row in 0..h {
        buf[..w].copy_from_slice(&d[row * w..(row + 1) * w]);
        dt_1d(&buf[..w], &mut out[..w], &mut v, &mut z);
        d[row * w..(row + 1) * w].copy_from_slice(&out[..w]);
    }
    for col in 0..w {
        for row in 0..h {
            buf[row] = d[row * w + col];
        }
        dt_1d(&buf[..h], &mut out[..h], &mut v, &mut z);
        for row in 0..h {
            d[row * w + col] = out[row];
        }
    }
    d
}

/// The 1-D transform `out[q] = min_p (q - p)^2 + f[p]`.
fn dt_1d(f: &[f64], out: &mut [f64], v: &mut [usize], z: &mut [f64]) {
    let n = f.len();
    let Some(first) = f.iter().position(|x| x.is_finite()) else {
        out.fill(f64::INFINITY);
        return;
    };
    let mut k = 0;
    v[0] = first;
    z[0] = f64::NEG_INFINITY;
    z[1] = f64::INFINITY;
    for q in first + 1..n {
        if !f[q].is_finite() {
            continue;
        }
        loop {
            let p = v[k];
            let s =
                ((f[q] + (q * q) as f64) - (f[p] + (p * p) as f64)) / (2.0 * (q as f64 - p as f64));
            if s <= z[k] && k > 0 {
                k -= 1;
                continue;
            }
            if s <= z[k] {
                // k == 0 and the new parabola dominates from -inf: replace it.
                v[0] = q;
                z[1] = f64::INFINITY;
                break;
            }
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f64::INFINITY;
            break;
        }
    }
    let mut k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f64 {
            k += 1;
        }
        let p = v[k];
        *o = (q as f64 - p as f64).powi(2) + f[p];
    }
}

/// Distance in metres from every point of each cell to the nearest point of a blocked cell
/// (0 for blocked cells and their neighbours); with `off_map_blocked`, the map's outside counts.
pub fn clearance_m(
    blocked: &[bool],
    w: usize,
    h: usize,
    res: f64,
    off_map_blocked: bool,
) -> Vec<f64> {
    // Pad by one ring (the outside) when it counts; grow the blocked set by one cell.
    let pad = usize::from(off_map_blocked);
    let (pw, ph) = (w + 2 * pad, h + 2 * pad);
    let mut grown = vec![false; pw * ph];
    let at = |c: usize, r: usize| -> bool {
        if c < pad || r < pad || c >= w + pad || r >= h + pad {
            return off_map_blocked;
        }
        blocked[(r - pad) * w + (c - pad)]
    };
    for r in 0..ph {
        for c in 0..pw {
            if at(c, r) {
                for (dc, dr) in [
                    (-1i64, -1i64),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (0, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    let (cc, rr) = (c as i64 + dc, r as i64 + dr);
                    if cc >= 0 && rr >= 0 && (cc as usize) < pw && (rr as usize) < ph {
                        grown[rr as usize * pw + cc as usize] = true;
                    }
                }
            }
        }
    }
    let d2 = squared_distance(&grown, pw, ph);
    let mut out = vec![0.0; w * h];
    for r in 0..h {
        for c in 0..w {
            out[r * w + c] = d2[(r + pad) * pw + c + pad].sqrt() * res;
        }
    }
    out
}

/// Cells whose square lies closer than `r_m` to the square of a blocked cell: the same as
/// `clearance_m(blocked, w, h, res, false)[i] < r_m`, for a radius of a few cells in time
/// proportional to it rather than by a whole distance transform.
pub fn within_m(blocked: &[bool], w: usize, h: usize, res: f64, r_m: f64) -> Vec<bool> {
    let mut out = vec![false; w * h];
    if !(r_m > 0.0 && res > 0.0) || blocked.len() != w * h {
        return out;
    }
    // Offsets beyond `k` cells leave a gap of at least k - 1 cells >= r_m / res.
    let k = ((r_m / res).ceil() as usize + 1).min(w.max(h));
    if k > 16 {
        // Past a few cells the distance transform is cheaper than scanning 2k + 1 rows.
        return clearance_m(blocked, w, h, res, false)
            .iter()
            .map(|&d| d < r_m)
            .collect();
    }
    // Per row, the column distance to the nearest blocked cell (capped past k).
    let far = k + 1;
    let mut across = vec![far; w * h];
    for r in 0..h {
        let row = &blocked[r * w..(r + 1) * w];
        let d = &mut across[r * w..(r + 1) * w];
        let mut last = None;
        for c in 0..w {
            if row[c] {
                last = Some(c);
            }
            if let Some(l) = last {
                d[c] = (c - l).min(far);
            }
        }
        last = None;
        for c in (0..w).rev() {
            if row[c] {
                last = Some(c);
            }
            if let Some(l) = last {
                d[c] = d[c].min(l - c);
            }
        }
    }
    // The gap between two squares `d` cells apart, squared in cells, as `clearance_m` has it.
    let gap2 = |cells: usize| cells.saturating_sub(1).pow(2);
    for r in 0..h {
        for dr in 0..=k.min(h) {
            let gy = gap2(dr);
            for rr in [
                r.checked_sub(dr),
                (dr > 0).then_some(r + dr).filter(|&x| x < h),
            ]
            .into_iter()
            .flatten()
            {
                for c in 0..w {
                    let dc = across[rr * w + c];
                    if dc <= k && ((gap2(dc) + gy) as f64).sqrt() * res < r_m {
                        out[r * w + c] = true;
                    }
                }
            }
        }
    }
    out
}

/// The grids the later stages check against.
#[derive(Debug, Clone, PartialEq)]
pub struct Inflated {
    pub radius_m: f64,
    /// Occupied, or closer than `radius_m` to an occupied cell (unknown space not counted).
    pub occupied: Vec<bool>,
    /// Known free and at least `radius_m` from every occupied, unknown or off-map cell.
    pub traversable: Vec<bool>,
    /// Clearance of each cell to occupied cells only (metres).
    pub clearance_to_occupied_m: Vec<f64>,
    /// Clearance of each cell to occupied, unknown and off-map cells (metres).
    pub clearance_to_blocked_m: Vec<f64>,
}

/// Inflates the occupied cells, and for traversability the unknown ones and the outside too.
pub fn inflate(grid: &OccupancyGrid, radius_m: f64) -> Inflated {
    let (w, h, res) = (grid.width, grid.height, grid.resolution_m);
    let occ: Vec<bool> = grid.cells.iter().map(|&c| c == Cell::Occupied).collect();
    let not_free: Vec<bool> = grid.cells.iter().map(|&c| c != Cell::Free).collect();
    let clearance_to_occupied_m = clearance_m(&occ, w, h, res, false);
    let clear_all = clearance_m(&not_free, w, h, res, true);
    Inflated {
        radius_m,
        occupied: clearance_to_occupied_m
            .iter()
            .zip(&occ)
            .map(|(&d, &o)| o || d < radius_m)
            .collect(),
        traversable: clear_all
            .iter()
            .zip(&grid.cells)
            .map(|(&d, &c)| c == Cell::Free && d >= radius_m)
            .collect(),
        clearance_to_occupied_m,
        clearance_to_blocked_m: clear_all,
    }
}

/// [`inflate`] with both clearances capped at `cap_m` (at least the radius): what a live map
/// keeps, so that [`inflate_update`] can bring it up to date near what changed.
pub fn inflate_capped(grid: &OccupancyGrid, radius_m: f64, cap_m: f64) -> Inflated {
    let mut i = inflate(grid, radius_m);
    for d in i
        .clearance_to_occupied_m
        .iter_mut()
        .chain(i.clearance_to_blocked_m.iter_mut())
    {
        *d = d.min(cap_m);
    }
    i
}

/// `prev`, made by [`inflate_capped`] of `prev_grid` (the same shape as `grid`), brought up to
/// `grid`: the same as `inflate_capped(grid, ..)`, but the distance transforms run only over
/// the cells within `cap_m` of a changed cell (and as far again around them, where their
/// nearest blocked cells can be). Capped clearances depend on nothing farther.
pub fn inflate_update(
    prev: &Inflated,
    prev_grid: &OccupancyGrid,
    grid: &OccupancyGrid,
    cap_m: f64,
) -> Inflated {
    let (w, h, res) = (grid.width, grid.height, grid.resolution_m);
    let r_m = prev.radius_m;
    if prev_grid.width != w || prev_grid.height != h || !(cap_m >= r_m) {
        return inflate_capped(grid, r_m, cap_m);
    }
    let mut bbox: Option<(usize, usize, usize, usize)> = None;
    for (i, (a, b)) in prev_grid.cells.iter().zip(&grid.cells).enumerate() {
        if a != b {
            let (c, r) = (i % w, i / w);
            bbox = Some(match bbox {
                None => (c, r, c + 1, r + 1),
                Some(b) => (b.0.min(c), b.1.min(r), b.2.max(c + 1), b.3.max(r + 1)),
            });
        }
    }
    let Some((c0, r0, c1, r1)) = bbox else {
        return prev.clone();
    };
    let k = (cap_m / res).ceil() as usize + 2;
    // Cells whose capped clearance may change, and the cells their nearest blocked cells lie in.
    let (a0, b0, a1, b1) = (
        c0.saturating_sub(k),
        r0.saturating_sub(k),
        (c1 + k).min(w),
        (r1 + k).min(h),
    );
    let (s0, t0, s1, t1) = (
        a0.saturating_sub(k),
        b0.saturating_sub(k),
        (a1 + k).min(w),
        (b1 + k).min(h),
    );
    let (sw, sh) = (s1 - s0, t1 - t0);
    let sub = |f: &dyn Fn(Cell) -> bool| -> Vec<bool> {
        (t0..t1)
            .flat_map(|r| grid.cells[r * w + s0..r * w + s1].iter().map(|&c| f(c)))
            .collect()
    };
    let occ = sub(&|c| c == Cell::Occupied);
    let not_free = sub(&|c| c != Cell::Free);
    let d_occ = clearance_m(&occ, sw, sh, res, false);
    // The sub-grid's outside counts as blocked: where it is the map's outside, rightly; where
    // it is not, it lies more than `cap_m` from every cell written back.
    let d_all = clearance_m(&not_free, sw, sh, res, true);
    let mut out = prev.clone();
    for r in b0..b1 {
        for c in a0..a1 {
            let (i, j) = (r * w + c, (r - t0) * sw + (c - s0));
            let (d, e) = (d_occ[j].min(cap_m), d_all[j].min(cap_m));
            out.clearance_to_occupied_m[i] = d;
            out.clearance_to_blocked_m[i] = e;
            out.occupied[i] = occ[j] || d < r_m;
            out.traversable[i] = grid.cells[i] == Cell::Free && e >= r_m;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn brute(blocked: &[bool], w: usize, h: usize) -> Vec<f64> {
        (0..w * h)
            .map(|i| {
                let (c, r) = ((i % w) as f64, (i / w) as f64);
                (0..w * h)
                    .filter(|&j| blocked[j])
                    .map(|j| ((j % w) as f64 - c).powi(2) + ((j / w) as f64 - r).powi(2))
                    .fold(f64::INFINITY, f64::min)
            })
            .collect()
    }

    proptest! {
        // Seeded, like every random choice here: a failure reproduces on every machine.
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        #[test]
        fn matches_brute_force(w in 1usize..14, h in 1usize..14, seed in proptest::collection::vec(0u8..10, 196)) {
            let blocked: Vec<bool> = (0..w * h).map(|i| seed[i] == 0).collect();
            prop_assert_eq!(squared_distance(&blocked, w, h), brute(&blocked, w, h));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(7), ..ProptestConfig::default() })]
        /// The incremental inflation is the capped inflation of the new grid, cell for cell.
        #[test]
        fn the_update_is_the_inflation_of_the_new_grid(w in 20usize..90, h in 20usize..90, seed in proptest::collection::vec(0u8..20, 8100), patch in (0usize..90, 0usize..90, 1usize..15, 1usize..15, 0u8..3)) {
            let cell = |v: u8| match v { 0 => Cell::Occupied, 1 => Cell::Unknown, _ => Cell::Free };
            let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, w, h, Cell::Free);
            for (i, c) in g.cells.iter_mut().enumerate() {
                *c = cell(seed[i].min(2));
            }
            let prev = inflate_capped(&g, 0.4, 0.6);
            let mut g2 = g.clone();
            let (pc, pr, pw, ph, k) = patch;
            for r in pr.min(h - 1)..(pr + ph).min(h) {
                for c in pc.min(w - 1)..(pc + pw).min(w) {
                    g2.set(c, r, cell(k));
                }
            }
            let up = inflate_update(&prev, &g, &g2, 0.6);
            let want = inflate_capped(&g2, 0.4, 0.6);
            prop_assert_eq!(up.occupied, want.occupied);
            prop_assert_eq!(up.traversable, want.traversable);
            prop_assert_eq!(up.clearance_to_occupied_m, want.clearance_to_occupied_m);
            prop_assert_eq!(up.clearance_to_blocked_m, want.clearance_to_blocked_m);
        }

        /// The bounded dilation agrees with the distance transform's threshold.
        #[test]
        fn within_matches_the_clearance(w in 1usize..40, h in 1usize..40, r_m in 0.01f64..1.5, seed in proptest::collection::vec(0u8..12, 1600)) {
            let blocked: Vec<bool> = (0..w * h).map(|i| seed[i] == 0).collect();
            let near: Vec<bool> = clearance_m(&blocked, w, h, 0.05, false).iter().map(|&d| d < r_m).collect();
            prop_assert_eq!(within_m(&blocked, w, h, 0.05, r_m), near);
        }
    }

    #[test]
    fn inflation_is_square_to_square() {
        // One occupied cell at (5, 5) of an 11 x 11 free map, res 0.1, radius 0.15: the cells
        // whose squares lie within 0.15 of its square are those within 2 in a plus shape and
        // the 3 x 3 block.
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.1, 11, 11, Cell::Free);
        g.set(5, 5, Cell::Occupied);
        let inf = inflate(&g, 0.15);
        let occ = |c: usize, r: usize| inf.occupied[r * 11 + c];
        assert!(occ(5, 5) && occ(4, 4) && occ(6, 6) && occ(5, 7) && occ(3, 5));
        // (7, 6): offset (2, 1) -> squares 0.1 apart: inside 0.15.
        assert!(occ(7, 6));
        // (7, 7): offset (2, 2) -> 0.141 apart: inside; (8, 5): 0.2 apart: outside.
        assert!(occ(7, 7) && !occ(8, 5));
        // The map's edge blocks traversal: the border ring and one more are not traversable.
        assert!(!inf.traversable[0] && !inf.traversable[11 + 1] && inf.traversable[2 * 11 + 2]);
    }
}

/// Where a point lies, for a start or a goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    OffMap,
    /// In a raw occupied cell.
    Obstacle,
    /// In an unknown cell.
    Unknown,
    /// Free, but within the inflation of an obstacle or of unknown space.
    Margin,
    Traversable,
}

impl Inflated {
    pub fn place(&self, grid: &OccupancyGrid, p: [f64; 2]) -> Place {
        let Some((c, r)) = grid.cell_of(p) else {
            return Place::OffMap;
        };
        let i = r * grid.width + c;
        match grid.cells[i] {
            Cell::Occupied => Place::Obstacle,
            Cell::Unknown => Place::Unknown,
            Cell::Free if self.traversable[i] => Place::Traversable,
            Cell::Free => Place::Margin,
        }
    }
}
