//! Refitting barriers where a map changed: after every change, the refitted set passes the
//! whole-map check of a full fit (no false-safe cell, no passage given up), on maps of the
//! public benchmarks' kinds (rooms with doors, clutter, streets) and a 30 m x 30 m room, with
//! changes of the kinds a live map makes (a box put down, one taken away, cells flickering at
//! obstacle edges, unknown space seen), and only the windows near the change are fitted again.

#![allow(clippy::unwrap_used)]

use pipeline::barrier::{BarrierConfig, Certified, certify_map, check_whole_map, refit};
use pipeline::grid::{Cell, OccupancyGrid, inflate};
use pipeline::sim::maps;
use proptest::prelude::*;
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const INFLATION_M: f64 = 0.4;

/// Refits `prev` for `grid` and checks the result against the whole-map check of a full fit.
fn refit_and_check(prev: &Certified, grid: &OccupancyGrid, goal: [f64; 2]) -> Certified {
    let cfg = BarrierConfig::default();
    let inflated = inflate(grid, INFLATION_M);
    let (next, stats) = refit(prev, grid, &inflated, &[goal], &cfg).unwrap();
    let whole = check_whole_map(grid, &inflated, &next.set, &cfg).unwrap();
    assert_eq!(whole.false_safe_cells, 0, "{stats:?}");
    assert_eq!(stats.barriers.false_safe_cells, 0);
    assert_eq!(whole.core_cells_given_up, 0, "a passage closed: {stats:?}");
    // The goal stays strictly safe.
    assert!(next.set.min_h(goal).is_none_or(|h| h > 0.0));
    next
}

fn first(grid: &OccupancyGrid, goal: [f64; 2]) -> Certified {
    certify_map(
        grid,
        &inflate(grid, INFLATION_M),
        &[goal],
        &BarrierConfig::default(),
    )
    .unwrap()
    .0
}

#[test]
fn a_box_put_down_and_taken_away_is_refitted_near_it_only() {
    // 30 m x 30 m, obstacles at one per 16 m^2.
    let m = maps::scattered(3, (30.0, 30.0), 56);
    let mut grid = m.grid.clone();
    let c0 = first(&grid, m.goal);
    let n0 = c0.set.barriers.len();
    // A 0.5 m box put down in free space.
    let free_spot = (0..2000)
        .map(|k| [1.0 + (k % 40) as f64 * 0.7, 1.0 + (k / 40) as f64 * 0.55])
        .find(|p| grid.clearance_at(*p, 2.0) >= 2.0)
        .unwrap();
    maps::fill(
        &mut grid,
        free_spot[0] - 0.25,
        free_spot[1] - 0.25,
        free_spot[0] + 0.25,
        free_spot[1] + 0.25,
        Cell::Occupied,
    );
    let inflated = inflate(&grid, INFLATION_M);
    let (c1, stats) = refit(&c0, &grid, &inflated, &[m.goal], &BarrierConfig::default()).unwrap();
    assert!(!stats.full);
    assert!(stats.fitted >= 1 && stats.dropped <= 2, "{stats:?}");
    assert!(stats.kept + 2 >= n0, "{stats:?} of {n0}");
    assert!(
        c1.set.min_h(free_spot).is_some_and(|h| h < 0.0),
        "the box is unsafe"
    );
    let c1 = refit_and_check(&c0, &grid, m.goal);
    // Taken away again.
    let c2 = refit_and_check(&c1, &m.grid, m.goal);
    assert!(c2.set.min_h(free_spot).is_none_or(|h| h > 0.0));
}

#[test]
fn a_box_put_down_beside_an_obstacle_keeps_its_windows_and_is_covered_by_its_own() {
    // The box lands inside the windows of an obstacle 0.3 to 0.6 m away: those windows are
    // certified again, kept, and leave the box's cells where they are positive to a window of
    // the box's own. Taken away, its place is safe again.
    let m = maps::scattered(3, (30.0, 30.0), 56);
    let c0 = first(&m.grid, m.goal);
    let spot = (0..20_000)
        .map(|k| [1.0 + (k % 200) as f64 * 0.14, 1.0 + (k / 200) as f64 * 0.14])
        .find(|p| {
            let d = m.grid.clearance_at(*p, 2.0);
            (0.55..0.6).contains(&d) && (p[0] - m.goal[0]).hypot(p[1] - m.goal[1]) > 3.0
        })
        .unwrap();
    let mut grid = m.grid.clone();
    maps::fill(
        &mut grid,
        spot[0] - 0.1,
        spot[1] - 0.1,
        spot[0] + 0.1,
        spot[1] + 0.1,
        Cell::Occupied,
    );
    let inflated = inflate(&grid, INFLATION_M);
    let (_, stats) = refit(&c0, &grid, &inflated, &[m.goal], &BarrierConfig::default()).unwrap();
    assert!(stats.rechecked >= 1 && stats.dropped == 0, "{stats:?}");
    assert_eq!(
        stats.barriers.regions, 1,
        "the box alone is fitted: {stats:?}"
    );
    let c1 = refit_and_check(&c0, &grid, m.goal);
    assert!(
        c1.set.min_h(spot).is_some_and(|h| h < 0.0),
        "the box is unsafe"
    );
    let c2 = refit_and_check(&c1, &m.grid, m.goal);
    assert!(
        c2.set.min_h(spot).is_none_or(|h| h > 0.0),
        "its place is safe again"
    );
}

#[test]
fn many_small_changes_in_a_row_keep_the_certificate() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for m in [
        maps::rooms(2, 3, 3, 4.0, 0.15, 1.0),
        maps::clutter(5, 0.1, (0.3, 0.9)),
        maps::streets(4, 3),
    ] {
        let mut grid = m.grid.clone();
        let mut c = first(&grid, m.goal);
        for step in 0..12 {
            match step % 4 {
                // Cells flicker at an obstacle's edge (noise).
                0 | 1 => {
                    for _ in 0..20 {
                        let (col, row) = (
                            rng.random_range(0..grid.width),
                            rng.random_range(0..grid.height),
                        );
                        let near_edge = grid.clearance_at(grid.cell_center(col, row), 0.2) < 0.1;
                        let far_from_goal = (grid.cell_center(col, row)[0] - m.goal[0])
                            .hypot(grid.cell_center(col, row)[1] - m.goal[1])
                            > 1.0;
                        if near_edge && far_from_goal {
                            let flip = match grid.get(col, row) {
                                Cell::Occupied => Cell::Free,
                                _ => Cell::Occupied,
                            };
                            grid.set(col, row, flip);
                        }
                    }
                }
                // A box put down away from the goal; or a patch becomes unknown (not seen
                // again), then free.
                k => {
                    let (half, cell) = if k == 2 {
                        ([0.3, 0.2], Cell::Occupied)
                    } else {
                        ([0.4, 0.4], Cell::Unknown)
                    };
                    let p = [
                        rng.random_range(1.0..grid.max_corner()[0] - 1.0),
                        rng.random_range(1.0..grid.max_corner()[1] - 1.0),
                    ];
                    if (p[0] - m.goal[0]).hypot(p[1] - m.goal[1]) > 1.5 {
                        maps::fill(
                            &mut grid,
                            p[0] - half[0],
                            p[1] - half[1],
                            p[0] + half[0],
                            p[1] + half[1],
                            cell,
                        );
                    }
                }
            }
            c = refit_and_check(&c, &grid, m.goal);
        }
    }
}

#[test]
fn an_unchanged_map_keeps_every_window_and_a_new_shape_is_fitted_whole() {
    let m = maps::scattered(1, (10.0, 8.0), 5);
    let c = first(&m.grid, m.goal);
    let inflated = inflate(&m.grid, INFLATION_M);
    let cfg = BarrierConfig::default();
    let (same, stats) = refit(&c, &m.grid, &inflated, &[m.goal], &cfg).unwrap();
    assert_eq!(stats.changed_cells, 0);
    assert_eq!(stats.kept, c.set.barriers.len());
    assert_eq!(same.set.barriers, c.set.barriers);
    let bigger = maps::scattered(1, (12.0, 8.0), 5);
    let inflated = inflate(&bigger.grid, INFLATION_M);
    let (_, stats) = refit(&c, &bigger.grid, &inflated, &[bigger.goal], &cfg).unwrap();
    assert!(stats.full);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: proptest::test_runner::RngSeed::Fixed(3), ..ProptestConfig::default() })]
    /// Any rectangle of any cell kind written anywhere on a cluttered map: the refit passes
    /// the whole-map check.
    #[test]
    fn any_patch_keeps_the_certificate(
        seed in 0u64..1000,
        x in 0.0f64..9.0, y in 0.0f64..7.0, dx in 0.05f64..1.5, dy in 0.05f64..1.5,
        kind in 0u8..3,
    ) {
        let m = maps::scattered(seed, (10.0, 8.0), 5);
        let c = first(&m.grid, m.goal);
        let mut grid = m.grid.clone();
        let cell = [Cell::Occupied, Cell::Free, Cell::Unknown][kind as usize];
        let near_goal = (x - 1.0..x + dx + 1.0).contains(&m.goal[0]) && (y - 1.0..y + dy + 1.0).contains(&m.goal[1]);
        prop_assume!(!near_goal);
        maps::fill(&mut grid, x, y, x + dx, y + dy, cell);
        refit_and_check(&c, &grid, m.goal);
    }
}
