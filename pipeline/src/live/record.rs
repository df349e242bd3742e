//! Session recordings (`map --record`): an MCAP of exactly the frames a live map consumed, in
//! that order, as ROS 2 messages `replay` reads back into the same map: one
//! `sensor_msgs/msg/PointCloud2` channel per stream (`/` + the stream's name, or a ROS topic as
//! it is; points in the
//! sensor's frame, `x y z` float32, LiDAR clouds with a per-point `t` of zero, for they are
//! de-skewed already), and `/tf` with `world -> base_link` and `base_link -> sensor` per frame,
//! the transforms as the map used them. Stamps are the frames' own. Written in 1 MiB zstd
//! chunks as it goes, so a killed process leaves a file `replay` reads up to its last chunk
//! (zstd, not lz4: lz4's file is 1.7 times the size for 0.6 times the CPU, measured on a
//! session; the points come rounded by the live map, `ingest.live_point_step_m`, which is
//! what makes them compress at all).

use std::collections::BTreeMap;
use std::io::{Seek, Write};

use nalgebra::Isometry3;

use crate::ingest::SensorKind;
use crate::msg::{
    Datatype, Header, PointCloud2, PointField, TfMessage, Time, Transform, TransformStamped,
};

/// The name of the MCAP metadata record describing the session.
pub const SESSION_METADATA: &str = "digit-planner/session";

/// The frame a stream's points are recorded in: its name as a frame id (optical for cameras,
/// as ROS names them).
pub fn sensor_frame(stream: &str, kind: SensorKind) -> String {
    let base: String = stream
        .trim_start_matches('/')
        .trim_end_matches("/points")
        .trim_end_matches("/depth")
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    match kind {
        SensorKind::Lidar => base,
        SensorKind::Depth => format!("{base}_optical"),
    }
}

/// A stream's topic: `/` + its name (a ROS topic, already absolute, as it is).
pub fn topic_of(stream: &str) -> String {
    match stream.strip_prefix('/') {
        Some(_) => stream.to_string(),
        None => format!("/{stream}"),
    }
}

/// Writes a session as it goes.
pub struct SessionRecorder<W: Write + Seek> {
    w: mcap::Writer<W>,
    tf: u16,
    pc_schema: u16,
    clouds: BTreeMap<String, u16>,
    /// JSON channels (`/deploy/...`), by topic.
    events: BTreeMap<String, u16>,
    seq: BTreeMap<u16, u32>,
    pub frames: u64,
}

impl<W: Write + Seek> std::fmt::Debug for SessionRecorder<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SessionRecorder")
            .field("frames", &self.frames)
            .finish_non_exhaustive()
    }
}

impl<W: Write + Seek> SessionRecorder<W> {
    /// A recording with `metadata` (the config, the seed, each stream's kind...).
    pub fn new(out: W, metadata: BTreeMap<String, String>) -> Result<Self, mcap::McapError> {
        let (mut w, tf_schema, pc_schema) = crate::msg::ros2_writer(out)?;
        let tf = w.add_channel(tf_schema, "/tf", "cdr", &BTreeMap::new())?;
        w.write_metadata(&mcap::records::Metadata {
            name: SESSION_METADATA.to_string(),
            metadata,
        })?;
        Ok(SessionRecorder {
            w,
            tf,
            pc_schema,
            clouds: BTreeMap::new(),
            events: BTreeMap::new(),
            seq: BTreeMap::new(),
            frames: 0,
        })
    }

    fn write(&mut self, ch: u16, stamp_ns: u64, data: &[u8]) -> Result<(), mcap::McapError> {
        let s = self.seq.entry(ch).or_insert(0);
        *s += 1;
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: *s,
                log_time: stamp_ns,
                publish_time: stamp_ns,
            },
            data,
        )
    }

    /// Records one frame as the map consumed it.
    pub fn add(
        &mut self,
        stream: &str,
        kind: SensorKind,
        stamp_ns: u64,
        points: &[[f32; 3]],
        world_from_base: &Isometry3<f64>,
        base_from_sensor: &Isometry3<f64>,
    ) -> Result<(), mcap::McapError> {
        let frame = sensor_frame(stream, kind);
        let stamp = Time::from_nanos(stamp_ns);
        let at = |parent: &str, child: &str, t: &Isometry3<f64>| TransformStamped {
            header: Header {
                stamp,
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform::from_isometry(t),
        };
        let tf = TfMessage {
            transforms: vec![
                at("world", "base_link", world_from_base),
                at("base_link", &frame, base_from_sensor),
            ],
        };
        let ch = match self.clouds.get(stream) {
            Some(c) => *c,
            None => {
                let c = self.w.add_channel(
                    self.pc_schema,
                    &topic_of(stream),
                    "cdr",
                    &BTreeMap::new(),
                )?;
                self.clouds.insert(stream.to_string(), c);
                c
            }
        };
        let tf_ch = self.tf;
        self.write(tf_ch, stamp_ns, &tf.to_cdr())?;
        self.write(ch, stamp_ns, &cloud(points, kind, &frame, stamp).to_cdr())?;
        self.frames += 1;
        Ok(())
    }

    /// Records an event of the walk (a reported pose, a command, a replan) as JSON on `topic`,
    /// a channel with no schema that `replay` passes over.
    pub fn add_event(
        &mut self,
        topic: &str,
        stamp_ns: u64,
        value: &serde_json::Value,
    ) -> Result<(), mcap::McapError> {
        let ch = match self.events.get(topic) {
            Some(c) => *c,
            None => {
                let c = self.w.add_channel(0, topic, "json", &BTreeMap::new())?;
                self.events.insert(topic.to_string(), c);
                c
            }
        };
        self.write(ch, stamp_ns, value.to_string().as_bytes())
    }

    /// Closes the recording (the summary and the footer).
    pub fn finish(mut self) -> Result<W, mcap::McapError> {
        self.w.finish()?;
        Ok(self.w.into_inner())
    }
}

/// The points as a dense `PointCloud2`: `x y z` float32, and for a LiDAR a per-point `t`
/// (zero: de-skewed) so that `replay` knows it for one.
fn cloud(points: &[[f32; 3]], kind: SensorKind, frame: &str, stamp: Time) -> PointCloud2 {
    let mut fields = vec![
        PointField::new("x", 0, Datatype::F32),
        PointField::new("y", 4, Datatype::F32),
        PointField::new("z", 8, Datatype::F32),
    ];
    let step = match kind {
        SensorKind::Lidar => {
            fields.push(PointField::new("t", 12, Datatype::F32));
            16
        }
        SensorKind::Depth => 12,
    };
    let mut data = Vec::with_capacity(points.len() * step);
    for p in points {
        for v in p {
            data.extend_from_slice(&v.to_le_bytes());
        }
        if step == 16 {
            data.extend_from_slice(&0f32.to_le_bytes());
        }
    }
    PointCloud2 {
        header: Header {
            stamp,
            frame_id: frame.into(),
        },
        height: 1,
        width: points.len() as u32,
        fields,
        is_bigendian: false,
        point_step: step as u32,
        row_step: (step * points.len()) as u32,
        data,
        is_dense: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::{Cursor, Read};

    /// Counts what is read through it.
    struct Counted<R> {
        inner: R,
        read: usize,
    }

    impl<R: Read> Read for Counted<R> {
        fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
            let n = self.inner.read(buf)?;
            self.read += n;
            Ok(n)
        }
    }

    /// A session's metadata is found before its first message, and the rest is not read; a
    /// file whose record of that name comes after a message has none.
    #[test]
    fn a_sessions_metadata_is_read_from_its_head_alone() {
        let meta = BTreeMap::from([("config".to_string(), "[grid]\nforget = true\n".to_string())]);
        let mut rec = SessionRecorder::new(Cursor::new(Vec::new()), meta.clone()).unwrap();
        let points: Vec<[f32; 3]> = (0..20_000).map(|i| [i as f32 * 1e-3, 1.0, 0.5]).collect();
        let pose = Isometry3::identity();
        for k in 0..20 {
            rec.add(
                "lidar",
                SensorKind::Lidar,
                k * 100_000_000,
                &points,
                &pose,
                &pose,
            )
            .unwrap();
        }
        let bytes = rec.finish().unwrap().into_inner();
        let mut r = Counted {
            inner: Cursor::new(&bytes),
            read: 0,
        };
        let found = crate::ingest::leading_metadata(&mut r, "s.mcap", SESSION_METADATA).unwrap();
        assert_eq!(found, Some(meta.clone()));
        assert!(
            r.read < bytes.len() / 4,
            "read {} of {} bytes",
            r.read,
            bytes.len()
        );

        // The same record after a message.
        let mut w = mcap::Writer::new(Cursor::new(Vec::new())).unwrap();
        let ch = w
            .add_channel(0, "/events", "json", &BTreeMap::new())
            .unwrap();
        let header = mcap::records::MessageHeader {
            channel_id: ch,
            sequence: 1,
            log_time: 1,
            publish_time: 1,
        };
        w.write_to_known_channel(&header, b"{}").unwrap();
        w.write_metadata(&mcap::records::Metadata {
            name: SESSION_METADATA.to_string(),
            metadata: meta,
        })
        .unwrap();
        w.finish().unwrap();
        let late = w.into_inner().into_inner();
        let found =
            crate::ingest::leading_metadata(Cursor::new(&late), "late.mcap", SESSION_METADATA);
        assert_eq!(found.unwrap(), None);
        // Not an MCAP at all: an error that names the file.
        let e = crate::ingest::leading_metadata(&b"not an mcap"[..], "x.txt", SESSION_METADATA)
            .unwrap_err();
        assert!(e.to_string().contains("x.txt"), "{e}");
    }
}
