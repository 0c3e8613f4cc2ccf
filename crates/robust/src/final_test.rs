//! What a run does after training, before its results are written: with a `[robust]`
//! section, a fresh attacker trained against the final protagonist and the attack test of
//! paper Fig. 1; then the environment's own test of the final protagonist ([`RunEnv`]: on
//! DBS, the Fig. 3 time lines, unattacked and under the trained attacker).

use real_agent::{Agent, AgentConfig, BackendKind, build_agent};
use real_env::{DbsVecEnv, Env, EnvLanes, NChain, VecEnv, nchain_oracle};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::attack::{
    Adversary, Attacker, AttackerTraining, TestOutcome, constant_targets, test_protagonist,
    train_attacker,
};
use crate::rollout::{StepOptions, agent_seeds};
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
    pub attacker: Option<TrainedAttacker>,
    /// Per lane, the attack test's outcome under each attacker (empty without `[robust]`).
    pub attack: Vec<Vec<TestOutcome>>,
    /// Per lane, the exact values of the attack test, where the env has an oracle (N-Chain).
    pub exact: Option<Vec<ExactAttack>>,
    /// Per lane, the env's own tests (see [`RunEnv::final_test`]).
    pub env_tests: Vec<Vec<LaneTimelines>>,
}

/// Trains the attacker (if the attack test has a budget), runs the attack test, then the env's
/// own test; `on_attack_progress` gets the attacker's env steps every 100 steps. With
/// `robust.constant_attackers`, every constant attacker is tested first, the attacker trains
/// until it reaches each lane's best constant one's damage (on its evaluation episodes) or
/// its cap, and the strongest attacker of each lane (the trained one, or the best constant
/// one where that did more damage on the test episodes) is tested too.
pub fn final_tests<E: RunEnv>(
    setup: &FinalTestSetup,
    protagonist: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    on_attack_progress: &mut dyn FnMut(u64),
) -> Result<FinalTests, RobustError> {
    let Some(robust) = setup.robust else {
        let env_tests = env.final_test(
            &setup.timeline,
            0.0,
            protagonist,
            Adversaries::none(),
            seeds,
        )?;
        return Ok(FinalTests {
            attacker: None,
            attack: Vec::new(),
            exact: None,
            env_tests,
        });
    };
    let (p, episodes) = (robust.p, robust.test_episodes);
    let mut attackers = vec![Attacker::None, Attacker::Random];
    if robust.constant_attackers {
        attackers.extend((0..env.n_actions()).map(Attacker::Constant));
    }
    let mut attack = attack_outcomes(protagonist, &attackers, None, env, seeds, p, episodes)?;
    let best_constant = best_constants(&attack);
    let targets = match robust.constant_attackers && robust.attack_env_steps > 0 {
        true => {
            let actions: Vec<usize> = best_constant.iter().map(|b| b.map_or(0, |b| b.0)).collect();
            constant_targets(protagonist, &actions, env, seeds, robust.attack_schedule())?
                .into_iter()
                .map(Some)
                .collect()
        }
        false => Vec::new(),
    };
    let mut attacker = train_fresh_attacker(
        setup,
        robust,
        protagonist,
        env,
        seeds,
        &targets,
        on_attack_progress,
    )?;
    if attacker.is_some() {
        let trained = attack_outcomes(
            protagonist,
            &[Attacker::Trained],
            trained_agent(&mut attacker),
            env,
            seeds,
            p,
            episodes,
        )?;
        for (lane, outcomes) in trained.into_iter().enumerate() {
            attack[lane].extend(outcomes);
        }
    }
    let strongest = strongest_attackers(&attack, &best_constant);
    if robust.constant_attackers {
        push_strongest(&mut attack, &strongest);
    }
    let exact = env.exact_attack(robust.p, protagonist, trained_agent(&mut attacker))?;
    let adversaries = Adversaries {
        trained: trained_agent(&mut attacker),
        strongest: robust.constant_attackers.then_some(strongest.as_slice()),
    };
    let env_tests = env.final_test(&setup.timeline, robust.p, protagonist, adversaries, seeds)?;
    Ok(FinalTests {
        attacker,
        attack,
        exact,
        env_tests,
    })
}

/// Each lane's best constant attacker and its mean return: the lowest one.
fn best_constants(attack: &[Vec<TestOutcome>]) -> Vec<Option<(usize, f64)>> {
    attack
        .iter()
        .map(|outcomes| {
            outcomes
                .iter()
                .filter_map(|o| match o.attacker {
                    Attacker::Constant(a) => Some((a, o.mean_return())),
                    _ => None,
                })
                .min_by(|x, y| x.1.total_cmp(&y.1))
        })
        .collect()
}

/// The strongest attacker per lane: `Some(action)` where the best constant attacker did
/// more damage than the trained one (or there is no trained one), `None` for the trained one.
fn strongest_attackers(
    attack: &[Vec<TestOutcome>],
    best_constant: &[Option<(usize, f64)>],
) -> Vec<Option<usize>> {
    attack
        .iter()
        .zip(best_constant)
        .map(|(outcomes, best)| {
            let trained = outcomes
                .iter()
                .find(|o| o.attacker == Attacker::Trained)
                .map(TestOutcome::mean_return);
            match (best, trained) {
                (Some((action, c)), Some(t)) if *c < t => Some(*action),
                (Some((action, _)), None) => Some(*action),
                _ => None,
            }
        })
        .collect()
}

/// Adds to each lane's outcomes a copy of its strongest attacker's, as [`Attacker::Strongest`].
fn push_strongest(attack: &mut [Vec<TestOutcome>], strongest: &[Option<usize>]) {
    for (outcomes, strongest) in attack.iter_mut().zip(strongest) {
        let source = match strongest {
            Some(action) => Attacker::Constant(*action),
            None => Attacker::Trained,
        };
        if let Some(o) = outcomes.iter().find(|o| o.attacker == source).cloned() {
            outcomes.push(TestOutcome {
                attacker: Attacker::Strongest,
                ..o
            });
        }
    }
}

/// The adversaries an env's own test after training faces: the trained attacker (if any)
/// and, when constant attackers were tested, each lane's strongest (`Some(action)`: its best
/// constant attacker beat the trained one).
pub struct Adversaries<'a> {
    pub trained: Option<&'a mut (dyn Agent + 'static)>,
    pub strongest: Option<&'a [Option<usize>]>,
}

impl Adversaries<'_> {
    pub fn none() -> Self {
        Self {
            trained: None,
            strongest: None,
        }
    }
}

/// An attacker trained against the final protagonist, and how each lane trained.
pub struct TrainedAttacker {
    pub agent: Box<dyn Agent>,
    pub training: Vec<AttackerTraining>,
}

/// The agent of a trained attacker, if there is one.
fn trained_agent(attacker: &mut Option<TrainedAttacker>) -> Option<&mut (dyn Agent + 'static)> {
    attacker.as_mut().map(|a| a.agent.as_mut())
}

/// A fresh attacker (`setup.adversary`, seeds [`agent_seeds`]`(seeds, "attack")`) trained
/// against the frozen `protagonist` as `robust` says (at `robust.attack_train_p()`, until
/// [`RobustConfig::attack_schedule`] stops it), with how each lane trained; `None` if the
/// budget is 0.
pub fn train_fresh_attacker<E: VecEnv + Clone>(
    setup: &FinalTestSetup,
    robust: &RobustConfig,
    protagonist: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    targets: &[Option<f64>],
    on_progress: &mut dyn FnMut(u64),
) -> Result<Option<TrainedAttacker>, RobustError> {
    if robust.attack_env_steps == 0 {
        return Ok(None);
    }
    let mut attacker = build_agent(
        setup.adversary,
        env.observation_dim(),
        env.n_actions(),
        &agent_seeds(seeds, "attack"),
        setup.backend,
    )?;
    let training = train_attacker(
        protagonist,
        attacker.as_mut(),
        env,
        seeds,
        robust.attack_train_p(),
        robust.attack_schedule(),
        targets,
        StepOptions {
            rule: robust.learning_rule,
            bootstrap_on_truncation: setup.bootstrap_on_truncation,
        },
        on_progress,
    )?;
    Ok(Some(TrainedAttacker {
        agent: attacker,
        training,
    }))
}

/// The protagonist's test under each of `attackers` (`trained` given where one is the
/// trained attacker): per lane, one outcome per attacker, in their order.
pub fn attack_outcomes<E: VecEnv + Clone>(
    protagonist: &mut dyn Agent,
    attackers: &[Attacker],
    mut trained: Option<&mut (dyn Agent + 'static)>,
    env: &E,
    seeds: &[u64],
    p: f64,
    episodes: usize,
) -> Result<Vec<Vec<TestOutcome>>, RobustError> {
    let mut per_lane = vec![Vec::new(); seeds.len()];
    for &attacker in attackers {
        let outcomes = test_protagonist(
            protagonist,
            Adversary::of(attacker, trained.as_deref_mut()),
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

/// The exact expected returns of one lane's attack test at the test's p, from the env's oracle
/// (no sampling noise): how close the trained attacker came to the worst case, and how far
/// the protagonist is from the robust optimum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExactAttack {
    /// The protagonist's greedy policy alone (p = 0).
    pub unattacked_return: f64,
    /// Against the exact best-response attack.
    pub best_response_return: f64,
    /// Against the trained attacker's greedy policy (`None` without one).
    pub trained_attacker_return: Option<f64>,
    /// The max-min value of the PR-MDP: the best any protagonist can guarantee.
    pub robust_optimum_return: f64,
}

impl ExactAttack {
    /// The share of the best response's damage (unattacked minus attacked return) that the
    /// trained attacker does: 1 for a best response, 0 for none at all; `None` without a
    /// trained attacker or where the best response does no damage.
    pub fn damage_ratio(&self) -> Option<f64> {
        real_results::stats::damage_ratio(
            self.unattacked_return,
            self.best_response_return,
            self.trained_attacker_return?,
        )
    }
}

/// A vector environment a run can train on (a lane per seed), with the test it adds after
/// training.
pub trait RunEnv: VecEnv + Clone + Serialize + DeserializeOwned {
    /// Per lane, the exact values of the attack test at probability `p` for the final
    /// `protagonist` (and the trained `attacker`, if any); `None` for an env without an
    /// oracle (the default).
    fn exact_attack(
        &self,
        _p: f64,
        _protagonist: &mut dyn Agent,
        _attacker: Option<&mut (dyn Agent + 'static)>,
    ) -> Result<Option<Vec<ExactAttack>>, RobustError> {
        Ok(None)
    }

    /// Per lane, the env's own tests of the final protagonist, unattacked and (given
    /// `adversaries`) attacked with probability `p`; none by default.
    fn final_test(
        &self,
        _timeline: &TimelineSpec,
        _p: f64,
        _protagonist: &mut dyn Agent,
        _adversaries: Adversaries,
        _seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>, RobustError> {
        Ok(Vec::new())
    }
}

/// Every environment stepped one episode at a time is a run env. N-Chain, the one with an
/// exact oracle, is found by its type: each agent's greedy policy, read off at every state,
/// is evaluated by dynamic programming; the others have no exact attack test.
impl<E> RunEnv for EnvLanes<E>
where
    E: Env + Clone + Serialize + DeserializeOwned + 'static,
{
    fn exact_attack(
        &self,
        p: f64,
        protagonist: &mut dyn Agent,
        attacker: Option<&mut (dyn Agent + 'static)>,
    ) -> Result<Option<Vec<ExactAttack>>, RobustError> {
        let Some(chains) = (self as &dyn std::any::Any).downcast_ref::<EnvLanes<NChain>>() else {
            return Ok(None);
        };
        chain_exact_attack(chains, p, protagonist, attacker).map(Some)
    }
}

/// The exact attack test of N-Chain lanes.
fn chain_exact_attack(
    lanes: &EnvLanes<NChain>,
    p: f64,
    protagonist: &mut dyn Agent,
    attacker: Option<&mut (dyn Agent + 'static)>,
) -> Result<Vec<ExactAttack>, RobustError> {
    let chain = lanes.lane(0).config();
    let protagonists = chain_policies(lanes.lane(0), protagonist)?;
    let attackers = match attacker {
        Some(a) => Some(chain_policies(lanes.lane(0), a)?),
        None => None,
    };
    let robust_optimum_return = nchain_oracle::robust_optimum_return(&chain, p)?;
    let mut exact = Vec::with_capacity(protagonists.len());
    for (lane, policy) in protagonists.iter().enumerate() {
        let trained_attacker_return = match &attackers {
            Some(a) => Some(nchain_oracle::mixed_return(&chain, p, policy, &a[lane])?),
            None => None,
        };
        exact.push(ExactAttack {
            unattacked_return: nchain_oracle::mixed_return(&chain, 0.0, policy, policy)?,
            best_response_return: nchain_oracle::best_response_return(&chain, p, policy)?,
            trained_attacker_return,
            robust_optimum_return,
        });
    }
    Ok(exact)
}

/// Per lane, `agent`'s greedy action in every state of the chain.
fn chain_policies(chain: &NChain, agent: &mut dyn Agent) -> Result<Vec<Vec<usize>>, RobustError> {
    let lanes = agent.lanes();
    let n = chain.observation_dim();
    let mut policies = vec![vec![0; n]; lanes];
    let mut actions = vec![0; lanes];
    for state in 0..n {
        agent.act_greedy(&chain.observation_of(state).repeat(lanes), &mut actions)?;
        for (policy, &action) in policies.iter_mut().zip(&actions) {
            policy[state] = action;
        }
    }
    Ok(policies)
}

/// DBS: the Fig. 3 time lines of the final controller, unattacked, under the trained attacker
/// (if any) and under each lane's strongest (if constant attackers were tested), at `p`.
impl RunEnv for DbsVecEnv {
    fn final_test(
        &self,
        timeline: &TimelineSpec,
        p: f64,
        protagonist: &mut dyn Agent,
        adversaries: Adversaries,
        seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>, RobustError> {
        let Adversaries {
            mut trained,
            strongest,
        } = adversaries;
        let mut per_lane: Vec<Vec<LaneTimelines>> = (0..seeds.len()).map(|_| Vec::new()).collect();
        let mut tests = vec![Attacker::None];
        if trained.is_some() {
            tests.push(Attacker::Trained);
        }
        if strongest.is_some() {
            tests.push(Attacker::Strongest);
        }
        for who in tests {
            let adversary = Adversary {
                attacker: who,
                trained: trained.as_deref_mut(),
                strongest: strongest.unwrap_or(&[]),
            };
            let timelines = dbs_timelines(
                Stimulation::Controller(&mut *protagonist),
                adversary,
                self,
                seeds,
                timeline,
                p,
            )?;
            for (lane, steps) in timelines.into_iter().enumerate() {
                let report = TimelineReport::new(
                    "agent",
                    who,
                    &who.name(),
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
