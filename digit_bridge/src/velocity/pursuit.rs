//! Pure pursuit on a polyline and the unicycle prediction: pure functions of the path, the
//! pose and the config, no I/O and no clock (unit-tested here; the drive loop calls them).

use super::VelocityConfig;
use crate::protocol::{Pose2, segment_distance, wrap_angle};

/// Pure pursuit on a polyline: the segment the robot is on (never going back), the distance to
/// the path, the look-ahead point and the length left.
#[derive(Debug)]
pub(super) struct Tracker<'a> {
    path: std::borrow::Cow<'a, [Pose2]>,
    /// The segment the robot is on (from waypoint `seg` to `seg + 1`).
    pub(super) seg: usize,
}

/// What the tracker sees from a pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Track {
    pub cross_track_m: f64,
    /// The look-ahead point.
    pub target: [f64; 2],
    pub remaining_m: f64,
}

/// A turn sharper than this at a waypoint is not cut (rad).
const SHARP_RAD: f64 = 1.2;

impl<'a> Tracker<'a> {
    /// A tracker at the start of `path` (two waypoints at least).
    pub(super) fn new(path: &'a [Pose2]) -> Self {
        Tracker {
            path: std::borrow::Cow::Borrowed(path),
            seg: 0,
        }
    }

    /// Tracks `path` instead, from its start (a new path from where the robot is).
    pub(super) fn replace(&mut self, path: Vec<Pose2>) {
        self.path = std::borrow::Cow::Owned(path);
        self.seg = 0;
    }

    /// Whether the robot is on the last segment.
    pub(super) fn on_last_segment(&self) -> bool {
        self.seg + 2 >= self.path.len()
    }

    /// The turn at waypoint `i` (between the segments meeting there), radians.
    fn turn_at(&self, i: usize) -> f64 {
        if i == 0 || i + 1 >= self.path.len() {
            return 0.0;
        }
        let (a, b, c) = (self.path[i - 1], self.path[i], self.path[i + 1]);
        let h1 = (b.y - a.y).atan2(b.x - a.x);
        let h2 = (c.y - b.y).atan2(c.x - b.x);
        wrap_angle(h2 - h1).abs()
    }

    fn len(&self, i: usize) -> f64 {
        (self.path[i + 1].x - self.path[i].x).hypot(self.path[i + 1].y - self.path[i].y)
    }

    /// The track from `p`, `lookahead` ahead along the path.
    pub(super) fn update(&mut self, p: [f64; 2], lookahead: f64) -> Track {
        let n = self.path.len();
        // Advance while the next segment is at least as near (at most a few at a time).
        let (mut best, mut s) = segment_distance(p, self.path[self.seg], self.path[self.seg + 1]);
        for k in self.seg + 1..(self.seg + 4).min(n - 1) {
            let (d, sk) = segment_distance(p, self.path[k], self.path[k + 1]);
            if d <= best + 1e-9 {
                (best, s, self.seg) = (d, sk, k);
            }
        }
        // Walk `lookahead` along the path from the projection, stopping at a sharp corner (so
        // that the robot does not cut it: it turns there instead).
        let mut left = lookahead;
        let mut i = self.seg;
        let mut t = s;
        let target = loop {
            let l = self.len(i);
            let rest = l * (1.0 - t);
            if rest >= left || i + 2 >= n || self.turn_at(i + 1) > SHARP_RAD {
                let u = if l > 0.0 {
                    (t + left / l).min(1.0)
                } else {
                    1.0
                };
                let (a, b) = (self.path[i], self.path[i + 1]);
                break [a.x + u * (b.x - a.x), a.y + u * (b.y - a.y)];
            }
            left -= rest;
            i += 1;
            t = 0.0;
        };
        let remaining_m = self.len(self.seg) * (1.0 - s)
            + (self.seg + 1..n - 1).map(|k| self.len(k)).sum::<f64>();
        Track {
            cross_track_m: best,
            target,
            remaining_m,
        }
    }
}

/// The pose after driving (v, omega) for `dt` from `p` (exact unicycle arc).
pub fn predict(p: Pose2, v: f64, omega: f64, dt: f64) -> Pose2 {
    if omega.abs() < 1e-9 {
        return Pose2 {
            x: p.x + v * dt * p.yaw.cos(),
            y: p.y + v * dt * p.yaw.sin(),
            yaw: p.yaw,
        };
    }
    let yaw = p.yaw + omega * dt;
    let r = v / omega;
    Pose2 {
        x: p.x + r * (yaw.sin() - p.yaw.sin()),
        y: p.y - r * (yaw.cos() - p.yaw.cos()),
        yaw: wrap_angle(yaw),
    }
}

/// The reference (forward speed, turn rate) from `pose` towards the look-ahead point
/// `target`, `to_goal_m` from the goal: a heading error beyond `turn_in_place_rad` turns in
/// place; otherwise pure pursuit's curvature, slower in turns and on a braking curve into the
/// goal (0.5 m/s^2).
pub(super) fn reference(
    pose: Pose2,
    target: [f64; 2],
    to_goal_m: f64,
    cfg: &VelocityConfig,
) -> (f64, f64) {
    let alpha = wrap_angle((target[1] - pose.y).atan2(target[0] - pose.x) - pose.yaw);
    if alpha.abs() > cfg.turn_in_place_rad {
        return (
            0.0,
            (cfg.turn_gain * alpha).clamp(-cfg.omega_max, cfg.omega_max),
        );
    }
    let brake = (2.0 * 0.5 * to_goal_m).sqrt();
    let v = cfg.speed_mps.min(brake) * alpha.cos().max(0.0);
    let w = 2.0 * v * alpha.sin() / cfg.lookahead_m + 0.5 * cfg.turn_gain * alpha;
    (v, w.clamp(-cfg.omega_max, cfg.omega_max))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Pose2 {
        Pose2 { x, y, yaw: 0.0 }
    }

    #[test]
    fn segment_distance_projects_and_clamps() {
        let (a, b) = (p(0.0, 0.0), p(2.0, 0.0));
        assert_eq!(segment_distance([1.0, 0.5], a, b), (0.5, 0.5));
        assert_eq!(segment_distance([-3.0, 4.0], a, b), (5.0, 0.0));
        assert_eq!(segment_distance([5.0, 4.0], a, b), (5.0, 1.0));
        // A segment of no length is its point.
        assert_eq!(segment_distance([3.0, 4.0], a, a), (5.0, 0.0));
    }

    #[test]
    fn the_tracker_looks_ahead_never_goes_back_and_counts_what_is_left() {
        let path = [p(0.0, 0.0), p(1.0, 0.0), p(2.0, 0.0), p(3.0, 0.0)];
        let mut t = Tracker::new(&path);
        let k = t.update([0.5, 0.1], 0.4);
        assert!((k.cross_track_m - 0.1).abs() < 1e-12);
        assert!((k.target[0] - 0.9).abs() < 1e-12 && k.target[1] == 0.0);
        assert!((k.remaining_m - 2.5).abs() < 1e-12);
        // Over a waypoint: the look-ahead runs on into the next segment.
        let k = t.update([1.8, 0.0], 0.4);
        assert_eq!(t.seg, 1);
        assert!((k.target[0] - 2.2).abs() < 1e-12);
        // Going back along the path does not move the tracker back.
        t.update([0.2, 0.0], 0.4);
        assert_eq!(t.seg, 1);
        // The last segment's look-ahead stops at the goal.
        let k = t.update([2.9, 0.0], 0.4);
        assert!(t.on_last_segment());
        assert_eq!(k.target, [3.0, 0.0]);
    }

    #[test]
    fn a_sharp_corner_is_not_cut() {
        // A right angle is sharper than SHARP_RAD: the look-ahead stops at the corner.
        let path = [p(0.0, 0.0), p(1.0, 0.0), p(1.0, 1.0)];
        let k = Tracker::new(&path).update([0.9, 0.0], 0.4);
        assert_eq!(k.target, [1.0, 0.0]);
        // A gentle bend is cut: the point lies on the next segment.
        let path = [p(0.0, 0.0), p(1.0, 0.0), p(2.0, 0.3)];
        let k = Tracker::new(&path).update([0.9, 0.0], 0.4);
        assert!(k.target[0] > 1.0 && k.target[1] > 0.0, "{k:?}");
    }

    #[test]
    fn predict_follows_the_exact_arc() {
        // Straight ahead.
        let q = predict(p(1.0, 1.0), 0.5, 0.0, 2.0);
        assert!((q.x - 2.0).abs() < 1e-12 && (q.y - 1.0).abs() < 1e-12);
        // A quarter circle of radius 1 from the origin heading +x: ends at (1, 1) heading +y.
        let w = std::f64::consts::FRAC_PI_2;
        let q = predict(p(0.0, 0.0), 1.0, 1.0, w);
        assert!(
            (q.x - 1.0).abs() < 1e-12 && (q.y - 1.0).abs() < 1e-12,
            "{q:?}"
        );
        assert!((q.yaw - w).abs() < 1e-12);
        // Against small Euler steps, turning clockwise.
        let mut e = p(0.3, -0.2);
        for _ in 0..100_000 {
            e = Pose2 {
                x: e.x + 0.4 * e.yaw.cos() * 1e-5,
                y: e.y + 0.4 * e.yaw.sin() * 1e-5,
                yaw: e.yaw - 0.7 * 1e-5,
            };
        }
        let q = predict(p(0.3, -0.2), 0.4, -0.7, 1.0);
        assert!(
            (q.x - e.x).abs() < 1e-5 && (q.y - e.y).abs() < 1e-5,
            "{q:?} {e:?}"
        );
    }

    #[test]
    fn the_reference_turns_in_place_slows_into_the_goal_and_keeps_its_limits() {
        let cfg = VelocityConfig::default();
        // Target behind: turn in place, towards it, at most omega_max.
        let (v, w) = reference(p(0.0, 0.0), [-1.0, 0.1], 5.0, &cfg);
        assert_eq!(v, 0.0);
        assert!(w > 0.0 && w <= cfg.omega_max);
        // Straight ahead, far from the goal: full speed, no turn.
        let (v, w) = reference(p(0.0, 0.0), [0.4, 0.0], 5.0, &cfg);
        assert_eq!((v, w), (cfg.speed_mps, 0.0));
        // 4 cm from the goal: on the braking curve sqrt(2 a d) = sqrt(2 x 0.5 x 0.04) = 0.2 m/s.
        let (v, _) = reference(p(0.0, 0.0), [0.04, 0.0], 0.04, &cfg);
        assert!((v - 0.2).abs() < 1e-12, "{v}");
        // Target to the right: turning right, slower than straight.
        let (v, w) = reference(p(0.0, 0.0), [0.3, -0.2], 5.0, &cfg);
        assert!(w < 0.0 && v < cfg.speed_mps && v > 0.0);
    }
}
