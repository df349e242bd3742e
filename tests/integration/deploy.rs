use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};

use super::{root, run, text};

/// A `digit-planner mock-robot` child on 127.0.0.1:0, killed on drop.
struct MockRobot {
    child: Child,
    url: String,
}

impl Drop for MockRobot {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn mock(pose: &str) -> MockRobot {
    let mut child = Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args([
            "mock-robot",
            "--listen",
            "127.0.0.1:0",
            "--pose",
            pose,
            "--time-scale",
            "20",
        ])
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
    let (s, c) = 0.5f64.sin_cos();
    (c * p.0 - s * p.1 + 1.0, s * p.0 + c * p.1 - 2.0)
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
        &["--map-to-world", "1,-2,0.5", "--log", log.to_str().unwrap()],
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
    // No robot there: a clear error after the retries.
    let o = deploy(tmp.path(), "ws://127.0.0.1:1", "3.6,3.0", &[]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("cannot connect"), "{}", text(&o));
}
