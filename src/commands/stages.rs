//! Stage two (and, when it lands, stage three) after a grid exists, shared by `replay` and
//! `plan`: endpoints checked, barriers built, outputs written.

use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pipeline::grid::{Cell, OccupancyGrid, Place};
use pipeline::plan::Outcome;
use serde_json::{Value, json};

use crate::cli::Pose;

pub fn ms(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

/// What the caller did before stage two.
pub struct Before<'a> {
    pub input: String,
    /// The planning frame of the grid (and so of the path).
    pub frame: String,
    pub started: Instant,
    pub timings: Value,
    pub perception: Value,
    pub trail: &'a [[f64; 2]],
}

fn check_endpoint(what: &str, p: &Pose, place: Place) -> anyhow::Result<bool> {
    match place {
        Place::OffMap => bail!("the {what} ({:.3}, {:.3}) is off the map", p.x, p.y),
        Place::Obstacle => bail!("the {what} ({:.3}, {:.3}) is inside an obstacle", p.x, p.y),
        Place::Unknown => bail!(
            "the {what} ({:.3}, {:.3}) is in unknown space (never seen by the sensors)",
            p.x,
            p.y
        ),
        Place::Margin => Ok(false),
        Place::Traversable => Ok(true),
    }
}

/// Runs stage two on `grid` and writes `map.*`, `barriers.json`, `plan.png`, `plan.mcap` and
/// `report.json`.
pub fn run(
    grid: &OccupancyGrid,
    cfg: &pipeline::Config,
    start: Option<Pose>,
    goal: Option<Pose>,
    seed: u64,
    out: &Path,
    before: Before<'_>,
) -> anyhow::Result<ExitCode> {
    super::create_dir(out)?;
    pipeline::grid::write_map(grid, &out.join("map.yaml"))?;
    let inflated = pipeline::grid::inflate(grid, cfg.inflation_m);
    // Endpoints: an obstacle, unknown space or off the map is an error; in the inflated
    // margin they will leave by an escape edge (stage three), so they are not barrier-certified.
    let mut certified = Vec::new();
    let mut margin = Vec::new();
    for (what, p) in [("start", &start), ("goal", &goal)] {
        if let Some(p) = p {
            if check_endpoint(what, p, inflated.place(grid, [p.x, p.y]))? {
                certified.push([p.x, p.y]);
            } else {
                margin.push(what);
            }
        }
    }
    let tb = Instant::now();
    let (set, bstats) =
        pipeline::barrier::build_barriers(grid, &inflated, &certified, &cfg.barrier)?;
    let t_barriers = tb.elapsed();
    let json = json!({"inflation_m": cfg.inflation_m, "barriers": set.barriers});
    let path = out.join("barriers.json");
    std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    // Stage three.
    let tp = Instant::now();
    let mut planned: Option<pipeline::plan::Plan> = None;
    let mut reason = match (&start, &goal) {
        (None, _) | (_, None) => Some("no start and goal (give --start and --goal, or a recording with a digit-planner/scene record): stopped after stage two".to_string()),
        (Some(_), Some(_)) => None,
    };
    if let (None, Some(s), Some(gl)) = (&reason, start, goal) {
        let world = pipeline::plan::World::new(grid, &inflated, &set);
        let theta = s.theta.unwrap_or_else(|| (gl.y - s.y).atan2(gl.x - s.x));
        let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
        match pipeline::plan::plan(
            &world,
            pipeline::plan::State {
                x: s.x,
                y: s.y,
                theta,
            },
            [gl.x, gl.y],
            gl.theta,
            &cfg.plan,
            &mut rng,
        )? {
            Outcome::Solved(p) => planned = Some(p),
            Outcome::NoPath { why, stats, edges } => {
                reason = Some(why.explain(&stats));
                // The search's figures and tree still go to the report and the figures.
                if why != pipeline::plan::NoPath::Grid {
                    planned = Some(pipeline::plan::Plan {
                        waypoints: Vec::new(),
                        stats,
                        edges,
                    });
                }
            }
            Outcome::BadEndpoint { which, why } => bail!("the {which}: {why}"),
        }
    }
    let t_plan = tp.elapsed();
    let solved = planned.as_ref().is_some_and(|p| p.stats.solved);
    if let Some(p) = planned.as_ref().filter(|p| p.stats.solved) {
        let wps: Vec<Value> = p
            .waypoints
            .iter()
            .map(|w| json!({"x": w.x, "y": w.y, "theta": w.theta}))
            .collect();
        let path = out.join("path.json");
        std::fs::write(
            &path,
            serde_json::to_string_pretty(&json!({"frame_id": before.frame, "waypoints": wps}))?
                + "\n",
        )
        .with_context(|| format!("writing {}", path.display()))?;
    } else {
        // A stale path from an earlier run must not be mistaken for this one's.
        let _ = std::fs::remove_file(out.join("path.json"));
    }
    let path_pts: Vec<[f64; 2]> = planned
        .as_ref()
        .filter(|p| p.stats.solved)
        .map(|p| p.waypoints.iter().map(|w| [w.x, w.y]).collect())
        .unwrap_or_default();
    let overlay = pipeline::render::Overlay {
        inflated: Some(&inflated),
        barriers: Some(&set),
        start: start.map(|p| [p.x, p.y]),
        goal: goal.map(|p| [p.x, p.y]),
        trail: before.trail,
        tree: planned.as_ref().map_or(&[], |p| p.edges.as_slice()),
        path: &path_pts,
    };
    let png = out.join("plan.png");
    pipeline::render::figure(grid, &overlay, 4)
        .save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    let mcap_path = out.join("plan.mcap");
    let file = std::io::BufWriter::new(
        std::fs::File::create(&mcap_path)
            .with_context(|| format!("creating {}", mcap_path.display()))?,
    );
    pipeline::render::write_plan_mcap(grid, &overlay, &before.frame, file)
        .with_context(|| format!("writing {}", mcap_path.display()))?
        .flush()
        .with_context(|| format!("writing {}", mcap_path.display()))?;
    let mut timings = before.timings;
    timings["barriers"] = json!(ms(t_barriers));
    timings["plan"] = json!(ms(t_plan));
    timings["total"] = json!(ms(before.started.elapsed()));
    let pose = |p: &Option<Pose>| p.map(|p| json!({"x": p.x, "y": p.y, "theta": p.theta}));
    let mut plan_json = match &planned {
        Some(p) => serde_json::to_value(&p.stats)?,
        None => {
            json!({"solved": false, "iterations": 0, "tree_nodes": 0, "all_nodes": 0, "infeasible_steers": 0,
                       "first_solution_ms": 0.0, "path_length_m": 0.0, "min_clearance_m": 0.0})
        }
    };
    plan_json["reason"] = json!(reason);
    plan_json["start"] = json!(pose(&start));
    plan_json["goal"] = json!(pose(&goal));
    plan_json["endpoints_in_inflated_margin"] = json!(margin);
    plan_json["qp"] = json!(cfg.plan.qp);
    plan_json["gains"] = json!({"k0": cfg.plan.k0, "k1": cfg.plan.k1});
    let report = json!({
        "version": env!("CARGO_PKG_VERSION"),
        "input": before.input,
        "seed": seed,
        "timings_ms": timings,
        "perception": before.perception,
        "grid": {
            "resolution_m": grid.resolution_m, "width": grid.width, "height": grid.height,
            "origin": grid.origin, "occupied_cells": grid.count(Cell::Occupied),
            "free_cells": grid.count(Cell::Free), "unknown_cells": grid.count(Cell::Unknown),
            "inflation_m": cfg.inflation_m,
        },
        "barriers": bstats,
        "plan": plan_json,
    });
    let path = out.join("report.json");
    std::fs::write(&path, serde_json::to_string_pretty(&report)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!(
        "{}: {} x {} grid, {} occupied cells; {} barriers in {} regions ({} false-safe, {} of {} free cells given up) in {:.1} ms; wrote {}",
        before.input,
        grid.width,
        grid.height,
        grid.count(Cell::Occupied),
        bstats.barriers,
        bstats.regions,
        bstats.false_safe_cells,
        bstats.false_unsafe_cells,
        bstats.free_cells_in_windows,
        ms(t_barriers),
        out.display()
    );
    if let Some(p) = planned.as_ref().filter(|p| p.stats.solved) {
        println!(
            "path: {} waypoints, {:.2} m, clearance {:.2} m; {} iterations, first solution in {:.1} ms, planning {:.1} ms",
            p.waypoints.len(),
            p.stats.path_length_m,
            p.stats.min_clearance_m,
            p.stats.iterations,
            p.stats.first_solution_ms,
            ms(t_plan)
        );
    }
    match (&reason, solved) {
        (_, true) => Ok(ExitCode::SUCCESS),
        (Some(r), false) if start.is_some() && goal.is_some() => {
            eprintln!("no path: {r}");
            Ok(ExitCode::from(2))
        }
        // Without a start and goal, a map and barriers are the whole job.
        _ => Ok(ExitCode::SUCCESS),
    }
}
