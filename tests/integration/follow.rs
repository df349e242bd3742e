//! Velocity following under the CBF filter, against the mock with realistic dynamics (pose
//! noise and latency, gait sway, acceleration limits), in process on tokio's paused clock over
//! an in-memory stream, so the figures are exact and the runs fast. The bars are the issue's:
//! clearance at the mock's true poses, h >= 0 at every tick's predicted pose, cross-track error,
//! completion time, and the robot stopped after faults.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use digit_bridge::client::{Client, ConnectOptions};
use digit_bridge::follow::{FollowError, FollowStats};
use digit_bridge::mock::{Faults, Mock, MockConfig, Realism};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::{self, Tick, VelocityConfig};
use digit_planner::deploy::CbfFilter;
use pipeline::plan::filter::{FilterConfig, SafetyFilter as Cbf};
use pipeline::run::{Run, Source};

use super::root;

/// The following margin: paths to follow are planned this much further from obstacles.
const MARGIN_M: f64 = 0.1;

/// lab_room planned at the inflation plus the following margin.
fn lab_room() -> Run {
    let f = std::fs::File::open(root().join("recordings/lab_room.mcap")).unwrap();
    let mut cfg = pipeline::Config::default();
    cfg.inflation_m += MARGIN_M;
    pipeline::run::run(
        "lab_room",
        Source::Recording(std::io::BufReader::new(f)),
        &cfg,
        None,
        None,
        1,
    )
    .unwrap()
}

fn filter_world(run: &Run) -> pipeline::run::FilterWorld {
    let cfg = pipeline::Config::default();
    pipeline::run::FilterWorld::new(run, cfg.inflation_m, &cfg).unwrap()
}

fn path_of(run: &Run) -> Vec<Pose2> {
    run.plan()
        .unwrap()
        .waypoints
        .iter()
        .map(|s| Pose2 {
            x: s.x,
            y: s.y,
            yaw: s.theta,
        })
        .collect()
}

fn dist_to_path(p: [f64; 2], path: &[Pose2]) -> f64 {
    path.windows(2)
        .map(|w| digit_bridge::protocol::segment_distance(p, w[0], w[1]).0)
        .fold(f64::INFINITY, f64::min)
}

/// The mock's true state over time: (mock seconds, pose, (speed, turn rate)).
type Truth = Vec<(f64, Pose2, digit_bridge::protocol::Velocity2)>;

/// A realistic mock and a client over a duplex stream; a task records the true poses.
struct Setup {
    mock: Arc<Mock>,
    client: Client,
    truth: Arc<Mutex<Truth>>,
}

async fn setup(start: Pose2, faults: &str) -> Setup {
    setup_seeing(start, faults, None).await
}

/// lab_room's scene as the mock's sensors and Digit's own obstacle map (its avoidance), with
/// `extra` TOML appended (say, a `[[dynamic]]` obstacle).
fn lab_room_scene(extra: &str) -> Arc<digit_planner::sim_sensors::SceneSensors> {
    let text = std::fs::read_to_string(root().join("recordings/scenes/lab_room.toml")).unwrap();
    let scene = pipeline::sim::Scene::from_toml(&format!("{text}\n{extra}")).unwrap();
    Arc::new(digit_planner::sim_sensors::SceneSensors::new(scene).unwrap())
}

/// [`setup`] with the mock seeing `scene` (its own avoidance acts on it).
async fn setup_seeing(
    start: Pose2,
    faults: &str,
    scene: Option<Arc<digit_planner::sim_sensors::SceneSensors>>,
) -> Setup {
    let mock = Arc::new(Mock::start(MockConfig {
        pose: start,
        faults: Faults::parse(faults).unwrap(),
        realism: Some(Realism::default()),
        sensors: scene.map(|s| s as Arc<dyn digit_bridge::mock::Sensors>),
        ..Default::default()
    }));
    let (a, b) = tokio::io::duplex(1 << 20);
    mock.serve(b);
    let client = Client::over(a, ConnectOptions::default()).await.unwrap();
    let truth = Arc::new(Mutex::new(Vec::new()));
    let (m, t) = (mock.clone(), truth.clone());
    tokio::spawn(async move {
        let mut iv = tokio::time::interval(Duration::from_millis(10));
        loop {
            iv.tick().await;
            if let (Some(time), Some(p), Some(v)) = (m.time(), m.pose(), m.velocity()) {
                t.lock().unwrap().push((time, p, v));
            }
        }
    });
    Setup {
        mock,
        client,
        truth,
    }
}

/// How a follow of lab_room's path ended: the outcome, the setup (mock, client, true poses),
/// the path and the robot's stops.
type Followed = (Result<Pose2, FollowError>, Setup, Vec<Pose2>, FollowStats);

/// lab_room's path followed by velocity (default settings) against the realistic mock with
/// `faults`, the mock seeing lab_room's scene (its own avoidance on, as by default).
async fn follow_with_faults(faults: &str) -> Followed {
    follow_in(faults, "").await
}

/// [`follow_with_faults`] in lab_room's scene with `extra` TOML appended.
async fn follow_in(faults: &str, extra: &str) -> Followed {
    let run = lab_room();
    let fw = filter_world(&run);
    let world = fw.world(&run);
    let path = path_of(&run);
    let filter = CbfFilter {
        filter: Cbf::new(&world, FilterConfig::default()),
        world_from_map: Default::default(),
    };
    let s = setup_seeing(path[0], faults, Some(lab_room_scene(extra))).await;
    let mut stats = FollowStats::default();
    let out = velocity::follow_velocity(
        &s.client,
        &path,
        &filter,
        &VelocityConfig::default(),
        &mut stats,
        &mut |_| {},
    )
    .await;
    (out, s, path, stats)
}

#[tokio::test(start_paused = true)]
async fn follows_the_certified_path_within_the_bars() {
    let run = lab_room();
    let fw = filter_world(&run);
    let world = fw.world(&run);
    let path = path_of(&run);
    let length: f64 = path
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    let filter = CbfFilter {
        filter: Cbf::new(&world, FilterConfig::default()),
        world_from_map: Default::default(),
    };
    // The mock sees the scene, and its own avoidance (on, as by default) acts on it: it must
    // not stop the walk the planner planned.
    let s = setup_seeing(path[0], "", Some(lab_room_scene(""))).await;
    let cfg = VelocityConfig::default();
    let mut ticks: Vec<Tick> = Vec::new();
    let mut stats = FollowStats::default();
    let t0 = tokio::time::Instant::now();
    let end = velocity::follow_velocity(&s.client, &path, &filter, &cfg, &mut stats, &mut |t| {
        ticks.push(*t)
    })
    .await
    .unwrap();
    assert!(cfg.mobility.avoid_obstacles, "Digit's own avoidance on");
    assert_eq!(
        stats.robot_stops, 0,
        "the robot's avoidance stopped the planned walk"
    );
    let took = t0.elapsed().as_secs_f64();
    let goal = path[path.len() - 1];
    assert!(
        (end.x - goal.x).hypot(end.y - goal.y) < 0.12,
        "ended at {end:?}, goal {goal:?}"
    );
    // h >= 0 at every tick's predicted pose.
    if let Some(k) = ticks
        .iter()
        .position(|t| t.command.min_h.is_some_and(|h| h < 0.0))
    {
        for t in &ticks[k.saturating_sub(8)..=k] {
            println!(
                "{:.1} s pose {:.3?} pred {:.3?} ref {:.2?} cmd v {:.3} w {:.3} h {:?} safe {}",
                t.t_s,
                t.pose,
                t.predicted,
                t.reference,
                t.command.v,
                t.command.omega,
                t.command.min_h,
                world.point_ok([t.predicted.x, t.predicted.y])
            );
        }
    }
    for t in &ticks {
        assert!(
            t.command.min_h.is_none_or(|h| h >= 0.0),
            "tick at {:.1} s: h = {:?} at {:?} (goal {goal:?}, escapes {:?})",
            t.t_s,
            t.command.min_h,
            t.predicted,
            (
                run.plan().unwrap().stats.escape_start,
                run.plan().unwrap().stats.escape_goal
            )
        );
        assert!(
            world.point_ok([t.predicted.x, t.predicted.y]),
            "tick {:.1} s predicted pose unsafe",
            t.t_s
        );
    }
    // At the mock's true poses: clearance to raw obstacles, and the cross-track error.
    let truth = s.truth.lock().unwrap().clone();
    let inflation = pipeline::Config::default().inflation_m;
    let mut worst_clearance = f64::INFINITY;
    let (mut sq, mut max_ct, mut n) = (0.0, 0.0f64, 0usize);
    for (_, p, _) in &truth {
        worst_clearance = worst_clearance.min(world.clearance([p.x, p.y]));
        let ct = dist_to_path([p.x, p.y], &path);
        sq += ct * ct;
        max_ct = max_ct.max(ct);
        n += 1;
    }
    let rms = (sq / n as f64).sqrt();
    let slow = ticks.iter().filter(|t| t.command.v < 0.05).count();
    let cut = ticks
        .iter()
        .filter(|t| t.command.v + 1e-3 < t.reference[0])
        .count();
    println!(
        "following phase {:.1} s, then settling; {slow} ticks below 5 cm/s, {cut} ticks braked by the filter",
        ticks.last().map_or(0.0, |t| t.t_s)
    );
    let bound = 1.15 * length / cfg.speed_mps;
    println!(
        "velocity following: {length:.2} m in {took:.1} s (bar {bound:.1} s), clearance >= {worst_clearance:.3} m, cross-track rms {rms:.3} m max {max_ct:.3} m, {} ticks",
        ticks.len()
    );
    assert!(
        worst_clearance >= inflation - 0.05,
        "clearance {worst_clearance:.3} m"
    );
    assert!(rms <= 0.05, "cross-track rms {rms:.3} m");
    assert!(max_ct <= 0.15, "cross-track max {max_ct:.3} m");
    assert!(took <= bound, "took {took:.1} s, bar {bound:.1} s");
}

/// The same path in goto mode, for comparison (the closing note's figure): it must arrive.
#[tokio::test(start_paused = true)]
async fn goto_mode_on_the_same_path_for_comparison() {
    let run = lab_room();
    let world = run.world();
    let legs: Vec<Pose2> = pipeline::run::legs(&world, run.plan().unwrap(), 1.0)
        .iter()
        .map(|s| Pose2 {
            x: s.x,
            y: s.y,
            yaw: s.theta,
        })
        .collect();
    let path = path_of(&run);
    let length: f64 = path
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    let s = setup(legs[0], "").await;
    let t0 = tokio::time::Instant::now();
    let cfg = digit_bridge::follow::FollowConfig {
        speed_mps: 0.3,
        ..Default::default()
    };
    let mut stats = FollowStats::default();
    let end = digit_bridge::follow::follow(&s.client, &legs, &cfg, &mut stats, |_| {})
        .await
        .unwrap();
    let took = t0.elapsed().as_secs_f64();
    println!(
        "goto mode: {length:.2} m in {took:.1} s ({:.2} x length / 0.3 m/s)",
        took / (length / 0.3)
    );
    // It arrives, unstopped, and slower than velocity following (it stops at every leg).
    let goal = legs[legs.len() - 1];
    assert!((end.x - goal.x).hypot(end.y - goal.y) < 0.25, "{end:?}");
    assert_eq!(stats.robot_stops, 0);
    assert!(took > length / 0.3, "took {took:.1} s");
}

/// The time from `t` (mock seconds) until the true speed is zero (below 1 cm/s and 0.02 rad/s).
fn stopped_after(truth: &Truth, t: f64) -> Option<f64> {
    truth
        .iter()
        .find(|(time, _, v)| *time >= t && v.vx.abs() < 0.01 && v.wz.abs() < 0.02)
        .map(|(time, _, _)| time - t)
}

/// Half-open link at 3 s: the client notices within 3 s of silence and stops; the robot had
/// stopped on its own once the last command's action-duration ran out.
#[tokio::test(start_paused = true)]
async fn a_half_open_link_is_detected_and_the_robot_stops_by_itself() {
    let cfg = VelocityConfig::default();
    let t0 = tokio::time::Instant::now();
    let (e, s, _, _) = follow_with_faults("half-open=3").await;
    let e = e.unwrap_err();
    let detected = t0.elapsed().as_secs_f64();
    assert!(
        matches!(e, FollowError::Client(_) | FollowError::StalePose { .. }),
        "{e}"
    );
    let truth = s.truth.lock().unwrap().clone();
    // The fault fires 3 s after the grant (mock time = test time here, from the grant on).
    let froze = truth.first().map_or(0.0, |t| t.0) + 3.0;
    let stop = stopped_after(&truth, froze).expect("the robot stops");
    let duration = cfg.duration_periods / cfg.rate_hz;
    println!(
        "half-open: detected after {detected:.1} s ({e}); robot stopped {stop:.2} s after the link froze (action-duration {duration:.1} s)"
    );
    assert!(
        stop <= duration + 0.1 + 0.3 / Realism::default().max_accel,
        "stopped {stop:.2} s after"
    );
    assert!(
        detected <= 3.0 + 3.0 + 0.5,
        "detected after {detected:.1} s"
    );
}

/// A stalled pose stream stops the robot within 0.5 s of the stall being detected.
#[tokio::test(start_paused = true)]
async fn a_stalled_pose_stream_stops_the_robot() {
    let (e, s, _, _) = follow_with_faults("stall=3").await;
    let e = e.unwrap_err();
    assert!(matches!(e, FollowError::StalePose { .. }), "{e}");
    let detected_at = s.mock.time().unwrap();
    tokio::time::sleep(Duration::from_millis(600)).await;
    let truth = s.truth.lock().unwrap().clone();
    let stop = stopped_after(&truth, detected_at).expect("stopped");
    assert!(
        stop <= 0.5,
        "stopped {stop:.2} s after the stall was detected"
    );
    assert_eq!(s.mock.action(), Some("stand"), "the stand is left in place");
}

/// A robot stop is the robot's verdict: the first `failure` stands the robot at once and is
/// never re-sent over; the walk probes later (1 s, then 2 s); a blockage that clears before a
/// probe is walked on to the goal, one that does not ends the walk standing at the third stop.
#[tokio::test(start_paused = true)]
async fn a_robot_stop_is_stood_and_probed_and_the_third_ends_the_walk() {
    let (end, _, path, stats) = follow_with_faults("block=3:1.5").await;
    let end = end.unwrap();
    let goal = path[path.len() - 1];
    assert!((end.x - goal.x).hypot(end.y - goal.y) < 0.12);
    assert!((1..=2).contains(&stats.robot_stops), "{stats:?}");
    let t0 = tokio::time::Instant::now();
    let (e, s, _, stats) = follow_with_faults("block=3:30").await;
    let took = t0.elapsed().as_secs_f64();
    let e = e.unwrap_err();
    assert!(
        matches!(e, FollowError::RobotStopped { stops: 3, .. }),
        "{e}"
    );
    assert_eq!(stats.robot_stops, 3);
    assert_eq!(s.mock.action(), Some("stand"));
    // Stops at 3 s, 4 s and 6 s (probes after 1 s, then 2 s), then the end.
    assert!(
        took > 3.0 + 3.0 && took < 3.0 + 3.0 + 1.0,
        "took {took:.1} s"
    );
    // No motion re-sent over a stop: after the blockage began, only the motion in flight and
    // the two probes (each stopped by its own failure before the next tick).
    let grant = s.truth.lock().unwrap().first().map_or(0.0, |t| t.0);
    let moves = s
        .mock
        .commanded()
        .iter()
        .filter(|(t, kind)| *t >= grant + 3.0 && kind != "action-stand")
        .count();
    assert!(moves <= 4, "{moves} motions sent while blocked");
}

/// Digit's own layer sees a person our map does not hold (an `unseen` obstacle of the scene,
/// standing on the path): the walk stands short of them, reports the robot's stops and ends
/// at the third, never walking into them and never looping.
#[tokio::test(start_paused = true)]
async fn a_person_only_the_robots_own_avoidance_sees_stands_the_walk() {
    let run = lab_room();
    let path = path_of(&run);
    // Halfway along the path.
    let mid = path[path.len() / 2];
    let person = format!(
        "[[dynamic]]\ncenter = [{:.3}, {:.3}]\nsize = [0.5, 0.5]\nz = [0.0, 1.7]\nappear_at_s = 0.0\nunseen = true\n",
        mid.x, mid.y
    );
    let (e, s, _, stats) = follow_in("", &person).await;
    let e = e.unwrap_err();
    assert!(
        matches!(e, FollowError::RobotStopped { stops: 3, .. }),
        "{e}"
    );
    assert_eq!(stats.robot_stops, 3);
    assert_eq!(s.mock.action(), Some("stand"));
    // Never in contact: the body (0.25 m) stays clear of the person's box.
    let truth = s.truth.lock().unwrap().clone();
    let closest = truth
        .iter()
        .map(|(_, p, _)| {
            let box_ = pipeline::geom::rect([mid.x, mid.y], [0.5, 0.5], 0.0);
            pipeline::geom::distance_to_polygon(&box_, [p.x, p.y]) - 0.25
        })
        .fold(f64::INFINITY, f64::min);
    println!("closest to the unseen person: {closest:.3} m from the body");
    assert!(closest > 0.0, "contact: {closest:.3} m");
}

/// A robot in another operation mode is never sent a motion.
#[tokio::test(start_paused = true)]
async fn another_operation_mode_is_refused_before_any_motion() {
    let (e, s, _, _) = follow_with_faults("mode=low-level-api").await;
    let e = e.unwrap_err();
    assert!(
        matches!(e, FollowError::Mode(ref m) if m == "low-level-api"),
        "{e}"
    );
    assert_eq!(s.mock.action(), None);
}
