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
//!
//! # Layout
//! * this file: the errors, the config, the streaming loop ([`ingest`]) and what it returns.
//! * `records`: the MCAP records, front to back, with damage counted; `decode`: each message
//!   by its schema and encoding; `tf`: the transform buffer; `sensor`: LiDAR or depth.
//! * `frames`: when a cloud's transform is ready, and the planning frame's choice.
//! * `pending`: the clouds waiting for their transforms, each brought into the planning frame.
//! * `info`: [`info`], for `digit-planner info`.

pub(crate) mod decode;
mod frames;
mod info;
mod pending;
mod records;
pub mod sensor;
pub mod tf;

use std::collections::{BTreeMap, VecDeque};
use std::io::Read;

use nalgebra::Isometry3;

pub use decode::Kind;
pub use frames::choose_planning_frame;
use frames::frames_list;
pub use info::{Info, TopicInfo, info, leading_metadata};
use pending::Pending;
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
    /// LiDAR range noise, sigma. A beam clears (and forgets, and marks the floor free) only
    /// up to 3 sigma short of its point, so that a return noise pushed behind a solid's face
    /// (a wall's foot, read as floor) does not free the solid's inside; 0 clears up to the
    /// point. Unset: 0.02 (a VLP-16's +-3 cm) for live maps, 0 for recordings, so that
    /// replay's results stay as they were.
    pub lidar_sigma_m: Option<f64>,
    /// Depth noise, sigma = k z^2 at depth z, used as `lidar_sigma_m` is. Unset: 0.004 (a
    /// RealSense D430's, 5 cm at 3.5 m) for live maps, 0 for recordings.
    pub depth_sigma_per_m2: Option<f64>,
    /// Depth clouds keep one point per cube of this side, in the camera's frame, before ground
    /// removal and ray tracing (a 848 x 480 frame is 400,000 points, most of them closer
    /// together than a grid cell); 0: every point. Unset: half a grid cell for live maps (a
    /// cell still gets the hits `min_hits` asks for), none for recordings, so that replay's
    /// results stay as they were. LiDAR clouds are never decimated.
    pub depth_voxel_m: Option<f64>,
    /// Live maps round every point, in the sensor's frame, to a multiple of this step before
    /// mapping (and recording) it: the low bits of a float are the sensor's noise and do not
    /// compress, so a session recording of rounded points is half the size and replays to
    /// the same map (rounding twice changes nothing). Unset: [`crate::live::LIVE_POINT_STEP_M`]
    /// (2^-7 m); 0: as they come. Points from recordings are rounded only when this is set.
    pub live_point_step_m: Option<f64>,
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
            lidar_sigma_m: None,
            depth_sigma_per_m2: None,
            depth_voxel_m: None,
            live_point_step_m: None,
            sensors: Vec::new(),
        }
    }
}

/// Live maps' range noise when the config sets none (`lidar_sigma_m`, `depth_sigma_per_m2`).
pub const LIVE_LIDAR_SIGMA_M: f64 = 0.02;
pub const LIVE_DEPTH_SIGMA_PER_M2: f64 = 0.004;

/// A sensor's range noise: sigma = `sigma_m` + `per_m2` r^2 at range r.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RangeNoise {
    pub sigma_m: f64,
    pub per_m2: f64,
}

impl RangeNoise {
    pub fn sigma(&self, r: f64) -> f64 {
        self.sigma_m + self.per_m2 * r * r
    }
}

impl IngestConfig {
    /// The range noise of a sensor of `kind` (`lidar_sigma_m`, `depth_sigma_per_m2`).
    pub fn noise(&self, kind: SensorKind) -> RangeNoise {
        match kind {
            SensorKind::Lidar => RangeNoise {
                sigma_m: self.lidar_sigma_m.unwrap_or(0.0),
                per_m2: 0.0,
            },
            SensorKind::Depth => RangeNoise {
                sigma_m: 0.0,
                per_m2: self.depth_sigma_per_m2.unwrap_or(0.0),
            },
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
    /// The sensor's range noise (`IngestConfig::noise`): beams clear up to 3 sigma short of
    /// their points.
    pub noise: RangeNoise,
    /// False when the recording has no transforms and the cloud no pose of its own: points are
    /// in the cloud's own frame, whose z need not be up.
    pub has_tf: bool,
    /// The robot's base (its origin's height in the planning frame) at the cloud's stamp,
    /// when the transforms give it: where `[ground] base_height_m` seeks the floor.
    pub base_z: Option<f64>,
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
    /// Depth points merged into another of their voxel (`depth_voxel_m`).
    pub decimated: usize,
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

/// Reads the file until `f` breaks, past damage; only a file that is no MCAP at all, or that
/// cannot be read, is an error.
fn read_until<R: Read>(
    r: R,
    path: &str,
    f: impl FnMut(Item<'_>) -> std::ops::ControlFlow<()>,
) -> Result<records::Outcome, IngestError> {
    records::stream(r, f).map_err(|e| match e {
        Fatal::Io(source) => IngestError::Io {
            path: path.to_string(),
            source,
        },
        Fatal::NotMcap(msg) => IngestError::Mcap {
            path: path.to_string(),
            msg,
        },
    })
}

/// Reads the file, mapping what cannot be read at all to errors; one warning for damage.
fn read_all<R: Read>(
    r: R,
    path: &str,
    strict: bool,
    mut f: impl FnMut(Item<'_>),
) -> Result<records::Outcome, IngestError> {
    let out = read_until(r, path, |item| {
        f(item);
        std::ops::ControlFlow::Continue(())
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
    let mut rd = Reading {
        base_candidates: match &cfg.base_frame {
            Some(b) => vec![b.clone()],
            None => BASE_FRAMES.iter().map(|b| b.to_string()).collect(),
        },
        ..Reading::default()
    };
    let out = read_all(r, path, cfg.strict, |item| match item {
        Item::Metadata { name, metadata: m } => {
            rd.metadata.insert(name, m);
        }
        Item::Message { channel, data, .. } if channel.kind.is_tf() => {
            rd.tf(&mut s, channel, data);
            s.flush(&mut rd.pending, false, &mut on_cloud);
        }
        Item::Message { channel, data, .. } if channel.kind.is_cloud() => {
            rd.cloud(&mut s, channel, data);
            s.flush(&mut rd.pending, false, &mut on_cloud);
        }
        Item::Message { .. } => {}
    })?;
    s.flush(&mut rd.pending, true, &mut on_cloud);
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
    rd.check_topics(cfg, path)?;
    let mut frames = s.frame.take().unwrap_or_default();
    frames.in_recording = s.tree.frames();
    let trajectory = rd.trajectory(&mut s, &mut frames);
    Ok(IngestSummary {
        stats: s.stats,
        tf: s.tree,
        frames,
        sensors: s.sensors,
        damage: out.damage,
        metadata: rd.metadata,
        warnings: s.warnings,
        trajectory,
    })
}

/// What [`ingest`] gathers as it reads, beside the clouds' state.
#[derive(Default)]
struct Reading {
    pending: VecDeque<Pending>,
    /// Each cloud topic's messages so far.
    per_topic: BTreeMap<String, usize>,
    /// Every cloud topic seen, with its schema.
    cloud_topics: BTreeMap<String, String>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// The base frames to look for, and the dynamic sample times of each.
    base_candidates: Vec<String>,
    base_times: BTreeMap<String, Vec<u64>>,
}

impl Reading {
    /// A TF message: its transforms into the tree (refusals warned), a base frame's stamps
    /// noted.
    fn tf(&mut self, s: &mut State<'_>, channel: &records::Channel, data: &[u8]) {
        s.stats.tf_messages += 1;
        let m = match decode::tf(channel.kind, data) {
            Ok(m) => m,
            Err(e) => {
                let n = s.stats.tf_messages - 1;
                return s.warn(format!("{} message {n}: {e}", channel.topic));
            }
        };
        let refused = add_tf(&mut s.tree, &m, is_static_topic(&channel.topic));
        if refused > 0 {
            s.warn(format!("{}: {refused} transform(s) refused (an empty frame name, a quaternion of norm far from 1, or a value non-finite or beyond 1e6 m)", channel.topic));
        }
        if is_static_topic(&channel.topic) {
            return;
        }
        for t in &m.transforms {
            let child = t.child_frame_id.trim_start_matches('/');
            if self.base_candidates.iter().any(|b| b == child) {
                self.base_times
                    .entry(child.to_string())
                    .or_default()
                    .push(t.header.stamp.as_nanos());
            }
        }
    }

    /// A cloud message of a topic taken: decoded into `pending` (an undecodable one counted
    /// and warned).
    fn cloud(&mut self, s: &mut State<'_>, channel: &records::Channel, data: &[u8]) {
        let cfg = s.cfg;
        self.cloud_topics
            .insert(channel.topic.clone(), channel.schema.clone());
        if !cfg.topics.is_empty() && !cfg.topics.contains(&channel.topic) {
            return;
        }
        let index = self.per_topic.entry(channel.topic.clone()).or_insert(0);
        let i = *index;
        *index += 1;
        match decode::cloud(channel.kind, data) {
            Ok(decoded) => self.pending.push_back(Pending {
                topic: channel.topic.clone(),
                index: i,
                decoded,
            }),
            Err(e) => {
                s.stats.skipped_undecodable += 1;
                s.warn(format!("{} message {i}: {e}", channel.topic));
            }
        }
        s.stats.max_pending = s.stats.max_pending.max(self.pending.len());
    }

    /// Every topic asked for holds clouds, and the recording holds some.
    fn check_topics(&self, cfg: &IngestConfig, path: &str) -> Result<(), IngestError> {
        for t in &cfg.topics {
            if !self.cloud_topics.contains_key(t) {
                return Err(IngestError::Topic {
                    path: path.to_string(),
                    topic: t.clone(),
                    why: format!(
                        "holds no point clouds (cloud topics: {})",
                        self.cloud_topics
                            .keys()
                            .cloned()
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                });
            }
        }
        if self.cloud_topics.is_empty() {
            return Err(IngestError::NoClouds {
                path: path.to_string(),
                which: " (PointCloud2 in cdr or ros1, or foxglove.PointCloud in json)".into(),
            });
        }
        Ok(())
    }

    /// The base frame into `frames` and its trajectory in the planning frame, at its dynamic
    /// stamps (none without TF; warned when no base frame is in the tree).
    fn trajectory(&mut self, s: &mut State<'_>, frames: &mut Frames) -> Vec<(u64, Isometry3<f64>)> {
        if s.tree.is_empty() {
            return Vec::new();
        }
        frames.base = self
            .base_candidates
            .iter()
            .find(|b| s.tree.has_frame(b))
            .cloned();
        let Some(base) = &frames.base else {
            s.warn(format!(
                "no base frame ({}) in the TF tree: the robot's footprint is not cleared (name one with [ingest] base_frame)",
                self.base_candidates.join(" or ")
            ));
            return Vec::new();
        };
        let mut times = self.base_times.remove(base).unwrap_or_default();
        times.sort_unstable();
        times.dedup();
        times
            .into_iter()
            .filter_map(|t| {
                s.tree
                    .lookup(&frames.planning, base, t)
                    .ok()
                    .map(|p| (t, p))
            })
            .collect()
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

impl State<'_> {
    pub(super) fn warn(&mut self, w: String) {
        tracing::warn!("{w}");
        // Keep the report short: the first 50 warnings.
        if self.warnings.len() < 50 {
            self.warnings.push(w);
        }
    }
}

/// Keeps the first point of each cube of side `voxel_m` (cubes at integer multiples, in the
/// points' own frame), in order. Idempotent: decimated points decimate to themselves, so a
/// session recorded after decimation replays to the same cloud.
pub fn decimate<T: Copy + Into<f64>>(points: &[[T; 3]], voxel_m: f64) -> Vec<[T; 3]> {
    type Set<K> = std::collections::HashSet<K, foldhash::fast::FixedState>;
    let mut seen: Set<u64> = Set::with_capacity_and_hasher(points.len() / 4, Default::default());
    // Cubes too far out for one key (`key3`), as they are.
    let mut far: Set<[i64; 3]> = Set::default();
    points
        .iter()
        .filter(|p| {
            let [a, b, c] = p.map(|v| crate::grid::floor_i(v.into() / voxel_m));
            match crate::grid::key3(a, b, c) {
                Some(k) => seen.insert(k),
                None => far.insert([a, b, c]),
            }
        })
        .copied()
        .collect()
}

/// `v` rounded to a multiple of `step_m` (> 0), as a float32 as clouds carry it. Exact: the
/// multiple of a multiple is itself, so a recording of rounded points rounds to itself.
pub fn round_to(v: f64, step_m: f64) -> f32 {
    ((v / step_m).round() * step_m) as f32
}

/// `points` rounded to multiples of `step_m` (0: as they are), by [`round_to`].
pub fn rounded(points: &[[f32; 3]], step_m: f64) -> std::borrow::Cow<'_, [[f32; 3]]> {
    if step_m <= 0.0 {
        return points.into();
    }
    points
        .iter()
        .map(|p| p.map(|v| round_to(f64::from(v), step_m)))
        .collect::<Vec<_>>()
        .into()
}

/// The points of a cloud of `kind` as the grid takes them: depth decimated to cubes of
/// `depth_voxel_m` (0: not at all), LiDAR as it is.
pub fn for_the_grid<T: Copy + Into<f64>>(
    depth_voxel_m: f64,
    kind: SensorKind,
    points: &[[T; 3]],
) -> std::borrow::Cow<'_, [[T; 3]]> {
    match kind {
        SensorKind::Depth if depth_voxel_m > 0.0 => decimate(points, depth_voxel_m).into(),
        _ => points.into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// Cubes too far out for one packed key are told apart all the same.
    #[test]
    fn decimation_tells_far_cubes_apart() {
        let far = 1.0e6; // 4e7 cubes of 2.5 cm out: beyond `key3`
        let pts = [
            [far, 0.0, 1.0],
            [far + 0.001, 0.0, 1.0],
            [far + 0.05, 0.0, 1.0],
            [0.0, 0.0, 1.0],
        ];
        assert_eq!(decimate(&pts, 0.025), vec![pts[0], pts[2], pts[3]]);
    }

    proptest! {
        #![proptest_config(ProptestConfig { rng_seed: proptest::test_runner::RngSeed::Fixed(5), cases: 64, ..ProptestConfig::default() })]
        /// One point per cube, the first of it, in order; decimating again changes nothing (a
        /// recorded session replays to the cloud the live map took).
        #[test]
        fn decimation_keeps_the_first_point_of_each_cube(
            pts in proptest::collection::vec((-2.0f32..2.0, -2.0f32..2.0, 0.0f32..3.0), 0..400),
            voxel in 0.01f64..0.5,
        ) {
            let pts: Vec<[f32; 3]> = pts.into_iter().map(|(x, y, z)| [x, y, z]).collect();
            let once = decimate(&pts, voxel);
            prop_assert_eq!(&decimate(&once, voxel), &once);
            let cube = |p: &[f32; 3]| p.map(|v| (f64::from(v) / voxel).floor() as i64);
            let mut firsts = Vec::new();
            for p in &pts {
                if !firsts.iter().any(|q: &[f32; 3]| cube(q) == cube(p)) {
                    firsts.push(*p);
                }
            }
            prop_assert_eq!(once, firsts);
        }
    }

    #[test]
    fn only_depth_is_decimated() {
        let pts = vec![[1.0f32, 1.0, 1.0], [1.001, 1.0, 1.0]];
        assert_eq!(for_the_grid(0.025, SensorKind::Depth, &pts).len(), 1);
        assert_eq!(for_the_grid(0.025, SensorKind::Lidar, &pts).len(), 2);
        assert_eq!(for_the_grid(0.0, SensorKind::Depth, &pts).len(), 2);
    }

    /// Rounding moves a point by at most half a step, and rounding what was rounded changes
    /// nothing (a session replays to the points its live map took), for the default step and
    /// for one that is not a power of two.
    #[test]
    fn rounding_is_within_half_a_step_and_idempotent() {
        let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
        let pts: Vec<[f32; 3]> = (0..2000)
            .map(|_| [(); 3].map(|()| rand::RngExt::random_range(&mut rng, -90.0f32..90.0)))
            .collect();
        for step in [crate::live::LIVE_POINT_STEP_M, 0.003] {
            let once = rounded(&pts, step);
            for (p, q) in pts.iter().zip(once.iter()) {
                for k in 0..3 {
                    assert!(
                        f64::from((p[k] - q[k]).abs()) <= step / 2.0 + 1e-5,
                        "{p:?} {q:?}"
                    );
                }
            }
            assert_eq!(rounded(&once, step).as_ref(), once.as_ref());
        }
        assert_eq!(rounded(&pts, 0.0).as_ref(), pts.as_slice());
    }
}
