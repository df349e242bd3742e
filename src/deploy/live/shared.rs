//! What the world thread and the drive loop share (`Shared`, behind one mutex), and the
//! timings both keep: a map older than `MAP_STALE` stands the robot; replans of a blocked path
//! or a closed way run at most every `REPLAN_EVERY`; the walk's bound (`deadline`).

use super::*;

/// What the world thread and the drive loop share.
#[derive(Debug, Default)]
pub(super) struct Shared {
    /// Told when a new path, a hold or an end is set (the drive loop ticks at once).
    pub(super) news: Arc<tokio::sync::Notify>,
    /// When the world thread last went round its loop (it does at least every 100 ms): a map
    /// that stops being updated stands the robot like a stale stream.
    pub(super) heartbeat: Option<std::time::Instant>,
    /// The streams that delivered a frame to the map, and those the first path waits for.
    pub(super) seen: std::collections::BTreeSet<String>,
    pub(super) expected: std::collections::BTreeSet<String>,
    /// Each stream's sensor kind, where its source told it (else from its name).
    pub(super) kinds: std::collections::BTreeMap<String, SensorKind>,
    /// Events for the session recording (when, topic, what), written by the world thread.
    pub(super) events: Vec<Event>,
    pub(super) version: Option<Arc<Version>>,
    /// The robot's latest pose, as the drive loop saw it.
    pub(super) pose: Option<Pose2>,
    /// The path in force (world), the segment the robot is on, and the world it was planned
    /// on (which checks it).
    pub(super) path: Vec<Pose2>,
    pub(super) seg: usize,
    pub(super) planned_on: PlannedOn,
    /// A new path for the drive loop to take.
    pub(super) new_path: Option<Vec<Pose2>>,
    /// The way is closed, if it is.
    pub(super) closed: Option<Closed>,
    pub(super) end: Option<String>,
    pub(super) replans: Vec<Replan>,
    /// Failed retries while the way was closed (not listed in `replans`).
    pub(super) quiet_retries: u64,
    /// Frames refused for stamps ahead of our clock (`world::STAMPS_AHEAD_S`).
    pub(super) stamped_ahead: u64,
    /// Frames stamped no later than their stream's last (`world::StampSays::Still`).
    pub(super) stamped_still: u64,
    pub(super) updates: Vec<MapUpdate>,
    /// Replans made, for their seeds.
    pub(super) n_replans: u64,
    /// When the walk must end, recomputed at each replan, and the latest it may be.
    pub(super) deadline: Option<Instant>,
    pub(super) cap: Option<Instant>,
    /// When the last replan of a path blocked where the robot is, or of a closed way, ran.
    pub(super) last_replan: Option<Instant>,
    /// Since when the robot has stood near a goal it has not seen free.
    pub(super) goal_unseen: Option<std::time::Instant>,
    /// Since when the map has seen the robot closer to an obstacle than its radius.
    pub(super) pinned: Option<std::time::Instant>,
    /// Since when the filter has held the robot still while its path asked it to walk.
    pub(super) held: Option<FilterHeld>,
    /// Since when, and towards which heading, the robot looks at the cells not seen free that
    /// held it (`LOOK_PHASE_S` a look).
    pub(super) look_unseen: Option<(std::time::Instant, f64)>,
    /// Where and since when the robot stands (the walk's last net), and the last reason the
    /// console was given for standing.
    pub(super) progress: Option<Progress>,
    pub(super) last_why: Option<String>,
}

/// The filter holding the robot still against its path: since when, till when, and whether
/// the console has been told.
#[derive(Debug, Clone, Copy)]
pub(super) struct FilterHeld {
    pub(super) since: std::time::Instant,
    /// The last command it held (a hold that stopped being asked is over).
    pub(super) last: std::time::Instant,
    pub(super) said: bool,
}

/// The walk bound for `path` from now: three times it at the walking speed plus 40 s; never
/// past `cap` (twice the first path's bound from the walk's start, so that replans cannot put
/// it off for ever).
pub(super) fn deadline(path: &[Pose2], speed_mps: f64, cap: Option<Instant>) -> Instant {
    let len = super::super::path_length_m(path);
    let t = Instant::now() + Duration::from_secs_f64(3.0 * len / speed_mps.max(0.05) + 40.0);
    cap.map_or(t, |c| t.min(c))
}

/// A live map not updated for this long stands the robot.
pub(super) const MAP_STALE: Duration = Duration::from_millis(500);

/// The filter holds the robot still when the path asks for more than this and the filter lets
/// through less than a fifth of it.
pub(super) const HELD_ASKED_MPS: f64 = 0.05;

/// The shortest time between two replans of a path blocked where the robot is, or of a way
/// that is closed: a retry at every version (25 a second with a LiDAR and two depth cameras),
/// each failure with a fresh barrier fit, starves the control loop.
pub(super) const REPLAN_EVERY: Duration = Duration::from_millis(200);

/// A way the map closed: since when, why, and the failed replans counted so far (two in a row
/// end the walk).
#[derive(Debug, Clone)]
pub(super) struct Closed {
    pub(super) since: Instant,
    pub(super) why: String,
    pub(super) counted: u32,
    /// The nearest mover on the path left (a person in a doorway), when one closes it: the
    /// robot looks at it and waits `LiveConfig::wait_movers` for it to go.
    pub(super) mover: Option<[f64; 2]>,
}

/// How near the path left a mover closes the way (m): a person standing in it, or beside it
/// closer than the robot's inflation.
pub(super) const MOVER_ON_PATH_M: f64 = 1.0;

/// An event of the walk for the session recording: when, its topic, what.
#[derive(Debug, Clone)]
pub(super) struct Event {
    pub(super) at: std::time::Instant,
    pub(super) topic: &'static str,
    pub(super) value: serde_json::Value,
}
