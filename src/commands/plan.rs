//! `plan`: stages two and three on a ROS map_server map.

use std::process::ExitCode;
use std::time::Instant;

use serde_json::json;

use super::stages;
pub use crate::cli::PlanArgs as Args;

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let cfg = super::planning_config(&a.planning)?;
    let grid = pipeline::grid::read_map(&a.map)?;
    let before = stages::Before {
        input: a.map.display().to_string(),
        frame: "map".into(),
        started,
        timings: json!({"ingest": 0.0, "ground": 0.0, "grid": 0.0}),
        perception: json!({"clouds": 0, "points_in": 0, "ground_points": 0, "obstacle_points": 0}),
        trail: &[],
    };
    stages::run(
        &grid,
        &cfg,
        Some(a.start),
        Some(a.goal),
        a.planning.seed,
        &a.out,
        before,
    )
}
