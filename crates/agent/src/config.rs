//! The `[agent]` section of a run config: what every value-based strategy shares, plus one
//! sub-table per strategy for what is particular to it.

use std::fmt::Debug;

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::error::{AgentError, invalid, require};
use crate::optim::AdamSgldConfig;

/// The registry: every strategy, once, as `Variant key: Type(Config)`. `key` is the `algo`
/// value in configs, the `[agent.<key>]` sub-table and the module under `strategy/`; `Type`
/// implements `Strategy` (`strategy/mod.rs`) with `Config`, its sub-table, as its config; this module expands the list into [`Algo`] and [`AgentConfig`]'s sub-tables,
/// `strategy/mod.rs` into the strategy modules and `build_agent`. Adding a strategy is its
/// file, its sub-table's type below (or an existing one) and one line here.
macro_rules! with_strategies {
    ($then:ident) => {
        $then! {
            /// DQN with epsilon-greedy exploration (Mnih et al. 2013).
            Dqn dqn: Dqn(DqnConfig),
            /// Adam LMCDQN: greedy on a Q-network sampled by Adam SGLD (Ishfaq et al. 2024).
            Lmcdqn lmcdqn: AdamLmcDqn(LmcdqnConfig),
            /// Bootstrapped DQN: K masked heads, one per episode (Osband et al. 2016).
            Bootstrapped bootstrapped: BootstrappedDqn(BootstrappedConfig),
            /// NoisyNet DQN: factorised Gaussian noisy layers (Fortunato et al. 2018).
            Noisynet noisynet: NoisyNetDqn(NoisyNetConfig),
            /// DQN with perturbed-history exploration: M reward-perturbed copies (Ishfaq et
            /// al. 2021).
            Phe phe: Phe(PheConfig),
            /// DQN with Boltzmann (softmax) exploration: `docs/extending.md`'s example.
            Boltzmann boltzmann: BoltzmannDqn(BoltzmannConfig),
        }
    };
}
pub(crate) use with_strategies;

/// A strategy's sub-table of `[agent]`: serialisable, with defaults, range-checked.
pub trait StrategyConfig:
    Debug + Clone + PartialEq + Default + Serialize + DeserializeOwned
{
    /// The strategy's default `agent.grad_steps` (J of paper Algorithm 2 when `train_every`
    /// is 1).
    const DEFAULT_GRAD_STEPS: u64 = 1;

    /// Checks ranges; keys are relative to the sub-table.
    fn validate(&self) -> Result<(), AgentError>;
}

/// [`Algo`] and [`AgentConfig`] from the strategy registry ([`with_strategies`]): a variant
/// and a sub-table per strategy; the fields every value-based strategy shares are written
/// here. The expansion is, for the registry's strategies:
///
/// ```text
/// pub enum Algo { Dqn, Lmcdqn, Bootstrapped, Noisynet, Phe, Boltzmann }
/// impl Algo { pub const ALL: &[Algo]; pub fn name(self) -> &str; ... }
/// pub struct AgentConfig {
///     pub algo: Algo, pub hidden: Vec<usize>, pub lr: f64, ... (the shared fields),
///     pub dqn: DqnConfig, pub lmcdqn: LmcdqnConfig, pub bootstrapped: BootstrappedConfig,
///     pub noisynet: NoisyNetConfig, pub phe: PheConfig, pub boltzmann: BoltzmannConfig,
/// }
/// ```
macro_rules! agent_config {
    ($( $(#[$doc:meta])* $variant:ident $key:ident: $strategy:ident($config:ident), )*) => {
        /// The exploration strategy.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
        #[serde(rename_all = "lowercase")]
        pub enum Algo {
            $( $(#[$doc])* $variant, )*
        }

        impl Algo {
            /// Every strategy of the registry, in its order.
            pub const ALL: &'static [Algo] = &[$( Algo::$variant, )*];

            /// The strategy as in configs (`"dqn"`, `"lmcdqn"`, ...).
            pub fn name(self) -> &'static str {
                match self {
                    $( Algo::$variant => stringify!($key), )*
                }
            }

            /// The strategy's default `agent.grad_steps`.
            fn default_grad_steps(self) -> u64 {
                match self {
                    $( Algo::$variant => <$config as StrategyConfig>::DEFAULT_GRAD_STEPS, )*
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
                pub $key: $config,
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

/// DQN's epsilon schedule (reference: LinearEpsilonGreedy, 1.0 -> 0.01 over 1000 steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DqnConfig {
    pub epsilon_start: f64,
    pub epsilon_end: f64,
    /// Env steps over which epsilon falls from start to end.
    pub epsilon_decay_steps: u64,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            epsilon_start: 1.0,
            epsilon_end: 0.01,
            epsilon_decay_steps: 1000,
        }
    }
}

impl StrategyConfig for DqnConfig {
    fn validate(&self) -> Result<(), AgentError> {
        for (key, value) in [
            ("epsilon_start", self.epsilon_start),
            ("epsilon_end", self.epsilon_end),
        ] {
            require((0.0..=1.0).contains(&value), key, "in [0, 1]", value)?;
        }
        Ok(())
    }
}

/// The `[agent.lmcdqn]` table: the hyperparameters of Adam SGLD (paper Algorithm 2), the
/// optimizer whose noise makes the Q-network an approximate posterior sample.
pub type LmcdqnConfig = AdamSgldConfig;

impl StrategyConfig for LmcdqnConfig {
    /// J of paper Algorithm 2: Adam SGLD takes several noisy steps per env step, as the
    /// reference's `update_num` does.
    const DEFAULT_GRAD_STEPS: u64 = 4;

    fn validate(&self) -> Result<(), AgentError> {
        AdamSgldConfig::validate(self)
    }
}

/// The `[agent.bootstrapped]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BootstrappedConfig {
    /// Number of heads K (10, as Osband et al. 2016 use; the reference sweeps 1, 2, 4, 8).
    pub n_heads: usize,
    /// Probability that a head trains on a transition (Osband et al. 2016 use 0.5 on their
    /// chain; 1 trains every head on every transition, as the Explorer reference does).
    pub p_mask: f64,
}

impl Default for BootstrappedConfig {
    fn default() -> Self {
        Self {
            n_heads: 10,
            p_mask: 0.5,
        }
    }
}

impl StrategyConfig for BootstrappedConfig {
    fn validate(&self) -> Result<(), AgentError> {
        require(self.n_heads >= 1, "n_heads", ">= 1", self.n_heads)?;
        let p = self.p_mask;
        require(p > 0.0 && p <= 1.0, "p_mask", "in (0, 1]", p)
    }
}

/// The `[agent.noisynet]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NoisyNetConfig {
    /// Initial noise scale: sigma starts at `sigma0 / sqrt(fan_in)` (Fortunato et al.'s
    /// factorised default 0.5).
    pub sigma0: f64,
}

impl Default for NoisyNetConfig {
    fn default() -> Self {
        Self { sigma0: 0.5 }
    }
}

impl StrategyConfig for NoisyNetConfig {
    fn validate(&self) -> Result<(), AgentError> {
        let sigma0 = self.sigma0;
        require(
            sigma0 >= 0.0 && sigma0.is_finite(),
            "sigma0",
            ">= 0",
            sigma0,
        )
    }
}

/// The `[agent.boltzmann]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct BoltzmannConfig {
    /// The softmax temperature over Q-values: near 0 greedy, large uniform (in units of the
    /// return, so it depends on the reward scale).
    pub temperature: f64,
}

impl Default for BoltzmannConfig {
    fn default() -> Self {
        Self { temperature: 0.1 }
    }
}

impl StrategyConfig for BoltzmannConfig {
    fn validate(&self) -> Result<(), AgentError> {
        let t = self.temperature;
        require(t > 0.0 && t.is_finite(), "temperature", "> 0", t)
    }
}

/// The `[agent.phe]` table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PheConfig {
    /// Number of perturbed copies M (4; the reference sweeps 1, 2, 4, 8).
    pub n_copies: usize,
    /// Standard deviation of the reward perturbations (the reference's `noise_std`; 0.01
    /// from an N = 25 sweep over 0.01, 0.1, 1).
    pub sigma: f64,
}

impl Default for PheConfig {
    fn default() -> Self {
        Self {
            n_copies: 4,
            sigma: 0.01,
        }
    }
}

impl StrategyConfig for PheConfig {
    fn validate(&self) -> Result<(), AgentError> {
        require(self.n_copies >= 1, "n_copies", ">= 1", self.n_copies)?;
        let sigma = self.sigma;
        require(sigma >= 0.0 && sigma.is_finite(), "sigma", ">= 0", sigma)
    }
}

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
