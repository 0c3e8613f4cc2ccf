//! The attack test of paper Fig. 1 (b, c): a fresh adversary is trained against the final,
//! frozen protagonist (the adversary phase of Algorithm 1) until its damage stops growing
//! ("to convergence", paper section 3; [`AttackSchedule`] states the rule), then the
//! protagonist's greedy return is measured without adversary, under a uniformly random
//! adversary and under the trained one, all on the PR-MDP with the same p.

use rand::RngExt;
use real_agent::rng::{StreamRng, stream};
use real_agent::{Agent, AgentSnapshot};
use real_env::{Actor, PrMdp, VecEnv};
use serde::{Deserialize, Serialize};

use crate::rollout::{
    Opponent, Scratch, Side, SideStreams, StepOptions, learning_step, play_episodes,
};
use crate::{DelayConfig, RobustError};

const ATTACK_STREAMS: SideStreams = SideStreams {
    env: "attack/train-env",
    coin: "attack/train-coin",
    delay: "attack/delay",
};

/// The streams of the test episodes: reset seeds and the PR-MDP coin.
struct TestStreams {
    env: &'static str,
    coin: &'static str,
}

/// The attack test itself.
const TEST_STREAMS: TestStreams = TestStreams {
    env: "attack/test-env",
    coin: "attack/test-coin",
};

/// The attacker's evaluations while it trains: other episodes than the test's, so the
/// attacker kept for its best evaluation is not also scored on them.
const EVAL_STREAMS: TestStreams = TestStreams {
    env: "attack/eval-env",
    coin: "attack/eval-coin",
};

/// How long the attacker trains (the `attack_*` keys of `[robust]`). Every `eval_every` env
/// steps each lane's attacker plays `eval_episodes` greedy episodes against the protagonist
/// at the test's p, on the same episodes and coins every time. An evaluation *improves* on
/// the lane's best so far when the protagonist's return is lower by more than the standard
/// error of the episode-paired differences; the lane keeps its attacker networks from its
/// best evaluation and stops after `patience` evaluations in a row without improvement
/// (converged), or at `max_env_steps` (the cap). Training ends when every lane has stopped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttackSchedule {
    pub max_env_steps: u64,
    pub eval_every: u64,
    pub eval_episodes: usize,
    pub patience: usize,
    /// p of the evaluations: the test's.
    pub eval_p: f64,
}

/// One evaluation of one lane's attacker while it trains.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttackerEval {
    pub env_step: u64,
    /// The protagonist's mean return under the attacker (lower: more damage).
    pub mean_return: f64,
    pub std_err: f64,
    /// It improved on the lane's best earlier evaluation (see [`AttackSchedule`]).
    pub improved: bool,
}

/// How one lane's attacker trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AttackerTraining {
    pub evals: Vec<AttackerEval>,
    /// The env step of the best evaluation, whose networks the lane keeps.
    pub best_env_step: u64,
    /// Env steps trained until the lane stopped.
    pub env_steps: u64,
    /// Stopped by the plateau rule (`false`: by the cap).
    pub converged: bool,
    /// The protagonist's mean return on the evaluation episodes that the attacker had to
    /// reach before it could stop (the best constant attacker's), if it had one.
    pub target_return: Option<f64>,
}

/// Whether `current` (one return per episode) improves on `best` (the same episodes): the
/// mean paired drop exceeds its standard error.
fn improves(best: &[f64], current: &[f64]) -> bool {
    let drops: Vec<f64> = best.iter().zip(current).map(|(b, c)| b - c).collect();
    let mean = real_results::stats::mean(&drops);
    mean > 0.0 && mean > real_results::stats::standard_error(&drops)
}

/// Who attacks in a test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Attacker {
    None,
    Random,
    Trained,
    /// The same action on every attacked step (the simplest strong adversary of an env whose
    /// actions act for a while, such as a DBS frequency).
    Constant(usize),
    /// Per lane, the stronger of the trained attacker and the best constant one, by the
    /// attack test (see [`FinalTests`](crate::FinalTests)).
    Strongest,
}

impl Attacker {
    /// Its name in files ([`real_results::layout::attackers`]).
    pub fn name(self) -> String {
        use real_results::layout::attackers;
        match self {
            Attacker::None => attackers::NONE.into(),
            Attacker::Random => attackers::RANDOM.into(),
            Attacker::Trained => attackers::TRAINED.into(),
            Attacker::Constant(action) => attackers::constant(action),
            Attacker::Strongest => attackers::STRONGEST.into(),
        }
    }
}

/// Who attacks a test, with what it needs: the trained agent ([`Attacker::Trained`], and
/// [`Attacker::Strongest`] where a lane has no stronger constant) and, for
/// [`Attacker::Strongest`], each lane's constant action where that one is the stronger.
pub struct Adversary<'a> {
    pub attacker: Attacker,
    pub trained: Option<&'a mut (dyn Agent + 'static)>,
    pub strongest: &'a [Option<usize>],
}

impl<'a> Adversary<'a> {
    /// No attacker.
    pub fn none() -> Self {
        Self::of(Attacker::None, None)
    }

    /// `attacker`, with the trained agent if there is one.
    pub fn of(attacker: Attacker, trained: Option<&'a mut (dyn Agent + 'static)>) -> Self {
        Self {
            attacker,
            trained,
            strongest: &[],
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

/// Trains `attacker` on the PR-MDP with probability `p` against `protagonist`, which stays
/// frozen and acts greedily, until every lane has stopped by `schedule`; the attacker ends
/// with each lane's networks from its best evaluation. A lane with a target (`targets[lane]`,
/// the protagonist's mean return on the evaluation episodes to reach) stops by the plateau
/// rule only once its best evaluation has reached it. `on_progress` gets the step count
/// every 100 steps. Returns how each lane trained.
#[allow(clippy::too_many_arguments)]
pub fn train_attacker<E: VecEnv + Clone>(
    protagonist: &mut dyn Agent,
    attacker: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    p: f64,
    schedule: AttackSchedule,
    targets: &[Option<f64>],
    options: StepOptions,
    on_progress: &mut dyn FnMut(u64),
) -> Result<Vec<AttackerTraining>, RobustError> {
    attacker.set_bootstrap(options.rule.bootstrap(Actor::Adversary, p));
    let mut side = Side::new(env, seeds, p, DelayConfig::None, ATTACK_STREAMS, attacker)?;
    let mut scratch = Scratch::new(seeds.len(), env.observation_dim());
    let mut lanes: Vec<LaneProgress> = (0..seeds.len())
        .map(|lane| LaneProgress::new(targets.get(lane).copied().flatten()))
        .collect();
    // Each lane's networks from its best evaluation so far.
    let mut kept: Option<AgentSnapshot> = None;
    // A lane stops when it converges; it then keeps training with the others, but nothing
    // it learns afterwards is kept.
    while side.env_steps < schedule.max_env_steps && !lanes.iter().all(|l| l.training.converged) {
        learning_step(
            &mut side,
            Actor::Adversary,
            attacker,
            Some(protagonist),
            &mut scratch,
            options,
        )?;
        if side.env_steps.is_multiple_of(100) {
            on_progress(side.env_steps);
        }
        let step = side.env_steps;
        if !(step.is_multiple_of(schedule.eval_every) || step == schedule.max_env_steps) {
            continue;
        }
        let returns = attacked_returns(
            protagonist,
            Opponent::Greedy(&mut *attacker),
            env,
            seeds,
            schedule.eval_p,
            schedule.eval_episodes,
            &EVAL_STREAMS,
        )?;
        let mut updated = Vec::new();
        for (lane, returns) in returns.iter().enumerate() {
            if lanes[lane].record(step, returns, schedule.patience) {
                updated.push(lane);
            }
        }
        if !updated.is_empty() {
            let snapshot = attacker.snapshot()?;
            match &mut kept {
                None => kept = Some(snapshot),
                Some(kept) => {
                    for lane in updated {
                        kept.copy_lane_networks(lane, &snapshot)?;
                    }
                }
            }
        }
    }
    if let Some(kept) = kept {
        attacker.restore(kept)?;
    }
    Ok(lanes.into_iter().map(|l| l.training).collect())
}

/// One lane of an attacker's training: its evaluations so far, its best one's returns and
/// how many evaluations ago that was.
struct LaneProgress {
    training: AttackerTraining,
    best_returns: Option<Vec<f64>>,
    since_best: usize,
}

impl LaneProgress {
    fn new(target_return: Option<f64>) -> Self {
        Self {
            training: AttackerTraining {
                evals: Vec::new(),
                best_env_step: 0,
                env_steps: 0,
                converged: false,
                target_return,
            },
            best_returns: None,
            since_best: 0,
        }
    }

    /// Records the evaluation at `step` (nothing once the lane has converged); true if it
    /// improved on the best, whose networks are then to be kept. The lane converges after
    /// `patience` evaluations without improvement, once its best reaches its target.
    fn record(&mut self, step: u64, returns: &[f64], patience: usize) -> bool {
        let training = &mut self.training;
        if training.converged {
            return false;
        }
        let improved = self
            .best_returns
            .as_ref()
            .is_none_or(|best| improves(best, returns));
        training.evals.push(AttackerEval {
            env_step: step,
            mean_return: real_results::stats::mean(returns),
            std_err: real_results::stats::standard_error(returns),
            improved,
        });
        training.env_steps = step;
        if improved {
            self.best_returns = Some(returns.to_vec());
            training.best_env_step = step;
            self.since_best = 0;
        } else {
            self.since_best += 1;
            let best_mean = self
                .best_returns
                .as_deref()
                .map_or(f64::INFINITY, real_results::stats::mean);
            let reached = training.target_return.is_none_or(|t| best_mean <= t);
            training.converged = self.since_best >= patience && reached;
        }
        improved
    }
}

/// `episodes` greedy test episodes of `protagonist` per lane under `attacker` (`trained`
/// must then be given) with probability `p`. The test episodes and coins come from the same
/// streams whatever the attacker, so conditions differ only by who takes over.
pub fn test_protagonist<E: VecEnv + Clone>(
    protagonist: &mut dyn Agent,
    adversary: Adversary,
    env: &E,
    seeds: &[u64],
    p: f64,
    episodes: usize,
) -> Result<Vec<TestOutcome>, RobustError> {
    let attacker = adversary.attacker;
    let p = if attacker == Attacker::None { 0.0 } else { p };
    let mut random: Vec<_> = seeds
        .iter()
        .map(|&seed| stream(seed, "attack/random-adversary"))
        .collect();
    let opponent = opponent(adversary, &mut random)?;
    let returns = attacked_returns(
        protagonist,
        opponent,
        env,
        seeds,
        p,
        episodes,
        &TEST_STREAMS,
    )?;
    Ok(returns
        .into_iter()
        .map(|returns| TestOutcome {
            attacker,
            p,
            returns,
        })
        .collect())
}

/// Per lane, the protagonist's mean return on the attacker's evaluation episodes (those
/// [`train_attacker`] judges it on) under the constant attackers `actions`: the targets of
/// [`train_attacker`].
pub fn constant_targets<E: VecEnv + Clone>(
    protagonist: &mut dyn Agent,
    actions: &[usize],
    env: &E,
    seeds: &[u64],
    schedule: AttackSchedule,
) -> Result<Vec<f64>, RobustError> {
    let opponent = Opponent::Fixed {
        actions: actions.iter().map(|&a| Some(a)).collect(),
        agent: None,
    };
    let returns = attacked_returns(
        protagonist,
        opponent,
        env,
        seeds,
        schedule.eval_p,
        schedule.eval_episodes,
        &EVAL_STREAMS,
    )?;
    Ok(returns
        .iter()
        .map(|r| real_results::stats::mean(r))
        .collect())
}

/// Per lane, the returns of `episodes` greedy episodes of `protagonist` against `opponent` at
/// probability `p`, on the episodes and coins of `streams`.
fn attacked_returns<E: VecEnv + Clone>(
    protagonist: &mut dyn Agent,
    mut opponent: Opponent,
    env: &E,
    seeds: &[u64],
    p: f64,
    episodes: usize,
    streams: &TestStreams,
) -> Result<Vec<Vec<f64>>, RobustError> {
    let coins = seeds
        .iter()
        .map(|&seed| stream(seed, streams.coin))
        .collect();
    let mut mixed = PrMdp::new(env.clone(), p, coins)?;
    let test_seeds: Vec<Vec<u64>> = seeds
        .iter()
        .map(|&seed| {
            let mut rng = stream(seed, streams.env);
            (0..episodes).map(|_| rng.random::<u64>()).collect()
        })
        .collect();
    Ok(play_episodes(
        protagonist,
        &mut opponent,
        &mut mixed,
        &test_seeds,
        episodes,
    )?
    .returns)
}

/// The [`Opponent`] that plays `attacker`: the random one draws from `random` (one stream
/// per lane), the trained one is `trained`, which must then be given.
pub(crate) fn opponent<'a>(
    adversary: Adversary<'a>,
    random: &'a mut [StreamRng],
) -> Result<Opponent<'a>, RobustError> {
    let Adversary {
        attacker,
        trained,
        strongest,
    } = adversary;
    let missing = || RobustError::InvalidConfig {
        key: "adversary".into(),
        message: "a trained attacker was asked for but none was given".into(),
    };
    let lanes = random.len();
    match (attacker, trained) {
        (Attacker::None, _) => Ok(Opponent::None),
        (Attacker::Random, _) => Ok(Opponent::Uniform(random)),
        (Attacker::Trained, Some(agent)) => Ok(Opponent::Greedy(agent)),
        (Attacker::Trained, None) => Err(missing()),
        (Attacker::Constant(action), _) => Ok(Opponent::Fixed {
            actions: vec![Some(action); lanes],
            agent: None,
        }),
        (Attacker::Strongest, agent) => {
            let actions = match strongest.is_empty() {
                true => vec![None; lanes],
                false => strongest.to_vec(),
            };
            if agent.is_none() && actions.iter().any(Option::is_none) {
                return Err(missing());
            }
            let agent = agent.map(|a| a as &mut dyn Agent);
            Ok(Opponent::Fixed { actions, agent })
        }
    }
}
