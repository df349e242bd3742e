//! Goto following: one `action-goto` per leg of the plan under the robot-stop policy and the
//! walk's bound, the robot stood on every way out; and its report.

use super::*;

/// How a walk ended, with its figures.
#[derive(Debug)]
pub struct Walked {
    pub follow: Follow,
    /// The robot's final pose (a fresh one, world frame) at the goal, or why it is not there.
    pub end: Result<Pose2, DeployError>,
    /// The walk's steps (velocity following).
    pub steps: Vec<Step>,
    /// The robot's stops and the bounds that fired.
    pub stats: FollowStats,
    /// Digit's own avoidance as every motion carried it.
    pub mobility: Mobility,
    /// The last pose the follower saw and when (the final pose when the robot is not at the
    /// goal: a lost link, a signal, the bound).
    pub last_seen: Option<(Pose2, Instant)>,
    /// When the walk ended.
    pub ended_at: Instant,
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
    /// How old `final_pose` was when the walk ended (s): 0 at arrival (a fresh pose), else the
    /// age of the last pose seen; `null` with no pose seen.
    pub final_pose_age_s: Option<f64>,
    /// How it ended, in one word: `arrived`, `robot_stopped`, `stale_pose`, ... (the
    /// follower's [`FollowError::kind`]), or `error` for the rest.
    pub end: &'static str,
    pub final_pose: Option<[f64; 3]>,
    pub path_length_m: Option<f64>,
    pub walk_s: f64,
    pub ticks: usize,
    /// Motions Digit stopped (its own avoidance, no clear way).
    pub robot_stops: u32,
    /// Streamed motions whose robot-side bound fired (late ticks).
    pub bound_stops: u32,
    /// Digit's own obstacle avoidance: `on` or `OFF` (the config's `robot.avoid_obstacles`).
    pub robot_avoidance: &'static str,
    pub obstacle_threshold_m: f64,
    pub steps: &'a [Step],
}

/// The report's word for Digit's own avoidance.
pub fn avoidance_word(m: &Mobility) -> &'static str {
    if m.avoid_obstacles { "on" } else { "OFF" }
}

impl Walked {
    /// Where the robot ended and how old that pose is (s): the fresh pose at the goal, or the
    /// last one the follower saw.
    pub fn final_pose(&self) -> Option<(Pose2, f64)> {
        match &self.end {
            Ok(p) => Some((*p, 0.0)),
            Err(_) => self
                .last_seen
                .map(|(p, at)| (p, self.ended_at.saturating_duration_since(at).as_secs_f64())),
        }
    }

    pub fn report(&self) -> DeployReport<'_> {
        DeployReport {
            mode: self.follow,
            outcome: match &self.end {
                Ok(_) => "arrived".into(),
                Err(e) => e.to_string(),
            },
            end: self
                .end
                .as_ref()
                .map_or_else(DeployError::kind, |_| "arrived"),
            final_pose: self.final_pose().map(|(p, _)| [p.x, p.y, p.yaw]),
            final_pose_age_s: self.final_pose().map(|(_, age)| age),
            path_length_m: self.path_length_m,
            walk_s: self.walk_s,
            ticks: self.ticks,
            robot_stops: self.stats.robot_stops,
            bound_stops: self.stats.bound_stops,
            robot_avoidance: avoidance_word(&self.mobility),
            obstacle_threshold_m: self.mobility.obstacle_threshold_m,
            steps: &self.steps,
        }
    }
}

/// The walk's bound: three times the path at the walking speed, plus 40 s for the waits of
/// the robot-stop policy (1 + 2 s before its probes) and the settling goto.
fn bound(path: &[Pose2], speed_mps: f64) -> (Duration, f64) {
    let length = path_length_m(path);
    (
        Duration::from_secs_f64(3.0 * length / speed_mps.max(0.05) + 40.0),
        length,
    )
}

/// Walks the robot along `plan`'s legs by goto from `pose` (world frame, where it stands now)
/// and ends with it standing, whatever happens: at the goal (a clean shutdown of the
/// connection), on a fault (the follower stood it), at the bound or when `shutdown` completes
/// (stood here), or after a lost link (stood over a new connection from `reconnect`).
/// Velocity following walks in [`live::walk_live`], the one walk loop, on a fixed map.
#[allow(clippy::too_many_arguments)]
pub async fn walk_goto(
    client: Client,
    reconnect: &dyn Connector,
    plan: &DeployPlan,
    pose: Pose2,
    d: &DeployConfig,
    shutdown: impl Future<Output = &'static str>,
    observer: &mut dyn Observer,
) -> Walked {
    let from_here = plan.to_walk(Follow::Goto, pose);
    let started = Instant::now();
    let mut stats = FollowStats::default();
    let mobility = d.velocity.mobility;
    warn_if_avoidance_off(&mobility);
    let last_seen = std::cell::Cell::new(None::<(Pose2, Instant)>);
    let (bound, length_m) = bound(&from_here, d.velocity.speed_mps);
    observer.state("walking (Goto following)", false);
    let fcfg = FollowConfig {
        speed_mps: d.velocity.speed_mps,
        priority: d.velocity.priority,
        mobility: d.velocity.mobility,
        stops: d.velocity.stops,
        ..Default::default()
    };
    let follow_walk = follow::follow(&client, &from_here, &fcfg, &mut stats, |p| {
        last_seen.set(Some((p.pose, Instant::now())));
        observer.waypoint(&p)
    });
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
        Err(DeployError::Follow(fault)) if link_fault(&fault) => {
            drop(client);
            Err(stand_over_new_link(reconnect, d.velocity.priority, fault).await)
        }
        Err(e) => {
            client.close().await;
            Err(e)
        }
    };
    match &end {
        Ok(_) => observer.state("at the goal", false),
        Err(e) => observer.state(&format!("fault: {e}"), true),
    }
    Walked {
        follow: Follow::Goto,
        end,
        steps: vec![],
        stats,
        mobility,
        last_seen: last_seen.get(),
        ended_at: Instant::now(),
        ticks: 0,
        walk_s: started.elapsed().as_secs_f64(),
        path_length_m: plan.run.plan().map(|p| p.stats.path_length_m),
    }
}
