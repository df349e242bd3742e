//! Writes the fuzzers' seed corpora from real inputs of each kind:
//! `cargo run --release -p pipeline --example fuzz_seeds` (then `cargo +nightly fuzz run
//! TARGET` in `pipeline/` or `digit_bridge/`; see README.md, "Fuzzing").
//!
//! Seeds: a tiny simulated recording (`pipeline/fuzz/seeds/tiny.toml`, 23 kB) and its messages,
//! its ground-truth map_server map, Foxglove JSON messages, every bundled scene, both config
//! presets, and Digit frames each way.

use std::path::{Path, PathBuf};

use anyhow::Context;
use base64::Engine;

fn write(dir: &Path, target: &str, name: &str, bytes: &[u8]) -> anyhow::Result<()> {
    let d = dir.join(target);
    std::fs::create_dir_all(&d)?;
    std::fs::write(d.join(name), bytes).with_context(|| format!("{target}/{name}"))
}

fn main() -> anyhow::Result<()> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let corpus = root.join("pipeline/fuzz/corpus");
    let bridge = root.join("digit_bridge/fuzz/corpus");

    // A recording, and each cloud and TF message in it (CDR; and as ROS 1 by the first byte).
    let scene_text = std::fs::read_to_string(root.join("pipeline/fuzz/seeds/tiny.toml"))?;
    let scene = pipeline::sim::Scene::from_toml(&scene_text)?;
    let rec = pipeline::sim::simulate(&scene)?;
    let mcap = pipeline::sim::write_mcap(&rec, std::io::Cursor::new(Vec::new()))?.into_inner();
    write(&corpus, "mcap_replay", "tiny.mcap", &mcap)?;
    for (i, m) in mcap::MessageStream::new(&mcap)?.enumerate() {
        let m = m?;
        let schema = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        let target = match schema {
            "sensor_msgs/msg/PointCloud2" => "pointcloud2",
            "tf2_msgs/msg/TFMessage" => "tf_message",
            _ => continue,
        };
        for pick in [0u8, 1] {
            let mut b = vec![pick];
            b.extend_from_slice(&m.data);
            write(&corpus, target, &format!("msg{i}-{pick}"), &b)?;
        }
    }

    // The recording's ground-truth map: YAML, a zero byte, the PGM.
    let tmp = std::env::temp_dir().join(format!("fuzz_seeds_{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let grid = pipeline::sim::ground_truth(&scene);
    pipeline::grid::write_map(&grid, &tmp.join("map.yaml"))?;
    let mut map = std::fs::read(tmp.join("map.yaml"))?;
    map.push(0);
    map.extend(std::fs::read(tmp.join("map.pgm"))?);
    write(&corpus, "map_server", "tiny", &map)?;
    std::fs::remove_dir_all(&tmp)?;

    // Foxglove JSON: a cloud of three points with a pose, one transform, a list of two.
    let mut pts = Vec::new();
    for v in [1.0f32, 2.0, 0.5, 3.0, -1.0, 0.2, 0.0, 0.0, 1.5] {
        pts.extend_from_slice(&v.to_le_bytes());
    }
    let data = base64::engine::general_purpose::STANDARD.encode(&pts);
    let cloud = serde_json::json!({
        "timestamp": {"sec": 1700000000, "nsec": 5},
        "frame_id": "lidar",
        "pose": {"position": {"x": 0.1, "y": 0.0, "z": 1.2}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.38268, "w": 0.92388}},
        "point_stride": 12,
        "fields": [
            {"name": "x", "offset": 0, "type": 7},
            {"name": "y", "offset": 4, "type": 7},
            {"name": "z", "offset": 8, "type": 7}
        ],
        "data": data,
    });
    let tf = serde_json::json!({
        "timestamp": {"sec": 1700000000, "nsec": 0},
        "parent_frame_id": "map", "child_frame_id": "base_link",
        "translation": {"x": 1.0, "y": 2.0, "z": 0.0},
        "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    });
    let tfs = serde_json::json!({"transforms": [tf.clone(), {
        "timestamp": {"sec": 1700000000}, "parent_frame_id": "base_link", "child_frame_id": "lidar",
        "translation": {"z": 0.4}
    }]});
    for (name, v) in [("cloud", cloud), ("transform", tf), ("transforms", tfs)] {
        write(&corpus, "foxglove_json", name, v.to_string().as_bytes())?;
    }

    // Scenes and configs.
    for e in std::fs::read_dir(root.join("recordings/scenes"))? {
        let p = e?.path();
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or("scene");
        write(&corpus, "scene_toml", name, &std::fs::read(&p)?)?;
    }
    write(&corpus, "scene_toml", "tiny.toml", scene_text.as_bytes())?;
    for preset in ["default", "paper"] {
        let cfg = pipeline::Config::preset(preset)?;
        write(
            &corpus,
            "config_toml",
            preset,
            cfg.to_commented_toml().as_bytes(),
        )?;
    }

    // Digit frames: what the robot sends (one per seed), what a client sends (one per line).
    let robot = [
        r#"["object-kinematics",{"transform":{"rpyxyz":[0,0,0.3,1.5,2.0,1.0]},"velocity":{"rpyxyz":[0,0,0.1,0.3,0,0]}},7]"#,
        r#"["query-group",{"queries":[["object-kinematics",{"transform":{"xyz":[1,2,0],"rpy":[0,0,1]}}]]},3]"#,
        r#"["privileges",{"privileges":[{"privilege":"change-action-command","has":true}]},1]"#,
        r#"["robot-status",{"operation-mode":"locomotion","status":"ok"},2]"#,
        r#"["action-status-changed",{"status":"running","info":""},4]"#,
        r#"["error",{"info":"not allowed"},5]"#,
    ];
    for (i, f) in robot.iter().enumerate() {
        write(&bridge, "client_frame", &format!("robot{i}"), f.as_bytes())?;
    }
    use digit_bridge::protocol::{Action, Mobility, Pose2, Request};
    let session: Vec<String> = [
        Request::privilege(0),
        Request::GetRobotStatus,
        Request::QueryGroup {
            queries: vec![digit_bridge::protocol::KinematicsQuery::base()],
            period_s: 0.05,
        },
        Request::Action(digit_bridge::protocol::bounded_move(
            [0.2, 0.3, 0.0],
            Mobility::default(),
            0.3,
        )),
        Request::Action(Action::Duration {
            action: Box::new(Action::Move {
                axy: [0.2, 0.3, 0.0],
                mobility: None,
            }),
            seconds: 0.3,
            after_success: true,
        }),
        Request::Action(digit_bridge::protocol::goto(
            Pose2 {
                x: 1.0,
                y: 0.5,
                yaw: 0.3,
            },
            0.05,
            0.2,
            Mobility::default(),
        )),
        Request::RemoveAction { reference: Some(5) },
        Request::RemoveAction { reference: None },
        Request::Action(Action::Stand),
    ]
    .iter()
    .enumerate()
    .map(|(i, r)| r.frame(Some(i as u64 + 1)).to_text())
    .collect();
    write(
        &bridge,
        "mock_frames",
        "session",
        session.join("\n").as_bytes(),
    )?;
    println!(
        "seeds written to {} and {}",
        corpus.display(),
        bridge.display()
    );
    Ok(())
}
