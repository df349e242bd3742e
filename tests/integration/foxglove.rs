//! `plan.mcap` and the live view as Foxglove reads them: every message decoded with the schema
//! the file (or the server's advertisement) carries — a protobuf descriptor set, as Foxglove
//! does, or a JSON schema — and checked against the official Foxglove definitions (message
//! names and field numbers, from the published `foxglove/schemas` .proto files).

use std::collections::BTreeMap;
use std::io::BufRead;
use std::path::Path;

use base64::Engine;
use prost_reflect::{DescriptorPool, DynamicMessage, SerializeOptions};

use super::{root, run, text};

/// The official field numbers of the schemas we write (foxglove/schemas, proto).
const OFFICIAL: &[(&str, &[(&str, u32)])] = &[
    (
        "foxglove.Grid",
        &[
            ("timestamp", 1),
            ("frame_id", 2),
            ("pose", 3),
            ("column_count", 4),
            ("cell_size", 5),
            ("row_stride", 6),
            ("cell_stride", 7),
            ("fields", 8),
            ("data", 9),
        ],
    ),
    ("foxglove.SceneUpdate", &[("deletions", 1), ("entities", 2)]),
    (
        "foxglove.SceneEntity",
        &[
            ("timestamp", 1),
            ("frame_id", 2),
            ("id", 3),
            ("lifetime", 4),
            ("frame_locked", 5),
            ("metadata", 6),
            ("arrows", 7),
            ("cubes", 8),
            ("spheres", 9),
            ("cylinders", 10),
            ("lines", 11),
            ("triangles", 12),
            ("texts", 13),
            ("models", 14),
        ],
    ),
    (
        "foxglove.LinePrimitive",
        &[
            ("type", 1),
            ("pose", 2),
            ("thickness", 3),
            ("scale_invariant", 4),
            ("points", 5),
            ("color", 6),
            ("colors", 7),
            ("indices", 8),
        ],
    ),
    (
        "foxglove.PointCloud",
        &[
            ("timestamp", 1),
            ("frame_id", 2),
            ("pose", 3),
            ("point_stride", 4),
            ("fields", 5),
            ("data", 6),
        ],
    ),
    ("foxglove.FrameTransforms", &[("transforms", 1)]),
    (
        "foxglove.FrameTransform",
        &[
            ("timestamp", 1),
            ("parent_frame_id", 2),
            ("child_frame_id", 3),
            ("translation", 4),
            ("rotation", 5),
        ],
    ),
    (
        "foxglove.PoseInFrame",
        &[("timestamp", 1), ("frame_id", 2), ("pose", 3)],
    ),
    (
        "foxglove.Log",
        &[
            ("timestamp", 1),
            ("level", 2),
            ("message", 3),
            ("name", 4),
            ("file", 5),
            ("line", 6),
        ],
    ),
    (
        "foxglove.PackedElementField",
        &[("name", 1), ("offset", 2), ("type", 3)],
    ),
    (
        "foxglove.SpherePrimitive",
        &[("pose", 1), ("size", 2), ("color", 3)],
    ),
];

/// Decodes one message with its channel's schema, as Foxglove would; checks the schema against
/// the official definitions. The message as JSON (proto field names, defaults included).
pub fn decode(schema_name: &str, encoding: &str, schema: &[u8], data: &[u8]) -> serde_json::Value {
    match encoding {
        "protobuf" => {
            let pool = DescriptorPool::decode(schema).unwrap_or_else(|e| {
                panic!("{schema_name}: the descriptor set does not parse: {e}")
            });
            for (name, fields) in OFFICIAL {
                if let Some(m) = pool.get_message_by_name(name) {
                    for (field, number) in *fields {
                        let f = m
                            .get_field_by_name(field)
                            .unwrap_or_else(|| panic!("{name} has no field `{field}`"));
                        assert_eq!(f.number(), *number, "{name}.{field}");
                    }
                }
            }
            let desc = pool
                .get_message_by_name(schema_name)
                .unwrap_or_else(|| panic!("the descriptor set lacks {schema_name}"));
            assert!(
                OFFICIAL.iter().any(|(n, _)| *n == schema_name),
                "{schema_name} is not one of the checked official schemas"
            );
            let msg = DynamicMessage::decode(desc, data)
                .unwrap_or_else(|e| panic!("{schema_name}: a message does not decode: {e}"));
            let opts = SerializeOptions::new()
                .use_proto_field_name(true)
                .skip_default_fields(false);
            msg.serialize_with_options(serde_json::value::Serializer, &opts)
                .unwrap()
        }
        "jsonschema" => {
            let schema: serde_json::Value = serde_json::from_slice(schema).unwrap();
            let msg: serde_json::Value = serde_json::from_slice(data).unwrap();
            // Foxglove's JSON-schema parser needs `properties`; every one given must be there.
            let props = schema["properties"].as_object().expect("properties");
            for (k, p) in props {
                let v = &msg[k];
                let ok = match &p["type"] {
                    serde_json::Value::String(t) => json_type(v) == t,
                    serde_json::Value::Array(ts) => ts.iter().any(|t| t == json_type(v)),
                    _ => true,
                };
                assert!(ok, "{schema_name}.{k} = {v} is not {}", p["type"]);
            }
            msg
        }
        other => panic!("{schema_name}: schema encoding `{other}`"),
    }
}

fn json_type(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "boolean",
        serde_json::Value::Number(n) if n.is_i64() || n.is_u64() => "integer",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "object",
    }
}

/// Every message of an MCAP file, decoded, by topic: (schema name, message, log time).
pub fn decode_file(path: &Path) -> BTreeMap<String, Vec<(String, serde_json::Value, u64)>> {
    let bytes = std::fs::read(path).unwrap();
    let mut topics: BTreeMap<String, Vec<_>> = BTreeMap::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let s = m
            .channel
            .schema
            .as_ref()
            .expect("every channel has a schema");
        let msg = decode(&s.name, &s.encoding, &s.data, &m.data);
        topics
            .entry(m.channel.topic.clone())
            .or_default()
            .push((s.name.clone(), msg, m.log_time));
    }
    topics
}

/// A protobuf `bytes` field as JSON (base64) back to bytes.
pub fn bytes(v: &serde_json::Value) -> Vec<u8> {
    base64::engine::general_purpose::STANDARD
        .decode(v.as_str().unwrap())
        .unwrap()
}

fn stamp_ns(msg: &serde_json::Value) -> u64 {
    // proto3 JSON renders a Timestamp as an RFC 3339 string; decode its seconds and nanos.
    let s = msg["timestamp"]
        .as_str()
        .unwrap_or_else(|| panic!("no timestamp in {msg}"));
    let (date, time) = s.trim_end_matches('Z').split_once('T').unwrap();
    let d: Vec<i64> = date.split('-').map(|x| x.parse().unwrap()).collect();
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms.split(':').map(|x| x.parse().unwrap()).collect();
    // Days from the civil date (Howard Hinnant's algorithm).
    let (y, m) = if d[1] <= 2 {
        (d[0] - 1, d[1] + 9)
    } else {
        (d[0], d[1] - 3)
    };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let doy = (153 * m + 2) / 5 + d[2] - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    let nanos: i64 = format!("{frac:0<9}")[..9].parse().unwrap();
    ((days * 86_400 + t[0] * 3600 + t[1] * 60 + t[2]) * 1_000_000_000 + nanos) as u64
}

#[test]
fn plan_mcap_loads_every_channel_on_the_recordings_timeline() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/paper_single.mcap");
    let o = run(tmp.path(), &["replay", rec.to_str().unwrap(), "--out", "o"]);
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    let stamp = report["stamp_ns"].as_u64().unwrap();
    // The recording's last cloud: inside its time range, not time 0.
    let info = run(tmp.path(), &["info", rec.to_str().unwrap(), "--json"]);
    let info: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
    assert!(stamp > 1_000_000_000_000_000_000, "stamp {stamp}");
    assert_eq!(
        stamp,
        report["perception"]["last_cloud_ns"].as_u64().unwrap()
    );
    let last = info["topics"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t["last_ns"].as_u64().unwrap())
        .max()
        .unwrap();
    assert!(stamp <= last, "{stamp} after the recording's end {last}");
    let topics = decode_file(&tmp.path().join("o/plan.mcap"));
    let names: Vec<&str> = topics.keys().map(String::as_str).collect();
    assert_eq!(
        names,
        [
            "/barriers",
            "/map",
            "/path",
            "/points",
            "/tf",
            "/trajectory",
            "/tree"
        ],
        "channels"
    );
    for (topic, msgs) in &topics {
        for (schema, msg, log_time) in msgs {
            assert_eq!(*log_time, stamp, "{topic} log time");
            if schema == "foxglove.SceneUpdate" {
                for e in msg["entities"].as_array().unwrap() {
                    assert_eq!(stamp_ns(e), stamp, "{topic} entity stamp");
                    let prims: usize = ["lines", "spheres", "arrows", "cubes", "texts"]
                        .iter()
                        .map(|k| e[k].as_array().map_or(0, Vec::len))
                        .sum();
                    assert!(prims > 0, "{topic}: empty entity {}", e["id"]);
                    for l in e["lines"].as_array().unwrap() {
                        assert!(
                            l["points"].as_array().unwrap().len() >= 2,
                            "{topic}: empty line"
                        );
                    }
                }
            } else if schema == "foxglove.FrameTransforms" {
                let t = &msg["transforms"][0];
                assert_eq!(t["parent_frame_id"], "map");
                assert_eq!(stamp_ns(t), stamp);
            } else {
                assert_eq!(stamp_ns(msg), stamp, "{topic} stamp");
            }
        }
    }
    // The grid colours itself: separate red/green/blue/alpha fields (Foxglove picks its
    // "RGBA (separate fields)" mode for them), four distinct colours for the four cell kinds.
    let map = &topics["/map"][0].1;
    let fields: Vec<&str> = map["fields"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["name"].as_str().unwrap())
        .collect();
    assert_eq!(&fields[..4], ["red", "green", "blue", "alpha"]);
    let data = bytes(&map["data"]);
    let stride = map["cell_stride"].as_u64().unwrap() as usize;
    let mut colours = std::collections::BTreeSet::new();
    for c in data.chunks(stride) {
        colours.insert([c[0], c[1], c[2], c[3]]);
    }
    let expected: std::collections::BTreeSet<[u8; 4]> =
        pipeline::render::GRID_COLOURS.into_iter().collect();
    assert_eq!(
        colours, expected,
        "free, unknown, occupied and inflated cells"
    );
    let points = &topics["/points"][0].1;
    let n = bytes(&points["data"]).len() / points["point_stride"].as_u64().unwrap() as usize;
    assert!(n > 500, "{n} decimated obstacle points");
    assert!(
        topics["/trajectory"][0].1["entities"][0]["lines"][0]["points"]
            .as_array()
            .unwrap()
            .len()
            > 5
    );
}

#[test]
fn plan_on_a_map_stamps_from_the_flag_or_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let o = run(tmp.path(), &["replay", rec.to_str().unwrap(), "--out", "r"]);
    assert!(o.status.success(), "{}", text(&o));
    let args = |out: &'static str| {
        vec![
            "plan",
            "--map",
            "r/map.yaml",
            "--start",
            "6.5,4",
            "--goal",
            "3.6,3",
            "--out",
            out,
        ]
    };
    let mut a = args("a");
    a.extend(["--stamp", "1700000000.25"]);
    let o = run(tmp.path(), &a);
    assert!(o.status.success(), "{}", text(&o));
    for msgs in decode_file(&tmp.path().join("a/plan.mcap")).values() {
        assert!(msgs.iter().all(|m| m.2 == 1_700_000_000_250_000_000));
    }
    // Without --stamp: the map file's modification time, the same on a second run.
    let o = run(tmp.path(), &args("b"));
    assert!(o.status.success(), "{}", text(&o));
    let o = run(tmp.path(), &args("c"));
    assert!(o.status.success(), "{}", text(&o));
    let mtime = std::fs::metadata(tmp.path().join("r/map.yaml"))
        .unwrap()
        .modified()
        .unwrap()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_nanos() as u64;
    let (b, c) = (
        std::fs::read(tmp.path().join("b/plan.mcap")).unwrap(),
        std::fs::read(tmp.path().join("c/plan.mcap")).unwrap(),
    );
    assert_eq!(b, c, "the same map gives the same plan.mcap");
    for msgs in decode_file(&tmp.path().join("b/plan.mcap")).values() {
        assert!(msgs.iter().all(|m| m.2 == mtime));
    }
}

/// A Foxglove WebSocket client as the app is one: it subscribes to every channel advertised
/// (then or later) and decodes each message with the schema its advertisement carries.
pub struct LiveClient {
    ws: tokio_tungstenite::WebSocketStream<
        tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>,
    >,
    /// Channel id -> (topic, schema name, schema encoding, schema).
    channels: BTreeMap<u64, (String, String, String, Vec<u8>)>,
    /// Subscription id -> channel id.
    subs: BTreeMap<u32, u64>,
    /// Each topic's latest message, decoded.
    pub got: BTreeMap<String, serde_json::Value>,
    /// Every message's topic, in order.
    pub seen: Vec<String>,
}

impl LiveClient {
    /// Connects, retrying a refused connection as the Foxglove app does (a view serves once
    /// its scene exists) for up to a minute.
    pub async fn connect(url: &str) -> Self {
        use tokio_tungstenite::tungstenite::client::IntoClientRequest;
        let deadline = tokio::time::Instant::now() + std::time::Duration::from_secs(60);
        let ws = loop {
            let mut req = url.into_client_request().unwrap();
            req.headers_mut()
                .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
            match tokio_tungstenite::connect_async(req).await {
                Ok((ws, _)) => break ws,
                Err(e) => {
                    assert!(tokio::time::Instant::now() < deadline, "{url}: {e}");
                    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
                }
            }
        };
        LiveClient {
            ws,
            channels: BTreeMap::new(),
            subs: BTreeMap::new(),
            got: BTreeMap::new(),
            seen: vec![],
        }
    }

    /// The topics advertised so far.
    pub fn advertised(&self) -> std::collections::BTreeSet<String> {
        self.channels.values().map(|c| c.0.clone()).collect()
    }

    /// Reads until `done(self)` holds; panics after `within`.
    pub async fn until(&mut self, within: std::time::Duration, done: impl Fn(&Self) -> bool) {
        use futures_util::{SinkExt, StreamExt};
        use tokio_tungstenite::tungstenite::Message;
        let deadline = tokio::time::Instant::now() + within;
        while !done(self) {
            let msg = tokio::time::timeout_at(deadline, self.ws.next())
                .await
                .unwrap_or_else(|_| {
                    panic!(
                        "not within {within:?}: advertised {:?}, got {:?}",
                        self.advertised(),
                        self.got.keys().collect::<Vec<_>>()
                    )
                })
                .expect("the server closed the connection")
                .unwrap();
            match msg {
                Message::Text(t) => {
                    let v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if v["op"] == "advertise" {
                        let mut want = vec![];
                        for c in v["channels"].as_array().unwrap() {
                            let id = c["id"].as_u64().unwrap();
                            // Protobuf schemas come base64-encoded, JSON schemas as text.
                            let schema = match c["schemaEncoding"].as_str() {
                                Some("protobuf") => bytes(&c["schema"]),
                                _ => c["schema"].as_str().unwrap().as_bytes().to_vec(),
                            };
                            self.channels.insert(
                                id,
                                (
                                    c["topic"].as_str().unwrap().to_string(),
                                    c["schemaName"].as_str().unwrap().to_string(),
                                    c["schemaEncoding"].as_str().unwrap().to_string(),
                                    schema,
                                ),
                            );
                            let sub = self.subs.len() as u32 + 1;
                            self.subs.insert(sub, id);
                            want.push(serde_json::json!({"id": sub, "channelId": id}));
                        }
                        let s = serde_json::json!({"op": "subscribe", "subscriptions": want});
                        self.ws
                            .send(Message::Text(s.to_string().into()))
                            .await
                            .unwrap();
                    }
                }
                Message::Binary(b) if b.first() == Some(&1) => {
                    let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
                    let (topic, name, enc, schema) = &self.channels[&self.subs[&sub]];
                    let msg = decode(name, enc, schema, &b[13..]);
                    self.seen.push(topic.clone());
                    self.got.insert(topic.clone(), msg);
                }
                _ => {}
            }
        }
    }

    /// Reads until every advertised channel has sent a message (and at least `topics` are
    /// advertised): a view advertises only what it sends.
    pub async fn every_channel(&mut self, topics: &[&str], within: std::time::Duration) {
        self.until(within, |c| {
            let ad = c.advertised();
            topics.iter().all(|t| ad.contains(*t)) && ad.iter().all(|t| c.got.contains_key(t))
        })
        .await;
    }
}

/// The first line of `child`'s stdout that starts with `live view: `: the view's URL.
pub fn view_url(lines: &mut impl Iterator<Item = std::io::Result<String>>) -> String {
    for line in lines {
        let line = line.unwrap();
        if let Some(rest) = line.strip_prefix("live view: ws://") {
            let url = format!("ws://{}", rest.split_whitespace().next().unwrap());
            assert!(url.starts_with("ws://127.0.0.1:"), "{url}");
            return url;
        }
    }
    panic!("the binary printed no live view address");
}

/// Reads `lines` (a child's stdout) up to the view's "still serving" after the work.
pub fn still_serving(lines: &mut impl Iterator<Item = std::io::Result<String>>) {
    for line in lines {
        if line.unwrap().starts_with("live view: still serving") {
            return;
        }
    }
    panic!("the view never said it was still serving");
}

/// Whether the client's last `/deploy/state` says the robot is at the goal.
fn at_the_goal(c: &LiveClient) -> bool {
    c.got
        .get("/deploy/state")
        .is_some_and(|m| m["message"] == "at the goal")
}

/// A child process, killed on drop.
pub struct Kill(pub std::process::Child);

/// The binary run with `args` in `dir` (a `--view` among them): the child, its pid, and its
/// stdout's lines after the view's URL, which is returned too.
pub fn spawn_viewing(
    args: &[&str],
    dir: &std::path::Path,
) -> (
    Kill,
    u32,
    std::io::Lines<std::io::BufReader<std::process::ChildStdout>>,
    String,
) {
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args(args)
        .current_dir(dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let pid = child.id();
    let mut lines = std::io::BufReader::new(stdout).lines();
    let url = view_url(&mut lines);
    (Kill(child), pid, lines, url)
}

impl Kill {
    /// Sends SIGINT (Ctrl-C) to `pid` and waits up to 10 s for the child to exit.
    pub fn ctrl_c(&mut self, pid: u32) -> std::process::ExitStatus {
        let _ = std::process::Command::new("kill")
            .args(["-INT", &pid.to_string()])
            .status();
        let t0 = std::time::Instant::now();
        loop {
            if let Some(s) = self.0.try_wait().unwrap() {
                return s;
            }
            assert!(t0.elapsed().as_secs() < 10, "Ctrl-C ends the view");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
    }
}

impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// The scene's topics (`plan.mcap`'s), as every view serves them.
const SCENE: [&str; 5] = ["/map", "/barriers", "/path", "/points", "/tf"];

/// `replay --view 127.0.0.1:0`: the view is bound before the work (its address is printed
/// first); a client (the Foxglove protocol, as the app speaks it) is advertised the scene and
/// the robot's pose, no deploy channels, and every channel advertised sends: decoded with the
/// advertised schemas.
#[test]
fn live_view_serves_the_map_and_a_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/paper_single.mcap");
    let (_guard, _, _lines, url) = spawn_viewing(
        &[
            "replay",
            rec.to_str().unwrap(),
            "--out",
            "o",
            "--view",
            "127.0.0.1:0",
        ],
        tmp.path(),
    );
    assert!(
        !tmp.path().join("o").exists(),
        "the view is bound before any output is written"
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = LiveClient::connect(&url).await;
        let mut want = SCENE.to_vec();
        want.push("/robot/pose");
        // The view is bound before the run: the deadline covers the run too (a loaded machine).
        c.every_channel(&want, std::time::Duration::from_secs(120))
            .await;
        assert!(
            c.advertised().iter().all(|t| !t.starts_with("/deploy")),
            "{:?}",
            c.advertised()
        );
        assert!(c.got["/map"]["column_count"].as_u64().unwrap() > 10);
        assert_eq!(c.got["/robot/pose"]["frame_id"], "map");
        let x = c.got["/robot/pose"]["pose"]["position"]["x"]
            .as_f64()
            .unwrap();
        assert!(x.is_finite());
    });
}

/// `deploy --view`: a client that connects only after the robot arrived still gets the whole
/// scene, the robot's last pose and the last state ("at the goal"); the view stays up after
/// the walk until Ctrl-C, and the exit code is the walk's.
#[test]
fn deploy_view_serves_the_scene_to_a_late_client_until_ctrl_c() {
    let robot = super::deploy::mock("6.5,4.0,3.0");
    let rec = root().join("recordings/lab_room.mcap");
    let tmp = tempfile::tempdir().unwrap();
    let (mut guard, pid, mut lines, url) = spawn_viewing(
        &[
            "deploy",
            "--robot",
            &robot.url,
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,3.0",
            // The mock's clock runs 20 times as fast: velocity commands (each bounded by an
            // action-duration on that clock) need real time; gotos do not.
            "--follow",
            "goto",
            "--view",
            "127.0.0.1:0",
        ],
        tmp.path(),
    );
    let mut said = vec![];
    for line in lines.by_ref() {
        let line = line.unwrap();
        let done = line.starts_with("live view: still serving");
        said.push(line);
        if done {
            break;
        }
    }
    assert!(
        said.iter().any(|l| l.starts_with("at the goal")),
        "{said:#?}"
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = LiveClient::connect(&url).await;
        let mut want = SCENE.to_vec();
        want.extend(["/robot/pose", "/deploy/state"]);
        c.every_channel(&want, std::time::Duration::from_secs(10))
            .await;
        assert_eq!(c.got["/deploy/state"]["message"], "at the goal");
        let p = &c.got["/robot/pose"]["pose"]["position"];
        let off = (p["x"].as_f64().unwrap() - 3.6).hypot(p["y"].as_f64().unwrap() - 3.0);
        assert!(off < 0.3, "the last pose is at the goal: {p}");
        assert_eq!(c.got["/robot/pose"]["frame_id"], "map");
    });
    assert!(
        guard.0.try_wait().unwrap().is_none(),
        "the view stays up after the walk"
    );
    let status = guard.ctrl_c(pid);
    assert_eq!(status.code(), Some(0), "arrived: exit 0 after Ctrl-C");
}

/// `deploy --live --view`: while the robot walks, a client gets the live map as it changes
/// (more than one), with the filter's barriers, the path, the obstacle points, the robot's
/// frame, pose and the filter's commands, in `world`, and the walk's state; after the walk,
/// "at the goal", also to a client that connects then; the view stays up until Ctrl-C, exit 0.
#[test]
fn deploy_live_view_shows_the_walk_while_it_walks() {
    let robot = super::map::lab_room_mock(&["--realism"]);
    let tmp = tempfile::tempdir().unwrap();
    let (mut guard, pid, mut lines, url) = spawn_viewing(
        &[
            "deploy",
            "--robot",
            &robot.url,
            "--live",
            "--goal",
            "5.0,4.6",
            "--view",
            "127.0.0.1:0",
        ],
        tmp.path(),
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    let walking = [
        "/map",
        "/barriers",
        "/path",
        "/points",
        "/tf",
        "/robot/pose",
        "/deploy/command",
        "/deploy/state",
    ];
    rt.block_on(async {
        let mut c = LiveClient::connect(&url).await;
        let path = |c: &LiveClient| {
            c.got.get("/path").map_or(0, |p| {
                p["entities"][0]["lines"][0]["points"]
                    .as_array()
                    .map_or(0, Vec::len)
            })
        };
        c.until(std::time::Duration::from_secs(20), |c| {
            walking.iter().all(|t| c.got.contains_key(*t)) && path(c) >= 2
        })
        .await;
        assert_eq!(c.got["/robot/pose"]["frame_id"], "world");
        assert!(c.got["/map"]["column_count"].as_u64().unwrap() > 10);
        let cmd = &c.got["/deploy/command"];
        assert!(cmd["filtered"]["v_mps"].as_f64().unwrap() >= 0.0, "{cmd}");
        c.until(std::time::Duration::from_secs(40), at_the_goal)
            .await;
        let maps = c.seen.iter().filter(|t| *t == "/map").count();
        assert!(maps >= 2, "the map is shown as it changes: {maps} maps");
        // A client that connects after the walk gets the last map and how the walk ended.
        let mut late = LiveClient::connect(&url).await;
        late.until(std::time::Duration::from_secs(10), |c| {
            c.got.contains_key("/map") && at_the_goal(c)
        })
        .await;
    });
    still_serving(&mut lines);
    assert!(guard.0.try_wait().unwrap().is_none(), "the view stays up");
    let status = guard.ctrl_c(pid);
    assert_eq!(status.code(), Some(0), "arrived: exit 0 after Ctrl-C");
}

/// The live view's cost to the control loop: `deploy --live` on the lab room (6.5, 4.0) ->
/// (3.6, 3.0), 3 alternating pairs of walks, one with a client that subscribes to every
/// channel and reads all (as the app does), one without a view. The bar: late ticks with the
/// client <= the rate without + 5 percentage points (medians).
#[test]
#[ignore = "six walks, about 90 s of real time"]
fn a_view_client_costs_the_live_walk_at_most_5_points_of_late_ticks() {
    let rt = tokio::runtime::Runtime::new().unwrap();
    let walk = |viewed: bool| -> f64 {
        let robot = super::map::lab_room_mock(&["--realism"]);
        let tmp = tempfile::tempdir().unwrap();
        let mut args = vec![
            "deploy", "--robot", &robot.url, "--live", "--goal", "3.6,3.0", "--report", "r.json",
        ];
        if viewed {
            args.extend(["--view", "127.0.0.1:0"]);
            let (mut guard, pid, mut lines, url) = spawn_viewing(&args, tmp.path());
            rt.block_on(async {
                let mut c = LiveClient::connect(&url).await;
                c.until(std::time::Duration::from_secs(90), at_the_goal)
                    .await;
                eprintln!("the client read {} messages", c.seen.len());
            });
            still_serving(&mut lines);
            guard.ctrl_c(pid);
        } else {
            let o = super::run(tmp.path(), &args);
            assert!(o.status.success(), "{}", super::text(&o));
        }
        let r: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join("r.json")).unwrap()).unwrap();
        let rate = r["late_ticks"].as_f64().unwrap() / r["ticks"].as_f64().unwrap().max(1.0);
        eprintln!(
            "{}: {} late of {} ticks ({:.1} %), walk {:.1} s",
            if viewed { "viewed" } else { "alone" },
            r["late_ticks"],
            r["ticks"],
            rate * 100.0,
            r["walk_s"].as_f64().unwrap()
        );
        rate
    };
    let (mut alone, mut viewed) = (vec![], vec![]);
    for _ in 0..3 {
        alone.push(walk(false));
        viewed.push(walk(true));
    }
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let (a, v) = (median(&mut alone), median(&mut viewed));
    eprintln!(
        "late ticks, medians: alone {:.1} %, viewed {:.1} %",
        a * 100.0,
        v * 100.0
    );
    assert!(v <= a + 0.05, "viewed {v:.3} vs alone {a:.3}");
}

/// `map --view`: while the session runs (before any output is written) a client gets the live
/// map, the obstacle points and the robot's pose in `world`; after it, the final map with its
/// barriers, until Ctrl-C; exit 0.
#[test]
fn map_view_shows_the_map_as_it_grows() {
    let robot = super::map::lab_room_mock(&[]);
    let tmp = tempfile::tempdir().unwrap();
    let (mut guard, pid, mut lines, url) = spawn_viewing(
        &[
            "map",
            "--robot",
            &robot.url,
            "--streams",
            "upper-velodyne-vlp16/depth/points,forward-pelvis-realsense-d430/depth/points",
            "--seconds",
            "4",
            "--out",
            "o",
            "--view",
            "127.0.0.1:0",
        ],
        tmp.path(),
    );
    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut c = LiveClient::connect(&url).await;
        c.until(std::time::Duration::from_secs(10), |c| {
            ["/map", "/points", "/robot/pose", "/tf"]
                .iter()
                .all(|t| c.got.contains_key(*t))
        })
        .await;
        assert!(
            !tmp.path().join("o").exists(),
            "the map is shown while the session runs"
        );
        assert_eq!(c.got["/robot/pose"]["frame_id"], "world");
        let p = &c.got["/robot/pose"]["pose"]["position"];
        assert!((p["x"].as_f64().unwrap() - 6.5).abs() < 0.05, "{p}");
        assert!(c.got["/map"]["column_count"].as_u64().unwrap() > 10);
        // After the session: the final map's barriers.
        c.until(std::time::Duration::from_secs(30), |c| {
            c.got.contains_key("/barriers")
        })
        .await;
    });
    still_serving(&mut lines);
    assert!(tmp.path().join("o/report.json").exists());
    assert!(guard.0.try_wait().unwrap().is_none(), "the view stays up");
    let status = guard.ctrl_c(pid);
    assert_eq!(status.code(), Some(0));
}
