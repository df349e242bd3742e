//! The planning frame `map` and Digit's `world` (odometry, reset at boot): where one sits in
//! the other.

use std::ops::Mul;

use digit_bridge::protocol::{Pose2, wrap_angle};

/// `world_from_map`: p_world = R(theta) p_map + (x, y). Identity when the recording was made
/// in the same boot as the walk.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WorldFromMap {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

impl WorldFromMap {
    /// The same placement in 3D: a turn about z and a shift in the floor's plane.
    pub fn isometry(&self) -> nalgebra::Isometry3<f64> {
        nalgebra::Isometry3::new(
            nalgebra::Vector3::new(self.x, self.y, 0.0),
            nalgebra::Vector3::z() * self.theta,
        )
    }

    /// The pose in the map frame of `pose_in_world`: `map_from_world * pose_in_world`.
    pub fn to_map(&self, pose_in_world: Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (pose_in_world.x - self.x, pose_in_world.y - self.y);
        Pose2 {
            x: c * dx + s * dy,
            y: -s * dx + c * dy,
            yaw: wrap_angle(pose_in_world.yaw - self.theta),
        }
    }
}

/// `world_from_map * pose_in_map`: the pose in Digit's world.
impl Mul<Pose2> for WorldFromMap {
    type Output = Pose2;

    fn mul(self, pose_in_map: Pose2) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2 {
            x: c * pose_in_map.x - s * pose_in_map.y + self.x,
            y: s * pose_in_map.x + c * pose_in_map.y + self.y,
            yaw: wrap_angle(pose_in_map.yaw + self.theta),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_and_world_round_trip_and_match_the_formula() {
        let world_from_map = WorldFromMap {
            x: 1.0,
            y: -2.0,
            theta: 0.5,
        };
        let p = Pose2 {
            x: 3.6,
            y: 3.0,
            yaw: 2.9,
        };
        let w = world_from_map * p;
        let (s, c) = 0.5f64.sin_cos();
        assert!((w.x - (c * 3.6 - s * 3.0 + 1.0)).abs() < 1e-12);
        assert!((w.y - (s * 3.6 + c * 3.0 - 2.0)).abs() < 1e-12);
        assert!((w.yaw - wrap_angle(3.4)).abs() < 1e-12);
        let back = world_from_map.to_map(w);
        assert!((back.x - p.x).abs() < 1e-12 && (back.y - p.y).abs() < 1e-12);
        assert!((back.yaw - p.yaw).abs() < 1e-12);
        assert_eq!(WorldFromMap::default() * p, p);
        // In 3D: the same placement, z untouched.
        let q = world_from_map.isometry() * nalgebra::Point3::new(p.x, p.y, 0.7);
        assert!((q.x - w.x).abs() < 1e-12 && (q.y - w.y).abs() < 1e-12);
        assert!((q.z - 0.7).abs() < 1e-12);
    }
}
