//! Vectorised environments: one call steps every lane, as Gymnasium's `VectorEnv` does, so
//! that an environment whose lanes share work (the DBS gym simulates all its networks in one
//! batched pass) can do it. There is no auto-reset: the caller resets the lanes whose episode
//! ended, together, in one [`VecEnv::reset`].
//!
//! Lanes never mix: lane `k` of a batch computes exactly what the same environment computes
//! alone with lane `k`'s seeds and actions, whatever the other lanes do, and a lane left out
//! of a step (its action `None`) stays exactly as it was.

use serde::{Deserialize, Serialize};

use crate::{Env, EnvError};

/// What one lane's step returned (its observation is [`VecEnv::observation`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LaneStep {
    /// The reward for the transition.
    pub reward: f64,
    /// The episode reached a terminal state: the value of the next state is zero.
    pub terminated: bool,
    /// The episode was cut by a time limit: the next state has a value.
    pub truncated: bool,
}

impl LaneStep {
    /// Whether the episode is over, for either reason.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A batch of environments with a discrete action space, stepped together.
pub trait VecEnv {
    /// Number of lanes.
    fn lanes(&self) -> usize;
    /// Length of one lane's observation vector.
    fn observation_dim(&self) -> usize;
    /// Number of discrete actions; actions are `0..n_actions()`.
    fn n_actions(&self) -> usize;
    /// Starts a new episode in every lane of `resets`, each `(lane, seed)` as
    /// [`Env::reset`] takes its seed. Fails only where the env reads or writes files (the DBS
    /// gym's warm-up cache), naming the file.
    fn reset(&mut self, resets: &[(usize, Option<u64>)]) -> Result<(), EnvError>;
    /// The current observation of `lane`.
    fn observation(&self, lane: usize) -> &[f32];
    /// Applies `actions[lane]` to every lane where it is `Some`, writing that lane's outcome
    /// to `steps[lane]`; the other lanes sit the step out.
    fn step(&mut self, actions: &[Option<usize>], steps: &mut [LaneStep]) -> Result<(), EnvError>;
    /// The quantities besides the reward that an evaluation averages over its steps (the DBS
    /// gym: stimulation frequency, P_beta, EI); none by default.
    fn metric_names(&self) -> &'static [&'static str] {
        &[]
    }
    /// `lane`'s last step's value of each of [`VecEnv::metric_names`] into `out`, NaN where
    /// the step has none.
    fn step_metrics(&self, _lane: usize, _out: &mut [f64]) {}
}

/// Any [`Env`] as a vector environment: one copy per lane, stepped one after another.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EnvLanes<E> {
    envs: Vec<E>,
    /// Each lane's observation, lane-major.
    observations: Vec<f32>,
}

impl<E: Env + Clone> EnvLanes<E> {
    /// `lanes` copies of `env` (at least one), none reset yet.
    pub fn new(env: E, lanes: usize) -> Result<Self, EnvError> {
        if lanes == 0 {
            return Err(EnvError::InvalidConfig {
                key: "lanes".into(),
                message: "a vector environment needs at least one lane".into(),
            });
        }
        let observations = vec![0.0; lanes * env.observation_dim()];
        Ok(Self {
            envs: vec![env; lanes],
            observations,
        })
    }
}

impl<E> EnvLanes<E> {
    /// The environment of `lane`.
    pub fn lane(&self, lane: usize) -> &E {
        &self.envs[lane]
    }
}

impl<E: Env> VecEnv for EnvLanes<E> {
    fn lanes(&self) -> usize {
        self.envs.len()
    }

    fn observation_dim(&self) -> usize {
        self.envs[0].observation_dim()
    }

    fn n_actions(&self) -> usize {
        self.envs[0].n_actions()
    }

    fn reset(&mut self, resets: &[(usize, Option<u64>)]) -> Result<(), EnvError> {
        let d = self.observation_dim();
        for &(lane, seed) in resets {
            let observation = self.envs[lane].reset(seed)?;
            self.observations[lane * d..(lane + 1) * d].copy_from_slice(observation);
        }
        Ok(())
    }

    fn observation(&self, lane: usize) -> &[f32] {
        let d = self.observation_dim();
        &self.observations[lane * d..(lane + 1) * d]
    }

    fn step(&mut self, actions: &[Option<usize>], steps: &mut [LaneStep]) -> Result<(), EnvError> {
        check_lanes(self.lanes(), actions.len(), steps.len())?;
        let d = self.observation_dim();
        for (lane, env) in self.envs.iter_mut().enumerate() {
            let Some(action) = actions[lane] else {
                continue;
            };
            let step = env.step(action)?;
            self.observations[lane * d..(lane + 1) * d].copy_from_slice(step.observation);
            steps[lane] = LaneStep {
                reward: step.reward,
                terminated: step.terminated,
                truncated: step.truncated,
            };
        }
        Ok(())
    }
}

/// Checks that a step's per-lane arguments have one entry per lane.
pub(crate) fn check_lanes(lanes: usize, actions: usize, steps: usize) -> Result<(), EnvError> {
    for found in [actions, steps] {
        if found != lanes {
            return Err(EnvError::LaneCountMismatch {
                expected: lanes,
                found,
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NChain, NChainConfig};

    #[test]
    fn a_lane_left_out_stays_put_and_the_others_step_as_alone() {
        let chain = NChain::new(&NChainConfig {
            n: 6,
            horizon: None,
        })
        .unwrap();
        let mut lanes = EnvLanes::new(chain.clone(), 2).unwrap();
        lanes.reset(&[(0, None), (1, None)]).unwrap();
        let mut steps = [LaneStep::default(); 2];
        let mut alone = chain;
        alone.reset(None).unwrap();
        for t in 0..5 {
            let held = t % 2 == 1;
            lanes
                .step(&[Some(1), (!held).then_some(0)], &mut steps)
                .unwrap();
            let step = alone.step(1).unwrap();
            assert_eq!(lanes.observation(0), step.observation);
            assert_eq!(steps[0].reward, step.reward);
        }
        // Lane 1 pushed left three times from state 1: it is at the left end.
        assert_eq!(lanes.observation(1), &lanes.lane(1).observation_of(0)[..]);
        let error = lanes.step(&[Some(1)], &mut steps).unwrap_err();
        assert_eq!(
            error,
            EnvError::LaneCountMismatch {
                expected: 2,
                found: 1
            }
        );
    }
}
