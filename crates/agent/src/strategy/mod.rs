//! The exploration strategies, one file each, behind one [`Agent`] interface.

use std::fmt::Debug;

use burn::optim::{AdamConfig, ModuleOptimizer};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::backend::BackendKind;
use crate::config::{AgentConfig, Algo};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, Counters, QLearner, Weights};
use crate::replay::Transition;
use crate::td::Bootstrap;

/// [`Agent::learner`] and [`Agent::learner_mut`] of a strategy whose [`QLearner`] is its
/// `learner` field (every strategy here): write `learner_field!();` in its `impl Agent`.
macro_rules! learner_field {
    () => {
        fn learner(&self) -> &QLearner {
            &self.learner
        }

        fn learner_mut(&mut self) -> &mut QLearner {
            &mut self.learner
        }
    };
}

/// The registry: every strategy, once, as `Variant key: Type`. `key` is the `algo` value in
/// configs, the `[agent.<key>]` sub-table and the module under `strategy/`; `Type` implements
/// [`Strategy`]. `config.rs` expands this list into [`Algo`] and [`AgentConfig`]'s sub-tables,
/// this module into the modules and [`build_agent`]. Adding a strategy is its file plus one
/// line here.
macro_rules! with_strategies {
    ($then:ident) => {
        $then! {
            /// DQN with epsilon-greedy exploration (Mnih et al. 2013).
            Dqn dqn: Dqn,
            /// Adam LMCDQN: greedy on a Q-network sampled by Adam SGLD (Ishfaq et al. 2024).
            Lmcdqn lmcdqn: AdamLmcDqn,
            /// Bootstrapped DQN: K masked heads, one per episode (Osband et al. 2016).
            Bootstrapped bootstrapped: BootstrappedDqn,
            /// NoisyNet DQN: factorised Gaussian noisy layers (Fortunato et al. 2018).
            Noisynet noisynet: NoisyNetDqn,
            /// DQN with perturbed-history exploration: M reward-perturbed copies (Ishfaq et
            /// al. 2021).
            Phe phe: Phe,
        }
    };
}
pub(crate) use with_strategies;

/// The strategies' modules, their types re-exported, and [`build_agent`].
macro_rules! strategy_modules {
    ($( $(#[$doc:meta])* $variant:ident $key:ident: $strategy:ident, )*) => {
        $( mod $key; pub use $key::$strategy; )*

        /// Builds the agent `config` asks for, one lane per seed.
        pub fn build_agent(
            config: &AgentConfig,
            obs_dim: usize,
            n_actions: usize,
            seeds: &[u64],
            backend: BackendKind,
        ) -> Result<Box<dyn Agent>, AgentError> {
            if seeds.is_empty() {
                return Err(AgentError::InvalidConfig {
                    key: "seeds".into(),
                    message: "need at least one seed".into(),
                });
            }
            Ok(match config.algo {
                $( Algo::$variant => Box::new(
                    $strategy::new(config, obs_dim, n_actions, seeds, backend)?,
                ), )*
            })
        }
    };
}
with_strategies!(strategy_modules);

/// A learning agent over `lanes` independent runs that move in lockstep (one lane per seed).
///
/// The loop calls, per env step: [`Agent::act`] with one observation per lane, then
/// [`Agent::remember`] for each lane's transition (now, or later under delayed feedback), then
/// [`Agent::end_env_step`], which trains when the strategy's cadence says so; after every reset
/// of a lane's training env, [`Agent::begin_episode`]. Any strategy can
/// be a protagonist or an adversary: the agent knows nothing of who else acts.
pub trait Agent: Send {
    /// The shared value-learning core (networks, replay, cadence).
    fn learner(&self) -> &QLearner;
    fn learner_mut(&mut self) -> &mut QLearner;
    /// The strategy's own exploratory actions, one per lane; `obs` is `[lanes * obs_dim]`.
    /// Called by [`Agent::act`] once the uniform warm-up is over.
    fn explore(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError>;
    /// Everything needed to continue exactly where the agent is.
    fn snapshot(&self) -> Result<AgentSnapshot, AgentError>;
    /// Continues from a snapshot of an agent with the same config and lanes.
    fn restore(&mut self, snapshot: AgentSnapshot) -> Result<(), AgentError>;

    /// The strategy, as in configs (`"dqn"`, `"lmcdqn"`, ...).
    fn algo(&self) -> Algo {
        self.learner().config.algo
    }
    /// Exploratory actions, one per lane: uniformly random during the config's
    /// `random_steps` (whatever the strategy), then the strategy's [`Agent::explore`].
    fn act(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        if self.learner_mut().random_phase_actions(actions) {
            return Ok(());
        }
        self.explore(obs, actions)
    }
    /// Number of lanes.
    fn lanes(&self) -> usize {
        self.learner().lanes()
    }
    /// Evaluation actions (greedy, no exploration noise), one per lane.
    fn act_greedy(&mut self, obs: &[f32], actions: &mut [usize]) -> Result<(), AgentError> {
        self.learner_mut().greedy(obs, Weights::Mean, actions)
    }
    /// A new training episode of `lane` starts (the loop calls this after every training
    /// reset, the first included). Strategies that explore per episode (Bootstrapped DQN's
    /// head) redraw here; the default does nothing.
    fn begin_episode(&mut self, _lane: usize) {}
    /// Stores one transition of `lane` in its replay.
    fn remember(&mut self, lane: usize, transition: &Transition) {
        self.learner_mut().remember(lane, transition);
    }
    /// One env step of every lane is over: count it and train if due.
    fn end_env_step(&mut self) -> Result<(), AgentError> {
        self.learner_mut().end_env_step()
    }
    /// Which value of the next state the TD targets bootstrap from (default: the max).
    fn set_bootstrap(&mut self, bootstrap: Bootstrap) {
        self.learner_mut().set_bootstrap(bootstrap);
    }
    /// Errs with [`AgentError::Diverged`] if a network parameter is not finite.
    fn check_finite(&self) -> Result<(), AgentError> {
        self.learner().check_finite()
    }
    /// Env and gradient step counts.
    fn counters(&self) -> Counters {
        self.learner().counters()
    }
}

/// What the registry ([`with_strategies`]) needs of a strategy.
pub trait Strategy: Agent + Sized + 'static {
    /// Its `[agent.<key>]` sub-table.
    type Config: StrategyConfig;
    /// Its default `agent.grad_steps` (J of paper Algorithm 2 when `train_every` is 1).
    const DEFAULT_GRAD_STEPS: u64 = 1;
    /// The agent for `config`, one lane per seed.
    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError>;
}

/// A strategy's sub-table of `[agent]`: serialisable, with defaults, range-checked.
pub trait StrategyConfig:
    Debug + Clone + PartialEq + Default + Serialize + DeserializeOwned
{
    /// Checks ranges; keys are relative to the sub-table.
    fn validate(&self) -> Result<(), AgentError>;
}

/// Adam as the reference's torch code runs it: default betas, eps 1e-8, bias correction.
fn torch_adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}
