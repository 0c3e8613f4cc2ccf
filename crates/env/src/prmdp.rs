//! Probabilistic action robust MDP (PR-MDP, Tessler et al. 2019; paper Definition 1).
//!
//! [`PrMdp`] wraps an environment: before every step a coin decides who acts, the adversary
//! with probability `p`, else the protagonist. Both propose an action; only the winner's is
//! executed, and the step records which one it was. The adversary's reward is `-r` (a
//! zero-sum game). The coin has its own stream, handed in by the caller, so mixing never
//! changes any other random number of a run. The wrapper knows nothing of agents: it sees
//! two action indices.

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};

use crate::{Env, EnvError, Step};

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

/// What one PR-MDP step returns: the inner step, who acted, and the executed action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MixedStep<'a> {
    pub step: Step<'a>,
    pub actor: Actor,
    pub executed_action: usize,
}

impl MixedStep<'_> {
    /// The protagonist's reward `r`.
    pub fn protagonist_reward(&self) -> f64 {
        self.step.reward
    }

    /// The adversary's reward `-r`.
    pub fn adversary_reward(&self) -> f64 {
        -self.step.reward
    }
}

/// An environment whose executed action is the adversary's with probability `p`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PrMdp<E> {
    inner: E,
    p: f64,
    coin: CoinRng,
    /// The coin of the coming step, once drawn (see [`PrMdp::draw_actor`]).
    drawn: Option<Actor>,
}

impl<E: Env> PrMdp<E> {
    /// Wraps `inner`; `p` must be in [0, 1].
    pub fn new(inner: E, p: f64, coin: CoinRng) -> Result<Self, EnvError> {
        if !(0.0..=1.0).contains(&p) {
            return Err(EnvError::InvalidConfig {
                key: "p".into(),
                message: format!("must be in [0, 1], got {p}"),
            });
        }
        Ok(Self {
            inner,
            p,
            coin,
            drawn: None,
        })
    }

    /// The same environment without an adversary (`p = 0`): every step is the protagonist's.
    pub fn unattacked(inner: E) -> Self {
        Self {
            inner,
            p: 0.0,
            coin: CoinRng::seed_from_u64(0),
            drawn: None,
        }
    }

    pub fn p(&self) -> f64 {
        self.p
    }

    pub fn inner(&self) -> &E {
        &self.inner
    }

    pub fn observation_dim(&self) -> usize {
        self.inner.observation_dim()
    }

    pub fn n_actions(&self) -> usize {
        self.inner.n_actions()
    }

    pub fn reset(&mut self, seed: Option<u64>) -> &[f32] {
        self.inner.reset(seed)
    }

    /// Flips the coin of the coming step and returns who will act; calling it again before
    /// the step returns the same answer. A loop calls it first so that it asks a policy for
    /// an action only when that policy can act.
    pub fn draw_actor(&mut self) -> Actor {
        *self.drawn.get_or_insert_with(|| {
            if self.coin.random::<f64>() < self.p {
                Actor::Adversary
            } else {
                Actor::Protagonist
            }
        })
    }

    /// Executes the protagonist's or the adversary's action, as the coin says (drawn here if
    /// [`PrMdp::draw_actor`] was not called). Only the executed action is checked.
    pub fn step(
        &mut self,
        protagonist_action: usize,
        adversary_action: usize,
    ) -> Result<MixedStep<'_>, EnvError> {
        let actor = self.draw_actor();
        self.drawn = None;
        let executed_action = match actor {
            Actor::Protagonist => protagonist_action,
            Actor::Adversary => adversary_action,
        };
        let step = self.inner.step(executed_action)?;
        Ok(MixedStep {
            step,
            actor,
            executed_action,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{NChain, NChainConfig};

    fn chain(p: f64, seed: u64) -> PrMdp<NChain> {
        let env = NChain::new(&NChainConfig {
            n: 5,
            horizon: Some(1000),
        })
        .unwrap();
        PrMdp::new(env, p, CoinRng::seed_from_u64(seed)).unwrap()
    }

    /// Counts adversary steps over `steps` steps where the protagonist pushes right and the
    /// adversary left.
    fn adversary_steps(p: f64, steps: usize) -> usize {
        let mut env = chain(p, 3);
        env.reset(None);
        (0..steps)
            .filter(|_| {
                let mixed = env.step(1, 0).unwrap();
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
        env.reset(None);
        env.step(1, 0).unwrap();
        let mixed = env.step(1, 0).unwrap(); // state 0, action 0: reward 0.001
        assert_eq!(mixed.protagonist_reward(), 0.001);
        assert_eq!(mixed.adversary_reward(), -0.001);
    }

    #[test]
    fn drawn_coin_is_the_one_used_and_p_out_of_range_is_an_error() {
        let mut env = chain(0.5, 9);
        env.reset(None);
        for _ in 0..50 {
            let actor = env.draw_actor();
            assert_eq!(env.draw_actor(), actor);
            assert_eq!(env.step(1, 0).unwrap().actor, actor);
        }
        let inner = NChain::new(&NChainConfig::default()).unwrap();
        let err = PrMdp::new(inner, 1.5, CoinRng::seed_from_u64(0)).unwrap_err();
        assert!(err.to_string().contains("`p`"), "{err}");
    }
}
