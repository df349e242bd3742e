//! Which messages carry clouds and transforms, and how each encoding decodes.

use base64::Engine;
use nalgebra::Isometry3;
use serde::Deserialize;

use super::tf::isometry;
use crate::msg::{
    Datatype, Header, PointCloud2, PointField, TfMessage, Time, Transform, TransformStamped,
};

/// What a channel carries, from its schema name and message encoding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    CloudCdr,
    CloudRos1,
    CloudFoxgloveJson,
    TfCdr,
    TfRos1,
    TfFoxgloveJson,
    Other,
}

impl Kind {
    pub fn of(schema: &str, encoding: &str) -> Kind {
        match (encoding, schema) {
            ("cdr", "sensor_msgs/msg/PointCloud2") => Kind::CloudCdr,
            ("ros1", "sensor_msgs/PointCloud2") => Kind::CloudRos1,
            ("json", "foxglove.PointCloud") => Kind::CloudFoxgloveJson,
            ("cdr", "tf2_msgs/msg/TFMessage") => Kind::TfCdr,
            ("ros1", "tf2_msgs/TFMessage" | "tf/tfMessage") => Kind::TfRos1,
            ("json", "foxglove.FrameTransform" | "foxglove.FrameTransforms") => {
                Kind::TfFoxgloveJson
            }
            _ => Kind::Other,
        }
    }
    pub fn is_cloud(self) -> bool {
        matches!(
            self,
            Kind::CloudCdr | Kind::CloudRos1 | Kind::CloudFoxgloveJson
        )
    }
    pub fn is_tf(self) -> bool {
        matches!(self, Kind::TfCdr | Kind::TfRos1 | Kind::TfFoxgloveJson)
    }
}

/// A decoded cloud: the message, and for Foxglove clouds the `pose` placing it in `frame_id`.
#[derive(Debug, Clone)]
pub struct Decoded {
    pub cloud: PointCloud2,
    pub frame_from_cloud: Option<Isometry3<f64>>,
}

pub fn cloud(kind: Kind, data: &[u8]) -> Result<Decoded, String> {
    match kind {
        Kind::CloudCdr => PointCloud2::from_cdr(data)
            .map(|cloud| Decoded {
                cloud,
                frame_from_cloud: None,
            })
            .map_err(|e| e.to_string()),
        Kind::CloudRos1 => PointCloud2::from_ros1(data)
            .map(|cloud| Decoded {
                cloud,
                frame_from_cloud: None,
            })
            .map_err(|e| e.to_string()),
        Kind::CloudFoxgloveJson => foxglove_cloud(data),
        _ => Err("not a point cloud".into()),
    }
}

pub fn tf(kind: Kind, data: &[u8]) -> Result<TfMessage, String> {
    match kind {
        Kind::TfCdr => TfMessage::from_cdr(data).map_err(|e| e.to_string()),
        Kind::TfRos1 => TfMessage::from_ros1(data).map_err(|e| e.to_string()),
        Kind::TfFoxgloveJson => foxglove_tf(data),
        _ => Err("not a transform".into()),
    }
}

#[derive(Deserialize)]
struct FgTime {
    sec: i64,
    #[serde(default)]
    nsec: u32,
}

impl FgTime {
    fn time(&self) -> Time {
        Time {
            sec: i32::try_from(self.sec.max(0)).unwrap_or(i32::MAX),
            nanosec: self.nsec,
        }
    }
}

#[derive(Deserialize, Default)]
struct FgVec3 {
    #[serde(default)]
    x: f64,
    #[serde(default)]
    y: f64,
    #[serde(default)]
    z: f64,
}

#[derive(Deserialize)]
struct FgQuat {
    #[serde(default)]
    x: f64,
    #[serde(default)]
    y: f64,
    #[serde(default)]
    z: f64,
    #[serde(default = "one")]
    w: f64,
}

fn one() -> f64 {
    1.0
}

impl Default for FgQuat {
    fn default() -> Self {
        FgQuat {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

#[derive(Deserialize, Default)]
struct FgPose {
    #[serde(default)]
    position: FgVec3,
    #[serde(default)]
    orientation: FgQuat,
}

#[derive(Deserialize)]
struct FgField {
    name: String,
    offset: u32,
    #[serde(rename = "type")]
    numeric_type: u8,
}

#[derive(Deserialize)]
struct FgCloud {
    timestamp: FgTime,
    frame_id: String,
    #[serde(default)]
    pose: FgPose,
    point_stride: u32,
    fields: Vec<FgField>,
    data: String,
}

/// Foxglove's `NumericType` codes are not ROS's.
fn foxglove_type(code: u8) -> Option<Datatype> {
    Some(match code {
        1 => Datatype::U8,
        2 => Datatype::I8,
        3 => Datatype::U16,
        4 => Datatype::I16,
        5 => Datatype::U32,
        6 => Datatype::I32,
        7 => Datatype::F32,
        8 => Datatype::F64,
        _ => return None,
    })
}

fn foxglove_cloud(data: &[u8]) -> Result<Decoded, String> {
    let m: FgCloud =
        serde_json::from_slice(data).map_err(|e| format!("foxglove.PointCloud JSON: {e}"))?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(m.data.as_bytes())
        .map_err(|e| format!("foxglove.PointCloud data: base64: {e}"))?;
    let mut fields = Vec::with_capacity(m.fields.len());
    for f in &m.fields {
        let dt = foxglove_type(f.numeric_type).ok_or_else(|| {
            format!(
                "foxglove.PointCloud field `{}`: unknown numeric type {}",
                f.name, f.numeric_type
            )
        })?;
        fields.push(PointField::new(&f.name, f.offset, dt));
    }
    if m.point_stride == 0 {
        return Err("foxglove.PointCloud point_stride is 0".into());
    }
    let width = (bytes.len() / m.point_stride as usize) as u32;
    let o = &m.pose.orientation;
    let p = &m.pose.position;
    let pose = isometry(&Transform {
        translation: [p.x, p.y, p.z],
        rotation_xyzw: [o.x, o.y, o.z, o.w],
    })
    .ok_or("foxglove.PointCloud pose is not a valid transform")?;
    Ok(Decoded {
        cloud: PointCloud2 {
            header: Header {
                stamp: m.timestamp.time(),
                frame_id: m.frame_id,
            },
            height: 1,
            width,
            fields,
            is_bigendian: false,
            point_step: m.point_stride,
            row_step: width * m.point_stride,
            data: bytes,
            is_dense: false,
        },
        frame_from_cloud: Some(pose),
    })
}

#[derive(Deserialize)]
struct FgTransform {
    timestamp: FgTime,
    parent_frame_id: String,
    child_frame_id: String,
    #[serde(default)]
    translation: FgVec3,
    #[serde(default)]
    rotation: FgQuat,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum FgTransforms {
    Many { transforms: Vec<FgTransform> },
    One(FgTransform),
}

fn foxglove_tf(data: &[u8]) -> Result<TfMessage, String> {
    let m: FgTransforms = serde_json::from_slice(data)
        .map_err(|e| format!("foxglove.FrameTransform(s) JSON: {e}"))?;
    let list = match m {
        FgTransforms::Many { transforms } => transforms,
        FgTransforms::One(t) => vec![t],
    };
    Ok(TfMessage {
        transforms: list
            .into_iter()
            .map(|t| TransformStamped {
                header: Header {
                    stamp: t.timestamp.time(),
                    frame_id: t.parent_frame_id,
                },
                child_frame_id: t.child_frame_id,
                transform: Transform {
                    translation: [t.translation.x, t.translation.y, t.translation.z],
                    rotation_xyzw: [t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w],
                },
            })
            .collect(),
    })
}
