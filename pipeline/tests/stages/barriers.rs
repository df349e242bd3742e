//! Stage two on the bundled maps (perceived and ground truth) and on awkward input.

#![allow(clippy::unwrap_used)]

use pipeline::barrier::{BarrierConfig, BarrierSet, BarrierStats, Solver, build_barriers};
use pipeline::grid::{Cell, OccupancyGrid, inflate, read_map};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn perceived(name: &str) -> OccupancyGrid {
    let f = std::fs::File::open(root().join(format!("recordings/{name}.mcap"))).unwrap();
    pipeline::perception::perceive(
        std::io::BufReader::new(f),
        name,
        &pipeline::Config::default(),
    )
    .unwrap()
    .grid
}

fn run(g: &OccupancyGrid, points: &[[f64; 2]], cfg: &BarrierConfig) -> (BarrierSet, BarrierStats) {
    build_barriers(g, &inflate(g, 0.4), points, cfg).unwrap()
}

const SCENES: [(&str, [f64; 2], [f64; 2]); 3] = [
    ("lab_room", [6.5, 4.0], [3.6, 3.0]),
    ("paper_single", [0.9, 0.8], [7.45, 6.8]),
    ("paper_three", [0.9, 0.8], [7.45, 6.8]),
];

#[test]
fn bundled_maps_are_certified_with_little_free_space_given_up() {
    for (name, start, goal) in SCENES {
        for (kind, g) in [
            ("perceived", perceived(name)),
            (
                "ground truth",
                read_map(&root().join(format!("recordings/{name}_gt.yaml"))).unwrap(),
            ),
        ] {
            let (set, s) = run(&g, &[start, goal], &BarrierConfig::default());
            println!(
                "{name} {kind}: {} barriers, {} of {} free cells given up",
                s.barriers, s.false_unsafe_cells, s.free_cells_in_windows
            );
            assert_eq!(s.false_safe_cells, 0, "{name} {kind}");
            assert!(
                s.false_unsafe_cells * 20 <= s.free_cells_in_windows,
                "{name} {kind}: {s:?}"
            );
            assert!(
                set.is_safe(start) && set.is_safe(goal),
                "{name} {kind}: endpoints safe"
            );
            assert!(
                set.min_h(start).is_none_or(|h| h > 0.0) && set.min_h(goal).is_none_or(|h| h > 0.0),
                "{name} {kind}: strictly safe"
            );
            // Independently of the builder: sample 9 points in every inflated-occupied cell.
            let inf = inflate(&g, 0.4);
            for r in 0..g.height {
                for c in 0..g.width {
                    if !inf.occupied[r * g.width + c] {
                        continue;
                    }
                    let (lo, hi) = g.cell_box(c, r);
                    for a in 0..3 {
                        for b in 0..3 {
                            let p = [
                                lo[0] + (hi[0] - lo[0]) * a as f64 / 2.0,
                                lo[1] + (hi[1] - lo[1]) * b as f64 / 2.0,
                            ];
                            assert!(
                                !set.is_safe(p),
                                "{name} {kind}: {p:?} in an obstacle is called safe"
                            );
                        }
                    }
                }
            }
        }
    }
}

/// `barriers.json` is enough to evaluate every barrier without this code.
#[test]
fn barriers_json_evaluates_without_this_code() {
    let g = read_map(&root().join("recordings/paper_three_gt.yaml")).unwrap();
    let (set, _) = run(&g, &[], &BarrierConfig::default());
    let json =
        serde_json::to_string(&serde_json::json!({"inflation_m": 0.4, "barriers": set.barriers}))
            .unwrap();
    let v: serde_json::Value = serde_json::from_str(&json).unwrap();
    let list = v["barriers"].as_array().unwrap();
    assert_eq!(list.len(), set.barriers.len());
    let f = |b: &serde_json::Value, k: &str, i: usize| b[k][i].as_f64().unwrap();
    let mut checked = 0;
    for (b, ours) in list.iter().zip(&set.barriers) {
        // Degree 4 (15 monomials), or a constant window over inflated cells only.
        let n = b["monomials"].as_array().unwrap().len();
        assert!(n == 15 || n == 1, "{n} monomials");
        for k in 0..25 {
            let (x0, y0, x1, y1) = (
                b["window"]["min"][0].as_f64().unwrap(),
                b["window"]["min"][1].as_f64().unwrap(),
                b["window"]["max"][0].as_f64().unwrap(),
                b["window"]["max"][1].as_f64().unwrap(),
            );
            let p = [
                x0 + (x1 - x0) * (k % 5) as f64 / 4.0,
                y0 + (y1 - y0) * (k / 5) as f64 / 4.0,
            ];
            let u = (p[0] - f(b, "center", 0)) / f(b, "scale", 0);
            let w = (p[1] - f(b, "center", 1)) / f(b, "scale", 1);
            let h: f64 = b["monomials"]
                .as_array()
                .unwrap()
                .iter()
                .zip(b["coefficients"].as_array().unwrap())
                .map(|(m, c)| {
                    c.as_f64().unwrap()
                        * u.powi(m[0].as_i64().unwrap() as i32)
                        * w.powi(m[1].as_i64().unwrap() as i32)
                })
                .sum();
            assert!(
                (h - ours.h(p)).abs() <= 1e-9 * h.abs().max(1.0),
                "{h} vs {}",
                ours.h(p)
            );
            checked += 1;
        }
    }
    assert!(checked > 100);
}

#[test]
fn newton_and_bfgs_agree_on_a_real_map() {
    let g = read_map(&root().join("recordings/paper_single_gt.yaml")).unwrap();
    let (a, sa) = run(
        &g,
        &[],
        &BarrierConfig {
            refits: 0,
            ..Default::default()
        },
    );
    let (b, sb) = run(
        &g,
        &[],
        &BarrierConfig {
            refits: 0,
            solver: Solver::Bfgs,
            ..Default::default()
        },
    );
    assert_eq!((sa.false_safe_cells, sb.false_safe_cells), (0, 0));
    assert!(
        sb.solver_iterations > 3 * sa.solver_iterations,
        "{} vs {}",
        sb.solver_iterations,
        sa.solver_iterations
    );
    // The same windows, with the same zero sets wherever they decide a cell.
    assert_eq!(a.barriers.len(), b.barriers.len());
    let mut differ = 0;
    let mut total = 0;
    for r in 0..g.height {
        for c in 0..g.width {
            let p = g.cell_center(c, r);
            total += 1;
            differ += usize::from(a.is_safe(p) != b.is_safe(p));
        }
    }
    assert!(
        differ * 1000 <= total,
        "{differ} of {total} cells classified differently"
    );
}

#[test]
fn awkward_maps() {
    let cfg = BarrierConfig::default();
    // Empty (all free): no barriers.
    let g = OccupancyGrid::new([0.0, 0.0], 0.05, 40, 40, Cell::Free);
    let (set, s) = run(&g, &[[1.0, 1.0]], &cfg);
    assert_eq!((set.barriers.len(), s.false_safe_cells), (0, 0));
    assert!(set.is_safe([1.0, 1.0]));
    // All obstacle: every cell unsafe, nothing given up (there is no free cell).
    let g = OccupancyGrid::new([0.0, 0.0], 0.05, 40, 30, Cell::Occupied);
    let (set, s) = run(&g, &[], &cfg);
    assert_eq!(s.false_safe_cells, 0);
    assert!(!set.is_safe([1.0, 0.7]) && !set.barriers.is_empty());
    // One-cell obstacles (after inflation 0.4 m, discs), scattered, and a one-class window.
    let mut g = OccupancyGrid::new([-1.0, -1.0], 0.05, 100, 100, Cell::Free);
    for (c, r) in [(10, 10), (50, 52), (90, 15), (30, 80)] {
        g.set(c, r, Cell::Occupied);
    }
    let (set, s) = run(&g, &[[0.0, 2.0]], &cfg);
    assert_eq!(s.false_safe_cells, 0);
    assert!(
        s.false_unsafe_cells * 20 <= s.free_cells_in_windows,
        "{s:?}"
    );
    assert!(set.is_safe([0.0, 2.0]));
    // A map of 10^7 cells: sensible and bounded (one obstacle, the rest free).
    let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 4000, 2500, Cell::Free);
    g.set(2000, 1200, Cell::Occupied);
    let t = std::time::Instant::now();
    let (set, s) = run(&g, &[], &cfg);
    assert_eq!(s.false_safe_cells, 0);
    assert!(
        (1..=4).contains(&set.barriers.len()),
        "{} barriers for one obstacle",
        set.barriers.len()
    );
    assert!(t.elapsed().as_secs() < 20);
    // A bad config is an error, not a panic.
    assert!(
        build_barriers(
            &g,
            &inflate(&g, 0.4),
            &[],
            &BarrierConfig {
                degree: 9,
                ..Default::default()
            }
        )
        .is_err()
    );
}

#[test]
fn same_input_same_barriers_whatever_the_threads() {
    let g = perceived("paper_three");
    let (a, _) = run(
        &g,
        &[],
        &BarrierConfig {
            threads: 1,
            ..Default::default()
        },
    );
    let (b, _) = run(
        &g,
        &[],
        &BarrierConfig {
            threads: 2,
            ..Default::default()
        },
    );
    assert_eq!(a.barriers, b.barriers);
}
