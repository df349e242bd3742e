//! Actions and the status they report.

use serde_json::{Map, Value, json};

use super::pose::{Pose2, nums, read_pose};
use super::{ProtocolError, field_err, obj, opt_f64};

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
    /// Stand in place; `success` at once (the manual's idle behaviour in locomotion).
    Idle,
    Sequential(Vec<Action>),
    /// A status wrapper: the child's status until it has run `seconds`, then `failure`. The
    /// manual does not say the child stops then.
    Timeout {
        action: Box<Action>,
        seconds: f64,
    },
    /// A status wrapper: `running` until `seconds` have passed (from the start, or from the
    /// child's first `success` with `after_success`), then `success`; `failure` if the child
    /// fails. The child keeps running unless a sequence moves on past it.
    Duration {
        action: Box<Action>,
        seconds: f64,
        after_success: bool,
    },
}

/// Digit's own obstacle avoidance, as `mobility-parameters` carry it: on by default (the
/// manual: "Disabling avoid-obstacles is not advised and can lead to unsafe behavior"), keeping
/// `obstacle_threshold_m` from obstacles while an action runs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Mobility {
    pub avoid_obstacles: bool,
    /// The distance the robot keeps from obstacles while avoiding them (m, >= 0).
    pub obstacle_threshold_m: f64,
}

impl Default for Mobility {
    fn default() -> Self {
        Mobility {
            avoid_obstacles: true,
            obstacle_threshold_m: 0.1,
        }
    }
}

impl Mobility {
    /// The `mobility-parameters` object: both keys, always.
    pub fn to_json(&self) -> Value {
        json!({
            "avoid-obstacles": self.avoid_obstacles,
            "obstacle-threshold": self.obstacle_threshold_m,
        })
    }
}

impl Action {
    pub fn kind(&self) -> &'static str {
        match self {
            Action::Goto { .. } => "action-goto",
            Action::Move { .. } => "action-move",
            Action::Stand => "action-stand",
            Action::Idle => "action-idle",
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
            Action::Stand | Action::Idle => json!({}),
            Action::Sequential(list) => {
                json!({"actions": list.iter().map(|a| json!([a.kind(), a.fields()])).collect::<Vec<_>>()})
            }
            Action::Timeout { action, seconds } => {
                json!({"action": [action.kind(), action.fields()], "timeout": seconds})
            }
            Action::Duration {
                action,
                seconds,
                after_success,
            } => {
                json!({"action": [action.kind(), action.fields()], "duration": seconds, "after-success": after_success})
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
            "action-idle" => Ok(Action::Idle),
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
                after_success: match f.get("after-success") {
                    None | Some(Value::Null) => false,
                    Some(Value::Bool(b)) => *b,
                    Some(_) => return Err(field_err("after-success", "needs true or false")),
                },
                action: Box::new(nested(f.get("action"), "action")?),
            }),
            other => Err(ProtocolError::Shape(format!("unknown action `{other}`"))),
        }
    }
}

/// `action-goto` to a pose in the world frame.
pub fn goto(
    target: Pose2,
    position_tolerance: f64,
    orientation_tolerance: f64,
    mobility: Mobility,
) -> Action {
    Action::Goto {
        target,
        reference_frame: Some(json!({"special-frame": "world"})),
        position_tolerance: Some(position_tolerance),
        orientation_tolerance: Some(orientation_tolerance),
        mobility: Some(mobility.to_json()),
    }
}

/// A streamed motion the robot bounds itself, from what the manual guarantees:
/// `action-sequential [action-duration {action-move, seconds}, action-idle]`. The duration
/// keeps the sequence on the move for `seconds` from its start, then succeeds, and the
/// sequence moves on to `action-idle`: the robot stands when commands stop coming. The
/// sequence's `success` therefore means the bound fired, never arrival.
pub fn bounded_move(axy: [f64; 3], mobility: Mobility, seconds: f64) -> Action {
    Action::Sequential(vec![
        Action::Duration {
            action: Box::new(Action::Move {
                axy,
                mobility: Some(mobility.to_json()),
            }),
            seconds,
            after_success: false,
        },
        Action::Idle,
    ])
}
