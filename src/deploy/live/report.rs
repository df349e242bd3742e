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
    /// The cells ageing read unknown in this version (obstacles, movers, free) and the cells
    /// held occupied that were taken for movers.
    pub aged: pipeline::grid::Aged,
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
    /// Where its map came from: `live` (the robot's streams, a Foxglove server) or `fixed` (a
    /// recording or a map file).
    pub source: &'static str,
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
    /// Frames refused because their stamps ran more than 1 s ahead of this computer's clock.
    pub stamped_ahead: u64,
    /// Frames stamped no later than their stream's last frame (mapped, counted).
    pub stamped_still: u64,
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
    /// The first path's length (m), once there was one.
    pub path_length_m: Option<f64>,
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

    /// The walk's end in one word: `arrived`, the follower's or the link's kind, `signal`, or
    /// `error` (a refusal, no path, the way closed).
    pub fn end_word(&self) -> &'static str {
        match &self.end {
            Ok(_) => "arrived",
            Err(LiveError::Follow(f)) => f.kind(),
            Err(LiveError::Link(d)) => d.kind(),
            Err(LiveError::Shutdown { .. }) => "signal",
            Err(_) => "error",
        }
    }

    /// The report `deploy --live --report` writes: the outcome and its word, the final pose
    /// with its age, the walk's figures, and `live`'s settings (`robot_avoidance`, the
    /// threshold).
    pub fn report(&self, live: &LiveConfig) -> serde_json::Value {
        let m = &live.velocity.mobility;
        serde_json::json!({
            "mode": "velocity",
            "map_source": self.source,
            "path_length_m": self.path_length_m,
            "outcome": match &self.end {
                Ok(_) => "arrived".to_string(),
                Err(e) => e.to_string(),
            },
            "end": self.end_word(),
            "final_pose": self.final_pose().map(|(p, _)| [p.x, p.y, p.yaw]),
            "final_pose_age_s": self.final_pose().map(|(_, age)| age),
            "walk_s": self.walk_s,
            "ticks": self.ticks,
            "robot_stops": self.stats.robot_stops,
            "bound_stops": self.stats.bound_stops,
            "robot_avoidance": super::super::avoidance_word(m),
            "obstacle_threshold_m": m.obstacle_threshold_m,
            "replans": self.replans,
            "retries_while_closed": self.quiet_retries,
            "frames_stamped_ahead": self.stamped_ahead,
            "frames_stamped_still": self.stamped_still,
            "interventions": self.interventions,
            "obstacle_to_command_ms": self.obstacle_to_command_ms,
            "late_ticks": self.late_ticks,
            "map_updates": self.updates,
            "cells_aged": self.updates.last().map(|u| u.aged),
            "streams": self.streams,
            "foxglove": self.foxglove,
            "map": self.map.stats,
        })
    }

    /// The exit code, and what to say on stderr: 0 at the goal; 2 when the first map holds no
    /// path and nothing moved; 1 otherwise (saying the robot stands once it moved).
    pub fn exit(&self) -> (u8, Option<String>) {
        match &self.end {
            Ok(_) => (0, None),
            Err(e @ LiveError::NoPath(_)) if !self.moved => (2, Some(e.to_string())),
            Err(e) if self.moved => (1, Some(format!("error: {e}; the robot stands"))),
            Err(e) => (1, Some(format!("error: {e}"))),
        }
    }
}
