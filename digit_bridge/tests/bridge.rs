//! The client, the follower and the mock over real sockets on 127.0.0.1:0.

#![allow(clippy::unwrap_used)]

use std::time::Duration;

use digit_bridge::client::{Client, ConnectOptions, FrameLog};
use digit_bridge::follow::{FollowConfig, FollowError, FollowStats, base_pose, follow};
use digit_bridge::mock::{self, Faults, MockConfig};
use digit_bridge::protocol::Pose2;
use serde_json::json;

struct Mock {
    url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
}

impl Drop for Mock {
    fn drop(&mut self) {
        if let Some(s) = self.stop.take() {
            let _ = s.send(());
        }
    }
}

async fn start(pose: Pose2, faults: &str) -> Mock {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let cfg = MockConfig {
        pose,
        faults: Faults::parse(faults).unwrap(),
        time_scale: 20.0,
        ..Default::default()
    };
    let (tx, rx) = tokio::sync::oneshot::channel::<()>();
    tokio::spawn(mock::run(listener, cfg, async move {
        let _ = rx.await;
    }));
    Mock {
        url: format!("ws://{addr}"),
        stop: Some(tx),
    }
}

fn p(x: f64, y: f64, yaw: f64) -> Pose2 {
    Pose2 { x, y, yaw }
}

async fn connect(m: &Mock) -> Client {
    Client::connect(&m.url, ConnectOptions::default())
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn walks_the_mock_to_the_goal() {
    let m = start(p(0.0, 0.0, 0.0), "").await;
    let c = connect(&m).await;
    let wps = [p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0), p(1.0, 1.0, 1.57)];
    let mut seen = vec![];
    let mut stats = FollowStats::default();
    let end = follow(&c, &wps, &FollowConfig::default(), &mut stats, |pr| {
        seen.push(pr)
    })
    .await
    .unwrap();
    assert_eq!(stats, FollowStats::default());
    assert!((end.x - 1.0).hypot(end.y - 1.0) < 0.15, "{end:?}");
    let now = base_pose(&c).await.unwrap();
    assert!((now.x - 1.0).hypot(now.y - 1.0) <= 0.1 + 1e-9, "{now:?}");
    assert!(seen.iter().any(|s| s.index == 2 && s.count == 2));
    assert!(
        seen.windows(2)
            .all(|w| w[1].remaining_m <= w[0].remaining_m + 0.05)
    );
}

/// A goto's `failure` is a robot stop: the robot stands at once, the goto is sent again after
/// 1 s, then 2 s, and the third stop ends the walk standing where it started (every goto of
/// `fail-goto` fails for its first seconds, so every probe fails too).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_goto_is_a_robot_stop_probed_twice_then_the_end() {
    let m = start(p(0.0, 0.0, 0.0), "fail-goto=1000").await;
    let c = connect(&m).await;
    let cfg = FollowConfig {
        stops: digit_bridge::follow::StopPolicy {
            probe_every: Duration::from_millis(200),
            ..Default::default()
        },
        ..Default::default()
    };
    let mut stats = FollowStats::default();
    let t0 = std::time::Instant::now();
    let e = follow(
        &c,
        &[p(0.0, 0.0, 0.0), p(0.5, 0.0, 0.0)],
        &cfg,
        &mut stats,
        |_| {},
    )
    .await
    .unwrap_err();
    let took = t0.elapsed().as_secs_f64();
    assert!(
        matches!(e, FollowError::RobotStopped { stops: 3, .. }),
        "{e}"
    );
    assert_eq!(stats.robot_stops, 3);
    // Probes after 0.2 s and 0.4 s (each stop also waits up to 1 s to see its stand).
    assert!(took >= 0.6, "took {took:.2} s");
    // It never moved: it is where it started.
    let now = base_pose(&c).await.unwrap();
    assert!(now.x.abs() < 1e-9);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stolen_privilege_stops_the_walk() {
    let m = start(p(0.0, 0.0, 0.0), "steal=3").await;
    let c = connect(&m).await;
    let e = follow(
        &c,
        &[p(0.0, 0.0, 0.0), p(5.0, 0.0, 0.0)],
        &FollowConfig::default(),
        &mut FollowStats::default(),
        |_| {},
    )
    .await
    .unwrap_err();
    assert!(matches!(e, FollowError::Cancelled { index: 1, .. }), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_connection_is_reported_and_bounded_in_both_modes() {
    for (mode, moves_on) in [("stand", false), ("keep", true)] {
        let m = start(p(0.0, 0.0, 0.0), &format!("drop=2,disconnect={mode}")).await;
        let c = connect(&m).await;
        let e = follow(
            &c,
            &[p(0.0, 0.0, 0.0), p(3.0, 0.0, 0.0)],
            &FollowConfig::default(),
            &mut FollowStats::default(),
            |_| {},
        )
        .await
        .unwrap_err();
        assert!(
            matches!(
                e,
                FollowError::Client(digit_bridge::client::ClientError::Lost)
            ),
            "{mode}: {e}"
        );
        // Reconnect and look: standing, or still walking (to its goto's target, 3 m away).
        let c2 = connect(&m).await;
        let a = base_pose(&c2).await.unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        let b = base_pose(&c2).await.unwrap();
        assert_eq!((b.x - a.x).abs() > 1e-6, moves_on, "{mode}: {a:?} -> {b:?}");
        // Recovery: reconnect, take the privilege, stand. Then it no longer moves.
        let at = digit_bridge::follow::recover(&m.url, ConnectOptions::default(), 0)
            .await
            .unwrap();
        tokio::time::sleep(Duration::from_millis(100)).await;
        let later = base_pose(&c2).await.unwrap();
        assert!(
            (later.x - at.x).abs() < 1e-6,
            "{mode}: still moving after recovery: {at:?} -> {later:?}"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drift_off_the_leg_stops_the_robot() {
    // The robot stands 0.5 m beside the first leg: walking to its end it leaves the corridor.
    let m = start(p(0.0, 0.5, 0.0), "").await;
    let c = connect(&m).await;
    let e = follow(
        &c,
        &[p(0.0, 0.0, 0.0), p(2.0, 0.0, 0.0)],
        &FollowConfig::default(),
        &mut FollowStats::default(),
        |_| {},
    )
    .await
    .unwrap_err();
    assert!(matches!(e, FollowError::Drift { index: 1, .. }), "{e}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_action_is_sent_before_the_privilege_is_granted() {
    let m = start(p(0.0, 0.0, 0.0), "warn").await;
    let holder = connect(&m).await;
    let r = holder
        .request_raw(
            "request-privilege",
            json!({"privilege": "change-action-command", "priority": 5}),
        )
        .await
        .unwrap();
    assert!(
        digit_bridge::protocol::has_privilege(&r),
        "warnings beside replies do not end requests"
    );
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("frames.jsonl");
    let c = Client::connect(
        &m.url,
        ConnectOptions {
            log: FrameLog::create(&log).unwrap(),
            ..Default::default()
        },
    )
    .await
    .unwrap();
    let e = follow(
        &c,
        &[p(0.0, 0.0, 0.0), p(1.0, 0.0, 0.0)],
        &FollowConfig::default(),
        &mut FollowStats::default(),
        |_| {},
    )
    .await
    .unwrap_err();
    assert!(matches!(e, FollowError::Privilege), "{e}");
    tokio::time::sleep(Duration::from_millis(50)).await;
    let text = std::fs::read_to_string(&log).unwrap();
    let sent: Vec<serde_json::Value> = text
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v["dir"] == "sent")
        .collect();
    assert!(!sent.is_empty());
    assert!(
        sent.iter()
            .all(|v| !v["frame"][0].as_str().unwrap().starts_with("action-")),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mock_checks_subprotocol_framing_and_privilege() {
    let m = start(p(0.0, 0.0, 0.0), "").await;
    // Without the subprotocol: refused.
    assert!(
        tokio_tungstenite::connect_async(m.url.as_str())
            .await
            .is_err()
    );
    let c = connect(&m).await;
    let e = c.request_raw("no-such-thing", json!({})).await.unwrap_err();
    assert!(e.to_string().contains("unknown message type"), "{e}");
    let e = c
        .request_raw("action-goto", json!({"target": {"xy": [1, 0]}}))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("privilege"), "{e}");
    c.request_raw(
        "request-privilege",
        json!({"privilege": "change-action-command", "priority": 0}),
    )
    .await
    .unwrap();
    let e = c
        .request_raw("action-goto", json!({"target": {"polar": [1]}}))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("encoding"), "{e}");
    // A refusing robot: the client gives up after its attempts, with the reason.
    let r = start(p(0.0, 0.0, 0.0), "refuse").await;
    let e = Client::connect(
        &r.url,
        ConnectOptions {
            attempts: 3,
            ..Default::default()
        },
    )
    .await
    .unwrap_err();
    assert!(e.to_string().contains("3 attempts"), "{e}");
}

#[test]
fn fault_specs_parse_or_say_why() {
    let f =
        Faults::parse("drop=5, fail-goto=2,steal=3,warn,delay=40,disconnect=keep,refuse").unwrap();
    assert_eq!(
        (
            f.drop_after_s,
            f.fail_goto_s,
            f.steal_after_s,
            f.warn,
            f.delay_ms,
            f.keep_walking_on_disconnect,
            f.refuse
        ),
        (Some(5.0), Some(2.0), Some(3.0), true, 40, true, true)
    );
    assert!(
        Faults::parse("explode")
            .unwrap_err()
            .to_string()
            .contains("unknown fault")
    );
    assert!(
        Faults::parse("drop=x")
            .unwrap_err()
            .to_string()
            .contains("not a number")
    );
}

/// The robot-stop rule's timing on tokio's paused clock over an in-memory duplex stream:
/// exact and instant, whatever the machine's load. Each goto of `fail-goto=0.9` fails for its
/// first 0.9 s, so every probe fails: stops at 0 s, 1 s (the first probe) and 3 s (the second,
/// 2 s later), and the walk ends there, the robot never having moved.
#[tokio::test(start_paused = true)]
async fn robot_stops_on_a_paused_clock() {
    let cfg = MockConfig {
        faults: Faults {
            fail_goto_s: Some(0.9),
            ..Default::default()
        },
        ..Default::default()
    };
    let mock = digit_bridge::mock::Mock::start(cfg);
    let (a, b) = tokio::io::duplex(1 << 16);
    mock.serve(b);
    let c = Client::over(a, ConnectOptions::default()).await.unwrap();
    let t0 = tokio::time::Instant::now();
    let mut stats = FollowStats::default();
    let r = follow(
        &c,
        &[p(0.0, 0.0, 0.0), p(0.3, 0.0, 0.0)],
        &FollowConfig::default(),
        &mut stats,
        |_| {},
    )
    .await;
    let took = t0.elapsed().as_secs_f64();
    assert!(
        matches!(r, Err(FollowError::RobotStopped { stops: 3, .. })),
        "{r:?}"
    );
    assert_eq!(stats.robot_stops, 3);
    assert!((3.0..3.1).contains(&took), "took {took} s");
    assert!(mock.pose().unwrap().x.abs() < 1e-9, "never moved");
    // Each stop stood the robot at once: every goto was followed by a stand, never by
    // another goto (and the follower's way out stands it once more).
    let kinds: Vec<String> = mock.commanded().into_iter().map(|(_, k)| k).collect();
    let mut want = ["action-goto", "action-stand"].repeat(3);
    want.push("action-stand");
    assert_eq!(kinds, want);
}

/// The mock is as strict as the SDK's robot: periodic results typed `query-group`,
/// `remove-action` of a refnum it does not hold refused, `reference-frame`, `mobility-parameters` and the
/// representation honoured or refused, never ignored; another operation mode refuses motion.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_mock_honours_or_refuses_every_field() {
    let m = start(p(1.0, 2.0, 0.5), "").await;
    let c = connect(&m).await;
    c.request_raw(
        "request-privilege",
        json!({"privilege": "change-action-command", "priority": 0}),
    )
    .await
    .unwrap();
    let (q, mut rx) = c
        .send_raw(
            "query-group",
            json!({"queries": [["get-object-kinematics", {"object": {"robot-frame": "base"}, "relative-to": {"special-frame": "world"}, "representation": "axy"}]], "period": 0.1}),
        )
        .unwrap();
    let f = tokio::time::timeout(Duration::from_secs(2), rx.recv())
        .await
        .unwrap()
        .unwrap();
    assert_eq!(f.kind, "query-group", "{f:?}");
    let axy = &f.get("queries").unwrap()[0][1]["transform"]["axy"];
    assert!((axy[1].as_f64().unwrap() - 1.0).abs() < 1e-9, "{axy}");
    c.forget(q);
    let e = c
        .request_raw("remove-action", json!({"reference-number": 99}))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("reference-number 99"), "{e}");
    let e = c
        .request_raw(
            "action-goto",
            json!({"target": {"xy": [2, 2]}, "reference-frame": {"robot-frame": "base"}}),
        )
        .await
        .unwrap_err();
    assert!(e.to_string().contains("reference-frame"), "{e}");
    let e = c
        .request_raw(
            "action-goto",
            json!({"target": {"xy": [2, 2]}, "mobility-parameters": {"velocity-max": [1, 1, 1]}}),
        )
        .await
        .unwrap_err();
    assert!(e.to_string().contains("velocity-max"), "{e}");
    let e = c
        .request_raw(
            "get-object-kinematics",
            json!({"object": {"robot-frame": "base"}, "representation": "polar"}),
        )
        .await
        .unwrap_err();
    assert!(e.to_string().contains("representation"), "{e}");
    // Another operation mode: reported, and motions refused.
    let m = start(p(0.0, 0.0, 0.0), "mode=low-level-api").await;
    let c = connect(&m).await;
    let s = c.request_raw("get-robot-status", json!({})).await.unwrap();
    assert_eq!(s.str("operation-mode"), Some("low-level-api"));
    c.request_raw(
        "request-privilege",
        json!({"privilege": "change-action-command", "priority": 0}),
    )
    .await
    .unwrap();
    let e = c
        .request_raw("action-move", json!({"velocity": {"axy": [0.0, 0.2, 0.0]}}))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("operation mode"), "{e}");
}
