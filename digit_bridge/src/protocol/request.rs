//! Every message a client sends.

use serde_json::{Map, Value, json};

use super::{Action, CHANGE_ACTION, Frame, ProtocolError, field_err, obj, opt_f64};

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
    /// Removes the action with this refnum; `None`: the top-level action, replaced with
    /// `action-idle`.
    RemoveAction {
        reference: Option<u64>,
    },
    Action(Action),
    /// The perception streams the robot offers.
    GetPerceptionStreams,
    /// Starts a stream; the robot answers with the TCP port it serves the frames on.
    PerceptionStreamStart {
        stream: String,
        flow_control: FlowControl,
    },
    PerceptionStreamStop {
        stream: String,
    },
}

/// How a perception stream's pace is set (`flow-control`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FlowControl {
    /// The robot sends as fast as it can.
    None,
    /// The client reports, once a second, how many frames it received.
    Framerate,
    /// The client asks for a number of frames at a time (a byte each request).
    Request,
}

impl FlowControl {
    pub fn as_str(self) -> &'static str {
        match self {
            FlowControl::None => "none",
            FlowControl::Framerate => "framerate",
            FlowControl::Request => "request",
        }
    }

    pub fn parse(s: &str) -> Option<FlowControl> {
        Some(match s {
            "none" => FlowControl::None,
            "framerate" => FlowControl::Framerate,
            "request" => FlowControl::Request,
            _ => return None,
        })
    }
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
            Request::GetPerceptionStreams => "get-perception-streams",
            Request::PerceptionStreamStart { .. } => "perception-stream-start",
            Request::PerceptionStreamStop { .. } => "perception-stream-stop",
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
            Request::CancelQuery { reference } => json!({"reference-number": reference}),
            Request::RemoveAction { reference } => match reference {
                Some(r) => json!({"reference-number": r}),
                None => json!({}),
            },
            Request::Action(a) => a.fields(),
            Request::GetPerceptionStreams => json!({}),
            Request::PerceptionStreamStart {
                stream,
                flow_control,
            } => json!({"stream": stream, "flow-control": flow_control.as_str()}),
            Request::PerceptionStreamStop { stream } => json!({ "stream": stream }),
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
        let stream = || {
            f.str("stream")
                .map(str::to_string)
                .ok_or_else(|| field_err("stream", "missing (a stream's name)"))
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
                reference: match fl.get("reference-number") {
                    None | Some(Value::Null) => None,
                    Some(v) => Some(v.as_u64().ok_or_else(|| {
                        field_err("reference-number", "needs a whole number >= 0 (or none)")
                    })?),
                },
            }),
            k if k.starts_with("action-") => Ok(Request::Action(Action::parse(k, fl)?)),
            "get-perception-streams" => Ok(Request::GetPerceptionStreams),
            "perception-stream-start" => Ok(Request::PerceptionStreamStart {
                stream: stream()?,
                flow_control: match f.str("flow-control") {
                    None => FlowControl::None,
                    Some(s) => FlowControl::parse(s).ok_or_else(|| {
                        field_err(
                            "flow-control",
                            format!("`{s}`: must be none, framerate or request"),
                        )
                    })?,
                },
            }),
            "perception-stream-stop" => Ok(Request::PerceptionStreamStop { stream: stream()? }),
            other => Err(ProtocolError::Shape(format!(
                "unknown message type `{other}`"
            ))),
        }
    }
}

/// `request-privilege` fields (kept for callers that build frames by hand).
pub fn request_privilege(priority: i64) -> Value {
    Request::privilege(priority).fields()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::{Pose2, goto};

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
            crate::protocol::Mobility::default(),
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
            Request::RemoveAction { reference: Some(5) },
            Request::RemoveAction { reference: None },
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
                after_success: true,
            }),
            Request::Action(crate::protocol::bounded_move(
                [0.1, 0.3, 0.0],
                crate::protocol::Mobility::default(),
                0.3,
            )),
            Request::Action(Action::Idle),
            Request::Action(Action::Sequential(vec![g, Action::Stand])),
            Request::GetPerceptionStreams,
            Request::PerceptionStreamStart {
                stream: "upper-velodyne-vlp16/depth/points".into(),
                flow_control: FlowControl::Request,
            },
            Request::PerceptionStreamStop {
                stream: "upper-velodyne-vlp16/depth/points".into(),
            },
        ] {
            let f = Frame::parse(&r.frame(Some(9)).to_text()).unwrap();
            assert_eq!(Request::parse(&f).unwrap(), r, "{}", f.to_text());
        }
        let f = Frame::parse(r#"["remove-action",{"reference-number":-1},3]"#).unwrap();
        assert!(
            Request::parse(&f).is_err(),
            "remove-action with a refnum that is not one"
        );
    }
}
