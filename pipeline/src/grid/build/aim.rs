//! Aiming a cloud: each point's beam from the sensor, clipped to the extents and the bound
//! and shortened by the range noise, split over two threads when the cloud is large
//! (`PARALLEL_POINTS`) and merged in order, so that the beams and their ends are the same on
//! one thread or two.

use super::*;

/// Whether `p` lies within both areas `[lo, hi]` (each, if given).
pub(super) fn within(
    p: [f64; 2],
    extents: Option<[[f64; 2]; 2]>,
    bound: Option<[[f64; 2]; 2]>,
) -> bool {
    let inside =
        |[lo, hi]: [[f64; 2]; 2]| p[0] >= lo[0] && p[1] >= lo[1] && p[0] < hi[0] && p[1] < hi[1];
    extents.is_none_or(inside) && bound.is_none_or(inside)
}

/// Where a cloud's beams go (`Aim::beam`): what of the builder and the cloud that takes, apart
/// from both, so that a helper thread can aim half of a cloud's beams.
#[derive(Debug, Clone, Copy)]
pub(super) struct Aim {
    pub(super) o: Labelled,
    pub(super) range: f64,
    pub(super) noise: RangeNoise,
    pub(super) forget: bool,
    pub(super) extents: Option<[[f64; 2]; 2]>,
    pub(super) bound: Option<[[f64; 2]; 2]>,
    pub(super) res: f64,
    /// One over `res`.
    pub(super) per_cell: f64,
    /// Heights in height voxels (`forget`), and the band in which points are obstacles.
    pub(super) scale: VoxelScale,
    pub(super) band: [f64; 2],
}

impl Aim {
    #[inline]
    pub(super) fn index(&self, p: [f64; 2]) -> (i64, i64) {
        let (res, inv) = (self.res, self.per_cell);
        (floor_div(p[0], res, inv), floor_div(p[1], res, inv))
    }

    pub(super) fn in_extents(&self, p: [f64; 2]) -> bool {
        within(p, self.extents, self.bound)
    }

    /// The beam that clears for point `p`, and whether `p` marks: to 3 sigma short of `p`
    /// (`short_of`) when `p` lies within the sensor's range and the map's extents; with
    /// `forget` (live maps), to the range when `p` lies beyond it (a depth camera looking past
    /// its marking range through where a person stood is what forgets them at those heights), a
    /// beam that marks nothing; else none.
    #[inline(always)]
    pub(super) fn beam(&self, p: &Labelled) -> Option<(Labelled, bool)> {
        let (o, range) = (self.o, self.range);
        let (dx, dy) = (p.xy[0] - o.xy[0], p.xy[1] - o.xy[1]);
        if dx * dx + dy * dy <= range * range {
            return self
                .in_extents(p.xy)
                .then(|| (short_of(o, *p, self.noise), true));
        }
        let d = dx.hypot(dy);
        if !self.forget || !(d > range) {
            return None;
        }
        let s = range / d;
        let q = Labelled {
            xy: [o.xy[0] + s * dx, o.xy[1] + s * dy],
            h: o.h + s * (p.h - o.h),
        };
        self.in_extents(q.xy).then_some((q, false))
    }
}

/// `forget`: a run of a cloud's points (`(whether a ground point, the point)`), aimed: their
/// beams, and which of them are the first to end in their cell and height voxel.
#[derive(Debug, Clone, Default)]
pub(super) struct Aimed {
    /// Each beam's end, whether its point marks and whether it is a ground point.
    pub(super) beams: Vec<(Labelled, bool, bool)>,
    /// The beams first to their end in the run, and their ends' keys (`None` beyond `key3`: a
    /// beam walked alone).
    pub(super) firsts: Vec<(u32, Option<u64>)>,
    pub(super) seen: HashSet<u64, FixedState>,
    /// The fan's entries of `firsts` (`Fan::entry`), one for one.
    pub(super) binned: Vec<(u32, FanBeam)>,
    /// The hits of the run's obstacle points within range, the extents and the band: their
    /// cells and heights (in voxels, `VoxelScale`), in order.
    pub(super) hits: Vec<((i64, i64), f64)>,
}

impl Aimed {
    pub(super) fn aim<'p>(
        &mut self,
        aim: &Aim,
        points: impl Iterator<Item = (bool, &'p Labelled)>,
    ) {
        self.beams.clear();
        self.firsts.clear();
        self.seen.clear();
        self.hits.clear();
        let band = aim.band;
        for (ground, p) in points {
            let Some((q, marks)) = aim.beam(p) else {
                continue;
            };
            if !ground && marks && p.h >= band[0] && p.h <= band[1] {
                self.hits.push((aim.index(p.xy), aim.scale.of(p.h)));
            }
            let (c, r) = aim.index(q.xy);
            let key = key3(c, r, floor_i(q.h * aim.scale.per_m));
            if key.is_none_or(|k| self.seen.insert(k)) {
                self.firsts.push((self.beams.len() as u32, key));
            }
            self.beams.push((q, marks, ground));
        }
    }

    /// Takes the fan's entries of the run's firsts.
    pub(super) fn bin(&mut self, f: &FanFrame) {
        self.binned.clear();
        let ends = self.firsts.iter().map(|&(i, _)| &self.beams[i as usize].0);
        self.binned.extend(ends.map(|p| Fan::entry(f, p)));
    }

    /// The ends of the beams first to their end in the cloud's first run, `self`.
    pub(super) fn ends(&self, ends: &mut Vec<Labelled>) {
        ends.clear();
        ends.extend(self.firsts.iter().map(|&(i, _)| self.beams[i as usize].0));
    }

    /// Then the ends of the beams first to their end in the rest, `then`, in order; `then`'s
    /// firsts whose ends `self` saw are unbinned.
    pub(super) fn merge(&self, then: &mut Aimed, ends: &mut Vec<Labelled>) {
        for (&(i, key), entry) in then.firsts.iter().zip(&mut then.binned) {
            if key.is_some_and(|k| self.seen.contains(&k)) {
                entry.0 = UNBINNED;
            } else {
                ends.push(then.beams[i as usize].0);
            }
        }
    }
}

/// `forget` aims a cloud's beams, and forgets, on two threads from this many points (fewer
/// are not worth a thread).
pub(super) const PARALLEL_POINTS: usize = 8192;
