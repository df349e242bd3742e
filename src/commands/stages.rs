//! Stage two (and, when it lands, stage three) after a grid exists, shared by `replay` and
//! `plan`: endpoints checked, barriers built, outputs written.

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use pipeline::grid::{Cell, OccupancyGrid, Place};
use serde_json::{Value, json};

use crate::cli::Pose;

pub fn ms(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

/// What the caller did before stage two.
pub struct Before<'a> {
    pub input: String,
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

/// Runs stage two on `grid` and writes `map.*`, `barriers.json`, `plan.png` and `report.json`.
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
    let built = pipeline::barrier::build_barriers(grid, &inflated, &certified, &cfg.barrier);
    let t_barriers = tb.elapsed();
    let (barriers, bstats, failure) = match built {
        Ok((b, s)) => (Some(b), s, None),
        Err(e @ pipeline::barrier::BarrierError::Point { .. }) => {
            (None, Default::default(), Some(e.to_string()))
        }
        Err(e) => return Err(e.into()),
    };
    if let Some(set) = &barriers {
        let json = json!({"inflation_m": cfg.inflation_m, "barriers": set.barriers});
        let path = out.join("barriers.json");
        std::fs::write(&path, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let reason = match (&failure, &start, &goal) {
        (Some(f), _, _) => f.clone(),
        (None, None, _) | (None, _, None) => "no start and goal (give --start and --goal, or a recording with a digit-planner/scene record): stopped after stage two".to_string(),
        (None, Some(_), Some(_)) => "stage three (planning) is not built yet: stopped after stage two".to_string(),
    };
    let overlay = pipeline::render::Overlay {
        inflated: Some(&inflated),
        barriers: barriers.as_ref(),
        start: start.map(|p| [p.x, p.y]),
        goal: goal.map(|p| [p.x, p.y]),
        trail: before.trail,
    };
    let png = out.join("plan.png");
    pipeline::render::figure(grid, &overlay, 4)
        .save(&png)
        .with_context(|| format!("writing {}", png.display()))?;
    let mut timings = before.timings;
    timings["barriers"] = json!(ms(t_barriers));
    timings["plan"] = json!(0.0);
    timings["total"] = json!(ms(before.started.elapsed()));
    let pose = |p: &Option<Pose>| p.map(|p| json!({"x": p.x, "y": p.y, "theta": p.theta}));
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
        "plan": {"solved": false, "reason": reason, "iterations": 0, "tree_nodes": 0, "all_nodes": 0,
                 "infeasible_steers": 0, "first_solution_ms": 0.0, "path_length_m": 0.0, "min_clearance_m": 0.0,
                 "start": pose(&start), "goal": pose(&goal), "endpoints_in_inflated_margin": margin},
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
    match failure {
        Some(f) => {
            eprintln!("no path: {f}");
            Ok(ExitCode::from(2))
        }
        None => Ok(ExitCode::SUCCESS),
    }
}
