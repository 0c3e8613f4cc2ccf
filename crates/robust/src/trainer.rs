//! The training loop for `lanes` independent runs in lockstep: the standard loop, or REAL's
//! alternation between adversary and protagonist phases (paper Algorithm 1).

use rand::RngExt;
use real_agent::rng::stream;
use real_agent::{Agent, AgentSnapshot};
use real_env::{Actor, PrMdp, VecEnv};
use serde::{Deserialize, Serialize};

use crate::delay::{DelayRecord, DelayedFeedback};
use crate::rollout::{
    LearningRule, Opponent, Scratch, Side, SideStreams, StepOptions, TrainingEpisode,
    learning_step, play_episodes,
};
use crate::{DelayConfig, RobustConfig, RobustError, TrainConfig};

const PROTAGONIST_STREAMS: SideStreams = SideStreams {
    env: "env/train",
    coin: "prmdp/protagonist-phase",
    delay: "delay/protagonist",
};
const ADVERSARY_STREAMS: SideStreams = SideStreams {
    env: "env/adversary-phase",
    coin: "prmdp/adversary-phase",
    delay: "delay/adversary",
};

/// One evaluation of one lane.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    pub env_step: u64,
    pub grad_step: u64,
    /// Undiscounted return of each test episode.
    pub returns: Vec<f64>,
    /// The env's metrics ([`real_env::VecEnv::metric_names`]) as means over every step of
    /// the test episodes, in the env's order.
    pub metrics: Vec<f64>,
}

impl EvalRecord {
    pub fn mean_return(&self) -> f64 {
        real_results::stats::mean(&self.returns)
    }
}

/// What the loop reports as it goes.
#[derive(Debug)]
pub enum Event<'a, E> {
    /// Every 100 protagonist env steps, for progress display.
    Progress { env_step: u64 },
    /// An evaluation finished; `evals[lane]` holds every record so far.
    Eval { evals: &'a [Vec<EvalRecord>] },
    /// A checkpoint is due: persist this state to resume later.
    Checkpoint(&'a TrainerState<E>),
}

/// The adversary of REAL training and its settings.
pub struct AdversarySetup {
    pub config: RobustConfig,
    /// Built with [`crate::agent_seeds`]`(seeds, "adversary")`.
    pub agent: Box<dyn Agent>,
}

/// Where Algorithm 1 stands. Phases are aligned across lanes: a phase ends when every lane
/// has finished its K episodes; a lane that finishes first sits out the remaining steps (with
/// fixed-length episodes, as on N-Chain, no lane ever waits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Phase {
    /// Iterations completed.
    pub iteration: u64,
    /// Who learns in this phase.
    pub learner: Actor,
    /// Per lane: episodes finished in this phase.
    pub episodes_done: Vec<u64>,
}

/// Everything needed to resume a run exactly, also in the middle of Algorithm 1.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainerState<E> {
    pub agent: AgentSnapshot,
    pub side: Side<E>,
    pub adversary: Option<AdversaryState<E>>,
    pub evals: Vec<Vec<EvalRecord>>,
    /// Seeds of the evaluation episodes (the same set at every evaluation point).
    pub eval_seeds: Vec<Vec<u64>>,
}

impl<E: VecEnv> TrainerState<E> {
    /// The training environment, as it is (for its sizes).
    pub fn env(&self) -> &E {
        self.side.env.inner()
    }
}

/// The adversary's part of a [`TrainerState`].
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct AdversaryState<E> {
    pub agent: AgentSnapshot,
    pub side: Side<E>,
    pub phase: Phase,
}

struct Adversarial<E> {
    config: RobustConfig,
    agent: Box<dyn Agent>,
    side: Side<E>,
    phase: Phase,
}

/// What a lane's run did besides its evaluations, for the summary.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LaneReport {
    /// Algorithm 1 iterations completed (0 for standard training).
    pub iterations: u64,
    /// Env steps of the adversary phases.
    pub adversary_env_steps: u64,
    /// Protagonist-phase steps at which the adversary's action was executed.
    pub adversary_takeovers: u64,
    /// Trajectories held back by delayed feedback and released, over both learners.
    pub released_trajectories: u64,
    /// Trajectories still held back at the end (both learners): delays never drop one.
    pub pending_trajectories: usize,
}

/// The training loop: act, step, remember, train; evaluate and checkpoint on schedule. With
/// an adversary, it alternates K-episode phases as Algorithm 1 does, starting with the
/// adversary's; the protagonist's budget (`train.env_steps`), evaluation and checkpoint
/// cadence count protagonist steps only, so with p = 0 its run is the standard one.
pub struct Trainer<E> {
    config: TrainConfig,
    agent: Box<dyn Agent>,
    side: Side<E>,
    adversary: Option<Adversarial<E>>,
    eval_env: PrMdp<E>,
    scratch: Scratch,
    evals: Vec<Vec<EvalRecord>>,
    eval_seeds: Vec<Vec<u64>>,
}

impl<E: VecEnv + Clone + Serialize> Trainer<E> {
    /// A fresh run on `env`, which has a lane per seed: lane `k` uses `seeds[k]` for its env,
    /// coin and delay streams (the agents have their own).
    pub fn new(
        config: TrainConfig,
        delay: DelayConfig,
        mut agent: Box<dyn Agent>,
        adversary: Option<AdversarySetup>,
        env: E,
        seeds: &[u64],
    ) -> Result<Self, RobustError> {
        config.validate()?;
        delay.validate()?;
        check_lanes(agent.as_ref(), seeds.len())?;
        if env.lanes() != seeds.len() {
            return Err(RobustError::EnvLaneMismatch {
                env: env.lanes(),
                run: seeds.len(),
            });
        }
        let p = adversary.as_ref().map_or(0.0, |a| a.config.p);
        let side = Side::new(&env, seeds, p, delay, PROTAGONIST_STREAMS, agent.as_mut())?;
        let adversary = match adversary {
            Some(AdversarySetup {
                config: robust,
                agent: mut adversary_agent,
            }) => {
                robust.validate()?;
                check_lanes(adversary_agent.as_ref(), seeds.len())?;
                let side = Side::new(
                    &env,
                    seeds,
                    robust.p,
                    delay,
                    ADVERSARY_STREAMS,
                    adversary_agent.as_mut(),
                )?;
                Some(Adversarial {
                    config: robust,
                    agent: adversary_agent,
                    side,
                    phase: Phase {
                        iteration: 0,
                        learner: Actor::Adversary,
                        episodes_done: vec![0; seeds.len()],
                    },
                })
            }
            None => None,
        };
        let eval_seeds = seeds
            .iter()
            .map(|&seed| {
                let mut rng = stream(seed, "env/eval");
                (0..config.eval_episodes)
                    .map(|_| rng.random::<u64>())
                    .collect()
            })
            .collect();
        let mut adversary = adversary;
        set_bootstraps(agent.as_mut(), adversary.as_mut());
        Ok(Self {
            eval_env: PrMdp::unattacked(env.clone()),
            scratch: Scratch::new(seeds.len(), env.observation_dim()),
            evals: vec![Vec::new(); seeds.len()],
            config,
            agent,
            side,
            adversary,
            eval_seeds,
        })
    }

    /// Continues a run from a checkpointed state. The agents must be built from the same
    /// config as the run's.
    pub fn resume(
        config: TrainConfig,
        mut agent: Box<dyn Agent>,
        adversary: Option<AdversarySetup>,
        state: TrainerState<E>,
    ) -> Result<Self, RobustError> {
        config.validate()?;
        let lanes = state.side.lanes();
        check_lanes(agent.as_ref(), lanes)?;
        let obs_dim = state.side.observation_dim();
        if state.side.obs.len() != lanes * obs_dim || state.evals.len() != lanes {
            return Err(RobustError::Checkpoint(
                "lane count or observation size differs".into(),
            ));
        }
        agent.restore(state.agent)?;
        let adversary = match (adversary, state.adversary) {
            (None, None) => None,
            (Some(setup), Some(saved)) => {
                let mut adversary_agent = setup.agent;
                check_lanes(adversary_agent.as_ref(), lanes)?;
                adversary_agent.restore(saved.agent)?;
                Some(Adversarial {
                    config: setup.config,
                    agent: adversary_agent,
                    side: saved.side,
                    phase: saved.phase,
                })
            }
            (Some(_), None) | (None, Some(_)) => {
                return Err(RobustError::Checkpoint(
                    "the config and the checkpoint disagree on adversarial training".into(),
                ));
            }
        };
        let mut adversary = adversary;
        set_bootstraps(agent.as_mut(), adversary.as_mut());
        Ok(Self {
            eval_env: PrMdp::unattacked(state.side.env.inner().clone()),
            scratch: Scratch::new(lanes, obs_dim),
            config,
            agent,
            side: state.side,
            adversary,
            evals: state.evals,
            eval_seeds: state.eval_seeds,
        })
    }

    /// How the learners make transitions.
    fn step_options(&self) -> StepOptions {
        StepOptions {
            rule: self
                .adversary
                .as_ref()
                .map_or(LearningRule::default(), |a| a.config.learning_rule),
            bootstrap_on_truncation: self.config.bootstrap_on_truncation,
        }
    }

    /// Protagonist env steps so far.
    pub fn env_step(&self) -> u64 {
        self.side.env_steps
    }

    /// The names of the metrics of every [`EvalRecord`], in order.
    pub fn metric_names(&self) -> &'static [&'static str] {
        self.eval_env.inner().metric_names()
    }

    pub fn evals(&self) -> &[Vec<EvalRecord>] {
        &self.evals
    }

    pub fn agent(&self) -> &dyn Agent {
        self.agent.as_ref()
    }

    /// The training environment (for building more of the same).
    pub fn env(&self) -> &E {
        self.side.env.inner()
    }

    /// The protagonist, for testing it after training.
    pub fn agent_mut(&mut self) -> &mut dyn Agent {
        self.agent.as_mut()
    }

    /// Where Algorithm 1 stands (`None` for standard training).
    pub fn phase(&self) -> Option<&Phase> {
        self.adversary.as_ref().map(|a| &a.phase)
    }

    /// Runs until the protagonist has taken `config.env_steps` steps (or, with
    /// `robust.iterations` set, until those iterations are done), reporting through
    /// `on_event`.
    pub fn run(
        &mut self,
        on_event: &mut dyn FnMut(Event<'_, E>) -> Result<(), String>,
    ) -> Result<(), RobustError> {
        let report = |r: Result<(), String>| r.map_err(RobustError::Observer);
        while self.side.env_steps < self.config.env_steps && !self.iterations_done() {
            if self.phase().is_some_and(|p| p.learner == Actor::Adversary) {
                self.adversary_step()?;
                continue;
            }
            self.protagonist_step()?;
            let env_step = self.side.env_steps;
            if env_step.is_multiple_of(100) {
                report(on_event(Event::Progress { env_step }))?;
            }
            if env_step.is_multiple_of(self.config.eval_every) {
                // No evaluation (nor checkpoint, below) of a diverged network is recorded.
                self.check_finite()?;
                self.evaluate()?;
                report(on_event(Event::Eval { evals: &self.evals }))?;
            }
            let every = self.config.checkpoint_every;
            if every > 0 && env_step.is_multiple_of(every) && env_step < self.config.env_steps {
                self.check_finite()?;
                let state = self.state()?;
                report(on_event(Event::Checkpoint(&state)))?;
            }
        }
        Ok(())
    }

    /// Errs with [`RobustError::Diverged`] if a parameter of either learner is not finite.
    pub fn check_finite(&self) -> Result<(), RobustError> {
        self.agent
            .check_finite()
            .map_err(|e| RobustError::from_agent(e, Actor::Protagonist, self.side.env_steps))?;
        if let Some(a) = &self.adversary {
            a.agent
                .check_finite()
                .map_err(|e| RobustError::from_agent(e, Actor::Adversary, a.side.env_steps))?;
        }
        Ok(())
    }

    fn iterations_done(&self) -> bool {
        match &self.adversary {
            Some(a) => a.config.iterations.is_some_and(|i| a.phase.iteration >= i),
            None => false,
        }
    }

    /// One step of an adversary phase: the adversary learns, the protagonist is frozen.
    fn adversary_step(&mut self) -> Result<(), RobustError> {
        let options = self.step_options();
        let adversary = self.adversary.as_mut().expect("called in adversary phases");
        wait_for_phase(&adversary.phase, &adversary.config, &mut self.scratch);
        learning_step(
            &mut adversary.side,
            Actor::Adversary,
            adversary.agent.as_mut(),
            Some(self.agent.as_mut()),
            &mut self.scratch,
            options,
        )?;
        end_phase_step(&mut adversary.phase, &adversary.config, &self.scratch);
        Ok(())
    }

    /// One protagonist step: standard training, or a protagonist phase with the adversary
    /// frozen.
    fn protagonist_step(&mut self) -> Result<(), RobustError> {
        let options = self.step_options();
        let opponent: Option<&mut dyn Agent> = match &mut self.adversary {
            Some(adversary) => {
                wait_for_phase(&adversary.phase, &adversary.config, &mut self.scratch);
                Some(adversary.agent.as_mut())
            }
            None => None,
        };
        learning_step(
            &mut self.side,
            Actor::Protagonist,
            self.agent.as_mut(),
            opponent,
            &mut self.scratch,
            options,
        )?;
        if let Some(adversary) = &mut self.adversary {
            end_phase_step(&mut adversary.phase, &adversary.config, &self.scratch);
        }
        Ok(())
    }

    /// Greedy test episodes without adversary, on separate env copies.
    fn evaluate(&mut self) -> Result<(), RobustError> {
        let grad_step = self.agent.counters().grad_steps;
        let played = play_episodes(
            self.agent.as_mut(),
            &mut Opponent::None,
            &mut self.eval_env,
            &self.eval_seeds,
            self.config.eval_episodes,
        )?;
        for (lane, (returns, metrics)) in played.returns.into_iter().zip(played.metrics).enumerate()
        {
            self.evals[lane].push(EvalRecord {
                env_step: self.side.env_steps,
                grad_step,
                returns,
                metrics,
            });
        }
        Ok(())
    }

    /// A resumable copy of the loop's state.
    pub fn state(&self) -> Result<TrainerState<E>, RobustError> {
        let adversary = match &self.adversary {
            Some(a) => Some(AdversaryState {
                agent: a.agent.snapshot()?,
                side: a.side.clone(),
                phase: a.phase.clone(),
            }),
            None => None,
        };
        Ok(TrainerState {
            agent: self.agent.snapshot()?,
            side: self.side.clone(),
            adversary,
            evals: self.evals.clone(),
            eval_seeds: self.eval_seeds.clone(),
        })
    }

    /// What lane `lane` did besides its evaluations.
    pub fn lane_report(&self, lane: usize) -> LaneReport {
        let mut feedback: Vec<&DelayedFeedback> = vec![&self.side.feedback[lane]];
        if let Some(a) = &self.adversary {
            feedback.push(&a.side.feedback[lane]);
        }
        LaneReport {
            iterations: self.phase().map_or(0, |p| p.iteration),
            adversary_env_steps: self.adversary.as_ref().map_or(0, |a| a.side.env_steps),
            adversary_takeovers: self.side.adversary_actions[lane],
            released_trajectories: feedback.iter().map(|f| f.released_trajectories).sum(),
            pending_trajectories: feedback.iter().map(|f| f.pending_trajectories()).sum(),
        }
    }

    /// The protagonist's training episodes on lane `lane` so far.
    pub fn training_episodes(&self, lane: usize) -> &[TrainingEpisode] {
        &self.side.episodes[lane].ended
    }

    /// The realised delays of lane `lane`, per learner (empty without delayed feedback).
    pub fn delay_log(&self, lane: usize) -> Vec<(Actor, DelayRecord)> {
        let mut log: Vec<(Actor, DelayRecord)> = self.side.feedback[lane]
            .realised
            .iter()
            .map(|&r| (Actor::Protagonist, r))
            .collect();
        if let Some(a) = &self.adversary {
            log.extend(
                a.side.feedback[lane]
                    .realised
                    .iter()
                    .map(|&r| (Actor::Adversary, r)),
            );
        }
        log
    }
}

/// Marks the lanes that have finished this phase's K episodes as waiting.
fn wait_for_phase(phase: &Phase, config: &RobustConfig, scratch: &mut Scratch) {
    for (waiting, &done) in scratch.waiting.iter_mut().zip(&phase.episodes_done) {
        *waiting = done >= config.episodes_per_phase;
    }
}

/// Counts the episodes that ended at this step; once every lane has K, the other learner's
/// phase begins (an iteration ends with its protagonist phase).
fn end_phase_step(phase: &mut Phase, config: &RobustConfig, scratch: &Scratch) {
    for (done, &ended) in phase.episodes_done.iter_mut().zip(&scratch.ended) {
        *done += ended as u64;
    }
    if phase
        .episodes_done
        .iter()
        .all(|&done| done >= config.episodes_per_phase)
    {
        phase.episodes_done.fill(0);
        phase.learner = match phase.learner {
            Actor::Adversary => Actor::Protagonist,
            Actor::Protagonist => {
                phase.iteration += 1;
                Actor::Adversary
            }
        };
    }
}

/// Gives each learner the TD target of `robust.learning_rule` for its probability of acting
/// (the protagonist alone: the max target).
fn set_bootstraps(protagonist: &mut dyn Agent, adversary: Option<&mut Adversarial<impl VecEnv>>) {
    if let Some(a) = adversary {
        let rule = a.config.learning_rule;
        let p = a.config.p;
        protagonist.set_bootstrap(rule.bootstrap(Actor::Protagonist, p));
        a.agent.set_bootstrap(rule.bootstrap(Actor::Adversary, p));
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
