//! Why the mock refuses a request: the `info` of the `error` it answers with, one variant a
//! rule (below the handlers and the robot, which both refuse).

use serde_json::Value;

/// Why the mock refuses a request: the `info` of the `error` it answers with.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub(super) enum Refusal {
    #[error("{0}")]
    Request(#[from] crate::protocol::ProtocolError),
    #[error("unknown privilege `{0}`")]
    UnknownPrivilege(String),
    #[error("{0} needs the change-action-command privilege")]
    NoPrivilege(&'static str),
    #[error("{kind} refused: operation mode is `{mode}`")]
    Mode { kind: &'static str, mode: String },
    #[error("query-group needs a refnum")]
    NoRefnum,
    #[error("no perception stream `{0}` (streams: {1})")]
    NoStream(String, String),
    #[error(
        "`{0}` is an image stream: the mock lists Agility's image streams but serves point streams only"
    )]
    ImageStream(String),
    #[error("Duplicate stream `{0}`: it is running (stop it first)")]
    DuplicateStream(String),
    #[error("representation `{0}` is not supported by the mock (rpyxyz, rpyxy, axy, xy)")]
    Representation(String),
    #[error(
        "reference-frame {0} is not supported by the mock (only {{\"special-frame\": \"world\"}})"
    )]
    ReferenceFrame(Value),
    #[error("mobility-parameters `{0}`: {1} is not a value it takes")]
    MobilityValue(String, Value),
    #[error(
        "mobility-parameters `{0}` is not modelled by the mock (avoid-obstacles and obstacle-threshold are)"
    )]
    MobilityKey(String),
    #[error("mobility-parameters: unknown key `{0}`")]
    UnknownMobilityKey(String),
    #[error("remove-action: no action with reference-number {0} in the action command")]
    NoSuchAction(u64),
    #[error("mobility-parameters must be an object, got {0}")]
    MobilityShape(Value),
    #[error("object {0} is not supported by the mock (only {{\"robot-frame\": \"base\"}})")]
    Object(Value),
    #[error("relative-to {0} is not supported by the mock (only the world frame)")]
    RelativeTo(Value),
}
