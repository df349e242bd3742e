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
//!
//! Live maps (`forget`) also forget: a beam through where a voxel's hits were lowers its score.
//! One job a file: `config` (the `[grid]` keys), `evidence` (what a cell keeps, the scores and
//! the pass rule), `tiles` (tiles and blocks), `aim` (a cloud's beams, on two threads when it
//! is large), `fan` (the beams binned by direction and slope, so a column finds those that may
//! cross it) and `forget` (the scoring columns within reach, by blocks, on two threads); this
//! file is the builder that runs them in order and `finish`, which reads the grid off.

use std::collections::{HashMap, HashSet};

use foldhash::fast::FixedState;

use super::trace::{floor_div, floor_i, for_each_cell, key3};
use super::{Cell, OccupancyGrid};
use crate::ground::{Labelled, Segmented};
use crate::ingest::RangeNoise;

mod age;
mod aim;
mod config;
mod evidence;
mod fan;
mod forget;
mod tiles;

pub use age::Aged;
use age::*;
use aim::*;
pub use config::{GridConfig, GridError};
use evidence::*;
use fan::*;
use forget::*;
use tiles::*;

/// Accumulates evidence; `finish` turns it into a grid.
#[derive(Debug, Clone)]
pub struct GridBuilder {
    pub cfg: GridConfig,
    tiles: Tiles,
    pub ground_points: usize,
    pub obstacle_points: usize,
    /// Without `forget`: one obstacle point per 0.1 m voxel (`obstacle_sample`).
    sample: Vec<[f32; 3]>,
    voxels: HashSet<u64, FixedState>,
    /// Some of `voxels`, by a hash of their key: the ones met last (`u64::MAX`: none).
    sampled_last: Box<[u64; 256]>,
    /// Evidence outside is ignored (`bound`).
    bound: Option<[[f64; 2]; 2]>,
    /// With `forget`: the cloud being added, aimed in two runs, the ends of its beams first to
    /// their end (cell, height voxel), and those beams binned.
    aimed: [Aimed; 2],
    fan_ends: Vec<Labelled>,
    fan: Fan,
    /// The clouds' time, for ageing (`age`).
    clock: Clock,
    /// Whether evidence ages (any `age_*` key set).
    ageing: bool,
}

/// The decimation voxel of `sample` (metres), and one over it (multiplied, not
/// divided: every obstacle point takes three).
const SAMPLE_VOXEL_M: f64 = 0.1;
const PER_SAMPLE_VOXEL: f64 = 1.0 / SAMPLE_VOXEL_M;

impl GridBuilder {
    pub fn new(cfg: GridConfig) -> Self {
        GridBuilder {
            tiles: Tiles::default(),
            ground_points: 0,
            obstacle_points: 0,
            sample: Vec::new(),
            voxels: Default::default(),
            sampled_last: Box::new([u64::MAX; 256]),
            aimed: Default::default(),
            fan_ends: Vec::new(),
            fan: Fan::default(),
            bound: None,
            clock: Clock::default(),
            ageing: cfg_ages(&cfg),
            cfg,
        }
    }

    /// The time of the evidence added next: the cloud's stamp (ns). Ageing reads the latest
    /// stamp given as now; without ageing, nothing reads it.
    pub fn advance(&mut self, stamp_ns: u64) {
        self.clock.advance(stamp_ns);
    }

    /// The height voxel of `h` (above the band's floor), with `forget`.
    fn voxel(&self, h: f64) -> usize {
        floor_i((h - self.cfg.band_m[0]) / self.cfg.forget_voxel_m).max(0) as usize
    }

    /// The height voxels wholly below the clearing height (`age::grounded_mover_gone`).
    fn low_voxels(&self) -> usize {
        let g = &self.cfg;
        (((g.clearing_height_m - g.band_m[0]) / g.forget_voxel_m)
            .floor()
            .max(0.0) as usize)
            .min(self.voxel_count())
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
        self.tiles.cell(c, r)
    }

    fn index(&self, p: [f64; 2]) -> (i64, i64) {
        let res = self.cfg.resolution_m;
        let inv = 1.0 / res;
        (floor_div(p[0], res, inv), floor_div(p[1], res, inv))
    }

    /// Where the beams of clouds from `seg`'s sensor go.
    fn aim(&self, seg: &Segmented) -> Aim {
        Aim {
            o: seg.origin,
            range: seg.max_range_m,
            noise: seg.noise,
            forget: self.cfg.forget,
            extents: self.cfg.extents,
            bound: self.bound,
            res: self.cfg.resolution_m,
            per_cell: 1.0 / self.cfg.resolution_m,
            scale: self.scale(),
            band: self.cfg.band_m,
        }
    }

    fn in_extents(&self, p: [f64; 2]) -> bool {
        within(p, self.cfg.extents, self.bound)
    }

    /// Keeps evidence only within `[lo, hi]` from now on, without fixing the grid's extents
    /// (`finish` still gives the cells seen).
    pub fn bound(&mut self, area: [[f64; 2]; 2]) {
        self.bound = Some(area);
    }

    /// Adds one labelled cloud: each point's beam (`Aim::beam`) clears, ground points within
    /// range are the floor seen, obstacle points within range and the band mark hits.
    pub fn add(&mut self, seg: &Segmented) {
        if self.cfg.forget {
            let points = seg.ground.len() + seg.rest.len();
            return self.add_forgetting(seg, points >= PARALLEL_POINTS);
        }
        let aim = self.aim(seg);
        let band = self.cfg.band_m;
        let (scale, n) = (self.scale(), self.voxel_count());
        let points =
            (seg.ground.iter().map(|p| (true, p))).chain(seg.rest.iter().map(|p| (false, p)));
        for (ground, p) in points {
            let Some((q, marks)) = aim.beam(p) else {
                continue;
            };
            self.clear_beam(&aim, q);
            self.floor_seen(&aim, q, ground && marks);
            if !ground && marks && p.h >= band[0] && p.h <= band[1] {
                self.mark_hit(p, n, scale);
            }
        }
    }

    /// With `forget`: one beam per end (cell and height voxel), for the beams of a sweep that
    /// end together cross the same cells (a 0.2 degree step is 7 mm at 2 m); the cloud's beams
    /// forget before its hits mark, so that a cloud never lowers its own hits (nor do its later
    /// points' beams lower its earlier points' hits). On `two_threads`, a helper aims the
    /// second half of the points and then forgets in half of the blocks; the map is the same.
    fn add_forgetting(&mut self, seg: &Segmented, two_threads: bool) {
        let aim = self.aim(seg);
        let points =
            || (seg.ground.iter().map(|p| (true, p))).chain(seg.rest.iter().map(|p| (false, p)));
        let [mut first, mut second] = std::mem::take(&mut self.aimed);
        let mut ends = std::mem::take(&mut self.fan_ends);
        let frame = self.fan_frame(aim.o);
        if two_threads {
            let half = (seg.ground.len() + seg.rest.len()) / 2;
            let seen;
            (second, seen) = std::thread::scope(|s| {
                let (give, back) = std::sync::mpsc::channel();
                let (deal, dealt) = std::sync::mpsc::channel::<Dealt>();
                let helper = std::thread::Builder::new().name("map-helper".into());
                let spawned = helper.spawn_scoped(s, move || {
                    second.aim(&aim, points().skip(half));
                    second.bin(&frame);
                    // (A send fails only when the other thread has panicked; a receive, also
                    // when it deals no blocks.)
                    let _ = give.send(second);
                    if let Ok((job, blocks)) = dealt.recv() {
                        job.blocks(blocks);
                    }
                });
                first.aim(&aim, points().take(half));
                first.bin(&frame);
                first.ends(&mut ends);
                // While the helper aims: the first run's passes (its firsts are the cloud's).
                self.passes(&aim, &ends, &first);
                // (Without a helper, as when the system has no thread to give, this thread
                // aims the second half too, and `forget` keeps the blocks it cannot send.)
                let mut second = match spawned.map(|_| back.recv()) {
                    Ok(Ok(second)) => second,
                    failed => {
                        if let Err(e) = failed {
                            tracing::warn!(
                                "live map: no helper thread ({e}); one thread adds the sweep"
                            );
                        }
                        let mut second = Aimed::default();
                        second.aim(&aim, points().skip(half));
                        second.bin(&frame);
                        second
                    }
                };
                let seen = ends.len();
                first.merge(&mut second, &mut ends);
                self.fan.place([&first.binned, &second.binned]);
                self.forget(aim.o, Some(&deal));
                (second, seen)
            });
            self.passes(&aim, &ends[seen..], &second);
        } else {
            first.aim(&aim, points());
            first.bin(&frame);
            first.ends(&mut ends);
            self.fan.place([&first.binned, &[]]);
            self.forget(aim.o, None);
            self.passes(&aim, &ends, &first);
            second.beams.clear();
            second.hits.clear();
        }
        let n = self.voxel_count();
        for &(cell, v) in first.hits.iter().chain(&second.hits) {
            self.mark(cell, v, n);
        }
        self.aimed = [first, second];
        self.fan_ends = ends;
    }

    /// The passes of the beams to `ends`, and the floor seen by the beams of `run`: evidence
    /// that forgetting does not read.
    fn passes(&mut self, aim: &Aim, ends: &[Labelled], run: &Aimed) {
        for &q in ends {
            self.clear_beam(aim, q);
        }
        for &(q, marks, ground) in &run.beams {
            self.floor_seen(aim, q, ground && marks);
        }
    }

    /// A ground point's beam `q` (`floor`: within range): the floor is seen free where the beam
    /// is sure to have reached, if it is still under the clearing height there (as a pass must
    /// be): 3 sigma nearer the sensor it has risen, by 2 cm for a VLP-16's floor returns 4 m
    /// out.
    fn floor_seen(&mut self, aim: &Aim, q: Labelled, floor: bool) {
        if !floor {
            return;
        }
        self.ground_points += 1;
        if q.h < self.cfg.clearing_height_m {
            let (c, r) = aim.index(q.xy);
            let now = self.clock.now;
            let cell = self.cell(c, r);
            cell.ground = cell.ground.saturating_add(1);
            free_now(cell, now);
        }
    }

    /// Marks obstacle point `p` (within range, extents and band): a hit in its cell, and with
    /// `forget` in its height voxel; without, the sample's first point of its voxel.
    /// (`n` and `scale` are `voxel_count()` and `scale()`, taken once per cloud.)
    fn mark_hit(&mut self, p: &Labelled, n: usize, scale: VoxelScale) {
        self.mark(self.index(p.xy), scale.of(p.h), n);
        if !self.cfg.forget {
            self.sample(p);
        }
    }

    /// A hit in cell `(c, r)`, and with `forget` at height `v` (in voxels, `VoxelScale`) in
    /// its column of `n` voxels.
    fn mark(&mut self, (c, r): (i64, i64), v: f64, n: usize) {
        self.obstacle_points += 1;
        let lows = self.low_voxels();
        let forget = self.cfg.forget;
        let (ageing, clock) = (self.ageing, self.clock);
        let tile = self.tiles.tile(c, r);
        let cell = &mut tile.cells[in_tile(c, r)];
        cell.hits = cell.hits.saturating_add(1);
        if ageing {
            hit_now(cell, &clock, &self.cfg);
        }
        if !forget {
            return;
        }
        if tile.blocks.is_empty() {
            tile.blocks.resize(BLOCKS, Block::default());
        }
        let (block, bit) = column_bit(c, r);
        let (block, i) = (&mut tile.blocks[block], bit.trailing_zeros() as usize);
        let columns = &mut block.columns;
        if block.column[i] == 0 {
            block.column[i] = (columns.len() / n) as u8 + 1;
            columns.resize(columns.len() + n, Voxel::default());
        }
        let base = (usize::from(block.column[i]) - 1) * n;
        let j = hit(&mut columns[base..base + n], v);
        if j < lows {
            tile.cells[in_tile(c, r)].low_hit = true;
        }
        block.scoring[i] |= height_bit(j);
        block.bits |= bit;
    }

    /// The sample's first point of its voxel (without `forget`).
    fn sample(&mut self, p: &Labelled) {
        let v = |x: f64| floor_i(x * PER_SAMPLE_VOXEL);
        // (A point beyond `key3`, 800 km out, is not sampled.) The voxels met last stand before
        // the set of all: a surface's points come in runs.
        let Some(k) = key3(v(p.xy[0]), v(p.xy[1]), v(p.h)) else {
            return;
        };
        let slot = &mut self.sampled_last[(k.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 56) as usize];
        if *slot != k {
            *slot = k;
            if self.voxels.insert(k) {
                self.sample
                    .push([p.xy[0] as f32, p.xy[1] as f32, p.h as f32]);
            }
        }
    }

    /// Obstacle points (x, y, height above the floor) for the Foxglove scene, bounded by the
    /// voxels the band holds. Without `forget`, the first point of each 0.1 m voxel. With it,
    /// what the map holds now: in each cell whose hits count, one per height voxel whose hits
    /// count (as `finish` counts them), at the cell's centre and the middle of the heights its
    /// hits spanned in the voxel; a person who walked away leaves none.
    pub fn obstacle_sample(&self) -> Vec<[f32; 3]> {
        if !self.cfg.forget {
            return self.sample.clone();
        }
        let (res, n, vox) = (
            self.cfg.resolution_m,
            self.voxel_count(),
            self.cfg.forget_voxel_m,
        );
        let mut out = Vec::new();
        for tile in &self.tiles.all {
            let (tx, ty) = tile.key;
            for (i, s) in tile.cells.iter().enumerate() {
                let (c, r) = (tx * TILE + i as i64 % TILE, ty * TILE + i as i64 / TILE);
                let Some(column) = tile.column(c, r, n) else {
                    continue;
                };
                if s.hits < self.cfg.min_hits {
                    continue;
                }
                let xy = [(c as f64 + 0.5) * res, (r as f64 + 0.5) * res];
                for (j, v) in column.iter().enumerate() {
                    if v.score >= FORGET_HIT {
                        let mid = (f64::from(v.lo) + f64::from(v.hi)) / 2.0 / 255.0;
                        let h = self.cfg.band_m[0] + (j as f64 + mid) * vox;
                        out.push([xy[0] as f32, xy[1] as f32, h as f32]);
                    }
                }
            }
        }
        out
    }

    /// Where the beams of a fan from `o` come from and what they may cross.
    fn fan_frame(&self, o: Labelled) -> FanFrame {
        let (scale, n) = (self.scale(), self.voxel_count());
        FanFrame {
            o,
            h_band: [
                scale.lo - 2.0 * FORGET_NEAR_M,
                scale.lo + n as f64 * self.cfg.forget_voxel_m + 2.0 * FORGET_NEAR_M,
            ],
            res: self.cfg.resolution_m,
            per_cell: 1.0 / self.cfg.resolution_m,
        }
    }

    /// Lowers, in every cell a beam of the fan (from `o`) crosses before its end, the scores of
    /// the height voxels it passes through (`forget`, `pass`). Column by column rather than
    /// beam by beam: the beams are binned by direction (`Fan`), and each column that still
    /// scores within their reach looks only at the beams of the directions its square spans
    /// that reach it, each tested exactly (a beam crosses a square where `inside` says). The
    /// scores lowered are those of walking every beam cell by cell, in any order, for a pass
    /// only ever takes a point while there is one. With `helper`, half of the blocks (by their
    /// columns) are dealt to the thread that receives.
    fn forget<'a>(&'a mut self, o: Labelled, helper: Option<&std::sync::mpsc::Sender<Dealt<'a>>>) {
        let res = self.cfg.resolution_m;
        let (scale, n) = (self.scale(), self.voxel_count());
        let GridBuilder {
            fan, tiles, cfg, ..
        } = self;
        let fan: &'a Fan = fan;
        let job = Forgetting {
            fan,
            o,
            res,
            scale,
            n,
            vox: cfg.forget_voxel_m,
            farthest: fan.reach.iter().copied().fold(0.0, f64::max),
        };
        // The blocks with columns that score, in the tiles within the beams' reach, dealt to
        // two threads by their columns (each block's columns are its own: the threads share
        // only the fan).
        let tile_m = TILE as f64 * res;
        type Half<'a> = (Vec<(&'a mut Block, (i64, i64))>, u32);
        let mut halves: [Half; 2] = Default::default();
        for tile in &mut tiles.all {
            let (tx, ty) = tile.key;
            let corner = [tx as f64 * tile_m, ty as f64 * tile_m];
            if tile.blocks.is_empty() || to_square(o.xy, corner, tile_m) > job.farthest {
                continue;
            }
            for (k, block) in tile.blocks.iter_mut().enumerate() {
                let scoring = block.bits.count_ones();
                if scoring == 0 {
                    continue;
                }
                let at = (
                    tx * TILE + (k as i64 % (TILE / BLOCK)) * BLOCK,
                    ty * TILE + (k as i64 / (TILE / BLOCK)) * BLOCK,
                );
                let half = &mut halves[usize::from(halves[0].1 > halves[1].1)];
                half.0.push((block, at));
                half.1 += scoring;
            }
        }
        let [(mine, a), (theirs, b)] = halves;
        match helper {
            Some(helper) if a + b >= PARALLEL_COLUMNS => {
                // (The helper is gone only if it panicked; its blocks are then forgotten here.)
                if let Err(std::sync::mpsc::SendError((_, theirs))) = helper.send((job, theirs)) {
                    job.blocks(theirs);
                }
            }
            _ => job.blocks(theirs),
        }
        job.blocks(mine);
    }

    /// Marks the cells a beam crosses below the clearing height (its end cell excluded).
    fn clear_beam(&mut self, aim: &Aim, p: Labelled) {
        let (o, ch) = (aim.o, self.cfg.clearing_height_m);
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
        let end = aim.index(p.xy);
        let (a, b) = (at(s0), at(s1));
        let res = self.cfg.resolution_m;
        let now = self.clock.now;
        for_each_cell(a, b, [0.0, 0.0], res, |c, r| {
            if (c, r) != end {
                let cell = self.cell(c, r);
                // (A cell beside a robot that maps for days is crossed billions of times.)
                cell.passes = cell.passes.saturating_add(1);
                free_now(cell, now);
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
        self.finish_aged().map(|(g, _)| g)
    }

    /// Which cells of `grid` (read off this builder) hold a mover (`age`): occupied cells hit
    /// where the sensors had seen free floor, as a mask of `grid`'s cells.
    pub fn movers(&self, grid: &OccupancyGrid) -> Vec<bool> {
        let mut out = vec![false; grid.cells.len()];
        let res = self.cfg.resolution_m;
        let (c0, r0) = (
            (grid.origin[0] / res).round() as i64,
            (grid.origin[1] / res).round() as i64,
        );
        for tile in &self.tiles.all {
            let (tc, tr) = tile.key;
            for (i, s) in tile.cells.iter().enumerate() {
                if !s.mover {
                    continue;
                }
                let (c, r) = (
                    tc * TILE + i as i64 % TILE - c0,
                    tr * TILE + i as i64 / TILE - r0,
                );
                if c < 0 || r < 0 || c >= grid.width as i64 || r >= grid.height as i64 {
                    continue;
                }
                let k = r as usize * grid.width + c as usize;
                out[k] = grid.cells[k] == Cell::Occupied;
            }
        }
        out
    }

    /// [`GridBuilder::finish`], and the cells ageing read unknown (`age`).
    pub fn finish_aged(&self) -> Result<(OccupancyGrid, Aged), GridError> {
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
                for tile in &self.tiles.all {
                    let (tc, tr) = tile.key;
                    for (i, s) in tile.cells.iter().enumerate() {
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
        let n = self.voxel_count();
        let lows = self.low_voxels();
        let mut aged = Aged::default();
        for tile in &self.tiles.all {
            let (tc, tr) = tile.key;
            for (i, s) in tile.cells.iter().enumerate() {
                let (c, r) = (
                    tc * TILE + i as i64 % TILE - c0,
                    tr * TILE + i as i64 / TILE - r0,
                );
                if c < 0 || r < 0 || c >= w as i64 || r >= h as i64 {
                    continue;
                }
                let hits = match tile.column(c + c0, r + r0, n) {
                    None => s.hits,
                    Some(scores) if grounded_mover_gone(s, scores, lows) => 0,
                    Some(scores) if scores.iter().any(|v| v.score >= FORGET_HIT) => s.hits,
                    Some(_) => 0,
                };
                let cell = read(
                    s,
                    hits >= self.cfg.min_hits,
                    &self.clock,
                    &self.cfg,
                    &mut aged,
                );
                g.set(c as usize, r as usize, cell);
            }
        }
        Ok((g, aged))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ground::{Plane, PlaneSource};

    /// A cloud from `origin` with its `ground` and other points (the ageing tests' too).
    pub(super) fn seg(origin: Labelled, ground: Vec<Labelled>, rest: Vec<Labelled>) -> Segmented {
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

    pub(super) fn l(x: f64, y: f64, h: f64) -> Labelled {
        Labelled { xy: [x, y], h }
    }

    fn cell(g: &OccupancyGrid, x: f64, y: f64) -> Cell {
        let (c, r) = g.cell_of([x, y]).unwrap();
        g.get(c, r)
    }

    /// `forget` as it was first written, for one beam: every cell of the beam, looked up one by
    /// one.
    fn forget_beam_cell_by_cell(b: &mut GridBuilder, o: Labelled, p: Labelled) {
        let res = b.cfg.resolution_m;
        let end = b.index(p.xy);
        let (d, dh) = ([p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]], p.h - o.h);
        let n = b.voxel_count();
        let mut visits = Vec::new();
        for_each_cell(o.xy, p.xy, [0.0, 0.0], res, |c, r| visits.push((c, r)));
        for (c, r) in visits {
            let key = (c.div_euclid(TILE), r.div_euclid(TILE));
            let Some(&t) = b.tiles.index.get(&key) else {
                continue;
            };
            let (block, bit) = column_bit(c, r);
            let scale = b.scale();
            let Some(block) = b.tiles.all[t].blocks.get_mut(block) else {
                continue;
            };
            let k = usize::from(block.column[bit.trailing_zeros() as usize]);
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
            let height = |s: f64| scale.of(o.h + s * dh);
            pass(
                &mut block.columns[(k - 1) * n..k * n],
                height(s0),
                height(s1),
                scale.near,
            );
        }
    }

    /// A sweep of a room full of columns, added on two threads (`add_forgetting`) and on one:
    /// the same evidence, cell for cell and voxel for voxel.
    #[test]
    fn a_cloud_added_on_two_threads_is_added_as_on_one() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(8);
        let mut one = forgetting();
        let mut point = |h: std::ops::Range<f64>| {
            let (x, y) = (rng.random_range(-7.0..7.0), rng.random_range(-7.0..7.0));
            l(x, y, rng.random_range(h))
        };
        let sweeps: Vec<Segmented> = (0..4)
            .map(|k| {
                let ground = (0..6000).map(|_| point(-0.02..0.02)).collect();
                let rest = (0..9000).map(|_| point(0.0..2.5)).collect();
                seg(l(0.5 * k as f64, -0.3, 1.4), ground, rest)
            })
            .collect();
        let mut two = one.clone();
        for sweep in &sweeps {
            one.add_forgetting(sweep, false);
            two.add_forgetting(sweep, true);
        }
        let stats = |b: &GridBuilder| {
            let cells = b.tiles.all.iter().flat_map(|t| t.cells.iter());
            cells
                .map(|s| (s.hits, s.ground, s.passes))
                .collect::<Vec<_>>()
        };
        assert_eq!(columns(&one), columns(&two));
        assert_eq!(stats(&one), stats(&two));
        assert_eq!(one.finish(), two.finish());
        let lowered = columns(&one)
            .iter()
            .filter(|v| v.score % FORGET_HIT != 0)
            .count();
        assert!(lowered > 100, "{lowered} voxels lowered");
    }

    /// An empty builder whose evidence forgets, the grid's other settings the defaults.
    fn forgetting() -> GridBuilder {
        GridBuilder::new(GridConfig {
            forget: true,
            ..GridConfig::default()
        })
    }

    /// `forget` of the beams from `o` to `ends`.
    fn bin_and_forget<'a>(
        b: &'a mut GridBuilder,
        o: Labelled,
        ends: &[Labelled],
        helper: Option<&std::sync::mpsc::Sender<Dealt<'a>>>,
    ) {
        let f = b.fan_frame(o);
        let binned: Vec<_> = ends.iter().map(|p| Fan::entry(&f, p)).collect();
        b.fan.place([&binned, &[]]);
        b.forget(o, helper);
    }

    /// Every voxel of every column, tile by tile and block by block.
    fn columns(b: &GridBuilder) -> Vec<Voxel> {
        let blocks = b.tiles.all.iter().flat_map(|t| &t.blocks);
        blocks.flat_map(|k| k.columns.iter().copied()).collect()
    }

    /// A block whose one column is forgotten to nothing still forgets its others.
    #[test]
    fn a_block_keeps_forgetting_its_other_columns_after_one_is_emptied() {
        let mut b = forgetting();
        // Two columns in one 0.4 m block: a hit at 1.0 m and one at 0.5 m.
        b.add(&seg(l(0.12, 0.12, 50.0), vec![], vec![l(0.12, 0.12, 1.0)]));
        b.add(&seg(l(0.32, 0.12, 50.0), vec![], vec![l(0.32, 0.12, 0.5)]));
        let mut reference = b.clone();
        // Three level beams at 1.0 m empty the first; then one at 0.5 m crosses both.
        let beams = [(1.0, 3), (0.5, 1)];
        for (h, times) in beams {
            for _ in 0..times {
                let (o, p) = (l(-3.0, 0.125, h), l(0.6, 0.125, h));
                bin_and_forget(&mut b, o, &[p], None);
                forget_beam_cell_by_cell(&mut reference, o, p);
            }
        }
        assert_eq!(columns(&b), columns(&reference));
        let second = columns(&b).iter().filter(|v| v.score > 0).count();
        assert_eq!(
            second, 1,
            "only the 0.5 m column still scores, lowered once"
        );
        assert!(columns(&b).iter().any(|v| v.score == FORGET_HIT - 1));
    }

    /// Enough columns within the beams' reach for `forget` to deal its blocks to two threads:
    /// the scores lowered are still the cell walk's.
    #[test]
    fn forgetting_on_two_threads_lowers_what_the_cell_walk_lowers() {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(5);
        let mut a = forgetting();
        let hits: Vec<Labelled> = (0..4000)
            .map(|_| {
                let (x, y) = (rng.random_range(-6.0..6.0), rng.random_range(-6.0..6.0));
                l(x, y, rng.random_range(0.0..2.0))
            })
            .collect();
        for &p in &hits {
            a.add(&seg(l(p.xy[0], p.xy[1], 50.0), vec![], vec![p]));
        }
        let scoring: u32 = (a.tiles.all.iter().flat_map(|t| &t.blocks))
            .map(|k| k.bits.count_ones())
            .sum();
        assert!(scoring >= PARALLEL_COLUMNS, "{scoring} columns");
        let mut b = a.clone();
        let origin = l(0.3, -0.2, 1.2);
        let ends: Vec<Labelled> = (0..3000)
            .map(|i| {
                let p = hits[i % hits.len()];
                let k = rng.random_range(0.9..1.5);
                let o = origin;
                l(
                    o.xy[0] + k * (p.xy[0] - o.xy[0]),
                    o.xy[1] + k * (p.xy[1] - o.xy[1]),
                    o.h + k * (p.h - o.h),
                )
            })
            .collect();
        std::thread::scope(|s| {
            let (deal, dealt) = std::sync::mpsc::channel::<Dealt>();
            let helper = s.spawn(move || dealt.recv().map(|(job, blocks)| job.blocks(blocks)));
            bin_and_forget(&mut a, origin, &ends, Some(&deal));
            drop(deal);
            assert!(
                helper.join().unwrap().is_ok(),
                "the helper had blocks to forget in"
            );
        });
        for &p in &ends {
            forget_beam_cell_by_cell(&mut b, origin, p);
        }
        let (a, b) = (columns(&a), columns(&b));
        let lowered = a.iter().filter(|v| v.score % FORGET_HIT != 0).count();
        assert!(lowered > 100, "{lowered} voxels lowered");
        let differ = a.iter().zip(&b).filter(|(x, y)| x != y).count();
        assert_eq!((a.len(), differ), (b.len(), 0), "voxels that differ");
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(11), cases: 64, ..Default::default() })]
        /// Forgetting column by column among the beams binned by direction lowers exactly the
        /// scores a walk of every cell of every beam lowers: beams anywhere, and beams aimed
        /// through hits and by the corners of their cells (the edges of a column's directions:
        /// a micrometre off, for a beam through a corner touches the cell at a point, where the
        /// two tests' roundings may differ), at the hits' heights.
        #[test]
        fn forgetting_by_columns_lowers_what_the_cell_walk_lowers(
            hits in proptest::collection::vec((-8.0f64..8.0, -8.0f64..8.0, 0.0f64..2.0), 1..60),
            beams in proptest::collection::vec((-9.0f64..9.0, -9.0f64..9.0, -0.5f64..3.5), 1..40),
            aimed in proptest::collection::vec((0usize..60, 1.0f64..3.0, -0.03f64..0.03, 0usize..9), 0..60),
            o in (-3.0f64..3.0, -3.0f64..3.0, 0.2f64..2.5),
        ) {
            let mut b = forgetting();
            let origin = l(o.0, o.1, o.2);
            // Hits from far above (no beam of theirs crosses the band), so only columns appear.
            for &(x, y, h) in &hits {
                b.add(&seg(l(x, y, 50.0), vec![], vec![l(x, y, h)]));
            }
            let mut a = b.clone();
            // Twice: the second time on columns the first beams emptied and hits made again.
            for round in 0..2 {
                let res = a.cfg.resolution_m;
                let through = aimed.iter().map(|&(i, k, dh, corner)| {
                    let (x, y, h) = hits[i % hits.len()];
                    let [x, y] = match corner {
                        0 => [x, y],
                        c => {
                            // Corner c % 4 of the hit's cell, 1 um inside it (c < 5) or outside.
                            let (dx, dy) = (c as i64 & 1, c as i64 >> 1 & 1);
                            let off = if c < 5 { 1e-6 } else { -1e-6 };
                            let inwards = |k: i64| if k == 0 { off } else { -off };
                            [
                                (floor_i(x / res) + dx) as f64 * res + inwards(dx),
                                (floor_i(y / res) + dy) as f64 * res + inwards(dy),
                            ]
                        }
                    };
                    let h = h + dh;
                    let o = origin;
                    l(o.xy[0] + k * (x - o.xy[0]), o.xy[1] + k * (y - o.xy[1]), o.h + k * (h - o.h))
                });
                let ends: Vec<Labelled> = beams.iter().map(|&(x, y, h)| l(x, y, h)).chain(through).collect();
                bin_and_forget(&mut a, origin, &ends, None);
                for &p in &ends {
                    forget_beam_cell_by_cell(&mut b, origin, p);
                }
                proptest::prop_assert_eq!(columns(&a), columns(&b));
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
