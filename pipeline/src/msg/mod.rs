//! ROS message types the pipeline reads and writes, with their serialisations.
//!
//! `sensor_msgs/msg/PointCloud2` and `tf2_msgs/msg/TFMessage` in ROS 2 CDR (XCDR1 and XCDR2,
//! either byte order) and ROS 1, decoded by hand: both are fixed schemas whose only dynamic part
//! is the point data, whose layout comes from the message's own `fields`.

pub mod cdr;
mod pointcloud2;
mod schemas;
mod tf;

pub use pointcloud2::{Datatype, PointCloud2, PointField, PointLayout};
pub use schemas::{POINTCLOUD2_SCHEMA, TFMESSAGE_SCHEMA};
pub use tf::{TfMessage, Transform, TransformStamped};

/// A ROS time stamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Default, Hash)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    pub fn from_nanos(ns: u64) -> Self {
        Time {
            sec: i32::try_from(ns / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    /// Nanoseconds since the epoch (negative times clamp to 0).
    pub fn as_nanos(self) -> u64 {
        u64::try_from(self.sec).unwrap_or(0) * 1_000_000_000 + u64::from(self.nanosec)
    }
    pub fn as_secs_f64(self) -> f64 {
        f64::from(self.sec) + f64::from(self.nanosec) * 1e-9
    }
}

/// `std_msgs/Header` (ROS 1 adds a `seq`, read and dropped).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    fn read(r: &mut cdr::Reader<'_>) -> Result<Self, MsgError> {
        if r.layout() == cdr::Layout::ROS1 {
            r.u32("header.seq")?;
        }
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        let frame_id = r.string("header.frame_id")?;
        Ok(Header {
            stamp: Time { sec, nanosec },
            frame_id,
        })
    }
    fn write(&self, w: &mut cdr::Writer) {
        w.i32(self.stamp.sec);
        w.u32(self.stamp.nanosec);
        w.string(&self.frame_id);
    }
}

/// Why a message could not be decoded. Offsets are bytes from the start of the message.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MsgError {
    #[error("truncated at byte {offset}: {field} needs {needed} more bytes")]
    Truncated {
        offset: usize,
        needed: usize,
        field: &'static str,
    },
    #[error(
        "unsupported CDR encapsulation 0x{id:04x} (expected XCDR1 0x0000/0x0001 or XCDR2 0x0006/0x0007)"
    )]
    Encapsulation { id: u16 },
    #[error("field {field} at byte {offset} is not UTF-8")]
    Utf8 { offset: usize, field: &'static str },
    #[error("point field `{name}`: unknown datatype {datatype}")]
    Datatype { name: String, datatype: u8 },
    #[error("point cloud layout: {0}")]
    Layout(String),
    #[error("point field `{0}` missing")]
    MissingField(String),
}

/// A ROS 2 MCAP writer (1 MiB zstd chunks, single-threaded so that the bytes are the same on
/// every machine) with the `TFMessage` and `PointCloud2` schemas: the writer and the two
/// schema ids.
pub fn ros2_writer<W: std::io::Write + std::io::Seek>(
    out: W,
) -> Result<(mcap::Writer<W>, u16, u16), mcap::McapError> {
    let opts = mcap::WriteOptions::new()
        .profile("ros2")
        .library(concat!("digit-planner ", env!("CARGO_PKG_VERSION")))
        .compression(Some(mcap::Compression::Zstd))
        .compression_threads(0)
        .chunk_size(Some(1 << 20));
    let mut w = mcap::Writer::with_options(out, opts)?;
    let tf_schema = w.add_schema(
        "tf2_msgs/msg/TFMessage",
        "ros2msg",
        TFMESSAGE_SCHEMA.as_bytes(),
    )?;
    let pc_schema = w.add_schema(
        "sensor_msgs/msg/PointCloud2",
        "ros2msg",
        POINTCLOUD2_SCHEMA.as_bytes(),
    )?;
    Ok((w, tf_schema, pc_schema))
}
