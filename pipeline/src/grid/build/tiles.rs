//! Where cells live: 64 x 64 tiles made on demand (memory follows the area seen, not the
//! points), each, once hit with `forget`, of 8 x 8-cell blocks whose scoring columns are the
//! bits of a `u64`. Invariant: a cell's bit is set while its column scores anywhere (a column
//! forgotten to nothing loses it until its next hit), so forgetting visits only what is there
//! now; a block's columns are its own, so blocks forget apart, on two threads.

use super::*;

pub(super) const TILE: i64 = 64;
/// Cells per side of a block (`Block`): its 8 x 8 cells are the bits of a `u64`.
pub(super) const BLOCK: i64 = 8;
pub(super) const BLOCKS: usize = ((TILE / BLOCK) * (TILE / BLOCK)) as usize;

/// Where cell `(c, r)` is in its tile.
pub(super) fn in_tile(c: i64, r: i64) -> usize {
    (r.rem_euclid(TILE) * TILE + c.rem_euclid(TILE)) as usize
}

/// Where cell `(c, r)` is in its tile's blocks: the block's index and the cell's bit.
pub(super) fn column_bit(c: i64, r: i64) -> (usize, u64) {
    let (tc, tr) = (c.rem_euclid(TILE), r.rem_euclid(TILE));
    let block = (tr / BLOCK) * (TILE / BLOCK) + tc / BLOCK;
    (block as usize, 1 << ((tr % BLOCK) * BLOCK + tc % BLOCK))
}

/// `TILE` x `TILE` cells, made when evidence first lands in them.
#[derive(Debug, Clone)]
pub(super) struct Tile {
    /// Its tile coordinates: cell `(c, r)` is in tile `(c / TILE, r / TILE)`, rounded down.
    pub(super) key: (i64, i64),
    pub(super) cells: Box<[Stats]>,
    /// With `forget`, once a cell of the tile is hit: its `BLOCKS` blocks, row by row.
    pub(super) blocks: Vec<Block>,
}

/// With `forget`: the height columns of 8 x 8 cells (the cell `(c, r)` of a tile is bit
/// `(r % 8) * 8 + c % 8` of block `(r / 8) * 8 + c / 8`). A block's columns are its own, so
/// that blocks forget apart, on two threads.
#[derive(Debug, Clone)]
pub(super) struct Block {
    /// Which cells hold a column that scores: compact, so that `forget` finds the columns at
    /// the cost of a bit test per block. A column forgotten to nothing loses its bit until its
    /// next hit, so the cost follows what is there now, not all that ever was.
    pub(super) bits: u64,
    /// Per cell, its column in `columns` plus one; 0: none.
    pub(super) column: [u8; 64],
    /// Per cell, the height voxels (`height_bit`) in which its column scores, so that a beam
    /// skips a column that holds nothing at its heights without reading it.
    pub(super) scoring: [u64; 64],
    /// For each cell with hits, the score of each height voxel of the band, `voxel_count()`
    /// scores a cell, one after the other.
    pub(super) columns: Vec<Voxel>,
}

impl Default for Block {
    fn default() -> Self {
        Block {
            bits: 0,
            column: [0; 64],
            scoring: [0; 64],
            columns: Vec::new(),
        }
    }
}

impl Block {
    /// The column of the cell of bit `bit` (`column_bit`), of `n` voxels; none without hits.
    pub(super) fn column(&self, bit: u64, n: usize) -> Option<&[Voxel]> {
        let k = usize::from(self.column[bit.trailing_zeros() as usize]);
        (k > 0).then(|| &self.columns[(k - 1) * n..k * n])
    }
}

/// The tiles, and where each is.
#[derive(Debug, Clone, Default)]
pub(super) struct Tiles {
    pub(super) all: Vec<Tile>,
    pub(super) index: HashMap<(i64, i64), usize, FixedState>,
    /// The tile used last: beams and clouds stay in one tile for many cells in a row.
    pub(super) last: Option<((i64, i64), usize)>,
}

impl Tiles {
    /// The tile of cell `(c, r)`, made if new.
    pub(super) fn tile(&mut self, c: i64, r: i64) -> &mut Tile {
        let key = (c.div_euclid(TILE), r.div_euclid(TILE));
        let t = match self.last {
            Some((k, t)) if k == key => t,
            _ => {
                let n = self.all.len();
                let t = *self.index.entry(key).or_insert(n);
                if t == n {
                    self.all.push(Tile {
                        key,
                        cells: vec![Stats::default(); (TILE * TILE) as usize].into_boxed_slice(),
                        blocks: Vec::new(),
                    });
                }
                self.last = Some((key, t));
                t
            }
        };
        &mut self.all[t]
    }

    pub(super) fn cell(&mut self, c: i64, r: i64) -> &mut Stats {
        &mut self.tile(c, r).cells[in_tile(c, r)]
    }
}

impl Tile {
    /// The height column of cell `(c, r)`, of this tile (`forget`), of `n` voxels; none
    /// without hits.
    pub(super) fn column(&self, c: i64, r: i64, n: usize) -> Option<&[Voxel]> {
        let (block, bit) = column_bit(c, r);
        self.blocks.get(block)?.column(bit, n)
    }
}
