//! Stage one, first half: stream an MCAP recording and bring every point cloud into the
//! planning frame.
//!
//! The file is read front to back ([`records`]), so memory holds the current chunk, the
//! transform buffer and the clouds waiting for their transform, never the whole file. A file cut
//! short or with a corrupt chunk replays from what can be read, with one warning (or an error
//! with `strict`). Clouds come from `sensor_msgs/msg/PointCloud2` (`cdr`, XCDR1 or XCDR2, either
//! byte order), `sensor_msgs/PointCloud2` (`ros1`) and `foxglove.PointCloud` (`json`); poses
//! from `tf2_msgs/msg/TFMessage` (`cdr`), `tf2_msgs/TFMessage` / `tf/tfMessage` (`ros1`) and
//! `foxglove.FrameTransform(s)` (`json`) on `/tf` and `/tf_static`.
//!
//! # Frames
//! The planning frame is the config's (`--frame`), or else chosen once, at the first cloud,
//! as a user expects: `map` when the TF tree has it; else `odom`; else the root of the tree
//! that holds the cloud's frame. So that a `map` published a little after the first cloud is
//! not missed, the choice waits until the cloud's chain reaches `map`, or the transforms run a
//! second past the cloud, or the file ends. With no transform at all, clouds stay in their own
//! frames (with a warning); the ground stage then levels them by their fitted floor. The base
//! frame, whose trajectory clears the robot's footprint, is likewise the config's or
//! `base_link`, else `base_footprint`, else none (with one warning).
//!
//! A cloud waits until the transform buffer holds a sample at or after its stamp on every
//! moving link between its frame and the planning frame (or until the file ends), then is
//! transformed at its header stamp. A cloud whose transform is missing is skipped and counted,
//! never guessed.
//!
//! # Sensors
//! Each cloud topic is classified once as LiDAR or depth camera ([`sensor`]), which sets its
//! marking range (applied by the grid); points nearer than its `min_range_m` are dropped here.

pub(crate) mod decode;
mod records;
pub mod sensor;
pub mod tf;

use std::collections::{BTreeMap, VecDeque};
use std::io::Read;

use nalgebra::{Isometry3, Point3};

pub use decode::Kind;
pub use records::{Damage, MAX_RECORD_BYTES};
use records::{Fatal, Item};
pub use sensor::{SensorConfig, SensorInfo, SensorKind};
pub use tf::{TfError, TfTree};

#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("reading {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: not a readable MCAP file: {msg}")]
    Mcap { path: String, msg: String },
    #[error(
        "{path}: damaged at {damage} (with --strict a damaged file is refused; without it, what can be read is replayed)"
    )]
    Damaged { path: String, damage: Damage },
    #[error("{path}: no point-cloud topic{which}")]
    NoClouds { path: String, which: String },
    #[error("{path}: topic `{topic}` {why}")]
    Topic {
        path: String,
        topic: String,
        why: String,
    },
}

/// Ingest settings.
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct IngestConfig {
    /// The frame everything is brought into (`--frame`); unset: chosen from the TF tree.
    pub planning_frame: Option<String>,
    /// The robot's base frame (its trajectory clears the cells under its footprint); unset:
    /// `base_link`, else `base_footprint`.
    pub base_frame: Option<String>,
    /// Topics to read; empty: every point-cloud topic.
    pub topics: Vec<String>,
    /// How far a lookup may reach past the first or last transform sample.
    pub tf_tolerance_s: f64,
    /// Clouds held while they wait for their transform.
    pub max_pending_clouds: usize,
    /// Refuse a damaged file (cut short, corrupt chunk) instead of replaying what it holds.
    pub strict: bool,
    /// Marking and clearing range of LiDAR clouds.
    pub lidar_max_range_m: f64,
    /// Marking and clearing range of depth clouds (noise grows with range squared).
    pub depth_max_range_m: f64,
    /// Per-topic kind and ranges (`[[ingest.sensors]]`).
    pub sensors: Vec<SensorConfig>,
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig {
            planning_frame: None,
            base_frame: None,
            topics: Vec::new(),
            tf_tolerance_s: 0.05,
            max_pending_clouds: 32,
            strict: false,
            lidar_max_range_m: 12.0,
            depth_max_range_m: 3.5,
            sensors: Vec::new(),
        }
    }
}

/// Base frames tried, in order, when the config names none.
pub const BASE_FRAMES: [&str; 2] = ["base_link", "base_footprint"];

/// One cloud in the planning frame.
#[derive(Debug, Clone)]
pub struct SensorCloud {
    pub topic: String,
    /// Index of the message on its topic, from 0.
    pub index: usize,
    pub stamp_ns: u64,
    pub frame_id: String,
    /// Valid points beyond the sensor's `min_range_m`, in the planning frame (or the cloud's own
    /// frame when there is no TF).
    pub points: Vec<[f64; 3]>,
    /// The sensor's origin, in the same frame as the points.
    pub origin: [f64; 3],
    pub kind: SensorKind,
    /// Marking and clearing range, from the sensor in the horizontal plane.
    pub max_range_m: f64,
    /// False when the recording has no transforms and the cloud no pose of its own: points are
    /// in the cloud's own frame, whose z need not be up.
    pub has_tf: bool,
}

/// Counts over a whole recording.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct IngestStats {
    pub clouds: usize,
    pub points_in: usize,
    pub points_valid: usize,
    /// Points with a non-finite coordinate or one beyond 10 km, or all zero (no return).
    pub dropped_invalid: usize,
    /// Valid points nearer their sensor than its `min_range_m`.
    pub dropped_near: usize,
    pub skipped_no_tf: usize,
    pub skipped_undecodable: usize,
    pub tf_messages: usize,
    /// Most clouds held at once while waiting for their transforms.
    pub max_pending: usize,
    /// Messages read from the file (all topics).
    pub messages: usize,
}

/// The frames ingest chose, and why.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Frames {
    /// The planning frame every point is in.
    pub planning: String,
    pub planning_why: String,
    /// The base frame whose trajectory cleared the footprint, if any.
    pub base: Option<String>,
    /// Every frame the TF tree named.
    pub in_recording: Vec<String>,
}

/// What ingest learnt besides the clouds.
#[derive(Debug, Clone)]
pub struct IngestSummary {
    pub stats: IngestStats,
    pub tf: TfTree,
    pub frames: Frames,
    /// Per cloud topic: kind, why, ranges, counts.
    pub sensors: BTreeMap<String, SensorInfo>,
    /// Where the file was damaged (empty: read whole).
    pub damage: Vec<Damage>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub warnings: Vec<String>,
    /// `planning_from_base` along the recorded trajectory (empty without one).
    pub trajectory: Vec<(u64, Isometry3<f64>)>,
}

/// Reads the file, mapping what cannot be read at all to errors; one warning for damage.
fn read_all<R: Read>(
    r: R,
    path: &str,
    strict: bool,
    f: impl FnMut(Item<'_>),
) -> Result<records::Outcome, IngestError> {
    let out = records::stream(r, f).map_err(|e| match e {
        Fatal::Io(source) => IngestError::Io {
            path: path.to_string(),
            source,
        },
        Fatal::NotMcap(msg) => IngestError::Mcap {
            path: path.to_string(),
            msg,
        },
    })?;
    if let Some(first) = out.damage.first() {
        if strict {
            return Err(IngestError::Damaged {
                path: path.to_string(),
                damage: first.clone(),
            });
        }
        if out.messages == 0 {
            return Err(IngestError::Mcap {
                path: path.to_string(),
                msg: format!("nothing readable: damaged at {first}"),
            });
        }
    }
    Ok(out)
}

/// The one warning for a damaged file.
fn damage_warning(path: &str, out: &records::Outcome) -> Option<String> {
    let first = out.damage.first()?;
    let more = match out.damage.len() {
        1 => String::new(),
        n => format!(" and {} more place(s)", n - 1),
    };
    Some(format!(
        "{path}: damaged at {first}{more}; replaying the {} message(s) that could be read (--strict refuses such a file)",
        out.messages
    ))
}

/// A topic's line in [`Info`].
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub messages: usize,
    pub first_ns: u64,
    pub last_ns: u64,
}

/// What `digit-planner info` prints.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Info {
    pub topics: Vec<TopicInfo>,
    pub start_ns: u64,
    pub end_ns: u64,
    /// `(parent, child, static)` for every edge of the TF tree.
    pub tf_edges: Vec<(String, String, bool)>,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// Where the file was damaged (empty: read whole).
    pub damage: Vec<Damage>,
}

/// Summarises a recording: topics, types, counts, time range and the TF tree.
pub fn info<R: Read>(r: R, path: &str) -> Result<Info, IngestError> {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut tree = TfTree::new(0);
    let mut metadata = BTreeMap::new();
    let out = read_all(r, path, false, |item| match item {
        Item::Message {
            channel,
            log_time,
            data,
        } => {
            let t = topics
                .entry(channel.topic.clone())
                .or_insert_with(|| TopicInfo {
                    topic: channel.topic.clone(),
                    schema: channel.schema.clone(),
                    encoding: channel.encoding.clone(),
                    first_ns: u64::MAX,
                    ..Default::default()
                });
            t.messages += 1;
            t.first_ns = t.first_ns.min(log_time);
            t.last_ns = t.last_ns.max(log_time);
            if channel.kind.is_tf()
                && let Ok(m) = decode::tf(channel.kind, data)
            {
                add_tf(&mut tree, &m, is_static_topic(&channel.topic));
            }
        }
        Item::Metadata { name, metadata: m } => {
            metadata.insert(name, m);
        }
    })?;
    let topics: Vec<TopicInfo> = topics.into_values().collect();
    Ok(Info {
        start_ns: topics.iter().map(|t| t.first_ns).min().unwrap_or(0),
        end_ns: topics.iter().map(|t| t.last_ns).max().unwrap_or(0),
        topics,
        tf_edges: tree.edges(),
        metadata,
        damage: out.damage,
    })
}

fn is_static_topic(topic: &str) -> bool {
    topic.trim_start_matches('/') == "tf_static"
}

/// The farthest a point may be from its sensor, per coordinate (m); farther (or NaN) is
/// counted invalid.
const MAX_POINT_M: f64 = 1e4;

/// Adds a TF message; returns how many transforms were refused (bad quaternion, empty names).
fn add_tf(tree: &mut TfTree, m: &crate::msg::TfMessage, is_static: bool) -> usize {
    let mut refused = 0;
    for t in &m.transforms {
        let parent = t.header.frame_id.trim_start_matches('/');
        let child = t.child_frame_id.trim_start_matches('/');
        match tf::isometry(&t.transform) {
            Some(iso) if !parent.is_empty() && !child.is_empty() && parent != child => {
                tree.insert(parent, child, t.header.stamp.as_nanos(), iso, is_static);
            }
            _ => refused += 1,
        }
    }
    refused
}

struct Pending {
    topic: String,
    index: usize,
    decoded: decode::Decoded,
}

/// Streams the recording, calling `on_cloud` for each cloud brought into the planning frame.
pub fn ingest<R: Read>(
    r: R,
    path: &str,
    cfg: &IngestConfig,
    mut on_cloud: impl FnMut(SensorCloud),
) -> Result<IngestSummary, IngestError> {
    let tol = (cfg.tf_tolerance_s.max(0.0) * 1e9) as u64;
    let mut s = State {
        cfg,
        tree: TfTree::new(tol),
        stats: IngestStats::default(),
        warnings: Vec::new(),
        frame: None,
        sensors: BTreeMap::new(),
    };
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut cloud_topics: BTreeMap<String, String> = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    // Dynamic sample times of each candidate base frame.
    let mut base_times: BTreeMap<String, Vec<u64>> = BTreeMap::new();
    let base_candidates: Vec<String> = match &cfg.base_frame {
        Some(b) => vec![b.clone()],
        None => BASE_FRAMES.iter().map(|b| b.to_string()).collect(),
    };
    let out = read_all(r, path, cfg.strict, |item| match item {
        Item::Metadata { name, metadata: m } => {
            metadata.insert(name, m);
        }
        Item::Message { channel, data, .. } if channel.kind.is_tf() => {
            s.stats.tf_messages += 1;
            match decode::tf(channel.kind, data) {
                Ok(m) => {
                    let refused = add_tf(&mut s.tree, &m, is_static_topic(&channel.topic));
                    if refused > 0 {
                        s.warn(format!("{}: {refused} transform(s) refused (an empty frame name, a quaternion of norm far from 1, or a value non-finite or beyond 1e6 m)", channel.topic));
                    }
                    if !is_static_topic(&channel.topic) {
                        for t in &m.transforms {
                            let child = t.child_frame_id.trim_start_matches('/');
                            if base_candidates.iter().any(|b| b == child) {
                                base_times
                                    .entry(child.to_string())
                                    .or_default()
                                    .push(t.header.stamp.as_nanos());
                            }
                        }
                    }
                }
                Err(e) => s.warn(format!(
                    "{} message {}: {e}",
                    channel.topic,
                    s.stats.tf_messages - 1
                )),
            }
            s.flush(&mut pending, false, &mut on_cloud);
        }
        Item::Message { channel, data, .. } if channel.kind.is_cloud() => {
            cloud_topics.insert(channel.topic.clone(), channel.schema.clone());
            if !cfg.topics.is_empty() && !cfg.topics.contains(&channel.topic) {
                return;
            }
            let index = per_topic.entry(channel.topic.clone()).or_insert(0);
            let i = *index;
            *index += 1;
            match decode::cloud(channel.kind, data) {
                Ok(decoded) => pending.push_back(Pending {
                    topic: channel.topic.clone(),
                    index: i,
                    decoded,
                }),
                Err(e) => {
                    s.stats.skipped_undecodable += 1;
                    s.warn(format!("{} message {i}: {e}", channel.topic));
                }
            }
            s.stats.max_pending = s.stats.max_pending.max(pending.len());
            s.flush(&mut pending, false, &mut on_cloud);
        }
        Item::Message { .. } => {}
    })?;
    s.flush(&mut pending, true, &mut on_cloud);
    s.stats.messages = out.messages;
    if let Some(w) = damage_warning(path, &out) {
        s.warn(w);
    }
    if s.stats.skipped_no_tf > 0 {
        let frame = s.frame.as_ref().map_or("?", |f| f.planning.as_str());
        s.warn(format!(
            "{} cloud(s) skipped: no transform to the planning frame `{frame}` ({}); choose another with --frame NAME or [ingest] planning_frame",
            s.stats.skipped_no_tf,
            frames_list(&s.tree)
        ));
    }
    for t in &cfg.topics {
        if !cloud_topics.contains_key(t) {
            return Err(IngestError::Topic {
                path: path.to_string(),
                topic: t.clone(),
                why: format!(
                    "holds no point clouds (cloud topics: {})",
                    cloud_topics.keys().cloned().collect::<Vec<_>>().join(", ")
                ),
            });
        }
    }
    if cloud_topics.is_empty() {
        return Err(IngestError::NoClouds {
            path: path.to_string(),
            which: " (PointCloud2 in cdr or ros1, or foxglove.PointCloud in json)".into(),
        });
    }
    let mut frames = s.frame.take().unwrap_or_default();
    frames.in_recording = s.tree.frames();
    let mut trajectory = Vec::new();
    if !s.tree.is_empty() {
        frames.base = base_candidates
            .iter()
            .find(|b| s.tree.has_frame(b))
            .cloned();
        match &frames.base {
            Some(base) => {
                let mut times = base_times.remove(base).unwrap_or_default();
                times.sort_unstable();
                times.dedup();
                trajectory = times
                    .into_iter()
                    .filter_map(|t| {
                        s.tree
                            .lookup(&frames.planning, base, t)
                            .ok()
                            .map(|p| (t, p))
                    })
                    .collect();
            }
            None => s.warn(format!(
                "no base frame ({}) in the TF tree: the robot's footprint is not cleared (name one with [ingest] base_frame)",
                base_candidates.join(" or ")
            )),
        }
    }
    Ok(IngestSummary {
        stats: s.stats,
        tf: s.tree,
        frames,
        sensors: s.sensors,
        damage: out.damage,
        metadata,
        warnings: s.warnings,
        trajectory,
    })
}

/// `a, b, c` for an error message.
fn frames_list(tree: &TfTree) -> String {
    let f = tree.frames();
    if f.is_empty() {
        "the recording has no transforms".into()
    } else {
        format!("frames in the recording: {}", f.join(", "))
    }
}

struct State<'c> {
    cfg: &'c IngestConfig,
    tree: TfTree,
    stats: IngestStats,
    warnings: Vec<String>,
    /// The planning frame, once chosen.
    frame: Option<Frames>,
    sensors: BTreeMap<String, SensorInfo>,
}

/// How long past a cloud's stamp the transforms must run before the planning frame is chosen
/// without `map` in sight.
const FRAME_WAIT_NS: u64 = 1_000_000_000;

impl State<'_> {
    fn warn(&mut self, w: String) {
        tracing::warn!("{w}");
        // Keep the report short: the first 50 warnings.
        if self.warnings.len() < 50 {
            self.warnings.push(w);
        }
    }

    /// Whether the transform for `frame` at `stamp` can no longer improve (and, before the
    /// planning frame is chosen, whether it can be chosen now).
    fn ready(&self, frame: &str, stamp: u64) -> bool {
        let Some(chosen) = &self.frame else {
            if !self.tree.has_frame(frame) {
                return false;
            }
            let reaches_map = self.tree.root_of(frame).as_deref() == Some("map");
            let waited = self
                .tree
                .newest_ns()
                .is_some_and(|t| t >= stamp.saturating_add(FRAME_WAIT_NS));
            return (reaches_map && self.chain_ready(frame, stamp)) || waited;
        };
        self.chain_ready(frame, stamp)
            && (self.tree.latest_ns(frame).is_some()
                || self.tree.lookup(&chosen.planning, frame, stamp).is_ok())
    }

    fn chain_ready(&self, frame: &str, stamp: u64) -> bool {
        // Only static links (or none yet): nothing later can change the transform.
        self.tree
            .latest_ns(frame)
            .is_none_or(|latest| latest >= stamp)
    }

    /// Chooses the planning frame at the first cloud (in frame `cloud_frame`).
    fn choose_frame(&mut self, cloud_frame: &str) {
        if self.frame.is_some() {
            return;
        }
        let (planning, why) = if let Some(f) = &self.cfg.planning_frame {
            (
                f.clone(),
                "set by --frame or [ingest] planning_frame".to_string(),
            )
        } else if self.tree.is_empty() {
            (
                cloud_frame.to_string(),
                "the recording has no transforms: the cloud's own frame".to_string(),
            )
        } else if self.tree.has_frame("map") {
            ("map".to_string(), "`map` is in the TF tree".to_string())
        } else if self.tree.has_frame("odom") {
            (
                "odom".to_string(),
                "no `map` in the TF tree; `odom` is".to_string(),
            )
        } else {
            match self.tree.root_of(cloud_frame) {
                Some(root) if self.tree.has_frame(cloud_frame) => (
                    root.clone(),
                    format!(
                        "no `map` or `odom` in the TF tree; `{root}` is the root above `{cloud_frame}`"
                    ),
                ),
                _ => (
                    cloud_frame.to_string(),
                    format!(
                        "no `map` or `odom` in the TF tree, which does not hold `{cloud_frame}`: the cloud's own frame"
                    ),
                ),
            }
        };
        tracing::info!("planning frame `{planning}`: {why}");
        self.frame = Some(Frames {
            planning,
            planning_why: why,
            ..Default::default()
        });
    }

    /// Passes on the clouds whose transforms are complete; with `all` (end of file) every
    /// cloud, and beyond `max_pending_clouds` the oldest ones, ready or not.
    fn flush(
        &mut self,
        pending: &mut VecDeque<Pending>,
        all: bool,
        on_cloud: &mut impl FnMut(SensorCloud),
    ) {
        let mut forced = if all {
            usize::MAX
        } else {
            pending.len().saturating_sub(self.cfg.max_pending_clouds)
        };
        while let Some(p) = pending.front() {
            let frame = p
                .decoded
                .cloud
                .header
                .frame_id
                .trim_start_matches('/')
                .to_string();
            if !self.ready(&frame, p.decoded.cloud.header.stamp.as_nanos()) {
                if forced == 0 {
                    break;
                }
                forced -= 1;
            }
            let Some(p) = pending.pop_front() else { break };
            self.choose_frame(&frame);
            if let Some(c) = self.process(p, &frame) {
                on_cloud(c);
            }
        }
    }

    /// The topic's sensor, decided at its first cloud.
    fn sensor(
        &mut self,
        topic: &str,
        cloud: &crate::msg::PointCloud2,
        local: &[[f64; 3]],
    ) -> SensorInfo {
        if let Some(s) = self.sensors.get(topic) {
            return s.clone();
        }
        let set = self.cfg.sensors.iter().find(|s| s.topic == topic);
        let (kind, why) = match set.and_then(|s| s.kind) {
            Some(k) => (k, "set in [[ingest.sensors]]".to_string()),
            None => sensor::classify(cloud, local),
        };
        let default_range = match kind {
            SensorKind::Lidar => self.cfg.lidar_max_range_m,
            SensorKind::Depth => self.cfg.depth_max_range_m,
        };
        let info = SensorInfo {
            kind,
            why,
            max_range_m: set.and_then(|s| s.max_range_m).unwrap_or(default_range),
            min_range_m: set.and_then(|s| s.min_range_m).unwrap_or(0.0),
            clouds: 0,
            points: 0,
        };
        tracing::info!(
            "{topic}: {:?}, marking range {} m ({})",
            info.kind,
            info.max_range_m,
            info.why
        );
        self.sensors.insert(topic.to_string(), info.clone());
        info
    }

    fn process(&mut self, p: Pending, frame: &str) -> Option<SensorCloud> {
        let c = &p.decoded.cloud;
        let stamp = c.header.stamp.as_nanos();
        self.stats.points_in += c.len();
        let planning = self
            .frame
            .as_ref()
            .map_or(frame, |f| f.planning.as_str())
            .to_string();
        // A cloud that carries its own pose (Foxglove's `PointCloud`) is placed in its frame,
        // taken to be a world frame with z up, as a TF lookup would place it.
        let placed = p
            .decoded
            .frame_from_cloud
            .is_some_and(|pose| pose != Isometry3::identity());
        let (planning_from_frame, has_tf) = if self.tree.is_empty() {
            if self.stats.clouds == 0 && self.stats.skipped_undecodable == 0 {
                if placed {
                    self.warn(format!("no transforms in the recording: clouds are placed by their own poses in `{frame}`, taken as a world frame with z up"));
                } else {
                    self.warn(format!("no transforms in the recording: clouds stay in their own frames (`{frame}`), levelled by their fitted ground"));
                }
            }
            (Isometry3::identity(), placed)
        } else {
            match self.tree.lookup(&planning, frame, stamp) {
                Ok(t) => (t, true),
                Err(e) => {
                    self.stats.skipped_no_tf += 1;
                    if self.stats.skipped_no_tf <= 5 {
                        self.warn(format!("{} message {}: skipped: {e}", p.topic, p.index));
                    }
                    return None;
                }
            }
        };
        let planning_from_cloud = match p.decoded.frame_from_cloud {
            Some(pose) => planning_from_frame * pose,
            None => planning_from_frame,
        };
        // A point takes a byte of data at least: width x height cannot make this reserve more
        // than the message holds (the mcap_replay fuzzer's cloud claimed 283 GB of points).
        let mut local = Vec::with_capacity(c.len().min(c.data.len()));
        let mut invalid = 0;
        let res = c.for_each_point(["x", "y", "z"], |[x, y, z]| {
            // No sensor returns from beyond 10 km: such a point is a corrupt value.
            if !(x.abs() <= MAX_POINT_M && y.abs() <= MAX_POINT_M && z.abs() <= MAX_POINT_M)
                || (x == 0.0 && y == 0.0 && z == 0.0)
            {
                invalid += 1;
                return;
            }
            local.push([x, y, z]);
        });
        if let Err(e) = res {
            self.stats.skipped_undecodable += 1;
            self.warn(format!("{} message {}: {e}", p.topic, p.index));
            return None;
        }
        let sensor = self.sensor(&p.topic, c, &local);
        // Too near: the robot's own body. Too far is left to the grid, which marks and clears
        // only within the range but keeps far floor returns for the ground fit.
        let lo2 = sensor.min_range_m.powi(2);
        let before = local.len();
        let points: Vec<[f64; 3]> = local
            .iter()
            .filter(|q| q[0] * q[0] + q[1] * q[1] + q[2] * q[2] >= lo2)
            .map(|&[x, y, z]| {
                let q = planning_from_cloud * Point3::new(x, y, z);
                [q.x, q.y, q.z]
            })
            .collect();
        self.stats.dropped_near += before - points.len();
        self.stats.clouds += 1;
        self.stats.dropped_invalid += invalid;
        self.stats.points_valid += points.len();
        if let Some(s) = self.sensors.get_mut(&p.topic) {
            s.clouds += 1;
            s.points += points.len();
        }
        let o = planning_from_cloud.translation.vector;
        Some(SensorCloud {
            topic: p.topic,
            index: p.index,
            stamp_ns: stamp,
            frame_id: frame.to_string(),
            points,
            origin: [o.x, o.y, o.z],
            kind: sensor.kind,
            max_range_m: sensor.max_range_m,
            has_tf,
        })
    }
}
