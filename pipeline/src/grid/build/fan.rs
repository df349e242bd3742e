//! The fan: a cloud's beams binned by direction from its origin (`FAN_BINS` of
//! `pseudo_angle`) and by slope (`SLOPE_BINS`), so that a scoring column finds the beams that
//! may cross it without looking at the others, and the slab geometry of a segment through a
//! square. Invariant: every beam that crosses a column at a height within its scoring voxels
//! is among those `Fan::bins` and `slopes` give for it (a superset; the exact test follows).

use super::*;

/// The reciprocal of a segment's direction `d`, per axis, for `inside` (`None` along an axis
/// the segment does not move on).
pub(super) fn reciprocal(d: [f64; 2]) -> [Option<f64>; 2] {
    d.map(|x| (x.abs() >= 1e-12).then(|| 1.0 / x))
}

/// The parameter interval `[s0, s1]` of the segment `o + s d` (s in [0, 1]) inside the square
/// `size` wide at `(i, j) * size` (slabs), with `inv = reciprocal(d)`; empty when `s0 > s1`.
pub(super) fn inside(o: [f64; 2], inv: [Option<f64>; 2], ij: [i64; 2], size: f64) -> (f64, f64) {
    let (mut s0, mut s1) = (0.0f64, 1.0f64);
    for axis in 0..2 {
        let Some(inv) = inv[axis] else { continue };
        let (a, b) = (ij[axis] as f64 * size, (ij[axis] + 1) as f64 * size);
        let (t0, t1) = ((a - o[axis]) * inv, (b - o[axis]) * inv);
        s0 = s0.max(t0.min(t1));
        s1 = s1.min(t0.max(t1));
    }
    (s0, s1)
}

/// `forget`: the directions from a cloud's origin are binned in this many bins of
/// `pseudo_angle`, so that a column finds the beams that may cross it among those of its
/// directions.
pub(super) const FAN_BINS: usize = 1024;
/// ... and each direction's beams in this many bins of slope (`slope_bin`).
pub(super) const SLOPE_BINS: usize = 32;

/// The bin of slope `s` (height per metre in the plane): even bins of `s / (0.25 + |s|)`, so
/// that a VLP-16's rings (slopes within +-0.27) take about one each; the first and last for
/// slopes beyond `f64` (and NaN the first).
pub(super) fn slope_bin(s: f64) -> usize {
    if s == f64::INFINITY {
        return SLOPE_BINS - 1;
    }
    let u = s / (0.25 + s.abs());
    (((u + 1.0) * (SLOPE_BINS / 2) as f64) as usize).min(SLOPE_BINS - 1)
}

/// The direction of `(dx, dy)` as a number in [0, 4) that grows with its angle
/// counter-clockwise from +x (0 along +x, 1 along +y, 2 along -x, 3 along -y), without a call
/// to `atan2`; NaN for (0, 0).
pub(super) fn pseudo_angle(dx: f64, dy: f64) -> f64 {
    let p = dy / (dx.abs() + dy.abs());
    if dx < 0.0 {
        2.0 - p
    } else if dy < 0.0 {
        4.0 + p
    } else {
        p
    }
}

/// The distance from `o` to the square `size` wide with its lower corner at `corner`.
pub(super) fn to_square(o: [f64; 2], corner: [f64; 2], size: f64) -> f64 {
    let dx = (corner[0] - o[0]).max(o[0] - corner[0] - size).max(0.0);
    let dy = (corner[1] - o[1]).max(o[1] - corner[1] - size).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

/// The distance from `o` to the farthest point of the square `size` wide at `corner`.
pub(super) fn across_square(o: [f64; 2], corner: [f64; 2], size: f64) -> f64 {
    let dx = (corner[0] - o[0])
        .abs()
        .max((corner[0] + size - o[0]).abs());
    let dy = (corner[1] - o[1])
        .abs()
        .max((corner[1] + size - o[1]).abs());
    (dx * dx + dy * dy).sqrt()
}

/// The slopes (height per metre in the plane) of the beams from height `h` that may be within
/// heights `[lo, hi]` somewhere between `near` and `far` from their origin in the plane.
pub(super) fn slopes(h: f64, [lo, hi]: [f64; 2], near: f64, far: f64) -> (f64, f64) {
    let (a, b) = (lo - h, hi - h);
    let min = if a > 0.0 {
        a / far
    } else if near > 0.0 {
        a / near
    } else {
        f64::NEG_INFINITY
    };
    let max = if b < 0.0 {
        b / far
    } else if near > 0.0 {
        b / near
    } else {
        f64::INFINITY
    };
    (min, max)
}

/// One beam of a `Fan`.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FanBeam {
    pub(super) inv: [Option<f64>; 2],
    pub(super) dh: f64,
    /// How far from the origin (in the plane) the beam is still within the columns' heights:
    /// no column farther away can lose a point to it.
    pub(super) reach: f64,
    /// The cell it ends in, which it does not forget.
    pub(super) end: (i64, i64),
}

/// `forget`: the beams of one cloud, binned by direction from its origin (`FAN_BINS`) and then
/// by slope (`SLOPE_BINS`). A column looks only at the directions its square spans, and in each
/// only at the beams whose slopes may take them through its heights.
#[derive(Debug, Clone, Default)]
pub(super) struct Fan {
    pub(super) beams: Vec<FanBeam>,
    /// The beams of direction `b` and slope bin `k` are `beams[start[i]..start[i + 1]]`, with
    /// `i = b * SLOPE_BINS + k`.
    pub(super) start: Vec<u32>,
    /// Per direction, the farthest `reach` of its beams.
    pub(super) reach: Vec<f64>,
}

/// `Fan::entry` of a beam that passes outside the columns' heights, or whose end is seen
/// first in another run (`Aimed::merge`): not binned.
pub(super) const UNBINNED: u32 = u32::MAX;

/// Where a fan's beams come from and what they may cross (`Fan::entry`).
#[derive(Debug, Clone, Copy)]
pub(super) struct FanFrame {
    pub(super) o: Labelled,
    /// The columns' heights (metres) with `pass`'s margin.
    pub(super) h_band: [f64; 2],
    pub(super) res: f64,
    /// One over `res`.
    pub(super) per_cell: f64,
}

impl Fan {
    /// The bin of the beam from `f.o` to `p` and the beam, as binned (`UNBINNED` when the
    /// beam passes outside the columns' heights: `pass` lowers nothing outside them).
    pub(super) fn entry(f: &FanFrame, p: &Labelled) -> (u32, FanBeam) {
        let (o, h_band, res, inv) = (f.o, f.h_band, f.res, f.per_cell);
        let (d, dh) = ([p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]], p.h - o.h);
        let length = (d[0] * d[0] + d[1] * d[1]).sqrt();
        // The part of the beam within the heights.
        let (sa, sb) = if dh.abs() < 1e-12 {
            if o.h < h_band[0] || o.h > h_band[1] {
                return (UNBINNED, FanBeam::default());
            }
            (0.0, 1.0)
        } else {
            let (t0, t1) = ((h_band[0] - o.h) / dh, (h_band[1] - o.h) / dh);
            (t0.min(t1).max(0.0), t0.max(t1).min(1.0))
        };
        if sa > sb || !(length > 0.0) {
            return (UNBINNED, FanBeam::default());
        }
        let bin = ((pseudo_angle(d[0], d[1]) * (FAN_BINS / 4) as f64) as usize).min(FAN_BINS - 1);
        let beam = FanBeam {
            inv: reciprocal(d),
            dh,
            reach: sb * length,
            end: (floor_div(p.xy[0], res, inv), floor_div(p.xy[1], res, inv)),
        };
        ((bin * SLOPE_BINS + slope_bin(dh / length)) as u32, beam)
    }

    /// The beams of `runs` (`Fan::entry`, in order; `UNBINNED` ones left out), binned.
    pub(super) fn place(&mut self, runs: [&[(u32, FanBeam)]; 2]) {
        const BINS: usize = FAN_BINS * SLOPE_BINS;
        let entries = || {
            runs.into_iter()
                .flatten()
                .filter(|(bin, _)| *bin != UNBINNED)
        };
        // Each bin's count at `start[bin + 2]`, so that the prefix sums leave at `start[bin + 1]`
        // where the bin begins: placing its beams there moves it to where it ends, which is
        // where the next bin begins.
        self.start.clear();
        self.start.resize(BINS + 2, 0);
        self.reach.clear();
        self.reach.resize(FAN_BINS, 0.0);
        let mut count = 0;
        for &(bin, beam) in entries() {
            self.start[bin as usize + 2] += 1;
            let direction = &mut self.reach[bin as usize / SLOPE_BINS];
            *direction = direction.max(beam.reach);
            count += 1;
        }
        for b in 2..BINS + 2 {
            self.start[b] += self.start[b - 1];
        }
        self.beams.clear();
        self.beams.resize(count, FanBeam::default());
        for &(bin, beam) in entries() {
            let at = &mut self.start[bin as usize + 1];
            self.beams[*at as usize] = beam;
            *at += 1;
        }
        self.start.pop();
    }

    /// The beams of slope bins `k0..=k1` of the direction whose first slope bin is `row`.
    pub(super) fn beams(&self, row: usize, k0: usize, k1: usize) -> &[FanBeam] {
        &self.beams[self.start[row + k0] as usize..self.start[row + k1 + 1] as usize]
    }

    /// The bins the square `size` wide at `corner` spans as seen from `o`, as a first bin and a
    /// count (wrapping round).
    pub(super) fn bins(&self, o: [f64; 2], corner: [f64; 2], size: f64) -> (usize, usize) {
        let pad = size * 1e-9;
        // (The square holds `o`: every direction.)
        let (x0, y0, x1, y1) = (
            corner[0] - o[0],
            corner[1] - o[1],
            corner[0] + size - o[0],
            corner[1] + size - o[1],
        );
        if x0 <= pad && x1 >= -pad && y0 <= pad && y1 >= -pad {
            return (0, FAN_BINS);
        }
        let centre = pseudo_angle((x0 + x1) / 2.0, (y0 + y1) / 2.0);
        // (Rounding apart, a beam through a corner has that corner's pseudo-angle.)
        const PAD: f64 = 1e-9;
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for (x, y) in [(x0, y0), (x1, y0), (x0, y1), (x1, y1)] {
            let mut a = pseudo_angle(x, y) - centre;
            if a > 2.0 {
                a -= 4.0;
            } else if a < -2.0 {
                a += 4.0;
            }
            (lo, hi) = (lo.min(a), hi.max(a));
        }
        let per = (FAN_BINS / 4) as f64;
        let first = floor_i((centre + lo - PAD) * per);
        let count = (floor_i((centre + hi + PAD) * per) - first + 1).min(FAN_BINS as i64);
        (first.rem_euclid(FAN_BINS as i64) as usize, count as usize)
    }

    /// The farthest reach of the beams in `bins` (`Fan::bins`).
    pub(super) fn farthest(&self, (first, count): (usize, usize)) -> f64 {
        (0..count)
            .map(|k| self.reach[(first + k) % FAN_BINS])
            .fold(0.0, f64::max)
    }
}
