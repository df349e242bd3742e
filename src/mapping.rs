//! Live mapping from the robot's perception streams: every stream read and paced on its own,
//! their frames through one bounded queue into one [`LiveMap`] in Digit's `world`, until a
//! stop future resolves. Never asks for the privilege, never commands motion.

use std::future::Future;
use std::time::Duration;

use digit_bridge::client::Client;
use digit_bridge::perception::stream::{self, check_streams};
use digit_bridge::perception::{
    FrameQueue, Health, PointFilter, StreamConfig, StreamError, StreamFrame, StreamStats,
};
use futures_util::future::join_all;
use pipeline::ingest::SensorKind;
use pipeline::live::{LiveFrame, LiveMap, SessionRecorder};

/// The queue from the streams to the map, in bytes: about two seconds of every stream.
pub const QUEUE_BYTES: usize = 64 << 20;

/// A stream's kind from its name: Digit's LiDAR is a Velodyne; the rest are depth cameras.
pub fn kind_of(stream: &str) -> SensorKind {
    if stream.contains("velodyne") || stream.contains("lidar") {
        SensorKind::Lidar
    } else {
        SensorKind::Depth
    }
}

/// What a live map keeps of a sensor's points: those within `CLEARING_REACH` times its
/// marking range from the config's `[ingest]` (beyond the marking range a point marks nothing,
/// but its beam clears up to it: `GridConfig::forget`), and nothing inside the robot's body
/// (the downward camera sees Digit's legs).
pub fn point_filter(cfg: &pipeline::Config, kind: SensorKind) -> PointFilter {
    PointFilter {
        max_range_m: CLEARING_REACH
            * match kind {
                SensorKind::Lidar => cfg.ingest.lidar_max_range_m,
                SensorKind::Depth => cfg.ingest.depth_max_range_m,
            },
        ..PointFilter::default()
    }
}

/// Points this many times farther than their marking range are dropped (counted out of range):
/// a depth camera's farthest returns are its noisiest.
pub const CLEARING_REACH: f64 = 3.0;

/// The settings of each stream to map: the names asked for, or every point stream the robot
/// offers; their ranges from the config's `[ingest]`.
pub async fn streams_to_map(
    client: &Client,
    asked: &[String],
    cfg: &pipeline::Config,
) -> Result<Vec<StreamConfig>, StreamError> {
    let names: Vec<String> = if asked.is_empty() {
        let offered = check_streams(client, &[]).await?;
        offered
            .into_iter()
            .filter(|n| n.ends_with("/points"))
            .collect()
    } else {
        check_streams(client, asked).await?;
        asked.to_vec()
    };
    Ok(names
        .iter()
        .map(|n| {
            let mut s = StreamConfig::new(n);
            s.filter = point_filter(cfg, kind_of(n));
            s
        })
        .collect())
}

/// A stream's figures at the end of a session.
#[derive(Debug, Clone, serde::Serialize)]
pub struct StreamReport {
    pub stream: String,
    pub kind: SensorKind,
    /// Frames the map took.
    pub mapped: u64,
    /// Median and worst time from a frame's receipt to its place in the map (ms).
    pub latency_ms_median: Option<f64>,
    pub latency_ms_max: Option<f64>,
    pub stats: Option<StreamStats>,
    /// Why the stream ended early, if it did.
    pub error: Option<String>,
}

impl StreamReport {
    /// A Digit stream's figures from the latencies of the frames the map took (ms) and how its
    /// run ended.
    pub fn of_stream(
        latencies_ms: Vec<f64>,
        stream: String,
        run: Result<StreamStats, StreamError>,
    ) -> Self {
        let kind = kind_of(&stream);
        match run {
            Ok(s) => Self::new(latencies_ms, stream, kind, Some(s), None),
            Err(e) => Self::new(latencies_ms, stream, kind, None, Some(e.to_string())),
        }
    }

    /// A stream's figures from the latencies of the frames the map took (ms), its reader's
    /// figures and why it ended early, if it did.
    pub fn new(
        mut latencies_ms: Vec<f64>,
        stream: String,
        kind: SensorKind,
        stats: Option<StreamStats>,
        error: Option<String>,
    ) -> Self {
        latencies_ms.sort_by(f64::total_cmp);
        StreamReport {
            kind,
            stream,
            mapped: latencies_ms.len() as u64,
            latency_ms_median: latencies_ms.get(latencies_ms.len() / 2).copied(),
            latency_ms_max: latencies_ms.last().copied(),
            stats,
            error,
        }
    }
}

/// The host a robot's stream ports are on: the one in its `ws://HOST:PORT`.
pub fn stream_host(robot_url: &str) -> String {
    robot_url
        .trim_start_matches("ws://")
        .rsplit_once(':')
        .map_or("127.0.0.1", |(h, _)| h)
        .trim_matches(|c| c == '[' || c == ']')
        .to_string()
}

/// Each stream as `name=kind`, for the session's metadata.
pub fn stream_kinds(streams: &[StreamConfig]) -> Vec<String> {
    streams
        .iter()
        .map(|s| {
            let kind = format!("{:?}", kind_of(&s.name)).to_lowercase();
            format!("{}={kind}", s.name)
        })
        .collect()
}

/// A session recording's metadata: the source, the seed, the config the live map used
/// (`LiveMap::config(cfg)`), the streams' kinds and the prior (`none` if there is none).
pub fn session_metadata(
    source: &str,
    seed: u64,
    cfg: &pipeline::Config,
    kinds: &[String],
    prior: &str,
) -> std::collections::BTreeMap<String, String> {
    std::collections::BTreeMap::from([
        ("robot".to_string(), source.to_string()),
        ("seed".to_string(), seed.to_string()),
        (
            "config".to_string(),
            LiveMap::config(cfg).to_commented_toml_for(None),
        ),
        ("streams".to_string(), kinds.join(",")),
        ("prior".to_string(), prior.to_string()),
    ])
}

/// What a session made.
#[derive(Debug)]
pub struct Session {
    pub map: LiveMap,
    pub streams: Vec<StreamReport>,
    /// The first failure to write the session recording (the map went on).
    pub record_error: Option<String>,
}

/// Maps from `streams` until `stop` resolves, recording every frame the map takes into
/// `record` if given; `each_second` sees the map once a second (a live view).
pub async fn map_live<W: std::io::Write + std::io::Seek>(
    client: &Client,
    host: &str,
    streams: &[StreamConfig],
    cfg: &pipeline::Config,
    stop: impl Future<Output = ()>,
    mut record: Option<&mut SessionRecorder<W>>,
    mut each_second: impl FnMut(&LiveMap),
) -> Session {
    let mut record_error = None;
    let queue = FrameQueue::new(QUEUE_BYTES);
    let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
    let runs = streams.iter().map(|s| {
        let (health, _) = tokio::sync::watch::channel(Health::Starting);
        let mut rx = stop_rx.clone();
        let queue = &queue;
        async move {
            let r = stream::run(client, host, s, queue, &health, async move {
                let _ = rx.wait_for(|v| *v).await;
            })
            .await;
            (s.name.clone(), r)
        }
    });
    let mut map = LiveMap::new(cfg);
    let mut latencies: Vec<Vec<f64>> = vec![Vec::new(); streams.len()];
    let mut take = |f: StreamFrame, map: &mut LiveMap| {
        let i = streams
            .iter()
            .position(|s| *s.name == *f.stream)
            .unwrap_or(0);
        if let Err(e) = take_frame(map, cfg, &f, kind_of(&f.stream), record.as_deref_mut()) {
            record_error.get_or_insert(e);
        }
        latencies[i].push(f.received.elapsed().as_secs_f64() * 1e3);
    };
    let all = join_all(runs);
    tokio::pin!(all);
    tokio::pin!(stop);
    let mut stopping = false;
    let mut second = tokio::time::interval(Duration::from_secs(1));
    second.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let results = loop {
        tokio::select! {
            f = queue.pop() => take(f, &mut map),
            _ = second.tick() => each_second(&map),
            () = &mut stop, if !stopping => {
                stopping = true;
                let _ = stop_tx.send(true);
            }
            r = &mut all => break r,
        }
    };
    // What came in before the streams stopped is mapped too.
    while let Some(f) = queue.try_pop() {
        take(f, &mut map);
    }
    let streams = results
        .into_iter()
        .enumerate()
        .map(|(i, (name, r))| StreamReport::of_stream(std::mem::take(&mut latencies[i]), name, r))
        .collect();
    Session {
        map,
        streams,
        record_error,
    }
}

/// Maps one frame, rounded and decimated once here so that the map and the recording take the
/// same points, and records it; the recording's error, if writing failed. Every live source (Digit's
/// streams, a Foxglove server) goes through here.
pub fn take<W: std::io::Write + std::io::Seek>(
    map: &mut LiveMap,
    cfg: &pipeline::Config,
    f: &LiveFrame<'_>,
    record: Option<&mut SessionRecorder<W>>,
) -> Result<(), String> {
    let rounded = pipeline::ingest::rounded(f.points, pipeline::live::point_step_m(cfg));
    let points =
        pipeline::ingest::for_the_grid(pipeline::live::depth_voxel_m(cfg), f.kind, &rounded);
    let frame = LiveFrame {
        points: &points,
        ..*f
    };
    if let Err(e) = map.add(&frame) {
        tracing::debug!("{}: {e}", f.stream);
    }
    match record {
        Some(r) => r
            .add(
                frame.stream,
                frame.kind,
                frame.stamp_ns,
                frame.points,
                &frame.world_from_base,
                &frame.base_from_sensor,
            )
            .map_err(|e| e.to_string()),
        None => Ok(()),
    }
}

/// [`take`] for a stream's frame, of the sensor `kind`.
pub fn take_frame<W: std::io::Write + std::io::Seek>(
    map: &mut LiveMap,
    cfg: &pipeline::Config,
    f: &StreamFrame,
    kind: SensorKind,
    record: Option<&mut SessionRecorder<W>>,
) -> Result<(), String> {
    let frame = LiveFrame {
        stream: &f.stream,
        kind,
        stamp_ns: f.timestamp_mono.map_or(0, |t| (t.max(0.0) * 1e9) as u64),
        points: &f.cloud.points,
        world_from_base: f.world_from_base,
        base_from_sensor: f.base_from_sensor,
    };
    take(map, cfg, &frame, record)
}

/// `cfg` for maps from Digit's perception streams: the floor lies Digit's pelvis height
/// under its base (`robot-frame: base`, the pelvis) unless `[ground] base_height_m` says
/// otherwise, so that a first frame that sees no floor cannot make a box top the floor; and
/// Digit's `world` is level, so each frame's floor is a level plane (`[ground] level_floor`).
pub fn for_digit_streams(cfg: &pipeline::Config) -> pipeline::Config {
    let mut cfg = cfg.clone();
    cfg.ground
        .base_height_m
        .get_or_insert(digit_bridge::mock::PELVIS_HEIGHT_M);
    cfg.ground.level_floor = true;
    cfg
}

/// Resolves after `secs` (or never, for `None`) or at Ctrl-C.
pub async fn for_seconds_or_ctrl_c(secs: Option<f64>) {
    let timer = async {
        match secs {
            Some(s) => tokio::time::sleep(Duration::from_secs_f64(s)).await,
            None => std::future::pending().await,
        }
    };
    tokio::select! {
        () = timer => {}
        _ = tokio::signal::ctrl_c() => {}
    }
}
