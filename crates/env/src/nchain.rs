//! N-Chain (Osband et al. 2016), as in the public reference code of Ishfaq et al.
//!
//! States `0..n`, start in state 1. Action 1 moves right, action 0 moves left; at either end
//! the agent stays. The reward depends on the state before the move: 1.0 for action 1 in
//! state `n - 1`, 0.001 for action 0 in state 0, else 0. The horizon is `n + 8` steps, so the
//! optimal return is exactly 10 (n - 2 moves to the end, then 10 rewarded steps) and
//! always-left earns `(n + 7) * 0.001`. The horizon is reported as truncation; the training
//! loop decides whether to bootstrap through it (the reference code does not).

use serde::{Deserialize, Serialize};

use crate::{Env, EnvError, Step};

pub mod oracle;

/// Reward for pushing right at the right end.
const RIGHT_END_REWARD: f64 = 1.0;
/// Reward for pushing left at the left end: the small, immediate lure.
const LEFT_END_REWARD: f64 = 0.001;

/// Configuration of [`NChain`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NChainConfig {
    /// Number of states N (paper: 25, 50, 75). At least 2.
    pub n: usize,
    /// Episode length in steps; `None` means N + 8, which makes the optimal return 10.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub horizon: Option<usize>,
}

impl Default for NChainConfig {
    fn default() -> Self {
        Self {
            n: 25,
            horizon: None,
        }
    }
}

impl crate::EnvSpec for NChainConfig {
    type Env = NChain;

    fn validate(&self) -> Result<(), EnvError> {
        NChainConfig::validate(self)
    }

    fn build(&self) -> Result<NChain, EnvError> {
        NChain::new(self)
    }

    fn label(&self) -> String {
        format!("nchain-{}", self.n)
    }
}

impl NChainConfig {
    /// Checks ranges; the error names the offending key.
    pub fn validate(&self) -> Result<(), EnvError> {
        if self.n < 2 {
            return Err(EnvError::InvalidConfig {
                key: "n".into(),
                message: format!("must be at least 2, got {}", self.n),
            });
        }
        if self.horizon == Some(0) {
            return Err(EnvError::InvalidConfig {
                key: "horizon".into(),
                message: "must be at least 1, got 0".into(),
            });
        }
        Ok(())
    }

    /// The episode length in steps.
    pub fn horizon(&self) -> usize {
        self.horizon.unwrap_or(self.n + 8)
    }
}

/// One move on a chain of `n` states: the reward (decided by the state before the move) and
/// the next state.
pub(crate) fn transition(n: usize, state: usize, action: usize) -> (f64, usize) {
    let last = n - 1;
    let reward = match (action, state) {
        (1, s) if s == last => RIGHT_END_REWARD,
        (0, 0) => LEFT_END_REWARD,
        _ => 0.0,
    };
    let next = if action == 1 {
        (state + 1).min(last)
    } else {
        state.saturating_sub(1)
    };
    (reward, next)
}

/// The state every episode starts in.
pub(crate) const START_STATE: usize = 1;

/// The N-Chain environment. Deterministic; its whole state is serialisable for checkpoints.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct NChain {
    n: usize,
    horizon: usize,
    state: usize,
    steps: usize,
    done: bool,
    /// Thermometer code of `state`: `obs[i] = 1` for `i <= state`.
    obs: Vec<f32>,
}

impl NChain {
    /// Builds the environment; fails if the config is out of range.
    pub fn new(config: &NChainConfig) -> Result<Self, EnvError> {
        config.validate()?;
        let mut env = Self {
            n: config.n,
            horizon: config.horizon(),
            state: START_STATE,
            steps: 0,
            done: false,
            obs: vec![0.0; config.n],
        };
        env.reset(None)?;
        Ok(env)
    }

    /// The chain this env plays, as a config (the input of [`crate::nchain_oracle`]).
    pub fn config(&self) -> NChainConfig {
        NChainConfig {
            n: self.n,
            horizon: Some(self.horizon),
        }
    }

    /// The observation the env shows in `state` (whatever the time step: it is not part of
    /// the observation), for reading a policy off an agent state by state.
    pub fn observation_of(&self, state: usize) -> Vec<f32> {
        let mut obs = vec![0.0; self.n];
        thermometer(state, &mut obs);
        obs
    }

    fn encode(&mut self) {
        thermometer(self.state, &mut self.obs);
    }
}

/// Writes the thermometer code of `state` into `obs`: `obs[i] = 1` for `i <= state`.
fn thermometer(state: usize, obs: &mut [f32]) {
    for (i, x) in obs.iter_mut().enumerate() {
        *x = if i <= state { 1.0 } else { 0.0 };
    }
}

impl Env for NChain {
    fn observation_dim(&self) -> usize {
        self.n
    }

    fn n_actions(&self) -> usize {
        2
    }

    fn reset(&mut self, _seed: Option<u64>) -> Result<&[f32], EnvError> {
        self.state = START_STATE;
        self.steps = 0;
        self.done = false;
        self.encode();
        Ok(&self.obs)
    }

    fn step(&mut self, action: usize) -> Result<Step<'_>, EnvError> {
        if action >= 2 {
            return Err(EnvError::InvalidAction {
                action,
                n_actions: 2,
            });
        }
        if self.done {
            return Err(EnvError::EpisodeOver);
        }
        let (reward, next) = transition(self.n, self.state, action);
        self.state = next;
        self.steps += 1;
        self.done = self.steps >= self.horizon;
        self.encode();
        Ok(Step {
            observation: &self.obs,
            reward,
            terminated: false,
            truncated: self.done,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs one episode with a fixed action and returns (return, steps, last step's flags).
    fn run_constant(n: usize, action: usize) -> (f64, usize, bool, bool) {
        let mut env = NChain::new(&NChainConfig { n, horizon: None }).unwrap();
        env.reset(None).unwrap();
        let (mut ret, mut steps) = (0.0, 0);
        loop {
            let step = env.step(action).unwrap();
            ret += step.reward;
            steps += 1;
            if step.done() {
                return (ret, steps, step.terminated, step.truncated);
            }
        }
    }

    #[test]
    fn always_right_earns_exactly_ten() {
        for n in [25, 50, 75] {
            let (ret, steps, terminated, truncated) = run_constant(n, 1);
            assert_eq!(ret, 10.0, "N = {n}");
            assert_eq!(steps, n + 8);
            assert!(truncated && !terminated, "the horizon is a time limit");
        }
    }

    #[test]
    fn always_left_earns_the_small_reward_every_step_but_the_first() {
        for n in [25, 50, 75] {
            let (ret, _, _, _) = run_constant(n, 0);
            assert!(
                (ret - (n + 7) as f64 * 0.001).abs() < 1e-12,
                "N = {n}: {ret}"
            );
        }
    }

    #[test]
    fn observation_is_a_thermometer_code() {
        let mut env = NChain::new(&NChainConfig {
            n: 5,
            horizon: None,
        })
        .unwrap();
        assert_eq!(env.reset(None).unwrap(), &[1.0, 1.0, 0.0, 0.0, 0.0]);
        assert_eq!(env.step(1).unwrap().observation, &[1.0, 1.0, 1.0, 0.0, 0.0]);
        env.step(0).unwrap();
        assert_eq!(env.step(0).unwrap().observation, &[1.0, 0.0, 0.0, 0.0, 0.0]);
        // Staying at the left end.
        assert_eq!(env.step(0).unwrap().observation, &[1.0, 0.0, 0.0, 0.0, 0.0]);
    }

    #[test]
    fn truncation_flag_is_set_only_on_the_last_step() {
        let mut env = NChain::new(&NChainConfig {
            n: 3,
            horizon: Some(4),
        })
        .unwrap();
        env.reset(None).unwrap();
        for _ in 0..3 {
            assert!(!env.step(1).unwrap().truncated);
        }
        assert!(env.step(1).unwrap().truncated);
        assert_eq!(env.step(1), Err(EnvError::EpisodeOver));
        env.reset(None).unwrap();
        assert!(env.step(0).is_ok());
    }

    #[test]
    fn bad_action_and_bad_config_are_errors() {
        let mut env = NChain::new(&NChainConfig::default()).unwrap();
        assert_eq!(
            env.step(2),
            Err(EnvError::InvalidAction {
                action: 2,
                n_actions: 2
            })
        );
        let err = NChain::new(&NChainConfig {
            n: 1,
            horizon: None,
        })
        .unwrap_err();
        assert!(err.to_string().contains("`n`"), "{err}");
    }
}
