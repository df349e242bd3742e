//! Velocity following: at a fixed rate, from the latest pose, a pure-pursuit reference on the
//! verified path, passed through a safety filter (the CBF filter of the planner, behind the
//! [`SafetyFilter`] trait so that this crate does not depend on it), sent as `action-move` in
//! the body frame, each command wrapped in `action-duration` of a few periods so that the
//! robot stops by itself when commands stop coming. Near the goal one `action-goto` settles at
//! tight tolerances.
//!
//! No motion is sent before a fresh pose has arrived; a pose older than `stale_periods`
//! periods stops the robot; arrival is claimed only from a fresh pose within tolerance.

use std::time::Duration;

use serde_json::json;
use tokio::sync::watch;
use tokio::time::Instant;

use crate::client::{Client, ClientError};
use crate::follow::{self, FollowError};
use crate::protocol::{self, Action, Event, KinematicsQuery, Pose2, Request, Status};

/// The command a safety filter lets through.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Command {
    /// Forward speed (m/s), `>= 0`.
    pub v: f64,
    /// Turn rate (rad/s).
    pub omega: f64,
    /// Barriers active at the pose.
    pub active: usize,
    /// The smallest barrier value there (`None`: none active).
    pub min_h: Option<f64>,
}

/// Keeps commands safe: given a pose (world frame) and a reference, the command to send.
pub trait SafetyFilter: Send + Sync {
    /// At `pose` (world frame), moving at `current` (forward speed, turn rate) if known.
    fn filter(
        &self,
        pose: Pose2,
        current: Option<(f64, f64)>,
        v_ref: f64,
        omega_ref: f64,
    ) -> Command;
}

/// Settings of the velocity follower.
#[derive(Debug, Clone)]
pub struct VelocityConfig {
    /// Control rate (Hz), 5 to 50.
    pub rate_hz: f64,
    pub speed_mps: f64,
    pub omega_max: f64,
    /// Pure pursuit's look-ahead distance along the path (m).
    pub lookahead_m: f64,
    /// How old a pose is when it arrives (s): the filter acts on the pose predicted over it.
    pub pose_latency_s: f64,
    /// Each `action-move` lasts this many periods unless replaced.
    pub duration_periods: f64,
    /// A heading error beyond this turns in place first (rad).
    pub turn_in_place_rad: f64,
    pub turn_gain: f64,
    /// Within this of the goal, the settling goto takes over (m).
    pub settle_radius_m: f64,
    pub position_tolerance_m: f64,
    pub orientation_tolerance_rad: f64,
    /// A pose older than this many periods stops the robot.
    pub stale_periods: f64,
    pub failure_grace: Duration,
    /// A blocked way (motions failing beyond the grace): stand and wait this long for it to
    /// clear, probing with the motion every `probe_every`, before giving up.
    pub clear_wait: Duration,
    pub probe_every: Duration,
    /// Replans after a blockage that did not clear (`follow_with_recovery`).
    pub max_replans: u32,
    pub priority: i64,
    /// Budget of the settling goto (s).
    pub settle_timeout_s: f64,
}

impl Default for VelocityConfig {
    fn default() -> Self {
        VelocityConfig {
            rate_hz: 10.0,
            speed_mps: 0.3,
            omega_max: 0.8,
            lookahead_m: 0.4,
            pose_latency_s: 0.05,
            duration_periods: 3.0,
            turn_in_place_rad: 1.0,
            turn_gain: 1.5,
            settle_radius_m: 0.08,
            position_tolerance_m: 0.05,
            orientation_tolerance_rad: 0.2,
            stale_periods: 3.0,
            failure_grace: Duration::from_secs(1),
            clear_wait: Duration::from_secs(10),
            probe_every: Duration::from_secs(1),
            max_replans: 2,
            priority: 0,
            settle_timeout_s: 30.0,
        }
    }
}

impl VelocityConfig {
    /// The values must make sense before anything moves.
    pub fn check(&self) -> Result<(), String> {
        let pos = |v: f64| v > 0.0 && v.is_finite();
        if !(5.0..=50.0).contains(&self.rate_hz) {
            return Err(format!("rate {} Hz: must be 5 to 50", self.rate_hz));
        }
        for (k, v) in [
            ("speed", self.speed_mps),
            ("turn rate", self.omega_max),
            ("look-ahead", self.lookahead_m),
            ("duration periods", self.duration_periods),
            ("stale periods", self.stale_periods),
            ("position tolerance", self.position_tolerance_m),
        ] {
            if !pos(v) {
                return Err(format!("{k} {v}: must be positive and finite"));
            }
        }
        if !(self.pose_latency_s >= 0.0 && self.pose_latency_s.is_finite()) {
            return Err("pose latency must be >= 0".into());
        }
        Ok(())
    }
}

/// One control tick, for logs, progress and tests.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Tick {
    /// Seconds since following began.
    pub t_s: f64,
    /// The latest pose and its age (s).
    pub pose: [f64; 3],
    pub pose_age_s: f64,
    /// The pose the command was filtered at (predicted over latency and age).
    pub predicted: [f64; 3],
    /// The tracker's (v, omega) and the filter's command.
    pub reference: [f64; 2],
    pub command: Command,
    pub cross_track_m: f64,
    pub remaining_m: f64,
}

fn seg_dist(p: [f64; 2], a: Pose2, b: Pose2) -> (f64, f64) {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let l2 = dx * dx + dy * dy;
    let s = if l2 > 0.0 {
        (((p[0] - a.x) * dx + (p[1] - a.y) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a.x - s * dx).hypot(p[1] - a.y - s * dy), s)
}

/// Pure pursuit on a polyline: the segment the robot is on (never going back), the distance to
/// the path, the look-ahead point and the length left.
#[derive(Debug)]
struct Tracker<'a> {
    path: &'a [Pose2],
    seg: usize,
}

/// A turn sharper than this at a waypoint is not cut (rad).
const SHARP_RAD: f64 = 1.2;

impl Tracker<'_> {
    /// The turn at waypoint `i` (between the segments meeting there), radians.
    fn turn_at(&self, i: usize) -> f64 {
        if i == 0 || i + 1 >= self.path.len() {
            return 0.0;
        }
        let (a, b, c) = (self.path[i - 1], self.path[i], self.path[i + 1]);
        let h1 = (b.y - a.y).atan2(b.x - a.x);
        let h2 = (c.y - b.y).atan2(c.x - b.x);
        wrap(h2 - h1).abs()
    }

    fn len(&self, i: usize) -> f64 {
        (self.path[i + 1].x - self.path[i].x).hypot(self.path[i + 1].y - self.path[i].y)
    }

    /// (cross-track distance, look-ahead point, remaining length) from `p`.
    fn update(&mut self, p: [f64; 2], lookahead: f64) -> (f64, [f64; 2], f64) {
        let n = self.path.len();
        // Advance while the next segment is at least as near (at most a few at a time).
        let (mut best, mut s) = seg_dist(p, self.path[self.seg], self.path[self.seg + 1]);
        for k in self.seg + 1..(self.seg + 4).min(n - 1) {
            let (d, sk) = seg_dist(p, self.path[k], self.path[k + 1]);
            if d <= best + 1e-9 {
                (best, s, self.seg) = (d, sk, k);
            }
        }
        // Walk `lookahead` along the path from the projection, stopping at a sharp corner (so
        // that the robot does not cut it: it turns there instead).
        let mut left = lookahead;
        let mut i = self.seg;
        let mut t = s;
        let target = loop {
            let l = self.len(i);
            let rest = l * (1.0 - t);
            if rest >= left || i + 2 >= n || self.turn_at(i + 1) > SHARP_RAD {
                let u = if l > 0.0 {
                    (t + left / l).min(1.0)
                } else {
                    1.0
                };
                let (a, b) = (self.path[i], self.path[i + 1]);
                break [a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)];
            }
            left -= rest;
            i += 1;
            t = 0.0;
        };
        let remaining = self.len(self.seg) * (1.0 - s)
            + (self.seg + 1..n - 1).map(|k| self.len(k)).sum::<f64>();
        (best, target, remaining)
    }
}

/// The pose after driving (v, omega) for `dt` from `p` (exact unicycle arc).
pub fn predict(p: Pose2, v: f64, omega: f64, dt: f64) -> Pose2 {
    if omega.abs() < 1e-9 {
        return Pose2 {
            x: p.x + v * dt * p.yaw.cos(),
            y: p.y + v * dt * p.yaw.sin(),
            yaw: p.yaw,
        };
    }
    let yaw = p.yaw + omega * dt;
    let r = v / omega;
    Pose2 {
        x: p.x + r * (yaw.sin() - p.yaw.sin()),
        y: p.y - r * (yaw.cos() - p.yaw.cos()),
        yaw: wrap(yaw),
    }
}

fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The latest pose and when it arrived.
type PoseWatch = watch::Receiver<Option<(Pose2, Option<(f64, f64)>, Instant)>>;

/// A periodic pose query: its refnum, the latest pose, the task that reads the results.
fn stamped_pose_watch(
    client: &Client,
    period_s: f64,
) -> Result<(u64, PoseWatch, tokio::task::JoinHandle<()>), ClientError> {
    let (query, mut results) = client.send(&Request::QueryGroup {
        queries: vec![KinematicsQuery::base()],
        period_s,
    })?;
    let (tx, rx) = watch::channel(None);
    let task = tokio::spawn(async move {
        while let Some(f) = results.recv().await {
            // The first query's answer: the pose, and the velocity in the body frame (forward
            // speed and turn rate) when the robot reports it.
            if let Some((p, vel)) = Event::read(&f).base_pose() {
                let _ = tx.send(Some((p, vel, Instant::now())));
            }
        }
    });
    Ok((query, rx, task))
}

/// Follows `path` (world frame; the first point is where the robot stands) at `cfg.rate_hz`,
/// every command through `filter`; `on_tick` sees every tick. Returns the robot's final pose
/// (a fresh one, within tolerance of the goal). On any fault the robot is stopped.
pub async fn follow_velocity(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    on_tick: &mut impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    cfg.check().map_err(FollowError::Config)?;
    if path.len() < 2 {
        return Err(FollowError::Config("a path needs two waypoints".into()));
    }
    follow::take_control(client, cfg.priority).await?;
    let period = 1.0 / cfg.rate_hz;
    let (query, pose_rx, watcher) = stamped_pose_watch(client, period / 2.0)?;
    let out = drive(client, path, filter, cfg, pose_rx, on_tick).await;
    watcher.abort();
    let _ = client.notify(&Request::CancelQuery { reference: query });
    client.forget(query);
    if out.is_err() {
        follow::stop(client).await;
    }
    out
}

/// A step of the recovery policy, for logs and the deploy report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Step {
    /// Seconds since following began.
    pub t_s: f64,
    pub what: String,
}

/// [`follow_velocity`] under the recovery policy: a blockage that outlasts the wait (the
/// follower stands and probes for `clear_wait`) is met by replanning from the robot's pose
/// (`replan` gives a new world-frame path, or why there is none), at most `cfg.max_replans`
/// times; then the robot stands and the error is returned. `steps` records every step.
pub async fn follow_with_recovery(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    mut replan: impl FnMut(Pose2, u32) -> Result<Vec<Pose2>, String>,
    steps: &mut Vec<Step>,
    mut on_tick: impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    let started = Instant::now();
    let step = |steps: &mut Vec<Step>, what: String| {
        tracing::warn!("{what}");
        client.note(&json!({"event": what}));
        steps.push(Step {
            t_s: started.elapsed().as_secs_f64(),
            what,
        });
    };
    let max_replans = cfg.max_replans;
    let mut path = path.to_vec();
    let mut n = 0;
    loop {
        match follow_velocity(client, &path, filter, cfg, &mut on_tick).await {
            Err(e @ FollowError::Blocked { .. }) if n < max_replans => {
                n += 1;
                step(
                    steps,
                    format!(
                        "{e}; the robot stands; replanning from its pose ({n} of {max_replans})"
                    ),
                );
                let pose = follow::base_pose(client).await?;
                match replan(pose, n) {
                    Ok(p) if p.len() >= 2 => {
                        step(
                            steps,
                            format!(
                                "replanned: {} points from ({:.2}, {:.2})",
                                p.len(),
                                pose.x,
                                pose.y
                            ),
                        );
                        path = p;
                        path[0] = pose;
                    }
                    Ok(_) => return Err(FollowError::Config("the new path is empty".into())),
                    Err(why) => {
                        step(steps, format!("replanning failed: {why}; the robot stands"));
                        return Err(e);
                    }
                }
            }
            Err(e) => {
                step(steps, format!("{e}; the robot stands"));
                return Err(e);
            }
            Ok(p) => {
                step(steps, format!("arrived at ({:.2}, {:.2})", p.x, p.y));
                return Ok(p);
            }
        }
    }
}

async fn drive(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    mut pose_rx: PoseWatch,
    on_tick: &mut impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let stale = period.mul_f64(cfg.stale_periods);
    // No motion before a fresh pose.
    // (The guard `wait_for` returns is dropped at once: only the arrival matters.)
    tokio::time::timeout(Duration::from_secs(3), pose_rx.wait_for(Option::is_some))
        .await
        .map_err(|_| FollowError::StalePose { age_s: 3.0 })?
        .map(drop)
        .map_err(|_| ClientError::Lost)?;
    let goal = *path.last().unwrap_or(&path[0]);
    let mut tracker = Tracker { path, seg: 0 };
    let started = Instant::now();
    let mut last_cmd = (0.0, 0.0);
    let mut latest: Option<(u64, tokio::sync::mpsc::UnboundedReceiver<protocol::Frame>)> = None;
    let mut failing_since: Option<Instant> = None;
    // Blocked: since when, and when the motion was last tried.
    let mut blocked: Option<(Instant, Instant)> = None;
    let duration = cfg.duration_periods / cfg.rate_hz;
    let mut latest_sent = Instant::now();
    // When the oldest command with no answer yet was sent (any frame for the newest command
    // answers all before it: the robot handles them in order).
    let mut unanswered_since: Option<Instant> = None;
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        ticker.tick().await;
        let Some((pose, measured_vel, at)) = *pose_rx.borrow() else {
            return Err(ClientError::Lost.into());
        };
        let age = at.elapsed();
        if age > stale {
            return Err(FollowError::StalePose {
                age_s: age.as_secs_f64(),
            });
        }
        // Statuses of the command in force: the last one seen decides (a command that fails
        // is first reported running, and each tick sends a new one).
        // The robot must keep up: a command unanswered for longer than a pose may be old means
        // its replies (and so its commands) queue up behind each other.
        if let Some(since) = unanswered_since
            && since.elapsed() > stale
        {
            return Err(FollowError::SlowReplies {
                age_s: since.elapsed().as_secs_f64(),
            });
        }
        if let Some((_, rx)) = latest.as_mut() {
            let mut last = None;
            while let Ok(f) = rx.try_recv() {
                unanswered_since = None;
                let (status, info) = match Event::read(&f) {
                    Event::Error { info } => {
                        return Err(FollowError::Failed {
                            index: tracker.seg + 1,
                            info,
                        });
                    }
                    Event::ActionStatus { status, info } => (Some(status), info),
                    _ => (None, String::new()),
                };
                match status {
                    Some(Status::Inactive) => {
                        // The command in force ended: its action-duration ran out (expected
                        // while waiting out a blockage, or after a late tick), or someone
                        // else ended it (a stolen privilege, a removal): cancelled.
                        let expired = latest_sent.elapsed().as_secs_f64() >= duration - 1e-3;
                        if !(expired || blocked.is_some()) {
                            return Err(FollowError::Cancelled {
                                index: tracker.seg + 1,
                                info,
                            });
                        }
                    }
                    Some(st) => last = Some(st),
                    None => {}
                }
            }
            match last {
                Some(Status::Failure) => {
                    failing_since.get_or_insert_with(Instant::now);
                }
                Some(Status::Running) => failing_since = None,
                _ => {}
            }
        }
        if let Some(since) = failing_since
            && since.elapsed() > cfg.failure_grace
            && blocked.is_none()
        {
            // The way is blocked: stand, then wait for it to clear.
            tracing::warn!(
                "the way is blocked: standing, waiting up to {:.0} s for it to clear",
                cfg.clear_wait.as_secs_f64()
            );
            client.note(&json!({"event": "blocked", "after_s": since.elapsed().as_secs_f64()}));
            follow::stop(client).await;
            if let Some((old, _)) = latest.take() {
                client.forget(old);
            }
            blocked = Some((Instant::now(), Instant::now()));
            last_cmd = (0.0, 0.0);
            continue;
        }
        if let Some((since, probed)) = blocked {
            if failing_since.is_none() && latest.is_some() {
                // The probe runs: the way is clear again.
                tracing::info!(
                    "the way is clear after {:.1} s: following again",
                    since.elapsed().as_secs_f64()
                );
                client.note(&json!({"event": format!("the way cleared after {:.1} s: following again", since.elapsed().as_secs_f64())}));
                blocked = None;
            } else if since.elapsed() > cfg.clear_wait {
                return Err(FollowError::Blocked {
                    secs: since.elapsed().as_secs_f64(),
                });
            } else if probed.elapsed() < cfg.probe_every {
                continue;
            } else {
                // Probe: send the motion once more (below), and see what the robot says.
                blocked = Some((since, Instant::now()));
                failing_since = None;
            }
        }
        // Predict over the pose's latency and age at the measured velocity (the robot's speed
        // lags the command), else at the last command.
        let lag = cfg.pose_latency_s + age.as_secs_f64();
        let (pv, pw) = measured_vel.unwrap_or(last_cmd);
        let predicted = predict(pose, pv, pw, lag);
        let to_goal = (goal.x - predicted.x).hypot(goal.y - predicted.y);
        let (cross, target, remaining) =
            tracker.update([predicted.x, predicted.y], cfg.lookahead_m);
        if to_goal <= cfg.settle_radius_m && tracker.seg + 2 >= path.len() {
            break;
        }
        let alpha = wrap((target[1] - predicted.y).atan2(target[0] - predicted.x) - predicted.yaw);
        let (v_ref, w_ref) = if alpha.abs() > cfg.turn_in_place_rad {
            (
                0.0,
                (cfg.turn_gain * alpha).clamp(-cfg.omega_max, cfg.omega_max),
            )
        } else {
            // Slower in turns, and on a braking curve into the goal (0.5 m/s^2).
            let brake = (2.0 * 0.5 * to_goal).sqrt();
            let v = cfg.speed_mps.min(brake) * alpha.cos().max(0.0);
            let w = 2.0 * v * alpha.sin() / cfg.lookahead_m + 0.5 * cfg.turn_gain * alpha;
            (v, w.clamp(-cfg.omega_max, cfg.omega_max))
        };
        let cmd = filter.filter(predicted, measured_vel, v_ref, w_ref);
        let mv = Action::Move {
            axy: [cmd.omega, cmd.v, 0.0],
            mobility: Some(json!({"avoid-obstacles": false})),
        };
        let (refnum, rx) = client.send(&Request::Action(Action::Duration {
            action: Box::new(mv),
            seconds: duration,
        }))?;
        latest_sent = Instant::now();
        unanswered_since.get_or_insert(latest_sent);
        if let Some((old, _)) = latest.replace((refnum, rx)) {
            client.forget(old);
        }
        last_cmd = (cmd.v, cmd.omega);
        let tick = Tick {
            t_s: started.elapsed().as_secs_f64(),
            pose: [pose.x, pose.y, pose.yaw],
            pose_age_s: age.as_secs_f64(),
            predicted: [predicted.x, predicted.y, predicted.yaw],
            reference: [v_ref, w_ref],
            command: cmd,
            cross_track_m: cross,
            remaining_m: remaining,
        };
        client.note(&json!({"tick": tick}));
        on_tick(&tick);
    }
    if let Some((old, _)) = latest.take() {
        client.forget(old);
    }
    settle(client, goal, cfg, &mut pose_rx, stale).await
}

/// One `action-goto` at tight tolerances; success claimed from a fresh pose within them.
async fn settle(
    client: &Client,
    goal: Pose2,
    cfg: &VelocityConfig,
    pose_rx: &mut PoseWatch,
    stale: Duration,
) -> Result<Pose2, FollowError> {
    let goto = protocol::goto(
        goal,
        cfg.position_tolerance_m,
        cfg.orientation_tolerance_rad,
    );
    let (refnum, mut statuses) = client.send(&Request::Action(Action::Timeout {
        action: Box::new(goto),
        seconds: cfg.settle_timeout_s,
    }))?;
    let deadline = Instant::now() + Duration::from_secs_f64(cfg.settle_timeout_s + 2.0);
    let mut failing_since: Option<Instant> = None;
    let result = loop {
        let grace = failing_since.map(|t| cfg.failure_grace.saturating_sub(t.elapsed()));
        tokio::select! {
            f = statuses.recv() => {
                let Some(f) = f else { break Err(FollowError::Client(ClientError::Lost)) };
                match Event::read(&f) {
                    Event::Error { info } => break Err(FollowError::Failed { index: 0, info }),
                    Event::ActionStatus { status: Status::Success, .. } => break Ok(()),
                    Event::ActionStatus { status: Status::Running, .. } => failing_since = None,
                    Event::ActionStatus { status: Status::Failure, .. } => { failing_since.get_or_insert_with(Instant::now); }
                    Event::ActionStatus { status: Status::Inactive, info } => break Err(FollowError::Cancelled { index: 0, info }),
                    _ => {}
                }
            }
            _ = async { match grace { Some(g) => tokio::time::sleep(g).await, None => std::future::pending().await } } => {
                break Err(FollowError::Blocked { secs: cfg.failure_grace.as_secs_f64() });
            }
            _ = tokio::time::sleep_until(deadline) => break Err(FollowError::Timeout { index: 0, secs: cfg.settle_timeout_s }),
        }
    };
    client.forget(refnum);
    result?;
    // Arrival from a fresh pose only (one that arrived after the success).
    let after = Instant::now();
    let fresh = tokio::time::timeout(
        stale.max(Duration::from_secs(1)),
        pose_rx.wait_for(|p| p.is_some_and(|(_, _, at)| at >= after)),
    )
    .await
    .map_err(|_| FollowError::StalePose {
        age_s: stale.as_secs_f64(),
    })?
    .map_err(|_| ClientError::Lost)?
    .map(|(p, _, _)| p);
    let p = fresh.ok_or(ClientError::Lost)?;
    let off = (p.x - goal.x).hypot(p.y - goal.y);
    // The reported pose carries noise and sway: allow them on top of the goto's tolerance.
    if off > 2.0 * cfg.position_tolerance_m + 0.05 {
        return Err(FollowError::NotArrived { off_m: off });
    }
    Ok(p)
}
