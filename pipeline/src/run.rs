//! The whole run as one call: perceive a recording (or take a map), check the endpoints,
//! build the barriers, plan; a typed outcome and a typed report. `replay`, `plan`, `deploy`
//! and the benches all go through [`run`]; the binary maps the outcome to files and exit codes.

use std::io::Read;
use std::time::{Duration, Instant};

use crate::barrier::{BarrierError, BarrierSet, BarrierStats};
use crate::grid::{Cell, Inflated, OccupancyGrid, Place};
use crate::perception::{Perception, PerceptionError};
use crate::plan::{NoPath, Outcome, Plan, PlanError, PlanStats, State, Which, World};
use crate::{Config, sim};

/// A start or goal in the planning frame; `theta` free when `None`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Endpoint {
    pub x: f64,
    pub y: f64,
    pub theta: Option<f64>,
}

impl Endpoint {
    pub fn p(&self) -> [f64; 2] {
        [self.x, self.y]
    }
}

/// What the run starts from.
#[derive(Debug)]
pub enum Source<R> {
    /// A recording to perceive (its scene metadata may give start and goal).
    Recording(R),
    /// A map (a map_server map, a generated one), in frame `frame`.
    Map { grid: OccupancyGrid, frame: String },
}

/// A run that could not be carried out: bad input, not a missing path.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Perception(#[from] PerceptionError),
    #[error("the {which} ({x:.3}, {y:.3}) is {why}; {map}")]
    Endpoint {
        which: Which,
        x: f64,
        y: f64,
        why: &'static str,
        /// The map it was placed on: its input, frame and extent.
        map: String,
    },
    #[error(
        "the {which} ({x:.3}, {y:.3}) is {clearance_m:.3} m from an obstacle or unknown space, \
         less than the robot's radius {radius_m} m (`grid.robot_radius_m`): the robot cannot \
         stand there; {map}"
    )]
    TooClose {
        which: Which,
        x: f64,
        y: f64,
        clearance_m: f64,
        radius_m: f64,
        map: String,
    },
    #[error("the {which}: {why}; on the map of {map}")]
    BadEndpoint {
        which: Which,
        why: String,
        map: String,
    },
    #[error("recording metadata digit-planner/scene `{key}`: {why}")]
    Scene { key: &'static str, why: String },
    #[error(transparent)]
    Barrier(#[from] BarrierError),
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// Whether an endpoint can be planned from: `Ok(true)` certified (traversable), `Ok(false)`
/// in the inflated margin (it leaves by an escape edge), `Err` where no plan may start or end:
/// off the map, in an obstacle or unknown space, or closer to one than `robot_radius_m` (the
/// robot's body would overlap it; the escape rule is for the safety distance beyond the
/// radius, not for the robot's own footprint). `map` names the map (its input and frame).
pub fn classify(
    which: Which,
    p: [f64; 2],
    grid: &OccupancyGrid,
    inflated: &Inflated,
    robot_radius_m: f64,
    map: &str,
) -> Result<bool, RunError> {
    let (lo, hi) = (grid.origin, grid.max_corner());
    let map = format!(
        "the map of {map} spans x {:.2}..{:.2} m, y {:.2}..{:.2} m",
        lo[0], hi[0], lo[1], hi[1]
    );
    let place = inflated.place(grid, p);
    let why = match place {
        Place::Traversable | Place::Margin => {
            let clearance_m = grid.clearance_at(p, robot_radius_m);
            if clearance_m < robot_radius_m {
                return Err(RunError::TooClose {
                    which,
                    x: p[0],
                    y: p[1],
                    clearance_m,
                    radius_m: robot_radius_m,
                    map,
                });
            }
            return Ok(place == Place::Traversable);
        }
        Place::OffMap => "off the map",
        Place::Obstacle => "inside an obstacle",
        Place::Unknown => "in unknown space (never seen by the sensors)",
    };
    Err(RunError::Endpoint {
        which,
        x: p[0],
        y: p[1],
        why,
        map,
    })
}

/// How the planning ended.
#[derive(Debug, Clone)]
pub enum RunOutcome {
    Solved(Plan),
    /// No path: why, in words, and the search's figures and tree.
    NoPath {
        why: NoPath,
        reason: String,
        stats: PlanStats,
        edges: Vec<([f64; 2], [f64; 2])>,
    },
    /// No start or goal was given (nor in the recording): the map and barriers are the job.
    NotAsked,
}

/// Milliseconds per stage.
#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Timings {
    pub ingest: f64,
    pub ground: f64,
    pub grid: f64,
    pub barriers: f64,
    pub plan: f64,
    pub total: f64,
}

fn ms(d: Duration) -> f64 {
    (d.as_secs_f64() * 1e6).round() / 1e3
}

/// Everything a run made.
#[derive(Debug)]
pub struct Run {
    pub grid: OccupancyGrid,
    pub inflated: Inflated,
    pub barriers: BarrierSet,
    pub barrier_stats: BarrierStats,
    /// Stage one's result (its grid moved to `grid`); `None` for a map.
    pub perception: Option<Perception>,
    /// The planning frame.
    pub frame: String,
    pub start: Option<Endpoint>,
    pub goal: Option<Endpoint>,
    /// The endpoints in the inflated margin (they leave by escape edges).
    pub margin: Vec<Which>,
    pub outcome: RunOutcome,
    pub timings: Timings,
}

impl Run {
    /// The world the plan was made and checked in.
    pub fn world(&self) -> World<'_> {
        World::new(&self.grid, &self.inflated, &self.barriers)
    }

    pub fn plan(&self) -> Option<&Plan> {
        match &self.outcome {
            RunOutcome::Solved(p) => Some(p),
            _ => None,
        }
    }

    /// The search's figures, solved or not (`None`: no search ran).
    pub fn plan_stats(&self) -> Option<&PlanStats> {
        match &self.outcome {
            RunOutcome::Solved(p) => Some(&p.stats),
            RunOutcome::NoPath { stats, .. } => Some(stats),
            RunOutcome::NotAsked => None,
        }
    }

    /// The search tree's edges, for figures.
    pub fn tree(&self) -> &[([f64; 2], [f64; 2])] {
        match &self.outcome {
            RunOutcome::Solved(p) => &p.edges,
            RunOutcome::NoPath { edges, .. } => edges,
            RunOutcome::NotAsked => &[],
        }
    }

    /// The recorded trajectory in the plane (empty for a map).
    pub fn trail(&self) -> Vec<[f64; 2]> {
        self.perception.as_ref().map_or_else(Vec::new, |p| {
            p.summary
                .trajectory
                .iter()
                .map(|(_, t)| [t.translation.x, t.translation.y])
                .collect()
        })
    }
}

/// The scene's start or goal from a recording's `digit-planner/scene` metadata.
fn scene_endpoint(p: &Perception, key: &'static str) -> Result<Option<Endpoint>, RunError> {
    let Some(text) = p
        .summary
        .metadata
        .get(sim::SCENE_METADATA)
        .and_then(|m| m.get(key))
    else {
        return Ok(None);
    };
    let bad = |why: String| RunError::Scene { key, why };
    let planning = &p.summary.frames.planning;
    if let Some(theirs) = p
        .summary
        .metadata
        .get(sim::SCENE_METADATA)
        .and_then(|m| m.get("frame_id"))
        && theirs != planning
    {
        return Err(bad(format!(
            "is in frame `{theirs}`, but the planning frame is `{planning}`: give --start and --goal in `{planning}`, or plan in `{theirs}` (--frame {theirs})"
        )));
    }
    let v: Vec<f64> = serde_json::from_str(text).map_err(|e| bad(e.to_string()))?;
    if v.iter().any(|x| !x.is_finite()) {
        return Err(bad(format!("not finite: {text}")));
    }
    match v.as_slice() {
        [x, y] => Ok(Some(Endpoint {
            x: *x,
            y: *y,
            theta: None,
        })),
        [x, y, t] => Ok(Some(Endpoint {
            x: *x,
            y: *y,
            theta: Some(*t),
        })),
        _ => Err(bad(format!("must be [x, y] or [x, y, theta], got {text}"))),
    }
}

/// The endpoints given, classified on the map: those whose cells the barriers must certify,
/// and those that lie in the inflation margin (walked out of, not certified).
fn classify_ends(
    start: &Option<Endpoint>,
    goal: &Option<Endpoint>,
    grid: &OccupancyGrid,
    inflated: &crate::grid::Inflated,
    cfg: &Config,
    map: &str,
) -> Result<(Vec<[f64; 2]>, Vec<Which>), RunError> {
    let (mut certified, mut margin) = (Vec::new(), Vec::new());
    for (which, e) in [(Which::Start, start), (Which::Goal, goal)] {
        if let Some(e) = e {
            if classify(which, e.p(), grid, inflated, cfg.grid.robot_radius_m, map)? {
                certified.push(e.p());
            } else {
                margin.push(which);
            }
        }
    }
    Ok((certified, margin))
}

/// Plans from `s` to `g` on `world`: a path, or why there is none (a bad endpoint an error
/// naming `map`).
fn plan_run(
    world: &World<'_>,
    s: Endpoint,
    g: Endpoint,
    cfg: &Config,
    seed: u64,
    map: String,
) -> Result<RunOutcome, RunError> {
    let out = crate::plan::plan_between(world, s.p(), s.theta, g.p(), g.theta, &cfg.plan, seed)?;
    Ok(match out {
        Outcome::Solved(p) => RunOutcome::Solved(p),
        Outcome::NoPath { why, stats, edges } => RunOutcome::NoPath {
            reason: why.explain(&stats),
            why,
            stats,
            edges,
        },
        Outcome::BadEndpoint { which, why } => {
            return Err(RunError::BadEndpoint { which, why, map });
        }
    })
}

/// Perceives (or takes the map), checks the endpoints, builds the barriers and plans.
/// `start`/`goal` override the recording's scene. `cfg` must have passed `Config::validate`.
pub fn run<R: Read>(
    name: &str,
    source: Source<R>,
    cfg: &Config,
    start: Option<Endpoint>,
    goal: Option<Endpoint>,
    seed: u64,
) -> Result<Run, RunError> {
    let started = Instant::now();
    let mut timings = Timings::default();
    let (grid, perception, frame, start, goal) = match source {
        Source::Recording(r) => {
            let mut p = crate::perception::perceive(r, name, cfg)?;
            (timings.ingest, timings.ground, timings.grid) =
                (ms(p.ingest), ms(p.ground), ms(p.grid_time));
            let start = match start {
                Some(s) => Some(s),
                None => scene_endpoint(&p, "start")?,
            };
            let goal = match goal {
                Some(g) => Some(g),
                None => scene_endpoint(&p, "goal")?,
            };
            let grid = std::mem::replace(
                &mut p.grid,
                OccupancyGrid::new([0.0, 0.0], 1.0, 0, 0, Cell::Unknown),
            );
            let frame = p.summary.frames.planning.clone();
            (grid, Some(p), frame, start, goal)
        }
        Source::Map { grid, frame } => (grid, None, frame, start, goal),
    };
    let inflated = crate::grid::inflate(&grid, cfg.inflation_m);
    let map = format!("{name} (frame `{frame}`)");
    let (certified, margin) = classify_ends(&start, &goal, &grid, &inflated, cfg, &map)?;
    let tb = Instant::now();
    let (barriers, barrier_stats) =
        crate::barrier::build_barriers(&grid, &inflated, &certified, &cfg.barrier)?;
    timings.barriers = ms(tb.elapsed());
    let tp = Instant::now();
    let outcome = match (start, goal) {
        (Some(s), Some(g)) => {
            let world = World::new(&grid, &inflated, &barriers);
            plan_run(&world, s, g, cfg, seed, map)?
        }
        _ => RunOutcome::NotAsked,
    };
    timings.plan = ms(tp.elapsed());
    timings.total = ms(started.elapsed());
    Ok(Run {
        grid,
        inflated,
        barriers,
        barrier_stats,
        perception,
        frame,
        start,
        goal,
        margin,
        outcome,
        timings,
    })
}

/// The world a follower's safety filter checks against: the run's map inflated by
/// `inflation_m` and barriers certified for it. A path to follow is planned `margin` further
/// out (a run at `inflation_m + margin`), so that pose noise, gait sway and tracking error have
/// room before the filter must brake.
#[derive(Debug)]
pub struct FilterWorld {
    pub inflated: Inflated,
    pub barriers: BarrierSet,
}

impl FilterWorld {
    pub fn new(run: &Run, inflation_m: f64, cfg: &Config) -> Result<Self, RunError> {
        let inflated = crate::grid::inflate(&run.grid, inflation_m);
        let points: Vec<[f64; 2]> = [run.start, run.goal]
            .into_iter()
            .flatten()
            .map(|e| e.p())
            .filter(|p| inflated.place(&run.grid, *p) == Place::Traversable)
            .collect();
        let (barriers, _) =
            crate::barrier::build_barriers(&run.grid, &inflated, &points, &cfg.barrier)?;
        Ok(FilterWorld { inflated, barriers })
    }

    pub fn world<'a>(&'a self, run: &'a Run) -> World<'a> {
        World::new(&run.grid, &self.inflated, &self.barriers)
    }
}

/// The waypoints Digit walks to: from each kept waypoint, the farthest later one (at most
/// `max_leg_m` away) whose straight leg passes the edge check again, because Digit walks the
/// legs straight. Escape edges are kept as they are.
pub fn legs(world: &World<'_>, plan: &Plan, max_leg_m: f64) -> Vec<State> {
    let path = &plan.waypoints;
    let escapes = (plan.stats.escape_start, plan.stats.escape_goal);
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

/// The input of a run, for the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct InputInfo {
    pub name: String,
    pub kind: &'static str,
    /// SHA-256 of the input file (for a map: of its YAML and image), hex.
    pub sha256: String,
    pub bytes: u64,
}

/// Stage one's figures (`null` in the report for a map).
#[derive(Debug, Clone, serde::Serialize)]
pub struct PerceptionReport {
    pub clouds: usize,
    pub points_in: usize,
    pub points_valid: usize,
    pub ground_points: usize,
    pub obstacle_points: usize,
    pub dropped_invalid: usize,
    pub dropped_near: usize,
    pub skipped_no_tf: usize,
    pub skipped_undecodable: usize,
    pub tf_messages: usize,
    pub messages: usize,
    pub max_pending_clouds: usize,
    pub planes_fitted: usize,
    pub planes_last_good: usize,
    pub planes_floor_height: usize,
    pub floor: Option<crate::ground::Floor>,
    pub frames: crate::ingest::Frames,
    pub sensors: std::collections::BTreeMap<String, crate::ingest::SensorInfo>,
    pub damage: Vec<crate::ingest::Damage>,
    pub trajectory_poses: usize,
    pub last_cloud_ns: u64,
    pub warnings: Vec<String>,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct GridReport {
    pub resolution_m: f64,
    pub width: usize,
    pub height: usize,
    pub origin: [f64; 2],
    pub occupied_cells: usize,
    pub free_cells: usize,
    pub unknown_cells: usize,
    pub inflation_m: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct PlanReport {
    /// `solved`, `no_path` or `not_asked`.
    pub status: &'static str,
    /// Why there is no path (`null` when solved).
    pub reason: Option<String>,
    pub start: Option<Endpoint>,
    pub goal: Option<Endpoint>,
    pub endpoints_in_inflated_margin: Vec<Which>,
    /// The search's figures (`null` when no search ran).
    pub stats: Option<PlanStats>,
    pub waypoints: usize,
}

/// `report.json`: every key in every branch (`null` where it does not apply).
#[derive(Debug, Clone, serde::Serialize)]
pub struct Report {
    pub version: &'static str,
    /// Names this run's files: the input's hash, the seed and the time the run ended.
    pub run_id: String,
    pub input: InputInfo,
    pub seed: u64,
    pub frame: String,
    /// The outputs' stamp (nanoseconds since the epoch).
    pub stamp_ns: u64,
    pub timings_ms: Timings,
    pub perception: Option<PerceptionReport>,
    pub grid: GridReport,
    pub barriers: BarrierStats,
    pub plan: PlanReport,
    /// The config the run used, after the file, the preset and the flags.
    pub config: Config,
    /// A live map's session (`map --robot`): what the map took, and per stream its frames,
    /// points, drops, damaged and refused frames, restarts, staleness and latency.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub live: Option<serde_json::Value>,
}

impl Run {
    /// The report of this run.
    pub fn report(&self, input: InputInfo, cfg: &Config, seed: u64, stamp_ns: u64) -> Report {
        let perception = self.perception.as_ref().map(|p| {
            let s = &p.summary.stats;
            PerceptionReport {
                clouds: s.clouds,
                points_in: s.points_in,
                points_valid: s.points_valid,
                ground_points: p.ground_points,
                obstacle_points: p.obstacle_points,
                dropped_invalid: s.dropped_invalid,
                dropped_near: s.dropped_near,
                skipped_no_tf: s.skipped_no_tf,
                skipped_undecodable: s.skipped_undecodable,
                tf_messages: s.tf_messages,
                messages: s.messages,
                max_pending_clouds: s.max_pending,
                planes_fitted: p.planes[0],
                planes_last_good: p.planes[1],
                planes_floor_height: p.planes[2],
                floor: p.floor.clone(),
                frames: p.summary.frames.clone(),
                sensors: p.summary.sensors.clone(),
                damage: p.summary.damage.clone(),
                trajectory_poses: p.summary.trajectory.len(),
                last_cloud_ns: p.last_cloud_ns,
                warnings: p.summary.warnings.clone(),
            }
        });
        let g = &self.grid;
        let (status, reason) = match &self.outcome {
            RunOutcome::Solved(_) => ("solved", None),
            RunOutcome::NoPath { reason, .. } => ("no_path", Some(reason.clone())),
            RunOutcome::NotAsked => (
                "not_asked",
                Some("no start and goal (give --start and --goal, or a recording with a digit-planner/scene record): stopped after stage two".into()),
            ),
        };
        Report {
            version: env!("CARGO_PKG_VERSION"),
            run_id: format!(
                "{}-{seed}-{stamp_ns}",
                &input.sha256[..input.sha256.len().min(12)]
            ),
            input,
            seed,
            frame: self.frame.clone(),
            stamp_ns,
            timings_ms: self.timings,
            perception,
            grid: GridReport {
                resolution_m: g.resolution_m,
                width: g.width,
                height: g.height,
                origin: g.origin,
                occupied_cells: g.count(Cell::Occupied),
                free_cells: g.count(Cell::Free),
                unknown_cells: g.count(Cell::Unknown),
                inflation_m: cfg.inflation_m,
            },
            barriers: self.barrier_stats.clone(),
            plan: PlanReport {
                status,
                reason,
                start: self.start,
                goal: self.goal,
                endpoints_in_inflated_margin: self.margin.clone(),
                stats: self.plan_stats().cloned(),
                waypoints: self.plan().map_or(0, |p| p.waypoints.len()),
            },
            config: cfg.clone(),
            live: None,
        }
    }
}
