//! "h >= 0 along an edge" is decided exactly, at every point where a barrier is active
//! (window edges included), not at samples: thin negative bands inside a window's edge, edges
//! shared by two windows, and every edge of the paths planned on generated clutter maps,
//! checked here independently at 1 mm spacing.

#![allow(clippy::unwrap_used)]

use pipeline::barrier::{Barrier, BarrierConfig, BarrierSet, Window, build_barriers};
use pipeline::grid::{Cell, OccupancyGrid, inflate};
use pipeline::plan::plan_between;
use pipeline::plan::{PlanConfig, World};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

/// `h(x, y) = c0 + c1 x`, written in the window's normalised `u = (x - cx) / sx`.
fn linear(window: Window, c0: f64, c1: f64) -> Barrier {
    let cx = (window.min[0] + window.max[0]) / 2.0;
    let sx = (window.max[0] - window.min[0]) / 2.0;
    Barrier {
        window,
        center: [cx, (window.min[1] + window.max[1]) / 2.0],
        scale: [sx, 1.0],
        monomials: vec![[0, 0], [1, 0]],
        coefficients: vec![c0 + c1 * cx, c1 * sx],
    }
}

/// The check this replaced: `h >= 0` every quarter cell (1.25 cm) along the segment.
fn sampled_safe(set: &BarrierSet, a: [f64; 2], b: [f64; 2]) -> bool {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let n = (len / 0.0125).ceil().max(1.0) as usize;
    (0..=n).all(|k| {
        let s = k as f64 / n as f64;
        set.is_safe([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])])
    })
}

/// The smallest active `h` at 1 mm spacing (and at both ends).
fn dense_min(set: &BarrierSet, a: [f64; 2], b: [f64; 2]) -> f64 {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let n = (len / 0.001).ceil().max(1.0) as usize;
    (0..=n)
        .filter_map(|k| {
            let s = k as f64 / n as f64;
            set.min_h([a[0] + s * (b[0] - a[0]), a[1] + s * (b[1] - a[1])])
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
fn a_thin_negative_band_inside_a_window_edge_is_caught() {
    // h = x_max - 0.006 - x: negative only in the last 6 mm of the window, where the fit is
    // unconstrained between the outermost cell centres and the edge.
    let w = Window {
        min: [0.0, 0.0],
        max: [1.0, 1.0],
    };
    let set = BarrierSet::new(vec![linear(w, 1.0 - 0.006, -1.0)], [0.0, 0.0], [2.0, 1.0]);
    let (a, b) = ([0.9031, 0.5], [1.1031, 0.5]);
    assert!(dense_min(&set, a, b) < 0.0, "the band is there");
    assert!(
        sampled_safe(&set, a, b),
        "quarter-cell samples step over it"
    );
    assert!(!set.segment_safe(a, b), "the exact check finds it");
    let m = set.min_h_on_segment(a, b).unwrap();
    assert!((m + 0.006).abs() < 1e-9, "{m}");
    // Outside the band, and a segment that only touches the window's corner.
    assert!(set.segment_safe([0.2, 0.5], [0.99, 0.5]));
    assert!(
        !set.segment_safe([1.0, 1.0], [1.5, 1.5]),
        "the corner point is in the window"
    );
    assert!(set.segment_safe([1.001, 1.0], [1.5, 1.5]));
}

#[test]
fn a_point_on_a_shared_edge_is_under_both_windows() {
    // Two windows sharing x = 1: the left one safe everywhere, the right one negative at its
    // left edge. A segment running along the shared edge is refused.
    let left = linear(
        Window {
            min: [0.0, 0.0],
            max: [1.0, 1.0],
        },
        1.0,
        0.0,
    );
    let right = linear(
        Window {
            min: [1.0, 0.0],
            max: [2.0, 1.0],
        },
        -1.01,
        1.0,
    );
    assert!(right.h([1.0, 0.5]) < 0.0 && right.h([1.6, 0.5]) > 0.0);
    let set = BarrierSet::new(vec![left, right], [0.0, 0.0], [2.0, 1.0]);
    assert!(!set.segment_safe([1.0, 0.1], [1.0, 0.9]));
    assert!(!set.is_safe([1.0, 0.5]));
    assert!(set.segment_safe([0.2, 0.1], [0.9, 0.9]));
}

/// Random clutter: `blocks` boxes of 3 x 3 cells in an 8 m x 6 m room.
fn clutter(seed: u64, blocks: usize) -> OccupancyGrid {
    let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 160, 120, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for _ in 0..blocks {
        let (c, r) = (rng.random_range(0..158), rng.random_range(0..118));
        for dc in 0..3 {
            for dr in 0..3 {
                g.set(c + dc, r + dr, Cell::Occupied);
            }
        }
    }
    for c in 0..160 {
        g.set(c, 0, Cell::Occupied);
        g.set(c, 119, Cell::Occupied);
    }
    for r in 0..120 {
        g.set(0, r, Cell::Occupied);
        g.set(159, r, Cell::Occupied);
    }
    // Keep the corners where the endpoints go clear.
    for (c0, r0) in [(4, 4), (136, 96)] {
        for c in c0..c0 + 20 {
            for r in r0..r0 + 20 {
                g.set(c, r, Cell::Free);
            }
        }
    }
    g
}

#[test]
fn every_edge_of_paths_on_generated_clutter_is_safe_at_every_point() {
    let (start, goal) = ([0.7, 0.7], [7.3, 5.3]);
    let mut solved = 0;
    let mut edges = 0;
    for map_seed in 1..=6 {
        let grid = clutter(map_seed, 30);
        let inflated = inflate(&grid, 0.25);
        let (barriers, _) =
            build_barriers(&grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap();
        let world = World::new(&grid, &inflated, &barriers);
        for seed in 1..=3 {
            let p = plan_between(
                &world,
                start,
                None,
                goal,
                None,
                &PlanConfig::default(),
                seed,
            );
            let p = match p.unwrap() {
                pipeline::plan::Outcome::Solved(p) => p,
                other => {
                    println!("map {map_seed} seed {seed}: {other:?}");
                    continue;
                }
            };
            solved += 1;
            for e in p.waypoints.windows(2) {
                let (a, b) = (e[0].p(), e[1].p());
                edges += 1;
                let m = dense_min(&barriers, a, b);
                assert!(
                    m >= 0.0,
                    "map {map_seed} seed {seed}: h = {m} on the path edge {a:?} -> {b:?}"
                );
                assert!(barriers.segment_safe(a, b));
            }
        }
    }
    println!("{solved} paths, {edges} edges checked at 1 mm");
    assert!(solved >= 6, "only {solved} of 18 runs solved");
}
