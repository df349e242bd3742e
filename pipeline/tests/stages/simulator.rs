//! The recording simulator: scene errors, ray casting, sensor geometry, ground truth, frames
//! and determinism.

#![allow(clippy::unwrap_used)]

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion};
use pipeline::grid::Cell;
use pipeline::msg::{PointCloud2, TfMessage, Transform};
use pipeline::sim::{self, Scene, World};

const LAB: &str = include_str!("../../../recordings/scenes/lab_room.toml");

const MINIMAL: &str = r#"
name = "t"
seed = 1
[room]
min = [0.0, 0.0]
max = [6.0, 4.0]
[[obstacles]]
kind = "box"
center = [2.5, 1.25]
size = [1.0, 0.5]
z = [0.0, 1.0]
[trajectory]
poses = [[0.0, 0.5, 0.5, 0.0]]
[[sensors]]
kind = "vlp16"
topic = "/points"
frame_id = "lidar"
xyz = [0.0, 0.0, 0.4]
rpy = [0.0, 0.0, 0.0]
[planning]
start = [0.5, 0.5]
goal = [5.0, 3.0]
"#;

fn scene(text: &str) -> Scene {
    Scene::from_toml(text).unwrap()
}

fn err(text: &str) -> String {
    Scene::from_toml(text).unwrap_err().to_string()
}

#[test]
fn scene_errors_name_the_key_or_line() {
    let e = err(&MINIMAL.replace("seed = 1", "seed = 1\ncolour = 3"));
    assert!(e.contains("colour") && e.contains("line 4"), "{e}");
    let e = err(&MINIMAL.replace("size = [1.0, 0.5]", "size = [1.0, -0.5]"));
    assert!(e.contains("obstacles[0].size"), "{e}");
    let e = err(&MINIMAL.replace("kind = \"box\"", "kind = \"blob\""));
    assert!(e.contains("blob") && e.contains("line"), "{e}");
    let poly = MINIMAL.replace(
        "kind = \"box\"\ncenter = [2.5, 1.25]\nsize = [1.0, 0.5]",
        "kind = \"polygon\"\npoints = [[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]]",
    );
    let e = err(&poly);
    assert!(
        e.contains("obstacles[0].points") && e.contains("not simple"),
        "{e}"
    );
    let e = err(&MINIMAL.replace("[[0.0, 0.5, 0.5, 0.0]]", "[[1.0, 0, 0, 0], [1.0, 1, 1, 0]]"));
    assert!(e.contains("trajectory.poses[1]"), "{e}");
    let e = err(&MINIMAL.replace("goal = [5.0, 3.0]", "goal = [5.0]"));
    assert!(e.contains("planning.goal"), "{e}");
    let e = err(&MINIMAL.replace("z = [0.0, 1.0]", "z = [1.0, 0.5]"));
    assert!(e.contains("obstacles[0].z"), "{e}");
}

#[test]
fn a_ray_hits_a_box_at_its_range() {
    let world = World::new(&scene(MINIMAL)).unwrap();
    // The box spans x 2.0..3.0, y 1.0..1.5, z 0..1.
    let hit = world.cast([0.5, 1.25, 0.5], [1.0, 0.0, 0.0], 50.0).unwrap();
    assert!((hit.range_m - 1.5).abs() < 1e-5, "{hit:?}");
    assert!(hit.cos_incidence > 0.999);
    // Over the box: the far wall (interior face at x = 6).
    let hit = world.cast([0.5, 1.25, 1.2], [1.0, 0.0, 0.0], 50.0).unwrap();
    assert!((hit.range_m - 5.5).abs() < 1e-5, "{hit:?}");
    // Straight down: the floor.
    let hit = world.cast([4.0, 3.0, 1.3], [0.0, 0.0, -1.0], 50.0).unwrap();
    assert!((hit.range_m - 1.3).abs() < 1e-5);
    // Up, with no ceiling: nothing.
    assert!(world.cast([4.0, 3.0, 1.3], [0.0, 0.0, 1.0], 50.0).is_none());
}

#[test]
fn ground_truth_matches_the_scene() {
    let s = scene(MINIMAL);
    let gt = sim::ground_truth(&s);
    // The map covers the room and its 0.15 m walls.
    assert_eq!((gt.width, gt.height), (126, 86));
    assert!((gt.origin[0] + 0.15).abs() < 1e-12 && (gt.origin[1] + 0.15).abs() < 1e-12);
    // The 1.0 x 0.5 box on cell boundaries covers exactly 20 x 10 cells.
    let mut in_box = 0;
    for row in 0..gt.height {
        for col in 0..gt.width {
            let c = gt.cell_center(col, row);
            let inside_room = c[0] > 0.0 && c[0] < 6.0 && c[1] > 0.0 && c[1] < 4.0;
            let in_b = c[0] > 2.0 && c[0] < 3.0 && c[1] > 1.0 && c[1] < 1.5;
            let expect = if in_b || !inside_room {
                Cell::Occupied
            } else {
                Cell::Free
            };
            assert_eq!(gt.get(col, row), expect, "cell ({col}, {row}) at {c:?}");
            in_box += usize::from(in_b);
        }
    }
    assert_eq!(in_box, 200);

    // Furniture: a table's legs and top, a chair's seat are in the band; a shelf above 1.8 m is not.
    let lab = scene(LAB);
    let gt = sim::ground_truth(&lab);
    let occ = |p: [f64; 2]| gt.cell_of(p).map(|(c, r)| gt.get(c, r)) == Some(Cell::Occupied);
    assert!(occ([1.3, 0.4]), "desk top");
    assert!(occ([5.0, 3.6]), "chair seat");
    assert!(
        !occ([6.5, 4.0]) && !occ([3.6, 3.0]),
        "start and goal are free"
    );
    let high = MINIMAL.replace("z = [0.0, 1.0]", "z = [1.85, 2.2]");
    let gt = sim::ground_truth(&scene(&high));
    assert!(gt.cell_of([2.5, 1.25]).map(|(c, r)| gt.get(c, r)) == Some(Cell::Free));
}

fn iso(t: &Transform) -> Isometry3<f64> {
    let [x, y, z, w] = t.rotation_xyzw;
    Isometry3::from_parts(
        Translation3::new(t.translation[0], t.translation[1], t.translation[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    )
}

/// Reads a recording back: static transforms by child, `/tf` samples, clouds by topic.
struct Read {
    statics: BTreeMap<String, (String, Isometry3<f64>)>,
    tf: Vec<(u64, Isometry3<f64>)>,
    clouds: Vec<(String, PointCloud2)>,
    metadata: BTreeMap<String, String>,
    profile: String,
}

fn read(bytes: &[u8]) -> Read {
    let mut r = Read {
        statics: BTreeMap::new(),
        tf: vec![],
        clouds: vec![],
        metadata: BTreeMap::new(),
        profile: String::new(),
    };
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "ros2msg");
        assert_eq!(m.channel.message_encoding, "cdr");
        assert!(m.channel.metadata.contains_key("offered_qos_profiles"));
        match m.channel.topic.as_str() {
            "/tf_static" => {
                for t in TfMessage::from_cdr(&m.data).unwrap().transforms {
                    r.statics
                        .insert(t.child_frame_id, (t.header.frame_id, iso(&t.transform)));
                }
            }
            "/tf" => {
                let t = &TfMessage::from_cdr(&m.data).unwrap().transforms[0];
                assert_eq!(
                    (t.header.frame_id.as_str(), t.child_frame_id.as_str()),
                    ("map", "base_link")
                );
                r.tf.push((t.header.stamp.as_nanos(), iso(&t.transform)));
            }
            topic => {
                assert_eq!(schema.name, "sensor_msgs/msg/PointCloud2");
                r.clouds
                    .push((topic.to_string(), PointCloud2::from_cdr(&m.data).unwrap()));
            }
        }
    }
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    for idx in &summary.metadata_indexes {
        let md = mcap::read::metadata(bytes, idx).unwrap();
        assert_eq!(md.name, "digit-planner/scene");
        r.metadata = md.metadata;
    }
    // The header record's profile, right after the magic.
    let len = u64::from_le_bytes(bytes[9..17].try_into().unwrap()) as usize;
    let plen = u32::from_le_bytes(bytes[17..21].try_into().unwrap()) as usize;
    assert!(plen < len);
    r.profile = String::from_utf8(bytes[21..21 + plen].to_vec()).unwrap();
    r
}

fn record(s: &Scene) -> Vec<u8> {
    let rec = sim::simulate(s).unwrap();
    sim::write_mcap(&rec, std::io::Cursor::new(Vec::new()))
        .unwrap()
        .into_inner()
}

/// `map_from_base_link` at `t`, interpolated between the recorded `/tf` samples.
fn map_from_base(tf: &[(u64, Isometry3<f64>)], t: u64) -> Isometry3<f64> {
    let k = tf.partition_point(|s| s.0 <= t).clamp(1, tf.len() - 1);
    let (a, b) = (&tf[k - 1], &tf[k]);
    let s = ((t as f64 - a.0 as f64) / (b.0 as f64 - a.0 as f64)).clamp(0.0, 1.0);
    a.1.lerp_slerp(&b.1, s)
}

fn map_from_frame(r: &Read, frame: &str, t: u64) -> Isometry3<f64> {
    let mut chain = Isometry3::identity();
    let mut f = frame.to_string();
    while f != "base_link" {
        let (parent, p_from_f) = &r.statics[&f];
        chain = p_from_f * chain;
        f = parent.clone();
    }
    map_from_base(&r.tf, t) * chain
}

#[test]
fn recording_is_ros2_and_points_land_on_the_scene() {
    let lab = scene(LAB);
    let bytes = record(&lab);
    let r = read(&bytes);
    assert_eq!(r.profile, "ros2");
    assert_eq!(r.metadata["start"], "[6.5, 4]");
    assert_eq!(r.metadata["goal"], "[3.6, 3]");
    // Dense TF over the whole 15 s walk at 50 Hz; sparse clouds.
    assert_eq!(r.tf.len(), 751);
    let count = |t: &str| r.clouds.iter().filter(|c| c.0 == t).count();
    assert_eq!(count("/velodyne_points"), 5);
    assert_eq!(count("/forward_pelvis/depth/points"), 3);
    assert_eq!(count("/downward_pelvis/depth/points"), 3);

    let gt = sim::ground_truth(&lab);
    let near_obstacle = |p: Point3<f64>| {
        let Some((c, rw)) = gt.cell_of([p.x, p.y]) else {
            return true;
        };
        let (c, rw) = (c as i64, rw as i64);
        (-3..=3).any(|dc| {
            (-3..=3).any(|dr| {
                let (cc, rr) = (c + dc, rw + dr);
                cc < 0
                    || rr < 0
                    || cc >= gt.width as i64
                    || rr >= gt.height as i64
                    || gt.get(cc as usize, rr as usize) == Cell::Occupied
            })
        })
    };
    for (topic, c) in &r.clouds {
        let map_from_sensor = map_from_frame(&r, &c.header.frame_id, c.header.stamp.as_nanos());
        let (mut floor, mut total, mut stray) = (0, 0, 0);
        c.for_each_point(["x", "y", "z"], |[x, y, z]| {
            if x.is_nan() {
                return;
            }
            let p = map_from_sensor * Point3::new(x, y, z);
            total += 1;
            // Noise is a few cm at these ranges (depth: k z^2 with z up to 6 m).
            if p.z.abs() < 0.15 {
                floor += 1;
            } else if p.z < -0.15 || !near_obstacle(p) {
                stray += 1;
            }
        })
        .unwrap();
        assert!(total > 1000, "{topic}: {total} points");
        // Every point lies on the floor or on an obstacle or wall (walls are up to 2.6 m high).
        assert!(
            stray * 1000 <= total,
            "{topic}: {stray} of {total} points off the scene"
        );
        if topic.contains("downward") {
            assert!(
                floor * 2 > total,
                "{topic} sees mostly floor: {floor} of {total}"
            );
        }
    }
}

#[test]
fn vlp16_rings_have_their_elevations_and_the_ground_is_tilted() {
    let lab = scene(LAB);
    let r = read(&record(&lab));
    let (_, c) = r.clouds.iter().find(|c| c.0 == "/velodyne_points").unwrap();
    assert_eq!(c.point_step, 22);
    let names: Vec<_> = c
        .fields
        .iter()
        .map(|f| (f.name.as_str(), f.offset, f.datatype))
        .collect();
    assert_eq!(
        names,
        [
            ("x", 0, 7),
            ("y", 4, 7),
            ("z", 8, 7),
            ("intensity", 12, 7),
            ("ring", 16, 4),
            ("time", 18, 7)
        ]
    );
    let elev = sim::vlp16_elevations_deg();
    assert_eq!(elev[0], -15.0);
    assert_eq!(elev[15], 15.0);
    let mut max_t: f64 = 0.0;
    c.for_each_point(["x", "y", "z", "ring", "time"], |[x, y, z, ring, t]| {
        let e = z.atan2(x.hypot(y)).to_degrees();
        // float32 coordinates only: elevation is exact to a few thousandths of a degree.
        assert!((e - elev[ring as usize]).abs() < 0.01, "ring {ring}: {e}");
        let range = (x * x + y * y + z * z).sqrt();
        assert!((0.9..=100.0).contains(&range));
        max_t = max_t.max(t);
    })
    .unwrap();
    assert!(
        max_t > 0.09 && max_t < 0.1,
        "one sweep lasts 0.1 s: {max_t}"
    );
    // The sensor is not level: map's z axis seen from the LiDAR is tilted by more than 1 degree.
    let up = map_from_frame(&r, "velodyne", c.header.stamp.as_nanos())
        .rotation
        .inverse()
        * nalgebra::Vector3::z();
    assert!(
        up.z.acos().to_degrees() > 1.0,
        "tilt {}",
        up.z.acos().to_degrees()
    );
}

#[test]
fn same_scene_same_bytes_other_seed_other_bytes() {
    let lab = scene(LAB);
    let a = record(&lab);
    assert_eq!(a, record(&lab));
    let mut other = lab.clone();
    other.seed += 1;
    assert_ne!(a, record(&other));
}

/// `[recording] tf_root`: the same lab recorded under `odom` and under a drifting
/// `map -> odom -> base_link` replays, with no flags, to the map the `map`-rooted one gives.
#[test]
fn tf_root_options_replay_to_the_same_map() {
    let perceive = |root: &str| {
        assert!(!LAB.contains("[recording]"));
        let text = format!(
            "{LAB}\n[recording]\ntf_root = \"{root}\"\nodom_drift = [0.02, -0.01, 0.004]\n"
        );
        let bytes = record(&scene(&text));
        pipeline::perception::perceive(
            std::io::Cursor::new(bytes),
            root,
            &pipeline::Config::default(),
        )
        .unwrap()
    };
    let map = perceive("map");
    let odom = perceive("odom");
    let chained = perceive("map_odom");
    assert_eq!(odom.summary.frames.planning, "odom");
    assert_eq!(chained.summary.frames.planning, "map");
    assert!(
        chained
            .summary
            .frames
            .in_recording
            .contains(&"odom".to_string())
    );
    assert_eq!(odom.grid, map.grid, "only the root's name differs");
    // The drifting chain interpolates two links instead of one: a cell or two may differ.
    let differ = chained
        .grid
        .cells
        .iter()
        .zip(&map.grid.cells)
        .filter(|(a, b)| a != b)
        .count();
    assert_eq!(chained.grid.width, map.grid.width);
    assert!(
        differ * 1000 <= map.grid.cells.len(),
        "{differ} cells differ"
    );
    assert!(
        err(&format!(
            "{MINIMAL}\n[recording]\nodom_drift = [2.0, 0.0, 0.0]"
        ))
        .contains("recording.odom_drift")
    );
    assert!(err(&format!("{MINIMAL}\n[recording]\ntf_root = \"world\"")).contains("tf_root"));
}
