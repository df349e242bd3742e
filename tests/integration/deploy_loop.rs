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
    let (v, w) = m.velocity().unwrap();
    assert!(v.abs() < 0.02 && w.abs() < 0.05, "({v}, {w})");
    assert!(
        matches!(m.action(), None | Some("stand")),
        "{:?}",
        m.action()
    );
}

#[tokio::test(start_paused = true)]
async fn both_modes_walk_to_the_goal_through_a_non_identity_frame() {
    for follow in [Follow::Velocity, Follow::Goto] {
        let cfg = pipeline::Config::default();
        let d = config(follow, [3.6, 3.0]);
        let m = mock(start_in_world(&d), "");
        let link = Duplex(m.clone());
        let (client, pose, planned) =
            deploy::connect_and_plan(&link, "lab_room", lab_room(), &cfg, &d)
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
            &d,
            std::future::pending(),
            &mut Unobserved,
        )
        .await;
        let end = walked.end.as_ref().unwrap();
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
        let report = serde_json::to_value(walked.report()).unwrap();
        assert_eq!(report["outcome"], "arrived");
        assert_eq!(report["mode"], format!("{follow:?}").to_lowercase());
        if follow == Follow::Velocity {
            assert!(walked.ticks > 50, "{} ticks", walked.ticks);
        }
        assert_still(&m).await;
    }
}

/// The shutdown future (a signal) mid-walk: the robot is stood, seen running, and stays so.
#[tokio::test(start_paused = true)]
async fn shutdown_stands_the_robot() {
    let cfg = pipeline::Config::default();
    let d = config(Follow::Velocity, [3.6, 3.0]);
    let m = mock(start_in_world(&d), "");
    let link = Duplex(m.clone());
    let (client, pose, planned) = deploy::connect_and_plan(&link, "lab_room", lab_room(), &cfg, &d)
        .await
        .unwrap();
    let Planned::Path(plan) = planned else {
        panic!("no path")
    };
    let shutdown = async {
        tokio::time::sleep(Duration::from_secs(4)).await;
        "SIGTERM"
    };
    let walked = deploy::walk(
        client,
        &link,
        &plan,
        pose,
        &cfg,
        &d,
        shutdown,
        &mut Unobserved,
    )
    .await;
    match &walked.end {
        Err(
            e @ DeployError::Shutdown {
                signal: "SIGTERM",
                seen_running: true,
            },
        ) => assert!(e.to_string().contains("told to stand"), "{e}"),
        other => panic!("{other:?}"),
    }
    let start = start_in_world(&d);
    let now = m.pose().unwrap();
    assert!(
        (now.x - start.x).hypot(now.y - start.y) > 0.3,
        "it had walked"
    );
    assert_ne!(
        serde_json::to_value(walked.report()).unwrap()["outcome"],
        "arrived"
    );
    assert_still(&m).await;
}

/// A link dropped mid-walk: the robot is stood over a new connection.
#[tokio::test(start_paused = true)]
async fn a_lost_link_is_met_by_standing_the_robot_over_a_new_one() {
    let cfg = pipeline::Config::default();
    let d = config(Follow::Velocity, [3.6, 3.0]);
    let m = mock(start_in_world(&d), "drop=3,disconnect=keep");
    let link = Duplex(m.clone());
    let (client, pose, planned) = deploy::connect_and_plan(&link, "lab_room", lab_room(), &cfg, &d)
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
        &d,
        std::future::pending(),
        &mut Unobserved,
    )
    .await;
    match &walked.end {
        Err(DeployError::Recovered { fault, .. }) => assert!(
            matches!(
                fault,
                FollowError::Client(ClientError::Lost) | FollowError::StalePose { .. }
            ),
            "{fault}"
        ),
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
