//! Speed of the BGM: one second of simulated time (100 000 Euler steps) of networks of
//! n = 10 neurons per nucleus under 130 Hz DBS, alone and in batches of 10 and 16. Criterion
//! reports the time of the whole batch; divide by the batch size for the time per
//! network-second.
//!
//! The figures measured with it, and the targets they were measured against, are in
//! `docs/experiment-log.md`.

use criterion::{Criterion, criterion_group, criterion_main};
use real_env::bgm::{
    BatchedNetwork, Condition, DbsTrain, ExpKind, InitialState, LaneSetup, SmcPulses,
};

const N_NEURONS: usize = 10;
const SIM_MS: f64 = 1000.0;

/// Builds `n_lanes` Parkinsonian networks (seeds 0..) and runs them for one simulated second
/// under 130 Hz DBS.
fn run_one_second(n_lanes: usize) -> f64 {
    let lanes: Vec<LaneSetup> = (0..n_lanes as u64)
        .map(|seed| LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(seed, N_NEURONS),
            smc: SmcPulses::from_seed(seed, SIM_MS),
        })
        .collect();
    let mut network = BatchedNetwork::new(&lanes, ExpKind::Fast).unwrap();
    let mut trains = vec![DbsTrain::new(130.0).unwrap(); n_lanes];
    let mut dbs_current = vec![0.0; n_lanes];
    for sample in 1..=(SIM_MS * 100.0) as u64 {
        for (current, train) in dbs_current.iter_mut().zip(&mut trains) {
            *current = train.current_at(sample);
        }
        network.step(&dbs_current).unwrap();
    }
    network.potential(real_env::bgm::Nucleus::Thalamus, 0, 0)
}

fn bench_bgm(c: &mut Criterion) {
    let mut group = c.benchmark_group("bgm");
    group.sample_size(10);
    group.bench_function("one_network_1s", |b| b.iter(|| run_one_second(1)));
    group.bench_function("batch_of_10_1s", |b| b.iter(|| run_one_second(10)));
    group.bench_function("batch_of_16_1s", |b| b.iter(|| run_one_second(16)));
    group.finish();
}

criterion_group!(benches, bench_bgm);
criterion_main!(benches);
