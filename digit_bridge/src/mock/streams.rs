//! What the mock robot sees: its perception streams, listed and started over the API and
//! served over TCP as Digit serves them (a JSON header, then the float32 points), rendered
//! from the robot's current true pose by a [`Sensors`] implementation. The mock knows no scene
//! and no planner code: the binary wires the simulator in behind the trait.
//!
//! Each start binds a new port on the mock's address; one client is served per port. Flow
//! control is honoured: `request` sends one frame per frame asked for (each byte the client
//! writes asks for that many), `framerate` and `none` send at the stream's rate. The matrices
//! are written in the mock's [`Layout`] (row vectors, as Agility's example applies them,
//! unless configured otherwise).

use super::faults::StreamFaults;
use super::robot::Robot;
use super::sensors::{PELVIS_HEIGHT_M, PendingStart, Sensors, StreamSpec};
use crate::perception::Layout;
use crate::perception::header::matrix_json;
use crate::protocol::{FlowControl, Pose2};
use nalgebra::{Isometry3, Translation3, UnitQuaternion};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// How much of the base's path a frame is rendered along (a VLP-16 sweep takes 0.1 s).
const PATH_KEPT_S: f64 = 0.25;

/// The base's pose at time `t` on `path` (true poses in time order; `now` after the last):
/// interpolated between the two around `t`, the first before the path, `now` after it.
fn path_at(path: &[(f64, Pose2)], now: Pose2, t: f64) -> Pose2 {
    let i = path.partition_point(|(s, _)| *s <= t);
    match (i.checked_sub(1).and_then(|k| path.get(k)), path.get(i)) {
        // path[i - 1] <= t < path[i]
        (Some(&(t0, a)), Some(&(t1, b))) => {
            let s = (t - t0) / (t1 - t0);
            Pose2 {
                x: a.x + s * (b.x - a.x),
                y: a.y + s * (b.y - a.y),
                yaw: a.yaw + s * crate::protocol::wrap_angle(b.yaw - a.yaw),
            }
        }
        (None, Some(&(_, first))) => first,
        // At or after the last step (the pose now).
        _ => now,
    }
}

/// The base's pose in 3D (the pelvis above the floor).
pub(super) fn base_iso(p: Pose2) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(p.x, p.y, PELVIS_HEIGHT_M),
        UnitQuaternion::from_euler_angles(0.0, 0.0, p.yaw),
    )
}

/// One frame's bytes: the header (both matrices in `layout`), then the values.
pub fn frame_bytes(
    spec: &StreamSpec,
    layout: Layout,
    world_from_base: &Isometry3<f64>,
    values: &[f32],
    t_mono: f64,
) -> Vec<u8> {
    let style = FrameStyle {
        layout,
        sensor_key: "T-base-to-stream",
    };
    frame_bytes_scaled(spec, style, world_from_base, values, t_mono, 1.0, 0)
}

/// How the mock writes a frame's header: the matrices' layout and the sensor transform's
/// name.
#[derive(Debug, Clone, Copy)]
pub(super) struct FrameStyle {
    pub layout: Layout,
    pub sensor_key: &'static str,
}

/// [`frame_bytes`] with `T-base-to-stream`'s rotation scaled by `scale` (1: rigid) and the
/// frame counter `count`.
fn frame_bytes_scaled(
    spec: &StreamSpec,
    style: FrameStyle,
    world_from_base: &Isometry3<f64>,
    values: &[f32],
    t_mono: f64,
    scale: f64,
    count: u64,
) -> Vec<u8> {
    let utc = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let n = values.len() / spec.format.channels();
    let layout = style.layout;
    let mut base_to_stream = layout.write(&spec.base_from_sensor);
    base_to_stream.fixed_view_mut::<3, 3>(0, 0).scale_mut(scale);
    let mut header = serde_json::json!({
        "format": spec.format.name(),
        "size": n,
        "T-world-to-base": matrix_json(&layout.write(world_from_base)),
        "timestamp-mono": t_mono,
        "timestamp-utc": utc,
        "count": count,
    });
    header[style.sensor_key] = matrix_json(&base_to_stream);
    let header = serde_json::json!(["perception-stream-frame", header]);
    let mut out = header.to_string().into_bytes();
    out.reserve(n * spec.format.channels() * 4);
    for v in &values[..n * spec.format.channels()] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// The stream faults of the mock, and when stream `name`'s connection is cut (only its first
/// connection is).
fn faults_of(robot: &Mutex<Robot>, name: &str) -> (StreamFaults, Option<f64>) {
    let faults = robot
        .lock()
        .map(|r| r.cfg.faults.stream.clone())
        .unwrap_or_default();
    let cut_at = faults.cut_after_s.filter(|_| {
        robot
            .lock()
            .is_ok_and(|mut r| r.cut_streams.insert(name.to_string()))
    });
    (faults, cut_at)
}

/// The robot as a frame of stream `name` sees it: its pose, its clock, the path it took over
/// the last `PATH_KEPT_S`, and whether the stream still runs.
#[allow(clippy::type_complexity)]
fn moment(robot: &Mutex<Robot>, name: &str) -> Option<(Pose2, f64, Vec<(f64, Pose2)>, bool)> {
    robot.lock().ok().map(|r| {
        let path: Vec<(f64, Pose2)> = r
            .history
            .iter()
            .filter(|(t, _)| *t >= r.t - PATH_KEPT_S)
            .copied()
            .collect();
        (r.pose, r.t, path, r.streams.contains(name))
    })
}

/// A frame's bytes spoilt by the stream faults: `torn`, half of its `data` bytes cut off the
/// end (then the next frame); `garbage`, 100 garbage bytes before it.
fn spoil(bytes: &mut Vec<u8>, data: usize, torn: bool, garbage: bool) {
    if torn {
        bytes.truncate(bytes.len() - data / 2);
    }
    if garbage {
        bytes.splice(0..0, (0..100u8).map(|k| k.wrapping_mul(37) ^ 0x5a));
    }
}

/// A stream's pace: the frames its client asked for and not yet sent (flow control
/// `request`), and when the next may go (never faster than the sensor).
struct Pace {
    asked: u64,
    next: tokio::time::Instant,
}

impl Pace {
    /// Waits until the next frame may go by `flow`: asked for and due (`request`: each byte
    /// the client sends asks for that many), or due with the rate reports read and let go
    /// (`framerate`, none). False when the client went away.
    async fn wait(&mut self, flow: FlowControl, tcp: &mut tokio::net::TcpStream) -> bool {
        let mut byte = [0u8; 256];
        match flow {
            FlowControl::Request => {
                while self.asked == 0 {
                    match tcp.read(&mut byte).await {
                        Ok(0) | Err(_) => return false,
                        Ok(n) => {
                            self.asked += byte[..n].iter().map(|b| u64::from(*b)).sum::<u64>();
                        }
                    }
                }
                self.asked -= 1;
                tokio::time::sleep_until(self.next).await;
            }
            FlowControl::Framerate | FlowControl::None => {
                tokio::time::sleep_until(self.next).await;
                while let Ok(Ok(n)) =
                    tokio::time::timeout(Duration::ZERO, tcp.read(&mut byte)).await
                {
                    if n == 0 {
                        return false;
                    }
                }
            }
        }
        true
    }
}

/// Serves a started stream on `listener`: one client, paced by `flow`, until it goes away.
pub(super) async fn serve_stream(
    listener: tokio::net::TcpListener,
    robot: Arc<Mutex<Robot>>,
    sensors: Arc<dyn Sensors>,
    start: PendingStart,
    style: FrameStyle,
) {
    // A client that never connects lets the port go after a while.
    let Ok(Ok((mut tcp, _))) =
        tokio::time::timeout(Duration::from_secs(10), listener.accept()).await
    else {
        return;
    };
    let spec = start.spec;
    let (faults, cut_at) = faults_of(&robot, &spec.name);
    let since = tokio::time::Instant::now();
    let mut sent = 0u64;
    let period = Duration::from_secs_f64(1.0 / spec.rate_hz);
    let mut pace = Pace {
        asked: 0,
        next: tokio::time::Instant::now(),
    };
    loop {
        if !pace.wait(start.flow, &mut tcp).await {
            return;
        }
        pace.next = tokio::time::Instant::now() + period;
        let Some((pose, t_mono, path, running)) = moment(&robot, &spec.name) else {
            return;
        };
        if !running {
            // Stopped (perception-stream-stop): the port closes.
            return;
        }
        let world_from_base = base_iso(pose);
        // Where the base stood `t` seconds from now (t <= 0): on the path it really took (a
        // sweep that began before a turn did is straight at its start), between the 10 ms
        // steps linearly.
        let pose_at = move |t: f64| base_iso(path_at(&path, pose, t_mono + t));
        let elapsed = since.elapsed().as_secs_f64();
        if cut_at.is_some_and(|s| elapsed >= s) {
            return;
        }
        if faults
            .stall
            .is_some_and(|(s, d)| elapsed >= s && elapsed < s + d)
        {
            continue;
        }
        sent += 1;
        let nth = |every: Option<u64>| every.is_some_and(|n| sent.is_multiple_of(n));
        // Rendered off the async workers, so that a slow render never delays the mock's
        // replies to commands (a real robot renders on hardware of its own).
        let (sensors2, spec2) = (sensors.clone(), spec.clone());
        let Ok(values) =
            tokio::task::spawn_blocking(move || sensors2.render(&spec2, t_mono, &pose_at)).await
        else {
            return;
        };
        let scale = if nth(faults.skew_every) { 1.01 } else { 1.0 };
        let mut bytes =
            frame_bytes_scaled(&spec, style, &world_from_base, &values, t_mono, scale, sent);
        let data = values.len() / spec.format.channels() * spec.format.channels() * 4;
        spoil(
            &mut bytes,
            data,
            nth(faults.torn_every),
            nth(faults.garbage_every),
        );
        if tcp.write_all(&bytes).await.is_err() {
            return;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, yaw: f64) -> Pose2 {
        Pose2 { x, y: 0.0, yaw }
    }

    /// A sweep is rendered along the path the base took: between steps linearly (yaw the
    /// short way round), the first pose before the path, the pose now after it.
    #[test]
    fn the_path_is_interpolated_between_its_steps() {
        let path = [
            (1.0, p(0.0, 3.1)),
            (1.01, p(0.01, -3.1)),
            (1.02, p(0.03, -3.1)),
        ];
        let now = p(0.03, -3.1);
        let mid = path_at(&path, now, 1.005);
        assert!((mid.x - 0.005).abs() < 1e-12, "{mid:?}");
        // Half of the 0.083 rad through +-pi, not of the 6.2 rad the long way.
        assert!((mid.yaw - (3.1 + 0.5 * (2.0 * std::f64::consts::PI - 6.2))).abs() < 1e-9);
        assert!((path_at(&path, now, 1.015).x - 0.02).abs() < 1e-12);
        assert_eq!(path_at(&path, now, 0.5), path[0].1);
        assert_eq!(path_at(&path, now, 1.02), now);
        assert_eq!(path_at(&path, now, 2.0), now);
        assert_eq!(path_at(&[], now, 0.0), now);
    }
}
