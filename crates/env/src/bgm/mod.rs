//! The basal-ganglia model (BGM) of So, Kent & Grill (2012), the network behind the DBS
//! environment; `docs/bgm-model.md` is its specification.
//!
//! - [`BatchedNetwork`]: B independent networks of n neurons per nucleus (TH, STN, GPe, GPi),
//!   stepped together by forward Euler at [`DT_MS`], each with its own condition, initial
//!   state, SMC pulse train and per-step DBS current. One network is a batch of one.
//! - [`DbsTrain`]: the DBS pulse train, open loop or with a frequency changed step to step.
//! - [`error_index`], [`BetaPowerEstimator`], [`firing_rate_hz`]: the read-outs, on any
//!   window of recorded spikes.
//! - [`simulate`] / [`simulate_batch`]: a whole open-loop run and its report.
//! - [`io`]: initial states and SMC pulses in the fixtures' CSV format.

mod fast_exp;
mod inputs;
pub mod io;
mod metrics;
mod network;
mod params;
mod run;

pub use fast_exp::{ExpKind, fast_exp};
pub(crate) use inputs::stable_hash;
pub use inputs::{DbsTrain, InitialState, MAX_DBS_HZ, SmcPulses};
pub use metrics::{
    BETA_BAND_HZ, BetaPowerEstimator, DEFAULT_BETA_WINDOW_MS, RESPONSE_WINDOW_MS, TRANSIENT_MS,
    TimeWindow, error_index, firing_rate_hz,
};
pub use network::{BatchedNetwork, LaneSetup};
pub use params::{
    Condition, DBS_AMPLITUDE, DBS_PULSE_SAMPLES, DT_MS, SAMPLES_PER_MS, SMC_AMPLITUDE,
    SMC_PULSE_SAMPLES,
};
pub use run::{
    FiringRates, RunInputs, RunReport, RunSpec, SpikeTrains, Trace, parkinsonian_beta_reference,
    simulate, simulate_batch,
};

/// The four nuclei of the model, in the published order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Nucleus {
    /// Thalamus (index 1 in the published code).
    Thalamus = 0,
    /// Subthalamic nucleus (2).
    Stn = 1,
    /// Globus pallidus externa (3).
    Gpe = 2,
    /// Globus pallidus interna (4).
    Gpi = 3,
}

impl Nucleus {
    /// Every nucleus, in order.
    pub const ALL: [Nucleus; 4] = [Nucleus::Thalamus, Nucleus::Stn, Nucleus::Gpe, Nucleus::Gpi];

    /// The short name used in CSV columns: `th`, `stn`, `gpe`, `gpi`.
    pub fn name(self) -> &'static str {
        match self {
            Nucleus::Thalamus => "th",
            Nucleus::Stn => "stn",
            Nucleus::Gpe => "gpe",
            Nucleus::Gpi => "gpi",
        }
    }

    /// A spike is an upward crossing of this potential, mV: -40 for the thalamus (the Error
    /// Index's definition) and -20 for the basal-ganglia nuclei (the beta power's definition
    /// for GPi, used for STN and GPe alike).
    pub const fn spike_threshold_mv(self) -> f64 {
        match self {
            Nucleus::Thalamus => -40.0,
            Nucleus::Stn | Nucleus::Gpe | Nucleus::Gpi => -20.0,
        }
    }
}
