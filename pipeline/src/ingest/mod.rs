//! Stage one, first half: stream an MCAP recording and bring every point cloud into the
//! planning frame.
//!
//! The file is read front to back through `mcap`'s sans-IO `LinearReader`, so memory holds the
//! current chunk, the transform buffer and the clouds waiting for their transform, never the
//! whole file. Clouds come from `sensor_msgs/msg/PointCloud2` (`cdr`, XCDR1 or XCDR2, either
//! byte order), `sensor_msgs/PointCloud2` (`ros1`) and `foxglove.PointCloud` (`json`); poses
//! from `tf2_msgs/msg/TFMessage` (`cdr`), `tf2_msgs/TFMessage` / `tf/tfMessage` (`ros1`) and
//! `foxglove.FrameTransform(s)` (`json`) on `/tf` and `/tf_static`.
//!
//! A cloud waits until the transform buffer holds a sample at or after its stamp on every
//! moving link between its frame and the planning frame (or until the file ends), then is
//! transformed at its header stamp. A cloud whose transform is missing is skipped and counted,
//! never guessed. A recording without any transform is processed in each cloud's own frame
//! (with a warning); the ground stage then levels it by its fitted floor.

mod decode;
pub mod tf;

use std::collections::{BTreeMap, VecDeque};
use std::io::Read;

use mcap::records::Record;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};
use nalgebra::{Isometry3, Point3};

pub use decode::Kind;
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
    /// The frame everything is brought into.
    pub planning_frame: String,
    /// The robot's base frame (its trajectory clears the cells under its footprint).
    pub base_frame: String,
    /// Topics to read; empty: every point-cloud topic.
    pub topics: Vec<String>,
    /// How far a lookup may reach past the first or last transform sample.
    pub tf_tolerance_s: f64,
    /// Clouds held while they wait for their transform.
    pub max_pending_clouds: usize,
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig {
            planning_frame: "map".into(),
            base_frame: "base_link".into(),
            topics: Vec::new(),
            tf_tolerance_s: 0.05,
            max_pending_clouds: 32,
        }
    }
}

/// One cloud in the planning frame.
#[derive(Debug, Clone)]
pub struct SensorCloud {
    pub topic: String,
    /// Index of the message on its topic, from 0.
    pub index: usize,
    pub stamp_ns: u64,
    pub frame_id: String,
    /// Valid points, in the planning frame (or the cloud's own frame when there is no TF).
    pub points: Vec<[f64; 3]>,
    /// The sensor's origin, in the same frame as the points.
    pub origin: [f64; 3],
    /// `height > 1`: an image-like cloud (depth camera).
    pub organized: bool,
    /// False when the recording has no transforms: points are in the cloud's own frame.
    pub has_tf: bool,
}

/// Counts over a whole recording.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct IngestStats {
    pub clouds: usize,
    pub points_in: usize,
    pub points_valid: usize,
    pub dropped_invalid: usize,
    pub skipped_no_tf: usize,
    pub skipped_undecodable: usize,
    pub tf_messages: usize,
    /// Most clouds held at once while waiting for their transforms.
    pub max_pending: usize,
}

/// What ingest learnt besides the clouds.
#[derive(Debug, Clone)]
pub struct IngestSummary {
    pub stats: IngestStats,
    pub tf: TfTree,
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub warnings: Vec<String>,
    /// `planning_from_base` along the recorded trajectory (empty without one).
    pub trajectory: Vec<(u64, Isometry3<f64>)>,
}

struct Channel {
    topic: String,
    schema: String,
    encoding: String,
    kind: Kind,
}

/// One record of interest from the file.
enum Item<'a> {
    Message {
        channel: &'a Channel,
        log_time: u64,
        data: &'a [u8],
    },
    Metadata {
        name: String,
        metadata: BTreeMap<String, String>,
    },
}

/// Streams the file's messages and metadata records through `f`, in file order.
fn stream<R: Read>(mut r: R, path: &str, mut f: impl FnMut(Item<'_>)) -> Result<(), IngestError> {
    let mut reader = LinearReader::new();
    let mut schemas: BTreeMap<u16, (String, String)> = BTreeMap::new();
    let mut channels: BTreeMap<u16, Channel> = BTreeMap::new();
    let bad = |msg: String| IngestError::Mcap {
        path: path.to_string(),
        msg,
    };
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| bad(e.to_string()))? {
            LinearReadEvent::ReadRequest(need) => {
                let n = r
                    .read(reader.insert(need))
                    .map_err(|source| IngestError::Io {
                        path: path.to_string(),
                        source,
                    })?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                match mcap::parse_record(opcode, data).map_err(|e| bad(e.to_string()))? {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, (header.name, header.encoding));
                    }
                    Record::Channel(c) => {
                        let schema = schemas
                            .get(&c.schema_id)
                            .map(|s| s.0.clone())
                            .unwrap_or_default();
                        let kind = Kind::of(&schema, &c.message_encoding);
                        channels.insert(
                            c.id,
                            Channel {
                                topic: c.topic,
                                schema,
                                encoding: c.message_encoding,
                                kind,
                            },
                        );
                    }
                    Record::Message { header, data } => {
                        let channel = channels.get(&header.channel_id).ok_or_else(|| {
                            bad(format!("message on unknown channel {}", header.channel_id))
                        })?;
                        f(Item::Message {
                            channel,
                            log_time: header.log_time,
                            data: &data,
                        });
                    }
                    Record::Metadata(m) => f(Item::Metadata {
                        name: m.name,
                        metadata: m.metadata,
                    }),
                    _ => {}
                }
            }
        }
    }
    Ok(())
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
}

/// Summarises a recording: topics, types, counts, time range and the TF tree.
pub fn info<R: Read>(r: R, path: &str) -> Result<Info, IngestError> {
    let mut topics: BTreeMap<String, TopicInfo> = BTreeMap::new();
    let mut tree = TfTree::new(0);
    let mut metadata = BTreeMap::new();
    stream(r, path, |item| match item {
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
    })
}

fn is_static_topic(topic: &str) -> bool {
    topic.trim_start_matches('/') == "tf_static"
}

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
        warned_no_tf: false,
    };
    let mut pending: VecDeque<Pending> = VecDeque::new();
    let mut per_topic: BTreeMap<String, usize> = BTreeMap::new();
    let mut cloud_topics: BTreeMap<String, String> = BTreeMap::new();
    let mut metadata = BTreeMap::new();
    let mut base_times: Vec<u64> = Vec::new();
    stream(r, path, |item| match item {
        Item::Metadata { name, metadata: m } => {
            metadata.insert(name, m);
        }
        Item::Message { channel, data, .. } if channel.kind.is_tf() => {
            s.stats.tf_messages += 1;
            match decode::tf(channel.kind, data) {
                Ok(m) => {
                    let refused = add_tf(&mut s.tree, &m, is_static_topic(&channel.topic));
                    if refused > 0 {
                        s.warn(format!("{}: {refused} transform(s) refused (empty frame or invalid quaternion)", channel.topic));
                    }
                    if !is_static_topic(&channel.topic) {
                        base_times.extend(
                            m.transforms
                                .iter()
                                .filter(|t| {
                                    t.child_frame_id.trim_start_matches('/') == cfg.base_frame
                                })
                                .map(|t| t.header.stamp.as_nanos()),
                        );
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
            s.flush(&mut pending, false, &mut on_cloud);
        }
        Item::Message { .. } => {}
    })?;
    s.flush(&mut pending, true, &mut on_cloud);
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
    base_times.sort_unstable();
    base_times.dedup();
    let trajectory = base_times
        .into_iter()
        .filter_map(|t| {
            s.tree
                .lookup(&cfg.planning_frame, &cfg.base_frame, t)
                .ok()
                .map(|p| (t, p))
        })
        .collect();
    Ok(IngestSummary {
        stats: s.stats,
        tf: s.tree,
        metadata,
        warnings: s.warnings,
        trajectory,
    })
}

struct State<'c> {
    cfg: &'c IngestConfig,
    tree: TfTree,
    stats: IngestStats,
    warnings: Vec<String>,
    warned_no_tf: bool,
}

impl State<'_> {
    fn warn(&mut self, w: String) {
        tracing::warn!("{w}");
        // Keep the report short: the first 50 warnings.
        if self.warnings.len() < 50 {
            self.warnings.push(w);
        }
    }

    /// Whether the transform for `frame` at `stamp` can no longer improve.
    fn ready(&self, frame: &str, stamp: u64) -> bool {
        match self.tree.latest_ns(frame) {
            Some(latest) => latest >= stamp,
            // Only static links (or none yet): ready once the frame reaches the planning frame.
            None => self
                .tree
                .lookup(&self.cfg.planning_frame, frame, stamp)
                .is_ok(),
        }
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
            if let Some(c) = self.process(p, &frame) {
                on_cloud(c);
            }
        }
    }

    fn process(&mut self, p: Pending, frame: &str) -> Option<SensorCloud> {
        let c = &p.decoded.cloud;
        let stamp = c.header.stamp.as_nanos();
        self.stats.points_in += c.len();
        let (planning_from_frame, has_tf) = if self.tree.is_empty() {
            if !self.warned_no_tf {
                self.warned_no_tf = true;
                self.warn(format!("no transforms in the recording: clouds stay in their own frames (`{frame}`), levelled by their fitted ground"));
            }
            (Isometry3::identity(), false)
        } else {
            match self.tree.lookup(&self.cfg.planning_frame, frame, stamp) {
                Ok(t) => (t, true),
                Err(e) => {
                    self.stats.skipped_no_tf += 1;
                    self.warn(format!("{} message {}: skipped: {e}", p.topic, p.index));
                    return None;
                }
            }
        };
        let planning_from_cloud = match p.decoded.frame_from_cloud {
            Some(pose) => planning_from_frame * pose,
            None => planning_from_frame,
        };
        let mut points = Vec::with_capacity(c.len());
        let mut invalid = 0;
        let res = c.for_each_point(["x", "y", "z"], |[x, y, z]| {
            if !(x.is_finite() && y.is_finite() && z.is_finite())
                || (x == 0.0 && y == 0.0 && z == 0.0)
            {
                invalid += 1;
                return;
            }
            let q = planning_from_cloud * Point3::new(x, y, z);
            points.push([q.x, q.y, q.z]);
        });
        if let Err(e) = res {
            self.stats.skipped_undecodable += 1;
            self.warn(format!("{} message {}: {e}", p.topic, p.index));
            return None;
        }
        self.stats.clouds += 1;
        self.stats.dropped_invalid += invalid;
        self.stats.points_valid += points.len();
        let o = planning_from_cloud.translation.vector;
        Some(SensorCloud {
            topic: p.topic,
            index: p.index,
            stamp_ns: stamp,
            frame_id: frame.to_string(),
            points,
            origin: [o.x, o.y, o.z],
            organized: c.height > 1,
            has_tf,
        })
    }
}
