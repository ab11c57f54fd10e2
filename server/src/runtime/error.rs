//! How the runtime refuses a request: a kind (for the HTTP status) and a stable code.

use super::navigation::NavError;

/// What kind of refusal a request met, for the HTTP status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The request itself is wrong.
    BadRequest,
    /// The request conflicts with the robot's state.
    Conflict,
    /// Well-formed but impossible (an unreachable goal).
    Unprocessable,
    /// The runtime cannot serve it now: gone, busy, or unable to (a planner it cannot build).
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

impl From<NavError> for RuntimeError {
    /// A refused goal, with the navigator's own code and kind: the one place they are decided.
    fn from(e: NavError) -> Self {
        RuntimeError::new(e.kind(), e.code(), e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use robot_core::planning::PlanError;

    #[test]
    fn a_refused_goal_keeps_the_navigators_code_kind_and_words() {
        assert_eq!(
            RuntimeError::from(NavError::NoMap),
            RuntimeError::new(
                ErrorKind::Conflict,
                "no_map",
                "there is no map to plan on yet"
            )
        );
        assert_eq!(
            RuntimeError::from(NavError::Plan(PlanError::GoalOutsideMap)),
            RuntimeError::new(
                ErrorKind::Unprocessable,
                "goal_outside_map",
                "the goal is outside the map"
            )
        );
    }
}
