//! How the runtime refuses a request: a kind (for the HTTP status) and a stable code.

/// What kind of refusal a request met, for the HTTP status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The request itself is wrong.
    BadRequest,
    /// The request conflicts with the robot's state.
    Conflict,
    /// Well-formed but impossible (an unreachable goal).
    Unprocessable,
    /// The runtime is gone.
    Unavailable,
}

/// A refused request: a stable code and a message.
#[derive(Debug, Clone, PartialEq)]
pub struct RuntimeError {
    /// What kind.
    pub kind: ErrorKind,
    /// Stable machine-readable code.
    pub code: &'static str,
    /// For people.
    pub message: String,
}

impl RuntimeError {
    pub(super) fn new(kind: ErrorKind, code: &'static str, message: impl Into<String>) -> Self {
        RuntimeError {
            kind,
            code,
            message: message.into(),
        }
    }

    /// Refused while the emergency stop is engaged.
    pub(super) fn estop_engaged() -> Self {
        RuntimeError::new(
            ErrorKind::Conflict,
            "estop_engaged",
            "release the emergency stop first",
        )
    }
}
