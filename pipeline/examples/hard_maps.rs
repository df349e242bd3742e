//! The planner on generated maps of benchmark kinds (`pipeline::sim::maps`), and the cases for
//! the side-by-side run against OMPL (`pipeline/benches/vs_ompl.py`):
//!
//! `cargo run --release -p pipeline --example hard_maps -- OUT_DIR [SEEDS]`
//!
//! For every case it writes `OUT_DIR/case_N.grid` (one byte per cell, row-major from the bottom
//! row: 1 where the inflated grid is traversable) and `OUT_DIR/cases.json` (map size, origin,
//! start, goal, inflation, our results per seed, and the length of the string-pulled shortest
//! 8-connected path over traversable cells, an any-angle reference).

#![allow(clippy::unwrap_used, missing_docs)]

use std::collections::BinaryHeap;
use std::time::Instant;

use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::inflate;
use pipeline::plan::plan_between;
use pipeline::plan::{PlanConfig, World, safe_chain};
use pipeline::sim::maps::{self, GeneratedMap};

/// The shortest 8-connected path (no corner cutting) over traversable cells, string-pulled
/// with the grid check: a close any-angle reference length.
fn reference_length(world: &World<'_>, a: [f64; 2], b: [f64; 2]) -> Option<f64> {
    let g = world.grid;
    let w = g.width;
    let ok = |c: i64, r: i64| {
        c >= 0
            && r >= 0
            && (c as usize) < g.width
            && (r as usize) < g.height
            && world.traversable[r as usize * w + c as usize]
    };
    let (s, t) = (g.cell_of(a)?, g.cell_of(b)?);
    let (s, t) = (s.1 * w + s.0, t.1 * w + t.0);
    let mut dist = vec![u64::MAX; w * g.height];
    let mut prev = vec![usize::MAX; w * g.height];
    let mut heap = BinaryHeap::new();
    dist[s] = 0;
    heap.push(std::cmp::Reverse((0u64, s)));
    while let Some(std::cmp::Reverse((d, i))) = heap.pop() {
        if i == t {
            break;
        }
        if d > dist[i] {
            continue;
        }
        let (c, r) = ((i % w) as i64, (i / w) as i64);
        pipeline::grid::steps8(c, r, ok, |cc, rr, diagonal| {
            let j = rr as usize * w + cc as usize;
            let nd = d + if diagonal { 1414 } else { 1000 };
            if nd < dist[j] {
                dist[j] = nd;
                prev[j] = i;
                heap.push(std::cmp::Reverse((nd, j)));
            }
        });
    }
    if dist[t] == u64::MAX {
        return None;
    }
    let mut chain = vec![b];
    let mut i = t;
    while i != s {
        chain.push(g.cell_center(i % w, i / w));
        i = prev[i];
    }
    chain.push(a);
    chain.reverse();
    // String pulling with the grid check alone.
    let mut len = 0.0;
    let mut k = 0;
    while k + 1 < chain.len() {
        let mut j = k + 1;
        while j + 1 < chain.len() && world.segment_on_grid(chain[k], chain[j + 1]) {
            j += 1;
        }
        len += (chain[j][0] - chain[k][0]).hypot(chain[j][1] - chain[k][1]);
        k = j;
    }
    Some(len)
}

/// The bench's families: (name, map, inflation).
fn cases() -> Vec<(String, GeneratedMap, f64)> {
    let mut v = vec![];
    for s in 1..=3 {
        for (corridor, cols, rows, inflation) in [
            (0.9, 6, 5, 0.35),
            (1.0, 6, 5, 0.35),
            (1.5, 6, 5, 0.4),
            (2.0, 5, 4, 0.4),
        ] {
            v.push((
                format!("maze {corridor:.1}"),
                maps::maze(s, cols, rows, corridor, 0.1),
                inflation,
            ));
        }
        // Moving AI's "64room" maps: 8 x 8 rooms of 64 cells; here 3.1 m rooms, 0.1 m walls.
        for door in [0.9, 1.0, 1.2] {
            v.push((
                format!("rooms {door:.1}"),
                maps::rooms(s, 8, 8, 3.1, 0.1, door),
                0.35,
            ));
        }
        v.push(("streets".into(), maps::streets(s, 4), 0.4));
        v.push(("walls".into(), maps::walls(s), 0.35));
    }
    // Dense clutter often closes every passage: six maps a density, so that several connect.
    for s in 1..=6 {
        for (share, box_m) in [
            (0.05, (0.05, 0.4)),
            (0.1, (0.1, 0.6)),
            (0.2, (0.4, 1.2)),
            (0.3, (0.8, 2.0)),
        ] {
            v.push((
                format!("clutter {:.0}%", share * 100.0),
                maps::clutter(s, share, box_m),
                0.25,
            ));
        }
    }
    v.push(("spiral".into(), maps::spiral(1.0), 0.35));
    v
}

fn main() {
    let mut args = std::env::args().skip(1);
    let out = std::path::PathBuf::from(args.next().unwrap_or_else(|| "out/hard_maps".into()));
    let seeds: u64 = args.next().map_or(5, |s| s.parse().unwrap());
    std::fs::create_dir_all(&out).unwrap();
    let mut list = vec![];
    let mut n = 0;
    for (family, m, inflation) in cases() {
        let g = &m.grid;
        let inflated = inflate(g, inflation);
        let pairs = m.pairs();
        let points: Vec<[f64; 2]> = pairs.iter().flatten().copied().collect();
        let t = Instant::now();
        let (barriers, bstats) =
            build_barriers(g, &inflated, &points, &BarrierConfig::default()).unwrap();
        let barriers_ms = t.elapsed().as_secs_f64() * 1e3;
        let world = World::new(g, &inflated, &barriers);
        let bytes: Vec<u8> = inflated.traversable.iter().map(|&t| u8::from(t)).collect();
        for [start, goal] in pairs {
            let reference = reference_length(&world, start, goal);
            let chain_exists = safe_chain(&world, start, goal).is_some();
            let mut runs = vec![];
            for seed in 1..=seeds {
                let r = plan_between(
                    &world,
                    start,
                    None,
                    goal,
                    None,
                    &PlanConfig::default(),
                    seed,
                );
                runs.push(match r.unwrap() {
                    pipeline::plan::Outcome::Solved(p) => serde_json::json!({
                        "solved": true, "first_solution_ms": p.stats.first_solution_ms,
                        "path_length_m": p.stats.path_length_m,
                        "guide_solution": p.stats.guide_solution,
                    }),
                    other => serde_json::json!({"solved": false, "outcome": format!("{other:?}")}),
                });
            }
            std::fs::write(out.join(format!("case_{n}.grid")), &bytes).unwrap();
            println!(
                "{n:3} {family:12} {:4}x{:4} inflation {inflation}: barriers {barriers_ms:.1} ms ({} core cells given up), chain {chain_exists}, reference {:.2} m",
                g.width,
                g.height,
                bstats.core_cells_given_up,
                reference.unwrap_or(f64::NAN)
            );
            list.push(serde_json::json!({
                "case": n, "family": family, "width": g.width, "height": g.height,
                "resolution_m": g.resolution_m, "origin": g.origin, "start": start, "goal": goal,
                "inflation_m": inflation, "reference_length_m": reference,
                "chain_exists": chain_exists, "ours": runs,
            }));
            n += 1;
        }
    }
    std::fs::write(
        out.join("cases.json"),
        serde_json::to_string_pretty(&list).unwrap(),
    )
    .unwrap();
}
