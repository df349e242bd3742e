//! Generated maps of the kinds public planning benchmarks hold, for tests and benches: mazes,
//! grids of rooms joined by doors, random clutter, city blocks, thin and diagonal walls, and
//! spirals. Each is a seeded, deterministic `OccupancyGrid` (free and occupied cells, 0.05 m)
//! with a start and a goal far apart in free space.

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

use crate::grid::{Cell, OccupancyGrid};

/// Cell size of every generated map.
pub const RES_M: f64 = 0.05;

/// A generated map and where to plan on it.
#[derive(Debug, Clone)]
pub struct GeneratedMap {
    pub family: &'static str,
    pub grid: OccupancyGrid,
    pub start: [f64; 2],
    pub goal: [f64; 2],
    /// Further start/goal pairs far apart (the other diagonal, say), for benches that plan
    /// several queries on one map.
    pub more: Vec<[[f64; 2]; 2]>,
}

impl GeneratedMap {
    /// Every start/goal pair: `(start, goal)` first, then `more`.
    pub fn pairs(&self) -> Vec<[[f64; 2]; 2]> {
        let mut v = vec![[self.start, self.goal]];
        v.extend_from_slice(&self.more);
        v
    }
}

fn cells(m: f64) -> usize {
    (m / RES_M).round() as usize
}

/// Sets the cells of `[x0, x1) x [y0, y1)` (metres, clipped to the map).
pub fn fill(g: &mut OccupancyGrid, x0: f64, y0: f64, x1: f64, y1: f64, cell: Cell) {
    for r in cells(y0.max(0.0))..cells(y1).min(g.height) {
        for c in cells(x0.max(0.0))..cells(x1).min(g.width) {
            g.set(c, r, cell);
        }
    }
}

/// A perfect maze (depth-first, seeded) of `w` x `h` corridors `corridor_m` wide between walls
/// `wall_m` thick; start and goal in opposite corner corridors.
pub fn maze(seed: u64, w: usize, h: usize, corridor_m: f64, wall_m: f64) -> GeneratedMap {
    let pitch = corridor_m + wall_m;
    let (gw, gh) = (
        cells(w as f64 * pitch + wall_m),
        cells(h as f64 * pitch + wall_m),
    );
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, gw, gh, Cell::Occupied);
    let lo = |i: usize| wall_m + i as f64 * pitch;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut seen = vec![false; w * h];
    let mut stack = vec![(0usize, 0usize)];
    seen[0] = true;
    fill(
        &mut g,
        lo(0),
        lo(0),
        lo(0) + corridor_m,
        lo(0) + corridor_m,
        Cell::Free,
    );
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
        fill(&mut g, ax, ay, bx, by, Cell::Free);
        stack.push((nx, ny));
    }
    let mid = corridor_m / 2.0;
    GeneratedMap {
        family: "maze",
        grid: g,
        start: [lo(0) + mid, lo(0) + mid],
        goal: [lo(w - 1) + mid, lo(h - 1) + mid],
        more: vec![[
            [lo(w - 1) + mid, lo(0) + mid],
            [lo(0) + mid, lo(h - 1) + mid],
        ]],
    }
}

/// A grid of `nx` x `ny` rooms `room_m` across, walls `wall_m` thick, each inner wall with a
/// door `door_m` wide at a seeded place (a Moving AI "room" map in miniature).
pub fn rooms(
    seed: u64,
    nx: usize,
    ny: usize,
    room_m: f64,
    wall_m: f64,
    door_m: f64,
) -> GeneratedMap {
    let pitch = room_m + wall_m;
    let (gw, gh) = (
        cells(nx as f64 * pitch + wall_m),
        cells(ny as f64 * pitch + wall_m),
    );
    let (wm, hm) = (gw as f64 * RES_M, gh as f64 * RES_M);
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, gw, gh, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for i in 0..=nx {
        let x = i as f64 * pitch;
        fill(&mut g, x, 0.0, x + wall_m, hm, Cell::Occupied);
    }
    for j in 0..=ny {
        let y = j as f64 * pitch;
        fill(&mut g, 0.0, y, wm, y + wall_m, Cell::Occupied);
    }
    let place = |rng: &mut ChaCha8Rng| rng.random_range(0.1..(room_m - door_m - 0.1));
    for i in 1..nx {
        for j in 0..ny {
            let (x, y) = (
                i as f64 * pitch,
                j as f64 * pitch + wall_m + place(&mut rng),
            );
            fill(&mut g, x, y, x + wall_m, y + door_m, Cell::Free);
        }
    }
    for j in 1..ny {
        for i in 0..nx {
            let (x, y) = (
                i as f64 * pitch + wall_m + place(&mut rng),
                j as f64 * pitch,
            );
            fill(&mut g, x, y, x + door_m, y + wall_m, Cell::Free);
        }
    }
    let c = wall_m + room_m / 2.0;
    GeneratedMap {
        family: "rooms",
        grid: g,
        start: [c, c],
        goal: [(nx - 1) as f64 * pitch + c, (ny - 1) as f64 * pitch + c],
        more: vec![[
            [(nx - 1) as f64 * pitch + c, c],
            [c, (ny - 1) as f64 * pitch + c],
        ]],
    }
}

/// Random clutter: `share` of a 12 m x 9 m room's cells occupied by square boxes whose sides
/// are drawn from `box_m` (metres, at least one cell), the four corners kept clear 1 m across;
/// start and goal in opposite corners, the other diagonal as a second pair.
pub fn clutter(seed: u64, share: f64, box_m: (f64, f64)) -> GeneratedMap {
    let (w, h) = (240usize, 180usize);
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, w, h, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (lo, hi) = (cells(box_m.0).max(1), cells(box_m.1).max(1));
    let target = (share * (w * h) as f64) as usize;
    let mut placed = 0;
    while placed < target {
        let s = rng.random_range(lo..=hi);
        let (c, r) = (rng.random_range(0..w - s), rng.random_range(0..h - s));
        for dc in 0..s {
            for dr in 0..s {
                if g.get(c + dc, r + dr) == Cell::Free {
                    placed += 1;
                }
                g.set(c + dc, r + dr, Cell::Occupied);
            }
        }
    }
    let (wm, hm) = (w as f64 * RES_M, h as f64 * RES_M);
    for (x, y) in [
        (0.0, 0.0),
        (wm - 1.0, 0.0),
        (0.0, hm - 1.0),
        (wm - 1.0, hm - 1.0),
    ] {
        fill(&mut g, x, y, x + 1.0, y + 1.0, Cell::Free);
    }
    GeneratedMap {
        family: "clutter",
        grid: g,
        start: [0.5, 0.5],
        goal: [wm - 0.5, hm - 0.5],
        more: vec![[[wm - 0.5, 0.5], [0.5, hm - 0.5]]],
    }
}

/// A room of `size_m` with `n` seeded obstacles, boxes and cylinders of 0.4 to 1.6 m, none
/// within 1.5 m of the start and goal corners or overlapping another by less than 1 m of gap
/// (so that every obstacle keeps its own barrier): the scaling benchmarks' maps.
pub fn scattered(seed: u64, size_m: (f64, f64), n: usize) -> GeneratedMap {
    let (w, h) = (cells(size_m.0), cells(size_m.1));
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, w, h, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (start, goal) = ([0.75, 0.75], [size_m.0 - 0.75, size_m.1 - 0.75]);
    let mut placed: Vec<([f64; 2], f64)> = Vec::new();
    let mut tries = 0;
    while placed.len() < n && tries < 200 * n.max(1) {
        tries += 1;
        let r = rng.random_range(0.2..0.8);
        let c = [
            rng.random_range(r..size_m.0 - r),
            rng.random_range(r..size_m.1 - r),
        ];
        let near = |p: [f64; 2], d: f64| (c[0] - p[0]).hypot(c[1] - p[1]) < d;
        if near(start, 1.5 + r)
            || near(goal, 1.5 + r)
            || placed.iter().any(|&(q, rq)| near(q, r + rq + 1.0))
        {
            continue;
        }
        if rng.random_bool(0.5) {
            fill(
                &mut g,
                c[0] - r,
                c[1] - r,
                c[0] + r,
                c[1] + r,
                Cell::Occupied,
            );
        } else {
            for row in cells(c[1] - r)..cells(c[1] + r).min(h) {
                for col in cells(c[0] - r)..cells(c[0] + r).min(w) {
                    let (x, y) = ((col as f64 + 0.5) * RES_M, (row as f64 + 0.5) * RES_M);
                    if (x - c[0]).hypot(y - c[1]) <= r {
                        g.set(col, row, Cell::Occupied);
                    }
                }
            }
        }
        placed.push((c, r));
    }
    GeneratedMap {
        family: "scattered",
        grid: g,
        start,
        goal,
        more: vec![[[size_m.0 - 0.75, 0.75], [0.75, size_m.1 - 0.75]]],
    }
}

/// City blocks: `n` x `n` blocks of seeded sizes between streets 1.6 to 2.4 m wide.
pub fn streets(seed: u64, n: usize) -> GeneratedMap {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut xs = vec![0.0];
    for _ in 0..n {
        let street = rng.random_range(1.6..2.4);
        let block = rng.random_range(2.0..4.0);
        let last = xs[xs.len() - 1];
        xs.push(last + street);
        xs.push(last + street + block);
    }
    let size = xs[xs.len() - 1] + 2.0;
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, cells(size), cells(size), Cell::Free);
    for i in 0..n {
        for j in 0..n {
            let (x0, x1) = (xs[2 * i + 1], xs[2 * i + 2]);
            let (y0, y1) = (xs[2 * j + 1], xs[2 * j + 2]);
            fill(&mut g, x0, y0, x1, y1, Cell::Occupied);
        }
    }
    GeneratedMap {
        family: "streets",
        grid: g,
        start: [0.8, 0.8],
        goal: [size - 1.0, size - 1.0],
        more: vec![[[size - 1.0, 0.8], [0.8, size - 1.0]]],
    }
}

/// Thin (one cell) and diagonal walls across a 10 m x 8 m room, each with a gap 1.2 m wide.
pub fn walls(seed: u64) -> GeneratedMap {
    let (w, h) = (200usize, 160usize);
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, w, h, Cell::Free);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    for k in 0..4 {
        let x0 = 1.8 + 2.0 * k as f64;
        let slope = if k % 2 == 0 { 0.0 } else { 0.6 };
        let gap = rng.random_range(0.5..6.0);
        for r in 0..h {
            let y = (r as f64 + 0.5) * RES_M;
            if (y - gap).abs() < 0.6 {
                continue;
            }
            let x = x0 + slope * (y - 4.0) * 0.25;
            let c = cells(x).min(w - 1);
            g.set(c, r, Cell::Occupied);
            if slope != 0.0 {
                // Keep a diagonal wall closed where it steps a cell sideways.
                g.set((c + 1).min(w - 1), r, Cell::Occupied);
            }
        }
    }
    GeneratedMap {
        family: "walls",
        grid: g,
        start: [0.6, 4.0],
        goal: [9.4, 4.0],
        more: vec![[[0.6, 7.4], [9.4, 0.6]]],
    }
}

/// A square spiral of walls with corridors `corridor_m` wide, from the middle to the outside.
pub fn spiral(corridor_m: f64) -> GeneratedMap {
    let turns = 4;
    let pitch = corridor_m + 0.1;
    let size = 2.0 * turns as f64 * pitch + 2.0 * pitch;
    let n = cells(size);
    let mut g = OccupancyGrid::new([0.0, 0.0], RES_M, n, n, Cell::Free);
    let c = size / 2.0;
    // Concentric square rings, each opened on one side, alternating, so the way in winds.
    for k in 1..=turns {
        let r = k as f64 * pitch;
        let (x0, y0, x1, y1) = (c - r, c - r, c + r, c + r);
        let t = 0.1;
        fill(&mut g, x0, y0, x1 + t, y0 + t, Cell::Occupied);
        fill(&mut g, x0, y1, x1 + t, y1 + t, Cell::Occupied);
        fill(&mut g, x0, y0, x0 + t, y1 + t, Cell::Occupied);
        fill(&mut g, x1, y0, x1 + t, y1 + t, Cell::Occupied);
        // The opening: on the east side for odd rings, the west for even ones.
        let gx = if k % 2 == 1 { x1 } else { x0 };
        fill(
            &mut g,
            gx,
            c - corridor_m / 2.0,
            gx + t,
            c + corridor_m / 2.0,
            Cell::Free,
        );
    }
    GeneratedMap {
        family: "spiral",
        grid: g,
        start: [c, c],
        goal: [0.4, 0.4],
        more: vec![[[size - 0.4, size - 0.4], [c, c]]],
    }
}
