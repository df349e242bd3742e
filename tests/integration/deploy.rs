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
fn robot_pose(url: &str) -> (f64, f64) {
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
