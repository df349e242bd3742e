//! Ingest over MCAP files of every supported encoding, built here byte by byte: ROS 2 CDR
//! (XCDR1/XCDR2, both byte orders), ROS 1, Foxglove JSON; transforms present, late, missing
//! or absent; truncated files.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::io::Cursor;

use base64::Engine;
use pipeline::ingest::{IngestConfig, SensorCloud, ingest};
use pipeline::msg::{
    Datatype, Header, PointCloud2, PointField, TfMessage, Time, Transform, TransformStamped,
};

const REAL: &[u8] = include_bytes!("../data/pointcloud2_32ring_cloudini.cdr");

struct Mcap {
    w: mcap::Writer<Cursor<Vec<u8>>>,
    channels: BTreeMap<String, u16>,
    seq: u32,
}

impl Mcap {
    fn new() -> Self {
        Self::with_options(mcap::WriteOptions::new())
    }
    fn with_options(opts: mcap::WriteOptions) -> Self {
        Mcap {
            w: opts.create(Cursor::new(Vec::new())).unwrap(),
            channels: BTreeMap::new(),
            seq: 0,
        }
    }
    fn msg(&mut self, topic: &str, schema: &str, encoding: &str, t_ns: u64, data: &[u8]) {
        let id = match self.channels.get(topic) {
            Some(&id) => id,
            None => {
                let s = self
                    .w
                    .add_schema(
                        schema,
                        if encoding == "json" {
                            "jsonschema"
                        } else {
                            "ros2msg"
                        },
                        b"",
                    )
                    .unwrap();
                let id = self
                    .w
                    .add_channel(s, topic, encoding, &BTreeMap::new())
                    .unwrap();
                self.channels.insert(topic.to_string(), id);
                id
            }
        };
        self.seq += 1;
        let h = mcap::records::MessageHeader {
            channel_id: id,
            sequence: self.seq,
            log_time: t_ns,
            publish_time: t_ns,
        };
        self.w.write_to_known_channel(&h, data).unwrap();
    }
    fn finish(mut self) -> Vec<u8> {
        self.w.finish().unwrap();
        self.w.into_inner().into_inner()
    }
}

fn run(bytes: &[u8], cfg: &IngestConfig) -> (Vec<SensorCloud>, pipeline::ingest::IngestSummary) {
    let mut clouds = vec![];
    let s = ingest(Cursor::new(bytes), "test.mcap", cfg, |c| clouds.push(c)).unwrap();
    (clouds, s)
}

fn tf(parent: &str, child: &str, t_ns: u64, xyz: [f64; 3]) -> TfMessage {
    TfMessage {
        transforms: vec![TransformStamped {
            header: Header {
                stamp: Time::from_nanos(t_ns),
                frame_id: parent.into(),
            },
            child_frame_id: child.into(),
            transform: Transform {
                translation: xyz,
                rotation_xyzw: [0.0, 0.0, 0.0, 1.0],
            },
        }],
    }
}

/// Two points in `frame` at (1, 0, 0) and (0, 2, 0), plus one NaN and one zero point.
fn cloud(frame: &str, t_ns: u64) -> PointCloud2 {
    let mut data = vec![];
    for p in [
        [1.0f32, 0.0, 0.0],
        [0.0, 2.0, 0.0],
        [f32::NAN, 0.0, 0.0],
        [0.0, 0.0, 0.0],
    ] {
        for v in p {
            data.extend(v.to_le_bytes());
        }
    }
    PointCloud2 {
        header: Header {
            stamp: Time::from_nanos(t_ns),
            frame_id: frame.into(),
        },
        height: 1,
        width: 4,
        fields: vec![
            PointField::new("x", 0, Datatype::F32),
            PointField::new("y", 4, Datatype::F32),
            PointField::new("z", 8, Datatype::F32),
        ],
        is_bigendian: false,
        point_step: 12,
        row_step: 48,
        data,
        is_dense: false,
    }
}

const S: u64 = 1_000_000_000;

#[test]
fn cdr_clouds_are_brought_into_map_with_interpolated_tf() {
    let mut m = Mcap::new();
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("base_link", "lidar", 0, [0.0, 0.0, 1.0]).to_cdr(),
    );
    m.msg(
        "/tf",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        10 * S,
        &tf("map", "base_link", 10 * S, [0.0, 0.0, 0.0]).to_cdr(),
    );
    // The cloud comes before the transform after its stamp: it must wait for it.
    m.msg(
        "/points",
        "sensor_msgs/msg/PointCloud2",
        "cdr",
        11 * S,
        &cloud("lidar", 11 * S).to_cdr(),
    );
    m.msg(
        "/tf",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        12 * S,
        &tf("map", "base_link", 12 * S, [2.0, 0.0, 0.0]).to_cdr(),
    );
    // No transform at 20 s: skipped and counted, not guessed.
    m.msg(
        "/points",
        "sensor_msgs/msg/PointCloud2",
        "cdr",
        20 * S,
        &cloud("lidar", 20 * S).to_cdr(),
    );
    let (clouds, s) = run(&m.finish(), &IngestConfig::default());
    assert_eq!(clouds.len(), 1);
    let c = &clouds[0];
    assert!(c.has_tf);
    assert_eq!(c.points, vec![[2.0, 0.0, 1.0], [1.0, 2.0, 1.0]]);
    assert_eq!(c.origin, [1.0, 0.0, 1.0]);
    assert_eq!(
        (
            s.stats.clouds,
            s.stats.dropped_invalid,
            s.stats.skipped_no_tf
        ),
        (1, 2, 1)
    );
    assert!(
        s.warnings
            .iter()
            .any(|w| w.contains("/points message 1") && w.contains("skipped")),
        "{:?}",
        s.warnings
    );
    assert_eq!(s.trajectory.len(), 2);
}

/// XCDR2 and big-endian encapsulations of the same cloud, written by hand.
#[test]
fn xcdr2_and_big_endian_clouds() {
    fn encode(big: bool, id: u8) -> Vec<u8> {
        let c = cloud("lidar", 5 * S);
        let mut b = vec![0, id, 0, 0];
        let u32b = |v: u32| {
            if big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let pad = |b: &mut Vec<u8>| {
            while !(b.len() - 4).is_multiple_of(4) {
                b.push(0)
            }
        };
        b.extend(u32b(5));
        b.extend(u32b(0));
        b.extend(u32b(6));
        b.extend(b"lidar\0");
        pad(&mut b);
        b.extend(u32b(1));
        b.extend(u32b(4));
        b.extend(u32b(3));
        for f in &c.fields {
            pad(&mut b);
            b.extend(u32b(f.name.len() as u32 + 1));
            b.extend(f.name.as_bytes());
            b.push(0);
            pad(&mut b);
            b.extend(u32b(f.offset));
            b.push(f.datatype);
            pad(&mut b);
            b.extend(u32b(1));
        }
        b.push(0); // point data stays little-endian
        pad(&mut b);
        b.extend(u32b(12));
        b.extend(u32b(48));
        b.extend(u32b(48));
        b.extend(&c.data);
        b.push(0);
        b
    }
    for (big, id) in [(true, 0x00), (false, 0x07), (true, 0x06)] {
        let mut m = Mcap::new();
        m.msg(
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            "cdr",
            0,
            &tf("map", "lidar", 0, [0.0, 0.0, 0.0]).to_cdr(),
        );
        m.msg(
            "/points",
            "sensor_msgs/msg/PointCloud2",
            "cdr",
            5 * S,
            &encode(big, id),
        );
        let (clouds, _) = run(&m.finish(), &IngestConfig::default());
        assert_eq!(
            clouds[0].points,
            vec![[1.0, 0.0, 0.0], [0.0, 2.0, 0.0]],
            "encapsulation {id}"
        );
    }
}

fn ros1_cloud(c: &PointCloud2) -> Vec<u8> {
    let mut b = vec![];
    let s = |b: &mut Vec<u8>, x: &str| {
        b.extend((x.len() as u32).to_le_bytes());
        b.extend(x.as_bytes());
    };
    b.extend(0u32.to_le_bytes()); // seq
    b.extend((c.header.stamp.sec as u32).to_le_bytes());
    b.extend(c.header.stamp.nanosec.to_le_bytes());
    s(&mut b, &c.header.frame_id);
    b.extend(c.height.to_le_bytes());
    b.extend(c.width.to_le_bytes());
    b.extend((c.fields.len() as u32).to_le_bytes());
    for f in &c.fields {
        s(&mut b, &f.name);
        b.extend(f.offset.to_le_bytes());
        b.push(f.datatype);
        b.extend(f.count.to_le_bytes());
    }
    b.push(0);
    b.extend(c.point_step.to_le_bytes());
    b.extend(c.row_step.to_le_bytes());
    b.extend((c.data.len() as u32).to_le_bytes());
    b.extend(&c.data);
    b.push(0);
    b
}

fn ros1_tf(m: &TfMessage) -> Vec<u8> {
    let mut b = vec![];
    b.extend((m.transforms.len() as u32).to_le_bytes());
    for t in &m.transforms {
        b.extend(0u32.to_le_bytes());
        b.extend((t.header.stamp.sec as u32).to_le_bytes());
        b.extend(t.header.stamp.nanosec.to_le_bytes());
        for x in [&t.header.frame_id, &t.child_frame_id] {
            b.extend((x.len() as u32).to_le_bytes());
            b.extend(x.as_bytes());
        }
        for v in t
            .transform
            .translation
            .iter()
            .chain(&t.transform.rotation_xyzw)
        {
            b.extend(v.to_le_bytes());
        }
    }
    b
}

#[test]
fn ros1_bags_converted_to_mcap() {
    let mut m = Mcap::new();
    m.msg(
        "/tf",
        "tf/tfMessage",
        "ros1",
        0,
        &ros1_tf(&tf("map", "lidar", 0, [1.0, 0.0, 0.0])),
    );
    m.msg(
        "/tf",
        "tf/tfMessage",
        "ros1",
        2 * S,
        &ros1_tf(&tf("map", "lidar", 2 * S, [3.0, 0.0, 0.0])),
    );
    m.msg(
        "/velodyne",
        "sensor_msgs/PointCloud2",
        "ros1",
        S,
        &ros1_cloud(&cloud("lidar", S)),
    );
    let (clouds, s) = run(&m.finish(), &IngestConfig::default());
    assert_eq!(s.stats.clouds, 1, "{:?}", s.warnings);
    assert_eq!(clouds[0].points, vec![[3.0, 0.0, 0.0], [2.0, 2.0, 0.0]]);
}

#[test]
fn foxglove_json_clouds_and_frame_transforms() {
    // float64 x, int16 y (Foxglove type 4), uint8 z (type 1): Foxglove's codes, not ROS's.
    let mut data = vec![];
    for (x, y, z) in [(1.5f64, -2i16, 3u8), (0.25, 7, 0)] {
        data.extend(x.to_le_bytes());
        data.extend(y.to_le_bytes());
        data.push(z);
        data.push(0);
    }
    let cloud = serde_json::json!({
        "timestamp": {"sec": 1, "nsec": 0},
        "frame_id": "cam",
        "pose": {"position": {"x": 0.0, "y": 0.0, "z": 1.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
        "point_stride": 12,
        "fields": [{"name": "x", "offset": 0, "type": 8}, {"name": "y", "offset": 8, "type": 4}, {"name": "z", "offset": 10, "type": 1}],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    });
    let tfs = serde_json::json!({"transforms": [{
        "timestamp": {"sec": 0, "nsec": 0}, "parent_frame_id": "map", "child_frame_id": "cam",
        "translation": {"x": 10.0, "y": 0.0, "z": 0.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}]});
    let one = serde_json::json!({
        "timestamp": {"sec": 2, "nsec": 0}, "parent_frame_id": "map", "child_frame_id": "cam",
        "translation": {"x": 10.0, "y": 0.0, "z": 0.0}, "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let mut m = Mcap::new();
    m.msg(
        "/tf",
        "foxglove.FrameTransforms",
        "json",
        0,
        tfs.to_string().as_bytes(),
    );
    m.msg(
        "/cloud",
        "foxglove.PointCloud",
        "json",
        S,
        cloud.to_string().as_bytes(),
    );
    m.msg(
        "/tf2",
        "foxglove.FrameTransform",
        "json",
        2 * S,
        one.to_string().as_bytes(),
    );
    let (clouds, s) = run(&m.finish(), &IngestConfig::default());
    assert_eq!(s.stats.clouds, 1, "{:?}", s.warnings);
    // The cloud's pose lifts it by 1 m in `cam`, then `cam` sits at x = 10 in map.
    assert_eq!(clouds[0].points, vec![[11.5, -2.0, 4.0], [10.25, 7.0, 1.0]]);
    assert_eq!(clouds[0].origin, [10.0, 0.0, 1.0]);
}

/// A recording of the real 32-ring sweep with no TF at all: processed in its own frame and
/// levelled by the ground fit, which finds the floor about 1 m below (not the vehicle's roof).
#[test]
fn real_sweep_without_tf_is_levelled_by_its_ground() {
    let mut m = Mcap::new();
    m.msg("/lidar", "sensor_msgs/msg/PointCloud2", "cdr", 0, REAL);
    let (clouds, s) = run(&m.finish(), &IngestConfig::default());
    assert_eq!(s.stats.clouds, 1);
    assert!(!clouds[0].has_tf);
    assert!(s.warnings.iter().any(|w| w.contains("no transforms")));
    assert!(
        s.stats.dropped_invalid > 1000,
        "zero points dropped: {}",
        s.stats.dropped_invalid
    );
    let mut g = pipeline::ground::GroundEstimator::new(Default::default());
    let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let seg = g.segment(&clouds[0], &mut rng).unwrap();
    let below = seg.plane.height([0.0, 0.0, 0.0]);
    assert!(
        (0.95..1.1).contains(&below),
        "floor {below} m below the sensor"
    );
    assert!(
        (1.0..5.0).contains(&seg.plane.tilt_deg()),
        "tilt {}",
        seg.plane.tilt_deg()
    );
    assert!((seg.origin.h - below).abs() < 1e-9);
    // An uneven outdoor surface: a few thousand returns lie within 5 cm of the best plane.
    assert!(
        seg.ground.len() > 4000,
        "{} ground points of {}",
        seg.ground.len(),
        clouds[0].points.len()
    );
}

#[test]
fn truncated_and_foreign_files_are_clear_errors() {
    // Small chunks, so that a cut leaves whole chunks before it.
    let mut m = Mcap::with_options(mcap::WriteOptions::new().chunk_size(Some(64)));
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("map", "lidar", 0, [0.0; 3]).to_cdr(),
    );
    for k in 0..5 {
        m.msg(
            "/points",
            "sensor_msgs/msg/PointCloud2",
            "cdr",
            k * S,
            &cloud("lidar", k * S).to_cdr(),
        );
    }
    let bytes = m.finish();
    // Nothing readable: an error naming the file.
    let e = ingest(
        Cursor::new(&bytes[..10]),
        "cut.mcap",
        &IngestConfig::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("cut.mcap"), "{e}");
    // Cut short: what is complete is replayed, with one warning; --strict refuses it.
    for (cut, clouds) in [(bytes.len() / 3, 1..=4), (bytes.len() - 10, 5..=5)] {
        let mut n = 0;
        let s = ingest(
            Cursor::new(&bytes[..cut]),
            "cut.mcap",
            &IngestConfig::default(),
            |_| n += 1,
        )
        .unwrap();
        assert!(clouds.contains(&n), "cut at {cut}: {n} clouds");
        assert_eq!(s.damage.len(), 1, "{:?}", s.damage);
        let w: Vec<_> = s
            .warnings
            .iter()
            .filter(|w| w.contains("damaged at byte"))
            .collect();
        assert_eq!(w.len(), 1, "{:?}", s.warnings);
        assert!(
            w[0].contains("cut.mcap") && w[0].contains("cut short"),
            "{w:?}"
        );
        let strict = IngestConfig {
            strict: true,
            ..Default::default()
        };
        let e = ingest(Cursor::new(&bytes[..cut]), "cut.mcap", &strict, |_| {}).unwrap_err();
        assert!(
            e.to_string().contains("cut.mcap") && e.to_string().contains("--strict"),
            "{e}"
        );
    }
    let e = ingest(
        Cursor::new(b"not an mcap at all".to_vec()),
        "x.txt",
        &IngestConfig::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("x.txt") && e.to_string().contains("not a readable MCAP"),
        "{e}"
    );
    // A corrupt message is skipped and named, the rest goes on.
    let mut m = Mcap::new();
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("map", "lidar", 0, [0.0; 3]).to_cdr(),
    );
    m.msg(
        "/points",
        "sensor_msgs/msg/PointCloud2",
        "cdr",
        S,
        &cloud("lidar", S).to_cdr()[..40],
    );
    m.msg(
        "/points",
        "sensor_msgs/msg/PointCloud2",
        "cdr",
        2 * S,
        &cloud("lidar", 2 * S).to_cdr(),
    );
    let (clouds, s) = run(&m.finish(), &IngestConfig::default());
    assert_eq!((clouds.len(), s.stats.skipped_undecodable), (1, 1));
    assert!(
        s.warnings.iter().any(|w| w.contains("/points message 0")),
        "{:?}",
        s.warnings
    );
    // Only non-cloud topics: an error naming what is expected.
    let mut m = Mcap::new();
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("map", "lidar", 0, [0.0; 3]).to_cdr(),
    );
    let e = ingest(
        Cursor::new(m.finish()),
        "tf.mcap",
        &IngestConfig::default(),
        |_| {},
    )
    .unwrap_err();
    assert!(e.to_string().contains("no point-cloud topic"), "{e}");
}

/// Memory is bounded: a long recording streams through with few clouds in flight.
#[test]
fn long_recordings_stream_with_few_clouds_pending() {
    let mut m = Mcap::new();
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("base_link", "lidar", 0, [0.0; 3]).to_cdr(),
    );
    for k in 0..2000u64 {
        let t = k * S / 10;
        m.msg(
            "/tf",
            "tf2_msgs/msg/TFMessage",
            "cdr",
            t,
            &tf("map", "base_link", t, [k as f64 * 0.01, 0.0, 0.0]).to_cdr(),
        );
        if k % 2 == 1 {
            m.msg(
                "/points",
                "sensor_msgs/msg/PointCloud2",
                "cdr",
                t,
                &cloud("lidar", t).to_cdr(),
            );
        }
    }
    let bytes = m.finish();
    let mut most_points_held = 0;
    let mut count = 0;
    let s = ingest(
        Cursor::new(&bytes),
        "long.mcap",
        &IngestConfig::default(),
        |c| {
            count += 1;
            most_points_held = most_points_held.max(c.points.len());
        },
    )
    .unwrap();
    assert_eq!(count, 1000);
    assert!(
        s.stats.max_pending <= 2,
        "{} clouds were held at once",
        s.stats.max_pending
    );
}

/// The real 32-ring sweep under a TF tree of static sensor frames only (as an Ouster driver
/// publishes `os1_sensor -> os1_lidar`): planning frame the tree's root, chosen with no flags,
/// and the floor found about 1 m below the sensor.
#[test]
fn real_sweep_under_static_sensor_frames_finds_its_floor() {
    let frame = PointCloud2::from_cdr(REAL).unwrap().header.frame_id;
    let (clouds, s) = run(&m_with_static(&frame), &IngestConfig::default());
    assert_eq!(s.frames.planning, "os1_sensor", "{:?}", s.frames);
    assert!(s.frames.planning_why.contains("root"), "{:?}", s.frames);
    assert!(clouds[0].has_tf);
    assert_eq!(
        s.sensors["/os1/points"].kind,
        pipeline::ingest::SensorKind::Lidar
    );
    let mut g = pipeline::ground::GroundEstimator::new(Default::default());
    let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(1);
    let seg = g.segment(&clouds[0], &mut rng).unwrap();
    let below = seg.plane.height([0.0, 0.0, 0.0]);
    assert!(
        (0.95..1.1).contains(&below),
        "floor {below} m below the sensor"
    );
    assert_eq!(g.floor().map(|f| f.z_m), Some(-1.0));
    // Naming a frame the recording lacks: every cloud skipped, and the warning lists the
    // recording's frames and the flag.
    let cfg = IngestConfig {
        planning_frame: Some("map".into()),
        ..Default::default()
    };
    let (clouds, s) = run(&m_with_static(&frame), &cfg);
    assert!(clouds.is_empty());
    assert!(
        s.warnings
            .iter()
            .any(|w| w.contains("skipped") && w.contains("os1_sensor") && w.contains("--frame")),
        "{:?}",
        s.warnings
    );
}

/// The real sweep in `frame`, under a static `os1_sensor -> frame` (identity) only.
fn m_with_static(frame: &str) -> Vec<u8> {
    let mut m = Mcap::new();
    m.msg(
        "/tf_static",
        "tf2_msgs/msg/TFMessage",
        "cdr",
        0,
        &tf("os1_sensor", frame, 0, [0.0; 3]).to_cdr(),
    );
    m.msg("/os1/points", "sensor_msgs/msg/PointCloud2", "cdr", 0, REAL);
    m.finish()
}
