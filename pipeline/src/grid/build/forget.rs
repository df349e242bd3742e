//! Forgetting over blocks: for each scoring column within the fan's reach, every beam of
//! the fan that crosses it lowers the voxels it passes where their hits were
//! (`evidence::pass`). Dealt to two threads by blocks when enough columns score
//! (`PARALLEL_COLUMNS`): the blocks are disjoint, so the result is the same on one thread or
//! two (tested).

use super::*;

/// `GridBuilder::forget` for one cloud: its fan and the grid's scales, for each block.
#[derive(Debug, Clone, Copy)]
pub(super) struct Forgetting<'a> {
    pub(super) fan: &'a Fan,
    pub(super) o: Labelled,
    pub(super) res: f64,
    pub(super) scale: VoxelScale,
    /// `voxel_count()`, and the voxel's height.
    pub(super) n: usize,
    pub(super) vox: f64,
    /// The farthest reach of the fan's beams.
    pub(super) farthest: f64,
}

/// `forget` deals a cloud's blocks to two threads from this many columns that score within
/// its reach (fewer are not worth sharing).
pub(super) const PARALLEL_COLUMNS: u32 = 1000;

impl Forgetting<'_> {
    /// Forgets in the columns of `blocks` (each with its lower left cell).
    pub(super) fn blocks<'b>(&self, blocks: impl IntoIterator<Item = (&'b mut Block, (i64, i64))>) {
        for (block, at) in blocks {
            self.block(block, at);
        }
    }

    /// Forgets in the columns of `block`, whose lower left cell is `(bc, br)`.
    pub(super) fn block(&self, block: &mut Block, (bc, br): (i64, i64)) {
        let Forgetting {
            fan,
            o,
            res,
            scale,
            n,
            vox,
            farthest,
        } = *self;
        let corner = [bc as f64 * res, br as f64 * res];
        let block_m = BLOCK as f64 * res;
        let near = to_square(o.xy, corner, block_m);
        if near > farthest || fan.farthest(fan.bins(o.xy, corner, block_m)) < near {
            return;
        }
        let voxel = |v: f64| floor_i(v).clamp(0, n as i64 - 1) as usize;
        let mut cells = block.bits;
        while cells != 0 {
            let bit = cells & cells.wrapping_neg();
            cells ^= bit;
            let i = bit.trailing_zeros() as usize;
            let (c, r) = (bc + i as i64 % BLOCK, br + i as i64 / BLOCK);
            let base = usize::from(block.column[i]).wrapping_sub(1).wrapping_mul(n);
            let Some(column) = block.columns.get_mut(base..base.wrapping_add(n)) else {
                continue;
            };
            let scoring = &mut block.scoring[i];
            let corner = [c as f64 * res, r as f64 * res];
            let (near, far) = (
                to_square(o.xy, corner, res),
                across_square(o.xy, corner, res),
            );
            // The heights at which the column scores, with `pass`'s margin.
            let (j0, j1) = (
                scoring.trailing_zeros() as f64,
                (63 - scoring.leading_zeros()).min(n as u32 - 1) as f64 + 1.0,
            );
            let heights = [
                scale.lo + j0 * vox - FORGET_NEAR_M,
                scale.lo + j1 * vox + FORGET_NEAR_M,
            ];
            let (min, max) = slopes(o.h, heights, near, far);
            let (min, max) = (
                min - 1e-9 * (1.0 + min.abs()),
                max + 1e-9 * (1.0 + max.abs()),
            );
            let (k0, k1) = (slope_bin(min), slope_bin(max));
            let (first, count) = fan.bins(o.xy, corner, res);
            'bins: for k in 0..count {
                let row = (first + k) % FAN_BINS * SLOPE_BINS;
                for beam in fan.beams(row, k0, k1) {
                    if beam.reach < near || beam.end == (c, r) {
                        continue;
                    }
                    let (s0, s1) = inside(o.xy, beam.inv, [c, r], res);
                    if s0 > s1 {
                        continue;
                    }
                    let (a, b) = (scale.of(o.h + s0 * beam.dh), scale.of(o.h + s1 * beam.dh));
                    let crossed =
                        height_bits(voxel(a.min(b) - scale.near), voxel(a.max(b) + scale.near));
                    if *scoring & crossed == 0 || !pass(column, a, b, scale.near) {
                        continue;
                    }
                    *scoring = self::scoring(column);
                    if *scoring == 0 {
                        // Forgotten to nothing: its bit goes until its next hit.
                        block.bits &= !bit;
                        break 'bins;
                    }
                }
            }
        }
    }
}

/// `forget`: the blocks a helper thread forgets in (`GridBuilder::forget`).
pub(super) type Dealt<'a> = (Forgetting<'a>, Vec<(&'a mut Block, (i64, i64))>);
