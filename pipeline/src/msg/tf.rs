use super::cdr::{Reader, Writer};
use super::{Header, MsgError};

/// `geometry_msgs/Transform`: translation, then rotation as a quaternion (x, y, z, w).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform {
    pub translation: [f64; 3],
    pub rotation_xyzw: [f64; 4],
}

impl Transform {
    /// The message form of `parent_from_child`.
    pub fn from_isometry(t: &nalgebra::Isometry3<f64>) -> Self {
        let q = t.rotation.quaternion();
        let v = t.translation.vector;
        Transform {
            translation: [v.x, v.y, v.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }
}

impl Default for Transform {
    fn default() -> Self {
        Transform {
            translation: [0.0; 3],
            rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
        }
    }
}

/// `geometry_msgs/TransformStamped`: `header.frame_id` is the parent, `child_frame_id` the child;
/// the transform maps child coordinates into the parent frame (`parent_from_child`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage` (ROS 1: `tf/tfMessage`, `tf2_msgs/TFMessage`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    pub fn from_cdr(buf: &[u8]) -> Result<Self, MsgError> {
        Self::read(&mut Reader::cdr(buf)?)
    }

    pub fn from_ros1(buf: &[u8]) -> Result<Self, MsgError> {
        Self::read(&mut Reader::ros1(buf))
    }

    fn read(r: &mut Reader<'_>) -> Result<Self, MsgError> {
        // Each transform is at least header (12) + child name (4) + 7 doubles (56).
        let n = r.seq_len(72, "transforms")?;
        let mut transforms = Vec::with_capacity(n);
        for _ in 0..n {
            let header = Header::read(r)?;
            let child_frame_id = r.string("child_frame_id")?;
            let mut t = [0.0; 3];
            for v in &mut t {
                *v = r.f64("transform.translation")?;
            }
            let mut q = [0.0; 4];
            for v in &mut q {
                *v = r.f64("transform.rotation")?;
            }
            transforms.push(TransformStamped {
                header,
                child_frame_id,
                transform: Transform {
                    translation: t,
                    rotation_xyzw: q,
                },
            });
        }
        Ok(TfMessage { transforms })
    }

    pub fn to_cdr(&self) -> Vec<u8> {
        let mut w = Writer::new();
        w.len(self.transforms.len());
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            for v in t.transform.translation {
                w.f64(v);
            }
            for v in t.transform.rotation_xyzw {
                w.f64(v);
            }
        }
        w.finish()
    }
}
