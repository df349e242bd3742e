use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use super::{root, run, text};

/// A `digit-planner mock-robot` child on 127.0.0.1:0, killed on drop.
pub struct MockRobot {
    child: Child,
    pub url: String,
}

impl Drop for MockRobot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

pub fn mock(pose: &str) -> MockRobot {
    mock_with(pose, &["--time-scale", "20"])
}

pub fn mock_with(pose: &str, extra: &[&str]) -> MockRobot {
    let mut args = vec!["mock-robot", "--listen", "127.0.0.1:0", "--pose", pose];
    args.extend_from_slice(extra);
    let mut child = Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args(&args)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let addr = line
        .trim()
        .strip_prefix("listening on ")
        .unwrap_or_else(|| panic!("mock said {line:?}"))
        .to_string();
    MockRobot {
        child,
        url: format!("ws://{addr}"),
    }
}

/// The mock's pose, read over the API with the library client.
pub fn robot_pose(url: &str) -> (f64, f64) {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let c = digit_bridge::client::Client::connect(url, Default::default())
            .await
            .unwrap();
        let p = digit_bridge::follow::base_pose(&c).await.unwrap();
        (p.x, p.y)
    })
}

/// Runs `deploy` on the default recording with `extra` options.
fn deploy(dir: &std::path::Path, robot: &str, goal: &str, extra: &[&str]) -> std::process::Output {
    let rec = root().join("recordings/lab_room.mcap");
    let mut args = vec![
        "deploy",
        "--robot",
        robot,
        "--recording",
        rec.to_str().unwrap(),
        "--goal",
        goal,
    ];
    args.extend_from_slice(extra);
    run(dir, &args)
}

/// p_world = R(0.5) p_map + (1, -2).
fn world(p: (f64, f64)) -> (f64, f64) {
    let world_from_map = digit_planner::deploy::WorldFromMap {
        x: 1.0,
        y: -2.0,
        theta: 0.5,
    };
    let w = world_from_map
        * digit_bridge::protocol::Pose2 {
            x: p.0,
            y: p.1,
            yaw: 0.0,
        };
    (w.x, w.y)
}

#[test]
fn deploy_walks_the_mock_robot_to_the_goal_through_a_non_identity_frame() {
    let start = world((6.5, 4.0));
    let robot = mock(&format!("{},{},{}", start.0, start.1, 3.0));
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("frames.jsonl");
    let o = deploy(
        tmp.path(),
        &robot.url,
        "3.6,3.0",
        &[
            "--map-to-world",
            "1,-2,0.5",
            "--log",
            log.to_str().unwrap(),
            "--follow",
            "goto",
            "--speed-mps",
            "0.1",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("waypoint 1 of"), "{}", text(&o));
    let goal = world((3.6, 3.0));
    let end = robot_pose(&robot.url);
    assert!(
        (end.0 - goal.0).hypot(end.1 - goal.1) < 0.3,
        "robot at {end:?}, goal {goal:?}"
    );
    let frames = std::fs::read_to_string(&log).unwrap();
    assert!(frames.contains("action-goto") && frames.contains("request-privilege"));
    // Every remove-action names its action; the end leaves the stand in place.
    for l in frames.lines().filter(|l| l.contains("remove-action")) {
        assert!(l.contains("reference-number"), "{l}");
    }
}

/// The default mode against the realistic mock (real time, a short walk): streamed
/// action-move inside action-duration, the filter's numbers in the frame log, then a settling
/// goto; the final pose printed is the robot's.
#[test]
fn deploy_follows_by_velocity_against_the_realistic_mock() {
    let robot = mock_with("5.4,4.3,3.0", &["--realism"]);
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("frames.jsonl");
    let o = deploy(
        tmp.path(),
        &robot.url,
        "4.4,4.4",
        &["--log", log.to_str().unwrap()],
    );
    assert!(o.status.success(), "{}", text(&o));
    let end = robot_pose(&robot.url);
    assert!((end.0 - 4.4).hypot(end.1 - 4.4) < 0.15, "robot at {end:?}");
    assert!(text(&o).contains("the robot reports"), "{}", text(&o));
    let frames = std::fs::read_to_string(&log).unwrap();
    assert!(frames.contains("action-duration") && frames.contains("action-move"));
    assert!(
        frames.contains("\"tick\"") && frames.contains("min_h"),
        "filter numbers logged"
    );
    assert!(frames.contains("action-goto"), "the settling goto");
}

/// SIGTERM mid-walk: a stand is sent and seen running, never removed; exit non-zero.
#[cfg(unix)]
#[test]
fn a_signal_stands_the_robot_and_leaves_it_standing() {
    let robot = mock_with("6.5,4.0,3.0", &["--realism"]);
    let tmp = tempfile::tempdir().unwrap();
    let log = tmp.path().join("frames.jsonl");
    let rec = root().join("recordings/lab_room.mcap");
    let child = Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args([
            "deploy",
            "--robot",
            &robot.url,
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,3.0",
            "--log",
            log.to_str().unwrap(),
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until it streams motion, then send SIGTERM.
    let t0 = std::time::Instant::now();
    while !std::fs::read_to_string(&log)
        .unwrap_or_default()
        .contains("action-move")
    {
        assert!(t0.elapsed().as_secs() < 20, "no motion within 20 s");
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let t1 = std::time::Instant::now();
    let out = child.wait_with_output().unwrap();
    assert!(t1.elapsed().as_secs_f64() < 3.0, "exits within the bound");
    assert_ne!(out.status.code(), Some(0));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("SIGTERM") && err.contains("stand"), "{err}");
    let frames = std::fs::read_to_string(&log).unwrap();
    let lines: Vec<&str> = frames.lines().collect();
    let stand = lines
        .iter()
        .rposition(|l| l.contains("action-stand"))
        .expect("a stand was sent");
    assert!(
        lines[stand..].iter().any(|l| l.contains("running")),
        "the stand was seen running"
    );
    assert!(
        !lines[stand..].iter().any(|l| l.contains("remove-action")),
        "the stand is left"
    );
    // The robot has stopped: two reads 0.5 s apart agree.
    let a = robot_pose(&robot.url);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let b = robot_pose(&robot.url);
    assert!(
        (a.0 - b.0).hypot(a.1 - b.1) < 0.03,
        "still moving: {a:?} -> {b:?}"
    );
}

#[test]
fn dry_run_sends_nothing_and_bad_poses_are_refused() {
    let robot = mock("6.5,4.0,3.0");
    let tmp = tempfile::tempdir().unwrap();
    let o = deploy(tmp.path(), &robot.url, "3.6,3.0", &["--dry-run"]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(
        text(&o).contains("dry run: nothing sent") && text(&o).contains("1: ("),
        "{}",
        text(&o)
    );
    assert_eq!(robot_pose(&robot.url), (6.5, 4.0));
    // A frame that puts the robot outside the map: refused, exit 1, nothing sent.
    let o = deploy(
        tmp.path(),
        &robot.url,
        "3.6,3.0",
        &["--map-to-world", "20,0,0"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(text(&o).contains("refusing to move"), "{}", text(&o));
    assert_eq!(robot_pose(&robot.url), (6.5, 4.0));
    // A goal in an obstacle (a desk): exit 1.
    let o = deploy(tmp.path(), &robot.url, "0.1,0.1", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    // No robot there: a clear error, within the connect timeout (5 s), saying what was tried.
    let t = std::time::Instant::now();
    let o = deploy(tmp.path(), "ws://127.0.0.1:1", "3.6,3.0", &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o).contains("cannot connect to ws://127.0.0.1:1") && text(&o).contains("tried for"),
        "{}",
        text(&o)
    );
    assert!(t.elapsed().as_secs_f64() < 7.0, "{:?}", t.elapsed());
    // Not ws://HOST:PORT: refused at once, with the right form.
    for bad in [
        "http://127.0.0.1:8080",
        "127.0.0.1:8080",
        "ws://host",
        "wss://h:1",
    ] {
        let t = std::time::Instant::now();
        let o = deploy(tmp.path(), bad, "3.6,3.0", &[]);
        assert_eq!(o.status.code(), Some(1), "{bad}");
        assert!(text(&o).contains("ws://HOST:PORT"), "{bad}: {}", text(&o));
        assert!(t.elapsed().as_secs_f64() < 2.0, "{bad}: not retried");
    }
    // A dry run from a given pose needs no robot at all.
    let rec = root().join("recordings/lab_room.mcap");
    let o = run(
        tmp.path(),
        &[
            "deploy",
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,3.0",
            "--dry-run",
            "--pose",
            "6.5,4.0,3.0",
        ],
    );
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("dry run: nothing sent"), "{}", text(&o));
    // A robot standing 0.2 m from a desk's edge (y = 0.8), closer than its radius: refused,
    // plainly, exit 1, nothing sent.
    let robot = mock("3.5,1.0,1.57");
    let o = deploy(tmp.path(), &robot.url, "3.6,3.0", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("refusing to move the robot")
            && text(&o).contains("less than the robot's radius 0.25 m")
            && text(&o).contains("nothing sent"),
        "{}",
        text(&o)
    );
    assert_eq!(robot_pose(&robot.url), (3.5, 1.0));
}

/// A half-open link mid-walk (the mock stops reading and writing, the socket stays open):
/// deploy notices the silent pose stream, reconnects, stands the robot over the new
/// connection and exits 1; the robot is still.
#[test]
fn a_half_open_link_is_met_by_reconnecting_and_standing() {
    let robot = mock_with("6.5,4.0,3.0", &["--realism", "--faults", "half-open=2"]);
    let tmp = tempfile::tempdir().unwrap();
    let t = std::time::Instant::now();
    let o = deploy(tmp.path(), &robot.url, "3.6,3.0", &[]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        text(&o).contains("reconnected and stood the robot"),
        "{}",
        text(&o)
    );
    assert!(t.elapsed().as_secs_f64() < 15.0, "{:?}", t.elapsed());
    let a = robot_pose(&robot.url);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let b = robot_pose(&robot.url);
    assert!(
        (a.0 - b.0).hypot(a.1 - b.1) < 0.03,
        "still moving: {a:?} -> {b:?}"
    );
}

/// The bound the robot keeps: a `deploy` killed (SIGKILL) or frozen (SIGSTOP) mid-walk at
/// 0.3 m/s, against a mock that keeps walking when its client goes away (`disconnect=keep`):
/// the last streamed motion's sequence reaches its `action-idle`, so the mock's true speed is
/// 0 within the motion's duration (3 periods) plus v / a_max of braking. The mock runs in
/// process, on real time, so its true state is read directly.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_or_frozen_client_leaves_a_robot_that_stands_by_itself() {
    use digit_bridge::mock::{Faults, Mock, MockConfig, Realism};
    use digit_bridge::protocol::Pose2;
    let rec = root().join("recordings/lab_room.mcap");
    for signal in ["KILL", "STOP"] {
        let mock = std::sync::Arc::new(Mock::start(MockConfig {
            pose: Pose2 {
                x: 6.5,
                y: 4.0,
                yaw: 3.0,
            },
            faults: Faults::parse("disconnect=keep").unwrap(),
            realism: Some(Realism::default()),
            ..Default::default()
        }));
        let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
        let url = format!("ws://{}", listener.local_addr().unwrap());
        let m = mock.clone();
        let server = tokio::spawn(async move {
            digit_bridge::mock::serve_on(&m, listener, std::future::pending()).await;
        });
        let tmp = tempfile::tempdir().unwrap();
        let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_digit-planner"))
            .args([
                "deploy",
                "--robot",
                &url,
                "--recording",
                rec.to_str().unwrap(),
                "--goal",
                "3.6,3.0",
                "--speed-mps",
                "0.3",
            ])
            .current_dir(tmp.path())
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        // Walking at full speed.
        let t0 = std::time::Instant::now();
        while mock.velocity().is_none_or(|v| v.vx < 0.28) {
            assert!(
                t0.elapsed().as_secs() < 30,
                "{signal}: never walked at 0.3 m/s"
            );
            tokio::time::sleep(std::time::Duration::from_millis(10)).await;
        }
        let pid = child.id().to_string();
        let at = mock.time().unwrap();
        let killed = std::process::Command::new("kill")
            .args([&format!("-{signal}"), &pid])
            .status()
            .unwrap();
        assert!(killed.success());
        let stopped = loop {
            let v = mock.velocity().unwrap();
            let t = mock.time().unwrap();
            if v.vx.abs() < 0.01 && v.wz.abs() < 0.02 {
                break t - at;
            }
            assert!(
                t - at < 5.0,
                "{signal}: still walking {:.1} s after",
                t - at
            );
            tokio::time::sleep(std::time::Duration::from_millis(5)).await;
        };
        let cfg = digit_bridge::velocity::VelocityConfig::default();
        let bar = cfg.duration_periods / cfg.rate_hz + 0.3 / Realism::default().max_accel + 0.05;
        println!("SIG{signal}: the mock stood {stopped:.2} s after (bar {bar:.2} s)");
        assert!(
            stopped <= bar,
            "SIG{signal}: stood {stopped:.2} s after, bar {bar:.2} s"
        );
        // And it stays standing.
        tokio::time::sleep(std::time::Duration::from_millis(300)).await;
        assert!(mock.velocity().unwrap().vx.abs() < 0.01);
        assert_eq!(mock.action(), Some("idle"), "{signal}");
        let _ = child.kill();
        let _ = child.wait();
        server.abort();
    }
}

/// Digit's own avoidance keeps `robot radius + obstacle_threshold_m` (0.25 + 0.1 m) from
/// obstacles: a goal 0.3 m from the desk's mapped edge (y = 0.85), which replay plans to by an escape
/// edge, is refused before anything is sent, naming the clearance and the key; with the
/// threshold lowered it plans. With the robot's avoidance switched off (an expert's choice),
/// the walk says so on the console and in the report, and every motion carries it.
#[test]
fn the_robots_own_avoidance_is_named_at_preflight_and_when_off() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = root().join("recordings/lab_room.mcap");
    let dry = |extra: &[&str]| {
        let mut args = vec![
            "deploy",
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,1.15",
            "--dry-run",
            "--pose",
            "6.5,4.0,3.0",
        ];
        args.extend_from_slice(extra);
        run(tmp.path(), &args)
    };
    let o = dry(&[]);
    let t = text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("the goal (3.600, 1.150) is 0.300 m from an obstacle")
            && t.contains("robot.obstacle_threshold_m")
            && t.contains("nothing sent"),
        "{t}"
    );
    std::fs::write(
        tmp.path().join("low.toml"),
        "[robot]\nobstacle_threshold_m = 0.02\n",
    )
    .unwrap();
    let o = dry(&["--config", "low.toml"]);
    assert!(o.status.success(), "{}", text(&o));
    // Off: said, reported, sent.
    std::fs::write(
        tmp.path().join("off.toml"),
        "[robot]\navoid_obstacles = false\n",
    )
    .unwrap();
    let robot = mock("6.5,4.0,3.0");
    let log = tmp.path().join("frames.jsonl");
    let o = deploy(
        tmp.path(),
        &robot.url,
        "3.6,3.0",
        &[
            "--config",
            "off.toml",
            "--report",
            "r.json",
            "--log",
            log.to_str().unwrap(),
        ],
    );
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("obstacle avoidance is OFF"), "{t}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("r.json")).unwrap()).unwrap();
    assert_eq!(report["robot_avoidance"], "OFF", "{report}");
    assert_eq!(report["end"], "arrived", "{report}");
    assert_eq!(report["robot_stops"], 0, "{report}");
    let frames = std::fs::read_to_string(&log).unwrap();
    let moves: Vec<&str> = frames
        .lines()
        .filter(|l| l.contains("\"sent\"") && l.contains("action-move"))
        .collect();
    assert!(!moves.is_empty());
    assert!(
        moves
            .iter()
            .all(|l| l.contains("\"avoid-obstacles\":false")),
        "{}",
        moves[0]
    );
}

/// A robot that refuses the mobility parameters (as a firmware that knows none would) refuses
/// the first motion with an `error` naming the key: the walk ends there, the robot stands,
/// exit 1, the key in the message; in both following modes.
#[test]
fn a_robot_that_refuses_the_mobility_parameters_is_named_at_the_first_motion() {
    for follow in ["velocity", "goto"] {
        let robot = mock_with(
            "6.5,4.0,3.0",
            &["--time-scale", "20", "--faults", "refuse-mobility"],
        );
        let tmp = tempfile::tempdir().unwrap();
        let o = deploy(tmp.path(), &robot.url, "3.6,3.0", &["--follow", follow]);
        let t = text(&o);
        assert_eq!(o.status.code(), Some(1), "{follow}: {t}");
        assert!(
            t.contains("mobility-parameters: unknown key `avoid-obstacles`"),
            "{follow}: {t}"
        );
        assert_eq!(
            robot_pose(&robot.url),
            (6.5, 4.0),
            "{follow}: it never moved"
        );
    }
}

/// The report's final pose on a way out that is not arrival: a dropped link (the robot stood
/// over a new connection) reports the last pose the follower saw, with its age.
#[test]
fn the_report_gives_the_last_pose_seen_when_the_link_is_lost() {
    let robot = mock_with("6.5,4.0,3.0", &["--time-scale", "20", "--faults", "drop=6"]);
    let tmp = tempfile::tempdir().unwrap();
    let o = deploy(
        tmp.path(),
        &robot.url,
        "3.6,3.0",
        &["--follow", "goto", "--report", "r.json"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("r.json")).unwrap()).unwrap();
    assert_eq!(r["end"], "link", "{r}");
    let p = r["final_pose"].as_array().expect("a final pose");
    assert_eq!(p.len(), 3);
    assert!(r["final_pose_age_s"].as_f64().unwrap() >= 0.0, "{r}");
    let (x, y) = robot_pose(&robot.url);
    let seen = (p[0].as_f64().unwrap(), p[1].as_f64().unwrap());
    assert!(
        (x - seen.0).hypot(y - seen.1) < 0.5,
        "{seen:?} vs ({x}, {y})"
    );
}
