//! The recovery policy: a blockage that outlasts the wait is met by replanning from the
//! robot's pose, a bounded number of times; every step is recorded.

use serde_json::json;
use tokio::time::Instant;

use super::{SafetyFilter, Tick, VelocityConfig, follow_velocity};
use crate::client::Client;
use crate::follow::{self, FollowError};
use crate::protocol::Pose2;

/// A step of the recovery policy, for logs and the deploy report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Step {
    /// Seconds since following began.
    pub t_s: f64,
    pub what: String,
}

/// Why a replanner found no new path (the replanner's own error, whatever its type).
pub type ReplanError = Box<dyn std::error::Error + Send + Sync>;

/// [`follow_velocity`] under the recovery policy: a blockage that outlasts the wait (the
/// follower stands and probes for `clear_wait`) is met by replanning from the robot's pose
/// (`replan` gives a new world-frame path, or why there is none), at most `cfg.max_replans`
/// times; then the robot stands and the error is returned. `steps` records every step.
pub async fn follow_with_recovery(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    mut replan: impl FnMut(Pose2, u32) -> Result<Vec<Pose2>, ReplanError>,
    steps: &mut Vec<Step>,
    mut on_tick: impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    let started = Instant::now();
    // Faults and replans at WARN, arrival at INFO.
    let step = |steps: &mut Vec<Step>, what: String| {
        if what.starts_with("arrived") {
            tracing::info!("{what}");
        } else {
            tracing::warn!("{what}");
        }
        client.note(&json!({"event": what}));
        steps.push(Step {
            t_s: started.elapsed().as_secs_f64(),
            what,
        });
    };
    let max_replans = cfg.max_replans;
    let mut path = path.to_vec();
    let mut n = 0;
    loop {
        match follow_velocity(client, &path, filter, cfg, &mut on_tick).await {
            Err(e @ FollowError::Blocked { .. }) if n < max_replans => {
                n += 1;
                step(
                    steps,
                    format!(
                        "{e}; the robot stands; replanning from its pose ({n} of {max_replans})"
                    ),
                );
                let pose = follow::base_pose(client).await?;
                match replan(pose, n) {
                    Ok(p) if p.len() >= 2 => {
                        step(
                            steps,
                            format!(
                                "replanned: {} points from ({:.2}, {:.2})",
                                p.len(),
                                pose.x,
                                pose.y
                            ),
                        );
                        path = p;
                        path[0] = pose;
                    }
                    Ok(p) => return Err(FollowError::ShortPath(p.len())),
                    Err(why) => {
                        step(steps, format!("replanning failed: {why}; the robot stands"));
                        return Err(e);
                    }
                }
            }
            Err(e) => {
                // Refused before any motion (no privilege, another mode, bad settings): no
                // stand was needed or sent.
                let then = match e {
                    FollowError::Privilege
                    | FollowError::Mode(_)
                    | FollowError::Config(_)
                    | FollowError::ShortPath(_) => "nothing was sent",
                    _ => "the robot stands",
                };
                step(steps, format!("{e}; {then}"));
                return Err(e);
            }
            Ok(p) => {
                step(steps, format!("arrived at ({:.2}, {:.2})", p.x, p.y));
                return Ok(p);
            }
        }
    }
}
