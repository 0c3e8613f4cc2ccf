//! The constants of So, Kent & Grill (2012), as listed in `docs/bgm-model.md`.
//!
//! Units: ms, mV, uA/cm^2, mS/cm^2. The membrane capacitance is 1 uF/cm^2, so it does not
//! appear in the update of V.

use serde::{Deserialize, Serialize};

/// The Euler time step, ms.
pub const DT_MS: f64 = 0.01;
/// Samples per millisecond (1 / [`DT_MS`]).
pub const SAMPLES_PER_MS: u64 = 100;

/// Healthy or Parkinsonian: only the applied currents differ.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Condition {
    /// `pd = 0`.
    Healthy,
    /// `pd = 1` (dopamine depletion).
    #[serde(rename = "pd")]
    Parkinsonian,
}

impl Condition {
    /// The name in configs and cache keys: `healthy` or `pd`.
    pub fn name(self) -> &'static str {
        match self {
            Condition::Healthy => "healthy",
            Condition::Parkinsonian => "pd",
        }
    }

    /// The model's `pd` flag.
    pub fn pd(self) -> f64 {
        match self {
            Condition::Healthy => 0.0,
            Condition::Parkinsonian => 1.0,
        }
    }

    /// Applied current of every STN neuron: `33 - 10 pd`.
    pub fn stn_applied_current(self) -> f64 {
        33.0 - 10.0 * self.pd()
    }

    /// Applied current of every GPe neuron before its heterogeneity term `r`: `21 - 13 pd`.
    pub fn gpe_applied_current(self) -> f64 {
        21.0 - 13.0 * self.pd()
    }

    /// Applied current of every GPi neuron: `22 - 6 pd`.
    pub fn gpi_applied_current(self) -> f64 {
        22.0 - 6.0 * self.pd()
    }
}

// Thalamus.
pub(crate) const TH_G_L: f64 = 0.05;
pub(crate) const TH_E_L: f64 = -70.0;
pub(crate) const TH_G_NA: f64 = 3.0;
pub(crate) const TH_E_NA: f64 = 50.0;
pub(crate) const TH_G_K: f64 = 5.0;
pub(crate) const TH_E_K: f64 = -75.0;
pub(crate) const TH_G_T: f64 = 5.0;
pub(crate) const TH_E_T: f64 = 0.0;

// Subthalamic nucleus.
pub(crate) const STN_G_L: f64 = 2.25;
pub(crate) const STN_E_L: f64 = -60.0;
pub(crate) const STN_G_NA: f64 = 37.0;
pub(crate) const STN_E_NA: f64 = 55.0;
pub(crate) const STN_G_K: f64 = 45.0;
pub(crate) const STN_E_K: f64 = -80.0;
pub(crate) const STN_G_T: f64 = 0.5;
pub(crate) const STN_G_CA: f64 = 2.0;
pub(crate) const STN_E_CA: f64 = 140.0;
pub(crate) const STN_G_AHP: f64 = 20.0;
pub(crate) const STN_K1: f64 = 15.0;
pub(crate) const STN_K_CA: f64 = 22.5;

// Globus pallidus (GPe and GPi share these).
pub(crate) const GP_G_L: f64 = 0.1;
pub(crate) const GP_E_L: f64 = -65.0;
pub(crate) const GP_G_NA: f64 = 120.0;
pub(crate) const GP_E_NA: f64 = 55.0;
pub(crate) const GP_G_K: f64 = 30.0;
pub(crate) const GP_E_K: f64 = -80.0;
pub(crate) const GP_G_T: f64 = 0.5;
pub(crate) const GP_G_CA: f64 = 0.15;
pub(crate) const GP_E_CA: f64 = 120.0;
pub(crate) const GP_G_AHP: f64 = 10.0;
pub(crate) const GP_K1: f64 = 10.0;
pub(crate) const GP_K_CA: f64 = 15.0;
pub(crate) const GP_TAU_R: f64 = 30.0;

// GPe output synapse: dS/dt = A (1 - S) H_inf(V - theta) - B S.
pub(crate) const GPE_SYN_A: f64 = 2.0;
pub(crate) const GPE_SYN_B: f64 = 0.04;

// Synaptic conductances and reversal potentials.
pub(crate) const G_GPE_STN: f64 = 1.0;
pub(crate) const E_GPE_STN: f64 = -85.0;
pub(crate) const G_STN_GPE: f64 = 0.3;
pub(crate) const E_STN_GPE: f64 = 0.0;
pub(crate) const G_GPE_GPE: f64 = 1.0;
pub(crate) const E_GPE_GPE: f64 = -85.0;
pub(crate) const G_STN_GPI: f64 = 0.3;
pub(crate) const E_STN_GPI: f64 = 0.0;
pub(crate) const G_GPE_GPI: f64 = 1.0;
pub(crate) const E_GPE_GPI: f64 = -85.0;
pub(crate) const G_GPI_TH: f64 = 0.08;
pub(crate) const E_GPI_TH: f64 = -85.0;

// Alpha synapses of the STN and GPi outputs.
pub(crate) const ALPHA_TAU: f64 = 5.0;
pub(crate) const STN_ALPHA_PEAK: f64 = 0.43;
pub(crate) const GPI_ALPHA_PEAK: f64 = 0.3;
/// The one-step impulse u of an alpha synapse when its neuron spikes: peak / (tau e^-1) / dt,
/// so that the conductance peaks at `peak` one tau after the spike.
pub(crate) const STN_ALPHA_IMPULSE: f64 = STN_ALPHA_PEAK * std::f64::consts::E / ALPHA_TAU / DT_MS;
pub(crate) const GPI_ALPHA_IMPULSE: f64 = GPI_ALPHA_PEAK * std::f64::consts::E / ALPHA_TAU / DT_MS;
/// An STN or GPi neuron whose V crosses this upward within a step drives its alpha synapse.
pub(crate) const ALPHA_TRIGGER_MV: f64 = -10.0;

/// Initial calcium concentration of STN, GPe and GPi neurons.
pub(crate) const INITIAL_CA: f64 = 0.1;

// Inputs.
/// SMC pulse amplitude, uA/cm^2.
pub const SMC_AMPLITUDE: f64 = 3.5;
/// SMC pulse length in samples (5 ms).
pub const SMC_PULSE_SAMPLES: u64 = 500;
/// DBS pulse amplitude, uA/cm^2.
pub const DBS_AMPLITUDE: f64 = 300.0;
/// DBS pulse width in samples (0.3 ms).
pub const DBS_PULSE_SAMPLES: u64 = 30;
