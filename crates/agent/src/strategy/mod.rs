//! The exploration strategies, one file each, behind one [`Agent`] interface.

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

mod bootstrapped;
mod dqn;
mod lmcdqn;
mod noisynet;
mod phe;

pub use bootstrapped::{BootstrappedConfig, BootstrappedDqn};
pub use dqn::{Dqn, DqnConfig};
pub(crate) use lmcdqn::DEFAULT_GRAD_STEPS as LMCDQN_GRAD_STEPS;
pub use lmcdqn::{AdamLmcDqn, LmcdqnConfig};
pub use noisynet::{NoisyNetConfig, NoisyNetDqn};
pub use phe::{Phe, PheConfig};

use burn::optim::{AdamConfig, ModuleOptimizer};

use crate::backend::BackendKind;
use crate::config::{AgentConfig, Algo};
use crate::error::AgentError;
use crate::learner::{AgentSnapshot, Counters, QLearner, Weights};
use crate::replay::Transition;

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
    /// Errs with [`AgentError::Diverged`] if a network parameter is not finite.
    fn check_finite(&self) -> Result<(), AgentError> {
        self.learner().check_finite()
    }
    /// Env and gradient step counts.
    fn counters(&self) -> Counters {
        self.learner().counters()
    }
}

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
        Algo::Dqn => Box::new(Dqn::new(config, obs_dim, n_actions, seeds, backend)?),
        Algo::Lmcdqn => Box::new(AdamLmcDqn::new(config, obs_dim, n_actions, seeds, backend)?),
        Algo::Bootstrapped => Box::new(BootstrappedDqn::new(
            config, obs_dim, n_actions, seeds, backend,
        )?),
        Algo::Noisynet => Box::new(NoisyNetDqn::new(
            config, obs_dim, n_actions, seeds, backend,
        )?),
        Algo::Phe => Box::new(Phe::new(config, obs_dim, n_actions, seeds, backend)?),
    })
}

/// Adam as the reference's torch code runs it: default betas, eps 1e-8, bias correction.
fn torch_adam() -> ModuleOptimizer {
    AdamConfig::new().with_epsilon(1e-8).init()
}
