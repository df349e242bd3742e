//! The one walk loop: plan and walk on a map source, the map the robot's own sensors make
//! while it walks (`deploy --live`), or a fixed map (`deploy` on a recording or a map file,
//! [`Frames::Fixed`]: one version, no world thread, the plan's path walked first if the
//! version lets it through).
//!
//! Three parts run at once:
//! * the perception streams, each read and paced on its own, into one bounded queue;
//! * the world thread: every frame into the [`LiveMap`]; after each batch of frames a new
//!   [`Version`] of the worlds (barriers refitted where cells changed); the remaining path
//!   checked exactly on it, and a replan from the robot's pose when an obstacle touches it;
//! * the drive loop ([`follow_velocity_live`]): every tick filters its command on the latest
//!   version (which the tick records), takes a new path without stopping, and stands while
//!   a stream is stale or the way is closed ([`LiveSays`]).
//!
//! The recovery policy on a live map: a way that closes (no path on the current map) stands
//! the robot; it is replanned on the newest version, at most every `REPLAN_EVERY` (0.2 s),
//! for up to `wait` (10 s), then one more replan is counted, and two failed in a row end the
//! walk. A stream silent for 3 of its periods stands the robot until it resumes, for up to
//! `wait`, then ends the walk.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use digit_bridge::client::Client;
use digit_bridge::follow::{self, FollowError, FollowStats};
use digit_bridge::perception::{FrameQueue, Health, StreamConfig, StreamStats};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::{
    Command, Live, LiveSays, SafetyFilter, Tick, VelocityConfig, follow_velocity_live,
};
use futures_util::future::join_all;
use pipeline::ingest::SensorKind;
use pipeline::live::{LiveMap, PlannedOn, Version, WorldConfig};
use pipeline::plan::{Outcome, State};
use tokio::sync::watch;
use tokio::time::Instant;

use crate::mapping::{self, StreamReport};
use crate::ros_live::{FoxgloveLive, RosFigures};

mod config;
mod filter;
mod report;
mod shared;
mod side;
mod stamps;
mod view;
mod walk;
mod world;

pub use config::*;
use filter::*;
pub use report::*;
use shared::*;
use side::*;
use stamps::*;
pub use view::{Snapshot, VIEW_EVERY, ViewSender};
pub use walk::walk_live;
use world::*;

/// Why a live walk ended without the robot at the goal.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(
        "--live needs a near-field depth stream (the LiDAR sees the floor only from about 4 m out) or a prior map (--recording, --map); it would map {0}; nothing sent"
    )]
    NoNearField(String),
    #[error("no frame was mapped within {secs:.0} s from {streams}; nothing sent")]
    NoMap { secs: f64, streams: String },
    /// No path on the first map: nothing sent (exit 2).
    #[error("no path: {0}; nothing sent")]
    NoPath(String),
    /// The start or the goal cannot be planned from or to on the first map: nothing sent.
    #[error("{0}; nothing sent")]
    Endpoint(String),
    /// Digit's own avoidance would stop short of the goal: nothing sent.
    #[error(transparent)]
    Avoidance(#[from] super::AvoidanceWouldStop),
    #[error("the map's barriers: {0}")]
    Barriers(#[from] pipeline::barrier::BarrierError),
    /// The goal lies beyond the live map's extent: nothing sent.
    #[error(
        "the goal ({x:.2}, {y:.2}) is {dist_m:.1} m from the robot: the live map around it and the goal would span {side_m:.1} m, more than `grid.live_extent_m` = {extent_m} m; nothing sent"
    )]
    BeyondExtent {
        x: f64,
        y: f64,
        dist_m: f64,
        side_m: f64,
        extent_m: f64,
    },
    #[error(transparent)]
    Follow(#[from] FollowError),
    #[error("{signal}: the robot was told to stand and left standing")]
    Shutdown { signal: &'static str },
    /// A lost link or a silent pose stream after motion was sent: the robot was stood over a
    /// new connection (or could not be), as offline.
    #[error(transparent)]
    Link(Box<super::DeployError>),
}

/// The robot's start and the goal on the first live map: neither may be inside a cell known
/// occupied or closer than the robot's radius to one (the robot cannot stand there), refused
/// with their coordinates and clearance as `replay` refuses them. Unknown space is no
/// obstacle here (the live rules for it hold).
fn endpoints_clear(
    grid: &pipeline::grid::OccupancyGrid,
    start: [f64; 2],
    goal: [f64; 2],
    radius_m: f64,
) -> Result<(), LiveError> {
    let (lo, hi) = (grid.origin, grid.max_corner());
    let map = format!(
        "the live map spans x {:.2}..{:.2} m, y {:.2}..{:.2} m",
        lo[0], hi[0], lo[1], hi[1]
    );
    for (which, p) in [
        (pipeline::plan::Which::Start, start),
        (pipeline::plan::Which::Goal, goal),
    ] {
        let clearance_m = grid.obstacle_clearance_at(p, radius_m);
        if clearance_m < radius_m {
            let e = pipeline::run::RunError::TooClose {
                which,
                x: p[0],
                y: p[1],
                clearance_m,
                radius_m,
                map: map.clone(),
            };
            return Err(LiveError::Endpoint(match which {
                pipeline::plan::Which::Start => format!("refusing to move the robot: {e}"),
                pipeline::plan::Which::Goal => e.to_string(),
            }));
        }
    }
    Ok(())
}

/// The first path on the first version `v` from `pose`: the path planned before
/// (`live.path`) if `v` lets it through, else one planned on `v`; and the world it was
/// planned on.
fn first_path(
    v: &Version,
    pose: Pose2,
    live: &LiveConfig,
    cfg: &pipeline::Config,
) -> Result<(Vec<Pose2>, PlannedOn), LiveError> {
    if let Some(given) = &live.path {
        let left: Vec<[f64; 2]> = std::iter::once([pose.x, pose.y])
            .chain(given.iter().skip(1).map(|q| [q.x, q.y]))
            .collect();
        match v.blocked_segment(&left, PlannedOn::Planner) {
            None => {
                let mut path = given.clone();
                path[0] = pose;
                return Ok((path, PlannedOn::Planner));
            }
            Some(k) => tracing::warn!(
                "the walk's map does not let the path planned before through (segment {k}): planning on it"
            ),
        }
    }
    let start = State {
        x: pose.x,
        y: pose.y,
        theta: pose.yaw,
    };
    let (out, planned_on) = v
        .replan(start, live.goal, live.goal_theta, &cfg.plan, live.seed)
        .map_err(|e| LiveError::Endpoint(e.to_string()))?;
    match out {
        Outcome::Solved(p) => Ok((p.waypoints.iter().map(to_pose).collect(), planned_on)),
        Outcome::NoPath { why, stats, .. } => Err(LiveError::NoPath(why.explain(&stats))),
        Outcome::BadEndpoint { which, why } => {
            let hint = if live.optimistic_unknown || !matches!(which, pipeline::plan::Which::Goal) {
                ""
            } else {
                " (planning through cells seen free only: the goal must be seen first, or free in a prior)"
            };
            Err(LiveError::Endpoint(format!("the {which}: {why}{hint}")))
        }
    }
}

/// Where a live walk's map goes besides the walk: the session recording and a viewer.
#[derive(Default)]
pub struct Sinks {
    pub record: Option<Recorder>,
    pub view: Option<ViewSender>,
}

impl std::fmt::Debug for Sinks {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sinks")
            .field("record", &self.record.is_some())
            .field("view", &self.view.is_some())
            .finish()
    }
}
