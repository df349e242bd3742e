//! The world thread: every frame into the live map; after each batch a new version of the
//! worlds; the remaining path checked exactly on it and replanned from the robot's pose when an
//! obstacle touches it, or the way marked closed. Invariant: a path handed to the drive loop
//! was verified on the version it names.

use super::*;

pub(super) fn to_pose(s: &State) -> Pose2 {
    Pose2 {
        x: s.x,
        y: s.y,
        yaw: s.theta,
    }
}

/// The robot's place on `path` (the nearest of the next few segments, never going back) and
/// the path left from there.
pub(super) fn remaining(path: &[Pose2], seg: &mut usize, p: [f64; 2]) -> Vec<[f64; 2]> {
    if path.len() < 2 {
        return vec![];
    }
    let n = path.len();
    let mut best = (f64::INFINITY, *seg, 0.0);
    for k in *seg..(*seg + 6).min(n - 1) {
        let (d, s) = digit_bridge::protocol::segment_distance(p, path[k], path[k + 1]);
        if d < best.0 {
            best = (d, k, s);
        }
    }
    *seg = best.1;
    let (a, b) = (path[best.1], path[best.1 + 1]);
    let on = [a.x + best.2 * (b.x - a.x), a.y + best.2 * (b.y - a.y)];
    let mut out = vec![on];
    out.extend(path[best.1 + 1..].iter().map(|q| [q.x, q.y]));
    out
}

/// Of the `movers` (cell centres) within `MOVER_ON_PATH_M` of the path `left` (from the robot
/// on), the first along it: what the robot waits for and looks at. A mover whose nearest point
/// on the path is where the path begins lies beside or behind the robot (a wall's cell taken
/// for a mover, a person passing behind): it closes nothing ahead, and looking at it would
/// turn the robot's cameras away from the way.
pub(super) fn first_mover_ahead(
    left: &[[f64; 2]],
    movers: impl Iterator<Item = [f64; 2]>,
) -> Option<[f64; 2]> {
    let at = |q: [f64; 2]| Pose2 {
        x: q[0],
        y: q[1],
        yaw: 0.0,
    };
    let mut best: Option<([f64; 2], f64)> = None;
    for p in movers {
        // The nearest point on the path: its distance, how far along the path it lies.
        let mut near = (f64::INFINITY, 0.0);
        let mut along = 0.0;
        for s in left.windows(2) {
            let (d, t) = digit_bridge::protocol::segment_distance(p, at(s[0]), at(s[1]));
            let len = (s[1][0] - s[0][0]).hypot(s[1][1] - s[0][1]);
            if d < near.0 {
                near = (d, along + t * len);
            }
            along += len;
        }
        let (d, station) = near;
        if d <= MOVER_ON_PATH_M && station > 0.0 && best.is_none_or(|(_, b)| station < b) {
            best = Some((p, station));
        }
    }
    best.map(|(p, _)| p)
}

/// A plan's outcome on a version (`Version::replan`).
type PlanOutcome = Result<(Outcome, PlannedOn), pipeline::plan::PlanError>;

/// The world thread's settings.
pub(super) struct WorldJob {
    pub(super) queue: Arc<FrameQueue>,
    pub(super) shared: Arc<Mutex<Shared>>,
    pub(super) cfg: pipeline::Config,
    pub(super) wc: WorldConfig,
    pub(super) live: LiveConfig,
    pub(super) record: Option<Recorder>,
    /// Where snapshots for a viewer go, and what was last sent there.
    pub(super) view: Option<ViewSender>,
    pub(super) shown: view::Shown,
    pub(super) stop: Arc<AtomicBool>,
    pub(super) started: Instant,
}

/// What the world thread leaves.
pub(super) struct WorldDone {
    pub(super) map: LiveMap,
    pub(super) record: Option<Recorder>,
    pub(super) record_error: Option<String>,
    /// Frames mapped per stream, and their latencies from receipt to the map (ms).
    pub(super) mapped: std::collections::BTreeMap<String, Vec<f64>>,
}

/// The world config of a live walk: the planner's inflation and margin, unknown space as the
/// walk reads it, the goal.
pub(super) fn world_config(cfg: &pipeline::Config, live: &LiveConfig) -> WorldConfig {
    WorldConfig {
        inflation_m: cfg.inflation_m,
        follow_margin_m: live.follow_margin_m,
        optimistic_unknown: live.optimistic_unknown,
        goal: live.goal,
    }
}

impl WorldJob {
    /// Until `stop`: frames into the map, a version per batch, the path checked on it.
    pub(super) fn run(mut self, rt: tokio::runtime::Handle) -> WorldDone {
        let mut map = LiveMap::new(&self.cfg);
        let mut record_error = None;
        // The prior at the live grid's cells, once its shape is known.
        let mut prior: Option<Vec<pipeline::grid::Cell>> = None;
        // The robot's clock at a moment of ours (the last frame's receipt and stamp), to stamp
        // the walk's events in the recording.
        let mut clock: Option<(std::time::Instant, u64)> = None;
        let mut mapped: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
        // The robot's stamps: the latest mapped, and how they run against our clock.
        let mut stamps = Stamps::default();
        while !self.stop.load(Ordering::Relaxed) {
            self.lock().heartbeat = Some(std::time::Instant::now());
            self.write_events(clock, &mut record_error);
            if let Some(tx) = &self.view {
                self.shown.snapshot(tx, &self.shared, &map, self.live.goal);
            }
            let Some(frames) = self.batch(&rt) else {
                self.retry_closed();
                continue;
            };
            let received = frames[0].received;
            // The kinds a source told (a Foxglove server's, from its first clouds).
            let kinds = self.lock().kinds.clone();
            for f in &frames {
                if !self.admit(&mut stamps, f) {
                    continue;
                }
                let kind = kinds
                    .get(&*f.stream)
                    .copied()
                    .unwrap_or_else(|| mapping::kind_of(&f.stream));
                if let Err(e) =
                    mapping::take_frame(&mut map, &self.cfg, f, kind, self.record.as_mut())
                {
                    record_error.get_or_insert(e);
                }
                if let Some(t) = f.timestamp_mono {
                    clock = Some((f.received.into_std(), (t.max(0.0) * 1e9) as u64));
                }
                mapped
                    .entry(f.stream.to_string())
                    .or_default()
                    .push(f.received.elapsed().as_secs_f64() * 1e3);
            }
            let (mut grid, aged) = match map.grid_aged() {
                Ok(g) => g,
                Err(e) => {
                    tracing::debug!("the live map: {e}");
                    continue;
                }
            };
            self.fill_from_prior(&mut grid, &mut prior);
            {
                let mut sh = self.lock();
                for f in &frames {
                    if !sh.seen.contains(&*f.stream) {
                        sh.seen.insert(f.stream.to_string());
                    }
                }
            }
            let movers = map.movers(&grid);
            self.update(grid, movers, aged, frames.len(), received);
        }
        self.write_events(clock, &mut record_error);
        WorldDone {
            map,
            record: self.record,
            record_error,
            mapped,
        }
    }

    /// The frames queued: the first within 0.1 s (none: `None`), then up to 16 in all.
    fn batch(
        &self,
        rt: &tokio::runtime::Handle,
    ) -> Option<Vec<digit_bridge::perception::StreamFrame>> {
        let first = rt.block_on(async {
            tokio::time::timeout(Duration::from_millis(100), self.queue.pop()).await
        });
        let mut frames = vec![first.ok()?];
        while frames.len() < 16
            && let Some(f) = self.queue.try_pop()
        {
            frames.push(f);
        }
        Some(frames)
    }

    /// Whether frame `f` goes into the map, by its stamp. A robot that restarted stamps from
    /// its new start, in a `world` that reset: nothing more goes into this map, the robot
    /// stands and the walk ends, named. A frame stamped ahead of our clock is refused and
    /// counted; one whose stream's stamps stand still is mapped, named once and counted.
    fn admit(&self, stamps: &mut Stamps, f: &digit_bridge::perception::StreamFrame) -> bool {
        let says = f.timestamp_mono.map_or(StampSays::Map, |t| {
            stamps.check(&f.stream, t, f.received.into_std())
        });
        match says {
            StampSays::Map => true,
            StampSays::Still(why) => {
                if let Some(why) = why {
                    tracing::warn!("{why}");
                }
                self.lock().stamped_still = stamps.still;
                true
            }
            StampSays::Ahead(why) => {
                if stamps.ahead == 1 {
                    tracing::warn!("{why}; such frames are counted in the report");
                } else {
                    tracing::debug!("{why}");
                }
                self.lock().stamped_ahead = stamps.ahead;
                false
            }
            StampSays::Back(why) => {
                tracing::warn!("{why}");
                let mut sh = self.lock();
                sh.end.get_or_insert(why);
                sh.news.notify_one();
                false
            }
        }
    }

    /// The prior's cells where the live grid knows nothing (`prior`: the prior resampled at
    /// the live grid's cells, once its shape is known).
    fn fill_from_prior(
        &self,
        grid: &mut pipeline::grid::OccupancyGrid,
        prior: &mut Option<Vec<pipeline::grid::Cell>>,
    ) {
        let Some(p) = &self.live.prior else {
            return;
        };
        let cells = prior.get_or_insert_with(|| p.resample(grid));
        if cells.len() == grid.cells.len() {
            for (c, &q) in grid.cells.iter_mut().zip(cells.iter()) {
                if *c == pipeline::grid::Cell::Unknown {
                    *c = q;
                }
            }
        }
    }

    pub(super) fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A new version for `grid` (made of `frames` frames, the first received at `received`)
    /// when it changed any cell, published with its figures, and the path checked on it; an
    /// unchanged grid leaves the version in force (the path was checked on it) and retries a
    /// closed way.
    pub(super) fn update(
        &self,
        grid: pipeline::grid::OccupancyGrid,
        movers: Vec<bool>,
        aged: pipeline::grid::Aged,
        frames: usize,
        received: Instant,
    ) {
        let prev = self.lock().version.clone();
        if prev
            .as_ref()
            .is_some_and(|p| p.filter.grid.cells == grid.cells)
        {
            self.retry_closed();
            return;
        }
        let v = match Version::next(prev.as_deref(), grid, &self.wc, &self.cfg) {
            Ok(mut v) => {
                v.movers = movers;
                Arc::new(v)
            }
            Err(e) => {
                self.lock().end = Some(format!("the map's barriers: {e}"));
                return;
            }
        };
        {
            let mut sh = self.lock();
            sh.updates.push(MapUpdate {
                t_s: self.started.elapsed().as_secs_f64(),
                version: v.number,
                frames,
                latency_ms: received.elapsed().as_secs_f64() * 1e3,
                refit_plan_ms: v.timings.refit_plan_ms,
                refit_filter_ms: v.timings.refit_filter_ms,
                changed_cells: v.plan.refit.changed_cells,
                windows_fitted: v.plan.refit.fitted + v.filter.refit.fitted,
                aged,
            });
            sh.version = Some(v.clone());
        }
        self.check_path(&v);
    }

    /// Writes the walk's events into the recording (they are taken every round, so they never
    /// pile up), stamped on the robot's clock by `clock` (a moment of ours and the robot's
    /// stamp then); without a recording or a clock yet they are dropped.
    pub(super) fn write_events(
        &mut self,
        clock: Option<(std::time::Instant, u64)>,
        record_error: &mut Option<String>,
    ) {
        let events = std::mem::take(&mut self.lock().events);
        let (Some(r), Some((at, mono))) = (self.record.as_mut(), clock) else {
            return;
        };
        for Event {
            at: t,
            topic,
            value,
        } in events
        {
            let dt = t.saturating_duration_since(at).as_nanos() as u64;
            let early = at.saturating_duration_since(t).as_nanos() as u64;
            let stamp = (mono + dt).saturating_sub(early);
            if let Err(e) = r.add_event(topic, stamp, &value) {
                record_error.get_or_insert(e.to_string());
            }
        }
    }

    /// The path left, checked exactly on `v`; a replan when an obstacle touches it; the goal
    /// occupied ends the walk.
    pub(super) fn check_path(&self, v: &Version) {
        let (path, mut seg, pose, closed) = {
            let sh = self.lock();
            (sh.path.clone(), sh.seg, sh.pose, sh.closed.is_some())
        };
        let Some(pose) = pose else { return };
        if path.len() < 2 {
            return;
        }
        let g = &v.filter.grid;
        if g.cell_of(self.live.goal)
            .is_some_and(|(c, r)| g.get(c, r) == pipeline::grid::Cell::Occupied)
        {
            self.lock().end = Some(format!(
                "the goal ({:.2}, {:.2}) became occupied (map version {})",
                self.live.goal[0], self.live.goal[1], v.number
            ));
            return;
        }
        let left = remaining(&path, &mut seg, [pose.x, pose.y]);
        let on = {
            let mut sh = self.lock();
            sh.seg = seg;
            sh.planned_on
        };
        if closed {
            self.retry_closed_on(v, pose);
            return;
        }
        if let Some(k) = v.blocked_segment(&left, on) {
            let ahead_m: f64 = left
                .windows(2)
                .take(k)
                .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
                .sum();
            // A path blocked where the robot already is (it walks inside the planner's margin,
            // which the filter allows) is replanned at most once per `REPLAN_EVERY`: the
            // filter keeps every command safe meanwhile, and a new path would start there too.
            let mut sh = self.lock();
            if ahead_m < 0.3 && sh.last_replan.is_some_and(|t| t.elapsed() < REPLAN_EVERY) {
                return;
            }
            sh.last_replan = Some(Instant::now());
            drop(sh);
            let reason = format!("an obstacle on the path, {ahead_m:.2} m ahead");
            self.replan(v, pose, reason, false);
        }
    }

    /// While the way is closed: replan at every version; past the wait, the failed replan
    /// counts again and a second ends the walk.
    pub(super) fn retry_closed(&self) {
        let (v, pose) = {
            let sh = self.lock();
            (sh.version.clone(), sh.pose)
        };
        if let (Some(v), Some(pose)) = (v, pose) {
            self.retry_closed_on(&v, pose);
        }
    }

    pub(super) fn retry_closed_on(&self, v: &Version, pose: Pose2) {
        let Some(Closed { since, why, .. }) = self.lock().closed.clone() else {
            return;
        };
        if self.lock().end.is_some() {
            return;
        }
        {
            let mut sh = self.lock();
            if sh.last_replan.is_some_and(|t| t.elapsed() < REPLAN_EVERY) {
                return;
            }
            sh.last_replan = Some(Instant::now());
        }
        // A mover on the path left holds the robot longer (it waits for them to go); the
        // mover is looked for again at every retry.
        let mover = self.mover_on_path(v, pose);
        let wait = match mover {
            Some(_) => self.live.wait_movers,
            None => self.live.wait,
        };
        if let Some(c) = &mut self.lock().closed {
            c.mover = mover;
        }
        let counted = since.elapsed() >= wait;
        let reason = if counted {
            format!(
                "the way stayed closed for {:.0} s ({why})",
                wait.as_secs_f64()
            )
        } else {
            "retry while the way is closed".to_string()
        };
        self.replan(v, pose, reason, counted);
    }

    /// The first mover ahead on the path left from `pose` (`first_mover_ahead`), if any.
    pub(super) fn mover_on_path(&self, v: &Version, pose: Pose2) -> Option<[f64; 2]> {
        if !v.movers.iter().any(|m| *m) {
            return None;
        }
        let (path, mut seg) = {
            let sh = self.lock();
            (sh.path.clone(), sh.seg)
        };
        let left = remaining(&path, &mut seg, [pose.x, pose.y]);
        let g = &v.filter.grid;
        let cells = v.movers.iter().enumerate().filter(|(_, m)| **m);
        first_mover_ahead(
            &left,
            cells.map(|(k, _)| g.cell_center(k % g.width, k / g.width)),
        )
    }

    /// Replans from `pose` on `v`; `counted`: a failure is the second in a row.
    pub(super) fn replan(&self, v: &Version, pose: Pose2, reason: String, counted: bool) {
        let n = {
            let mut sh = self.lock();
            sh.n_replans += 1;
            sh.n_replans
        };
        let t = std::time::Instant::now();
        let start = State {
            x: pose.x,
            y: pose.y,
            theta: pose.yaw,
        };
        let plan_on = |v: &Version| {
            v.replan(
                start,
                self.live.goal,
                self.live.goal_theta,
                &self.cfg.plan,
                self.live.seed + n,
            )
        };
        let mut out = plan_on(v);
        let fresh = self
            .fresh_fit_if_barriers_close(v, &out, &plan_on)
            .map(|(f, again)| {
                out = again;
                self.publish_fresh(v, &f);
                f
            });
        let v = fresh.as_deref().unwrap_or(v);
        let planning_ms = t.elapsed().as_secs_f64() * 1e3;
        let (failed, planned_on) = self.take_outcome(out, v);
        self.note_closed(v, pose, &reason, failed.as_ref(), counted);
        self.record_replan(reason, planning_ms, v.number, failed, planned_on);
    }

    /// Refitted barriers hold the certificate of a fresh fit but not always its windows,
    /// which can leave a narrow passage barrier-safe only in a fresh fit (a 1.18 m gap can be
    /// closed for the refitted sets and open to a fresh fit of the same map). So before the
    /// way is called closed by barriers (`out`), the same map is fitted afresh and planned on
    /// once more: the fresh version and its plan when that finds a path. Not when the grid
    /// itself does not connect them: a fresh fit has the same grid. (Each plan tries the
    /// filter's barriers when the planner's close the way: `Version::replan`.)
    fn fresh_fit_if_barriers_close(
        &self,
        v: &Version,
        out: &PlanOutcome,
        plan_on: &dyn Fn(&Version) -> PlanOutcome,
    ) -> Option<(Arc<Version>, PlanOutcome)> {
        let barriers_in_the_way = matches!(
            out,
            Ok((
                Outcome::NoPath {
                    why: pipeline::plan::NoPath::Barriers | pipeline::plan::NoPath::Budget,
                    ..
                },
                _
            ))
        );
        if !barriers_in_the_way || (v.plan.refit.full && v.filter.refit.full) {
            return None;
        }
        match Version::next(None, v.filter.grid.clone(), &self.wc, &self.cfg) {
            Ok(mut f) => {
                f.number = v.number + 1;
                let again = plan_on(&f);
                matches!(again, Ok((Outcome::Solved(_), _))).then(|| {
                    tracing::info!(
                        "no path on the refitted barriers; one on a fresh fit of the same map (version {})",
                        f.number
                    );
                    (Arc::new(f), again)
                })
            }
            Err(e) => {
                tracing::warn!("a fresh fit of the live map: {e}");
                None
            }
        }
    }

    /// A fresh fit `f` of `v`'s map made the version in force (the filter's too), with an
    /// update whose latency runs from the receipt of the frames `v` was made of, so that the
    /// obstacle-to-command figure of a path on it counts from there too.
    fn publish_fresh(&self, v: &Version, f: &Arc<Version>) {
        let mut sh = self.lock();
        let now_s = self.started.elapsed().as_secs_f64();
        let received_s = sh
            .updates
            .iter()
            .rfind(|u| u.version == v.number)
            .map_or(now_s, |u| u.t_s - u.latency_ms / 1e3);
        sh.updates.push(MapUpdate {
            t_s: now_s,
            version: f.number,
            frames: 0,
            latency_ms: (now_s - received_s) * 1e3,
            refit_plan_ms: f.timings.refit_plan_ms,
            refit_filter_ms: f.timings.refit_filter_ms,
            changed_cells: 0,
            windows_fitted: f.plan.refit.fitted + f.filter.refit.fitted,
            aged: Default::default(),
        });
        sh.version = Some(f.clone());
    }

    /// A replan's outcome on `v` into the shared state: a new path for the drive loop (the
    /// way open again, the bound recomputed), the walk ended when the goal became occupied;
    /// why there was no path, and the world a new path was planned on.
    fn take_outcome(&self, out: PlanOutcome, v: &Version) -> (Option<String>, Option<PlannedOn>) {
        let mut planned_on = None;
        let failed = match out {
            Ok((Outcome::Solved(plan), on)) => {
                let path: Vec<Pose2> = plan.waypoints.iter().map(to_pose).collect();
                let mut sh = self.lock();
                if sh.closed.take().is_some() {
                    tracing::info!("the way is open again: following the new path");
                }
                if on == PlannedOn::FilterBarriers {
                    tracing::info!(
                        "a path checked against the filter's barriers: the planner's close a narrow passage"
                    );
                }
                planned_on = Some(on);
                sh.planned_on = on;
                sh.deadline = Some(deadline(&path, self.live.velocity.speed_mps, sh.cap));
                sh.path = path.clone();
                sh.seg = 0;
                sh.new_path = Some(path);
                sh.news.notify_one();
                None
            }
            Ok((Outcome::NoPath { why, stats, .. }, _)) => Some(why.explain(&stats)),
            Ok((
                Outcome::BadEndpoint {
                    which: pipeline::plan::Which::Goal,
                    why,
                },
                _,
            )) => {
                // The goal is no longer a place the robot can stand: the walk ends.
                let mut sh = self.lock();
                sh.end = Some(format!(
                    "the goal ({:.2}, {:.2}) became occupied (map version {}): {why}",
                    self.live.goal[0], self.live.goal[1], v.number
                ));
                sh.news.notify_one();
                Some(format!("the goal: {why}"))
            }
            Ok((Outcome::BadEndpoint { which, why }, _)) => Some(format!("the {which}: {why}")),
            Err(e) => Some(e.to_string()),
        };
        (failed, planned_on)
    }

    /// A replan that `failed` closes the way (standing the robot, waiting for a mover on the
    /// path to go, or for the wait); a `counted` one while it is closed ends the walk (two in
    /// a row).
    fn note_closed(
        &self,
        v: &Version,
        pose: Pose2,
        reason: &str,
        failed: Option<&String>,
        counted: bool,
    ) {
        let mut sh = self.lock();
        if let Some(why) = failed {
            match &mut sh.closed {
                None => {
                    drop(sh);
                    let mover = self.mover_on_path(v, pose);
                    match mover {
                        Some(m) => tracing::warn!(
                            "{reason}: no path ({why}); a mover at ({:.2}, {:.2}) closes the way: standing, looking at it, waiting up to {:.0} s for it to go",
                            m[0],
                            m[1],
                            self.live.wait_movers.as_secs_f64()
                        ),
                        None => tracing::warn!(
                            "{reason}: no path ({why}); standing, waiting up to {:.0} s",
                            self.live.wait.as_secs_f64()
                        ),
                    }
                    sh = self.lock();
                    sh.closed = Some(Closed {
                        since: Instant::now(),
                        why: why.clone(),
                        counted: 1,
                        mover,
                    });
                    sh.news.notify_one();
                }
                Some(c) if counted => {
                    c.counted += 1;
                    sh.end = Some(format!(
                        "the way is closed: two replans in a row found no path ({why})"
                    ));
                }
                Some(_) => {}
            }
        }
    }

    /// The replan in the report (and the recording's events); a failed retry of a closed
    /// way only counted.
    fn record_replan(
        &self,
        reason: String,
        planning_ms: f64,
        map_version: u64,
        failed: Option<String>,
        planned_on: Option<PlannedOn>,
    ) {
        let quiet = reason.starts_with("retry") && failed.is_some();
        let mut sh = self.lock();
        if quiet {
            sh.quiet_retries += 1;
        } else {
            let r = Replan {
                t_s: self.started.elapsed().as_secs_f64(),
                reason,
                planning_ms,
                map_version,
                failed,
                planned_on,
            };
            if self.record.is_some() {
                let mut e = serde_json::to_value(&r).unwrap_or_default();
                if r.failed.is_none() {
                    e["path"] = serde_json::json!(
                        sh.path
                            .iter()
                            .map(|q| [q.x, q.y, q.yaw])
                            .collect::<Vec<_>>()
                    );
                }
                sh.events.push(Event {
                    at: std::time::Instant::now(),
                    topic: "/deploy/replan",
                    value: e,
                });
            }
            sh.replans.push(r);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mover waited for is the first ahead on the path: not a nearer one behind or beside
    /// where the robot stands (it turned the robot round, its cameras away from the door), not
    /// one farther than `MOVER_ON_PATH_M` from the path.
    #[test]
    fn the_mover_waited_for_is_the_first_ahead_on_the_path() {
        // From (1, 2) east to (3, 2), then north to (3, 4).
        let left = [[1.0, 2.0], [3.0, 2.0], [3.0, 4.0]];
        let first = |m: &[[f64; 2]]| first_mover_ahead(&left, m.iter().copied());
        let behind = [0.1, 2.0];
        let beside = [1.0, 2.6];
        let door = [2.5, 2.1];
        let later = [3.4, 3.5];
        let far = [1.8, 3.6];
        assert_eq!(first(&[behind, beside]), None);
        assert_eq!(first(&[behind, later, door, beside]), Some(door));
        assert_eq!(first(&[far, later]), Some(later));
        assert_eq!(first(&[far]), None);
        assert_eq!(first(&[]), None);
    }
}
