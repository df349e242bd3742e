//! `replay`: the stages offline on a recording.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use serde_json::json;

use super::stages::{self, ms};
pub use crate::cli::ReplayArgs as Args;
use crate::cli::{DEFAULT_RECORDING, Pose};

impl Args {
    pub fn default_run() -> Self {
        Args {
            recording: PathBuf::from(DEFAULT_RECORDING),
            start: None,
            goal: None,
            topics: vec![],
            reading: Default::default(),
            planning: Default::default(),
            out: PathBuf::from("out"),
        }
    }
}

/// The scene's start or goal from the recording's `digit-planner/scene` metadata.
fn scene_pose(
    meta: Option<&std::collections::BTreeMap<String, String>>,
    key: &str,
) -> anyhow::Result<Option<Pose>> {
    let Some(text) = meta.and_then(|m| m.get(key)) else {
        return Ok(None);
    };
    let v: Vec<f64> = serde_json::from_str(text)
        .map_err(|e| anyhow::anyhow!("metadata digit-planner/scene `{key}`: {e}"))?;
    match v.as_slice() {
        [x, y] => Ok(Some(Pose {
            x: *x,
            y: *y,
            theta: None,
        })),
        [x, y, t] => Ok(Some(Pose {
            x: *x,
            y: *y,
            theta: Some(*t),
        })),
        _ => anyhow::bail!(
            "metadata digit-planner/scene `{key}` must be [x, y] or [x, y, theta], got {text}"
        ),
    }
}

pub fn run(a: &Args) -> anyhow::Result<ExitCode> {
    let started = Instant::now();
    let mut cfg = super::planning_config(&a.planning)?;
    if !a.topics.is_empty() {
        cfg.ingest.topics = a.topics.clone();
    }
    a.reading.apply(&mut cfg);
    let input = a.recording.display().to_string();
    let p =
        pipeline::perception::perceive(super::open(&a.recording)?, &input, &cfg, a.planning.seed)?;
    let scene = p.summary.metadata.get(pipeline::sim::SCENE_METADATA);
    let start = match a.start {
        Some(s) => Some(s),
        None => scene_pose(scene, "start")?,
    };
    let goal = match a.goal {
        Some(g) => Some(g),
        None => scene_pose(scene, "goal")?,
    };
    let s = &p.summary.stats;
    let perception = json!({
        "clouds": s.clouds, "points_in": s.points_in, "ground_points": p.ground_points,
        "obstacle_points": p.obstacle_points, "points_valid": s.points_valid,
        "dropped_invalid": s.dropped_invalid, "skipped_no_tf": s.skipped_no_tf,
        "skipped_undecodable": s.skipped_undecodable, "tf_messages": s.tf_messages,
        "planes": {"fitted": p.planes[0], "last_good": p.planes[1], "floor_height": p.planes[2]},
        "floor": p.floor,
        "frames": p.summary.frames,
        "sensors": p.summary.sensors,
        "damage": p.summary.damage,
        "messages": s.messages,
        "dropped_near": s.dropped_near,
        "max_pending_clouds": s.max_pending,
        "trajectory_poses": p.summary.trajectory.len(),
        "warnings": p.summary.warnings,
    });
    let timings = json!({"ingest": ms(p.ingest), "ground": ms(p.ground), "grid": ms(p.grid_time)});
    let trail: Vec<[f64; 2]> = p
        .summary
        .trajectory
        .iter()
        .map(|(_, t)| [t.translation.x, t.translation.y])
        .collect();
    let before = stages::Before {
        input,
        frame: p.summary.frames.planning.clone(),
        started,
        timings,
        perception,
        trail: &trail,
    };
    stages::run(&p.grid, &cfg, start, goal, a.planning.seed, &a.out, before)
}
