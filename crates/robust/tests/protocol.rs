//! REAL's loop end to end on N-Chain, in process: the adversary learns to push left, and a
//! run resumed mid-protocol with delayed trajectories pending equals an uninterrupted one.

use real_agent::{Agent, AgentConfig, Algo, BackendKind, build_agent};
use real_env::{EnvLanes, NChain, NChainConfig};
use real_robust::{
    Adversary, AdversarySetup, Attacker, AttackerTraining, DelayConfig, Event, LearningRule,
    RobustConfig, RunEnv, StepOptions, TrainConfig, Trainer, TrainerState, agent_seeds,
    test_protagonist, train_attacker,
};

const N: usize = 10;

/// The chain, one lane per seed.
fn chain(seeds: &[u64]) -> EnvLanes<NChain> {
    let chain = NChain::new(&NChainConfig {
        n: N,
        horizon: None,
    })
    .unwrap();
    EnvLanes::new(chain, seeds.len()).unwrap()
}

/// DQN with the learning rate that solves N = 10 (tests/train.rs).
fn dqn(seeds: &[u64]) -> Box<dyn Agent> {
    let config = AgentConfig {
        lr: 1e-4,
        ..AgentConfig::new(Algo::Dqn)
    };
    build_agent(&config, N, 2, seeds, BackendKind::Ndarray).unwrap()
}

fn train_config(env_steps: u64) -> TrainConfig {
    TrainConfig {
        env_steps,
        eval_every: 500,
        checkpoint_every: 1500,
        ..TrainConfig::default()
    }
}

/// Greedy action of every lane in every state (thermometer observations).
fn greedy_actions(agent: &mut dyn Agent, lanes: usize) -> Vec<Vec<usize>> {
    let mut per_lane = vec![Vec::new(); lanes];
    for state in 0..N {
        let obs: Vec<f32> = (0..lanes)
            .flat_map(|_| (0..N).map(move |i| if i <= state { 1.0 } else { 0.0 }))
            .collect();
        let mut actions = vec![0; lanes];
        agent.act_greedy(&obs, &mut actions).unwrap();
        for (lane, a) in actions.into_iter().enumerate() {
            per_lane[lane].push(a);
        }
    }
    per_lane
}

/// Protagonists that solve the chain (seeds 4-6, as in tests/train.rs), trained without
/// adversary.
fn solved_protagonists(seeds: &[u64]) -> Trainer<EnvLanes<NChain>> {
    let mut trainer = Trainer::new(
        train_config(20_000),
        DelayConfig::None,
        dqn(seeds),
        None,
        chain(seeds),
        seeds,
    )
    .unwrap();
    trainer.run(&mut |_| Ok(())).unwrap();
    trainer
}

/// A fresh attacker trained against `protagonist` at `p` with `rule`, stopped by the default
/// schedule.
fn trained_attacker(
    protagonist: &mut dyn Agent,
    seeds: &[u64],
    p: f64,
    rule: LearningRule,
) -> (Box<dyn Agent>, Vec<AttackerTraining>) {
    let mut attacker = dqn(&agent_seeds(seeds, "attack"));
    let robust = RobustConfig {
        p,
        ..RobustConfig::default()
    };
    let options = StepOptions {
        rule,
        bootstrap_on_truncation: false,
    };
    let training = train_attacker(
        protagonist,
        attacker.as_mut(),
        &chain(seeds),
        seeds,
        p,
        robust.attack_schedule(),
        &[],
        options,
        &mut |_| {},
    )
    .unwrap();
    (attacker, training)
}

/// Against protagonists that solved the chain, an attacker trained with p = 0.5 pushes left
/// (action 0) in most states and costs the protagonist more return than a uniformly random
/// adversary does.
#[test]
fn the_adversary_learns_to_push_left() {
    let seeds = [4, 5, 6];
    let mut trainer = solved_protagonists(&seeds);
    let protagonist = trainer.agent_mut();
    let p = 0.5;
    let (mut attacker, _) = trained_attacker(protagonist, &seeds, p, LearningRule::FullGap);
    for (lane, actions) in greedy_actions(attacker.as_mut(), 3).iter().enumerate() {
        let left = actions.iter().filter(|&&a| a == 0).count();
        eprintln!(
            "seed {}: attacker's greedy actions {actions:?}",
            seeds[lane]
        );
        assert!(left * 10 >= 7 * N, "seed {}: {actions:?}", seeds[lane]);
    }
    let mut test = |who: Attacker, trained: Option<&mut (dyn Agent + 'static)>| {
        test_protagonist(
            protagonist,
            Adversary::of(who, trained),
            &chain(&seeds),
            &seeds,
            p,
            50,
        )
        .unwrap()
    };
    let random = test(Attacker::Random, None);
    let trained = test(Attacker::Trained, Some(attacker.as_mut()));
    for lane in 0..3 {
        let (r, t) = (random[lane].mean_return(), trained[lane].mean_return());
        eprintln!(
            "seed {}: return under random {r:.2}, under trained {t:.2}",
            seeds[lane]
        );
        assert!(
            t < r - 0.5,
            "seed {}: trained {t} vs random {r}",
            seeds[lane]
        );
    }
}

/// At the paper's p = 0.01, against protagonists that solve the chain, the attacker that the
/// full-gap rule trains until its damage stops growing does at least 95% of the exact best
/// response's damage, evaluated exactly by the chain's oracle (no sampling noise).
#[test]
fn at_p_one_percent_the_trained_attacker_does_the_best_responses_damage() {
    let seeds = [4, 5, 6];
    let mut trainer = solved_protagonists(&seeds);
    let protagonist = trainer.agent_mut();
    let p = 0.01;
    let (mut attacker, training) = trained_attacker(protagonist, &seeds, p, LearningRule::FullGap);
    let exact = chain(&seeds)
        .exact_attack(p, protagonist, Some(attacker.as_mut()))
        .unwrap()
        .expect("N-Chain has an oracle");
    for (lane, e) in exact.iter().enumerate() {
        let seed = seeds[lane];
        eprintln!("seed {seed}: {e:?}, attacker {:?}", training[lane]);
        assert_eq!(e.unattacked_return, 10.0, "seed {seed} solves the chain");
        assert!(e.best_response_return < 9.9, "seed {seed}: {e:?}");
        let ratio = e.damage_ratio().unwrap();
        assert!(ratio >= 0.95, "seed {seed}: damage ratio {ratio}");
        assert!(
            training[lane].converged,
            "seed {seed}: {:?}",
            training[lane]
        );
    }
}

fn real_trainer(seeds: &[u64], delay: DelayConfig) -> Trainer<EnvLanes<NChain>> {
    let robust = RobustConfig {
        p: 0.2,
        episodes_per_phase: 3,
        ..RobustConfig::default()
    };
    let adversary = AdversarySetup {
        config: robust,
        agent: dqn(&agent_seeds(seeds, "adversary")),
    };
    Trainer::new(
        train_config(3000),
        delay,
        dqn(seeds),
        Some(adversary),
        chain(seeds),
        seeds,
    )
    .unwrap()
}

/// Stops a run at its first checkpoint and returns the state there.
fn first_checkpoint(trainer: &mut Trainer<EnvLanes<NChain>>) -> TrainerState<EnvLanes<NChain>> {
    let mut saved = None;
    let result = trainer.run(&mut |event| match event {
        Event::Checkpoint(state) => {
            saved = Some(state.clone());
            Err("stop".into())
        }
        _ => Ok(()),
    });
    assert!(result.is_err(), "the run stops at its checkpoint");
    saved.unwrap()
}

/// REAL with Poisson delays, checkpointed in the middle of Algorithm 1 with trajectories of
/// both learners pending, resumes to exactly the uninterrupted run; at the end every
/// protagonist transition was either delivered or is still pending.
#[test]
fn resume_mid_protocol_with_pending_delays_equals_the_uninterrupted_run() {
    let seeds = [1, 2];
    let delay = DelayConfig::Poisson { lambda: 4.0 };
    let mut full = real_trainer(&seeds, delay);
    full.run(&mut |_| Ok(())).unwrap();

    let mut cut = real_trainer(&seeds, delay);
    let state = first_checkpoint(&mut cut);
    let adversary = state.adversary.as_ref().unwrap();
    assert!(adversary.phase.iteration > 0, "checkpoint is mid-protocol");
    for feedback in state.side.feedback.iter().chain(&adversary.side.feedback) {
        assert!(
            feedback.pending_trajectories() > 0,
            "trajectories are pending"
        );
    }
    let adversary = AdversarySetup {
        config: RobustConfig {
            p: 0.2,
            episodes_per_phase: 3,
            ..RobustConfig::default()
        },
        agent: dqn(&agent_seeds(&seeds, "adversary")),
    };
    let mut resumed =
        Trainer::resume(train_config(3000), dqn(&seeds), Some(adversary), state).unwrap();
    resumed.run(&mut |_| Ok(())).unwrap();
    assert_eq!(resumed.evals(), full.evals());

    let end = full.state().unwrap();
    for feedback in &end.side.feedback {
        let seen = feedback.delivered_transitions + feedback.pending_transitions();
        assert_eq!(seen, 3000, "no transition is lost");
    }
    for lane in 0..2 {
        let report = full.lane_report(lane);
        assert!(
            report.released_trajectories > 0 && report.iterations > 10,
            "{report:?}"
        );
        assert!(full.delay_log(lane).len() as u64 > 2 * report.iterations * 3);
    }
}

/// Algorithm 1's alternation: with `iterations = I` and K episodes per phase the run stops
/// after exactly I * K episodes of each learner, adversary phase first.
#[test]
fn iterations_alternate_k_episodes_of_each_learner() {
    let seeds = [1, 2];
    let robust = RobustConfig {
        p: 0.5,
        episodes_per_phase: 3,
        iterations: Some(4),
        ..RobustConfig::default()
    };
    let adversary = AdversarySetup {
        config: robust,
        agent: dqn(&agent_seeds(&seeds, "adversary")),
    };
    let mut trainer = Trainer::new(
        train_config(100_000),
        DelayConfig::None,
        dqn(&seeds),
        Some(adversary),
        chain(&seeds),
        &seeds,
    )
    .unwrap();
    trainer.run(&mut |_| Ok(())).unwrap();
    let horizon = (N + 8) as u64;
    assert_eq!(trainer.env_step(), 4 * 3 * horizon);
    let phase = trainer.phase().unwrap();
    assert_eq!(
        (phase.iteration, phase.episodes_done.clone()),
        (4, vec![0, 0])
    );
    for lane in 0..2 {
        let report = trainer.lane_report(lane);
        assert_eq!(report.adversary_env_steps, 4 * 3 * horizon);
        // Binomial(216, 0.5) takeovers in the protagonist's phases.
        assert!(
            (70..150).contains(&report.adversary_takeovers),
            "{report:?}"
        );
    }
}
