//! Digit's JSON API framing: every text frame is `[type, {fields}, refnum?]`.
//!
//! A [`Frame`] keeps every field it was given (unknown ones included), so nothing is dropped on
//! sending and nothing unknown is lost on receipt. Helpers build the requests the follower
//! sends and read the replies it needs; poses are read in every encoding the API uses
//! (`xy`, `rpyxy`, `rpyxyz`, `qxyz` with w first, `axy`).

use serde_json::{Map, Value, json};

/// The WebSocket subprotocol Digit's JSON API requires.
pub const SUBPROTOCOL: &str = "json-v1-agility";

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    #[error("not JSON: {0}")]
    Json(String),
    #[error("a frame is [type, {{fields}}, refnum?]: {0}")]
    Shape(String),
    #[error("field `{field}`: {why}")]
    Field { field: String, why: String },
}

/// One message.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub kind: String,
    pub fields: Map<String, Value>,
    pub refnum: Option<u64>,
}

impl Frame {
    pub fn new(kind: &str, fields: Value, refnum: Option<u64>) -> Self {
        let fields = match fields {
            Value::Object(m) => m,
            _ => Map::new(),
        };
        Frame {
            kind: kind.to_string(),
            fields,
            refnum,
        }
    }

    pub fn parse(text: &str) -> Result<Frame, ProtocolError> {
        let v: Value =
            serde_json::from_str(text).map_err(|e| ProtocolError::Json(e.to_string()))?;
        let Value::Array(items) = v else {
            return Err(ProtocolError::Shape("not an array".into()));
        };
        if !(2..=3).contains(&items.len()) {
            return Err(ProtocolError::Shape(format!("{} elements", items.len())));
        }
        let kind = items[0]
            .as_str()
            .ok_or_else(|| ProtocolError::Shape("type is not a string".into()))?
            .to_string();
        let fields = match &items[1] {
            Value::Object(m) => m.clone(),
            _ => return Err(ProtocolError::Shape("fields are not an object".into())),
        };
        let refnum = match items.get(2) {
            None | Some(Value::Null) => None,
            Some(r) => Some(r.as_u64().ok_or_else(|| {
                ProtocolError::Shape("refnum is not a non-negative integer".into())
            })?),
        };
        Ok(Frame {
            kind,
            fields,
            refnum,
        })
    }

    pub fn to_text(&self) -> String {
        let mut a = vec![
            Value::String(self.kind.clone()),
            Value::Object(self.fields.clone()),
        ];
        if let Some(r) = self.refnum {
            a.push(json!(r));
        }
        Value::Array(a).to_string()
    }

    pub fn get(&self, k: &str) -> Option<&Value> {
        self.fields.get(k)
    }

    pub fn str(&self, k: &str) -> Option<&str> {
        self.fields.get(k).and_then(Value::as_str)
    }
}

/// A planar pose in some frame: position and yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    pub x: f64,
    pub y: f64,
    pub yaw: f64,
}

fn nums(v: &Value, n: usize, key: &str) -> Result<Vec<f64>, ProtocolError> {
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

/// What an action reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    Running,
    Success,
    Failure,
    Inactive,
}

impl Status {
    pub fn parse(s: &str) -> Option<Status> {
        Some(match s {
            "running" => Status::Running,
            "success" => Status::Success,
            "failure" => Status::Failure,
            "inactive" => Status::Inactive,
            _ => return None,
        })
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Success => "success",
            Status::Failure => "failure",
            Status::Inactive => "inactive",
        }
    }
}

/// The privilege needed for actions.
pub const CHANGE_ACTION: &str = "change-action-command";

pub fn request_privilege(priority: i64) -> Value {
    json!({"privilege": CHANGE_ACTION, "priority": priority})
}

/// `action-goto` to a pose in the world frame.
pub fn goto(target: Pose2, position_tolerance: f64, orientation_tolerance: f64) -> Value {
    json!({
        "target": {"rpyxy": [0.0, 0.0, target.yaw, target.x, target.y]},
        "reference-frame": {"special-frame": "world"},
        "position-tolerance": position_tolerance,
        "orientation-tolerance": orientation_tolerance,
        "heading-constraint": null,
        "mobility-parameters": {"avoid-obstacles": false},
    })
}

/// An action wrapped so that the robot bounds it itself.
pub fn with_timeout(kind: &str, fields: Value, timeout_s: f64) -> Value {
    json!({"action": [kind, fields], "timeout": timeout_s})
}

/// `get-object-kinematics` of the base in the world frame.
pub fn base_kinematics() -> Value {
    json!({"object": {"robot-frame": "base"}, "relative-to": {"special-frame": "world"}, "in-coordinates-of": {}, "representation": "rpyxyz"})
}

/// Whether a `privileges` reply grants `change-action-command`.
pub fn has_privilege(f: &Frame) -> bool {
    f.get("privileges")
        .and_then(Value::as_array)
        .is_some_and(|l| {
            l.iter().any(|p| {
                p.get("privilege").and_then(Value::as_str) == Some(CHANGE_ACTION)
                    && p.get("has").and_then(Value::as_bool) == Some(true)
            })
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_keep_unknown_fields() {
        let t = r#"["action-status-changed",{"status":"running","info":"","extra":{"a":1}},5]"#;
        let f = Frame::parse(t).unwrap();
        assert_eq!(
            (f.kind.as_str(), f.refnum, f.str("status")),
            ("action-status-changed", Some(5), Some("running"))
        );
        assert_eq!(Frame::parse(&f.to_text()).unwrap(), f);
        assert!(f.to_text().contains("extra"));
        assert_eq!(Frame::parse(r#"["x",{}]"#).unwrap().refnum, None);
        for bad in [
            "{}",
            "[1,{}]",
            r#"["x",[],1]"#,
            r#"["x",{},-1]"#,
            "[",
            r#"["x"]"#,
        ] {
            assert!(Frame::parse(bad).is_err(), "{bad}");
        }
    }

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
}
