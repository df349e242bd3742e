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
    mock_with(pose, &["--time-scale", "20"])
}

fn mock_with(pose: &str, extra: &[&str]) -> MockRobot {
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

/// One seeded random-fault deploy (issue #14, the robot side of the fault matrix).
#[derive(Debug)]
struct FaultCase {
    follow: &'static str,
    faults: String,
    time_scale: f64,
}

impl FaultCase {
    /// Velocity following in real time, or goto on a clock ten times fast; one or two faults
    /// at random simulated times within the walk.
    fn new(seed: u64) -> FaultCase {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
        let velocity = seed.is_multiple_of(2);
        let walk_s = if velocity { 4.0 } else { 10.0 };
        let mut faults = Vec::new();
        for _ in 0..rng.random_range(1..=2) {
            let s = rng.random_range(0.2..walk_s);
            faults.push(match rng.random_range(0..10) {
                0 => format!("drop={s:.2}"),
                1 => format!("half-open={s:.2}"),
                2 => format!("stall={s:.2}"),
                3 => format!("steal={s:.2}"),
                4 => format!("fail-goto={s:.2}"),
                5 => format!("delay={}", rng.random_range(20..150)),
                6 => format!("disconnect=keep,drop={s:.2}"),
                7 => format!("block={s:.2}:{:.2}", rng.random_range(0.5..4.0)),
                8 => "warn".to_string(),
                _ => continue,
            });
        }
        FaultCase {
            follow: if velocity { "velocity" } else { "goto" },
            faults: faults.join(","),
            time_scale: if velocity { 1.0 } else { 10.0 },
        }
    }
}

/// The mean of five reads of the robot's pose (the realistic mock's reports are noisy).
fn settled_pose(url: &str) -> (f64, f64) {
    let reads: Vec<_> = (0..5).map(|_| robot_pose(url)).collect();
    let n = reads.len() as f64;
    (
        reads.iter().map(|p| p.0).sum::<f64>() / n,
        reads.iter().map(|p| p.1).sum::<f64>() / n,
    )
}

/// Runs one case: the deploy as a process, killed (and the case failed) past the bound.
/// Returns the outcome's name for the tally.
fn fault_case(seed: u64) -> String {
    const BOUND: std::time::Duration = std::time::Duration::from_secs(90);
    let c = FaultCase::new(seed);
    let (start, goal) = if c.follow == "velocity" {
        ("5.4,4.3,3.0", "4.4,4.4")
    } else {
        ("6.5,4.0,3.0", "3.6,3.0")
    };
    let mut mock_args = vec!["--realism".to_string(), "--time-scale".into()];
    mock_args.push(c.time_scale.to_string());
    if !c.faults.is_empty() {
        mock_args.extend(["--faults".to_string(), c.faults.clone()]);
    }
    let robot = mock_with(
        start,
        &mock_args.iter().map(String::as_str).collect::<Vec<_>>(),
    );
    let tmp = tempfile::tempdir().unwrap();
    let report = tmp.path().join("report.json");
    let map = root().join("recordings/lab_room_gt.yaml");
    let (out, err) = (tmp.path().join("stdout"), tmp.path().join("stderr"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_digit-planner"))
        .args([
            "deploy",
            "--robot",
            &robot.url,
            "--map",
            map.to_str().unwrap(),
            "--goal",
            goal,
            "--follow",
            c.follow,
            "--report",
            report.to_str().unwrap(),
        ])
        .stdout(std::fs::File::create(&out).unwrap())
        .stderr(std::fs::File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > BOUND {
            let _ = child.kill();
            panic!("case {seed} {c:?}: no exit within {BOUND:?}");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let said = format!(
        "case {seed} {c:?}: exit {:?} after {:.1} s\n{}{}",
        status.code(),
        t0.elapsed().as_secs_f64(),
        std::fs::read_to_string(&out).unwrap_or_default(),
        std::fs::read_to_string(&err).unwrap_or_default()
    );
    // The robot ends stopped: after the braking time (0.5 s from full speed at the mock's
    // 1 m/s²), over one real second (ten simulated on the fast clock) the mean of five reports
    // moves less than 4 cm; walking, it would cover 0.1 m at least.
    std::thread::sleep(std::time::Duration::from_millis(600));
    let a = settled_pose(&robot.url);
    std::thread::sleep(std::time::Duration::from_secs(1));
    let b = settled_pose(&robot.url);
    assert!(
        (a.0 - b.0).hypot(a.1 - b.1) < 0.04,
        "{said}\nstill moving: {a:?} -> {b:?}"
    );
    // The exit code matches the outcome, and the report (when the walk began) agrees.
    let outcome = std::fs::read_to_string(&report)
        .ok()
        .map(|r| serde_json::from_str::<serde_json::Value>(&r).unwrap()["outcome"].clone());
    match status.code() {
        Some(0) => {
            assert!(said.contains("at the goal"), "{said}");
            assert_eq!(outcome, Some(serde_json::json!("arrived")), "{said}");
            let g: Vec<f64> = goal.split(',').map(|v| v.parse().unwrap()).collect();
            assert!(
                (b.0 - g[0]).hypot(b.1 - g[1]) < 0.3,
                "{said}\nexit 0 but the robot is at {b:?}"
            );
            "arrived".into()
        }
        Some(1) => {
            assert!(said.contains("error:"), "{said}");
            assert_ne!(outcome, Some(serde_json::json!("arrived")), "{said}");
            let e = std::fs::read_to_string(&err).unwrap_or_default();
            let first = e
                .lines()
                .find(|l| l.starts_with("error:"))
                .unwrap_or("error");
            first.chars().take(60).collect()
        }
        other => panic!("{said}\nexit {other:?}: only 0 (arrived) and 1 (fault, robot stood)"),
    }
}

/// Seeded random faults against the realistic mock over real sockets: 20 deploys here, 200 with
/// `FAULT_DEPLOYS=200` (any count). Every one exits 0 at the goal or 1 with the robot stood,
/// within 90 s, and the robot is still afterwards.
#[test]
fn random_fault_deploys_always_end_with_the_robot_stopped() {
    let n: u64 = std::env::var("FAULT_DEPLOYS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let next = std::sync::atomic::AtomicU64::new(0);
    let tally = std::sync::Mutex::new(std::collections::BTreeMap::<String, usize>::new());
    std::thread::scope(|s| {
        for _ in 0..2 {
            s.spawn(|| {
                loop {
                    let seed = next.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
                    if seed >= n {
                        break;
                    }
                    let o = fault_case(seed);
                    *tally.lock().unwrap().entry(o).or_default() += 1;
                }
            });
        }
    });
    let tally = tally.into_inner().unwrap();
    eprintln!("{n} fault deploys: {tally:#?}");
    assert!(
        tally.contains_key("arrived"),
        "some walks arrive: {tally:?}"
    );
    assert!(tally.len() > 1, "some faults stop a walk: {tally:?}");
}
