//! Recordings as they come from the field, made here at run time from the bundled ones and
//! replayed with no flags: a TF tree rooted at `odom`; `map -> odom -> base_link` with a
//! localiser's correction; one standing pose whose TF holds only static sensor frames, with the
//! floor 1.8 m below the sensor (a car roof); a Foxglove JSON conversion whose clouds keep only
//! `x, y, z`, lose their organisation and carry plain frame names; copies cut short and with a
//! corrupt chunk. Each is scored against the bundled ground truth.
//!
//! The conversions use only the `mcap` crate and the message codecs, not the simulator.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;
use std::io::Cursor;

use base64::Engine;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use pipeline::grid::{Cell, OccupancyGrid, read_map};
use pipeline::ingest::SensorKind;
use pipeline::msg::{PointCloud2, TfMessage, Time, Transform, TransformStamped};
use pipeline::perception::{Perception, perceive};

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

pub(crate) fn bundled(name: &str) -> Vec<u8> {
    std::fs::read(root().join(format!("recordings/{name}.mcap"))).unwrap()
}

pub(crate) fn gt(name: &str) -> OccupancyGrid {
    read_map(&root().join(format!("recordings/{name}_gt.yaml"))).unwrap()
}

/// One message, as read from or written to a file.
#[derive(Clone)]
pub(crate) struct Msg {
    pub topic: String,
    pub schema: String,
    pub encoding: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

pub(crate) fn read(bytes: &[u8]) -> (Vec<Msg>, BTreeMap<String, BTreeMap<String, String>>) {
    let msgs = mcap::MessageStream::new(bytes)
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            Msg {
                topic: m.channel.topic.clone(),
                schema: m
                    .channel
                    .schema
                    .as_ref()
                    .map(|s| s.name.clone())
                    .unwrap_or_default(),
                encoding: m.channel.message_encoding.clone(),
                log_time: m.log_time,
                data: m.data.into_owned(),
            }
        })
        .collect();
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let mut meta = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, idx).unwrap();
        meta.insert(m.name, m.metadata);
    }
    (msgs, meta)
}

pub(crate) fn write(msgs: &[Msg], meta: &BTreeMap<String, BTreeMap<String, String>>) -> Vec<u8> {
    let mut w = mcap::WriteOptions::new()
        .chunk_size(Some(256 << 10))
        .create(Cursor::new(Vec::new()))
        .unwrap();
    let mut channels: BTreeMap<String, u16> = BTreeMap::new();
    for (seq, m) in msgs.iter().enumerate() {
        let id = match channels.get(&m.topic) {
            Some(&id) => id,
            None => {
                let schema_enc = if m.encoding == "json" {
                    "jsonschema"
                } else {
                    "ros2msg"
                };
                let s = w.add_schema(&m.schema, schema_enc, b"").unwrap();
                let id = w
                    .add_channel(s, &m.topic, &m.encoding, &BTreeMap::new())
                    .unwrap();
                channels.insert(m.topic.clone(), id);
                id
            }
        };
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: id,
                sequence: seq as u32,
                log_time: m.log_time,
                publish_time: m.log_time,
            },
            &m.data,
        )
        .unwrap();
    }
    for (name, m) in meta {
        w.write_metadata(&mcap::records::Metadata {
            name: name.clone(),
            metadata: m.clone(),
        })
        .unwrap();
    }
    w.finish().unwrap();
    w.into_inner().into_inner()
}

fn run(bytes: &[u8], name: &str) -> Perception {
    perceive(Cursor::new(bytes), name, &pipeline::Config::default()).unwrap()
}

/// Every TF message rewritten by `f`.
pub(crate) fn map_tf(msgs: &[Msg], mut f: impl FnMut(&Msg, TfMessage) -> TfMessage) -> Vec<Msg> {
    msgs.iter()
        .map(|m| {
            if m.schema != "tf2_msgs/msg/TFMessage" {
                return m.clone();
            }
            let tf = f(m, TfMessage::from_cdr(&m.data).unwrap());
            Msg {
                data: tf.to_cdr(),
                ..m.clone()
            }
        })
        .collect()
}

fn iso(t: &Transform) -> Isometry3<f64> {
    pipeline::ingest::tf::isometry(t).unwrap()
}

/// Agreement of a perceived grid with a reference (ground truth or another map), with a
/// 1-cell tolerance; `to_ref` and `from_ref` map points between the perceived grid's frame and
/// the reference's.
#[derive(Debug)]
struct Score {
    /// Perceived occupied cells with a reference obstacle within one cell.
    precision: f64,
    /// Reference obstacle cells in view (beside a reference-free cell that the perceived map
    /// saw free) with a perceived obstacle within one cell.
    recall: f64,
}

fn occupied_near(g: &OccupancyGrid, p: [f64; 2]) -> bool {
    let r = g.resolution_m;
    (-1..=1).any(|dy| {
        (-1..=1).any(|dx| {
            g.cell_of([p[0] + dx as f64 * r, p[1] + dy as f64 * r])
                .is_some_and(|(c, rr)| g.get(c, rr) == Cell::Occupied)
        })
    })
}

fn cell_at(g: &OccupancyGrid, p: [f64; 2]) -> Option<Cell> {
    g.cell_of(p).map(|(c, r)| g.get(c, r))
}

fn score(
    p: &OccupancyGrid,
    reference: &OccupancyGrid,
    to_ref: impl Fn([f64; 2]) -> [f64; 2],
    from_ref: impl Fn([f64; 2]) -> [f64; 2],
) -> Score {
    let (mut occ, mut hit) = (0usize, 0usize);
    for r in 0..p.height {
        for c in 0..p.width {
            if p.get(c, r) == Cell::Occupied {
                occ += 1;
                hit += usize::from(occupied_near(reference, to_ref(p.cell_center(c, r))));
            }
        }
    }
    let (mut seen, mut found) = (0usize, 0usize);
    let res = reference.resolution_m;
    for r in 0..reference.height {
        for c in 0..reference.width {
            if reference.get(c, r) != Cell::Occupied {
                continue;
            }
            let q = reference.cell_center(c, r);
            let in_view = [(1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)]
                .iter()
                .any(|(dx, dy)| {
                    let n = [q[0] + dx * res, q[1] + dy * res];
                    cell_at(reference, n).is_some_and(|k| k != Cell::Occupied)
                        && cell_at(p, from_ref(n)) == Some(Cell::Free)
                });
            if in_view {
                seen += 1;
                found += usize::from(occupied_near(p, from_ref(q)));
            }
        }
    }
    Score {
        precision: hit as f64 / occ.max(1) as f64,
        recall: found as f64 / seen.max(1) as f64,
    }
}

fn identity(p: [f64; 2]) -> [f64; 2] {
    p
}

/// The bars for a copy scored against the ground truth: precision >= 0.9 and recall >= 0.85,
/// and never more than 0.01 below the original's own score. (lab_room's desks are seen edge-on
/// along the walls: the original itself reaches a recall of 0.83 there, so its copies are held
/// to the original's figure.)
fn meets_bars(name: &str, what: &str, s: &Score, original: &Score) {
    println!("{name} {what}: {s:?} (original {original:?})");
    assert!(s.precision >= 0.9, "{name} {what}: {s:?}");
    assert!(
        s.recall >= 0.85_f64.min(original.recall - 0.01),
        "{name} {what}: {s:?}, original {original:?}"
    );
    assert!(
        s.precision >= original.precision - 0.01 && s.recall >= original.recall - 0.01,
        "{name} {what}: {s:?}, original {original:?}"
    );
}

/// The grids are the same, cell for cell (origin, size, every cell).
fn same_map(a: &OccupancyGrid, b: &OccupancyGrid) -> bool {
    a == b
}

#[test]
fn odom_rooted_copies_give_the_original_map() {
    for name in ["lab_room", "paper_single", "paper_three"] {
        let original = bundled(name);
        let p0 = run(&original, name);
        let s0 = score(&p0.grid, &gt(name), identity, identity);
        println!("{name} original: {s0:?}");
        let (msgs, meta) = read(&original);

        // 1. odom -> base_link from odometry, no localiser.
        let odom = map_tf(&msgs, |_, mut tf| {
            for t in &mut tf.transforms {
                for f in [&mut t.header.frame_id, &mut t.child_frame_id] {
                    if f == "map" {
                        *f = "odom".into();
                    }
                }
            }
            tf
        });
        let p = run(&write(&odom, &meta), "odom.mcap");
        assert_eq!(p.summary.frames.planning, "odom", "{:?}", p.summary.frames);
        assert_eq!(p.summary.stats.skipped_no_tf, 0);
        assert!(same_map(&p.grid, &p0.grid), "{name}: odom copy differs");
        assert!(p.summary.trajectory.len() > 700);

        // 2. map -> odom -> base_link: odometry off by a drifting offset that a localiser
        //    corrects; the map in `map` is the original's.
        let drift = |t_ns: u64| {
            let s = (t_ns - msgs[0].log_time) as f64 * 1e-9;
            Isometry3::new(
                Vector3::new(0.8 + 0.01 * s, -0.5, 0.0),
                Vector3::new(0.0, 0.0, 0.3 + 0.002 * s),
            )
        };
        let chained = map_tf(&msgs, |m, mut tf| {
            if m.topic != "/tf" {
                return tf;
            }
            let mut out = Vec::new();
            for t in &tf.transforms {
                let stamp = t.header.stamp.as_nanos();
                let odom_from_map = drift(stamp);
                let mut ob = t.clone();
                ob.header.frame_id = "odom".into();
                ob.transform = Transform::from_isometry(&(odom_from_map * iso(&t.transform)));
                let mut mo = t.clone();
                mo.child_frame_id = "odom".into();
                mo.transform = Transform::from_isometry(&odom_from_map.inverse());
                out.extend([mo, ob]);
            }
            tf.transforms = out;
            tf
        });
        let p = run(&write(&chained, &meta), "chained.mcap");
        assert_eq!(p.summary.frames.planning, "map", "{:?}", p.summary.frames);
        let s = score(&p.grid, &gt(name), identity, identity);
        meets_bars(name, "map -> odom -> base_link", &s, &s0);
    }
}

/// Lowers every point of a cloud by `drop_m` along gravity (`map_from_sensor`'s z), as if the
/// sensor stood that much higher.
fn lower(cloud: &mut PointCloud2, map_from_sensor: &Isometry3<f64>, drop_m: f64) {
    let d = map_from_sensor.rotation.inverse() * Vector3::new(0.0, 0.0, -drop_m);
    let off: Vec<usize> = ["x", "y", "z"]
        .iter()
        .map(|n| cloud.fields.iter().find(|f| f.name == *n).unwrap().offset as usize)
        .collect();
    assert!(!cloud.is_bigendian);
    let step = cloud.point_step as usize;
    for i in 0..cloud.data.len() / step {
        for k in 0..3 {
            let at = i * step + off[k];
            let v = f32::from_le_bytes(cloud.data[at..at + 4].try_into().unwrap());
            cloud.data[at..at + 4].copy_from_slice(&((v as f64 + d[k]) as f32).to_le_bytes());
        }
    }
}

#[test]
fn a_standing_pose_with_static_frames_and_the_floor_far_below() {
    let name = "lab_room";
    let original = bundled(name);
    let p0 = run(&original, name);
    let (msgs, meta) = read(&original);
    let tree = &p0.summary.tf;
    // The clouds of one place: the first LiDAR sweep and each camera's first frame.
    let mut firsts: BTreeMap<String, (Msg, PointCloud2)> = BTreeMap::new();
    for m in &msgs {
        if m.schema == "sensor_msgs/msg/PointCloud2" && !firsts.contains_key(&m.topic) {
            firsts.insert(
                m.topic.clone(),
                (m.clone(), PointCloud2::from_cdr(&m.data).unwrap()),
            );
        }
    }
    let (_, lidar) = &firsts["/velodyne_points"];
    let t_l = lidar.header.stamp.as_nanos();
    let map_from_lidar = tree.lookup("map", &lidar.header.frame_id, t_l).unwrap();
    let map_from_base = tree.lookup("map", "base_link", t_l).unwrap();
    let o = map_from_lidar.translation.vector;
    let yaw = map_from_base.rotation.euler_angles().2;
    // The rig: at the LiDAR, level, heading as the robot; the floor will be 1.8 m below it.
    let map_from_rig = Isometry3::from_parts(
        Translation3::new(o.x, o.y, o.z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    );
    let drop_m = 1.8 - o.z;
    let mut out = Vec::new();
    let mut tf_static = TfMessage::default();
    for (i, (topic, (m, cloud))) in firsts.iter().enumerate() {
        let stamp = cloud.header.stamp.as_nanos();
        let map_from_sensor = tree.lookup("map", &cloud.header.frame_id, stamp).unwrap();
        let plain = if topic == "/velodyne_points" {
            "roof_lidar".to_string()
        } else {
            format!("camera_{i}")
        };
        tf_static.transforms.push(TransformStamped {
            header: pipeline::msg::Header {
                stamp: Time::from_nanos(t_l),
                frame_id: "rig".into(),
            },
            child_frame_id: plain.clone(),
            transform: Transform::from_isometry(&(map_from_rig.inverse() * map_from_sensor)),
        });
        let mut c = cloud.clone();
        lower(&mut c, &map_from_sensor, drop_m);
        c.header.frame_id = plain;
        out.push(Msg {
            data: c.to_cdr(),
            ..m.clone()
        });
    }
    out.insert(
        0,
        Msg {
            topic: "/tf_static".into(),
            schema: "tf2_msgs/msg/TFMessage".into(),
            encoding: "cdr".into(),
            log_time: t_l - 1,
            data: tf_static.to_cdr(),
        },
    );
    let p = run(&write(&out, &BTreeMap::new()), "standing.mcap");
    let _ = meta;
    assert_eq!(p.summary.frames.planning, "rig", "{:?}", p.summary.frames);
    assert_eq!(p.summary.frames.base, None);
    assert!(
        p.summary
            .warnings
            .iter()
            .any(|w| w.contains("no base frame"))
    );
    let floor = p.floor.as_ref().unwrap();
    let z = floor.fitted_z_m.unwrap();
    println!("standing: floor {floor:?}");
    assert!((z + 1.8).abs() <= 0.05, "floor at {z}, not -1.8");
    // Scored in the rig's frame: against the ground truth, and against the original's map in
    // the area this one sees.
    let rig_to_map = |q: [f64; 2]| {
        let p = map_from_rig * Point3::new(q[0], q[1], 0.0);
        [p.x, p.y]
    };
    let map_to_rig = |q: [f64; 2]| {
        let p = map_from_rig.inverse() * Point3::new(q[0], q[1], 0.0);
        [p.x, p.y]
    };
    let vs_gt = score(&p.grid, &gt(name), rig_to_map, map_to_rig);
    let vs_original = score(&p.grid, &p0.grid, rig_to_map, map_to_rig);
    println!("standing: vs ground truth {vs_gt:?}, vs the original's map {vs_original:?}");
    assert!(vs_original.precision >= 0.9, "{vs_original:?}");
    assert!(vs_gt.precision >= 0.9, "{vs_gt:?}");
}

/// `foxglove.PointCloud` JSON: `x, y, z` as float32 only, unorganised (no NaN points), placed
/// by the message's pose in one plain frame, no TF, neutral topic names.
fn foxglove_json(cloud: &PointCloud2, frame: &str, pose: &Isometry3<f64>) -> Vec<u8> {
    let mut data = Vec::new();
    cloud
        .for_each_point(["x", "y", "z"], |[x, y, z]| {
            if x.is_finite() && y.is_finite() && z.is_finite() {
                for v in [x, y, z] {
                    data.extend_from_slice(&(v as f32).to_le_bytes());
                }
            }
        })
        .unwrap();
    let q = pose.rotation.quaternion();
    let t = pose.translation.vector;
    serde_json::to_vec(&serde_json::json!({
        "timestamp": {"sec": cloud.header.stamp.sec, "nsec": cloud.header.stamp.nanosec},
        "frame_id": frame,
        "pose": {"position": {"x": t.x, "y": t.y, "z": t.z},
                 "orientation": {"x": q.i, "y": q.j, "z": q.k, "w": q.w}},
        "point_stride": 12,
        "fields": [{"name": "x", "offset": 0, "type": 7},
                   {"name": "y", "offset": 4, "type": 7},
                   {"name": "z", "offset": 8, "type": 7}],
        "data": base64::engine::general_purpose::STANDARD.encode(&data),
    }))
    .unwrap()
}

#[test]
fn a_foxglove_conversion_tells_depth_from_lidar_by_the_data() {
    for name in ["lab_room", "paper_single", "paper_three"] {
        let original = bundled(name);
        let p0 = run(&original, name);
        let s0 = score(&p0.grid, &gt(name), identity, identity);
        let (msgs, _) = read(&original);
        let tree = &p0.summary.tf;
        let mut topics: BTreeMap<String, String> = BTreeMap::new();
        let mut out = Vec::new();
        for m in &msgs {
            if m.schema != "sensor_msgs/msg/PointCloud2" {
                continue;
            }
            let n = topics.len();
            let topic = topics
                .entry(m.topic.clone())
                .or_insert_with(|| format!("/cloud_{n}"))
                .clone();
            let c = PointCloud2::from_cdr(&m.data).unwrap();
            let pose = tree
                .lookup("map", &c.header.frame_id, c.header.stamp.as_nanos())
                .unwrap();
            out.push(Msg {
                topic,
                schema: "foxglove.PointCloud".into(),
                encoding: "json".into(),
                log_time: m.log_time,
                data: foxglove_json(&c, "world", &pose),
            });
        }
        let p = run(&write(&out, &BTreeMap::new()), "foxglove.mcap");
        for (orig, t) in &topics {
            let want = if orig.contains("velodyne") {
                SensorKind::Lidar
            } else {
                SensorKind::Depth
            };
            let s = &p.summary.sensors[t];
            assert_eq!(s.kind, want, "{name} {orig} as {t}: {s:?}");
        }
        let s = score(&p.grid, &gt(name), identity, identity);
        assert_eq!(p.summary.frames.planning, "world");
        meets_bars(name, "foxglove", &s, &s0);
    }
}

#[test]
fn cut_and_corrupt_copies_replay_what_they_hold() {
    let name = "paper_three";
    let original = bundled(name);
    let p0 = run(&original, name);
    let total = p0.summary.stats.messages;
    for frac in [0.3, 0.6, 0.9] {
        let cut = (original.len() as f64 * frac) as usize;
        let p = run(&original[..cut], "cut.mcap");
        let s = score(&p.grid, &gt(name), identity, identity);
        let w: Vec<_> = p
            .summary
            .warnings
            .iter()
            .filter(|w| w.contains("damaged at byte"))
            .collect();
        println!(
            "cut at {frac}: {} of {total} messages, {} clouds, {s:?}; {w:?}",
            p.summary.stats.messages, p.summary.stats.clouds
        );
        assert_eq!(w.len(), 1, "{:?}", p.summary.warnings);
        assert!(w[0].contains("cut short"));
        // Every complete message before the cut: at least the share of the file it keeps,
        // less one chunk's worth.
        assert!(p.summary.stats.messages as f64 >= total as f64 * (frac - 0.25));
        if frac >= 0.6 {
            assert!(s.precision >= 0.85, "cut at {frac}: {s:?}");
        }
    }
    // 100 bytes before the end: everything but the summary.
    let p = run(&original[..original.len() - 100], "cut.mcap");
    assert_eq!(p.summary.stats.messages, total);
    assert!(same_map(&p.grid, &p0.grid));

    // A corrupt chunk: bytes flipped in the middle of the second chunk. That chunk is skipped
    // (its CRC fails), the chunks after it are read.
    let chunks = chunk_offsets(&original);
    assert!(chunks.len() >= 3, "{chunks:?}");
    let (at, len) = chunks[1];
    let mut bad = original.clone();
    for b in &mut bad[at + len / 2..at + len / 2 + 64] {
        *b ^= 0x5a;
    }
    let p = run(&bad, "corrupt.mcap");
    assert_eq!(p.summary.damage.len(), 1, "{:?}", p.summary.damage);
    assert_eq!(p.summary.damage[0].offset, at as u64);
    let read = p.summary.stats.messages;
    assert!(read < total && read > total / 2, "{read} of {total}");
    let s = score(&p.grid, &gt(name), identity, identity);
    println!("corrupt chunk: {read} of {total} messages, {s:?}");
    assert!(s.precision >= 0.85, "{s:?}");
    // --strict refuses both.
    let strict = pipeline::Config {
        ingest: pipeline::ingest::IngestConfig {
            strict: true,
            ..Default::default()
        },
        ..Default::default()
    };
    for bytes in [&bad[..], &original[..original.len() / 2]] {
        let e = perceive(Cursor::new(bytes), "x.mcap", &strict).unwrap_err();
        assert!(e.to_string().contains("--strict"), "{e}");
    }
}

/// `(offset, length)` of every top-level chunk record.
fn chunk_offsets(bytes: &[u8]) -> Vec<(usize, usize)> {
    let mut at = 8;
    let mut out = Vec::new();
    while at + 9 <= bytes.len() {
        let op = bytes[at];
        let len = u64::from_le_bytes(bytes[at + 1..at + 9].try_into().unwrap()) as usize;
        if op == 0x06 {
            out.push((at, 9 + len));
        }
        if op == 0x0f {
            break;
        }
        at += 9 + len;
    }
    out
}
