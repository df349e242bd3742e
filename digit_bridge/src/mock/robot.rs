//! The robot the mock simulates: its state (pose, velocity, the current action, the privilege
//! holder, connections, periodic queries), its dynamics under [`Realism`], and the faults that
//! fire on time.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

use super::MockConfig;
use super::handlers::Refusal;
use crate::protocol::{
    Event, KinematicsQuery, Pose2, Representation, Status, Velocity2, wrap_angle,
};

/// What makes the mock as hard as a robot (`mock-robot --realism`).
#[derive(Debug, Clone, PartialEq)]
pub struct Realism {
    /// Standard deviation of the reported position (m) and yaw (rad).
    pub pose_noise_m: f64,
    pub yaw_noise_rad: f64,
    /// Age of every reported pose (s).
    pub latency_s: f64,
    /// Lateral sway of the pelvis while walking (amplitude, m) at the step frequency (Hz).
    pub sway_m: f64,
    pub step_hz: f64,
    /// Acceleration limits (m/s^2, rad/s^2).
    pub max_accel: f64,
    pub max_turn_accel: f64,
    /// A goto succeeds only after standing still this long (s).
    pub settle_s: f64,
    pub seed: u64,
}

impl Default for Realism {
    fn default() -> Self {
        Realism {
            pose_noise_m: 0.01,
            yaw_noise_rad: 0.3_f64.to_radians(),
            latency_s: 0.05,
            sway_m: 0.02,
            step_hz: 1.0,
            max_accel: 1.0,
            max_turn_accel: 2.0,
            settle_s: 0.3,
            seed: 7,
        }
    }
}

#[derive(Debug, Clone)]
pub(super) enum Motion {
    Goto {
        target: Pose2,
        pos_tol: f64,
        ori_tol: f64,
    },
    Move {
        vx: f64,
        vy: f64,
        wz: f64,
    },
    Stand,
}

/// The current action on the robot.
#[derive(Debug, Clone)]
pub(super) struct Current {
    pub(super) conn: u64,
    pub(super) refnum: Option<u64>,
    pub(super) queue: VecDeque<Motion>,
    pub(super) started: f64,
    pub(super) deadline: Option<f64>,
    pub(super) status: Status,
}

/// The privilege holder.
#[derive(Debug, Clone, Copy)]
pub(super) struct Holder {
    pub(super) conn: u64,
    pub(super) priority: i64,
    pub(super) since: f64,
}

/// A client connection: where its frames go, whether a fault froze it.
#[derive(Debug)]
pub(super) struct Conn {
    pub(super) tx: mpsc::UnboundedSender<Message>,
    pub(super) frozen: Arc<std::sync::atomic::AtomicBool>,
}

/// A periodic `query-group`.
#[derive(Debug, Clone)]
pub(super) struct Query {
    pub(super) conn: u64,
    pub(super) refnum: u64,
    pub(super) queries: Vec<KinematicsQuery>,
    pub(super) period: f64,
    pub(super) next: f64,
}

pub(super) struct Robot {
    pub(super) cfg: MockConfig,
    /// The base's true pose (the pelvis: with the gait's sway).
    pub(super) pose: Pose2,
    /// Forward speed and turn rate (realism: limited in acceleration).
    pub(super) vel: (f64, f64),
    /// The true poses of the last second, for reported poses with latency and for sweeps
    /// rendered along the path the base really took.
    pub(super) history: VecDeque<(f64, Pose2)>,
    /// The sway offset now part of `pose`.
    pub(super) sway: f64,
    pub(super) still_since: Option<f64>,
    pub(super) rng: ChaCha8Rng,
    pub(super) t: f64,
    pub(super) action: Option<Current>,
    pub(super) holder: Option<Holder>,
    pub(super) conns: BTreeMap<u64, Conn>,
    pub(super) queries: Vec<Query>,
    /// Stream starts the handler took, for the server to bind and answer.
    pub(super) stream_starts: Vec<super::sensors::PendingStart>,
    /// The streams running (a second start of one is a "Duplicate stream").
    pub(super) streams: std::collections::BTreeSet<String>,
    /// The streams whose first connection was cut (`stream-cut`).
    pub(super) cut_streams: std::collections::BTreeSet<String>,
}

impl Robot {
    /// Sends `e` to connection `conn` (if it is still there) as a reply to `refnum`.
    pub(super) fn send(&self, conn: u64, e: &Event, refnum: Option<u64>) {
        if let Some(c) = self.conns.get(&conn) {
            let _ = c.tx.send(Message::text(e.frame(refnum).to_text()));
        }
    }

    pub(super) fn status(&mut self, s: Status, info: &str) {
        if let Some(a) = self.action.as_mut() {
            if a.status == s {
                return;
            }
            a.status = s;
            let e = Event::ActionStatus {
                status: s,
                info: info.to_string(),
            };
            let (conn, refnum) = (a.conn, a.refnum);
            self.send(conn, &e, refnum);
        }
    }

    /// Ends the current action with `inactive` (replaced, removed, stolen).
    pub(super) fn cancel(&mut self, info: &str) {
        self.status(Status::Inactive, info);
        self.action = None;
    }

    /// Seconds since the privilege was granted (faults count from there).
    pub(super) fn since_grant(&self) -> Option<f64> {
        self.holder.map(|h| self.t - h.since)
    }

    pub(super) fn operation_mode(&self) -> &str {
        self.cfg.faults.mode.as_deref().unwrap_or("locomotion")
    }

    /// The pose the robot reports: the true pose `latency_s` ago, with noise (realism).
    fn reported_pose(&mut self) -> Pose2 {
        let Some(re) = self.cfg.realism.clone() else {
            return self.pose;
        };
        let at = self.t - re.latency_s;
        let p = self
            .history
            .iter()
            .rev()
            .find(|(t, _)| *t <= at)
            .or(self.history.front())
            .map_or(self.pose, |(_, p)| *p);
        let mut gauss = |sd: f64| {
            // Box-Muller from two uniforms.
            let (u1, u2): (f64, f64) = (self.rng.random_range(1e-12..1.0), self.rng.random());
            sd * (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
        };
        Pose2 {
            x: p.x + gauss(re.pose_noise_m),
            y: p.y + gauss(re.pose_noise_m),
            yaw: wrap_angle(p.yaw + gauss(re.yaw_noise_rad)),
        }
    }

    /// `object-kinematics` in the representation asked for (`rpyxyz` by default).
    pub(super) fn kinematics(&mut self, representation: &str) -> Result<Event, Refusal> {
        let representation = Representation::parse(representation)
            .filter(|r| *r != Representation::Qxyz)
            .ok_or_else(|| Refusal::Representation(representation.to_string()))?;
        let (vx, wz) = self.vel;
        Ok(Event::ObjectKinematics {
            transform: self.reported_pose(),
            velocity: Some(Velocity2 { vx, vy: 0.0, wz }),
            representation,
        })
    }

    /// Whether a blockage fault holds the robot now.
    fn blocked(&self) -> bool {
        match (self.cfg.faults.block, self.since_grant()) {
            (Some((start, dur)), Some(t)) => t >= start && t < start + dur,
            _ => false,
        }
    }

    pub(super) fn step(&mut self, dt: f64) {
        self.t += dt;
        let t = self.t;
        // Faults that fire on time.
        if let Some(s) = self.cfg.faults.steal_after_s
            && self.since_grant().is_some_and(|g| g >= s)
        {
            self.holder = None;
            self.cancel("privilege taken by another client");
        }
        if self
            .action
            .as_ref()
            .is_some_and(|a| a.deadline.is_some_and(|d| t >= d))
        {
            // The robot bounds the action itself: it stops, and the action ends.
            self.cancel("timeout");
        }
        let (v_d, w_d, lateral) = self.desired(t);
        match self.cfg.realism.clone() {
            None => self.vel = (v_d, w_d),
            Some(re) => {
                let (v, w) = self.vel;
                let dv = (v_d - v).clamp(-re.max_accel * dt, re.max_accel * dt);
                let dw = (w_d - w).clamp(-re.max_turn_accel * dt, re.max_turn_accel * dt);
                self.vel = (v + dv, w + dw);
            }
        }
        let (v, w) = self.vel;
        let (sn, c) = self.pose.yaw.sin_cos();
        self.pose.x += (c * v - sn * lateral) * dt;
        self.pose.y += (sn * v + c * lateral) * dt;
        self.pose.yaw = wrap_angle(self.pose.yaw + w * dt);
        if let Some(re) = &self.cfg.realism {
            // The pelvis sways sideways at the step frequency while the legs move.
            let walking = v.abs() > 0.02 || w.abs() > 0.05;
            let sway = if walking {
                re.sway_m * (std::f64::consts::TAU * re.step_hz * t).sin()
            } else {
                0.0
            };
            let d = sway - self.sway;
            self.pose.x -= sn * d;
            self.pose.y += c * d;
            self.sway = sway;
        }
        self.history.push_back((t, self.pose));
        while self.history.len() > 2 && self.history[1].0 < t - 1.0 {
            self.history.pop_front();
        }
        let still = v.abs() < 0.01 && w.abs() < 0.02;
        self.still_since = match (still, self.still_since) {
            (true, Some(s)) => Some(s),
            (true, None) => Some(t),
            (false, _) => None,
        };
    }

    /// The speed, turn rate and sideways speed the current action asks for now, and its status.
    fn desired(&mut self, t: f64) -> (f64, f64, f64) {
        let Some(a) = self.action.as_ref() else {
            return (0.0, 0.0, 0.0);
        };
        let (max_v, max_w) = (self.cfg.max_speed_mps, self.cfg.max_turn_rps);
        let started = a.started;
        let motion = a.queue.front().cloned();
        if self.blocked() && !matches!(motion, None | Some(Motion::Stand)) {
            self.status(Status::Failure, "the way is blocked (injected)");
            return (0.0, 0.0, 0.0);
        }
        match motion {
            None | Some(Motion::Stand) => (0.0, 0.0, 0.0),
            Some(Motion::Move { vx, vy, wz }) => {
                self.status(Status::Running, "");
                (
                    vx.clamp(-max_v, max_v),
                    wz.clamp(-max_w, max_w),
                    vy.clamp(-max_v, max_v),
                )
            }
            Some(Motion::Goto {
                target,
                pos_tol,
                ori_tol,
            }) => {
                if self.cfg.faults.fail_goto_s.is_some_and(|f| t - started < f) {
                    self.status(Status::Failure, "cannot reach the target (injected)");
                    return (0.0, 0.0, 0.0);
                }
                let (dx, dy) = (target.x - self.pose.x, target.y - self.pose.y);
                let d = dx.hypot(dy);
                let dyaw = wrap_angle(target.yaw - self.pose.yaw);
                let settled = match &self.cfg.realism {
                    None => true,
                    Some(re) => self.still_since.is_some_and(|s| t - s >= re.settle_s),
                };
                if d <= pos_tol && dyaw.abs() <= ori_tol && settled {
                    let more = self.action.as_mut().map(|a| {
                        a.queue.pop_front();
                        !a.queue.is_empty()
                    });
                    if more != Some(true) {
                        self.status(Status::Success, "");
                    }
                    return (0.0, 0.0, 0.0);
                }
                self.status(Status::Running, "");
                if self.cfg.realism.is_none() {
                    // A perfect robot: straight at the target at full speed, turning meanwhile.
                    let step = self.cfg.time_scale * 0.01;
                    let v = if d > 1e-9 { (max_v).min(d / step) } else { 0.0 };
                    let heading = if d > 1e-9 {
                        dy.atan2(dx)
                    } else {
                        self.pose.yaw
                    };
                    // Walk along the heading to the target, whatever the yaw (the old mock).
                    let (sn, c) = self.pose.yaw.sin_cos();
                    let (fx, fy) = (heading.cos() * v, heading.sin() * v);
                    let (fwd, lat) = (c * fx + sn * fy, -sn * fx + c * fy);
                    let w = (dyaw / step).clamp(-max_w, max_w);
                    return (fwd, w, lat);
                }
                if d > pos_tol {
                    let e = wrap_angle(dy.atan2(dx) - self.pose.yaw);
                    let w = (2.0 * e).clamp(-max_w, max_w);
                    let v = if e.abs() > 0.5 {
                        0.0
                    } else {
                        max_v.min(0.8 * d) * e.cos()
                    };
                    (v, w, 0.0)
                } else {
                    (0.0, (2.0 * dyaw).clamp(-max_w, max_w), 0.0)
                }
            }
        }
    }
}

impl Robot {
    pub(super) fn new(cfg: MockConfig) -> Robot {
        let seed = cfg.realism.as_ref().map_or(0, |r| r.seed);
        Robot {
            pose: cfg.pose,
            vel: (0.0, 0.0),
            history: VecDeque::new(),
            sway: 0.0,
            still_since: None,
            rng: ChaCha8Rng::seed_from_u64(seed),
            cfg,
            t: 0.0,
            action: None,
            holder: None,
            conns: BTreeMap::new(),
            queries: Vec::new(),
            stream_starts: Vec::new(),
            streams: Default::default(),
            cut_streams: Default::default(),
        }
    }
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robot")
            .field("pose", &self.pose)
            .field("t", &self.t)
            .finish_non_exhaustive()
    }
}

/// One 10 ms tick of the simulation clock (scaled): the dynamics, periodic results, and the
/// link faults that fire on time.
pub(super) fn tick(r: &mut Robot) {
    let dt = 0.01 * r.cfg.time_scale;
    r.step(dt);
    let t = r.t;
    // Periodic queries (a stall fault stops them).
    let stalled = r
        .cfg
        .faults
        .stall_after_s
        .is_some_and(|s| r.since_grant().is_some_and(|g| g >= s));
    let mut due = Vec::new();
    for q in r.queries.iter_mut() {
        if t >= q.next {
            q.next = t + q.period;
            due.push((q.conn, q.refnum, q.queries.clone()));
        }
    }
    if !stalled {
        for (conn, refnum, queries) in due {
            let results = queries
                .iter()
                .map(|q| r.kinematics(&q.representation).map_err(|e| e.to_string()))
                .collect();
            // The type the SDK's monitors read for a periodic result.
            r.send(conn, &Event::QueryGroup(results), Some(refnum));
        }
    }
    // An injected drop of the commanding connection.
    if let Some(d) = r.cfg.faults.drop_after_s
        && let Some(h) = r.holder
        && t - h.since >= d
        && let Some(c) = r.conns.remove(&h.conn)
    {
        let _ = c.tx.send(Message::Close(None));
    }
    // An injected half-open link: the commanding connection stops reading and writing.
    if let Some(d) = r.cfg.faults.half_open_after_s
        && let Some(h) = r.holder
        && t - h.since >= d
        && let Some(c) = r.conns.get(&h.conn)
    {
        c.frozen.store(true, std::sync::atomic::Ordering::SeqCst);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tokio::sync::mpsc::unbounded_channel;

    fn moving(cfg: MockConfig, motion: Motion) -> Robot {
        let mut r = Robot::new(cfg);
        r.action = Some(Current {
            conn: 1,
            refnum: None,
            queue: vec![motion].into(),
            started: 0.0,
            deadline: None,
            status: Status::Running,
        });
        r
    }

    fn run_for(r: &mut Robot, s: f64) {
        for _ in 0..(s / 0.01).round() as usize {
            tick(r);
        }
    }

    #[test]
    fn a_perfect_robot_integrates_the_commanded_velocity_within_its_limits() {
        let mut r = moving(
            MockConfig::default(),
            Motion::Move {
                vx: 2.0,
                vy: 0.0,
                wz: 0.0,
            },
        );
        run_for(&mut r, 1.0);
        // Clamped to max_speed_mps (0.5).
        assert!(
            (r.pose.x - 0.5).abs() < 1e-9 && r.pose.y.abs() < 1e-12,
            "{:?}",
            r.pose
        );
        assert!((r.t - 1.0).abs() < 1e-9);
    }

    #[test]
    fn realism_limits_acceleration_and_reports_old_noisy_poses() {
        let re = Realism {
            pose_noise_m: 0.0,
            yaw_noise_rad: 0.0,
            sway_m: 0.0,
            ..Default::default()
        };
        let cfg = MockConfig {
            realism: Some(re.clone()),
            ..Default::default()
        };
        let mut r = moving(
            cfg,
            Motion::Move {
                vx: 0.5,
                vy: 0.0,
                wz: 0.0,
            },
        );
        run_for(&mut r, 0.2);
        assert!(r.vel.0 <= re.max_accel * 0.2 + 1e-9, "{:?}", r.vel);
        run_for(&mut r, 1.0);
        // The reported pose is the true one `latency_s` ago: behind by about speed x latency.
        let lag = r.pose.x - r.reported_pose().x;
        assert!((lag - 0.5 * re.latency_s).abs() < 0.01, "{lag}");
    }

    #[test]
    fn a_goto_succeeds_within_its_tolerance_and_a_blockage_fails_it() {
        let target = Pose2 {
            x: 1.0,
            y: 0.0,
            yaw: 0.0,
        };
        let goto = Motion::Goto {
            target,
            pos_tol: 0.05,
            ori_tol: 0.1,
        };
        let mut r = moving(MockConfig::default(), goto.clone());
        run_for(&mut r, 5.0);
        assert_eq!(r.action.as_ref().map(|a| a.status), Some(Status::Success));
        assert!((r.pose.x - 1.0).abs() <= 0.05);
        let mut cfg = MockConfig::default();
        cfg.faults.block = Some((0.0, 10.0));
        let mut r = moving(cfg, goto);
        r.holder = Some(Holder {
            conn: 1,
            priority: 0,
            since: 0.0,
        });
        run_for(&mut r, 1.0);
        assert_eq!(r.action.as_ref().map(|a| a.status), Some(Status::Failure));
        assert_eq!(r.pose.x, 0.0, "a blocked robot stands");
    }

    #[test]
    fn periodic_results_come_on_time_and_stop_with_a_stall() {
        let mut cfg = MockConfig::default();
        cfg.faults.stall_after_s = Some(0.5);
        let mut r = Robot::new(cfg);
        let (tx, mut rx) = unbounded_channel();
        r.conns.insert(
            1,
            Conn {
                tx,
                frozen: Default::default(),
            },
        );
        r.holder = Some(Holder {
            conn: 1,
            priority: 0,
            since: 0.0,
        });
        r.queries.push(Query {
            conn: 1,
            refnum: 4,
            queries: vec![KinematicsQuery::base()],
            period: 0.1,
            next: 0.0,
        });
        run_for(&mut r, 1.0);
        let mut n = 0;
        while let Ok(Message::Text(t)) = rx.try_recv() {
            let f = crate::protocol::Frame::parse(&t).unwrap();
            assert_eq!((f.kind.as_str(), f.refnum), ("query-group", Some(4)));
            assert!(Event::read(&f).base_pose().is_some());
            n += 1;
        }
        // At 0.01 .. 0.49 s: five results, none after the stall.
        assert!((4..=6).contains(&n), "{n}");
    }

    #[test]
    fn the_action_bound_ends_the_action() {
        let mut r = moving(
            MockConfig::default(),
            Motion::Move {
                vx: 0.3,
                vy: 0.0,
                wz: 0.0,
            },
        );
        if let Some(a) = r.action.as_mut() {
            a.deadline = Some(0.3);
        }
        run_for(&mut r, 1.0);
        assert!(r.action.is_none());
        assert!((r.pose.x - 0.09).abs() < 0.011, "{:?}", r.pose);
    }
}
