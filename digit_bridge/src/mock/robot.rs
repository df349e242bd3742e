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
use super::actions::{Motion, Node};
use super::refusal::Refusal;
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

/// The current action command on the robot (none: `action-idle`, as at start-up).
#[derive(Debug, Clone)]
pub(super) struct Current {
    pub(super) conn: u64,
    pub(super) refnum: Option<u64>,
    pub(super) node: Node,
    /// The top-level status last sent.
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
    /// The last action commands received: when (the mock's clock) and their kind.
    pub(super) commanded: VecDeque<(f64, &'static str)>,
}

/// How many action commands the mock remembers.
pub(super) const COMMANDED_KEPT: usize = 10_000;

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
            // Losing the privilege resets the action command to idle.
            self.holder = None;
            self.cancel("privilege taken by another client");
        }
        let (v_d, w_d, lateral) = self.execute(t);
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

    /// One tick of the action command: the executing leaf's velocity and status, the
    /// top-level status (sent when it changes). Returns the speed, turn rate and sideways
    /// speed asked for.
    pub(super) fn execute(&mut self, t: f64) -> (f64, f64, f64) {
        let Some(leaf) = self.action.as_mut().and_then(|a| a.node.executing(t)) else {
            // No action command, or a sequence that has finished: idle.
            if let Some(a) = self.action.as_mut() {
                let s = a.node.evaluate(t);
                self.status(s, "");
            }
            return (0.0, 0.0, 0.0);
        };
        let (motion, started) = (leaf.motion.clone(), leaf.started.unwrap_or(t));
        let (vel, status, info) = self.perform(&motion, started, t);
        if let Some(leaf) = self.action.as_mut().and_then(|a| a.node.executing(t)) {
            leaf.status = status;
        }
        if let Some(a) = self.action.as_mut() {
            let s = a.node.evaluate(t);
            self.status(s, &info);
        }
        vel
    }

    /// What `motion` (executing since `started`) asks of the legs now, its status and why.
    fn perform(
        &mut self,
        motion: &Motion,
        started: f64,
        t: f64,
    ) -> ((f64, f64, f64), Status, String) {
        const STAND: (f64, f64, f64) = (0.0, 0.0, 0.0);
        let (max_v, max_w) = (self.cfg.max_speed_mps, self.cfg.max_turn_rps);
        let moving = matches!(motion, Motion::Move { .. } | Motion::Goto { .. });
        if moving && self.blocked() {
            return (
                STAND,
                Status::Failure,
                "the way is blocked (injected)".into(),
            );
        }
        match *motion {
            Motion::Idle => (STAND, Status::Success, String::new()),
            Motion::Stand => {
                // The manual's stand adjusts its pose over its duration (1 s), then succeeds.
                let s = if t - started >= 1.0 {
                    Status::Success
                } else {
                    Status::Running
                };
                (STAND, s, String::new())
            }
            Motion::Move { vx, vy, wz, avoid } => {
                let want = (
                    vx.clamp(-max_v, max_v),
                    wz.clamp(-max_w, max_w),
                    vy.clamp(-max_v, max_v),
                );
                if let Some(why) = avoid.and_then(|th| self.imminent(want, th)) {
                    return (STAND, Status::Failure, why);
                }
                // Running while accelerating, success once tracking the velocity.
                let tracking =
                    (self.vel.0 - want.0).abs() < 0.02 && (self.vel.1 - want.1).abs() < 0.05;
                let s = if tracking || self.cfg.realism.is_none() {
                    Status::Success
                } else {
                    Status::Running
                };
                (want, s, String::new())
            }
            Motion::Goto {
                target,
                pos_tol,
                ori_tol,
                avoid,
            } => {
                if self.cfg.faults.fail_goto_s.is_some_and(|f| t - started < f) {
                    return (
                        STAND,
                        Status::Failure,
                        "cannot reach the target (injected)".into(),
                    );
                }
                if self.cfg.faults.hunt_goto_s.is_some_and(|f| t - started < f) {
                    return (STAND, Status::Running, String::new());
                }
                let (dx, dy) = (target.x - self.pose.x, target.y - self.pose.y);
                let d = dx.hypot(dy);
                let dyaw = wrap_angle(target.yaw - self.pose.yaw);
                let settled = match &self.cfg.realism {
                    None => true,
                    Some(re) => self.still_since.is_some_and(|s| t - s >= re.settle_s),
                };
                if d <= pos_tol && dyaw.abs() <= ori_tol && settled {
                    return (STAND, Status::Success, String::new());
                }
                if let Some(why) = avoid.and_then(|th| self.blocked_way(target, th)) {
                    return (
                        STAND,
                        Status::Failure,
                        format!("no clear way to the target: {why}"),
                    );
                }
                let want = self.goto_velocity(dx, dy, d, dyaw, pos_tol);
                (want, Status::Running, String::new())
            }
        }
    }

    /// A goto's speed, turn rate and sideways speed towards a target `d` away (`dx`, `dy`),
    /// `dyaw` off in heading.
    fn goto_velocity(&self, dx: f64, dy: f64, d: f64, dyaw: f64, pos_tol: f64) -> (f64, f64, f64) {
        let (max_v, max_w) = (self.cfg.max_speed_mps, self.cfg.max_turn_rps);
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

    /// Digit's own avoidance of a goto, as the mock models it (the manual: it stands and
    /// fails when it finds no path that keeps the threshold): the straight way from the true
    /// pose to `target`, looked at every 2 cm, comes within `threshold` of an obstacle where
    /// the body is not already that close. Then why.
    fn blocked_way(&self, target: Pose2, threshold: f64) -> Option<String> {
        let sensors = self.cfg.sensors.as_ref()?;
        let radius = self.cfg.body_radius_m;
        let gap = |x: f64, y: f64| sensors.clearance_m(self.t, [x, y]) - radius;
        let (x0, y0) = (self.pose.x, self.pose.y);
        let now = gap(x0, y0);
        let d = (target.x - x0).hypot(target.y - y0);
        let steps = (d / 0.02).ceil().max(1.0) as usize;
        (1..=steps).find_map(|k| {
            let s = k as f64 / steps as f64;
            let g = gap(x0 + s * (target.x - x0), y0 + s * (target.y - y0));
            (g < threshold && g < now - 1e-3).then(|| {
                format!(
                    "an obstacle {g:.2} m from the body {:.2} m along the way (obstacle-threshold {threshold} m)",
                    s * d
                )
            })
        })
    }

    /// Digit's own avoidance of a streamed velocity, as the mock models it: moving at `want`
    /// (speed, turn rate, sideways) from the true pose for the look-ahead (`AVOID_LOOK_S` plus
    /// the time to brake from the present speed), would the body come within `threshold` of
    /// an obstacle of the scene while closing on it? Then why (the obstacle's distance). A
    /// motion that keeps or opens the distance is never stopped, so a robot already inside
    /// the threshold may leave.
    fn imminent(&self, want: (f64, f64, f64), threshold: f64) -> Option<String> {
        let sensors = self.cfg.sensors.as_ref()?;
        let radius = self.cfg.body_radius_m;
        let gap = |p: Pose2| sensors.clearance_m(self.t, [p.x, p.y]) - radius;
        let now = gap(self.pose);
        let a_max = self.cfg.realism.as_ref().map_or(1.0, |r| r.max_accel);
        let horizon = AVOID_LOOK_S + self.vel.0.abs() / a_max;
        let (v, w, lat) = want;
        let steps = 10;
        (1..=steps).find_map(|k| {
            let tau = horizon * k as f64 / steps as f64;
            let p = arc(self.pose, v, w, lat, tau);
            let g = gap(p);
            (g < threshold && g < now - 1e-3).then(|| {
                format!(
                    "imminent collision: an obstacle {g:.2} m from the body {tau:.1} s ahead (obstacle-threshold {threshold} m)"
                )
            })
        })
    }
}

/// How far ahead the mock's avoidance of a streamed velocity looks beyond the braking time
/// (s).
const AVOID_LOOK_S: f64 = 0.2;

/// Where a body at `p` is after `tau` s at forward speed `v`, turn rate `w` and sideways
/// speed `lat` (the exact arc for `lat` = 0).
fn arc(p: Pose2, v: f64, w: f64, lat: f64, tau: f64) -> Pose2 {
    let yaw = p.yaw + w * tau;
    let (dx, dy) = if w.abs() < 1e-9 {
        let (s, c) = p.yaw.sin_cos();
        ((c * v - s * lat) * tau, (s * v + c * lat) * tau)
    } else {
        let (s0, c0) = p.yaw.sin_cos();
        let (s1, c1) = yaw.sin_cos();
        // Forward along the arc, sideways rotated with it.
        (
            v / w * (s1 - s0) + lat / w * (c1 - c0),
            v / w * (c0 - c1) + lat / w * (s1 - s0),
        )
    };
    Pose2 {
        x: p.x + dx,
        y: p.y + dy,
        yaw: wrap_angle(yaw),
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
            commanded: VecDeque::new(),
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
            node: Node::leaf(motion),
            status: Status::Running,
        });
        r
    }

    /// A wall across the world at x = `x`: what Digit's obstacle map would hold.
    #[derive(Debug)]
    struct Wall {
        x: f64,
    }

    impl super::super::Sensors for Wall {
        fn streams(&self) -> Vec<super::super::StreamSpec> {
            vec![]
        }
        fn render(
            &self,
            _: &super::super::StreamSpec,
            _: f64,
            _: &dyn Fn(f64) -> nalgebra::Isometry3<f64>,
        ) -> Vec<f32> {
            vec![]
        }
        fn clearance_m(&self, _t_s: f64, xy: [f64; 2]) -> f64 {
            (self.x - xy[0]).max(0.0)
        }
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
                avoid: None,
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
                avoid: None,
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
            avoid: None,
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
    fn a_bounded_move_stands_the_robot_once_its_duration_has_passed() {
        let cfg = MockConfig {
            realism: Some(Realism::default()),
            ..Default::default()
        };
        let mut r = Robot::new(cfg);
        let mv = |vx| Node::Duration {
            child: Box::new(Node::leaf(Motion::Move {
                vx,
                vy: 0.0,
                wz: 0.0,
                avoid: None,
            })),
            seconds: 0.3,
            after_success: false,
            started: None,
            child_success: None,
        };
        // A status wrapper alone: the move goes on after its duration.
        r.action = Some(Current {
            conn: 1,
            refnum: None,
            node: mv(0.3),
            status: Status::Inactive,
        });
        run_for(&mut r, 1.5);
        assert!((r.vel.0 - 0.3).abs() < 1e-9, "{:?}", r.vel);
        // Sequenced with an idle: the robot stands from the duration on, braking at its limit.
        let mut r = Robot::new(r.cfg.clone());
        r.vel = (0.3, 0.0);
        r.action = Some(Current {
            conn: 1,
            refnum: None,
            node: Node::Sequential {
                children: vec![mv(0.3), Node::leaf(Motion::Idle)],
                index: 0,
            },
            status: Status::Inactive,
        });
        run_for(&mut r, 0.3 + 0.3 / Realism::default().max_accel + 0.02);
        assert!(r.vel.0.abs() < 1e-9, "{:?}", r.vel);
        assert_eq!(r.action.as_ref().map(|a| a.status), Some(Status::Success));
    }

    #[test]
    fn its_own_avoidance_stands_the_robot_short_of_an_obstacle_and_lets_it_leave() {
        let cfg = MockConfig {
            realism: Some(Realism {
                pose_noise_m: 0.0,
                yaw_noise_rad: 0.0,
                sway_m: 0.0,
                ..Default::default()
            }),
            sensors: Some(std::sync::Arc::new(Wall { x: 2.0 })),
            ..Default::default()
        };
        let forward = |vx: f64, avoid| Motion::Move {
            vx,
            vy: 0.0,
            wz: 0.0,
            avoid,
        };
        let mut r = moving(cfg.clone(), forward(0.4, Some(0.1)));
        run_for(&mut r, 10.0);
        let gap = 2.0 - r.pose.x - cfg.body_radius_m;
        assert_eq!(r.action.as_ref().map(|a| a.status), Some(Status::Failure));
        assert!(r.vel.0.abs() < 1e-9, "stands: {:?}", r.vel);
        assert!(
            gap > 0.0 && gap < 0.1 + 0.4 * AVOID_LOOK_S + 0.1,
            "stopped {gap:.3} m short"
        );
        // Backing away is not stopped; with avoidance off it walks into the wall.
        let x = r.pose.x;
        if let Some(a) = r.action.as_mut() {
            a.node = Node::leaf(forward(-0.2, Some(0.1)));
        }
        run_for(&mut r, 1.0);
        assert!(r.pose.x < x - 0.05, "{x} -> {}", r.pose.x);
        let mut r = moving(cfg.clone(), forward(0.4, None));
        run_for(&mut r, 10.0);
        assert!(r.pose.x > 2.0, "avoidance off: {:?}", r.pose);
    }
}
