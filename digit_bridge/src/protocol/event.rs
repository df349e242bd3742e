//! What the robot sends: read by the client and the followers, written by the mock, through
//! the same type (round-trip tested).

use serde_json::{Value, json};

use super::read_velocity;
use super::{CHANGE_ACTION, Frame, Pose2, Representation, Status, Velocity2, read_pose};

/// What the robot sends, read from a frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Privileges {
        has: bool,
    },
    ObjectKinematics {
        transform: Pose2,
        velocity: Option<Velocity2>,
        /// The encoding the transform came in (and is written in).
        representation: Representation,
    },
    RobotStatus {
        operation_mode: Option<String>,
        status: Option<String>,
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
    /// `perception-streams`: the streams offered (`available-streams`) and, where the robot
    /// says, those running (`active-streams`).
    PerceptionStreams {
        available: Vec<String>,
        active: Vec<String>,
    },
    /// `perception-stream-response`: the TCP port a started stream is served on.
    PerceptionStreamResponse {
        port: u16,
    },
    /// Anything else, kept whole.
    Other(Frame),
}

/// The height of the base in a written `object-kinematics` (Digit's pelvis stands about
/// 0.95 m up).
const BASE_HEIGHT_M: f64 = 0.95;

impl Event {
    pub fn read(f: &Frame) -> Event {
        let info = || f.str("info").unwrap_or("").to_string();
        match f.kind.as_str() {
            "privileges" => Event::Privileges {
                has: has_privilege(f),
            },
            "object-kinematics" => {
                let transform = f.get("transform");
                match (
                    transform.map(read_pose),
                    transform.and_then(Representation::of),
                ) {
                    (Some(Ok(transform)), Some(representation)) => Event::ObjectKinematics {
                        transform,
                        velocity: f.get("velocity").and_then(|v| read_velocity(v).ok()),
                        representation,
                    },
                    _ => Event::Other(f.clone()),
                }
            }
            "robot-status" => Event::RobotStatus {
                operation_mode: f.str("operation-mode").map(str::to_string),
                status: f.str("status").map(str::to_string),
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
            "perception-streams" => {
                let names = |k: &str| -> Vec<String> {
                    f.get(k)
                        .and_then(Value::as_array)
                        .map(|a| {
                            a.iter()
                                .filter_map(Value::as_str)
                                .map(str::to_string)
                                .collect()
                        })
                        .unwrap_or_default()
                };
                Event::PerceptionStreams {
                    available: names("available-streams"),
                    active: names("active-streams"),
                }
            }
            "perception-stream-response" => match f
                .get("port")
                .and_then(Value::as_u64)
                .and_then(|p| u16::try_from(p).ok())
                .filter(|p| *p > 0)
            {
                Some(port) => Event::PerceptionStreamResponse { port },
                None => Event::Other(f.clone()),
            },
            "error" => Event::Error { info: info() },
            "warning" => Event::Warning { info: info() },
            _ => Event::Other(f.clone()),
        }
    }

    /// The message type this event is sent as.
    pub fn kind(&self) -> &str {
        match self {
            Event::Privileges { .. } => "privileges",
            Event::ObjectKinematics { .. } => "object-kinematics",
            Event::RobotStatus { .. } => "robot-status",
            Event::QueryGroup(_) => "query-group",
            Event::ActionStatus { .. } => "action-status-changed",
            Event::Error { .. } => "error",
            Event::Warning { .. } => "warning",
            Event::PerceptionStreams { .. } => "perception-streams",
            Event::PerceptionStreamResponse { .. } => "perception-stream-response",
            Event::Other(f) => &f.kind,
        }
    }

    /// The event's fields, as the robot writes them.
    pub fn fields(&self) -> Value {
        match self {
            Event::Privileges { has } => {
                json!({"privileges": [{"privilege": CHANGE_ACTION, "has": has}]})
            }
            Event::ObjectKinematics {
                transform,
                velocity,
                representation,
            } => {
                let mut m = serde_json::Map::new();
                m.insert(
                    "transform".into(),
                    representation.pose(*transform, BASE_HEIGHT_M),
                );
                if let Some(v) = velocity {
                    m.insert("velocity".into(), representation.velocity(*v));
                }
                Value::Object(m)
            }
            Event::RobotStatus {
                operation_mode,
                status,
            } => {
                let mut m = serde_json::Map::new();
                if let Some(o) = operation_mode {
                    m.insert("operation-mode".into(), json!(o));
                }
                if let Some(s) = status {
                    m.insert("status".into(), json!(s));
                }
                Value::Object(m)
            }
            Event::QueryGroup(results) => {
                let queries: Vec<Value> = results
                    .iter()
                    .map(|r| match r {
                        Ok(e) => json!([e.kind(), e.fields()]),
                        Err(info) => json!(["error", {"info": info}]),
                    })
                    .collect();
                json!({ "queries": queries })
            }
            Event::ActionStatus { status, info } => {
                json!({"status": status.as_str(), "info": info})
            }
            Event::Error { info } | Event::Warning { info } => json!({ "info": info }),
            Event::PerceptionStreams { available, active } => {
                json!({"available-streams": available, "active-streams": active})
            }
            Event::PerceptionStreamResponse { port } => json!({ "port": port }),
            Event::Other(f) => Value::Object(f.fields.clone()),
        }
    }

    /// The event as a frame with `refnum`.
    pub fn frame(&self, refnum: Option<u64>) -> Frame {
        Frame::new(self.kind(), self.fields(), refnum)
    }

    /// The base pose a kinematics answer (or the first of a periodic result) carries, with
    /// the velocity when given.
    pub fn base_pose(&self) -> Option<(Pose2, Option<Velocity2>)> {
        match self {
            Event::ObjectKinematics {
                transform,
                velocity,
                ..
            } => Some((*transform, *velocity)),
            Event::QueryGroup(results) => results.first()?.as_ref().ok()?.base_pose(),
            _ => None,
        }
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

    /// Every event the mock writes reads back to itself (the client reads what the mock
    /// writes through the same type), in every pose encoding.
    #[test]
    fn events_round_trip() {
        let pose = Pose2 {
            x: 1.5,
            y: -2.0,
            yaw: 0.7,
        };
        let vel = Velocity2 {
            vx: 0.2,
            vy: 0.0,
            wz: -0.3,
        };
        let mut events = vec![
            Event::Privileges { has: true },
            Event::Privileges { has: false },
            Event::RobotStatus {
                operation_mode: Some("locomotion".into()),
                status: Some("ok".into()),
            },
            Event::ActionStatus {
                status: Status::Failure,
                info: "the way is blocked".into(),
            },
            Event::Error {
                info: "no such thing".into(),
            },
            Event::Warning {
                info: "injected warning".into(),
            },
            Event::PerceptionStreamResponse { port: 40123 },
            Event::PerceptionStreams {
                available: vec![
                    "upper-velodyne-vlp16/depth/points".into(),
                    "forward-chest-realsense-d435/depth/image-rect".into(),
                ],
                active: vec!["upper-velodyne-vlp16/depth/points".into()],
            },
            Event::Other(Frame::new(
                "somebody-elses-message",
                json!({"port": 5}),
                None,
            )),
        ];
        for representation in Representation::ALL {
            let (yaw, wz) = match representation {
                Representation::Xy => (0.0, 0.0),
                _ => (pose.yaw, vel.wz),
            };
            let k = Event::ObjectKinematics {
                transform: Pose2 { yaw, ..pose },
                velocity: Some(Velocity2 { wz, ..vel }),
                representation,
            };
            if representation != Representation::Qxyz {
                events.push(Event::QueryGroup(vec![
                    Ok(k.clone()),
                    Err("representation not supported".into()),
                ]));
            }
            events.push(k);
        }
        for e in events {
            for refnum in [None, Some(42)] {
                let text = e.frame(refnum).to_text();
                let f = Frame::parse(&text).unwrap();
                assert_eq!(f.refnum, refnum);
                let back = Event::read(&f);
                // Quaternions go through sin/cos: equal to a few ulps.
                match (&back, &e) {
                    (
                        Event::ObjectKinematics {
                            transform: a,
                            velocity: Some(va),
                            representation: Representation::Qxyz,
                        },
                        Event::ObjectKinematics {
                            transform: b,
                            velocity: Some(vb),
                            ..
                        },
                    ) => assert!(
                        (a.yaw - b.yaw).abs() < 1e-12
                            && (a.x - b.x).abs() < 1e-12
                            && (va.wz - vb.wz).abs() < 1e-12
                            && va.vx == vb.vx,
                        "{text}"
                    ),
                    // Another frame is kept whole, its refnum included.
                    (_, Event::Other(f)) => assert_eq!(
                        back,
                        Event::Other(Frame {
                            refnum,
                            ..f.clone()
                        }),
                        "{text}"
                    ),
                    _ => assert_eq!(back, e, "{text}"),
                }
            }
        }
    }
}
