//! Which messages carry clouds and transforms, and how each encoding decodes.

use base64::Engine;
use nalgebra::Isometry3;
use serde::Deserialize;

use super::tf::isometry;
use crate::msg::{
    Datatype, Header, MsgError, PointCloud2, PointField, TfMessage, Time, Transform,
    TransformStamped,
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

/// A message that does not decode: the wire format's error, or what is wrong with a
/// Foxglove JSON message.
#[derive(Debug, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error(transparent)]
    Msg(#[from] MsgError),
    #[error("{schema} JSON: {why}")]
    Json { schema: &'static str, why: String },
    #[error("foxglove.PointCloud data: base64: {0}")]
    Base64(String),
    #[error("foxglove.PointCloud field `{field}`: unknown numeric type {numeric_type}")]
    NumericType { field: String, numeric_type: u8 },
    #[error("foxglove.PointCloud point_stride is 0")]
    ZeroStride,
    #[error("foxglove.PointCloud pose is not a valid transform")]
    BadPose,
    /// Asked to decode a channel of another kind (a bug of the caller's).
    #[error("not a {0}")]
    WrongKind(&'static str),
}

pub fn cloud(kind: Kind, data: &[u8]) -> Result<Decoded, DecodeError> {
    let plain = |cloud| Decoded {
        cloud,
        frame_from_cloud: None,
    };
    match kind {
        Kind::CloudCdr => Ok(plain(PointCloud2::from_cdr(data)?)),
        Kind::CloudRos1 => Ok(plain(PointCloud2::from_ros1(data)?)),
        Kind::CloudFoxgloveJson => foxglove_cloud(data),
        _ => Err(DecodeError::WrongKind("point cloud")),
    }
}

pub fn tf(kind: Kind, data: &[u8]) -> Result<TfMessage, DecodeError> {
    match kind {
        Kind::TfCdr => Ok(TfMessage::from_cdr(data)?),
        Kind::TfRos1 => Ok(TfMessage::from_ros1(data)?),
        Kind::TfFoxgloveJson => foxglove_tf(data),
        _ => Err(DecodeError::WrongKind("transform")),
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

fn foxglove_cloud(data: &[u8]) -> Result<Decoded, DecodeError> {
    let m: FgCloud = serde_json::from_slice(data).map_err(|e| DecodeError::Json {
        schema: "foxglove.PointCloud",
        why: e.to_string(),
    })?;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(m.data.as_bytes())
        .map_err(|e| DecodeError::Base64(e.to_string()))?;
    let mut fields = Vec::with_capacity(m.fields.len());
    for f in &m.fields {
        let dt = foxglove_type(f.numeric_type).ok_or_else(|| DecodeError::NumericType {
            field: f.name.clone(),
            numeric_type: f.numeric_type,
        })?;
        fields.push(PointField::new(&f.name, f.offset, dt));
    }
    if m.point_stride == 0 {
        return Err(DecodeError::ZeroStride);
    }
    let width = (bytes.len() / m.point_stride as usize) as u32;
    let o = &m.pose.orientation;
    let p = &m.pose.position;
    let pose = isometry(&Transform {
        translation: [p.x, p.y, p.z],
        rotation_xyzw: [o.x, o.y, o.z, o.w],
    })
    .ok_or(DecodeError::BadPose)?;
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

fn foxglove_tf(data: &[u8]) -> Result<TfMessage, DecodeError> {
    let m: FgTransforms = serde_json::from_slice(data).map_err(|e| DecodeError::Json {
        schema: "foxglove.FrameTransform(s)",
        why: e.to_string(),
    })?;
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
