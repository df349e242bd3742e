//! How the cost grows (issue #14, item 3), and the figures of `BENCHMARKS.md`:
//!
//! `cargo build --release && cargo run --release -p pipeline --example scaling -- [OUT_DIR]`
//!
//! (OUT_DIR defaults to `pipeline/benches/figures`.) Three sweeps, each point the median of
//! three runs:
//! * maps from 10 m x 8 m to 80 m x 60 m at one obstacle per 16 m² (`sim::maps::scattered`):
//!   barrier time against cells and windows, planning cost per iteration against barriers;
//! * a 40 m x 30 m map with 1 to 200 obstacles: the same figures;
//! * recordings of paper_single's scene with 5 to 600 LiDAR sweeps (generated into a temporary
//!   folder, deleted after): `digit-planner replay` as a process, its perception time (from its
//!   report) and its peak resident memory (VmHWM, read from /proc every 2 ms while it runs).
//!
//! It writes `scaling.json` (every measurement) and the PNG charts beside it.

#![allow(clippy::unwrap_used, missing_docs)]

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pipeline::render::chart::{Chart, Series, chart};
use serde_json::{Value, json};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// One map: barrier build and planning, three runs each.
fn map_point(size: (f64, f64), obstacles: usize) -> anyhow::Result<Value> {
    let cfg = pipeline::Config::default();
    let m = pipeline::sim::maps::scattered(7, size, obstacles);
    let inflated = pipeline::grid::inflate(&m.grid, cfg.inflation_m);
    let mut times = Vec::new();
    let mut built = None;
    for _ in 0..3 {
        let t = Instant::now();
        let b = pipeline::barrier::build_barriers(
            &m.grid,
            &inflated,
            &[m.start, m.goal],
            &cfg.barrier,
        )?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        built = Some(b);
    }
    let (barriers, stats) = built.context("three runs")?;
    let world = pipeline::plan::World::new(&m.grid, &inflated, &barriers);
    let (mut per_it, mut first, mut total) = (Vec::new(), Vec::new(), Vec::new());
    for seed in 1..=3 {
        let t = Instant::now();
        let out =
            pipeline::plan::plan_between(&world, m.start, None, m.goal, None, &cfg.plan, seed)?;
        let ms = t.elapsed().as_secs_f64() * 1e3;
        let pipeline::plan::Outcome::Solved(p) = out else {
            bail!("{size:?} with {obstacles} obstacles: no path");
        };
        per_it.push(ms * 1e3 / p.stats.iterations as f64);
        first.push(p.stats.first_solution_ms);
        total.push(ms);
    }
    Ok(json!({
        "size_m": [size.0, size.1],
        "obstacles": obstacles,
        "cells": m.grid.width * m.grid.height,
        "windows": stats.regions,
        "barriers": stats.barriers,
        "barriers_ms": median(times),
        "plan_us_per_iteration": median(per_it),
        "first_solution_ms": median(first),
        "plan_ms": median(total),
    }))
}

/// Peak resident memory of a running process (kB), 0 once it is gone.
fn vm_hwm_kb(pid: u32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("VmHWM:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// One recording length: generate it, replay it three times as a process.
fn recording_point(bin: &Path, tmp: &Path, sweeps: usize) -> anyhow::Result<Value> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("recordings/scenes/paper_single.toml"))?;
    let mut scene = pipeline::sim::Scene::from_toml(&text)?;
    // Sweeps at the VLP-16's 10 Hz at most: a longer recording is a slower walk.
    let stretch = (sweeps as f64 / 10.0 / 28.0).max(1.0);
    for p in &mut scene.trajectory.poses {
        p[0] *= stretch;
    }
    scene.recording.lidar_sweeps = sweeps;
    scene.recording.depth_frames = (sweeps / 5).max(1);
    let rec = pipeline::sim::simulate(&scene)?;
    let path = tmp.join(format!("sweeps_{sweeps}.mcap"));
    let file = std::io::BufWriter::new(std::fs::File::create(&path)?);
    pipeline::sim::write_mcap(&rec, file)?;
    drop(rec);
    let bytes = std::fs::metadata(&path)?.len();
    let (mut secs, mut rss, mut perception) = (Vec::new(), Vec::new(), Vec::new());
    let mut points = 0u64;
    for _ in 0..3 {
        let out = tmp.join("out");
        let t = Instant::now();
        let mut child = std::process::Command::new(bin)
            .args(["replay", path.to_str().context("path")?, "--out"])
            .arg(&out)
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()?;
        let mut peak = 0;
        while child.try_wait()?.is_none() {
            peak = peak.max(vm_hwm_kb(child.id()));
            std::thread::sleep(Duration::from_millis(2));
        }
        secs.push(t.elapsed().as_secs_f64());
        rss.push(peak as f64 / 1024.0);
        let report: Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json"))?)?;
        let ms = &report["timings_ms"];
        perception.push(
            ["ingest", "ground", "grid"]
                .iter()
                .map(|k| ms[k].as_f64().unwrap_or(0.0))
                .sum::<f64>(),
        );
        points = report["perception"]["points_in"].as_u64().unwrap_or(0);
    }
    std::fs::remove_file(&path)?;
    Ok(json!({
        "sweeps": sweeps,
        "bytes": bytes,
        "points": points,
        "replay_s": median(secs),
        "perception_ms": median(perception),
        "peak_rss_mb": median(rss),
    }))
}

fn series(name: &str, rows: &[Value], x: &str, y: &str) -> Series {
    Series {
        name: name.into(),
        points: rows
            .iter()
            .map(|r| {
                (
                    r[x].as_f64().unwrap_or(f64::NAN),
                    r[y].as_f64().unwrap_or(f64::NAN),
                )
            })
            .collect(),
        dashed: false,
    }
}

/// A dashed line through the curve's last point with slope `power` on log-log axes: the
/// expected shape.
fn reference(name: &str, s: &Series, power: f64) -> Series {
    let (x1, y1) = *s.points.last().unwrap();
    Series {
        name: name.into(),
        points: s
            .points
            .iter()
            .map(|&(x, _)| (x, y1 * (x / x1).powf(power)))
            .collect(),
        dashed: true,
    }
}

fn save(dir: &Path, name: &str, c: Chart) -> anyhow::Result<()> {
    let p = dir.join(name);
    chart(&c, 720, 440)
        .save(&p)
        .with_context(|| format!("writing {}", p.display()))?;
    println!("wrote {}", p.display());
    Ok(())
}

fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = std::env::args()
        .nth(1)
        .map_or_else(|| root.join("pipeline/benches/figures"), PathBuf::from);
    std::fs::create_dir_all(&dir)?;
    let bin = root.join("target/release/digit-planner");
    if !bin.exists() {
        bail!(
            "{} is missing: run `cargo build --release` first",
            bin.display()
        );
    }

    let mut sizes = Vec::new();
    for size in [
        (10.0, 8.0),
        (20.0, 15.0),
        (30.0, 22.5),
        (40.0, 30.0),
        (60.0, 45.0),
        (80.0, 60.0),
    ] {
        let n = (size.0 * size.1 / 16.0) as usize;
        let p = map_point(size, n)?;
        println!("map {size:?}, {n} obstacles: {p}");
        sizes.push(p);
    }
    let mut counts = Vec::new();
    for n in [1, 5, 10, 25, 50, 100, 200] {
        let p = map_point((40.0, 30.0), n)?;
        println!("map 40 x 30 m, {n} obstacles: {p}");
        counts.push(p);
    }
    let tmp = std::env::temp_dir().join(format!("scaling_{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let mut recs = Vec::new();
    for sweeps in [5, 20, 75, 150, 300, 600] {
        let p = recording_point(&bin, &tmp, sweeps)?;
        println!("recording of {sweeps} sweeps: {p}");
        recs.push(p);
    }
    std::fs::remove_dir_all(&tmp)?;
    let all = json!({"maps_by_size": sizes, "maps_by_obstacles": counts, "recordings": recs});
    std::fs::write(
        dir.join("scaling.json"),
        serde_json::to_string_pretty(&all)? + "\n",
    )?;

    let by_size = series("maps 10x8 to 80x60 m", &sizes, "cells", "barriers_ms");
    let lin = reference("linear in cells", &by_size, 1.0);
    save(
        &dir,
        "barriers_vs_cells.png",
        Chart {
            title: "All barriers (fit + certify) against map cells".into(),
            x_label: "cells (5 cm)".into(),
            y_label: "ms".into(),
            log_x: true,
            log_y: true,
            series: vec![by_size, lin],
        },
    )?;
    save(
        &dir,
        "barriers_vs_windows.png",
        Chart {
            title: "All barriers against windows".into(),
            x_label: "windows".into(),
            y_label: "ms".into(),
            log_x: true,
            log_y: true,
            series: vec![
                series("maps by size", &sizes, "windows", "barriers_ms"),
                series(
                    "40x30 m, 1-200 obstacles",
                    &counts,
                    "windows",
                    "barriers_ms",
                ),
            ],
        },
    )?;
    save(
        &dir,
        "plan_per_iteration_vs_barriers.png",
        Chart {
            title: "Planning cost per iteration against barriers".into(),
            x_label: "barriers".into(),
            y_label: "us per iteration".into(),
            log_x: true,
            log_y: false,
            series: vec![
                series("maps by size", &sizes, "barriers", "plan_us_per_iteration"),
                series(
                    "40x30 m, 1-200 obstacles",
                    &counts,
                    "barriers",
                    "plan_us_per_iteration",
                ),
            ],
        },
    )?;
    let perc = series(
        "perception (ingest+ground+grid)",
        &recs,
        "points",
        "perception_ms",
    );
    let lin = reference("linear in points", &perc, 1.0);
    save(
        &dir,
        "perception_vs_points.png",
        Chart {
            title: "replay: perception time against points (5-600 sweeps)".into(),
            x_label: "points in the recording".into(),
            y_label: "ms".into(),
            log_x: true,
            log_y: true,
            series: vec![perc, lin],
        },
    )?;
    save(
        &dir,
        "replay_memory_vs_sweeps.png",
        Chart {
            title: "replay: peak resident memory against sweeps".into(),
            x_label: "LiDAR sweeps".into(),
            y_label: "MB".into(),
            log_x: true,
            log_y: false,
            series: vec![series("peak RSS (VmHWM)", &recs, "sweeps", "peak_rss_mb")],
        },
    )?;
    Ok(())
}
