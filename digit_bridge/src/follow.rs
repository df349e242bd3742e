//! Walking Digit along verified waypoints.
//!
//! The privilege is acquired first (no action is ever sent before it is granted) and the
//! operation mode checked; the base pose is watched through a periodic `query-group`. Each
//! waypoint is one `action-goto` in the world frame, wrapped in `action-timeout` sized from the
//! leg's length and a walking speed, so the robot bounds its own motion even if this client
//! vanishes. Status follows the SDK's rule: `success` is done; a `failure` that lasts longer
//! than `failure_grace` fails (a failure may turn back into `running`); `inactive` means
//! cancelled (replaced, removed, privilege stolen); an `error` fails. On any fault, on drift
//! off the leg beyond `drift_tolerance_m`, and on cancellation, the robot is stopped: stand,
//! then `remove-action`.

use std::time::Duration;

use tokio::time::Instant;

use tokio::sync::watch;

use crate::client::{Client, ClientError};
use crate::protocol::{self, Action, Event, KinematicsQuery, Pose2, Request, Status};
use crate::velocity::segment_distance;

#[derive(Debug, Clone)]
pub struct FollowConfig {
    pub position_tolerance_m: f64,
    pub orientation_tolerance_rad: f64,
    /// Sizes each leg's `action-timeout` (the paper walked Digit at 0.1 m/s).
    pub speed_mps: f64,
    pub timeout_margin_s: f64,
    pub drift_tolerance_m: f64,
    pub failure_grace: Duration,
    pub poll_period_s: f64,
    pub priority: i64,
}

impl Default for FollowConfig {
    fn default() -> Self {
        FollowConfig {
            position_tolerance_m: 0.1,
            orientation_tolerance_rad: 0.3,
            speed_mps: 0.1,
            timeout_margin_s: 10.0,
            drift_tolerance_m: 0.15,
            failure_grace: Duration::from_secs(1),
            poll_period_s: 0.1,
            priority: 0,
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
    #[error("the way is blocked: the motion has reported failure for {secs:.1} s")]
    Blocked { secs: f64 },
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

/// Walks `waypoints` (world frame; the first is where the robot stands now).
pub async fn follow(
    client: &Client,
    waypoints: &[Pose2],
    cfg: &FollowConfig,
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
    let out = walk(client, waypoints, cfg, pose_rx, &mut progress).await;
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

async fn walk(
    client: &Client,
    wps: &[Pose2],
    cfg: &FollowConfig,
    mut pose_rx: watch::Receiver<Option<Pose2>>,
    progress: &mut impl FnMut(Progress),
) -> Result<Pose2, FollowError> {
    let n = wps.len();
    let leg_len = |i: usize| (wps[i].x - wps[i - 1].x).hypot(wps[i].y - wps[i - 1].y);
    let mut pose = wps.first().copied().unwrap_or(Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    });
    for i in 1..n {
        let len = leg_len(i);
        let timeout_s = len / cfg.speed_mps.max(1e-3) + cfg.timeout_margin_s;
        let goto = protocol::goto(
            wps[i],
            cfg.position_tolerance_m,
            cfg.orientation_tolerance_rad,
        );
        let (refnum, mut statuses) = client.send(&Request::Action(Action::Timeout {
            action: Box::new(goto),
            seconds: timeout_s,
        }))?;
        let deadline =
            tokio::time::Instant::now() + Duration::from_secs_f64(timeout_s + cfg.timeout_margin_s);
        let mut failing_since: Option<Instant> = None;
        let mut info = String::new();
        let result = loop {
            let grace = failing_since.map(|t| cfg.failure_grace.saturating_sub(t.elapsed()));
            tokio::select! {
                f = statuses.recv() => {
                    let Some(f) = f else { break Err(FollowError::Client(ClientError::Lost)) };
                    let (status, text) = match Event::read(&f) {
                        Event::Error { info } => break Err(FollowError::Failed { index: i, info }),
                        Event::ActionStatus { status, info } => (status, info),
                        _ => continue,
                    };
                    info = text;
                    match status {
                        Status::Success => break Ok(()),
                        Status::Running => failing_since = None,
                        Status::Failure => { failing_since.get_or_insert_with(Instant::now); }
                        Status::Inactive => break Err(FollowError::Cancelled { index: i, info: info.clone() }),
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
                _ = async { match grace { Some(g) => tokio::time::sleep(g).await, None => std::future::pending().await } } => {
                    break Err(FollowError::Failed { index: i, info: format!("failure lasting over {:.1} s: {info}", cfg.failure_grace.as_secs_f64()) });
                }
                _ = tokio::time::sleep_until(deadline) => break Err(FollowError::Timeout { index: i, secs: timeout_s + cfg.timeout_margin_s }),
            }
        };
        client.forget(refnum);
        result?;
    }
    // Done: the last goto succeeded and is over; the robot stands where it ended.
    Ok(pose)
}

/// After a lost connection nothing could be sent (the `action-timeout` bounded the motion):
/// reconnect with backoff, take the privilege again and stand the robot. Returns where it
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
