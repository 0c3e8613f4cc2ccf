//! The attack test of paper Fig. 1 (b, c): a fresh adversary is trained against the final,
//! frozen protagonist (the adversary phase of Algorithm 1, run for a fixed budget "to
//! convergence"), then the protagonist's greedy return is measured without adversary, under
//! a uniformly random adversary and under the trained one, all on the PR-MDP with the same p.

use rand::RngExt;
use real_agent::Agent;
use real_agent::rng::{StreamRng, stream};
use real_env::{Actor, Env, PrMdp};
use serde::{Deserialize, Serialize};

use crate::rollout::{Opponent, Scratch, Side, SideStreams, learning_step, play_episodes};
use crate::{DelayConfig, RobustError};

const ATTACK_STREAMS: SideStreams = SideStreams {
    env: "attack/train-env",
    coin: "attack/train-coin",
    delay: "attack/delay",
};

/// Who attacks in a test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Attacker {
    None,
    Random,
    Trained,
}

impl Attacker {
    pub fn name(self) -> &'static str {
        match self {
            Attacker::None => "none",
            Attacker::Random => "random",
            Attacker::Trained => "trained",
        }
    }
}

/// The protagonist's test returns of one lane under one attacker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TestOutcome {
    pub attacker: Attacker,
    pub p: f64,
    pub returns: Vec<f64>,
}

impl TestOutcome {
    pub fn mean_return(&self) -> f64 {
        real_results::stats::mean(&self.returns)
    }

    /// Standard error of the mean return.
    pub fn std_err(&self) -> f64 {
        real_results::stats::standard_error(&self.returns)
    }
}

/// Trains `attacker` for `env_steps` steps per lane on the PR-MDP with probability `p`
/// against `protagonist`, which stays frozen and acts greedily. `on_progress` gets the step
/// count every 100 steps.
#[allow(clippy::too_many_arguments)]
pub fn train_attacker<E: Env + Clone>(
    protagonist: &mut dyn Agent,
    attacker: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    p: f64,
    env_steps: u64,
    bootstrap_on_truncation: bool,
    on_progress: &mut dyn FnMut(u64),
) -> Result<(), RobustError> {
    let mut side = Side::new(env, seeds, p, DelayConfig::None, ATTACK_STREAMS, attacker)?;
    let mut scratch = Scratch::new(seeds.len(), env.observation_dim());
    while side.env_steps < env_steps {
        learning_step(
            &mut side,
            Actor::Adversary,
            attacker,
            Some(protagonist),
            &mut scratch,
            bootstrap_on_truncation,
        )?;
        if side.env_steps.is_multiple_of(100) {
            on_progress(side.env_steps);
        }
    }
    Ok(())
}

/// `episodes` greedy test episodes of `protagonist` per lane under `attacker` (`trained`
/// must then be given) with probability `p`. The test episodes and coins come from the same
/// streams whatever the attacker, so conditions differ only by who takes over.
pub fn test_protagonist<E: Env + Clone>(
    protagonist: &mut dyn Agent,
    attacker: Attacker,
    trained: Option<&mut (dyn Agent + 'static)>,
    env: &E,
    seeds: &[u64],
    p: f64,
    episodes: usize,
) -> Result<Vec<TestOutcome>, RobustError> {
    let p = if attacker == Attacker::None { 0.0 } else { p };
    let mut envs = seeds
        .iter()
        .map(|&seed| PrMdp::new(env.clone(), p, stream(seed, "attack/test-coin")))
        .collect::<Result<Vec<_>, _>>()?;
    let test_seeds: Vec<Vec<u64>> = seeds
        .iter()
        .map(|&seed| {
            let mut rng = stream(seed, "attack/test-env");
            (0..episodes).map(|_| rng.random::<u64>()).collect()
        })
        .collect();
    let mut random: Vec<_> = seeds
        .iter()
        .map(|&seed| stream(seed, "attack/random-adversary"))
        .collect();
    let mut opponent = opponent(attacker, trained, &mut random)?;
    let returns = play_episodes(protagonist, &mut opponent, &mut envs, &test_seeds, episodes)?;
    Ok(returns
        .into_iter()
        .map(|returns| TestOutcome {
            attacker,
            p,
            returns,
        })
        .collect())
}

/// The [`Opponent`] that plays `attacker`: the random one draws from `random` (one stream
/// per lane), the trained one is `trained`, which must then be given.
pub(crate) fn opponent<'a>(
    attacker: Attacker,
    trained: Option<&'a mut (dyn Agent + 'static)>,
    random: &'a mut [StreamRng],
) -> Result<Opponent<'a>, RobustError> {
    match (attacker, trained) {
        (Attacker::None, _) => Ok(Opponent::None),
        (Attacker::Random, _) => Ok(Opponent::Uniform(random)),
        (Attacker::Trained, Some(agent)) => Ok(Opponent::Greedy(agent)),
        (Attacker::Trained, None) => Err(RobustError::InvalidConfig {
            key: "adversary".into(),
            message: "a trained attacker was asked for but none was given".into(),
        }),
    }
}
