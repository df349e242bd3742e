//! The drive loop: at a fixed rate, the latest pose (refused when stale), the replies to the
//! command in force, the blockage rule (stand, wait, probe), then one filtered command; near
//! the goal, one settling `action-goto`.

use std::time::Duration;

use serde_json::json;
use tokio::sync::mpsc::UnboundedReceiver;
use tokio::sync::watch;
use tokio::time::Instant;

use super::pursuit::{Tracker, predict, reference};
use super::{Live, LiveSays, SafetyFilter, Tick, VelocityConfig};
use crate::client::{Client, ClientError};
use crate::follow::{self, FollowError};
use crate::protocol::{
    self, Action, Event, Frame, KinematicsQuery, Pose2, Request, Status, Velocity2, wrap_angle,
};

/// The latest pose, the velocity the robot reports (forward speed, turn rate) and when it
/// arrived.
type PoseWatch = watch::Receiver<Option<(Pose2, Option<Velocity2>, Instant)>>;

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
    follow_velocity_live(client, path, filter, cfg, None, on_tick).await
}

/// [`follow_velocity`] on a live map: at every tick `live` may hand over a new path (taken
/// without stopping), hold the robot standing, or end the walk (the robot stands).
pub async fn follow_velocity_live(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    live: Option<&dyn Live>,
    on_tick: &mut impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    cfg.check()?;
    if path.len() < 2 {
        return Err(FollowError::ShortPath(path.len()));
    }
    follow::take_control(client, cfg.priority).await?;
    let period = 1.0 / cfg.rate_hz;
    let (query, pose_rx, watcher) = stamped_pose_watch(client, period / 2.0)?;
    let out = drive(client, path, filter, cfg, live, pose_rx, on_tick).await;
    watcher.abort();
    let _ = client.notify(&Request::CancelQuery { reference: query });
    client.forget(query);
    if out.is_err() {
        follow::stop(client).await;
    }
    out
}

/// A blocked way: since when, and when the motion was last tried.
#[derive(Debug, Clone, Copy)]
struct Blocked {
    since: Instant,
    probed: Instant,
}

/// The drive loop's state between ticks.
struct Drive<'a> {
    client: &'a Client,
    cfg: &'a VelocityConfig,
    filter: &'a dyn SafetyFilter,
    tracker: Tracker<'a>,
    goal: Pose2,
    /// A pose older than this stops the robot; so does a command unanswered this long.
    stale: Duration,
    /// Each command's `action-duration` (s).
    duration_s: f64,
    started: Instant,
    /// The last command sent (forward speed, turn rate).
    last_cmd: (f64, f64),
    /// The command in force: its refnum and its replies.
    latest: Option<(u64, UnboundedReceiver<Frame>)>,
    latest_sent: Instant,
    /// When the oldest command with no answer yet was sent (any frame for the newest command
    /// answers all before it: the robot handles them in order).
    unanswered_since: Option<Instant>,
    failing_since: Option<Instant>,
    blocked: Option<Blocked>,
    /// Held standing by the live map, since when.
    held: Option<Instant>,
}

/// The latest pose as this tick sees it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    pose: Pose2,
    /// The robot's reported (forward speed, turn rate), when it reports one.
    measured_vel: Option<Velocity2>,
    age: Duration,
}

/// What the blockage rule says for this tick.
enum Blockage {
    /// Send the motion (the way is clear, or this is a probe).
    Drive,
    /// Stand this tick.
    Wait,
}

impl<'a> Drive<'a> {
    /// The latest pose and its age; an error when there is none or it is stale.
    fn fresh_pose(&self, pose_rx: &PoseWatch) -> Result<Seen, FollowError> {
        let Some((pose, measured_vel, at)) = *pose_rx.borrow() else {
            return Err(ClientError::Lost.into());
        };
        let age = at.elapsed();
        if age > self.stale {
            return Err(FollowError::StalePose {
                age_s: age.as_secs_f64(),
            });
        }
        Ok(Seen {
            pose,
            measured_vel,
            age,
        })
    }

    /// The robot must keep up: a command unanswered for longer than a pose may be old means
    /// its replies (and so its commands) queue up behind each other.
    fn check_keeping_up(&self) -> Result<(), FollowError> {
        match self.unanswered_since {
            Some(since) if since.elapsed() > self.stale => Err(FollowError::SlowReplies {
                age_s: since.elapsed().as_secs_f64(),
            }),
            _ => Ok(()),
        }
    }

    /// The replies to the command in force: the last status seen decides (a command that
    /// fails is first reported running, and each tick sends a new one); an `error`, or an end
    /// that is neither its own expiry nor expected while blocked, ends the walk.
    fn read_statuses(&mut self) -> Result<(), FollowError> {
        let Some((_, rx)) = self.latest.as_mut() else {
            return Ok(());
        };
        let mut last = None;
        while let Ok(f) = rx.try_recv() {
            self.unanswered_since = None;
            let (status, info) = match Event::read(&f) {
                Event::Error { info } => {
                    return Err(FollowError::Failed {
                        index: self.tracker.seg + 1,
                        info,
                    });
                }
                Event::ActionStatus { status, info } => (Some(status), info),
                _ => (None, String::new()),
            };
            match status {
                Some(Status::Inactive) => {
                    // The command in force ended: its action-duration ran out (expected while
                    // waiting out a blockage, or after a late tick), or someone else ended it
                    // (a stolen privilege, a removal): cancelled.
                    let expired =
                        self.latest_sent.elapsed().as_secs_f64() >= self.duration_s - 1e-3;
                    if !(expired || self.blocked.is_some()) {
                        return Err(FollowError::MotionCancelled {
                            index: self.tracker.seg + 1,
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
                self.failing_since.get_or_insert_with(Instant::now);
            }
            Some(Status::Running) => self.failing_since = None,
            _ => {}
        }
        Ok(())
    }

    /// Motions failing beyond the grace: the way is blocked, so stand and wait for it to
    /// clear, probing with the motion every `probe_every`; past `clear_wait`, give up.
    async fn blockage(&mut self) -> Result<Blockage, FollowError> {
        let cfg = self.cfg;
        if let Some(since) = self.failing_since
            && since.elapsed() > cfg.failure_grace
            && self.blocked.is_none()
        {
            tracing::warn!(
                "the way is blocked: standing, waiting up to {:.0} s for it to clear",
                cfg.clear_wait.as_secs_f64()
            );
            self.client
                .note(&json!({"event": "blocked", "after_s": since.elapsed().as_secs_f64()}));
            follow::stop(self.client).await;
            self.forget_latest();
            let now = Instant::now();
            self.blocked = Some(Blocked {
                since: now,
                probed: now,
            });
            self.last_cmd = (0.0, 0.0);
            return Ok(Blockage::Wait);
        }
        let Some(Blocked { since, probed }) = self.blocked else {
            return Ok(Blockage::Drive);
        };
        if self.failing_since.is_none() && self.latest.is_some() {
            // The probe runs: the way is clear again.
            let after = since.elapsed().as_secs_f64();
            tracing::info!("the way is clear after {after:.1} s: following again");
            self.client.note(
                &json!({"event": format!("the way cleared after {after:.1} s: following again")}),
            );
            self.blocked = None;
            Ok(Blockage::Drive)
        } else if since.elapsed() > cfg.clear_wait {
            Err(FollowError::Blocked {
                secs: since.elapsed().as_secs_f64(),
            })
        } else if probed.elapsed() < cfg.probe_every {
            Ok(Blockage::Wait)
        } else {
            // Probe: send the motion once more, and see what the robot says.
            self.blocked = Some(Blocked {
                since,
                probed: Instant::now(),
            });
            self.failing_since = None;
            Ok(Blockage::Drive)
        }
    }

    /// This tick's command: the pose predicted over its latency and age at the measured
    /// velocity (the robot's speed lags the command), else at the last command; the pursuit
    /// reference through the filter. `None` once within the settle radius on the last leg.
    fn tick(&mut self, seen: Seen) -> Option<Tick> {
        let Seen {
            pose,
            measured_vel,
            age,
        } = seen;
        let cfg = self.cfg;
        let lag = cfg.pose_latency_s + age.as_secs_f64();
        let (pv, pw) = measured_vel.map_or(self.last_cmd, |m| (m.vx, m.wz));
        let predicted = predict(pose, pv, pw, lag);
        let to_goal = (self.goal.x - predicted.x).hypot(self.goal.y - predicted.y);
        let track = self
            .tracker
            .update([predicted.x, predicted.y], cfg.lookahead_m);
        if to_goal <= cfg.settle_radius_m && self.tracker.on_last_segment() {
            return None;
        }
        let (v_ref, w_ref) = reference(predicted, track.target, to_goal, cfg);
        let command = self.filter.filter(predicted, measured_vel, v_ref, w_ref);
        Some(Tick {
            t_s: self.started.elapsed().as_secs_f64(),
            pose,
            pose_age_s: age.as_secs_f64(),
            predicted,
            reference: [v_ref, w_ref],
            command,
            cross_track_m: track.cross_track_m,
            remaining_m: track.remaining_m,
        })
    }

    /// Sends the tick's command as `action-move` inside `action-duration`; it becomes the
    /// command in force.
    fn send(&mut self, tick: &Tick) -> Result<(), FollowError> {
        let cmd = tick.command;
        let mv = Action::Move {
            axy: [cmd.omega, cmd.v, 0.0],
            mobility: Some(json!({"avoid-obstacles": false})),
        };
        let (refnum, rx) = self.client.send(&Request::Action(Action::Duration {
            action: Box::new(mv),
            seconds: self.duration_s,
        }))?;
        self.latest_sent = Instant::now();
        self.unanswered_since.get_or_insert(self.latest_sent);
        if let Some((old, _)) = self.latest.replace((refnum, rx)) {
            self.client.forget(old);
        }
        self.last_cmd = (cmd.v, cmd.omega);
        self.client.note(&json!({"tick": tick}));
        Ok(())
    }

    /// What the live map says this tick: a new path is taken at once; a hold stands the
    /// robot (once) and skips the tick; a look turns it in place towards a heading, then
    /// holds; an end stands it and ends the walk.
    async fn live(&mut self, live: &dyn Live, seen: &Seen) -> Result<LiveTick, FollowError> {
        let pose = seen.pose;
        let why = match live.poll(pose) {
            LiveSays::Go => return Ok(self.resume()),
            LiveSays::Path(p) if p.len() >= 2 => {
                self.tracker.replace(p);
                return Ok(self.resume());
            }
            LiveSays::Path(p) => return Err(FollowError::ShortPath(p.len())),
            LiveSays::End(why) => return Err(FollowError::Live(why)),
            LiveSays::Look { heading, why } => {
                let off = wrap_angle(heading - pose.yaw);
                if off.abs() > LOOK_TOLERANCE_RAD {
                    let omega =
                        (self.cfg.turn_gain * off).clamp(-self.cfg.omega_max, self.cfg.omega_max);
                    if self.held.take().is_some() || self.last_cmd.1 == 0.0 {
                        self.client.note(&json!({"event": format!(
                            "{why}: turning to look towards {heading:.2} rad"
                        )}));
                    }
                    let command = self.filter.filter(pose, seen.measured_vel, 0.0, omega);
                    return Ok(LiveTick::Turn(Tick {
                        t_s: self.started.elapsed().as_secs_f64(),
                        pose,
                        pose_age_s: seen.age.as_secs_f64(),
                        predicted: pose,
                        reference: [0.0, omega],
                        command,
                        cross_track_m: 0.0,
                        remaining_m: 0.0,
                    }));
                }
                why
            }
            LiveSays::Hold(why) => why,
        };
        if self.held.is_none() {
            tracing::warn!("{why}: standing");
            self.client
                .note(&json!({"event": format!("{why}: standing")}));
            follow::stop(self.client).await;
            self.forget_latest();
            self.last_cmd = (0.0, 0.0);
            self.held = Some(Instant::now());
        }
        Ok(LiveTick::Skip)
    }

    /// Following again after a hold, if there was one.
    fn resume(&mut self) -> LiveTick {
        if let Some(since) = self.held.take() {
            let after = since.elapsed().as_secs_f64();
            self.client
                .note(&json!({"event": format!("held {after:.1} s: following again")}));
        }
        LiveTick::Follow
    }

    fn forget_latest(&mut self) {
        if let Some((old, _)) = self.latest.take() {
            self.client.forget(old);
        }
    }
}

/// What a tick does after asking the live side.
enum LiveTick {
    /// Follow the path in force.
    Follow,
    /// Send nothing (the robot stands).
    Skip,
    /// Send this turn in place.
    Turn(Tick),
}

/// A look is done once the robot faces its heading this closely.
const LOOK_TOLERANCE_RAD: f64 = 0.1;

async fn drive(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    live: Option<&dyn Live>,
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
    let mut d = Drive {
        client,
        cfg,
        filter,
        tracker: Tracker::new(path),
        goal,
        stale,
        duration_s: cfg.duration_periods / cfg.rate_hz,
        started: Instant::now(),
        last_cmd: (0.0, 0.0),
        latest: None,
        latest_sent: Instant::now(),
        unanswered_since: None,
        failing_since: None,
        blocked: None,
        held: None,
    };
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        match live {
            Some(l) => {
                // News ticks at once, but not within half a period of the last command: a
                // command must be answered before the next replaces it.
                let earliest = d.latest_sent + period / 2;
                tokio::select! {
                    _ = ticker.tick() => {}
                    () = async {
                        tokio::time::sleep_until(earliest).await;
                        l.news().await;
                    } => {}
                }
            }
            None => {
                ticker.tick().await;
            }
        }
        let seen = d.fresh_pose(&pose_rx)?;
        d.check_keeping_up()?;
        d.read_statuses()?;
        if let Some(live) = live {
            match d.live(live, &seen).await? {
                LiveTick::Follow => {}
                LiveTick::Skip => continue,
                LiveTick::Turn(tick) => {
                    d.send(&tick)?;
                    on_tick(&tick);
                    continue;
                }
            }
        }
        if let Blockage::Wait = d.blockage().await? {
            continue;
        }
        let Some(tick) = d.tick(seen) else {
            break;
        };
        d.send(&tick)?;
        on_tick(&tick);
    }
    d.forget_latest();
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
    // The reported pose carries noise and sway: arrival allows them on top of the goto's
    // tolerance.
    let arrival_m = 2.0 * cfg.position_tolerance_m + 0.05;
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
                // A goto that fails where the robot already stands within the arrival
                // tolerance has nothing left to do: not a blockage.
                let near = pose_rx.borrow().is_some_and(|(p, _, at)| {
                    at.elapsed() <= stale && (p.x - goal.x).hypot(p.y - goal.y) <= arrival_m
                });
                if near {
                    tracing::info!("the settling goto reports failure, but the robot is within {arrival_m:.2} m of the goal");
                    break Ok(());
                }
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
    if off > arrival_m {
        return Err(FollowError::NotArrived { off_m: off });
    }
    Ok(p)
}
