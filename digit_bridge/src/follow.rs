//! Walking Digit along verified waypoints, and the rules every follower shares.
//!
//! The privilege is acquired first (no action is ever sent before it is granted) and the
//! operation mode checked; the base pose is watched through a periodic `query-group`. Each
//! waypoint is one `action-goto` in the world frame, with Digit's own obstacle avoidance as the
//! config says ([`Mobility`]); the goto ends at its verified waypoint (at most 1 m away), and a
//! transient session's actions end when its connection closes, so the robot bounds the motion
//! if this client vanishes. Our own deadline (the leg at the walking speed, plus a margin)
//! stops it otherwise. Status: `success` is done; `inactive` means cancelled (replaced,
//! removed, privilege stolen); an `error` fails.
//!
//! **A robot stop is the robot's verdict** ([`StopPolicy`], shared with velocity following):
//! the first `failure` of a motion (Digit's own avoidance saw an imminent collision, or it has
//! no clear way) stands the robot at once (a stand sent and seen) and is never re-sent over;
//! nothing moves until the next probe (the `n`th stop waits `n` x `probe_every`: at most one
//! probe a second), which sends the motion again; the `max_stops`th stop ends the walk
//! standing ([`FollowError::RobotStopped`]). On any other fault, on drift off the leg beyond
//! `drift_tolerance_m`, and on cancellation, the robot is stood.

use std::time::Duration;

use tokio::sync::watch;

use crate::client::{Client, ClientError};
use crate::protocol::segment_distance;
use crate::protocol::{self, Action, Event, KinematicsQuery, Mobility, Pose2, Request, Status};

#[derive(Debug, Clone)]
pub struct FollowConfig {
    pub position_tolerance_m: f64,
    pub orientation_tolerance_rad: f64,
    /// Sizes each leg's `action-timeout` (the paper walked Digit at 0.1 m/s).
    pub speed_mps: f64,
    pub timeout_margin_s: f64,
    pub drift_tolerance_m: f64,
    pub poll_period_s: f64,
    pub priority: i64,
    /// Digit's own obstacle avoidance, sent with every goto.
    pub mobility: Mobility,
    pub stops: StopPolicy,
}

impl Default for FollowConfig {
    fn default() -> Self {
        FollowConfig {
            position_tolerance_m: 0.1,
            orientation_tolerance_rad: 0.3,
            speed_mps: 0.1,
            timeout_margin_s: 10.0,
            drift_tolerance_m: 0.15,
            poll_period_s: 0.1,
            priority: 0,
            mobility: Mobility::default(),
            stops: StopPolicy::default(),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum FollowError {
    #[error(
        "the robot did not grant the change-action-command privilege (another client holds it with a higher priority?)"
    )]
    Privilege,
    #[error("the robot is in operation mode `{0}`, not locomotion")]
    Mode(String),
    #[error("waypoint {index}: the goto failed: {info}")]
    Failed { index: usize, info: String },
    #[error(
        "waypoint {index}: the goto was cancelled (replaced, removed or the privilege was taken): {info}"
    )]
    Cancelled { index: usize, info: String },
    /// Velocity following: the streamed motion in force was ended by someone else.
    #[error(
        "segment {index}: the motion was cancelled (replaced, removed or the privilege was taken): {info}"
    )]
    MotionCancelled { index: usize, info: String },
    #[error(
        "waypoint {index}: the robot is {off_m:.2} m off the verified leg (tolerance {tol_m:.2} m)"
    )]
    Drift {
        index: usize,
        off_m: f64,
        tol_m: f64,
    },
    #[error("waypoint {index}: no success within {secs:.0} s")]
    Timeout { index: usize, secs: f64 },
    #[error("the robot's pose is {age_s:.2} s old (no fresh pose): stopped")]
    StalePose { age_s: f64 },
    #[error(
        "the robot has not answered a command for {age_s:.2} s: it falls behind the control rate (its replies queue up), so streamed commands would run late: stopping"
    )]
    SlowReplies { age_s: f64 },
    /// The robot stopped the walk's motions `stops` times (its own avoidance saw an imminent
    /// collision, or a goto found no clear way): the walk ends standing.
    #[error(
        "the robot stopped the motion {stops} times (its own obstacle avoidance, or no clear way; the last: {info}): the walk ends standing"
    )]
    RobotStopped { stops: u32, info: String },
    #[error("the goto succeeded but the robot's fresh pose is {off_m:.2} m from the goal")]
    NotArrived { off_m: f64 },
    #[error("follower settings: {0}")]
    Config(#[from] SettingError),
    #[error("a path to follow needs two waypoints, got {0}")]
    ShortPath(usize),
    /// Velocity following on a live map: the map's side ended the walk (the way closed, the
    /// goal became occupied, a stream died).
    #[error("{0}")]
    Live(String),
    #[error(transparent)]
    Client(#[from] ClientError),
}

impl FollowError {
    /// The error's kind in one word, for reports (`robot_stopped`, `stale_pose`, ...).
    pub fn kind(&self) -> &'static str {
        match self {
            FollowError::Privilege => "privilege",
            FollowError::Mode(_) => "mode",
            FollowError::Failed { .. } => "failed",
            FollowError::Cancelled { .. } | FollowError::MotionCancelled { .. } => "cancelled",
            FollowError::Drift { .. } => "drift",
            FollowError::Timeout { .. } => "timeout",
            FollowError::StalePose { .. } => "stale_pose",
            FollowError::SlowReplies { .. } => "slow_replies",
            FollowError::RobotStopped { .. } => "robot_stopped",
            FollowError::NotArrived { .. } => "not_arrived",
            FollowError::Config(_) => "config",
            FollowError::ShortPath(_) => "short_path",
            FollowError::Live(_) => "live",
            FollowError::Client(_) => "link",
        }
    }
}

/// Progress: waypoint `index` of `count`, distance left along the remaining legs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Progress {
    pub index: usize,
    pub count: usize,
    pub remaining_m: f64,
    pub pose: Pose2,
}

/// A follower setting that cannot be used: which, its value and what it must be.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{setting} {value}: must be {want}")]
pub struct SettingError {
    pub setting: &'static str,
    pub value: f64,
    pub want: &'static str,
}

/// What the robot's own side did during a walk (the report's figures).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct FollowStats {
    /// Motions the robot stopped with `failure` (its own avoidance, no clear way).
    pub robot_stops: u32,
    /// Streamed motions whose bound fired: the sequence reached its `action-idle` because no
    /// newer command came in time (late ticks), never arrival.
    pub bound_stops: u32,
}

/// How a robot stop is met: stand at once; the `n`th stop waits `n` x `probe_every` before the
/// next probe; the `max_stops`th ends the walk.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopPolicy {
    pub probe_every: Duration,
    pub max_stops: u32,
}

impl Default for StopPolicy {
    fn default() -> Self {
        StopPolicy {
            probe_every: Duration::from_secs(1),
            max_stops: 3,
        }
    }
}

/// The robot stopped a motion with `failure` (`info`): stand it (sent and seen), count the
/// stop, and say how long to stand before the next probe; at the policy's last stop, the walk
/// ends ([`FollowError::RobotStopped`]).
pub async fn robot_stop(
    client: &Client,
    stats: &mut FollowStats,
    policy: &StopPolicy,
    info: &str,
) -> Result<Duration, FollowError> {
    stats.robot_stops += 1;
    let n = stats.robot_stops;
    tracing::warn!(
        "the robot stopped the motion ({info}): standing (robot stop {n} of at most {})",
        policy.max_stops
    );
    client.note(&serde_json::json!({"event": format!("robot stop {n}: {info}"), "robot_stops": n}));
    stop(client).await;
    if n >= policy.max_stops {
        return Err(FollowError::RobotStopped {
            stops: n,
            info: info.to_string(),
        });
    }
    Ok(policy.probe_every * n)
}

/// Stops the robot: `action-stand`, then waits (at most 1 s) to see it running. The stand is
/// left as the current action (removing it would leave the robot with no action, which the
/// API does not define). Whether the stand was seen running; best effort (the link may be gone).
pub async fn stop(client: &Client) -> bool {
    let Ok((r, mut statuses)) = client.send(&Request::Action(Action::Stand)) else {
        return false;
    };
    let seen = tokio::time::timeout(Duration::from_secs(1), async {
        while let Some(f) = statuses.recv().await {
            match Event::read(&f) {
                Event::ActionStatus {
                    status: Status::Running | Status::Success,
                    ..
                } => return true,
                Event::Error { .. } => return false,
                _ => {}
            }
        }
        false
    })
    .await
    .unwrap_or(false);
    client.forget(r);
    seen
}

/// Takes the `change-action-command` privilege at `priority` and checks the operation mode:
/// nothing moves before both.
pub async fn take_control(client: &Client, priority: i64) -> Result<(), FollowError> {
    let reply = client.request(&Request::privilege(priority)).await?;
    if !protocol::has_privilege(&reply) {
        return Err(FollowError::Privilege);
    }
    let status = client.request(&Request::GetRobotStatus).await?;
    match Event::read(&status) {
        Event::RobotStatus {
            operation_mode: Some(m),
            ..
        } if m != "locomotion" => Err(FollowError::Mode(m)),
        _ => Ok(()),
    }
}

/// The robot's base pose in the world frame, once.
pub async fn base_pose(client: &Client) -> Result<Pose2, FollowError> {
    let f = client
        .request(&Request::GetObjectKinematics(KinematicsQuery::base()))
        .await?;
    Event::read(&f).base_pose().map(|(p, _)| p).ok_or_else(|| {
        FollowError::Client(ClientError::Robot {
            kind: "get-object-kinematics".into(),
            info: format!("a reply without a readable `transform`: {}", f.to_text()),
        })
    })
}

/// Walks `waypoints` (world frame; the first is where the robot stands now); `stats` counts
/// the robot's stops.
pub async fn follow(
    client: &Client,
    waypoints: &[Pose2],
    cfg: &FollowConfig,
    stats: &mut FollowStats,
    mut progress: impl FnMut(Progress),
) -> Result<Pose2, FollowError> {
    take_control(client, cfg.priority).await?;
    // Watch the pose.
    let (query, mut results) = client.send(&Request::QueryGroup {
        queries: vec![KinematicsQuery::base()],
        period_s: cfg.poll_period_s,
    })?;
    let (pose_tx, pose_rx) = watch::channel(None::<Pose2>);
    let watcher = tokio::spawn(async move {
        while let Some(f) = results.recv().await {
            if let Some((p, _)) = Event::read(&f).base_pose() {
                let _ = pose_tx.send(Some(p));
            }
        }
    });
    let out = walk(client, waypoints, cfg, pose_rx, stats, &mut progress).await;
    watcher.abort();
    let _ = client.notify(&Request::CancelQuery { reference: query });
    client.forget(query);
    match out {
        Ok(p) => Ok(p),
        Err(e) => {
            stop(client).await;
            Err(e)
        }
    }
}

/// How one goto ended.
enum Leg {
    Done,
    /// The robot stopped it (`failure`), with its info.
    Stopped(String),
}

async fn walk(
    client: &Client,
    wps: &[Pose2],
    cfg: &FollowConfig,
    mut pose_rx: watch::Receiver<Option<Pose2>>,
    stats: &mut FollowStats,
    progress: &mut impl FnMut(Progress),
) -> Result<Pose2, FollowError> {
    let n = wps.len();
    let leg_len = |i: usize| (wps[i].x - wps[i - 1].x).hypot(wps[i].y - wps[i - 1].y);
    let mut pose = wps.first().copied().unwrap_or(Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    });
    let mut i = 1;
    while i < n {
        let len = leg_len(i);
        let timeout_s = len / cfg.speed_mps.max(1e-3) + cfg.timeout_margin_s;
        let goto = protocol::goto(
            wps[i],
            cfg.position_tolerance_m,
            cfg.orientation_tolerance_rad,
            cfg.mobility,
        );
        let (refnum, mut statuses) = client.send(&Request::Action(goto))?;
        let deadline = tokio::time::Instant::now() + Duration::from_secs_f64(timeout_s);
        let result = loop {
            tokio::select! {
                f = statuses.recv() => {
                    let Some(f) = f else { break Err(FollowError::Client(ClientError::Lost)) };
                    let (status, info) = match Event::read(&f) {
                        Event::Error { info } => break Err(FollowError::Failed { index: i, info }),
                        Event::ActionStatus { status, info } => (status, info),
                        _ => continue,
                    };
                    match status {
                        Status::Success => break Ok(Leg::Done),
                        Status::Running => {}
                        Status::Failure => break Ok(Leg::Stopped(info)),
                        Status::Inactive => break Err(FollowError::Cancelled { index: i, info }),
                    }
                }
                changed = pose_rx.changed() => {
                    if changed.is_err() { break Err(FollowError::Client(ClientError::Lost)) }
                    if let Some(p) = *pose_rx.borrow_and_update() {
                        pose = p;
                        // On the current leg or the one before: a pose sampled just before
                        // the last goto ended may arrive after this one was sent, and both
                        // legs were verified.
                        let mut off = segment_distance([p.x, p.y], wps[i - 1], wps[i]).0;
                        if i >= 2 {
                            off = off.min(segment_distance([p.x, p.y], wps[i - 2], wps[i - 1]).0);
                        }
                        if off > cfg.drift_tolerance_m {
                            break Err(FollowError::Drift { index: i, off_m: off, tol_m: cfg.drift_tolerance_m });
                        }
                        let here = (wps[i].x - p.x).hypot(wps[i].y - p.y);
                        let rest: f64 = (i + 1..n).map(leg_len).sum();
                        progress(Progress { index: i, count: n - 1, remaining_m: here + rest, pose: p });
                    }
                }
                _ = tokio::time::sleep_until(deadline) => break Err(FollowError::Timeout { index: i, secs: timeout_s }),
            }
        };
        client.forget(refnum);
        match result? {
            Leg::Done => i += 1,
            Leg::Stopped(info) => {
                // Stand, then probe with the same goto (the leg is verified from anywhere
                // along the one before it).
                let wait =
                    robot_stop(client, stats, &cfg.stops, &format!("waypoint {i}: {info}")).await?;
                tokio::time::sleep(wait).await;
            }
        }
    }
    // Done: the last goto succeeded; the robot stands where it ended.
    Ok(pose)
}

/// After a lost connection (the robot idled as its transient session ended, or its bounded
/// motion ran out): reconnect with backoff, take the privilege again and stand the robot. Returns where it
/// stands, or why that could not be done.
pub async fn recover(
    url: &str,
    opts: crate::client::ConnectOptions,
    priority: i64,
) -> Result<Pose2, FollowError> {
    let client = Client::connect(url, opts).await?;
    stand_over(&client, priority).await
}

/// Over a fresh connection: take the privilege, stand the robot, and say where it stands.
pub async fn stand_over(client: &Client, priority: i64) -> Result<Pose2, FollowError> {
    let reply = client.request(&Request::privilege(priority)).await?;
    if !protocol::has_privilege(&reply) {
        return Err(FollowError::Privilege);
    }
    stop(client).await;
    base_pose(client).await
}

/// A clean shutdown: stop the robot first (a stand, left in place), then close.
pub async fn shutdown(client: Client) {
    stop(&client).await;
    client.close().await;
}
