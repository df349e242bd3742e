//! `mock-robot` and `deploy`: the robot side.

use std::process::ExitCode;

use anyhow::{Context, bail};
use digit_bridge::client::{Client, ConnectOptions, FrameLog};
use digit_bridge::follow::{self, FollowConfig};
use digit_bridge::protocol::Pose2;
use pipeline::render::Scene;
use pipeline::run::{Run, RunError, RunOutcome, Source};

use crate::cli::{DeployArgs, Pose};

pub fn mock_robot(
    listen: &str,
    pose: Pose,
    faults: &str,
    time_scale: f64,
) -> anyhow::Result<ExitCode> {
    let faults =
        digit_bridge::mock::Faults::parse(faults).map_err(|e| anyhow::anyhow!("--faults: {e}"))?;
    if !(time_scale > 0.0 && time_scale.is_finite()) {
        bail!("--time-scale must be positive");
    }
    let cfg = digit_bridge::mock::MockConfig {
        pose: Pose2 {
            x: pose.x,
            y: pose.y,
            yaw: pose.theta.unwrap_or(0.0),
        },
        faults,
        time_scale,
        ..Default::default()
    };
    super::runtime()?.block_on(async {
        let listener = tokio::net::TcpListener::bind(listen)
            .await
            .with_context(|| format!("binding {listen}"))?;
        println!("listening on {}", listener.local_addr()?);
        use std::io::Write;
        std::io::stdout().flush()?;
        digit_bridge::mock::run(listener, cfg, async {
            let _ = tokio::signal::ctrl_c().await;
        })
        .await;
        Ok(ExitCode::SUCCESS)
    })
}

/// `p_world = R(theta) p_map + t` and back.
fn to_world(m: &Pose, p: [f64; 2], yaw: f64) -> Pose2 {
    let th = m.theta.unwrap_or(0.0);
    let (s, c) = th.sin_cos();
    Pose2 {
        x: c * p[0] - s * p[1] + m.x,
        y: s * p[0] + c * p[1] + m.y,
        yaw: pipeline::geom::wrap_angle(yaw + th),
    }
}

fn to_map(m: &Pose, w: Pose2) -> ([f64; 2], f64) {
    let th = m.theta.unwrap_or(0.0);
    let (s, c) = th.sin_cos();
    let (dx, dy) = (w.x - m.x, w.y - m.y);
    (
        [c * dx + s * dy, -s * dx + c * dy],
        pipeline::geom::wrap_angle(w.yaw - th),
    )
}

pub fn run(a: &DeployArgs) -> anyhow::Result<ExitCode> {
    let cfg = super::config(&a.planning, |cfg| a.reading.apply(cfg))?;
    if let Some(addr) = &a.view.view {
        super::outputs::split_addr(addr)?;
    }
    let rt = super::runtime()?;
    rt.block_on(async {
        let log = match &a.log {
            Some(p) => FrameLog::create(p)?,
            None => FrameLog::default(),
        };
        let client = Client::connect(&a.robot, ConnectOptions { log, ..Default::default() }).await?;
        let world_pose = follow::base_pose(&client).await?;
        let (start, yaw) = to_map(&a.map_to_world, world_pose);
        println!("robot at ({:.2}, {:.2}, {:.2}) in world = ({:.2}, {:.2}, {:.2}) in map", world_pose.x, world_pose.y, world_pose.yaw, start[0], start[1], yaw);
        let start = Pose { x: start[0], y: start[1], theta: Some(yaw) };
        let (name, source) = match (&a.recording, &a.map) {
            (Some(r), _) => (r.display().to_string(), Source::Recording(super::open(r)?)),
            (None, Some(m)) => (m.display().to_string(), Source::Map { grid: pipeline::grid::read_map(m)?, frame: "map".into() }),
            (None, None) => bail!("give --recording or --map"),
        };
        let run = match pipeline::run::run(&name, source, &cfg, Some(start), Some(a.goal), a.planning.seed) {
            Ok(r) => r,
            Err(e @ RunError::Endpoint { which: "start", .. }) => bail!("refusing to move the robot: {e}; check --map-to-world"),
            Err(e) => bail!("{e}; nothing sent"),
        };
        let goal = [a.goal.x, a.goal.y];
        let world = run.world();
        let planned = match &run.outcome {
            RunOutcome::Solved(p) => p,
            RunOutcome::NoPath { reason, .. } => {
                eprintln!("no path: {reason}; nothing sent");
                return Ok(ExitCode::from(2));
            }
            RunOutcome::NotAsked => unreachable!("deploy always asks for a path"),
        };
        let view = match &a.view.view {
            Some(addr) => Some(LiveView::start(addr, &run).await?),
            None => None,
        };
        let legs = pipeline::run::legs(&world, planned, 1.0);
        let wps: Vec<Pose2> = legs.iter().map(|s| to_world(&a.map_to_world, s.p(), s.theta)).collect();
        println!("path {:.2} m: {} waypoints to send (world frame):", planned.stats.path_length_m, wps.len() - 1);
        for (k, w) in wps.iter().enumerate().skip(1) {
            println!("  {k}: ({:.3}, {:.3}, {:.3})", w.x, w.y, w.yaw);
        }
        if a.dry_run {
            println!("dry run: nothing sent");
            return Ok(ExitCode::SUCCESS);
        }
        let fcfg = FollowConfig { speed_mps: a.speed_mps, ..Default::default() };
        let mut wps_from_here = wps.clone();
        wps_from_here[0] = world_pose;
        let walk = follow::follow(&client, &wps_from_here, &fcfg, |p| {
            println!("waypoint {} of {}, {:.2} m left", p.index, p.count, p.remaining_m);
            if let Some(v) = &view {
                v.progress(&a.map_to_world, &p);
            }
        });
        let end = tokio::select! {
            r = walk => r,
            _ = tokio::signal::ctrl_c() => {
                follow::stop(&client).await;
                bail!("interrupted: the robot was told to stand");
            }
        };
        let end = match end {
            Ok(e) => e,
            Err(follow::FollowError::Client(digit_bridge::client::ClientError::Lost)) => {
                eprintln!("the connection to the robot was lost mid-walk (its action-timeout bounds the motion); reconnecting to stand it");
                match follow::recover(&a.robot, ConnectOptions::default(), 0).await {
                    Ok(p) => bail!("connection lost; reconnected and stood the robot at ({:.2}, {:.2})", p.x, p.y),
                    Err(e) => bail!("connection lost, and the robot could not be stood: {e}"),
                }
            }
            Err(e) => return Err(e.into()),
        };
        let gw = to_world(&a.map_to_world, goal, 0.0);
        let off = (end.x - gw.x).hypot(end.y - gw.y);
        println!("at the goal: ({:.2}, {:.2}) in world, {:.2} m from it", end.x, end.y, off);
        follow::shutdown(client).await;
        Ok(ExitCode::SUCCESS)
    })
}

/// `deploy --view`: the plan's scene, the robot's pose and the deploy's state, live.
struct LiveView {
    scene: Scene,
    frame: String,
    _server: foxglove::WebSocketServerHandle,
}

impl LiveView {
    async fn start(addr: &str, run: &Run) -> anyhow::Result<Self> {
        let ctx = foxglove::Context::new();
        let scene = Scene::new(&ctx)?;
        let (host, port) = super::outputs::split_addr(addr)?;
        let server = ctx
            .websocket_server()
            .name("digit-planner deploy")
            .bind(host.clone(), port)
            .start()
            .await
            .with_context(|| format!("starting the live view on {addr}"))?;
        println!(
            "live view: ws://{host}:{} (Foxglove: Open connection, Foxglove WebSocket)",
            server.port()
        );
        super::outputs::log_scene(&scene, run, now_ns());
        Ok(LiveView {
            scene,
            frame: run.frame.clone(),
            _server: server,
        })
    }

    fn progress(&self, map_to_world: &Pose, p: &follow::Progress) {
        let t = now_ns();
        let (xy, yaw) = to_map(map_to_world, p.pose);
        self.scene.log_pose(&self.frame, t, [xy[0], xy[1], yaw]);
        self.scene.log_state(
            t,
            &format!(
                "waypoint {} of {}, {:.2} m left",
                p.index, p.count, p.remaining_m
            ),
            false,
        );
    }
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}
