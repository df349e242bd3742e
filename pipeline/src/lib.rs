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
//! * [`live`]: stage one fed frame by frame from a robot's own sensors, in its `world`.
//! * [`barrier`]: stage two, polynomial barriers by logistic regression, certified.
//! * [`plan`]: stage three, CBF-RRT* with CBF-QP steering and verified edges.
//! * [`render`]: the plan figure.
//! * [`msg`]: `sensor_msgs/PointCloud2` and `tf2_msgs/TFMessage` in ROS 2 CDR and ROS 1.
//! * [`sim`]: the recording simulator (scenes, ray casting, sensors, MCAP writing).
//! * [`geom`]: plane geometry shared by the stages.
//! * [`config`]: every stage's settings, checked once where they enter.
//! * [`fuzz`]: the fuzz targets' entry points, shared with their regression test.
//! * [`files`]: `path.json` and `barriers.json` as types.
//! * [`run`]: the whole run (perceive or load a map; barriers; endpoints; plan) as one call.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod barrier;
pub mod config;
pub mod files;
pub mod fuzz;
pub mod geom;
pub mod grid;
pub mod ground;
pub mod ingest;
pub mod live;
pub mod msg;
pub mod perception;
pub mod plan;
pub mod render;
pub mod run;
pub mod sim;

pub use config::{Config, ConfigError};
