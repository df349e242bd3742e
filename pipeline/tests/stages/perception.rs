//! Stage one on the bundled recordings against their ground truth, and on bad input.

#![allow(clippy::unwrap_used)]

use pipeline::grid::{Cell, OccupancyGrid, inflate, read_map};
use pipeline::perception::perceive;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(name: &str) -> (pipeline::perception::Perception, OccupancyGrid) {
    let path = root().join(format!("recordings/{name}.mcap"));
    let f = std::fs::File::open(&path).unwrap();
    let p = perceive(
        std::io::BufReader::new(f),
        name,
        &pipeline::Config::default(),
    )
    .unwrap();
    let gt = read_map(&root().join(format!("recordings/{name}_gt.yaml"))).unwrap();
    (p, gt)
}

/// The cell of `b` holding the centre of cell (c, r) of `a`.
fn at(a: &OccupancyGrid, b: &OccupancyGrid, c: usize, r: usize) -> Option<(usize, usize)> {
    b.cell_of(a.cell_center(c, r))
}

#[derive(Debug)]
struct Quality {
    /// Ground-truth obstacle cells the planner could enter on the perceived map.
    unsafe_cells: usize,
    /// Perceived occupied cells more than 0.1 m from any ground-truth obstacle cell.
    false_obstacles: usize,
    occupied: usize,
    /// Ground-truth free cells (inside the walls) perceived free.
    free_seen: f64,
}

fn quality(p: &OccupancyGrid, gt: &OccupancyGrid) -> Quality {
    let inf = inflate(p, 0.4);
    let mut q = Quality {
        unsafe_cells: 0,
        false_obstacles: 0,
        occupied: 0,
        free_seen: 0.0,
    };
    let (mut free_gt, mut free_both) = (0, 0);
    for r in 0..gt.height {
        for c in 0..gt.width {
            let in_p = at(gt, p, c, r);
            match gt.get(c, r) {
                Cell::Occupied => {
                    if in_p.is_some_and(|(pc, pr)| inf.traversable[pr * p.width + pc]) {
                        q.unsafe_cells += 1;
                    }
                }
                _ => {
                    free_gt += 1;
                    if in_p.is_some_and(|(pc, pr)| p.get(pc, pr) == Cell::Free) {
                        free_both += 1;
                    }
                }
            }
        }
    }
    q.free_seen = free_both as f64 / free_gt as f64;
    for r in 0..p.height {
        for c in 0..p.width {
            if p.get(c, r) != Cell::Occupied {
                continue;
            }
            q.occupied += 1;
            let ctr = p.cell_center(c, r);
            let near = (-2..=2).any(|dy| {
                (-2..=2).any(|dx| {
                    let q = [ctr[0] + dx as f64 * 0.05, ctr[1] + dy as f64 * 0.05];
                    gt.cell_of(q)
                        .is_some_and(|(gc, gr)| gt.get(gc, gr) == Cell::Occupied)
                })
            });
            if !near && gt.cell_of(ctr).is_some() {
                q.false_obstacles += 1;
            }
        }
    }
    q
}

#[test]
fn bundled_recordings_give_safe_maps() {
    for name in ["lab_room", "paper_single", "paper_three"] {
        let (p, gt) = run(name);
        let s = &p.summary.stats;
        assert_eq!(
            (s.clouds, s.skipped_no_tf, s.skipped_undecodable),
            (14, 0, 0),
            "{name}"
        );
        assert!(p.summary.trajectory.len() > 700, "{name}: trajectory");
        let q = quality(&p.grid, &gt);
        println!("{name}: {q:?}, planes {:?}", p.planes);
        assert_eq!(q.unsafe_cells, 0, "{name}: obstacle cells left traversable");
        assert!(q.false_obstacles * 100 <= q.occupied, "{name}: {q:?}");
        assert!(q.free_seen > 0.6, "{name}: {q:?}");
    }
}
