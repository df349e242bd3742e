//! What a live walk shows a viewer while it walks: a [`Snapshot`] of the world in force (the
//! version, the path, the map's obstacle points, the robot's frame and the walk's state), made
//! by the world thread at most every [`VIEW_EVERY`] and only when something in it changed.
//!
//! The rule: the drive loop never waits for a viewer. The world thread hands each snapshot to
//! a `watch` channel (the latest replaces one not yet taken, so a slow viewer sees fewer
//! snapshots, never a queue) and whoever draws it does so on a thread of its own.

use super::*;

/// The shortest time between two snapshots (a viewer's map refreshes at most at 2 Hz).
pub const VIEW_EVERY: Duration = Duration::from_millis(500);

/// The world of a live walk as a viewer sees it.
#[derive(Debug)]
pub struct Snapshot {
    /// The version in force: the filter's grid and barriers are what guard the robot.
    pub version: Arc<Version>,
    /// The path in force (world), empty before the first.
    pub path: Vec<Pose2>,
    pub goal: [f64; 2],
    /// The obstacle points the map holds now.
    pub points: Vec<[f32; 3]>,
    /// The robot's base in the map's frame at its last frame.
    pub base: Option<[f64; 3]>,
    /// The walk's state in words, and whether it is a fault or a wait.
    pub state: String,
    pub warning: bool,
}

/// Where a live walk's snapshots go: the latest replaces one not yet taken.
pub type ViewSender = watch::Sender<Option<Arc<Snapshot>>>;

/// The walk's state in words, from what the world thread and the drive loop share.
pub(super) fn state_of(sh: &Shared) -> (String, bool) {
    if let Some(end) = &sh.end {
        return (format!("ending: {end}"), true);
    }
    if let Some(c) = &sh.closed {
        return match c.mover {
            Some([x, y]) => (
                format!(
                    "waiting for what moves at ({x:.2}, {y:.2}) to leave the way: {}",
                    c.why
                ),
                true,
            ),
            None => (
                format!(
                    "the way is closed ({}); replanning on the newest map",
                    c.why
                ),
                true,
            ),
        };
    }
    if sh.path.is_empty() {
        return ("mapping: waiting for the first path".into(), false);
    }
    ("walking".into(), false)
}

/// What the world thread keeps to throttle its snapshots: when it last made one, and of what
/// (the version's number, the replans made, the state).
#[derive(Debug, Default)]
pub(super) struct Shown {
    at: Option<std::time::Instant>,
    of: Option<(u64, u64, String)>,
}

impl Shown {
    /// A snapshot for `tx` if one is due: [`VIEW_EVERY`] after the last, and something changed.
    pub(super) fn snapshot(
        &mut self,
        tx: &ViewSender,
        shared: &Mutex<Shared>,
        map: &LiveMap,
        goal: [f64; 2],
    ) {
        if self.at.is_some_and(|t| t.elapsed() < VIEW_EVERY) {
            return;
        }
        let (version, path, state, warning, replans) = {
            let sh = shared
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            let Some(v) = sh.version.clone() else { return };
            let (state, warning) = state_of(&sh);
            (v, sh.path.clone(), state, warning, sh.n_replans)
        };
        let of = (version.number, replans, state.clone());
        if self.of.as_ref() == Some(&of) {
            return;
        }
        self.at = Some(std::time::Instant::now());
        self.of = Some(of);
        tx.send_replace(Some(Arc::new(Snapshot {
            version,
            path,
            goal,
            points: map.obstacle_sample(),
            base: map.last_base,
            state,
            warning,
        })));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn closed(mover: Option<[f64; 2]>) -> Closed {
        Closed {
            since: Instant::now(),
            why: "segment 2 blocked".into(),
            counted: 0,
            mover,
        }
    }

    #[test]
    fn the_state_names_the_end_before_a_closed_way_and_a_mover_by_where_it_is() {
        let mut sh = Shared::default();
        assert_eq!(state_of(&sh).0, "mapping: waiting for the first path");
        let p = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        sh.path = vec![p; 2];
        assert_eq!(state_of(&sh), ("walking".into(), false));
        sh.closed = Some(closed(None));
        assert!(
            state_of(&sh)
                .0
                .starts_with("the way is closed (segment 2 blocked)")
        );
        sh.closed = Some(closed(Some([1.0, 2.5])));
        let (s, warning) = state_of(&sh);
        assert!(s.contains("(1.00, 2.50)") && warning, "{s}");
        sh.end = Some("the goal became occupied".into());
        assert_eq!(state_of(&sh).0, "ending: the goal became occupied");
    }
}
