//! Speed of the DBS environment: one control step (100 ms of simulated time plus the P_beta
//! and EI read-outs), a reset (1000 ms of warm-up), and, for comparison, 100 ms of the bare
//! network, alone and per network in a batch of 16.
//!
//! Expected on the 2-core dev machine (measured with the machine shared, load 8):
//! `control_step` 17.6 ms against 15.6 ms for `network_100ms`, the read-outs themselves
//! taking 0.16 ms (1 %); `reset` 0.21 s (the 1000 ms warm-up), so an episode of 100 steps
//! costs about 2 s. `batch_of_16_100ms` (156 ms, 9.8 ms per network) is what a control step
//! would cost if the training loop stepped 16 lanes on one batched network: 1.6 times less.

use criterion::{Criterion, criterion_group, criterion_main};
use real_env::bgm::{
    BatchedNetwork, Condition, DbsTrain, ExpKind, InitialState, LaneSetup, SmcPulses,
};
use real_env::{DbsConfig, DbsEnv, Env};

/// 100 ms of `n_lanes` Parkinsonian networks under 130 Hz DBS, after building them.
fn bare_network_100ms(network: &mut BatchedNetwork, trains: &mut [DbsTrain]) {
    let mut dbs_current = vec![0.0; trains.len()];
    for _ in 0..10_000 {
        let sample = network.sample(0) + 1;
        for (current, train) in dbs_current.iter_mut().zip(trains.iter_mut()) {
            *current = train.current_at(sample);
        }
        network.step(&dbs_current).unwrap();
    }
}

fn network(n_lanes: usize) -> (BatchedNetwork, Vec<DbsTrain>) {
    let lanes: Vec<LaneSetup> = (0..n_lanes as u64)
        .map(|seed| LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(seed, 10),
            smc: SmcPulses::from_seed(seed, 1e6),
        })
        .collect();
    let network = BatchedNetwork::new(&lanes, ExpKind::Fast).unwrap();
    (network, vec![DbsTrain::new(130.0).unwrap(); n_lanes])
}

fn bench_dbs(c: &mut Criterion) {
    let mut group = c.benchmark_group("dbs");
    group.sample_size(10);
    // Long episodes, so that the measured steps never reach a reset.
    let config = DbsConfig {
        steps_per_episode: 100_000,
        ..DbsConfig::default()
    };
    let mut env = DbsEnv::new(&config, 1.0).unwrap();
    env.reset(Some(1)).unwrap();
    let mut action = 0;
    group.bench_function("control_step", |b| {
        b.iter(|| {
            action = (action + 5) % 12;
            env.step(action).unwrap().reward
        })
    });
    group.bench_function("reset", |b| b.iter(|| env.reset(None).unwrap()[0]));
    let (mut one, mut one_train) = network(1);
    group.bench_function("network_100ms", |b| {
        b.iter(|| bare_network_100ms(&mut one, &mut one_train))
    });
    let (mut batch, mut batch_trains) = network(16);
    group.bench_function("batch_of_16_100ms", |b| {
        b.iter(|| bare_network_100ms(&mut batch, &mut batch_trains))
    });
    group.finish();
}

criterion_group!(benches, bench_dbs);
criterion_main!(benches);
