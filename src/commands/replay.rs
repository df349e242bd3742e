//! `replay`: the stages offline on a recording.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use serde_json::json;

use crate::cli::DEFAULT_RECORDING;
pub use crate::cli::ReplayArgs as Args;

impl Args {
    pub fn default_run() -> Self {
        Args {
            recording: PathBuf::from(DEFAULT_RECORDING),
            topics: vec![],
            config: None,
            seed: 1,
            out: PathBuf::from("out"),
        }
    }
}

fn ms(d: std::time::Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let start = Instant::now();
    let mut cfg = super::load_config(a.config.as_deref())?;
    if !a.topics.is_empty() {
        cfg.ingest.topics = a.topics.clone();
    }
    let path = a.recording.display().to_string();
    let p = pipeline::perception::perceive(super::open(&a.recording)?, &path, &cfg, a.seed)?;
    super::create_dir(&a.out)?;
    pipeline::grid::write_map(&p.grid, &a.out.join("map.yaml"))?;
    let scene = p.summary.metadata.get(pipeline::sim::SCENE_METADATA);
    let g = &p.grid;
    let occupied = g.count(pipeline::grid::Cell::Occupied);
    let s = &p.summary.stats;
    let report = json!({
        "version": env!("CARGO_PKG_VERSION"),
        "input": path,
        "seed": a.seed,
        "timings_ms": {
            "ingest": ms(p.ingest), "ground": ms(p.ground), "grid": ms(p.grid_time),
            "barriers": 0.0, "plan": 0.0, "total": ms(start.elapsed()),
        },
        "perception": {
            "clouds": s.clouds, "points_in": s.points_in, "ground_points": p.ground_points,
            "obstacle_points": p.obstacle_points, "points_valid": s.points_valid,
            "dropped_invalid": s.dropped_invalid, "skipped_no_tf": s.skipped_no_tf,
            "skipped_undecodable": s.skipped_undecodable, "tf_messages": s.tf_messages,
            "planes": {"fitted": p.planes[0], "last_good": p.planes[1], "prior": p.planes[2]},
            "trajectory_poses": p.summary.trajectory.len(),
            "warnings": p.summary.warnings,
        },
        "grid": {
            "resolution_m": g.resolution_m, "width": g.width, "height": g.height,
            "origin": g.origin, "occupied_cells": occupied,
            "free_cells": g.count(pipeline::grid::Cell::Free),
            "unknown_cells": g.count(pipeline::grid::Cell::Unknown),
        },
        "barriers": {"regions": 0, "barriers": 0, "false_safe_cells": 0, "false_unsafe_cells": 0,
                     "reason": "stage two (barriers) is not built yet"},
        "plan": {"solved": false, "iterations": 0, "tree_nodes": 0, "all_nodes": 0, "infeasible_steers": 0,
                 "first_solution_ms": 0.0, "path_length_m": 0.0, "min_clearance_m": 0.0,
                 "reason": "stage three (planning) is not built yet",
                 "scene_start": scene.and_then(|m| m.get("start")), "scene_goal": scene.and_then(|m| m.get("goal"))},
    });
    let inflated = pipeline::grid::inflate(g, cfg.inflation_m);
    let tb = Instant::now();
    let (barriers, bstats) = pipeline::barrier::build_barriers(g, &inflated, &[], &cfg.barrier)?;
    let t_barriers = tb.elapsed();
    println!(
        "barriers: {} regions {} barriers fits {} splits {} lowered {} false_safe {} false_unsafe {} of {} warnings {} iters {} in {:.1} ms",
        bstats.regions,
        bstats.barriers,
        bstats.fits,
        bstats.splits,
        bstats.lowered_offsets,
        bstats.false_safe_cells,
        bstats.false_unsafe_cells,
        bstats.free_cells_in_windows,
        bstats.warnings.len(),
        bstats.solver_iterations,
        t_barriers.as_secs_f64() * 1e3
    );
    let trail: Vec<[f64; 2]> = p
        .summary
        .trajectory
        .iter()
        .map(|(_, t)| [t.translation.x, t.translation.y])
        .collect();
    let point = |key: &str| -> Option<[f64; 2]> {
        let v: Vec<f64> = serde_json::from_str(scene?.get(key)?).ok()?;
        (v.len() >= 2).then(|| [v[0], v[1]])
    };
    let overlay = pipeline::render::Overlay {
        inflated: Some(&inflated),
        barriers: Some(&barriers),
        start: point("start"),
        goal: point("goal"),
        trail: &trail,
    };
    let png = a.out.join("plan.png");
    pipeline::render::figure(g, &overlay, 4)
        .save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    let report_path = a.out.join("report.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", report_path.display()))?;
    println!(
        "{}: {} clouds, {} points -> {} x {} grid ({} occupied cells) in {:.0} ms; wrote {}/map.yaml, map.pgm, plan.png, report.json",
        path,
        s.clouds,
        s.points_in,
        g.width,
        g.height,
        occupied,
        start.elapsed().as_secs_f64() * 1e3,
        a.out.display()
    );
    Ok(ExitCode::SUCCESS)
}
