//! The Foxglove WebSocket client (`digit_bridge::foxglove_ws`) against the real thing: the
//! `foxglove` crate's own server publishing raw `cdr` channels (the bundled recording's
//! PointCloud2 and TFMessage bytes), and against an unkind hand-made server (garbage binary
//! frames, a cut connection).

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use digit_bridge::foxglove_ws::{self, Session, Wanted};
use futures_util::{SinkExt, StreamExt};

use super::root;

/// Every message of `topics` in a recording: (topic, schema name, payload), in log order.
fn messages(path: &std::path::Path, topics: &[&str]) -> Vec<(String, String, Vec<u8>)> {
    let bytes = std::fs::read(path).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(Result::unwrap)
        .filter(|m| topics.contains(&m.channel.topic.as_str()))
        .map(|m| {
            let schema = m
                .channel
                .schema
                .as_ref()
                .map_or(String::new(), |s| s.name.clone());
            (m.channel.topic.clone(), schema, m.data.to_vec())
        })
        .collect()
}

/// A raw `cdr` channel of ROS 2 schema `schema` on `ctx`.
pub(crate) fn raw_channel(
    ctx: &Arc<foxglove::Context>,
    topic: &str,
    schema: &str,
) -> Arc<foxglove::RawChannel> {
    ctx.channel_builder(topic)
        .message_encoding("cdr")
        .schema(foxglove::Schema::new(schema, "ros2msg", b"".to_vec()))
        .build_raw()
        .unwrap()
}

pub(crate) struct Subscribed(Arc<AtomicUsize>, Arc<tokio::sync::Notify>);

/// The SDK's WebSocket server on `ctx` (its channels made before it starts: the SDK's advertise
/// race), on 127.0.0.1:0: its handle, its URL, and a way to wait for `n` subscriptions.
pub(crate) struct SdkServer {
    pub(crate) handle: foxglove::WebSocketServerHandle,
    pub(crate) url: String,
    count: Arc<AtomicUsize>,
    notify: Arc<tokio::sync::Notify>,
}

impl SdkServer {
    pub(crate) async fn start(ctx: &Arc<foxglove::Context>, name: &str) -> SdkServer {
        let (count, notify) = (
            Arc::new(AtomicUsize::new(0)),
            Arc::new(tokio::sync::Notify::new()),
        );
        let handle = ctx
            .websocket_server()
            .name(name)
            .listener(Arc::new(Subscribed(count.clone(), notify.clone())))
            .bind("127.0.0.1", 0)
            .start()
            .await
            .unwrap();
        let url = format!("ws://127.0.0.1:{}", handle.port());
        SdkServer {
            handle,
            url,
            count,
            notify,
        }
    }

    pub(crate) async fn subscribed(&self, n: usize) {
        while self.count.load(Ordering::SeqCst) < n {
            self.notify.notified().await;
        }
    }
}

impl foxglove::websocket::ServerListener for Subscribed {
    fn on_subscribe(
        &self,
        _client: foxglove::websocket::Client,
        _channel: foxglove::websocket::ChannelView,
    ) {
        self.0.fetch_add(1, Ordering::SeqCst);
        self.1.notify_one();
    }
}

/// The SDK's server with a PointCloud2, a TFMessage and an Image channel: the client
/// subscribes to the first two only and gets every message byte for byte; when the server
/// stops, the client's error says the connection ended.
#[test]
fn reads_the_sdk_servers_cdr_channels_byte_for_byte() {
    let rec = root().join("recordings/lab_room.mcap");
    let sent = messages(&rec, &["/velodyne_points", "/tf"]);
    assert!(sent.len() > 100);
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let ctx = foxglove::Context::new();
        // Channels made before the server starts (the SDK's advertise race).
        let raw = |topic: &str, schema: &str| raw_channel(&ctx, topic, schema);
        let points = raw("/velodyne_points", "sensor_msgs/msg/PointCloud2");
        let tf = raw("/tf", "tf2_msgs/msg/TFMessage");
        let _image = raw("/camera/image", "sensor_msgs/msg/Image");
        let server = SdkServer::start(&ctx, "foxglove_bridge (SDK)").await;
        let url = server.url.clone();
        let mut session = Session::new(Wanted::default());
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel();
        let client = {
            let url = url.clone();
            tokio::spawn(async move {
                let r = foxglove_ws::run(
                    &url,
                    &mut session,
                    |m| {
                        let _ = tx.send(m);
                    },
                    std::future::pending(),
                )
                .await;
                (r, session)
            })
        };
        server.subscribed(2).await;
        for (topic, _, data) in &sent {
            if topic == "/tf" {
                tf.log(data)
            } else {
                points.log(data)
            }
        }
        let mut got = vec![];
        while got.len() < sent.len() {
            let m = tokio::time::timeout(std::time::Duration::from_secs(20), rx.recv())
                .await
                .expect("every message within 20 s")
                .unwrap();
            got.push(m);
        }
        for ((topic, schema, data), m) in sent.iter().zip(&got) {
            assert_eq!(&m.channel.topic, topic);
            assert_eq!(&m.channel.schema_name, schema);
            assert_eq!(&m.payload, data, "{topic}: the bytes as sent");
        }
        // Decoded with our CDR decoders: a real cloud.
        let cloud = got
            .iter()
            .find(|m| m.channel.topic == "/velodyne_points")
            .unwrap();
        let pc = pipeline::msg::PointCloud2::from_cdr(&cloud.payload).unwrap();
        assert!(pc.len() > 10_000);
        let _ = server.handle.stop();
        let (r, session) = tokio::time::timeout(std::time::Duration::from_secs(10), client)
            .await
            .unwrap()
            .unwrap();
        let e = r.unwrap_err();
        assert!(e.to_string().contains("the connection ended"), "{e}");
        assert_eq!(
            session.server_name.as_deref(),
            Some("foxglove_bridge (SDK)")
        );
        assert_eq!(session.counts.not_subscribed, 1, "the image channel");
        assert_eq!(session.counts.bad_frames, 0);
        assert_eq!(session.counts.messages as usize, sent.len());
    });
}

/// An unkind server: it speaks the legacy subprotocol, advertises, then sends garbage binary
/// frames, a message for a subscription nobody made, one good message, and cuts the
/// connection. The bad frames are counted and named, the good one arrives, and the cut is a
/// named error.
#[test]
fn garbage_frames_are_counted_and_a_cut_is_named() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("ws://{}", listener.local_addr().unwrap());
        let server = tokio::spawn(async move {
            let (tcp, _) = listener.accept().await.unwrap();
            #[allow(clippy::result_large_err)]
            let pick = |req: &tokio_tungstenite::tungstenite::handshake::server::Request,
                        mut resp: tokio_tungstenite::tungstenite::handshake::server::Response| {
                let offered = req
                    .headers()
                    .get("sec-websocket-protocol")
                    .and_then(|v| v.to_str().ok())
                    .unwrap_or("")
                    .to_string();
                assert!(offered.contains("foxglove.websocket.v1"), "{offered}");
                resp.headers_mut()
                    .insert("sec-websocket-protocol", "foxglove.websocket.v1".parse().unwrap());
                Ok(resp)
            };
            let mut ws = tokio_tungstenite::accept_hdr_async(tcp, pick)
                .await
                .unwrap();
            use tokio_tungstenite::tungstenite::Message;
            let text = |v: serde_json::Value| Message::Text(v.to_string().into());
            ws.send(text(
                serde_json::json!({"op": "serverInfo", "name": "unkind"}),
            ))
            .await
            .unwrap();
            ws.send(text(serde_json::json!({"op": "advertise", "channels": [
                {"id": 3, "topic": "/points", "encoding": "cdr",
                 "schemaName": "sensor_msgs/msg/PointCloud2", "schema": ""}]})))
                .await
                .unwrap();
            // The subscription comes back.
            let sub = loop {
                if let Some(Ok(Message::Text(t))) = ws.next().await {
                    break serde_json::from_str::<serde_json::Value>(&t).unwrap();
                }
            };
            let id = sub["subscriptions"][0]["id"].as_u64().unwrap() as u32;
            for junk in [vec![], vec![1u8, 2, 3], vec![1u8; 7]] {
                ws.send(Message::Binary(junk.into())).await.unwrap();
            }
            let frame = |sub: u32| {
                let mut f = vec![1u8];
                f.extend(sub.to_le_bytes());
                f.extend(5u64.to_le_bytes());
                f.extend(b"payload");
                Message::Binary(f.into())
            };
            ws.send(frame(id + 40)).await.unwrap();
            ws.send(text(serde_json::json!({"nonsense": true})))
                .await
                .unwrap();
            ws.send(frame(id)).await.unwrap();
            // Cut: the TCP connection dropped without a close frame.
            drop(ws);
        });
        let mut session = Session::new(Wanted::default());
        let mut got = vec![];
        let r = tokio::time::timeout(
            std::time::Duration::from_secs(10),
            foxglove_ws::run(&url, &mut session, |m| got.push(m), std::future::pending()),
        )
        .await
        .unwrap();
        server.await.unwrap();
        let e = r.unwrap_err();
        assert!(e.to_string().contains("the connection ended"), "{e}");
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].payload, b"payload");
        assert_eq!(session.counts.bad_frames, 5, "{:?}", session.counts);
        assert!(session.counts.last_bad.is_some());
    });
}

/// A server that is not a Foxglove server (no subprotocol chosen) is refused by name.
#[test]
fn a_server_without_the_subprotocol_is_refused() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("ws://{}", listener.local_addr().unwrap());
        tokio::spawn(async move {
            let (tcp, _) = listener.accept().await.unwrap();
            let _ws = tokio_tungstenite::accept_async(tcp).await;
            tokio::time::sleep(std::time::Duration::from_secs(1)).await;
        });
        let mut session = Session::new(Wanted::default());
        let e = foxglove_ws::run(&url, &mut session, |_| {}, std::future::pending())
            .await
            .unwrap_err();
        assert!(e.to_string().contains("no Foxglove subprotocol"), "{e}");
        let e = foxglove_ws::run("http://x", &mut session, |_| {}, std::future::pending())
            .await
            .unwrap_err();
        assert!(e.to_string().contains("not a ws:// URL"), "{e}");
    });
}

/// `map --foxglove`: the SDK's server publishes lab_room's clouds (LiDAR and three depth
/// cameras) and transforms as raw `cdr` channels; the live map from it is replay's map of the
/// same recording (same rules: forgetting, half-cell depth decimation) to within 0.1 % of the
/// cells, in the frame replay chooses (`map`).
#[test]
fn map_from_a_foxglove_server_is_replays_map() {
    let rec = root().join("recordings/lab_room.mcap");
    let topics = [
        "/velodyne_points",
        "/forward_pelvis/depth/points",
        "/downward_pelvis/depth/points",
        "/rear_pelvis/depth/points",
        "/tf",
        "/tf_static",
    ];
    let sent = messages(&rec, &topics);
    let tmp = tempfile::tempdir().unwrap();
    // Ageing off in effect (its defaults would age the start's floor by the recording's end,
    // and replay plans from there); the live walks' session replays check ageing
    // (`live_deploy::check_session`).
    std::fs::write(
        tmp.path().join("live.toml"),
        "[grid]\nforget = true\nage_obstacles_s = 1e6\nage_movers_s = 1e6\nage_free_s = 1e6\n[ingest]\ndepth_voxel_m = 0.025\nlidar_sigma_m = 0.02\ndepth_sigma_per_m2 = 0.004\nlive_point_step_m = 0.0078125\n",
    )
    .unwrap();
    let rt = tokio::runtime::Runtime::new().unwrap();
    let out = rt.block_on(async {
        let ctx = foxglove::Context::new();
        let channels: Vec<_> = topics
            .iter()
            .map(|t| {
                let schema = &sent.iter().find(|m| m.0 == *t).unwrap().1;
                (t.to_string(), raw_channel(&ctx, t, schema))
            })
            .collect();
        let server = SdkServer::start(&ctx, "foxglove_bridge").await;
        let url = server.url.clone();
        let child = tokio::process::Command::new(env!("CARGO_BIN_EXE_digit-planner"))
            .args([
                "map",
                "--foxglove",
                &url,
                "--seconds",
                "5",
                "--config",
                "live.toml",
                "--out",
                "o",
                "--record",
                "session.mcap",
            ])
            .current_dir(tmp.path())
            .output();
        let publish = async {
            server.subscribed(topics.len()).await;
            for (topic, _, data) in &sent {
                let ch = &channels.iter().find(|c| &c.0 == topic).unwrap().1;
                ch.log(data);
                // A real bridge paces its messages; the client reads as fast as this.
                tokio::task::yield_now().await;
            }
        };
        let (out, ()) = tokio::join!(child, publish);
        let _ = server.handle.stop();
        out.unwrap()
    });
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{said}");
    let o = super::run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--config",
            "live.toml",
            "--out",
            "r",
        ],
    );
    assert!(o.status.success(), "{}", super::text(&o));
    let live = pipeline::grid::read_map(&tmp.path().join("o/map.yaml")).unwrap();
    let replay = pipeline::grid::read_map(&tmp.path().join("r/map.yaml")).unwrap();
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    let f = &report["live"]["foxglove"];
    println!("{said}\n{}", serde_json::to_string_pretty(f).unwrap());
    assert_eq!(report["live"]["frame"], "map");
    assert_eq!(
        f["protocol"]["messages"].as_u64().unwrap() as usize,
        sent.len()
    );
    assert_eq!(f["no_tf"], 0);
    let mut differ = 0;
    for r in 0..replay.height {
        for c in 0..replay.width {
            let p = replay.cell_center(c, r);
            let l = live.cell_of(p).map(|(lc, lr)| live.get(lc, lr));
            differ += usize::from(l != Some(replay.get(c, r)));
        }
    }
    let cells = replay.width * replay.height;
    println!(
        "live {} x {}, replay {} x {}: {differ} of {cells} cells differ",
        live.width, live.height, replay.width, replay.height
    );
    assert!(differ * 1000 <= cells, "{differ} of {cells} cells differ");
    // The session it recorded replays to the live map, cell for cell, with the config in its
    // metadata.
    let o = super::run(tmp.path(), &["replay", "session.mcap", "--out", "s"]);
    assert!(o.status.success(), "{}", super::text(&o));
    let session = pipeline::grid::read_map(&tmp.path().join("s/map.yaml")).unwrap();
    let mut differ = 0;
    for r in 0..live.height {
        for c in 0..live.width {
            let p = live.cell_center(c, r);
            let s = session.cell_of(p).map(|(sc, sr)| session.get(sc, sr));
            differ += usize::from(s != Some(live.get(c, r)));
        }
    }
    println!("session replayed: {differ} cells differ from the live map");
    assert_eq!(differ, 0, "the session's replay differs from the live map");
}
