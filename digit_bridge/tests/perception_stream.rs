//! The perception-stream client against a strict fake robot over real sockets on 127.0.0.1:0:
//! a websocket that answers `perception-stream-start` without a refnum (as Agility's example
//! expects), refuses a second start of a running stream ("Duplicate stream") and never answers
//! a stop; a TCP port per start that honours flow control, writes its bytes in odd chunks and
//! injects faults (a torn frame, a non-rigid matrix, a stall, a cut connection).

#![allow(clippy::unwrap_used)]

use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use digit_bridge::client::{Client, ConnectOptions};
use digit_bridge::perception::header::matrix_json;
use digit_bridge::perception::stream::{self, check_streams};
use digit_bridge::perception::{FrameQueue, Health, Layout, StreamConfig, StreamError};
use futures_util::{SinkExt, StreamExt};
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
use rand::{RngExt, SeedableRng};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio_tungstenite::tungstenite::Message;

const LIDAR: &str = "upper-velodyne-vlp16/depth/points";
const IMAGE: &str = "forward-chest-realsense-d435/color/image-rect";

/// What the fake robot does, and what it saw.
#[derive(Debug, Clone, Default)]
struct Peer {
    layout: Option<Layout>,
    /// Frame index whose data is cut short by the next header (faults: first connection).
    tear_at: Option<u64>,
    /// Frame index whose `T-world-to-base` is scaled (not rigid).
    non_rigid_at: Option<u64>,
    /// After this frame the first connection goes silent for the duration.
    stall: Option<(u64, Duration)>,
    /// The first connection is closed after this many frames.
    cut_after: Option<u64>,
    /// The stream is running when the client first asks.
    running_already: bool,
    /// Frames per second in `framerate` mode.
    rate_hz: f64,
}

#[derive(Debug, Default)]
struct Seen {
    ports: Vec<u16>,
    starts: u32,
    stops: u32,
    flow: Vec<String>,
}

struct Robot {
    url: String,
    seen: Arc<Mutex<Seen>>,
}

/// The wall the LiDAR sees: x = 5 in the world.
fn wall(k: usize) -> Point3<f64> {
    Point3::new(5.0, -1.0 + 0.02 * k as f64, 0.2)
}

/// The base in the world (turned and moved a little) and the sensor on it.
fn poses() -> (Isometry3<f64>, Isometry3<f64>) {
    let world_from_base = Isometry3::from_parts(
        Translation3::new(0.7, -0.4, 0.95),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 0.25),
    );
    let base_from_sensor = Isometry3::from_parts(
        Translation3::new(0.05, 0.0, 0.45),
        UnitQuaternion::from_euler_angles(0.0, 0.05, 0.0),
    );
    (world_from_base, base_from_sensor)
}

/// Frame `index` of a connection (faults on the first connection only).
fn frame_bytes(peer: &Peer, index: u64, first: bool) -> Vec<u8> {
    let layout = peer.layout.unwrap_or(Layout::RowVector);
    let (w, s) = poses();
    let mut wm = layout.write(&w);
    if first && peer.non_rigid_at == Some(index) {
        wm[(0, 0)] *= 1.1;
    }
    let n = 100;
    let header = serde_json::json!(["perception-stream-frame", {
        "format": "XYZIRT", "size": n,
        "T-base-to-stream": matrix_json(&layout.write(&s)),
        "T-world-to-base": matrix_json(&wm),
        "timestamp-mono": index as f64 * 0.1,
        "timestamp-utc": 1.7e9 + index as f64 * 0.1,
    }]);
    let mut out = serde_json::to_vec(&header).unwrap();
    let sensor_from_world = (w * s).inverse();
    for k in 0..n {
        let p = sensor_from_world * wall(k);
        for v in [
            p.x as f32,
            p.y as f32,
            p.z as f32,
            1.0,
            (k % 16) as f32,
            0.0,
        ] {
            out.extend_from_slice(&v.to_le_bytes());
        }
    }
    out
}

/// Serves one connection of the stream's port: frames paced by the client's bytes
/// (`request`) or at the peer's rate (`framerate`), written in odd chunks.
async fn serve_port(
    mut tcp: tokio::net::TcpStream,
    peer: Peer,
    flow: String,
    first: bool,
    seed: u64,
) {
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let mut allowed = 0u64;
    let mut index = 0u64;
    let mut byte = [0u8; 64];
    loop {
        if flow == "request" {
            while allowed == 0 {
                match tcp.read(&mut byte).await {
                    Ok(0) | Err(_) => return,
                    Ok(n) => allowed += byte[..n].iter().map(|b| u64::from(*b)).sum::<u64>(),
                }
            }
            allowed -= 1;
        } else {
            tokio::time::sleep(Duration::from_secs_f64(1.0 / peer.rate_hz)).await;
            // Reports of the frame rate come once a second; read what there is.
            let _ = tokio::time::timeout(Duration::from_millis(1), tcp.read(&mut byte)).await;
        }
        if first && peer.cut_after == Some(index) {
            return;
        }
        if first
            && let Some((at, d)) = peer.stall
            && at == index
        {
            tokio::time::sleep(d).await;
        }
        let mut bytes = frame_bytes(&peer, index, first);
        if first && peer.tear_at == Some(index) {
            bytes.truncate(bytes.len() - 700);
        }
        let mut at = 0;
        while at < bytes.len() {
            let n = rng.random_range(1..4000).min(bytes.len() - at);
            if tcp.write_all(&bytes[at..at + n]).await.is_err() {
                return;
            }
            at += n;
            if rng.random_bool(0.2) {
                tokio::task::yield_now().await;
            }
        }
        index += 1;
    }
}

async fn robot(peer: Peer) -> Robot {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("ws://{}", listener.local_addr().unwrap());
    let seen = Arc::new(Mutex::new(Seen::default()));
    let seen2 = seen.clone();
    tokio::spawn(async move {
        let running = Arc::new(Mutex::new(peer.running_already));
        while let Ok((tcp, _)) = listener.accept().await {
            let (peer, seen, running) = (peer.clone(), seen2.clone(), running.clone());
            tokio::spawn(async move {
                let ws = tokio_tungstenite::accept_hdr_async(
                    tcp,
                    |_: &tokio_tungstenite::tungstenite::handshake::server::Request,
                     mut resp: tokio_tungstenite::tungstenite::handshake::server::Response| {
                        resp.headers_mut()
                            .insert("Sec-WebSocket-Protocol", "json-v1-agility".parse().unwrap());
                        Ok(resp)
                    },
                )
                .await
                .unwrap();
                let (mut sink, mut source) = ws.split();
                let mut connections = 0u64;
                while let Some(Ok(m)) = source.next().await {
                    // Pings are answered by the library; only text frames are requests.
                    let Message::Text(t) = m else { continue };
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    let refnum = v.get(2).cloned();
                    let reply = match v[0].as_str().unwrap() {
                        "get-perception-streams" => Some(serde_json::json!(["perception-streams",
                            {"available-streams": [LIDAR, IMAGE]}, refnum])),
                        "perception-stream-start" => {
                            seen.lock().unwrap().starts += 1;
                            let mut r = running.lock().unwrap();
                            if *r {
                                Some(
                                    serde_json::json!(["error", {"info": "Duplicate stream"}, refnum]),
                                )
                            } else {
                                *r = true;
                                let flow = v[1]["flow-control"].as_str().unwrap().to_string();
                                let port_listener =
                                    std::net::TcpListener::bind("127.0.0.1:0").unwrap();
                                port_listener.set_nonblocking(true).unwrap();
                                let port = port_listener.local_addr().unwrap().port();
                                {
                                    let mut s = seen.lock().unwrap();
                                    s.ports.push(port);
                                    s.flow.push(flow.clone());
                                }
                                let first = connections == 0;
                                connections += 1;
                                let (peer, running) = (peer.clone(), running.clone());
                                tokio::spawn(async move {
                                    let l =
                                        tokio::net::TcpListener::from_std(port_listener).unwrap();
                                    if let Ok((tcp, _)) = l.accept().await {
                                        serve_port(tcp, peer, flow, first, connections).await;
                                    }
                                    // A cut stream is no longer running.
                                    *running.lock().unwrap() = false;
                                });
                                // No refnum: as Agility's example reads it.
                                Some(
                                    serde_json::json!(["perception-stream-response", {"port": port}]),
                                )
                            }
                        }
                        "perception-stream-stop" => {
                            seen.lock().unwrap().stops += 1;
                            *running.lock().unwrap() = false;
                            None
                        }
                        _ => Some(serde_json::json!(["error", {"info": "unknown"}, refnum])),
                    };
                    if let Some(r) = reply {
                        sink.send(Message::text(r.to_string())).await.unwrap();
                    }
                }
            });
        }
    });
    Robot { url, seen }
}

async fn client(url: &str) -> Client {
    Client::connect(
        url,
        ConnectOptions {
            request_timeout: Duration::from_secs(2),
            ..Default::default()
        },
    )
    .await
    .unwrap()
}

/// Runs the stream for `secs` (or until `until` holds for the health), then stops it.
async fn run_for(
    c: &Client,
    cfg: &StreamConfig,
    secs: f64,
) -> (
    Result<digit_bridge::perception::StreamStats, StreamError>,
    Arc<FrameQueue>,
    Vec<Health>,
) {
    let queue = FrameQueue::new(64 << 20);
    let (tx, mut rx) = tokio::sync::watch::channel(Health::Starting);
    let healths = Arc::new(Mutex::new(vec![]));
    let h2 = healths.clone();
    let watcher = tokio::spawn(async move {
        while rx.changed().await.is_ok() {
            let h = *rx.borrow();
            let mut v = h2.lock().unwrap();
            if v.last()
                .is_none_or(|l: &Health| std::mem::discriminant(l) != std::mem::discriminant(&h))
            {
                v.push(h);
            }
        }
    });
    let stats = stream::run(
        c,
        "127.0.0.1",
        cfg,
        &queue,
        &tx,
        tokio::time::sleep(Duration::from_secs_f64(secs)),
    )
    .await;
    drop(tx);
    let _ = watcher.await;
    let h = healths.lock().unwrap().clone();
    (stats, queue, h)
}

/// Every point, mapped through the frame's transforms, lands on the wall: in the manual's
/// layout (the default) and in the other, pinned, paced at the rate asked for; the other
/// layout met with the default is refused frame by frame, counted.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_arrive_paced_and_placed_in_either_layout() {
    {
        let r = robot(Peer {
            layout: Some(Layout::ColumnVector),
            ..Default::default()
        })
        .await;
        let c = client(&r.url).await;
        let mut cfg = StreamConfig::new(LIDAR);
        cfg.rate_hz = Some(20.0);
        let (stats, queue, _) = run_for(&c, &cfg, 0.5).await;
        let stats = stats.unwrap();
        assert!(queue.is_empty(), "{} frames taken", queue.len());
        assert!(stats.layout_mismatch >= 3, "{stats:?}");
        assert_eq!(stats.layout_mismatch, stats.not_rigid);
    }
    for layout in [Layout::DOCUMENTED, Layout::ColumnVector] {
        let r = robot(Peer {
            layout: Some(layout),
            ..Default::default()
        })
        .await;
        let c = client(&r.url).await;
        let mut cfg = StreamConfig::new(LIDAR);
        cfg.rate_hz = Some(20.0);
        cfg.layout = layout;
        let (stats, queue, _) = run_for(&c, &cfg, 1.0).await;
        let stats = stats.unwrap();
        assert_eq!(stats.layout, Some(layout));
        let n = queue.len();
        assert!(
            (12..=24).contains(&n),
            "about 20 frames in 1 s at 20 Hz: {n}"
        );
        while let Some(f) = queue.try_pop() {
            assert_eq!(f.cloud.points.len(), 100);
            for (k, p) in f.cloud.points.iter().enumerate() {
                let q = f.world_from_base
                    * f.base_from_sensor
                    * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
                assert!(
                    (q - wall(k)).norm() < 1e-4,
                    "{layout:?}: {q} vs {}",
                    wall(k)
                );
            }
        }
        let seen = r.seen.lock().unwrap();
        assert_eq!(seen.flow, ["request"]);
        assert_eq!(seen.stops, 1, "stopped on the way out");
    }
}

/// A torn frame and a non-rigid matrix are each counted and the stream goes on; a cut
/// stream is started again (a new start, a new port) and frames come again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn torn_and_non_rigid_frames_are_counted_and_a_cut_stream_restarted() {
    let r = robot(Peer {
        tear_at: Some(2),
        non_rigid_at: Some(4),
        cut_after: Some(8),
        ..Default::default()
    })
    .await;
    let c = client(&r.url).await;
    let mut cfg = StreamConfig::new(LIDAR);
    cfg.rate_hz = Some(20.0);
    cfg.backoff = Duration::from_millis(100);
    let (stats, queue, health) = run_for(&c, &cfg, 1.5).await;
    let stats = stats.unwrap();
    assert_eq!(stats.decode.torn, 1, "{stats:?}");
    assert_eq!(stats.not_rigid, 1, "{stats:?}");
    assert!(
        stats
            .last_not_rigid
            .as_deref()
            .unwrap()
            .contains("T-world-to-base")
    );
    assert!(stats.restarts >= 1, "{stats:?}");
    let seen = r.seen.lock().unwrap();
    let ports: HashSet<u16> = seen.ports.iter().copied().collect();
    assert!(
        ports.len() >= 2,
        "a new port after the cut: {:?}",
        seen.ports
    );
    assert!(
        health
            .iter()
            .any(|h| matches!(h, Health::Restarting { .. })),
        "{health:?}"
    );
    // Frames from after the restart are there (the first connection gave at most 8, of which
    // one was torn and one refused).
    assert!(queue.len() > 8, "{}", queue.len());
}

/// A stream silent for longer than 3 periods (at least 0.5 s) is stale, then live again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_stream_is_stale_then_live() {
    let r = robot(Peer {
        stall: Some((3, Duration::from_millis(900))),
        rate_hz: 20.0,
        ..Default::default()
    })
    .await;
    let c = client(&r.url).await;
    // No rate asked: framerate flow control, expected at 10 Hz.
    let cfg = StreamConfig::new(LIDAR);
    let (stats, _, health) = run_for(&c, &cfg, 1.8).await;
    let stats = stats.unwrap();
    assert_eq!(stats.stale, 1, "{stats:?}");
    let kinds: Vec<&str> = health
        .iter()
        .map(|h| match h {
            Health::Starting => "starting",
            Health::Live => "live",
            Health::Stale { .. } => "stale",
            Health::Restarting { .. } => "restarting",
            Health::Stopped => "stopped",
        })
        .collect();
    assert_eq!(
        kinds,
        ["starting", "live", "stale", "live", "stopped"],
        "{health:?}"
    );
    assert_eq!(r.seen.lock().unwrap().flow, ["framerate"]);
}

/// A stream running already ("Duplicate stream") is stopped and started again; an image
/// stream or one the robot does not offer is refused by name.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn duplicate_starts_unknown_and_image_streams() {
    let r = robot(Peer {
        running_already: true,
        ..Default::default()
    })
    .await;
    let c = client(&r.url).await;
    let mut cfg = StreamConfig::new(LIDAR);
    cfg.rate_hz = Some(10.0);
    let (stats, queue, _) = run_for(&c, &cfg, 0.6).await;
    stats.unwrap();
    assert!(!queue.is_empty());
    {
        let seen = r.seen.lock().unwrap();
        assert_eq!(seen.starts, 2, "started again after the duplicate");
        assert_eq!(
            seen.stops, 2,
            "the duplicate stopped, then ours on the way out"
        );
    }
    let e = check_streams(&c, &[IMAGE.to_string()]).await.unwrap_err();
    assert!(matches!(e, StreamError::Image { .. }), "{e}");
    let e = check_streams(&c, &["no/such/points".to_string()])
        .await
        .unwrap_err();
    assert!(e.to_string().contains(LIDAR), "names what there is: {e}");
    check_streams(&c, &[LIDAR.to_string()]).await.unwrap();
}
