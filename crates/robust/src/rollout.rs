//! What every loop shares: one learner's training environments (a [`Side`]), one env step of a
//! learner against a frozen opponent ([`learning_step`]), and greedy test episodes
//! ([`play_episodes`]).
//!
//! Which transitions a learner trains on ([`LearningRule`], `robust.learning_rule`): every
//! step of its own phase, with its own reward (`r` for the protagonist, `-r` for the
//! adversary), whoever the coin let act. While a phase runs the opponent is frozen, so the
//! learner faces a fixed MDP: the PR-MDP with the opponent's greedy policy folded in.
//! - `full_gap` (the default) stores the *executed* action and the opponent's greedy action
//!   at the next state, and learns with the PR-MDP target
//!   `y = r + gamma [q max_a Q(s', a) + (1 - q) Q(s', pi_O(s'))]`, q the learner's
//!   probability of acting. Then `Q(s, a)` is the value of executing `a` now and playing the
//!   mixture afterwards: its action gap is the full one, for either player.
//! - `proposed` stores the action the learner *proposed* and learns with the max target. That
//!   is Q-learning on the folded MDP, also a best response, but its `Q(s, a)` is
//!   `q * [value of executing a] + (1 - q) * [value of the opponent's action]`: the gap
//!   between the learner's actions shrinks by q (1% for the adversary at p = 0.01).
//!
//! ARCHITECTURE.md derives both.

use rand::RngExt;
use real_agent::rng::{StreamRng, stream};
use real_agent::{Agent, Bootstrap, Transition};
use real_env::{Actor, MixedStep, PrMdp, VecEnv};
use serde::{Deserialize, Serialize};

use crate::delay::DelayedFeedback;
use crate::{DelayConfig, RobustError};

/// How a learner turns the steps of its phase into transitions (`robust.learning_rule`; see
/// the module docs).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LearningRule {
    /// The executed action, the opponent's greedy next action, the PR-MDP target.
    #[default]
    FullGap,
    /// The learner's proposed action, the max target.
    Proposed,
}

impl LearningRule {
    /// The TD target of the learner playing `role` on a PR-MDP with adversary probability
    /// `p` (under `full_gap`, the max weighted by the probability that it acts).
    pub fn bootstrap(self, role: Actor, p: f64) -> Bootstrap {
        let q = match role {
            Actor::Protagonist => 1.0 - p,
            Actor::Adversary => p,
        };
        match self {
            LearningRule::FullGap => Bootstrap::mixed(q),
            LearningRule::Proposed => Bootstrap::Max,
        }
    }
}

/// How [`learning_step`] makes transitions.
#[derive(Debug, Clone, Copy)]
pub struct StepOptions {
    pub rule: LearningRule,
    /// Bootstrap through time-limit truncations (`train.bootstrap_on_truncation`).
    pub bootstrap_on_truncation: bool,
}

/// Seeds for a second agent of a run (the adversary, the attacker): one per lane, derived
/// from the lane's seed and `role`, so its `agent/*` streams differ from the protagonist's.
pub fn agent_seeds(seeds: &[u64], role: &str) -> Vec<u64> {
    seeds
        .iter()
        .map(|&s| stream(s, &format!("{role}/agent-seed")).random::<u64>())
        .collect()
}

/// Names of the streams a [`Side`] draws from.
#[derive(Debug, Clone, Copy)]
pub struct SideStreams {
    /// First reset of each lane's env.
    pub env: &'static str,
    /// The PR-MDP coin.
    pub coin: &'static str,
    /// Delays of delayed feedback.
    pub delay: &'static str,
}

/// One learner's training environments (a vector env, a lane per seed) and the delayed
/// feedback between them and the learner.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Side<V> {
    pub env: PrMdp<V>,
    /// Current observation of every lane, lane-major.
    pub obs: Vec<f32>,
    pub feedback: Vec<DelayedFeedback>,
    /// Env steps this learner has taken (one per lockstep step).
    pub env_steps: u64,
    /// Per lane: steps at which the adversary's action was executed.
    pub adversary_actions: Vec<u64>,
    /// Per lane: the training episodes, by the learner's own reward.
    pub episodes: Vec<EpisodeLog>,
}

/// One lane's training episodes: the running one and those that ended.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct EpisodeLog {
    running_return: f64,
    running_length: u64,
    /// Every ended episode, in order.
    pub ended: Vec<TrainingEpisode>,
}

/// A training episode that ended (terminated or truncated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrainingEpisode {
    /// The learner's env steps when it ended, its last step included.
    pub env_step: u64,
    /// Its undiscounted return.
    pub episode_return: f64,
    /// Its steps.
    pub length: u64,
}

impl EpisodeLog {
    /// Counts a step with `reward`; `ended` closes the episode at `env_step`.
    fn step(&mut self, reward: f64, ended: bool, env_step: u64) {
        self.running_return += reward;
        self.running_length += 1;
        if ended {
            self.ended.push(TrainingEpisode {
                env_step,
                episode_return: std::mem::take(&mut self.running_return),
                length: std::mem::take(&mut self.running_length),
            });
        }
    }
}

impl<V: VecEnv + Clone> Side<V> {
    /// Fresh envs (a copy of `env`, one lane per seed), PR-MDP with probability `p`; starts
    /// every lane's first episode (`learner.begin_episode`).
    pub fn new(
        env: &V,
        seeds: &[u64],
        p: f64,
        delay: DelayConfig,
        streams: SideStreams,
        learner: &mut dyn Agent,
    ) -> Result<Self, RobustError> {
        let coins = seeds
            .iter()
            .map(|&seed| stream(seed, streams.coin))
            .collect();
        let mut mixed = PrMdp::new(env.clone(), p, coins)?;
        let resets: Vec<(usize, Option<u64>)> = seeds
            .iter()
            .enumerate()
            .map(|(lane, &seed)| (lane, Some(stream(seed, streams.env).random::<u64>())))
            .collect();
        mixed.reset(&resets)?;
        let obs_dim = env.observation_dim();
        let mut side = Self {
            obs: Vec::with_capacity(seeds.len() * obs_dim),
            env: mixed,
            feedback: Vec::with_capacity(seeds.len()),
            env_steps: 0,
            adversary_actions: vec![0; seeds.len()],
            episodes: vec![EpisodeLog::default(); seeds.len()],
        };
        for (lane, &seed) in seeds.iter().enumerate() {
            side.obs.extend_from_slice(side.env.observation(lane));
            let mut feedback = DelayedFeedback::new(delay, stream(seed, streams.delay), obs_dim);
            learner.begin_episode(lane);
            feedback.begin_episode(); // nothing is pending before the first episode
            side.feedback.push(feedback);
        }
        Ok(side)
    }
}

impl<V: VecEnv> Side<V> {
    pub fn lanes(&self) -> usize {
        self.env.lanes()
    }

    pub fn observation_dim(&self) -> usize {
        self.env.observation_dim()
    }
}

/// Reusable buffers of a lockstep loop; per lane unless said otherwise.
#[derive(Debug, Default)]
pub struct Scratch {
    /// The learner's proposed actions.
    own: Vec<usize>,
    /// The opponent's greedy actions.
    other: Vec<usize>,
    /// The actions the env executed.
    executed: Vec<usize>,
    rewards: Vec<f32>,
    /// Each lane's PR-MDP step.
    mixed: Vec<MixedStep>,
    /// Steps this step (not waiting).
    active: Vec<bool>,
    /// The lanes whose episode ended, with no seed: their resets.
    resets: Vec<(usize, Option<u64>)>,
    /// Lane-major next observations.
    next_obs: Vec<f32>,
    /// The opponent's greedy actions at the next observations.
    next_other: Vec<usize>,
    terminal: Vec<bool>,
    /// The episode ended at the last step.
    pub ended: Vec<bool>,
    /// Sits the step out (it has finished its phase).
    pub waiting: Vec<bool>,
}

impl Scratch {
    pub fn new(lanes: usize, obs_dim: usize) -> Self {
        Self {
            own: vec![0; lanes],
            other: vec![0; lanes],
            executed: vec![0; lanes],
            rewards: vec![0.0; lanes],
            mixed: vec![MixedStep::default(); lanes],
            active: vec![false; lanes],
            resets: Vec::with_capacity(lanes),
            next_obs: vec![0.0; lanes * obs_dim],
            next_other: vec![0; lanes],
            terminal: vec![false; lanes],
            ended: vec![false; lanes],
            waiting: vec![false; lanes],
        }
    }
}

/// One env step of every lane not `waiting`, with `learner` (playing `role`) acting to learn
/// and `opponent` frozen, acting greedily, whenever the coin gives it the step. Without an
/// opponent the side must be unattacked (p = 0). Sets `scratch.ended`.
pub fn learning_step<V: VecEnv>(
    side: &mut Side<V>,
    role: Actor,
    learner: &mut dyn Agent,
    mut opponent: Option<&mut dyn Agent>,
    scratch: &mut Scratch,
    options: StepOptions,
) -> Result<(), RobustError> {
    act_and_step(side, role, learner, opponent.as_deref_mut(), scratch)?;
    read_step(side, role, scratch, options);
    // The full-gap target needs the opponent's choice at every next state, unless the learner
    // acts at every step (then it is the max target).
    let p = side.env.p();
    let next_actions = match opponent {
        Some(opponent) if options.rule.bootstrap(role, p) != Bootstrap::Max => {
            opponent.act_greedy(&scratch.next_obs, &mut scratch.next_other)?;
            true
        }
        _ => false,
    };
    remember_step(side, learner, scratch, options.rule, next_actions);
    start_next_episodes(side, learner, scratch)?;
    side.env_steps += 1;
    learner
        .end_env_step()
        .map_err(|e| RobustError::from_agent(e, role, side.env_steps))?;
    Ok(())
}

/// The learner's actions, the coins, the opponent's actions where a coin gives it the
/// step, and the env step of the active lanes.
fn act_and_step<'o, V: VecEnv>(
    side: &mut Side<V>,
    role: Actor,
    learner: &mut dyn Agent,
    opponent: Option<&mut (dyn Agent + 'o)>,
    scratch: &mut Scratch,
) -> Result<(), RobustError> {
    learner.act(&side.obs, &mut scratch.own)?;
    // Coins first, so the frozen policy runs only on the steps where it can act.
    let mut opponent_acts = false;
    for lane in 0..side.lanes() {
        scratch.active[lane] = !scratch.waiting[lane];
        if scratch.active[lane] && side.env.draw_actor(lane) != role {
            opponent_acts = true;
        }
    }
    match opponent {
        Some(opponent) if opponent_acts => opponent.act_greedy(&side.obs, &mut scratch.other)?,
        _ => scratch.other.copy_from_slice(&scratch.own),
    }
    let (protagonist_actions, adversary_actions) = match role {
        Actor::Protagonist => (&scratch.own, &scratch.other),
        Actor::Adversary => (&scratch.other, &scratch.own),
    };
    side.env.step(
        protagonist_actions,
        adversary_actions,
        &scratch.active,
        &mut scratch.mixed,
    )?;
    Ok(())
}

/// Each active lane's step as the learner sees it: its reward, next observation and
/// whether its episode ended, into `scratch`; the side's episode and adversary counts.
fn read_step<V: VecEnv>(
    side: &mut Side<V>,
    role: Actor,
    scratch: &mut Scratch,
    options: StepOptions,
) {
    let d = side.observation_dim();
    for lane in 0..side.lanes() {
        scratch.ended[lane] = false;
        if !scratch.active[lane] {
            continue;
        }
        let mixed = scratch.mixed[lane];
        if mixed.actor == Actor::Adversary {
            side.adversary_actions[lane] += 1;
        }
        scratch.executed[lane] = mixed.executed_action;
        let reward = match role {
            Actor::Protagonist => mixed.protagonist_reward(),
            Actor::Adversary => mixed.adversary_reward(),
        };
        scratch.rewards[lane] = reward as f32;
        let step = mixed.step;
        side.episodes[lane].step(reward, step.done(), side.env_steps + 1);
        scratch.next_obs[lane * d..(lane + 1) * d].copy_from_slice(side.env.observation(lane));
        scratch.terminal[lane] =
            step.terminated || (step.truncated && !options.bootstrap_on_truncation);
        scratch.ended[lane] = step.done();
    }
}

/// Each active lane's transition, through its feedback (delays) to the learner's memory;
/// the lanes whose episode went on move to the next observation, the others are queued
/// for reset. `next_actions`: `scratch.next_other` holds the opponent's next choices.
fn remember_step<V: VecEnv>(
    side: &mut Side<V>,
    learner: &mut dyn Agent,
    scratch: &mut Scratch,
    rule: LearningRule,
    next_actions: bool,
) {
    let d = side.observation_dim();
    scratch.resets.clear();
    for lane in 0..side.lanes() {
        if !scratch.active[lane] {
            continue;
        }
        let (action, next_action) = match rule {
            LearningRule::FullGap => (
                scratch.executed[lane],
                next_actions.then(|| scratch.next_other[lane]),
            ),
            LearningRule::Proposed => (scratch.own[lane], None),
        };
        let next_obs = &scratch.next_obs[lane * d..(lane + 1) * d];
        let obs = &mut side.obs[lane * d..(lane + 1) * d];
        let transition = Transition {
            obs,
            action,
            reward: scratch.rewards[lane],
            next_obs,
            terminal: scratch.terminal[lane],
            next_action,
        };
        if side.feedback[lane].observe(&transition) {
            learner.remember(lane, &transition);
        }
        if scratch.ended[lane] {
            scratch.resets.push((lane, None));
        } else {
            obs.copy_from_slice(next_obs);
        }
    }
}

/// The lanes whose episode ended start the next one together; trajectories their delays
/// release at the episode boundary reach the learner.
fn start_next_episodes<V: VecEnv>(
    side: &mut Side<V>,
    learner: &mut dyn Agent,
    scratch: &Scratch,
) -> Result<(), RobustError> {
    let d = side.observation_dim();
    side.env.reset(&scratch.resets)?;
    for &(lane, _) in &scratch.resets {
        side.obs[lane * d..(lane + 1) * d].copy_from_slice(side.env.observation(lane));
        learner.begin_episode(lane);
        for trajectory in side.feedback[lane].begin_episode() {
            for i in 0..trajectory.len() {
                learner.remember(lane, &trajectory.transition(i));
            }
        }
    }
    Ok(())
}

/// Who may take over the protagonist's actions in test episodes.
pub enum Opponent<'a> {
    /// Nobody: the env's coin is never drawn.
    None,
    /// Uniformly random actions, one stream per lane.
    Uniform(&'a mut [StreamRng]),
    /// A trained adversary, acting greedily.
    Greedy(&'a mut dyn Agent),
    /// Per lane a fixed action (`Some`), else `agent`'s greedy action.
    Fixed {
        actions: Vec<Option<usize>>,
        agent: Option<&'a mut dyn Agent>,
    },
}

impl Opponent<'_> {
    /// Sets `actions[lane]` to the opponent's action in every lane it takes over
    /// (`attacked`), from the observations `obs`; the other lanes keep what they hold. The
    /// trained agent is asked only if some lane needs it, the random one draws only for the
    /// lanes it takes over, so lanes stay independent.
    pub(crate) fn act(
        &mut self,
        obs: &[f32],
        attacked: &[bool],
        actions: &mut [usize],
        n_actions: usize,
    ) -> Result<(), RobustError> {
        match self {
            Opponent::None => {}
            Opponent::Greedy(agent) => {
                if attacked.iter().any(|&a| a) {
                    agent.act_greedy(obs, actions)?;
                }
            }
            Opponent::Uniform(rngs) => {
                for (lane, &a) in attacked.iter().enumerate() {
                    if a {
                        actions[lane] = rngs[lane].random_range(0..n_actions);
                    }
                }
            }
            Opponent::Fixed {
                actions: fixed,
                agent,
            } => {
                let needs_agent = attacked
                    .iter()
                    .zip(fixed.iter())
                    .any(|(&a, f)| a && f.is_none());
                if let (true, Some(agent)) = (needs_agent, agent) {
                    agent.act_greedy(obs, actions)?;
                }
                for (lane, f) in fixed.iter().enumerate() {
                    if let Some(action) = f {
                        actions[lane] = *action;
                    }
                }
            }
        }
        Ok(())
    }
}

/// What test episodes gave, per lane.
#[derive(Debug, Clone, PartialEq)]
pub struct Played {
    /// Every episode's undiscounted return of the protagonist.
    pub returns: Vec<Vec<f64>>,
    /// The mean over every step of every episode of each of the env's
    /// [`VecEnv::metric_names`] (NaN where no step had a value).
    pub metrics: Vec<Vec<f64>>,
}

/// `episodes` greedy episodes of `protagonist` on `env`'s lanes; episode `i` of lane `k`
/// starts from `reset(seeds[k][i])`. Lanes play their episodes together; a lane whose
/// episode is over sits out until every lane's is.
pub fn play_episodes<V: VecEnv>(
    protagonist: &mut dyn Agent,
    opponent: &mut Opponent,
    env: &mut PrMdp<V>,
    seeds: &[Vec<u64>],
    episodes: usize,
) -> Result<Played, RobustError> {
    let lanes = env.lanes();
    let d = env.observation_dim();
    let n_actions = env.n_actions();
    let n_metrics = env.inner().metric_names().len();
    let mut step_metrics = vec![0.0; n_metrics];
    // Per lane and metric: the sum of the values and how many steps had one.
    let mut sums = vec![vec![(0.0, 0u64); n_metrics]; lanes];
    let mut returns = vec![vec![0.0; episodes]; lanes];
    let mut obs = vec![0.0; lanes * d];
    let (mut actions, mut adversary_actions) = (vec![0; lanes], vec![0; lanes]);
    let mut attacked = vec![false; lanes];
    let mut mixed = vec![MixedStep::default(); lanes];
    for episode in 0..episodes {
        let mut running = vec![true; lanes];
        let resets: Vec<(usize, Option<u64>)> = (0..lanes)
            .map(|lane| (lane, Some(seeds[lane][episode])))
            .collect();
        env.reset(&resets)?;
        for lane in 0..lanes {
            obs[lane * d..(lane + 1) * d].copy_from_slice(env.observation(lane));
        }
        while running.iter().any(|&r| r) {
            protagonist.act_greedy(&obs, &mut actions)?;
            let any_opponent = !matches!(opponent, Opponent::None);
            for lane in 0..lanes {
                attacked[lane] =
                    any_opponent && running[lane] && env.draw_actor(lane) == Actor::Adversary;
            }
            opponent.act(&obs, &attacked, &mut adversary_actions, n_actions)?;
            env.step(&actions, &adversary_actions, &running, &mut mixed)?;
            for lane in 0..lanes {
                if !running[lane] {
                    continue;
                }
                returns[lane][episode] += mixed[lane].protagonist_reward();
                obs[lane * d..(lane + 1) * d].copy_from_slice(env.observation(lane));
                running[lane] = !mixed[lane].step.done();
                if n_metrics > 0 {
                    env.inner().step_metrics(lane, &mut step_metrics);
                    for (sum, &value) in sums[lane].iter_mut().zip(&step_metrics) {
                        if value.is_finite() {
                            *sum = (sum.0 + value, sum.1 + 1);
                        }
                    }
                }
            }
        }
    }
    let metrics = sums
        .iter()
        .map(|lane| lane.iter().map(|&(sum, n)| sum / n as f64).collect())
        .collect();
    Ok(Played { returns, metrics })
}
