//! The two documented file contracts of a run besides the map and the report: `path.json` and
//! `barriers.json`, as types that write and read back the same keys.

use crate::barrier::Barrier;
use crate::run::Run;

/// `path.json`: the start, every node of the path, and the goal itself, in `frame_id`.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathFile {
    pub frame_id: String,
    pub waypoints: Vec<Waypoint>,
}

/// One waypoint; `theta` is the heading of the motion leaving it (the goal's: its THETA, or
/// the arrival heading).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Waypoint {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// `barriers.json`: every fitted barrier, enough to evaluate it without this code.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BarriersFile {
    pub inflation_m: f64,
    pub barriers: Vec<Barrier>,
}

impl PathFile {
    /// The run's path, if it found one.
    pub fn of(run: &Run) -> Option<PathFile> {
        run.plan().map(|p| PathFile {
            frame_id: run.frame.clone(),
            waypoints: p
                .waypoints
                .iter()
                .map(|w| Waypoint {
                    x: w.x,
                    y: w.y,
                    theta: w.theta,
                })
                .collect(),
        })
    }
}

impl BarriersFile {
    pub fn of(run: &Run) -> BarriersFile {
        BarriersFile {
            inflation_m: run.inflated.radius_m,
            barriers: run.barriers.barriers.clone(),
        }
    }
}
