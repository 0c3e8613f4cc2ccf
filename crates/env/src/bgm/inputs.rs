//! What drives a run: the initial state, the SMC pulse train into the thalamus, and the DBS
//! pulse train into the STN.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma, StandardNormal};
use serde::{Deserialize, Serialize};

use super::params::{DBS_AMPLITUDE, DBS_PULSE_SAMPLES, DT_MS, SMC_AMPLITUDE, SMC_PULSE_SAMPLES};
use crate::EnvError;

/// Mean SMC pulse rate, Hz.
const SMC_MEAN_RATE_HZ: f64 = 14.0;
/// Coefficient of variation of the SMC pulse rate.
const SMC_RATE_CV: f64 = 0.2;

/// The stable hash (FNV-1a) of a text, so stream ids (and cache keys) do not change between
/// builds or platforms.
pub(crate) fn stable_hash(text: &str) -> u64 {
    real_results::stable::fnv1a(text.bytes())
}

/// The random stream `name` of the run with seed `seed`: ChaCha8 keyed by the seed, on the
/// stream the name hashes to, so the initial state and the SMC train draw independently.
fn stream(seed: u64, name: &str) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stable_hash(name));
    rng
}

/// The initial membrane potentials of every neuron and the GPe heterogeneity term `r`; the
/// gating variables start at their steady state for these potentials (see the network).
#[derive(Debug, Clone, PartialEq)]
pub struct InitialState {
    /// Thalamus, mV, one per neuron.
    pub v_th: Vec<f64>,
    /// STN, mV.
    pub v_stn: Vec<f64>,
    /// GPe, mV.
    pub v_gpe: Vec<f64>,
    /// GPi, mV.
    pub v_gpi: Vec<f64>,
    /// The GPe applied-current offset of each neuron, uA/cm^2, fixed for the whole run.
    pub r_gpe: Vec<f64>,
}

impl InitialState {
    /// Checks that all five columns have the same length `n >= 1` and hold finite numbers.
    pub fn new(
        v_th: Vec<f64>,
        v_stn: Vec<f64>,
        v_gpe: Vec<f64>,
        v_gpi: Vec<f64>,
        r_gpe: Vec<f64>,
    ) -> Result<Self, EnvError> {
        let state = Self {
            v_th,
            v_stn,
            v_gpe,
            v_gpi,
            r_gpe,
        };
        state.validate()?;
        Ok(state)
    }

    /// The check of [`InitialState::new`], for a state built field by field.
    pub fn validate(&self) -> Result<(), EnvError> {
        let n_neurons = self.v_th.len();
        for (name, column) in self.columns() {
            if column.len() != n_neurons || n_neurons == 0 {
                return Err(EnvError::InvalidConfig {
                    key: format!("initial_state.{name}"),
                    message: format!(
                        "has {} values; every column needs the same number (>= 1), v_th has {n_neurons}",
                        column.len()
                    ),
                });
            }
            if let Some((neuron, value)) = column.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(EnvError::InvalidConfig {
                    key: format!("initial_state.{name}"),
                    message: format!("value {value} of neuron {neuron} is not finite"),
                });
            }
        }
        Ok(())
    }

    /// The published draw: V ~ -62 + 5 N(0, 1) per neuron and nucleus, r ~ 2 N(0, 1) per GPe
    /// neuron, from the stream `bgm/init` of `seed`.
    pub fn from_seed(seed: u64, n_neurons: usize) -> Self {
        let mut rng = stream(seed, "bgm/init");
        let mut draw = |mean: f64, std_dev: f64| -> Vec<f64> {
            (0..n_neurons)
                .map(|_| {
                    let z: f64 = StandardNormal.sample(&mut rng);
                    mean + std_dev * z
                })
                .collect()
        };
        Self {
            v_th: draw(-62.0, 5.0),
            v_stn: draw(-62.0, 5.0),
            v_gpe: draw(-62.0, 5.0),
            v_gpi: draw(-62.0, 5.0),
            r_gpe: draw(0.0, 2.0),
        }
    }

    /// Neurons per nucleus.
    pub fn n_neurons(&self) -> usize {
        self.v_th.len()
    }

    /// The columns by their CSV names, in file order.
    pub(crate) fn columns(&self) -> [(&'static str, &[f64]); 5] {
        [
            ("v_th", &self.v_th),
            ("v_stn", &self.v_stn),
            ("v_gpe", &self.v_gpe),
            ("v_gpi", &self.v_gpi),
            ("r_gpe", &self.r_gpe),
        ]
    }
}

/// The onset times of the SMC pulses, ms, strictly increasing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SmcPulses {
    onsets_ms: Vec<f64>,
}

impl SmcPulses {
    /// Checks that the onsets are finite, non-negative and strictly increasing. Errors name
    /// the index of the first bad onset.
    pub fn new(onsets_ms: Vec<f64>) -> Result<Self, EnvError> {
        for (index, &onset_ms) in onsets_ms.iter().enumerate() {
            if !(onset_ms.is_finite() && onset_ms >= 0.0) {
                return Err(EnvError::SmcOnsetOutOfRange { index, onset_ms });
            }
            if index > 0 && onset_ms <= onsets_ms[index - 1] {
                return Err(EnvError::SmcOnsetNotIncreasing {
                    index,
                    previous_ms: onsets_ms[index - 1],
                    onset_ms,
                });
            }
        }
        Ok(Self { onsets_ms })
    }

    /// The published train up to `tmax_ms`: inter-pulse intervals of 1000/f ms with
    /// f ~ Gamma(shape 1/cv^2, scale 14 cv^2) (mean 14 Hz, cv 0.2), the first onset one
    /// interval after t = 0, drawn from the stream `bgm/smc` of `seed`.
    pub fn from_seed(seed: u64, tmax_ms: f64) -> Self {
        let cv2 = SMC_RATE_CV * SMC_RATE_CV;
        let rate_hz = Gamma::new(1.0 / cv2, SMC_MEAN_RATE_HZ * cv2)
            .expect("the SMC rate distribution has constant, valid parameters");
        let mut rng = stream(seed, "bgm/smc");
        let mut onsets_ms = Vec::new();
        let mut onset_ms = 0.0;
        loop {
            let rate: f64 = rate_hz.sample(&mut rng);
            onset_ms += 1000.0 / rate;
            if onset_ms > tmax_ms {
                break;
            }
            onsets_ms.push(onset_ms);
        }
        Self { onsets_ms }
    }

    /// The onsets, ms.
    pub fn onsets_ms(&self) -> &[f64] {
        &self.onsets_ms
    }
}

/// The sample at which a time in ms falls: `round(t / dt)`, as the published code indexes.
pub(crate) fn sample_of(time_ms: f64) -> u64 {
    (time_ms / DT_MS).round() as u64
}

/// The SMC current of one network, sample by sample: an onset at T sets the current on
/// samples round(T/dt) .. round(T/dt) + 499 (overlapping pulses do not add).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct SmcInput {
    onset_samples: Vec<u64>,
    next_pulse: usize,
    active_until: u64,
}

impl SmcInput {
    pub(crate) fn new(pulses: &SmcPulses) -> Self {
        Self {
            onset_samples: pulses.onsets_ms.iter().map(|&t| sample_of(t)).collect(),
            next_pulse: 0,
            active_until: 0,
        }
    }

    /// The current at `sample`; samples must be asked for in increasing order.
    pub(crate) fn current_at(&mut self, sample: u64) -> f64 {
        while let Some(&onset) = self.onset_samples.get(self.next_pulse) {
            if onset > sample {
                break;
            }
            self.active_until = self.active_until.max(onset + SMC_PULSE_SAMPLES);
            self.next_pulse += 1;
        }
        if sample < self.active_until {
            SMC_AMPLITUDE
        } else {
            0.0
        }
    }
}

/// The highest DBS frequency: above it the 0.3 ms pulses would overlap.
pub const MAX_DBS_HZ: f64 = 1000.0 / (DBS_PULSE_SAMPLES as f64 * DT_MS);

/// A DBS pulse train on the STN whose frequency may change at any step without breaking the
/// train: each pulse is scheduled when the previous one starts, 1000/f ms later (rounded to a
/// sample), with the f in force then. Open loop at a fixed f this is the published train:
/// pulses at samples 0, P, 2P, ... with P = round(1000/f/dt).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DbsTrain {
    frequency_hz: f64,
    next_onset: Option<u64>,
    pulse_end: u64,
}

impl DbsTrain {
    /// A train at `frequency_hz` whose first pulse starts at sample 0; 0 Hz is no stimulation.
    pub fn new(frequency_hz: f64) -> Result<Self, EnvError> {
        check_dbs_frequency(frequency_hz)?;
        Ok(Self {
            frequency_hz,
            next_onset: (frequency_hz > 0.0).then_some(0),
            pulse_end: 0,
        })
    }

    /// The frequency used to schedule the next pulses, Hz.
    pub fn frequency_hz(&self) -> f64 {
        self.frequency_hz
    }

    /// Changes the frequency. A pulse already scheduled keeps its time; 0 Hz cancels it (a
    /// pulse in progress still finishes), and from 0 Hz the next pulse starts at the next
    /// sample asked for.
    pub fn set_frequency(&mut self, frequency_hz: f64) -> Result<(), EnvError> {
        check_dbs_frequency(frequency_hz)?;
        if frequency_hz == 0.0 {
            self.next_onset = None;
        }
        self.frequency_hz = frequency_hz;
        Ok(())
    }

    /// The current at `sample`, uA/cm^2; samples must be asked for in increasing order.
    pub fn current_at(&mut self, sample: u64) -> f64 {
        if self.next_onset.is_none() && self.frequency_hz > 0.0 {
            self.next_onset = Some(sample);
        }
        if let Some(onset) = self.next_onset.filter(|&onset| onset <= sample) {
            self.pulse_end = onset + DBS_PULSE_SAMPLES;
            self.next_onset = Some(onset + period_samples(self.frequency_hz));
        }
        if sample < self.pulse_end {
            DBS_AMPLITUDE
        } else {
            0.0
        }
    }
}

fn check_dbs_frequency(frequency_hz: f64) -> Result<(), EnvError> {
    if (0.0..=MAX_DBS_HZ).contains(&frequency_hz) {
        Ok(())
    } else {
        Err(EnvError::InvalidDbsFrequency {
            frequency_hz,
            max_hz: MAX_DBS_HZ,
        })
    }
}

/// Samples between pulse onsets at `frequency_hz > 0`: round((1000/f)/dt), as published.
fn period_samples(frequency_hz: f64) -> u64 {
    ((1000.0 / frequency_hz) / DT_MS).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pulse_onsets(train: &mut DbsTrain, samples: std::ops::Range<u64>) -> Vec<u64> {
        let mut onsets = Vec::new();
        let mut was_on = false;
        for sample in samples {
            let on = train.current_at(sample) > 0.0;
            if on && !was_on {
                onsets.push(sample);
            }
            was_on = on;
        }
        onsets
    }

    #[test]
    fn open_loop_dbs_repeats_every_rounded_period_from_sample_zero() {
        let mut train = DbsTrain::new(130.0).unwrap();
        assert_eq!(pulse_onsets(&mut train, 0..2000), vec![0, 769, 1538]);
        let mut train = DbsTrain::new(130.0).unwrap();
        let on: usize = (0..769).filter(|&k| train.current_at(k) > 0.0).count();
        assert_eq!(on, DBS_PULSE_SAMPLES as usize);
    }

    #[test]
    fn changing_dbs_frequency_keeps_the_scheduled_pulse() {
        let mut train = DbsTrain::new(100.0).unwrap();
        for sample in 0..100 {
            train.current_at(sample);
        }
        train.set_frequency(50.0).unwrap();
        let onsets = pulse_onsets(&mut train, 100..5000);
        // The pulse at 1000 was scheduled at 100 Hz; the ones after it at 50 Hz.
        assert_eq!(onsets, vec![1000, 3000]);
    }

    #[test]
    fn dbs_off_and_on_again() {
        let mut train = DbsTrain::new(0.0).unwrap();
        assert!((0..1000).all(|k| train.current_at(k) == 0.0));
        train.set_frequency(100.0).unwrap();
        assert_eq!(train.current_at(1000), DBS_AMPLITUDE);
        assert!(DbsTrain::new(-1.0).is_err());
        assert!(DbsTrain::new(f64::NAN).is_err());
    }

    #[test]
    fn smc_pulse_covers_500_samples_from_its_rounded_onset() {
        let pulses = SmcPulses::new(vec![67.91, 130.61]).unwrap();
        let mut input = SmcInput::new(&pulses);
        let on: Vec<u64> = (0..20_000).filter(|&k| input.current_at(k) > 0.0).collect();
        assert_eq!(on.len(), 1000);
        assert_eq!((on[0], on[499], on[500]), (6791, 7290, 13061));
    }

    #[test]
    fn seeded_inputs_are_reproducible_and_plausible() {
        let a = InitialState::from_seed(3, 10);
        assert_eq!(a, InitialState::from_seed(3, 10));
        assert_ne!(a, InitialState::from_seed(4, 10));
        assert!(a.v_th.iter().all(|v| (-100.0..-20.0).contains(v)));
        let smc = SmcPulses::from_seed(3, 10_000.0);
        assert!(SmcPulses::new(smc.onsets_ms().to_vec()).is_ok());
        let mean_rate_hz = smc.onsets_ms().len() as f64 / 10.0;
        assert!((11.0..17.0).contains(&mean_rate_hz), "{mean_rate_hz}");
    }
}
