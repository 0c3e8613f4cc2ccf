use serde::{Deserialize, Serialize};

use crate::RobustError;
use crate::attack::AttackSchedule;
use crate::rollout::LearningRule;

/// The `[train]` section: length of a run, evaluation and checkpoint cadence.
/// Defaults: the public reference's N-Chain protocol (`configs/nchain/REFERENCE.md`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    /// Env steps per seed.
    pub env_steps: u64,
    /// Evaluate after every this many env steps.
    pub eval_every: u64,
    /// Greedy test episodes per evaluation.
    pub eval_episodes: usize,
    /// Checkpoint after every this many env steps (0: never).
    pub checkpoint_every: u64,
    /// Bootstrap through time-limit truncations. The reference treats N-Chain's horizon as
    /// terminal, hence `false`.
    pub bootstrap_on_truncation: bool,
    /// A run's score is the mean of its last this many evaluations.
    pub final_window: usize,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            env_steps: 100_000,
            eval_every: 1000,
            eval_episodes: 20,
            checkpoint_every: 10_000,
            bootstrap_on_truncation: false,
            final_window: 10,
        }
    }
}

impl TrainConfig {
    pub fn validate(&self) -> Result<(), RobustError> {
        let invalid = |key: &str, message: String| RobustError::InvalidConfig {
            key: key.into(),
            message,
        };
        if self.env_steps == 0 {
            return Err(invalid("env_steps", "must be >= 1, got 0".into()));
        }
        if self.eval_every == 0 || self.eval_every > self.env_steps {
            return Err(invalid(
                "eval_every",
                format!(
                    "must be in [1, env_steps = {}], got {}",
                    self.env_steps, self.eval_every
                ),
            ));
        }
        if self.eval_episodes == 0 {
            return Err(invalid("eval_episodes", "must be >= 1, got 0".into()));
        }
        if self.final_window == 0 {
            return Err(invalid("final_window", "must be >= 1, got 0".into()));
        }
        Ok(())
    }
}

/// The `[robust]` section: REAL's adversarial training (paper Algorithm 1) and the attack test
/// of paper Fig. 1 (b, c).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustConfig {
    /// Adversary probability p of the PR-MDP, in training and in the attack test (paper: 0.01
    /// on N-Chain, 0.1 on DBS).
    pub p: f64,
    /// Episodes per phase, K of Algorithm 1: K episodes updating the adversary, then K updating
    /// the protagonist.
    pub episodes_per_phase: u64,
    /// Iterations I of Algorithm 1. Unset: as many as the protagonist's budget
    /// `train.env_steps` needs; set: the run also stops after I iterations.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub iterations: Option<u64>,
    /// `true`: REAL (Fig. 1 c). `false`: the protagonist trains without adversary and is only
    /// attacked at test time (Fig. 1 b), so (b) and (c) differ by this one key.
    pub adversarial_training: bool,
    /// At most this many env steps per seed of the attack: a fresh adversary trained against
    /// the final, frozen protagonist until its damage stops growing ("to convergence"; paper
    /// section 3; the rule: `attack_eval_every`, `attack_eval_episodes`, `attack_patience`).
    /// 0 skips the attack test.
    pub attack_env_steps: u64,
    /// Evaluate the attacker's damage after every this many of its env steps.
    pub attack_eval_every: u64,
    /// Greedy episodes per evaluation of the attacker (the same episodes and coins each time).
    /// Many, because at p = 0.01 the states where an attacker still errs are rarely reached:
    /// on N-Chain (N = 25, Adam LMCDQN, seed 2) 100 episodes stopped an attacker at 94% of
    /// the exact best response's damage, 1000 let it reach 100%.
    pub attack_eval_episodes: usize,
    /// Stop a seed's attacker after this many evaluations in a row that do not lower the
    /// protagonist's return by more than the standard error of the paired difference; it
    /// keeps its networks from its best evaluation.
    pub attack_patience: usize,
    /// p while the attacker trains; unset: `p`. Testing always uses `p`. Under the
    /// `proposed` learning rule the value gap between the attacker's actions is p times its
    /// true size (1% at p = 0.01) and a Q-network's noise can hide it; training at a larger
    /// p was the workaround. The `full_gap` rule keeps the whole gap.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub attack_train_p: Option<f64>,
    /// Test episodes per condition (no adversary, random adversary, trained adversary).
    pub test_episodes: usize,
    /// Also test every constant attacker (each action played on every attacked step), train
    /// the attacker until it does at least the best constant one's damage (or hits
    /// `attack_env_steps`), and test the strongest of them per seed: the check that the
    /// trained attacker is near the worst case where no exact oracle exists (DBS).
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub constant_attackers: bool,
    /// How each learner of a PR-MDP (the protagonist and adversary of REAL, the attacker)
    /// learns from its phase: `"full_gap"` (executed actions, PR-MDP target) or
    /// `"proposed"` (its own proposals, max target); see ARCHITECTURE.md.
    pub learning_rule: LearningRule,
}

impl Default for RobustConfig {
    fn default() -> Self {
        Self {
            p: 0.01,
            episodes_per_phase: 10,
            iterations: None,
            adversarial_training: true,
            attack_env_steps: 50_000,
            attack_eval_every: 2000,
            attack_eval_episodes: 1000,
            attack_patience: 5,
            attack_train_p: None,
            test_episodes: 100,
            constant_attackers: false,
            learning_rule: LearningRule::FullGap,
        }
    }
}

impl RobustConfig {
    /// The adversary probability of the attacker's training.
    pub fn attack_train_p(&self) -> f64 {
        self.attack_train_p.unwrap_or(self.p)
    }

    /// How long the attack test trains its attacker.
    pub fn attack_schedule(&self) -> AttackSchedule {
        AttackSchedule {
            max_env_steps: self.attack_env_steps,
            eval_every: self.attack_eval_every,
            eval_episodes: self.attack_eval_episodes,
            patience: self.attack_patience,
            eval_p: self.p,
        }
    }

    pub fn validate(&self) -> Result<(), RobustError> {
        let invalid = |key: &str, message: String| RobustError::InvalidConfig {
            key: key.into(),
            message,
        };
        if !(0.0..=1.0).contains(&self.p) {
            return Err(invalid("p", format!("must be in [0, 1], got {}", self.p)));
        }
        if let Some(p) = self.attack_train_p.filter(|p| !(0.0..=1.0).contains(p)) {
            return Err(invalid(
                "attack_train_p",
                format!("must be in [0, 1], got {p}"),
            ));
        }
        if self.episodes_per_phase == 0 {
            return Err(invalid("episodes_per_phase", "must be >= 1, got 0".into()));
        }
        if self.iterations == Some(0) {
            return Err(invalid("iterations", "must be >= 1, got 0".into()));
        }
        for (key, value) in [
            ("test_episodes", self.test_episodes as u64),
            ("attack_eval_every", self.attack_eval_every),
            ("attack_eval_episodes", self.attack_eval_episodes as u64),
            ("attack_patience", self.attack_patience as u64),
        ] {
            if value == 0 {
                return Err(invalid(key, "must be >= 1, got 0".into()));
            }
        }
        Ok(())
    }
}

/// The `[delay]` section: episodic delayed feedback (paper section 2.3, Kuang et al. 2023).
/// Episode k draws a delay tau_k (in episodes); its trajectory enters the learner's replay
/// when episode k + tau_k begins. tau_k = 0 (and `none`) means each transition enters at once,
/// as in standard training.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum DelayConfig {
    #[default]
    None,
    /// tau_k = `episodes` for every k.
    Constant { episodes: u64 },
    /// tau_k ~ Poisson(`lambda`), the paper's choice.
    Poisson { lambda: f64 },
    /// tau_k ~ Geometric(`p`) on {0, 1, ...}: failures before the first success, mean (1-p)/p.
    Geometric { p: f64 },
}

impl DelayConfig {
    pub fn validate(&self) -> Result<(), RobustError> {
        let invalid = |key: &str, message: String| RobustError::InvalidConfig {
            key: key.into(),
            message,
        };
        match *self {
            DelayConfig::None | DelayConfig::Constant { .. } => Ok(()),
            DelayConfig::Poisson { lambda } if !(lambda > 0.0 && lambda.is_finite()) => {
                Err(invalid("lambda", format!("must be > 0, got {lambda}")))
            }
            DelayConfig::Geometric { p } if !(p > 0.0 && p <= 1.0) => {
                Err(invalid("p", format!("must be in (0, 1], got {p}")))
            }
            _ => Ok(()),
        }
    }
}
