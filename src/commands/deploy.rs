//! `mock-robot` and `deploy`: the robot side.

use std::process::ExitCode;

use anyhow::{Context, bail};
use digit_bridge::client::{Client, ConnectOptions, FrameLog};
use digit_bridge::follow::{self, FollowConfig};
use digit_bridge::protocol::Pose2;
use pipeline::grid::Place;
use pipeline::plan::{Outcome, State, World};

use crate::cli::{DeployArgs, Pose};

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the async runtime")
}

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
    runtime()?.block_on(async {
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

/// Chooses the waypoints Digit walks to: from each kept waypoint, the farthest later one
/// (at most `max_leg_m` away) whose straight leg passes the edge check again, because Digit
/// walks the legs straight. Escape edges are kept as they are.
fn choose(world: &World<'_>, path: &[State], escapes: (bool, bool), max_leg_m: f64) -> Vec<State> {
    let n = path.len();
    let mut out = vec![path[0]];
    let mut i = 0;
    while i + 1 < n {
        let escape_leg = (escapes.0 && i == 0) || (escapes.1 && i + 2 == n);
        let mut j = i + 1;
        if !escape_leg {
            let mut k = i + 1;
            while k < n && !(escapes.1 && k + 1 == n) {
                let d = (path[k].x - path[i].x).hypot(path[k].y - path[i].y);
                if d > max_leg_m || !world.edge_ok(path[i].p(), path[k].p()) {
                    break;
                }
                j = k;
                k += 1;
            }
        }
        let mut w = path[j];
        w.theta = if j + 1 < n {
            w.theta
        } else {
            path[n - 1].theta
        };
        out.push(w);
        i = j;
    }
    out
}

pub fn run(a: &DeployArgs) -> anyhow::Result<ExitCode> {
    let mut cfg = super::planning_config(&a.planning)?;
    a.reading.apply(&mut cfg);
    let grid = match (&a.recording, &a.map) {
        (Some(r), _) => {
            pipeline::perception::perceive(
                super::open(r)?,
                &r.display().to_string(),
                &cfg,
                a.planning.seed,
            )?
            .grid
        }
        (None, Some(m)) => pipeline::grid::read_map(m)?,
        (None, None) => bail!("give --recording or --map"),
    };
    let inflated = pipeline::grid::inflate(&grid, cfg.inflation_m);
    let rt = runtime()?;
    rt.block_on(async {
        let log = match &a.log {
            Some(p) => FrameLog::create(p)?,
            None => FrameLog::default(),
        };
        let client = Client::connect(&a.robot, ConnectOptions { log, ..Default::default() }).await?;
        let world_pose = follow::base_pose(&client).await?;
        let (start, yaw) = to_map(&a.map_to_world, world_pose);
        println!("robot at ({:.2}, {:.2}, {:.2}) in world = ({:.2}, {:.2}, {:.2}) in map", world_pose.x, world_pose.y, world_pose.yaw, start[0], start[1], yaw);
        match inflated.place(&grid, start) {
            Place::Traversable | Place::Margin => {}
            other => bail!("refusing to move the robot: its pose ({:.2}, {:.2}) in the map is not known free space ({other:?}); check --map-to-world", start[0], start[1]),
        }
        let goal = [a.goal.x, a.goal.y];
        match inflated.place(&grid, goal) {
            Place::Traversable | Place::Margin => {}
            other => bail!("the goal ({:.2}, {:.2}) is not known free space ({other:?})", goal[0], goal[1]),
        }
        let certified: Vec<[f64; 2]> = [start, goal].into_iter().filter(|p| inflated.place(&grid, *p) == Place::Traversable).collect();
        let (barriers, _) = pipeline::barrier::build_barriers(&grid, &inflated, &certified, &cfg.barrier)?;
        let world = World::new(&grid, &inflated, &barriers);
        let mut rng = <rand::rngs::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(a.planning.seed);
        let planned = match pipeline::plan::plan(&world, State { x: start[0], y: start[1], theta: yaw }, goal, a.goal.theta, &cfg.plan, &mut rng)? {
            Outcome::Solved(p) => p,
            Outcome::NoPath { why, stats, .. } => {
                eprintln!("no path: {}; nothing sent", why.explain(&stats));
                return Ok(ExitCode::from(2));
            }
            Outcome::BadEndpoint { which, why } => bail!("the {which}: {why}; nothing sent"),
        };
        let legs = choose(&world, &planned.waypoints, (planned.stats.escape_start, planned.stats.escape_goal), 1.0);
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
