//! Environments for REAL.
//!
//! The [`Env`] trait mirrors Gymnasium: `reset` then `step` until the episode is
//! `terminated` (a true end, no bootstrap) or `truncated` (a time limit). There is no
//! auto-reset. Observations are `f32` vectors that the environment owns and lends out, so a
//! step allocates nothing.
//!
//! [`VecEnv`] steps a batch of lanes in one call (Gymnasium's `VectorEnv`, no auto-reset):
//! [`EnvLanes`] makes one of any [`Env`], [`DbsVecEnv`] simulates all its lanes' networks in
//! one batched pass. [`PrMdp`] wraps a vector environment with PR-MDP action mixing, a coin
//! per lane: it sees two action indices per lane, never the policies behind them.
//!
//! Architecture invariant: this crate knows nothing of agents or Burn.

pub mod bgm;
mod classic;
mod dbs;
mod error;
mod files;
mod gridworld;
mod nchain;
mod prmdp;
mod vec_env;

pub use classic::{
    Acrobot, AcrobotConfig, CartPole, CartPoleConfig, MountainCar, MountainCarConfig, PhysicalState,
};
pub use dbs::{
    BetaCalibration, BetaNormalisation, BetaReferenceCache, BetaSource, DbsConfig, DbsEnv,
    DbsStepInfo, DbsVecEnv, FREQUENCY_STEP_HZ, N_FREQUENCIES, WarmupCache, action_frequency_hz,
};
pub use error::{CsvProblem, EnvError};
pub use files::{write_atomic, write_atomic_with};
pub use gridworld::{Gridworld, GridworldConfig};
pub use nchain::oracle as nchain_oracle;
pub use nchain::{NChain, NChainConfig};
pub use prmdp::{Actor, CoinRng, MixedStep, PrMdp};
pub use vec_env::{EnvLanes, LaneStep, VecEnv};

/// What one call to [`Env::step`] returns.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step<'a> {
    /// The observation after the step.
    pub observation: &'a [f32],
    /// The reward for the transition.
    pub reward: f64,
    /// The episode reached a terminal state: the value of the next state is zero.
    pub terminated: bool,
    /// The episode was cut by a time limit: the next state has a value.
    pub truncated: bool,
}

impl Step<'_> {
    /// Whether the episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A Gymnasium-like environment with a discrete action space.
/// The `[env]` table of an environment that steps one episode at a time ([`EnvLanes`] makes
/// a vector env of it): its config type builds it. Every such environment is one line in the
/// `real` command's list of environments; nothing else names it.
pub trait EnvSpec:
    std::fmt::Debug + Clone + PartialEq + serde::Serialize + serde::de::DeserializeOwned
{
    /// The environment it builds.
    type Env: Env + Clone + serde::Serialize + serde::de::DeserializeOwned + Send + 'static;
    /// Checks ranges; the error names the offending key.
    fn validate(&self) -> Result<(), EnvError>;
    /// The environment, not reset yet.
    fn build(&self) -> Result<Self::Env, EnvError>;
    /// A short name of the run's environment (`nchain-25`), for summaries and messages.
    fn label(&self) -> String;
}

pub trait Env {
    /// Length of the observation vector.
    fn observation_dim(&self) -> usize;
    /// Number of discrete actions; actions are `0..n_actions()`.
    fn n_actions(&self) -> usize;
    /// Starts a new episode. `seed`, when given, reseeds the environment's own stream
    /// (deterministic environments ignore it). Returns the first observation; fails only
    /// where the environment reads or writes files, naming the file.
    fn reset(&mut self, seed: Option<u64>) -> Result<&[f32], EnvError>;
    /// Applies `action` and advances one step.
    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError>;
}
