//! The `[agent]` section of a run config: what every value-based strategy shares, plus one
//! sub-table per strategy for what is particular to it.

use serde::{Deserialize, Serialize};

use crate::error::{AgentError, invalid, require};
use crate::strategy::{Strategy, StrategyConfig, with_strategies};

/// [`Algo`] and [`AgentConfig`] from the strategy registry (`strategy/mod.rs`): a variant and
/// a sub-table per strategy; the fields every value-based strategy shares are written here.
macro_rules! agent_config {
    ($( $(#[$doc:meta])* $variant:ident $key:ident: $strategy:ident, )*) => {
        /// The exploration strategy.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        #[serde(rename_all = "lowercase")]
        pub enum Algo {
            $( $(#[$doc])* $variant, )*
        }

        impl Algo {
            /// The strategy as in configs (`"dqn"`, `"lmcdqn"`, ...).
            pub fn name(self) -> &'static str {
                match self {
                    $( Algo::$variant => stringify!($key), )*
                }
            }

            /// The strategy's default `agent.grad_steps`.
            fn default_grad_steps(self) -> u64 {
                match self {
                    $( Algo::$variant => <crate::strategy::$strategy as Strategy>::DEFAULT_GRAD_STEPS, )*
                }
            }
        }

        /// Agent hyperparameters. Defaults follow the public reference configs for N-Chain
        /// (`configs/nchain/REFERENCE.md`).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields)]
        pub struct AgentConfig {
            /// Exploration strategy.
            pub algo: Algo,
            /// Hidden layer widths of the ReLU MLP.
            #[serde(default = "defaults::hidden")]
            pub hidden: Vec<usize>,
            /// Learning rate (Adam's for DQN and the ensembles, the SGLD step size eta for
            /// Adam LMCDQN).
            #[serde(default = "defaults::lr")]
            pub lr: f64,
            /// Discount factor gamma.
            #[serde(default = "defaults::gamma")]
            pub gamma: f64,
            /// Minibatch size per gradient step.
            #[serde(default = "defaults::batch_size")]
            pub batch_size: usize,
            /// Replay capacity in transitions (per seed).
            #[serde(default = "defaults::replay_capacity")]
            pub replay_capacity: usize,
            /// Target network hard sync period, in gradient steps.
            #[serde(default = "defaults::target_sync_every")]
            pub target_sync_every: u64,
            /// Env steps at the start with uniformly random actions, whatever the strategy
            /// (the reference's `exploration_steps`).
            #[serde(default = "defaults::random_steps")]
            pub random_steps: u64,
            /// Env steps before the first gradient step (the replay must hold a batch by
            /// then).
            #[serde(default = "defaults::learning_starts")]
            pub learning_starts: u64,
            /// Train every this many env steps...
            #[serde(default = "defaults::train_every")]
            pub train_every: u64,
            /// ...with this many gradient steps (J of paper Algorithm 2 is
            /// `grad_steps / train_every` per env step). Default: the strategy's (4 for Adam
            /// LMCDQN, else 1).
            #[serde(default, skip_serializing_if = "Option::is_none")]
            pub grad_steps: Option<u64>,
            $(
                /// The sub-table of this strategy:
                $(#[$doc])*
                #[serde(default)]
                pub $key: <crate::strategy::$strategy as Strategy>::Config,
            )*
        }

        impl AgentConfig {
            /// A config with every default, for `algo`.
            pub fn new(algo: Algo) -> Self {
                Self {
                    algo,
                    hidden: defaults::hidden(),
                    lr: defaults::lr(),
                    gamma: defaults::gamma(),
                    batch_size: defaults::batch_size(),
                    replay_capacity: defaults::replay_capacity(),
                    target_sync_every: defaults::target_sync_every(),
                    random_steps: defaults::random_steps(),
                    learning_starts: defaults::learning_starts(),
                    train_every: defaults::train_every(),
                    grad_steps: None,
                    $( $key: Default::default(), )*
                }
            }

            /// Checks every strategy's sub-table; keys are `<key>.<field>`.
            fn validate_sub_tables(&self) -> Result<(), AgentError> {
                let prefixed = |section: &str, e: AgentError| match e {
                    AgentError::InvalidConfig { key, message } => AgentError::InvalidConfig {
                        key: format!("{section}.{key}"),
                        message,
                    },
                    other => other,
                };
                $( self.$key.validate().map_err(|e| prefixed(stringify!($key), e))?; )*
                Ok(())
            }
        }
    };
}
with_strategies!(agent_config);

mod defaults {
    pub fn hidden() -> Vec<usize> {
        vec![32, 32]
    }
    pub fn lr() -> f64 {
        1e-3
    }
    pub fn gamma() -> f64 {
        0.99
    }
    pub fn batch_size() -> usize {
        32
    }
    pub fn replay_capacity() -> usize {
        10_000
    }
    pub fn target_sync_every() -> u64 {
        100
    }
    pub fn random_steps() -> u64 {
        1000
    }
    pub fn learning_starts() -> u64 {
        1000
    }
    pub fn train_every() -> u64 {
        1
    }
}

impl AgentConfig {
    /// Gradient steps per training round, with the strategy's default filled in.
    pub fn grad_steps(&self) -> u64 {
        self.grad_steps
            .unwrap_or_else(|| self.algo.default_grad_steps())
    }

    /// Fills every optional value, so a written config records what ran.
    pub fn resolved(&self) -> Self {
        Self {
            grad_steps: Some(self.grad_steps()),
            ..self.clone()
        }
    }

    /// Checks ranges. Keys are relative to `[agent]`.
    pub fn validate(&self) -> Result<(), AgentError> {
        if self.hidden.contains(&0) {
            return Err(invalid(
                "hidden",
                format!("layer widths must be >= 1, got {:?}", self.hidden),
            ));
        }
        require(self.lr > 0.0 && self.lr.is_finite(), "lr", "> 0", self.lr)?;
        let gamma = self.gamma;
        require((0.0..=1.0).contains(&gamma), "gamma", "in [0, 1]", gamma)?;
        require(self.batch_size >= 1, "batch_size", ">= 1", self.batch_size)?;
        if self.replay_capacity < self.batch_size {
            return Err(invalid(
                "batch_size",
                format!(
                    "must not exceed replay_capacity ({}), got {}",
                    self.replay_capacity, self.batch_size
                ),
            ));
        }
        for (key, value) in [
            ("target_sync_every", self.target_sync_every),
            ("train_every", self.train_every),
            ("grad_steps", self.grad_steps()),
        ] {
            require(value >= 1, key, ">= 1", value)?;
        }
        if self.learning_starts < self.batch_size as u64 {
            return Err(invalid(
                "learning_starts",
                format!(
                    "must be >= batch_size ({}) so the first batch can be drawn, got {}",
                    self.batch_size, self.learning_starts
                ),
            ));
        }
        self.validate_sub_tables()
    }
}
