//! `mock-robot` and `deploy`: the robot side.

use std::process::ExitCode;

use anyhow::{Context, bail};
use digit_bridge::client::{Client, ConnectOptions, FrameLog};
use digit_bridge::follow::{self, FollowConfig};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::{self, Command, SafetyFilter, Tick, VelocityConfig};
use pipeline::plan::State;
use pipeline::render::Scene;
use pipeline::run::{Run, RunError, RunOutcome, Source};

use crate::cli::{DeployArgs, FollowMode, Pose};

pub fn mock_robot(
    listen: &str,
    pose: Pose,
    faults: &str,
    time_scale: f64,
    realism: bool,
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
        realism: realism.then(digit_bridge::mock::Realism::default),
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

/// The planner's CBF filter behind the follower's trait: world-frame poses into the map frame.
struct Cbf<'w> {
    filter: pipeline::plan::filter::SafetyFilter<'w>,
    map_to_world: Pose,
}

impl SafetyFilter for Cbf<'_> {
    fn filter(&self, pose: Pose2, current: Option<(f64, f64)>, v: f64, omega: f64) -> Command {
        let (p, yaw) = to_map(&self.map_to_world, pose);
        let f = self.filter.filter(
            State {
                x: p[0],
                y: p[1],
                theta: yaw,
            },
            current,
            v,
            omega,
        );
        Command {
            v: f.v,
            omega: f.omega,
            active: f.active,
            min_h: f.min_h,
        }
    }
}

/// Resolves with the signal's name on SIGINT, SIGTERM or SIGHUP (a closed SSH session).
async fn stop_signal() -> &'static str {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let (Ok(mut term), Ok(mut hup)) = (
            signal(SignalKind::terminate()),
            signal(SignalKind::hangup()),
        ) else {
            let _ = tokio::signal::ctrl_c().await;
            return "SIGINT";
        };
        tokio::select! {
            _ = tokio::signal::ctrl_c() => "SIGINT",
            _ = term.recv() => "SIGTERM",
            _ = hup.recv() => "SIGHUP",
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
        "SIGINT"
    }
}

/// Plans from the robot's pose (world frame) on the map: the run (planned with the following
/// margin in velocity mode) and the path in the world frame.
fn plan_from(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    world_pose: Pose2,
) -> anyhow::Result<Result<Run, ExitCode>> {
    let (start, yaw) = to_map(&a.map_to_world, world_pose);
    println!(
        "robot at ({:.2}, {:.2}, {:.2}) in world = ({:.2}, {:.2}, {:.2}) in map",
        world_pose.x, world_pose.y, world_pose.yaw, start[0], start[1], yaw
    );
    let start = Pose {
        x: start[0],
        y: start[1],
        theta: Some(yaw),
    };
    let (name, source) = match (&a.recording, &a.map) {
        (Some(r), _) => (r.display().to_string(), Source::Recording(super::open(r)?)),
        (None, Some(m)) => (
            m.display().to_string(),
            Source::Map {
                grid: pipeline::grid::read_map(m)?,
                frame: "map".into(),
            },
        ),
        (None, None) => bail!("give --recording or --map"),
    };
    let mut plan_cfg = cfg.clone();
    if a.follow == FollowMode::Velocity {
        plan_cfg.inflation_m += a.follow_margin_m;
    }
    let run = match pipeline::run::run(
        &name,
        source,
        &plan_cfg,
        Some(start),
        Some(a.goal),
        a.planning.seed,
    ) {
        Ok(r) => r,
        Err(e @ RunError::Endpoint { which: "start", .. }) => {
            bail!("refusing to move the robot: {e}; check --map-to-world")
        }
        Err(e @ RunError::TooClose { which: "start", .. }) => bail!(
            "refusing to move the robot: {e}; its body may already touch the obstacle, so no \
             motion is sent: move it clear by hand (or check --map-to-world); nothing sent"
        ),
        Err(e) => bail!("{e}; nothing sent"),
    };
    match &run.outcome {
        RunOutcome::Solved(_) => Ok(Ok(run)),
        RunOutcome::NoPath { reason, .. } => {
            eprintln!("no path: {reason}; nothing sent");
            Ok(Err(ExitCode::from(2)))
        }
        RunOutcome::NotAsked => bail!("deploy always asks for a path"),
    }
}

pub fn run(a: &DeployArgs) -> anyhow::Result<ExitCode> {
    let cfg = super::config(&a.planning, |cfg| a.reading.apply(cfg))?;
    if !(a.speed_mps > 0.0 && a.speed_mps.is_finite()) {
        bail!("--speed-mps {}: must be positive", a.speed_mps);
    }
    if !(a.follow_margin_m >= 0.0 && a.follow_margin_m.is_finite()) {
        bail!("--follow-margin-m {}: must be >= 0", a.follow_margin_m);
    }
    let vcfg = VelocityConfig {
        rate_hz: a.rate_hz,
        speed_mps: a.speed_mps,
        priority: a.priority,
        ..Default::default()
    };
    vcfg.check()
        .map_err(|e| anyhow::anyhow!("--rate-hz / --speed-mps: {e}"))?;
    if let Some(addr) = &a.view.view {
        super::outputs::split_addr(addr)?;
    }
    // A dry run from a given pose needs no robot at all.
    if let (true, Some(p)) = (a.dry_run, a.pose) {
        let pose = Pose2 {
            x: p.x,
            y: p.y,
            yaw: p.theta.unwrap_or(0.0),
        };
        let run = match plan_from(a, &cfg, pose)? {
            Ok(r) => r,
            Err(code) => return Ok(code),
        };
        print_legs(a, &run);
        println!("dry run: nothing sent");
        return Ok(ExitCode::SUCCESS);
    }
    let url = a
        .robot
        .clone()
        .ok_or_else(|| anyhow::anyhow!("give --robot ws://HOST:PORT"))?;
    let rt = super::runtime()?;
    rt.block_on(async {
        let log = match &a.log {
            Some(p) => FrameLog::create(p)?,
            None => FrameLog::default(),
        };
        let opts = ConnectOptions { log: log.clone(), ..Default::default() };
        let client = Client::connect(&url, opts.clone()).await?;
        let world_pose = follow::base_pose(&client).await?;
        let run = match plan_from(a, &cfg, world_pose)? {
            Ok(r) => r,
            Err(code) => return Ok(code),
        };
        let (path, legs) = print_legs(a, &run);
        if a.dry_run {
            println!("dry run: nothing sent");
            return Ok(ExitCode::SUCCESS);
        }
        let view = match &a.view.view {
            Some(addr) => Some(LiveView::start(addr, &run).await?),
            None => None,
        };
        // The filter's world: the map at the inflation itself (the path kept the margin).
        let fw = pipeline::run::FilterWorld::new(&run, cfg.inflation_m, &cfg)?;
        let fworld = fw.world(&run);
        let cbf = Cbf {
            filter: pipeline::plan::filter::SafetyFilter::new(
                &fworld,
                pipeline::plan::filter::FilterConfig { v_max: a.speed_mps.max(0.05), ..Default::default() },
            ),
            map_to_world: a.map_to_world,
        };
        let mut from_here = if a.follow == FollowMode::Velocity { path } else { legs };
        from_here[0] = world_pose;
        let progress = crate::cli::progress_bar();
        // The recovery policy (digit_bridge::velocity::follow_with_recovery): a blocked way is
        // waited out (up to 10 s); if it stays blocked, replan from the robot's pose on the same
        // map and barriers, twice at most, then stand and exit 1.
        if let Some(v) = &view {
            v.state(&format!("walking ({:?} following)", a.follow), false);
        }
        let mut steps = Vec::new();
        let mut ticks = 0usize;
        let t_walk = std::time::Instant::now();
        let walk = async {
            match a.follow {
                FollowMode::Velocity => {
                    let replanner = |pose: Pose2, n: u32| {
                        replan(a, &cfg, &run, pose, n).map_err(|e| format!("{e:#}"))
                    };
                    velocity::follow_with_recovery(&client, &from_here, &cbf, &vcfg, replanner, &mut steps, |t| {
                        ticks += 1;
                        if let Some(v) = &view {
                            v.tick(&a.map_to_world, t);
                        }
                        if let Some(pb) = &progress {
                            pb.set_message(format!(
                                "{:.2} m left, {:.2} m/s, {}",
                                t.remaining_m,
                                t.command.v,
                                if t.command.v + 1e-3 < t.reference[0] { "filter braking" } else { "filter idle" }
                            ));
                        }
                    })
                    .await
                }
                FollowMode::Goto => {
                    let fcfg = FollowConfig { speed_mps: a.speed_mps, priority: a.priority, ..Default::default() };
                    follow::follow(&client, &from_here, &fcfg, |p| {
                        if let Some(v) = &view {
                            v.progress(&a.map_to_world, &p);
                        }
                        match &progress {
                            Some(pb) => pb.set_message(format!("waypoint {} of {}, {:.2} m left", p.index, p.count, p.remaining_m)),
                            None => println!("waypoint {} of {}, {:.2} m left", p.index, p.count, p.remaining_m),
                        }
                    })
                    .await
                }
            }
        };
        // Every walk ends within a bound, however slowly the robot answers: three times the
        // path at the walking speed, plus the recovery policy's waits (up to 10 s per blockage,
        // two replans) and the settling goto.
        let length: f64 = from_here.windows(2).map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y)).sum();
        let bound = std::time::Duration::from_secs_f64(3.0 * length / a.speed_mps.max(0.05) + 40.0);
        let end = tokio::select! {
            r = walk => r,
            () = tokio::time::sleep(bound) => {
                let seen = follow::stop(&client).await;
                client.close().await;
                bail!(
                    "the walk took longer than its bound of {:.0} s (3 x {length:.2} m at {} m/s, plus 40 s for recovery): the robot was told to stand{} and left standing",
                    bound.as_secs_f64(),
                    a.speed_mps,
                    if seen { " (seen running)" } else { " (not confirmed within 1 s)" }
                );
            }
            sig = stop_signal() => {
                let seen = follow::stop(&client).await;
                client.close().await;
                bail!(
                    "{sig}: the robot was told to stand{} and left standing",
                    if seen { " (seen running)" } else { " (not confirmed within 1 s)" }
                );
            }
        };
        if let Some(v) = &view {
            match &end {
                Ok(_) => v.state("at the goal", false),
                Err(e) => v.state(&format!("fault: {e}"), true),
            }
        }
        if let Some(path) = &a.report {
            let report = serde_json::json!({
                "mode": format!("{:?}", a.follow).to_lowercase(),
                "outcome": match &end { Ok(_) => "arrived".to_string(), Err(e) => e.to_string() },
                "final_pose": end.as_ref().ok().map(|p| [p.x, p.y, p.yaw]),
                "path_length_m": run.plan().map(|p| p.stats.path_length_m),
                "walk_s": t_walk.elapsed().as_secs_f64(),
                "ticks": ticks,
                "steps": steps,
            });
            std::fs::write(path, serde_json::to_string_pretty(&report)? + "\n")
                .with_context(|| format!("writing {}", path.display()))?;
        }
        if let Some(pb) = &progress {
            pb.finish_and_clear();
        }
        let end = match end {
            Ok(e) => e,
            // A lost link, or a pose stream gone quiet (a half-open link looks like this first):
            // the stand sent on this connection may never have arrived, so stand the robot
            // again over a new one.
            Err(e @ (follow::FollowError::Client(digit_bridge::client::ClientError::Lost)
            | follow::FollowError::StalePose { .. }
            | follow::FollowError::SlowReplies { .. })) => {
                eprintln!("{e}: the link may be dead (each command's own bound stops the robot); reconnecting to stand it");
                drop(client);
                match follow::recover(&url, opts, a.priority).await {
                    Ok(p) => bail!("{e}; reconnected and stood the robot at ({:.2}, {:.2})", p.x, p.y),
                    Err(r) => bail!("{e}, and the robot could not be stood over a new connection: {r}"),
                }
            }
            Err(e) => return Err(e.into()),
        };
        let gw = to_world(&a.map_to_world, [a.goal.x, a.goal.y], 0.0);
        let off = (end.x - gw.x).hypot(end.y - gw.y);
        println!("at the goal: the robot reports ({:.2}, {:.2}) in world, {:.2} m from it", end.x, end.y, off);
        follow::shutdown(client).await;
        Ok(ExitCode::SUCCESS)
    })
}

/// A new path (world frame) from the robot's pose to the goal on the run's map and barriers.
fn replan(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    run: &Run,
    pose: Pose2,
    n: u32,
) -> anyhow::Result<Vec<Pose2>> {
    let (p, yaw) = to_map(&a.map_to_world, pose);
    let world = run.world();
    let seed = a.planning.seed + u64::from(n);
    let goal = [a.goal.x, a.goal.y];
    match pipeline::run::plan_between(&world, p, Some(yaw), goal, a.goal.theta, &cfg.plan, seed)? {
        pipeline::plan::Outcome::Solved(plan) => Ok(plan
            .waypoints
            .iter()
            .map(|s| to_world(&a.map_to_world, s.p(), s.theta))
            .collect()),
        pipeline::plan::Outcome::NoPath { why, stats, .. } => {
            bail!(
                "replanning found no path: {}; the robot stands",
                why.explain(&stats)
            )
        }
        pipeline::plan::Outcome::BadEndpoint { which, why } => {
            bail!("replanning: the {which}: {why}; the robot stands")
        }
    }
}

/// Prints the path's legs in the world frame; the full path and the legs (world frame).
fn print_legs(a: &DeployArgs, run: &Run) -> (Vec<Pose2>, Vec<Pose2>) {
    let Some(planned) = run.plan() else {
        return (vec![], vec![]);
    };
    let world = run.world();
    let w = |s: &State| to_world(&a.map_to_world, s.p(), s.theta);
    let path: Vec<Pose2> = planned.waypoints.iter().map(w).collect();
    let legs: Vec<Pose2> = pipeline::run::legs(&world, planned, 1.0)
        .iter()
        .map(w)
        .collect();
    let (what, shown) = match a.follow {
        FollowMode::Velocity => ("path points to follow", &path),
        FollowMode::Goto => ("waypoints to send", &legs),
    };
    println!(
        "path {:.2} m: {} {what} (world frame):",
        planned.stats.path_length_m,
        shown.len() - 1
    );
    for (k, p) in shown.iter().enumerate().skip(1) {
        println!("  {k}: ({:.3}, {:.3}, {:.3})", p.x, p.y, p.yaw);
    }
    (path, legs)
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

    fn state(&self, text: &str, warning: bool) {
        self.scene.log_state(now_ns(), text, warning);
    }

    fn tick(&self, map_to_world: &Pose, t: &Tick) {
        let ns = now_ns();
        let pose = Pose2 {
            x: t.pose[0],
            y: t.pose[1],
            yaw: t.pose[2],
        };
        let (xy, yaw) = to_map(map_to_world, pose);
        self.scene.log_pose(&self.frame, ns, [xy[0], xy[1], yaw]);
        self.scene.log_command(
            ns,
            t.reference,
            [t.command.v, t.command.omega],
            t.command.min_h,
        );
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
