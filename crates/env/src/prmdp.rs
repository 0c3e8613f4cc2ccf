//! Probabilistic action robust MDP (PR-MDP, Tessler et al. 2019; paper Definition 1).
//!
//! [`PrMdp`] wraps a vector environment: before every step a coin per lane decides who acts, the adversary
//! with probability `p`, else the protagonist. Both propose an action; only the winner's is
//! executed, and the step records which one it was. The adversary's reward is `-r` (a
//! zero-sum game). The coin has its own stream, handed in by the caller, so mixing never
//! changes any other random number of a run. The wrapper knows nothing of agents: it sees
//! two action indices.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::{EnvError, LaneStep, VecEnv};

/// The generator of the PR-MDP coin.
pub type CoinRng = Xoshiro256PlusPlus;

/// Who acted at a step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Actor {
    Protagonist,
    Adversary,
}

impl Actor {
    /// `"protagonist"` or `"adversary"`, as files and messages spell it.
    pub fn name(self) -> &'static str {
        match self {
            Actor::Protagonist => "protagonist",
            Actor::Adversary => "adversary",
        }
    }
}

/// What one lane's PR-MDP step returns: the inner step, who acted, and the executed action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixedStep {
    pub step: LaneStep,
    pub actor: Actor,
    pub executed_action: usize,
}

impl Default for MixedStep {
    fn default() -> Self {
        Self {
            step: LaneStep::default(),
            actor: Actor::Protagonist,
            executed_action: 0,
        }
    }
}

impl MixedStep {
    /// The protagonist's reward `r`.
    pub fn protagonist_reward(&self) -> f64 {
        self.step.reward
    }

    /// The adversary's reward `-r`.
    pub fn adversary_reward(&self) -> f64 {
        -self.step.reward
    }
}

/// A vector environment whose executed action, in each lane, is the adversary's with
/// probability `p`: one coin per lane.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PrMdp<V> {
    inner: V,
    p: f64,
    coins: Vec<CoinRng>,
    /// Per lane, the coin of the coming step, once drawn (see [`PrMdp::draw_actor`]).
    drawn: Vec<Option<Actor>>,
    /// The executed actions of a step; scratch.
    #[serde(skip)]
    executed: Vec<Option<usize>>,
    #[serde(skip)]
    steps: Vec<LaneStep>,
}

impl<V: VecEnv> PrMdp<V> {
    /// Wraps `inner`, one coin per lane; `p` must be in [0, 1].
    pub fn new(inner: V, p: f64, coins: Vec<CoinRng>) -> Result<Self, EnvError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(EnvError::InvalidConfig {
                key: "p".into(),
                message: format!("must be in [0, 1], got {p}"),
            });
        }
        if coins.len() != inner.lanes() {
            return Err(EnvError::LaneCountMismatch {
                expected: inner.lanes(),
                found: coins.len(),
            });
        }
        let lanes = inner.lanes();
        Ok(Self {
            inner,
            p,
            coins,
            drawn: vec![None; lanes],
            executed: vec![None; lanes],
            steps: vec![LaneStep::default(); lanes],
        })
    }

    /// The same environment without an adversary (`p = 0`): every step is the protagonist's.
    pub fn unattacked(inner: V) -> Self {
        let coins = vec![CoinRng::seed_from_u64(0); inner.lanes()];
        Self::new(inner, 0.0, coins).expect("p = 0 and one coin per lane")
    }

    pub fn p(&self) -> f64 {
        self.p
    }

    pub fn inner(&self) -> &V {
        &self.inner
    }

    pub fn lanes(&self) -> usize {
        self.inner.lanes()
    }

    pub fn observation_dim(&self) -> usize {
        self.inner.observation_dim()
    }

    pub fn n_actions(&self) -> usize {
        self.inner.n_actions()
    }

    /// See [`VecEnv::reset`].
    pub fn reset(&mut self, resets: &[(usize, Option<u64>)]) -> Result<(), EnvError> {
        self.inner.reset(resets)
    }

    pub fn observation(&self, lane: usize) -> &[f32] {
        self.inner.observation(lane)
    }

    /// Flips the coin of `lane`'s coming step and returns who will act; calling it again
    /// before the step returns the same answer. A loop calls it first so that it asks a
    /// policy for an action only when that policy can act.
    pub fn draw_actor(&mut self, lane: usize) -> Actor {
        let (coin, p) = (&mut self.coins[lane], self.p);
        *self.drawn[lane].get_or_insert_with(|| {
            if coin.random::<f64>() < p {
                Actor::Adversary
            } else {
                Actor::Protagonist
            }
        })
    }

    /// Steps every lane where `active`: each executes its protagonist's or adversary's
    /// action, as its coin says (drawn here if [`PrMdp::draw_actor`] was not called), and
    /// writes its outcome to `out[lane]`. Only the executed actions are checked.
    pub fn step(
        &mut self,
        protagonist_actions: &[usize],
        adversary_actions: &[usize],
        active: &[bool],
        out: &mut [MixedStep],
    ) -> Result<(), EnvError> {
        let lanes = self.lanes();
        for found in [
            protagonist_actions.len(),
            adversary_actions.len(),
            active.len(),
        ] {
            crate::vec_env::check_lanes(lanes, found, out.len())?;
        }
        self.executed.resize(lanes, None);
        self.steps.resize(lanes, LaneStep::default());
        for lane in 0..lanes {
            self.executed[lane] = None;
            if !active[lane] {
                continue;
            }
            let actor = self.draw_actor(lane);
            self.drawn[lane] = None;
            let action = match actor {
                Actor::Protagonist => protagonist_actions[lane],
                Actor::Adversary => adversary_actions[lane],
            };
            self.executed[lane] = Some(action);
            out[lane].actor = actor;
            out[lane].executed_action = action;
        }
        self.inner.step(&self.executed, &mut self.steps)?;
        for lane in (0..lanes).filter(|&lane| active[lane]) {
            out[lane].step = self.steps[lane];
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvLanes, NChain, NChainConfig};

    fn chain(p: f64, seed: u64) -> PrMdp<EnvLanes<NChain>> {
        let env = NChain::new(&NChainConfig {
            n: 5,
            horizon: Some(1000),
        })
        .unwrap();
        let coins = vec![CoinRng::seed_from_u64(seed)];
        let mut mixed = PrMdp::new(EnvLanes::new(env, 1).unwrap(), p, coins).unwrap();
        mixed.reset(&[(0, None)]).unwrap();
        mixed
    }

    /// One step of the single lane with the protagonist pushing right, the adversary left.
    fn step(env: &mut PrMdp<EnvLanes<NChain>>) -> MixedStep {
        let mut out = [MixedStep::default()];
        env.step(&[1], &[0], &[true], &mut out).unwrap();
        out[0]
    }

    /// Counts adversary steps over `steps` steps.
    fn adversary_steps(p: f64, steps: usize) -> usize {
        let mut env = chain(p, 3);
        (0..steps)
            .filter(|_| {
                let mixed = step(&mut env);
                assert_eq!(
                    mixed.executed_action,
                    match mixed.actor {
                        Actor::Protagonist => 1,
                        Actor::Adversary => 0,
                    }
                );
                mixed.actor == Actor::Adversary
            })
            .count()
    }

    #[test]
    fn p_zero_is_all_protagonist_and_p_one_all_adversary() {
        assert_eq!(adversary_steps(0.0, 500), 0);
        assert_eq!(adversary_steps(1.0, 500), 500);
    }

    #[test]
    fn adversary_acts_with_probability_p() {
        let n = adversary_steps(0.2, 900);
        // Binomial(900, 0.2): mean 180, sd 12.
        assert!((130..230).contains(&n), "{n}");
    }

    #[test]
    fn adversary_reward_is_minus_the_reward() {
        let mut env = chain(1.0, 1);
        step(&mut env);
        let mixed = step(&mut env); // state 0, action 0: reward 0.001
        assert_eq!(mixed.protagonist_reward(), 0.001);
        assert_eq!(mixed.adversary_reward(), -0.001);
    }

    #[test]
    fn drawn_coin_is_the_one_used_and_p_out_of_range_is_an_error() {
        let mut env = chain(0.5, 9);
        for _ in 0..50 {
            let actor = env.draw_actor(0);
            assert_eq!(env.draw_actor(0), actor);
            assert_eq!(step(&mut env).actor, actor);
        }
        let inner = EnvLanes::new(NChain::new(&NChainConfig::default()).unwrap(), 1).unwrap();
        let coins = vec![CoinRng::seed_from_u64(0)];
        let err = PrMdp::new(inner.clone(), 1.5, coins).unwrap_err();
        assert!(err.to_string().contains("`p`"), "{err}");
        assert!(
            PrMdp::new(inner, 0.5, Vec::new()).is_err(),
            "one coin per lane"
        );
    }

    #[test]
    fn an_inactive_lane_keeps_its_coin_and_state() {
        let env = NChain::new(&NChainConfig {
            n: 25,
            horizon: Some(1000),
        })
        .unwrap();
        let coins = vec![CoinRng::seed_from_u64(4), CoinRng::seed_from_u64(4)];
        let mut two = PrMdp::new(EnvLanes::new(env, 2).unwrap(), 0.5, coins).unwrap();
        two.reset(&[(0, None), (1, None)]).unwrap();
        let mut out = [MixedStep::default(); 2];
        let mut actors = [Vec::new(), Vec::new()];
        for t in 0..40 {
            let active = [true, t % 3 != 0];
            two.step(&[1, 1], &[0, 0], &active, &mut out).unwrap();
            for lane in 0..2 {
                if active[lane] {
                    actors[lane].push(out[lane].actor);
                }
            }
        }
        // Same coin seed: lane 1's coins are lane 0's, in order, minus the steps it sat out.
        assert_eq!(actors[1][..], actors[0][..actors[1].len()]);
    }
}
