//! `deploy`: plan from the robot's pose and walk it to the goal.

use std::cell::{Cell, RefCell};
use std::process::ExitCode;

use anyhow::{Context, bail};
use digit_bridge::client::{ConnectOptions, FrameLog};
use digit_bridge::follow::Progress;
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::{Tick, VelocityConfig};
use digit_planner::deploy::live::{Frames, Recorder, Sinks, walk_live};
use digit_planner::deploy::{
    self, DeployConfig, DeployPlan, Follow, Observer, Planned, UrlConnector, WorldFromMap,
};
use digit_planner::ros_live::FoxgloveLive;
use pipeline::render::Scene;
use pipeline::run::{Run, Source};

use super::view::{View, now_ns};
use crate::cli::{DeployArgs, FollowMode};

mod live;
use live::run_live;

/// A process's stop: resolves with the signal's name on SIGINT, SIGTERM or SIGHUP (a closed
/// SSH session), for every clone; a signal that comes while nothing polls it (between a walk
/// and its view) is kept, not lost.
pub(super) type Stop =
    futures_util::future::Shared<futures_util::future::BoxFuture<'static, &'static str>>;

/// The process's [`Stop`], listening from this call on (within a runtime).
pub(super) fn stop_signal() -> Stop {
    use futures_util::FutureExt;
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        if let (Ok(mut int), Ok(mut term), Ok(mut hup)) = (
            signal(SignalKind::interrupt()),
            signal(SignalKind::terminate()),
            signal(SignalKind::hangup()),
        ) {
            return async move {
                tokio::select! {
                    _ = int.recv() => "SIGINT",
                    _ = term.recv() => "SIGTERM",
                    _ = hup.recv() => "SIGHUP",
                }
            }
            .boxed()
            .shared();
        }
    }
    async {
        let _ = tokio::signal::ctrl_c().await;
        "SIGINT"
    }
    .boxed()
    .shared()
}

/// The deploy's settings from the command line, checked.
fn deploy_config(a: &DeployArgs, cfg: &pipeline::Config) -> anyhow::Result<DeployConfig> {
    let d = DeployConfig {
        follow: match a.follow {
            FollowMode::Velocity => Follow::Velocity,
            FollowMode::Goto => Follow::Goto,
        },
        velocity: VelocityConfig {
            rate_hz: a.rate_hz,
            speed_mps: a.speed_mps,
            priority: a.priority,
            mobility: deploy::mobility(cfg),
            ..Default::default()
        },
        follow_margin_m: a.follow_margin_m,
        world_from_map: WorldFromMap {
            x: a.map_to_world.x,
            y: a.map_to_world.y,
            theta: a.map_to_world.theta.unwrap_or(0.0),
        },
        goal: a.goal,
        seed: a.planning.seed,
    };
    d.check(&cfg.robot)?;
    Ok(d)
}

/// The map to plan on: the recording or the map_server map, with its name.
fn source(a: &DeployArgs) -> anyhow::Result<(String, Source<std::io::BufReader<std::fs::File>>)> {
    match (&a.recording, &a.map) {
        (Some(r), _) => Ok((r.display().to_string(), Source::Recording(super::open(r)?))),
        (None, Some(m)) => Ok((
            m.display().to_string(),
            Source::Map {
                grid: pipeline::grid::read_map(m)?,
                frame: "map".into(),
            },
        )),
        (None, None) => bail!("give --recording or --map"),
    }
}

/// Plans from `pose` (world frame): the plan, or the exit code when there is none.
fn plan(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    d: &DeployConfig,
    pose: Pose2,
) -> anyhow::Result<Result<DeployPlan, ExitCode>> {
    say_pose(d, pose);
    let (name, source) = source(a)?;
    match deploy::plan_from(&name, source, cfg, d, pose)? {
        Planned::Path(p) => Ok(Ok(*p)),
        Planned::NoPath { reason } => {
            eprintln!("no path: {reason}; nothing sent");
            Ok(Err(ExitCode::from(2)))
        }
    }
}

fn say_pose(d: &DeployConfig, pose: Pose2) {
    let m = d.world_from_map.to_map(pose);
    println!(
        "robot at ({:.2}, {:.2}, {:.2}) in world = ({:.2}, {:.2}, {:.2}) in map",
        pose.x, pose.y, pose.yaw, m.x, m.y, m.yaw
    );
}

pub fn run(a: &DeployArgs) -> anyhow::Result<ExitCode> {
    let cfg = super::config(&a.planning, |cfg| a.reading.apply(cfg))?;
    let d = deploy_config(a, &cfg)?;
    // Every output path before anything is planned or sent: a report that cannot be written
    // is found now, not after the walk.
    for (option, path) in [
        ("--report", &a.report),
        ("--log", &a.log),
        ("--record", &a.record),
    ] {
        if let Some(p) = path {
            super::check_output_file(p).context(option)?;
        }
    }
    if a.live {
        return run_live(a, &cfg, &d);
    }
    let rt = super::runtime()?;
    let view = match &a.view.view {
        Some(addr) => Some(rt.block_on(View::bind(addr, "digit-planner deploy"))?),
        None => None,
    };
    // A dry run from a given pose needs no robot at all.
    if let (true, Some(p)) = (a.dry_run, a.pose) {
        let pose = Pose2 {
            x: p.x,
            y: p.y,
            yaw: p.theta.unwrap_or(0.0),
        };
        let plan = match plan(a, &cfg, &d, pose)? {
            Ok(p) => p,
            Err(code) => return Ok(code),
        };
        print_legs(&d, &plan);
        println!("dry run: nothing sent");
        if let Some(view) = view {
            let shown = Shown::new(&plan.run, d.world_from_map);
            rt.block_on(view.serve_until_ctrl_c(|s, new| shown.show(s, new)))?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    let url = robot_url(a)?;
    rt.block_on(walk_offline(a, &cfg, &d, view, url))
}

/// Connects, plans from the robot's pose and walks it (or, with `--dry-run`, prints what would
/// be sent); the report, the arrival line and the view after the walk.
async fn walk_offline(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    d: &DeployConfig,
    mut view: Option<View>,
    url: String,
) -> anyhow::Result<ExitCode> {
    let log = match &a.log {
        Some(p) => FrameLog::create(p)?,
        None => FrameLog::default(),
    };
    let connector = UrlConnector {
        url,
        opts: ConnectOptions {
            log,
            ..Default::default()
        },
    };
    let stop = stop_signal();
    let client = deploy::Connector::connect(&connector).await?;
    let pose = digit_bridge::follow::base_pose(&client).await?;
    let plan = match plan(a, cfg, d, pose)? {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    print_legs(d, &plan);
    let shown = Shown::new(&plan.run, d.world_from_map);
    if a.dry_run {
        client.close().await;
        println!("dry run: nothing sent");
        if let Some(view) = view {
            view.serve_until_ctrl_c(|s, new| shown.show(s, new)).await?;
        }
        return Ok(ExitCode::SUCCESS);
    }
    if let Some(v) = view.as_mut() {
        v.open(|s| {
            shown.show(s, false);
            shown.pose(s, pose);
            s.declare_deploy(d.follow == Follow::Velocity);
        })
        .await?;
    }
    let mut watch = Watch {
        view: view.as_ref().map(|v| (v.scene(), &shown)),
        progress: crate::cli::progress_bar(),
        waypoint: None,
    };
    let walk = deploy::walk(
        client,
        &connector,
        &plan,
        pose,
        cfg,
        d,
        stop.clone(),
        &mut watch,
    );
    let walked = match &view {
        Some(v) => v.showing(|s, new| shown.show(s, new), walk, false).await,
        None => walk.await,
    };
    if let Some(pb) = &watch.progress {
        pb.finish_and_clear();
    }
    if let deploy::Walk::Velocity { walked, .. } = &walked {
        print_replans(walked);
    }
    let code = conclude(a, &walked, d.world_from_map * goal_in(a));
    stay_up(view, &walked, code, stop, |s, new| shown.show(s, new)).await
}

/// The goal as given (its frame's), heading 0 when none was.
fn goal_in(a: &DeployArgs) -> Pose2 {
    Pose2 {
        x: a.goal.x,
        y: a.goal.y,
        yaw: a.goal.theta.unwrap_or(0.0),
    }
}

/// After a walk (either source): the report, the arrival line, what ended it; the exit code.
fn conclude(a: &DeployArgs, walked: &deploy::Walk, goal: Pose2) -> anyhow::Result<ExitCode> {
    if let Some(path) = &a.report {
        std::fs::write(path, serde_json::to_string_pretty(&walked.report())? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(p) = walked.arrived() {
        println!(
            "at the goal: the robot reports ({:.2}, {:.2}) in world, {:.2} m from it",
            p.x,
            p.y,
            (p.x - goal.x).hypot(p.y - goal.y)
        );
    }
    let (code, said) = walked.exit();
    if let Some(said) = said {
        eprintln!("{said}");
    }
    Ok(ExitCode::from(code))
}

/// Prints what will be walked, in the world frame.
fn print_legs(d: &DeployConfig, plan: &DeployPlan) {
    let Some(planned) = plan.run.plan() else {
        return;
    };
    let (what, shown) = match d.follow {
        Follow::Velocity => ("path points to follow", &plan.path),
        Follow::Goto => ("waypoints to send", &plan.legs),
    };
    println!(
        "path {:.2} m: {} {what} (world frame):",
        planned.stats.path_length_m,
        shown.len() - 1
    );
    for (k, p) in shown.iter().enumerate().skip(1) {
        println!("  {k}: ({:.3}, {:.3}, {:.3})", p.x, p.y, p.yaw);
    }
}

/// What watches the walk here: the live view and the progress bar (or a line per waypoint).
struct Watch<'a> {
    view: Option<(&'a Scene, &'a Shown<'a>)>,
    progress: Option<indicatif::ProgressBar>,
    /// The waypoint last printed (a line each, when there is no progress bar).
    waypoint: Option<usize>,
}

impl Observer for Watch<'_> {
    fn state(&mut self, text: &str, warning: bool) {
        if let Some((scene, shown)) = self.view {
            shown.state(scene, text, warning);
        }
    }

    fn tick(&mut self, t: &Tick) {
        if let Some((scene, shown)) = self.view {
            let ns = shown.pose(scene, t.pose);
            scene.log_command(
                ns,
                t.reference,
                [t.command.v, t.command.omega],
                t.command.min_h,
            );
        }
        if let Some(pb) = &self.progress {
            pb.set_message(format!(
                "{:.2} m left, {:.2} m/s, {}",
                t.remaining_m,
                t.command.v,
                if t.command.v + 1e-3 < t.reference[0] {
                    "filter braking"
                } else {
                    "filter idle"
                }
            ));
        }
    }

    fn waypoint(&mut self, p: &Progress) {
        let line = format!(
            "waypoint {} of {}, {:.2} m left",
            p.index, p.count, p.remaining_m
        );
        let new = self.waypoint != Some(p.index);
        self.waypoint = Some(p.index);
        if let Some((scene, shown)) = self.view {
            shown.pose(scene, p.pose);
            if new {
                shown.state(scene, &line, false);
            }
        }
        match &self.progress {
            Some(pb) => pb.set_message(line),
            None if new => println!("{line}"),
            None => {}
        }
    }
}

/// What `deploy --view` shows: the plan's scene with the path as last (re)planned, and the
/// robot's last pose and the deploy's last state (logged again for a client that connects late).
struct Shown<'a> {
    run: &'a Run,
    world_from_map: WorldFromMap,
    /// The robot's last pose in the planning frame.
    pose: Cell<Option<[f64; 3]>>,
    /// The last state change, and whether it was a fault.
    state: RefCell<Option<(String, bool)>>,
}

impl<'a> Shown<'a> {
    fn new(run: &'a Run, world_from_map: WorldFromMap) -> Self {
        Shown {
            run,
            world_from_map,
            pose: Cell::default(),
            state: RefCell::default(),
        }
    }

    /// Logs the robot's pose (world frame) in the planning frame; the stamp it used.
    fn pose(&self, scene: &Scene, pose_in_world: Pose2) -> u64 {
        let ns = now_ns();
        let m = self.world_from_map.to_map(pose_in_world);
        let p = [m.x, m.y, m.yaw];
        self.pose.set(Some(p));
        scene.log_pose(&self.run.frame, ns, p);
        ns
    }

    fn state(&self, scene: &Scene, text: &str, warning: bool) {
        *self.state.borrow_mut() = Some((text.to_string(), warning));
        scene.log_state(now_ns(), text, warning);
    }

    /// The scene and the robot's last pose; the last state too for a client that just
    /// subscribed (`subscribed`; the state is a log, not repeated every second).
    fn show(&self, scene: &Scene, subscribed: bool) {
        let ns = now_ns();
        super::outputs::log_scene(scene, self.run, ns, None);
        if let Some(p) = self.pose.get() {
            scene.log_pose(&self.run.frame, ns, p);
        }
        if subscribed && let Some((text, warning)) = &*self.state.borrow() {
            scene.log_state(ns, text, *warning);
        }
    }
}

/// After a walk, the view (if any) stays up with what it last showed until a signal, unless a
/// signal already ended the walk. (The walk's signal handlers replaced the default action of
/// SIGTERM and SIGHUP for good, so they end the view too.) The walk's exit code.
async fn stay_up(
    view: Option<View>,
    walked: &deploy::Walk,
    code: anyhow::Result<ExitCode>,
    stop: Stop,
    show: impl Fn(&Scene, bool),
) -> anyhow::Result<ExitCode> {
    match view {
        Some(v) if !walked.signalled() => {
            let code = code.unwrap_or_else(|e| {
                eprintln!("error: {e}");
                ExitCode::from(1)
            });
            v.serve_until(show, stop).await?;
            Ok(code)
        }
        _ => code,
    }
}

/// Each replan of a live walk on the console, and a recording that stopped.
fn print_replans(walked: &digit_planner::deploy::live::LiveWalked) {
    for r in &walked.replans {
        println!(
            "  replan at {:.1} s on map version {}: {} ({:.1} ms){}",
            r.t_s,
            r.map_version,
            r.reason,
            r.planning_ms,
            r.failed
                .as_ref()
                .map_or(String::new(), |f| format!("; no path: {f}"))
        );
    }
    if let Some(e) = &walked.record_error {
        eprintln!("warning: the recording stopped: {e}");
    }
}

/// `--robot`, which every deploy but a dry run from a given pose needs.
fn robot_url(a: &DeployArgs) -> anyhow::Result<String> {
    a.robot
        .clone()
        .ok_or_else(|| anyhow::anyhow!("give --robot ws://HOST:PORT"))
}
