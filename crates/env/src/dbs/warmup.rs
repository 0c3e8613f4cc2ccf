//! The warm-up of an episode's network: its seed, its cache key (which includes a fingerprint
//! of what the simulator computes) and the network after the unseen, unstimulated warm-up.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::config::{DbsConfig, Timing};
use super::reading::MeasuredNetwork;
use crate::EnvError;
use crate::bgm::{
    BatchedNetwork, Condition, DT_MS, DbsTrain, ExpKind, InitialState, LaneSetup, Nucleus,
    SmcPulses,
};

/// The seed of episode `episode_index` of the stream `stream_seed`: each episode draws its
/// network from its own ChaCha8 stream, so an episode is reproducible from these two numbers.
pub(super) fn episode_seed(stream_seed: u64, episode_index: u64) -> u64 {
    let mut rng = ChaCha8Rng::seed_from_u64(stream_seed);
    rng.set_stream(episode_index);
    rng.next_u64()
}

/// Bumped whenever the cached warm-ups' file format changes. A simulator that computes other
/// bits changes the keys by itself ([`simulator_fingerprint`]).
pub(super) const WARMUP_VERSION: u32 = 1;

/// A hash of what the simulator computes with `exp`: 200 ms of one fixed Parkinsonian
/// network under 130 Hz DBS, every potential at the end and every spike. It is part of every
/// warm-up key, so that a build whose model or kernel computes other bits (which the
/// network's bit test would flag) never reads an older build's warm-ups. Computed once per
/// process and exponential (about 15 ms with the fast one).
pub(super) fn simulator_fingerprint(exp: ExpKind) -> u64 {
    static FINGERPRINTS: [std::sync::OnceLock<u64>; 2] =
        [std::sync::OnceLock::new(), std::sync::OnceLock::new()];
    let slot = match exp {
        ExpKind::Fast => 0,
        ExpKind::Libm => 1,
    };
    *FINGERPRINTS[slot].get_or_init(|| {
        const MS: f64 = 200.0;
        let setup = LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(1, 10),
            smc: SmcPulses::from_seed(1, MS),
        };
        let mut network = BatchedNetwork::new(&[setup], exp).expect("a valid network");
        let mut train = DbsTrain::new(130.0).expect("a valid frequency");
        for sample in 1..=(MS / DT_MS) as u64 {
            let current = train.current_at(sample);
            network.step(&[current]).expect("one lane");
        }
        let mut words = Vec::new();
        let mut potentials = vec![0.0; network.n_neurons()];
        for nucleus in Nucleus::ALL {
            network.potentials_into(nucleus, 0, &mut potentials);
            words.extend(potentials.iter().map(|v| v.to_bits()));
            for neuron in 0..network.n_neurons() {
                words.extend_from_slice(network.spike_samples(0, nucleus, neuron));
                words.push(u64::MAX);
            }
        }
        real_results::stable::fnv1a(words.iter().flat_map(|word| word.to_le_bytes()))
    })
}

/// Every input of [`warmed_up_network`] for one seed, as a stable string: the
/// [`WarmupCache`](super::WarmupCache) key.
pub(super) fn warmup_key(
    config: &DbsConfig,
    condition: Condition,
    seed: u64,
    timing: Timing,
    total_samples: u64,
) -> String {
    format!(
        "dbs-warmup-v{WARMUP_VERSION};simulator={:016x};n_neurons={};exp={};beta_source={};\
         condition={};warmup_samples={};total_samples={total_samples};seed={seed}",
        simulator_fingerprint(config.exp),
        config.n_neurons,
        config.exp.name(),
        config.beta_source.name(),
        condition.name(),
        timing.warmup_samples,
    )
}

/// The networks of `seeds`, warmed up without stimulation: one lane per seed, SMC pulses
/// drawn for `total_samples`, recorded for the config's P_beta source.
pub(super) fn warmed_up_network(
    config: &DbsConfig,
    condition: Condition,
    seeds: &[u64],
    timing: Timing,
    total_samples: u64,
) -> Result<MeasuredNetwork, EnvError> {
    let total_ms = total_samples as f64 * DT_MS;
    let lanes: Vec<LaneSetup> = seeds
        .iter()
        .map(|&seed| LaneSetup {
            condition,
            initial: InitialState::from_seed(seed, config.n_neurons),
            smc: SmcPulses::from_seed(seed, total_ms),
        })
        .collect();
    let network = BatchedNetwork::new(&lanes, config.exp)?;
    let mut measured = MeasuredNetwork::new(network, config.beta_source);
    let no_stimulation = vec![0.0; seeds.len()];
    let all = vec![true; seeds.len()];
    for _ in 0..timing.warmup_samples {
        measured.step_some(&no_stimulation, &all)?;
    }
    Ok(measured)
}
