//! Digit's perception streams: its LiDAR and depth cameras, served over the same API
//! (`get-perception-streams`, `perception-stream-start`), then as frames over a plain TCP port,
//! each a JSON header (the format, the size, the sensor's and the base's transforms) followed
//! directly by the data.
//!
//! * [`header`]: a frame's header, its formats and the two matrix layouts.
//! * [`decoder`]: the sans-IO frame decoder for the TCP byte stream.
//! * [`stamps`]: the headers' clock and losses: the stamps' unit, the UTC offset, `count` gaps.
//! * [`points`]: a cloud's points, checked (invalid, far and own-body points dropped and
//!   counted) and de-skewed.
//! * [`stream`]: one stream live: start, pace, read, watch, restart, stop; a queue to the map
//!   bounded in bytes.

pub mod decoder;
pub mod header;
pub mod points;
pub mod stamps;
pub mod stream;

pub use decoder::{Counts, DecodeError, FrameDecoder, Limits, RawFrame};
pub use header::{Format, FrameHeader, HeaderError, Layout, NotRigid};
pub use points::{Body, Cloud, Motion, PointCounts, PointFilter};
pub use stamps::{HeaderClock, StampUnit};
pub use stream::{FrameQueue, Health, StreamConfig, StreamError, StreamFrame, StreamStats};
