//! The evidence model: what one cell keeps and how it scores.
//!
//! A cell keeps its hits, floor returns, passes and whether the robot stood on it (`Stats`);
//! with `forget` each height voxel of its column keeps a score (`Voxel`): a hit adds
//! `FORGET_HIT` (capped at `FORGET_CAP`), a beam that passes within `FORGET_NEAR_M` of the
//! heights the voxel's hits spanned takes one away. Invariant: a voxel's score falls only by
//! a beam through where its hits were (a beam over a desk top at its voxel's bottom takes
//! nothing), so what no beam crosses again is kept, and a hit always beats a pass in the same
//! update.

use super::*;

#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Stats {
    pub(super) hits: u32,
    pub(super) ground: u32,
    pub(super) passes: u32,
    pub(super) footprint: bool,
    /// With ageing (`age`): when a hit last landed, and free evidence (a floor return, a
    /// pass), in `Clock` ticks (0: never).
    pub(super) hit_at: u32,
    pub(super) free_at: u32,
    /// The first free evidence after the last hit (`age::free_now`).
    pub(super) free_since: u32,
    /// A hit landed while the cell's free evidence was current and newer than its last hit:
    /// something moved in (`age_movers_s`).
    pub(super) mover: bool,
    /// A hit landed below the clearing height (`age::grounded_mover_gone`).
    pub(super) low_hit: bool,
}

/// How far a beam from `o` to `p` surely reached, with range noise `noise`: 3 sigma short of
/// `p` along it (`o` itself when the beam is shorter than that; `p` with no noise). A return
/// that noise pushed behind a solid's face (a wall's foot, read as floor) then frees only the
/// face's near side (3 sigma is 6 cm for a VLP-16; for a RealSense D430, 15 cm at 3.5 m and
/// 1.2 cm at 1 m).
pub(super) fn short_of(o: Labelled, p: Labelled, noise: RangeNoise) -> Labelled {
    if noise == RangeNoise::default() {
        return p;
    }
    let (dx, dy, dh) = (p.xy[0] - o.xy[0], p.xy[1] - o.xy[1], p.h - o.h);
    let r = (dx * dx + dy * dy + dh * dh).sqrt();
    if !(r > 0.0) {
        return o;
    }
    let s = (1.0 - 3.0 * noise.sigma(r) / r).max(0.0);
    Labelled {
        xy: [o.xy[0] + s * dx, o.xy[1] + s * dy],
        h: o.h + s * dh,
    }
}

/// `forget`: what a hit adds to its voxel's score, the score's cap (a pass takes 1 away).
pub(super) const FORGET_HIT: u8 = 3;
pub(super) const FORGET_CAP: u8 = 12;
/// `forget`: a beam lowers a voxel's score when it passes within this of the heights its hits
/// spanned. A LiDAR ring hits a person at one height; after they leave, the same ring crosses
/// where they stood at another height from anywhere else the robot stands, so an exact span
/// kept such hits for ever (a person's trail closed the way in 1 of 6 walks). The beams that
/// graze a desk top at a shallow angle, just over the noise of its hits, erase it: a walk
/// through lab_room mapped live kept a recall of 0.97 with an exact span, 0.89 at 1 cm and 0.85
/// at 2 cm (and a precision of 0.92, 0.94, 0.94).
pub(super) const FORGET_NEAR_M: f64 = 0.01;

/// One height voxel of a cell (`forget`): its score, and the heights its hits spanned while it
/// scored, in 1/255ths of the voxel from its bottom.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Voxel {
    pub(super) score: u8,
    pub(super) lo: u8,
    pub(super) hi: u8,
}

/// Heights in height voxels above the band's floor (`forget`): `(h - lo) per_m`, with `per_m`
/// one over the voxel's height (multiplied, not divided: beams take many).
#[derive(Debug, Clone, Copy)]
pub(super) struct VoxelScale {
    pub(super) lo: f64,
    pub(super) per_m: f64,
    /// `FORGET_NEAR_M` in voxels.
    pub(super) near: f64,
}

impl VoxelScale {
    pub(super) fn of(&self, h: f64) -> f64 {
        (h - self.lo) * self.per_m
    }
}

/// Where height `v` (in voxels, `VoxelScale`) lies in voxel `j`, in 1/255ths, clamped.
pub(super) fn in_voxel(v: f64, j: usize) -> u8 {
    ((v - j as f64) * 255.0).clamp(0.0, 255.0) as u8
}

/// A hit at height `v` (in voxels, `VoxelScale`) in `column`; the voxel it scored.
pub(super) fn hit(column: &mut [Voxel], v: f64) -> usize {
    let j = (floor_i(v).max(0) as usize).min(column.len() - 1);
    let q = in_voxel(v, j);
    let v = &mut column[j];
    if v.score == 0 {
        (v.lo, v.hi) = (q, q);
    } else {
        (v.lo, v.hi) = (v.lo.min(q), v.hi.max(q));
    }
    v.score = (v.score + FORGET_HIT).min(FORGET_CAP);
    j
}

/// Height voxel `j`'s bit in `Stats::scoring` (the voxels from 63 up share one).
pub(super) fn height_bit(j: usize) -> u64 {
    1 << j.min(63)
}

/// The bits of height voxels `first..=last` (`height_bit`).
pub(super) fn height_bits(first: usize, last: usize) -> u64 {
    let (a, b) = (first.min(63), last.min(63));
    (u64::MAX >> (63 - b)) & (u64::MAX << a)
}

/// The height voxels in which `column` scores (`height_bit`).
pub(super) fn scoring(column: &[Voxel]) -> u64 {
    column
        .iter()
        .enumerate()
        .filter(|(_, v)| v.score > 0)
        .fold(0, |bits, (j, _)| bits | height_bit(j))
}

/// A beam through `column` between heights `v0` and `v1` (in voxels, `VoxelScale`, whose
/// `near` it is given): each voxel it crosses where that voxel's hits were (within
/// `FORGET_NEAR_M`) loses a point. A beam through only the free part of a voxel (over a desk top
/// at its bottom) says nothing about the hits, and takes nothing. Whether a voxel's score fell
/// to 0.
pub(super) fn pass(column: &mut [Voxel], v0: f64, v1: f64, near: f64) -> bool {
    let (a, b) = (v0.min(v1), v0.max(v1));
    let (first, last) = (floor_i(a), floor_i(b));
    if last < 0 || first >= column.len() as i64 {
        return false;
    }
    let mut zeroed = false;
    for j in first.max(0) as usize..=(last as usize).min(column.len() - 1) {
        let v = &mut column[j];
        if v.score > 0 && in_voxel(a - near, j) <= v.hi && in_voxel(b + near, j) >= v.lo {
            v.score -= 1;
            zeroed |= v.score == 0;
        }
    }
    zeroed
}
