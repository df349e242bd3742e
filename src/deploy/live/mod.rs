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
mod view;
mod world;

pub use config::*;
use filter::*;
pub use report::*;
use shared::*;
use side::*;
pub use view::{Snapshot, VIEW_EVERY, ViewSender};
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

/// Walks the robot from where it stands to `live.goal` on the map its `frames` make, until it
/// arrives, the walk ends, or `shutdown` completes; the robot stands on every way out.
#[allow(clippy::too_many_arguments)]
pub async fn walk_live(
    client: Client,
    reconnect: &dyn super::Connector,
    frames: Frames<'_>,
    cfg: &pipeline::Config,
    live: &LiveConfig,
    sinks: Sinks,
    shutdown: impl std::future::Future<Output = &'static str>,
    mut on_tick: impl FnMut(&Tick),
) -> LiveWalked {
    let started = Instant::now();
    let mut walked = LiveWalked {
        source: if matches!(frames, Frames::Fixed) {
            "fixed"
        } else {
            "live"
        },
        path_length_m: None,
        end: Err(LiveError::NoPath(String::new())),
        moved: false,
        ticks: 0,
        walk_s: 0.0,
        replans: vec![],
        quiet_retries: 0,
        stamped_ahead: 0,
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
    let fixed = matches!(frames, Frames::Fixed);
    if fixed && live.prior.is_none() {
        walked.end = Err(LiveError::NoMap {
            secs: 0.0,
            streams: "no stream and no prior map".into(),
        });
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
    // A fixed map is its own area.
    let m = live.area_margin_m;
    let side_m = (pose.x - live.goal[0])
        .abs()
        .max((pose.y - live.goal[1]).abs())
        + 2.0 * m;
    if !fixed && side_m > cfg.grid.live_extent_m {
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
    let recording = sinks.record.is_some();
    let job = WorldJob {
        queue: queue.clone(),
        shared: shared.clone(),
        cfg: cfg.clone(),
        wc,
        live: live.clone(),
        record: sinks.record,
        view: sinks.view,
        shown: Default::default(),
        stop: stop_world.clone(),
        started,
    };
    // A fixed map: its one version made here, no world thread (nothing changes it, so
    // nothing replans; the drive loop's policies stand).
    let world = if fixed {
        if let Some(p) = &live.prior {
            job.update(p.in_world(), vec![], Default::default(), 0, Instant::now());
        }
        Ok(None)
    } else {
        let rt = tokio::runtime::Handle::current();
        std::thread::Builder::new()
            .name("live-world".into())
            .spawn(move || job.run(rt))
            .map(Some)
    };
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
            Frames::Fixed => {
                let mut stop = stop_rx.clone();
                Box::pin(async move {
                    let _ = stop.wait_for(|v| *v).await;
                    Ended::Fixed
                })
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
        longest_wait: live.wait.max(live.wait_movers),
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
    let first_length = std::cell::Cell::new(None);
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
                    s.expected.iter().all(|e| s.seen.contains(e)) && (fixed || !s.seen.is_empty())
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
            let (path, planned_on) = first_path(&v, pose, live, &cfg)?;
            first_length.set(Some(super::path_length_m(&path)));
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
                        sh.events.push(Event { at: now, topic: "/deploy/pose", value: serde_json::json!({
                            "x": t.pose.x, "y": t.pose.y, "yaw": t.pose.yaw, "age_s": t.pose_age_s,
                        })});
                        sh.events.push(Event {
                            at: now,
                            topic: "/deploy/command",
                            value: serde_json::json!({
                                "v": c.v, "omega": c.omega,
                                "v_ref": t.reference[0], "omega_ref": t.reference[1],
                                "map_version": c.map_version, "min_h": c.min_h,
                            }),
                        });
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
    let done = match world {
        Some(world) => tokio::task::spawn_blocking(move || world.join().ok())
            .await
            .ok()
            .flatten(),
        None => None,
    };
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
    walked.stamped_ahead = sh.stamped_ahead;
    walked.updates = sh.updates;
    walked.interventions = interventions;
    walked.ticks = ticks;
    walked.path_length_m = first_length.get();
    walked.stats = stats;
    walked.last_seen = last_seen.map(|(p, at)| (p, at.elapsed().as_secs_f64()));
    walked.walk_s = started.elapsed().as_secs_f64();
    walked.end = end;
    if let Some(done) = done {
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
            Ended::Fixed => vec![],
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
