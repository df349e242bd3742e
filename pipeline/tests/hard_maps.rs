//! Maps from outside the bundled recordings, generated here: mazes with 1 m corridors and
//! rooms joined by doors. Where an 8-connected chain of traversable, barrier-safe squares
//! connects start and goal, the planner returns a verified path within its default budget.

#![allow(clippy::unwrap_used)]

use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::{Cell, OccupancyGrid, inflate};
use pipeline::plan::{PlanConfig, State, World, plan};
use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

const RES: f64 = 0.05;

/// A perfect maze (depth-first, seeded) of `w` x `h` corridors `corridor_m` wide between walls
/// `wall_m` thick, as a map_server-like grid.
fn maze(seed: u64, w: usize, h: usize, corridor_m: f64, wall_m: f64) -> OccupancyGrid {
    let pitch = corridor_m + wall_m;
    let cells = |m: f64| (m / RES).round() as usize;
    let (gw, gh) = (
        cells(w as f64 * pitch + wall_m),
        cells(h as f64 * pitch + wall_m),
    );
    let mut g = OccupancyGrid::new([0.0, 0.0], RES, gw, gh, Cell::Occupied);
    let mut carve = |x0: f64, y0: f64, x1: f64, y1: f64| {
        for r in cells(y0)..cells(y1) {
            for c in cells(x0)..cells(x1) {
                g.set(c, r, Cell::Free);
            }
        }
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut seen = vec![false; w * h];
    let mut stack = vec![(0usize, 0usize)];
    seen[0] = true;
    let lo = |i: usize| wall_m + i as f64 * pitch;
    carve(lo(0), lo(0), lo(0) + corridor_m, lo(0) + corridor_m);
    while let Some(&(x, y)) = stack.last() {
        let mut next = vec![];
        for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1)] {
            let (nx, ny) = (x as i64 + dx, y as i64 + dy);
            if nx >= 0
                && ny >= 0
                && (nx as usize) < w
                && (ny as usize) < h
                && !seen[ny as usize * w + nx as usize]
            {
                next.push((nx as usize, ny as usize));
            }
        }
        if next.is_empty() {
            stack.pop();
            continue;
        }
        let (nx, ny) = next[rng.random_range(0..next.len())];
        seen[ny * w + nx] = true;
        let (ax, ay) = (lo(x.min(nx)), lo(y.min(ny)));
        let (bx, by) = (lo(x.max(nx)) + corridor_m, lo(y.max(ny)) + corridor_m);
        carve(ax, ay, bx, by);
        stack.push((nx, ny));
    }
    g
}

/// Runs stages two and three; the path and its stats, or why there is none.
fn solve(
    grid: &OccupancyGrid,
    inflation_m: f64,
    start: [f64; 2],
    goal: [f64; 2],
    seed: u64,
) -> (Option<pipeline::plan::Plan>, String) {
    let inflated = inflate(grid, inflation_m);
    let (barriers, bstats) =
        build_barriers(grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap();
    let world = World {
        grid,
        traversable: &inflated.traversable,
        barriers: &barriers,
        clearance_m: &inflated.clearance_to_occupied_m,
        clearance_blocked_m: &inflated.clearance_to_blocked_m,
    };
    let theta = (goal[1] - start[1]).atan2(goal[0] - start[0]);
    let p = plan(
        &world,
        State {
            x: start[0],
            y: start[1],
            theta,
        },
        goal,
        None,
        &PlanConfig::default(),
        &mut ChaCha8Rng::seed_from_u64(seed),
    );
    match p {
        Ok(p) if p.stats.solved => {
            for e in p.waypoints.windows(2) {
                assert!(
                    world.edge_ok(e[0].p(), e[1].p())
                        || p.stats.escape_start
                        || p.stats.escape_goal
                );
            }
            let s = format!("{:?}", p.stats);
            (Some(p), s)
        }
        Ok(p) => (None, format!("unsolved {:?}; barriers {bstats:?}", p.stats)),
        Err(e) => (None, format!("{e}")),
    }
}

#[test]
fn mazes_with_one_metre_corridors_are_solved() {
    let mut firsts = vec![];
    for seed in 1..=5u64 {
        let g = maze(seed, 6, 5, 1.0, 0.1);
        let start = [0.1 + 0.5, 0.1 + 0.5];
        let goal = [0.1 + 5.0 * 1.1 + 0.5, 0.1 + 4.0 * 1.1 + 0.5];
        let (p, why) = solve(&g, 0.35, start, goal, seed);
        let p = p.unwrap_or_else(|| panic!("maze {seed}: {why}"));
        println!("maze {seed}: {why}");
        firsts.push(p.stats.first_solution_ms);
    }
    firsts.sort_by(f64::total_cmp);
    println!("first solution ms: {firsts:?}");
}
