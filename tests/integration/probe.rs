//! `digit-planner probe` as a process against mocks in process (so that what the probe sent
//! can be read from the mock): the default and realistic mock, one that looks like 2022
//! firmware, one that writes the other matrix layout, another operation mode, a stream
//! another client runs, and peers that are not Digit (a plain websocket server, a closed
//! port).

use std::sync::Arc;

use digit_bridge::client::Client;
use digit_bridge::mock::{Faults, Mock, MockConfig, Realism};
use digit_bridge::perception::Layout;
use digit_bridge::protocol::{FlowControl, Pose2, Request};

use super::root;

/// A mock standing in lab_room with its sensors, served on 127.0.0.1:0: the mock, its URL and
/// the server task.
async fn lab_room(cfg: MockConfig) -> (Arc<Mock>, String, tokio::task::JoinHandle<()>) {
    let text = std::fs::read_to_string(root().join("recordings/scenes/lab_room.toml")).unwrap();
    let scene = pipeline::sim::Scene::from_toml(&text).unwrap();
    let sensors = digit_planner::sim_sensors::SceneSensors::new(scene).unwrap();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let url = format!("ws://{}", listener.local_addr().unwrap());
    let mock = Arc::new(Mock::start(MockConfig {
        pose: Pose2 {
            x: 6.5,
            y: 4.0,
            yaw: 3.0,
        },
        sensors: Some(Arc::new(sensors)),
        ..cfg
    }));
    let m = mock.clone();
    let server = tokio::spawn(async move {
        digit_bridge::mock::serve_on(&m, listener, std::future::pending()).await;
    });
    (mock, url, server)
}

/// `probe --robot URL --seconds 1.6 --out probe.json`: the exit code, the output and the JSON.
async fn probe(url: &str) -> (Option<i32>, String, Option<serde_json::Value>) {
    let url = url.to_string();
    tokio::task::spawn_blocking(move || {
        let tmp = tempfile::tempdir().unwrap();
        let o = super::run(
            tmp.path(),
            &[
                "probe",
                "--robot",
                &url,
                "--seconds",
                "1.6",
                "--out",
                "p.json",
            ],
        );
        let json = std::fs::read(tmp.path().join("p.json"))
            .ok()
            .map(|b| serde_json::from_slice(&b).unwrap());
        (o.status.code(), super::text(&o), json)
    })
    .await
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn probe_measures_every_stream_and_changes_nothing() {
    for realism in [None, Some(Realism::default())] {
        let (mock, url, server) = lab_room(MockConfig {
            realism: realism.clone(),
            ..Default::default()
        })
        .await;
        // Another client runs the forward camera already: the probe must not touch it.
        let other = Client::connect(&url, Default::default()).await.unwrap();
        let forward = "forward-pelvis-realsense-d430/depth/points";
        other
            .request(&Request::PerceptionStreamStart {
                stream: forward.into(),
                flow_control: FlowControl::Request,
            })
            .await
            .unwrap();
        let (code, out, json) = probe(&url).await;
        assert_eq!(code, Some(0), "{out}");
        let p = json.unwrap();
        assert_eq!(p["operation_mode"], "locomotion");
        assert_eq!(p["walk_could_start"], true, "{p}");
        assert!(p["pose"]["rate_hz"].as_f64().unwrap() > 20.0, "{p}");
        let streams = p["streams"].as_array().unwrap();
        assert_eq!(
            streams.len(),
            4 + 14,
            "four point streams, Agility's 14 image ones"
        );
        let by = |n: &str| streams.iter().find(|s| s["name"] == n).unwrap().clone();
        let lidar = by("upper-velodyne-vlp16/depth/points");
        assert_eq!(lidar["state"], "probed", "{lidar}");
        assert_eq!(lidar["format"], "XYZIRT");
        let rate = lidar["rate_hz"].as_f64().unwrap();
        assert!((7.0..=11.0).contains(&rate), "VLP-16 at {rate} Hz");
        assert_eq!(lidar["layout"], "documented");
        assert_eq!(lidar["rigid"], true);
        let down = by("downward-pelvis-realsense-d430/depth/points");
        let rate = down["rate_hz"].as_f64().unwrap();
        assert!((11.0..=16.0).contains(&rate), "RealSense at {rate} Hz");
        assert_eq!(down["stamps"]["unit"], "seconds", "{down}");
        assert_eq!(down["dropped_by_robot"], 0);
        assert_eq!(by(forward)["state"], "already running (not touched)");
        assert!(
            by("forward-tis-dfm27up/color/image-raw")["state"]
                .as_str()
                .unwrap()
                .starts_with("image")
        );
        assert!(out.contains("a walk could start"), "{out}");
        // Nothing a lab relies on changed: no action sent, the other client's stream still
        // runs, and only the streams the probe started were stopped.
        assert!(mock.commanded().is_empty(), "{:?}", mock.commanded());
        assert_eq!(mock.action(), None);
        let listed = other.request(&Request::GetPerceptionStreams).await.unwrap();
        match digit_bridge::protocol::Event::read(&listed) {
            digit_bridge::protocol::Event::PerceptionStreams { active, .. } => {
                assert_eq!(active, [forward.to_string()], "{active:?}")
            }
            e => panic!("{e:?}"),
        }
        server.abort();
    }
}

/// A mock that looks like 2022 firmware (`T-device-to-stream`) is read as it is; one that
/// writes the other matrix layout, or stands in another operation mode, is named with what
/// would stop a walk, exit 1.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn probe_names_what_would_stop_a_walk() {
    let (_m, url, server) = lab_room(MockConfig {
        sensor_transform_key: "T-device-to-stream",
        ..Default::default()
    })
    .await;
    let (code, out, json) = probe(&url).await;
    assert_eq!(code, Some(0), "{out}");
    assert_eq!(json.unwrap()["streams"][0]["layout"], "documented");
    server.abort();
    let (_m, url, server) = lab_room(MockConfig {
        stream_layout: Layout::ColumnVector,
        ..Default::default()
    })
    .await;
    let (code, out, _) = probe(&url).await;
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("not in the manual's layout") && out.contains("--stream-layout column"),
        "{out}"
    );
    server.abort();
    let (_m, url, server) = lab_room(MockConfig {
        faults: Faults::parse("mode=damping").unwrap(),
        ..Default::default()
    })
    .await;
    let (code, out, _) = probe(&url).await;
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("operation mode `damping`"), "{out}");
    server.abort();
}

/// Peers that are not Digit: a websocket server that speaks no `json-v1-agility`, and a port
/// nobody listens on: each named, exit 1, no table.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn probe_of_something_that_is_not_digit_is_named() {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let plain = tokio::spawn(async move {
        while let Ok((s, _)) = listener.accept().await {
            tokio::spawn(async move {
                if let Ok(mut ws) = tokio_tungstenite::accept_async(s).await {
                    use futures_util::StreamExt;
                    while ws.next().await.is_some() {}
                }
            });
        }
    });
    let (code, out, json) = probe(&format!("ws://{addr}")).await;
    assert_eq!(code, Some(1), "{out}");
    assert!(out.contains("is it Digit's JSON API"), "{out}");
    assert!(json.is_none());
    plain.abort();
    // A closed port.
    let port = {
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        l.local_addr().unwrap().port()
    };
    let (code, out, _) = probe(&format!("ws://127.0.0.1:{port}")).await;
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("cannot connect") && out.contains("is it Digit"),
        "{out}"
    );
}
