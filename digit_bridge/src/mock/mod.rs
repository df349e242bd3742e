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
//!
//! # Layout
//! * `faults`: [`Faults`], what to inject, and its `--faults` spelling.
//! * `robot`: the simulated robot: state, dynamics under [`Realism`], timed faults, the clock
//!   tick.
//! * `handlers`: one function per request kind; replies are typed
//!   [`Event`](crate::protocol::Event)s, the type the client reads.
//! * `server`: the websocket server ([`run`], [`Mock::serve`]).

use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::mpsc;
use tokio_tungstenite::tungstenite::Message;

mod actions;
mod faults;
mod handlers;
mod refusal;
mod robot;
mod sensors;
mod server;
mod streams;

use crate::perception::Layout;
use crate::protocol::Pose2;
pub use crate::protocol::SUBPROTOCOL;
pub use faults::{FaultError, Faults, StreamFaults};
pub use robot::Realism;
use robot::{Conn, Robot, tick};
pub use sensors::{AGILITY_IMAGE_STREAMS, PELVIS_HEIGHT_M, Sensors, StreamSpec};
pub use server::{run, serve_on};
pub use streams::frame_bytes;

/// The mock's settings.
#[derive(Debug, Clone)]
pub struct MockConfig {
    pub pose: Pose2,
    pub faults: Faults,
    /// Simulated seconds per real second.
    pub time_scale: f64,
    pub max_speed_mps: f64,
    pub max_turn_rps: f64,
    /// The body's radius for the robot's own obstacle avoidance (m).
    pub body_radius_m: f64,
    /// `None`: a perfect robot (exact poses, instant speed changes).
    pub realism: Option<Realism>,
    /// What the robot sees (its perception streams); `None`: no sensors.
    pub sensors: Option<Arc<dyn Sensors>>,
    /// How the streams write their matrices.
    pub stream_layout: Layout,
    /// The name the frames give the sensor transform: `T-base-to-stream`, or
    /// `T-device-to-stream` as firmware of 2022 (SDK 1.1.1) names it.
    pub sensor_transform_key: &'static str,
    /// The address stream ports are bound on (`run` sets it to the server's).
    pub stream_host: std::net::IpAddr,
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
            body_radius_m: 0.25,
            realism: None,
            sensors: None,
            stream_layout: Layout::DOCUMENTED,
            sensor_transform_key: "T-base-to-stream",
            stream_host: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
        }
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

impl Drop for Mock {
    fn drop(&mut self) {
        self.tick.abort();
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
        handlers::handle(&mut r, 1, text);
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
        tokio::spawn(server::serve(stream, id, self.robot.clone()))
    }

    /// The robot's true pose in its world frame.
    pub fn pose(&self) -> Option<Pose2> {
        self.robot.lock().ok().map(|r| r.pose)
    }

    /// The robot's true velocity (forward speed and turn rate; it does not walk sideways).
    pub fn velocity(&self) -> Option<crate::protocol::Velocity2> {
        self.robot.lock().ok().map(|r| crate::protocol::Velocity2 {
            vx: r.vel.0,
            vy: 0.0,
            wz: r.vel.1,
        })
    }

    /// The last action commands received (at most 10,000): the mock's time and each one's
    /// type (`action-sequential`, `action-stand`, ...), oldest first.
    pub fn commanded(&self) -> Vec<(f64, String)> {
        self.robot.lock().map_or_else(
            |_| vec![],
            |r| {
                r.commanded
                    .iter()
                    .map(|(t, k)| (*t, k.to_string()))
                    .collect()
            },
        )
    }

    /// Simulated seconds since the start.
    pub fn time(&self) -> Option<f64> {
        self.robot.lock().ok().map(|r| r.t)
    }

    /// The kind of the action executing (`stand`, `move`, `goto`, `idle`: a sequence that
    /// reached its end idles), or `None` with no action command since start-up, a
    /// disconnection or a change of the privilege.
    pub fn action(&self) -> Option<&'static str> {
        let mut r = self.robot.lock().ok()?;
        let t = r.t;
        let a = r.action.as_mut()?;
        Some(a.node.executing(t).map_or("idle", |l| l.motion.kind()))
    }
}
