//! What a run does after training, before its results are written: with a `[robust]`
//! section, a fresh attacker trained against the final protagonist and the attack test of
//! paper Fig. 1; then the environment's own test of the final protagonist ([`RunEnv`]: on
//! DBS, the Fig. 3 time lines, unattacked and under the trained attacker).

use real_agent::{Agent, AgentConfig, BackendKind, build_agent};
use real_env::{DbsEnv, Env, NChain};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::attack::{Attacker, TestOutcome, test_protagonist, train_attacker};
use crate::rollout::agent_seeds;
use crate::timeline::{Stimulation, TimelineReport, TimelineSpec, TimelineStep, dbs_timelines};
use crate::{RobustConfig, RobustError};

/// What the tests after training need besides the protagonist and the env.
pub struct FinalTestSetup<'a> {
    /// The run's `[robust]` section; `None`: no attack test.
    pub robust: Option<&'a RobustConfig>,
    /// The attacker's strategy (the run's `[adversary]`, else its `[agent]`).
    pub adversary: &'a AgentConfig,
    pub backend: BackendKind,
    pub bootstrap_on_truncation: bool,
    /// The DBS time lines (`[timeline]`).
    pub timeline: TimelineSpec,
}

/// One lane's time lines of one test: its report and its steps, per episode.
pub struct LaneTimelines {
    pub report: TimelineReport,
    pub steps: Vec<Vec<TimelineStep>>,
}

/// The results of the tests after training.
pub struct FinalTests {
    /// The attacker trained against the final protagonist (attack tests with a budget).
    pub attacker: Option<Box<dyn Agent>>,
    /// Per lane, the attack test's outcome under each attacker (empty without `[robust]`).
    pub attack: Vec<Vec<TestOutcome>>,
    /// Per lane, the env's own tests (see [`RunEnv::final_test`]).
    pub env_tests: Vec<Vec<LaneTimelines>>,
}

/// Trains the attacker (if the attack test has a budget), runs the attack test, then the env's
/// own test; `on_attack_progress` gets the attacker's env steps every 100 steps.
pub fn final_tests<E: RunEnv>(
    setup: &FinalTestSetup,
    protagonist: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    on_attack_progress: &mut dyn FnMut(u64),
) -> Result<FinalTests, RobustError> {
    let Some(robust) = setup.robust else {
        let env_tests = env.final_test(&setup.timeline, 0.0, protagonist, None, seeds)?;
        return Ok(FinalTests {
            attacker: None,
            attack: Vec::new(),
            env_tests,
        });
    };
    let mut attacker = train_fresh_attacker(
        setup,
        protagonist,
        env,
        seeds,
        robust.attack_train_p(),
        robust.attack_env_steps,
        on_attack_progress,
    )?;
    let attack = attack_outcomes(
        protagonist,
        attacker.as_deref_mut(),
        env,
        seeds,
        robust.p,
        robust.test_episodes,
    )?;
    let env_tests = env.final_test(
        &setup.timeline,
        robust.p,
        protagonist,
        attacker.as_deref_mut(),
        seeds,
    )?;
    Ok(FinalTests {
        attacker,
        attack,
        env_tests,
    })
}

/// A fresh attacker (`setup.adversary`, seeds [`agent_seeds`]`(seeds, "attack")`) trained
/// against the frozen `protagonist` for `env_steps` per seed at probability `p`; `None` if
/// the budget is 0.
pub fn train_fresh_attacker<E: Env + Clone>(
    setup: &FinalTestSetup,
    protagonist: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    p: f64,
    env_steps: u64,
    on_progress: &mut dyn FnMut(u64),
) -> Result<Option<Box<dyn Agent>>, RobustError> {
    if env_steps == 0 {
        return Ok(None);
    }
    let mut attacker = build_agent(
        setup.adversary,
        env.observation_dim(),
        env.n_actions(),
        &agent_seeds(seeds, "attack"),
        setup.backend,
    )?;
    train_attacker(
        protagonist,
        attacker.as_mut(),
        env,
        seeds,
        p,
        env_steps,
        setup.bootstrap_on_truncation,
        on_progress,
    )?;
    Ok(Some(attacker))
}

/// The protagonist's test under no adversary, a random one and (if given) the trained one:
/// per lane, one outcome per attacker.
pub fn attack_outcomes<E: Env + Clone>(
    protagonist: &mut dyn Agent,
    mut trained: Option<&mut (dyn Agent + 'static)>,
    env: &E,
    seeds: &[u64],
    p: f64,
    episodes: usize,
) -> Result<Vec<Vec<TestOutcome>>, RobustError> {
    let mut per_lane = vec![Vec::new(); seeds.len()];
    let mut attackers = vec![Attacker::None, Attacker::Random];
    if trained.is_some() {
        attackers.push(Attacker::Trained);
    }
    for attacker in attackers {
        let outcomes = test_protagonist(
            protagonist,
            attacker,
            trained.as_deref_mut(),
            env,
            seeds,
            p,
            episodes,
        )?;
        for (lane, outcome) in outcomes.into_iter().enumerate() {
            per_lane[lane].push(outcome);
        }
    }
    Ok(per_lane)
}

/// An environment a run can train on, with the test it adds after training.
pub trait RunEnv: Env + Clone + Serialize + DeserializeOwned {
    /// Per lane, the env's own tests of the final protagonist, unattacked and (given an
    /// `attacker`) attacked with probability `p`; none by default.
    fn final_test(
        &self,
        _timeline: &TimelineSpec,
        _p: f64,
        _protagonist: &mut dyn Agent,
        _attacker: Option<&mut (dyn Agent + 'static)>,
        _seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>, RobustError> {
        Ok(Vec::new())
    }
}

impl RunEnv for NChain {}

/// DBS: the Fig. 3 time lines of the final controller, unattacked and, for a run with a
/// trained attacker, under it at `p`.
impl RunEnv for DbsEnv {
    fn final_test(
        &self,
        timeline: &TimelineSpec,
        p: f64,
        protagonist: &mut dyn Agent,
        mut attacker: Option<&mut (dyn Agent + 'static)>,
        seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>, RobustError> {
        let mut per_lane: Vec<Vec<LaneTimelines>> = (0..seeds.len()).map(|_| Vec::new()).collect();
        let mut tests = vec![Attacker::None];
        if attacker.is_some() {
            tests.push(Attacker::Trained);
        }
        for who in tests {
            let timelines = dbs_timelines(
                Stimulation::Controller(&mut *protagonist),
                who,
                attacker.as_deref_mut(),
                self,
                seeds,
                timeline,
                p,
            )?;
            for (lane, steps) in timelines.into_iter().enumerate() {
                let report = TimelineReport::new(
                    "agent",
                    who,
                    who.name(),
                    p,
                    &seeds[lane..=lane],
                    std::slice::from_ref(&steps),
                    timeline,
                    self.config().ei_window_ms,
                );
                per_lane[lane].push(LaneTimelines { report, steps });
            }
        }
        Ok(per_lane)
    }
}
