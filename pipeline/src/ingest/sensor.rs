//! What kind of sensor a cloud topic comes from, told from what its messages say.
//!
//! A spinning LiDAR and a depth camera need different treatment: a LiDAR marks obstacles out to
//! 12 m, a depth camera's noise grows with range squared, so it marks only out to 3.5 m. The
//! kind is decided once per topic, from its first cloud, by the first rule that applies:
//!
//! 1. the config (`[[ingest.sensors]] topic, kind`);
//! 2. a per-point `ring`, `channel`, `line` or time (`t`, `time`, `timestamp`) field: a LiDAR
//!    (organised Ouster clouds carry `ring` too, so this comes before the next rule);
//! 3. an organised cloud (`height > 1`): a depth image;
//! 4. an optical frame (`*_optical*`, z forward): a camera;
//! 5. the geometry of the points seen from the sensor: a camera sees a cone (the mean of the
//!    unit directions is long, `|mean| >= 0.5`; an 87 x 58 degree frustum gives about 0.85),
//!    a spinning LiDAR sees all round (`|mean|` near 0). A cone whose far points reach beyond
//!    15 m (95th percentile of range) is a solid-state LiDAR, not a camera.

use crate::msg::PointCloud2;

#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    Lidar,
    Depth,
}

/// Per-topic settings; unset values are decided from the data and the defaults.
#[derive(Debug, Clone, Default, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    pub topic: String,
    pub kind: Option<SensorKind>,
    /// Points farther from the sensor mark and clear nothing.
    pub max_range_m: Option<f64>,
    /// Points nearer the sensor are dropped (the robot's own body, lens dirt).
    pub min_range_m: Option<f64>,
}

/// What was decided for a topic, and what it held (in `report.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SensorInfo {
    pub kind: SensorKind,
    /// Which rule decided it.
    pub why: String,
    pub max_range_m: f64,
    pub min_range_m: f64,
    pub clouds: usize,
    pub points: usize,
}

const LIDAR_FIELDS: [&str; 6] = ["ring", "channel", "line", "t", "time", "timestamp"];

/// The kind of the sensor behind `cloud`, whose valid points (in the cloud's own coordinates,
/// the sensor at the origin) are `points`, and why.
pub fn classify(cloud: &PointCloud2, points: &[[f64; 3]]) -> (SensorKind, String) {
    if let Some(f) = cloud
        .fields
        .iter()
        .find(|f| LIDAR_FIELDS.contains(&f.name.as_str()))
    {
        return (SensorKind::Lidar, format!("per-point `{}` field", f.name));
    }
    if cloud.height > 1 {
        return (
            SensorKind::Depth,
            format!("organised cloud ({} x {})", cloud.width, cloud.height),
        );
    }
    let frame = cloud.header.frame_id.to_ascii_lowercase();
    if frame.contains("optical") {
        return (
            SensorKind::Depth,
            format!("optical frame `{}`", cloud.header.frame_id),
        );
    }
    let (cone, p95) = spread(points);
    if cone >= 0.5 && p95 <= 15.0 {
        (
            SensorKind::Depth,
            format!("points in a cone (|mean direction| {cone:.2}), 95 % within {p95:.1} m"),
        )
    } else {
        (
            SensorKind::Lidar,
            format!("points all round (|mean direction| {cone:.2}), 95 % within {p95:.1} m"),
        )
    }
}

/// The length of the mean unit direction from the origin, and the 95th percentile of range,
/// over at most 4096 of the points.
fn spread(points: &[[f64; 3]]) -> (f64, f64) {
    let stride = points.len().div_ceil(4096).max(1);
    let mut sum = [0.0f64; 3];
    let mut ranges = Vec::with_capacity(points.len() / stride + 1);
    for p in points.iter().step_by(stride) {
        let r = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if r > 1e-6 {
            for k in 0..3 {
                sum[k] += p[k] / r;
            }
            ranges.push(r);
        }
    }
    if ranges.is_empty() {
        return (0.0, 0.0);
    }
    let n = ranges.len() as f64;
    let cone = (sum[0] * sum[0] + sum[1] * sum[1] + sum[2] * sum[2]).sqrt() / n;
    let k = ((ranges.len() - 1) as f64 * 0.95).round() as usize;
    let (_, p95, _) = ranges.select_nth_unstable_by(k, f64::total_cmp);
    (cone, *p95)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{Datatype, Header, PointField};

    fn cloud(fields: &[&str], height: u32, frame: &str) -> PointCloud2 {
        PointCloud2 {
            header: Header {
                frame_id: frame.into(),
                ..Default::default()
            },
            height,
            width: 1,
            fields: fields
                .iter()
                .enumerate()
                .map(|(i, n)| PointField::new(n, 4 * i as u32, Datatype::F32))
                .collect(),
            is_bigendian: false,
            point_step: 4 * fields.len() as u32,
            row_step: 4 * fields.len() as u32,
            data: vec![],
            is_dense: false,
        }
    }

    /// A ring of points around the origin, and a frustum in front of it.
    fn ring(r: f64) -> Vec<[f64; 3]> {
        (0..720)
            .map(|i| {
                let a = i as f64 * 0.5f64.to_radians();
                [r * a.cos(), r * a.sin(), -0.3]
            })
            .collect()
    }
    fn frustum(range: f64) -> Vec<[f64; 3]> {
        let mut v = vec![];
        for i in -20..=20 {
            for j in -10..=10 {
                let (az, el) = (i as f64 * 0.038, j as f64 * 0.05);
                v.push([
                    range * az.cos() * el.cos(),
                    range * az.sin(),
                    range * el.sin(),
                ]);
            }
        }
        v
    }

    #[test]
    fn rules_in_order() {
        let xyz = ["x", "y", "z"];
        let (k, why) = classify(&cloud(&["x", "y", "z", "ring"], 64, "os1"), &[]);
        assert_eq!(k, SensorKind::Lidar, "an organised Ouster cloud: {why}");
        assert_eq!(classify(&cloud(&xyz, 120, "cam"), &[]).0, SensorKind::Depth);
        assert_eq!(
            classify(&cloud(&xyz, 1, "front_camera_optical_frame"), &ring(5.0)).0,
            SensorKind::Depth
        );
        let (k, why) = classify(&cloud(&xyz, 1, "front"), &frustum(3.0));
        assert_eq!(k, SensorKind::Depth, "{why}");
        let (k, why) = classify(&cloud(&xyz, 1, "top"), &ring(6.0));
        assert_eq!(k, SensorKind::Lidar, "{why}");
        let (k, why) = classify(&cloud(&xyz, 1, "front"), &frustum(40.0));
        assert_eq!(k, SensorKind::Lidar, "a solid-state LiDAR: {why}");
        assert_eq!(classify(&cloud(&xyz, 1, "x"), &[]).0, SensorKind::Lidar);
    }
}
