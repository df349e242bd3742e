//! Planar poses and velocities, and the encodings the API carries them in.

use serde_json::{Value, json};

use super::ProtocolError;

/// A planar pose in some frame: position and yaw.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

pub(crate) fn nums(v: &Value, n: usize, key: &str) -> Result<Vec<f64>, ProtocolError> {
    let a = v.as_array().ok_or_else(|| ProtocolError::Field {
        field: key.into(),
        why: "not an array".into(),
    })?;
    let out: Option<Vec<f64>> = a.iter().map(Value::as_f64).collect();
    match out {
        Some(o) if o.len() == n && o.iter().all(|x| x.is_finite()) => Ok(o),
        _ => Err(ProtocolError::Field {
            field: key.into(),
            why: format!("needs {n} finite numbers"),
        }),
    }
}

/// Reads a pose object (`{"rpyxy": [...]}` and the other encodings).
pub fn read_pose(v: &Value) -> Result<Pose2, ProtocolError> {
    let o = v.as_object().ok_or_else(|| ProtocolError::Field {
        field: "pose".into(),
        why: "not an object".into(),
    })?;
    if let Some(a) = o.get("xy") {
        let p = nums(a, 2, "xy")?;
        return Ok(Pose2 {
            x: p[0],
            y: p[1],
            yaw: 0.0,
        });
    }
    if let Some(a) = o.get("rpyxy") {
        let p = nums(a, 5, "rpyxy")?;
        return Ok(Pose2 {
            x: p[3],
            y: p[4],
            yaw: p[2],
        });
    }
    if let Some(a) = o.get("rpyxyz") {
        let p = nums(a, 6, "rpyxyz")?;
        return Ok(Pose2 {
            x: p[3],
            y: p[4],
            yaw: p[2],
        });
    }
    if let Some(a) = o.get("axy") {
        let p = nums(a, 3, "axy")?;
        return Ok(Pose2 {
            x: p[1],
            y: p[2],
            yaw: p[0],
        });
    }
    if let Some(a) = o.get("qxyz") {
        let p = nums(a, 7, "qxyz")?;
        let (w, x, y, z) = (p[0], p[1], p[2], p[3]);
        let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
        return Ok(Pose2 {
            x: p[4],
            y: p[5],
            yaw,
        });
    }
    Err(ProtocolError::Field {
        field: "pose".into(),
        why: format!("no known encoding among {:?}", o.keys().collect::<Vec<_>>()),
    })
}

/// A planar velocity: forward and sideways speed (m/s) and turn rate (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Velocity2 {
    pub vx: f64,
    pub vy: f64,
    pub wz: f64,
}

/// Reads a velocity object (the encodings of a pose, rates in place of angles).
pub fn read_velocity(v: &Value) -> Result<Velocity2, ProtocolError> {
    let p = read_pose(v)?;
    Ok(Velocity2 {
        vx: p.x,
        vy: p.y,
        wz: p.yaw,
    })
}

/// How a pose or a velocity is spelled: the key of its object.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Representation {
    Xy,
    Rpyxy,
    Rpyxyz,
    Axy,
    /// A quaternion, w first, then x, y, z.
    Qxyz,
}

impl Representation {
    pub const ALL: [Representation; 5] = [
        Representation::Xy,
        Representation::Rpyxy,
        Representation::Rpyxyz,
        Representation::Axy,
        Representation::Qxyz,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Representation::Xy => "xy",
            Representation::Rpyxy => "rpyxy",
            Representation::Rpyxyz => "rpyxyz",
            Representation::Axy => "axy",
            Representation::Qxyz => "qxyz",
        }
    }

    pub fn parse(s: &str) -> Option<Representation> {
        Self::ALL.into_iter().find(|r| r.as_str() == s)
    }

    /// The encoding an object uses (the first known key, in [`read_pose`]'s order).
    pub fn of(v: &Value) -> Option<Representation> {
        let o = v.as_object()?;
        Self::ALL.into_iter().find(|r| o.contains_key(r.as_str()))
    }

    /// `{"<key>": [...]}` for a pose at height `z_m` (where the encoding has a height); `xy`
    /// drops the yaw.
    pub fn pose(self, p: Pose2, z_m: f64) -> Value {
        let a = match self {
            Representation::Xy => json!([p.x, p.y]),
            Representation::Rpyxy => json!([0.0, 0.0, p.yaw, p.x, p.y]),
            Representation::Rpyxyz => json!([0.0, 0.0, p.yaw, p.x, p.y, z_m]),
            Representation::Axy => json!([p.yaw, p.x, p.y]),
            Representation::Qxyz => {
                let (s, c) = (p.yaw / 2.0).sin_cos();
                json!([c, 0.0, 0.0, s, p.x, p.y, z_m])
            }
        };
        json!({ self.as_str(): a })
    }

    /// A velocity in the same spelling (no vertical motion); `xy` drops the turn rate.
    pub fn velocity(self, v: Velocity2) -> Value {
        let a = match self {
            Representation::Xy => json!([v.vx, v.vy]),
            Representation::Rpyxy => json!([0.0, 0.0, v.wz, v.vx, v.vy]),
            Representation::Rpyxyz => json!([0.0, 0.0, v.wz, v.vx, v.vy, 0.0]),
            Representation::Axy => json!([v.wz, v.vx, v.vy]),
            Representation::Qxyz => {
                // An angular rate has no quaternion form: the rotation over one second.
                let (s, c) = (v.wz / 2.0).sin_cos();
                json!([c, 0.0, 0.0, s, v.vx, v.vy, 0.0])
            }
        };
        json!({ self.as_str(): a })
    }
}
/// An angle wrapped to (-pi, pi].
pub fn wrap_angle(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

/// The distance from `p` to the segment `a`-`b`, and where along it (0 at `a`, 1 at `b`) the
/// nearest point lies.
pub fn segment_distance(p: [f64; 2], a: Pose2, b: Pose2) -> (f64, f64) {
    let (dx, dy) = (b.x - a.x, b.y - a.y);
    let l2 = dx * dx + dy * dy;
    let s = if l2 > 0.0 {
        (((p[0] - a.x) * dx + (p[1] - a.y) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a.x - s * dx).hypot(p[1] - a.y - s * dy), s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn poses_in_every_encoding() {
        let yaw = 0.3f64;
        let q = [(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()];
        for v in [
            json!({"rpyxy": [0, 0, yaw, 1.0, 2.0]}),
            json!({"rpyxyz": [0, 0, yaw, 1.0, 2.0, 0.9]}),
            json!({"axy": [yaw, 1.0, 2.0]}),
            json!({"qxyz": [q[0], q[1], q[2], q[3], 1.0, 2.0, 0.9]}),
        ] {
            let p = read_pose(&v).unwrap();
            assert!(
                (p.x - 1.0).abs() < 1e-12
                    && (p.y - 2.0).abs() < 1e-12
                    && (p.yaw - yaw).abs() < 1e-12,
                "{v}"
            );
        }
        assert_eq!(
            read_pose(&json!({"xy": [1, 2]})).unwrap(),
            Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 0.0
            }
        );
        assert!(read_pose(&json!({"rpyxy": [0, 0, 1]})).is_err());
        assert!(read_pose(&json!({"polar": [1]})).is_err());
    }

    /// Every encoding writes what it reads back (`xy` has no yaw).
    #[test]
    fn poses_and_velocities_write_what_they_read() {
        let p = Pose2 {
            x: -1.25,
            y: 3.5,
            yaw: 2.75,
        };
        let v = Velocity2 {
            vx: 0.3,
            vy: -0.05,
            wz: 0.4,
        };
        for r in Representation::ALL {
            let w = r.pose(p, 0.95);
            assert_eq!(Representation::of(&w), Some(r));
            assert_eq!(Representation::parse(r.as_str()), Some(r));
            let back = read_pose(&w).unwrap();
            let want_yaw = if r == Representation::Xy { 0.0 } else { p.yaw };
            assert!(
                (back.x - p.x).abs() < 1e-12
                    && (back.y - p.y).abs() < 1e-12
                    && (back.yaw - want_yaw).abs() < 1e-12,
                "{w}"
            );
            let back = read_velocity(&r.velocity(v)).unwrap();
            let want_wz = if r == Representation::Xy { 0.0 } else { v.wz };
            assert!(
                (back.vx - v.vx).abs() < 1e-12
                    && (back.vy - v.vy).abs() < 1e-12
                    && (back.wz - want_wz).abs() < 1e-12,
                "{r:?}"
            );
        }
        assert_eq!(Representation::parse("polar"), None);
    }

    #[test]
    fn angles_wrap_into_the_half_open_interval() {
        use std::f64::consts::PI;
        for (a, w) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (-0.5, -0.5),
        ] {
            assert!((wrap_angle(a) - w).abs() < 1e-12, "{a}");
        }
        for k in -50..50 {
            let a = k as f64 * 0.37;
            let w = wrap_angle(a);
            assert!(w > -PI && w <= PI);
            let turns = (a - w) / std::f64::consts::TAU;
            assert!((turns - turns.round()).abs() < 1e-9);
        }
    }
}
