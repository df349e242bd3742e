//! Live input from ROS 2 topics through a Foxglove WebSocket server (`foxglove_bridge`):
//! `sensor_msgs/msg/PointCloud2` clouds and `/tf`, `/tf_static`, in the planning frame
//! `replay` would choose from the same TF tree. A cloud waits (bounded) until the transforms
//! of its frame reach its stamp, as `replay` waits; the robot's footprint is cleared along the
//! base frame's trajectory, as `replay` clears it.
//!
//! Two uses: [`map_foxglove`] maps a session into one [`LiveMap`] (`map --foxglove`), and
//! [`stream_foxglove`] feeds a live deploy's frame queue in Digit's `world`
//! (`deploy --live --foxglove`), reconnecting when the server goes away.

use std::collections::{BTreeMap, VecDeque};
use std::future::Future;
use std::sync::Arc;
use std::time::{Duration, Instant};

use digit_bridge::foxglove_ws::{self, Received, Session, Wanted};
use digit_bridge::perception::{Format, FrameQueue, Health, StreamFrame};
use nalgebra::Isometry3;
use pipeline::ingest::{BASE_FRAMES, SensorKind, TfTree};
use pipeline::live::{LiveFrame, LiveMap, SessionRecorder};
use pipeline::msg::{PointCloud2, TfMessage};

/// What a session from a Foxglove server made.
#[derive(Debug)]
pub struct RosSession {
    pub map: LiveMap,
    pub figures: RosFigures,
}

/// Its figures, for the report.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct RosFigures {
    pub url: String,
    pub server: Option<String>,
    pub protocol: foxglove_ws::Counts,
    /// The planning frame, and why.
    pub frame: Option<(String, String)>,
    pub base_frame: Option<String>,
    /// Per topic: clouds mapped and their kind.
    pub topics: BTreeMap<String, (u64, SensorKind)>,
    /// Clouds or transforms that did not decode (each named in the log).
    pub undecodable: u64,
    /// Clouds with no transform to the planning frame, and clouds dropped from the wait.
    pub no_tf: u64,
    pub dropped_waiting: u64,
    /// Why the connection ended, if not at the stop (the last time, for a live deploy).
    pub error: Option<String>,
    /// Times a live deploy connected again after the server went away.
    pub reconnects: u32,
    pub record_error: Option<String>,
}

/// Points beyond this are corrupt values (as `replay` rules).
const MAX_POINT_M: f64 = 1e4;

/// A cloud ready for the map: its valid points in the sensor's frame (not decimated yet), and
/// the base and the sensor in the planning frame at its stamp.
#[derive(Debug)]
pub struct Ready {
    pub topic: String,
    pub kind: SensorKind,
    pub stamp_ns: u64,
    pub points: Vec<[f32; 3]>,
    pub world_from_base: Isometry3<f64>,
    pub base_from_sensor: Isometry3<f64>,
}

impl Ready {
    /// The cloud as a frame of Digit's streams is queued: filtered as they are (in range,
    /// not the robot's own body), its base in Digit's `world` (`world_from_frame`).
    fn stream_frame(
        &self,
        cfg: &pipeline::Config,
        world_from_frame: &Isometry3<f64>,
        seq: u64,
        received: tokio::time::Instant,
    ) -> StreamFrame {
        let cloud =
            crate::mapping::point_filter(cfg, self.kind).keep(&self.points, &self.base_from_sensor);
        StreamFrame {
            stream: Arc::from(self.topic.as_str()),
            seq,
            received,
            timestamp_mono: Some(self.stamp_ns as f64 / 1e9),
            format: Format::Xyz,
            base_from_sensor: self.base_from_sensor,
            world_from_base: world_from_frame * self.world_from_base,
            cloud,
        }
    }

    fn frame(&self) -> LiveFrame<'_> {
        LiveFrame {
            stream: &self.topic,
            kind: self.kind,
            stamp_ns: self.stamp_ns,
            points: &self.points,
            world_from_base: self.world_from_base,
            base_from_sensor: self.base_from_sensor,
        }
    }
}

/// What the assembler gives out, in order.
#[derive(Debug)]
enum Out {
    Cloud(Ready),
    /// The base stood here (planning frame): its footprint is free.
    Footprint([f64; 2]),
}

/// Clouds and transforms in, clouds ready for the map out: the TF tree, the clouds waiting
/// for their transforms, the planning frame and the base's trajectory. No I/O.
struct Clouds<'a> {
    cfg: &'a pipeline::Config,
    tree: TfTree,
    waiting: VecDeque<(String, PointCloud2)>,
    /// Times of the base's transforms whose footprint is not cleared yet.
    base_times: Vec<u64>,
    out: VecDeque<Out>,
    figures: RosFigures,
}

impl<'a> Clouds<'a> {
    fn new(url: &str, cfg: &'a pipeline::Config) -> Self {
        Clouds {
            cfg,
            tree: TfTree::new((cfg.ingest.tf_tolerance_s * 1e9) as u64),
            waiting: VecDeque::new(),
            base_times: Vec::new(),
            out: VecDeque::new(),
            figures: RosFigures {
                url: url.to_string(),
                ..RosFigures::default()
            },
        }
    }

    fn on_message(&mut self, m: Received) {
        match m.channel.schema_name.as_str() {
            foxglove_ws::TF => match TfMessage::from_cdr(&m.payload) {
                Ok(tf) => {
                    let is_static = m.channel.topic == "/tf_static";
                    for t in &tf.transforms {
                        let Some(iso) = pipeline::ingest::tf::isometry(&t.transform) else {
                            self.figures.undecodable += 1;
                            continue;
                        };
                        let stamp = t.header.stamp.as_nanos();
                        self.tree.insert(
                            &t.header.frame_id,
                            &t.child_frame_id,
                            stamp,
                            iso,
                            is_static,
                        );
                        if !is_static {
                            self.base_times.push(stamp);
                        }
                    }
                    self.map_ready(false);
                    self.clear_footprint(false);
                }
                Err(e) => {
                    self.figures.undecodable += 1;
                    tracing::warn!("{}: {e}", m.channel.topic);
                }
            },
            _ => match PointCloud2::from_cdr(&m.payload) {
                Ok(c) => {
                    self.waiting.push_back((m.channel.topic, c));
                    while self.waiting.len() > self.cfg.ingest.max_pending_clouds {
                        self.waiting.pop_front();
                        self.figures.dropped_waiting += 1;
                    }
                    self.map_ready(false);
                }
                Err(e) => {
                    self.figures.undecodable += 1;
                    tracing::warn!("{}: {e}", m.channel.topic);
                }
            },
        }
    }

    /// Gives out the waiting clouds whose transforms have reached their stamps, in order (all
    /// of them at the end).
    fn map_ready(&mut self, at_end: bool) {
        while let Some((_, c)) = self.waiting.front() {
            let (frame, stamp) = (c.header.frame_id.clone(), c.header.stamp.as_nanos());
            let ready = at_end
                || self.tree.is_empty()
                || self
                    .tree
                    .latest_ns(&frame)
                    .is_none_or(|latest| latest >= stamp);
            if !ready {
                break;
            }
            if let Some((topic, c)) = self.waiting.pop_front()
                && let Some(r) = self.ready(topic, &c)
            {
                self.out.push_back(Out::Cloud(r));
            }
        }
    }

    /// The cloud with its transforms, or `None` (counted and named) when it has none or does
    /// not decode.
    fn ready(&mut self, topic: String, c: &PointCloud2) -> Option<Ready> {
        let frame = c.header.frame_id.as_str();
        let stamp = c.header.stamp.as_nanos();
        if self.figures.frame.is_none() {
            let (f, why) = pipeline::ingest::choose_planning_frame(
                self.cfg.ingest.planning_frame.as_deref(),
                &self.tree,
                frame,
            );
            tracing::info!("planning frame `{f}`: {why}");
            self.figures.base_frame = match &self.cfg.ingest.base_frame {
                Some(b) => Some(b.clone()),
                None => BASE_FRAMES
                    .iter()
                    .find(|b| self.tree.has_frame(b))
                    .map(|b| b.to_string()),
            };
            self.figures.frame = Some((f, why));
        }
        let (planning, _) = self.figures.frame.clone()?;
        let world_from_sensor = match self.tree.lookup(&planning, frame, stamp) {
            Ok(t) => t,
            // No transforms at all: the cloud stays in its own frame, as in replay.
            Err(_) if self.tree.is_empty() => Isometry3::identity(),
            Err(e) => {
                self.figures.no_tf += 1;
                if self.figures.no_tf <= 5 {
                    tracing::warn!("{topic}: skipped: {e}");
                }
                return None;
            }
        };
        let world_from_base = self
            .figures
            .base_frame
            .as_ref()
            .and_then(|b| self.tree.lookup(&planning, b, stamp).ok())
            .unwrap_or(world_from_sensor);
        let base_from_sensor = world_from_base.inverse() * world_from_sensor;
        let mut local = Vec::with_capacity(c.len().min(c.data.len()));
        let decoded = c.for_each_point(["x", "y", "z"], |[x, y, z]| {
            if x.abs() <= MAX_POINT_M
                && y.abs() <= MAX_POINT_M
                && z.abs() <= MAX_POINT_M
                && !(x == 0.0 && y == 0.0 && z == 0.0)
            {
                local.push([x, y, z]);
            }
        });
        if let Err(e) = decoded {
            self.figures.undecodable += 1;
            tracing::warn!("{topic}: {e}");
            return None;
        }
        let kind = match self.figures.topics.get(&topic) {
            Some((_, k)) => *k,
            None => {
                let set = self.cfg.ingest.sensors.iter().find(|s| s.topic == topic);
                let (k, why) = match set.and_then(|s| s.kind) {
                    Some(k) => (k, "set in [[ingest.sensors]]".to_string()),
                    None => pipeline::ingest::sensor::classify(c, &local),
                };
                tracing::info!("{topic}: {k:?} ({why})");
                k
            }
        };
        self.figures
            .topics
            .entry(topic.clone())
            .or_insert((0, kind))
            .0 += 1;
        Some(Ready {
            topic,
            kind,
            stamp_ns: stamp,
            points: local
                .iter()
                .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
                .collect(),
            world_from_base,
            base_from_sensor,
        })
    }

    /// Frees the footprint at the base's poses whose transforms are complete (every dynamic
    /// link of the chain has a sample at or after them, so the lookup is the one replay makes
    /// at the end), and forgets those times, so what is kept stays bounded; all of them at the
    /// end.
    fn clear_footprint(&mut self, at_end: bool) {
        let (Some((planning, _)), Some(base)) = (&self.figures.frame, &self.figures.base_frame)
        else {
            return;
        };
        let complete = self.tree.latest_ns(base);
        let (tree, out) = (&self.tree, &mut self.out);
        self.base_times.retain(|&t| {
            if !at_end && complete.is_some_and(|c| c < t) {
                return true;
            }
            if let Ok(p) = tree.lookup(planning, base, t) {
                let v = p.translation.vector;
                out.push_back(Out::Footprint([v.x, v.y]));
            }
            false
        });
    }

    /// The clouds still waiting, then the rest of the base's trajectory.
    fn finish(&mut self) {
        self.map_ready(true);
        self.clear_footprint(true);
    }
}

/// What the Foxglove source subscribes to: `topics` and the transforms, or every cloud.
fn wanted(topics: &[String]) -> Wanted {
    let mut wanted = Wanted::default();
    if !topics.is_empty() {
        // The transforms are always read.
        wanted.topics = topics.to_vec();
        wanted
            .topics
            .extend(["/tf".to_string(), "/tf_static".to_string()]);
    }
    wanted
}

/// Maps from the Foxglove server at `url` until `stop` resolves or the server goes away,
/// recording every cloud the map takes into `record` if given; `each_second` sees the map
/// once a second.
pub async fn map_foxglove<W: std::io::Write + std::io::Seek>(
    url: &str,
    topics: &[String],
    cfg: &pipeline::Config,
    stop: impl Future<Output = ()>,
    mut record: Option<&mut SessionRecorder<W>>,
    mut each_second: impl FnMut(&LiveMap),
) -> RosSession {
    let mut session = Session::new(wanted(topics));
    let mut clouds = Clouds::new(url, cfg);
    let mut map = LiveMap::new(cfg);
    let mut drain = |clouds: &mut Clouds, map: &mut LiveMap| {
        while let Some(o) = clouds.out.pop_front() {
            match o {
                Out::Cloud(r) => {
                    if let Err(e) =
                        crate::mapping::take(map, cfg, &r.frame(), record.as_deref_mut())
                    {
                        clouds.figures.record_error.get_or_insert(e);
                    }
                }
                Out::Footprint(xy) => map.add_footprint(xy),
            }
        }
    };
    // Each message is mapped as it is read, with no queue between: a slow map slows the
    // reading, and the server's own bounded backlog (foxglove_bridge drops for slow clients)
    // is what gives way.
    let mut shown = Instant::now();
    let ended = foxglove_ws::run(
        url,
        &mut session,
        |m| {
            clouds.on_message(m);
            drain(&mut clouds, &mut map);
            if shown.elapsed() >= Duration::from_secs(1) {
                shown = Instant::now();
                each_second(&map);
            }
        },
        stop,
    )
    .await;
    clouds.finish();
    drain(&mut clouds, &mut map);
    let mut figures = clouds.figures;
    figures.error = ended.err().map(|e| e.to_string());
    figures.server = session.server_name.clone();
    figures.protocol = session.counts.clone();
    RosSession { map, figures }
}

/// A live deploy's clouds from a Foxglove server.
#[derive(Debug, Clone)]
pub struct FoxgloveLive {
    pub url: String,
    /// The cloud topics to read (every `PointCloud2` topic when empty).
    pub topics: Vec<String>,
    /// The planning frame (chosen from the TF tree as `replay` chooses it) in Digit's `world`.
    pub world_from_frame: Isometry3<f64>,
}

/// How long a topic may be silent, in its periods, before it is stale (at least `STALE_MIN`).
const STALE_PERIODS: f64 = 3.0;
const STALE_MIN: Duration = Duration::from_millis(500);

/// The shortest and longest wait before connecting again.
const BACKOFF: [Duration; 2] = [Duration::from_millis(250), Duration::from_secs(2)];

/// When each cloud topic last delivered, and its period (a running mean of the gaps).
#[derive(Debug, Default)]
struct Pace(BTreeMap<String, (Instant, Option<f64>)>);

impl Pace {
    fn beat(&mut self, topic: &str, now: Instant) {
        match self.0.get_mut(topic) {
            Some((last, period)) => {
                let gap = now.duration_since(*last).as_secs_f64();
                *period = Some(period.map_or(gap, |p| 0.8 * p + 0.2 * gap));
                *last = now;
            }
            None => {
                self.0.insert(topic.to_string(), (now, None));
            }
        }
    }

    /// The longest silence past its bound: the topic and for how long.
    fn stale(&self, now: Instant) -> Option<(&str, f64)> {
        self.0
            .iter()
            .filter_map(|(t, (last, period))| {
                let bound = period
                    .map_or(STALE_MIN, |p| Duration::from_secs_f64(STALE_PERIODS * p))
                    .max(STALE_MIN);
                let silent = now.duration_since(*last);
                (silent > bound).then_some((t.as_str(), silent.as_secs_f64()))
            })
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }
}

/// Waits before connecting again after `e`, the `attempt`th time (doubling from `BACKOFF[0]`
/// up to `BACKOFF[1]`), saying so and telling `health`; false when `stop` came meanwhile.
async fn back_off(
    e: &impl std::fmt::Display,
    attempt: u32,
    health: &tokio::sync::watch::Sender<Health>,
    stop: &mut tokio::sync::watch::Receiver<bool>,
) -> bool {
    let wait = (BACKOFF[0] * 2u32.saturating_pow(attempt - 1)).min(BACKOFF[1]);
    tracing::warn!("{e}; connecting again in {:.2} s", wait.as_secs_f64());
    let _ = health.send(Health::Restarting { attempt });
    tokio::select! {
        () = tokio::time::sleep(wait) => true,
        _ = stop.wait_for(|v| *v) => false,
    }
}

/// Every 50 ms, the clouds' pace into `health` (live, or stale naming the silence), for ever:
/// told only when it changes, or while stale. Before the first cloud (or since the server
/// came back) the state stands.
async fn watch_pace(pace: &std::sync::Mutex<Pace>, health: &tokio::sync::watch::Sender<Health>) {
    let mut iv = tokio::time::interval(Duration::from_millis(50));
    loop {
        iv.tick().await;
        let state = {
            let Ok(p) = pace.lock() else { continue };
            if p.0.is_empty() {
                continue;
            }
            match p.stale(Instant::now()) {
                Some((topic, silent_s)) => {
                    tracing::debug!("{topic} silent for {silent_s:.1} s");
                    Health::Stale { silent_s }
                }
                None => Health::Live,
            }
        };
        health.send_if_modified(|h| {
            let changed = std::mem::discriminant(h) != std::mem::discriminant(&state)
                || matches!(state, Health::Stale { .. });
            *h = state;
            changed
        });
    }
}

/// Reads clouds from the Foxglove server of `src` into `queue` as frames in Digit's `world`
/// until `stop` turns true; `seen(topic, None)` is told of each cloud as it comes, and
/// `seen(topic, Some(kind))` before it is queued. `health` says whether clouds flow: stale when a topic that delivered is silent for 3
/// of its periods (at least 0.5 s), restarting while the server is away (it is connected
/// again with backoff), stopped at the end. The session's figures at the end.
pub async fn stream_foxglove(
    src: &FoxgloveLive,
    cfg: &pipeline::Config,
    queue: &FrameQueue,
    mut seen: impl FnMut(&str, Option<SensorKind>),
    health: &tokio::sync::watch::Sender<Health>,
    mut stop: tokio::sync::watch::Receiver<bool>,
) -> RosFigures {
    let mut clouds = Clouds::new(&src.url, cfg);
    let pace = std::sync::Mutex::new(Pace::default());
    let mut counts = foxglove_ws::Counts::default();
    let mut seq = 0u64;
    let mut attempt = 0u32;
    let mut server = None;
    loop {
        let mut session = Session::new(wanted(&src.topics));
        let mut stopped = stop.clone();
        let run = foxglove_ws::run(
            &src.url,
            &mut session,
            |m| {
                let now = Instant::now();
                let received = tokio::time::Instant::now();
                if m.channel.schema_name != foxglove_ws::TF {
                    seen(&m.channel.topic, None);
                    if let Ok(mut p) = pace.lock() {
                        p.beat(&m.channel.topic, now);
                    }
                }
                clouds.on_message(m);
                while let Some(o) = clouds.out.pop_front() {
                    // Each frame clears the footprint where its base stands.
                    let Out::Cloud(r) = o else { continue };
                    seen(&r.topic, Some(r.kind));
                    queue.push(r.stream_frame(cfg, &src.world_from_frame, seq, received));
                    seq += 1;
                }
            },
            async move {
                let _ = stopped.wait_for(|v| *v).await;
            },
        );
        let ended = tokio::select! {
            r = run => r,
            () = watch_pace(&pace, health) => Ok(()),
        };
        counts.absorb(&session.counts);
        server = session.server_name.clone().or(server);
        match ended {
            Ok(()) => break,
            Err(e) => {
                if *stop.borrow() {
                    break;
                }
                attempt += 1;
                clouds.figures.error = Some(e.to_string());
                clouds.figures.reconnects = attempt;
                // No clouds while it is away: what the pace knew starts again.
                if let Ok(mut p) = pace.lock() {
                    p.0.clear();
                }
                if !back_off(&e, attempt, health, &mut stop).await {
                    break;
                }
            }
        }
    }
    let _ = health.send(Health::Stopped);
    let mut figures = clouds.figures;
    figures.server = server;
    figures.protocol = counts;
    figures
}
