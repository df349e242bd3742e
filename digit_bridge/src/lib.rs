//! # digit_bridge
//!
//! Digit's JSON-over-websocket API: typed framing, a client, a waypoint follower and a mock
//! Digit that runs without a robot (see `../shared/DIGIT_API.md` in the project for the
//! protocol as far as it is public).
//!
//! # Layout
//! * [`protocol`]: `[type, {fields}, refnum?]` frames (every field kept), poses and velocities
//!   in every encoding, [`Request`](protocol::Request) (what a client sends) and
//!   [`Event`](protocol::Event) (what the robot sends), each written and read by one type.
//! * [`client`]: the connection: subprotocol, refnum routing, keepalive, retries, timeouts,
//!   frame logging.
//! * [`follow`]: privilege, mode check, one `action-goto` per waypoint inside
//!   `action-timeout`, status rules, drift watch, stop on any fault.
//! * [`velocity`]: velocity following at a fixed rate under a safety filter (pure pursuit, the
//!   drive loop, the recovery policy), settling with one goto.
//! * [`mock`]: the mock server (`digit-planner mock-robot`): its faults, the simulated robot,
//!   one handler per request kind, the websocket server.
//! * [`perception`]: Digit's perception streams: frame headers, matrix layouts, the frame
//!   decoder.
//! * [`foxglove_ws`]: a client for the Foxglove WebSocket protocol (`foxglove_bridge`): ROS 2
//!   topics without ROS.
//! * [`fuzz`]: the fuzz targets' entry points, shared with their regression test.

#![cfg_attr(test, allow(clippy::unwrap_used))]

pub mod client;
pub mod follow;
pub mod foxglove_ws;
pub mod fuzz;
pub mod mock;
pub mod perception;
pub mod protocol;
pub mod velocity;
