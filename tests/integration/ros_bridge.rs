//! A robot's ROS 2 side as a lab runs it, for `deploy --live --foxglove`: the scene's sensors
//! rendered at the mock's true pose and published through the `foxglove` crate's own
//! WebSocket server (the one current `foxglove_bridge` releases are built on) as raw `cdr`
//! channels, with ROS names and conventions, not Digit's: `odom -> base_link` on `/tf` (odom
//! placed somewhere else in Digit's `world`), the sensors on `/tf_static` (republished every
//! half second, as a latched topic reaches a late subscriber), the LiDAR as a Velodyne driver
//! writes it (`x y z intensity` float32, `ring` uint16, `time` float32: 22-byte points, so
//! every later field is unaligned), the depth cameras in `*_optical_frame` with invalid pixels
//! as NaN, stamps from the wall clock.

use std::sync::Arc;
use std::time::Duration;

use digit_bridge::mock::{Mock, Sensors, StreamSpec};
use digit_bridge::perception::Format;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use pipeline::msg::{
    Datatype, Header, PointCloud2, PointField, TfMessage, Time, Transform, TransformStamped,
};

use super::foxglove_source::{SdkServer, raw_channel};

/// How the bridge fails, when told to.
#[derive(Debug, Clone, Copy)]
pub enum Fault {
    /// The server stops: connections close and new ones are refused.
    Away,
    /// The server stays up, its channels advertised, but nothing more is published.
    Mute,
}

/// The bridge's server and its publishing task (stopped on drop).
pub struct RosBridge {
    pub url: String,
    pub topics: Vec<String>,
    /// The channels log into it: it lives as long as the bridge.
    _ctx: Arc<foxglove::Context>,
    task: tokio::task::JoinHandle<()>,
}

impl Drop for RosBridge {
    fn drop(&mut self) {
        self.task.abort();
    }
}

/// A stream's ROS topic and frame.
fn ros_names(spec: &StreamSpec) -> (String, String) {
    let base: String = spec
        .name
        .trim_end_matches("/points")
        .trim_end_matches("/depth")
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    match spec.format {
        Format::Xyzirt => (format!("/{base}/velodyne_points"), base),
        _ => (
            format!("/{base}/depth/points"),
            format!("{base}_depth_optical_frame"),
        ),
    }
}

fn stamped(parent: &str, child: &str, stamp: Time, t: &Isometry3<f64>) -> TransformStamped {
    TransformStamped {
        header: Header {
            stamp,
            frame_id: parent.into(),
        },
        child_frame_id: child.into(),
        transform: Transform::from_isometry(t),
    }
}

/// The rendered values (`format.channels()` per point) as a ROS cloud.
fn cloud(spec: &StreamSpec, frame: &str, stamp: Time, values: &[f32]) -> PointCloud2 {
    let n = spec.format.channels();
    let points = values.chunks_exact(n);
    let (fields, step) = match spec.format {
        Format::Xyzirt => (
            vec![
                PointField::new("x", 0, Datatype::F32),
                PointField::new("y", 4, Datatype::F32),
                PointField::new("z", 8, Datatype::F32),
                PointField::new("intensity", 12, Datatype::F32),
                PointField::new("ring", 16, Datatype::U16),
                PointField::new("time", 18, Datatype::F32),
            ],
            22,
        ),
        _ => (
            vec![
                PointField::new("x", 0, Datatype::F32),
                PointField::new("y", 4, Datatype::F32),
                PointField::new("z", 8, Datatype::F32),
            ],
            12,
        ),
    };
    let mut data = Vec::with_capacity(points.len() * step);
    let mut width = 0u32;
    for p in points {
        let invalid = p[0] == 0.0 && p[1] == 0.0 && p[2] == 0.0;
        let xyz = if invalid {
            [f32::NAN; 3]
        } else {
            [p[0], p[1], p[2]]
        };
        for v in xyz {
            data.extend_from_slice(&v.to_le_bytes());
        }
        if spec.format == Format::Xyzirt {
            data.extend_from_slice(&p[3].to_le_bytes());
            data.extend_from_slice(&(p[4] as u16).to_le_bytes());
            data.extend_from_slice(&p[5].to_le_bytes());
        }
        width += 1;
    }
    PointCloud2 {
        header: Header {
            stamp,
            frame_id: frame.into(),
        },
        height: 1,
        width,
        fields,
        is_bigendian: false,
        point_step: step as u32,
        row_step: step as u32 * width,
        data,
        is_dense: false,
    }
}

impl RosBridge {
    /// Publishes `sensors` (the streams named in `only`, or all) at `mock`'s true pose, with
    /// `odom` at `world_from_odom` in Digit's world; after `stop_after`, the server goes away
    /// (`Fault::Away`) or stays up and publishes nothing more (`Fault::Mute`).
    pub async fn start(
        mock: Arc<Mock>,
        sensors: Arc<dyn Sensors>,
        world_from_odom: Isometry3<f64>,
        only: &[String],
        stop_after: Option<(Duration, Fault)>,
    ) -> RosBridge {
        let ctx = foxglove::Context::new();
        let raw = |topic: &str, schema: &str| raw_channel(&ctx, topic, schema);
        let tf = raw("/tf", "tf2_msgs/msg/TFMessage");
        let tf_static = raw("/tf_static", "tf2_msgs/msg/TFMessage");
        let specs: Vec<StreamSpec> = sensors
            .streams()
            .into_iter()
            .filter(|s| only.is_empty() || only.contains(&s.name))
            .collect();
        let channels: Vec<_> = specs
            .iter()
            .map(|s| {
                let (topic, frame) = ros_names(s);
                (s.clone(), raw(&topic, "sensor_msgs/msg/PointCloud2"), frame)
            })
            .collect();
        let topics = specs.iter().map(|s| ros_names(s).0).collect();
        let server = SdkServer::start(&ctx, "foxglove_bridge (SDK, test robot)").await;
        let url = server.url.clone();
        let task = tokio::spawn(async move {
            let start = tokio::time::Instant::now();
            let mut server = Some(server);
            let mut next: Vec<f64> = vec![0.0; channels.len()];
            let mut next_static = 0.0;
            let mut iv = tokio::time::interval(Duration::from_millis(5));
            loop {
                iv.tick().await;
                let now = start.elapsed().as_secs_f64();
                match stop_after {
                    Some((d, _)) if start.elapsed() < d => {}
                    Some((_, Fault::Away)) => {
                        if let Some(s) = server.take() {
                            // Every client's connection closes; nothing listens any more.
                            s.handle.stop().wait().await;
                        }
                        continue;
                    }
                    Some((_, Fault::Mute)) => continue,
                    None => {}
                }
                let (Some(p), Some(t)) = (mock.pose(), mock.time()) else {
                    continue;
                };
                let stamp = Time::from_nanos(
                    std::time::SystemTime::now()
                        .duration_since(std::time::UNIX_EPOCH)
                        .unwrap()
                        .as_nanos() as u64,
                );
                if now >= next_static {
                    next_static = now + 0.5;
                    let msg = TfMessage {
                        transforms: channels
                            .iter()
                            .map(|(s, _, frame)| {
                                stamped("base_link", frame, Time::default(), &s.base_from_sensor)
                            })
                            .collect(),
                    };
                    tf_static.log(&msg.to_cdr());
                }
                let world_from_base = Isometry3::from_parts(
                    Translation3::new(p.x, p.y, digit_bridge::mock::PELVIS_HEIGHT_M),
                    UnitQuaternion::from_euler_angles(0.0, 0.0, p.yaw),
                );
                for (k, (spec, ch, frame)) in channels.iter().enumerate() {
                    if now < next[k] {
                        continue;
                    }
                    next[k] = now + 1.0 / spec.rate_hz;
                    // Rendered off the runtime, as a robot's own computer renders nothing of ours.
                    let (sensors, spec2) = (sensors.clone(), spec.clone());
                    let Ok(values) = tokio::task::spawn_blocking(move || {
                        sensors.render(&spec2, t, &|_| world_from_base)
                    })
                    .await
                    else {
                        return;
                    };
                    let odom_from_base = world_from_odom.inverse() * world_from_base;
                    let msg = TfMessage {
                        transforms: vec![stamped("odom", "base_link", stamp, &odom_from_base)],
                    };
                    tf.log(&msg.to_cdr());
                    ch.log(&cloud(spec, frame, stamp, &values).to_cdr());
                }
            }
        });
        RosBridge {
            url,
            topics,
            _ctx: ctx,
            task,
        }
    }
}
