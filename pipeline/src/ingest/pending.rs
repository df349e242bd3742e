//! The clouds waiting for their transforms, and how each is brought into the planning frame:
//! decoded points checked (NaN, zero, beyond 10 km), its sensor decided at its first cloud,
//! points nearer than the sensor's minimum range dropped, the rest transformed.

use std::collections::VecDeque;

use nalgebra::{Isometry3, Point3};

use super::{SensorCloud, SensorInfo, SensorKind, State, decode, sensor};

pub(super) struct Pending {
    pub(super) topic: String,
    pub(super) index: usize,
    pub(super) decoded: decode::Decoded,
}

/// The farthest a point may be from its sensor, per coordinate (m); farther (or NaN) is
/// counted invalid.
const MAX_POINT_M: f64 = 1e4;

impl State<'_> {
    /// Passes on the clouds whose transforms are complete; with `all` (end of file) every
    /// cloud, and beyond `max_pending_clouds` the oldest ones, ready or not.
    pub(super) fn flush(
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

    /// Where cloud `p` in `frame` lies in the `planning` frame at `stamp`, and whether a
    /// transform (or its own pose, `placed`) put it there: identity without TF (said once);
    /// `None` (counted, the first five said) when the tree has no transform for it.
    fn placing(
        &mut self,
        p: &Pending,
        planning: &str,
        frame: &str,
        stamp: u64,
        placed: bool,
    ) -> Option<(Isometry3<f64>, bool)> {
        if self.tree.is_empty() {
            if self.stats.clouds == 0 && self.stats.skipped_undecodable == 0 {
                if placed {
                    self.warn(format!("no transforms in the recording: clouds are placed by their own poses in `{frame}`, taken as a world frame with z up"));
                } else {
                    self.warn(format!("no transforms in the recording: clouds stay in their own frames (`{frame}`), levelled by their fitted ground"));
                }
            }
            return Some((Isometry3::identity(), placed));
        }
        match self.tree.lookup(planning, frame, stamp) {
            Ok(t) => Some((t, true)),
            Err(e) => {
                self.stats.skipped_no_tf += 1;
                if self.stats.skipped_no_tf <= 5 {
                    self.warn(format!("{} message {}: skipped: {e}", p.topic, p.index));
                }
                None
            }
        }
    }

    /// The base frame's height in the `planning` frame at `stamp`, when a transform places
    /// the cloud (`has_tf`) and the tree has the base.
    fn base_z(&self, planning: &str, stamp: u64, has_tf: bool) -> Option<f64> {
        match &self.cfg.base_frame {
            _ if !has_tf || self.tree.is_empty() => None,
            Some(b) => self.tree.lookup(planning, b, stamp).ok(),
            None => super::BASE_FRAMES
                .iter()
                .find_map(|b| self.tree.lookup(planning, b, stamp).ok()),
        }
        .map(|t| t.translation.vector.z)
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
        let (planning_from_frame, has_tf) = self.placing(&p, &planning, frame, stamp, placed)?;
        let planning_from_cloud = match p.decoded.frame_from_cloud {
            Some(pose) => planning_from_frame * pose,
            None => planning_from_frame,
        };
        let (mut local, invalid) = match valid_points(c) {
            Ok(v) => v,
            Err(e) => {
                self.stats.skipped_undecodable += 1;
                self.warn(format!("{} message {}: {e}", p.topic, p.index));
                return None;
            }
        };
        if let Some(step) = self.cfg.live_point_step_m.filter(|&s| s > 0.0) {
            for q in &mut local {
                *q = q.map(|v| f64::from(super::round_to(v, step)));
            }
        }
        let sensor = self.sensor(&p.topic, c, &local);
        // Too near: the robot's own body. Too far is left to the grid, which marks and clears
        // only within the range but keeps far floor returns for the ground fit.
        let lo2 = sensor.min_range_m.powi(2);
        let before = local.len();
        local.retain(|q| q[0] * q[0] + q[1] * q[1] + q[2] * q[2] >= lo2);
        let near = before - local.len();
        let voxel = self.cfg.depth_voxel_m.unwrap_or(0.0);
        let kept = super::for_the_grid(voxel, sensor.kind, &local);
        self.stats.decimated += local.len() - kept.len();
        let points: Vec<[f64; 3]> = kept
            .iter()
            .map(|&[x, y, z]| {
                let q = planning_from_cloud * Point3::new(x, y, z);
                [q.x, q.y, q.z]
            })
            .collect();
        self.stats.dropped_near += near;
        self.stats.clouds += 1;
        self.stats.dropped_invalid += invalid;
        self.stats.points_valid += local.len();
        if let Some(s) = self.sensors.get_mut(&p.topic) {
            s.clouds += 1;
            s.points += points.len();
        }
        let o = planning_from_cloud.translation.vector;
        let base_z = self.base_z(&planning, stamp, has_tf);
        Some(SensorCloud {
            topic: p.topic,
            index: p.index,
            stamp_ns: stamp,
            frame_id: frame.to_string(),
            points,
            origin: [o.x, o.y, o.z],
            kind: sensor.kind,
            max_range_m: sensor.max_range_m,
            noise: self.cfg.noise(sensor.kind),
            has_tf,
            base_z,
        })
    }
}

/// The cloud's points but the invalid (beyond `MAX_POINT_M`, no sensor returns from beyond
/// 10 km: a corrupt value; or (0, 0, 0), no return), and how many those were.
fn valid_points(
    c: &crate::msg::PointCloud2,
) -> Result<(Vec<[f64; 3]>, usize), crate::msg::MsgError> {
    // A point takes a byte of data at least: width x height cannot make this reserve more
    // than the message holds (the mcap_replay fuzzer's cloud claimed 283 GB of points).
    let mut local = Vec::with_capacity(c.len().min(c.data.len()));
    let mut invalid = 0;
    c.for_each_point(["x", "y", "z"], |[x, y, z]| {
        if !(x.abs() <= MAX_POINT_M && y.abs() <= MAX_POINT_M && z.abs() <= MAX_POINT_M)
            || (x == 0.0 && y == 0.0 && z == 0.0)
        {
            invalid += 1;
            return;
        }
        local.push([x, y, z]);
    })?;
    Ok((local, invalid))
}
