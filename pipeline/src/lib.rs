//! # pipeline
//!
//! The stages of digit-planner, each a pure function of its inputs and a config:
//! recorded point clouds become a ground-free 2D occupancy grid, and (in later stages)
//! polynomial barrier functions and a CBF-RRT* path. Only the adapters touch files.
//!
//! # Layout
//! * [`ingest`]: streams MCAP recordings, decodes clouds and transforms, brings clouds into
//!   the planning frame.
//! * [`ground`]: RANSAC floor fitting and ground removal, cloud by cloud.
//! * [`grid`]: accumulation into an occupancy grid, inflation (exact EDT), segment traversal,
//!   ROS map_server maps.
//! * [`perception`]: stage one end to end (ingest -> ground -> grid), streaming.
//! * [`barrier`]: stage two, polynomial barriers by logistic regression, certified.
//! * [`plan`]: stage three, CBF-RRT* with CBF-QP steering and verified edges.
//! * [`render`]: the plan figure.
//! * [`msg`]: `sensor_msgs/PointCloud2` and `tf2_msgs/TFMessage` in ROS 2 CDR and ROS 1.
//! * [`sim`]: the recording simulator (scenes, ray casting, sensors, MCAP writing).
//! * [`geom`]: plane geometry shared by the stages.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod barrier;
pub mod geom;
pub mod grid;
pub mod ground;
pub mod ingest;
pub mod msg;
pub mod perception;
pub mod plan;
pub mod render;
pub mod sim;

/// Every stage's settings; a TOML file with any subset of these sections and keys overrides
/// the defaults (unknown keys are refused, naming key and line).
#[derive(Debug, Clone, serde::Deserialize, serde::Serialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    pub ingest: ingest::IngestConfig,
    pub ground: ground::GroundConfig,
    pub grid: grid::GridConfig,
    pub barrier: barrier::BarrierConfig,
    pub plan: plan::PlanConfig,
    /// Robot radius plus safety distance (0.25 + 0.15 m).
    pub inflation_m: f64,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            ingest: Default::default(),
            ground: Default::default(),
            grid: Default::default(),
            barrier: Default::default(),
            plan: Default::default(),
            inflation_m: 0.4,
        }
    }
}

impl Config {
    pub fn from_toml(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| e.to_string())
    }
}
