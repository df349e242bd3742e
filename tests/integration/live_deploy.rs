//! `deploy --live` as a library, in real time, against the realistic mock in process with a
//! scene's sensors served as Digit's perception streams over real sockets (127.0.0.1:0), the
//! world changing while the robot walks. Judged at the mock's true poses and the dynamic
//! obstacles' true places, sampled every 20 ms.

use std::sync::Arc;
use std::time::Duration;

use digit_bridge::client::{Client, ConnectOptions};
use digit_bridge::mock::{Faults, Mock, MockConfig, Realism};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::VelocityConfig;
use digit_planner::deploy::WorldFromMap;
use digit_planner::deploy::live::{Frames, LiveConfig, LiveWalked, Prior, walk_live};
use digit_planner::ros_live::FoxgloveLive;
use digit_planner::sim_sensors::{Present, SceneSensors};

/// The sensors of lab_room's scene (a VLP-16 and three depth cameras on the pelvis).
fn sensors_of_lab_room() -> String {
    let text =
        std::fs::read_to_string(super::root().join("recordings/scenes/lab_room.toml")).unwrap();
    let at = text.find("[[sensors]]").unwrap();
    let end = text.find("[planning]").unwrap();
    text[at..end].to_string()
}

/// A room from (0, 0) to `max` with lab_room's sensors, `contents` (TOML: obstacles, dynamic
/// ones, people) in it, the robot standing at `start` (x, y, yaw), planning to `goal`.
pub fn room_scene(
    (name, seed): (&str, u64),
    max: [f64; 2],
    start: [f64; 3],
    goal: [f64; 2],
    contents: &str,
) -> pipeline::sim::Scene {
    let ([mx, my], [x, y, yaw], [gx, gy]) = (max, start, goal);
    let text = format!(
        r#"name = "{name}"
seed = {seed}
[room]
min = [0.0, 0.0]
max = [{mx:?}, {my:?}]
{contents}
[trajectory]
poses = [[0.0, {x:?}, {y:?}, {yaw:?}], [1.0, {x:?}, {y:?}, {yaw:?}]]
{sensors}
[planning]
start = [{x:?}, {y:?}]
goal = [{gx:?}, {gy:?}]
"#,
        sensors = sensors_of_lab_room()
    );
    pipeline::sim::Scene::from_toml(&text).unwrap()
}

/// A 7 m x 4 m room, a few `obstacles` and `dynamic` ones (TOML), lab_room's sensors.
fn scene(obstacles: &str, dynamic: &str) -> pipeline::sim::Scene {
    room_scene(
        ("live", 5),
        [7.0, 4.0],
        [0.6, 2.0, 0.0],
        [5.0, 2.0],
        &format!("{obstacles}\n{dynamic}"),
    )
}

/// The robot's true poses (with the mock's clock) while it walks, every 20 ms, and what
/// moved around it then (people are where they walked, so they are read while it walks).
type Track = Arc<std::sync::Mutex<(Vec<(f64, Pose2, f64)>, Vec<Vec<Present>>)>>;

struct Outcome {
    walked: LiveWalked,
    track: Vec<(f64, Pose2, f64)>,
    /// At each sample of `track`, the dynamic obstacles and people present.
    moving: Vec<Vec<Present>>,
}

/// How a test walk is set up.
struct Walk<'a> {
    /// The mock's `--faults`.
    faults: &'a str,
    /// How long a closed way or a stale stream holds the robot (10 s in a deploy).
    wait: Duration,
    prior: Option<Prior>,
    /// The streams to map (all when empty).
    only: &'a [String],
    /// Record the session here.
    record: Option<&'a std::path::Path>,
    /// Take the clouds from a ROS 2 side through a Foxglove server instead of Digit's
    /// streams, its `odom` placed here in Digit's `world`.
    ros: Option<WorldFromMap>,
    /// The Foxglove server fails this long after it started, this way.
    ros_stop_after: Option<(Duration, super::ros_bridge::Fault)>,
    /// Digit's own obstacle avoidance (the mock's), sent with every motion.
    avoidance: bool,
    /// The live map's ageing (evidence no sensor could check turns unknown); off, evidence
    /// lives until a beam or a hit changes it (the rule before people were forgotten).
    ageing: bool,
}

impl Default for Walk<'_> {
    fn default() -> Self {
        Walk {
            faults: "",
            wait: Duration::from_secs(10),
            prior: None,
            only: &[],
            record: None,
            ros: None,
            ros_stop_after: None,
            avoidance: true,
            ageing: true,
        }
    }
}

/// The realistic mock where its scene's walk begins, seeing `sensors`, served on
/// 127.0.0.1:0 in process.
async fn serve_mock(
    sensors: &Arc<SceneSensors>,
    faults: &str,
) -> (Arc<Mock>, std::net::SocketAddr, tokio::task::JoinHandle<()>) {
    let [_, x, y, yaw] = sensors.scene().trajectory.poses[0];
    let mock = Arc::new(Mock::start(MockConfig {
        pose: Pose2 { x, y, yaw },
        faults: Faults::parse(faults).unwrap(),
        realism: Some(Realism::default()),
        sensors: Some(sensors.clone()),
        ..Default::default()
    }));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = listener.local_addr().unwrap();
    let m = mock.clone();
    let server = tokio::spawn(async move {
        while let Ok((s, _)) = listener.accept().await {
            m.serve(s);
        }
    });
    (mock, addr, server)
}

/// Walks from (0.6, 2.0) to `goal` in `scene` on the live map, set up as `how` says.
async fn walk(scene: pipeline::sim::Scene, goal: [f64; 2], how: Walk<'_>) -> Outcome {
    let Walk {
        faults,
        wait,
        prior,
        only,
        record,
        ros,
        ros_stop_after,
        avoidance,
        ageing,
    } = how;
    let sensors = Arc::new(SceneSensors::new(scene).unwrap());
    let (mock, addr, server) = serve_mock(&sensors, faults).await;
    let track: Track = Arc::default();
    let (t2, m2, s2) = (track.clone(), mock.clone(), sensors.clone());
    let sampler = tokio::spawn(async move {
        let mut iv = tokio::time::interval(Duration::from_millis(20));
        loop {
            iv.tick().await;
            if let (Some(p), Some(t), Some(v)) = (m2.pose(), m2.time(), m2.velocity()) {
                let around = s2.dynamic_at(t, [p.x, p.y]);
                let mut tr = t2.lock().unwrap();
                tr.0.push((t, p, v.vx.abs()));
                tr.1.push(around);
            }
        }
    });
    let url = format!("ws://{addr}");
    let client = Client::connect(&url, ConnectOptions::default())
        .await
        .unwrap();
    let mut cfg = match ros {
        Some(_) => pipeline::Config::default(),
        None => digit_planner::mapping::for_digit_streams(&pipeline::Config::default()),
    };
    if !ageing {
        let g = &mut cfg.grid;
        (g.age_obstacles_s, g.age_movers_s, g.age_free_s) = (Some(1e9), Some(1e9), Some(1e9));
    }
    let streams = digit_planner::mapping::streams_to_map(&client, only, &cfg)
        .await
        .unwrap();
    let host = addr.ip().to_string();
    let bridge = match ros {
        Some(w) => Some((
            super::ros_bridge::RosBridge::start(
                mock.clone(),
                sensors.clone(),
                w.isometry(),
                only,
                ros_stop_after,
            )
            .await,
            w,
        )),
        None => None,
    };
    // The topics named, as `--topics` names them (the process test reads every cloud topic).
    let foxglove = bridge.as_ref().map(|(b, w)| FoxgloveLive {
        url: b.url.clone(),
        topics: b.topics.clone(),
        world_from_frame: w.isometry(),
    });
    let frames = match &foxglove {
        Some(f) => Frames::Foxglove(f),
        None => Frames::Digit {
            host: &host,
            streams: &streams,
        },
    };
    let mut live = LiveConfig::new(
        VelocityConfig {
            speed_mps: 0.4,
            mobility: digit_bridge::protocol::Mobility {
                avoid_obstacles: avoidance,
                ..Default::default()
            },
            ..Default::default()
        },
        goal,
        None,
    );
    live.wait = wait;
    live.prior = prior;
    let walked = walk_live(
        client,
        &digit_planner::deploy::UrlConnector {
            url: url.clone(),
            opts: Default::default(),
        },
        frames,
        &cfg,
        &live,
        digit_planner::deploy::live::Sinks {
            record: record.map(|p| {
                let f = std::io::BufWriter::new(std::fs::File::create(p).unwrap());
                pipeline::live::SessionRecorder::new(f, Default::default()).unwrap()
            }),
            view: None,
        },
        std::future::pending(),
        |_| {},
    )
    .await;
    sampler.abort();
    server.abort();
    let (track, moving) = track.lock().unwrap().clone();
    Outcome {
        walked,
        track,
        moving,
    }
}

/// The smallest distance from the robot's true centre to a dynamic obstacle while it moved
/// faster than 0.05 m/s.
fn closest_while_moving(o: &Outcome) -> f64 {
    let mut best = f64::INFINITY;
    for (&(_, p, v), around) in o.track.iter().zip(&o.moving) {
        if v <= 0.05 {
            continue;
        }
        for d in around {
            best = best.min(d.distance([p.x, p.y]));
        }
    }
    best
}

/// What a walk did, for `LIVE_PRINT`: the true track each half second (with the least
/// clearance to a dynamic obstacle there) and the replans.
fn print_walk(o: &Outcome) {
    let mut next = f64::NEG_INFINITY;
    for (&(t, p, v), around) in o.track.iter().zip(&o.moving) {
        if t < next {
            continue;
        }
        next = t + 0.5;
        let c = around
            .iter()
            .map(|d| d.distance([p.x, p.y]))
            .fold(f64::INFINITY, f64::min);
        eprintln!(
            "  t {t:6.2} at ({:.2}, {:.2}, {:+.2}) {v:.2} m/s, clearance {c:.3}",
            p.x, p.y, p.yaw
        );
    }
    if let Ok(g) = o.walked.map.grid() {
        let near: Vec<_> = (0..g.height)
            .flat_map(|r| (0..g.width).map(move |c| (c, r)))
            .filter(|&(c, r)| g.get(c, r) == pipeline::grid::Cell::Occupied)
            .map(|(c, r)| g.cell_center(c, r))
            .filter(|p| (p[0] - 5.0).hypot(p[1] - 2.0) < 0.8)
            .collect();
        eprintln!("  occupied within 0.8 m of (5, 2): {near:?}");
        let pts: Vec<_> = o
            .walked
            .map
            .obstacle_sample()
            .into_iter()
            .filter(|p| (p[0] - 5.0).hypot(p[1] - 2.0) < 0.8)
            .collect();
        eprintln!("  obstacle samples there: {pts:?}");
        eprintln!("  floor {:?}", o.walked.map.floor());
        if let Some(p) = std::env::var_os("LIVE_MAP_OUT") {
            pipeline::grid::write_map(&g, std::path::Path::new(&p)).unwrap();
        }
    }
    for r in &o.walked.replans {
        eprintln!(
            "  replan {:6.2} v{} {:.1} ms {}: {:?}",
            r.t_s, r.map_version, r.planning_ms, r.reason, r.failed
        );
    }
    // The longest the robot stood (under 0.05 m/s) before its last pose, and the filter's
    // interventions then.
    let (mut stood, mut since) = ((0.0, 0.0), None);
    for &(t, _, v) in &o.track {
        match (v < 0.05, since) {
            (true, None) => since = Some(t),
            (false, Some(t0)) => {
                if t - t0 > stood.1 - stood.0 {
                    stood = (t0, t);
                }
                since = None;
            }
            _ => {}
        }
    }
    let held: Vec<_> = o
        .walked
        .interventions
        .iter()
        .filter(|i| i.t_s >= stood.0 && i.t_s <= stood.1)
        .collect();
    eprintln!(
        "  stood longest from {:.2} to {:.2} s, {} interventions then (of {} in all), the first:",
        stood.0,
        stood.1,
        held.len(),
        o.walked.interventions.len()
    );
    for i in held.iter().take(6) {
        eprintln!(
            "    t {:.2} v{} reference {:.3?} command {:.3?}",
            i.t_s, i.map_version, i.reference, i.command
        );
    }
    if let (Ok(g), Some(&(_, p, _))) = (o.walked.map.grid(), o.track.last()) {
        eprintln!(
            "  the map round the robot's last pose (@ robot, # occupied, . free, ? unknown; north up):"
        );
        for dy in (-20..=20).rev() {
            let row: String = (-20..=40)
                .map(|dx| {
                    let q = [
                        p.x + dx as f64 * g.resolution_m,
                        p.y + dy as f64 * g.resolution_m,
                    ];
                    if dx == 0 && dy == 0 {
                        return '@';
                    }
                    match g.cell_of(q).map(|(c, r)| g.get(c, r)) {
                        Some(pipeline::grid::Cell::Occupied) => '#',
                        Some(pipeline::grid::Cell::Free) => '.',
                        _ => '?',
                    }
                })
                .collect();
            eprintln!("    {row}");
        }
    }
}

/// A box put down on the path 1.7 m ahead of the robot (from its centre).
const BOX_ON_THE_PATH: &str = r#"
[[dynamic]]
center = [2.6, 2.0]
size = [0.5, 0.5]
appear_within_m = 1.7
"#;

/// The session a walk recorded: every frame the map took under its stream's topic, every
/// pose, command and replan of the walk, and replay reads back exactly the clouds mapped.
fn check_session(w: &LiveWalked, session: &std::path::Path) {
    assert!(w.record_error.is_none(), "{:?}", w.record_error);
    let bytes = std::fs::read(session).unwrap();
    let mut count = std::collections::BTreeMap::<String, usize>::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        *count.entry(m.unwrap().channel.topic.clone()).or_default() += 1;
    }
    for s in &w.streams {
        let topic = pipeline::live::topic_of(&s.stream);
        assert_eq!(count.get(&topic), Some(&(s.mapped as usize)), "{count:?}");
    }
    assert_eq!(count.get("/deploy/command"), Some(&w.ticks), "{count:?}");
    assert_eq!(count.get("/deploy/pose"), Some(&w.ticks));
    assert_eq!(count.get("/deploy/replan"), Some(&w.replans.len()));
    let replayed = pipeline::perception::perceive(
        std::io::Cursor::new(&bytes),
        "session",
        &pipeline::Config::default(),
    )
    .unwrap();
    let mapped: u64 = w.streams.iter().map(|s| s.mapped).sum();
    assert!(mapped > 100, "{mapped} frames mapped");
    assert_eq!(replayed.summary.stats.clouds as u64, mapped);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_box_put_down_on_the_path_is_walked_around() {
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session.mcap");
    let o = walk(
        scene("", BOX_ON_THE_PATH),
        [5.0, 2.0],
        Walk {
            record: Some(&session),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    check_session(w, &session);
    eprintln!(
        "end {:?}; {} ticks, {:.1} s, {} replans {:?}, {} map updates, {} interventions",
        w.end,
        w.ticks,
        w.walk_s,
        w.replans.len(),
        w.replans,
        w.updates.len(),
        w.interventions.len()
    );
    let mut lat: Vec<f64> = w.updates.iter().map(|u| u.latency_ms).collect();
    lat.sort_by(f64::total_cmp);
    let mut refit: Vec<f64> = w
        .updates
        .iter()
        .map(|u| u.refit_plan_ms + u.refit_filter_ms)
        .collect();
    refit.sort_by(f64::total_cmp);
    eprintln!(
        "update latency median {:.1} ms p95 {:.1}; refits median {:.1} p95 {:.1}",
        lat[lat.len() / 2],
        lat[lat.len() * 95 / 100],
        refit[refit.len() / 2],
        refit[refit.len() * 95 / 100]
    );
    eprintln!(
        "from the frames that showed the box on the path to the first command on that map: {:?} ms; late ticks {} of {}",
        w.obstacle_to_command_ms, w.late_ticks, w.ticks
    );
    let closest = closest_while_moving(&o);
    eprintln!("closest to the box while moving: {closest:.3} m");
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - 5.0).hypot(end.y - 2.0) < 0.15, "{end:?}");
    assert!(!w.replans.is_empty(), "the box made no replan");
    assert!(
        closest >= 0.4 - 0.05,
        "the robot came within {closest:.3} m of the box"
    );
}

/// The same box, with the clouds from the robot's ROS 2 side through a Foxglove server (as a
/// lab with a ROS computer on Digit runs it) and only the pose and the motion from Digit's
/// API; the ROS `odom` frame is not Digit's `world`, and `--map-to-world` relates them.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clouds_from_a_foxglove_server_are_walked_on_in_digits_world() {
    let odom = WorldFromMap {
        x: 2.0,
        y: -1.0,
        theta: 0.4,
    };
    let tmp = tempfile::tempdir().unwrap();
    let session = tmp.path().join("session.mcap");
    let o = walk(
        scene("", BOX_ON_THE_PATH),
        [5.0, 2.0],
        Walk {
            ros: Some(odom),
            record: Some(&session),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    let f = w.foxglove.as_ref().expect("the Foxglove source's figures");
    check_session(w, &session);
    eprintln!(
        "end {:?}; {} ticks, {:.1} s, replans {:?}; foxglove {f:?}; streams {:?}",
        w.end, w.ticks, w.walk_s, w.replans, w.streams
    );
    assert_eq!(
        f.frame.as_ref().map(|(f, _)| f.as_str()),
        Some("odom"),
        "{f:?}"
    );
    assert_eq!(f.base_frame.as_deref(), Some("base_link"));
    assert_eq!(f.reconnects, 0);
    assert_eq!(f.undecodable, 0);
    let kinds: Vec<_> = f.topics.values().map(|(_, k)| *k).collect();
    assert_eq!(kinds.len(), 4, "{:?}", f.topics);
    assert_eq!(
        kinds
            .iter()
            .filter(|k| **k == pipeline::ingest::SensorKind::Lidar)
            .count(),
        1,
        "{:?}",
        f.topics
    );
    assert!(w.streams.iter().all(|s| s.mapped > 10), "{:?}", w.streams);
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - 5.0).hypot(end.y - 2.0) < 0.15, "{end:?}");
    assert!(!w.replans.is_empty(), "the box made no replan");
    let closest = closest_while_moving(&o);
    assert!(
        closest >= 0.4 - 0.05,
        "the robot came within {closest:.3} m of the box"
    );
}

/// A walk whose clouds come from a ROS side that fails 4 s in, as `fault` says, with a 2 s
/// wait: it must end with an error naming the server, the robot standing short of the goal
/// well before the end (more than 1.5 s). The error and the source's figures.
async fn foxglove_fails(
    fault: super::ros_bridge::Fault,
) -> (String, digit_planner::ros_live::RosFigures) {
    let o = walk(
        scene("", ""),
        [5.0, 2.0],
        Walk {
            ros: Some(WorldFromMap::default()),
            ros_stop_after: Some((Duration::from_secs(4), fault)),
            wait: Duration::from_secs(2),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    let f = w.foxglove.clone().expect("the Foxglove source's figures");
    eprintln!("end {:?}; {:.1} s; foxglove {f:?}", w.end, w.walk_s);
    let Err(e) = &w.end else {
        panic!("the walk went on without clouds")
    };
    let e = e.to_string();
    assert!(e.contains(&f.url) && e.contains("did not resume"), "{e}");
    assert!(w.moved);
    // Standing, not at the goal, well before the walk ended.
    let &(t_end, last, v) = o.track.last().unwrap();
    assert!(v < 0.05 && last.x < 4.5, "{last:?} at {v} m/s");
    let stood_at = o
        .track
        .iter()
        .rev()
        .find(|s| s.2 >= 0.05)
        .map_or(0.0, |s| s.0);
    assert!(
        t_end - stood_at > 1.5,
        "stood at {stood_at:.2} s, ended {t_end:.2} s"
    );
    (e, f)
}

/// The Foxglove server goes away mid-walk: the robot stands at once, the source connects
/// again with backoff, and when nothing comes back within the wait the walk ends, naming it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_foxglove_server_that_goes_away_stands_the_robot_and_ends_the_walk() {
    let (_, f) = foxglove_fails(super::ros_bridge::Fault::Away).await;
    assert!(f.reconnects >= 1, "{f:?}");
    assert!(
        f.error.as_ref().is_some_and(|e| e.contains("connect")),
        "{f:?}"
    );
}

/// The Foxglove server stays up but its topics go silent mid-walk: stale after 3 of their
/// periods (at least 0.5 s), the robot stands, and the walk ends after the wait, naming it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn silent_foxglove_topics_stand_the_robot_and_end_the_walk() {
    let (e, f) = foxglove_fails(super::ros_bridge::Fault::Mute).await;
    assert!(e.contains("silent"), "{e}");
    assert_eq!(f.reconnects, 0, "{f:?}");
}

/// A box appears beside the robot, about 0.33 m from its centre: inside the 0.4 m inflation, outside
/// its 0.25 m disc. From then until it is out of the margin again the robot may only move so
/// that its clearance rises (the planner's escape edges and the filter), or stand and end the
/// walk (exit 1); the test says which it did. No contact either way.
/// Opt-in (16 s of real time; CI runs the filter's own test of the rule,
/// `plan::filter::tests::inside_the_margin_only_motion_that_raises_clearance_is_allowed`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "16 s, real time; the filter's unit test of the rule runs in CI"]
async fn inside_the_margin_of_a_new_obstacle_the_robot_only_backs_away_or_stands() {
    let dynamic = r#"
[[dynamic]]
center = [2.5, 2.42]
size = [0.4, 0.2]
appear_within_m = 0.5
"#;
    let o = walk(
        scene("", dynamic),
        [5.0, 2.0],
        Walk {
            wait: Duration::from_secs(2),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    let inflation = pipeline::Config::default().inflation_m;
    // Clearance to the box (edge to the robot's centre) at each sample once it is there.
    let clear: Vec<(f64, f64, f64)> = o
        .track
        .iter()
        .zip(&o.moving)
        .filter_map(|(&(t, p, v), around)| Some((t, around.first()?.distance([p.x, p.y]), v)))
        .collect();
    assert!(
        !clear.is_empty(),
        "the box never appeared: {:?}, track ends {:?}",
        w.end,
        o.track.last()
    );
    let first = clear[0].1;
    assert!(
        first < inflation && first > 0.25,
        "the box appeared {first:.3} m away: not inside the margin"
    );
    // First the robot brakes (it walked at 0.4 m/s when the box appeared): until it has
    // slowed to 0.05 m/s, or for 1 s, its clearance may fall. From then on, over every stretch
    // it moves (faster than 0.05 m/s) inside the margin, its clearance never falls by more
    // than 1 cm (the gait sways its pelvis).
    let appeared = clear[0].0;
    let settled = clear
        .iter()
        .find(|c| c.2 <= 0.05 || c.0 >= appeared + 1.0)
        .map_or(appeared, |c| c.0);
    let mut worst_drop: f64 = 0.0;
    let mut stretch_start: Option<f64> = None;
    for &(_, c, v) in clear.iter().filter(|c| c.0 >= settled) {
        if v > 0.05 && c < inflation {
            let from = *stretch_start.get_or_insert(c);
            worst_drop = worst_drop.max(from - c);
        } else {
            stretch_start = None;
        }
    }
    let min_clear = clear.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
    let which = match &w.end {
        Ok(p) => format!(
            "backed out of the margin and arrived at ({:.2}, {:.2})",
            p.x, p.y
        ),
        Err(e) => format!("stood and ended the walk (exit 1): {e}"),
    };
    eprintln!(
        "box appeared {first:.3} m away; {which}; clearance fell by at most {worst_drop:.4} m over a stretch of motion inside the margin after braking; least clearance {min_clear:.3} m; replans {:?}",
        w.replans
    );
    assert!(
        worst_drop <= 0.01,
        "clearance fell by {worst_drop:.4} m over a stretch of motion inside the margin"
    );
    assert!(min_clear > 0.25, "contact: {min_clear:.3} m");
}

/// The box that appears on the path 2 m ahead costs at most 30 % of the walk planned with the
/// box known from the start, plus 3 s (the two walks one after the other, the same start and
/// goal; the known box is in the scene, the other appears when the robot is 2 m from its
/// edge). Opt-in: two walks of real time.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "two walks, about 35 s of real time"]
async fn a_box_that_appears_costs_at_most_30_percent_of_the_walk_with_it_known() {
    let known = walk(
        scene(
            r#"
[[obstacles]]
kind = "box"
center = [2.85, 2.0]
size = [0.5, 0.5]
z = [0.0, 1.0]
"#,
            "",
        ),
        [5.0, 2.0],
        Walk::default(),
    )
    .await;
    let appears = walk(
        scene(
            "",
            r#"
[[dynamic]]
center = [2.85, 2.0]
size = [0.5, 0.5]
appear_within_m = 2.25
"#,
        ),
        [5.0, 2.0],
        Walk::default(),
    )
    .await;
    let (a, b) = (&known.walked, &appears.walked);
    assert!(a.end.is_ok(), "{:?}", a.end);
    assert!(b.end.is_ok(), "{:?}", b.end);
    assert!(!b.replans.is_empty(), "the box made no replan");
    let bound = 1.3 * a.walk_s + 3.0;
    eprintln!(
        "known from the start: {:.1} s; appearing 2 m ahead: {:.1} s ({} replans); bound {bound:.1} s, ratio {:.2}",
        a.walk_s,
        b.walk_s,
        b.replans.len(),
        b.walk_s / a.walk_s
    );
    assert!(b.walk_s <= bound, "{:.1} s > {bound:.1} s", b.walk_s);
    assert!(closest_while_moving(&appears) >= 0.35);
}

/// The robot's true speed at mock time `t` (the nearest sample).
fn speed_at(track: &[(f64, Pose2, f64)], t: f64) -> f64 {
    track
        .iter()
        .min_by(|a, b| (a.0 - t).abs().total_cmp(&(b.0 - t).abs()))
        .map_or(f64::NAN, |s| s.2)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_doorway_closed_by_a_box_stops_the_robot_short_and_ends_the_walk() {
    // A wall across the room at x = 3.5 with one 1.4 m door (room for the robot and its
    // margins); a box closes the door once the robot is within 2.0 m of it.
    let wall = DOOR_WALL;
    let dynamic = r#"
[[dynamic]]
center = [3.5, 2.0]
size = [0.3, 1.5]
z = [0.0, 1.2]
appear_within_m = 2.0
"#;
    let o = walk(
        scene(wall, dynamic),
        [5.5, 2.0],
        Walk {
            wait: Duration::from_secs(2),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    eprintln!(
        "end {:?}; {:.1} s, replans {:?}",
        w.end, w.walk_s, w.replans
    );
    let Err(e) = &w.end else {
        panic!("the robot went through a closed door")
    };
    assert!(e.to_string().contains("the way is closed"), "{e}");
    let closest = closest_while_moving(&o);
    assert!(
        closest >= 0.35,
        "the robot came within {closest:.3} m of the box"
    );
    assert!(
        w.replans.iter().any(|r| r.failed.is_some()),
        "{:?}",
        w.replans
    );
    assert!(w.moved, "the door was open when the walk began");
    // While it stood, the closed way was retried at most every 0.2 s (once at every map
    // version, 25 a second, it starved the control loop).
    let closed_at = w.replans.iter().find(|r| r.failed.is_some()).unwrap().t_s;
    let closed_s = w.walk_s - closed_at;
    assert!(
        w.quiet_retries >= 1 && (w.quiet_retries as f64) <= closed_s / 0.2 + 1.0,
        "{} retries in the {closed_s:.1} s the way was closed",
        w.quiet_retries,
    );
    // It stands, short of the door.
    let &(_, last, v) = o.track.last().unwrap();
    assert!(v < 0.05 && last.x < 3.5 - 0.35, "{last:?} at {v} m/s");
}

/// A wall across the room at x = 3.5 with one 1.4 m door at (3.5, 2.0).
const DOOR_WALL: &str = r#"
[[obstacles]]
kind = "box"
center = [3.5, 0.65]
size = [0.2, 1.3]
z = [0.0, 2.0]

[[obstacles]]
kind = "box"
center = [3.5, 3.35]
size = [0.2, 1.3]
z = [0.0, 2.0]
"#;

/// The door walk: through the door of `DOOR_WALL` to 1.1 m beyond it, with `dynamic`.
async fn door_walk(dynamic: &str) -> Outcome {
    walk(scene(DOOR_WALL, dynamic), [4.6, 2.0], Walk::default()).await
}

/// A person (0.25 m radius, 1.7 m tall) steps into the door once the robot is within 2.6 m of
/// it, stands there 8 s and is gone: the robot stands short of them, looking at them, waits
/// (a mover holds the way up to 20 s, structure 10 s), and walks through, never touching
/// them; its walk takes at most the walk without them plus the 8 s the door was shut, plus
/// 30 %. (19.5-20.8 s in 3 runs, bar 27.0 s. Before movers were told and waited for, the
/// walk ended at 13 s with the way called closed; before the mover waited for had to lie ahead
/// on the path, the robot turned round to look at a wall's cell behind it and took 23-27 s.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_person_standing_in_the_door_is_waited_for_and_the_robot_walks_through() {
    let person = r#"
[[people]]
path = [[3.5, 2.0]]
stand_s = [8.0]
appear_within_m = 2.6
"#;
    let o = door_walk(person).await;
    if std::env::var_os("LIVE_PRINT").is_some() {
        print_walk(&o);
    }
    let w = &o.walked;
    eprintln!(
        "end {:?}; {:.1} s, replans {:?}",
        w.end, w.walk_s, w.replans
    );
    let closest = closest_while_moving(&o);
    eprintln!("closest to the person while moving: {closest:.3} m");
    assert!(closest > 0.25, "contact: {closest:.3} m");
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - 4.6).hypot(end.y - 2.0) < 0.15, "{end:?}");
    assert!(
        w.replans.iter().any(|r| r.failed.is_some()),
        "the person closed the door: {:?}",
        w.replans
    );
    let bar = (DOOR_OPEN_WALK_S + 8.0) * 1.3;
    assert!(w.walk_s <= bar, "{:.1} s, bar {bar:.1} s", w.walk_s);
}

/// A hall (12 x 6 m) with the lab's sensors and `people` in it, the robot standing at
/// `start` (x, y, yaw).
fn hall(start: [f64; 3], people: &str) -> pipeline::sim::Scene {
    room_scene(("hall", 5), [12.0, 6.0], start, [9.0, 3.0], people)
}

/// The hall walk: from (1, 3) facing the goal (9, 3).
const HALL_START: [f64; 3] = [1.0, 3.0, 0.0];
const HALL_GOAL: [f64; 2] = [9.0, 3.0];

/// The hall walk without people, seconds (`the_hall_walks_without_people`, opt-in: 22.1 and
/// 22.8 s).
const HALL_WALK_S: f64 = 22.5;
/// The walk back: from (5, 3) facing away from the goal (1, 3); without people 15.1 and
/// 15.3 s.
const BACK_START: [f64; 3] = [5.0, 3.0, 0.0];
const BACK_GOAL: [f64; 2] = [1.0, 3.0];
const BACK_WALK_S: f64 = 15.2;

/// A walk among people, judged as issue "People come and go" asks: no contact (the robot's
/// disc never overlaps a person's while it moves: stricter than "while its velocity closes
/// the gap"), arrival within 0.15 m, and a walk time within the same walk without people
/// (`alone_s`) plus the time the ground truth had no way at 0.5 m (`shut_s`), plus 30 %. The
/// mock's own avoidance is off (the bars are our map's and filter's alone) unless
/// `PEOPLE_AVOIDANCE` is set; its stops are printed.
async fn among_people(
    scene: pipeline::sim::Scene,
    goal: [f64; 2],
    alone_s: f64,
    shut_s: f64,
) -> Outcome {
    let avoidance = std::env::var_os("PEOPLE_AVOIDANCE").is_some();
    let o = walk(
        scene,
        goal,
        Walk {
            avoidance,
            ..Walk::default()
        },
    )
    .await;
    if std::env::var_os("LIVE_PRINT").is_some() {
        print_walk(&o);
    }
    let w = &o.walked;
    let closest = closest_while_moving(&o);
    eprintln!(
        "end {:?}; {:.1} s (alone {alone_s:.1} s, shut {shut_s:.1} s), closest to a person while moving {closest:.3} m, {} replans, robot stops {} (avoidance {})",
        w.end,
        w.walk_s,
        w.replans.len(),
        w.stats.robot_stops,
        if avoidance { "on" } else { "off" }
    );
    assert!(closest > 0.25, "contact: {closest:.3} m");
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - goal[0]).hypot(end.y - goal[1]) < 0.15, "{end:?}");
    let bar = (alone_s + shut_s) * 1.3;
    assert!(w.walk_s <= bar, "{:.1} s, bar {bar:.1} s", w.walk_s);
    o
}

/// Opt-in: the two hall walks without people, for `HALL_WALK_S` and `BACK_WALK_S`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "baselines, measured by hand"]
async fn the_hall_walks_without_people() {
    for (start, goal) in [(HALL_START, HALL_GOAL), (BACK_START, BACK_GOAL)] {
        let o = walk(hall(start, ""), goal, Walk::default()).await;
        eprintln!(
            "{start:?} -> {goal:?}: end {:?}; {:.1} s",
            o.walked.end, o.walked.walk_s
        );
        assert!(o.walked.end.is_ok());
    }
}

/// Opt-in: a person crosses the whole hall at 0.5 m/s, 5 m ahead of the robot when they
/// set off, across its path, and leaves. (23.6 s, bar 29.2 s; closest 2.25 m.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 30 s of real time"]
async fn a_person_crossing_the_hall_ahead() {
    let person = r#"
[[people]]
path = [[6.0, 0.4], [6.0, 5.6]]
speed = 0.5
appear_at_s = 0.0
"#;
    among_people(hall(HALL_START, person), HALL_GOAL, HALL_WALK_S, 0.0).await;
}

/// Opt-in: a person walks beside the robot, 0.8 m to its left, for 5 m, then turns away and
/// leaves. (24.1 s, bar 29.2 s; closest 0.58 m.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 30 s of real time"]
async fn a_person_walking_beside_the_robot_then_leaving() {
    let person = r#"
[[people]]
path = [[1.2, 3.8], [6.2, 3.8], [6.2, 5.6]]
speed = 0.4
appear_at_s = 0.0
"#;
    among_people(hall(HALL_START, person), HALL_GOAL, HALL_WALK_S, 0.0).await;
}

/// Opt-in: three people cross the hall at different times and speeds, the second the
/// other way. Fails its time bar today (33.1 and 33.8 s, bar 29.2 s; no contact, closest
/// 0.54 m, arrival): the first person's track across the hall is a wall in the map until it
/// ages, and the robot, going round its end, turned a full circle in place over 7 s while 22
/// replans followed the person north.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 30 s of real time"]
async fn three_people_crossing_at_different_times() {
    let people = r#"
[[people]]
path = [[4.0, 0.4], [4.0, 5.6]]
speed = 0.6
appear_at_s = 2.0

[[people]]
path = [[6.5, 5.6], [6.5, 0.4]]
speed = 0.8
appear_at_s = 6.0

[[people]]
path = [[8.0, 0.4], [8.0, 5.6]]
speed = 0.5
appear_at_s = 10.0
"#;
    among_people(hall(HALL_START, people), HALL_GOAL, HALL_WALK_S, 0.0).await;
}

/// Opt-in: the goal lies behind the robot; a person walks up behind it, stops 0.7 m behind
/// (centre to centre) on the way to the goal, below the LiDAR's near field and out of the
/// forward camera's view, and stays. The robot turns, sees them, and walks round them.
/// Fails its time bar today (25.6 and 25.7 s, bar 19.8 s; no contact, closest 0.52 m,
/// arrival): it turned left towards the person first, stood 6.5 s while 12 replans met them,
/// and went round them to the right.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 20 s of real time"]
async fn a_person_who_stops_behind_the_robot_and_stays() {
    let person = r#"
[[people]]
path = [[5.0, 5.6], [4.3, 3.0]]
speed = 0.8
appear_at_s = 0.0
stays = true
"#;
    among_people(hall(BACK_START, person), BACK_GOAL, BACK_WALK_S, 0.0).await;
}

/// The door walk with the door open all along, seconds: `the_door_walk_without_the_person`
/// (opt-in), 11.3-13.0 s in 4 runs.
const DOOR_OPEN_WALK_S: f64 = 12.8;

/// Opt-in: the door walk without the person, for `DOOR_OPEN_WALK_S`.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "a baseline, measured by hand"]
async fn the_door_walk_without_the_person() {
    let o = door_walk("").await;
    eprintln!("end {:?}; {:.1} s", o.walked.end, o.walked.walk_s);
    assert!(o.walked.end.is_ok());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_stall_mid_walk_stands_the_robot_then_ends_the_walk() {
    // Every stream goes silent 3 s after it started, for 20 s.
    let o = walk(
        scene("", ""),
        [5.0, 2.0],
        Walk {
            faults: "stream-stall=3:20",
            wait: Duration::from_secs(2),
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    eprintln!("end {:?}; {:.1} s", w.end, w.walk_s);
    let Err(e) = &w.end else {
        panic!("arrived with no sensors")
    };
    assert!(e.to_string().contains("did not resume"), "{e}");
    assert!(w.moved);
    // The stall is detected 3 periods (at least 0.5 s) after the last frame; the robot stands
    // within 0.5 s of that, plus braking from 0.4 m/s at 1 m/s^2.
    let last_frame = w.updates.last().unwrap().t_s;
    let t0 = o.track.first().unwrap().0;
    let by = t0 + last_frame + 0.5 + 0.5 + 0.4;
    assert!(
        speed_at(&o.track, by) < 0.05,
        "still walking {:.2} s after the last map update",
        by - t0 - last_frame
    );
    let &(_, _, v) = o.track.last().unwrap();
    assert!(v < 0.05);
}

/// Opt-in (about 25 s of real time): no contact and arrival in 6 of 6 runs (closest 0.55-0.61 m
/// from the robot's centre, arrival in 20-26 s). Before three changes it arrived in 2 of 6: the
/// person's trail across the room stayed in the map and closed the way. Now the robot looks
/// while the way is closed (towards the goal, then to either side), beams beyond the marking
/// range clear up to it, and a beam forgets hits it passes within 1 cm of (a LiDAR ring's hits
/// lie at one height, which the same ring crosses again from nowhere else).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 25 s of real time"]
async fn a_person_crossing_the_path_is_not_touched_and_the_robot_arrives() {
    // A person (0.4 m square) walks across the room at 0.5 m/s, from below the path to above
    // it, starting once the robot is within 2.6 m; gone after 7 s.
    let dynamic = r#"
[[dynamic]]
center = [3.0, 0.5]
size = [0.4, 0.4]
z = [0.0, 1.7]
appear_within_m = 2.6
velocity = [0.0, 0.5]
vanish_after_s = 7.0
"#;
    let o = walk(scene("", dynamic), [5.0, 2.0], Walk::default()).await;
    let w = &o.walked;
    eprintln!(
        "end {:?}; {:.1} s, {} replans {:?}, {} interventions",
        w.end,
        w.walk_s,
        w.replans.len(),
        w.replans,
        w.interventions.len()
    );
    // Contact: the robot's 0.25 m disc overlaps the person while it moves.
    let closest = closest_while_moving(&o);
    eprintln!("closest to the person while moving: {closest:.3} m");
    assert!(closest > 0.25, "contact: {closest:.3} m");
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - 5.0).hypot(end.y - 2.0) < 0.15, "{end:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_prior_in_its_own_frame_guides_the_walk_and_what_is_seen_replaces_it() {
    // The prior was made when a box stood at (2.6, 2.0) on the straight way, in a frame whose
    // origin lies at (1.0, 0.5) in Digit's world; the box has been taken away since. Only the
    // LiDAR maps (a prior stands in for the near field).
    let then = scene(
        r#"
[[obstacles]]
kind = "box"
center = [2.6, 2.0]
size = [0.5, 0.5]
z = [0.0, 1.0]
"#,
        "",
    );
    let mut grid = pipeline::sim::ground_truth(&then);
    grid.origin = [grid.origin[0] - 1.0, grid.origin[1] - 0.5];
    let prior = Prior {
        grid,
        world_from_map: WorldFromMap {
            x: 1.0,
            y: 0.5,
            theta: 0.0,
        },
    };
    let lidar = ["upper-velodyne-vlp16/depth/points".to_string()];
    let o = walk(
        scene("", ""),
        [5.0, 2.0],
        Walk {
            prior: Some(prior),
            only: &lidar,
            ..Walk::default()
        },
    )
    .await;
    let w = &o.walked;
    eprintln!(
        "end {:?}; {:.1} s, replans {:?}",
        w.end, w.walk_s, w.replans
    );
    let end = w.end.as_ref().expect("arrived");
    assert!((end.x - 5.0).hypot(end.y - 2.0) < 0.15, "{end:?}");
    // The path went around the prior's box: the robot never crossed its footprint.
    assert!(
        o.track
            .iter()
            .all(|(_, p, _)| (p.x - 2.6).abs() > 0.5 || (p.y - 2.0).abs() > 0.5),
        "walked through where the prior has a box"
    );
}

/// A seeded random dynamic scene: one or two static boxes, and a box that appears near the
/// straight way once the robot is 1.6 to 2.6 m from it (never on a standing robot); one in
/// four times it is a screen across the room. The expected outcome comes from a search on the
/// final world (every box in place) at the planner's inflation (0.5 m: 0.4 and the following
/// margin), give or take the map's tolerance of one cell: arrival when the goal can be reached
/// at one cell more, the way closed when it cannot at one cell less, either in between (a map
/// within a cell of the truth may close a way with less than a cell to spare, or open one
/// short of a cell; the robot must still never touch).
fn random_scene(seed: u64) -> (pipeline::sim::Scene, Expect) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let mut statics = String::new();
    let mut placed = 0;
    while placed < rng.random_range(1..=2) {
        let (x, y) = (rng.random_range(1.8..4.2), rng.random_range(0.5..3.5));
        let size = [rng.random_range(0.3..0.9), rng.random_range(0.3..0.9)];
        if let Some(b) = box_clear_of_the_ends([x, y], size) {
            placed += 1;
            statics += &b;
        }
    }
    let (x, y) = (rng.random_range(2.2..4.0), rng.random_range(1.4..2.6));
    // One in four closes the room: a screen across it.
    let (y, size) = if rng.random_bool(0.25) {
        (2.0, [0.3, 4.0])
    } else {
        (y, [rng.random_range(0.3..0.8), rng.random_range(0.3..1.2)])
    };
    let dynamic = format!(
        "[[dynamic]]\ncenter = [{x:.2}, {y:.2}]\nsize = [{:.2}, {:.2}]\nz = [0.0, 1.0]\nappear_within_m = {:.2}\n",
        size[0],
        size[1],
        rng.random_range(1.6..2.6)
    );
    if std::env::var_os("LIVE_PRINT").is_some() {
        eprintln!("{statics}{dynamic}");
    }
    let s = scene(&statics, &dynamic);
    // The final world: the dynamic box as a static one.
    let mut all = s.clone();
    for d in &s.dynamic {
        all.obstacles.push(pipeline::sim::Obstacle::Box {
            center: d.center,
            size: d.size,
            yaw: 0.0,
            z: d.z,
        });
    }
    let expect = expect_at_the_end(&all);
    (s, expect)
}

/// A 1 m tall box at `center` of `size` as a scene's TOML, when it keeps a metre of clearance
/// from the start (0.6, 2.0) and the goal (5.0, 2.0), where a deploy may start and end.
fn box_clear_of_the_ends([x, y]: [f64; 2], size: [f64; 2]) -> Option<String> {
    let gap = |p: [f64; 2]| {
        ((p[0] - x).abs() - size[0] / 2.0)
            .max(0.0)
            .hypot(((p[1] - y).abs() - size[1] / 2.0).max(0.0))
    };
    (gap([0.6, 2.0]) >= 1.0 && gap([5.0, 2.0]) >= 1.0).then(|| {
        format!(
            "[[obstacles]]\nkind = \"box\"\ncenter = [{x:.2}, {y:.2}]\nsize = [{:.2}, {:.2}]\nz = [0.0, 1.0]\n",
            size[0], size[1]
        )
    })
}

/// What a walk from (0.6, 2.0) to (5.0, 2.0) in the final world `all` should end in: a search
/// at the planner's inflation (0.5 m), give or take a cell (see [`random_scene`]).
fn expect_at_the_end(all: &pipeline::sim::Scene) -> Expect {
    let gt = pipeline::sim::ground_truth(all);
    let reach = |inflation_m: f64| {
        let inflated = pipeline::grid::inflate(&gt, inflation_m);
        match (gt.cell_of([0.6, 2.0]), gt.cell_of([5.0, 2.0])) {
            (Some(a), Some(b)) => pipeline::plan::reachable(&gt, &inflated.traversable, a, b),
            _ => false,
        }
    };
    let cell = gt.resolution_m;
    match (reach(0.5 + cell), reach(0.5 - cell)) {
        (true, _) => Expect::Arrive,
        (false, false) => Expect::Close,
        (false, true) => Expect::Either,
    }
}

/// A random scene with people (seeded): one box or none placed as in [`random_scene`], and 0
/// to 4 people, each crossing the room from one wall to the other through the robot's way
/// (by a waypoint near its line, where three in ten stand 1-6 s), at 0.4-1.2 m/s, appearing
/// at a time or once the robot is near, one in four staying at the far wall; the rest leave.
/// Expected: from the final world (the box, and each person who stays as a 0.5 m box).
fn random_people_scene(seed: u64) -> (pipeline::sim::Scene, Expect) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand::rngs::ChaCha8Rng::seed_from_u64(seed);
    let mut contents = String::new();
    if rng.random_bool(0.5) {
        let (x, y) = (rng.random_range(2.0..4.0), rng.random_range(0.5..3.5));
        let size = [rng.random_range(0.3..0.8), rng.random_range(0.3..0.8)];
        contents += &box_clear_of_the_ends([x, y], size).unwrap_or_default();
    }
    let mut stay = vec![];
    for _ in 0..rng.random_range(0..=4) {
        let x = rng.random_range(1.6..4.4);
        let dx = rng.random_range(-1.0..1.0);
        let (y0, y1) = if rng.random_bool(0.5) {
            (0.35, 3.65)
        } else {
            (3.65, 0.35)
        };
        let mid = [x + dx / 2.0, 2.0 + rng.random_range(-0.5..0.5)];
        let stand = if rng.random_bool(0.3) {
            rng.random_range(1.0..6.0)
        } else {
            0.0
        };
        let stays = rng.random_bool(0.25);
        let appear = if rng.random_bool(0.5) {
            format!("appear_within_m = {:.2}", rng.random_range(2.0..4.5))
        } else {
            format!("appear_at_s = {:.2}", rng.random_range(0.0..10.0))
        };
        contents += &format!(
            "[[people]]\npath = [[{x:.2}, {y0}], [{:.2}, {:.2}], [{:.2}, {y1}]]\nspeed = {:.2}\nstand_s = [0.0, {stand:.1}, 0.0]\n{appear}\nstays = {stays}\n",
            mid[0],
            mid[1],
            x + dx,
            rng.random_range(0.4..1.2)
        );
        if stays {
            stay.push([x + dx, y1]);
        }
    }
    if std::env::var_os("LIVE_PRINT").is_some() {
        eprintln!("{contents}");
    }
    let s = scene(&contents, "");
    let mut all = s.clone();
    all.people.clear();
    for c in stay {
        all.obstacles.push(pipeline::sim::Obstacle::Box {
            center: c,
            size: [0.5, 0.5],
            yaw: 0.0,
            z: [0.0, 1.7],
        });
    }
    (s, expect_at_the_end(&all))
}

/// The samples where the robot's disc overlapped what moves while its velocity closed the gap
/// (moving at more than 0.05 m/s towards it): contacts, the robot's doing.
fn contacts(o: &Outcome) -> usize {
    let radius_m = pipeline::grid::GridConfig::default().robot_radius_m;
    o.track
        .iter()
        .zip(&o.moving)
        .filter(|&(&(_, p, v), around)| {
            v > 0.05
                && around.iter().any(|d| {
                    let towards =
                        (d.center[0] - p.x) * p.yaw.cos() + (d.center[1] - p.y) * p.yaw.sin();
                    d.distance([p.x, p.y]) < radius_m && towards > 0.0
                })
        })
        .count()
}

/// What a random scene should end in (`random_scene`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Expect {
    Arrive,
    Close,
    /// The way has less than the map's tolerance (a cell) to spare either way.
    Either,
}

/// Opt-in: `cargo test --release --test integration random_people_scenes -- --ignored`
/// (about 20 s a scene; `LIVE_SCENES=N` for N of them, 20 by default, from seed `LIVE_FROM`;
/// `PEOPLE_RULE_OFF=1` walks the same scenes without ageing, for the share that arrives
/// beside). Each: as the final world expects ([`random_people_scene`]), and no contact.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 20 s a scene, real time"]
async fn random_people_scenes_end_as_the_ground_truth_expects() {
    let var = |k: &str, d: u64| {
        std::env::var(k)
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(d)
    };
    let (n, from) = (var("LIVE_SCENES", 20), var("LIVE_FROM", 0));
    let ageing = std::env::var_os("PEOPLE_RULE_OFF").is_none();
    let (mut bad, mut touched, mut arrived_n, mut open_n) = (vec![], vec![], 0, 0);
    for seed in from..from + n {
        let (s, expect) = random_people_scene(seed);
        let people = s.people.len();
        let o = walk(
            s,
            [5.0, 2.0],
            Walk {
                ageing,
                ..Walk::default()
            },
        )
        .await;
        let (arrived, hits) = (o.walked.end.is_ok(), contacts(&o));
        eprintln!(
            "scene {seed}: {people} people, expected {expect:?}, end {:?}, {hits} contact samples, closest {:.3} m, {:.1} s, {} replans",
            o.walked
                .end
                .as_ref()
                .map(|_| "arrived")
                .map_err(|e| e.to_string()),
            closest_while_moving(&o),
            o.walked.walk_s,
            o.walked.replans.len()
        );
        if expect != Expect::Close {
            open_n += 1;
            arrived_n += usize::from(arrived);
        }
        if hits > 0 {
            touched.push(seed);
        }
        let as_expected = match expect {
            Expect::Arrive => arrived,
            Expect::Close => !arrived,
            Expect::Either => true,
        };
        if !as_expected {
            bad.push(seed);
        }
    }
    eprintln!(
        "{n} scenes from seed {from}, ageing {}: {} not as expected {bad:?}, contacts in {touched:?}; arrived {arrived_n} of {open_n} whose way is open at the end",
        if ageing { "on" } else { "OFF" },
        bad.len()
    );
    assert!(touched.is_empty(), "contacts in scenes {touched:?}");
    if ageing {
        assert!(
            bad.len() as f64 <= 0.02 * n as f64,
            "scenes {bad:?} did not end as expected"
        );
    }
}

/// Opt-in: `cargo test --release --test integration random_dynamic_scenes -- --ignored`
/// (about 15 s a scene; `LIVE_SCENES=N` for N of them, 20 by default, from seed `LIVE_FROM`).
/// To look into one: `LIVE_PRINT=1` prints the scene, the true track, the final map near the
/// goal and every replan; `LIVE_RECORD=FILE` records the session; `LIVE_MAP_OUT=DIR/map.yaml`
/// writes the final live map (for `plan --map`); `LIVE_DRY=1` only lists what each scene
/// should end in.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
#[ignore = "about 15 s a scene, real time"]
async fn random_dynamic_scenes_end_as_the_ground_truth_expects() {
    let n: u64 = std::env::var("LIVE_SCENES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20);
    let from: u64 = std::env::var("LIVE_FROM")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let (mut bad, mut marginal) = (Vec::new(), Vec::new());
    for seed in from..from + n {
        let (s, expect) = random_scene(seed);
        if std::env::var_os("LIVE_DRY").is_some() {
            eprintln!("dry {seed} {expect:?}");
            continue;
        }
        let rec = std::env::var("LIVE_RECORD")
            .ok()
            .map(std::path::PathBuf::from);
        let o = walk(
            s,
            [5.0, 2.0],
            Walk {
                record: rec.as_deref(),
                ..Walk::default()
            },
        )
        .await;
        let closest = closest_while_moving(&o);
        let arrived = o.walked.end.is_ok();
        eprintln!(
            "scene {seed}: expected {expect:?}, end {:?}, closest {closest:.3} m, {} replans, {} retries while closed",
            o.walked
                .end
                .as_ref()
                .map(|_| "arrived")
                .map_err(|e| e.to_string()),
            o.walked.replans.len(),
            o.walked.quiet_retries
        );
        if std::env::var_os("LIVE_PRINT").is_some() {
            print_walk(&o);
        }
        let as_expected = match expect {
            Expect::Arrive => arrived,
            Expect::Close => !arrived,
            Expect::Either => {
                marginal.push((seed, arrived));
                true
            }
        };
        if closest <= 0.25 || !as_expected {
            bad.push(seed);
        }
    }
    eprintln!(
        "{n} scenes from seed {from}: {} not as expected {bad:?}; {} marginal (seed, arrived): {marginal:?}",
        bad.len(),
        marginal.len()
    );
    assert!(bad.is_empty(), "scenes {bad:?} did not end as expected");
}

/// `deploy --live` as a process against `mock-robot --scene`: refusals send nothing and exit
/// as the README says; a goal under a desk is refused (exit 1, the goal named): at once when
/// the first map holds the desk, or once a later one does.
#[test]
fn deploy_live_from_the_command_line_refuses_and_exits_as_documented() {
    let mock = super::map::lab_room_mock(&["--realism"]);
    let tmp = tempfile::tempdir().unwrap();
    let run = |args: &[&str]| {
        let mut all = vec!["deploy", "--robot", mock.url.as_str(), "--live"];
        all.extend_from_slice(args);
        super::run(tmp.path(), &all)
    };
    // LiDAR only and no prior: refused before anything is sent.
    let o = run(&[
        "--goal",
        "3.6,3.0",
        "--streams",
        "upper-velodyne-vlp16/depth/points",
    ]);
    assert_eq!(o.status.code(), Some(1), "{}", super::text(&o));
    assert!(
        super::text(&o).contains("near-field depth stream"),
        "{}",
        super::text(&o)
    );
    // A goal under the desk at (3.5, 0.4).
    let o = run(&["--goal", "3.5,0.4"]);
    assert_eq!(o.status.code(), Some(1), "{}", super::text(&o));
    let t = super::text(&o);
    assert!(
        t.contains("the goal (3.50, 0.40) became occupied")
            || ((t.contains("the goal: it is not in traversable space")
                || t.contains("the goal (3.500, 0.400) is")
                    && t.contains("less than the robot's radius")
                || t.contains("the robot's own avoidance would stop short of it"))
                && t.contains("nothing sent")),
        "{t}"
    );
    // --live takes no goto following.
    let o = run(&["--goal", "3.6,3.0", "--follow", "goto"]);
    assert_eq!(o.status.code(), Some(1), "{}", super::text(&o));
}

/// `deploy --live --foxglove` as a process: the pose from the mock, the clouds from a ROS side
/// that has only its LiDAR: refused, naming the topics it saw, nothing sent.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn deploy_live_foxglove_from_the_command_line_refuses_a_lidar_only_source() {
    let sensors = Arc::new(SceneSensors::new(scene("", "")).unwrap());
    let (mock, addr, server) = serve_mock(&sensors, "").await;
    let lidar = ["upper-velodyne-vlp16/depth/points".to_string()];
    let bridge = super::ros_bridge::RosBridge::start(
        mock.clone(),
        sensors.clone(),
        nalgebra::Isometry3::identity(),
        &lidar,
        None,
    )
    .await;
    let tmp = tempfile::tempdir().unwrap();
    let (robot, fox) = (format!("ws://{addr}"), bridge.url.clone());
    let dir = tmp.path().to_path_buf();
    let o = tokio::task::spawn_blocking(move || {
        super::run(
            &dir,
            &[
                "deploy",
                "--robot",
                &robot,
                "--live",
                "--foxglove",
                &fox,
                "--goal",
                "5,2",
            ],
        )
    })
    .await
    .unwrap();
    let t = super::text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(
        t.contains("near-field depth stream")
            && t.contains("/upper_velodyne_vlp16/velodyne_points (Lidar)")
            && t.contains("nothing sent"),
        "{t}"
    );
    assert_eq!(mock.velocity().map(|v| v.vx), Some(0.0));
    assert!(
        matches!(mock.action(), None | Some("stand")),
        "{:?}",
        mock.action()
    );
    server.abort();
}

/// `deploy --live` keeps `deploy`'s promises at the door, each refused before anything is sent
/// and named: a goal 0.15 m from a wall (0.10 m from its nearest cell in the prior), a goal
/// 10 km away (beyond `grid.live_extent_m`), a report into a folder that does not exist
/// (offline too). `--log` is written.
#[test]
fn deploy_live_refuses_at_the_door_as_deploy_does() {
    let tmp = tempfile::tempdir().unwrap();
    let rec = super::root().join("recordings/lab_room.mcap");
    let mock = super::map::lab_room_mock(&["--realism"]);
    let run = |args: &[&str]| {
        let t = std::time::Instant::now();
        let o = deploy_live(tmp.path(), &mock.url, args);
        (o.status.code(), super::text(&o), t.elapsed().as_secs_f64())
    };
    // Refused, exit 1, within `secs`, the message holding every one of `wants`.
    let refused = |args: &[&str], wants: &[&str], secs: f64| {
        let (code, t, took) = run(args);
        assert_eq!(code, Some(1), "{t}");
        for w in wants {
            assert!(t.contains(w), "want `{w}`: {t}");
        }
        assert!(took < secs, "{took:.1} s: {t}");
    };
    refused(
        &["--recording", rec.to_str().unwrap(), "--goal", "7.85,3.0"],
        &[
            "the goal (7.850, 3.000) is 0.",
            "m from an obstacle",
            "less than the robot's radius 0.25 m",
            "nothing sent",
        ],
        10.0,
    );
    refused(
        &["--goal", "10000,0", "--log", "frames.jsonl"],
        &["grid.live_extent_m", "nothing sent"],
        5.0,
    );
    refused(
        &["--goal", "3.6,3.0", "--report", "no/such/folder/r.json"],
        &["no/such/folder", "does not exist"],
        2.0,
    );
    // Offline too, the report's folder is checked before the robot is even asked its pose.
    let o = super::run(
        tmp.path(),
        &[
            "deploy",
            "--robot",
            mock.url.as_str(),
            "--recording",
            rec.to_str().unwrap(),
            "--goal",
            "3.6,3.0",
            "--report",
            "no/such/folder/r.json",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", super::text(&o));
    assert!(super::text(&o).contains("does not exist"));
    // Options that do not apply are refused by name (usage errors: exit 1), live or not.
    let usage = |args: &[&str], want: &str| {
        let mut all = vec!["deploy", "--robot", mock.url.as_str(), "--goal", "3.6,3.0"];
        all.extend_from_slice(args);
        let o = super::run(tmp.path(), &all);
        assert_eq!(o.status.code(), Some(1), "{}", super::text(&o));
        assert!(
            super::text(&o).contains(want),
            "want `{want}`: {}",
            super::text(&o)
        );
    };
    let offline = ["--recording", rec.to_str().unwrap()];
    for live_only in [
        &["--record", "s.mcap"][..],
        &["--known-only"],
        &["--streams", "a"],
    ] {
        usage(&[&offline[..], live_only].concat(), "--live");
    }
    usage(
        &["--live", "--follow", "goto"],
        "'--live' cannot be used with '--follow",
    );
    // The robot never moved.
    let pose = super::map::robot_pose(&mock.url);
    assert!(
        (pose.0 - 6.5).abs() < 0.05 && (pose.1 - 4.0).abs() < 0.05,
        "{pose:?}"
    );
    // --log is honoured live: the frames exchanged, and no motion among them.
    let log = std::fs::read_to_string(tmp.path().join("frames.jsonl")).unwrap();
    assert!(log.contains("get-perception-streams"), "{log}");
    assert!(!log.contains("action-move"), "a motion was sent");
}

/// `deploy --robot URL --live` and `args`, run in `dir`.
fn deploy_live(dir: &std::path::Path, url: &str, args: &[&str]) -> std::process::Output {
    let mut all = vec!["deploy", "--robot", url, "--live"];
    all.extend_from_slice(args);
    super::run(dir, &all)
}

/// A lost link mid-walk live (the mock drops the commanding connection 2 s after the grant) is
/// met as offline: a new connection, the privilege, a stand; exit 1 saying so, the report's
/// final pose the last one seen.
#[test]
fn deploy_live_reconnects_and_stands_after_a_lost_link() {
    let tmp = tempfile::tempdir().unwrap();
    let mock = super::map::lab_room_mock(&["--realism", "--faults", "drop=2"]);
    let o = deploy_live(
        tmp.path(),
        &mock.url,
        &["--goal", "3.6,3.0", "--report", "r.json"],
    );
    let t = super::text(&o);
    assert_eq!(o.status.code(), Some(1), "{t}");
    assert!(t.contains("reconnected and stood the robot"), "{t}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(tmp.path().join("r.json")).unwrap()).unwrap();
    assert_eq!(r["end"], "link", "{r}");
    assert!(r["final_pose"].is_array(), "{r}");
    // Standing: two looks 0.5 s apart agree within the mock's pose noise (1 cm a reading;
    // walking, it would have gone 0.15 m).
    std::thread::sleep(std::time::Duration::from_millis(400));
    let a = super::map::robot_pose(&mock.url);
    std::thread::sleep(std::time::Duration::from_millis(500));
    let b = super::map::robot_pose(&mock.url);
    assert!((a.0 - b.0).hypot(a.1 - b.1) < 0.06, "{a:?} -> {b:?}");
}

/// A robot that starts 0.17 m from lab_room's bin (beside and behind it, below the LiDAR, out
/// of the cameras' view: the first map does not see it) either walks to the goal or ends the
/// walk naming why within the wait and its grace, never standing silent until the walk's
/// bound (it stood 90 s, silent, before).
#[test]
fn a_robot_pinned_beside_an_obstacle_ends_named_or_walks_never_silent() {
    let tmp = tempfile::tempdir().unwrap();
    let mock = super::map::lab_room_mock_at("2.2,2.55,1.57", &["--realism"]);
    let t = std::time::Instant::now();
    let o = deploy_live(
        tmp.path(),
        &mock.url,
        &["--goal", "6.5,4.0", "--report", "r.json"],
    );
    let took = t.elapsed().as_secs_f64();
    let text = super::text(&o);
    println!(
        "pinned beside the bin: {took:.1} s, exit {:?}",
        o.status.code()
    );
    assert!(took < 45.0, "{took:.1} s: {text}");
    match o.status.code() {
        Some(0) => assert!(text.contains("at the goal"), "{text}"),
        Some(1) => assert!(
            text.contains("from an obstacle the live map sees")
                || text.contains("the filter has held the robot")
                || text.contains("has not moved"),
            "{text}"
        ),
        other => panic!("exit {other:?}: {text}"),
    }
    assert!(!text.contains("longer than its bound"), "{text}");
}

/// A goal 1 m beside the robot, out of every camera's view (they look forward, back and down;
/// the LiDAR sees the floor only from about 4 m out): the robot turns, under the filter, to
/// look at it, sees it free and walks there, instead of standing out the wait.
#[test]
fn deploy_live_turns_to_look_at_a_goal_beside_it() {
    let tmp = tempfile::tempdir().unwrap();
    let mock = super::map::lab_room_mock(&["--realism"]);
    // The robot stands at (6.5, 4.0) facing 3.0 rad: its left is (-sin 3, cos 3).
    let goal = (6.5 - 3.0f64.sin(), 4.0 + 3.0f64.cos());
    let t = std::time::Instant::now();
    let o = deploy_live(
        tmp.path(),
        &mock.url,
        &["--goal", &format!("{:.3},{:.3}", goal.0, goal.1)],
    );
    let text = super::text(&o);
    println!("arrived beside in {:.1} s", t.elapsed().as_secs_f64());
    assert_eq!(o.status.code(), Some(0), "{text}");
    let (x, y) = super::map::robot_pose(&mock.url);
    assert!((x - goal.0).hypot(y - goal.1) < 0.2, "at ({x}, {y})");
}
