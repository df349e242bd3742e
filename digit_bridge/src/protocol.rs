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

fn field_err(field: &str, why: impl Into<String>) -> ProtocolError {
    ProtocolError::Field {
        field: field.into(),
        why: why.into(),
    }
}

fn opt_f64(f: &Map<String, Value>, k: &str) -> Result<Option<f64>, ProtocolError> {
    match f.get(k) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite())
            .map(Some)
            .ok_or_else(|| field_err(k, "not a finite number")),
    }
}

fn obj(v: &Value) -> Map<String, Value> {
    v.as_object().cloned().unwrap_or_default()
}

/// An action: what `action-*` messages carry (nested in `action-timeout`, `action-duration`
/// and `action-sequential`).
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    Goto {
        target: Pose2,
        /// `None`: the server's default (the world frame).
        reference_frame: Option<Value>,
        position_tolerance: Option<f64>,
        orientation_tolerance: Option<f64>,
        mobility: Option<Value>,
    },
    /// `axy` = [turn rate, forward, left] in the body frame.
    Move {
        axy: [f64; 3],
        mobility: Option<Value>,
    },
    Stand,
    Sequential(Vec<Action>),
    Timeout {
        action: Box<Action>,
        seconds: f64,
    },
    Duration {
        action: Box<Action>,
        seconds: f64,
    },
}

impl Action {
    pub fn kind(&self) -> &'static str {
        match self {
            Action::Goto { .. } => "action-goto",
            Action::Move { .. } => "action-move",
            Action::Stand => "action-stand",
            Action::Sequential(_) => "action-sequential",
            Action::Timeout { .. } => "action-timeout",
            Action::Duration { .. } => "action-duration",
        }
    }

    pub fn fields(&self) -> Value {
        let put = |m: &mut Map<String, Value>, k: &str, v: &Option<Value>| {
            if let Some(v) = v {
                m.insert(k.into(), v.clone());
            }
        };
        match self {
            Action::Goto {
                target,
                reference_frame,
                position_tolerance,
                orientation_tolerance,
                mobility,
            } => {
                let mut m = Map::new();
                m.insert(
                    "target".into(),
                    json!({"rpyxy": [0.0, 0.0, target.yaw, target.x, target.y]}),
                );
                put(&mut m, "reference-frame", reference_frame);
                put(
                    &mut m,
                    "position-tolerance",
                    &position_tolerance.map(|v| json!(v)),
                );
                put(
                    &mut m,
                    "orientation-tolerance",
                    &orientation_tolerance.map(|v| json!(v)),
                );
                m.insert("heading-constraint".into(), Value::Null);
                put(&mut m, "mobility-parameters", mobility);
                Value::Object(m)
            }
            Action::Move { axy, mobility } => {
                let mut m = Map::new();
                m.insert("velocity".into(), json!({"axy": axy}));
                put(&mut m, "mobility-parameters", mobility);
                Value::Object(m)
            }
            Action::Stand => json!({}),
            Action::Sequential(list) => {
                json!({"actions": list.iter().map(|a| json!([a.kind(), a.fields()])).collect::<Vec<_>>()})
            }
            Action::Timeout { action, seconds } => {
                json!({"action": [action.kind(), action.fields()], "timeout": seconds})
            }
            Action::Duration { action, seconds } => {
                json!({"action": [action.kind(), action.fields()], "duration": seconds})
            }
        }
    }

    pub fn parse(kind: &str, f: &Map<String, Value>) -> Result<Action, ProtocolError> {
        let nested = |v: Option<&Value>, what: &str| -> Result<Action, ProtocolError> {
            let a = v
                .and_then(Value::as_array)
                .filter(|a| !a.is_empty())
                .ok_or_else(|| field_err(what, "needs [type, {fields}]"))?;
            let k = a[0]
                .as_str()
                .ok_or_else(|| field_err(what, "type is not a string"))?;
            Action::parse(k, &obj(a.get(1).unwrap_or(&Value::Null)))
        };
        let positive = |k: &str| -> Result<f64, ProtocolError> {
            opt_f64(f, k)?
                .filter(|v| *v > 0.0)
                .ok_or_else(|| field_err(k, "needs a positive number"))
        };
        match kind {
            "action-goto" => Ok(Action::Goto {
                target: read_pose(
                    f.get("target")
                        .ok_or_else(|| field_err("target", "missing"))?,
                )?,
                reference_frame: f.get("reference-frame").filter(|v| !v.is_null()).cloned(),
                position_tolerance: opt_f64(f, "position-tolerance")?,
                orientation_tolerance: opt_f64(f, "orientation-tolerance")?,
                mobility: f
                    .get("mobility-parameters")
                    .filter(|v| !v.is_null())
                    .cloned(),
            }),
            "action-move" => {
                let v = f
                    .get("velocity")
                    .and_then(|v| v.get("axy"))
                    .ok_or_else(|| {
                        field_err("velocity", "needs {\"axy\": [turn rate, forward, left]}")
                    })?;
                let n = nums(v, 3, "velocity.axy")?;
                Ok(Action::Move {
                    axy: [n[0], n[1], n[2]],
                    mobility: f
                        .get("mobility-parameters")
                        .filter(|v| !v.is_null())
                        .cloned(),
                })
            }
            "action-stand" => Ok(Action::Stand),
            "action-sequential" => {
                let list = f
                    .get("actions")
                    .and_then(Value::as_array)
                    .ok_or_else(|| field_err("actions", "needs a list of [type, {fields}]"))?;
                list.iter()
                    .map(|a| nested(Some(a), "actions"))
                    .collect::<Result<_, _>>()
                    .map(Action::Sequential)
            }
            "action-timeout" => Ok(Action::Timeout {
                seconds: positive("timeout")?,
                action: Box::new(nested(f.get("action"), "action")?),
            }),
            "action-duration" => Ok(Action::Duration {
                seconds: positive("duration")?,
                action: Box::new(nested(f.get("action"), "action")?),
            }),
            other => Err(ProtocolError::Shape(format!("unknown action `{other}`"))),
        }
    }
}

/// A kinematics query (`get-object-kinematics`).
#[derive(Debug, Clone, PartialEq)]
pub struct KinematicsQuery {
    pub object: Value,
    pub relative_to: Value,
    pub representation: String,
}

impl KinematicsQuery {
    /// The base in the world frame, as `rpyxyz`.
    pub fn base() -> Self {
        KinematicsQuery {
            object: json!({"robot-frame": "base"}),
            relative_to: json!({"special-frame": "world"}),
            representation: "rpyxyz".into(),
        }
    }
}

/// Every message a client sends, in both directions of this crate: built by the client and
/// the follower, parsed by the mock.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    RequestPrivilege {
        privilege: String,
        priority: i64,
    },
    DropPrivilege,
    GetPrivileges,
    GetObjectKinematics(KinematicsQuery),
    GetRobotStatus,
    /// Periodic queries (kinematics only here), every `period_s`.
    QueryGroup {
        queries: Vec<KinematicsQuery>,
        period_s: f64,
    },
    CancelQuery {
        reference: u64,
    },
    RemoveAction {
        reference: u64,
    },
    Action(Action),
}

impl Request {
    pub fn privilege(priority: i64) -> Self {
        Request::RequestPrivilege {
            privilege: CHANGE_ACTION.into(),
            priority,
        }
    }

    pub fn kind(&self) -> &'static str {
        match self {
            Request::RequestPrivilege { .. } => "request-privilege",
            Request::DropPrivilege => "drop-privilege",
            Request::GetPrivileges => "get-privileges",
            Request::GetObjectKinematics(_) => "get-object-kinematics",
            Request::GetRobotStatus => "get-robot-status",
            Request::QueryGroup { .. } => "query-group",
            Request::CancelQuery { .. } => "cancel-query",
            Request::RemoveAction { .. } => "remove-action",
            Request::Action(a) => a.kind(),
        }
    }

    pub fn fields(&self) -> Value {
        let kin = |q: &KinematicsQuery| json!({"object": q.object, "relative-to": q.relative_to, "in-coordinates-of": {}, "representation": q.representation});
        match self {
            Request::RequestPrivilege {
                privilege,
                priority,
            } => {
                json!({"privilege": privilege, "priority": priority})
            }
            Request::DropPrivilege => json!({"privilege": CHANGE_ACTION}),
            Request::GetPrivileges | Request::GetRobotStatus => json!({}),
            Request::GetObjectKinematics(q) => kin(q),
            Request::QueryGroup { queries, period_s } => json!({
                "queries": queries.iter().map(|q| json!(["get-object-kinematics", kin(q)])).collect::<Vec<_>>(),
                "period": period_s,
            }),
            Request::CancelQuery { reference } | Request::RemoveAction { reference } => {
                json!({"reference-number": reference})
            }
            Request::Action(a) => a.fields(),
        }
    }

    /// The message as a frame with `refnum`.
    pub fn frame(&self, refnum: Option<u64>) -> Frame {
        Frame::new(self.kind(), self.fields(), refnum)
    }

    pub fn parse(f: &Frame) -> Result<Request, ProtocolError> {
        let fl = &f.fields;
        let reference = |k: &str| {
            fl.get("reference-number")
                .and_then(Value::as_u64)
                .ok_or_else(|| {
                    field_err("reference-number", format!("{k} needs `reference-number`"))
                })
        };
        let kin = |m: &Map<String, Value>| KinematicsQuery {
            object: m
                .get("object")
                .cloned()
                .unwrap_or(json!({"robot-frame": "base"})),
            relative_to: m
                .get("relative-to")
                .cloned()
                .unwrap_or(json!({"special-frame": "world"})),
            representation: m
                .get("representation")
                .and_then(Value::as_str)
                .unwrap_or("rpyxyz")
                .to_string(),
        };
        match f.kind.as_str() {
            "request-privilege" => Ok(Request::RequestPrivilege {
                privilege: f
                    .str("privilege")
                    .ok_or_else(|| field_err("privilege", "missing"))?
                    .to_string(),
                priority: fl.get("priority").and_then(Value::as_i64).unwrap_or(0),
            }),
            "drop-privilege" => Ok(Request::DropPrivilege),
            "get-privileges" => Ok(Request::GetPrivileges),
            "get-object-kinematics" => Ok(Request::GetObjectKinematics(kin(fl))),
            "get-robot-status" => Ok(Request::GetRobotStatus),
            "query-group" => {
                let qs = fl
                    .get("queries")
                    .and_then(Value::as_array)
                    .ok_or_else(|| field_err("queries", "query-group needs `queries`"))?;
                let queries = qs
                    .iter()
                    .map(|q| match q.get(0).and_then(Value::as_str) {
                        Some("get-object-kinematics") => {
                            Ok(kin(&obj(q.get(1).unwrap_or(&Value::Null))))
                        }
                        _ => Err(field_err("queries", "periodic get-object-kinematics only")),
                    })
                    .collect::<Result<_, _>>()?;
                Ok(Request::QueryGroup {
                    queries,
                    period_s: opt_f64(fl, "period")?.unwrap_or(0.1).max(0.01),
                })
            }
            "cancel-query" => Ok(Request::CancelQuery {
                reference: reference("cancel-query")?,
            }),
            "remove-action" => Ok(Request::RemoveAction {
                reference: reference("remove-action")?,
            }),
            k if k.starts_with("action-") => Ok(Request::Action(Action::parse(k, fl)?)),
            other => Err(ProtocolError::Shape(format!(
                "unknown message type `{other}`"
            ))),
        }
    }
}

/// What the robot sends, read from a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Privileges {
        has: bool,
    },
    ObjectKinematics {
        transform: Pose2,
        velocity: Option<Pose2>,
    },
    RobotStatus {
        operation_mode: Option<String>,
    },
    /// One periodic result: each query's answer in order (an `error` slot is `Err`).
    QueryGroup(Vec<Result<Event, String>>),
    ActionStatus {
        status: Status,
        info: String,
    },
    Error {
        info: String,
    },
    Warning {
        info: String,
    },
    /// Anything else, kept whole.
    Other(Frame),
}

impl Event {
    pub fn read(f: &Frame) -> Event {
        let info = || f.str("info").unwrap_or("").to_string();
        match f.kind.as_str() {
            "privileges" => Event::Privileges {
                has: has_privilege(f),
            },
            "object-kinematics" => match f.get("transform").map(read_pose) {
                Some(Ok(transform)) => Event::ObjectKinematics {
                    transform,
                    velocity: f.get("velocity").and_then(|v| read_pose(v).ok()),
                },
                _ => Event::Other(f.clone()),
            },
            "robot-status" => Event::RobotStatus {
                operation_mode: f.str("operation-mode").map(str::to_string),
            },
            "query-group" | "query-group-result" => Event::QueryGroup(
                f.get("queries")
                    .and_then(Value::as_array)
                    .map(|qs| {
                        qs.iter()
                            .map(|q| {
                                let k = q.get(0).and_then(Value::as_str).unwrap_or("");
                                let inner =
                                    Frame::new(k, q.get(1).cloned().unwrap_or(Value::Null), None);
                                match Event::read(&inner) {
                                    Event::Error { info } => Err(info),
                                    e => Ok(e),
                                }
                            })
                            .collect()
                    })
                    .unwrap_or_default(),
            ),
            "action-status-changed" => match f.str("status").and_then(Status::parse) {
                Some(status) => Event::ActionStatus {
                    status,
                    info: info(),
                },
                None => Event::Other(f.clone()),
            },
            "error" => Event::Error { info: info() },
            "warning" => Event::Warning { info: info() },
            _ => Event::Other(f.clone()),
        }
    }

    /// The base pose a kinematics answer (or the first of a periodic result) carries, with
    /// the velocity (forward, turn rate) when given.
    pub fn base_pose(&self) -> Option<(Pose2, Option<(f64, f64)>)> {
        match self {
            Event::ObjectKinematics {
                transform,
                velocity,
            } => Some((*transform, velocity.map(|v| (v.x, v.yaw)))),
            Event::QueryGroup(results) => results.first()?.as_ref().ok()?.base_pose(),
            _ => None,
        }
    }
}

/// `request-privilege` fields (kept for callers that build frames by hand).
pub fn request_privilege(priority: i64) -> Value {
    Request::privilege(priority).fields()
}

/// `action-goto` to a pose in the world frame.
pub fn goto(target: Pose2, position_tolerance: f64, orientation_tolerance: f64) -> Action {
    Action::Goto {
        target,
        reference_frame: Some(json!({"special-frame": "world"})),
        position_tolerance: Some(position_tolerance),
        orientation_tolerance: Some(orientation_tolerance),
        mobility: Some(json!({"avoid-obstacles": false})),
    }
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

    /// Every request the client sends parses back to itself (the mock reads what the client
    /// writes through the same type).
    #[test]
    fn requests_round_trip() {
        let g = goto(
            Pose2 {
                x: 1.0,
                y: 2.0,
                yaw: 0.5,
            },
            0.05,
            0.2,
        );
        for r in [
            Request::privilege(3),
            Request::GetRobotStatus,
            Request::GetObjectKinematics(KinematicsQuery::base()),
            Request::QueryGroup {
                queries: vec![KinematicsQuery::base()],
                period_s: 0.05,
            },
            Request::CancelQuery { reference: 4 },
            Request::RemoveAction { reference: 5 },
            Request::Action(Action::Stand),
            Request::Action(Action::Timeout {
                action: Box::new(g.clone()),
                seconds: 12.0,
            }),
            Request::Action(Action::Duration {
                action: Box::new(Action::Move {
                    axy: [0.1, 0.3, 0.0],
                    mobility: Some(json!({"avoid-obstacles": false})),
                }),
                seconds: 0.3,
            }),
            Request::Action(Action::Sequential(vec![g, Action::Stand])),
        ] {
            let f = Frame::parse(&r.frame(Some(9)).to_text()).unwrap();
            assert_eq!(Request::parse(&f).unwrap(), r, "{}", f.to_text());
        }
        let f = Frame::parse(r#"["remove-action",{},3]"#).unwrap();
        assert!(
            Request::parse(&f).is_err(),
            "remove-action without its refnum"
        );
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
