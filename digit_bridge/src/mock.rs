//! A mock Digit speaking the JSON API over websockets, for tests and demos.
//!
//! What it does (DIGIT_API.md's "faithful mock" list): refuses clients without the
//! `json-v1-agility` subprotocol; parses `[type, {fields}, refnum?]` and answers malformed
//! frames, unknown types, bad fields and a missing privilege with `error`; one privilege holder
//! with priorities and stealing (the victim's action turns `inactive`), released on
//! disconnect; one current action: `action-goto` walks the base at a capped speed and turn
//! rate and reports `running` then `success` within tolerance, `action-move` integrates a
//! body-frame velocity, `action-stand`, `remove-action`, `action-timeout` / `action-duration`
//! (the robot bounds the action itself), `action-sequential`; `get-object-kinematics`,
//! `get-robot-status`, periodic `query-group` and `cancel-query`. Faults on demand
//! ([`Faults`]), and `time_scale` to run simulated time faster than real time.

use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio::net::TcpListener;
use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::handshake::server::{ErrorResponse, Request, Response};
use tokio_tungstenite::tungstenite::http;

use crate::protocol::{CHANGE_ACTION, Frame, Pose2, Status, read_pose};

pub const SUBPROTOCOL: &str = "json-v1-agility";

/// Faults to inject. Parsed from `--faults` as comma-separated items: `refuse`, `drop=S`
/// (close the commanding connection S seconds of simulated time after it was granted the
/// privilege; observers stay connected), `fail-goto=S` (every
/// goto reports `failure` for its first S seconds, then runs), `steal=S` (another client takes
/// the privilege S seconds after it was granted), `warn` (a warning beside every reply),
/// `delay=MS` (replies wait MS real milliseconds), `disconnect=keep|stand` (what the robot does
/// when the commanding client goes away; default stand).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Faults {
    pub refuse: bool,
    pub drop_after_s: Option<f64>,
    pub fail_goto_s: Option<f64>,
    pub steal_after_s: Option<f64>,
    pub warn: bool,
    pub delay_ms: u64,
    pub keep_walking_on_disconnect: bool,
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
                        "unknown fault `{k}` (refuse, drop=S, fail-goto=S, steal=S, warn, delay=MS, disconnect=keep|stand)"
                    ));
                }
            }
        }
        Ok(f)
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

#[derive(Debug, Clone)]
struct Action {
    conn: u64,
    refnum: Option<u64>,
    queue: VecDeque<Motion>,
    started: f64,
    deadline: Option<f64>,
    status: Status,
}

struct Robot {
    cfg: MockConfig,
    pose: Pose2,
    t: f64,
    action: Option<Action>,
    holder: Option<(u64, i64, f64)>,
    conns: BTreeMap<u64, (mpsc::UnboundedSender<Message>, f64)>,
    queries: Vec<(u64, u64, Vec<Value>, f64, f64)>,
}

impl Robot {
    fn send(&self, conn: u64, f: &Frame) {
        if let Some((tx, _)) = self.conns.get(&conn) {
            let _ = tx.send(Message::text(f.to_text()));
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

    fn kinematics(&self) -> Value {
        json!({"transform": {"rpyxyz": [0.0, 0.0, self.pose.yaw, self.pose.x, self.pose.y, 0.95]}, "velocity": {"rpyxyz": [0, 0, 0, 0, 0, 0]}})
    }

    fn step(&mut self, dt: f64) {
        self.t += dt;
        let t = self.t;
        // Faults that fire on time.
        if let Some(s) = self.cfg.faults.steal_after_s
            && let Some((_, _, since)) = self.holder
            && t - since >= s
        {
            self.holder = None;
            self.cancel("privilege taken by another client");
        }
        let Some(a) = self.action.as_mut() else {
            return;
        };
        if a.deadline.is_some_and(|d| t >= d) {
            // The robot bounds the action itself: it stops, and the action ends.
            self.cancel("timeout");
            return;
        }
        let (max_v, max_w) = (self.cfg.max_speed_mps, self.cfg.max_turn_rps);
        let fail_for = self.cfg.faults.fail_goto_s;
        let started = a.started;
        match a.queue.front().cloned() {
            None => {}
            Some(Motion::Stand) => {}
            Some(Motion::Move { vx, vy, wz }) => {
                let (s, c) = self.pose.yaw.sin_cos();
                self.pose.x += (c * vx - s * vy) * dt;
                self.pose.y += (s * vx + c * vy) * dt;
                self.pose.yaw = wrap(self.pose.yaw + wz * dt);
            }
            Some(Motion::Goto {
                target,
                pos_tol,
                ori_tol,
            }) => {
                if fail_for.is_some_and(|f| t - started < f) {
                    self.status(Status::Failure, "cannot reach the target (injected)");
                    return;
                }
                let (dx, dy) = (target.x - self.pose.x, target.y - self.pose.y);
                let d = dx.hypot(dy);
                let dyaw = wrap(target.yaw - self.pose.yaw);
                if d <= pos_tol && dyaw.abs() <= ori_tol {
                    let more = self.action.as_mut().map(|a| {
                        a.queue.pop_front();
                        !a.queue.is_empty()
                    });
                    if more != Some(true) {
                        self.status(Status::Success, "");
                    }
                    return;
                }
                self.status(Status::Running, "");
                let stepv = (max_v * dt).min(d);
                if d > 1e-9 {
                    self.pose.x += dx / d * stepv;
                    self.pose.y += dy / d * stepv;
                }
                self.pose.yaw = wrap(self.pose.yaw + dyaw.clamp(-max_w * dt, max_w * dt));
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

fn parse_motion(kind: &str, f: &Value) -> Result<Vec<Motion>, String> {
    match kind {
        "action-goto" => {
            let target = read_pose(f.get("target").ok_or("action-goto needs `target`")?)
                .map_err(|e| e.to_string())?;
            let num = |k: &str, d: f64| f.get(k).and_then(Value::as_f64).unwrap_or(d);
            Ok(vec![Motion::Goto {
                target,
                pos_tol: num("position-tolerance", 0.1),
                ori_tol: num("orientation-tolerance", 0.2),
            }])
        }
        "action-move" => {
            let v = f
                .get("velocity")
                .and_then(|v| v.get("axy"))
                .and_then(Value::as_array)
                .ok_or("action-move needs `velocity` {\"axy\": [yaw rate, vx, vy]}")?;
            let n: Vec<f64> = v.iter().filter_map(Value::as_f64).collect();
            if n.len() != 3 {
                return Err("velocity axy needs 3 numbers".into());
            }
            Ok(vec![Motion::Move {
                wz: n[0],
                vx: n[1],
                vy: n[2],
            }])
        }
        "action-stand" => Ok(vec![Motion::Stand]),
        "action-sequential" => {
            let list = f
                .get("actions")
                .and_then(Value::as_array)
                .ok_or("action-sequential needs `actions`")?;
            let mut out = Vec::new();
            for a in list {
                let k = a
                    .get(0)
                    .and_then(Value::as_str)
                    .ok_or("each action is [type, {fields}]")?;
                out.extend(parse_motion(k, a.get(1).unwrap_or(&Value::Null))?);
            }
            Ok(out)
        }
        other => Err(format!("unknown action `{other}`")),
    }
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

impl Mock {
    /// Starts the simulation clock (10 ms ticks of tokio time, scaled by `time_scale`).
    pub fn start(cfg: MockConfig) -> Mock {
        let robot = Arc::new(Mutex::new(Robot {
            pose: cfg.pose,
            cfg,
            t: 0.0,
            action: None,
            holder: None,
            conns: BTreeMap::new(),
            queries: Vec::new(),
        }));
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

    /// The robot's pose in its world frame.
    pub fn pose(&self) -> Option<Pose2> {
        self.robot.lock().ok().map(|r| r.pose)
    }
}

fn tick(r: &mut Robot) {
    let dt = 0.01 * r.cfg.time_scale;
    r.step(dt);
    let t = r.t;
    // Periodic queries.
    let mut due = Vec::new();
    for q in r.queries.iter_mut() {
        if t >= q.4 {
            q.4 = t + q.3;
            due.push((q.0, q.1, q.2.len()));
        }
    }
    for (conn, refnum, n) in due {
        let results: Vec<Value> = (0..n)
            .map(|_| json!(["object-kinematics", r.kinematics()]))
            .collect();
        r.send(
            conn,
            &Frame::new(
                "query-group-result",
                json!({"queries": results}),
                Some(refnum),
            ),
        );
    }
    // An injected drop of the commanding connection.
    if let Some(d) = r.cfg.faults.drop_after_s
        && let Some((holder, _, since)) = r.holder
        && t - since >= d
        && let Some((tx, _)) = r.conns.remove(&holder)
    {
        let _ = tx.send(Message::Close(None));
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
) -> impl FnOnce(&Request, Response) -> Result<Response, ErrorResponse> {
    move |req: &Request, mut resp: Response| {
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
    let delay = match robot.lock() {
        Ok(mut r) => {
            let t = r.t;
            r.conns.insert(id, (tx.clone(), t));
            r.cfg.faults.delay_ms
        }
        Err(_) => return,
    };
    let writer = tokio::spawn(async move {
        while let Some(m) = rx.recv().await {
            let close = matches!(m, Message::Close(_));
            if sink.send(m).await.is_err() || close {
                break;
            }
        }
        let _ = sink.close().await;
    });
    while let Some(Ok(msg)) = source.next().await {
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
        r.queries.retain(|q| q.0 != id);
        if r.holder.is_some_and(|h| h.0 == id) {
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
    let fields = Value::Object(f.fields.clone());
    match f.kind.as_str() {
        "request-privilege" => {
            if f.str("privilege") != Some(CHANGE_ACTION) {
                return error(r, format!("unknown privilege {:?}", f.get("privilege")));
            }
            let prio = f.get("priority").and_then(Value::as_i64).unwrap_or(0);
            let granted = match r.holder {
                None => true,
                Some((h, _, _)) if h == conn => true,
                Some((_, p, _)) => prio >= p,
            };
            if granted {
                if r.holder.is_some_and(|h| h.0 != conn) {
                    r.cancel("privilege taken by another client");
                }
                r.holder = Some((conn, prio, r.t));
            }
            reply(
                r,
                "privileges",
                json!({"privileges": [{"privilege": CHANGE_ACTION, "has": granted}]}),
            );
        }
        "drop-privilege" => {
            if r.holder.is_some_and(|h| h.0 == conn) {
                r.holder = None;
            }
            reply(
                r,
                "privileges",
                json!({"privileges": [{"privilege": CHANGE_ACTION, "has": false}]}),
            );
        }
        "get-privileges" => {
            let has = r.holder.is_some_and(|h| h.0 == conn);
            reply(
                r,
                "privileges",
                json!({"privileges": [{"privilege": CHANGE_ACTION, "has": has}]}),
            );
        }
        "get-object-kinematics" => {
            let k = r.kinematics();
            reply(r, "object-kinematics", k);
        }
        "get-robot-status" => reply(
            r,
            "robot-status",
            json!({"operation-mode": "locomotion", "status": "ok"}),
        ),
        "query-group" => {
            let Some(qs) = f.get("queries").and_then(Value::as_array).cloned() else {
                return error(r, "query-group needs `queries`".into());
            };
            let period = f
                .get("period")
                .and_then(Value::as_f64)
                .unwrap_or(0.1)
                .max(0.01);
            let Some(refnum) = f.refnum else {
                return error(r, "query-group needs a refnum".into());
            };
            let t = r.t;
            r.queries.push((conn, refnum, qs, period, t));
        }
        "cancel-query" => {
            let target = f.get("reference-number").and_then(Value::as_u64);
            r.queries.retain(|q| !(q.0 == conn && Some(q.1) == target));
        }
        "remove-action" => {
            if r.holder.is_none_or(|h| h.0 != conn) {
                return error(
                    r,
                    "remove-action needs the change-action-command privilege".into(),
                );
            }
            let target = f.get("reference-number").and_then(Value::as_u64);
            if r.action
                .as_ref()
                .is_some_and(|a| a.refnum == target || target.is_none())
            {
                r.cancel("removed");
            }
        }
        kind if kind.starts_with("action-") => {
            if r.holder.is_none_or(|h| h.0 != conn) {
                return error(
                    r,
                    format!("{kind} needs the change-action-command privilege"),
                );
            }
            // Wrappers: the robot bounds the wrapped action itself.
            let (inner_kind, inner, bound) =
                if kind == "action-timeout" || kind == "action-duration" {
                    let key = if kind == "action-timeout" {
                        "timeout"
                    } else {
                        "duration"
                    };
                    let Some(b) = f.get(key).and_then(Value::as_f64).filter(|b| *b > 0.0) else {
                        return error(r, format!("{kind} needs a positive `{key}`"));
                    };
                    let Some(a) = f
                        .get("action")
                        .and_then(Value::as_array)
                        .filter(|a| !a.is_empty())
                    else {
                        return error(r, format!("{kind} needs `action` [type, {{fields}}]"));
                    };
                    let k = a[0].as_str().unwrap_or("").to_string();
                    (k, a.get(1).cloned().unwrap_or(Value::Null), Some(b))
                } else {
                    (kind.to_string(), fields, None)
                };
            match parse_motion(&inner_kind, &inner) {
                Ok(queue) => {
                    if r.action.is_some() {
                        r.cancel("replaced");
                    }
                    let t = r.t;
                    r.action = Some(Action {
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
        other => error(r, format!("unknown message type `{other}`")),
    }
}
