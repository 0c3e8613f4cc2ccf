//! How P_beta is read off the model: its source (`env.beta_source`) and what it is divided by
//! (`env.beta_normalisation`). The paper says only "power spectral density of neuron
//! potentials" and never how it is normalised, so each reading is a config choice; the
//! default (`spikes`, `untreated`) is this project's original one.

use serde::{Deserialize, Serialize};

use super::config::{DbsConfig, Timing};
use crate::EnvError;
use crate::bgm::{BatchedNetwork, BetaPowerEstimator, DT_MS, Nucleus, SAMPLES_PER_MS};

/// What P_beta is the beta-band power of.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BetaSource {
    /// Each GPi neuron's spike train, counted in 1 ms bins, (spikes/ms)^2.
    #[default]
    Spikes,
    /// Each GPi neuron's membrane potential, averaged over each 1 ms (the average is the
    /// low-pass that keeps the spikes' fast edges from aliasing into the band), mV^2: the
    /// paper's "power spectral density of neuron potentials".
    Potential,
}

impl BetaSource {
    /// As the config spells it.
    pub fn name(self) -> &'static str {
        match self {
            BetaSource::Spikes => "spikes",
            BetaSource::Potential => "potential",
        }
    }
}

/// What the observed and rewarded P_beta is divided by.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BetaNormalisation {
    /// The mean P_beta of the untreated Parkinsonian model: untreated PD reads about 1.
    #[default]
    Untreated,
    /// The mean P_beta of the healthy model: healthy reads about 1, untreated PD above.
    Healthy,
    /// Nothing: the raw density in the source's units.
    None,
}

impl BetaNormalisation {
    /// As the config spells it.
    pub fn name(self) -> &'static str {
        match self {
            BetaNormalisation::Untreated => "untreated",
            BetaNormalisation::Healthy => "healthy",
            BetaNormalisation::None => "none",
        }
    }
}

/// The networks of a batch and what their P_beta read-out needs besides their spikes: for
/// the potential source, every lane's per-ms mean GPi potentials.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(crate) struct MeasuredNetwork {
    pub(crate) network: BatchedNetwork,
    /// Per lane (with the potential source only).
    potentials: Option<Vec<PotentialBins>>,
}

/// One lane's per-ms mean GPi potentials: `bins[neuron][k]` is the mean over the samples of
/// ms `first_ms + k` (sample `s` lies in ms `s / 100`).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct PotentialBins {
    first_ms: u64,
    bins: Vec<Vec<f64>>,
    /// The sums and sample count of the ms being recorded.
    partial: Vec<f64>,
    partial_samples: u32,
}

impl MeasuredNetwork {
    pub(crate) fn new(network: BatchedNetwork, source: BetaSource) -> Self {
        let n_neurons = network.n_neurons();
        let potentials = (source == BetaSource::Potential).then(|| {
            let lane = PotentialBins {
                first_ms: network.sample(0) / SAMPLES_PER_MS,
                bins: vec![Vec::new(); n_neurons],
                partial: vec![0.0; n_neurons],
                partial_samples: 0,
            };
            vec![lane; network.n_lanes()]
        });
        Self {
            network,
            potentials,
        }
    }

    /// [`BatchedNetwork::step_some`], then records the stepped lanes' potentials if the source
    /// needs them.
    pub(crate) fn step_some(&mut self, currents: &[f64], active: &[bool]) -> Result<(), EnvError> {
        self.network.step_some(currents, active)?;
        if let Some(potentials) = &mut self.potentials {
            for (lane, bins) in potentials.iter_mut().enumerate() {
                if active[lane] {
                    bins.record(&self.network, lane);
                }
            }
        }
        Ok(())
    }

    /// Makes `lane` a copy of `source_lane` of `source`, records included.
    pub(crate) fn copy_lane_from(
        &mut self,
        lane: usize,
        source: &MeasuredNetwork,
        source_lane: usize,
    ) -> Result<(), EnvError> {
        self.network
            .copy_lane_from(lane, &source.network, source_lane)?;
        if let (Some(to), Some(from)) = (&mut self.potentials, &source.potentials) {
            to[lane] = from[source_lane].clone();
        }
        Ok(())
    }

    /// Whether [`MeasuredNetwork::copy_lane_from`] can take `source`'s lanes: the same model
    /// and the same recordings.
    pub(crate) fn same_model(&self, source: &MeasuredNetwork) -> bool {
        self.network.same_model(&source.network)
            && self.potentials.is_some() == source.potentials.is_some()
    }

    /// `lane` alone, as a batch of one.
    pub(crate) fn single_lane(&self, lane: usize) -> Result<MeasuredNetwork, EnvError> {
        Ok(MeasuredNetwork {
            network: self.network.single_lane(lane)?,
            potentials: self
                .potentials
                .as_ref()
                .map(|potentials| vec![potentials[lane].clone()]),
        })
    }

    /// Forgets `lane`'s spikes and potentials before `sample`.
    pub(crate) fn forget_before(&mut self, lane: usize, sample: u64) {
        self.network.forget_spikes_before(lane, sample);
        if let Some(potentials) = &mut self.potentials {
            potentials[lane].forget_before_ms(sample / SAMPLES_PER_MS);
        }
    }

    /// `lane`'s per-ms mean GPi potential of every neuron over `n_bins` ms from `start_ms`,
    /// or `None` without the potential source (or if they are not all recorded).
    pub(crate) fn potential_window(
        &self,
        lane: usize,
        start_ms: u64,
        n_bins: usize,
    ) -> Option<Vec<&[f64]>> {
        let bins = &self.potentials.as_ref()?[lane];
        let offset = start_ms.checked_sub(bins.first_ms)? as usize;
        bins.bins
            .iter()
            .map(|neuron| neuron.get(offset..offset + n_bins))
            .collect()
    }
}

impl PotentialBins {
    fn record(&mut self, network: &BatchedNetwork, lane: usize) {
        for (neuron, sum) in self.partial.iter_mut().enumerate() {
            *sum += network.potential(Nucleus::Gpi, lane, neuron);
        }
        self.partial_samples += 1;
        // The last sample of a ms completes its bin.
        if network.sample(lane) % SAMPLES_PER_MS == SAMPLES_PER_MS - 1 {
            let samples = f64::from(self.partial_samples);
            for (bins, sum) in self.bins.iter_mut().zip(&mut self.partial) {
                bins.push(*sum / samples);
                *sum = 0.0;
            }
            self.partial_samples = 0;
        }
    }

    fn forget_before_ms(&mut self, ms: u64) {
        let n_old = ms.saturating_sub(self.first_ms) as usize;
        let n_old = n_old.min(self.bins.first().map_or(0, Vec::len));
        for bins in &mut self.bins {
            bins.drain(..n_old);
        }
        self.first_ms += n_old as u64;
    }
}

/// P_beta of one control step, raw: the trailing-window estimate at evenly spaced ends inside
/// the step, averaged (see the module documentation), from the configured source.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub(super) struct StepBetaReadout {
    pub(super) estimator: BetaPowerEstimator,
    pub(super) source: BetaSource,
    pub(super) step_samples: u64,
    pub(super) evaluations: u64,
}

impl StepBetaReadout {
    pub(super) fn new(config: &DbsConfig, timing: Timing) -> Result<Self, EnvError> {
        Ok(Self {
            estimator: BetaPowerEstimator::new(config.beta_window_ms)?,
            source: config.beta_source,
            step_samples: timing.step_samples,
            evaluations: config.beta_evaluations_per_step as u64,
        })
    }

    /// The raw P_beta, in the source's units, of the step of `lane` that ends at
    /// `end_sample`.
    pub(super) fn step_beta(
        &mut self,
        measured: &MeasuredNetwork,
        lane: usize,
        end_sample: u64,
    ) -> f64 {
        let stride = self.step_samples / self.evaluations;
        let window_ms = self.estimator.window_ms();
        let total: f64 = (0..self.evaluations)
            .map(|k| {
                let window_end_sample = end_sample - k * stride;
                match self.source {
                    BetaSource::Spikes => {
                        let gpi = measured.network.nucleus_spike_samples(lane, Nucleus::Gpi);
                        let window_end_ms = window_end_sample as f64 * DT_MS;
                        self.estimator.beta_power(gpi, window_end_ms - window_ms)
                    }
                    BetaSource::Potential => {
                        // Evaluation ends fall on whole ms (checked with the config).
                        let start_ms = window_end_sample / SAMPLES_PER_MS - window_ms as u64;
                        let signals = measured
                            .potential_window(lane, start_ms, window_ms as usize)
                            .expect("the trailing window is recorded");
                        self.estimator.beta_power_of_binned(&signals)
                    }
                }
                .expect("a validated network has at least one GPi neuron")
            })
            .sum();
        total / self.evaluations as f64
    }
}
