//! The deploy loop as a library, in process: `digit_planner::deploy` against the realistic
//! mock over in-memory streams on tokio's paused clock (so a walk of 40 simulated seconds
//! takes a fraction of one), with the mock's true state as the judge.

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::Duration;

use digit_bridge::client::{Client, ClientError, ConnectOptions};
use digit_bridge::follow::FollowError;
use digit_bridge::mock::{Faults, Mock, MockConfig, Realism};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::VelocityConfig;
use digit_planner::deploy::live::LiveError;
use digit_planner::deploy::{
    self, Connector, DeployConfig, DeployError, Follow, Planned, Unobserved, WorldFromMap,
};
use pipeline::run::{Endpoint, Source};

use super::root;

/// Every connection is a new in-memory stream served by the same mock.
struct Duplex(Arc<Mock>);

impl Connector for Duplex {
    fn connect(&self) -> Pin<Box<dyn Future<Output = Result<Client, ClientError>> + Send + '_>> {
        Box::pin(async move {
            let (a, b) = tokio::io::duplex(1 << 20);
            self.0.serve(b);
            Client::over(a, ConnectOptions::default()).await
        })
    }
}

fn mock(pose: Pose2, faults: &str) -> Arc<Mock> {
    Arc::new(Mock::start(MockConfig {
        pose,
        faults: Faults::parse(faults).unwrap(),
        realism: Some(Realism::default()),
        ..Default::default()
    }))
}

fn config(follow: Follow, goal: [f64; 2]) -> DeployConfig {
    DeployConfig {
        follow,
        velocity: VelocityConfig::default(),
        follow_margin_m: 0.1,
        world_from_map: WorldFromMap {
            x: 1.0,
            y: -2.0,
            theta: 0.5,
        },
        goal: Endpoint {
            x: goal[0],
            y: goal[1],
            theta: None,
        },
        seed: 1,
    }
}

fn lab_room() -> Source<std::io::BufReader<std::fs::File>> {
    let f = std::fs::File::open(root().join("recordings/lab_room.mcap")).unwrap();
    Source::Recording(std::io::BufReader::new(f))
}

/// lab_room's start (6.5, 4.0) facing the goal, in the world frame of `d`.
fn start_in_world(d: &DeployConfig) -> Pose2 {
    d.world_from_map
        * Pose2 {
            x: 6.5,
            y: 4.0,
            yaw: 3.0,
        }
}

/// The robot is still: it does not move over a second, and its true speed and turn rate are
/// about zero (standing, or with no action: the mock stands when its commander leaves).
async fn assert_still(m: &Mock) {
    tokio::time::sleep(Duration::from_secs(1)).await;
    let a = m.pose().unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let b = m.pose().unwrap();
    assert!(
        (a.x - b.x).hypot(a.y - b.y) < 0.04,
        "still moving: {a:?} -> {b:?}"
    );
    let v = m.velocity().unwrap();
    assert!(v.vx.abs() < 0.02 && v.wz.abs() < 0.05, "{v:?}");
    assert!(
        matches!(m.action(), None | Some("stand")),
        "{:?}",
        m.action()
    );
}

#[tokio::test(start_paused = true)]
async fn both_modes_walk_to_the_goal_through_a_non_identity_frame() {
    for follow in [Follow::Velocity, Follow::Goto] {
        let d = config(follow, [3.6, 3.0]);
        let (walked, m) = walk_lab_room(&d, "", std::future::pending()).await;
        let end = walked
            .arrived()
            .unwrap_or_else(|| panic!("{}", walked.outcome()));
        let goal = d.world_from_map
            * Pose2 {
                x: 3.6,
                y: 3.0,
                yaw: 0.0,
            };
        let truth = m.pose().unwrap();
        assert!(
            (truth.x - goal.x).hypot(truth.y - goal.y) < 0.15,
            "{follow:?}: the robot is at {truth:?}, the goal at {goal:?}"
        );
        assert!((end.x - truth.x).hypot(end.y - truth.y) < 0.1);
        let report = walked.report();
        assert_eq!(report["outcome"], "arrived");
        assert_eq!(report["mode"], format!("{follow:?}").to_lowercase());
        if follow == Follow::Velocity {
            assert_eq!(report["map_source"], "fixed");
            assert!(walked.ticks() > 50, "{} ticks", walked.ticks());
        }
        assert_still(&m).await;
    }
}

/// The shutdown future (a signal) mid-walk: the robot is stood, seen running, and stays so.
#[tokio::test(start_paused = true)]
async fn shutdown_stands_the_robot() {
    let d = config(Follow::Velocity, [3.6, 3.0]);
    let shutdown = async {
        tokio::time::sleep(Duration::from_secs(4)).await;
        "SIGTERM"
    };
    let (walked, m) = walk_lab_room(&d, "", shutdown).await;
    let said = walked.outcome();
    assert!(
        walked.signalled() && said.contains("SIGTERM") && said.contains("told to stand"),
        "{said}"
    );
    let start = start_in_world(&d);
    let now = m.pose().unwrap();
    assert!(
        (now.x - start.x).hypot(now.y - start.y) > 0.3,
        "it had walked"
    );
    assert_ne!(walked.report()["outcome"], "arrived");
    assert_still(&m).await;
}

/// A link dropped mid-walk: the robot is stood over a new connection.
#[tokio::test(start_paused = true)]
async fn a_lost_link_is_met_by_standing_the_robot_over_a_new_one() {
    let d = config(Follow::Velocity, [3.6, 3.0]);
    let (walked, m) = walk_lab_room(&d, "drop=3,disconnect=keep", std::future::pending()).await;
    match walked {
        deploy::Walk::Velocity { walked, .. } => match &walked.end {
            Err(LiveError::Link(e)) => match &**e {
                DeployError::Recovered { fault, .. } => assert!(
                    matches!(
                        fault,
                        FollowError::Client(ClientError::Lost) | FollowError::StalePose { .. }
                    ),
                    "{fault}"
                ),
                other => panic!("{other:?}"),
            },
            other => panic!("{other:?}"),
        },
        other => panic!("{other:?}"),
    }
    assert_still(&m).await;
}

/// A robot closer to a desk than its radius is not moved: nothing is sent.
#[tokio::test(start_paused = true)]
async fn a_start_inside_the_robot_radius_is_refused_before_anything_is_sent() {
    let cfg = pipeline::Config::default();
    let mut d = config(Follow::Velocity, [3.6, 3.0]);
    d.world_from_map = WorldFromMap::default();
    let at = Pose2 {
        x: 3.5,
        y: 1.0,
        yaw: 1.57,
    };
    let m = mock(at, "");
    let link = Duplex(m.clone());
    match deploy::connect_and_plan(&link, "lab_room", lab_room(), &cfg, &d).await {
        Err(e @ DeployError::StartTooClose(_)) => {
            assert!(e.to_string().contains("nothing sent"), "{e}")
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted"),
    }
    tokio::time::sleep(Duration::from_secs(1)).await;
    assert_eq!(m.action(), None, "no action was ever sent");
    assert_eq!(m.pose().map(|p| (p.x, p.y)), Some((3.5, 1.0)));
}

/// One seeded random-fault case (the robot side of the fault matrix): velocity following or
/// goto, one or two faults at random simulated times within the walk.
#[derive(Debug)]
struct FaultCase {
    follow: Follow,
    faults: String,
}

impl FaultCase {
    fn new(seed: u64) -> FaultCase {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
        let velocity = seed.is_multiple_of(2);
        let walk_s = if velocity { 4.0 } else { 30.0 };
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
            follow: if velocity {
                Follow::Velocity
            } else {
                Follow::Goto
            },
            faults: faults.join(","),
        }
    }
}

/// Runs one case on the ground-truth map; the outcome's name for the tally.
async fn fault_case(seed: u64) -> String {
    let c = FaultCase::new(seed);
    let cfg = pipeline::Config::default();
    let (start, goal) = match c.follow {
        Follow::Velocity => ([5.4, 4.3, 3.0], [4.4, 4.4]),
        Follow::Goto => ([6.5, 4.0, 3.0], [3.6, 3.0]),
    };
    let mut d = config(c.follow, goal);
    d.world_from_map = WorldFromMap::default();
    d.seed = seed;
    let m = mock(
        Pose2 {
            x: start[0],
            y: start[1],
            yaw: start[2],
        },
        &c.faults,
    );
    let link = Duplex(m.clone());
    let grid = pipeline::grid::read_map(&root().join("recordings/lab_room_gt.yaml")).unwrap();
    let source = Source::<std::io::Empty>::Map {
        grid,
        frame: "map".into(),
    };
    let said = |what: &str| format!("case {seed} {c:?}: {what}");
    let walked = tokio::time::timeout(Duration::from_secs(300), async {
        let (client, pose, planned) =
            deploy::connect_and_plan(&link, "lab_room_gt", source, &cfg, &d)
                .await
                .map_err(|e| e.to_string())?;
        let Planned::Path(plan) = planned else {
            return Err("no path".to_string());
        };
        Ok(deploy::walk(
            client,
            &link,
            &plan,
            pose,
            &cfg,
            &d,
            std::future::pending(),
            &mut Unobserved,
        )
        .await)
    })
    .await
    .unwrap_or_else(|_| panic!("{}", said("no end within 300 simulated seconds")));
    let walked = match walked {
        Ok(w) => w,
        // A refusal before anything was sent (the privilege taken before planning ended).
        Err(e) => {
            assert_eq!(m.action(), None, "{}", said(&e));
            return "refused before motion".into();
        }
    };
    // The robot ends stopped: after the braking time, its true pose moves less than 4 cm in
    // a second (walking, it would cover 0.1 m at least).
    tokio::time::sleep(Duration::from_millis(600)).await;
    let a = m.pose().unwrap();
    tokio::time::sleep(Duration::from_secs(1)).await;
    let b = m.pose().unwrap();
    let outcome = walked.outcome();
    assert!(
        (a.x - b.x).hypot(a.y - b.y) < 0.04,
        "{}",
        said(&format!("still moving: {a:?} -> {b:?} after {outcome}"))
    );
    let report = walked.report();
    eprintln!("{}", said(&outcome));
    match walked.arrived() {
        Some(_) => {
            assert_eq!(report["outcome"], "arrived");
            assert!(
                (b.x - goal[0]).hypot(b.y - goal[1]) < 0.3,
                "{}",
                said(&format!("arrived but the robot is at {b:?}"))
            );
            "arrived".into()
        }
        None => {
            assert_ne!(report["outcome"], "arrived");
            outcome.chars().take(50).collect()
        }
    }
}

/// Seeded random faults against the realistic mock, in process on the paused clock: 20 here,
/// any count with `FAULT_DEPLOYS=N`. Every one arrives or ends with the robot stood, within
/// its bound, and the robot is still afterwards.
#[tokio::test(start_paused = true)]
async fn random_fault_deploys_always_end_with_the_robot_stopped() {
    let n: u64 = std::env::var("FAULT_DEPLOYS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20);
    let mut tally = std::collections::BTreeMap::<String, usize>::new();
    for seed in 0..n {
        *tally.entry(fault_case(seed).await).or_default() += 1;
    }
    eprintln!("{n} fault deploys: {tally:#?}");
    assert!(
        tally.contains_key("arrived"),
        "some walks arrive: {tally:?}"
    );
    assert!(tally.len() > 1, "some faults stop a walk: {tally:?}");
}

/// Walks lab_room with `faults` and the goal `d.goal` until `shutdown` (if ever), returning
/// the outcome and the mock.
async fn walk_lab_room(
    d: &DeployConfig,
    faults: &str,
    shutdown: impl Future<Output = &'static str>,
) -> (deploy::Walk, Arc<Mock>) {
    let cfg = pipeline::Config::default();
    let m = mock(start_in_world(d), faults);
    let link = Duplex(m.clone());
    let (client, pose, planned) = deploy::connect_and_plan(&link, "lab_room", lab_room(), &cfg, d)
        .await
        .unwrap();
    let Planned::Path(plan) = planned else {
        panic!("no path")
    };
    let walked = deploy::walk(
        client,
        &link,
        &plan,
        pose,
        &cfg,
        d,
        shutdown,
        &mut Unobserved,
    )
    .await;
    (walked, m)
}

/// The settling goto failing where the robot already stands at the goal (here: every goto
/// fails for its first 5 s) is arrival, not a blockage.
#[tokio::test(start_paused = true)]
async fn a_settling_goto_that_fails_at_the_goal_is_not_a_blockage() {
    arrives_at_the_goal_despite("fail-goto=5").await;
}

/// A velocity walk to (3.6, 3.0) on the mock with `faults`: it arrives, within 0.15 m.
async fn arrives_at_the_goal_despite(faults: &str) {
    let d = config(Follow::Velocity, [3.6, 3.0]);
    let (walked, m) = walk_lab_room(&d, faults, std::future::pending()).await;
    assert!(walked.arrived().is_some(), "{faults}: {}", walked.outcome());
    let goal = d.world_from_map
        * Pose2 {
            x: 3.6,
            y: 3.0,
            yaw: 0.0,
        };
    let p = m.pose().unwrap();
    assert!((p.x - goal.x).hypot(p.y - goal.y) < 0.15, "{faults}: {p:?}");
}

/// A settling goto that runs past its budget (here: every goto runs, the robot standing, for
/// its first 60 s; the budget is 30 s) where the robot already stands within the arrival
/// tolerance is arrival too, the robot stood; farther off, the timeout ends the walk.
#[tokio::test(start_paused = true)]
async fn a_settling_goto_that_hunts_at_the_goal_past_its_budget_is_arrival() {
    arrives_at_the_goal_despite("hunt-goto=60").await;
}

/// The goal's THETA: the robot ends facing it (the settling goto turns it); without one it
/// keeps its arrival heading.
#[tokio::test(start_paused = true)]
async fn the_goal_heading_is_where_the_robot_ends_facing() {
    for follow in [Follow::Velocity, Follow::Goto] {
        let mut d = config(follow, [3.6, 3.0]);
        d.goal.theta = Some(1.57);
        let (walked, m) = walk_lab_room(&d, "", std::future::pending()).await;
        assert!(
            walked.arrived().is_some(),
            "{follow:?}: {}",
            walked.outcome()
        );
        let want = digit_bridge::protocol::wrap_angle(1.57 + d.world_from_map.theta);
        let yaw = m.pose().unwrap().yaw;
        assert!(
            digit_bridge::protocol::wrap_angle(yaw - want).abs() < 0.25,
            "{follow:?}: ends at yaw {yaw:.3}, THETA {want:.3} in world"
        );
    }
}
