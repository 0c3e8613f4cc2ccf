//! The read-outs of a run: the Error Index of thalamic relay, the beta-band power of GPi
//! spiking, and firing rates, on a whole run or on any window, all from spike samples (the
//! time of sample k is `k * DT_MS`).

use std::sync::Arc;

use realfft::num_complex::Complex;
use realfft::{RealFftPlanner, RealToComplex};

use super::params::{DT_MS, SAMPLES_PER_MS};
use crate::EnvError;

/// The start of the whole-run metrics, ms: the first 200 ms are the network's transient.
pub const TRANSIENT_MS: f64 = 200.0;
/// A thalamic spike within this long after an SMC onset is the pulse's relayed response, ms.
pub const RESPONSE_WINDOW_MS: f64 = 25.0;
/// The beta band, Hz, both ends included.
pub const BETA_BAND_HZ: (f64, f64) = (13.0, 35.0);
/// The default trailing window of the beta power, ms.
pub const DEFAULT_BETA_WINDOW_MS: f64 = 500.0;

/// A span of simulated time, ms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeWindow {
    /// Inclusive start.
    pub start_ms: f64,
    /// End: the time of the last sample the window sees.
    pub end_ms: f64,
}

impl TimeWindow {
    /// The whole-run window of a run of `tmax_ms`: from the end of the transient to the end.
    pub fn after_transient(tmax_ms: f64) -> Self {
        Self {
            start_ms: TRANSIENT_MS,
            end_ms: tmax_ms,
        }
    }
}

/// The Error Index of `docs/bgm-model.md` over `window`: the SMC pulses with onset >= start through
/// the last onset <= end - 25 ms are counted; for each, exactly one thalamic spike in
/// [onset, onset + 25) is a relay (zero or several is one error) and every spike from
/// onset + 25 ms to the next onset is one more error. The last pulse counted is scored on
/// [onset, end) if no pulse follows it at all, and otherwise as the published code does: its
/// first window runs to the next onset. Spikes after `end_ms` are not seen.
///
/// `th_spike_samples[i]` holds the spike samples of thalamic neuron i, increasing;
/// `smc_onsets_ms` all onsets of the run, increasing. Returns the mean over neurons of
/// errors per counted pulse (not clipped to [0, 1]), or `None` when no pulse is counted.
pub fn error_index<S: AsRef<[u64]>>(
    th_spike_samples: &[S],
    smc_onsets_ms: &[f64],
    window: TimeWindow,
) -> Option<f64> {
    let first = smc_onsets_ms.partition_point(|&t| t < window.start_ms);
    let last = smc_onsets_ms
        .partition_point(|&t| t <= window.end_ms - RESPONSE_WINDOW_MS)
        .checked_sub(1)?;
    if th_spike_samples.is_empty() || last < first {
        return None;
    }
    let n_pulses = last - first + 1;
    let errors_per_pulse_sum: f64 = th_spike_samples
        .iter()
        .map(|samples| {
            let samples = samples.as_ref();
            let seen = &samples[..samples.partition_point(|&k| time_of(k) <= window.end_ms)];
            let count = |from_ms: f64, to_ms: f64| {
                seen.partition_point(|&k| time_of(k) < to_ms)
                    - seen.partition_point(|&k| time_of(k) < from_ms)
            };
            let mut errors = 0usize;
            for pulse in first..=last {
                let onset = smc_onsets_ms[pulse];
                let response_end = onset + RESPONSE_WINDOW_MS;
                let (responses, spurious) = match smc_onsets_ms.get(pulse + 1) {
                    None => (count(onset, window.end_ms), 0),
                    Some(&next) if pulse == last => (count(onset, next), count(response_end, next)),
                    Some(&next) => (count(onset, response_end), count(response_end, next)),
                };
                errors += usize::from(responses != 1) + spurious;
            }
            errors as f64 / n_pulses as f64
        })
        .sum();
    Some(errors_per_pulse_sum / th_spike_samples.len() as f64)
}

/// The time of sample `k`, ms, computed as the published code does (`k * dt`).
fn time_of(sample: u64) -> f64 {
    sample as f64 * DT_MS
}

/// Beta-band power of GPi spiking over a window of fixed length: each neuron's spikes are
/// binned in 1 ms bins, the mean removed, a periodic Hann window applied, and the one-sided
/// periodogram (density scaling, as scipy's `periodogram`) summed times the bin width over
/// 13-35 Hz; the result is the mean over neurons, in (spikes/ms)^2. Holds the FFT plan and
/// buffers, so one estimator computes any number of windows without allocating. It is
/// serialised as its window length: the plan and buffers are rebuilt on load.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
#[serde(try_from = "f64", into = "f64")]
pub struct BetaPowerEstimator {
    n_bins: usize,
    fft: Arc<dyn RealToComplex<f64>>,
    hann: Vec<f64>,
    /// Scale of |X_k|^2 into band power: 2 / (fs sum w^2) for the one-sided density, times
    /// the bin width fs / N.
    power_scale: f64,
    band_bins: std::ops::RangeInclusive<usize>,
    binned: Vec<f64>,
    spectrum: Vec<Complex<f64>>,
    scratch: Vec<Complex<f64>>,
}

impl BetaPowerEstimator {
    /// An estimator for windows of `window_ms`, a whole number of ms of at least 100.
    pub fn new(window_ms: f64) -> Result<Self, EnvError> {
        if !(window_ms >= 100.0 && window_ms.fract() == 0.0 && window_ms <= 1e7) {
            return Err(EnvError::InvalidConfig {
                key: "beta_window_ms".into(),
                message: format!("{window_ms} is not a whole number of ms in 100..=1e7"),
            });
        }
        let n_bins = window_ms as usize;
        let fft = RealFftPlanner::<f64>::new().plan_fft_forward(n_bins);
        let hann: Vec<f64> = (0..n_bins)
            .map(|i| {
                let phase = 2.0 * std::f64::consts::PI * i as f64 / n_bins as f64;
                0.5 - 0.5 * phase.cos()
            })
            .collect();
        let sampling_hz = 1000.0;
        let bin_width_hz = sampling_hz / n_bins as f64;
        let window_energy: f64 = hann.iter().map(|w| w * w).sum();
        let lowest = (BETA_BAND_HZ.0 / bin_width_hz).ceil() as usize;
        let highest = (BETA_BAND_HZ.1 / bin_width_hz).floor() as usize;
        Ok(Self {
            n_bins,
            power_scale: 2.0 / (sampling_hz * window_energy) * bin_width_hz,
            band_bins: lowest..=highest,
            binned: fft.make_input_vec(),
            spectrum: fft.make_output_vec(),
            scratch: fft.make_scratch_vec(),
            fft,
            hann,
        })
    }

    /// The window length, ms.
    pub fn window_ms(&self) -> f64 {
        self.n_bins as f64
    }

    /// The beta power of the window that starts at `start_ms` (rounded to a sample), from the
    /// spike samples of each GPi neuron. `None` without neurons.
    pub fn beta_power<S: AsRef<[u64]>>(
        &mut self,
        gpi_spike_samples: &[S],
        start_ms: f64,
    ) -> Option<f64> {
        if gpi_spike_samples.is_empty() {
            return None;
        }
        let start = (start_ms / DT_MS).round() as u64;
        let end = start + self.n_bins as u64 * SAMPLES_PER_MS;
        let mut total = 0.0;
        for samples in gpi_spike_samples {
            self.binned.iter_mut().for_each(|bin| *bin = 0.0);
            for &sample in samples.as_ref() {
                if (start..end).contains(&sample) {
                    self.binned[((sample - start) / SAMPLES_PER_MS) as usize] += 1.0;
                }
            }
            total += self.band_power_of_binned();
        }
        Some(total / gpi_spike_samples.len() as f64)
    }

    /// The beta power of signals already binned per ms (one slice of `window_ms` bins per
    /// neuron, e.g. mean membrane potentials), in their units squared: the same estimate as
    /// [`BetaPowerEstimator::beta_power`] from the bins on. `None` without signals or if a
    /// slice has another length.
    pub fn beta_power_of_binned(&mut self, signals: &[&[f64]]) -> Option<f64> {
        if signals.is_empty() || signals.iter().any(|s| s.len() != self.n_bins) {
            return None;
        }
        let mut total = 0.0;
        for signal in signals {
            self.binned.copy_from_slice(signal);
            total += self.band_power_of_binned();
        }
        Some(total / signals.len() as f64)
    }

    /// The band power of the bins in `self.binned` (consumed): mean removed, Hann window,
    /// periodogram summed over the band.
    fn band_power_of_binned(&mut self) -> f64 {
        let mean = self.binned.iter().sum::<f64>() / self.n_bins as f64;
        for (bin, w) in self.binned.iter_mut().zip(&self.hann) {
            *bin = (*bin - mean) * w;
        }
        self.fft
            .process_with_scratch(&mut self.binned, &mut self.spectrum, &mut self.scratch)
            .expect("the buffers were made by this plan");
        let band: f64 = self.spectrum[self.band_bins.clone()]
            .iter()
            .map(Complex::norm_sqr)
            .sum();
        band * self.power_scale
    }
}

impl std::fmt::Debug for BetaPowerEstimator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BetaPowerEstimator")
            .field("window_ms", &self.window_ms())
            .finish_non_exhaustive()
    }
}

impl TryFrom<f64> for BetaPowerEstimator {
    type Error = EnvError;

    fn try_from(window_ms: f64) -> Result<Self, EnvError> {
        Self::new(window_ms)
    }
}

impl From<BetaPowerEstimator> for f64 {
    fn from(estimator: BetaPowerEstimator) -> Self {
        estimator.window_ms()
    }
}

/// Mean firing rate of a nucleus, Hz: spikes per neuron over `duration_ms`.
pub fn firing_rate_hz<S: AsRef<[u64]>>(spike_samples: &[S], duration_ms: f64) -> f64 {
    let n_spikes: usize = spike_samples.iter().map(|s| s.as_ref().len()).sum();
    n_spikes as f64 / spike_samples.len().max(1) as f64 / (duration_ms / 1000.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Spikes at these times, ms.
    fn at(times_ms: &[f64]) -> Vec<u64> {
        times_ms
            .iter()
            .map(|t| (t / DT_MS).round() as u64)
            .collect()
    }

    fn window(end_ms: f64) -> TimeWindow {
        TimeWindow {
            start_ms: 200.0,
            end_ms,
        }
    }

    #[test]
    fn error_index_counts_misses_bursts_and_spurious_spikes() {
        let onsets = [100.0, 210.0, 300.0, 400.0, 500.0];
        // Pulse 210: relayed. 300: missed. 400: a burst plus one spurious spike at 450.
        // 500 is the last pulse of the run: scored on [500, end), one spike.
        let relay = at(&[105.0, 215.0, 402.0, 410.0, 450.0, 510.0]);
        let ei = error_index(&[relay], &onsets, window(600.0)).unwrap();
        assert_eq!(ei, (0.0 + 1.0 + 2.0 + 0.0) / 4.0);
    }

    #[test]
    fn the_last_counted_pulse_with_a_successor_scores_every_spike_to_it() {
        // 500 is the last onset <= end - 25, but 590 follows: its first window is [500, 590)
        // so the spike at 540 counts both in the response and as spurious, as published.
        let onsets = [210.0, 500.0, 590.0];
        let th = at(&[215.0, 505.0, 540.0]);
        let ei = error_index(&[th], &onsets, window(600.0)).unwrap();
        assert_eq!(ei, (0.0 + 2.0) / 2.0);
    }

    #[test]
    fn error_index_is_the_mean_over_neurons_and_none_without_pulses() {
        let onsets = [210.0, 300.0];
        let good = at(&[212.0, 302.0]);
        let silent: Vec<u64> = Vec::new();
        assert_eq!(
            error_index(&[good, silent.clone()], &onsets, window(400.0)),
            Some(0.5)
        );
        assert_eq!(error_index(&[silent], &[100.0], window(400.0)), None);
    }

    #[test]
    fn beta_power_sees_a_20_hz_train_and_not_a_100_hz_one() {
        let train = |period_ms: f64| -> Vec<u64> {
            let n = (1000.0 / period_ms) as usize;
            (0..n)
                .map(|i| (i as f64 * period_ms / DT_MS) as u64)
                .collect()
        };
        let mut estimator = BetaPowerEstimator::new(500.0).unwrap();
        let beta = estimator.beta_power(&[train(50.0)], 250.0).unwrap();
        // A periodic train has power at every harmonic: those of 100 Hz miss the band.
        let fast = estimator.beta_power(&[train(10.0)], 250.0).unwrap();
        assert!(beta > 1e6 * fast, "20 Hz: {beta}, 100 Hz: {fast}");
        let silent: [Vec<u64>; 1] = [Vec::new()];
        assert_eq!(estimator.beta_power(&silent, 250.0), Some(0.0));
        assert!(BetaPowerEstimator::new(99.5).is_err());
    }
}
