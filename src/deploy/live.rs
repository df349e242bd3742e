//! `deploy --live`: plan and walk on the map the robot's own sensors make while it walks.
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

/// Where a live walk's frames come from.
#[derive(Debug, Clone, Copy)]
pub enum Frames<'a> {
    /// Digit's perception streams, on `host`.
    Digit {
        host: &'a str,
        streams: &'a [StreamConfig],
    },
    /// ROS 2 clouds from a Foxglove WebSocket server (`foxglove_bridge`), their planning frame
    /// placed in Digit's `world`.
    Foxglove(&'a FoxgloveLive),
}

impl Frames<'_> {
    /// What the source is, for messages.
    pub fn describe(&self) -> String {
        match self {
            Frames::Digit { streams: [], .. } => "no point stream".into(),
            Frames::Digit { streams, .. } => streams
                .iter()
                .map(|s| s.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
            Frames::Foxglove(f) if f.topics.is_empty() => {
                format!("every PointCloud2 topic of {}", f.url)
            }
            Frames::Foxglove(f) => format!("{} from {}", f.topics.join(", "), f.url),
        }
    }
}

/// How a source's reading ended.
enum Ended {
    Digit(
        Vec<(
            String,
            Result<StreamStats, digit_bridge::perception::StreamError>,
        )>,
    ),
    Foxglove(Box<RosFigures>),
}

/// The session recording of a live walk.
pub type Recorder = pipeline::live::SessionRecorder<std::io::BufWriter<std::fs::File>>;

/// A map made earlier, placed in Digit's `world`: where the live map has seen nothing yet, it
/// says what is there; what the sensors see replaces it, cell by cell.
#[derive(Debug, Clone)]
pub struct Prior {
    pub grid: pipeline::grid::OccupancyGrid,
    pub world_from_map: super::WorldFromMap,
}

impl Prior {
    /// The prior's cell at each cell centre of `shape` (its frame placed in `world`).
    fn resample(&self, shape: &pipeline::grid::OccupancyGrid) -> Vec<pipeline::grid::Cell> {
        let mut out = Vec::with_capacity(shape.cells.len());
        for r in 0..shape.height {
            for c in 0..shape.width {
                let p = shape.cell_center(c, r);
                let m = self.world_from_map.to_map(Pose2 {
                    x: p[0],
                    y: p[1],
                    yaw: 0.0,
                });
                out.push(
                    self.grid
                        .cell_of([m.x, m.y])
                        .map_or(pipeline::grid::Cell::Unknown, |(pc, pr)| {
                            self.grid.get(pc, pr)
                        }),
                );
            }
        }
        out
    }
}

/// A live deploy's settings (the planning config aside).
#[derive(Debug, Clone)]
pub struct LiveConfig {
    pub velocity: VelocityConfig,
    pub follow_margin_m: f64,
    /// The goal in Digit's `world`.
    pub goal: [f64; 2],
    pub goal_theta: Option<f64>,
    pub seed: u64,
    /// The planner reads unknown cells inside the area as free.
    pub optimistic_unknown: bool,
    /// How long a closed way or a stale stream holds the robot before the walk ends.
    pub wait: Duration,
    /// The map's area is the box around the start and the goal grown by this (m).
    pub area_margin_m: f64,
    /// A map made earlier, if any.
    pub prior: Option<Prior>,
}

impl LiveConfig {
    pub fn new(velocity: VelocityConfig, goal: [f64; 2], goal_theta: Option<f64>) -> Self {
        LiveConfig {
            velocity,
            follow_margin_m: 0.1,
            goal,
            goal_theta,
            seed: 1,
            optimistic_unknown: true,
            wait: Duration::from_secs(10),
            area_margin_m: 4.0,
            prior: None,
        }
    }
}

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

/// What the world thread and the drive loop share.
#[derive(Debug, Default)]
struct Shared {
    /// Told when a new path, a hold or an end is set (the drive loop ticks at once).
    news: Arc<tokio::sync::Notify>,
    /// When the world thread last went round its loop (it does at least every 100 ms): a map
    /// that stops being updated stands the robot like a stale stream.
    heartbeat: Option<std::time::Instant>,
    /// The streams that delivered a frame to the map, and those the first path waits for.
    seen: std::collections::BTreeSet<String>,
    expected: std::collections::BTreeSet<String>,
    /// Each stream's sensor kind, where its source told it (else from its name).
    kinds: std::collections::BTreeMap<String, SensorKind>,
    /// Events for the session recording (when, topic, what), written by the world thread.
    events: Vec<(std::time::Instant, &'static str, serde_json::Value)>,
    version: Option<Arc<Version>>,
    /// The robot's latest pose, as the drive loop saw it.
    pose: Option<Pose2>,
    /// The path in force (world), the segment the robot is on, and the world it was planned
    /// on (which checks it).
    path: Vec<Pose2>,
    seg: usize,
    planned_on: PlannedOn,
    /// A new path for the drive loop to take.
    new_path: Option<Vec<Pose2>>,
    /// The way is closed: since when, why, and the replans counted so far.
    closed: Option<(Instant, String, u32)>,
    end: Option<String>,
    replans: Vec<Replan>,
    /// Failed retries while the way was closed (not listed in `replans`).
    quiet_retries: u64,
    updates: Vec<MapUpdate>,
    /// Replans made, for their seeds.
    n_replans: u64,
    /// When the walk must end, recomputed at each replan, and the latest it may be.
    deadline: Option<Instant>,
    cap: Option<Instant>,
    /// When the last replan of a path blocked where the robot is, or of a closed way, ran.
    last_replan: Option<Instant>,
    /// Since when the robot has stood near a goal it has not seen free.
    goal_unseen: Option<std::time::Instant>,
    /// Since when the map has seen the robot closer to an obstacle than its radius.
    pinned: Option<std::time::Instant>,
    /// Since when the filter has held the robot still while its path asked it to walk.
    held: Option<FilterHeld>,
    /// Where and since when the robot stands (the walk's last net), and the last reason the
    /// console was given for standing.
    progress: Option<Progress>,
    last_why: Option<String>,
}

/// The filter holding the robot still against its path: since when, till when, and whether
/// the console has been told.
#[derive(Debug, Clone, Copy)]
struct FilterHeld {
    since: std::time::Instant,
    /// The last command it held (a hold that stopped being asked is over).
    last: std::time::Instant,
    said: bool,
}

/// The walk bound for `path` from now: three times it at the walking speed plus 40 s; never
/// past `cap` (twice the first path's bound from the walk's start, so that replans cannot put
/// it off for ever).
fn deadline(path: &[Pose2], speed_mps: f64, cap: Option<Instant>) -> Instant {
    let len: f64 = path
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    let t = Instant::now() + Duration::from_secs_f64(3.0 * len / speed_mps.max(0.05) + 40.0);
    cap.map_or(t, |c| t.min(c))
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

fn to_pose(s: &State) -> Pose2 {
    Pose2 {
        x: s.x,
        y: s.y,
        yaw: s.theta,
    }
}

/// The robot's place on `path` (the nearest of the next few segments, never going back) and
/// the path left from there.
fn remaining(path: &[Pose2], seg: &mut usize, p: [f64; 2]) -> Vec<[f64; 2]> {
    if path.len() < 2 {
        return vec![];
    }
    let n = path.len();
    let mut best = (f64::INFINITY, *seg, 0.0);
    for k in *seg..(*seg + 6).min(n - 1) {
        let (d, s) = digit_bridge::velocity::segment_distance(p, path[k], path[k + 1]);
        if d < best.0 {
            best = (d, k, s);
        }
    }
    *seg = best.1;
    let (a, b) = (path[best.1], path[best.1 + 1]);
    let on = [a.x + best.2 * (b.x - a.x), a.y + best.2 * (b.y - a.y)];
    let mut out = vec![on];
    out.extend(path[best.1 + 1..].iter().map(|q| [q.x, q.y]));
    out
}

/// A live map not updated for this long stands the robot.
const MAP_STALE: Duration = Duration::from_millis(500);

/// The filter holds the robot still when the path asks for more than this and the filter lets
/// through less than a fifth of it.
const HELD_ASKED_MPS: f64 = 0.05;

/// A filter that has held the robot still against its path this long is said on the console
/// (the walk ends once it has for the wait more).
const HELD_SAID: Duration = Duration::from_secs(2);

/// The last stretch to the goal, this close, is walked only once the goal is seen free (or
/// free in the prior): from here the cameras see it.
const GOAL_SEEN_WITHIN_M: f64 = 1.5;

/// While the way is closed, the robot looks towards the goal, then this far to its right and
/// its left (its forward camera sees about 0.75 rad to either side), each look held this long.
const LOOK_OFFSETS_RAD: [f64; 4] = [0.0, -0.75, 0.75, 0.0];
const LOOK_PHASE_S: f64 = 2.5;

/// The shortest time between two replans of a path blocked where the robot is, or of a way
/// that is closed. A closed way was once retried at every version (25 a second with a LiDAR and
/// two depth cameras), each failure with a fresh barrier fit: 225 replans in random scene 129
/// starved the control loop until the robot's replies fell behind.
const REPLAN_EVERY: Duration = Duration::from_millis(200);

/// The world thread's settings.
struct WorldJob {
    queue: Arc<FrameQueue>,
    shared: Arc<Mutex<Shared>>,
    cfg: pipeline::Config,
    wc: WorldConfig,
    live: LiveConfig,
    record: Option<Recorder>,
    stop: Arc<AtomicBool>,
    started: Instant,
}

/// What the world thread leaves.
struct WorldDone {
    map: LiveMap,
    record: Option<Recorder>,
    record_error: Option<String>,
    /// Frames mapped per stream, and their latencies from receipt to the map (ms).
    mapped: std::collections::BTreeMap<String, Vec<f64>>,
}

impl WorldJob {
    /// Until `stop`: frames into the map, a version per batch, the path checked on it.
    fn run(mut self, rt: tokio::runtime::Handle) -> WorldDone {
        let mut map = LiveMap::new(&self.cfg);
        let mut record_error = None;
        // The prior at the live grid's cells, once its shape is known.
        let mut prior: Option<Vec<pipeline::grid::Cell>> = None;
        // The robot's clock at a moment of ours (the last frame's receipt and stamp), to stamp
        // the walk's events in the recording.
        let mut clock: Option<(std::time::Instant, u64)> = None;
        let mut mapped: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
        while !self.stop.load(Ordering::Relaxed) {
            self.lock().heartbeat = Some(std::time::Instant::now());
            self.write_events(clock, &mut record_error);
            let first = rt.block_on(async {
                tokio::time::timeout(Duration::from_millis(100), self.queue.pop()).await
            });
            let Ok(first) = first else {
                self.retry_closed();
                continue;
            };
            let received = first.received;
            let mut frames = vec![first];
            while frames.len() < 16
                && let Some(f) = self.queue.try_pop()
            {
                frames.push(f);
            }
            // The kinds a source told (a Foxglove server's, from its first clouds).
            let kinds = self.lock().kinds.clone();
            for f in &frames {
                let kind = kinds
                    .get(&*f.stream)
                    .copied()
                    .unwrap_or_else(|| mapping::kind_of(&f.stream));
                if let Err(e) =
                    mapping::take_frame(&mut map, &self.cfg, f, kind, self.record.as_mut())
                {
                    record_error.get_or_insert(e);
                }
                if let Some(t) = f.timestamp_mono {
                    clock = Some((f.received.into_std(), (t.max(0.0) * 1e9) as u64));
                }
                mapped
                    .entry(f.stream.to_string())
                    .or_default()
                    .push(f.received.elapsed().as_secs_f64() * 1e3);
            }
            let mut grid = match map.grid() {
                Ok(g) => g,
                Err(e) => {
                    tracing::debug!("the live map: {e}");
                    continue;
                }
            };
            if let Some(p) = &self.live.prior {
                let cells = prior.get_or_insert_with(|| p.resample(&grid));
                if cells.len() == grid.cells.len() {
                    for (c, &q) in grid.cells.iter_mut().zip(cells.iter()) {
                        if *c == pipeline::grid::Cell::Unknown {
                            *c = q;
                        }
                    }
                }
            }
            let prev = {
                let mut sh = self.lock();
                for f in &frames {
                    if !sh.seen.contains(&*f.stream) {
                        sh.seen.insert(f.stream.to_string());
                    }
                }
                sh.version.clone()
            };
            if prev
                .as_ref()
                .is_some_and(|p| p.filter.grid.cells == grid.cells)
            {
                // The frames changed no cell: the version in force stands (and the path was
                // checked on it).
                self.retry_closed();
                continue;
            }
            let v = match Version::next(prev.as_deref(), grid, &self.wc, &self.cfg) {
                Ok(v) => Arc::new(v),
                Err(e) => {
                    self.lock().end = Some(format!("the live map's barriers: {e}"));
                    continue;
                }
            };
            {
                let mut sh = self.lock();
                sh.updates.push(MapUpdate {
                    t_s: self.started.elapsed().as_secs_f64(),
                    version: v.number,
                    frames: frames.len(),
                    latency_ms: received.elapsed().as_secs_f64() * 1e3,
                    refit_plan_ms: v.timings.refit_plan_ms,
                    refit_filter_ms: v.timings.refit_filter_ms,
                    changed_cells: v.plan.refit.changed_cells,
                    windows_fitted: v.plan.refit.fitted + v.filter.refit.fitted,
                });
                sh.version = Some(v.clone());
            }
            self.check_path(&v);
        }
        self.write_events(clock, &mut record_error);
        WorldDone {
            map,
            record: self.record,
            record_error,
            mapped,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// Writes the walk's events into the recording (they are taken every round, so they never
    /// pile up), stamped on the robot's clock by `clock` (a moment of ours and the robot's
    /// stamp then); without a recording or a clock yet they are dropped.
    fn write_events(
        &mut self,
        clock: Option<(std::time::Instant, u64)>,
        record_error: &mut Option<String>,
    ) {
        let events = std::mem::take(&mut self.lock().events);
        let (Some(r), Some((at, mono))) = (self.record.as_mut(), clock) else {
            return;
        };
        for (t, topic, value) in events {
            let dt = t.saturating_duration_since(at).as_nanos() as u64;
            let early = at.saturating_duration_since(t).as_nanos() as u64;
            let stamp = (mono + dt).saturating_sub(early);
            if let Err(e) = r.add_event(topic, stamp, &value) {
                record_error.get_or_insert(e.to_string());
            }
        }
    }

    /// The path left, checked exactly on `v`; a replan when an obstacle touches it; the goal
    /// occupied ends the walk.
    fn check_path(&self, v: &Version) {
        let (path, mut seg, pose, closed) = {
            let sh = self.lock();
            (sh.path.clone(), sh.seg, sh.pose, sh.closed.is_some())
        };
        let Some(pose) = pose else { return };
        if path.len() < 2 {
            return;
        }
        let g = &v.filter.grid;
        if g.cell_of(self.live.goal)
            .is_some_and(|(c, r)| g.get(c, r) == pipeline::grid::Cell::Occupied)
        {
            self.lock().end = Some(format!(
                "the goal ({:.2}, {:.2}) became occupied (map version {})",
                self.live.goal[0], self.live.goal[1], v.number
            ));
            return;
        }
        let left = remaining(&path, &mut seg, [pose.x, pose.y]);
        let on = {
            let mut sh = self.lock();
            sh.seg = seg;
            sh.planned_on
        };
        if closed {
            self.retry_closed_on(v, pose);
            return;
        }
        if let Some(k) = v.blocked_segment(&left, on) {
            let ahead_m: f64 = left
                .windows(2)
                .take(k)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum();
            // A path blocked where the robot already is (it walks inside the planner's margin,
            // which the filter allows) is replanned at most once per `REPLAN_EVERY`: the
            // filter keeps every command safe meanwhile, and a new path would start there too.
            let mut sh = self.lock();
            if ahead_m < 0.3 && sh.last_replan.is_some_and(|t| t.elapsed() < REPLAN_EVERY) {
                return;
            }
            sh.last_replan = Some(Instant::now());
            drop(sh);
            let reason = format!("an obstacle on the path, {ahead_m:.2} m ahead");
            self.replan(v, pose, reason, false);
        }
    }

    /// While the way is closed: replan at every version; past the wait, the failed replan
    /// counts again and a second ends the walk.
    fn retry_closed(&self) {
        let (v, pose) = {
            let sh = self.lock();
            (sh.version.clone(), sh.pose)
        };
        if let (Some(v), Some(pose)) = (v, pose) {
            self.retry_closed_on(&v, pose);
        }
    }

    fn retry_closed_on(&self, v: &Version, pose: Pose2) {
        let Some((since, why, _)) = self.lock().closed.clone() else {
            return;
        };
        if self.lock().end.is_some() {
            return;
        }
        {
            let mut sh = self.lock();
            if sh.last_replan.is_some_and(|t| t.elapsed() < REPLAN_EVERY) {
                return;
            }
            sh.last_replan = Some(Instant::now());
        }
        let counted = since.elapsed() >= self.live.wait;
        let reason = if counted {
            format!(
                "the way stayed closed for {:.0} s ({why})",
                self.live.wait.as_secs_f64()
            )
        } else {
            "retry while the way is closed".to_string()
        };
        self.replan(v, pose, reason, counted);
    }

    /// Replans from `pose` on `v`; `counted`: a failure is the second in a row.
    fn replan(&self, v: &Version, pose: Pose2, reason: String, counted: bool) {
        let n = {
            let mut sh = self.lock();
            sh.n_replans += 1;
            sh.n_replans
        };
        let t = std::time::Instant::now();
        let start = State {
            x: pose.x,
            y: pose.y,
            theta: pose.yaw,
        };
        let plan_on = |v: &Version| {
            v.replan(
                start,
                self.live.goal,
                self.live.goal_theta,
                &self.cfg.plan,
                self.live.seed + n,
            )
        };
        let mut out = plan_on(v);
        // (Each plan tries the filter's barriers when the planner's close the way:
        // `Version::replan`.)
        // Refitted barriers hold the certificate of a fresh fit but not always its windows,
        // which can leave a narrow passage barrier-safe only in a fresh fit (random scene 52:
        // a 1.18 m gap, closed for the refitted sets, open to a fresh fit of the same map).
        // Before the way is called closed, the same map is fitted afresh and planned on once
        // more; when that finds a path, its version is the one in force (the filter's too).
        // Not when the grid itself does not connect them: a fresh fit has the same grid.
        let mut fresh_v = None;
        let barriers_in_the_way = matches!(
            out,
            Ok((
                Outcome::NoPath {
                    why: pipeline::plan::NoPath::Barriers | pipeline::plan::NoPath::Budget,
                    ..
                },
                _
            ))
        );
        if barriers_in_the_way && !(v.plan.refit.full && v.filter.refit.full) {
            match Version::next(None, v.filter.grid.clone(), &self.wc, &self.cfg) {
                Ok(mut f) => {
                    f.number = v.number + 1;
                    let again = plan_on(&f);
                    if matches!(again, Ok((Outcome::Solved(_), _))) {
                        tracing::info!(
                            "no path on the refitted barriers; one on a fresh fit of the same map (version {})",
                            f.number
                        );
                        out = again;
                        fresh_v = Some(Arc::new(f));
                    }
                }
                Err(e) => tracing::warn!("a fresh fit of the live map: {e}"),
            }
        }
        let v = match &fresh_v {
            Some(f) => {
                let mut sh = self.lock();
                // Of the frames `v` was made of: its latency runs from their receipt, so that
                // the obstacle-to-command figure of a path on it counts from there too.
                let now_s = self.started.elapsed().as_secs_f64();
                let received_s = sh
                    .updates
                    .iter()
                    .rfind(|u| u.version == v.number)
                    .map_or(now_s, |u| u.t_s - u.latency_ms / 1e3);
                sh.updates.push(MapUpdate {
                    t_s: now_s,
                    version: f.number,
                    frames: 0,
                    latency_ms: (now_s - received_s) * 1e3,
                    refit_plan_ms: f.timings.refit_plan_ms,
                    refit_filter_ms: f.timings.refit_filter_ms,
                    changed_cells: 0,
                    windows_fitted: f.plan.refit.fitted + f.filter.refit.fitted,
                });
                sh.version = Some(f.clone());
                &**f
            }
            None => v,
        };
        let planning_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut planned_on = None;
        let failed = match out {
            Ok((Outcome::Solved(plan), on)) => {
                let path: Vec<Pose2> = plan.waypoints.iter().map(to_pose).collect();
                let mut sh = self.lock();
                if sh.closed.take().is_some() {
                    tracing::info!("the way is open again: following the new path");
                }
                if on == PlannedOn::FilterBarriers {
                    tracing::info!(
                        "a path checked against the filter's barriers: the planner's close a narrow passage"
                    );
                }
                planned_on = Some(on);
                sh.planned_on = on;
                sh.deadline = Some(deadline(&path, self.live.velocity.speed_mps, sh.cap));
                sh.path = path.clone();
                sh.seg = 0;
                sh.new_path = Some(path);
                sh.news.notify_one();
                None
            }
            Ok((Outcome::NoPath { why, stats, .. }, _)) => Some(why.explain(&stats)),
            Ok((
                Outcome::BadEndpoint {
                    which: pipeline::plan::Which::Goal,
                    why,
                },
                _,
            )) => {
                // The goal is no longer a place the robot can stand: the walk ends.
                let mut sh = self.lock();
                sh.end = Some(format!(
                    "the goal ({:.2}, {:.2}) became occupied (map version {}): {why}",
                    self.live.goal[0], self.live.goal[1], v.number
                ));
                sh.news.notify_one();
                Some(format!("the goal: {why}"))
            }
            Ok((Outcome::BadEndpoint { which, why }, _)) => Some(format!("the {which}: {why}")),
            Err(e) => Some(e.to_string()),
        };
        let quiet = reason.starts_with("retry") && failed.is_some();
        let mut sh = self.lock();
        if let Some(why) = &failed {
            match &mut sh.closed {
                None => {
                    tracing::warn!(
                        "{reason}: no path ({why}); standing, waiting up to {:.0} s",
                        self.live.wait.as_secs_f64()
                    );
                    sh.closed = Some((Instant::now(), why.clone(), 1));
                    sh.news.notify_one();
                }
                Some(c) if counted => {
                    c.2 += 1;
                    sh.end = Some(format!(
                        "the way is closed: two replans in a row found no path ({why})"
                    ));
                }
                Some(_) => {}
            }
        }
        if quiet {
            sh.quiet_retries += 1;
        } else {
            let r = Replan {
                t_s: self.started.elapsed().as_secs_f64(),
                reason,
                planning_ms,
                map_version: v.number,
                failed,
                planned_on,
            };
            if self.record.is_some() {
                let mut e = serde_json::to_value(&r).unwrap_or_default();
                if r.failed.is_none() {
                    e["path"] = serde_json::json!(
                        sh.path
                            .iter()
                            .map(|q| [q.x, q.y, q.yaw])
                            .collect::<Vec<_>>()
                    );
                }
                sh.events
                    .push((std::time::Instant::now(), "/deploy/replan", e));
            }
            sh.replans.push(r);
        }
    }
}

/// The drive loop's view of the live side.
struct LiveSide {
    shared: Arc<Mutex<Shared>>,
    /// Each source's health, named (`stream NAME`, `the Foxglove server URL`).
    health: Vec<(String, watch::Receiver<Health>)>,
    /// Since when some stream has been silent.
    stale_since: Mutex<Option<std::time::Instant>>,
    wait: Duration,
    goal: [f64; 2],
    /// The robot's radius (`grid.robot_radius_m`).
    radius_m: f64,
}

impl LiveSide {
    fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The last net under every rule that stands the robot: a walk whose robot has not moved
    /// `PROGRESS_M` for the wait plus `PROGRESS_GRACE` (longer than any rule's own wait: a
    /// closed way's, a goal's unseen, a stream's) ends, naming where it stands and the last
    /// reason the console was given; no walk stands silent until its bound.
    fn no_progress(&self, pose: Pose2) -> Option<String> {
        let mut sh = self.lock();
        let now = std::time::Instant::now();
        let p = [pose.x, pose.y];
        let at = match sh.progress {
            Some(pr) if (p[0] - pr.from[0]).hypot(p[1] - pr.from[1]) < PROGRESS_M => pr.at,
            _ => {
                sh.progress = Some(Progress { at: now, from: p });
                return None;
            }
        };
        let still = now - at;
        (still >= self.wait + PROGRESS_GRACE).then(|| {
            format!(
                "the robot has not moved {PROGRESS_M} m in {:.0} s at ({:.2}, {:.2}){}",
                still.as_secs_f64(),
                pose.x,
                pose.y,
                sh.last_why
                    .as_ref()
                    .map_or(String::new(), |w| format!(" (last: {w})"))
            )
        })
    }
}

/// Where the robot last moved from, and when.
#[derive(Debug, Clone, Copy)]
struct Progress {
    at: std::time::Instant,
    from: [f64; 2],
}

/// A walk whose robot moves less than this ...
const PROGRESS_M: f64 = 0.15;
/// ... for the wait plus this long ends.
const PROGRESS_GRACE: Duration = Duration::from_secs(10);

impl Live for LiveSide {
    fn news(&self) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + '_>> {
        let news = self.lock().news.clone();
        Box::pin(async move { news.notified().await })
    }

    fn poll(&self, pose: Pose2) -> LiveSays {
        if let Some(why) = self.no_progress(pose) {
            return LiveSays::End(why);
        }
        let says = self.says(pose);
        if let LiveSays::Hold(why) | LiveSays::Look { why, .. } = &says {
            self.lock().last_why = Some(why.clone());
        }
        says
    }
}

impl LiveSide {
    /// What the live side says at this tick, the last net aside.
    fn says(&self, pose: Pose2) -> LiveSays {
        let stale = self.health.iter().find_map(|(name, h)| match *h.borrow() {
            Health::Stale { silent_s } => Some(format!("{name} silent for {silent_s:.1} s")),
            Health::Restarting { attempt } => Some(format!("{name} cut (restart {attempt})")),
            Health::Stopped => Some(format!("{name} stopped")),
            _ => None,
        });
        {
            let mut since = self
                .stale_since
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            match (&stale, *since) {
                (Some(why), Some(t)) if t.elapsed() >= self.wait => {
                    return LiveSays::End(format!(
                        "{why}: it did not resume within {:.0} s",
                        self.wait.as_secs_f64()
                    ));
                }
                (Some(why), s) => {
                    since.get_or_insert(s.unwrap_or_else(std::time::Instant::now));
                    return LiveSays::Hold(why.clone());
                }
                (None, _) => *since = None,
            }
        }
        let mut sh = self.lock();
        sh.pose = Some(pose);
        if let Some(why) = sh.end.take() {
            return LiveSays::End(why);
        }
        // The map must keep up: a world thread that stopped (or fell far behind) stands the
        // robot, and past the wait ends the walk.
        if let Some(beat) = sh.heartbeat {
            let age = beat.elapsed();
            if age >= self.wait {
                return LiveSays::End(format!(
                    "the live map has not been updated for {:.1} s",
                    age.as_secs_f64()
                ));
            }
            if age >= MAP_STALE {
                return LiveSays::Hold(format!(
                    "the live map has not been updated for {:.1} s",
                    age.as_secs_f64()
                ));
            }
        }
        // The map may see, later than the first map did, that the robot stands closer to an
        // obstacle than its radius (a bin beside it, below the LiDAR, out of the cameras'
        // view): the filter cannot move it from there. It stands, saying so at once; if the
        // obstacle does not go (a person who stepped close does) within the wait, the walk
        // ends, naming where.
        // One cell of hysteresis: a clearance that flickers about the radius keeps the count.
        let (clearance, cell) = sh.version.as_ref().map_or((f64::INFINITY, 0.0), |v| {
            let g = &v.filter.grid;
            let reach = self.radius_m + g.resolution_m;
            (
                g.obstacle_clearance_at([pose.x, pose.y], reach),
                g.resolution_m,
            )
        });
        if clearance < self.radius_m {
            let since = *sh.pinned.get_or_insert_with(std::time::Instant::now);
            let why = format!(
                "the robot at ({:.2}, {:.2}) is {clearance:.3} m from an obstacle the live map sees, less than its radius {:.3} m: the filter cannot move it",
                pose.x, pose.y, self.radius_m
            );
            if since.elapsed() >= self.wait {
                return LiveSays::End(format!(
                    "{why}, and the obstacle did not go within {:.0} s (move the robot clear by hand)",
                    self.wait.as_secs_f64()
                ));
            }
            return LiveSays::Hold(why);
        }
        if clearance >= self.radius_m + cell {
            sh.pinned = None;
        }
        // The filter may hold the robot still for ever where its disc touches cells not seen
        // free (beside or behind it, below the LiDAR, where no sensor looks) while the path
        // asks it to walk: said after HELD_SAID, the walk ended after the wait more, naming
        // where and how close.
        if sh.held.is_some_and(|h| h.last.elapsed() > MAP_STALE) {
            sh.held = None; // the robot stood or turned since: not asked to walk
        }
        if let Some(held) = sh.held.filter(|h| h.since.elapsed() >= HELD_SAID) {
            let p = [pose.x, pose.y];
            let (unseen, occupied) = sh.version.as_ref().map_or((0.0, 0.0), |v| {
                let g = &v.filter.grid;
                (g.clearance_at(p, 2.0), g.obstacle_clearance_at(p, 2.0))
            });
            let why = format!(
                "the filter has held the robot at ({:.2}, {:.2}) still for {:.0} s: it is {unseen:.2} m from cells not seen free, {occupied:.2} m from an occupied one",
                pose.x,
                pose.y,
                held.since.elapsed().as_secs_f64()
            );
            if held.since.elapsed() >= HELD_SAID + self.wait {
                return LiveSays::End(format!(
                    "{why} (move the robot clear by hand, or give a goal it can turn to)"
                ));
            }
            sh.last_why = Some(why.clone());
            if !held.said {
                tracing::warn!(
                    "{why}; the walk ends if it still is in {:.0} s",
                    self.wait.as_secs_f64()
                );
                sh.held = Some(FilterHeld { said: true, ..held });
            }
        }
        if sh.deadline.is_some_and(|d| Instant::now() > d) {
            return LiveSays::End(
                "the walk took longer than its bound (3 x the path left at the walking speed, plus 40 s, at the last replan)".into(),
            );
        }
        // The last stretch is walked only once the goal is seen free: the planner may have
        // planned to it through unknown space.
        let unseen = sh.version.as_ref().is_some_and(|v| {
            let g = &v.filter.grid;
            g.cell_of(self.goal)
                .is_none_or(|(c, r)| g.get(c, r) == pipeline::grid::Cell::Unknown)
        });
        if unseen && (pose.x - self.goal[0]).hypot(pose.y - self.goal[1]) < GOAL_SEEN_WITHIN_M {
            let since = *sh.goal_unseen.get_or_insert_with(std::time::Instant::now);
            let why = format!(
                "the goal ({:.2}, {:.2}) is not seen free yet",
                self.goal[0], self.goal[1]
            );
            // The first look phase turns the robot (under the filter) to face the goal, out
            // of its cameras' view beside it, say; the wait counts from then on, looking to
            // either side in turn.
            let looked = since.elapsed().as_secs_f64() - LOOK_PHASE_S;
            if looked >= self.wait.as_secs_f64() {
                return LiveSays::End(format!(
                    "{why}: not within {:.0} s of facing it {GOAL_SEEN_WITHIN_M} m away",
                    self.wait.as_secs_f64()
                ));
            }
            let towards = (self.goal[1] - pose.y).atan2(self.goal[0] - pose.x);
            let phase = (looked.max(0.0) / LOOK_PHASE_S) as usize;
            let heading = if looked < 0.0 {
                towards
            } else {
                towards + LOOK_OFFSETS_RAD[phase % LOOK_OFFSETS_RAD.len()]
            };
            return LiveSays::Look { heading, why };
        }
        sh.goal_unseen = None;
        if let Some(mut p) = sh.new_path.take() {
            p[0] = pose;
            return LiveSays::Path(p);
        }
        if let Some((since, why, _)) = &sh.closed {
            // What closed the way lies towards the goal, often out of the cameras' view (the
            // robot braked facing along its last detour): while it stands, it looks towards
            // the goal, then to either side of it, so that the cameras see through what they
            // can (a person's trail is forgotten only where beams pass through it).
            let towards = (self.goal[1] - pose.y).atan2(self.goal[0] - pose.x);
            let phase = (since.elapsed().as_secs_f64() / LOOK_PHASE_S) as usize;
            return LiveSays::Look {
                heading: towards + LOOK_OFFSETS_RAD[phase % LOOK_OFFSETS_RAD.len()],
                why: format!("the way is closed ({why})"),
            };
        }
        LiveSays::Go
    }
}

/// The CBF filter on the latest version's filter world (the map as seen, at the inflation).
struct LiveFilter {
    shared: Arc<Mutex<Shared>>,
    cfg: pipeline::plan::filter::FilterConfig,
}

impl SafetyFilter for LiveFilter {
    fn filter(
        &self,
        pose: Pose2,
        current: Option<digit_bridge::protocol::Velocity2>,
        v: f64,
        omega: f64,
    ) -> Command {
        let version = self
            .shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
            .version
            .clone();
        let Some(version) = version else {
            // No map yet: nothing moves.
            return Command {
                v: 0.0,
                omega: 0.0,
                active: 0,
                min_h: None,
                map_version: 0,
            };
        };
        let world = version.filter.world();
        // The live map is in `world` itself.
        let cbf = super::CbfFilter {
            filter: pipeline::plan::filter::SafetyFilter::new(&world, self.cfg.clone()),
            world_from_map: super::WorldFromMap::default(),
        };
        let command = Command {
            map_version: version.number,
            ..cbf.filter(pose, current, v, omega)
        };
        let mut sh = self
            .shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if v > HELD_ASKED_MPS && command.v.abs() < HELD_ASKED_MPS / 5.0 {
            let now = std::time::Instant::now();
            sh.held
                .get_or_insert(FilterHeld {
                    since: now,
                    last: now,
                    said: false,
                })
                .last = now;
        } else {
            sh.held = None;
        }
        command
    }
}

/// Walks the robot from where it stands to `live.goal` on the map its `frames` make, until it
/// arrives, the walk ends, or `shutdown` completes; the robot stands on every way out.
#[allow(clippy::too_many_arguments)]
pub async fn walk_live(
    client: Client,
    reconnect: &dyn super::Connector,
    frames: Frames<'_>,
    cfg: &pipeline::Config,
    live: &LiveConfig,
    record: Option<Recorder>,
    shutdown: impl std::future::Future<Output = &'static str>,
    mut on_tick: impl FnMut(&Tick),
) -> LiveWalked {
    let started = Instant::now();
    let mut walked = LiveWalked {
        end: Err(LiveError::NoPath(String::new())),
        moved: false,
        ticks: 0,
        walk_s: 0.0,
        replans: vec![],
        quiet_retries: 0,
        updates: vec![],
        interventions: vec![],
        obstacle_to_command_ms: vec![],
        late_ticks: 0,
        streams: vec![],
        foxglove: None,
        map: LiveMap::new(cfg),
        record_error: None,
        stats: FollowStats::default(),
        last_seen: None,
    };
    super::warn_if_avoidance_off(&live.velocity.mobility);
    // Digit's streams are known by name; a Foxglove server's clouds by their first frames.
    if let Frames::Digit { streams, .. } = frames
        && live.prior.is_none()
        && !streams
            .iter()
            .any(|s| mapping::kind_of(&s.name) == SensorKind::Depth)
    {
        walked.end = Err(LiveError::NoNearField(frames.describe()));
        client.close().await;
        return walked;
    }
    let pose = match follow::base_pose(&client).await {
        Ok(p) => p,
        Err(e) => {
            walked.end = Err(e.into());
            client.close().await;
            return walked;
        }
    };
    // The map's area: the box around the start and the goal, grown; within the live map's
    // extent, or refused before anything is sent.
    let m = live.area_margin_m;
    let side_m = (pose.x - live.goal[0])
        .abs()
        .max((pose.y - live.goal[1]).abs())
        + 2.0 * m;
    if side_m > cfg.grid.live_extent_m {
        walked.end = Err(LiveError::BeyondExtent {
            x: live.goal[0],
            y: live.goal[1],
            dist_m: (pose.x - live.goal[0]).hypot(pose.y - live.goal[1]),
            side_m,
            extent_m: cfg.grid.live_extent_m,
        });
        client.close().await;
        return walked;
    }
    let mut cfg = cfg.clone();
    let res = cfg.grid.resolution_m;
    let snap = |v: f64| (v / res).floor() * res;
    cfg.grid.extents = Some([
        [
            snap(pose.x.min(live.goal[0]) - m),
            snap(pose.y.min(live.goal[1]) - m),
        ],
        [
            snap(pose.x.max(live.goal[0]) + m),
            snap(pose.y.max(live.goal[1]) + m),
        ],
    ]);
    let wc = WorldConfig {
        inflation_m: cfg.inflation_m,
        follow_margin_m: live.follow_margin_m,
        optimistic_unknown: live.optimistic_unknown,
        goal: live.goal,
    };
    let shared = Arc::new(Mutex::new(Shared::default()));
    let queue = FrameQueue::new(mapping::QUEUE_BYTES);
    let stop_world = Arc::new(AtomicBool::new(false));
    let recording = record.is_some();
    let job = WorldJob {
        queue: queue.clone(),
        shared: shared.clone(),
        cfg: cfg.clone(),
        wc,
        live: live.clone(),
        record,
        stop: stop_world.clone(),
        started,
    };
    let rt = tokio::runtime::Handle::current();
    let world = std::thread::Builder::new()
        .name("live-world".into())
        .spawn(move || job.run(rt));
    let world = match world {
        Ok(w) => w,
        Err(e) => {
            walked.end = Err(LiveError::Follow(FollowError::Live(format!(
                "the world thread: {e}"
            ))));
            client.close().await;
            return walked;
        }
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let mut health = Vec::new();
    let reading: std::pin::Pin<Box<dyn std::future::Future<Output = Ended> + Send + '_>> =
        match frames {
            Frames::Digit { host, streams } => {
                shared
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .expected = streams.iter().map(|s| s.name.clone()).collect();
                let runs: Vec<_> = streams
                    .iter()
                    .map(|s| {
                        let (tx, rx) = watch::channel(Health::Starting);
                        health.push((format!("stream {}", s.name), rx));
                        let mut stop = stop_rx.clone();
                        let (client, queue) = (&client, &queue);
                        async move {
                            let r = digit_bridge::perception::stream::run(
                                client,
                                host,
                                s,
                                queue,
                                &tx,
                                async move {
                                    let _ = stop.wait_for(|v| *v).await;
                                },
                            )
                            .await;
                            (s.name.clone(), r)
                        }
                    })
                    .collect();
                Box::pin(async move { Ended::Digit(join_all(runs).await) })
            }
            Frames::Foxglove(src) => {
                shared
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .expected = src.topics.iter().cloned().collect();
                let (tx, rx) = watch::channel(Health::Starting);
                health.push((format!("the Foxglove server {}", src.url), rx));
                let (stop, queue, shared, cfg) = (stop_rx.clone(), &queue, shared.clone(), &cfg);
                Box::pin(async move {
                    // Every cloud topic that comes is waited for by the first path; its kind
                    // is known once its first cloud is ready.
                    let seen = |topic: &str, kind: Option<SensorKind>| {
                        let mut sh = shared
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner);
                        match kind {
                            None if !sh.expected.contains(topic) => {
                                sh.expected.insert(topic.to_string());
                            }
                            Some(k) if !sh.kinds.contains_key(topic) => {
                                sh.kinds.insert(topic.to_string(), k);
                            }
                            _ => {}
                        }
                    };
                    let figures =
                        crate::ros_live::stream_foxglove(src, cfg, queue, seen, &tx, stop).await;
                    Ended::Foxglove(Box::new(figures))
                })
            }
        };
    let side = LiveSide {
        shared: shared.clone(),
        health,
        stale_since: Mutex::new(None),
        wait: live.wait,
        goal: live.goal,
        radius_m: cfg.grid.robot_radius_m,
    };
    let filter = LiveFilter {
        shared: shared.clone(),
        cfg: pipeline::plan::filter::FilterConfig {
            v_max: live.velocity.speed_mps.max(0.05),
            ..Default::default()
        },
    };
    let mut ticks = 0usize;
    let mut last_seen: Option<(Pose2, Instant)> = None;
    let mut stats = FollowStats::default();
    let mut interventions = Vec::new();
    // When each command was sent (s since the walk began) and its map version.
    let mut sent: Vec<(f64, u64)> = Vec::new();
    let (end, results) = {
        let mut all = reading;
        let mut results: Option<Ended> = None;
        let walk = async {
            // The first map, then the first path on it once every stream expected has given a
            // frame (or 3 s have passed).
            let first = tokio::time::timeout(Duration::from_secs(5), async {
                loop {
                    if let Some(v) = shared.lock().ok().and_then(|s| s.version.clone()) {
                        return v;
                    }
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            })
            .await;
            let Ok(mut v) = first else {
                return Err(LiveError::NoMap {
                    secs: 5.0,
                    streams: frames.describe(),
                });
            };
            let all_seen = || {
                shared.lock().ok().is_none_or(|s| {
                    s.expected.iter().all(|e| s.seen.contains(e)) && !s.seen.is_empty()
                })
            };
            while !all_seen() && started.elapsed() < Duration::from_secs(3) {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            if let Some(newer) = shared.lock().ok().and_then(|s| s.version.clone()) {
                v = newer;
            }
            if let Frames::Foxglove(_) = frames
                && live.prior.is_none()
            {
                let kinds = shared.lock().map(|s| s.kinds.clone()).unwrap_or_default();
                if !kinds.values().any(|k| *k == SensorKind::Depth) {
                    let topics: Vec<String> =
                        kinds.iter().map(|(t, k)| format!("{t} ({k:?})")).collect();
                    return Err(LiveError::NoNearField(format!(
                        "{}: {}",
                        frames.describe(),
                        topics.join(", ")
                    )));
                }
            }
            // The start and the goal against what the first map knows occupied, as replay
            // words it (a goal in unknown space stays allowed: the last 1.5 m wait for it).
            endpoints_clear(
                &v.filter.grid,
                [pose.x, pose.y],
                live.goal,
                cfg.grid.robot_radius_m,
            )?;
            // Digit's own avoidance keeps its threshold from what the map knows occupied.
            super::avoidance_preflight(
                &v.filter.grid,
                live.goal,
                cfg.grid.robot_radius_m,
                &live.velocity.mobility,
            )?;
            let start = State {
                x: pose.x,
                y: pose.y,
                theta: pose.yaw,
            };
            let (out, planned_on) = v
                .replan(start, live.goal, live.goal_theta, &cfg.plan, live.seed)
                .map_err(|e| LiveError::Endpoint(e.to_string()))?;
            let path: Vec<Pose2> = match out {
                Outcome::Solved(p) => p.waypoints.iter().map(to_pose).collect(),
                Outcome::NoPath { why, stats, .. } => {
                    return Err(LiveError::NoPath(why.explain(&stats)));
                }
                Outcome::BadEndpoint { which, why } => {
                    let hint = if live.optimistic_unknown
                        || !matches!(which, pipeline::plan::Which::Goal)
                    {
                        ""
                    } else {
                        " (planning through cells seen free only: the goal must be seen first, or free in a prior)"
                    };
                    return Err(LiveError::Endpoint(format!("the {which}: {why}{hint}")));
                }
            };
            {
                let mut sh = shared
                    .lock()
                    .unwrap_or_else(std::sync::PoisonError::into_inner);
                let first = deadline(&path, live.velocity.speed_mps, None);
                sh.cap = Some(first + first.saturating_duration_since(Instant::now()));
                sh.deadline = Some(first);
                sh.path = path.clone();
                sh.planned_on = planned_on;
                sh.pose = Some(pose);
            }
            tracing::info!(
                "path of {} points on map version {}: walking",
                path.len(),
                v.number
            );
            follow_velocity_live(
                &client,
                &path,
                &filter,
                &live.velocity,
                Some(&side),
                &mut stats,
                &mut |t: &Tick| {
                    ticks += 1;
                    last_seen = Some((t.pose, Instant::now()));
                    let c = t.command;
                    sent.push((started.elapsed().as_secs_f64(), c.map_version));
                    if recording {
                        let now = std::time::Instant::now();
                        let mut sh = shared
                            .lock()
                            .unwrap_or_else(std::sync::PoisonError::into_inner);
                        sh.events.push((now, "/deploy/pose", serde_json::json!({
                            "x": t.pose.x, "y": t.pose.y, "yaw": t.pose.yaw, "age_s": t.pose_age_s,
                        })));
                        sh.events.push((
                            now,
                            "/deploy/command",
                            serde_json::json!({
                                "v": c.v, "omega": c.omega,
                                "v_ref": t.reference[0], "omega_ref": t.reference[1],
                                "map_version": c.map_version, "min_h": c.min_h,
                            }),
                        ));
                    }
                    if c.v + 1e-3 < t.reference[0].min(live.velocity.speed_mps)
                        || (c.omega - t.reference[1]).abs() > 1e-3
                    {
                        interventions.push(Intervention {
                            t_s: t.t_s,
                            reference: t.reference,
                            command: [c.v, c.omega],
                            map_version: c.map_version,
                        });
                    }
                    on_tick(t);
                },
            )
            .await
            .map_err(LiveError::Follow)
        };
        tokio::pin!(walk);
        tokio::pin!(shutdown);
        let end = loop {
            tokio::select! {
                r = &mut walk => break r,
                r = &mut all, if results.is_none() => results = Some(r),
                signal = &mut shutdown => {
                    follow::stop(&client).await;
                    break Err(LiveError::Shutdown { signal });
                }
            }
        };
        // Streams stopped (perception-stream-stop), the world thread ended.
        let _ = stop_tx.send(true);
        let results = match results {
            Some(r) => r,
            None => all.await,
        };
        (end, results)
    };
    walked.moved = ticks > 0;
    stop_world.store(true, Ordering::Relaxed);
    let done = tokio::task::spawn_blocking(move || world.join()).await;
    let end = match end {
        Ok(p) => {
            follow::shutdown(client).await;
            Ok(p)
        }
        // The link may be dead: stand the robot over a new one, as offline.
        Err(LiveError::Follow(fault)) if ticks > 0 && super::link_fault(&fault) => {
            drop(client);
            let stood = super::stand_over_new_link(reconnect, live.velocity.priority, fault).await;
            Err(LiveError::Link(Box::new(stood)))
        }
        // Motion was sent: stand (again; the follower stood it on its way out).
        Err(e) if ticks > 0 => {
            follow::stop(&client).await;
            client.close().await;
            Err(e)
        }
        // Nothing was sent (no map, no path, a refused goal): nothing to stand.
        Err(e) => {
            client.close().await;
            Err(e)
        }
    };
    let sh = std::mem::take(
        &mut *shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner),
    );
    let period = 1.0 / live.velocity.rate_hz;
    walked.late_ticks = sent
        .windows(2)
        .filter(|w| {
            let gap = w[1].0 - w[0].0;
            // A gap of several periods is a hold (no command sent), not a late one.
            gap > period + 0.02 && gap < 2.5 * period
        })
        .count();
    walked.obstacle_to_command_ms = sh
        .replans
        .iter()
        .filter(|r| r.failed.is_none() && !r.reason.starts_with("retry"))
        .filter_map(|r| {
            let u = sh.updates.iter().find(|u| u.version == r.map_version)?;
            let received = u.t_s - u.latency_ms / 1e3;
            let first = sent.iter().find(|(_, v)| *v >= r.map_version)?;
            tracing::debug!(
                "replan on version {}: frames received at {received:.3} s, version published at {:.3} s, replanned by {:.3} s, first command at {:.3} s",
                r.map_version, u.t_s, r.t_s, first.0
            );
            Some((first.0 - received) * 1e3)
        })
        .collect();
    walked.replans = sh.replans;
    walked.quiet_retries = sh.quiet_retries;
    walked.updates = sh.updates;
    walked.interventions = interventions;
    walked.ticks = ticks;
    walked.stats = stats;
    walked.last_seen = last_seen.map(|(p, at)| (p, at.elapsed().as_secs_f64()));
    walked.walk_s = started.elapsed().as_secs_f64();
    walked.end = end;
    if let Ok(Ok(done)) = done {
        walked.record_error = done.record_error;
        if let Some(r) = done.record
            && let Err(e) = r.finish()
        {
            walked.record_error.get_or_insert(e.to_string());
        }
        let latencies = |name: &str| done.mapped.get(name).cloned().unwrap_or_default();
        walked.streams = match results {
            Ended::Digit(runs) => runs
                .into_iter()
                .map(|(name, r)| StreamReport::of_stream(latencies(&name), name, r))
                .collect(),
            Ended::Foxglove(figures) => {
                let reports = figures
                    .topics
                    .iter()
                    .map(|(topic, (_, kind))| {
                        let error = figures.error.clone();
                        StreamReport::new(latencies(topic), topic.clone(), *kind, None, error)
                    })
                    .collect();
                walked.foxglove = Some(*figures);
                reports
            }
        };
        walked.map = done.map;
    }
    walked
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipeline::grid::{Cell, OccupancyGrid};

    fn side_on(goal_cell: Cell, wait: Duration) -> LiveSide {
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 120, 80, Cell::Free);
        let goal = [5.0, 2.0];
        for r in 30..50 {
            for c in 90..110 {
                g.set(c, r, goal_cell);
            }
        }
        let wc = WorldConfig {
            inflation_m: 0.4,
            follow_margin_m: 0.1,
            optimistic_unknown: true,
            goal,
        };
        let v = Version::next(None, g, &wc, &pipeline::Config::default()).unwrap();
        let shared = Arc::new(Mutex::new(Shared {
            version: Some(Arc::new(v)),
            ..Shared::default()
        }));
        LiveSide {
            shared,
            health: vec![],
            stale_since: Mutex::new(None),
            wait,
            goal,
            radius_m: 0.25,
        }
    }

    fn at(x: f64) -> Pose2 {
        Pose2 {
            x,
            y: 2.0,
            yaw: 0.0,
        }
    }

    /// While the way is closed the robot looks towards the goal, then to its right and its
    /// left, a phase each.
    #[test]
    fn a_closed_way_looks_towards_the_goal_then_to_either_side() {
        let side = side_on(Cell::Free, Duration::from_secs(10));
        let look = |ago_s: f64| {
            side.shared.lock().unwrap().closed = Some((
                Instant::now() - Duration::from_secs_f64(ago_s),
                "no path".into(),
                1,
            ));
            match side.poll(at(2.0)) {
                LiveSays::Look { heading, why } => {
                    assert!(why.contains("the way is closed (no path)"), "{why}");
                    heading
                }
                other => panic!("{other:?}"),
            }
        };
        // The goal (5, 2) lies straight ahead of (2, 2).
        assert!(look(0.1).abs() < 1e-9);
        assert!((look(LOOK_PHASE_S + 0.1) + 0.75).abs() < 1e-9);
        assert!((look(2.0 * LOOK_PHASE_S + 0.1) - 0.75).abs() < 1e-9);
        assert!(look(3.0 * LOOK_PHASE_S + 0.1).abs() < 1e-9);
    }

    /// A world thread that stops going round its loop (it died, or fell far behind): the
    /// robot stands once the map is 0.5 s old, and past the wait the walk ends, naming it.
    #[test]
    fn a_map_that_stops_being_updated_stands_the_robot_then_ends_the_walk() {
        let side = side_on(Cell::Free, Duration::from_secs(2));
        let beat = |ago_ms: u64| {
            side.shared.lock().unwrap().heartbeat =
                std::time::Instant::now().checked_sub(Duration::from_millis(ago_ms));
        };
        beat(50);
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        beat(600);
        match side.poll(at(2.0)) {
            LiveSays::Hold(why) => assert!(why.contains("has not been updated for 0.6 s"), "{why}"),
            other => panic!("{other:?}"),
        }
        beat(2100);
        match side.poll(at(2.0)) {
            LiveSays::End(why) => assert!(why.contains("has not been updated for 2.1 s"), "{why}"),
            other => panic!("{other:?}"),
        }
    }

    /// A robot the map sees closer to an obstacle than its radius stands at once, saying
    /// where and how close; past the wait the walk ends; an obstacle that goes in time lets
    /// it walk on.
    #[test]
    fn a_robot_the_map_sees_too_close_to_an_obstacle_stands_then_ends_the_walk() {
        let side = side_on(Cell::Free, Duration::from_millis(50));
        let set = |cell: Cell| {
            let mut sh = side.shared.lock().unwrap();
            let v = sh.version.as_ref().unwrap();
            let mut g = v.filter.grid.clone();
            g.set(44, 40, cell); // (2.2..2.25, 2.0..2.05): 0.2 m ahead of (2, 2)
            let wc = WorldConfig {
                inflation_m: 0.4,
                follow_margin_m: 0.1,
                optimistic_unknown: true,
                goal: side.goal,
            };
            sh.version = Some(Arc::new(
                Version::next(None, g, &wc, &pipeline::Config::default()).unwrap(),
            ));
        };
        set(Cell::Occupied);
        match side.poll(at(2.0)) {
            LiveSays::Hold(why) => assert!(
                why.contains("(2.00, 2.00) is 0.200 m from an obstacle")
                    && why.contains("less than its radius 0.250 m"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        std::thread::sleep(Duration::from_millis(60));
        match side.poll(at(2.0)) {
            LiveSays::End(why) => assert!(why.contains("did not go within"), "{why}"),
            other => panic!("{other:?}"),
        }
        // Gone in time: the robot walks on, and the count starts afresh.
        side.shared.lock().unwrap().pinned = None;
        assert!(matches!(side.poll(at(2.0)), LiveSays::Hold(_)));
        set(Cell::Free);
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().pinned.is_none());
    }

    /// A filter that holds the robot still against its path is said after 2 s and ends the
    /// walk after the wait more, naming where and how close the unseen cells are.
    #[test]
    fn a_filter_that_holds_the_robot_still_ends_the_walk_naming_why() {
        let side = side_on(Cell::Unknown, Duration::from_millis(50));
        let held = |ago: Duration| {
            side.shared.lock().unwrap().held = Some(FilterHeld {
                since: std::time::Instant::now().checked_sub(ago).unwrap(),
                last: std::time::Instant::now(),
                said: false,
            });
        };
        held(Duration::from_millis(500));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        held(HELD_SAID + Duration::from_millis(10));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().held.unwrap().said);
        held(HELD_SAID + Duration::from_millis(60));
        match side.poll(at(2.0)) {
            // The unknown square begins 2.5 m from (2, 2), beyond the 2 m looked at.
            LiveSays::End(why) => assert!(
                why.contains("held the robot at (2.00, 2.00) still for 2 s")
                    && why.contains("2.00 m from cells not seen free"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        // A hold no longer asked (the robot stood or turned since) is over.
        side.shared.lock().unwrap().held = Some(FilterHeld {
            since: std::time::Instant::now() - HELD_SAID - Duration::from_secs(1),
            last: std::time::Instant::now() - Duration::from_secs(1),
            said: true,
        });
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().held.is_none());
    }

    /// The last net: a robot that has not moved for the wait plus the grace ends the walk,
    /// naming where and the last reason given; moving on starts the count afresh.
    #[test]
    fn a_robot_that_stands_too_long_ends_the_walk_with_the_last_reason() {
        let side = side_on(Cell::Free, Duration::from_millis(50));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        let stood = |ago: Duration| {
            let mut sh = side.shared.lock().unwrap();
            sh.progress = Some(Progress {
                at: std::time::Instant::now().checked_sub(ago).unwrap(),
                from: [2.0, 2.0],
            });
            sh.last_why = Some("the way is closed (no path)".into());
        };
        stood(PROGRESS_GRACE);
        assert!(matches!(side.poll(at(2.1)), LiveSays::Go));
        stood(PROGRESS_GRACE + Duration::from_millis(60));
        match side.poll(at(2.1)) {
            LiveSays::End(why) => assert!(
                why.contains("has not moved 0.15 m in 10 s at (2.10, 2.00)")
                    && why.contains("(last: the way is closed (no path))"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        // 0.2 m on: walking again.
        assert!(matches!(side.poll(at(2.2)), LiveSays::Go));
    }

    /// Planned through unknown space, the last 1.5 m to the goal waits until the goal is seen
    /// free, the robot first turning to face it, then looking to either side; past the wait
    /// (counted from the first look's end) the walk ends, naming why; a goal seen free is
    /// walked to.
    #[test]
    fn the_last_stretch_waits_for_the_goal_to_be_seen_free() {
        let side = side_on(Cell::Unknown, Duration::from_millis(50));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        // The goal (5, 2) lies straight ahead of (3.8, 2).
        match side.poll(at(3.8)) {
            LiveSays::Look { heading, why } => {
                assert!(why.contains("not seen free"), "{why}");
                assert!(heading.abs() < 1e-9, "{heading}");
            }
            other => panic!("{other:?}"),
        }
        // Looked at for the first phase and 60 ms of the wait more.
        let started = std::time::Instant::now()
            .checked_sub(Duration::from_secs_f64(LOOK_PHASE_S) + Duration::from_millis(60));
        side.shared.lock().unwrap().goal_unseen = started;
        match side.poll(at(3.8)) {
            LiveSays::End(why) => assert!(why.contains("(5.00, 2.00) is not seen free"), "{why}"),
            other => panic!("{other:?}"),
        }
        let seen = side_on(Cell::Free, Duration::from_millis(50));
        assert!(matches!(seen.poll(at(3.8)), LiveSays::Go));
    }
}
