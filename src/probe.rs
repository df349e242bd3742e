//! `digit-planner probe`: a first contact with a robot that changes nothing a lab relies on.
//!
//! What it does, and what it never does: it takes no privilege and sends no motion; it asks
//! the robot's status, the privilege as this connection holds it, the base pose once (timed:
//! the round trip) and periodically (the rate the robot answers at), and the streams it
//! offers. Each point stream not already running (`active-streams`) is started with
//! `request` flow control, read for the probe's seconds and stopped; a stream another client
//! runs is not touched, and no stream is stopped that the probe did not start. Each stream's
//! frames are measured as the live map would read them ([`FrameReader`]: the manual's matrix
//! layout checked frame by frame, rigidity, the stamps' unit against the local clock,
//! `timestamp-utc`'s offset, `count` gaps, header fields nobody documents).
//!
//! Then it says what `map` and `deploy --live` would use by default and what would stop them;
//! a walk could start when the robot is in `locomotion`, its pose comes, and a near-field
//! depth stream gives frames the map can read.
//!
//! [`FrameReader`]: digit_bridge::perception::stream::FrameReader

use std::time::{Duration, Instant};

use digit_bridge::client::{Client, ClientError, ConnectOptions};
use digit_bridge::perception::stream::{self, StreamConfig};
use digit_bridge::perception::{FrameQueue, Health, StampUnit, StreamStats};
use digit_bridge::protocol::{Event, KinematicsQuery, Request};
use pipeline::ingest::SensorKind;
use serde_json::Value;

use crate::mapping;

/// Why the probe could not look at the robot at all.
#[derive(Debug, thiserror::Error)]
pub enum ProbeError {
    #[error(
        "{url}: {source}; is it Digit's JSON API (ws://HOST:PORT with the `json-v1-agility` subprotocol; Digit: ws://10.10.1.1:8080)?"
    )]
    Connect {
        url: String,
        #[source]
        source: ClientError,
    },
    #[error(
        "{url} accepted the connection but did not answer `{asked}` as Digit does: {source}; is it Digit's JSON API?"
    )]
    NotDigit {
        url: String,
        asked: &'static str,
        #[source]
        source: ClientError,
    },
    #[error("--seconds {0}: must be positive and at most 600")]
    Seconds(f64),
}

/// The base pose: how often the robot answers a periodic query, and one request's round trip.
#[derive(Debug, Clone, serde::Serialize)]
pub struct PoseProbe {
    /// The robot's pose in its `world` (x, y, yaw).
    pub pose: Option<[f64; 3]>,
    /// Periodic results per second, asked every 10 ms.
    pub rate_hz: f64,
    /// The median of five `get-object-kinematics` round trips (ms).
    pub round_trip_ms: Option<f64>,
}

/// One stream the robot offers, as the probe found it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StreamProbe {
    pub name: String,
    /// `lidar`, `depth` (point streams) or `image`.
    pub kind: &'static str,
    /// `probed`, `already running (not touched)`, `image (not probed: the map reads points)`,
    /// or why it could not be probed.
    pub state: String,
    pub format: Option<String>,
    pub frames: u64,
    pub rate_hz: Option<f64>,
    pub points_per_frame: Option<f64>,
    pub mb_per_s: Option<f64>,
    /// `documented` (each inner array a column, as the manual writes), `column-vector` (the
    /// other: map needs `--stream-layout column`), or `mixed`.
    pub layout: Option<&'static str>,
    /// Every frame's matrices rigid in their layout.
    pub rigid: Option<bool>,
    pub stamps: Option<StampUnit>,
    pub utc_offset_s: Option<f64>,
    pub dropped_by_robot: u64,
    pub unexpected_fields: Vec<String>,
}

/// What the probe found, for the console and `--out`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Probe {
    pub robot: String,
    pub seconds: f64,
    /// The operation mode (`locomotion` walks).
    pub operation_mode: Option<String>,
    /// `robot-status` as the robot sent it.
    pub status: Value,
    /// Whether this connection holds `change-action-command` (the probe never asks for it;
    /// the API does not say which other client holds it).
    pub privilege_held_here: Option<bool>,
    pub pose: PoseProbe,
    pub active_before: Vec<String>,
    pub streams: Vec<StreamProbe>,
    /// The streams `map` maps by default (every point stream offered).
    pub map_would_use: Vec<String>,
    /// The streams `deploy --live` maps by default, and the near-field depth ones among them.
    pub deploy_live_would_use: Vec<String>,
    /// What would stop a walk (`deploy --live` without a prior), each named.
    pub blockers: Vec<String>,
    /// What may go wrong but does not stop a walk.
    pub warnings: Vec<String>,
    pub walk_could_start: bool,
}

/// Probes the robot at `url` for `seconds`.
pub async fn probe(url: &str, seconds: f64) -> Result<Probe, ProbeError> {
    if !(seconds > 0.0 && seconds <= 600.0) {
        return Err(ProbeError::Seconds(seconds));
    }
    let opts = ConnectOptions {
        connect_timeout: Duration::from_secs(2),
        ..Default::default()
    };
    let client = Client::connect(url, opts)
        .await
        .map_err(|source| ProbeError::Connect {
            url: url.to_string(),
            source,
        })?;
    let not_digit = |asked: &'static str| {
        move |source| ProbeError::NotDigit {
            url: url.to_string(),
            asked,
            source,
        }
    };
    let status = client
        .request(&Request::GetRobotStatus)
        .await
        .map_err(not_digit("get-robot-status"))?;
    let operation_mode = match Event::read(&status) {
        Event::RobotStatus { operation_mode, .. } => operation_mode,
        _ => None,
    };
    let privilege_held_here = client
        .request(&Request::GetPrivileges)
        .await
        .ok()
        .map(|f| digit_bridge::protocol::has_privilege(&f));
    let listed = client
        .request(&Request::GetPerceptionStreams)
        .await
        .map_err(not_digit("get-perception-streams"))?;
    let (available, active) = match Event::read(&listed) {
        Event::PerceptionStreams { available, active } => (available, active),
        _ => (vec![], vec![]),
    };
    let window = Duration::from_secs_f64(seconds);
    let host = mapping::stream_host(url);
    let (pose, streams) = tokio::join!(
        pose_probe(&client, window),
        streams_probe(&client, &host, &available, &active, window)
    );
    client.close().await;
    let mut p = Probe {
        robot: url.to_string(),
        seconds,
        operation_mode,
        status: status.fields.into(),
        privilege_held_here,
        pose,
        active_before: active,
        streams,
        map_would_use: vec![],
        deploy_live_would_use: vec![],
        blockers: vec![],
        warnings: vec![],
        walk_could_start: false,
    };
    p.judge();
    Ok(p)
}

/// The pose: a periodic query every 10 ms for `window` (its results counted), and five timed
/// requests.
async fn pose_probe(client: &Client, window: Duration) -> PoseProbe {
    let mut round_trips = Vec::new();
    let mut pose = None;
    for _ in 0..5 {
        let t = Instant::now();
        if let Ok(f) = client
            .request(&Request::GetObjectKinematics(KinematicsQuery::base()))
            .await
        {
            round_trips.push(t.elapsed().as_secs_f64() * 1e3);
            pose = Event::read(&f).base_pose().map(|(p, _)| [p.x, p.y, p.yaw]);
        }
    }
    round_trips.sort_by(f64::total_cmp);
    let mut n = 0u64;
    if let Ok((q, mut results)) = client.send(&Request::QueryGroup {
        queries: vec![KinematicsQuery::base()],
        period_s: 0.01,
    }) {
        let _ = tokio::time::timeout(window, async {
            while let Some(f) = results.recv().await {
                if Event::read(&f).base_pose().is_some() {
                    n += 1;
                }
            }
        })
        .await;
        let _ = client.notify(&Request::CancelQuery { reference: q });
        client.forget(q);
    }
    PoseProbe {
        pose,
        rate_hz: n as f64 / window.as_secs_f64(),
        round_trip_ms: round_trips.get(round_trips.len() / 2).copied(),
    }
}

/// Every stream offered: point streams not running are read for `window` (all at once),
/// the others listed.
async fn streams_probe(
    client: &Client,
    host: &str,
    available: &[String],
    active: &[String],
    window: Duration,
) -> Vec<StreamProbe> {
    let runs = available.iter().map(|name| async move {
        let points = name.ends_with("/points");
        let kind = if !points {
            "image"
        } else if mapping::kind_of(name) == SensorKind::Lidar {
            "lidar"
        } else {
            "depth"
        };
        let mut probe = StreamProbe::listed(name, kind);
        if !points {
            probe.state = "image (not probed: the map reads points)".into();
            return probe;
        }
        if active.contains(name) {
            probe.state = "already running (not touched)".into();
            return probe;
        }
        let mut cfg = StreamConfig::new(name);
        // Ask as fast as frames come (at most two outstanding): the robot's rate shows.
        cfg.rate_hz = Some(100.0);
        // The clouds themselves are not kept: a small queue drops the oldest.
        let queue = FrameQueue::new(8 << 20);
        let (tx, _rx) = tokio::sync::watch::channel(Health::Starting);
        let run = stream::run(client, host, &cfg, &queue, &tx, tokio::time::sleep(window)).await;
        match run {
            Ok(stats) => probe.measured(&stats, window.as_secs_f64()),
            Err(e) => probe.state = format!("could not be read: {e}"),
        }
        probe
    });
    futures_util::future::join_all(runs).await
}

impl StreamProbe {
    fn listed(name: &str, kind: &'static str) -> Self {
        StreamProbe {
            name: name.to_string(),
            kind,
            state: String::new(),
            format: None,
            frames: 0,
            rate_hz: None,
            points_per_frame: None,
            mb_per_s: None,
            layout: None,
            rigid: None,
            stamps: None,
            utc_offset_s: None,
            dropped_by_robot: 0,
            unexpected_fields: vec![],
        }
    }

    fn measured(&mut self, s: &StreamStats, secs: f64) {
        self.state = "probed".into();
        self.format = s.format.map(|f| f.name().to_string());
        self.frames = s.frames_read;
        if s.frames_read > 0 {
            self.rate_hz = Some(s.frames_read as f64 / secs);
            self.points_per_frame = Some(s.points_announced as f64 / s.frames_read as f64);
            self.mb_per_s = Some(s.data_bytes as f64 / secs / 1e6);
            self.layout = Some(match s.layout_mismatch {
                0 => "documented",
                n if n == s.frames_read => "column-vector",
                _ => "mixed",
            });
            self.rigid = Some(s.not_rigid == s.layout_mismatch);
        }
        self.stamps = s.stamps;
        self.utc_offset_s = s.utc_offset_s;
        self.dropped_by_robot = s.dropped_by_robot;
        self.unexpected_fields = s.unexpected_fields.iter().cloned().collect();
    }

    /// Frames the live map would take (read in the documented layout, rigid).
    fn usable(&self) -> bool {
        self.frames > 0 && self.layout == Some("documented") && self.rigid == Some(true)
    }
}

impl Probe {
    /// What `map` and `deploy --live` would use, and what would stop a walk.
    fn judge(&mut self) {
        let points: Vec<&StreamProbe> = self.streams.iter().filter(|s| s.kind != "image").collect();
        self.map_would_use = points.iter().map(|s| s.name.clone()).collect();
        self.deploy_live_would_use = self.map_would_use.clone();
        match self.operation_mode.as_deref() {
            Some("locomotion") => {}
            Some(m) => self.blockers.push(format!(
                "the robot is in operation mode `{m}`, not locomotion: no motion would be sent"
            )),
            None => self
                .warnings
                .push("robot-status gives no operation-mode: deploy could not check it".into()),
        }
        if self.pose.pose.is_none() || self.pose.rate_hz == 0.0 {
            self.blockers
                .push("no base pose came (get-object-kinematics): nothing can be followed".into());
        }
        if points.is_empty() {
            self.blockers.push(
                "the robot offers no point streams: map has nothing to map, deploy --live needs a prior"
                    .into(),
            );
        }
        for s in &points {
            if s.state != "probed" {
                if !s.state.starts_with("already running") {
                    self.blockers
                        .push(format!("stream {}: {}", s.name, s.state));
                }
                continue;
            }
            if s.frames == 0 {
                self.blockers.push(format!(
                    "stream {}: no frame in {:.0} s",
                    s.name, self.seconds
                ));
            }
            match s.layout {
                Some("column-vector") => self.blockers.push(format!(
                    "stream {}: its matrices are not in the manual's layout: every frame would be refused; run map and deploy with --stream-layout column",
                    s.name
                )),
                Some("mixed") => self.blockers.push(format!(
                    "stream {}: its frames change matrix layout: frames would be refused",
                    s.name
                )),
                _ => {}
            }
            if s.rigid == Some(false) {
                self.warnings.push(format!(
                    "stream {}: some frames' matrices are not rigid (refused and counted)",
                    s.name
                ));
            }
            if let Some(u @ (StampUnit::NotSeconds { .. } | StampUnit::StandingStill)) = s.stamps {
                self.warnings.push(format!("stream {}: {u}", s.name));
            }
            if s.dropped_by_robot > 0 {
                self.warnings.push(format!(
                    "stream {}: the robot dropped {} frames before sending them",
                    s.name, s.dropped_by_robot
                ));
            }
        }
        let near_field = points
            .iter()
            .any(|s| s.kind == "depth" && (s.usable() || s.state.starts_with("already running")));
        if !points.is_empty() && !near_field {
            self.blockers.push(
                "no near-field depth stream gives frames the map can read: deploy --live needs one (or a prior map, --recording or --map)"
                    .into(),
            );
        }
        self.walk_could_start = self.blockers.is_empty();
    }

    /// The findings as a table, for the console.
    pub fn table(&self) -> String {
        let mut out = String::new();
        let line = |out: &mut String, k: &str, v: String| {
            out.push_str(&format!("{k:<28} {v}\n"));
        };
        line(&mut out, "robot", self.robot.clone());
        line(
            &mut out,
            "operation mode",
            self.operation_mode
                .clone()
                .unwrap_or_else(|| "(not given)".into()),
        );
        line(
            &mut out,
            "privilege (this connection)",
            match self.privilege_held_here {
                Some(true) => "held".into(),
                Some(false) => "not held (never asked for; who else holds it is not told)".into(),
                None => "(no answer)".into(),
            },
        );
        line(
            &mut out,
            "pose",
            format!(
                "{} at {:.0} Hz, round trip {}",
                self.pose.pose.map_or("(none)".into(), |p| format!(
                    "({:.2}, {:.2}, {:.2})",
                    p[0], p[1], p[2]
                )),
                self.pose.rate_hz,
                self.pose
                    .round_trip_ms
                    .map_or("(none)".into(), |t| format!("{t:.1} ms"))
            ),
        );
        out.push_str(&format!(
            "\n{:<56} {:<6} {:>7} {:>9} {:>8} {:<14} {:<24}\n",
            "stream", "format", "rate Hz", "points", "MB/s", "layout", "stamps"
        ));
        for s in &self.streams {
            if s.state != "probed" {
                out.push_str(&format!("{:<56} {}\n", s.name, s.state));
                continue;
            }
            out.push_str(&format!(
                "{:<56} {:<6} {:>7} {:>9} {:>8} {:<14} {:<24}\n",
                s.name,
                s.format.clone().unwrap_or_default(),
                s.rate_hz.map_or("-".into(), |r| format!("{r:.1}")),
                s.points_per_frame.map_or("-".into(), |p| format!("{p:.0}")),
                s.mb_per_s.map_or("-".into(), |m| format!("{m:.2}")),
                s.layout.unwrap_or("-"),
                s.stamps.map_or("-".into(), |u| match u {
                    StampUnit::Seconds { .. } => "seconds".to_string(),
                    other => other.to_string(),
                }),
            ));
            if s.dropped_by_robot > 0 || !s.unexpected_fields.is_empty() {
                out.push_str(&format!(
                    "{:<56} dropped by the robot {}; fields not documented: {}\n",
                    "",
                    s.dropped_by_robot,
                    if s.unexpected_fields.is_empty() {
                        "none".into()
                    } else {
                        s.unexpected_fields.join(", ")
                    }
                ));
            }
        }
        out.push_str(&format!(
            "\nmap would map:           {}\n",
            self.map_would_use.join(", ")
        ));
        out.push_str(&format!(
            "deploy --live would map: {}\n",
            self.deploy_live_would_use.join(", ")
        ));
        for w in &self.warnings {
            out.push_str(&format!("warning: {w}\n"));
        }
        for b in &self.blockers {
            out.push_str(&format!("would stop a walk: {b}\n"));
        }
        out.push_str(if self.walk_could_start {
            "a walk could start\n"
        } else {
            "a walk could not start\n"
        });
        out
    }
}
