//! # pipeline
//!
//! The stages of digit-planner, each a pure function of its inputs and a config:
//! recorded point clouds become a ground-free 2D occupancy grid, and (in later stages)
//! polynomial barrier functions and a CBF-RRT* path. Only the adapters touch files.
//!
//! # Layout
//! * [`msg`]: `sensor_msgs/PointCloud2` and `tf2_msgs/TFMessage` in ROS 2 CDR and ROS 1.
//! * [`grid`]: the occupancy grid and ROS map_server maps.
//! * [`sim`]: the recording simulator (scenes, ray casting, sensors, MCAP writing).
//! * [`geom`]: plane geometry shared by the stages.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod geom;
pub mod grid;
pub mod msg;
pub mod sim;
