//! Criterion benches of the stages on the bundled recordings:
//! `cargo bench -p pipeline --bench stages`.

#![allow(clippy::unwrap_used, missing_docs)]

use criterion::{Criterion, criterion_group, criterion_main};
use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::inflate;

fn recording(name: &str) -> Vec<u8> {
    std::fs::read(format!(
        "{}/../recordings/{name}.mcap",
        env!("CARGO_MANIFEST_DIR")
    ))
    .unwrap()
}

fn stages(c: &mut Criterion) {
    let cfg = pipeline::Config::default();
    for (name, start, goal) in [
        ("paper_single", [0.9, 0.8], [7.45, 6.8]),
        ("paper_three", [0.9, 0.8], [7.45, 6.8]),
        ("lab_room", [6.5, 4.0], [3.6, 3.0]),
    ] {
        let bytes = recording(name);
        c.bench_function(&format!("perceive/{name}"), |b| {
            b.iter(|| {
                pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg).unwrap()
            })
        });
        let grid = pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg)
            .unwrap()
            .grid;
        let inflated = inflate(&grid, cfg.inflation_m);
        c.bench_function(&format!("inflate/{name}"), |b| {
            b.iter(|| inflate(&grid, cfg.inflation_m))
        });
        c.bench_function(&format!("barriers/{name}"), |b| {
            b.iter(|| {
                build_barriers(&grid, &inflated, &[start, goal], &BarrierConfig::default()).unwrap()
            })
        });
        // The whole run as replay does it (perceive, endpoints, barriers, plan), the
        // recording's own start and goal.
        c.bench_function(&format!("end_to_end/{name}"), |b| {
            b.iter(|| {
                let source = pipeline::run::Source::Recording(std::io::Cursor::new(&bytes));
                pipeline::run::run(name, source, &cfg, None, None, 1).unwrap()
            })
        });
    }
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = stages
}
criterion_main!(benches);
