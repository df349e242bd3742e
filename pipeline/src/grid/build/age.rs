//! Ageing: evidence that cannot be checked ages to unknown, never to free.
//!
//! Each cell keeps when a hit last landed in it and when free evidence last did (a floor
//! return, a beam below the clearing height), on the clouds' own stamps (`Clock`, so that a
//! session replayed ages as it did live). Reading the grid (`read`):
//! * an occupied cell whose last hit is older than `age_obstacles_s` is unknown; a mover's
//!   (a cell hit after it had been seen free for 0.5 s since its last hit, and still was: a
//!   person walked onto floor the map had seen) after `age_movers_s`;
//! * a free cell whose last free evidence is older than `age_free_s` is unknown, but for the
//!   robot's own footprint (where it stood it stands on floor; in which order the footprint
//!   and the clouds come does not change the map, so replay gives the live map);
//! * nothing else changes: a cell is free only by evidence of free space, and an aged obstacle
//!   stays unknown, whatever free evidence it has, until its hits stop counting (a beam
//!   through where they were: `forget`; for a mover that stood on the floor, beams through
//!   where its feet were: `grounded_mover_gone`) or a new hit makes it occupied again.
//!
//! Invariant: ageing turns occupied and free cells into unknown only, so the filter (which
//! walks only cells seen free) never walks where an obstacle was before a sensor has seen the
//! space again. Cells in a sensor's view are renewed at every frame (hits and
//! beams), so only what no sensor can check (out of view, occluded, below the LiDAR beside
//! the robot) ages.

use super::*;

/// A clock tick (ns): cells keep times in these, from the first stamp (a `u32` lasts 497 days).
const TICK_NS: u64 = 10_000_000;

/// Ageing reads the time in steps of this many ticks (0.5 s), so that cells age in batches:
/// read at every frame, ageing alone changed cells in nearly every version of a live walk,
/// and every version was refitted (the map updates' latency rose from 19 to 27 ms median).
const READ_STEP_TICKS: u32 = 50;

/// The map's time: the latest stamp seen, in ticks from the first (ticks count from 1, so 0
/// reads "never").
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct Clock {
    epoch_ns: Option<u64>,
    pub(super) now: u32,
}

impl Clock {
    /// Advances to `stamp_ns` (never back: a stamp older than the latest leaves the time).
    pub(super) fn advance(&mut self, stamp_ns: u64) {
        let epoch = *self.epoch_ns.get_or_insert(stamp_ns);
        let t = (stamp_ns.saturating_sub(epoch) / TICK_NS).min(u64::from(u32::MAX - 1)) as u32 + 1;
        self.now = self.now.max(t);
    }

    /// Whether evidence from tick `at` is older than `age_s` now (never for `at` 0: no
    /// evidence is not old evidence).
    pub(super) fn older(&self, at: u32, age_s: f64) -> bool {
        let now = self.now - self.now % READ_STEP_TICKS;
        at > 0 && f64::from(now.saturating_sub(at)) * (TICK_NS as f64 * 1e-9) > age_s
    }
}

/// Cells aged when the grid was read last.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct Aged {
    /// Occupied cells read unknown: by `age_obstacles_s`, by `age_movers_s`.
    pub obstacles: usize,
    pub movers: usize,
    /// Free cells read unknown (`age_free_s`).
    pub free: usize,
    /// Cells held occupied now that were taken for movers.
    pub movers_occupied: usize,
}

/// Free evidence in `s` now: when, and since when the cell has been seen free after its last
/// hit.
pub(super) fn free_now(s: &mut Stats, now: u32) {
    if s.free_since <= s.hit_at {
        s.free_since = now;
    }
    s.free_at = now;
}

/// A hit in `s` now: when, and whether it makes the cell a mover's (seen free for
/// `MOVER_SEEN_FREE_TICKS` since its last hit, and still seen free).
pub(super) fn hit_now(s: &mut Stats, clock: &Clock, cfg: &GridConfig) {
    let seen_free =
        s.free_since > s.hit_at && clock.now.saturating_sub(s.free_since) >= MOVER_SEEN_FREE_TICKS;
    if seen_free && cfg.age_free_s.is_some_and(|a| !clock.older(s.free_at, a)) {
        s.mover = true;
    }
    s.hit_at = clock.now;
}

/// A hit makes its cell a mover's only where the cell had been seen free this long (ticks)
/// since its last hit: a person walks onto floor the sensors saw free for seconds; a wall's
/// face, hit at every sweep and passed now and then by a noisy beam, is not one (in a 3 s
/// session of lab_room, standing, 786 cells of about 1,500 occupied were taken for movers by
/// "free evidence newer than the last hit", 519 when that had to be 1 s newer, 107 by this
/// rule: `tests/integration/map.rs` prints it).
const MOVER_SEEN_FREE_TICKS: u32 = 50;

/// Cell `s` as read at `clock` (`counting`: its hits make it occupied), counted in `aged`.
pub(super) fn read(
    s: &Stats,
    counting: bool,
    clock: &Clock,
    cfg: &GridConfig,
    aged: &mut Aged,
) -> Cell {
    if counting {
        let age = if s.mover {
            cfg.age_movers_s
        } else {
            cfg.age_obstacles_s
        };
        if age.is_some_and(|a| clock.older(s.hit_at, a)) {
            if s.mover {
                aged.movers += 1;
            } else {
                aged.obstacles += 1;
            }
            return Cell::Unknown;
        }
        aged.movers_occupied += usize::from(s.mover);
        return Cell::Occupied;
    }
    if s.footprint {
        return Cell::Free;
    }
    if s.ground > 0 || s.passes > 0 {
        if cfg.age_free_s.is_some_and(|a| clock.older(s.free_at, a)) {
            aged.free += 1;
            return Cell::Unknown;
        }
        return Cell::Free;
    }
    Cell::Unknown
}

/// A mover that stood on the floor (hits in the height voxels below the clearing height, its
/// `lows`) whose floor-level voxels no longer score has gone: its cell's hits stop counting,
/// though no beam passed where its other hits were. A person's hips lie between what the
/// depth cameras see (up to about 0.6 m at 1.5 m) and the LiDAR's lowest ring (1 m there), so
/// no beam from where the robot waits passes where they were, and the door they stood in
/// stayed shut after they left. A desk top is no mover that stood on the floor; a wall, a box
/// and a standing person are hit at floor level at every look.
pub(super) fn grounded_mover_gone(s: &Stats, column: &[Voxel], lows: usize) -> bool {
    s.mover
        && s.low_hit
        && lows > 0
        && column[..lows.min(column.len())]
            .iter()
            .all(|v| v.score < FORGET_HIT)
}

/// Whether `cfg` ages any evidence.
pub(super) fn cfg_ages(cfg: &GridConfig) -> bool {
    cfg.age_obstacles_s.is_some() || cfg.age_movers_s.is_some() || cfg.age_free_s.is_some()
}

#[cfg(test)]
mod tests {
    use super::super::tests::{l, seg};
    use super::*;

    const S: u64 = 1_000_000_000;

    fn ageing(on: bool) -> GridBuilder {
        GridBuilder::new(GridConfig {
            forget: true,
            age_obstacles_s: on.then_some(30.0),
            age_movers_s: on.then_some(3.0),
            age_free_s: on.then_some(10.0),
            ..GridConfig::default()
        })
    }

    /// A cloud from a sensor 1 m up at `o`, taken at `t_s`.
    fn add(b: &mut GridBuilder, t_s: f64, o: [f64; 2], ground: Vec<Labelled>, rest: Vec<Labelled>) {
        b.advance((t_s * S as f64) as u64);
        b.add(&seg(l(o[0], o[1], 1.0), ground, rest));
    }

    fn at(b: &GridBuilder, x: f64, y: f64) -> Cell {
        let g = b.finish().unwrap();
        let (c, r) = g.cell_of([x, y]).unwrap();
        g.get(c, r)
    }

    /// Two hits 0.5 m up at (x, y), the second 1 cm higher. (Every place in these tests lies
    /// inside its cell, 2 cm from its edges.)
    fn hits(x: f64, y: f64) -> Vec<Labelled> {
        vec![l(x, y, 0.5), l(x, y, 0.51)]
    }

    /// A wall's cell, hit once and never again: occupied for 30 s, then unknown, and still
    /// unknown when the floor in its cell is seen afresh (a floor return says nothing of what
    /// stood above it); a new hit makes it occupied again.
    #[test]
    fn an_obstacle_no_sensor_confirms_ages_to_unknown_never_to_free() {
        let mut b = ageing(true);
        add(&mut b, 0.0, [0.0, 0.0], vec![], hits(3.02, 0.02));
        assert_eq!(at(&b, 3.02, 0.02), Cell::Occupied);
        // Floor seen elsewhere, the wall out of view.
        add(&mut b, 29.0, [0.0, 0.0], vec![l(0.02, 2.02, 0.0)], vec![]);
        assert_eq!(at(&b, 3.02, 0.02), Cell::Occupied, "within its 30 s");
        add(&mut b, 30.5, [0.0, 0.0], vec![l(0.02, 2.02, 0.0)], vec![]);
        assert_eq!(at(&b, 3.02, 0.02), Cell::Unknown, "aged");
        // The floor in the wall's own cell, seen from beyond it (its beam ends there).
        add(&mut b, 31.0, [5.0, 0.0], vec![l(3.02, 0.02, 0.0)], vec![]);
        assert_eq!(
            at(&b, 3.02, 0.02),
            Cell::Unknown,
            "never freed by a floor return"
        );
        add(&mut b, 32.0, [0.0, 0.0], vec![], hits(3.02, 0.02));
        assert_eq!(at(&b, 3.02, 0.02), Cell::Occupied, "seen again");
    }

    /// A person who steps onto floor the map saw free is a mover: out of view, their cell is
    /// unknown 3 s after their last hit there; a wall hit at the same time (never seen free)
    /// keeps its 30 s. Both counted.
    #[test]
    fn a_person_on_floor_seen_free_ages_in_seconds_a_wall_in_thirty() {
        let mut b = ageing(true);
        add(&mut b, 0.0, [0.0, 0.0], vec![l(2.02, 0.02, 0.0)], vec![]);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Free);
        let mut h = hits(2.02, 0.02);
        h.extend(hits(0.02, 4.02));
        add(&mut b, 1.0, [0.0, 0.0], vec![], h);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Occupied);
        b.advance(3 * S);
        let (g, aged) = b.finish_aged().unwrap();
        assert_eq!(aged.movers_occupied, 1, "{aged:?}");
        let movers = b.movers(&g);
        let mover_at = |x, y| {
            g.cell_of([x, y])
                .is_some_and(|(c, r)| movers[r * g.width + c])
        };
        assert!(mover_at(2.02, 0.02) && !mover_at(0.02, 4.02));
        assert_eq!(movers.iter().filter(|m| **m).count(), 1);
        b.advance(4 * S + 6 * S / 10);
        assert_eq!(
            at(&b, 2.02, 0.02),
            Cell::Unknown,
            "the mover's cell, 3.6 s on"
        );
        assert_eq!(at(&b, 0.02, 4.02), Cell::Occupied, "the wall's");
        let (_, aged) = b.finish_aged().unwrap();
        assert_eq!((aged.movers, aged.obstacles), (1, 0), "{aged:?}");
        b.advance(32 * S);
        assert_eq!(at(&b, 0.02, 4.02), Cell::Unknown);
    }

    /// A wall's face passed by a noisy beam between its hits, frame after frame, is no mover:
    /// out of view it keeps its 30 s.
    #[test]
    fn a_face_hit_and_passed_in_turn_is_no_mover() {
        let mut b = ageing(true);
        for k in 0..20 {
            let t = f64::from(k) * 0.1;
            if k % 2 == 0 {
                // A beam through the face's cell, 0.14 m up, to the floor just beyond.
                add(&mut b, t, [0.0, 0.0], vec![l(3.52, 0.02, 0.0)], vec![]);
            } else {
                add(&mut b, t, [0.0, 0.0], vec![], hits(3.02, 0.02));
            }
        }
        b.advance(6 * S);
        assert_eq!(at(&b, 3.02, 0.02), Cell::Occupied);
        let (_, aged) = b.finish_aged().unwrap();
        assert_eq!(aged.movers_occupied, 0, "{aged:?}");
    }

    /// A person who stood on floor the map saw free is gone once beams pass where their feet
    /// were, though none passes their hips; a desk top taken for a mover (the floor under it
    /// seen first) keeps its cell under the same beams.
    #[test]
    fn a_mover_whose_feet_are_seen_gone_is_gone_a_desk_top_is_kept() {
        let mut b = ageing(true);
        add(
            &mut b,
            0.0,
            [0.0, 0.0],
            vec![l(2.02, 0.02, 0.0), l(2.02, -0.98, 0.0)],
            vec![],
        );
        let mut h = vec![
            l(2.02, 0.02, 0.1),
            l(2.02, 0.02, 0.14),
            l(2.02, 0.02, 0.7),
            l(2.02, 0.02, 0.71),
        ];
        h.extend([l(2.02, -0.98, 0.75), l(2.02, -0.98, 0.76)]);
        add(&mut b, 1.0, [0.0, 0.0], vec![], h);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Occupied, "the person");
        assert_eq!(at(&b, 2.02, -0.98), Cell::Occupied, "the desk top");
        // Beams to the floor just beyond each, 0.11 to 0.13 m up through their cells.
        for k in 0..6 {
            let t = 1.1 + f64::from(k) * 0.1;
            add(
                &mut b,
                t,
                [0.0, 0.0],
                vec![l(2.3, 0.02, 0.0), l(2.3, -1.116, 0.0)],
                vec![],
            );
        }
        assert_eq!(at(&b, 2.02, 0.02), Cell::Free, "the person left");
        assert_eq!(at(&b, 2.02, -0.98), Cell::Occupied, "the desk top stays");
    }

    /// Free floor no sensor confirms is unknown after 10 s (read in 0.5 s steps), where a person may have stepped
    /// out of view since; the robot's own footprint stays free.
    #[test]
    fn free_floor_unconfirmed_ages_to_unknown_but_the_footprint_stays_free() {
        let mut b = ageing(true);
        add(&mut b, 0.0, [0.0, 0.0], vec![l(2.02, 0.02, 0.0)], vec![]);
        b.add_footprint([0.02, 0.02]);
        b.advance(9 * S);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Free);
        b.advance(10 * S + 6 * S / 10);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Unknown);
        assert_eq!(at(&b, 0.02, 0.02), Cell::Free, "the footprint");
        let (_, aged) = b.finish_aged().unwrap();
        assert!(aged.free > 0, "{aged:?}");
        // Seen again: free again.
        add(&mut b, 11.0, [0.0, 0.0], vec![l(2.02, 0.02, 0.0)], vec![]);
        assert_eq!(at(&b, 2.02, 0.02), Cell::Free);
    }

    /// Without the keys (replay's default) nothing ages: a day on, the map is as it was.
    #[test]
    fn without_the_keys_nothing_ages() {
        let mut b = ageing(false);
        add(
            &mut b,
            0.0,
            [0.0, 0.0],
            vec![l(2.02, 0.02, 0.0)],
            hits(3.02, 0.02),
        );
        let before = b.finish().unwrap();
        b.advance(86_400 * S);
        let (after, aged) = b.finish_aged().unwrap();
        assert_eq!(before, after);
        assert_eq!(aged, Aged::default());
    }

    /// The clock never goes back: a late stamp of another stream ages nothing anew, and a
    /// stamp before the first reads as the first.
    #[test]
    fn the_clock_keeps_the_latest_stamp() {
        let mut c = Clock::default();
        c.advance(100 * S);
        c.advance(105 * S);
        c.advance(101 * S);
        assert_eq!(c.now, 501);
        c.advance(0);
        assert_eq!(c.now, 501);
        // (Read in steps of 0.5 s.)
        assert!(c.older(1, 4.9) && !c.older(1, 5.0) && !c.older(0, 0.0));
        c.advance(106 * S);
        assert!(c.older(1, 5.5));
    }
}
