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

/// A grid of `nx` x `ny` rooms `room_m` across, walls `wall_m` thick, each wall with a door
/// `door_m` wide at a seeded place (a Moving AI "room" map in miniature).
fn rooms(seed: u64, nx: usize, ny: usize, room_m: f64, wall_m: f64, door_m: f64) -> OccupancyGrid {
    let pitch = room_m + wall_m;
    let cells = |m: f64| (m / RES).round() as usize;
    let (gw, gh) = (
        cells(nx as f64 * pitch + wall_m),
        cells(ny as f64 * pitch + wall_m),
    );
    let mut g = OccupancyGrid::new([0.0, 0.0], RES, gw, gh, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let fill = |g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64, cell: Cell| {
        for r in cells(y0)..cells(y1).min(gh) {
            for c in cells(x0)..cells(x1).min(gw) {
                g.set(c, r, cell);
            }
        }
    };
    for i in 0..=nx {
        let x = i as f64 * pitch;
        fill(&mut g, x, 0.0, x + wall_m, gh as f64 * RES, Cell::Occupied);
    }
    for j in 0..=ny {
        let y = j as f64 * pitch;
        fill(&mut g, 0.0, y, gw as f64 * RES, y + wall_m, Cell::Occupied);
    }
    // A door in every inner wall.
    for i in 1..nx {
        for j in 0..ny {
            let x = i as f64 * pitch;
            let y = j as f64 * pitch + wall_m + rng.random_range(0.1..(room_m - door_m - 0.1));
            fill(&mut g, x, y, x + wall_m, y + door_m, Cell::Free);
        }
    }
    for j in 1..ny {
        for i in 0..nx {
            let y = j as f64 * pitch;
            let x = i as f64 * pitch + wall_m + rng.random_range(0.1..(room_m - door_m - 0.1));
            fill(&mut g, x, y, x + door_m, y + wall_m, Cell::Free);
        }
    }
    g
}

#[test]
fn rooms_joined_by_one_metre_doors_are_solved() {
    for seed in 1..=5u64 {
        let g = rooms(seed, 4, 3, 2.4, 0.1, 1.0);
        let (start, goal) = ([0.6, 0.6], [4.0 * 2.5 - 0.5, 3.0 * 2.5 - 0.5]);
        let (p, why) = solve(&g, 0.35, start, goal, seed);
        assert!(p.is_some(), "rooms {seed}: {why}");
        println!("rooms {seed}: {why}");
    }
}

/// Whether 8-connected cells (no corner cutting) at least `band_m` beyond the inflated set
/// join the cells of `a` and `b`: the condition under which the barriers must keep a passage
/// open (checked here on the grid alone, without the barriers).
fn core_connected(
    grid: &OccupancyGrid,
    inflation_m: f64,
    band_m: f64,
    a: [f64; 2],
    b: [f64; 2],
) -> bool {
    let inf = inflate(grid, inflation_m);
    let blocked: Vec<bool> = inf.occupied.clone();
    let near =
        pipeline::grid::within_m(&blocked, grid.width, grid.height, grid.resolution_m, band_m);
    let core = |c: i64, r: i64| {
        c >= 0
            && r >= 0
            && (c as usize) < grid.width
            && (r as usize) < grid.height
            && inf.traversable[r as usize * grid.width + c as usize]
            && !near[r as usize * grid.width + c as usize]
    };
    let (sa, sb) = (grid.cell_of(a).unwrap(), grid.cell_of(b).unwrap());
    let (sa, sb) = ((sa.0 as i64, sa.1 as i64), (sb.0 as i64, sb.1 as i64));
    if !core(sa.0, sa.1) || !core(sb.0, sb.1) {
        return false;
    }
    let mut seen = vec![false; grid.width * grid.height];
    let mut stack = vec![sa];
    seen[sa.1 as usize * grid.width + sa.0 as usize] = true;
    while let Some((c, r)) = stack.pop() {
        if (c, r) == sb {
            return true;
        }
        for (dc, dr) in [
            (1, 0),
            (-1, 0),
            (0, 1),
            (0, -1),
            (1, 1),
            (1, -1),
            (-1, 1),
            (-1, -1),
        ] {
            let (cc, rr) = (c + dc, r + dr);
            if !core(cc, rr) || (dc != 0 && dr != 0 && !(core(c + dc, r) && core(c, r + dr))) {
                continue;
            }
            let i = rr as usize * grid.width + cc as usize;
            if !seen[i] {
                seen[i] = true;
                stack.push((cc, rr));
            }
        }
    }
    false
}

/// Clutter of single-cell obstacles at inflation 0.25: wherever cells 0.1 m beyond the
/// inflation join start and goal, a path is found (no pocket is sealed by the barriers).
#[test]
fn clutter_pockets_stay_open_where_the_grid_leaves_room() {
    let (start, goal) = ([0.7, 0.7], [7.3, 5.3]);
    let mut connected = 0;
    for seed in 1..=12u64 {
        let mut g = OccupancyGrid::new([0.0, 0.0], RES, 160, 120, Cell::Free);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for _ in 0..(160 * 120) / 400 {
            let (c, r) = (rng.random_range(0..160), rng.random_range(0..120));
            g.set(c, r, Cell::Occupied);
        }
        for (c0, r0) in [(8, 8), (140, 100)] {
            for c in c0..c0 + 12 {
                for r in r0..r0 + 12 {
                    g.set(c, r, Cell::Free);
                }
            }
        }
        if !core_connected(&g, 0.25, 0.1, start, goal) {
            continue;
        }
        connected += 1;
        let (p, why) = solve(&g, 0.25, start, goal, seed);
        assert!(
            p.is_some(),
            "clutter {seed}: the grid leaves a passage but {why}"
        );
    }
    assert!(
        connected >= 4,
        "only {connected} of 12 maps leave a passage: the test says little"
    );
}

/// 0.9 m corridors at inflation 0.35 leave a 0.2 m strip, narrower than a constant-speed
/// unicycle turns in: the planner still returns a verified path where whole safe squares
/// chain start and goal (Digit turns in place at the joins).
#[test]
fn narrow_corridors_are_planned_with_turns_in_place() {
    let mut solved = 0;
    for seed in 1..=5u64 {
        let g = maze(seed, 6, 5, 0.9, 0.1);
        let start = [0.1 + 0.45, 0.1 + 0.45];
        let goal = [0.1 + 5.0 * 1.0 + 0.45, 0.1 + 4.0 * 1.0 + 0.45];
        let (p, why) = solve(&g, 0.35, start, goal, seed);
        println!("narrow maze {seed}: {why}");
        solved += usize::from(p.is_some());
    }
    assert_eq!(solved, 5);
}
