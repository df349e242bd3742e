//! What a live walk reports: its replans, map updates, filter interventions and outcome.

use super::*;

/// A replan, for the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Replan {
    /// Seconds since the walk began.
    pub t_s: f64,
    pub reason: String,
    pub planning_ms: f64,
    pub map_version: u64,
    /// `None`: a new path; else why there was none.
    pub failed: Option<String>,
    /// The world the new path was planned on: the planner's (`planner`), or its cells with the
    /// filter's barriers (`filter_barriers`: a narrow passage the planner's barriers close).
    pub planned_on: Option<PlannedOn>,
}

/// A map update, for the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MapUpdate {
    pub t_s: f64,
    pub version: u64,
    pub frames: usize,
    /// From the receipt of the batch's first frame to the version's publication (ms).
    pub latency_ms: f64,
    pub refit_plan_ms: f64,
    pub refit_filter_ms: f64,
    pub changed_cells: usize,
    pub windows_fitted: usize,
}

/// A tick whose command the filter changed.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Intervention {
    pub t_s: f64,
    pub reference: [f64; 2],
    pub command: [f64; 2],
    pub map_version: u64,
}

/// How a live walk ended, with its figures.
#[derive(Debug)]
pub struct LiveWalked {
    /// The robot's final pose at the goal, or why it is not there.
    pub end: Result<Pose2, LiveError>,
    /// Whether any motion was sent.
    pub moved: bool,
    pub ticks: usize,
    pub walk_s: f64,
    pub replans: Vec<Replan>,
    /// Failed retries while the way was closed, at most one per `REPLAN_EVERY` (not listed
    /// in `replans`).
    pub quiet_retries: u64,
    pub updates: Vec<MapUpdate>,
    pub interventions: Vec<Intervention>,
    /// Per replan that found a path: from the receipt of the first frame of the map update
    /// that showed the obstacle on the path to the first command computed on that map or a
    /// later one (ms).
    pub obstacle_to_command_ms: Vec<f64>,
    /// Commands sent more than 20 ms after their slot (one period after the one before), of
    /// the ticks that had one before them.
    pub late_ticks: usize,
    pub streams: Vec<StreamReport>,
    /// The Foxglove source's figures, when the frames came from one.
    pub foxglove: Option<RosFigures>,
    /// The map at the end.
    pub map: LiveMap,
    pub record_error: Option<String>,
    /// The robot's stops and the bounds that fired.
    pub stats: FollowStats,
    /// The last pose the follower saw and how old it was when the walk ended (s).
    pub last_seen: Option<(Pose2, f64)>,
}

impl LiveWalked {
    /// Where the robot ended and how old that pose is (s): the fresh pose at the goal, or the
    /// last one the follower saw.
    pub fn final_pose(&self) -> Option<(Pose2, f64)> {
        match &self.end {
            Ok(p) => Some((*p, 0.0)),
            Err(_) => self.last_seen,
        }
    }
}
