//! One perception stream, live: started over the API, read from its TCP port, paced, watched
//! and restarted, its frames checked and handed to the map through a queue bounded in bytes.
//!
//! * Pacing: `request` flow control when a rate is configured (one frame asked for per
//!   period, at most two outstanding), else `framerate` (the frames received reported once a
//!   second).
//! * The matrix layout is the manual's ([`Layout::DOCUMENTED`]: each inner array a column)
//!   unless the config pins the other, applied to both matrices. Every frame is checked: one
//!   whose `T-base-to-stream` reads as the other layout (its offset from the pelvis, never
//!   zero, in the wrong place), or whose matrices are not rigid, is refused and counted, never
//!   the stream.
//! * The headers' clock and losses ([`HeaderClock`]): the stamps' unit checked against the
//!   local clock, `timestamp-utc`'s offset, the robot's `count` gaps.
//! * A stream silent for 3 of its periods (at least 0.5 s) is stale and says so; a cut stream
//!   (its TCP connection closed or failed) is started again, on a new port, with backoff.
//! * On the way out the stream is stopped (`perception-stream-stop`); the websocket that
//!   started it stays open (it is the caller's).

use std::collections::VecDeque;
use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use nalgebra::Isometry3;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::sync::{Notify, watch};
use tokio::time::Instant;

use super::decoder::{Counts, DecodeError, FrameDecoder, Limits};
use super::header::{Format, Layout, NotRigid};
use super::points::{Cloud, Motion, PointCounts, PointFilter, cloud};
use super::stamps::{HeaderClock, StampUnit};
use crate::client::{Client, ClientError};
use crate::protocol::{Event, FlowControl, Request};

/// One stream's settings.
#[derive(Debug, Clone)]
pub struct StreamConfig {
    /// The stream's name (`upper-velodyne-vlp16/depth/points`).
    pub name: String,
    /// Frames per second to ask for (`request` flow control); `None`: `framerate`.
    pub rate_hz: Option<f64>,
    /// The period the stream is expected at when no rate is asked for (for staleness).
    pub expected_period_s: f64,
    /// The matrix layout ([`Layout::DOCUMENTED`] unless pinned otherwise).
    pub layout: Layout,
    pub filter: PointFilter,
    pub limits: Limits,
    /// The first wait before a restart; doubled each time, up to `max_backoff`.
    pub backoff: Duration,
    pub max_backoff: Duration,
    /// How long a start or a connection to the port may take.
    pub connect_timeout: Duration,
}

impl StreamConfig {
    pub fn new(name: &str) -> Self {
        StreamConfig {
            name: name.to_string(),
            rate_hz: None,
            expected_period_s: 0.1,
            layout: Layout::DOCUMENTED,
            filter: PointFilter::default(),
            limits: Limits::default(),
            backoff: Duration::from_millis(200),
            max_backoff: Duration::from_secs(5),
            connect_timeout: Duration::from_secs(3),
        }
    }

    /// The period frames should come at.
    pub fn period_s(&self) -> f64 {
        self.rate_hz.map_or(self.expected_period_s, |r| 1.0 / r)
    }

    /// How long a stream may be silent before it is stale: 3 periods, at least 0.5 s.
    pub fn stale_after(&self) -> Duration {
        Duration::from_secs_f64((3.0 * self.period_s()).max(0.5))
    }

    pub fn check(&self) -> Result<(), StreamError> {
        let bad = |why: &str| Err(StreamError::Config(why.to_string()));
        if self.name.trim().is_empty() {
            return bad("a stream needs a name");
        }
        if let Some(r) = self.rate_hz
            && !(r > 0.0 && r <= 100.0)
        {
            return bad("the rate must be above 0 and at most 100 Hz");
        }
        if !(self.expected_period_s > 0.0 && self.expected_period_s.is_finite()) {
            return bad("the expected period must be positive");
        }
        Ok(())
    }
}

/// A frame ready for the map: its points in the sensor frame and both transforms.
#[derive(Debug, Clone)]
pub struct StreamFrame {
    pub stream: Arc<str>,
    /// Counts the stream's frames handed out, from 0.
    pub seq: u64,
    pub received: Instant,
    /// `timestamp-mono` (s), if sent.
    pub timestamp_mono: Option<f64>,
    pub format: Format,
    pub base_from_sensor: Isometry3<f64>,
    pub world_from_base: Isometry3<f64>,
    pub cloud: Cloud,
}

impl StreamFrame {
    /// What the frame holds in the queue.
    pub fn bytes(&self) -> usize {
        self.cloud.points.len() * 12 + 256
    }
}

/// The stream's figures, for the report.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct StreamStats {
    pub decode: Counts,
    pub points: PointCounts,
    /// Frames whose matrices were not rigid in the stream's layout.
    pub not_rigid: u64,
    /// The last such matrix, named.
    pub last_not_rigid: Option<String>,
    /// Image frames (listed streams may be images; they are not mapped).
    pub images: u64,
    /// Frames the map was too slow for (dropped from the queue, oldest first).
    pub dropped_slow: u64,
    pub restarts: u64,
    /// Times the stream went stale.
    pub stale: u64,
    pub layout: Option<Layout>,
    /// Frames whose `T-base-to-stream` read as the other layout (refused).
    pub layout_mismatch: u64,
    /// Frames the robot's `count` skipped (dropped before they were sent).
    pub dropped_by_robot: u64,
    /// The stamps' unit, once 20 frames have told it.
    pub stamps: Option<StampUnit>,
    /// `timestamp-utc` minus the local wall clock, on average (s).
    pub utc_offset_s: Option<f64>,
    /// Frames read (every decoded frame, images and refused ones included), their data bytes
    /// and the points their headers announced.
    pub frames_read: u64,
    pub data_bytes: u64,
    pub points_announced: u64,
    /// The format of the last frame read.
    pub format: Option<Format>,
    /// Header fields beyond those the manual, Agility's example and lab clients name (at
    /// most 32 kept).
    pub unexpected_fields: std::collections::BTreeSet<String>,
}

/// The header fields a frame is known to carry.
const KNOWN_FIELDS: [&str; 13] = [
    "format",
    "size",
    "width",
    "height",
    "T-base-to-stream",
    "T-device-to-stream",
    "T-world-to-base",
    "timestamp-mono",
    "timestamp-utc",
    "count",
    "camera-matrix",
    "distortion-coefficients",
    "pixel-to-depth-scale",
];

/// What a stream is doing, for whoever must stop the robot when it is blind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    Starting,
    Live,
    /// No frame for this long.
    Stale {
        silent_s: f64,
    },
    /// Cut; started again after the backoff.
    Restarting {
        attempt: u32,
    },
    Stopped,
}

/// Why a stream ended.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    #[error("stream settings: {0}")]
    Config(String),
    #[error("`{stream}` is an image stream ({format}); only point clouds are mapped")]
    Image {
        stream: String,
        format: &'static str,
    },
    #[error("`{stream}` is not among the robot's streams ({available})")]
    Unknown { stream: String, available: String },
    #[error("starting `{stream}`: {source}")]
    Start {
        stream: String,
        #[source]
        source: ClientError,
    },
    #[error("starting `{stream}`: the robot answered {kind}, not perception-stream-response")]
    Reply { stream: String, kind: String },
}

/// Frames from the streams to the map, bounded in bytes: a slow consumer loses the oldest.
#[derive(Debug)]
pub struct FrameQueue {
    inner: Mutex<(VecDeque<StreamFrame>, usize)>,
    cap_bytes: usize,
    ready: Notify,
}

impl FrameQueue {
    pub fn new(cap_bytes: usize) -> Arc<Self> {
        Arc::new(FrameQueue {
            inner: Mutex::new((VecDeque::new(), 0)),
            cap_bytes,
            ready: Notify::new(),
        })
    }

    /// Adds a frame; the number of older frames dropped to make room.
    pub fn push(&self, f: StreamFrame) -> u64 {
        let mut dropped = 0;
        if let Ok(mut q) = self.inner.lock() {
            let b = f.bytes();
            while q.1 + b > self.cap_bytes {
                let Some(old) = q.0.pop_front() else { break };
                q.1 -= old.bytes();
                dropped += 1;
            }
            q.1 += b;
            q.0.push_back(f);
        }
        self.ready.notify_one();
        dropped
    }

    /// The oldest frame, if any.
    pub fn try_pop(&self) -> Option<StreamFrame> {
        let mut q = self.inner.lock().ok()?;
        let f = q.0.pop_front()?;
        q.1 -= f.bytes();
        Some(f)
    }

    /// The oldest frame, waiting for one.
    pub async fn pop(&self) -> StreamFrame {
        loop {
            if let Some(f) = self.try_pop() {
                return f;
            }
            self.ready.notified().await;
        }
    }

    pub fn len(&self) -> usize {
        self.inner.lock().map_or(0, |q| q.0.len())
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The stream's layout and motion memory, frame to frame: turns raw frames into map frames.
#[derive(Debug)]
pub struct FrameReader {
    stream: Arc<str>,
    layout: Layout,
    filter: PointFilter,
    /// The last frame's base pose and stamp (for de-skew).
    last: Option<(Isometry3<f64>, f64)>,
    seq: u64,
    clock: HeaderClock,
    /// When the reader began (the local clock's origin for the stamps' check).
    origin: Instant,
    pub stats: StreamStats,
}

impl FrameReader {
    pub fn new(cfg: &StreamConfig) -> Self {
        FrameReader {
            stream: Arc::from(cfg.name.as_str()),
            layout: cfg.layout,
            filter: cfg.filter,
            last: None,
            seq: 0,
            clock: HeaderClock::default(),
            origin: Instant::now(),
            stats: StreamStats {
                layout: Some(cfg.layout),
                ..Default::default()
            },
        }
    }

    /// A decoded frame as a map frame; `None` (counted) when it cannot be used.
    pub fn read(&mut self, raw: &super::RawFrame, received: Instant) -> Option<StreamFrame> {
        let h = &raw.header;
        self.watch_clock(h, received);
        self.stats.frames_read += 1;
        self.stats.data_bytes += raw.data.len() as u64;
        self.stats.points_announced += h.size.unwrap_or(0) as u64;
        self.stats.format = Some(h.format);
        for k in h.fields.keys() {
            if !KNOWN_FIELDS.contains(&k.as_str()) && self.stats.unexpected_fields.len() < 32 {
                self.stats.unexpected_fields.insert(k.clone());
            }
        }
        if !h.format.is_cloud() {
            self.stats.images += 1;
            return None;
        }
        let layout = self.layout;
        if let Some(seen) = Layout::detect(&h.base_from_sensor)
            && seen != layout
        {
            self.stats.layout_mismatch += 1;
            return self.not_rigid(
                "T-base-to-stream",
                NotRigid {
                    layout,
                    why: format!(
                        "its offset from the pelvis stands where the {seen} layout puts it (the \
                         manual's is {}; pin --stream-layout if this robot writes {seen})",
                        Layout::DOCUMENTED
                    ),
                },
            );
        }
        let rigid = |m| layout.rigid(m);
        let (base_from_sensor, world_from_base) =
            match (rigid(&h.base_from_sensor), rigid(&h.world_from_base)) {
                (Ok(s), Ok(w)) => (s, w),
                (Err(e), _) => return self.not_rigid("T-base-to-stream", e),
                (_, Err(e)) => return self.not_rigid("T-world-to-base", e),
            };
        let motion = match (self.last, h.timestamp_mono) {
            (Some((prev, t0)), Some(t1)) => Motion::between(&prev, &world_from_base, t1 - t0),
            _ => None,
        };
        if let Some(t) = h.timestamp_mono {
            self.last = Some((world_from_base, t));
        }
        let cloud = cloud(raw, &base_from_sensor, &self.filter, motion.as_ref());
        self.stats.points.add(&cloud.counts);
        let seq = self.seq;
        self.seq += 1;
        Some(StreamFrame {
            stream: self.stream.clone(),
            seq,
            received,
            timestamp_mono: h.timestamp_mono,
            format: h.format,
            base_from_sensor,
            world_from_base,
            cloud,
        })
    }

    /// The header's stamps and counter against the local clock: the unit named once, the
    /// robot's drops and the UTC offset counted.
    fn watch_clock(&mut self, h: &super::FrameHeader, received: Instant) {
        let local_s = received
            .saturating_duration_since(self.origin)
            .as_secs_f64();
        let utc_now = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0.0, |d| d.as_secs_f64());
        if let Some(unit) =
            self.clock
                .frame(h.timestamp_mono, h.timestamp_utc, h.count, local_s, utc_now)
        {
            match unit {
                StampUnit::Seconds { .. } => {
                    tracing::debug!("{}: timestamp-mono is {unit}", self.stream)
                }
                _ => tracing::warn!(
                    "{}: {unit}; its frames are timed by it as if it were seconds",
                    self.stream
                ),
            }
            self.stats.stamps = Some(unit);
        }
        self.stats.dropped_by_robot = self.clock.dropped_by_robot;
        self.stats.utc_offset_s = self.clock.utc_offset_s();
    }

    fn not_rigid(&mut self, which: &str, e: NotRigid) -> Option<StreamFrame> {
        self.stats.not_rigid += 1;
        let what = format!("{which}: {e}");
        if self.stats.not_rigid == 1 || self.stats.not_rigid.is_power_of_two() {
            tracing::warn!(
                "{}: frame refused ({} so far), {what}",
                self.stream,
                self.stats.not_rigid
            );
        }
        self.stats.last_not_rigid = Some(what);
        None
    }
}

/// Starts `cfg.name` on the robot: the port its frames are served on. A stream the robot says
/// is running already ("Duplicate stream") is stopped and started again, once.
pub async fn start(client: &Client, cfg: &StreamConfig) -> Result<u16, StreamError> {
    let flow_control = if cfg.rate_hz.is_some() {
        FlowControl::Request
    } else {
        FlowControl::Framerate
    };
    let req = Request::PerceptionStreamStart {
        stream: cfg.name.clone(),
        flow_control,
    };
    let start_err = |source| StreamError::Start {
        stream: cfg.name.clone(),
        source,
    };
    let reply = match client.request(&req).await {
        Err(ClientError::Robot { info, .. }) if info.to_lowercase().contains("duplicate") => {
            tracing::warn!(
                "{}: running already ({info}); stopping it and starting again",
                cfg.name
            );
            stop_stream(client, &cfg.name).await;
            client.request(&req).await.map_err(start_err)?
        }
        r => r.map_err(start_err)?,
    };
    match Event::read(&reply) {
        Event::PerceptionStreamResponse { port } => Ok(port),
        _ => Err(StreamError::Reply {
            stream: cfg.name.clone(),
            kind: reply.kind,
        }),
    }
}

/// Checks `names` against the robot's list: each must be offered and be a point cloud (by
/// its name: `.../points`); image streams are refused.
pub async fn check_streams(client: &Client, names: &[String]) -> Result<Vec<String>, StreamError> {
    let reply = client
        .request(&Request::GetPerceptionStreams)
        .await
        .map_err(|source| StreamError::Start {
            stream: names.join(", "),
            source,
        })?;
    let available = match Event::read(&reply) {
        Event::PerceptionStreams { available, .. } => available,
        _ => {
            return Err(StreamError::Reply {
                stream: names.join(", "),
                kind: reply.kind,
            });
        }
    };
    for n in names {
        if !available.iter().any(|a| a == n) {
            return Err(StreamError::Unknown {
                stream: n.clone(),
                available: available.join(", "),
            });
        }
        if n.contains("/image") || n.contains("/color") {
            return Err(StreamError::Image {
                stream: n.clone(),
                format: "an image",
            });
        }
    }
    Ok(available)
}

/// Runs one stream until `stop`: starts it, reads and paces it, restarts it when cut, and
/// stops it on the way out. Frames go to `queue`; `health` says what the stream is doing;
/// the figures are returned.
pub async fn run(
    client: &Client,
    host: &str,
    cfg: &StreamConfig,
    queue: &FrameQueue,
    health: &watch::Sender<Health>,
    stop: impl Future<Output = ()>,
) -> Result<StreamStats, StreamError> {
    cfg.check()?;
    let mut reader = FrameReader::new(cfg);
    let mut decode_total = Counts::default();
    let mut attempt = 0u32;
    let mut backoff = cfg.backoff;
    tokio::pin!(stop);
    let ended = loop {
        let _ = health.send(Health::Starting);
        let port = tokio::select! {
            p = tokio::time::timeout(cfg.connect_timeout, start(client, cfg)) => p,
            () = &mut stop => break Ok(()),
        };
        let tcp = match port {
            Ok(Ok(port)) => {
                tokio::time::timeout(
                    cfg.connect_timeout,
                    tokio::net::TcpStream::connect((host, port)),
                )
                .await
            }
            // The first start must work; a restart that fails is tried again.
            Ok(Err(e)) if attempt == 0 => break Err(e),
            Ok(Err(e)) => {
                tracing::warn!("{}: {e}", cfg.name);
                Ok(Err(std::io::Error::other(e.to_string())))
            }
            Err(_) => Ok(Err(std::io::Error::other("no answer to the start"))),
        };
        let cut = match tcp {
            Ok(Ok(tcp)) => {
                backoff = cfg.backoff;
                let r = read(tcp, cfg, &mut reader, queue, health, &mut stop).await;
                decode_total = add_counts(&decode_total, &r.counts);
                if r.stopped {
                    break Ok(());
                }
                r.why
            }
            Ok(Err(e)) => e.to_string(),
            Err(_) => "the port did not accept within the timeout".into(),
        };
        attempt += 1;
        reader.stats.restarts += 1;
        tracing::warn!(
            "{}: cut ({cut}); starting it again in {:.1} s (restart {attempt})",
            cfg.name,
            backoff.as_secs_f64()
        );
        let _ = health.send(Health::Restarting { attempt });
        tokio::select! {
            () = tokio::time::sleep(backoff) => {}
            () = &mut stop => break Ok(()),
        }
        backoff = (backoff * 2).min(cfg.max_backoff);
    };
    stop_stream(client, &cfg.name).await;
    let _ = health.send(Health::Stopped);
    ended?;
    reader.stats.decode = decode_total;
    Ok(reader.stats)
}

/// Sends `perception-stream-stop` and waits briefly for an answer (the robot may send none).
async fn stop_stream(client: &Client, name: &str) {
    let stop = Request::PerceptionStreamStop {
        stream: name.to_string(),
    };
    if let Ok((refnum, mut rx)) = client.send(&stop) {
        let _ = tokio::time::timeout(Duration::from_millis(300), rx.recv()).await;
        client.forget(refnum);
    }
}

fn add_counts(a: &Counts, b: &Counts) -> Counts {
    Counts {
        frames: a.frames + b.frames,
        torn: a.torn + b.torn,
        oversize: a.oversize + b.oversize,
        bad_headers: a.bad_headers + b.bad_headers,
        skipped_bytes: a.skipped_bytes + b.skipped_bytes,
    }
}

/// How a connection's reading ended.
struct ReadEnd {
    counts: Counts,
    stopped: bool,
    why: String,
}

/// Reads one connection of the stream until it is cut or `stop` resolves.
async fn read(
    mut tcp: tokio::net::TcpStream,
    cfg: &StreamConfig,
    reader: &mut FrameReader,
    queue: &FrameQueue,
    health: &watch::Sender<Health>,
    stop: &mut std::pin::Pin<&mut impl Future<Output = ()>>,
) -> ReadEnd {
    let mut decoder = FrameDecoder::new(cfg.limits);
    let mut buf = vec![0u8; 64 * 1024];
    let period = Duration::from_secs_f64(cfg.period_s());
    let mut pace = tokio::time::interval(match cfg.rate_hz {
        Some(_) => period,
        None => Duration::from_secs(1),
    });
    pace.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let stale_after = cfg.stale_after();
    let mut last_frame = Instant::now();
    let mut stale = false;
    let mut outstanding = 0u32;
    let mut this_second = 0u32;
    let end = |decoder: &FrameDecoder, stopped, why: String| ReadEnd {
        counts: decoder.counts().clone(),
        stopped,
        why,
    };
    loop {
        tokio::select! {
            () = &mut *stop => return end(&decoder, true, String::new()),
            r = tcp.read(&mut buf) => {
                let n = match r {
                    Ok(0) => return end(&decoder, false, "the robot closed the port".into()),
                    Ok(n) => n,
                    Err(e) => return end(&decoder, false, e.to_string()),
                };
                decoder.push(&buf[..n]);
                while let Some(f) = decoder.next_frame() {
                    match f {
                        Ok(raw) => {
                            outstanding = outstanding.saturating_sub(1);
                            this_second += 1;
                            last_frame = Instant::now();
                            if stale {
                                stale = false;
                                tracing::info!("{}: frames again", cfg.name);
                            }
                            let _ = health.send(Health::Live);
                            if let Some(frame) = reader.read(&raw, last_frame) {
                                reader.stats.dropped_slow += queue.push(frame);
                            }
                        }
                        Err(e @ (DecodeError::Torn { .. } | DecodeError::Oversize { .. })) => {
                            tracing::warn!("{}: {e}", cfg.name);
                        }
                        Err(e) => tracing::debug!("{}: {e}", cfg.name),
                    }
                }
            }
            _ = pace.tick() => {
                let byte = match cfg.rate_hz {
                    // One frame asked for per period, at most two outstanding.
                    Some(_) if outstanding < 2 => {
                        outstanding += 1;
                        Some(1u8)
                    }
                    Some(_) => None,
                    None => Some(std::mem::take(&mut this_second).min(255) as u8),
                };
                if let Some(b) = byte
                    && let Err(e) = tcp.write_all(&[b]).await
                {
                    return end(&decoder, false, e.to_string());
                }
                if stale {
                    let silent = last_frame.elapsed().as_secs_f64();
                    let _ = health.send(Health::Stale { silent_s: silent });
                }
            }
            () = tokio::time::sleep_until(last_frame + stale_after), if !stale => {
                stale = true;
                reader.stats.stale += 1;
                let silent = last_frame.elapsed().as_secs_f64();
                tracing::warn!(
                    "{}: stale, no frame for {silent:.1} s (3 periods, at least 0.5 s)",
                    cfg.name
                );
                let _ = health.send(Health::Stale { silent_s: silent });
                // Requests the robot may have lost are asked again.
                outstanding = 0;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(seq: u64, points: usize) -> StreamFrame {
        StreamFrame {
            stream: Arc::from("s"),
            seq,
            received: Instant::now(),
            timestamp_mono: None,
            format: Format::Xyz,
            base_from_sensor: Isometry3::identity(),
            world_from_base: Isometry3::identity(),
            cloud: Cloud {
                points: vec![[1.0, 0.0, 0.0]; points],
                counts: PointCounts::default(),
            },
        }
    }

    /// A slow consumer loses the oldest frames, counted, and the queue stays within its bytes.
    #[test]
    fn the_queue_is_bounded_in_bytes_and_drops_the_oldest() {
        let one = frame(0, 1000).bytes();
        let q = FrameQueue::new(3 * one);
        let dropped: u64 = (0..10).map(|k| q.push(frame(k, 1000))).sum();
        assert_eq!(dropped, 7);
        let left: Vec<u64> = std::iter::from_fn(|| q.try_pop()).map(|f| f.seq).collect();
        assert_eq!(left, [7, 8, 9]);
        // A frame larger than the whole bound is still taken (alone).
        assert_eq!(q.push(frame(10, 1)), 0);
        assert_eq!(q.push(frame(11, 10_000)), 1);
        assert_eq!(q.len(), 1);
    }

    /// A frame whose sensor transform is written in `layout`.
    fn frame_in(layout: Layout, base_from_sensor: &Isometry3<f64>) -> super::super::RawFrame {
        let m = crate::perception::header::matrix_json(&layout.write(base_from_sensor));
        let id = crate::perception::header::matrix_json(&nalgebra::Matrix4::identity());
        let text = serde_json::to_vec(&serde_json::json!(["perception-stream-frame", {
            "format": "XYZ", "size": 1, "T-base-to-stream": m, "T-world-to-base": id}]))
        .unwrap();
        super::super::RawFrame {
            header: super::super::FrameHeader::parse(&text).unwrap(),
            data: [1.0f32, 0.0, 0.0]
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect(),
        }
    }

    /// The manual's layout is the default; a frame whose offset from the pelvis stands where
    /// the other layout puts it is refused and counted (the stream goes on), and a frame that
    /// cannot tell (a sensor at the pelvis itself) is read in the stream's layout.
    #[test]
    fn the_documented_layout_is_read_and_a_frame_in_the_other_is_refused() {
        let lidar = Isometry3::translation(0.05, 0.0, 0.45);
        let mut reader = FrameReader::new(&StreamConfig::new("s"));
        assert_eq!(reader.stats.layout, Some(Layout::DOCUMENTED));
        let ok = reader
            .read(&frame_in(Layout::DOCUMENTED, &lidar), Instant::now())
            .unwrap();
        assert!((ok.base_from_sensor.translation.vector - lidar.translation.vector).norm() < 1e-12);
        assert!(
            reader
                .read(&frame_in(Layout::ColumnVector, &lidar), Instant::now())
                .is_none()
        );
        assert_eq!(
            (reader.stats.layout_mismatch, reader.stats.not_rigid),
            (1, 1)
        );
        assert!(
            reader
                .stats
                .last_not_rigid
                .as_ref()
                .unwrap()
                .contains("where the column-vector layout puts it")
        );
        assert!(
            reader
                .read(
                    &frame_in(Layout::ColumnVector, &Isometry3::identity()),
                    Instant::now()
                )
                .is_some()
        );
        // Pinned to the other layout, it is the documented one that is refused.
        let mut cfg = StreamConfig::new("s");
        cfg.layout = Layout::ColumnVector;
        let mut reader = FrameReader::new(&cfg);
        assert!(
            reader
                .read(&frame_in(Layout::ColumnVector, &lidar), Instant::now())
                .is_some()
        );
        assert!(
            reader
                .read(&frame_in(Layout::DOCUMENTED, &lidar), Instant::now())
                .is_none()
        );
    }

    #[test]
    fn staleness_is_three_periods_at_least_half_a_second() {
        let mut c = StreamConfig::new("s");
        assert_eq!(c.stale_after(), Duration::from_millis(500));
        c.rate_hz = Some(2.0);
        assert_eq!(c.stale_after(), Duration::from_millis(1500));
        c.rate_hz = Some(0.0);
        assert!(c.check().is_err());
    }
}
