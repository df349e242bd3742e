//! Stage three on the maps perceived from the bundled recordings.

#![allow(clippy::unwrap_used)]

use std::collections::BinaryHeap;

use pipeline::barrier::{BarrierConfig, BarrierSet, build_barriers};
use pipeline::grid::{Inflated, OccupancyGrid, inflate};
use pipeline::plan::{NoPath, Outcome, Plan, PlanConfig, State, Which, World, plan};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

struct Map {
    grid: OccupancyGrid,
    inflated: Inflated,
    barriers: BarrierSet,
    start: [f64; 2],
    goal: [f64; 2],
}

impl Map {
    fn world(&self) -> World<'_> {
        World::new(&self.grid, &self.inflated, &self.barriers)
    }
}

fn perceived(name: &str, start: [f64; 2], goal: [f64; 2]) -> Map {
    let f = std::fs::File::open(root().join(format!("recordings/{name}.mcap"))).unwrap();
    let grid = pipeline::perception::perceive(
        std::io::BufReader::new(f),
        name,
        &pipeline::Config::default(),
    )
    .unwrap()
    .grid;
    let inflated = inflate(&grid, 0.4);
    let (barriers, _) =
        build_barriers(&grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap();
    Map {
        grid,
        inflated,
        barriers,
        start,
        goal,
    }
}

const SCENES: [(&str, [f64; 2], [f64; 2]); 3] = [
    ("lab_room", [6.5, 4.0], [3.6, 3.0]),
    ("paper_single", [0.9, 0.8], [7.45, 6.8]),
    ("paper_three", [0.9, 0.8], [7.45, 6.8]),
];

/// The shortest 8-connected path over cells that are traversable and where every active
/// barrier has h >= 0 (so conservatism is not charged twice), in metres.
fn grid_shortest(m: &Map, from: [f64; 2], to: [f64; 2]) -> f64 {
    let g = &m.grid;
    let ok: Vec<bool> = (0..g.width * g.height)
        .map(|i| {
            m.inflated.traversable[i] && m.barriers.is_safe(g.cell_center(i % g.width, i / g.width))
        })
        .collect();
    let (sc, sr) = g.cell_of(from).unwrap();
    let (gc, gr) = g.cell_of(to).unwrap();
    let mut dist = vec![f64::INFINITY; ok.len()];
    let mut heap = BinaryHeap::new();
    let s = sr * g.width + sc;
    dist[s] = 0.0;
    heap.push((std::cmp::Reverse((0.0f64 * 1e6) as u64), s));
    while let Some((std::cmp::Reverse(dk), i)) = heap.pop() {
        let d = dk as f64 / 1e6;
        if d > dist[i] + 1e-9 {
            continue;
        }
        if i == gr * g.width + gc {
            return d * g.resolution_m;
        }
        let (c, r) = ((i % g.width) as i64, (i / g.width) as i64);
        for (dc, dr) in [
            (-1i64, 0i64),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, -1),
            (-1, 1),
            (1, 1),
        ] {
            let (cc, rr) = (c + dc, r + dr);
            if cc < 0 || rr < 0 || cc >= g.width as i64 || rr >= g.height as i64 {
                continue;
            }
            let j = rr as usize * g.width + cc as usize;
            if !ok[j] {
                continue;
            }
            let nd = d + if dc != 0 && dr != 0 {
                std::f64::consts::SQRT_2
            } else {
                1.0
            };
            if nd < dist[j] {
                dist[j] = nd;
                heap.push((std::cmp::Reverse((nd * 1e6) as u64), j));
            }
        }
    }
    f64::INFINITY
}

fn run(m: &Map, cfg: &PlanConfig, seed: u64) -> Outcome {
    let theta = (m.goal[1] - m.start[1]).atan2(m.goal[0] - m.start[0]);
    plan(
        &m.world(),
        State {
            x: m.start[0],
            y: m.start[1],
            theta,
        },
        m.goal,
        None,
        cfg,
        &mut ChaCha8Rng::seed_from_u64(seed),
    )
    .unwrap()
}

/// The path of a search that must succeed.
fn solved(o: Outcome) -> Plan {
    match o {
        Outcome::Solved(p) => p,
        other => panic!("not solved: {other:?}"),
    }
}

#[test]
fn twenty_seeds_solve_every_bundled_map_near_the_shortest_grid_path() {
    for (name, start, goal) in SCENES {
        let m = perceived(name, start, goal);
        let mut ratios = vec![];
        let mut best = 0.0;
        for seed in 1..=20 {
            let p = solved(run(&m, &PlanConfig::default(), seed));
            // Endpoints in the inflated margin join by escape edges: compare the rest.
            let w = &p.waypoints;
            let (i0, i1) = (
                usize::from(p.stats.escape_start),
                w.len() - 1 - usize::from(p.stats.escape_goal),
            );
            best = grid_shortest(&m, w[i0].p(), w[i1].p());
            assert!(best.is_finite(), "{name}: no grid path");
            let planned: f64 = w[i0..=i1]
                .windows(2)
                .map(|e| (e[1].x - e[0].x).hypot(e[1].y - e[0].y))
                .sum();
            assert!(p.stats.solved, "{name} seed {seed}: {:?}", p.stats);
            let w = &p.waypoints;
            assert_eq!((w[0].x, w[0].y), (start[0], start[1]));
            assert_eq!((w[w.len() - 1].x, w[w.len() - 1].y), (goal[0], goal[1]));
            // Verified by the planner; check again here, independently of its own checks.
            for (k, e) in w.windows(2).enumerate() {
                let ok = if k < i0 {
                    m.world().escape_ok(e[0].p(), e[1].p())
                } else if k >= i1 {
                    m.world().escape_ok(e[1].p(), e[0].p())
                } else {
                    m.world().edge_ok(e[0].p(), e[1].p())
                };
                assert!(ok, "{name} seed {seed}: edge {k} fails");
            }
            if !p.stats.escape_start && !p.stats.escape_goal {
                assert!(
                    p.stats.min_clearance_m >= 0.4 - 1e-9,
                    "{name}: clearance {}",
                    p.stats.min_clearance_m
                );
            }
            ratios.push(planned / best);
        }
        ratios.sort_by(f64::total_cmp);
        println!(
            "{name}: grid path {best:.2} m, ratio median {:.3}, worst {:.3}",
            ratios[10], ratios[19]
        );
        assert!(ratios[19] <= 1.3, "{name}: {ratios:?}");
    }
}

#[test]
fn same_seed_same_path() {
    let (name, s, g) = SCENES[2];
    let m = perceived(name, s, g);
    let a = solved(run(&m, &PlanConfig::default(), 5));
    let b = solved(run(&m, &PlanConfig::default(), 5));
    assert_eq!(a.waypoints, b.waypoints);
    let c = solved(run(&m, &PlanConfig::default(), 6));
    assert_ne!(a.waypoints, c.waypoints);
}

/// With both gain sets, every accepted step (every tree edge) stays out of the inflated obstacles.
#[test]
fn accepted_steps_never_enter_inflated_obstacles_with_either_gains() {
    let (name, s, g) = SCENES[0];
    let m = perceived(name, s, g);
    for cfg in [PlanConfig::default(), PlanConfig::paper()] {
        let p = solved(run(&m, &cfg, 3));
        assert!(p.stats.solved && !p.edges.is_empty());
        for (a, b) in &p.edges {
            let mut inside = false;
            pipeline::grid::for_each_cell(*a, *b, m.grid.origin, m.grid.resolution_m, |c, r| {
                inside |=
                    c < 0 || r < 0 || m.inflated.occupied[r as usize * m.grid.width + c as usize];
            });
            assert!(
                !inside,
                "k0 {} k1 {}: edge {a:?} -> {b:?} enters the inflation",
                cfg.k0, cfg.k1
            );
            assert!(m.barriers.is_safe(*b));
        }
    }
}

#[test]
fn unreachable_goals_and_bad_endpoints() {
    let (name, s, g) = SCENES[1];
    let mut m = perceived(name, s, g);
    // A goal inside a raw obstacle (the L) and one off the map.
    m.goal = [4.0, 3.0];
    assert!(matches!(
        run(&m, &PlanConfig::default(), 1),
        Outcome::BadEndpoint {
            which: Which::Goal,
            ..
        }
    ));
    m.goal = [40.0, 3.0];
    assert!(matches!(
        run(&m, &PlanConfig::default(), 1),
        Outcome::BadEndpoint {
            which: Which::Goal,
            ..
        }
    ));
    // A goal walled off: box it in with occupied cells and re-inflate.
    let goal = [7.45, 6.8];
    let mut grid = m.grid.clone();
    let (gc, gr) = grid.cell_of(goal).unwrap();
    for k in 0..=30 {
        for (c, r) in [
            (gc - 15 + k, gr - 15),
            (gc - 15 + k, gr + 15),
            (gc - 15, gr - 15 + k),
            (gc + 15, gr - 15 + k),
        ] {
            grid.set(c, r, pipeline::grid::Cell::Occupied);
        }
    }
    let inflated = inflate(&grid, 0.4);
    let (barriers, _) = build_barriers(&grid, &inflated, &[], &BarrierConfig::default()).unwrap();
    let boxed = Map {
        grid,
        inflated,
        barriers,
        start: m.start,
        goal,
    };
    let t = std::time::Instant::now();
    assert!(matches!(
        run(&boxed, &PlanConfig::default(), 1),
        Outcome::NoPath {
            why: NoPath::Grid,
            ..
        }
    ));
    assert!(
        t.elapsed().as_millis() < 1000,
        "the flood fill answers at once"
    );
}

#[test]
fn a_start_in_the_inflated_margin_leaves_by_an_escape_edge() {
    let (name, s, g) = SCENES[1];
    let mut m = perceived(name, s, g);
    // 0.25 m from the L's left face (x = 3.0): inside the 0.4 m margin, outside the obstacle.
    m.start = [2.75, 3.0];
    let p = solved(run(&m, &PlanConfig::default(), 1));
    assert!(p.stats.solved && p.stats.escape_start, "{:?}", p.stats);
    let w = &p.waypoints;
    assert_eq!((w[0].x, w[0].y), (2.75, 3.0));
    assert!(m.world().escape_ok(w[0].p(), w[1].p()));
    assert!(m.world().point_ok(w[1].p()));
}

/// A start a micrometre outside the inflation boundary is never refused where a deeper one
/// (inside the margin, by an escape edge) is accepted: the barriers keep it strictly safe (a
/// window that cannot is split, and at the smallest size replaced by constant windows over its
/// inflated cells only), and the planner starts from it.
#[test]
fn a_start_just_outside_the_inflation_is_planned_from() {
    let (name, s, g) = SCENES[1];
    let base = perceived(name, s, g);
    let grid = &base.grid;
    for k in 0..9 {
        let y = 2.2 + 0.2 * k as f64;
        // From inside the margin (x = 2.75, 0.25 m from the L's face at x = 3.0) outwards to
        // the first traversable cell; the start sits 1 um inside it, at its edge.
        let mut x = 2.75;
        let (c, r) = loop {
            let (c, r) = grid.cell_of([x, y]).unwrap();
            if base.inflated.traversable[r * grid.width + c] {
                break (c, r);
            }
            x -= grid.resolution_m;
        };
        let (_, hi) = grid.cell_box(c, r);
        let start = [hi[0] - 1e-6, y];
        assert_eq!(
            base.inflated.place(grid, start),
            pipeline::grid::Place::Traversable
        );
        let (barriers, _) =
            build_barriers(grid, &base.inflated, &[start, g], &BarrierConfig::default()).unwrap();
        assert!(
            barriers.min_h(start).is_none_or(|h| h > 0.0),
            "y = {y}: not strictly safe"
        );
        let m = Map {
            grid: grid.clone(),
            inflated: base.inflated.clone(),
            barriers,
            start,
            goal: g,
        };
        let p = solved(run(&m, &PlanConfig::default(), 1));
        assert!(
            p.stats.solved && !p.stats.escape_start,
            "y = {y}: {:?}",
            p.stats
        );
        assert_eq!((p.waypoints[0].x, p.waypoints[0].y), (start[0], start[1]));
    }
}
