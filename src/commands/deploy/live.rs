//! `deploy --live`: the walk on the live map of the robot's streams (or a Foxglove server's
//! clouds), its view while it walks, its session recording, its report and exit code.

use super::*;

/// `deploy --live`: the walk on the live map, its report and exit code (0 at the goal; 1 when
/// the walk ended with the robot elsewhere; 2 when no path existed and nothing was sent).
pub(super) fn run_live(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    d: &DeployConfig,
) -> anyhow::Result<ExitCode> {
    let url = robot_url(a)?;
    let record_file = crate::commands::create_file(a.record.as_deref())?;
    let (live, prior_or_ros) = live_config(a, cfg, d)?;
    let host = digit_planner::mapping::stream_host(&url);
    let foxglove = a.foxglove.as_ref().map(|f| FoxgloveLive {
        url: f.clone(),
        topics: a.topics.clone(),
        world_from_frame: d.world_from_map.isometry(),
    });
    let cfg = &match &foxglove {
        Some(_) => cfg.clone(),
        None => digit_planner::mapping::for_digit_streams(cfg),
    };
    let rt = crate::commands::runtime()?;
    rt.block_on(async {
        let mut watch = LiveWatch::bind(a).await?;
        let opts = ConnectOptions {
            log: match &a.log {
                Some(p) => FrameLog::create(p)?,
                None => FrameLog::default(),
            },
            ..Default::default()
        };
        let client = digit_bridge::client::Client::connect(&url, opts).await?;
        let streams = match &foxglove {
            Some(_) => vec![],
            None => digit_planner::mapping::streams_to_map(&client, &a.streams, cfg).await?,
        };
        let frames = match &foxglove {
            Some(f) => Frames::Foxglove(f),
            None => Frames::Digit {
                host: &host,
                streams: &streams,
            },
        };
        let record = live_recorder(a, d, cfg, &url, &streams, record_file)?;
        println!(
            "live deploy to ({:.2}, {:.2}) in {}: mapping {}; the walk starts once the first map holds a path",
            a.goal.x,
            a.goal.y,
            if prior_or_ros {
                "the map's frame"
            } else {
                "world"
            },
            frames.describe()
        );
        let reconnect = UrlConnector {
            url: url.clone(),
            opts: ConnectOptions::default(),
        };
        let sinks = watch.open(record).await?;
        let stop = stop_signal();
        let walk = walk_live(client, &reconnect, frames, cfg, &live, sinks, stop.clone(), |t| {
            watch.tick(t)
        });
        let walked = watch.during(walk).await;
        watch.finish().await;
        print_replans(&walked);
        watch.ended(&walked);
        let goal = Pose2 {
            x: live.goal[0],
            y: live.goal[1],
            yaw: 0.0,
        };
        let walked = deploy::Walk::Velocity {
            walked: Box::new(walked),
            live: Box::new(live),
        };
        let code = conclude(a, &walked, goal);
        let LiveWatch { view, shown, .. } = watch;
        stay_up(view, &walked, code, stop, |s, new| {
            if new {
                shown.show(s)
            }
        })
        .await
    })
}

/// What watches a live walk here: the view (the world thread's snapshots drawn on a thread
/// of their own; the robot's pose and each command as the drive loop sends it) and the
/// progress bar.
struct LiveWatch {
    view: Option<View>,
    shown: crate::commands::view::LiveShown,
    drawing: Option<std::thread::JoinHandle<()>>,
    progress: Option<indicatif::ProgressBar>,
}

impl LiveWatch {
    /// The view's port taken (before anything else is done), if `--view` asked for one.
    async fn bind(a: &DeployArgs) -> anyhow::Result<Self> {
        let view = match &a.view.view {
            Some(addr) => Some(View::bind(addr, "digit-planner deploy --live").await?),
            None => None,
        };
        Ok(LiveWatch {
            view,
            shown: Default::default(),
            drawing: None,
            progress: None,
        })
    }

    /// Serves the view and starts drawing on it; the walk's sinks (with `record`).
    async fn open(&mut self, record: Option<Recorder>) -> anyhow::Result<Sinks> {
        let mut sinks = Sinks { record, view: None };
        if let Some(v) = self.view.as_mut() {
            v.open(Scene::declare_live_walk).await?;
            let (tx, rx) = tokio::sync::watch::channel(None);
            sinks.view = Some(tx);
            let rt = tokio::runtime::Handle::current();
            self.drawing = Some(self.shown.draw(v.shared_scene(), rx, rt));
        }
        self.progress = crate::cli::progress_bar();
        Ok(sinks)
    }

    fn tick(&self, t: &Tick) {
        if let Some(v) = &self.view {
            let (ns, c) = (now_ns(), t.command);
            v.scene()
                .log_pose("world", ns, [t.pose.x, t.pose.y, t.pose.yaw]);
            v.scene()
                .log_command(ns, t.reference, [c.v, c.omega], c.min_h);
        }
        if let Some(pb) = &self.progress {
            pb.set_message(format!(
                "{:.2} m left, {:.2} m/s, map version {}",
                t.remaining_m, t.command.v, t.command.map_version
            ));
        }
    }

    /// Runs `walk`, showing the last snapshot to each client that subscribes meanwhile.
    async fn during<T>(&self, walk: impl std::future::Future<Output = T>) -> T {
        match &self.view {
            Some(v) => {
                let shown = &self.shown;
                v.showing(
                    |s, new| {
                        if new {
                            shown.show(s)
                        }
                    },
                    walk,
                    false,
                )
                .await
            }
            None => walk.await,
        }
    }

    /// After the walk: the drawing's end (the walk's world thread is gone), the progress bar
    /// cleared.
    async fn finish(&mut self) {
        if let Some(d) = self.drawing.take() {
            let _ = tokio::task::spawn_blocking(move || d.join()).await;
        }
        if let Some(pb) = self.progress.take() {
            pb.finish_and_clear();
        }
    }

    /// How the walk ended, on the view.
    fn ended(&self, walked: &digit_planner::deploy::live::LiveWalked) {
        if let Some(v) = &self.view {
            match &walked.end {
                Ok(_) => self.shown.end(v.scene(), "at the goal".into(), false),
                Err(e) => self.shown.end(v.scene(), format!("ended: {e}"), true),
            }
        }
    }
}

/// The live walk's config: the prior (a recording perceived, or a map), the goal in Digit's
/// `world` (with a prior or a Foxglove source it was given in their frame), and whether it was.
fn live_config(
    a: &DeployArgs,
    cfg: &pipeline::Config,
    d: &DeployConfig,
) -> anyhow::Result<(digit_planner::deploy::live::LiveConfig, bool)> {
    // With a prior, the goal is in its frame.
    let prior = match (&a.recording, &a.map) {
        (None, None) => None,
        _ => {
            let (name, source) = source(a)?;
            let grid = match source {
                Source::Recording(r) => pipeline::perception::perceive(r, &name, cfg)?.grid,
                Source::Map { grid, .. } => grid,
            };
            Some(digit_planner::deploy::live::Prior {
                grid,
                world_from_map: d.world_from_map,
            })
        }
    };
    // With a prior or a Foxglove source, the goal is in their frame (--map-to-world places it).
    let goal = Pose2 {
        x: a.goal.x,
        y: a.goal.y,
        yaw: a.goal.theta.unwrap_or(0.0),
    };
    let goal = match (&prior, &a.foxglove) {
        (None, None) => goal,
        _ => d.world_from_map * goal,
    };
    let prior_or_ros = prior.is_some() || a.foxglove.is_some();
    let mut live = digit_planner::deploy::live::LiveConfig::new(
        d.velocity.clone(),
        [goal.x, goal.y],
        a.goal.theta.map(|_| goal.yaw),
    );
    live.prior = prior;
    live.follow_margin_m = d.follow_margin_m;
    live.optimistic_unknown = !a.known_only;
    live.seed = d.seed;
    Ok((live, prior_or_ros))
}

/// The session recording `--record` asked for, its metadata naming the source, the seed, the
/// config, the streams' kinds and the prior.
fn live_recorder(
    a: &DeployArgs,
    d: &DeployConfig,
    cfg: &pipeline::Config,
    url: &str,
    streams: &[digit_bridge::perception::StreamConfig],
    file: Option<std::fs::File>,
) -> anyhow::Result<Option<digit_planner::deploy::live::Recorder>> {
    let Some(f) = file else { return Ok(None) };
    let prior = a
        .recording
        .as_ref()
        .or(a.map.as_ref())
        .map_or("none".to_string(), |p| p.display().to_string());
    let meta = digit_planner::mapping::session_metadata(
        a.foxglove.as_deref().unwrap_or(url),
        d.seed,
        cfg,
        &digit_planner::mapping::stream_kinds(streams),
        &prior,
    );
    Ok(Some(pipeline::live::SessionRecorder::new(
        std::io::BufWriter::new(f),
        meta,
    )?))
}
