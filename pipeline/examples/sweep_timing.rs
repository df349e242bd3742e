//! What one LiDAR sweep costs the live map, sweep by sweep: a robot patrolling lab_room's scene
//! (`recordings/scenes/lab_room.toml`: a 3 m x 1.6 m loop round its chairs, 200 poses to a
//! lap, as `an_hour_of_sweeps_stays_within_150_mb` walks it), each VLP-16 sweep rendered by the
//! simulator beforehand and then added in order to one live map, `LAPS` laps over (the map keeps
//! what it had, as a robot walking the room again would). Each sweep is timed alone, so the
//! figures are the median, the 99th percentile and the slowest sweep (criterion's
//! `live/one_sweep_to_map` gives means of many adds of one sweep from one pose).
//!
//! `cargo run --release -p pipeline --example sweep_timing -- [LAPS]`

#![allow(clippy::unwrap_used, missing_docs)]

use std::time::Instant;

use pipeline::Config;
use pipeline::ingest::SensorKind;
use pipeline::live::{LiveFrame, LiveMap};
use rand::SeedableRng;

fn pct(v: &[f64], p: f64) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() as f64 - 1.0) * p).round() as usize]
}

fn main() {
    let laps: usize = std::env::args()
        .nth(1)
        .map_or(5, |s| s.parse().expect("LAPS is a number"));
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../recordings/scenes/lab_room.toml"
    );
    let scene = pipeline::sim::Scene::from_toml(&std::fs::read_to_string(path).unwrap()).unwrap();
    let world = pipeline::sim::World::new(&scene).unwrap();
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(1);
    let patrol =
        pipeline::sim::patrol(&scene, &world, [5.0, 3.7], [1.5, 0.8], 200, &mut rng).unwrap();
    let (base_from_sensor, lap) = (patrol.base_from_sensor, patrol.sweeps);
    let points: Vec<f64> = lap.iter().map(|(_, p)| p.len() as f64).collect();
    let cfg = Config::default();
    let mut live = LiveMap::new(&cfg);
    let (mut first, mut rest) = (Vec::new(), Vec::new());
    for l in 0..laps {
        for (k, (base, pts)) in lap.iter().enumerate() {
            let frame = LiveFrame {
                stream: "upper-velodyne-vlp16/depth/points",
                kind: SensorKind::Lidar,
                stamp_ns: (l * lap.len() + k) as u64 * 100_000_000,
                points: pts,
                world_from_base: *base,
                base_from_sensor,
            };
            let t = Instant::now();
            live.add(&frame).unwrap();
            let ms = t.elapsed().as_secs_f64() * 1e3;
            if l == 0 {
                first.push(ms)
            } else {
                rest.push(ms)
            }
        }
    }

    let line = |what: &str, ms: &[f64]| {
        println!(
            "{what}: {} sweeps, median {:.2} ms, p99 {:.2} ms, slowest {:.2} ms, fastest {:.2} ms",
            ms.len(),
            pct(ms, 0.5),
            pct(ms, 0.99),
            pct(ms, 1.0),
            pct(ms, 0.0)
        )
    };
    println!(
        "lab_room patrol, sweeps of {} to {} points (median {})",
        pct(&points, 0.0),
        pct(&points, 1.0),
        pct(&points, 0.5)
    );
    line("first lap (the map growing)", &first);
    if !rest.is_empty() {
        line("later laps", &rest);
        // Each pose's fastest add over the later laps: what the VM's noise leaves alone.
        let best: Vec<f64> = (0..lap.len())
            .map(|k| {
                rest.iter()
                    .skip(k)
                    .step_by(lap.len())
                    .copied()
                    .fold(f64::MAX, f64::min)
            })
            .collect();
        line("later laps, each pose's fastest", &best);
    }
    // What the map holds at the end, as one number: a change that should leave the maps as they
    // were (a faster walk) must leave it too.
    use std::hash::{Hash, Hasher};
    let grid = live.grid().unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    grid.cells.hash(&mut h);
    let mut sample = live.obstacle_sample();
    sample.sort_by(|a, b| a.partial_cmp(b).unwrap());
    for p in &sample {
        p.map(f32::to_bits).hash(&mut h);
    }
    let occupied = grid
        .cells
        .iter()
        .filter(|c| **c == pipeline::grid::Cell::Occupied)
        .count();
    println!(
        "the map at the end: {} x {} cells, {occupied} occupied, {} obstacle points, fingerprint {:016x}",
        grid.width,
        grid.height,
        sample.len(),
        h.finish()
    );
}
