//! Velocity following: at a fixed rate, from the latest pose, a pure-pursuit reference on the
//! verified path, passed through a safety filter (the CBF filter of the planner, behind the
//! [`SafetyFilter`] trait so that this crate does not depend on it), sent as `action-move` in
//! the body frame with Digit's own avoidance as configured. Each command is bounded on the
//! robot's side by what the manual guarantees: `action-sequential [action-duration {move, a
//! few periods}, action-idle]` ([`protocol::bounded_move`](crate::protocol::bounded_move)), so
//! the robot stands when commands stop coming (a killed or frozen client). Near the goal one
//! `action-goto` settles at tight tolerances.
//!
//! No motion is sent before a fresh pose has arrived; a pose older than `stale_periods`
//! periods stops the robot; arrival is claimed only from a fresh pose within tolerance. The
//! first `failure` of any motion sent in the last three periods is a robot stop
//! ([`StopPolicy`](crate::follow::StopPolicy)): stand, probe later, end at the last stop. A
//! sequence's `success` means its bound fired (counted in [`FollowStats`]), never arrival.
//!
//! # Layout
//! * `pursuit`: pure pursuit on the polyline, the unicycle prediction and the reference
//!   (pure functions).
//! * `drive`: [`follow_velocity`], the drive loop's named steps and the settling goto.
//! * `recovery`: [`follow_with_recovery`], the steps of a walk recorded around it.

use crate::follow::{SettingError, StopPolicy};
use crate::protocol::{Mobility, Pose2, Velocity2};

mod drive;
mod pursuit;
mod recovery;

pub use crate::follow::FollowStats;
pub use drive::{follow_velocity, follow_velocity_live};
pub use pursuit::predict;
pub use recovery::{Step, follow_with_recovery};

/// The command a safety filter lets through.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Command {
    /// Forward speed (m/s), `>= 0`.
    pub v: f64,
    /// Turn rate (rad/s).
    pub omega: f64,
    /// Barriers active at the pose.
    pub active: usize,
    /// The smallest barrier value there (`None`: none active).
    pub min_h: Option<f64>,
    /// The version of the map the command was computed on (0: a map that does not change).
    pub map_version: u64,
}

/// What a live map tells the drive loop at a tick.
#[derive(Debug, Clone, PartialEq)]
pub enum LiveSays {
    /// Go on with the path in force.
    Go,
    /// Take this path (world frame, from where the robot is) without stopping.
    Path(Vec<Pose2>),
    /// Stand until told otherwise, for this reason (a stream gone stale, the way closed while
    /// a replan is tried).
    Hold(String),
    /// Stand, for this reason, but first turn in place (under the filter) to face `heading`
    /// (world yaw), so that the sensors see what closed the way (a trail a person left beside
    /// the robot, out of its cameras' view, is forgotten only once seen through).
    Look { heading: f64, why: String },
    /// Stand and end the walk, for this reason.
    End(String),
}

/// The live side of velocity following: asked at every tick, with the robot's latest pose.
pub trait Live: Send + Sync {
    fn poll(&self, pose: Pose2) -> LiveSays;
    /// Resolves when the live side has news (a new path, a hold, an end) that should not wait
    /// for the next tick: the drive loop ticks at once, then keeps its rate.
    fn news(&self) -> std::pin::Pin<Box<dyn std::future::Future<Output = ()> + Send + '_>> {
        Box::pin(std::future::pending())
    }
}

/// Keeps commands safe: given a pose (world frame) and a reference, the command to send.
pub trait SafetyFilter: Send + Sync {
    /// At `pose` (world frame), moving at `current` (its forward speed and turn rate) if
    /// known.
    fn filter(
        &self,
        pose: Pose2,
        current: Option<Velocity2>,
        v_ref: f64,
        omega_ref: f64,
    ) -> Command;
}

/// Settings of the velocity follower.
#[derive(Debug, Clone)]
pub struct VelocityConfig {
    /// Control rate (Hz), 5 to 50.
    pub rate_hz: f64,
    pub speed_mps: f64,
    pub omega_max: f64,
    /// Pure pursuit's look-ahead distance along the path (m).
    pub lookahead_m: f64,
    /// How old a pose is when it arrives (s): the filter acts on the pose predicted over it.
    pub pose_latency_s: f64,
    /// Each `action-move` lasts this many periods unless replaced.
    pub duration_periods: f64,
    /// A heading error beyond this turns in place first (rad).
    pub turn_in_place_rad: f64,
    pub turn_gain: f64,
    /// Within this of the goal, the settling goto takes over (m).
    pub settle_radius_m: f64,
    pub position_tolerance_m: f64,
    pub orientation_tolerance_rad: f64,
    /// The settling goto keeps the heading the robot arrived with (no heading was asked for
    /// at the goal) instead of turning to the path's last one.
    pub keep_arrival_heading: bool,
    /// A pose older than this many periods stops the robot.
    pub stale_periods: f64,
    /// Robot stops: stand, probe, end at the last.
    pub stops: StopPolicy,
    /// Digit's own obstacle avoidance, sent with every motion.
    pub mobility: Mobility,
    pub priority: i64,
    /// Budget of the settling goto (s).
    pub settle_timeout_s: f64,
}

impl Default for VelocityConfig {
    fn default() -> Self {
        VelocityConfig {
            rate_hz: 10.0,
            speed_mps: 0.3,
            omega_max: 0.8,
            lookahead_m: 0.4,
            pose_latency_s: 0.05,
            duration_periods: 3.0,
            turn_in_place_rad: 1.0,
            turn_gain: 1.5,
            settle_radius_m: 0.08,
            position_tolerance_m: 0.05,
            orientation_tolerance_rad: 0.2,
            keep_arrival_heading: false,
            stale_periods: 3.0,
            stops: StopPolicy::default(),
            mobility: Mobility::default(),
            priority: 0,
            settle_timeout_s: 30.0,
        }
    }
}

impl VelocityConfig {
    /// The values must make sense before anything moves.
    pub fn check(&self) -> Result<(), SettingError> {
        let pos = |v: f64| v > 0.0 && v.is_finite();
        if !(5.0..=50.0).contains(&self.rate_hz) {
            return Err(SettingError {
                setting: "rate (Hz)",
                value: self.rate_hz,
                want: "5 to 50",
            });
        }
        for (k, v) in [
            ("speed", self.speed_mps),
            ("turn rate", self.omega_max),
            ("look-ahead", self.lookahead_m),
            ("duration periods", self.duration_periods),
            ("stale periods", self.stale_periods),
            ("position tolerance", self.position_tolerance_m),
        ] {
            if !pos(v) {
                return Err(SettingError {
                    setting: k,
                    value: v,
                    want: "positive and finite",
                });
            }
        }
        let th = self.mobility.obstacle_threshold_m;
        if !(th >= 0.0 && th.is_finite()) {
            return Err(SettingError {
                setting: "obstacle threshold (m)",
                value: th,
                want: ">= 0 and finite",
            });
        }
        if self.stops.max_stops == 0 {
            return Err(SettingError {
                setting: "robot stops per walk",
                value: 0.0,
                want: "at least 1",
            });
        }
        if !(self.pose_latency_s >= 0.0 && self.pose_latency_s.is_finite()) {
            return Err(SettingError {
                setting: "pose latency (s)",
                value: self.pose_latency_s,
                want: ">= 0 and finite",
            });
        }
        Ok(())
    }
}

/// One control tick, for logs, progress and tests.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct Tick {
    /// Seconds since following began.
    pub t_s: f64,
    /// The latest pose and its age (s).
    pub pose: Pose2,
    pub pose_age_s: f64,
    /// The pose the command was filtered at (predicted over latency and age).
    pub predicted: Pose2,
    /// The tracker's (v, omega) and the filter's command.
    pub reference: [f64; 2],
    pub command: Command,
    pub cross_track_m: f64,
    pub remaining_m: f64,
}
