//! The `[agent]` section of a run config: what every value-based strategy shares, plus one
//! sub-table per strategy for what is particular to it.

use serde::{Deserialize, Serialize};

use crate::error::{AgentError, invalid, require};
use crate::strategy::{BootstrappedConfig, DqnConfig, LmcdqnConfig, NoisyNetConfig, PheConfig};

/// The exploration strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Algo {
    /// DQN with epsilon-greedy exploration (Mnih et al. 2013).
    Dqn,
    /// Adam LMCDQN: greedy on a Q-network sampled by Adam SGLD (Ishfaq et al. 2024).
    Lmcdqn,
    /// Bootstrapped DQN: K masked heads, one per episode (Osband et al. 2016).
    Bootstrapped,
    /// NoisyNet DQN: factorised Gaussian noisy layers (Fortunato et al. 2018).
    Noisynet,
    /// DQN with perturbed-history exploration: M reward-perturbed copies (Ishfaq et al. 2021).
    Phe,
}

impl Algo {
    pub fn name(self) -> &'static str {
        match self {
            Algo::Dqn => "dqn",
            Algo::Lmcdqn => "lmcdqn",
            Algo::Bootstrapped => "bootstrapped",
            Algo::Noisynet => "noisynet",
            Algo::Phe => "phe",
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
    /// Learning rate (Adam's for DQN and the ensembles, the SGLD step size eta for Adam
    /// LMCDQN).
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
    /// Env steps before the first gradient step (the replay must hold a batch by then).
    #[serde(default = "defaults::learning_starts")]
    pub learning_starts: u64,
    /// Train every this many env steps...
    #[serde(default = "defaults::train_every")]
    pub train_every: u64,
    /// ...with this many gradient steps (J of paper Algorithm 2 is
    /// `grad_steps / train_every` per env step). Default: 4 for Adam LMCDQN, else 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grad_steps: Option<u64>,
    /// DQN's epsilon schedule.
    #[serde(default)]
    pub dqn: DqnConfig,
    /// Adam LMCDQN's optimizer.
    #[serde(default)]
    pub lmcdqn: LmcdqnConfig,
    /// Bootstrapped DQN's heads and masks.
    #[serde(default)]
    pub bootstrapped: BootstrappedConfig,
    /// NoisyNet DQN's noise scale.
    #[serde(default)]
    pub noisynet: NoisyNetConfig,
    /// PHE's copies and reward perturbations.
    #[serde(default)]
    pub phe: PheConfig,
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
            dqn: DqnConfig::default(),
            lmcdqn: LmcdqnConfig::default(),
            bootstrapped: BootstrappedConfig::default(),
            noisynet: NoisyNetConfig::default(),
            phe: PheConfig::default(),
        }
    }

    /// Gradient steps per training round, with the strategy's default filled in.
    pub fn grad_steps(&self) -> u64 {
        self.grad_steps.unwrap_or(match self.algo {
            Algo::Lmcdqn => crate::strategy::LMCDQN_GRAD_STEPS,
            Algo::Dqn | Algo::Bootstrapped | Algo::Noisynet | Algo::Phe => 1,
        })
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
        let prefixed = |section: &str, e: AgentError| match e {
            AgentError::InvalidConfig { key, message } => AgentError::InvalidConfig {
                key: format!("{section}.{key}"),
                message,
            },
            other => other,
        };
        self.dqn.validate().map_err(|e| prefixed("dqn", e))?;
        self.lmcdqn.validate().map_err(|e| prefixed("lmcdqn", e))?;
        self.bootstrapped
            .validate()
            .map_err(|e| prefixed("bootstrapped", e))?;
        self.noisynet
            .validate()
            .map_err(|e| prefixed("noisynet", e))?;
        self.phe.validate().map_err(|e| prefixed("phe", e))?;
        Ok(())
    }
}
