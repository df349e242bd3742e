//! The planner's CBF safety filter behind the follower's trait: world-frame poses into the
//! map frame, the command back.

use digit_bridge::protocol::{Pose2, Velocity2};
use digit_bridge::velocity::{Command, SafetyFilter};
use pipeline::plan::State;

use super::WorldFromMap;

/// [`pipeline::plan::filter::SafetyFilter`] as a [`SafetyFilter`] of the bridge's.
#[derive(Debug)]
pub struct CbfFilter<'w> {
    pub filter: pipeline::plan::filter::SafetyFilter<'w>,
    pub world_from_map: WorldFromMap,
}

impl SafetyFilter for CbfFilter<'_> {
    fn filter(&self, pose: Pose2, current: Option<Velocity2>, v: f64, omega: f64) -> Command {
        let p = self.world_from_map.to_map(pose);
        let f = self.filter.filter(
            State {
                x: p.x,
                y: p.y,
                theta: p.yaw,
            },
            // The planner's filter takes the unicycle's (forward speed, turn rate).
            current.map(|c| (c.vx, c.wz)),
            v,
            omega,
        );
        Command {
            v: f.v,
            omega: f.omega,
            active: f.active,
            min_h: f.min_h,
            map_version: 0,
        }
    }
}
