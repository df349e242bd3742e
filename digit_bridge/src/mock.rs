//! A mock Digit speaking the JSON API over websockets, for tests and demos.
//!
//! What it does (DIGIT_API.md's "faithful mock" list): refuses clients without the
//! `json-v1-agility` subprotocol; parses every message as a [`Request`] and answers malformed
//! frames, unknown types, bad fields and a missing privilege with `error`; one privilege holder
//! with priorities and stealing (the victim's action turns `inactive`), released on
//! disconnect; one current action: `action-goto` walks the base and reports `running` then
//! `success` within tolerance, `action-move` integrates a body-frame velocity, `action-stand`,
//! `remove-action` (with its refnum only), `action-timeout` / `action-duration` (the robot
//! bounds the action itself), `action-sequential`; `get-object-kinematics` in the
//! representation asked for, `get-robot-status`, periodic `query-group` (its results typed
//! `query-group`, as the SDK reads them) and `cancel-query`. `reference-frame` and
//! `mobility-parameters` are honoured or refused, never ignored.
//!
//! [`Realism`] makes it as hard as a robot: pose noise and latency, gait sway, speed and
//! acceleration limits, goto success only after standing still. Faults on demand
//! ([`Faults`]): refusals, drops, half-open links, pose stalls, blockages that clear by
//! themselves, failing gotos, stolen privileges, warnings, delays, another operation mode.
//! `time_scale` runs simulated time faster than real time.

use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{
    ErrorResponse, Request as HttpRequest, Response,
};
use tokio_tungstenite::tungstenite::http;

use rand::rngs::ChaCha8Rng;
use rand::{RngExt, SeedableRng};

pub use crate::protocol::SUBPROTOCOL;
use crate::protocol::{Action, CHANGE_ACTION, Frame, KinematicsQuery, Pose2, Request, Status};

/// Faults to inject. Parsed from `--faults` as comma-separated items: `refuse`, `drop=S`
/// (close the commanding connection S seconds of simulated time after it was granted the
/// privilege; observers stay connected), `fail-goto=S` (every
/// goto reports `failure` for its first S seconds, then runs), `steal=S` (another client takes
/// the privilege S seconds after it was granted), `warn` (a warning beside every reply),
/// `delay=MS` (replies wait MS real milliseconds), `disconnect=keep|stand` (what the robot does
/// when the commanding client goes away; default stand), `half-open=S` (S seconds after the
/// grant, the commanding connection stops reading and writing but stays open), `stall=S` (the
/// periodic pose results stop S seconds after the grant), `block=S:D` (from S seconds after the
/// grant, for D seconds, the way is blocked: motions report `failure` and the robot stands,
/// then they resume by themselves), `mode=NAME` (an operation mode other than `locomotion`, in
/// which motions are refused).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    pub refuse: bool,
    pub drop_after_s: Option<f64>,
    pub fail_goto_s: Option<f64>,
    pub steal_after_s: Option<f64>,
    pub warn: bool,
    pub delay_ms: u64,
    pub keep_walking_on_disconnect: bool,
    pub half_open_after_s: Option<f64>,
    pub stall_after_s: Option<f64>,
    pub block: Option<(f64, f64)>,
    pub mode: Option<String>,
}

impl Faults {
    pub fn parse(spec: &str) -> Result<Faults, String> {
        let mut f = Faults::default();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let (k, v) = item.split_once('=').unwrap_or((item, ""));
            let num = || {
                v.parse::<f64>()
                    .map_err(|_| format!("fault `{item}`: `{v}` is not a number"))
            };
            match k {
                "refuse" => f.refuse = true,
                "drop" => f.drop_after_s = Some(num()?),
                "fail-goto" => f.fail_goto_s = Some(num()?),
                "steal" => f.steal_after_s = Some(num()?),
                "warn" => f.warn = true,
                "delay" => f.delay_ms = num()? as u64,
                "half-open" => f.half_open_after_s = Some(num()?),
                "stall" => f.stall_after_s = Some(num()?),
                "block" => {
                    let (a, b) = v
                        .split_once(':')
                        .ok_or_else(|| format!("fault `{item}`: block=START:DURATION"))?;
                    let n = |x: &str| {
                        x.parse::<f64>()
                            .map_err(|_| format!("fault `{item}`: `{x}` is not a number"))
                    };
                    f.block = Some((n(a)?, n(b)?));
                }
                "mode" if !v.is_empty() => f.mode = Some(v.to_string()),
                "disconnect" => match v {
                    "keep" => f.keep_walking_on_disconnect = true,
                    "stand" => f.keep_walking_on_disconnect = false,
                    _ => {
                        return Err(format!(
                            "fault `{item}`: disconnect=keep or disconnect=stand"
                        ));
                    }
                },
                _ => {
                    return Err(format!(
                        "unknown fault `{k}` (refuse, drop=S, fail-goto=S, steal=S, warn, delay=MS, disconnect=keep|stand, half-open=S, stall=S, block=S:D, mode=NAME)"
                    ));
                }
            }
        }
        Ok(f)
    }
}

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

/// The mock's settings.
#[derive(Debug, Clone)]
pub struct MockConfig {
    pub pose: Pose2,
    pub faults: Faults,
    /// Simulated seconds per real second.
    pub time_scale: f64,
    pub max_speed_mps: f64,
    pub max_turn_rps: f64,
    /// `None`: a perfect robot (exact poses, instant speed changes).
    pub realism: Option<Realism>,
}

impl Default for MockConfig {
    fn default() -> Self {
        MockConfig {
            pose: Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            faults: Faults::default(),
            time_scale: 1.0,
            max_speed_mps: 0.5,
            max_turn_rps: 0.8,
            realism: None,
        }
    }
}

#[derive(Debug, Clone)]
enum Motion {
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
struct Current {
    conn: u64,
    refnum: Option<u64>,
    queue: VecDeque<Motion>,
    started: f64,
    deadline: Option<f64>,
    status: Status,
}

/// The privilege holder.
#[derive(Debug, Clone, Copy)]
struct Holder {
    conn: u64,
    priority: i64,
    since: f64,
}

/// A client connection: where its frames go, whether a fault froze it.
#[derive(Debug)]
struct Conn {
    tx: mpsc::UnboundedSender<Message>,
    frozen: Arc<std::sync::atomic::AtomicBool>,
}

/// A periodic `query-group`.
#[derive(Debug, Clone)]
struct Query {
    conn: u64,
    refnum: u64,
    queries: Vec<KinematicsQuery>,
    period: f64,
    next: f64,
}

struct Robot {
    cfg: MockConfig,
    /// The base's true pose (the pelvis: with the gait's sway).
    pose: Pose2,
    /// Forward speed and turn rate (realism: limited in acceleration).
    vel: (f64, f64),
    /// Recent true poses, for reported poses with latency.
    history: VecDeque<(f64, Pose2)>,
    /// The sway offset now part of `pose`.
    sway: f64,
    still_since: Option<f64>,
    rng: ChaCha8Rng,
    t: f64,
    action: Option<Current>,
    holder: Option<Holder>,
    conns: BTreeMap<u64, Conn>,
    queries: Vec<Query>,
}

impl Robot {
    fn send(&self, conn: u64, f: &Frame) {
        if let Some(c) = self.conns.get(&conn) {
            let _ = c.tx.send(Message::text(f.to_text()));
        }
    }

    fn status(&mut self, s: Status, info: &str) {
        if let Some(a) = self.action.as_mut() {
            if a.status == s {
                return;
            }
            a.status = s;
            let f = Frame::new(
                "action-status-changed",
                json!({"status": s.as_str(), "info": info}),
                a.refnum,
            );
            let conn = a.conn;
            self.send(conn, &f);
        }
    }

    /// Ends the current action with `inactive` (replaced, removed, stolen).
    fn cancel(&mut self, info: &str) {
        self.status(Status::Inactive, info);
        self.action = None;
    }

    /// Seconds since the privilege was granted (faults count from there).
    fn since_grant(&self) -> Option<f64> {
        self.holder.map(|h| self.t - h.since)
    }

    fn operation_mode(&self) -> &str {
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
            yaw: wrap(p.yaw + gauss(re.yaw_noise_rad)),
        }
    }

    /// `object-kinematics` in the representation asked for (rpyxyz by default).
    fn kinematics(&mut self, representation: &str) -> Result<Value, String> {
        let p = self.reported_pose();
        let (v, w) = self.vel;
        let (t, vel) = match representation {
            "rpyxyz" => (
                json!({"rpyxyz": [0.0, 0.0, p.yaw, p.x, p.y, 0.95]}),
                json!({"rpyxyz": [0.0, 0.0, w, v, 0.0, 0.0]}),
            ),
            "rpyxy" => (
                json!({"rpyxy": [0.0, 0.0, p.yaw, p.x, p.y]}),
                json!({"rpyxy": [0.0, 0.0, w, v, 0.0]}),
            ),
            "axy" => (
                json!({"axy": [p.yaw, p.x, p.y]}),
                json!({"axy": [w, v, 0.0]}),
            ),
            "xy" => (json!({"xy": [p.x, p.y]}), json!({"xy": [v, 0.0]})),
            other => {
                return Err(format!(
                    "representation `{other}` is not supported by the mock (rpyxyz, rpyxy, axy, xy)"
                ));
            }
        };
        Ok(json!({"transform": t, "velocity": vel}))
    }

    /// Whether a blockage fault holds the robot now.
    fn blocked(&self) -> bool {
        match (self.cfg.faults.block, self.since_grant()) {
            (Some((start, dur)), Some(t)) => t >= start && t < start + dur,
            _ => false,
        }
    }

    fn step(&mut self, dt: f64) {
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
        self.pose.yaw = wrap(self.pose.yaw + w * dt);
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
            self.history.push_back((t, self.pose));
            while self.history.len() > 2 && self.history[1].0 < t - 1.0 {
                self.history.pop_front();
            }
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
                let dyaw = wrap(target.yaw - self.pose.yaw);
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
                    let e = wrap(dy.atan2(dx) - self.pose.yaw);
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

fn wrap(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The motions an action queues, and the bound a wrapper puts on them; refused fields are
/// errors (the mock honours or refuses, never ignores).
fn motion_of(a: &Action) -> Result<(Vec<Motion>, Option<f64>), String> {
    match a {
        Action::Goto {
            target,
            reference_frame,
            position_tolerance,
            orientation_tolerance,
            mobility,
        } => {
            if let Some(fr) = reference_frame
                && *fr != json!({"special-frame": "world"})
            {
                return Err(format!(
                    "reference-frame {fr} is not supported by the mock (only {{\"special-frame\": \"world\"}})"
                ));
            }
            check_mobility(mobility.as_ref())?;
            Ok((
                vec![Motion::Goto {
                    target: *target,
                    pos_tol: position_tolerance.unwrap_or(0.1),
                    ori_tol: orientation_tolerance.unwrap_or(0.2),
                }],
                None,
            ))
        }
        Action::Move { axy, mobility } => {
            check_mobility(mobility.as_ref())?;
            Ok((
                vec![Motion::Move {
                    wz: axy[0],
                    vx: axy[1],
                    vy: axy[2],
                }],
                None,
            ))
        }
        Action::Stand => Ok((vec![Motion::Stand], None)),
        Action::Sequential(list) => {
            let mut out = Vec::new();
            for a in list {
                out.extend(motion_of(a)?.0);
            }
            Ok((out, None))
        }
        Action::Timeout { action, seconds } | Action::Duration { action, seconds } => {
            Ok((motion_of(action)?.0, Some(*seconds)))
        }
    }
}

/// `mobility-parameters`: honoured or refused, never ignored. The mock walks without obstacle
/// avoidance, so `avoid-obstacles` may only be false; other keys are refused.
fn check_mobility(m: Option<&Value>) -> Result<(), String> {
    match m {
        None | Some(Value::Null) => Ok(()),
        Some(Value::Object(m)) => {
            for (k, v) in m {
                match (k.as_str(), v) {
                    ("avoid-obstacles", Value::Bool(false)) => {}
                    ("avoid-obstacles", _) => {
                        return Err("mobility-parameters avoid-obstacles: the mock does not avoid obstacles (false only)".into());
                    }
                    (other, _) => {
                        return Err(format!(
                            "mobility-parameters `{other}` is not supported by the mock"
                        ));
                    }
                }
            }
            Ok(())
        }
        Some(other) => Err(format!(
            "mobility-parameters must be an object, got {other}"
        )),
    }
}

/// A kinematics request the mock can answer: the base, relative to the world.
fn check_kinematics_request(q: &KinematicsQuery) -> Result<(), String> {
    if q.object != json!({"robot-frame": "base"}) {
        return Err(format!(
            "object {} is not supported by the mock (only {{\"robot-frame\": \"base\"}})",
            q.object
        ));
    }
    if q.relative_to != json!({"special-frame": "world"}) {
        return Err(format!(
            "relative-to {} is not supported by the mock (only the world frame)",
            q.relative_to
        ));
    }
    Ok(())
}

/// A running mock robot: its state and its simulation clock; connections are served with
/// [`Mock::serve`] over any byte stream (a TCP socket, or `tokio::io::duplex` in tests).
#[derive(Debug)]
pub struct Mock {
    robot: Arc<Mutex<Robot>>,
    next_conn: std::sync::atomic::AtomicU64,
    tick: tokio::task::JoinHandle<()>,
}

impl std::fmt::Debug for Robot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Robot")
            .field("pose", &self.pose)
            .field("t", &self.t)
            .finish_non_exhaustive()
    }
}

impl Drop for Mock {
    fn drop(&mut self) {
        self.tick.abort();
    }
}

impl Robot {
    fn new(cfg: MockConfig) -> Robot {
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
        }
    }
}

/// The mock's handling of one client's messages with no socket and no clock task: each text is
/// handled as a frame from the client, then `dt_s` simulated seconds pass in 10 ms ticks.
/// Returns the texts sent back and the robot's final true pose (the fuzz target's view).
pub fn handle_offline(cfg: MockConfig, texts: &[&str], dt_s: f64) -> (Vec<String>, Pose2) {
    let mut r = Robot::new(cfg);
    let (tx, mut rx) = mpsc::unbounded_channel();
    r.conns.insert(
        1,
        Conn {
            tx,
            frozen: Arc::new(std::sync::atomic::AtomicBool::new(false)),
        },
    );
    let ticks = (dt_s / (0.01 * r.cfg.time_scale)).clamp(0.0, 1e4) as usize;
    for text in texts {
        handle(&mut r, 1, text);
        for _ in 0..ticks {
            tick(&mut r);
        }
    }
    let mut out = Vec::new();
    while let Ok(m) = rx.try_recv() {
        if let Message::Text(t) = m {
            out.push(t.to_string());
        }
    }
    (out, r.pose)
}

impl Mock {
    /// Starts the simulation clock (10 ms ticks of tokio time, scaled by `time_scale`).
    pub fn start(cfg: MockConfig) -> Mock {
        let robot = Arc::new(Mutex::new(Robot::new(cfg)));
        let r = robot.clone();
        let tick = tokio::spawn(async move {
            let mut iv = tokio::time::interval(Duration::from_millis(10));
            loop {
                iv.tick().await;
                let Ok(mut r) = r.lock() else { return };
                tick(&mut r);
            }
        });
        Mock {
            robot,
            next_conn: std::sync::atomic::AtomicU64::new(1),
            tick,
        }
    }

    /// Serves one connection (the websocket handshake included).
    pub fn serve<S>(&self, stream: S) -> tokio::task::JoinHandle<()>
    where
        S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
    {
        let id = self
            .next_conn
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        tokio::spawn(serve(stream, id, self.robot.clone()))
    }

    /// The robot's true pose in its world frame.
    pub fn pose(&self) -> Option<Pose2> {
        self.robot.lock().ok().map(|r| r.pose)
    }

    /// The robot's true forward speed and turn rate.
    pub fn velocity(&self) -> Option<(f64, f64)> {
        self.robot.lock().ok().map(|r| r.vel)
    }

    /// Simulated seconds since the start.
    pub fn time(&self) -> Option<f64> {
        self.robot.lock().ok().map(|r| r.t)
    }

    /// The current action's kind (`stand`, `move`, `goto`) or `None`.
    pub fn action(&self) -> Option<&'static str> {
        let r = self.robot.lock().ok()?;
        let a = r.action.as_ref()?;
        Some(match a.queue.front() {
            Some(Motion::Goto { .. }) => "goto",
            Some(Motion::Move { .. }) => "move",
            Some(Motion::Stand) | None => "stand",
        })
    }
}

fn tick(r: &mut Robot) {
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
            let results: Vec<Value> = queries
                .iter()
                .map(|q| match r.kinematics(&q.representation) {
                    Ok(k) => json!(["object-kinematics", k]),
                    Err(e) => json!(["error", {"info": e}]),
                })
                .collect();
            // The type the SDK's monitors read for a periodic result.
            r.send(
                conn,
                &Frame::new("query-group", json!({"queries": results}), Some(refnum)),
            );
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

/// Runs the server on a bound listener until `shutdown` completes (the mini-redis way: tests
/// bind `127.0.0.1:0` and run it in-process).
pub async fn run(listener: TcpListener, cfg: MockConfig, shutdown: impl Future<Output = ()>) {
    let mock = Mock::start(cfg);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            acc = listener.accept() => {
                if let Ok((stream, _)) = acc {
                    mock.serve(stream);
                }
            }
        }
    }
}

fn check_subprotocol(
    refuse: bool,
) -> impl FnOnce(&HttpRequest, Response) -> Result<Response, ErrorResponse> {
    move |req: &HttpRequest, mut resp: Response| {
        let reject = |code: u16, msg: &str| {
            let mut e = ErrorResponse::new(Some(msg.to_string()));
            *e.status_mut() =
                http::StatusCode::from_u16(code).unwrap_or(http::StatusCode::BAD_REQUEST);
            e
        };
        if refuse {
            return Err(reject(503, "refusing connections (injected fault)"));
        }
        let offered = req
            .headers()
            .get("Sec-WebSocket-Protocol")
            .and_then(|v| v.to_str().ok())
            .unwrap_or("");
        if !offered.split(',').any(|p| p.trim() == SUBPROTOCOL) {
            return Err(reject(400, "subprotocol json-v1-agility required"));
        }
        resp.headers_mut().insert(
            "Sec-WebSocket-Protocol",
            http::HeaderValue::from_static(SUBPROTOCOL),
        );
        Ok(resp)
    }
}

async fn serve<S>(stream: S, id: u64, robot: Arc<Mutex<Robot>>)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let refuse = robot.lock().map(|r| r.cfg.faults.refuse).unwrap_or(true);
    let Ok(ws) = tokio_tungstenite::accept_hdr_async(stream, check_subprotocol(refuse)).await
    else {
        return;
    };
    let (mut sink, mut source) = ws.split();
    let (tx, mut rx) = mpsc::unbounded_channel::<Message>();
    let frozen = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let delay = match robot.lock() {
        Ok(mut r) => {
            r.conns.insert(
                id,
                Conn {
                    tx: tx.clone(),
                    frozen: frozen.clone(),
                },
            );
            r.cfg.faults.delay_ms
        }
        Err(_) => return,
    };
    let is_frozen = {
        let f = frozen.clone();
        move || f.load(std::sync::atomic::Ordering::SeqCst)
    };
    let wfrozen = is_frozen.clone();
    let writer = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            if wfrozen() {
                // Half-open: nothing more goes out, and the socket stays open.
                std::future::pending::<()>().await;
            }
            let close = matches!(m, Message::Close(_));
            if sink.send(m).await.is_err() || close {
                break;
            }
        }
        let _ = sink.close().await;
    });
    loop {
        // Half-open: stop reading (so not even pings are answered), keep the socket open
        // until the server shuts down.
        let next = tokio::select! {
            m = source.next() => m,
            _ = async {
                while !is_frozen() {
                    tokio::time::sleep(Duration::from_millis(10)).await;
                }
            } => {
                std::future::pending::<()>().await;
                None
            }
        };
        let Some(Ok(msg)) = next else { break };
        let text = match msg {
            Message::Text(t) => t.to_string(),
            Message::Close(_) => break,
            _ => continue,
        };
        if delay > 0 {
            tokio::time::sleep(Duration::from_millis(delay)).await;
        }
        let Ok(mut r) = robot.lock() else { break };
        if !r.conns.contains_key(&id) {
            break; // dropped by a fault
        }
        handle(&mut r, id, &text);
    }
    if let Ok(mut r) = robot.lock() {
        r.conns.remove(&id);
        r.queries.retain(|q| q.conn != id);
        if r.holder.is_some_and(|h| h.conn == id) {
            r.holder = None;
            if !r.cfg.faults.keep_walking_on_disconnect
                && r.action.as_ref().is_some_and(|a| a.conn == id)
            {
                // The commanding client is gone: stand.
                r.action = None;
            }
        }
    }
    drop(tx);
    writer.abort();
}

fn handle(r: &mut Robot, conn: u64, text: &str) {
    let f = match Frame::parse(text) {
        Ok(f) => f,
        Err(e) => {
            let refnum = serde_json::from_str::<Value>(text)
                .ok()
                .and_then(|v| v.get(2).and_then(Value::as_u64));
            r.send(
                conn,
                &Frame::new(
                    "error",
                    json!({"info": format!("malformed message: {e}")}),
                    refnum,
                ),
            );
            return;
        }
    };
    let reply = |r: &Robot, kind: &str, fields: Value| {
        r.send(conn, &Frame::new(kind, fields, f.refnum));
        if r.cfg.faults.warn {
            r.send(
                conn,
                &Frame::new("warning", json!({"info": "injected warning"}), f.refnum),
            );
        }
    };
    let error = |r: &Robot, info: String| {
        r.send(conn, &Frame::new("error", json!({"info": info}), f.refnum))
    };
    let privileges = |has: bool| json!({"privileges": [{"privilege": CHANGE_ACTION, "has": has}]});
    let holds = |r: &Robot| r.holder.is_some_and(|h| h.conn == conn);
    let req = match Request::parse(&f) {
        Ok(q) => q,
        Err(e) => return error(r, e.to_string()),
    };
    match req {
        Request::RequestPrivilege {
            privilege,
            priority,
        } => {
            if privilege != CHANGE_ACTION {
                return error(r, format!("unknown privilege `{privilege}`"));
            }
            let granted = match r.holder {
                None => true,
                Some(h) if h.conn == conn => true,
                Some(h) => priority >= h.priority,
            };
            if granted {
                if r.holder.is_some_and(|h| h.conn != conn) {
                    r.cancel("privilege taken by another client");
                }
                r.holder = Some(Holder {
                    conn,
                    priority,
                    since: r.t,
                });
            }
            reply(r, "privileges", privileges(granted));
        }
        Request::DropPrivilege => {
            if holds(r) {
                r.holder = None;
            }
            reply(r, "privileges", privileges(false));
        }
        Request::GetPrivileges => {
            let has = holds(r);
            reply(r, "privileges", privileges(has));
        }
        Request::GetObjectKinematics(q) => {
            if let Err(e) = check_kinematics_request(&q) {
                return error(r, e);
            }
            match r.kinematics(&q.representation) {
                Ok(k) => reply(r, "object-kinematics", k),
                Err(e) => error(r, e),
            }
        }
        Request::GetRobotStatus => {
            let mode = r.operation_mode().to_string();
            reply(
                r,
                "robot-status",
                json!({"operation-mode": mode, "status": "ok"}),
            )
        }
        Request::QueryGroup { queries, period_s } => {
            if let Some(e) = queries
                .iter()
                .find_map(|q| check_kinematics_request(q).err())
            {
                return error(r, e);
            }
            let Some(refnum) = f.refnum else {
                return error(r, "query-group needs a refnum".into());
            };
            let t = r.t;
            r.queries.push(Query {
                conn,
                refnum,
                queries,
                period: period_s,
                next: t,
            });
        }
        Request::CancelQuery { reference } => {
            r.queries
                .retain(|q| !(q.conn == conn && q.refnum == reference));
        }
        Request::RemoveAction { reference } => {
            if !holds(r) {
                return error(
                    r,
                    "remove-action needs the change-action-command privilege".into(),
                );
            }
            if r.action
                .as_ref()
                .is_some_and(|a| a.refnum == Some(reference))
            {
                r.cancel("removed");
            }
        }
        Request::Action(action) => {
            let kind = action.kind();
            if !holds(r) {
                return error(
                    r,
                    format!("{kind} needs the change-action-command privilege"),
                );
            }
            if r.operation_mode() != "locomotion" {
                let mode = r.operation_mode().to_string();
                return error(r, format!("{kind} refused: operation mode is `{mode}`"));
            }
            match motion_of(&action) {
                Ok((queue, bound)) => {
                    if r.action.is_some() {
                        r.cancel("replaced");
                    }
                    let t = r.t;
                    r.action = Some(Current {
                        conn,
                        refnum: f.refnum,
                        queue: queue.into(),
                        started: t,
                        deadline: bound.map(|b| t + b),
                        status: Status::Inactive,
                    });
                    if matches!(
                        r.action.as_ref().and_then(|a| a.queue.front()),
                        Some(Motion::Stand | Motion::Move { .. })
                    ) {
                        r.status(Status::Running, "");
                    }
                }
                Err(e) => error(r, e),
            }
        }
    }
}
