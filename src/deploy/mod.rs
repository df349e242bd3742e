//! The deploy loop: plan from the robot's pose on a recording or a map, then walk the robot
//! to the goal under the recovery policy, within a bound, and stand it on every way out.
//!
//! The parts, in the order a deploy uses them:
//! * [`plan_from`]: the robot's pose (world frame) into the planning frame, the run (planned
//!   `follow_margin_m` further out in velocity mode), refusals of a start the robot cannot be
//!   moved from, and the path in the world frame ([`DeployPlan`]).
//! * [`walk`]: the follower (velocity under the [`CbfFilter`], or one goto per leg), the
//!   recovery policy (wait out a blockage, replan from the robot's pose on the same map, at
//!   most twice), the walk bound (3 x the path at the walking speed plus 40 s), the shutdown
//!   future (a signal): each stands the robot; a lost link or a silent pose stream is met by
//!   standing it over a new connection ([`Connector`]). The typed [`Walked`] says what
//!   happened and makes the report.

mod filter;
mod frames;
pub mod live;

use std::future::Future;
use std::io::Read;
use std::pin::Pin;
use std::time::{Duration, Instant};

use digit_bridge::client::{Client, ClientError, ConnectOptions};
use digit_bridge::follow::{self, FollowConfig, FollowError, Progress};
use digit_bridge::protocol::Pose2;
use digit_bridge::velocity::{self, Step, Tick, VelocityConfig};
use pipeline::plan::{State, Which};
use pipeline::run::{Endpoint, Run, RunError, RunOutcome, Source};

pub use filter::CbfFilter;
pub use frames::WorldFromMap;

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
    pub fn check(&self, limits: &pipeline::config::RobotLimits) -> Result<(), DeployError> {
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

/// Why replanning from the robot's pose gave no path (the robot stands).
#[derive(Debug, thiserror::Error)]
pub enum ReplanError {
    #[error(transparent)]
    Plan(#[from] pipeline::plan::PlanError),
    #[error("replanning found no path: {0}; the robot stands")]
    NoPath(String),
    #[error("replanning: the {which}: {why}; the robot stands")]
    BadEndpoint { which: Which, why: String },
}

/// A new path (world frame) from the robot's pose to the goal on the run's map and barriers,
/// with the `n`th replan's seed; or why there is none.
pub fn replan(
    run: &Run,
    cfg: &pipeline::Config,
    d: &DeployConfig,
    pose_in_world: Pose2,
    n: u32,
) -> Result<Vec<Pose2>, ReplanError> {
    let p = d.world_from_map.to_map(pose_in_world);
    let seed = d.seed + u64::from(n);
    let goal = [d.goal.x, d.goal.y];
    let out = pipeline::run::plan_between(
        &run.world(),
        [p.x, p.y],
        Some(p.yaw),
        goal,
        d.goal.theta,
        &cfg.plan,
        seed,
    )?;
    match out {
        pipeline::plan::Outcome::Solved(plan) => Ok(plan
            .waypoints
            .iter()
            .map(|s| d.world_from_map * pose_in_map(s))
            .collect()),
        pipeline::plan::Outcome::NoPath { why, stats, .. } => {
            Err(ReplanError::NoPath(why.explain(&stats)))
        }
        pipeline::plan::Outcome::BadEndpoint { which, why } => {
            Err(ReplanError::BadEndpoint { which, why })
        }
    }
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
    /// A replan replaced the path (world frame) from the robot's pose to the goal.
    fn replanned(&mut self, _path_in_world: &[Pose2]) {}
}

/// Watches nothing.
#[derive(Debug, Default)]
pub struct Unobserved;

impl Observer for Unobserved {}

/// How a walk ended, with its figures.
#[derive(Debug)]
pub struct Walked {
    pub follow: Follow,
    /// The robot's final pose (a fresh one, world frame) at the goal, or why it is not there.
    pub end: Result<Pose2, DeployError>,
    /// The recovery policy's steps (velocity following).
    pub steps: Vec<Step>,
    pub ticks: usize,
    pub walk_s: f64,
    pub path_length_m: Option<f64>,
}

/// `deploy --report`: one shape on every way out.
#[derive(Debug, serde::Serialize)]
pub struct DeployReport<'a> {
    pub mode: Follow,
    /// `arrived`, or the fault in words.
    pub outcome: String,
    pub final_pose: Option<[f64; 3]>,
    pub path_length_m: Option<f64>,
    pub walk_s: f64,
    pub ticks: usize,
    pub steps: &'a [Step],
}

impl Walked {
    pub fn report(&self) -> DeployReport<'_> {
        DeployReport {
            mode: self.follow,
            outcome: match &self.end {
                Ok(_) => "arrived".into(),
                Err(e) => e.to_string(),
            },
            final_pose: self.end.as_ref().ok().map(|p| [p.x, p.y, p.yaw]),
            path_length_m: self.path_length_m,
            walk_s: self.walk_s,
            ticks: self.ticks,
            steps: &self.steps,
        }
    }
}

/// The walk's bound: three times the path at the walking speed, plus 40 s for the recovery
/// policy's waits (up to 10 s per blockage, two replans) and the settling goto.
fn bound(path: &[Pose2], speed_mps: f64) -> (Duration, f64) {
    let length: f64 = path
        .windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum();
    (
        Duration::from_secs_f64(3.0 * length / speed_mps.max(0.05) + 40.0),
        length,
    )
}

/// Walks the robot along `plan` from `pose` (world frame, where it stands now) and ends with
/// it standing, whatever happens: at the goal (a clean shutdown of the connection), on a
/// fault (the follower stood it), at the bound or when `shutdown` completes (stood here), or
/// after a lost link (stood over a new connection from `reconnect`).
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
) -> Walked {
    let from_here = plan.to_walk(d.follow, pose);
    let started = Instant::now();
    let mut steps = Vec::new();
    let mut ticks = 0usize;
    let (bound, length_m) = bound(&from_here, d.velocity.speed_mps);
    observer.state(&format!("walking ({:?} following)", d.follow), false);
    // Ticks, waypoints and replans are reported from the follower's callbacks, one at a time.
    let observer = std::cell::RefCell::new(observer);
    // The filter's world: the map at the inflation itself (the path kept the margin).
    let fw = match pipeline::run::FilterWorld::new(&plan.run, cfg.inflation_m, cfg) {
        Ok(fw) => fw,
        Err(e) => {
            // Nothing was sent yet.
            client.close().await;
            return Walked {
                follow: d.follow,
                end: Err(DeployError::Run(e)),
                steps,
                ticks,
                walk_s: 0.0,
                path_length_m: plan.run.plan().map(|p| p.stats.path_length_m),
            };
        }
    };
    let world = fw.world(&plan.run);
    let cbf = CbfFilter {
        filter: pipeline::plan::filter::SafetyFilter::new(
            &world,
            pipeline::plan::filter::FilterConfig {
                v_max: d.velocity.speed_mps.max(0.05),
                ..Default::default()
            },
        ),
        world_from_map: d.world_from_map,
    };
    let follow_walk = async {
        match d.follow {
            Follow::Velocity => {
                let replanner = |pose: Pose2, n: u32| {
                    let path = replan(&plan.run, cfg, d, pose, n)?;
                    observer.borrow_mut().replanned(&path);
                    Ok(path)
                };
                velocity::follow_with_recovery(
                    &client,
                    &from_here,
                    &cbf,
                    &d.velocity,
                    replanner,
                    &mut steps,
                    |t| {
                        ticks += 1;
                        observer.borrow_mut().tick(t);
                    },
                )
                .await
            }
            Follow::Goto => {
                let fcfg = FollowConfig {
                    speed_mps: d.velocity.speed_mps,
                    priority: d.velocity.priority,
                    ..Default::default()
                };
                follow::follow(&client, &from_here, &fcfg, |p| {
                    observer.borrow_mut().waypoint(&p)
                })
                .await
            }
        }
    };
    let end = tokio::select! {
        r = follow_walk => r.map_err(DeployError::Follow),
        () = tokio::time::sleep(bound) => {
            let seen_running = follow::stop(&client).await;
            Err(DeployError::Bound {
                bound_s: bound.as_secs_f64(),
                length_m,
                speed_mps: d.velocity.speed_mps,
                seen_running,
            })
        }
        signal = shutdown => {
            let seen_running = follow::stop(&client).await;
            Err(DeployError::Shutdown { signal, seen_running })
        }
    };
    let end = match end {
        Ok(p) => {
            follow::shutdown(client).await;
            Ok(p)
        }
        // A lost link, or a pose stream gone quiet (a half-open link looks like this first):
        // the stand sent on this connection may never have arrived, so stand the robot again
        // over a new one.
        Err(DeployError::Follow(
            fault @ (FollowError::Client(ClientError::Lost)
            | FollowError::StalePose { .. }
            | FollowError::SlowReplies { .. }),
        )) => {
            tracing::warn!(
                "{fault}: the link may be dead (each command's own bound stops the robot); reconnecting to stand it"
            );
            drop(client);
            let stood = match reconnect.connect().await {
                Ok(c) => {
                    let r = follow::stand_over(&c, d.velocity.priority).await;
                    c.close().await;
                    r
                }
                Err(e) => Err(e.into()),
            };
            Err(match stood {
                Ok(p) => DeployError::Recovered {
                    fault,
                    x: p.x,
                    y: p.y,
                },
                Err(why) => DeployError::NotRecovered { fault, why },
            })
        }
        Err(e) => {
            client.close().await;
            Err(e)
        }
    };
    match &end {
        Ok(_) => observer.borrow_mut().state("at the goal", false),
        Err(e) => observer.borrow_mut().state(&format!("fault: {e}"), true),
    }
    Walked {
        follow: d.follow,
        end,
        steps,
        ticks,
        walk_s: started.elapsed().as_secs_f64(),
        path_length_m: plan.run.plan().map(|p| p.stats.path_length_m),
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
