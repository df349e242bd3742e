//! Accumulating labelled clouds into an occupancy grid.
//!
//! Evidence per cell: *hits* (a point whose height above the floor lies in the obstacle band,
//! within the sensor's marking range), *ground* (a floor return landed in it) and *passes*
//! (a beam crossed it below the clearing height, so nothing stands there up to that height: a
//! beam over a desk at 1.3 m says nothing about its top at 0.75 m). The robot's footprint along
//! its trajectory is free too. At the end a cell with at least `min_hits` hits is occupied (a
//! hit always beats a pass), a cell with any free evidence is free, the rest unknown.
//!
//! Cells are kept in 64 x 64 tiles created on demand, so memory follows the area seen, not the
//! number of points, and the extents come from the data unless the config fixes them.

use std::collections::{HashMap, HashSet};

use foldhash::fast::FixedState;

use super::trace::{floor_i, for_each_cell, key3};
use super::{Cell, OccupancyGrid};
use crate::ground::{Labelled, Segmented};
use crate::ingest::RangeNoise;

#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct GridConfig {
    pub resolution_m: f64,
    /// Heights above the floor that are obstacles for Digit.
    pub band_m: [f64; 2],
    pub clearing_height_m: f64,
    pub min_hits: u32,
    /// Footprint cleared along the robot's trajectory.
    pub robot_radius_m: f64,
    /// Fixed extents `[[min_x, min_y], [max_x, max_y]]`; empty: from the data.
    pub extents: Option<[[f64; 2]; 2]>,
    /// Largest grid accepted (cells), so a stray point far away cannot exhaust memory.
    pub max_cells: usize,
    /// Evidence forgets, at its own height: in each cell, every height voxel of
    /// `forget_voxel_m` keeps a score that a hit raises by 3 (up to 12) and a beam passing
    /// through it within 1 cm of where its hits were lowers by 1 (one beam per end cell and
    /// height voxel per cloud: the beams of a sweep that end together cross the same cells; a
    /// beam through only the empty part of a voxel, over a desk top at its bottom, lowers
    /// nothing), and the cell's hits count while a voxel scores 3 or more. A point beyond its
    /// sensor's marking range marks nothing, but its beam clears (and forgets) up to that
    /// range. So a person who walked away is cleared once the sensors see through where they
    /// stood (a few sweeps), a surface hit again at every sweep outlasts the beams that graze
    /// it, and a desk top is never erased by the beams under it (other voxels). On for live
    /// maps; off by default, so that a recording of a still room keeps every hit ("a hit beats
    /// a pass").
    pub forget: bool,
    /// The height voxels of `forget` (m).
    pub forget_voxel_m: f64,
    /// A live map keeps evidence only within a square of this side centred where the robot
    /// first stood (unless `extents` fixes the map), so its memory is bounded by an area
    /// (at most (side / resolution)^2 cells, about 24 bytes each), not by how long it runs.
    pub live_extent_m: f64,
}

impl Default for GridConfig {
    fn default() -> Self {
        GridConfig {
            resolution_m: 0.05,
            band_m: [0.05, 1.8],
            clearing_height_m: 0.3,
            min_hits: 2,
            robot_radius_m: 0.25,
            extents: None,
            max_cells: 50_000_000,
            forget: false,
            forget_voxel_m: 0.1,
            live_extent_m: 100.0,
        }
    }
}

/// A grid that cannot be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GridError {
    #[error("no evidence at all: every point was filtered out")]
    NoEvidence,
    #[error(
        "the grid would be {width} x {height} cells ({:.0} x {:.0} m), more than max_cells {max_cells}: set grid.extents",
        *width as f64 * resolution_m,
        *height as f64 * resolution_m
    )]
    TooLarge {
        width: usize,
        height: usize,
        resolution_m: f64,
        max_cells: usize,
    },
}

#[derive(Debug, Clone, Copy, Default)]
struct Stats {
    hits: u32,
    ground: u32,
    passes: u32,
    footprint: bool,
    /// The cell's height column in `columns`, plus one; 0: none (`forget`).
    column: u32,
    /// `forget`: the height voxels (`height_bit`) in which the column scores, so that a beam
    /// skips a column that holds nothing at its heights without reading it.
    scoring: u64,
}

const TILE: i64 = 64;
/// Cells per side of a block: a block's 8 x 8 cells are one `u64` of `GridBuilder::column_bits`.
const BLOCK: i64 = 8;
const BLOCKS: usize = ((TILE / BLOCK) * (TILE / BLOCK)) as usize;

/// Where cell `(c, r)` is in its tile's `column_bits`: the block's index and the cell's bit.
fn column_bit(c: i64, r: i64) -> (usize, u64) {
    let (tc, tr) = (c.rem_euclid(TILE), r.rem_euclid(TILE));
    let block = (tr / BLOCK) * (TILE / BLOCK) + tc / BLOCK;
    (block as usize, 1 << ((tr % BLOCK) * BLOCK + tc % BLOCK))
}

/// The reciprocal of a segment's direction `d`, per axis, for `inside` (`None` along an axis
/// the segment does not move on).
fn reciprocal(d: [f64; 2]) -> [Option<f64>; 2] {
    d.map(|x| (x.abs() >= 1e-12).then(|| 1.0 / x))
}

/// The parameter interval `[s0, s1]` of the segment `o + s d` (s in [0, 1]) inside the square
/// `size` wide at `(i, j) * size` (slabs), with `inv = reciprocal(d)`; empty when `s0 > s1`.
fn inside(o: [f64; 2], inv: [Option<f64>; 2], ij: [i64; 2], size: f64) -> (f64, f64) {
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

/// Which of the cells `cells` of an 8 x 8 block (`column_bit`'s bits) a segment inside the
/// block may touch: in each row the segment spans, the columns between its ends in that row,
/// widened by a little so that rounding never loses a cell (the caller tests each cell exactly
/// with `inside`). `a` and `b` are the segment's ends in cells from the block's corner; `du_dv`
/// is its slope (columns per row), `None` when it is level.
fn beam_mask(cells: u64, a: [f64; 2], b: [f64; 2], du_dv: Option<f64>) -> u64 {
    const PAD: f64 = 1e-6;
    let (vlo, vhi) = (a[1].min(b[1]), a[1].max(b[1]));
    let (ulo, uhi) = (a[0].min(b[0]), a[0].max(b[0]));
    let cell = |x: f64| floor_i(x).clamp(0, BLOCK - 1);
    let (j0, j1) = (cell(vlo - PAD), cell(vhi + PAD));
    let columns = |i0: i64, i1: i64| ((1u64 << (i1 - i0 + 1)) - 1) << i0;
    let mut mask = 0u64;
    for j in j0..=j1 {
        // The segment's columns between heights j and j + 1 (within its ends).
        let (x, y) = match du_dv {
            Some(k) => {
                let u = |v: f64| a[0] + (v.clamp(vlo, vhi) - a[1]) * k;
                let (x, y) = (u(j as f64 - PAD), u(j as f64 + 1.0 + PAD));
                (x.min(y), x.max(y))
            }
            None => (ulo, uhi),
        };
        mask |= columns(cell(x - PAD), cell(y + PAD)) << (j * BLOCK);
    }
    cells & mask
}

/// How far a beam from `o` to `p` surely reached, with range noise `noise`: 3 sigma short of
/// `p` along it (`o` itself when the beam is shorter than that; `p` with no noise). A return
/// that noise pushed behind a solid's face (a wall's foot, read as floor) then frees only the
/// face's near side (3 sigma is 6 cm for a VLP-16; for a RealSense D430, 15 cm at 3.5 m and
/// 1.2 cm at 1 m).
fn short_of(o: Labelled, p: Labelled, noise: RangeNoise) -> Labelled {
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
const FORGET_HIT: u8 = 3;
const FORGET_CAP: u8 = 12;
/// `forget`: a beam lowers a voxel's score when it passes within this of the heights its hits
/// spanned. A LiDAR ring hits a person at one height; after they leave, the same ring crosses
/// where they stood at another height from anywhere else the robot stands, so an exact span
/// kept such hits for ever (a person's trail closed the way in 1 of 6 walks). The beams that
/// graze a desk top at a shallow angle, just over the noise of its hits, erase it: a walk
/// through lab_room mapped live kept a recall of 0.97 with an exact span, 0.89 at 1 cm and 0.85
/// at 2 cm (and a precision of 0.92, 0.94, 0.94).
const FORGET_NEAR_M: f64 = 0.01;

/// One height voxel of a cell (`forget`): its score, and the heights its hits spanned while it
/// scored, in 1/255ths of the voxel from its bottom.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Voxel {
    score: u8,
    lo: u8,
    hi: u8,
}

/// Heights in height voxels above the band's floor (`forget`): `(h - lo) per_m`, with `per_m`
/// one over the voxel's height (multiplied, not divided: beams take many).
#[derive(Debug, Clone, Copy)]
struct VoxelScale {
    lo: f64,
    per_m: f64,
    /// `FORGET_NEAR_M` in voxels.
    near: f64,
}

impl VoxelScale {
    fn of(&self, h: f64) -> f64 {
        (h - self.lo) * self.per_m
    }
}

/// Where height `v` (in voxels, `VoxelScale`) lies in voxel `j`, in 1/255ths, clamped.
fn in_voxel(v: f64, j: usize) -> u8 {
    ((v - j as f64) * 255.0).clamp(0.0, 255.0) as u8
}

/// A hit at height `v` (in voxels, `VoxelScale`) in `column`; the voxel it scored.
fn hit(column: &mut [Voxel], v: f64) -> usize {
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

/// Height voxel `j`'s bit in `GridBuilder::block_heights` (the voxels from 63 up share one).
fn height_bit(j: usize) -> u64 {
    1 << j.min(63)
}

/// The bits of height voxels `first..=last` (`height_bit`).
fn height_bits(first: usize, last: usize) -> u64 {
    let (a, b) = (first.min(63), last.min(63));
    (u64::MAX >> (63 - b)) & (u64::MAX << a)
}

/// The height voxels in which `column` scores (`height_bit`).
fn scoring(column: &[Voxel]) -> u64 {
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
fn pass(column: &mut [Voxel], v0: f64, v1: f64, near: f64) -> bool {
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

/// Accumulates evidence; `finish` turns it into a grid.
#[derive(Debug, Clone)]
pub struct GridBuilder {
    pub cfg: GridConfig,
    tiles: Vec<Box<[Stats]>>,
    /// Per tile, which of its cells hold a height column that scores (`forget`), a `u64` per
    /// 8 x 8 block: compact, so a beam skips the blocks and cells without one at the cost of a
    /// bit test. A column forgotten to nothing loses its bit until its next hit, so the walk's
    /// cost follows what is there now, not all that ever was.
    column_bits: Vec<[u64; BLOCKS]>,
    /// Per tile and block, the height voxels (`height_bit`) in which a column of the block may
    /// score: every voxel that does is set (a voxel forgotten to nothing may stay set until its
    /// column is emptied), so a beam that crosses a block only at other heights skips it.
    block_heights: Vec<[u64; BLOCKS]>,
    tile_index: HashMap<(i64, i64), usize, FixedState>,
    /// The tile used last: beams and clouds stay in one tile for many cells in a row.
    last: Option<((i64, i64), usize)>,
    pub ground_points: usize,
    pub obstacle_points: usize,
    /// One obstacle point per 0.1 m voxel (x, y, height above the floor), for the Foxglove
    /// scene; bounded by the voxels the band holds.
    pub obstacle_sample: Vec<[f32; 3]>,
    voxels: HashSet<u64, FixedState>,
    /// With `forget`: for each cell with hits, the score of each height voxel of the band,
    /// `voxel_count()` scores a cell, one after the other.
    columns: Vec<Voxel>,
    /// Evidence outside is ignored (`bound`).
    bound: Option<[[f64; 2]; 2]>,
    /// With `forget`: the beam ends (cell, height voxel) of the cloud being added.
    beam_ends: HashSet<u64, FixedState>,
}

/// The decimation voxel of `obstacle_sample` (metres).
const SAMPLE_VOXEL_M: f64 = 0.1;

impl GridBuilder {
    pub fn new(cfg: GridConfig) -> Self {
        GridBuilder {
            cfg,
            tiles: Vec::new(),
            column_bits: Vec::new(),
            block_heights: Vec::new(),
            tile_index: HashMap::default(),
            last: None,
            ground_points: 0,
            obstacle_points: 0,
            obstacle_sample: Vec::new(),
            voxels: Default::default(),
            columns: Vec::new(),
            beam_ends: HashSet::default(),
            bound: None,
        }
    }

    /// The height voxel of `h` (above the band's floor), with `forget`.
    fn voxel(&self, h: f64) -> usize {
        floor_i((h - self.cfg.band_m[0]) / self.cfg.forget_voxel_m).max(0) as usize
    }

    fn voxel_count(&self) -> usize {
        self.voxel(self.cfg.band_m[1]) + 1
    }

    fn scale(&self) -> VoxelScale {
        let per_m = 1.0 / self.cfg.forget_voxel_m;
        VoxelScale {
            lo: self.cfg.band_m[0],
            per_m,
            near: FORGET_NEAR_M * per_m,
        }
    }

    fn cell(&mut self, c: i64, r: i64) -> &mut Stats {
        let key = (c.div_euclid(TILE), r.div_euclid(TILE));
        let t = match self.last {
            Some((k, t)) if k == key => t,
            _ => {
                let n = self.tiles.len();
                let t = *self.tile_index.entry(key).or_insert(n);
                if t == n {
                    self.tiles
                        .push(vec![Stats::default(); (TILE * TILE) as usize].into_boxed_slice());
                    self.column_bits.push([0; BLOCKS]);
                    self.block_heights.push([0; BLOCKS]);
                }
                self.last = Some((key, t));
                t
            }
        };
        &mut self.tiles[t][(r.rem_euclid(TILE) * TILE + c.rem_euclid(TILE)) as usize]
    }

    fn index(&self, p: [f64; 2]) -> (i64, i64) {
        let res = self.cfg.resolution_m;
        (floor_i(p[0] / res), floor_i(p[1] / res))
    }

    fn in_extents(&self, p: [f64; 2]) -> bool {
        let within = |[lo, hi]: [[f64; 2]; 2]| {
            p[0] >= lo[0] && p[1] >= lo[1] && p[0] < hi[0] && p[1] < hi[1]
        };
        self.cfg.extents.is_none_or(within) && self.bound.is_none_or(within)
    }

    /// Keeps evidence only within `[lo, hi]` from now on, without fixing the grid's extents
    /// (`finish` still gives the cells seen).
    pub fn bound(&mut self, area: [[f64; 2]; 2]) {
        self.bound = Some(area);
    }

    /// Adds one labelled cloud.
    pub fn add(&mut self, seg: &Segmented) {
        self.beam_ends.clear();
        // The sensor's range (`[ingest]`, per kind or per topic), in the plane of the map.
        let range = seg.max_range_m;
        let o = seg.origin;
        let near = |p: &Labelled| {
            let (dx, dy) = (p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]);
            dx * dx + dy * dy <= range * range
        };
        let noise = seg.noise;
        for p in &seg.ground {
            if !near(p) {
                self.clear_to_range(o, p, range);
                continue;
            }
            if !self.in_extents(p.xy) {
                continue;
            }
            self.ground_points += 1;
            // The floor is seen free where the beam is sure to have reached, if it is still
            // under the clearing height there (as a pass must be): 3 sigma nearer the sensor
            // it has risen, by 2 cm for a VLP-16's floor returns 4 m out.
            let q = short_of(o, *p, noise);
            self.clear_beam(o, q);
            if q.h < self.cfg.clearing_height_m {
                let (c, r) = self.index(q.xy);
                self.cell(c, r).ground += 1;
            }
        }
        let [lo, hi] = self.cfg.band_m;
        for p in &seg.rest {
            if !near(p) {
                self.clear_to_range(o, p, range);
                continue;
            }
            if !self.in_extents(p.xy) {
                continue;
            }
            self.clear_beam(o, short_of(o, *p, noise));
            if p.h >= lo && p.h <= hi {
                self.obstacle_points += 1;
                let (c, r) = self.index(p.xy);
                self.cell(c, r).hits += 1;
                if self.cfg.forget {
                    let n = self.voxel_count();
                    let k = match self.cell(c, r).column {
                        0 => {
                            let k = self.columns.len() / n;
                            self.columns
                                .resize(self.columns.len() + n, Voxel::default());
                            self.cell(c, r).column = k as u32 + 1;
                            k
                        }
                        k => k as usize - 1,
                    };
                    let v = self.scale().of(p.h);
                    let j = hit(&mut self.columns[k * n..(k + 1) * n], v);
                    self.cell(c, r).scoring |= height_bit(j);
                    if let Some((_, t)) = self.last {
                        let (block, bit) = column_bit(c, r);
                        self.column_bits[t][block] |= bit;
                        self.block_heights[t][block] |= height_bit(j);
                    }
                }
                let v = |x: f64| floor_i(x / SAMPLE_VOXEL_M);
                // (A point beyond `key3`, 800 km out, is not sampled.)
                if key3(v(p.xy[0]), v(p.xy[1]), v(p.h)).is_some_and(|k| self.voxels.insert(k)) {
                    self.obstacle_sample
                        .push([p.xy[0] as f32, p.xy[1] as f32, p.h as f32]);
                }
            }
        }
    }

    /// With `forget` (live maps), the beam from `o` to `p`, a point beyond `range`, marks
    /// nothing but still clears what it crosses up to the range: a depth camera looking past
    /// its marking range through where a person stood is what forgets them at those heights.
    fn clear_to_range(&mut self, o: Labelled, p: &Labelled, range: f64) {
        let d = (p.xy[0] - o.xy[0]).hypot(p.xy[1] - o.xy[1]);
        if !self.cfg.forget || !(d > range) {
            return;
        }
        let s = range / d;
        let q = Labelled {
            xy: [
                o.xy[0] + s * (p.xy[0] - o.xy[0]),
                o.xy[1] + s * (p.xy[1] - o.xy[1]),
            ],
            h: o.h + s * (p.h - o.h),
        };
        if self.in_extents(q.xy) {
            self.clear_beam(o, q);
        }
    }

    /// The height voxels in which the columns of block `block` of tile `t` score.
    fn heights_of(&self, t: usize, block: usize) -> u64 {
        let (bx, by) = (
            (block as i64 % (TILE / BLOCK)) * BLOCK,
            (block as i64 / (TILE / BLOCK)) * BLOCK,
        );
        let mut cells = self.column_bits[t][block];
        let mut out = 0;
        while cells != 0 {
            let i = i64::from(cells.trailing_zeros() as u8);
            cells &= cells - 1;
            out |= self.tiles[t][((by + i / BLOCK) * TILE + bx + i % BLOCK) as usize].scoring;
        }
        out
    }

    /// Lowers, in every cell the beam crosses before its end, the scores of the height voxels
    /// it passes through (`forget`). Only the part of the beam within the columns' heights is
    /// walked, block by block; a block is looked into only if it holds a height column that
    /// scores at the heights the beam crosses it at (most of a beam crosses none), and then
    /// only its cells the beam may touch that hold one, each tested exactly.
    fn forget_beam(&mut self, o: Labelled, p: Labelled) {
        let res = self.cfg.resolution_m;
        let block_m = res * BLOCK as f64;
        let end = self.index(p.xy);
        let (d, dh) = ([p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]], p.h - o.h);
        let (scale, n) = (self.scale(), self.voxel_count());
        let (tiles, bits, heights, index, columns) = (
            &mut self.tiles,
            &self.column_bits,
            &self.block_heights,
            &self.tile_index,
            &mut self.columns,
        );
        // Only where the beam is within the columns' heights can it lower a score (`pass`
        // clamps to them, with `FORGET_NEAR_M`): upward LiDAR rings leave them.
        let (lo, vox) = (scale.lo, self.cfg.forget_voxel_m);
        let (h_lo, h_hi) = (
            lo - 2.0 * FORGET_NEAR_M,
            lo + n as f64 * vox + 2.0 * FORGET_NEAR_M,
        );
        let (sa, sb) = if dh.abs() < 1e-12 {
            if o.h < h_lo || o.h > h_hi {
                return;
            }
            (0.0, 1.0)
        } else {
            let (t0, t1) = ((h_lo - o.h) / dh, (h_hi - o.h) / dh);
            (t0.min(t1).max(0.0), t0.max(t1).min(1.0))
        };
        if sa > sb {
            return;
        }
        let inv = reciprocal(d);
        let at = |s: f64| [o.xy[0] + s * d[0], o.xy[1] + s * d[1]];
        // The beam's height at s, in voxels.
        let height = |s: f64| scale.of(o.h + s * dh);
        // The height voxels the beam may lower between s0 and s1 (`pass`, with its margin).
        let near = |s0: f64, s1: f64| {
            let (a, b) = (height(s0), height(s1));
            let voxel = |v: f64| floor_i(v).clamp(0, n as i64 - 1) as usize;
            height_bits(voxel(a.min(b) - scale.near), voxel(a.max(b) + scale.near))
        };
        // The beam in cells, for `beam_mask`.
        let (oc, dc) = ([o.xy[0] / res, o.xy[1] / res], [d[0] / res, d[1] / res]);
        let du_dv = (dc[1].abs() >= 1e-9).then(|| dc[0] / dc[1]);
        // The columns this beam forgot to nothing: (tile, block, bit).
        let mut emptied: Vec<(usize, usize, u64)> = Vec::new();
        // The tile looked up last (a beam stays in one for many blocks); no tile is made here.
        let mut last: Option<((i64, i64), Option<usize>)> = None;
        for_each_cell(at(sa), at(sb), [0.0, 0.0], block_m, |bc, br| {
            let key = (bc.div_euclid(TILE / BLOCK), br.div_euclid(TILE / BLOCK));
            let tile = match last {
                Some((k, t)) if k == key => t,
                _ => {
                    let t = index.get(&key).copied();
                    last = Some((key, t));
                    t
                }
            };
            let Some(t) = tile else { return };
            let block = column_bit(bc * BLOCK, br * BLOCK).0;
            let in_block = bits[t][block];
            if in_block == 0 {
                return;
            }
            let (s0, s1) = inside(o.xy, inv, [bc, br], block_m);
            let (s0, s1) = (s0.max(sa), s1.min(sb));
            if s0 > s1 {
                return;
            }
            let near_block = near(s0, s1);
            if heights[t][block] & near_block == 0 {
                return;
            }
            let corner = [(bc * BLOCK) as f64, (br * BLOCK) as f64];
            let local = |s: f64| [oc[0] + s * dc[0] - corner[0], oc[1] + s * dc[1] - corner[1]];
            let mut candidates = beam_mask(in_block, local(s0), local(s1), du_dv);
            while candidates != 0 {
                let bit = candidates & candidates.wrapping_neg();
                candidates ^= bit;
                let i = i64::from(bit.trailing_zeros() as u8);
                let (c, r) = (bc * BLOCK + i % BLOCK, br * BLOCK + i / BLOCK);
                let cell = &mut tiles[t][(r.rem_euclid(TILE) * TILE + c.rem_euclid(TILE)) as usize];
                // A column that scores at none of the heights the beam crosses its block at is
                // passed by without reading it.
                if (c, r) == end || cell.scoring & near_block == 0 {
                    continue;
                }
                // Where the beam is inside the cell's square, and its heights there.
                let (s0, s1) = inside(o.xy, inv, [c, r], res);
                if s0 > s1 {
                    continue;
                }
                let base = (cell.column as usize - 1) * n;
                if let Some(column) = columns.get_mut(base..base + n)
                    && pass(column, height(s0), height(s1), scale.near)
                {
                    cell.scoring = scoring(column);
                    if cell.scoring == 0 {
                        emptied.push((t, column_bit(c, r).0, bit));
                    }
                }
            }
        });
        for (t, block, bit) in emptied {
            self.column_bits[t][block] &= !bit;
            self.block_heights[t][block] = self.heights_of(t, block);
        }
    }

    /// Marks the cells a beam crosses below the clearing height (its end cell excluded).
    fn clear_beam(&mut self, o: Labelled, p: Labelled) {
        if self.cfg.forget {
            // One beam per end (cell and height voxel) per cloud: the beams of a sweep that end
            // together cross the same cells (a 0.2 degree step is 7 mm at 2 m). An end beyond
            // `key3` is walked alone.
            let (c, r) = self.index(p.xy);
            let end = key3(c, r, floor_i(p.h / self.cfg.forget_voxel_m));
            if end.is_none_or(|k| self.beam_ends.insert(k)) {
                self.forget_beam(o, p);
            }
        }
        let ch = self.cfg.clearing_height_m;
        // The beam's height at parameter s: o.h + s (p.h - o.h); keep the part below ch.
        let (s0, s1) = match (o.h < ch, p.h < ch) {
            (true, true) => (0.0, 1.0),
            (false, true) => ((o.h - ch) / (o.h - p.h), 1.0),
            (true, false) => (0.0, (ch - o.h) / (p.h - o.h)),
            (false, false) => return,
        };
        let at = |s: f64| {
            [
                o.xy[0] + s * (p.xy[0] - o.xy[0]),
                o.xy[1] + s * (p.xy[1] - o.xy[1]),
            ]
        };
        let end = self.index(p.xy);
        let (a, b) = (at(s0), at(s1));
        let res = self.cfg.resolution_m;
        for_each_cell(a, b, [0.0, 0.0], res, |c, r| {
            if (c, r) != end {
                self.cell(c, r).passes += 1;
            }
        });
    }

    /// Frees the cells the robot's disc at `xy` overlaps (whose square lies closer than the
    /// radius): the robot stood there, so where it stands again its clearance to cells not
    /// known free is at least its radius (`OccupancyGrid::clearance_at`). A hit still wins.
    pub fn add_footprint(&mut self, xy: [f64; 2]) {
        let res = self.cfg.resolution_m;
        let rad = self.cfg.robot_radius_m;
        let (c0, r0) = self.index([xy[0] - rad, xy[1] - rad]);
        let (c1, r1) = self.index([xy[0] + rad, xy[1] + rad]);
        for r in r0..=r1 {
            for c in c0..=c1 {
                let (lx, ly) = (c as f64 * res, r as f64 * res);
                let dx = (lx - xy[0]).max(xy[0] - (lx + res)).max(0.0);
                let dy = (ly - xy[1]).max(xy[1] - (ly + res)).max(0.0);
                let centre = [lx + res / 2.0, ly + res / 2.0];
                if dx.hypot(dy) < rad && self.in_extents(centre) {
                    self.cell(c, r).footprint = true;
                }
            }
        }
    }

    /// The grid: extents from the config, or the cells that saw evidence.
    pub fn finish(&self) -> Result<OccupancyGrid, GridError> {
        let res = self.cfg.resolution_m;
        let (c0, r0, c1, r1) = match self.cfg.extents {
            Some([lo, hi]) => {
                let (a, b) = (
                    self.index(lo),
                    self.index([hi[0] - res * 1e-9, hi[1] - res * 1e-9]),
                );
                (a.0, a.1, b.0, b.1)
            }
            None => {
                let mut b = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
                for (&(tc, tr), &t) in &self.tile_index {
                    for (i, s) in self.tiles[t].iter().enumerate() {
                        if s.hits > 0 || s.ground > 0 || s.passes > 0 || s.footprint {
                            let (c, r) = (tc * TILE + i as i64 % TILE, tr * TILE + i as i64 / TILE);
                            b = (b.0.min(c), b.1.min(r), b.2.max(c), b.3.max(r));
                        }
                    }
                }
                if b.0 > b.2 {
                    return Err(GridError::NoEvidence);
                }
                b
            }
        };
        let (w, h) = ((c1 - c0 + 1) as usize, (r1 - r0 + 1) as usize);
        if w.saturating_mul(h) > self.cfg.max_cells {
            return Err(GridError::TooLarge {
                width: w,
                height: h,
                resolution_m: res,
                max_cells: self.cfg.max_cells,
            });
        }
        let mut g =
            OccupancyGrid::new([c0 as f64 * res, r0 as f64 * res], res, w, h, Cell::Unknown);
        for (&(tc, tr), &t) in &self.tile_index {
            for (i, s) in self.tiles[t].iter().enumerate() {
                let (c, r) = (
                    tc * TILE + i as i64 % TILE - c0,
                    tr * TILE + i as i64 / TILE - r0,
                );
                if c < 0 || r < 0 || c >= w as i64 || r >= h as i64 {
                    continue;
                }
                let hits = match s.column {
                    0 => s.hits,
                    k => {
                        let n = self.voxel_count();
                        let base = (k as usize - 1) * n;
                        let scores = self.columns.get(base..base + n).unwrap_or(&[]);
                        if scores.iter().any(|v| v.score >= FORGET_HIT) {
                            s.hits
                        } else {
                            0
                        }
                    }
                };
                let cell = if hits >= self.cfg.min_hits {
                    Cell::Occupied
                } else if s.ground > 0 || s.passes > 0 || s.footprint {
                    Cell::Free
                } else {
                    Cell::Unknown
                };
                g.set(c as usize, r as usize, cell);
            }
        }
        Ok(g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ground::{Plane, PlaneSource};

    fn seg(origin: Labelled, ground: Vec<Labelled>, rest: Vec<Labelled>) -> Segmented {
        Segmented {
            topic: "/t".into(),
            max_range_m: 12.0,
            noise: Default::default(),
            origin,
            ground,
            rest,
            plane: Plane {
                normal: [0.0, 0.0, 1.0],
                offset: 0.0,
            },
            source: PlaneSource::Fitted,
            inliers: 0,
        }
    }

    fn l(x: f64, y: f64, h: f64) -> Labelled {
        Labelled { xy: [x, y], h }
    }

    fn cell(g: &OccupancyGrid, x: f64, y: f64) -> Cell {
        let (c, r) = g.cell_of([x, y]).unwrap();
        g.get(c, r)
    }

    /// `forget_beam` as it was first written: every cell of the beam, looked up one by one.
    fn forget_beam_cell_by_cell(b: &mut GridBuilder, o: Labelled, p: Labelled) {
        let res = b.cfg.resolution_m;
        let end = b.index(p.xy);
        let (d, dh) = ([p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]], p.h - o.h);
        let n = b.voxel_count();
        let mut visits = Vec::new();
        for_each_cell(o.xy, p.xy, [0.0, 0.0], res, |c, r| visits.push((c, r)));
        for (c, r) in visits {
            let key = (c.div_euclid(TILE), r.div_euclid(TILE));
            let Some(&t) = b.tile_index.get(&key) else {
                continue;
            };
            let k = b.tiles[t][(r.rem_euclid(TILE) * TILE + c.rem_euclid(TILE)) as usize].column;
            if (c, r) == end || k == 0 {
                continue;
            }
            // The beam's parameters inside the cell's square, by division (slabs).
            let (mut s0, mut s1) = (0.0f64, 1.0f64);
            for axis in 0..2 {
                if d[axis].abs() < 1e-12 {
                    continue;
                }
                let ij = [c, r][axis] as f64;
                let t0 = (ij * res - o.xy[axis]) / d[axis];
                let t1 = ((ij + 1.0) * res - o.xy[axis]) / d[axis];
                (s0, s1) = (s0.max(t0.min(t1)), s1.min(t0.max(t1)));
            }
            if s0 > s1 {
                continue;
            }
            let base = (k as usize - 1) * n;
            let scale = b.scale();
            let height = |s: f64| scale.of(o.h + s * dh);
            pass(
                &mut b.columns[base..base + n],
                height(s0),
                height(s1),
                scale.near,
            );
        }
    }

    /// A block whose one column is forgotten to nothing still forgets its others: which heights
    /// a block holds is worked out again from what its columns still score.
    #[test]
    fn a_block_keeps_forgetting_its_other_columns_after_one_is_emptied() {
        let cfg = GridConfig {
            forget: true,
            ..GridConfig::default()
        };
        let mut b = GridBuilder::new(cfg);
        // Two columns in one 0.4 m block: a hit at 1.0 m and one at 0.5 m.
        b.add(&seg(l(0.12, 0.12, 50.0), vec![], vec![l(0.12, 0.12, 1.0)]));
        b.add(&seg(l(0.32, 0.12, 50.0), vec![], vec![l(0.32, 0.12, 0.5)]));
        let mut reference = b.clone();
        // Three level beams at 1.0 m empty the first; then one at 0.5 m crosses both.
        let beams = [(1.0, 3), (0.5, 1)];
        for (h, times) in beams {
            for _ in 0..times {
                let (o, p) = (l(-3.0, 0.125, h), l(0.6, 0.125, h));
                b.forget_beam(o, p);
                forget_beam_cell_by_cell(&mut reference, o, p);
            }
        }
        assert_eq!(b.columns, reference.columns);
        let second = b.columns.iter().filter(|v| v.score > 0).count();
        assert_eq!(
            second, 1,
            "only the 0.5 m column still scores, lowered once"
        );
        assert!(b.columns.iter().any(|v| v.score == FORGET_HIT - 1));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(11), cases: 64, ..Default::default() })]
        /// Walking a beam block by block, and cell by cell only in blocks that hold a height
        /// column, lowers exactly the scores a walk of every cell lowers.
        #[test]
        fn the_block_walk_forgets_what_the_cell_walk_forgets(
            hits in proptest::collection::vec((-8.0f64..8.0, -8.0f64..8.0, 0.0f64..2.0), 1..60),
            beams in proptest::collection::vec((-9.0f64..9.0, -9.0f64..9.0, -0.5f64..3.5), 1..40),
            o in (-3.0f64..3.0, -3.0f64..3.0, 0.2f64..2.5),
        ) {
            let cfg = GridConfig { forget: true, ..GridConfig::default() };
            let mut b = GridBuilder::new(cfg);
            let origin = l(o.0, o.1, o.2);
            // Hits from far above (no beam of theirs crosses the band), so only columns appear.
            for &(x, y, h) in &hits {
                b.add(&seg(l(x, y, 50.0), vec![], vec![l(x, y, h)]));
            }
            let mut a = b.clone();
            // Twice: the second time on columns the first beams emptied and hits made again.
            for round in 0..2 {
                for &(x, y, h) in &beams {
                    a.forget_beam(origin, l(x, y, h));
                    forget_beam_cell_by_cell(&mut b, origin, l(x, y, h));
                }
                proptest::prop_assert_eq!(&a.columns, &b.columns);
                if round == 0 {
                    for &(x, y, h) in hits.iter().step_by(2) {
                        let hit = seg(l(x, y, 50.0), vec![], vec![l(x, y, h)]);
                        a.add(&hit);
                        b.add(&hit);
                    }
                }
            }
        }
    }

    #[test]
    fn hits_beat_passes_and_high_beams_clear_nothing() {
        let mut b = GridBuilder::new(GridConfig::default());
        // A low beam (a depth camera's, ending on the floor) crosses x 0..2 below 0.3 m.
        b.add(&seg(l(0.0, 0.02, 0.25), vec![l(2.0, 0.02, 0.0)], vec![]));
        // Two hits of a leg at x = 1.0: the cell is occupied although the beam crossed it.
        b.add(&seg(
            l(0.0, 3.0, 1.3),
            vec![],
            vec![l(1.02, 0.02, 0.2), l(1.03, 0.03, 0.1)],
        ));
        // A LiDAR beam at 1.3 m towards a wall point at 1.2 m says nothing below: no passes.
        b.add(&seg(
            l(0.0, 1.02, 1.3),
            vec![],
            vec![l(3.0, 1.02, 1.2), l(3.0, 1.03, 1.25)],
        ));
        let g = b.finish().unwrap();
        assert_eq!(cell(&g, 0.5, 0.02), Cell::Free);
        assert_eq!(cell(&g, 1.02, 0.02), Cell::Occupied);
        assert_eq!(cell(&g, 2.0, 0.02), Cell::Free, "ground return");
        assert_eq!(
            cell(&g, 1.5, 1.02),
            Cell::Unknown,
            "a high beam clears nothing"
        );
        assert_eq!(cell(&g, 3.0, 1.02), Cell::Occupied);
    }

    /// A wall's face at x = 0 seen from 6.5 m: its foot read as floor, pushed 6 cm behind the
    /// face by noise (3 sigma of a LiDAR's 2 cm), and a low return pushed 11 cm. Clearing up
    /// to the points frees the wall's second row of cells; clearing 3 sigma short of them
    /// frees only the room's side of the face.
    #[test]
    fn beams_clear_three_sigma_short_of_their_points() {
        let o = l(6.5, 0.525, 1.35);
        let face = |x: f64| (0..8).map(move |k| l(x, 0.525 + k as f64 * 0.002, 0.2));
        for (sigma_m, freed) in [(0.0, true), (0.02, false)] {
            let mut b = GridBuilder::new(GridConfig::default());
            let mut s = seg(o, vec![l(-0.06, 0.525, -0.02)], vec![l(-0.11, 0.525, 0.2)]);
            s.noise = RangeNoise {
                sigma_m,
                per_m2: 0.0,
            };
            // The face itself, hit often enough to be occupied.
            s.rest.extend(face(-0.01));
            b.add(&s);
            let g = b.finish().unwrap();
            assert_eq!(cell(&g, -0.025, 0.525), Cell::Occupied, "sigma {sigma_m}");
            assert_eq!(
                cell(&g, -0.075, 0.525) == Cell::Free,
                freed,
                "the wall's second row, sigma {sigma_m}"
            );
            assert_eq!(
                cell(&g, 0.5, 0.525),
                Cell::Free,
                "the room, sigma {sigma_m}"
            );
        }
    }

    /// A floor return moved 3 sigma nearer the sensor marks its cell free only where the beam
    /// is still under the clearing height: a noisy sensor close above the floor sees it steeply.
    #[test]
    fn a_floor_mark_moved_short_stays_under_the_clearing_height() {
        let o = l(0.0, 0.025, 1.0);
        for (sigma_m, free) in [(0.0, true), (0.01, true), (0.2, false)] {
            let mut b = GridBuilder::new(GridConfig {
                extents: Some([[-1.0, -1.0], [1.0, 1.0]]),
                ..GridConfig::default()
            });
            let mut s = seg(o, vec![l(0.5, 0.025, 0.0)], vec![]);
            s.noise = RangeNoise {
                sigma_m,
                per_m2: 0.0,
            };
            b.add(&s);
            // 0.6 m short, the beam is 0.54 m up: that cell is not seen free.
            let q = short_of(o, s.ground[0], s.noise);
            let g = b.finish().unwrap();
            assert_eq!(
                cell(&g, q.xy[0], q.xy[1]) == Cell::Free,
                free,
                "sigma {sigma_m}"
            );
        }
    }

    /// With `forget`, a beam whose point lies beyond the marking range marks nothing but
    /// forgets the hits it passes within 1 cm of, up to the range (a person who left, seen
    /// through towards a far wall); 3 cm off, it forgets nothing. Without `forget` (replay's
    /// default) such a beam says nothing.
    #[test]
    fn beams_beyond_the_range_forget_near_their_heights_with_forget_only() {
        // The beam from (0, 1.3 m) that crosses x = 5.025 at height `at`, ending 20 m out.
        let beam_through = |at: f64| {
            let h = 1.3 + (at - 1.3) * 20.0 / 5.025;
            l(20.0, 0.025, h)
        };
        for (forget, off, kept) in [
            (false, 0.006, true),
            (true, 0.006, false),
            (true, -0.006, false),
            (true, 0.03, true),
            (true, -0.03, true),
        ] {
            let mut b = GridBuilder::new(GridConfig {
                forget,
                ..Default::default()
            });
            // A person at x = 5, hit twice at 0.9 m.
            let person = vec![l(5.02, 0.02, 0.9), l(5.03, 0.03, 0.9)];
            b.add(&seg(l(0.0, 0.025, 1.3), vec![], person));
            // They leave: the beams end on a wall 20 m away, beyond the 12 m range.
            for _ in 0..12 {
                b.add(&seg(
                    l(0.0, 0.025, 1.3),
                    vec![],
                    vec![beam_through(0.9 + off)],
                ));
            }
            let g = b.finish().unwrap();
            assert_eq!(
                cell(&g, 5.025, 0.025) == Cell::Occupied,
                kept,
                "forget {forget}, {off} m off"
            );
            assert!(
                g.cell_of([20.0, 0.025]).is_none(),
                "the far point marks nothing"
            );
        }
    }

    #[test]
    fn single_hits_out_of_band_and_far_points_do_not_mark() {
        let mut b = GridBuilder::new(GridConfig::default());
        b.add(&seg(
            l(0.0, 0.0, 1.3),
            vec![l(0.5, 0.5, 0.0)],
            vec![
                l(1.0, 1.0, 0.5),  // one hit only: below min_hits
                l(2.0, 2.0, 1.9),  // above the band (Digit walks under it)
                l(2.0, 2.0, 1.95), // twice
                l(0.5, 2.0, 0.02), // below the band, twice
                l(0.5, 2.0, 0.03),
                l(20.0, 0.0, 0.5), // beyond the LiDAR's marking range
                l(20.0, 0.0, 0.5),
            ],
        ));
        b.add_footprint([0.0, 0.0]);
        let g = b.finish().unwrap();
        assert_eq!(
            g.count(Cell::Occupied),
            0,
            "{:?}",
            g.cells.iter().position(|&c| c == Cell::Occupied)
        );
        assert_eq!(cell(&g, 0.1, 0.1), Cell::Free, "robot footprint");
        assert_eq!(cell(&g, 1.0, 1.0), Cell::Unknown);
    }

    /// Where the robot stood, it can stand again: the clearance there to every cell not known
    /// free is its radius; and no freed cell lies beyond the disc.
    #[test]
    fn the_footprint_is_every_cell_the_disc_overlaps() {
        for (k, xy) in [[0.0, 0.0], [0.013, -0.071], [1.024, 3.333], [-2.5, 0.049]]
            .into_iter()
            .enumerate()
        {
            let cfg = GridConfig {
                resolution_m: [0.05, 0.1, 0.05, 0.07][k],
                ..Default::default()
            };
            let mut b = GridBuilder::new(cfg);
            b.add_footprint(xy);
            let g = b.finish().unwrap();
            assert_eq!(g.clearance_at(xy, 0.25), 0.25, "{xy:?}");
            for r in 0..g.height {
                for c in 0..g.width {
                    if g.get(c, r) == Cell::Free {
                        let (lo, hi) = g.cell_box(c, r);
                        let dx = (lo[0] - xy[0]).max(xy[0] - hi[0]).max(0.0);
                        let dy = (lo[1] - xy[1]).max(xy[1] - hi[1]).max(0.0);
                        assert!(dx.hypot(dy) < 0.25, "{xy:?}: cell {c},{r}");
                    }
                }
            }
        }
    }

    #[test]
    fn fixed_extents_and_the_cell_budget() {
        let cfg = GridConfig {
            extents: Some([[-1.0, -1.0], [1.0, 1.0]]),
            ..Default::default()
        };
        let mut b = GridBuilder::new(cfg);
        b.add_footprint([0.0, 0.0]);
        b.add(&seg(
            l(0.0, 0.0, 1.3),
            vec![],
            vec![l(5.0, 5.0, 0.5), l(5.0, 5.0, 0.5)],
        ));
        let g = b.finish().unwrap();
        assert_eq!((g.width, g.height, g.origin), (40, 40, [-1.0, -1.0]));
        assert_eq!(g.count(Cell::Occupied), 0);
        let mut b = GridBuilder::new(GridConfig {
            max_cells: 100,
            ..Default::default()
        });
        b.add_footprint([0.0, 0.0]);
        b.add_footprint([10.0, 10.0]);
        assert!(b.finish().unwrap_err().to_string().contains("max_cells"));
        assert!(GridBuilder::new(GridConfig::default()).finish().is_err());
    }
}
