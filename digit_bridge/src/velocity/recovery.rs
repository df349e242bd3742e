//! The steps of a walk, recorded around the drive loop: every fault with what the robot does
//! then, and the arrival, for logs and the deploy report. (The recovery policy itself, robot
//! stops met by standing and probing, lives in the drive loop: [`crate::follow::StopPolicy`].)

use serde_json::json;
use tokio::time::Instant;

use super::{FollowStats, SafetyFilter, Tick, VelocityConfig, follow_velocity};
use crate::client::Client;
use crate::follow::FollowError;
use crate::protocol::Pose2;

/// A step of a walk, for logs and the deploy report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Step {
    /// Seconds since following began.
    pub t_s: f64,
    pub what: String,
}

/// [`follow_velocity`], with its ending recorded in `steps` (faults at WARN, arrival at
/// INFO) and the robot's stops and fired bounds counted in `stats`.
pub async fn follow_with_recovery(
    client: &Client,
    path: &[Pose2],
    filter: &dyn SafetyFilter,
    cfg: &VelocityConfig,
    steps: &mut Vec<Step>,
    stats: &mut FollowStats,
    mut on_tick: impl FnMut(&Tick),
) -> Result<Pose2, FollowError> {
    let started = Instant::now();
    let out = follow_velocity(client, path, filter, cfg, stats, &mut on_tick).await;
    let what = match &out {
        Ok(p) => {
            let what = format!("arrived at ({:.2}, {:.2})", p.x, p.y);
            tracing::info!("{what}");
            what
        }
        Err(e) => {
            // Refused before any motion (no privilege, another mode, bad settings): no stand
            // was needed or sent.
            let then = match e {
                FollowError::Privilege
                | FollowError::Mode(_)
                | FollowError::Config(_)
                | FollowError::ShortPath(_) => "nothing was sent",
                _ => "the robot stands",
            };
            let what = format!("{e}; {then}");
            tracing::warn!("{what}");
            what
        }
    };
    client.note(&json!({"event": what}));
    steps.push(Step {
        t_s: started.elapsed().as_secs_f64(),
        what,
    });
    out
}
