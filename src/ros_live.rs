//! Live mapping from ROS 2 topics through a Foxglove WebSocket server (`foxglove_bridge`):
//! `sensor_msgs/msg/PointCloud2` clouds and `/tf`, `/tf_static` into one [`LiveMap`], in the
//! planning frame `replay` would choose from the same TF tree. A cloud waits (bounded) until
//! the transforms of its frame reach its stamp, as `replay` waits; the robot's footprint is
//! cleared along the base frame's trajectory, as `replay` clears it.

use std::collections::{BTreeMap, VecDeque};
use std::future::Future;

use digit_bridge::foxglove_ws::{self, Received, Session, Wanted};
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
    /// Why the connection ended, if not at the stop.
    pub error: Option<String>,
    pub record_error: Option<String>,
}

/// Points beyond this are corrupt values (as `replay` rules).
const MAX_POINT_M: f64 = 1e4;

struct State<'a, W: std::io::Write + std::io::Seek> {
    cfg: &'a pipeline::Config,
    tree: TfTree,
    waiting: VecDeque<(String, PointCloud2)>,
    /// Times of the base's transforms whose footprint is not cleared yet.
    base_times: Vec<u64>,
    map: LiveMap,
    figures: RosFigures,
    record: Option<&'a mut SessionRecorder<W>>,
}

impl<W: std::io::Write + std::io::Seek> State<'_, W> {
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

    /// Maps the waiting clouds whose transforms have reached their stamps, in order (all of
    /// them at the end).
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
            if let Some((topic, c)) = self.waiting.pop_front() {
                self.map_cloud(&topic, &c);
            }
        }
    }

    fn map_cloud(&mut self, topic: &str, c: &PointCloud2) {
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
        let Some((planning, _)) = self.figures.frame.clone() else {
            return;
        };
        let world_from_sensor = match self.tree.lookup(&planning, frame, stamp) {
            Ok(t) => t,
            // No transforms at all: the cloud stays in its own frame, as in replay.
            Err(_) if self.tree.is_empty() => Isometry3::identity(),
            Err(e) => {
                self.figures.no_tf += 1;
                if self.figures.no_tf <= 5 {
                    tracing::warn!("{topic}: skipped: {e}");
                }
                return;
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
            return;
        }
        let kind = match self.figures.topics.get(topic) {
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
        let points: Vec<[f32; 3]> = local
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32])
            .collect();
        let points =
            pipeline::ingest::for_the_grid(pipeline::live::depth_voxel_m(self.cfg), kind, &points);
        let f = LiveFrame {
            stream: topic,
            kind,
            stamp_ns: stamp,
            points: &points,
            world_from_base,
            base_from_sensor,
        };
        if let Err(e) = self.map.add(&f) {
            tracing::debug!("{topic}: {e}");
        }
        if let Some(r) = self.record.as_mut()
            && let Err(e) = r.add(
                topic,
                kind,
                stamp,
                &points,
                &world_from_base,
                &base_from_sensor,
            )
        {
            self.figures
                .record_error
                .get_or_insert_with(|| e.to_string());
        }
        self.figures
            .topics
            .entry(topic.to_string())
            .or_insert((0, kind))
            .0 += 1;
    }

    /// Clears the footprint at the base's poses whose transforms are complete (every dynamic
    /// link of the chain has a sample at or after them, so the lookup is the one replay makes
    /// at the end), and forgets those times, so what is kept stays bounded; all of them at the
    /// end.
    fn clear_footprint(&mut self, at_end: bool) {
        let (Some((planning, _)), Some(base)) = (&self.figures.frame, &self.figures.base_frame)
        else {
            return;
        };
        let complete = self.tree.latest_ns(base);
        let (tree, map) = (&self.tree, &mut self.map);
        self.base_times.retain(|&t| {
            if !at_end && complete.is_some_and(|c| c < t) {
                return true;
            }
            if let Ok(p) = tree.lookup(planning, base, t) {
                let v = p.translation.vector;
                map.add_footprint([v.x, v.y]);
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

/// Maps from the Foxglove server at `url` until `stop` resolves or the server goes away,
/// recording every cloud the map takes into `record` if given; `each_second` sees the map
/// once a second.
pub async fn map_foxglove<W: std::io::Write + std::io::Seek>(
    url: &str,
    topics: &[String],
    cfg: &pipeline::Config,
    stop: impl Future<Output = ()>,
    record: Option<&mut SessionRecorder<W>>,
    mut each_second: impl FnMut(&LiveMap),
) -> RosSession {
    let mut wanted = Wanted::default();
    if !topics.is_empty() {
        // The transforms are always read.
        wanted.topics = topics.to_vec();
        wanted
            .topics
            .extend(["/tf".to_string(), "/tf_static".to_string()]);
    }
    let mut session = Session::new(wanted);
    let mut state = State {
        cfg,
        tree: TfTree::new((cfg.ingest.tf_tolerance_s * 1e9) as u64),
        waiting: VecDeque::new(),
        base_times: Vec::new(),
        map: LiveMap::new(cfg),
        figures: RosFigures {
            url: url.to_string(),
            ..RosFigures::default()
        },
        record,
    };
    // Each message is mapped as it is read, with no queue between: a slow map slows the
    // reading, and the server's own bounded backlog (foxglove_bridge drops for slow clients)
    // is what gives way.
    let mut shown = std::time::Instant::now();
    let ended = foxglove_ws::run(
        url,
        &mut session,
        |m| {
            state.on_message(m);
            if shown.elapsed() >= std::time::Duration::from_secs(1) {
                shown = std::time::Instant::now();
                each_second(&state.map);
            }
        },
        stop,
    )
    .await;
    state.finish();
    let mut figures = state.figures;
    figures.error = ended.err().map(|e| e.to_string());
    figures.server = session.server_name.clone();
    figures.protocol = session.counts.clone();
    RosSession {
        map: state.map,
        figures,
    }
}
