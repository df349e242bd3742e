//! The recording simulator: renders what Digit's sensors would record walking through a scene.
//!
//! # Layout
//! * `scene`: the TOML scene and its validation; every obstacle reduces to vertical prisms.
//! * `world`: one parry3d triangle mesh (with its BVH) for the whole scene, and the
//!   ground-truth footprint map.
//! * `sensors`: a VLP-16 and RealSense-like depth cameras, with their drivers' point layouts.
//! * `record`: the walk, the TF tree and the MCAP file (`ros2` profile, `cdr` messages).
//! * `maps`: generated occupancy grids of benchmark kinds (mazes, rooms, clutter, streets,
//!   walls, spirals), for planning tests and benches.
//!
//! Frames: `map` (z up) -> `base_link` (Digit's pelvis, on `/tf` at `tf_rate_hz` while the robot
//! walks, swaying with the gait) -> each sensor's body frame (on `/tf_static`) -> for depth
//! cameras, `<frame>_optical`. Each cloud is rendered from the sensor pose at its header stamp.

pub mod maps;
pub(crate) mod record;
pub mod scene;
mod sensors;
mod world;

pub use record::{
    Recording, SCENE_METADATA, SimError, Written, gt_path, optical_frame, pose_at, simulate,
    write_files, write_mcap,
};
pub use scene::{
    Dynamic, Obstacle, Person, Place, STOP_AHEAD_M, Scene, SceneError, Sensor, Solid, Speed,
    TfRoot, Walker,
};
pub use sensors::{
    Patrol, VLP16_RATE_HZ, body_from_optical, patrol, render_moving, vlp16_elevations_deg,
};
pub use world::{GT_BAND_M, Hit, World, ground_truth, rasterize};
