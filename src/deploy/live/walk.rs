//! [`walk_live`], in its steps: the checks before anything is sent ([`prepare`]), the world
//! thread ([`start_world`]), the sources' readers ([`read_frames`]), the first map and path
//! ([`first_walkable`]), the drive with what each tick leaves ([`Ticks`]), the stand on every
//! way out ([`stand`]) and the report ([`report`]).
//!
//! Its invariant: motion is sent only by the drive loop, on a path checked on the version in
//! force, and once any was sent the robot is told to stand on every way out (over a new
//! connection when the link is lost).

use super::*;

/// Walks the robot from where it stands to `live.goal` on the map its `frames` make, until it
/// arrives, the walk ends, or `shutdown` completes; the robot stands on every way out.
#[allow(clippy::too_many_arguments)]
pub async fn walk_live(
    client: Client,
    reconnect: &dyn super::super::Connector,
    frames: Frames<'_>,
    cfg: &pipeline::Config,
    live: &LiveConfig,
    sinks: Sinks,
    shutdown: impl std::future::Future<Output = &'static str>,
    mut on_tick: impl FnMut(&Tick),
) -> LiveWalked {
    let started = Instant::now();
    let mut walked = LiveWalked::new(&frames, cfg);
    super::super::warn_if_avoidance_off(&live.velocity.mobility);
    let (pose, cfg) = match prepare(&client, &frames, cfg, live).await {
        Ok(p) => p,
        Err(e) => return refused(walked, e, client).await,
    };
    let shared = Arc::new(Mutex::new(Shared::default()));
    let queue = FrameQueue::new(mapping::QUEUE_BYTES);
    let stop_world = Arc::new(AtomicBool::new(false));
    let recording = sinks.record.is_some();
    let job = WorldJob {
        queue: queue.clone(),
        shared: shared.clone(),
        wc: world_config(&cfg, live),
        cfg: cfg.clone(),
        live: live.clone(),
        record: sinks.record,
        view: sinks.view,
        shown: Default::default(),
        stop: stop_world.clone(),
        started,
    };
    let world = match start_world(job, matches!(frames, Frames::Fixed)) {
        Ok(w) => w,
        Err(e) => return refused(walked, e, client).await,
    };
    let (stop_tx, stop_rx) = watch::channel(false);
    let (reading, health) = read_frames(&frames, &client, &queue, &shared, &cfg, &stop_rx);
    let side = LiveSide::new(shared.clone(), health, live, cfg.grid.robot_radius_m);
    let filter = LiveFilter::new(shared.clone(), live.velocity.speed_mps);
    let mut ticks = Ticks::new(&shared, recording, live.velocity.speed_mps, started);
    let mut stats = FollowStats::default();
    let mut first_length = None;
    let walk = async {
        let path = first_walkable(&shared, &frames, pose, live, &cfg, started).await?;
        first_length = Some(super::super::path_length_m(&path));
        follow_velocity_live(
            &client,
            &path,
            &filter,
            &live.velocity,
            Some(&side),
            &mut stats,
            &mut |t: &Tick| {
                ticks.take(t);
                on_tick(t);
            },
        )
        .await
        .map_err(LiveError::Follow)
    };
    let (end, results) = until_ended(&client, walk, reading, shutdown, stop_tx).await;
    stop_world.store(true, Ordering::Relaxed);
    let done = join_world(world).await;
    let moved = ticks.n > 0;
    walked.end = stand(end, moved, client, reconnect, live).await;
    (walked.moved, walked.stats, walked.path_length_m) = (moved, stats, first_length);
    let sh = std::mem::take(
        &mut *shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner),
    );
    report(&mut walked, sh, ticks.into_parts(), live, done, results);
    walked.walk_s = started.elapsed().as_secs_f64();
    walked
}

/// A walk that ends before the robot was sent anything: `e`, the link closed.
async fn refused(mut walked: LiveWalked, e: LiveError, client: Client) -> LiveWalked {
    walked.end = Err(e);
    client.close().await;
    walked
}

/// What the world thread left, once it has stopped (none when there was none, or it
/// panicked).
async fn join_world(world: Option<std::thread::JoinHandle<WorldDone>>) -> Option<WorldDone> {
    let w = world?;
    tokio::task::spawn_blocking(move || w.join().ok())
        .await
        .ok()
        .flatten()
}

/// Runs `walk` while `reading` reads, until the walk ends or `shutdown` completes (the robot
/// told to stand); then stops the sources (`stop`: perception-stream-stop) and waits for
/// their reading's end. How the walk ended, and the reading's.
async fn until_ended(
    client: &Client,
    walk: impl std::future::Future<Output = Result<Pose2, LiveError>>,
    mut reading: Reading<'_>,
    shutdown: impl std::future::Future<Output = &'static str>,
    stop: watch::Sender<bool>,
) -> (Result<Pose2, LiveError>, Ended) {
    let mut results: Option<Ended> = None;
    tokio::pin!(walk);
    tokio::pin!(shutdown);
    let end = loop {
        tokio::select! {
            r = &mut walk => break r,
            r = &mut reading, if results.is_none() => results = Some(r),
            signal = &mut shutdown => {
                follow::stop(client).await;
                break Err(LiveError::Shutdown { signal });
            }
        }
    };
    let _ = stop.send(true);
    let results = match results {
        Some(r) => r,
        None => reading.await,
    };
    (end, results)
}

impl LiveWalked {
    /// A walk on `frames` that has not begun.
    fn new(frames: &Frames<'_>, cfg: &pipeline::Config) -> Self {
        LiveWalked {
            source: if matches!(frames, Frames::Fixed) {
                "fixed"
            } else {
                "live"
            },
            path_length_m: None,
            end: Err(LiveError::NoPath(String::new())),
            moved: false,
            ticks: 0,
            walk_s: 0.0,
            replans: vec![],
            quiet_retries: 0,
            stamped_ahead: 0,
            stamped_still: 0,
            updates: vec![],
            interventions: vec![],
            obstacle_to_command_ms: vec![],
            late_ticks: 0,
            streams: vec![],
            foxglove: None,
            map: LiveMap::new(cfg),
            record_error: None,
            stats: FollowStats::default(),
            last_seen: None,
        }
    }
}

/// The checks before the world starts, each refused with nothing sent: Digit's streams need a
/// near-field depth stream or a prior; a fixed map needs its prior; the robot's pose; the map's
/// area (the box around the start and the goal, grown) within the live map's extent (a fixed
/// map is its own area). The pose, and the config with the area.
async fn prepare(
    client: &Client,
    frames: &Frames<'_>,
    cfg: &pipeline::Config,
    live: &LiveConfig,
) -> Result<(Pose2, pipeline::Config), LiveError> {
    // Digit's streams are known by name; a Foxglove server's clouds by their first frames.
    if let Frames::Digit { streams, .. } = frames
        && live.prior.is_none()
        && !streams
            .iter()
            .any(|s| mapping::kind_of(&s.name) == SensorKind::Depth)
    {
        return Err(LiveError::NoNearField(frames.describe()));
    }
    let fixed = matches!(frames, Frames::Fixed);
    if fixed && live.prior.is_none() {
        return Err(LiveError::NoMap {
            secs: 0.0,
            streams: "no stream and no prior map".into(),
        });
    }
    let pose = follow::base_pose(client).await?;
    let m = live.area_margin_m;
    let side_m = (pose.x - live.goal[0])
        .abs()
        .max((pose.y - live.goal[1]).abs())
        + 2.0 * m;
    if !fixed && side_m > cfg.grid.live_extent_m {
        return Err(LiveError::BeyondExtent {
            x: live.goal[0],
            y: live.goal[1],
            dist_m: (pose.x - live.goal[0]).hypot(pose.y - live.goal[1]),
            side_m,
            extent_m: cfg.grid.live_extent_m,
        });
    }
    let mut cfg = cfg.clone();
    let res = cfg.grid.resolution_m;
    let snap = |v: f64| (v / res).floor() * res;
    cfg.grid.extents = Some([
        [
            snap(pose.x.min(live.goal[0]) - m),
            snap(pose.y.min(live.goal[1]) - m),
        ],
        [
            snap(pose.x.max(live.goal[0]) + m),
            snap(pose.y.max(live.goal[1]) + m),
        ],
    ]);
    Ok((pose, cfg))
}

/// The world thread for a live map; for a fixed map its one version, made here, and no
/// thread (nothing changes it, so nothing replans; the drive loop's policies stand).
fn start_world(
    job: WorldJob,
    fixed: bool,
) -> Result<Option<std::thread::JoinHandle<WorldDone>>, LiveError> {
    if fixed {
        if let Some(p) = &job.live.prior {
            job.update(p.in_world(), vec![], Default::default(), 0, Instant::now());
        }
        return Ok(None);
    }
    let rt = tokio::runtime::Handle::current();
    std::thread::Builder::new()
        .name("live-world".into())
        .spawn(move || job.run(rt))
        .map(Some)
        .map_err(|e| LiveError::Follow(FollowError::Live(format!("the world thread: {e}"))))
}

/// A source's reading, until `stop`: into `queue`, with each source's health named.
type Reading<'a> = std::pin::Pin<Box<dyn std::future::Future<Output = Ended> + Send + 'a>>;

/// Reads `frames` into `queue` until `stop` (nothing for a fixed map): each of Digit's
/// streams on its own, or a Foxglove server's clouds; what the first path waits for is set in
/// `shared`. The reading and each source's health.
fn read_frames<'a>(
    frames: &Frames<'a>,
    client: &'a Client,
    queue: &'a Arc<FrameQueue>,
    shared: &Arc<Mutex<Shared>>,
    cfg: &'a pipeline::Config,
    stop: &watch::Receiver<bool>,
) -> (Reading<'a>, Vec<(String, watch::Receiver<Health>)>) {
    let mut health = Vec::new();
    let lock = || {
        shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    };
    let reading: Reading<'a> = match *frames {
        Frames::Digit { host, streams } => {
            lock().expected = streams.iter().map(|s| s.name.clone()).collect();
            let runs: Vec<_> = streams
                .iter()
                .map(|s| {
                    let (tx, rx) = watch::channel(Health::Starting);
                    health.push((format!("stream {}", s.name), rx));
                    let mut stop = stop.clone();
                    async move {
                        let r = digit_bridge::perception::stream::run(
                            client,
                            host,
                            s,
                            queue,
                            &tx,
                            async move {
                                let _ = stop.wait_for(|v| *v).await;
                            },
                        )
                        .await;
                        (s.name.clone(), r)
                    }
                })
                .collect();
            Box::pin(async move { Ended::Digit(join_all(runs).await) })
        }
        Frames::Fixed => {
            let mut stop = stop.clone();
            Box::pin(async move {
                let _ = stop.wait_for(|v| *v).await;
                Ended::Fixed
            })
        }
        Frames::Foxglove(src) => {
            lock().expected = src.topics.iter().cloned().collect();
            let (tx, rx) = watch::channel(Health::Starting);
            health.push((format!("the Foxglove server {}", src.url), rx));
            let (stop, shared) = (stop.clone(), shared.clone());
            Box::pin(async move {
                // Every cloud topic that comes is waited for by the first path; its kind
                // is known once its first cloud is ready.
                let seen = |topic: &str, kind: Option<SensorKind>| {
                    let mut sh = shared
                        .lock()
                        .unwrap_or_else(std::sync::PoisonError::into_inner);
                    match kind {
                        None if !sh.expected.contains(topic) => {
                            sh.expected.insert(topic.to_string());
                        }
                        Some(k) if !sh.kinds.contains_key(topic) => {
                            sh.kinds.insert(topic.to_string(), k);
                        }
                        _ => {}
                    }
                };
                let figures =
                    crate::ros_live::stream_foxglove(src, cfg, queue, seen, &tx, stop).await;
                Ended::Foxglove(Box::new(figures))
            })
        }
    };
    (reading, health)
}

/// The first map (within 5 s), then, once every stream expected has given a frame (or 3 s
/// from `started` have passed), the newest version's checks (a Foxglove source needs a depth
/// cloud without a prior; the start and the goal clear of what it knows occupied, as replay
/// words it, a goal in unknown space allowed; Digit's own avoidance) and the first path on
/// it, set in `shared` with the walk's bound.
async fn first_walkable(
    shared: &Mutex<Shared>,
    frames: &Frames<'_>,
    pose: Pose2,
    live: &LiveConfig,
    cfg: &pipeline::Config,
    started: Instant,
) -> Result<Vec<Pose2>, LiveError> {
    let fixed = matches!(frames, Frames::Fixed);
    let first = tokio::time::timeout(Duration::from_secs(5), async {
        loop {
            if let Some(v) = shared.lock().ok().and_then(|s| s.version.clone()) {
                return v;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    })
    .await;
    let Ok(mut v) = first else {
        return Err(LiveError::NoMap {
            secs: 5.0,
            streams: frames.describe(),
        });
    };
    let all_seen = || {
        shared.lock().ok().is_none_or(|s| {
            s.expected.iter().all(|e| s.seen.contains(e)) && (fixed || !s.seen.is_empty())
        })
    };
    while !all_seen() && started.elapsed() < Duration::from_secs(3) {
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    if let Some(newer) = shared.lock().ok().and_then(|s| s.version.clone()) {
        v = newer;
    }
    if let Frames::Foxglove(_) = frames
        && live.prior.is_none()
    {
        let kinds = shared.lock().map(|s| s.kinds.clone()).unwrap_or_default();
        if !kinds.values().any(|k| *k == SensorKind::Depth) {
            let topics: Vec<String> = kinds.iter().map(|(t, k)| format!("{t} ({k:?})")).collect();
            return Err(LiveError::NoNearField(format!(
                "{}: {}",
                frames.describe(),
                topics.join(", ")
            )));
        }
    }
    endpoints_clear(
        &v.filter.grid,
        [pose.x, pose.y],
        live.goal,
        cfg.grid.robot_radius_m,
    )?;
    super::super::avoidance_preflight(
        &v.filter.grid,
        live.goal,
        cfg.grid.robot_radius_m,
        &live.velocity.mobility,
    )?;
    let (path, planned_on) = first_path(&v, pose, live, cfg)?;
    {
        let mut sh = shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        let first = deadline(&path, live.velocity.speed_mps, None);
        sh.cap = Some(first + first.saturating_duration_since(Instant::now()));
        sh.deadline = Some(first);
        sh.path = path.clone();
        sh.planned_on = planned_on;
        sh.pose = Some(pose);
    }
    tracing::info!(
        "path of {} points on map version {}: walking",
        path.len(),
        v.number
    );
    Ok(path)
}

/// What the drive loop's ticks leave: their count, the last pose seen, when each command was
/// sent (s since the walk began) with its map version, the filter's interventions, and with a
/// recording the pose and command events.
struct Ticks<'a> {
    shared: &'a Mutex<Shared>,
    recording: bool,
    speed_mps: f64,
    started: Instant,
    n: usize,
    last_seen: Option<(Pose2, Instant)>,
    sent: Vec<(f64, u64)>,
    interventions: Vec<Intervention>,
}

/// [`Ticks`] once the walk is over.
struct Ticked {
    n: usize,
    last_seen: Option<(Pose2, Instant)>,
    sent: Vec<(f64, u64)>,
    interventions: Vec<Intervention>,
}

impl<'a> Ticks<'a> {
    fn new(shared: &'a Mutex<Shared>, recording: bool, speed_mps: f64, started: Instant) -> Self {
        Ticks {
            shared,
            recording,
            speed_mps,
            started,
            n: 0,
            last_seen: None,
            sent: vec![],
            interventions: vec![],
        }
    }

    fn take(&mut self, t: &Tick) {
        self.n += 1;
        self.last_seen = Some((t.pose, Instant::now()));
        let c = t.command;
        self.sent
            .push((self.started.elapsed().as_secs_f64(), c.map_version));
        if self.recording {
            let now = std::time::Instant::now();
            let mut sh = self
                .shared
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            sh.events.push(Event {
                at: now,
                topic: "/deploy/pose",
                value: serde_json::json!({
                    "x": t.pose.x, "y": t.pose.y, "yaw": t.pose.yaw, "age_s": t.pose_age_s,
                }),
            });
            sh.events.push(Event {
                at: now,
                topic: "/deploy/command",
                value: serde_json::json!({
                    "v": c.v, "omega": c.omega,
                    "v_ref": t.reference[0], "omega_ref": t.reference[1],
                    "map_version": c.map_version, "min_h": c.min_h,
                }),
            });
        }
        if c.v + 1e-3 < t.reference[0].min(self.speed_mps)
            || (c.omega - t.reference[1]).abs() > 1e-3
        {
            self.interventions.push(Intervention {
                t_s: t.t_s,
                reference: t.reference,
                command: [c.v, c.omega],
                map_version: c.map_version,
            });
        }
    }

    fn into_parts(self) -> Ticked {
        Ticked {
            n: self.n,
            last_seen: self.last_seen,
            sent: self.sent,
            interventions: self.interventions,
        }
    }
}

/// The robot stood on every way out once motion was sent (`moved`): at the goal, as the
/// follower leaves it; a lost link over a new connection, as offline; any other end again
/// (the follower stood it on its way out). Nothing was sent (no map, no path, a refused
/// goal): nothing to stand.
async fn stand(
    end: Result<Pose2, LiveError>,
    moved: bool,
    client: Client,
    reconnect: &dyn super::super::Connector,
    live: &LiveConfig,
) -> Result<Pose2, LiveError> {
    match end {
        Ok(p) => {
            follow::shutdown(client).await;
            Ok(p)
        }
        Err(LiveError::Follow(fault)) if moved && super::super::link_fault(&fault) => {
            drop(client);
            let stood =
                super::super::stand_over_new_link(reconnect, live.velocity.priority, fault).await;
            Err(LiveError::Link(Box::new(stood)))
        }
        Err(e) if moved => {
            follow::stop(&client).await;
            client.close().await;
            Err(e)
        }
        Err(e) => {
            client.close().await;
            Err(e)
        }
    }
}

/// The walk's figures into `walked`: late ticks, obstacle to command, the replans and
/// updates, the streams' reports and the map from the world thread (`done`).
fn report(
    walked: &mut LiveWalked,
    sh: Shared,
    ticks: Ticked,
    live: &LiveConfig,
    done: Option<WorldDone>,
    results: Ended,
) {
    let period = 1.0 / live.velocity.rate_hz;
    let sent = &ticks.sent;
    walked.late_ticks = sent
        .windows(2)
        .filter(|w| {
            let gap = w[1].0 - w[0].0;
            // A gap of several periods is a hold (no command sent), not a late one.
            gap > period + 0.02 && gap < 2.5 * period
        })
        .count();
    walked.obstacle_to_command_ms = sh
        .replans
        .iter()
        .filter(|r| r.failed.is_none() && !r.reason.starts_with("retry"))
        .filter_map(|r| {
            let u = sh.updates.iter().find(|u| u.version == r.map_version)?;
            let received = u.t_s - u.latency_ms / 1e3;
            let first = sent.iter().find(|(_, v)| *v >= r.map_version)?;
            tracing::debug!(
                "replan on version {}: frames received at {received:.3} s, version published at {:.3} s, replanned by {:.3} s, first command at {:.3} s",
                r.map_version, u.t_s, r.t_s, first.0
            );
            Some((first.0 - received) * 1e3)
        })
        .collect();
    walked.replans = sh.replans;
    walked.quiet_retries = sh.quiet_retries;
    walked.stamped_ahead = sh.stamped_ahead;
    walked.stamped_still = sh.stamped_still;
    walked.updates = sh.updates;
    walked.interventions = ticks.interventions;
    walked.ticks = ticks.n;
    walked.last_seen = ticks
        .last_seen
        .map(|(p, at)| (p, at.elapsed().as_secs_f64()));
    let Some(done) = done else { return };
    walked.record_error = done.record_error;
    if let Some(r) = done.record
        && let Err(e) = r.finish()
    {
        walked.record_error.get_or_insert(e.to_string());
    }
    let latencies = |name: &str| done.mapped.get(name).cloned().unwrap_or_default();
    walked.streams = match results {
        Ended::Digit(runs) => runs
            .into_iter()
            .map(|(name, r)| StreamReport::of_stream(latencies(&name), name, r))
            .collect(),
        Ended::Fixed => vec![],
        Ended::Foxglove(figures) => {
            let reports = figures
                .topics
                .iter()
                .map(|(topic, (_, kind))| {
                    let error = figures.error.clone();
                    StreamReport::new(latencies(topic), topic.clone(), *kind, None, error)
                })
                .collect();
            walked.foxglove = Some(*figures);
            reports
        }
    };
    walked.map = done.map;
}
