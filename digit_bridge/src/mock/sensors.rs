//! What the mock robot offers to see: its point streams ([`StreamSpec`]), the renderer behind
//! them ([`Sensors`], which the binary implements from a scene), the starts the handlers take
//! for the server, and Agility's stream names. Served by the `streams` module.

use nalgebra::Isometry3;

use crate::perception::Format;
use crate::protocol::FlowControl;

/// One stream the robot offers.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamSpec {
    pub name: String,
    pub format: Format,
    pub rate_hz: f64,
    /// The sensor in the base frame.
    pub base_from_sensor: Isometry3<f64>,
}

/// Renders the robot's sensors from its pose.
pub trait Sensors: Send + Sync + std::fmt::Debug {
    fn streams(&self) -> Vec<StreamSpec>;
    /// One frame of `stream` as seen by the robot: `pose_at(t)` is where its base stands `t`
    /// seconds from now (`pose_at(0.0)`: its true pose now; t < 0: before, for a sweep whose
    /// points each have their own time): the frame's float32 values,
    /// `format.channels()` per point, each point in the sensor's frame at its own time (as a
    /// spinning LiDAR reports them; a camera's all share the frame's time). `t_s` is the
    /// mock's clock (simulated seconds since it started): what moves in the world moves by it.
    fn render(
        &self,
        stream: &StreamSpec,
        t_s: f64,
        pose_at: &dyn Fn(f64) -> Isometry3<f64>,
    ) -> Vec<f32>;
    /// Digit's own obstacle map, for its avoidance: the distance (m) from `xy` (world frame)
    /// to the nearest obstacle at `t_s` (the mock's clock), whether its sensors render it or
    /// not (a scene's `unseen` obstacles), 0 inside one. The default: nothing to avoid.
    fn clearance_m(&self, _t_s: f64, _xy: [f64; 2]) -> f64 {
        f64::INFINITY
    }
}

/// A stream start the handler took: served by the server, which answers with the port.
#[derive(Debug, Clone)]
pub(super) struct PendingStart {
    pub conn: u64,
    pub refnum: Option<u64>,
    pub spec: StreamSpec,
    pub flow: FlowControl,
}

/// Agility's image streams (of the 19 its example lists; the other five are point streams):
/// the mock lists them beside its scene's point streams, and refuses to start them (it
/// renders points only).
pub const AGILITY_IMAGE_STREAMS: [&str; 14] = [
    "forward-pelvis-realsense-d430/depth/image-rect",
    "forward-pelvis-realsense-d430/left-infrared/image-rect",
    "forward-pelvis-realsense-d430/right-infrared/image-rect",
    "downward-pelvis-realsense-d430/depth/image-rect",
    "downward-pelvis-realsense-d430/left-infrared/image-rect",
    "downward-pelvis-realsense-d430/right-infrared/image-rect",
    "backward-pelvis-realsense-d430/depth/image-rect",
    "backward-pelvis-realsense-d430/left-infrared/image-rect",
    "backward-pelvis-realsense-d430/right-infrared/image-rect",
    "forward-chest-realsense-d435/depth/image-rect",
    "forward-chest-realsense-d435/color/image-rect",
    "forward-chest-realsense-d435/left-infrared/image-rect",
    "forward-chest-realsense-d435/right-infrared/image-rect",
    "forward-tis-dfm27up/color/image-raw",
];

/// How high the mock's base (the pelvis) stands above the floor.
pub const PELVIS_HEIGHT_M: f64 = 0.95;
