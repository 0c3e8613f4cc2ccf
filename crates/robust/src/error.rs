use real_agent::AgentError;
use real_env::{Actor, EnvError};

/// What can go wrong in a training loop.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum RobustError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// A configuration value is out of its range; `key` is relative to its section.
    #[error("invalid value for `{key}`: {message}")]
    InvalidConfig { key: String, message: String },
    /// The agent was built for another number of lanes (seeds) than the run has.
    #[error("the agent has {agent} lanes, the run has {run}")]
    LaneMismatch { agent: usize, run: usize },
    /// The vector environment has another number of lanes than the run has seeds.
    #[error("the environment has {env} lanes, the run has {run}")]
    EnvLaneMismatch { env: usize, run: usize },
    /// A checkpoint does not fit the run being resumed.
    #[error("checkpoint does not fit this run: {0}")]
    Checkpoint(String),
    /// A learner's training produced a non-finite value (the agent's `Diverged`), at its
    /// `env_step`-th env step; `lane` as the agent reports it.
    #[error(
        "the {} diverged at env step {env_step}: non-finite {quantity}{}",
        learner.name(),
        lane.map_or(String::new(), |l| format!(" in lane {l}"))
    )]
    Diverged {
        learner: Actor,
        env_step: u64,
        lane: Option<usize>,
        quantity: &'static str,
    },
    /// The caller's event handler failed (for example, a results file could not be written).
    #[error("{0}")]
    Observer(String),
}

impl RobustError {
    /// `err` from `learner`'s agent at its `env_step`-th env step: a divergence gets the
    /// learner and the step, anything else passes through.
    pub(crate) fn from_agent(err: AgentError, learner: Actor, env_step: u64) -> Self {
        match err {
            AgentError::Diverged { lane, quantity } => Self::Diverged {
                learner,
                env_step,
                lane,
                quantity,
            },
            other => Self::Agent(other),
        }
    }
}
