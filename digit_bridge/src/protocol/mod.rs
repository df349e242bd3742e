//! Digit's JSON API framing: every text frame is `[type, {fields}, refnum?]`.
//!
//! # Layout
//! * [`frame`](Frame): the frame itself; it keeps every field it was given (unknown ones
//!   included), so nothing is dropped on sending and nothing unknown is lost on receipt.
//! * `pose`: [`Pose2`] and the encodings the API uses (`xy`, `rpyxy`, `rpyxyz`, `qxyz` with w
//!   first, `axy`), read and written ([`Representation`]).
//! * `action`: [`Action`] (what `action-*` messages carry) and the [`Status`] an action reports.
//! * `request`: [`Request`], every message a client sends: built by the client and the
//!   followers, parsed by the mock.
//! * `event`: [`Event`], what the robot sends: written by the mock, read by the client and the
//!   followers.

use serde_json::{Map, Value};

mod action;
mod event;
mod frame;
mod pose;
mod request;

pub use action::{Action, Mobility, Status, bounded_move, goto};
pub use event::{Event, has_privilege};
pub use frame::Frame;
pub use pose::{
    Pose2, Representation, Velocity2, read_pose, read_velocity, segment_distance, wrap_angle,
};
pub use request::{FlowControl, KinematicsQuery, Request, request_privilege};

/// The WebSocket subprotocol Digit's JSON API requires.
pub const SUBPROTOCOL: &str = "json-v1-agility";

/// The privilege needed for actions.
pub const CHANGE_ACTION: &str = "change-action-command";

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtocolError {
    #[error("not JSON: {0}")]
    Json(String),
    #[error("a frame is [type, {{fields}}, refnum?]: {0}")]
    Shape(String),
    #[error("field `{field}`: {why}")]
    Field { field: String, why: String },
}

pub(crate) fn field_err(field: &str, why: impl Into<String>) -> ProtocolError {
    ProtocolError::Field {
        field: field.into(),
        why: why.into(),
    }
}

pub(crate) fn opt_f64(f: &Map<String, Value>, k: &str) -> Result<Option<f64>, ProtocolError> {
    match f.get(k) {
        None | Some(Value::Null) => Ok(None),
        Some(v) => v
            .as_f64()
            .filter(|x| x.is_finite())
            .map(Some)
            .ok_or_else(|| field_err(k, "not a finite number")),
    }
}

pub(crate) fn obj(v: &Value) -> Map<String, Value> {
    v.as_object().cloned().unwrap_or_default()
}
