use std::collections::BTreeMap;
use std::io::{Seek, Write};

use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use rand::SeedableRng;
use rand::rngs::ChaCha8Rng;

use super::scene::{Scene, Sensor, TfRoot};
use super::sensors::{self, body_from_optical};
use super::world::World;
use crate::geom::wrap_angle;
use crate::msg::{Header, PointCloud2, TfMessage, Time, Transform, TransformStamped};

#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("the scene's mesh: {0}")]
    Mesh(#[from] parry3d::shape::TriMeshBuilderError),
    #[error("writing MCAP: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("{0}")]
    Io(String),
}

/// Everything a recording holds, in log-time order per topic.
#[derive(Debug, Clone)]
pub struct Recording {
    /// `/tf_static`: base_link to every sensor (and optical) frame.
    pub tf_static: TfMessage,
    /// `/tf`: the root (`map` or `odom`, or `map -> odom`) to base_link.
    pub tf: Vec<TfMessage>,
    /// `(topic, cloud)`, in time order.
    pub clouds: Vec<(String, PointCloud2)>,
    /// The scene's default start and goal, as MCAP metadata.
    pub metadata: BTreeMap<String, String>,
}

fn iso(xyz: [f64; 3], rpy: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        UnitQuaternion::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

fn stamp(scene: &Scene, t_s: f64) -> Time {
    let ns = scene.recording.start_stamp_s as f64 * 1e9 + (t_s * 1e9).round();
    Time::from_nanos(ns as u64)
}

/// `map_from_base_link` at time `t_s`: the poses linearly interpolated (yaw the short way), at
/// the pelvis height, with the gait's roll and pitch sway while walking.
pub fn pose_at(scene: &Scene, t_s: f64) -> Isometry3<f64> {
    let p = &scene.trajectory.poses;
    let k = p.partition_point(|q| q[0] <= t_s);
    let (x, y, yaw) = if k == 0 {
        (p[0][1], p[0][2], p[0][3])
    } else if k == p.len() {
        let q = p[p.len() - 1];
        (q[1], q[2], q[3])
    } else {
        let (a, b) = (p[k - 1], p[k]);
        let s = (t_s - a[0]) / (b[0] - a[0]);
        (
            a[1] + s * (b[1] - a[1]),
            a[2] + s * (b[2] - a[2]),
            a[3] + s * wrap_angle(b[3] - a[3]),
        )
    };
    let tr = &scene.trajectory;
    let phase = std::f64::consts::TAU * tr.step_hz * t_s;
    let roll = tr.sway_rad * phase.sin();
    let pitch = 0.5 * tr.sway_rad * (2.0 * phase).sin();
    iso([x, y, tr.base_height_m], [roll, pitch, wrap_angle(yaw)])
}

/// The frame the ground truth and the scene's start and goal are in.
fn root_frame(scene: &Scene) -> &'static str {
    match scene.recording.tf_root {
        TfRoot::Map | TfRoot::MapOdom => "map",
        TfRoot::Odom => "odom",
    }
}

/// The `/tf` transforms above `base_link` at `t_s` (trajectory start `t0_s`), as the scene's
/// `tf_root` says: `map -> base_link`, `odom -> base_link`, or `map -> odom` and a drifting
/// `odom -> base_link` whose product is the truth.
fn base_transforms(scene: &Scene, t_s: f64, t0_s: f64) -> Vec<TransformStamped> {
    let at = |parent: &str, child: &str, t: &Isometry3<f64>| TransformStamped {
        header: Header {
            stamp: stamp(scene, t_s),
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform::from_isometry(t),
    };
    let map_from_base = pose_at(scene, t_s);
    match scene.recording.tf_root {
        TfRoot::Map => vec![at("map", "base_link", &map_from_base)],
        TfRoot::Odom => vec![at("odom", "base_link", &map_from_base)],
        TfRoot::MapOdom => {
            let s = t_s - t0_s;
            let [vx, vy, w] = scene.recording.odom_drift;
            let odom_from_map = iso([vx * s, vy * s, 0.0], [0.0, 0.0, w * s]);
            vec![
                at("map", "odom", &odom_from_map.inverse()),
                at("odom", "base_link", &(odom_from_map * map_from_base)),
            ]
        }
    }
}

/// Where each sensor's published frame sits in `base_link`, and the static transforms.
fn mounts(scene: &Scene) -> (Vec<Isometry3<f64>>, TfMessage, Time) {
    let t0 = stamp(scene, scene.trajectory.poses[0][0]);
    let mut tf = TfMessage::default();
    let mut base_from_published = Vec::new();
    for s in &scene.sensors {
        let (xyz, rpy) = s.mount();
        let base_from_body = iso(xyz, rpy);
        tf.transforms.push(TransformStamped {
            header: Header {
                stamp: t0,
                frame_id: "base_link".into(),
            },
            child_frame_id: s.frame_id().to_string(),
            transform: Transform::from_isometry(&base_from_body),
        });
        match s {
            Sensor::Vlp16 { .. } => base_from_published.push(base_from_body),
            Sensor::Depth { .. } => {
                tf.transforms.push(TransformStamped {
                    header: Header {
                        stamp: t0,
                        frame_id: s.frame_id().to_string(),
                    },
                    child_frame_id: optical_frame(s),
                    transform: Transform::from_isometry(&body_from_optical()),
                });
                base_from_published.push(base_from_body * body_from_optical());
            }
        }
    }
    (base_from_published, tf, t0)
}

/// The frame a sensor's clouds are published in.
pub fn optical_frame(s: &Sensor) -> String {
    match s {
        Sensor::Vlp16 { frame_id, .. } => frame_id.clone(),
        Sensor::Depth { frame_id, .. } => format!("{frame_id}_optical"),
    }
}

/// `n` instants spread over `[t0, t1]`, ends included (one: the middle).
fn spread(t0: f64, t1: f64, n: usize, shift: f64) -> Vec<f64> {
    match n {
        0 => vec![],
        1 => vec![(t0 + t1) / 2.0],
        _ => (0..n)
            .map(|i| (t0 + (t1 - t0) * i as f64 / (n - 1) as f64 + shift).min(t1))
            .collect(),
    }
}

/// Renders the whole recording of a scene (pure: no I/O).
pub fn simulate(scene: &Scene) -> Result<Recording, SimError> {
    let world = World::new(scene)?;
    let mut rng = ChaCha8Rng::seed_from_u64(scene.seed);
    let (t0, t1) = (
        scene.trajectory.poses[0][0],
        scene.trajectory.poses[scene.trajectory.poses.len() - 1][0],
    );
    let (base_from_published, tf_static, _) = mounts(scene);

    let dt = 1.0 / scene.recording.tf_rate_hz;
    let n_tf = ((t1 - t0) / dt).floor() as usize + 1;
    let tf = (0..n_tf)
        .map(|i| {
            let t = t0 + i as f64 * dt;
            TfMessage {
                transforms: base_transforms(scene, t, t0),
            }
        })
        .collect();

    let mut shots: Vec<(f64, usize)> = Vec::new();
    for (i, s) in scene.sensors.iter().enumerate() {
        let (n, shift) = match s {
            Sensor::Vlp16 { .. } => (scene.recording.lidar_sweeps, 0.0),
            // Cameras fire a little after the LiDAR so the two never share a stamp.
            Sensor::Depth { .. } => (scene.recording.depth_frames, 0.033 * (i + 1) as f64),
        };
        shots.extend(spread(t0, t1, n, shift).into_iter().map(|t| (t, i)));
    }
    shots.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
    let clouds = shots
        .into_iter()
        .map(|(t, i)| {
            let s = &scene.sensors[i];
            let map_from_sensor = pose_at(scene, t) * base_from_published[i];
            let header = Header {
                stamp: stamp(scene, t),
                frame_id: optical_frame(s),
            };
            (
                s.topic().to_string(),
                sensors::render(s, &world, &map_from_sensor, header, &scene.noise, &mut rng),
            )
        })
        .collect();

    let fmt = |v: &[f64]| {
        format!(
            "[{}]",
            v.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        )
    };
    let metadata = BTreeMap::from([
        ("scene".to_string(), scene.name.clone()),
        ("start".to_string(), fmt(&scene.planning.start)),
        ("goal".to_string(), fmt(&scene.planning.goal)),
        ("frame_id".to_string(), root_frame(scene).to_string()),
    ]);
    Ok(Recording {
        tf_static,
        tf,
        clouds,
        metadata,
    })
}

/// The name of the MCAP metadata record holding the scene's start and goal.
pub const SCENE_METADATA: &str = "digit-planner/scene";

fn qos(transient_local: bool, best_effort: bool) -> String {
    let inf = "\n    sec: 2147483647\n    nsec: 4294967295";
    format!(
        "- history: 3\n  depth: 0\n  reliability: {}\n  durability: {}\n  deadline:{inf}\n  lifespan:{inf}\n  liveliness: 1\n  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false\n",
        if best_effort { 2 } else { 1 },
        if transient_local { 1 } else { 2 }
    )
}

/// Writes a recording as a ROS 2 MCAP.
pub fn write_mcap<W: Write + Seek>(rec: &Recording, out: W) -> Result<W, SimError> {
    let (mut w, tf_schema, pc_schema) = crate::msg::ros2_writer(out)?;
    let meta =
        |tl: bool, be: bool| BTreeMap::from([("offered_qos_profiles".to_string(), qos(tl, be))]);
    let tf_static_ch = w.add_channel(tf_schema, "/tf_static", "cdr", &meta(true, false))?;
    let tf_ch = w.add_channel(tf_schema, "/tf", "cdr", &meta(false, false))?;
    let mut cloud_ch = BTreeMap::new();
    for (topic, _) in &rec.clouds {
        if !cloud_ch.contains_key(topic) {
            let id = w.add_channel(pc_schema, topic, "cdr", &meta(false, true))?;
            cloud_ch.insert(topic.clone(), id);
        }
    }
    // Merge all messages in log-time order.
    let mut msgs: Vec<(u64, u16, Vec<u8>)> =
        Vec::with_capacity(rec.tf.len() + rec.clouds.len() + 1);
    let static_t = rec
        .tf_static
        .transforms
        .first()
        .map_or(0, |t| t.header.stamp.as_nanos());
    msgs.push((static_t, tf_static_ch, rec.tf_static.to_cdr()));
    for m in &rec.tf {
        let t = m
            .transforms
            .first()
            .map_or(0, |t| t.header.stamp.as_nanos());
        msgs.push((t, tf_ch, m.to_cdr()));
    }
    for (topic, c) in &rec.clouds {
        msgs.push((c.header.stamp.as_nanos(), cloud_ch[topic], c.to_cdr()));
    }
    msgs.sort_by_key(|m| (m.0, m.1));
    let mut seq: BTreeMap<u16, u32> = BTreeMap::new();
    for (t, ch, data) in msgs {
        let s = seq.entry(ch).or_insert(0);
        *s += 1;
        w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: *s,
                log_time: t,
                publish_time: t,
            },
            &data,
        )?;
    }
    w.write_metadata(&mcap::records::Metadata {
        name: SCENE_METADATA.to_string(),
        metadata: rec.metadata.clone(),
    })?;
    w.finish()?;
    Ok(w.into_inner())
}

/// What `write_files` wrote.
#[derive(Debug, Clone)]
pub struct Written {
    pub mcap: std::path::PathBuf,
    pub gt_yaml: std::path::PathBuf,
    pub clouds: usize,
    pub points: usize,
    pub tf_messages: usize,
    pub bytes: u64,
}

/// The ground-truth map's YAML path beside a recording: `REC_gt.yaml`.
pub fn gt_path(mcap: &std::path::Path) -> std::path::PathBuf {
    let stem = mcap
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    mcap.with_file_name(format!("{stem}_gt.yaml"))
}

/// The adapter: renders `scene` to `mcap_path` and its ground truth beside it.
pub fn write_files(scene: &Scene, mcap_path: &std::path::Path) -> Result<Written, SimError> {
    let rec = simulate(scene)?;
    let io = |e: std::io::Error| SimError::Io(format!("{}: {e}", mcap_path.display()));
    let file = std::fs::File::create(mcap_path).map_err(io)?;
    let mut file = write_mcap(&rec, std::io::BufWriter::new(file))?;
    file.flush().map_err(io)?;
    let gt_yaml = gt_path(mcap_path);
    crate::grid::write_map(&super::world::ground_truth(scene), &gt_yaml)
        .map_err(|e| SimError::Io(e.to_string()))?;
    Ok(Written {
        mcap: mcap_path.to_path_buf(),
        gt_yaml,
        clouds: rec.clouds.len(),
        points: rec.clouds.iter().map(|(_, c)| c.len()).sum(),
        tf_messages: rec.tf.len(),
        bytes: std::fs::metadata(mcap_path).map_err(io)?.len(),
    })
}
