//! A cloud frame's points, checked and de-skewed: what a map may use, in the sensor's frame,
//! with every dropped point counted by why.
//!
//! Dropped: points at exactly (0, 0, 0) (how the RealSense SDK marks invalid depth), points
//! with a NaN or infinite coordinate, points beyond the range (or closer than the minimum), and
//! points inside the robot's own body (the downward camera sees Digit's legs).
//!
//! De-skew (`XYZIRT`): a sweep takes time, and each point carries its own (the `T` channel,
//! seconds relative to the frame's stamp; a point measured before the stamp has a negative
//! time). With the base's motion between the last frame and this one, `delta` over `dt`, the
//! base stood at `delta^(t / dt)` relative to where it stands at the stamp when the point was
//! measured, so the point as seen from the sensor at the stamp is
//! `base_from_sensor^-1 * delta^(t / dt) * base_from_sensor * p` (constant velocity over the
//! sweep; the rotation by `powf`, the translation scaled).

use nalgebra::{Isometry3, Point3, Translation3};

use super::decoder::RawFrame;
use super::header::Format;

/// Digit's body as its own sensors see it: a vertical cylinder about the pelvis (base) frame.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Body {
    pub radius_m: f64,
    /// How far the body reaches below the pelvis (the feet).
    pub below_m: f64,
    /// And above it (the head).
    pub above_m: f64,
}

impl Default for Body {
    fn default() -> Self {
        Body {
            radius_m: 0.3,
            below_m: 1.1,
            above_m: 0.7,
        }
    }
}

impl Body {
    /// Whether a point in the base frame lies inside the body.
    pub fn contains(&self, q: &Point3<f64>) -> bool {
        q.x.hypot(q.y) < self.radius_m && q.z > -self.below_m && q.z < self.above_m
    }
}

/// Which points a cloud keeps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointFilter {
    /// Range from the sensor (m): farther points are dropped.
    pub max_range_m: f64,
    /// Closer points are dropped.
    pub min_range_m: f64,
    pub body: Body,
}

impl Default for PointFilter {
    fn default() -> Self {
        PointFilter {
            max_range_m: 12.0,
            min_range_m: 0.05,
            body: Body::default(),
        }
    }
}

/// Points kept and dropped, by why.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct PointCounts {
    pub kept: u64,
    /// At exactly (0, 0, 0): invalid depth.
    pub zero: u64,
    pub non_finite: u64,
    pub out_of_range: u64,
    /// Inside the robot's own body.
    pub body: u64,
}

impl PointCounts {
    pub fn add(&mut self, o: &PointCounts) {
        self.kept += o.kept;
        self.zero += o.zero;
        self.non_finite += o.non_finite;
        self.out_of_range += o.out_of_range;
        self.body += o.body;
    }
}

/// The base's motion from the previous frame to this one: `prev^-1 * this`, over `dt_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Motion {
    pub delta: Isometry3<f64>,
    pub dt_s: f64,
}

impl Motion {
    /// The motion between two poses of the base (world frame) `dt_s` apart; `None` when the
    /// interval is not positive (no motion can be told).
    pub fn between(prev: &Isometry3<f64>, this: &Isometry3<f64>, dt_s: f64) -> Option<Motion> {
        (dt_s > 0.0 && dt_s.is_finite()).then(|| Motion {
            delta: prev.inverse() * this,
            dt_s,
        })
    }

    /// The base at `t_s` (relative to this frame's stamp) in the base frame at the stamp.
    fn at(&self, t_s: f64) -> Isometry3<f64> {
        let s = t_s / self.dt_s;
        Isometry3::from_parts(
            Translation3::from(self.delta.translation.vector * s),
            self.delta.rotation.powf(s),
        )
    }
}

impl PointFilter {
    /// The point, unless it is not finite, at (0, 0, 0) or out of range (counted in `c`).
    fn screen(&self, [x, y, z]: [f32; 3], c: &mut PointCounts) -> Option<Point3<f64>> {
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            c.non_finite += 1;
            return None;
        }
        if x == 0.0 && y == 0.0 && z == 0.0 {
            c.zero += 1;
            return None;
        }
        let p = Point3::new(f64::from(x), f64::from(y), f64::from(z));
        let r = p.coords.norm();
        if !(r <= self.max_range_m && r >= self.min_range_m) {
            c.out_of_range += 1;
            return None;
        }
        Some(p)
    }

    /// The points (in the sensor's frame) this filter keeps: as [`cloud`] keeps a frame's,
    /// for clouds that come from elsewhere (a ROS driver's, with no per-point times to
    /// de-skew by).
    pub fn keep(&self, points: &[[f32; 3]], base_from_sensor: &Isometry3<f64>) -> Cloud {
        let mut out = Cloud {
            points: Vec::with_capacity(points.len()),
            counts: PointCounts::default(),
        };
        for &v in points {
            let Some(p) = self.screen(v, &mut out.counts) else {
                continue;
            };
            if self.body.contains(&(base_from_sensor * p)) {
                out.counts.body += 1;
                continue;
            }
            out.counts.kept += 1;
            out.points.push(v);
        }
        out
    }
}

/// A cloud's usable points in the sensor frame (de-skewed to the frame's stamp).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Cloud {
    pub points: Vec<[f32; 3]>,
    pub counts: PointCounts,
}

/// The frame's points, checked and de-skewed (`motion`: the base's since the last frame; only
/// `XYZIRT` carries the times it needs). An image frame gives no points.
pub fn cloud(
    frame: &RawFrame,
    base_from_sensor: &Isometry3<f64>,
    filter: &PointFilter,
    motion: Option<&Motion>,
) -> Cloud {
    let format = frame.header.format;
    if !format.is_cloud() {
        return Cloud::default();
    }
    let stride = format.channels() * 4;
    let sensor_from_base = base_from_sensor.inverse();
    let mut out = Cloud {
        points: Vec::with_capacity(frame.data.len() / stride),
        counts: PointCounts::default(),
    };
    let c = &mut out.counts;
    for rec in frame.data.chunks_exact(stride) {
        let f = |k: usize| {
            f32::from_le_bytes([rec[4 * k], rec[4 * k + 1], rec[4 * k + 2], rec[4 * k + 3]])
        };
        let Some(mut p) = filter.screen([f(0), f(1), f(2)], c) else {
            continue;
        };
        let mut q = base_from_sensor * p;
        if let (Format::Xyzirt, Some(m)) = (format, motion) {
            let t = f64::from(f(5));
            if t.is_finite() && t != 0.0 {
                q = m.at(t) * q;
                p = sensor_from_base * q;
            }
        }
        if filter.body.contains(&q) {
            c.body += 1;
            continue;
        }
        c.kept += 1;
        out.points.push([p.x as f32, p.y as f32, p.z as f32]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::perception::header::{FrameHeader, matrix_json};
    use nalgebra::{Matrix4, UnitQuaternion};

    fn raw(format: Format, records: &[Vec<f32>]) -> RawFrame {
        let id = matrix_json(&Matrix4::identity());
        let text = serde_json::to_vec(&serde_json::json!(["perception-stream-frame", {
            "format": format.name(), "size": records.len(),
            "T-base-to-stream": id, "T-world-to-base": id}]))
        .unwrap();
        let header = FrameHeader::parse(&text).unwrap();
        let data = records
            .iter()
            .flat_map(|r| r.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        RawFrame { header, data }
    }

    #[test]
    fn invalid_far_and_own_body_points_are_dropped_and_counted() {
        // The sensor 0.4 m ahead of the pelvis, looking down at the legs.
        let s = Isometry3::translation(0.4, 0.0, 0.0);
        let f = raw(
            Format::Xyz,
            &[
                vec![0.0, 0.0, 0.0],
                vec![f32::NAN, 1.0, 1.0],
                vec![f32::INFINITY, 1.0, 1.0],
                vec![20.0, 0.0, 0.0],
                // At the pelvis' axis, 0.8 m down: a leg.
                vec![-0.4, 0.05, -0.8],
                vec![2.0, 0.0, 0.0],
                vec![1.0, 1.0, -0.5],
            ],
        );
        let c = cloud(&f, &s, &PointFilter::default(), None);
        assert_eq!(
            c.counts,
            PointCounts {
                kept: 2,
                zero: 1,
                non_finite: 2,
                out_of_range: 1,
                body: 1,
            }
        );
        assert_eq!(c.points, vec![[2.0, 0.0, 0.0], [1.0, 1.0, -0.5]]);
    }

    /// Turning at 0.8 rad/s, a 0.1 s sweep of a wall 5 m away smears by 0.4 m; de-skewed, every
    /// point lands back on the wall.
    #[test]
    fn a_turning_sweep_is_deskewed_onto_the_wall() {
        let rate = 0.8;
        let dt = 0.1;
        let s = Isometry3::from_parts(
            Translation3::new(0.05, 0.0, 0.45),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3),
        );
        // The base at the stamp; the wall x = 5 in the base frame at the stamp.
        let base_at = |t: f64| {
            Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, rate * t),
            )
        };
        let mut records = vec![];
        let n = 200;
        for k in 0..n {
            let t = -dt * (1.0 - k as f64 / n as f64);
            let y = -1.0 + 2.0 * k as f64 / n as f64;
            let wall = Point3::new(5.0, y, 0.3);
            // What the sensor saw at time t, when the base stood at base_at(t).
            let p = (base_at(t) * s).inverse() * wall;
            records.push(vec![p.x as f32, p.y as f32, p.z as f32, 1.0, 0.0, t as f32]);
        }
        let f = raw(Format::Xyzirt, &records);
        let motion = Motion::between(&base_at(-dt), &base_at(0.0), dt).unwrap();
        let to_base = |c: &Cloud| -> Vec<Point3<f64>> {
            c.points
                .iter()
                .map(|p| s * Point3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
                .collect()
        };
        let raw_pts = to_base(&cloud(&f, &s, &PointFilter::default(), None));
        let fixed = to_base(&cloud(&f, &s, &PointFilter::default(), Some(&motion)));
        let worst = |pts: &[Point3<f64>]| {
            pts.iter()
                .map(|q| (q.x - 5.0).abs().max(0.0))
                .fold(0.0, f64::max)
        };
        let smear = raw_pts
            .iter()
            .map(|q| q.y)
            .zip(fixed.iter().map(|q| q.y))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(smear > 0.35, "turning smears the raw sweep: {smear}");
        assert!(
            worst(&fixed) < 2e-3,
            "deskewed onto the wall: {}",
            worst(&fixed)
        );
        for (k, q) in fixed.iter().enumerate() {
            let y = -1.0 + 2.0 * k as f64 / n as f64;
            assert!((q.y - y).abs() < 2e-3, "point {k}: {q}");
        }
        // Walking straight: a translation is de-skewed too.
        let walk = |t: f64| Isometry3::translation(0.5 * t, 0.0, 0.0);
        let motion = Motion::between(&walk(-dt), &walk(0.0), dt).unwrap();
        let t = -0.08f64;
        let p = (walk(t) * s).inverse() * Point3::new(3.0, 0.0, 0.0);
        let f = raw(
            Format::Xyzirt,
            &[vec![p.x as f32, p.y as f32, p.z as f32, 0.0, 0.0, t as f32]],
        );
        let q = to_base(&cloud(&f, &s, &PointFilter::default(), Some(&motion)))[0];
        assert!((q - Point3::new(3.0, 0.0, 0.0)).norm() < 1e-5, "{q}");
        assert!(Motion::between(&walk(0.0), &walk(0.0), 0.0).is_none());
    }
}
