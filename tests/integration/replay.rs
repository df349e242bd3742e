use super::{root, run, text};

/// From any folder: a subfolder of a tree with the recording finds it above; a folder with
/// none near it replays the checkout's the binary was built from, naming it.
#[test]
fn no_arguments_replays_the_default_recording_into_out() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::create_dir_all(tmp.path().join("recordings")).unwrap();
    std::fs::create_dir_all(tmp.path().join("a/b")).unwrap();
    std::fs::copy(
        root().join("recordings/lab_room.mcap"),
        tmp.path().join("recordings/lab_room.mcap"),
    )
    .unwrap();
    let o = run(&tmp.path().join("a/b"), &[]);
    assert!(o.status.success(), "{}", text(&o));
    let above = tmp.path().join("recordings/lab_room.mcap");
    assert!(
        text(&o).contains(&format!(
            "the default recording {} into out/",
            above.display()
        )),
        "says which and where: {}",
        text(&o)
    );
    let elsewhere = tempfile::tempdir().unwrap();
    let built = root().join("recordings/lab_room.mcap");
    let o = run(elsewhere.path(), &[]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains(&built.display().to_string()),
        "{}",
        text(&o)
    );
    std::fs::rename(tmp.path().join("a/b/out"), tmp.path().join("out")).unwrap();
    for f in [
        "map.yaml",
        "map.pgm",
        "report.json",
        "plan.png",
        "plan.mcap",
        "barriers.json",
    ] {
        assert!(tmp.path().join("out").join(f).is_file(), "{f}");
    }
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("out/report.json")).unwrap())
            .unwrap();
    for key in [
        "version",
        "input",
        "timings_ms",
        "perception",
        "grid",
        "barriers",
        "plan",
    ] {
        assert!(report.get(key).is_some(), "report lacks {key}");
    }
    for key in ["ingest", "ground", "grid", "barriers", "plan", "total"] {
        assert!(report["timings_ms"][key].is_number(), "timings_ms.{key}");
    }
    assert_eq!(report["perception"]["clouds"], 14);
    assert!(report["perception"]["ground_points"].as_u64().unwrap() > 10_000);
    assert!(report["perception"]["obstacle_points"].as_u64().unwrap() > 10_000);
    assert_eq!(report["grid"]["resolution_m"], 0.05);
    assert!(report["grid"]["occupied_cells"].as_u64().unwrap() > 1000);
    assert_eq!(report["barriers"]["false_safe_cells"], 0);
    assert!(report["barriers"]["barriers"].as_u64().unwrap() > 10);
    assert_eq!(report["plan"]["status"], "solved");
    assert_eq!(report["plan"]["stats"]["solved"], true);
    assert!(report["plan"]["stats"]["path_length_m"].as_f64().unwrap() > 3.0);
    assert!(report["plan"]["stats"]["min_clearance_m"].as_f64().unwrap() >= 0.4 - 1e-9);
    let path: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("out/path.json")).unwrap()).unwrap();
    assert_eq!(path["frame_id"], "map");
    let w = path["waypoints"].as_array().unwrap();
    assert!(w.len() >= 3);
    assert_eq!(
        (w[0]["x"].as_f64().unwrap(), w[0]["y"].as_f64().unwrap()),
        (6.5, 4.0)
    );
    let last = w.last().unwrap();
    assert_eq!(
        (last["x"].as_f64().unwrap(), last["y"].as_f64().unwrap()),
        (3.6, 3.0)
    );
    let b: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("out/barriers.json")).unwrap())
            .unwrap();
    assert_eq!(b["inflation_m"], 0.4);
    assert_eq!(
        b["barriers"].as_array().unwrap().len() as u64,
        report["barriers"]["barriers"].as_u64().unwrap()
    );
    // Both read back into their types (unknown keys refused), and print to the same JSON.
    for (name, v) in [("path.json", &path), ("barriers.json", &b)] {
        let text = std::fs::read_to_string(tmp.path().join("out").join(name)).unwrap();
        let again = if name == "path.json" {
            let f: pipeline::files::PathFile = serde_json::from_str(&text).unwrap();
            assert_eq!(f.waypoints.len(), w.len());
            serde_json::to_value(f).unwrap()
        } else {
            let f: pipeline::files::BarriersFile = serde_json::from_str(&text).unwrap();
            assert!(
                f.barriers
                    .iter()
                    .all(|b| b.coefficients.len() == b.monomials.len())
            );
            serde_json::to_value(f).unwrap()
        };
        assert_eq!(&again, v, "{name}");
    }
    // The map reads back as written.
    let g = pipeline::grid::read_map(&tmp.path().join("out/map.yaml")).unwrap();
    assert_eq!(serde_json::json!(g.width), report["grid"]["width"]);
    // plan.mcap holds the same map, barriers and path, in the official Foxglove schemas.
    let topics = super::foxglove::decode_file(&tmp.path().join("out/plan.mcap"));
    let (schema, map, _) = &topics["/map"][0];
    assert_eq!(schema, "foxglove.Grid");
    assert_eq!(map["column_count"].as_u64().unwrap() as usize, g.width);
    let cells = super::foxglove::bytes(&map["data"]);
    assert_eq!(cells.len(), 6 * g.width * g.height);
    let occupied = cells.chunks(6).filter(|c| c[4] == 100).count();
    assert_eq!(occupied, g.count(pipeline::grid::Cell::Occupied));
    let (schema, scene, _) = &topics["/barriers"][0];
    assert_eq!(schema, "foxglove.SceneUpdate");
    assert_eq!(
        scene["entities"].as_array().unwrap().len(),
        b["barriers"].as_array().unwrap().len()
    );
    let path_line = &topics["/path"][0].1["entities"][0]["lines"][0];
    assert_eq!(path_line["points"].as_array().unwrap().len(), w.len());
    assert!(
        !topics["/tree"][0].1["entities"][0]["lines"][0]["points"]
            .as_array()
            .unwrap()
            .is_empty()
    );
}

/// Writes `bytes` as a whole recording in `tmp`; its path.
fn bytes_path(tmp: &tempfile::TempDir, bytes: &[u8]) -> String {
    let p = tmp.path().join("whole.mcap");
    std::fs::write(&p, bytes).unwrap();
    p.to_string_lossy().into_owned()
}

#[test]
fn replay_of_bad_input_is_a_clear_error() {
    let tmp = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(root().join("recordings/paper_single.mcap")).unwrap();
    let cut = tmp.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    // Cut short (a writer that died): replayed from what it holds, with one warning; the
    // scene metadata was at the end, so it stops after stage two.
    let o = run(tmp.path(), &["replay", cut.to_str().unwrap(), "--out", "o"]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(err.matches("damaged at byte").count(), 1, "{err}");
    assert!(err.contains("cut short"), "{err}");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    assert!(report["perception"]["clouds"].as_u64().unwrap() >= 5);
    assert_eq!(report["perception"]["damage"].as_array().unwrap().len(), 1);
    // --strict refuses it, naming the file and the flag.
    let o = run(
        tmp.path(),
        &["replay", cut.to_str().unwrap(), "--strict", "--out", "o2"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("cut.mcap") && text(&o).contains("--strict"),
        "{}",
        text(&o)
    );
    // A planning frame the recording lacks: the error lists the recording's frames and the
    // flag; the report of a good run names the frame chosen and why.
    let o = run(
        tmp.path(),
        &[
            "replay",
            bytes_path(&tmp, &bytes).as_str(),
            "--frame",
            "odom",
            "--out",
            "o3",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("`odom`")
            && t.contains("base_link")
            && t.contains("velodyne")
            && t.contains("--frame"),
        "{t}"
    );
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    assert_eq!(report["perception"]["frames"]["planning"], "map");
    assert_eq!(
        report["perception"]["sensors"]["/velodyne_points"]["kind"],
        "lidar"
    );
    let o = run(tmp.path(), &["replay", "nope.mcap"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("nope.mcap"));
    let rec = root().join("recordings/paper_single.mcap");
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--topics",
            "/nope",
            "--out",
            "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("/nope") && text(&o).contains("/velodyne_points"),
        "{}",
        text(&o)
    );
    std::fs::write(tmp.path().join("c.toml"), "[grid]\nresolution = 0.1\n").unwrap();
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--config",
            "c.toml",
            "--out",
            "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("resolution") && text(&o).contains("line 2"),
        "{}",
        text(&o)
    );
}

#[test]
fn a_config_and_a_topic_choice_take_effect() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("c.toml"), "[grid]\nresolution_m = 0.1\n").unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--config",
            "c.toml",
            "--topics",
            "/velodyne_points",
            "--start",
            "7.0,4.3",
            "--goal",
            "5.9,4.7",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    assert_eq!(report["grid"]["resolution_m"], 0.1);
    assert_eq!(report["perception"]["clouds"], 5);
}

#[test]
fn info_lists_topics_counts_and_frames() {
    let rec = root().join("recordings/lab_room.mcap");
    let o = run(&root(), &["info", rec.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    for s in [
        "/velodyne_points",
        "sensor_msgs/msg/PointCloud2",
        "/tf_static",
        "map -> base_link",
        "base_link -> velodyne (static)",
        "15.000 s",
        "digit-planner/scene",
    ] {
        assert!(t.contains(s), "info lacks `{s}`:\n{t}");
    }
    let o = run(&root(), &["info", rec.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["topics"].as_array().unwrap().len(), 6);
}

#[test]
fn plan_on_a_map_server_map_and_bad_endpoints() {
    let tmp = tempfile::tempdir().unwrap();
    let map = root().join("recordings/paper_single_gt.yaml");
    let m = map.to_str().unwrap();
    let o = run(
        tmp.path(),
        &[
            "plan",
            "--map",
            m,
            "--start",
            "0.9,0.8",
            "--goal=7.45,6.8,1.0",
            "--out",
            "o",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(tmp.path().join("o/report.json")).unwrap()).unwrap();
    assert_eq!(report["barriers"]["false_safe_cells"], 0);
    assert_eq!(report["plan"]["goal"]["theta"], 1.0);
    // Negative coordinates parse (and here are off the map); an obstacle is refused; both exit 1.
    let o = run(
        tmp.path(),
        &[
            "plan",
            "--map",
            m,
            "--start",
            "-5.1,-5.7",
            "--goal",
            "7.45,6.8",
            "--out",
            "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("off the map"), "{}", text(&o));
    let o = run(
        tmp.path(),
        &[
            "plan",
            "--map",
            m,
            "--start=-5.1,-5.7",
            "--goal",
            "7.45,6.8",
            "--out",
            "o",
        ],
    );
    assert!(text(&o).contains("off the map"), "{}", text(&o));
    let o = run(
        tmp.path(),
        &[
            "plan", "--map", m, "--start", "4.0,3.0", "--goal", "7.45,6.8", "--out", "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("inside an obstacle"), "{}", text(&o));
    let o = run(
        tmp.path(),
        &["plan", "--map", m, "--start", "1,x", "--goal", "7.45,6.8"],
    );
    assert_eq!(o.status.code(), Some(1), "a usage error is bad input");
    assert!(text(&o).contains("not a number"), "{}", text(&o));
}

/// A goal where the robot's body would overlap a chair (0.14 m from it, radius 0.25 m): exit 1,
/// the clearance and the radius in the message, and no path written.
#[test]
fn a_goal_inside_the_robot_radius_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--goal",
            "4.525,3.575",
            "--out",
            "o",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("the goal (4.525, 3.575) is 0.1") && t.contains("robot's radius 0.25 m"),
        "{t}"
    );
    assert!(!tmp.path().join("o/path.json").exists());
}

/// Config layers go key by key: a file that does not mention a key keeps the preset's value
/// (the paper preset's guide stays off), and `config --preset paper` reads back as the preset.
#[test]
fn config_layers_keep_the_preset_key_by_key() {
    let tmp = tempfile::tempdir().unwrap();
    let map = root().join("recordings/paper_single_gt.yaml");
    let m = map.to_str().unwrap();
    let report_config = |extra: &[&str], out: &str| {
        let mut args = vec![
            "plan", "--map", m, "--start", "0.9,0.8", "--goal", "7.45,6.8", "--out", out,
        ];
        args.extend_from_slice(extra);
        let o = run(tmp.path(), &args);
        assert!(o.status.success(), "{extra:?}: {}", text(&o));
        let r: serde_json::Value = serde_json::from_slice(
            &std::fs::read(tmp.path().join(out).join("report.json")).unwrap(),
        )
        .unwrap();
        r["config"].clone()
    };
    std::fs::write(tmp.path().join("c.toml"), "inflation_m = 0.4\n").unwrap();
    let paper = report_config(&["--preset", "paper"], "a");
    assert!(paper["plan"]["guide_after_iterations"].is_null(), "{paper}");
    let layered = report_config(&["--preset", "paper", "--config", "c.toml"], "b");
    assert_eq!(layered, paper);
    // The printed preset, read back with no --preset, is the preset.
    let o = run(tmp.path(), &["config", "--preset", "paper"]);
    assert!(o.status.success());
    std::fs::write(tmp.path().join("p.toml"), &o.stdout).unwrap();
    assert_eq!(report_config(&["--config", "p.toml"], "c"), paper);
    // A --preset that contradicts the file's is refused, naming both.
    let o = run(
        tmp.path(),
        &[
            "plan", "--map", m, "--start", "0.9,0.8", "--goal", "7.45,6.8", "--preset", "default",
            "--config", "p.toml",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("names preset = \"paper\""),
        "{}",
        text(&o)
    );
}

/// Errors that name the real cause: a missing map, a recording given as a map, negative values
/// for options that must be positive (parsed as values, then refused with the value).
#[test]
fn errors_name_the_real_cause() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let map = root().join("recordings/paper_single_gt.yaml");
    // A dry run of deploy on lab_room from its start, with `extra` options.
    let dry_run = |extra: &[&str]| {
        let mut args = vec![
            "deploy",
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,3.0",
            "--dry-run",
            "--pose",
            "6.5,4.0,3.0",
        ];
        args.extend_from_slice(extra);
        run(tmp.path(), &args)
    };
    let plan = |m: &str, extra: &[&str]| {
        let mut args = vec![
            "plan", "--map", m, "--start", "0.9,0.8", "--goal", "7.45,6.8",
        ];
        args.extend_from_slice(extra);
        run(tmp.path(), &args)
    };
    for (o, want) in [
        (plan("nosuch.yaml", &[]), "nosuch.yaml: No such file"),
        (
            plan(rec.to_str().unwrap(), &[]),
            "is not a map_server YAML map: it is an MCAP recording",
        ),
        (
            plan(map.to_str().unwrap(), &["--seed", "-1"]),
            "`-1` must be a whole number >= 0",
        ),
        (
            dry_run(&["--speed-mps", "-1"]),
            "--speed-mps -1: must be positive",
        ),
        (
            dry_run(&["--follow-margin-m", "-0.1"]),
            "--follow-margin-m -0.1: must be >= 0",
        ),
        (
            run(tmp.path(), &["mock-robot", "--time-scale", "-2"]),
            "--time-scale must be positive",
        ),
        // Faster than the config's robot limits allow.
        (
            dry_run(&["--speed-mps", "2"]),
            "--speed-mps 2: above the robot's limit robot.max_speed_mps = 1",
        ),
        // The recording's endpoints are in `map`; planning in another frame does not reuse them.
        (
            run(
                tmp.path(),
                &[
                    "replay",
                    rec.to_str().unwrap(),
                    "--frame",
                    "base_link",
                    "--out",
                    "f",
                ],
            ),
            "`start`: is in frame `map`, but the planning frame is `base_link`",
        ),
    ] {
        assert_eq!(o.status.code(), Some(1), "{want}: {}", text(&o));
        assert!(text(&o).contains(want), "want `{want}`: {}", text(&o));
    }
}

/// Start and goal THETA, as the README says: the goal's is the last waypoint's heading (and
/// where `deploy` ends facing); the start's is where the robot faces, and since Digit turns in
/// place at every node it leaves the path as it is. The same for `plan` and `replay`.
#[test]
fn start_and_goal_headings_do_what_the_readme_says() {
    let tmp = tempfile::tempdir().unwrap();
    let map = root().join("recordings/paper_single_gt.yaml");
    let rec = root().join("recordings/lab_room.mcap");
    let path_of = |args: &[&str], out: &str| -> Vec<[f64; 3]> {
        let mut a = args.to_vec();
        a.extend_from_slice(&["--out", out]);
        let o = run(tmp.path(), &a);
        assert!(o.status.success(), "{args:?}: {}", text(&o));
        let f: pipeline::files::PathFile =
            serde_json::from_slice(&std::fs::read(tmp.path().join(out).join("path.json")).unwrap())
                .unwrap();
        f.waypoints.iter().map(|w| [w.x, w.y, w.theta]).collect()
    };
    for (cmd, start, goal) in [
        (
            vec!["plan", "--map", map.to_str().unwrap()],
            "0.9,0.8",
            "7.45,6.8",
        ),
        (vec!["replay", rec.to_str().unwrap()], "6.5,4.0", "3.6,3.0"),
    ] {
        let with = |s: &str, g: &str, out: &str| {
            let mut a = cmd.clone();
            a.extend_from_slice(&["--start", s, "--goal", g]);
            path_of(&a, out)
        };
        let plain = with(start, goal, "a");
        let goal_theta = with(start, &format!("{goal},1.0"), "b");
        assert_eq!(goal_theta.last().unwrap()[2], 1.0, "{cmd:?}");
        assert_eq!(
            goal_theta[..goal_theta.len() - 1],
            plain[..plain.len() - 1],
            "{cmd:?}"
        );
        let start_theta = with(&format!("{start},1.57"), goal, "c");
        assert_eq!(
            start_theta, plain,
            "{cmd:?}: the start's heading leaves the path as it is"
        );
    }
}

/// What a person needs on the console: a line when `replay` stops after stage two, and why;
/// a warning for an endpoint inside the inflated margin.
#[test]
fn the_console_says_when_stage_two_ends_it_and_when_an_endpoint_escapes() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let r = rec.to_str().unwrap();
    // Cut in half, the recording has lost its scene metadata (written at the end): a start
    // alone asks no path.
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::write(tmp.path().join("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    let o = run(
        tmp.path(),
        &["replay", "cut.mcap", "--start", "6.5,4.0", "--out", "c"],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("no path asked: a start but no goal; stopped after stage two"),
        "{}",
        text(&o)
    );
    let o = run(tmp.path(), &["replay", r, "--out", "a"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!text(&o).contains("warning: the"), "{}", text(&o));
    // A goal 0.3 m in front of the desk at (3.5, 0.4): past the radius, inside the 0.4 m
    // inflation (found on the map the first run wrote).
    let g = pipeline::grid::read_map(&tmp.path().join("a/map.yaml")).unwrap();
    let y = (0..400)
        .map(|k| 0.8 + k as f64 * 1e-3)
        .find(|&y| g.clearance_at([3.5, y], 1.0) >= 0.3)
        .unwrap();
    let goal = format!("3.5,{y:.3}");
    let o = run(tmp.path(), &["replay", r, "--goal", &goal, "--out", "b"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("warning: the goal (3.500,") && text(&o).contains("escape edge"),
        "{}",
        text(&o)
    );
}

/// `--seed` is the planner's: a new seed changes the path, not the map (RANSAC has its own,
/// `ground.seed` in the config).
#[test]
fn the_planner_seed_changes_the_path_not_the_map() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let rec = rec.to_str().unwrap();
    for (out, seed) in [("a", "1"), ("b", "7")] {
        let o = run(tmp.path(), &["replay", rec, "--seed", seed, "--out", out]);
        assert!(o.status.success(), "{}", text(&o));
    }
    let read = |f: &str| std::fs::read(tmp.path().join(f)).unwrap();
    assert_eq!(
        read("a/map.pgm"),
        read("b/map.pgm"),
        "the map is the seed's"
    );
    assert_eq!(read("a/barriers.json"), read("b/barriers.json"));
    assert_ne!(read("a/path.json"), read("b/path.json"), "the path is");
    // The perception seed is a config key of its own and does change what RANSAC draws.
    std::fs::write(tmp.path().join("g.toml"), "[ground]\nseed = 7\n").unwrap();
    let o = run(
        tmp.path(),
        &["replay", rec, "--config", "g.toml", "--out", "c"],
    );
    assert!(o.status.success(), "{}", text(&o));
    let report: serde_json::Value = serde_json::from_slice(&read("c/report.json")).unwrap();
    assert_eq!(report["config"]["ground"]["seed"], 7, "{report}");
}

/// `--view` binds before any work: a port in use fails at once, and nothing is written.
#[test]
fn a_view_port_in_use_fails_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let rec = root().join("recordings/lab_room.mcap");
    let t0 = std::time::Instant::now();
    let o = run(
        tmp.path(),
        &[
            "replay",
            rec.to_str().unwrap(),
            "--out",
            "o",
            "--view",
            &addr,
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains(&format!("starting the live view on {addr}")),
        "{}",
        text(&o)
    );
    assert!(!tmp.path().join("o").exists(), "nothing written");
    assert!(t0.elapsed().as_secs_f64() < 2.0, "at once");
}
