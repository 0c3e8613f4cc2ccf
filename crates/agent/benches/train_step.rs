//! Cost of one gradient step and of one action, for the N-Chain network (N = 25, 32-32 MLP,
//! batch 32), on every built backend (`--features flex` adds flex), for one lane and for ten lanes sharing one stack.
//!
//! Expected on the 2-core CI machine: a single-lane Adam SGLD step well under 100 us; ten
//! lanes at a few times the single-lane cost, not ten times; Bootstrapped DQN's ten heads and
//! PHE's four copies at well under ten and four times a DQN step (they are batched ops).

use criterion::{Criterion, criterion_group, criterion_main};
use real_agent::{AgentConfig, Algo, BackendKind, Transition, build_agent, flush_denormals};

const N: usize = 25;

fn filled_agent(algo: Algo, lanes: usize, backend: BackendKind) -> Box<dyn real_agent::Agent> {
    let mut config = AgentConfig::new(algo);
    config.random_steps = 0;
    config.learning_starts = 64;
    config.train_every = 1;
    config.grad_steps = Some(1);
    let seeds: Vec<u64> = (1..=lanes as u64).collect();
    let mut agent = build_agent(&config, N, 2, &seeds, backend).unwrap();
    let mut obs = vec![0.0; N];
    for step in 0..64 {
        let state = step % N;
        obs.iter_mut()
            .enumerate()
            .for_each(|(i, x)| *x = if i <= state { 1.0 } else { 0.0 });
        for lane in 0..lanes {
            let t = Transition {
                obs: &obs,
                action: step % 2,
                reward: 0.0,
                next_obs: &obs,
                terminal: false,
                next_action: None,
            };
            agent.remember(lane, &t);
        }
        agent.end_env_step().unwrap();
    }
    agent
}

fn bench(c: &mut Criterion) {
    flush_denormals();
    for &backend in BackendKind::BUILT {
        let cases = [
            (Algo::Lmcdqn, 1),
            (Algo::Dqn, 1),
            (Algo::Lmcdqn, 10),
            (Algo::Bootstrapped, 1),
            (Algo::Noisynet, 1),
            (Algo::Phe, 1),
        ];
        for (algo, lanes) in cases {
            let mut agent = filled_agent(algo, lanes, backend);
            let name = format!("grad_step/{backend:?}/{}/lanes{lanes}", algo.name());
            c.bench_function(&name, |b| b.iter(|| agent.end_env_step().unwrap()));
            let obs = vec![1.0; N * lanes];
            let mut actions = vec![0; lanes];
            let name = format!("act/{backend:?}/{}/lanes{lanes}", algo.name());
            c.bench_function(&name, |b| {
                b.iter(|| agent.act_greedy(&obs, &mut actions).unwrap())
            });
        }
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
