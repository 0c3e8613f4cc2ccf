/// What can go wrong in an agent.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AgentError {
    /// A configuration value is out of its range; `key` is its dotted path inside `[agent]`.
    #[error("invalid value for `{key}`: {message}")]
    InvalidConfig { key: String, message: String },
    /// An input had the wrong length for the agent's shape.
    #[error("{what} has length {got}, expected {expected}")]
    ShapeMismatch {
        what: &'static str,
        got: usize,
        expected: usize,
    },
    /// A gradient step was due while a lane's replay buffer was still empty.
    #[error("lane {lane} has an empty replay buffer at its first gradient step")]
    EmptyReplay { lane: usize },
    /// A checkpoint could not be restored into this agent.
    #[error("checkpoint does not fit this agent: {0}")]
    Checkpoint(String),
    /// Training produced a non-finite value: the run's numbers are meaningless from here on.
    /// `lane` is the first lane whose parameters are non-finite (`None` when the loss is
    /// non-finite but every parameter still is finite: the loss sums all lanes).
    #[error("non-finite {quantity}{}", lane.map_or(String::new(), |l| format!(" in lane {l}")))]
    Diverged {
        lane: Option<usize>,
        quantity: &'static str,
    },
    /// A tensor could not be read back from the backend.
    #[error("tensor read failed: {0}")]
    Tensor(String),
}

/// `Ok` if `holds`, else the error for `key`: "must be `rule`, got `value`".
pub(crate) fn require(
    holds: bool,
    key: &str,
    rule: &str,
    value: impl std::fmt::Display,
) -> Result<(), AgentError> {
    match holds {
        true => Ok(()),
        false => Err(invalid(key, format!("must be {rule}, got {value}"))),
    }
}

pub(crate) fn invalid(key: &str, message: impl Into<String>) -> AgentError {
    AgentError::InvalidConfig {
        key: key.to_string(),
        message: message.into(),
    }
}
