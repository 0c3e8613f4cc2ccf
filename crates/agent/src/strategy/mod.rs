//! The exploration strategies, one file each, behind one [`Agent`] interface.

use burn::optim::{AdamConfig, ModuleOptimizer};

use crate::backend::BackendKind;
use crate::config::{AgentConfig, Algo, StrategyConfig, with_strategies};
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

/// The strategies' modules, their types re-exported, and [`build_agent`].
macro_rules! strategy_modules {
    ($( $(#[$doc:meta])* $variant:ident $key:ident: $strategy:ident($config:ident), )*) => {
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
    /// Its `[agent.<key>]` sub-table (`config.rs`).
    type Config: StrategyConfig;
    /// The agent for `config`, one lane per seed.
    fn new(
        config: &AgentConfig,
        obs_dim: usize,
        n_actions: usize,
        seeds: &[u64],
        backend: BackendKind,
    ) -> Result<Self, AgentError>;
}

/// Adam as the reference's torch code runs it: default betas, eps 1e-8, bias correction.
fn torch_adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}
