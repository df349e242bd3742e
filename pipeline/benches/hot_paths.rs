//! Criterion benches of each hot path on its own (the table of `BENCHMARKS.md`):
//! `cargo bench -p pipeline --bench hot_paths`. The stages whole are in `stages`, the planner's
//! searches in `planning`.

#![allow(clippy::unwrap_used, missing_docs)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use pipeline::barrier::build_barriers;
use pipeline::grid::{GridBuilder, inflate};
use pipeline::ground::GroundEstimator;
use pipeline::ingest::SensorCloud;
use pipeline::msg::PointCloud2;
use pipeline::plan::{Clarabel, ClosedForm, NodeIndex, QpSolver, Row, World};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The first LiDAR sweep of lab_room, in the planning frame, as the ground stage gets it.
fn first_sweep(cfg: &pipeline::Config) -> SensorCloud {
    let bytes = std::fs::read(root().join("recordings/lab_room.mcap")).unwrap();
    let mut first = None;
    pipeline::ingest::ingest(std::io::Cursor::new(bytes), "lab_room", &cfg.ingest, |c| {
        if first.is_none() && c.topic == "/velodyne_points" {
            first = Some(c);
        }
    })
    .unwrap();
    first.unwrap()
}

/// A depth camera's frame of `w` x `h` pixels, in the camera's frame placed 1.2 m above the
/// floor with x forward and z up (points in metres; rays that meet nothing within 3.5 m are
/// no return and left out): the floor, and a wall 2.5 m ahead.
fn depth_frame(w: usize, h: usize) -> Vec<[f32; 3]> {
    let (hfov, vfov, pitch) = (87f64.to_radians(), 58f64.to_radians(), 35f64.to_radians());
    let mut out = Vec::with_capacity(w * h);
    for v in 0..h {
        for u in 0..w {
            let az = (u as f64 / (w - 1) as f64 - 0.5) * hfov;
            let el = -pitch - (v as f64 / (h - 1) as f64 - 0.5) * vfov;
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            // The floor at z = -1.2 and the wall at x = 2.5: the nearer hit.
            let t_floor = if d[2] < 0.0 {
                -1.2 / d[2]
            } else {
                f64::INFINITY
            };
            let t_wall = 2.5 / d[0];
            let t = t_floor.min(t_wall);
            if t <= 3.5 {
                out.push(d.map(|c| (c * t) as f32));
            }
        }
    }
    out
}

fn hot(c: &mut Criterion) {
    let cfg = pipeline::Config::default();

    // Decoding: a real 32-ring sweep (Cloudini's sample, 1.66 MB) and every point walked.
    let real =
        std::fs::read(root().join("pipeline/tests/data/pointcloud2_32ring_cloudini.cdr")).unwrap();
    let mut g = c.benchmark_group("decode");
    g.throughput(Throughput::Bytes(real.len() as u64));
    g.bench_function("pointcloud2_cdr_and_walk", |b| {
        b.iter(|| {
            let pc = PointCloud2::from_cdr(black_box(&real)).unwrap();
            let mut s = 0.0;
            pc.for_each_point(["x", "y", "z"], |[x, y, z]| s += x + y + z)
                .unwrap();
            s
        })
    });
    g.finish();

    // Ground removal and the grid update, one VLP-16 sweep each.
    let sweep = first_sweep(&cfg);
    println!("one sweep: {} points", sweep.points.len());
    c.bench_function("ground/ransac_one_sweep", |b| {
        b.iter(|| {
            let mut est = GroundEstimator::new(cfg.ground.clone());
            est.segment(black_box(&sweep), &mut ChaCha8Rng::seed_from_u64(1))
                .unwrap()
        })
    });
    let seg = GroundEstimator::new(cfg.ground.clone())
        .segment(&sweep, &mut ChaCha8Rng::seed_from_u64(1))
        .unwrap();
    // Marking and clearing by ray: the same sweep added again and again to one builder.
    let mut builder = GridBuilder::new(cfg.grid.clone());
    c.bench_function("grid/update_one_sweep", |b| {
        b.iter(|| builder.add(black_box(&seg)))
    });

    // The live map: the same sweep as a robot's frame (points relative to the sensor, float32),
    // through ground removal, the grid update with forgetting, and the footprint.
    let (local, world_from_base) = pipeline::live::frame_points(&sweep);
    let mut live = pipeline::live::LiveMap::new(&cfg);
    let frame = pipeline::live::LiveFrame {
        stream: "upper-velodyne-vlp16/depth/points",
        kind: pipeline::ingest::SensorKind::Lidar,
        stamp_ns: 0,
        points: &local,
        world_from_base,
        base_from_sensor: nalgebra::Isometry3::identity(),
    };
    // Each add 0.1 s after the last, so that ageing's clock runs as on a robot.
    let mut k = 0u64;
    c.bench_function("live/one_sweep_to_map", |b| {
        b.iter(|| {
            k += 1;
            let f = pipeline::live::LiveFrame {
                stamp_ns: k * 100_000_000,
                ..frame
            };
            live.add(black_box(&f)).unwrap()
        })
    });

    // A 848 x 480 depth frame (407,040 points): a camera 1.2 m up, pitched 35 degrees down,
    // 87 x 58 degrees, seeing the floor and a wall 2.5 m ahead; decimated as live maps
    // decimate (half a cell), then into the map.
    let depth = depth_frame(848, 480);
    let mut live_depth = pipeline::live::LiveMap::new(&cfg);
    let voxel = pipeline::live::depth_voxel_m(&cfg);
    println!(
        "one depth frame: {} points, {} after decimation",
        depth.len(),
        pipeline::ingest::decimate(&depth, voxel).len()
    );
    let mut k = 0u64;
    c.bench_function("live/one_depth_frame_to_map", |b| {
        b.iter(|| {
            k += 1;
            let kind = pipeline::ingest::SensorKind::Depth;
            let points = pipeline::ingest::for_the_grid(voxel, kind, black_box(&depth));
            live_depth
                .add(&pipeline::live::LiveFrame {
                    stream: "forward-chest-realsense-d435/depth/points",
                    kind,
                    stamp_ns: k * 66_666_667,
                    points: &points,
                    world_from_base: nalgebra::Isometry3::identity(),
                    base_from_sensor: nalgebra::Isometry3::translation(0.0, 0.0, 1.2),
                })
                .unwrap()
        })
    });

    // One window: a map with one obstacle is one window, fitted and certified.
    let one = pipeline::sim::maps::scattered(3, (10.0, 8.0), 1);
    let one_inflated = inflate(&one.grid, cfg.inflation_m);
    c.bench_function("barrier/one_window_fit_and_certify", |b| {
        b.iter(|| build_barriers(&one.grid, &one_inflated, &[], &cfg.barrier).unwrap())
    });

    // The CBF-QP, ten rows, with each solver.
    let rows: Vec<Row> = (0..10)
        .map(|k| Row {
            a: 0.3 + 0.05 * k as f64,
            b: -0.1 + 0.02 * k as f64,
        })
        .collect();
    c.bench_function("qp/closed_form_10_rows", |b| {
        b.iter(|| ClosedForm.solve(black_box(&rows), 0.0, [-1.0, 1.0]))
    });
    let mut clarabel = Clarabel::default();
    c.bench_function("qp/clarabel_10_rows", |b| {
        b.iter(|| clarabel.solve(black_box(&rows), 0.0, [-1.0, 1.0]))
    });

    // One exact edge check (grid cells and every barrier's Bernstein bound along a 2 m chord)
    // on lab_room's map.
    let bytes = std::fs::read(root().join("recordings/lab_room.mcap")).unwrap();
    let grid = pipeline::perception::perceive(std::io::Cursor::new(&bytes), "lab_room", &cfg)
        .unwrap()
        .grid;
    let inflated = inflate(&grid, cfg.inflation_m);
    let (start, goal) = ([6.5, 4.0], [3.6, 3.0]);
    let (barriers, _) = build_barriers(&grid, &inflated, &[start, goal], &cfg.barrier).unwrap();
    let world = World::new(&grid, &inflated, &barriers);
    // The first 2 m chord from a traversable cell (in eight headings) that passes: a check
    // that walks the whole edge, not one that stops at its first cell.
    let (a, e) = (0..grid.width * grid.height)
        .step_by(7)
        .filter(|&i| inflated.traversable[i])
        .flat_map(|i| {
            let p = grid.cell_center(i % grid.width, i / grid.width);
            (0..8).map(move |k| {
                let t = k as f64 * std::f64::consts::FRAC_PI_4;
                (p, [p[0] + 2.0 * t.cos(), p[1] + 2.0 * t.sin()])
            })
        })
        .find(|&(a, e)| world.edge_ok(a, e))
        .unwrap();
    c.bench_function("edge/exact_check_2m", |b| {
        b.iter(|| world.edge_ok(black_box(a), black_box(e)))
    });

    // Nearest and near queries in a tree of 2,000 nodes.
    let mut idx = NodeIndex::default();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    use rand::RngExt;
    for id in 0..2000u32 {
        idx.add(
            [rng.random_range(0.0..10.0), rng.random_range(0.0..8.0)],
            id,
        );
    }
    c.bench_function("index/nearest_2000_nodes", |b| {
        b.iter(|| idx.nearest(black_box([4.2, 3.3])))
    });
    c.bench_function("index/near_0.8m_2000_nodes", |b| {
        b.iter(|| idx.within(black_box([4.2, 3.3]), 0.8))
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = hot
}
criterion_main!(benches);
