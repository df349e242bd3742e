//! The drive loop: at a fixed rate, the latest pose (refused when stale), the replies to the
//! recent commands, the robot-stop rule (stand, probe later, end at the last stop), then one
//! filtered command bounded on the robot's side; near the goal, one settling `action-goto`.

use std::collections::VecDeque;
use std::time::Duration;

use serde_json::json;
use tokio::sync::mpsc::UnboundedReceiver;
use tokio::sync::watch;
use tokio::time::Instant;

use super::pursuit::{Tracker, predict, reference};
use super::{Live, LiveSays, SafetyFilter, Tick, VelocityConfig};
use crate::client::{Client, ClientError};
use crate::follow::{self, FollowError, FollowStats};
use crate::protocol::{
    self, Event, Frame, KinematicsQuery, Pose2, Request, Status, Velocity2, bounded_move,
    wrap_angle,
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
/// every command through `filter`; `on_tick` sees every tick, `stats` counts the robot's stops
/// and the bounds that fired. Returns the robot's final pose (a fresh one, within tolerance of
/// the goal). On any fault the robot is stopped.
pub async fn follow_velocity(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    stats: &mut FollowStats,
    on_tick: &mut impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    follow_velocity_live(client, path, filter, cfg, None, stats, on_tick).await
}

/// [`follow_velocity`] on a live map: at every tick `live` may hand over a new path (taken
/// without stopping), hold the robot standing, or end the walk (the robot stands).
pub async fn follow_velocity_live(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    live: Option<&dyn Live>,
    stats: &mut FollowStats,
    on_tick: &mut impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    cfg.check()?;
    if path.len() < 2 {
        return Err(FollowError::ShortPath(path.len()));
    }
    follow::take_control(client, cfg.priority).await?;
    let period = 1.0 / cfg.rate_hz;
    let (query, pose_rx, watcher) = stamped_pose_watch(client, period / 2.0)?;
    let out = drive(client, path, filter, cfg, live, pose_rx, stats, on_tick).await;
    watcher.abort();
    let _ = client.notify(&Request::CancelQuery { reference: query });
    client.forget(query);
    if out.is_err() {
        follow::stop(client).await;
    }
    out
}

/// A motion sent, whose replies are read for as long as it is recent.
struct Sent {
    refnum: u64,
    at: Instant,
    replies: UnboundedReceiver<Frame>,
    /// Its bound fired (counted once).
    bound_fired: bool,
}

/// A motion's failure counts for this many periods after it was sent (a replaced motion's
/// failure still comes in after the next was sent).
const RECENT_PERIODS: u32 = 3;

/// The drive loop's state between ticks.
struct Drive<'a> {
    client: &'a Client,
    cfg: &'a VelocityConfig,
    filter: &'a dyn SafetyFilter,
    tracker: Tracker<'a>,
    goal: Pose2,
    period: Duration,
    /// A pose older than this stops the robot; so does a command unanswered this long.
    stale: Duration,
    /// Each command's bound (s): the `action-duration` of its sequence.
    duration_s: f64,
    started: Instant,
    /// The last command sent (forward speed, turn rate).
    last_cmd: (f64, f64),
    /// The motions sent in the last `RECENT_PERIODS` periods, oldest first; the last is the
    /// one in force.
    recent: VecDeque<Sent>,
    /// When the oldest command with no answer yet was sent (any frame for the newest command
    /// answers all before it: the robot handles them in order).
    unanswered_since: Option<Instant>,
    /// Standing after a robot stop, until this probe time.
    probe_at: Option<Instant>,
    /// Held standing by the live map, since when.
    held: Option<Instant>,
    stats: &'a mut FollowStats,
}

/// The latest pose as this tick sees it.
#[derive(Debug, Clone, Copy)]
struct Seen {
    pose: Pose2,
    /// The robot's reported (forward speed, turn rate), when it reports one.
    measured_vel: Option<Velocity2>,
    age: Duration,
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

    /// The replies to the recent motions. The first `failure` of any of them is returned (a
    /// robot stop: a replaced motion's counts, and a newer one's `running` does not clear
    /// it); a sequence's `success` is its bound firing (counted); a replaced motion's
    /// `inactive` is expected, the one in force's is a cancellation (someone else replaced
    /// or removed it, or took the privilege); an `error` ends the walk.
    fn read_statuses(&mut self) -> Result<Option<String>, FollowError> {
        let newest = self.recent.back().map(|s| s.refnum);
        let mut failure = None;
        for sent in self.recent.iter_mut() {
            while let Ok(f) = sent.replies.try_recv() {
                if Some(sent.refnum) == newest {
                    self.unanswered_since = None;
                }
                match Event::read(&f) {
                    Event::Error { info } => {
                        return Err(FollowError::Failed {
                            index: self.tracker.seg + 1,
                            info,
                        });
                    }
                    Event::ActionStatus { status, info } => match status {
                        Status::Failure => {
                            failure.get_or_insert(info);
                        }
                        Status::Success if !sent.bound_fired => {
                            sent.bound_fired = true;
                            self.stats.bound_stops += 1;
                            self.client.note(&json!({"event": "a motion's bound fired (no newer command in time): the robot idled", "bound_stops": self.stats.bound_stops}));
                        }
                        Status::Inactive if Some(sent.refnum) == newest => {
                            return Err(FollowError::MotionCancelled {
                                index: self.tracker.seg + 1,
                                info,
                            });
                        }
                        _ => {}
                    },
                    _ => {}
                }
            }
        }
        // Older motions are read for RECENT_PERIODS periods, then forgotten.
        let keep = self.period * RECENT_PERIODS;
        while self.recent.len() > 1 && self.recent.front().is_some_and(|s| s.at.elapsed() > keep) {
            if let Some(old) = self.recent.pop_front() {
                self.client.forget(old.refnum);
            }
        }
        Ok(failure)
    }

    /// The robot stopped a motion: stand at once and stand until the probe (or end the walk
    /// at the last stop); the live side may still hand over a new path meanwhile.
    async fn robot_stopped(&mut self, info: &str) -> Result<(), FollowError> {
        self.forget_recent();
        self.last_cmd = (0.0, 0.0);
        let wait = follow::robot_stop(self.client, self.stats, &self.cfg.stops, info).await?;
        self.probe_at = Some(Instant::now() + wait);
        Ok(())
    }

    /// Whether the robot stands after a robot stop this tick (no motion until the probe);
    /// past the probe time it follows again, and the probe's first motion tells.
    fn standing_for_probe(&mut self) -> bool {
        match self.probe_at {
            Some(at) if Instant::now() < at => true,
            Some(_) => {
                self.probe_at = None;
                self.client
                    .note(&json!({"event": "probing after a robot stop: following again"}));
                false
            }
            None => false,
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

    /// Sends the tick's command as a motion the robot bounds itself ([`bounded_move`]); it
    /// becomes the command in force.
    fn send(&mut self, tick: &Tick) -> Result<(), FollowError> {
        let cmd = tick.command;
        let motion = bounded_move([cmd.omega, cmd.v, 0.0], self.cfg.mobility, self.duration_s);
        let (refnum, replies) = self.client.send(&Request::Action(motion))?;
        let at = Instant::now();
        self.unanswered_since.get_or_insert(at);
        self.recent.push_back(Sent {
            refnum,
            at,
            replies,
            bound_fired: false,
        });
        self.last_cmd = (cmd.v, cmd.omega);
        self.client.note(&json!({"tick": tick}));
        Ok(())
    }

    /// When the command in force was sent.
    fn latest_sent(&self) -> Option<Instant> {
        self.recent.back().map(|s| s.at)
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
            self.forget_recent();
            self.last_cmd = (0.0, 0.0);
            self.held = Some(Instant::now());
        }
        Ok(LiveTick::Skip)
    }

    /// While standing for a probe, the live side is still heard: a new path is taken (the
    /// probe follows it), an end ends the walk; nothing moves.
    fn live_while_stopped(&mut self, live: &dyn Live, seen: &Seen) -> Result<(), FollowError> {
        match live.poll(seen.pose) {
            LiveSays::Path(p) if p.len() >= 2 => self.tracker.replace(p),
            LiveSays::Path(p) => return Err(FollowError::ShortPath(p.len())),
            LiveSays::End(why) => return Err(FollowError::Live(why)),
            LiveSays::Go | LiveSays::Hold(_) | LiveSays::Look { .. } => {}
        }
        Ok(())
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

    fn forget_recent(&mut self) {
        for old in self.recent.drain(..) {
            self.client.forget(old.refnum);
        }
        self.unanswered_since = None;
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

#[allow(clippy::too_many_arguments)]
async fn drive(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    live: Option<&dyn Live>,
    mut pose_rx: PoseWatch,
    stats: &mut FollowStats,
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
        period,
        stale,
        duration_s: cfg.duration_periods / cfg.rate_hz,
        started: Instant::now(),
        last_cmd: (0.0, 0.0),
        recent: VecDeque::new(),
        unanswered_since: None,
        probe_at: None,
        held: None,
        stats,
    };
    let mut ticker = tokio::time::interval(period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        match live {
            Some(l) => {
                // News ticks at once, but not within half a period of the last command: a
                // command must be answered before the next replaces it.
                let earliest = d.latest_sent().unwrap_or(d.started) + period / 2;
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
        if let Some(info) = d.read_statuses()? {
            d.robot_stopped(&info).await?;
            continue;
        }
        if d.standing_for_probe() {
            if let Some(live) = live {
                d.live_while_stopped(live, &seen)?;
            }
            continue;
        }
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
        let Some(tick) = d.tick(seen) else {
            break;
        };
        d.send(&tick)?;
        on_tick(&tick);
    }
    d.forget_recent();
    let goal = match *pose_rx.borrow() {
        Some((p, _, _)) if cfg.keep_arrival_heading => Pose2 { yaw: p.yaw, ..goal },
        _ => goal,
    };
    settle(client, goal, cfg, &mut pose_rx, stale, d.stats).await
}

/// One `action-goto` at tight tolerances; success claimed from a fresh pose within them. A
/// failure where the robot already stands within the arrival tolerance is arrival; any other
/// is a robot stop (stand, probe with the goto again, end at the last stop).
async fn settle(
    client: &Client,
    goal: Pose2,
    cfg: &VelocityConfig,
    pose_rx: &mut PoseWatch,
    stale: Duration,
    stats: &mut FollowStats,
) -> Result<Pose2, FollowError> {
    // The reported pose carries noise and sway: arrival allows them on top of the goto's
    // tolerance.
    let arrival_m = 2.0 * cfg.position_tolerance_m + 0.05;
    loop {
        let goto = protocol::goto(
            goal,
            cfg.position_tolerance_m,
            cfg.orientation_tolerance_rad,
            cfg.mobility,
        );
        // The goto ends at the goal (8 cm away at most); our deadline stands it otherwise.
        let (refnum, mut statuses) = client.send(&Request::Action(goto))?;
        let deadline = Instant::now() + Duration::from_secs_f64(cfg.settle_timeout_s);
        let result = loop {
            tokio::select! {
                f = statuses.recv() => {
                    let Some(f) = f else { break Err(FollowError::Client(ClientError::Lost)) };
                    match Event::read(&f) {
                        Event::Error { info } => break Err(FollowError::Failed { index: 0, info }),
                        Event::ActionStatus { status: Status::Success, .. } => break Ok(None),
                        Event::ActionStatus { status: Status::Failure, info } => break Ok(Some(info)),
                        Event::ActionStatus { status: Status::Inactive, info } => break Err(FollowError::Cancelled { index: 0, info }),
                        _ => {}
                    }
                }
                _ = tokio::time::sleep_until(deadline) => break Err(FollowError::Timeout { index: 0, secs: cfg.settle_timeout_s }),
            }
        };
        client.forget(refnum);
        // A goto that fails, or does not end in its budget, where the robot already stands
        // within the arrival tolerance has nothing left to do: not a stop (the robot is
        // stood). A goto to a target a few centimetres away can hunt about it for ever:
        // the pelvis sways 2 cm while the legs move, and the goto's tolerance is 5 cm.
        let near = || {
            pose_rx.borrow().is_some_and(|(p, _, at)| {
                at.elapsed() <= stale && (p.x - goal.x).hypot(p.y - goal.y) <= arrival_m
            })
        };
        let info = match result {
            Ok(None) => break,
            Ok(Some(info)) => info,
            Err(e @ FollowError::Timeout { .. }) if !near() => return Err(e),
            Err(FollowError::Timeout { secs, .. }) => format!("no success within {secs:.0} s"),
            Err(e) => return Err(e),
        };
        if near() {
            tracing::info!(
                "the settling goto: {info}, but the robot is within {arrival_m:.2} m of the goal"
            );
            follow::stop(client).await;
            break;
        }
        let wait = follow::robot_stop(
            client,
            stats,
            &cfg.stops,
            &format!("the settling goto: {info}"),
        )
        .await?;
        tokio::time::sleep(wait).await;
    }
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
