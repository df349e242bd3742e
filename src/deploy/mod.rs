//! The deploy loop: plan from the robot's pose on a recording or a map, then walk the robot
//! to the goal under the recovery policy, within a bound, and stand it on every way out.
//!
//! The parts, in the order a deploy uses them:
//! * [`plan_from`]: the robot's pose (world frame) into the planning frame, the run (planned
//!   `follow_margin_m` further out in velocity mode), refusals of a start the robot cannot be
//!   moved from, and the path in the world frame ([`DeployPlan`]).
//! * [`walk`]: one entry for both modes. Velocity following walks in the one walk loop,
//!   [`live::walk_live`], on the plan's map held fixed ([`live::Frames::Fixed`], the plan's
//!   path walked first): the same preflight, CBF filter ([`CbfFilter`] on the version's
//!   filter world), recovery policy, walk bound, report and exit codes as `deploy --live`.
//!   Goto following ([`walk_goto`]) sends one `action-goto` per leg under the robot-stop
//!   policy and the bound. Each stands the robot on every way out; a lost link or a silent
//!   pose stream is met by standing it over a new connection ([`Connector`]).

mod filter;
mod frames;
mod goto;
pub mod live;

use std::future::Future;
use std::io::Read;
use std::pin::Pin;
use std::time::{Duration, Instant};

use digit_bridge::client::{Client, ClientError, ConnectOptions};
use digit_bridge::follow::{self, FollowConfig, FollowError, FollowStats, Progress};
use digit_bridge::protocol::{Mobility, Pose2};
use digit_bridge::velocity::{Step, Tick, VelocityConfig};
use pipeline::plan::{State, Which};
use pipeline::run::{Endpoint, Run, RunError, RunOutcome, Source};

pub use filter::CbfFilter;
pub use frames::WorldFromMap;
pub use goto::*;

/// How the path is walked.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Follow {
    /// Streamed `action-move` under the CBF filter, then one settling goto.
    Velocity,
    /// One `action-goto` per leg.
    Goto,
}

/// A deploy's settings (the planning config aside).
#[derive(Debug, Clone)]
pub struct DeployConfig {
    pub follow: Follow,
    /// The velocity follower's settings; its speed is the walking speed in both modes, its
    /// priority the privilege's.
    pub velocity: VelocityConfig,
    /// Paths to follow by velocity are planned this much further out than the inflation (m).
    pub follow_margin_m: f64,
    pub world_from_map: WorldFromMap,
    /// The goal in the planning frame.
    pub goal: Endpoint,
    pub seed: u64,
}

impl DeployConfig {
    /// The values, checked once before anything is planned or sent.
    pub fn check(&self, limits: &pipeline::config::RobotConfig) -> Result<(), DeployError> {
        let v = &self.velocity;
        if !(v.speed_mps > 0.0 && v.speed_mps.is_finite()) {
            return Err(DeployError::Option {
                option: "--speed-mps",
                value: v.speed_mps,
                want: "positive",
            });
        }
        for (option, value, key, limit) in [
            (
                "--speed-mps",
                v.speed_mps,
                "robot.max_speed_mps",
                limits.max_speed_mps,
            ),
            (
                "the follower's turn rate",
                v.omega_max,
                "robot.max_turn_rps",
                limits.max_turn_rps,
            ),
        ] {
            if value > limit {
                return Err(DeployError::AboveLimit {
                    option,
                    value,
                    key,
                    limit,
                });
            }
        }
        if !(self.follow_margin_m >= 0.0 && self.follow_margin_m.is_finite()) {
            return Err(DeployError::Option {
                option: "--follow-margin-m",
                value: self.follow_margin_m,
                want: ">= 0",
            });
        }
        v.check().map_err(DeployError::Follower)
    }
}

/// Digit's own obstacle avoidance as the config's `[robot]` sets it: what every motion sends.
pub fn mobility(cfg: &pipeline::Config) -> Mobility {
    Mobility {
        avoid_obstacles: cfg.robot.avoid_obstacles,
        obstacle_threshold_m: cfg.obstacle_threshold_m(),
    }
}

/// Digit's own avoidance would stop short of the goal: nothing is sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "refusing to walk: the goal ({x:.3}, {y:.3}) is {clearance_m:.3} m from an obstacle, closer than the robot's radius {radius_m} m plus Digit's obstacle threshold {threshold_m} m (`robot.obstacle_threshold_m`): the robot's own avoidance would stop short of it; move the goal, or lower the threshold; nothing sent"
)]
pub struct AvoidanceWouldStop {
    pub x: f64,
    pub y: f64,
    pub clearance_m: f64,
    pub radius_m: f64,
    pub threshold_m: f64,
}

/// Says on the console that Digit's own avoidance is off (the config's `robot.avoid_obstacles
/// = false`), with the manual's warning; every walk with it off does.
pub fn warn_if_avoidance_off(m: &Mobility) {
    if !m.avoid_obstacles {
        tracing::warn!(
            "Digit's own obstacle avoidance is OFF (robot.avoid_obstacles = false): only our CBF filter stands between the robot and what our map does not hold. Agility's manual: \"Disabling avoid-obstacles is not advised and can lead to unsafe behavior.\""
        );
    }
}

/// The robot's own avoidance keeps `radius + threshold` from obstacles: a goal closer than
/// that to a known obstacle of `grid` (occupied cells only: unknown space is not an obstacle
/// Digit sees) is one it would stop short of. The path's other points keep the planner's
/// inflation (the config checks that `radius + threshold <= inflation_m`), and an escape edge
/// towards the goal gets no closer than the goal itself, so the goal is the one point to
/// check. `Ok` with avoidance off.
pub fn avoidance_preflight(
    grid: &pipeline::grid::OccupancyGrid,
    goal: [f64; 2],
    radius_m: f64,
    m: &Mobility,
) -> Result<(), AvoidanceWouldStop> {
    if !m.avoid_obstacles {
        return Ok(());
    }
    let reach = radius_m + m.obstacle_threshold_m;
    let clearance_m = grid.obstacle_clearance_at(goal, reach);
    if clearance_m < reach {
        return Err(AvoidanceWouldStop {
            x: goal[0],
            y: goal[1],
            clearance_m,
            radius_m,
            threshold_m: m.obstacle_threshold_m,
        });
    }
    Ok(())
}

fn seen(s: &bool) -> &'static str {
    if *s {
        " (seen running)"
    } else {
        " (not confirmed within 1 s)"
    }
}

/// Why a deploy ended without the robot at the goal.
#[derive(Debug, thiserror::Error)]
pub enum DeployError {
    #[error("{option} {value}: must be {want}")]
    Option {
        option: &'static str,
        value: f64,
        want: &'static str,
    },
    #[error("{option} {value}: above the robot's limit {key} = {limit} (the config's [robot])")]
    AboveLimit {
        option: &'static str,
        value: f64,
        key: &'static str,
        limit: f64,
    },
    #[error("--rate-hz / --speed-mps: {0}")]
    Follower(digit_bridge::follow::SettingError),
    /// The robot's pose is not where a plan may start (off the map, in an obstacle or unknown
    /// space): nothing sent.
    #[error("refusing to move the robot: {0}; check --map-to-world")]
    StartRefused(RunError),
    /// The robot is closer to an obstacle than its radius: nothing sent.
    #[error(
        "refusing to move the robot: {0}; its body may already touch the obstacle, so no \
         motion is sent: move it clear by hand (or check --map-to-world); nothing sent"
    )]
    StartTooClose(RunError),
    #[error("{0}; nothing sent")]
    Run(RunError),
    /// Digit's own avoidance would not let the robot reach the goal: nothing sent.
    #[error(transparent)]
    Avoidance(#[from] AvoidanceWouldStop),
    #[error(transparent)]
    Client(#[from] ClientError),
    #[error(transparent)]
    Follow(#[from] FollowError),
    /// A lost link or a silent pose stream, after which the robot was stood over a new
    /// connection.
    #[error("{fault}; reconnected and stood the robot at ({x:.2}, {y:.2})")]
    Recovered { fault: FollowError, x: f64, y: f64 },
    #[error("{fault}, and the robot could not be stood over a new connection: {why}")]
    NotRecovered {
        fault: FollowError,
        why: FollowError,
    },
    #[error(
        "the walk took longer than its bound of {bound_s:.0} s (3 x {length_m:.2} m at {speed_mps} m/s, plus 40 s for recovery): the robot was told to stand{} and left standing",
        seen(seen_running)
    )]
    Bound {
        bound_s: f64,
        length_m: f64,
        speed_mps: f64,
        seen_running: bool,
    },
    /// The shutdown future completed (a signal, by its name).
    #[error(
        "{signal}: the robot was told to stand{} and left standing",
        seen(seen_running)
    )]
    Shutdown {
        signal: &'static str,
        seen_running: bool,
    },
}

impl DeployError {
    /// How a walk ended, in one word for reports: the follower's fault's kind
    /// ([`FollowError::kind`]: `robot_stopped`, `stale_pose`, `link`, ...), `bound`, `signal`,
    /// or `error` for the rest.
    pub fn kind(&self) -> &'static str {
        match self {
            DeployError::Follow(f)
            | DeployError::Recovered { fault: f, .. }
            | DeployError::NotRecovered { fault: f, .. } => f.kind(),
            DeployError::Bound { .. } => "bound",
            DeployError::Shutdown { .. } => "signal",
            _ => "error",
        }
    }
}

/// A plan to walk: the run, and its path in the world frame, whole and as legs.
#[derive(Debug)]
pub struct DeployPlan {
    pub run: Run,
    /// Every waypoint of the path (world frame): what velocity following tracks.
    pub path: Vec<Pose2>,
    /// The path cut into legs of at most 1 m (world frame): what goto mode sends.
    pub legs: Vec<Pose2>,
}

impl DeployPlan {
    /// What the robot walks in `follow` mode, from `pose` (where it stands now).
    pub fn to_walk(&self, follow: Follow, pose: Pose2) -> Vec<Pose2> {
        let mut p = match follow {
            Follow::Velocity => self.path.clone(),
            Follow::Goto => self.legs.clone(),
        };
        if let Some(first) = p.first_mut() {
            *first = pose;
        }
        p
    }
}

/// How planning from the robot's pose ended.
#[derive(Debug)]
pub enum Planned {
    Path(Box<DeployPlan>),
    /// No path exists: nothing is sent (exit 2).
    NoPath {
        reason: String,
    },
}

fn pose_in_map(s: &State) -> Pose2 {
    Pose2 {
        x: s.x,
        y: s.y,
        yaw: s.theta,
    }
}

/// Plans from the robot's pose (world frame) on `source` (named `name`): the run is planned
/// `follow_margin_m` further out in velocity mode.
pub fn plan_from<R: Read>(
    name: &str,
    source: Source<R>,
    cfg: &pipeline::Config,
    d: &DeployConfig,
    pose_in_world: Pose2,
) -> Result<Planned, DeployError> {
    let start = d.world_from_map.to_map(pose_in_world);
    let start = Endpoint {
        x: start.x,
        y: start.y,
        theta: Some(start.yaw),
    };
    let mut plan_cfg = cfg.clone();
    if d.follow == Follow::Velocity {
        plan_cfg.inflation_m += d.follow_margin_m;
    }
    let run = match pipeline::run::run(name, source, &plan_cfg, Some(start), Some(d.goal), d.seed) {
        Ok(r) => r,
        Err(
            e @ RunError::Endpoint {
                which: Which::Start,
                ..
            },
        ) => {
            return Err(DeployError::StartRefused(e));
        }
        Err(
            e @ RunError::TooClose {
                which: Which::Start,
                ..
            },
        ) => {
            return Err(DeployError::StartTooClose(e));
        }
        Err(e) => return Err(DeployError::Run(e)),
    };
    avoidance_preflight(
        &run.grid,
        [d.goal.x, d.goal.y],
        cfg.grid.robot_radius_m,
        &d.velocity.mobility,
    )?;
    let Some(planned) = run.plan() else {
        return Ok(match &run.outcome {
            RunOutcome::NoPath { reason, .. } => Planned::NoPath {
                reason: reason.clone(),
            },
            _ => Planned::NoPath {
                reason: "no start and goal".into(),
            },
        });
    };
    let in_world = |s: &State| d.world_from_map * pose_in_map(s);
    let path = planned.waypoints.iter().map(in_world).collect();
    let legs = pipeline::run::legs(&run.world(), planned, 1.0)
        .iter()
        .map(in_world)
        .collect();
    Ok(Planned::Path(Box::new(DeployPlan { run, path, legs })))
}

/// Opens a new connection to the robot, to stand it after the old one was lost.
pub trait Connector: Send + Sync {
    fn connect(&self) -> Pin<Box<dyn Future<Output = Result<Client, ClientError>> + Send + '_>>;
}

/// A connection by URL (`ws://HOST:PORT`), with the options of the first.
#[derive(Debug, Clone)]
pub struct UrlConnector {
    pub url: String,
    pub opts: ConnectOptions,
}

impl Connector for UrlConnector {
    fn connect(&self) -> Pin<Box<dyn Future<Output = Result<Client, ClientError>> + Send + '_>> {
        Box::pin(Client::connect(&self.url, self.opts.clone()))
    }
}

/// Who watches a walk (the live view, a progress bar): every callback is optional.
pub trait Observer {
    /// The deploy's state changed (`warning` for a fault).
    fn state(&mut self, _text: &str, _warning: bool) {}
    /// A control tick of velocity following.
    fn tick(&mut self, _tick: &Tick) {}
    /// Progress of goto following.
    fn waypoint(&mut self, _progress: &Progress) {}
}

/// Watches nothing.
#[derive(Debug, Default)]
pub struct Unobserved;

impl Observer for Unobserved {}

/// A path's length (m), both walks' bound is made of it.
pub fn path_length_m(path: &[Pose2]) -> f64 {
    path.windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum()
}

/// How a deploy's walk ended: by velocity on the plan's map (the one walk loop,
/// [`live::walk_live`] on a [`live::Frames::Fixed`] map), or by goto.
#[derive(Debug)]
pub enum Walk {
    Velocity {
        walked: Box<live::LiveWalked>,
        live: Box<live::LiveConfig>,
    },
    Goto(Box<Walked>),
}

impl Walk {
    /// The robot's fresh pose at the goal, if it arrived.
    pub fn arrived(&self) -> Option<Pose2> {
        match self {
            Walk::Velocity { walked, .. } => walked.end.as_ref().ok().copied(),
            Walk::Goto(w) => w.end.as_ref().ok().copied(),
        }
    }

    /// `arrived`, or why not, in words.
    pub fn outcome(&self) -> String {
        match self {
            Walk::Velocity { walked, .. } => walked
                .end
                .as_ref()
                .map_or_else(ToString::to_string, |_| "arrived".into()),
            Walk::Goto(w) => w
                .end
                .as_ref()
                .map_or_else(ToString::to_string, |_| "arrived".into()),
        }
    }

    /// The walk's end in one word (`arrived`, `robot_stopped`, `link`, `signal`, ...).
    pub fn end_word(&self) -> &'static str {
        match self {
            Walk::Velocity { walked, .. } => walked.end_word(),
            Walk::Goto(w) => w.end.as_ref().map_or_else(DeployError::kind, |_| "arrived"),
        }
    }

    /// Whether a signal ended it.
    pub fn signalled(&self) -> bool {
        self.end_word() == "signal"
    }

    pub fn ticks(&self) -> usize {
        match self {
            Walk::Velocity { walked, .. } => walked.ticks,
            Walk::Goto(w) => w.ticks,
        }
    }

    /// `deploy --report`: one shape in both modes (the velocity walk's adds its replans, map
    /// and filter figures).
    pub fn report(&self) -> serde_json::Value {
        match self {
            Walk::Velocity { walked, live } => walked.report(live),
            Walk::Goto(w) => serde_json::to_value(w.report()).unwrap_or_default(),
        }
    }

    /// The exit code, and what to say on stderr (as `deploy --live`'s).
    pub fn exit(&self) -> (u8, Option<String>) {
        match self {
            Walk::Velocity { walked, .. } => walked.exit(),
            Walk::Goto(w) => match &w.end {
                Ok(_) => (0, None),
                Err(e) => (1, Some(format!("error: {e}"))),
            },
        }
    }
}

/// The velocity walk's settings on the plan's map: the one walk loop's (`deploy --live`'s),
/// its map the plan's grid (fixed), the plan's path walked first.
pub fn fixed_config(d: &DeployConfig, plan: &DeployPlan) -> live::LiveConfig {
    let goal = d.world_from_map
        * Pose2 {
            x: d.goal.x,
            y: d.goal.y,
            yaw: d.goal.theta.unwrap_or(0.0),
        };
    let mut live = live::LiveConfig::new(
        d.velocity.clone(),
        [goal.x, goal.y],
        d.goal.theta.map(|_| goal.yaw),
    );
    live.follow_margin_m = d.follow_margin_m;
    live.seed = d.seed;
    // A fixed map's unknown space stays unknown: planned around, never through.
    live.optimistic_unknown = false;
    live.prior = Some(live::Prior {
        grid: plan.run.grid.clone(),
        world_from_map: d.world_from_map,
    });
    live.path = Some(plan.path.clone());
    live
}

/// Walks the robot along `plan` from `pose` (world frame, where it stands now) in `d`'s
/// mode, and ends with it standing on every way out: by velocity in the one walk loop on the
/// plan's map ([`live::walk_live`]), by goto leg by leg ([`walk_goto`]).
#[allow(clippy::too_many_arguments)]
pub async fn walk(
    client: Client,
    reconnect: &dyn Connector,
    plan: &DeployPlan,
    pose: Pose2,
    cfg: &pipeline::Config,
    d: &DeployConfig,
    shutdown: impl Future<Output = &'static str>,
    observer: &mut dyn Observer,
) -> Walk {
    match d.follow {
        Follow::Velocity => {
            let live = fixed_config(d, plan);
            observer.state("walking (velocity following)", false);
            let walked = live::walk_live(
                client,
                reconnect,
                live::Frames::Fixed,
                cfg,
                &live,
                live::Sinks::default(),
                shutdown,
                |t| observer.tick(t),
            )
            .await;
            match &walked.end {
                Ok(_) => observer.state("at the goal", false),
                Err(e) => observer.state(&format!("fault: {e}"), true),
            }
            Walk::Velocity {
                walked: Box::new(walked),
                live: Box::new(live),
            }
        }
        Follow::Goto => Walk::Goto(Box::new(
            walk_goto(client, reconnect, plan, pose, d, shutdown, observer).await,
        )),
    }
}

/// Whether a fault may mean the link is dead (lost, or silent: a half-open link looks like a
/// stale pose first, a robot that queues our commands like slow replies): a stand sent over
/// it may never arrive.
pub fn link_fault(fault: &FollowError) -> bool {
    matches!(
        fault,
        FollowError::Client(ClientError::Lost)
            | FollowError::StalePose { .. }
            | FollowError::SlowReplies { .. }
    )
}

/// After a [`link_fault`]: a new connection from `reconnect`, the privilege at `priority`, a
/// stand; what happened, as the walk's error.
pub async fn stand_over_new_link(
    reconnect: &dyn Connector,
    priority: i64,
    fault: FollowError,
) -> DeployError {
    tracing::warn!(
        "{fault}: the link may be dead (the robot's own bound stands it); reconnecting to stand it"
    );
    let stood = match reconnect.connect().await {
        Ok(c) => {
            let r = follow::stand_over(&c, priority).await;
            c.close().await;
            r
        }
        Err(e) => Err(e.into()),
    };
    match stood {
        Ok(p) => DeployError::Recovered {
            fault,
            x: p.x,
            y: p.y,
        },
        Err(why) => DeployError::NotRecovered { fault, why },
    }
}

/// Connects, reads the robot's pose and plans from it: the client, the pose and the plan.
pub async fn connect_and_plan<R: Read>(
    connector: &dyn Connector,
    name: &str,
    source: Source<R>,
    cfg: &pipeline::Config,
    d: &DeployConfig,
) -> Result<(Client, Pose2, Planned), DeployError> {
    let client = connector.connect().await?;
    let pose = follow::base_pose(&client).await?;
    let planned = plan_from(name, source, cfg, d, pose)?;
    Ok((client, pose, planned))
}
