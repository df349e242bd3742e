//! # digit_planner (library)
//!
//! The loops that need both crates, so that tests drive them in process: the binary parses
//! arguments, wires these parts and maps their typed outcomes to files and exit codes.
//!
//! # Layout
//! * [`deploy`]: plan from the robot's pose and walk it to the goal: the frame relation
//!   ([`deploy::WorldFromMap`]), the planner's CBF filter behind the follower's trait
//!   ([`deploy::CbfFilter`]), the walk under the recovery policy with its bound and a
//!   shutdown future, and the typed outcome and report.
//! * [`probe`]: a first contact with a robot that changes nothing: what it offers, measured.
//! * [`mapping`]: live mapping from the robot's perception streams into one live map.
//! * [`ros_live`]: live mapping from ROS 2 topics through a Foxglove WebSocket server.
//! * [`sim_sensors`]: a simulator scene's sensors as the mock robot's perception streams.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod deploy;
pub mod mapping;
pub mod probe;
pub mod ros_live;
pub mod sim_sensors;
