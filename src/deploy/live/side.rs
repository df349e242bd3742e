//! The live side of the drive loop (`LiveSide::poll`, asked at every tick): its rules, in the
//! order they are asked, each with its own wait: a robot that has not moved for long (the last
//! net), a stale stream, the walk ended by the world thread, a map not updated, a robot the
//! map sees too close to an obstacle, a filter that holds it still, the bound, the last stretch
//! to a goal not seen free, a new path, a closed way. Invariant: every rule that stands the
//! robot says why, and ends within its wait; none stands it for ever.

use super::*;

/// A hold the filter has not been asked about for this long is over (the robot stood or turned
/// since: the drive loop filters a command every period, 0.1 s at 10 Hz).
const HELD_LAPSE: Duration = Duration::from_millis(500);

/// A filter that has held the robot still against its path this long is said on the console
/// (the walk ends once it has for the wait more).
pub(super) const HELD_SAID: Duration = Duration::from_secs(2);

/// The last stretch to the goal, this close, is walked only once the goal is seen free (or
/// free in the prior): from here the cameras see it.
pub(super) const GOAL_SEEN_WITHIN_M: f64 = 1.5;

/// While the way is closed, the robot looks towards the goal, then this far to its right and
/// its left (its forward camera sees about 0.75 rad to either side), each look held this long.
pub(super) const LOOK_OFFSETS_RAD: [f64; 4] = [0.0, -0.75, 0.75, 0.0];
pub(super) const LOOK_PHASE_S: f64 = 2.5;

/// The drive loop's view of the live side.
pub(super) struct LiveSide {
    pub(super) shared: Arc<Mutex<Shared>>,
    /// Each source's health, named (`stream NAME`, `the Foxglove server URL`).
    pub(super) health: Vec<(String, watch::Receiver<Health>)>,
    /// Since when some stream has been silent.
    pub(super) stale_since: Mutex<Option<std::time::Instant>>,
    pub(super) wait: Duration,
    /// The longest of the waits (`wait`, a mover's), for the last net.
    pub(super) longest_wait: Duration,
    pub(super) goal: [f64; 2],
    /// The robot's radius (`grid.robot_radius_m`).
    pub(super) radius_m: f64,
}

impl LiveSide {
    /// The drive loop's side for `live`, watching `health`.
    pub(super) fn new(
        shared: Arc<Mutex<Shared>>,
        health: Vec<(String, watch::Receiver<Health>)>,
        live: &LiveConfig,
        radius_m: f64,
    ) -> Self {
        LiveSide {
            shared,
            health,
            stale_since: Mutex::new(None),
            wait: live.wait,
            longest_wait: live.wait.max(live.wait_movers),
            goal: live.goal,
            radius_m,
        }
    }

    pub(super) fn lock(&self) -> std::sync::MutexGuard<'_, Shared> {
        self.shared
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The last net under every rule that stands the robot: a walk whose robot has not moved
    /// `PROGRESS_M` for the longest wait plus `PROGRESS_GRACE` (longer than any rule's own
    /// wait: a closed way's, a mover's, a goal's unseen, a stream's) ends, naming where it stands and the last
    /// reason the console was given; no walk stands silent until its bound.
    pub(super) fn no_progress(&self, pose: Pose2) -> Option<String> {
        let mut sh = self.lock();
        let now = std::time::Instant::now();
        let p = [pose.x, pose.y];
        let at = match sh.progress {
            Some(pr) if (p[0] - pr.from[0]).hypot(p[1] - pr.from[1]) < PROGRESS_M => pr.at,
            _ => {
                sh.progress = Some(Progress { at: now, from: p });
                return None;
            }
        };
        let still = now - at;
        (still >= self.longest_wait + PROGRESS_GRACE).then(|| {
            format!(
                "the robot has not moved {PROGRESS_M} m in {:.0} s at ({:.2}, {:.2}){}",
                still.as_secs_f64(),
                pose.x,
                pose.y,
                sh.last_why
                    .as_ref()
                    .map_or(String::new(), |w| format!(" (last: {w})"))
            )
        })
    }
}

/// Where the robot last moved from, and when.
#[derive(Debug, Clone, Copy)]
pub(super) struct Progress {
    pub(super) at: std::time::Instant,
    pub(super) from: [f64; 2],
}

/// A walk whose robot moves less than this ...
pub(super) const PROGRESS_M: f64 = 0.15;
/// ... for the wait plus this long ends.
pub(super) const PROGRESS_GRACE: Duration = Duration::from_secs(10);

impl Live for LiveSide {
    fn news(&self) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + '_>> {
        let news = self.lock().news.clone();
        Box::pin(async move { news.notified().await })
    }

    fn poll(&self, pose: Pose2) -> LiveSays {
        if let Some(why) = self.no_progress(pose) {
            return LiveSays::End(why);
        }
        let says = self.says(pose);
        if let LiveSays::Hold(why) | LiveSays::Look { why, .. } = &says {
            self.lock().last_why = Some(why.clone());
        }
        says
    }
}

impl LiveSide {
    /// What the live side says at this tick, the last net aside: the first rule that speaks,
    /// in this order (each rule's doc says what it keeps).
    pub(super) fn says(&self, pose: Pose2) -> LiveSays {
        if let Some(says) = self.streams_say() {
            return says;
        }
        let mut sh = self.lock();
        sh.pose = Some(pose);
        if let Some(why) = sh.end.take() {
            return LiveSays::End(why);
        }
        self.map_stale(&sh)
            .or_else(|| self.pinned(&mut sh, pose))
            .or_else(|| self.looking_at_unseen(&mut sh, pose))
            .or_else(|| self.held_still(&mut sh, pose))
            .or_else(|| {
                sh.deadline.is_some_and(|d| Instant::now() > d).then(|| {
                    LiveSays::End(
                        "the walk took longer than its bound (3 x the path left at the walking speed, plus 40 s, at the last replan)".into(),
                    )
                })
            })
            .or_else(|| self.goal_unseen(&mut sh, pose))
            .or_else(|| {
                let mut p = sh.new_path.take()?;
                p[0] = pose;
                Some(LiveSays::Path(p))
            })
            .or_else(|| self.closed(&sh, pose))
            .unwrap_or(LiveSays::Go)
    }

    /// A stream stale, cut or stopped stands the robot; past the wait it ends the walk.
    fn streams_say(&self) -> Option<LiveSays> {
        let stale = self.health.iter().find_map(|(name, h)| match *h.borrow() {
            Health::Stale { silent_s } => Some(format!("{name} silent for {silent_s:.1} s")),
            Health::Restarting { attempt } => Some(format!("{name} cut (restart {attempt})")),
            Health::Stopped => Some(format!("{name} stopped")),
            _ => None,
        });
        let mut since = self
            .stale_since
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        match (stale, *since) {
            (Some(why), Some(t)) if t.elapsed() >= self.wait => Some(LiveSays::End(format!(
                "{why}: it did not resume within {:.0} s",
                self.wait.as_secs_f64()
            ))),
            (Some(why), s) => {
                since.get_or_insert(s.unwrap_or_else(std::time::Instant::now));
                Some(LiveSays::Hold(why))
            }
            (None, _) => {
                *since = None;
                None
            }
        }
    }

    /// The map must keep up: a world thread that stopped (or fell far behind) stands the
    /// robot, and past the wait ends the walk.
    fn map_stale(&self, sh: &Shared) -> Option<LiveSays> {
        let age = sh.heartbeat?.elapsed();
        let why = || {
            format!(
                "the live map has not been updated for {:.1} s",
                age.as_secs_f64()
            )
        };
        if age >= self.wait {
            return Some(LiveSays::End(why()));
        }
        (age >= MAP_STALE).then(|| LiveSays::Hold(why()))
    }

    /// The map may see, later than the first map did, that the robot stands closer to an
    /// obstacle than its radius (a bin beside it, below the LiDAR, out of the cameras'
    /// view): the filter cannot move it from there. It stands, saying so at once; if the
    /// obstacle does not go (a person who stepped close does) within the wait, the walk
    /// ends, naming where. One cell of hysteresis: a clearance that flickers about the radius
    /// keeps the count.
    fn pinned(&self, sh: &mut Shared, pose: Pose2) -> Option<LiveSays> {
        let (clearance, cell) = sh.version.as_ref().map_or((f64::INFINITY, 0.0), |v| {
            let g = &v.filter.grid;
            let reach = self.radius_m + g.resolution_m;
            (
                g.obstacle_clearance_at([pose.x, pose.y], reach),
                g.resolution_m,
            )
        });
        if clearance >= self.radius_m {
            if clearance >= self.radius_m + cell {
                sh.pinned = None;
            }
            return None;
        }
        let since = *sh.pinned.get_or_insert_with(std::time::Instant::now);
        let why = format!(
            "the robot at ({:.2}, {:.2}) is {clearance:.3} m from an obstacle the live map sees, less than its radius {:.3} m: the filter cannot move it",
            pose.x, pose.y, self.radius_m
        );
        if since.elapsed() >= self.wait {
            return Some(LiveSays::End(format!(
                "{why}, and the obstacle did not go within {:.0} s (move the robot clear by hand)",
                self.wait.as_secs_f64()
            )));
        }
        Some(LiveSays::Hold(why))
    }

    /// The look phase `held_still` began, while it lasts (`LOOK_PHASE_S`).
    fn looking_at_unseen(&self, sh: &mut Shared, pose: Pose2) -> Option<LiveSays> {
        let (since, heading) = sh.look_unseen?;
        if since.elapsed().as_secs_f64() >= LOOK_PHASE_S {
            sh.look_unseen = None;
            return None;
        }
        Some(LiveSays::Look {
            heading,
            why: format!(
                "the filter held the robot at ({:.2}, {:.2}) beside cells not seen free: looking at them",
                pose.x, pose.y
            ),
        })
    }

    /// The filter may hold the robot still for ever where its disc touches cells not seen
    /// free (beside or behind it, below the LiDAR, where no sensor looks: a person's trail
    /// aged to unknown, a person who stopped there) while the path asks it to walk: said
    /// after HELD_SAID, when it turns (under the filter: in place) to look at them for
    /// LOOK_PHASE_S, so that its cameras see them free or occupied, then walks on; the walk
    /// ends after the wait more, naming where and how close.
    fn held_still(&self, sh: &mut Shared, pose: Pose2) -> Option<LiveSays> {
        if sh.held.is_some_and(|h| h.last.elapsed() > HELD_LAPSE) {
            sh.held = None; // the robot stood or turned since: not asked to walk
        }
        let held = sh.held.filter(|h| h.since.elapsed() >= HELD_SAID)?;
        let p = [pose.x, pose.y];
        let (unseen, occupied) = sh.version.as_ref().map_or((0.0, 0.0), |v| {
            let g = &v.filter.grid;
            (g.clearance_at(p, 2.0), g.obstacle_clearance_at(p, 2.0))
        });
        let why = format!(
            "the filter has held the robot at ({:.2}, {:.2}) still for {:.0} s: it is {unseen:.2} m from cells not seen free, {occupied:.2} m from an occupied one",
            pose.x,
            pose.y,
            held.since.elapsed().as_secs_f64()
        );
        if held.since.elapsed() >= HELD_SAID + self.wait {
            return Some(LiveSays::End(format!(
                "{why} (move the robot clear by hand, or give a goal it can turn to)"
            )));
        }
        sh.last_why = Some(why.clone());
        if !held.said {
            tracing::warn!(
                "{why}; the walk ends if it still is in {:.0} s",
                self.wait.as_secs_f64()
            );
            sh.held = Some(FilterHeld { said: true, ..held });
        }
        let heading = sh.version.as_ref().and_then(|v| {
            let g = &v.filter.grid;
            g.towards_unseen(p, self.radius_m + 2.0 * g.resolution_m)
        })?;
        sh.look_unseen = Some((std::time::Instant::now(), heading));
        Some(LiveSays::Look { heading, why })
    }

    /// The last stretch is walked only once the goal is seen free: the planner may have
    /// planned to it through unknown space. The first look phase turns the robot (under the
    /// filter) to face the goal, out of its cameras' view beside it, say; the wait counts
    /// from then on, looking to either side in turn.
    fn goal_unseen(&self, sh: &mut Shared, pose: Pose2) -> Option<LiveSays> {
        let unseen = sh.version.as_ref().is_some_and(|v| {
            let g = &v.filter.grid;
            g.cell_of(self.goal)
                .is_none_or(|(c, r)| g.get(c, r) == pipeline::grid::Cell::Unknown)
        });
        if !unseen || (pose.x - self.goal[0]).hypot(pose.y - self.goal[1]) >= GOAL_SEEN_WITHIN_M {
            sh.goal_unseen = None;
            return None;
        }
        let since = *sh.goal_unseen.get_or_insert_with(std::time::Instant::now);
        let why = format!(
            "the goal ({:.2}, {:.2}) is not seen free yet",
            self.goal[0], self.goal[1]
        );
        let looked = since.elapsed().as_secs_f64() - LOOK_PHASE_S;
        if looked >= self.wait.as_secs_f64() {
            return Some(LiveSays::End(format!(
                "{why}: not within {:.0} s of facing it {GOAL_SEEN_WITHIN_M} m away",
                self.wait.as_secs_f64()
            )));
        }
        let towards = (self.goal[1] - pose.y).atan2(self.goal[0] - pose.x);
        let phase = (looked.max(0.0) / LOOK_PHASE_S) as usize;
        let heading = if looked < 0.0 {
            towards
        } else {
            towards + LOOK_OFFSETS_RAD[phase % LOOK_OFFSETS_RAD.len()]
        };
        Some(LiveSays::Look { heading, why })
    }

    /// A closed way: a mover closing it (a person in a doorway) is looked at while the robot
    /// waits for it to go. Otherwise what closed the way lies towards the goal, often out of
    /// the cameras' view (the robot braked facing along its last detour): while it stands, it
    /// looks towards the goal, then to either side of it, so that the cameras see through
    /// what they can (a person's trail is forgotten only where beams pass through it).
    fn closed(&self, sh: &Shared, pose: Pose2) -> Option<LiveSays> {
        let Closed {
            since, why, mover, ..
        } = sh.closed.as_ref()?;
        if let Some(m) = mover {
            return Some(LiveSays::Look {
                heading: (m[1] - pose.y).atan2(m[0] - pose.x),
                why: format!(
                    "the way is closed by a mover at ({:.2}, {:.2}): waiting for it to go ({why})",
                    m[0], m[1]
                ),
            });
        }
        let towards = (self.goal[1] - pose.y).atan2(self.goal[0] - pose.x);
        let phase = (since.elapsed().as_secs_f64() / LOOK_PHASE_S) as usize;
        Some(LiveSays::Look {
            heading: towards + LOOK_OFFSETS_RAD[phase % LOOK_OFFSETS_RAD.len()],
            why: format!("the way is closed ({why})"),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pipeline::grid::{Cell, OccupancyGrid};

    fn side_on(goal_cell: Cell, wait: Duration) -> LiveSide {
        let mut g = OccupancyGrid::new([0.0, 0.0], 0.05, 120, 80, Cell::Free);
        let goal = [5.0, 2.0];
        for r in 30..50 {
            for c in 90..110 {
                g.set(c, r, goal_cell);
            }
        }
        let wc = WorldConfig {
            inflation_m: 0.4,
            follow_margin_m: 0.1,
            optimistic_unknown: true,
            goal,
        };
        let v = Version::next(None, g, &wc, &pipeline::Config::default()).unwrap();
        let shared = Arc::new(Mutex::new(Shared {
            version: Some(Arc::new(v)),
            ..Shared::default()
        }));
        LiveSide {
            shared,
            health: vec![],
            stale_since: Mutex::new(None),
            wait,
            longest_wait: wait,
            goal,
            radius_m: 0.25,
        }
    }

    fn at(x: f64) -> Pose2 {
        Pose2 {
            x,
            y: 2.0,
            yaw: 0.0,
        }
    }

    /// While the way is closed the robot looks towards the goal, then to its right and its
    /// left, a phase each.
    #[test]
    fn a_closed_way_looks_towards_the_goal_then_to_either_side() {
        let side = side_on(Cell::Free, Duration::from_secs(10));
        let look = |ago_s: f64| {
            side.shared.lock().unwrap().closed = Some(Closed {
                mover: None,
                since: Instant::now() - Duration::from_secs_f64(ago_s),
                why: "no path".into(),
                counted: 1,
            });
            match side.poll(at(2.0)) {
                LiveSays::Look { heading, why } => {
                    assert!(why.contains("the way is closed (no path)"), "{why}");
                    heading
                }
                other => panic!("{other:?}"),
            }
        };
        // The goal (5, 2) lies straight ahead of (2, 2).
        assert!(look(0.1).abs() < 1e-9);
        assert!((look(LOOK_PHASE_S + 0.1) + 0.75).abs() < 1e-9);
        assert!((look(2.0 * LOOK_PHASE_S + 0.1) - 0.75).abs() < 1e-9);
        assert!(look(3.0 * LOOK_PHASE_S + 0.1).abs() < 1e-9);
    }

    /// A world thread that stops going round its loop (it died, or fell far behind): the
    /// robot stands once the map is 0.5 s old, and past the wait the walk ends, naming it.
    #[test]
    fn a_map_that_stops_being_updated_stands_the_robot_then_ends_the_walk() {
        let side = side_on(Cell::Free, Duration::from_secs(2));
        let beat = |ago_ms: u64| {
            side.shared.lock().unwrap().heartbeat =
                std::time::Instant::now().checked_sub(Duration::from_millis(ago_ms));
        };
        beat(50);
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        beat(600);
        match side.poll(at(2.0)) {
            LiveSays::Hold(why) => assert!(why.contains("has not been updated for 0.6 s"), "{why}"),
            other => panic!("{other:?}"),
        }
        beat(2100);
        match side.poll(at(2.0)) {
            LiveSays::End(why) => assert!(why.contains("has not been updated for 2.1 s"), "{why}"),
            other => panic!("{other:?}"),
        }
    }

    /// A robot the map sees closer to an obstacle than its radius stands at once, saying
    /// where and how close; past the wait the walk ends; an obstacle that goes in time lets
    /// it walk on.
    #[test]
    fn a_robot_the_map_sees_too_close_to_an_obstacle_stands_then_ends_the_walk() {
        let side = side_on(Cell::Free, Duration::from_millis(50));
        let set = |cell: Cell| {
            let mut sh = side.shared.lock().unwrap();
            let v = sh.version.as_ref().unwrap();
            let mut g = v.filter.grid.clone();
            g.set(44, 40, cell); // (2.2..2.25, 2.0..2.05): 0.2 m ahead of (2, 2)
            let wc = WorldConfig {
                inflation_m: 0.4,
                follow_margin_m: 0.1,
                optimistic_unknown: true,
                goal: side.goal,
            };
            sh.version = Some(Arc::new(
                Version::next(None, g, &wc, &pipeline::Config::default()).unwrap(),
            ));
        };
        set(Cell::Occupied);
        match side.poll(at(2.0)) {
            LiveSays::Hold(why) => assert!(
                why.contains("(2.00, 2.00) is 0.200 m from an obstacle")
                    && why.contains("less than its radius 0.250 m"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        std::thread::sleep(Duration::from_millis(60));
        match side.poll(at(2.0)) {
            LiveSays::End(why) => assert!(why.contains("did not go within"), "{why}"),
            other => panic!("{other:?}"),
        }
        // Gone in time: the robot walks on, and the count starts afresh.
        side.shared.lock().unwrap().pinned = None;
        assert!(matches!(side.poll(at(2.0)), LiveSays::Hold(_)));
        set(Cell::Free);
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().pinned.is_none());
    }

    /// A filter that holds the robot still against its path is said after 2 s and ends the
    /// walk after the wait more, naming where and how close the unseen cells are.
    #[test]
    fn a_filter_that_holds_the_robot_still_ends_the_walk_naming_why() {
        let side = side_on(Cell::Unknown, Duration::from_millis(50));
        let held = |ago: Duration| {
            side.shared.lock().unwrap().held = Some(FilterHeld {
                since: std::time::Instant::now().checked_sub(ago).unwrap(),
                last: std::time::Instant::now(),
                said: false,
            });
        };
        held(Duration::from_millis(500));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        held(HELD_SAID + Duration::from_millis(10));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().held.unwrap().said);
        held(HELD_SAID + Duration::from_millis(60));
        match side.poll(at(2.0)) {
            // The unknown square begins 2.5 m from (2, 2), beyond the 2 m looked at.
            LiveSays::End(why) => assert!(
                why.contains("held the robot at (2.00, 2.00) still for 2 s")
                    && why.contains("2.00 m from cells not seen free"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        // A hold no longer asked (the robot stood or turned since) is over.
        side.shared.lock().unwrap().held = Some(FilterHeld {
            since: std::time::Instant::now() - HELD_SAID - Duration::from_secs(1),
            last: std::time::Instant::now() - Duration::from_secs(1),
            said: true,
        });
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        assert!(side.shared.lock().unwrap().held.is_none());
    }

    /// A hold beside cells not seen free turns the robot towards them (the unknown square
    /// begins 0.2 m east of the disc) for a look phase, held or not meanwhile; then the look
    /// is over.
    #[test]
    fn a_filter_hold_beside_unseen_cells_looks_at_them_for_a_phase() {
        let side = side_on(Cell::Unknown, Duration::from_secs(10));
        side.shared.lock().unwrap().held = Some(FilterHeld {
            since: std::time::Instant::now() - HELD_SAID - Duration::from_millis(10),
            last: std::time::Instant::now(),
            said: false,
        });
        let beside = |says: LiveSays| match says {
            LiveSays::Look { heading, why } => Some((heading, why)),
            _ => None,
        };
        let (heading, _) = beside(side.poll(at(4.3))).expect("a look");
        assert!(heading.abs() < 0.05, "towards the square, east: {heading}");
        let (_, why) = beside(side.poll(at(4.3))).expect("still looking");
        assert!(
            why.contains("beside cells not seen free: looking at them"),
            "{why}"
        );
        side.shared.lock().unwrap().look_unseen = Some((
            std::time::Instant::now() - Duration::from_secs_f64(LOOK_PHASE_S + 0.1),
            heading,
        ));
        side.shared.lock().unwrap().held = None;
        let after = beside(side.poll(at(4.3)));
        assert!(
            after
                .as_ref()
                .is_none_or(|(_, why)| !why.contains("beside cells not seen free")),
            "{after:?}"
        );
        assert!(side.shared.lock().unwrap().look_unseen.is_none());
    }

    /// The last net: a robot that has not moved for the wait plus the grace ends the walk,
    /// naming where and the last reason given; moving on starts the count afresh.
    #[test]
    fn a_robot_that_stands_too_long_ends_the_walk_with_the_last_reason() {
        let side = side_on(Cell::Free, Duration::from_millis(50));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        let stood = |ago: Duration| {
            let mut sh = side.shared.lock().unwrap();
            sh.progress = Some(Progress {
                at: std::time::Instant::now().checked_sub(ago).unwrap(),
                from: [2.0, 2.0],
            });
            sh.last_why = Some("the way is closed (no path)".into());
        };
        stood(PROGRESS_GRACE);
        assert!(matches!(side.poll(at(2.1)), LiveSays::Go));
        stood(PROGRESS_GRACE + Duration::from_millis(60));
        match side.poll(at(2.1)) {
            LiveSays::End(why) => assert!(
                why.contains("has not moved 0.15 m in 10 s at (2.10, 2.00)")
                    && why.contains("(last: the way is closed (no path))"),
                "{why}"
            ),
            other => panic!("{other:?}"),
        }
        // 0.2 m on: walking again.
        assert!(matches!(side.poll(at(2.2)), LiveSays::Go));
    }

    /// Planned through unknown space, the last 1.5 m to the goal waits until the goal is seen
    /// free, the robot first turning to face it, then looking to either side; past the wait
    /// (counted from the first look's end) the walk ends, naming why; a goal seen free is
    /// walked to.
    #[test]
    fn the_last_stretch_waits_for_the_goal_to_be_seen_free() {
        let side = side_on(Cell::Unknown, Duration::from_millis(50));
        assert!(matches!(side.poll(at(2.0)), LiveSays::Go));
        // The goal (5, 2) lies straight ahead of (3.8, 2).
        match side.poll(at(3.8)) {
            LiveSays::Look { heading, why } => {
                assert!(why.contains("not seen free"), "{why}");
                assert!(heading.abs() < 1e-9, "{heading}");
            }
            other => panic!("{other:?}"),
        }
        // Looked at for the first phase and 60 ms of the wait more.
        let started = std::time::Instant::now()
            .checked_sub(Duration::from_secs_f64(LOOK_PHASE_S) + Duration::from_millis(60));
        side.shared.lock().unwrap().goal_unseen = started;
        match side.poll(at(3.8)) {
            LiveSays::End(why) => assert!(why.contains("(5.00, 2.00) is not seen free"), "{why}"),
            other => panic!("{other:?}"),
        }
        let seen = side_on(Cell::Free, Duration::from_millis(50));
        assert!(matches!(seen.poll(at(3.8)), LiveSays::Go));
    }
}
