//! The standard training loop, for `lanes` independent runs in lockstep.

use rand::RngExt;
use real_agent::rng::stream;
use real_agent::{Agent, AgentSnapshot, Transition};
use real_env::Env;
use serde::{Deserialize, Serialize};

use crate::{RobustError, TrainConfig};

/// One evaluation of one lane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub env_step: u64,
    pub grad_step: u64,
    /// Undiscounted return of each test episode.
    pub returns: Vec<f64>,
}

impl EvalRecord {
    pub fn mean_return(&self) -> f64 {
        self.returns.iter().sum::<f64>() / self.returns.len() as f64
    }
}

/// What the loop reports as it goes.
#[derive(Debug)]
pub enum Event<'a, E> {
    /// Every 100 env steps, for progress display.
    Progress { env_step: u64 },
    /// An evaluation finished; `evals[lane]` holds every record so far.
    Eval { evals: &'a [Vec<EvalRecord>] },
    /// A checkpoint is due: persist this state to resume later.
    Checkpoint(&'a TrainerState<E>),
}

/// Everything needed to resume a run exactly.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerState<E> {
    pub env_step: u64,
    pub envs: Vec<E>,
    /// Current observation of every lane, lane-major.
    pub obs: Vec<f32>,
    pub agent: AgentSnapshot,
    pub evals: Vec<Vec<EvalRecord>>,
    /// Seeds of the evaluation episodes (the same set at every evaluation point).
    pub eval_seeds: Vec<Vec<u64>>,
}

/// The standard loop: act, step, remember, train; evaluate and checkpoint on schedule.
pub struct Trainer<E> {
    config: TrainConfig,
    agent: Box<dyn Agent>,
    envs: Vec<E>,
    eval_envs: Vec<E>,
    obs_dim: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<usize>,
    env_step: u64,
    evals: Vec<Vec<EvalRecord>>,
    eval_seeds: Vec<Vec<u64>>,
}

impl<E: Env + Clone + Serialize> Trainer<E> {
    /// A fresh run: lane `k` uses `seeds[k]` for its env streams (the agent has its own).
    pub fn new(
        config: TrainConfig,
        mut agent: Box<dyn Agent>,
        env: E,
        seeds: &[u64],
    ) -> Result<Self, RobustError> {
        config.validate()?;
        check_lanes(agent.as_ref(), seeds.len())?;
        let obs_dim = env.observation_dim();
        let mut envs = vec![env.clone(); seeds.len()];
        let mut obs = Vec::with_capacity(seeds.len() * obs_dim);
        for (lane, (env, &seed)) in envs.iter_mut().zip(seeds).enumerate() {
            let reset_seed = stream(seed, "env/train").random::<u64>();
            obs.extend_from_slice(env.reset(Some(reset_seed)));
            agent.begin_episode(lane);
        }
        let eval_seeds = seeds
            .iter()
            .map(|&seed| {
                let mut rng = stream(seed, "env/eval");
                (0..config.eval_episodes)
                    .map(|_| rng.random::<u64>())
                    .collect()
            })
            .collect();
        Ok(Self {
            eval_envs: vec![env; seeds.len()],
            next_obs: vec![0.0; obs_dim],
            actions: vec![0; seeds.len()],
            evals: vec![Vec::new(); seeds.len()],
            config,
            agent,
            envs,
            obs_dim,
            obs,
            env_step: 0,
            eval_seeds,
        })
    }

    /// Continues a run from a checkpointed state. `agent` must be built from the same config.
    pub fn resume(
        config: TrainConfig,
        mut agent: Box<dyn Agent>,
        state: TrainerState<E>,
    ) -> Result<Self, RobustError> {
        config.validate()?;
        let lanes = state.envs.len();
        check_lanes(agent.as_ref(), lanes)?;
        let obs_dim = state.envs[0].observation_dim();
        if state.obs.len() != lanes * obs_dim || state.evals.len() != lanes {
            return Err(RobustError::Checkpoint(
                "lane count or observation size differs".into(),
            ));
        }
        agent.restore(state.agent)?;
        Ok(Self {
            eval_envs: state.envs.clone(),
            next_obs: vec![0.0; obs_dim],
            actions: vec![0; lanes],
            config,
            agent,
            envs: state.envs,
            obs_dim,
            obs: state.obs,
            env_step: state.env_step,
            evals: state.evals,
            eval_seeds: state.eval_seeds,
        })
    }

    pub fn env_step(&self) -> u64 {
        self.env_step
    }

    pub fn evals(&self) -> &[Vec<EvalRecord>] {
        &self.evals
    }

    pub fn agent(&self) -> &dyn Agent {
        self.agent.as_ref()
    }

    /// Runs until `config.env_steps`, reporting through `on_event`.
    pub fn run(
        &mut self,
        on_event: &mut dyn FnMut(Event<'_, E>) -> Result<(), String>,
    ) -> Result<(), RobustError> {
        let report = |r: Result<(), String>| r.map_err(RobustError::Observer);
        while self.env_step < self.config.env_steps {
            self.train_step()?;
            if self.env_step % 100 == 0 {
                report(on_event(Event::Progress {
                    env_step: self.env_step,
                }))?;
            }
            if self.env_step % self.config.eval_every == 0 {
                self.evaluate()?;
                report(on_event(Event::Eval { evals: &self.evals }))?;
            }
            let every = self.config.checkpoint_every;
            if every > 0 && self.env_step % every == 0 && self.env_step < self.config.env_steps {
                let state = self.state()?;
                report(on_event(Event::Checkpoint(&state)))?;
            }
        }
        Ok(())
    }

    /// One env step of every lane.
    fn train_step(&mut self) -> Result<(), RobustError> {
        self.agent.act(&self.obs, &mut self.actions)?;
        let d = self.obs_dim;
        for (lane, env) in self.envs.iter_mut().enumerate() {
            let step = env.step(self.actions[lane])?;
            self.next_obs.copy_from_slice(step.observation);
            let terminal =
                step.terminated || (step.truncated && !self.config.bootstrap_on_truncation);
            let done = step.done();
            let obs = &mut self.obs[lane * d..(lane + 1) * d];
            let transition = Transition {
                obs,
                action: self.actions[lane],
                reward: step.reward as f32,
                next_obs: &self.next_obs,
                terminal,
            };
            self.agent.remember(lane, &transition);
            if done {
                obs.copy_from_slice(env.reset(None));
                self.agent.begin_episode(lane);
            } else {
                obs.copy_from_slice(&self.next_obs);
            }
        }
        self.agent.end_env_step()?;
        self.env_step += 1;
        Ok(())
    }

    /// Greedy test episodes on separate env copies; every lane plays its episodes together.
    fn evaluate(&mut self) -> Result<(), RobustError> {
        let lanes = self.envs.len();
        let d = self.obs_dim;
        let grad_step = self.agent.counters().grad_steps;
        let mut returns = vec![vec![0.0; self.config.eval_episodes]; lanes];
        let mut obs = vec![0.0; lanes * d];
        let mut actions = vec![0; lanes];
        for episode in 0..self.config.eval_episodes {
            let mut running = vec![true; lanes];
            for (lane, env) in self.eval_envs.iter_mut().enumerate() {
                obs[lane * d..(lane + 1) * d]
                    .copy_from_slice(env.reset(Some(self.eval_seeds[lane][episode])));
            }
            while running.iter().any(|&r| r) {
                self.agent.act_greedy(&obs, &mut actions)?;
                for (lane, env) in self.eval_envs.iter_mut().enumerate() {
                    if !running[lane] {
                        continue;
                    }
                    let step = env.step(actions[lane])?;
                    returns[lane][episode] += step.reward;
                    obs[lane * d..(lane + 1) * d].copy_from_slice(step.observation);
                    running[lane] = !step.done();
                }
            }
        }
        for (lane, returns) in returns.into_iter().enumerate() {
            self.evals[lane].push(EvalRecord {
                env_step: self.env_step,
                grad_step,
                returns,
            });
        }
        Ok(())
    }

    /// A resumable copy of the loop's state.
    pub fn state(&self) -> Result<TrainerState<E>, RobustError> {
        Ok(TrainerState {
            env_step: self.env_step,
            envs: self.envs.clone(),
            obs: self.obs.clone(),
            agent: self.agent.snapshot()?,
            evals: self.evals.clone(),
            eval_seeds: self.eval_seeds.clone(),
        })
    }
}

fn check_lanes(agent: &dyn Agent, lanes: usize) -> Result<(), RobustError> {
    if lanes == 0 || agent.lanes() != lanes {
        return Err(RobustError::LaneMismatch {
            agent: agent.lanes(),
            run: lanes,
        });
    }
    Ok(())
}
