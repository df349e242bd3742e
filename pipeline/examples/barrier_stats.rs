//! Stage two on the bundled recordings, with its statistics: barriers, fits, splits, lowered
//! offsets, solver iterations, false-safe and false-unsafe cells, and the median time of
//! `REPS` runs (default 1) on `THREADS` threads (default 2); `MAP` picks one recording. `RUST_LOG=pipeline::barrier=trace` adds one line per window.
//!
//! `REPS=20 cargo run --release -p pipeline --example barrier_stats`

#![allow(clippy::unwrap_used, missing_docs)]
use pipeline::barrier::{BarrierConfig, build_barriers};
use pipeline::grid::inflate;

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .init();
    let cfg = pipeline::Config::default();
    let reps: usize = std::env::var("REPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let bcfg = BarrierConfig {
        threads: std::env::var("THREADS")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(2),
        ..BarrierConfig::default()
    };
    for (name, start, goal) in [
        ("paper_single", [0.9, 0.8], [7.45, 6.8]),
        ("paper_three", [0.9, 0.8], [7.45, 6.8]),
        ("lab_room", [6.5, 4.0], [3.6, 3.0]),
    ] {
        if std::env::var("MAP").is_ok_and(|m| m != name) {
            continue;
        }
        let bytes = std::fs::read(format!(
            "{}/../recordings/{name}.mcap",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let grid = pipeline::perception::perceive(std::io::Cursor::new(&bytes), name, &cfg)
            .unwrap()
            .grid;
        let inflated = inflate(&grid, cfg.inflation_m);
        let mut times = vec![];
        let mut st = None;
        for _ in 0..reps {
            let t = std::time::Instant::now();
            let (_, s) = build_barriers(&grid, &inflated, &[start, goal], &bcfg).unwrap();
            times.push(t.elapsed().as_secs_f64() * 1e3);
            st = Some(s);
        }
        times.sort_by(f64::total_cmp);
        let s = st.unwrap();
        println!(
            "{name}: {:.1} ms, barriers {} fits {} splits {} lowered {} iters {} false_unsafe {}/{} false_safe {}",
            times[times.len() / 2],
            s.barriers,
            s.fits,
            s.splits,
            s.lowered_offsets,
            s.solver_iterations,
            s.false_unsafe_cells,
            s.free_cells_in_windows,
            s.false_safe_cells
        );
    }
}
