//! The network of `docs/bgm-model.md`, stepped by forward Euler for B independent networks at once.
//!
//! Layout: structure of arrays, lane-major. Every state variable of a nucleus is one
//! `Vec<f64>` of `n_neurons * n_lanes` values, and neuron `j` of lane `b` sits at
//! `j * n_lanes + b`, so the lanes of one neuron are contiguous and the per-element loops run
//! over one flat index. Each nucleus is one such loop: every current from the values at the
//! start of the step, then every state advanced in place. The loops hold no branches (the
//! spike tests are selects), so LLVM vectorises them; [`BatchedNetwork`] compiles them three
//! times (AVX-512, AVX2, baseline x86-64) and picks one at construction. Every lane computes
//! exactly what it would compute alone: the lanes never mix, and vectorisation does not
//! reorder floating-point operations.
//!
//! The kernel is the time: about 90% of a step for a batch of 10, more for one network. What
//! lies around it is kept small: the loops flag the spikes themselves (they hold V before
//! and after), so a step neither copies the potentials nor scans every element for
//! crossings, only the flags of a nucleus that had one; and the per-element SMC and DBS
//! currents are rewritten only for a lane whose current changed. Nothing is allocated per
//! step, except when a spike list outgrows its capacity.
//!
//! Speed work keeps every bit: the test `every_bit_is_as_recorded_on_every_instruction_set`
//! hashes every potential and spike of a few runs on each instruction set the machine has and
//! compares them with hashes recorded from the version before any speed work. An operation may be
//! reordered against independent ones (the exponentials of each gating function run in
//! lockstep, see `fast_exp_lockstep`) or skipped when its result is already in place, but
//! every value is computed by the same operations as before.
//!
//! What the compiler does with these loops is fragile: on AVX-512 each of the thalamus,
//! STN, GPe and GPi loops must vectorise across elements (8 per register). Check with
//! `objdump -d` that each loop still has its `vdivpd` on `zmm` registers after a change to a
//! loop body. The restructurings tried for speed, and why none was kept, are in
//! `docs/experiment-log.md`.
//!
//! The gating functions are the published ones, rewritten to share exponentials where two
//! differ only by a constant factor (`exp((V+84)/4) = exp((V+41)/4) e^10.75`) and to divide
//! once per time constant (`1/tau = (1+e)/(101+e)` for `tau = 1 + 100/(1+e)`). These are
//! rounding-level changes; the golden tests check that the traces and spike counts still
//! match the published code.
//!
//! The file is long (about a thousand lines) on purpose: the state layout, the gating
//! functions, the four nucleus loops and the per-instruction-set compiled step are one
//! kernel. rustc partitions a crate into codegen units by module; kept in one module, what
//! LLVM inlines and vectorises (the `objdump` check above, the speed recorded in
//! `docs/experiment-log.md`) does not depend on how the release build splits the crate.

use serde::{Deserialize, Serialize};

use super::Nucleus;
use super::fast_exp::{ExpKind, Exponential, FastExponential, LibmExponential};
use super::inputs::{InitialState, SmcInput, SmcPulses};
use super::params::*;
use crate::EnvError;

/// Every array of a [`NetworkState`] that carries a lane's state from one step to the next
/// (not the per-step scratch), shared or mutable: `state_arrays!(state)`,
/// `state_arrays!(mut state)`.
macro_rules! state_arrays {
    (mut $state:expr) => {
        state_arrays!(@[mut] $state)
    };
    ($state:expr) => {
        state_arrays!(@[] $state)
    };
    (@[$($mut:tt)?] $state:expr) => {{
        let state = & $($mut)? $state;
        let (th, stn) = (& $($mut)? state.th, & $($mut)? state.stn);
        let (gpe, gpi) = (& $($mut)? state.gpe, & $($mut)? state.gpi);
        [
            & $($mut)? th.v, & $($mut)? th.h, & $($mut)? th.r,
            & $($mut)? stn.v, & $($mut)? stn.n, & $($mut)? stn.h, & $($mut)? stn.r,
            & $($mut)? stn.c, & $($mut)? stn.ca, & $($mut)? stn.s, & $($mut)? stn.z,
            & $($mut)? stn.i_app,
            & $($mut)? gpe.v, & $($mut)? gpe.n, & $($mut)? gpe.h, & $($mut)? gpe.r,
            & $($mut)? gpe.ca, & $($mut)? gpe.s, & $($mut)? gpe.z, & $($mut)? gpe.i_app,
            & $($mut)? gpi.v, & $($mut)? gpi.n, & $($mut)? gpi.h, & $($mut)? gpi.r,
            & $($mut)? gpi.ca, & $($mut)? gpi.s, & $($mut)? gpi.z, & $($mut)? gpi.i_app,
        ]
    }};
}

/// One network of a batch: its condition, initial state and SMC pulse train.
#[derive(Debug, Clone, PartialEq)]
pub struct LaneSetup {
    /// Healthy or Parkinsonian.
    pub condition: Condition,
    /// Initial potentials and GPe heterogeneity; its length sets the network size.
    pub initial: InitialState,
    /// The SMC pulses into the thalamus.
    pub smc: SmcPulses,
}

/// B networks of the same size stepped together. Serialisable, so an environment that holds
/// one can be checkpointed mid-episode; the compiled kernel is chosen again on load.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BatchedNetwork {
    n_neurons: usize,
    n_lanes: usize,
    /// The sample each lane's state is at: time `sample * DT_MS`. Lanes advance together,
    /// except those a [`BatchedNetwork::step_some`] holds back.
    samples: Vec<u64>,
    state: NetworkState,
    smc: Vec<SmcInput>,
    /// Spike samples, indexed by `(lane * 4 + nucleus) * n_neurons + neuron`.
    spikes: Vec<Vec<u64>>,
    kernel: Kernel,
    /// The held-back lanes' state while a [`BatchedNetwork::step_some`] runs; scratch.
    #[serde(skip)]
    held: Vec<f64>,
}

impl BatchedNetwork {
    /// Builds one lane per setup. All setups must have the same number of neurons (>= 1).
    pub fn new(lanes: &[LaneSetup], exp: ExpKind) -> Result<Self, EnvError> {
        let Some(first) = lanes.first() else {
            return Err(EnvError::InvalidConfig {
                key: "lanes".into(),
                message: "a batch needs at least one network".into(),
            });
        };
        let n_neurons = first.initial.n_neurons();
        for (lane, setup) in lanes.iter().enumerate() {
            let initial = &setup.initial;
            initial.validate()?;
            if initial.n_neurons() != n_neurons {
                return Err(EnvError::InvalidConfig {
                    key: format!("lanes[{lane}].initial"),
                    message: format!(
                        "has {} neurons per nucleus; lane 0 has {n_neurons}",
                        initial.n_neurons()
                    ),
                });
            }
        }
        let n_lanes = lanes.len();
        let len = n_neurons * n_lanes;
        let mut state = NetworkState::zeroed(n_neurons, n_lanes);
        // The padding elements run as copies of neuron 0 of lane 0 without synaptic input;
        // nothing reads them.
        let elements = (0..n_lanes)
            .flat_map(|lane| {
                (0..n_neurons).map(move |neuron| (neuron * n_lanes + lane, lane, neuron))
            })
            .chain((len..state.padded_len()).map(|element| (element, 0, 0)));
        for (element, lane, neuron) in elements {
            match exp {
                ExpKind::Fast => {
                    state.set_at_rest::<FastExponential>(element, &lanes[lane], neuron)
                }
                ExpKind::Libm => {
                    state.set_at_rest::<LibmExponential>(element, &lanes[lane], neuron)
                }
            }
        }
        Ok(Self {
            n_neurons,
            n_lanes,
            samples: vec![0; n_lanes],
            state,
            smc: lanes
                .iter()
                .map(|setup| SmcInput::new(&setup.smc))
                .collect(),
            spikes: vec![Vec::new(); n_lanes * Nucleus::ALL.len() * n_neurons],
            kernel: Kernel::detect(exp),
            held: Vec::new(),
        })
    }

    /// Neurons per nucleus.
    pub fn n_neurons(&self) -> usize {
        self.n_neurons
    }

    /// Networks in the batch.
    pub fn n_lanes(&self) -> usize {
        self.n_lanes
    }

    /// The sample the state of `lane` is at (0 before the first step).
    pub fn sample(&self, lane: usize) -> u64 {
        self.samples[lane]
    }

    /// Simulated time of `lane`, ms.
    pub fn time_ms(&self, lane: usize) -> f64 {
        self.samples[lane] as f64 * DT_MS
    }

    /// Advances every network by one step of [`DT_MS`]. `dbs_current[lane]` is the DBS
    /// current (uA/cm^2) of each network at its new sample, e.g. from a
    /// [`DbsTrain`](super::DbsTrain); the SMC current comes from each lane's pulse train.
    pub fn step(&mut self, dbs_current: &[f64]) -> Result<(), EnvError> {
        self.check_lanes(dbs_current.len())?;
        self.advance_lanes(dbs_current, None);
        Ok(())
    }

    /// [`BatchedNetwork::step`] for the lanes where `active` is true; the others stay exactly
    /// as they are (state, spikes, sample), as if they were not in the batch.
    pub fn step_some(&mut self, dbs_current: &[f64], active: &[bool]) -> Result<(), EnvError> {
        self.check_lanes(dbs_current.len())?;
        self.check_lanes(active.len())?;
        if active.iter().all(|&a| a) {
            self.advance_lanes(dbs_current, None);
        } else {
            self.advance_lanes(dbs_current, Some(active));
        }
        Ok(())
    }

    fn check_lanes(&self, found: usize) -> Result<(), EnvError> {
        if found == self.n_lanes {
            Ok(())
        } else {
            Err(EnvError::LaneCountMismatch {
                expected: self.n_lanes,
                found,
            })
        }
    }

    /// One step of the lanes in `active` (all without it). The kernel runs every element, so
    /// a held-back lane is saved before it and put back after it.
    fn advance_lanes(&mut self, dbs_current: &[f64], active: Option<&[bool]>) {
        let lanes = self.n_lanes;
        let is_active = |lane: usize| active.is_none_or(|active| active[lane]);
        // The per-element currents are rewritten only for the lanes whose current changed:
        // the pulses change it a few times per period, and the copies cost more than
        // the comparison. (A held lane's current does not matter: its state is put back.)
        let n_neurons = self.n_neurons;
        let set_lane = |per_element: &mut [f64], lane: usize, current: f64| {
            if per_element[lane].to_bits() != current.to_bits() {
                for neuron in 0..n_neurons {
                    per_element[neuron * lanes + lane] = current;
                }
            }
        };
        for (lane, smc) in self.smc.iter_mut().enumerate() {
            if is_active(lane) {
                set_lane(
                    &mut self.state.i_stim,
                    lane,
                    smc.current_at(self.samples[lane] + 1),
                );
            }
        }
        for (lane, &current) in dbs_current.iter().enumerate() {
            set_lane(&mut self.state.i_dbs, lane, current);
        }
        let held_lanes = || (0..lanes).filter(|&lane| !is_active(lane));
        self.held.clear();
        for lane in held_lanes() {
            for array in state_arrays!(self.state) {
                self.held
                    .extend((0..self.n_neurons).map(|neuron| array[neuron * lanes + lane]));
            }
        }
        let fired = self.kernel.run(&mut self.state);
        let mut held = self.held.iter();
        for lane in held_lanes() {
            for array in state_arrays!(mut self.state) {
                for neuron in 0..self.n_neurons {
                    array[neuron * lanes + lane] = *held.next().expect("saved above");
                }
            }
        }
        for (lane, sample) in self.samples.iter_mut().enumerate() {
            if is_active(lane) {
                *sample += 1;
            }
        }
        // A held-back lane's flags belong to the step just undone: they are skipped.
        for nucleus in Nucleus::ALL.into_iter().filter(|&n| fired[n as usize] > 0) {
            let flags = &self.state.fired[nucleus as usize][..n_neurons * lanes];
            for element in flags
                .iter()
                .enumerate()
                .filter_map(|(e, &f)| f.then_some(e))
            {
                let (neuron, lane) = (element / lanes, element % lanes);
                if is_active(lane) {
                    let index = self.spike_index(lane, nucleus, neuron);
                    self.spikes[index].push(self.samples[lane]);
                }
            }
        }
    }

    /// Makes `lane` a copy of `source_lane` of `source` (state, SMC train, spikes, sample),
    /// e.g. to start a lane's new episode from a network warmed up elsewhere. Both networks
    /// must have the same size and exponential.
    pub fn copy_lane_from(
        &mut self,
        lane: usize,
        source: &BatchedNetwork,
        source_lane: usize,
    ) -> Result<(), EnvError> {
        if !self.same_model(source) {
            return Err(EnvError::InvalidConfig {
                key: "lanes".into(),
                message: format!(
                    "cannot copy a lane of {} neurons ({:?} exp) into a batch of {} ({:?})",
                    source.n_neurons, source.kernel.exp, self.n_neurons, self.kernel.exp
                ),
            });
        }
        for (lane, lanes) in [(lane, self.n_lanes), (source_lane, source.n_lanes)] {
            if lane >= lanes {
                return Err(EnvError::InvalidConfig {
                    key: "lane".into(),
                    message: format!("lane {lane} of a batch of {lanes}"),
                });
            }
        }
        let (lanes, source_lanes) = (self.n_lanes, source.n_lanes);
        for (to, from) in state_arrays!(mut self.state)
            .into_iter()
            .zip(state_arrays!(source.state))
        {
            for neuron in 0..self.n_neurons {
                to[neuron * lanes + lane] = from[neuron * source_lanes + source_lane];
            }
        }
        self.smc[lane] = source.smc[source_lane].clone();
        self.samples[lane] = source.samples[source_lane];
        for nucleus in Nucleus::ALL {
            for neuron in 0..self.n_neurons {
                let to = self.spike_index(lane, nucleus, neuron);
                let from = source.spike_index(source_lane, nucleus, neuron);
                self.spikes[to].clone_from(&source.spikes[from]);
            }
        }
        Ok(())
    }

    /// Whether `other`'s networks have this batch's size and exponential, so that
    /// [`BatchedNetwork::copy_lane_from`] can take its lanes.
    pub fn same_model(&self, other: &BatchedNetwork) -> bool {
        other.n_neurons == self.n_neurons && other.kernel.exp == self.kernel.exp
    }

    /// `lane` alone, as a batch of one: what [`BatchedNetwork::copy_lane_from`] copies
    /// (the padding is zeros; nothing reads it).
    pub fn single_lane(&self, lane: usize) -> Result<BatchedNetwork, EnvError> {
        let Some(smc) = self.smc.get(lane) else {
            return Err(EnvError::InvalidConfig {
                key: "lane".into(),
                message: format!("lane {lane} of a batch of {}", self.n_lanes),
            });
        };
        let mut single = BatchedNetwork {
            n_neurons: self.n_neurons,
            n_lanes: 1,
            samples: vec![0],
            state: NetworkState::zeroed(self.n_neurons, 1),
            smc: vec![smc.clone()],
            spikes: vec![Vec::new(); Nucleus::ALL.len() * self.n_neurons],
            kernel: self.kernel,
            held: Vec::new(),
        };
        single.copy_lane_from(0, self, lane)?;
        Ok(single)
    }

    /// The membrane potential of one neuron, mV.
    pub fn potential(&self, nucleus: Nucleus, lane: usize, neuron: usize) -> f64 {
        self.state.potentials(nucleus)[neuron * self.n_lanes + lane]
    }

    /// Writes the membrane potentials of every neuron of `nucleus` in `lane` into `out`
    /// (length `n_neurons`), mV.
    pub fn potentials_into(&self, nucleus: Nucleus, lane: usize, out: &mut [f64]) {
        let potentials = self.state.potentials(nucleus);
        for (neuron, value) in out.iter_mut().enumerate().take(self.n_neurons) {
            *value = potentials[neuron * self.n_lanes + lane];
        }
    }

    /// The samples at which `neuron` of `nucleus` in `lane` spiked (crossed
    /// [`Nucleus::spike_threshold_mv`] upward: below at the sample before, above at this
    /// one), in increasing order. The time of sample k is `k * DT_MS`.
    pub fn spike_samples(&self, lane: usize, nucleus: Nucleus, neuron: usize) -> &[u64] {
        &self.spikes[self.spike_index(lane, nucleus, neuron)]
    }

    /// The spike samples of every neuron of `nucleus` in `lane`, indexed by neuron (each as
    /// [`BatchedNetwork::spike_samples`]), for the read-outs that take all neurons at once.
    pub fn nucleus_spike_samples(&self, lane: usize, nucleus: Nucleus) -> &[Vec<u64>] {
        let first = self.spike_index(lane, nucleus, 0);
        &self.spikes[first..first + self.n_neurons]
    }

    /// Forgets the spikes of `lane` recorded before `sample`, so that a long closed-loop run
    /// keeps only the span its read-outs still look at (the lists keep their capacity).
    pub fn forget_spikes_before(&mut self, lane: usize, sample: u64) {
        let first = self.spike_index(lane, Nucleus::Thalamus, 0);
        let per_lane = Nucleus::ALL.len() * self.n_neurons;
        for samples in &mut self.spikes[first..first + per_lane] {
            let n_old = samples.partition_point(|&k| k < sample);
            samples.drain(..n_old);
        }
    }

    fn spike_index(&self, lane: usize, nucleus: Nucleus, neuron: usize) -> usize {
        (lane * Nucleus::ALL.len() + nucleus as usize) * self.n_neurons + neuron
    }
}

/// The element arrays are padded to a multiple of this, the number of f64 in an AVX-512
/// register, so that the vector loops have no scalar tail.
const PAD_TO: usize = 8;

/// Every state variable, per-element constants and per-step scratch, in the lane-major
/// layout: `n_neurons * n_lanes` elements, padded to a multiple of [`PAD_TO`].
#[derive(Debug, Clone, Serialize, Deserialize)]
struct NetworkState {
    n_neurons: usize,
    n_lanes: usize,
    th: Thalamus,
    stn: Subthalamic,
    gpe: Pallidal,
    gpi: Pallidal,
    /// SMC current of this step, per element.
    i_stim: Vec<f64>,
    /// DBS current of this step, per element.
    i_dbs: Vec<f64>,
    /// `S3_i + S3_{i+1}`, the GPe input of STN neuron i, from the start of the step.
    gpe_to_stn: Vec<f64>,
    /// `S2_i + S2_{i-1}`, the STN input of GPe and GPi neuron i.
    stn_to_gp: Vec<f64>,
    /// `S3_{i+1} + S3_{i-2}`, the GPe input of GPe and GPi neuron i.
    gpe_to_gp: Vec<f64>,
    /// Per nucleus, whether each element spiked in the last step (see
    /// [`Nucleus::spike_threshold_mv`]), set by the kernel, which sees V before and after.
    fired: [Vec<bool>; 4],
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Thalamus {
    v: Vec<f64>,
    h: Vec<f64>,
    r: Vec<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Subthalamic {
    v: Vec<f64>,
    n: Vec<f64>,
    h: Vec<f64>,
    r: Vec<f64>,
    c: Vec<f64>,
    ca: Vec<f64>,
    /// Synaptic output S2 and its auxiliary Z2 (alpha synapse).
    s: Vec<f64>,
    z: Vec<f64>,
    i_app: Vec<f64>,
}

/// GPe or GPi. `z` is used by the GPi's alpha synapse only (the GPe synapse is first order).
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Pallidal {
    v: Vec<f64>,
    n: Vec<f64>,
    h: Vec<f64>,
    r: Vec<f64>,
    ca: Vec<f64>,
    s: Vec<f64>,
    z: Vec<f64>,
    /// Applied current, including the GPe heterogeneity term.
    i_app: Vec<f64>,
}

impl NetworkState {
    fn zeroed(n_neurons: usize, n_lanes: usize) -> Self {
        let padded_len = (n_neurons * n_lanes).div_ceil(PAD_TO) * PAD_TO;
        let zeros = || vec![0.0; padded_len];
        let pallidal = || Pallidal {
            v: zeros(),
            n: zeros(),
            h: zeros(),
            r: zeros(),
            ca: zeros(),
            s: zeros(),
            z: zeros(),
            i_app: zeros(),
        };
        Self {
            n_neurons,
            n_lanes,
            th: Thalamus {
                v: zeros(),
                h: zeros(),
                r: zeros(),
            },
            stn: Subthalamic {
                v: zeros(),
                n: zeros(),
                h: zeros(),
                r: zeros(),
                c: zeros(),
                ca: zeros(),
                s: zeros(),
                z: zeros(),
                i_app: zeros(),
            },
            gpe: pallidal(),
            gpi: pallidal(),
            i_stim: zeros(),
            i_dbs: zeros(),
            gpe_to_stn: zeros(),
            stn_to_gp: zeros(),
            gpe_to_gp: zeros(),
            fired: std::array::from_fn(|_| vec![false; padded_len]),
        }
    }

    /// The published initial state of one element: V as given, N, H, R, C at their steady
    /// state for V, CA = 0.1, synapses at rest.
    fn set_at_rest<E: Exponential>(&mut self, element: usize, setup: &LaneSetup, neuron: usize) {
        let initial = &setup.initial;
        let v = initial.v_th[neuron];
        let gates = th_gates::<E>(v);
        self.th.v[element] = v;
        self.th.h[element] = gates.h_inf;
        self.th.r[element] = gates.r_inf;

        let v = initial.v_stn[neuron];
        let gates = stn_gates::<E>(v, 0.0, INITIAL_CA);
        let stn = &mut self.stn;
        stn.v[element] = v;
        stn.n[element] = gates.n_inf;
        stn.h[element] = gates.h_inf;
        stn.r[element] = gates.r_inf;
        stn.c[element] = gates.c_inf;
        stn.ca[element] = INITIAL_CA;
        stn.i_app[element] = setup.condition.stn_applied_current();

        let gp_applied = [
            setup.condition.gpe_applied_current() + initial.r_gpe[neuron],
            setup.condition.gpi_applied_current(),
        ];
        let gp_potentials = [initial.v_gpe[neuron], initial.v_gpi[neuron]];
        for ((gp, v), i_app) in [&mut self.gpe, &mut self.gpi]
            .into_iter()
            .zip(gp_potentials)
            .zip(gp_applied)
        {
            let gates = gp_gates::<E>(v, INITIAL_CA);
            gp.v[element] = v;
            gp.n[element] = gates.n_inf;
            gp.h[element] = gates.h_inf;
            gp.r[element] = gates.r_inf;
            gp.ca[element] = INITIAL_CA;
            gp.i_app[element] = i_app;
        }
    }

    fn padded_len(&self) -> usize {
        self.th.v.len()
    }

    /// The potentials of the real elements (without the padding).
    fn potentials(&self, nucleus: Nucleus) -> &[f64] {
        let potentials = match nucleus {
            Nucleus::Thalamus => &self.th.v,
            Nucleus::Stn => &self.stn.v,
            Nucleus::Gpe => &self.gpe.v,
            Nucleus::Gpi => &self.gpi.v,
        };
        &potentials[..self.n_neurons * self.n_lanes]
    }

    /// The ring couplings from the synaptic outputs at the start of the step (neighbour
    /// indices wrap around the ring of n neurons).
    #[inline(always)]
    fn couple(&mut self) {
        let (n, lanes) = (self.n_neurons, self.n_lanes);
        let lanes_of = |neuron: usize| neuron * lanes..(neuron + 1) * lanes;
        for neuron in 0..n {
            let here = lanes_of(neuron);
            let next = &self.gpe.s[lanes_of((neuron + 1) % n)];
            let prev = &self.stn.s[lanes_of((neuron + n - 1) % n)];
            let second_prev = &self.gpe.s[lanes_of((neuron + 2 * n - 2) % n)];
            let gpe_here = &self.gpe.s[here.clone()];
            let stn_here = &self.stn.s[here.clone()];
            let gpe_to_stn = &mut self.gpe_to_stn[here.clone()];
            let stn_to_gp = &mut self.stn_to_gp[here.clone()];
            let gpe_to_gp = &mut self.gpe_to_gp[here];
            for lane in 0..lanes {
                gpe_to_stn[lane] = gpe_here[lane] + next[lane];
                stn_to_gp[lane] = stn_here[lane] + prev[lane];
                gpe_to_gp[lane] = next[lane] + second_prev[lane];
            }
        }
    }
}

/// Thalamic gating at V (the `tau`s as reciprocals).
struct ThGates {
    m_inf: f64,
    h_inf: f64,
    p_inf: f64,
    r_inf: f64,
    inv_tau_h: f64,
    inv_tau_r: f64,
}

#[inline(always)]
fn th_gates<E: Exponential>(v: f64) -> ThGates {
    let [e_h, e_a_h, e_m, e_p, e_b_h, e_tau_r] = E::exp([
        (v + 41.0) * 0.25,
        (v + 46.0) * (-1.0 / 18.0),
        (v + 37.0) * (-1.0 / 7.0),
        (v + 60.0) * (-1.0 / 6.2),
        (v + 23.0) * (-1.0 / 5.0),
        (v + 25.0) * (-1.0 / 10.5),
    ]);
    let a_h = 0.128 * e_a_h;
    let m_inf = 1.0 / (1.0 + e_m);
    let h_inf = 1.0 / (1.0 + e_h);
    let p_inf = 1.0 / (1.0 + e_p);
    // exp((V+84)/4) = exp((V+41)/4) e^(43/4).
    let r_inf = 1.0 / (1.0 + e_h * 46_630.028_453_524_326);
    let inv_b_h_denominator = 1.0 / (1.0 + e_b_h);
    let inv_tau_r = 1.0 / (0.15 * (28.0 + e_tau_r));
    ThGates {
        m_inf,
        h_inf,
        p_inf,
        r_inf,
        // tau_h = 1/(a_h + b_h) with b_h = 4/(1 + exp(-(V+23)/5)).
        inv_tau_h: a_h + 4.0 * inv_b_h_denominator,
        inv_tau_r,
    }
}

/// STN gating at V, b_inf at the T-current gate R, and the AHP factor CA/(CA + k1).
struct StnGates {
    m_inf: f64,
    h_inf: f64,
    n_inf: f64,
    r_inf: f64,
    a_inf: f64,
    b_inf: f64,
    c_inf: f64,
    inv_tau_n: f64,
    inv_tau_h: f64,
    inv_tau_r: f64,
    inv_tau_c: f64,
    ahp_fraction: f64,
}

/// sig(4) = 1/(1 + e^4), the offset that makes b_inf(0) = 0.
const STN_B_INF_OFFSET: f64 = 0.017_986_209_962_091_56;

#[inline(always)]
fn stn_gates<E: Exponential>(v: f64, r: f64, ca: f64) -> StnGates {
    // tau_n and tau_c share e_80 = exp((V+80)/26).
    let [e_n, e_80, e_57, e_68, e_m, e_h, e_r, e_a, e_b] = E::exp([
        (v + 32.0) * (-1.0 / 8.0),
        (v + 80.0) * (1.0 / 26.0),
        (v + 57.0) * (1.0 / 3.0),
        (v - 68.0) * (1.0 / 2.2),
        (v + 30.0) * (-1.0 / 15.0),
        (v + 39.0) * (1.0 / 3.1),
        (v + 67.0) * 0.5,
        (v + 63.0) * (-1.0 / 7.8),
        (r - 0.4) * -10.0,
    ]);
    let m_inf = 1.0 / (1.0 + e_m);
    let h_inf = 1.0 / (1.0 + e_h);
    let n_inf = 1.0 / (1.0 + e_n);
    let r_inf = 1.0 / (1.0 + e_r);
    let a_inf = 1.0 / (1.0 + e_a);
    let b_sig = 1.0 / (1.0 + e_b);
    // exp(-(V+20)/8) = exp(-(V+32)/8) e^1.5.
    let c_inf = 1.0 / (1.0 + e_n * 4.481_689_070_338_064_5);
    let inv_ca_k1 = 1.0 / (ca + STN_K1);
    // tau_n = 1 + 100/(1+e), tau_c = 1 + 10/(1+e), tau_h = 1 + 500/(1+e),
    // tau_r = 7.1 + 17.5/(1+e) = (24.6 + 7.1 e)/(1+e).
    let inv_tau_n = 1.0 / (101.0 + e_80);
    let inv_tau_c = 1.0 / (11.0 + e_80);
    let inv_tau_h = 1.0 / (501.0 + e_57);
    let inv_tau_r = 1.0 / (24.6 + 7.1 * e_68);
    StnGates {
        m_inf,
        h_inf,
        n_inf,
        r_inf,
        a_inf,
        b_inf: b_sig - STN_B_INF_OFFSET,
        c_inf,
        inv_tau_n: (1.0 + e_80) * inv_tau_n,
        inv_tau_c: (1.0 + e_80) * inv_tau_c,
        inv_tau_h: (1.0 + e_57) * inv_tau_h,
        inv_tau_r: (1.0 + e_68) * inv_tau_r,
        ahp_fraction: ca * inv_ca_k1,
    }
}

/// GPe/GPi gating at V, the AHP factor CA/(CA + k1), and `e = exp((V+57)/2)` from which the
/// GPe synaptic activation follows.
struct GpGates {
    m_inf: f64,
    h_inf: f64,
    n_inf: f64,
    r_inf: f64,
    a_inf: f64,
    s_inf: f64,
    inv_tau: f64,
    ahp_fraction: f64,
    e_half: f64,
}

#[inline(always)]
fn gp_gates<E: Exponential>(v: f64, ca: f64) -> GpGates {
    // r_inf, a_inf, s_inf and H_inf(V - 20) all have slope 1/2: one exponential,
    // e_half = exp((V+57)/2), with exp((V+70)/2) = e e^6.5, exp(-(V+35)/2) = e^11 / e and
    // exp(-(V+37)/2) = e^10 / e.
    let [e_h, e_half, e_m, e_n] = E::exp([
        (v + 58.0) * (1.0 / 12.0),
        (v + 57.0) * 0.5,
        (v + 37.0) * (-1.0 / 10.0),
        (v + 50.0) * (-1.0 / 14.0),
    ]);
    // exp((V+40)/12) = exp((V+58)/12) e^-1.5; tau = 0.05 + 0.27/(1+e) = (0.32 + 0.05 e)/(1+e).
    let e_tau = e_h * 0.223_130_160_148_429_82;
    let m_inf = 1.0 / (1.0 + e_m);
    let h_inf = 1.0 / (1.0 + e_h);
    let n_inf = 1.0 / (1.0 + e_n);
    let r_inf = 1.0 / (1.0 + e_half * 665.141_633_044_361_8);
    let inv_a = 1.0 / (1.0 + e_half);
    let inv_s = 1.0 / (e_half + 59_874.141_715_197_82);
    let inv_tau = 1.0 / (0.32 + 0.05 * e_tau);
    let inv_ca_k1 = 1.0 / (ca + GP_K1);
    GpGates {
        m_inf,
        h_inf,
        n_inf,
        r_inf,
        a_inf: e_half * inv_a,
        s_inf: e_half * inv_s,
        inv_tau: (1.0 + e_tau) * inv_tau,
        ahp_fraction: ca * inv_ca_k1,
        e_half,
    }
}

/// The GPe synaptic activation H_inf(V - theta) = 1/(1 + exp(-(V+37)/2)), from
/// `e_half = exp((V+57)/2)`.
#[inline(always)]
fn gpe_synaptic_activation(e_half: f64) -> f64 {
    e_half / (e_half + 22_026.465_794_806_718)
}

/// Whether a potential went from `v` to `v_new` across `threshold` upward (below, then above).
#[inline(always)]
fn crossed_upward(v: f64, v_new: f64, threshold: f64) -> bool {
    v < threshold && v_new > threshold
}

/// One Euler step of an alpha synapse (S, Z) driven by a spike between `v` and `v_new`:
/// S <- S + dt Z, then Z <- Z + dt (u - 2Z/tau - S/tau^2) with the new S.
#[inline(always)]
fn alpha_synapse(s: &mut f64, z: &mut f64, v: f64, v_new: f64, impulse: f64) {
    let u = if crossed_upward(v, v_new, ALPHA_TRIGGER_MV) {
        impulse
    } else {
        0.0
    };
    let s_new = *s + DT_MS * *z;
    *z += DT_MS * (u - (2.0 / ALPHA_TAU) * *z - (1.0 / (ALPHA_TAU * ALPHA_TAU)) * s_new);
    *s = s_new;
}

#[inline(always)]
fn step_thalamus<E: Exponential>(
    th: &mut Thalamus,
    gpi_s: &[f64],
    i_stim: &[f64],
    fired: &mut [bool],
) -> usize {
    let len = th.v.len();
    let (v, h, r) = (&mut th.v[..len], &mut th.h[..len], &mut th.r[..len]);
    let (gpi_s, i_stim, fired) = (&gpi_s[..len], &i_stim[..len], &mut fired[..len]);
    let mut n_fired = 0;
    for i in 0..len {
        let g = th_gates::<E>(v[i]);
        let i_l = TH_G_L * (v[i] - TH_E_L);
        let i_na = TH_G_NA * (g.m_inf * g.m_inf * g.m_inf) * h[i] * (v[i] - TH_E_NA);
        let k_gate = 0.75 * (1.0 - h[i]);
        let i_k = TH_G_K * (k_gate * k_gate * k_gate * k_gate) * (v[i] - TH_E_K);
        let i_t = TH_G_T * (g.p_inf * g.p_inf) * r[i] * (v[i] - TH_E_T);
        let i_gpi = 1.4 * G_GPI_TH * (v[i] - E_GPI_TH) * gpi_s[i];
        let v_new = v[i] + DT_MS * (-i_l - i_k - i_na - i_t - i_gpi + i_stim[i]);
        h[i] += DT_MS * ((g.h_inf - h[i]) * g.inv_tau_h);
        r[i] += DT_MS * ((g.r_inf - r[i]) * g.inv_tau_r);
        fired[i] = crossed_upward(v[i], v_new, Nucleus::Thalamus.spike_threshold_mv());
        n_fired += usize::from(fired[i]);
        v[i] = v_new;
    }
    n_fired
}

#[inline(always)]
fn step_stn<E: Exponential>(
    stn: &mut Subthalamic,
    gpe_to_stn: &[f64],
    i_dbs: &[f64],
    fired: &mut [bool],
) -> usize {
    let len = stn.v.len();
    let (v, n, h) = (&mut stn.v[..len], &mut stn.n[..len], &mut stn.h[..len]);
    let (r, c, ca) = (&mut stn.r[..len], &mut stn.c[..len], &mut stn.ca[..len]);
    let (s, z, i_app) = (&mut stn.s[..len], &mut stn.z[..len], &stn.i_app[..len]);
    let (gpe_to_stn, i_dbs, fired) = (&gpe_to_stn[..len], &i_dbs[..len], &mut fired[..len]);
    let mut n_fired = 0;
    for i in 0..len {
        let v_old = v[i];
        let g = stn_gates::<E>(v_old, r[i], ca[i]);
        let i_l = STN_G_L * (v_old - STN_E_L);
        let i_k = STN_G_K * (n[i] * n[i] * n[i] * n[i]) * (v_old - STN_E_K);
        let i_na = STN_G_NA * (g.m_inf * g.m_inf * g.m_inf) * h[i] * (v_old - STN_E_NA);
        let i_t =
            STN_G_T * (g.a_inf * g.a_inf * g.a_inf) * (g.b_inf * g.b_inf) * (v_old - STN_E_CA);
        let i_ca = STN_G_CA * (c[i] * c[i]) * (v_old - STN_E_CA);
        let i_ahp = STN_G_AHP * (v_old - STN_E_K) * g.ahp_fraction;
        let i_gpe = 0.5 * (G_GPE_STN * (v_old - E_GPE_STN) * gpe_to_stn[i]);
        let v_new =
            v_old + DT_MS * (-i_l - i_k - i_na - i_t - i_ca - i_ahp - i_gpe + i_app[i] + i_dbs[i]);
        n[i] += DT_MS * (0.75 * (g.n_inf - n[i]) * g.inv_tau_n);
        h[i] += DT_MS * (0.75 * (g.h_inf - h[i]) * g.inv_tau_h);
        r[i] += DT_MS * (0.2 * (g.r_inf - r[i]) * g.inv_tau_r);
        ca[i] += DT_MS * (3.75e-5 * (-i_ca - i_t - STN_K_CA * ca[i]));
        c[i] += DT_MS * (0.08 * (g.c_inf - c[i]) * g.inv_tau_c);
        alpha_synapse(&mut s[i], &mut z[i], v_old, v_new, STN_ALPHA_IMPULSE);
        fired[i] = crossed_upward(v_old, v_new, Nucleus::Stn.spike_threshold_mv());
        n_fired += usize::from(fired[i]);
        v[i] = v_new;
    }
    n_fired
}

/// The output synapse of a pallidal nucleus.
#[derive(Clone, Copy)]
enum PallidalOutput {
    /// GPe: dS/dt = A (1 - S) H_inf(V - theta) - B S.
    FirstOrder,
    /// GPi: an alpha synapse.
    Alpha,
}

#[inline(always)]
fn step_pallidal<E: Exponential>(
    gp: &mut Pallidal,
    stn_to_gp: &[f64],
    gpe_to_gp: &[f64],
    output: PallidalOutput,
    fired: &mut [bool],
) -> usize {
    const _: () = assert!(Nucleus::Gpe.spike_threshold_mv() == Nucleus::Gpi.spike_threshold_mv());
    // GPe and GPi receive the same conductances and reversal potentials.
    const _: () = assert!(G_STN_GPE == G_STN_GPI && E_STN_GPE == E_STN_GPI);
    const _: () = assert!(G_GPE_GPE == G_GPE_GPI && E_GPE_GPE == E_GPE_GPI);
    let len = gp.v.len();
    let (v, n, h) = (&mut gp.v[..len], &mut gp.n[..len], &mut gp.h[..len]);
    let (r, ca, s) = (&mut gp.r[..len], &mut gp.ca[..len], &mut gp.s[..len]);
    let (z, i_app) = (&mut gp.z[..len], &gp.i_app[..len]);
    let (stn_to_gp, gpe_to_gp) = (&stn_to_gp[..len], &gpe_to_gp[..len]);
    let fired = &mut fired[..len];
    let mut n_fired = 0;
    for i in 0..len {
        let v_old = v[i];
        let g = gp_gates::<E>(v_old, ca[i]);
        let i_l = GP_G_L * (v_old - GP_E_L);
        let i_k = GP_G_K * (n[i] * n[i] * n[i] * n[i]) * (v_old - GP_E_K);
        let i_na = GP_G_NA * (g.m_inf * g.m_inf * g.m_inf) * h[i] * (v_old - GP_E_NA);
        let i_t = GP_G_T * (g.a_inf * g.a_inf * g.a_inf) * r[i] * (v_old - GP_E_CA);
        let i_ca = GP_G_CA * (g.s_inf * g.s_inf) * (v_old - GP_E_CA);
        let i_ahp = GP_G_AHP * (v_old - GP_E_K) * g.ahp_fraction;
        let i_stn = 0.5 * (G_STN_GPE * (v_old - E_STN_GPE) * stn_to_gp[i]);
        let i_gpe = 0.5 * (G_GPE_GPE * (v_old - E_GPE_GPE) * gpe_to_gp[i]);
        let v_new =
            v_old + DT_MS * (-i_l - i_k - i_na - i_t - i_ca - i_ahp - i_stn - i_gpe + i_app[i]);
        n[i] += DT_MS * (0.1 * (g.n_inf - n[i]) * g.inv_tau);
        h[i] += DT_MS * (0.05 * (g.h_inf - h[i]) * g.inv_tau);
        r[i] += DT_MS * ((g.r_inf - r[i]) * (1.0 / GP_TAU_R));
        ca[i] += DT_MS * (1e-4 * (-i_ca - i_t - GP_K_CA * ca[i]));
        match output {
            PallidalOutput::FirstOrder => {
                s[i] += DT_MS
                    * (GPE_SYN_A * (1.0 - s[i]) * gpe_synaptic_activation(g.e_half)
                        - GPE_SYN_B * s[i]);
            }
            PallidalOutput::Alpha => {
                alpha_synapse(&mut s[i], &mut z[i], v_old, v_new, GPI_ALPHA_IMPULSE)
            }
        }
        fired[i] = crossed_upward(v_old, v_new, Nucleus::Gpe.spike_threshold_mv());
        n_fired += usize::from(fired[i]);
        v[i] = v_new;
    }
    n_fired
}

/// Potentials for which every exponential of the gating functions has its argument in
/// [`FAST_EXP_RANGE`](super::fast_exp::FAST_EXP_RANGE): each argument is affine in V (the STN's b_inf gate: in R, see
/// [`STN_R_IN_RANGE`]), so the ends decide, and the test
/// `every_exponential_argument_is_in_range_for_the_guarded_state` checks them. The model's
/// potentials stay within about -100..60 mV.
const V_IN_RANGE: (f64, f64) = (-1000.0, 1000.0);
/// The STN gate R for which b_inf's argument is in the fast exponential's range; R stays in
/// 0..1.
const STN_R_IN_RANGE: (f64, f64) = (-50.0, 50.0);

/// Whether every value is in `lo..=hi` (a NaN is not: it fails both comparisons).
#[inline(always)]
fn all_within(values: &[f64], (lo, hi): (f64, f64)) -> bool {
    values
        .iter()
        .fold(true, |ok, &x| ok & (x >= lo) & (x <= hi))
}

/// One Euler step of the whole state. The thalamus reads S4 and the pallidal nuclei read the
/// couplings before any nucleus updates its synapse, so every current uses start-of-step
/// values. Returns, per nucleus, how many elements spiked (padding included), so that the
/// caller looks at the spike flags only when there are some.
///
/// A nucleus whose state is within [`V_IN_RANGE`] (and [`STN_R_IN_RANGE`]) runs with
/// [`Exponential::InRange`], which skips the fast exponential's clamp: there the clamp
/// returns its argument, so the results are the same bits. Otherwise (never, in the model's
/// dynamics; NaN, say) it runs with the clamp.
#[inline(always)]
fn advance<E: Exponential>(state: &mut NetworkState) -> [usize; 4] {
    use PallidalOutput::{Alpha, FirstOrder};
    state.couple();
    // No closures here: they would be compiled apart, without the caller's target features.
    // For one network of 10 (two registers per nucleus) the guard cost more than the clamp
    // (75.8 ms against 71.7 ms per network-second); from a batch of 10 on it pays.
    let guard = E::IN_RANGE_IS_CHEAPER && state.padded_len() > 2 * PAD_TO;
    let th_in_range = guard && all_within(&state.th.v, V_IN_RANGE);
    let stn_in_range =
        guard && all_within(&state.stn.v, V_IN_RANGE) && all_within(&state.stn.r, STN_R_IN_RANGE);
    let gpe_in_range = guard && all_within(&state.gpe.v, V_IN_RANGE);
    let gpi_in_range = guard && all_within(&state.gpi.v, V_IN_RANGE);
    let [th_fired, stn_fired, gpe_fired, gpi_fired] = &mut state.fired;
    let (th, gpi_s, i_stim) = (&mut state.th, &state.gpi.s, &state.i_stim);
    let th = if th_in_range {
        step_thalamus::<E::InRange>(th, gpi_s, i_stim, th_fired)
    } else {
        step_thalamus::<E>(th, gpi_s, i_stim, th_fired)
    };
    let (stn, gpe_to_stn, i_dbs) = (&mut state.stn, &state.gpe_to_stn, &state.i_dbs);
    let stn = if stn_in_range {
        step_stn::<E::InRange>(stn, gpe_to_stn, i_dbs, stn_fired)
    } else {
        step_stn::<E>(stn, gpe_to_stn, i_dbs, stn_fired)
    };
    let (stn_to_gp, gpe_to_gp) = (&state.stn_to_gp, &state.gpe_to_gp);
    let gpe = if gpe_in_range {
        step_pallidal::<E::InRange>(&mut state.gpe, stn_to_gp, gpe_to_gp, FirstOrder, gpe_fired)
    } else {
        step_pallidal::<E>(&mut state.gpe, stn_to_gp, gpe_to_gp, FirstOrder, gpe_fired)
    };
    let gpi = if gpi_in_range {
        step_pallidal::<E::InRange>(&mut state.gpi, stn_to_gp, gpe_to_gp, Alpha, gpi_fired)
    } else {
        step_pallidal::<E>(&mut state.gpi, stn_to_gp, gpe_to_gp, Alpha, gpi_fired)
    };
    [th, stn, gpe, gpi]
}

/// The compiled step chosen for this machine and exponential. It is stored as its
/// exponential only: a checkpoint loaded on another machine picks that machine's instruction
/// set, which gives the same numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(from = "ExpKind", into = "ExpKind")]
struct Kernel {
    exp: ExpKind,
    isa: Isa,
}

/// Instruction sets the kernel is compiled for; all give bit-identical results, since none
/// contracts multiplies and adds into FMAs. AVX-512 is the fastest even on Zen 4, whose
/// 512-bit operations cost two 256-bit ones: its 32 registers keep the long loop bodies from
/// spilling (a batch of 16 ran 1.6 times slower with AVX2).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Isa {
    #[cfg(target_arch = "x86_64")]
    Avx512,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    Baseline,
}

impl From<ExpKind> for Kernel {
    fn from(exp: ExpKind) -> Self {
        Self::detect(exp)
    }
}

impl From<Kernel> for ExpKind {
    fn from(kernel: Kernel) -> Self {
        kernel.exp
    }
}

impl Kernel {
    fn detect(exp: ExpKind) -> Self {
        #[cfg(target_arch = "x86_64")]
        let isa = if real_results::stable::portable_kernels() {
            Isa::Baseline
        } else if std::arch::is_x86_feature_detected!("avx512f") {
            Isa::Avx512
        } else if std::arch::is_x86_feature_detected!("avx2") {
            Isa::Avx2
        } else {
            Isa::Baseline
        };
        #[cfg(not(target_arch = "x86_64"))]
        let isa = Isa::Baseline;
        Self { exp, isa }
    }

    fn run(self, state: &mut NetworkState) -> [usize; 4] {
        match (self.isa, self.exp) {
            // SAFETY: `detect` chose these only after checking that the CPU has the feature.
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, ExpKind::Fast) => unsafe { advance_avx512::<FastExponential>(state) },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, ExpKind::Libm) => unsafe { advance_avx512::<LibmExponential>(state) },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, ExpKind::Fast) => unsafe { advance_avx2::<FastExponential>(state) },
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, ExpKind::Libm) => unsafe { advance_avx2::<LibmExponential>(state) },
            (Isa::Baseline, ExpKind::Fast) => advance::<FastExponential>(state),
            (Isa::Baseline, ExpKind::Libm) => advance::<LibmExponential>(state),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn advance_avx512<E: Exponential>(state: &mut NetworkState) -> [usize; 4] {
    advance::<E>(state)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn advance_avx2<E: Exponential>(state: &mut NetworkState) -> [usize; 4] {
    advance::<E>(state)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bgm::{DbsTrain, InitialState, SmcPulses};

    fn setup(seed: u64) -> LaneSetup {
        LaneSetup {
            condition: Condition::Parkinsonian,
            initial: InitialState::from_seed(seed, 5),
            smc: SmcPulses::from_seed(seed, 100.0),
        }
    }

    /// Every state value and spike of `lane`, for exact comparisons.
    fn lane_fingerprint(network: &BatchedNetwork, lane: usize) -> (u64, Vec<u64>, Vec<Vec<u64>>) {
        let lanes = network.n_lanes;
        let values = state_arrays!(network.state)
            .iter()
            .flat_map(|array| (0..network.n_neurons).map(move |n| array[n * lanes + lane]))
            .map(f64::to_bits)
            .collect();
        let spikes = Nucleus::ALL
            .iter()
            .flat_map(|&nucleus| network.nucleus_spike_samples(lane, nucleus).to_vec())
            .collect();
        (network.sample(lane), values, spikes)
    }

    /// Steps `network` `n` times with 130 Hz DBS on every lane in `active`, each lane's train
    /// following its own sample.
    fn run(network: &mut BatchedNetwork, trains: &mut [DbsTrain], active: &[bool], n: usize) {
        let mut current = vec![0.0; trains.len()];
        for _ in 0..n {
            for (lane, train) in trains.iter_mut().enumerate() {
                if active[lane] {
                    current[lane] = train.current_at(network.sample(lane) + 1);
                }
            }
            network.step_some(&current, active).unwrap();
        }
    }

    #[test]
    fn a_held_lane_stays_put_and_resumes_as_if_alone() {
        let mut batch = BatchedNetwork::new(&[setup(1), setup(2)], ExpKind::Fast).unwrap();
        let mut trains = vec![DbsTrain::new(130.0).unwrap(); 2];
        run(&mut batch, &mut trains, &[true, true], 2_000);
        let before = lane_fingerprint(&batch, 1);
        run(&mut batch, &mut trains, &[true, false], 1_500);
        assert_eq!(lane_fingerprint(&batch, 1), before, "the held lane moved");
        run(&mut batch, &mut trains, &[true, true], 3_000);

        for (lane, samples) in [(0, 6_500), (1, 5_000)] {
            let mut alone = BatchedNetwork::new(&[setup(lane as u64 + 1)], ExpKind::Fast).unwrap();
            let mut train = [DbsTrain::new(130.0).unwrap()];
            run(&mut alone, &mut train, &[true], samples);
            assert_eq!(
                lane_fingerprint(&batch, lane),
                lane_fingerprint(&alone, 0),
                "lane {lane}"
            );
        }
    }

    #[test]
    fn a_copied_lane_continues_as_its_source() {
        let mut source = BatchedNetwork::new(&[setup(7), setup(3)], ExpKind::Fast).unwrap();
        let mut source_trains = vec![DbsTrain::new(130.0).unwrap(); 2];
        run(&mut source, &mut source_trains, &[true, true], 1_000);
        let mut batch =
            BatchedNetwork::new(&[setup(1), setup(2), setup(4)], ExpKind::Fast).unwrap();
        batch.copy_lane_from(2, &source, 1).unwrap();
        let mut trains = vec![DbsTrain::new(130.0).unwrap(); 3];
        trains[2] = source_trains[1].clone();
        run(&mut batch, &mut trains, &[true; 3], 2_000);
        run(&mut source, &mut source_trains, &[true, true], 2_000);
        assert_eq!(lane_fingerprint(&batch, 2), lane_fingerprint(&source, 1));

        let other_size = BatchedNetwork::new(
            &[LaneSetup {
                initial: InitialState::from_seed(1, 6),
                ..setup(1)
            }],
            ExpKind::Fast,
        )
        .unwrap();
        assert!(batch.copy_lane_from(0, &other_size, 0).is_err());
    }

    /// An exponential that fails the test if an argument is outside the fast exponential's
    /// range, where skipping its clamp would change the result.
    struct InRangeOnly;

    impl Exponential for InRangeOnly {
        type InRange = Self;
        const IN_RANGE_IS_CHEAPER: bool = false;
        fn exp<const N: usize>(x: [f64; N]) -> [f64; N] {
            let (lo, hi) = crate::bgm::fast_exp::FAST_EXP_RANGE;
            for x in x {
                assert!((lo..=hi).contains(&x), "argument {x} outside {lo}..={hi}");
            }
            x.map(f64::exp)
        }
    }

    /// Each exponential argument is affine in V or in the STN's R, so its extremes over the
    /// guarded box are at the box's corners.
    #[test]
    fn every_exponential_argument_is_in_range_for_the_guarded_state() {
        for v in [V_IN_RANGE.0, V_IN_RANGE.1] {
            th_gates::<InRangeOnly>(v);
            gp_gates::<InRangeOnly>(v, INITIAL_CA);
            for r in [STN_R_IN_RANGE.0, STN_R_IN_RANGE.1] {
                stn_gates::<InRangeOnly>(v, r, INITIAL_CA);
            }
        }
    }

    #[test]
    fn the_range_guard_fails_for_nan_and_out_of_range_values() {
        assert!(all_within(&[0.0, -1000.0, 1000.0], V_IN_RANGE));
        assert!(!all_within(&[0.0, f64::NAN], V_IN_RANGE));
        assert!(!all_within(&[1000.5, 0.0], V_IN_RANGE));
        assert!(!all_within(&[0.0, -f64::INFINITY], V_IN_RANGE));
    }

    /// Every instruction set this machine can run the kernel with.
    fn available_isas() -> Vec<Isa> {
        let mut isas = vec![Isa::Baseline];
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                isas.push(Isa::Avx2);
            }
            if std::arch::is_x86_feature_detected!("avx512f") {
                isas.push(Isa::Avx512);
            }
        }
        isas
    }

    /// FNV-1a continued over the bytes of a 64-bit word.
    fn fnv1a(hash: u64, word: u64) -> u64 {
        real_results::stable::fnv1a_from(hash, word.to_le_bytes())
    }

    /// A lane of [`exact_hash`]: seed, condition, DBS frequency (Hz).
    type ExactLane = (u64, Condition, f64);

    /// Runs 200 ms of one lane per `(seed, condition, DBS Hz)` with `n_neurons` per nucleus
    /// on `isa`, and hashes the bits of every potential at every sample, then every spike
    /// sample. Lane 1 (if any) is held back for 10 ms by `step_some`, and the network goes
    /// through a serde round trip midway, so both paths are covered too.
    fn exact_hash(lanes: &[ExactLane], n_neurons: usize, exp: ExpKind, isa: Isa) -> u64 {
        const SAMPLES: u64 = 20_000;
        let setups: Vec<LaneSetup> = lanes
            .iter()
            .map(|&(seed, condition, _)| LaneSetup {
                condition,
                initial: InitialState::from_seed(seed, n_neurons),
                smc: SmcPulses::from_seed(seed, SAMPLES as f64 * DT_MS),
            })
            .collect();
        let mut network = BatchedNetwork::new(&setups, exp).unwrap();
        network.kernel.isa = isa;
        let mut trains: Vec<DbsTrain> = lanes
            .iter()
            .map(|&(_, _, hz)| DbsTrain::new(hz).unwrap())
            .collect();
        let mut current = vec![0.0; lanes.len()];
        let mut active = vec![true; lanes.len()];
        let mut potentials = vec![0.0; n_neurons];
        let mut hash = 0xcbf2_9ce4_8422_2325_u64;
        for step in 1..=SAMPLES {
            if lanes.len() > 1 {
                active[1] = !(8_000..9_000).contains(&step);
            }
            if step == 12_000 {
                let bytes = postcard::to_allocvec(&network).unwrap();
                network = postcard::from_bytes(&bytes).unwrap();
                network.kernel.isa = isa;
            }
            for (lane, train) in trains.iter_mut().enumerate() {
                if active[lane] {
                    current[lane] = train.current_at(network.sample(lane) + 1);
                }
            }
            network.step_some(&current, &active).unwrap();
            for lane in 0..lanes.len() {
                hash = fnv1a(hash, network.sample(lane));
                for nucleus in Nucleus::ALL {
                    network.potentials_into(nucleus, lane, &mut potentials);
                    hash = potentials.iter().fold(hash, |h, v| fnv1a(h, v.to_bits()));
                }
            }
        }
        for lane in 0..lanes.len() {
            for nucleus in Nucleus::ALL {
                for samples in network.nucleus_spike_samples(lane, nucleus) {
                    hash = fnv1a(hash, samples.len() as u64);
                    hash = samples.iter().fold(hash, |h, &k| fnv1a(h, k));
                }
            }
        }
        hash
    }

    /// The simulator's results to the bit, on every instruction set: the hashes of the fast
    /// exponential were recorded from the kernel as of commit 67714e6, before the speed work of
    /// issue 15; a change of any operation's rounding anywhere changes them. The libm cases
    /// depend on the platform's `exp` as well, so they are checked for being the same on every
    /// instruction set, not against a constant (the clone must pass on any machine).
    #[test]
    fn forcing_the_portable_kernels_picks_the_baseline_loops() {
        let forced =
            real_results::stable::with_portable_kernels(true, || Kernel::detect(ExpKind::Fast));
        assert_eq!(forced.isa, Isa::Baseline);
    }

    #[test]
    fn every_bit_is_as_recorded_on_every_instruction_set() {
        use Condition::{Healthy, Parkinsonian};
        let one = [(1, Parkinsonian, 130.0)];
        let three = [
            (2, Parkinsonian, 0.0),
            (3, Healthy, 45.0),
            (4, Parkinsonian, 130.0),
        ];
        let odd = [(5, Parkinsonian, 130.0), (6, Healthy, 0.0)];
        let cases: [(&[ExactLane], usize, ExpKind, Option<u64>); 5] = [
            (&one, 10, ExpKind::Fast, Some(0x1562_d144_8c86_2424)),
            (&one, 10, ExpKind::Libm, None),
            (&three, 10, ExpKind::Fast, Some(0xd274_31ff_cec1_6e1e)),
            (&three, 10, ExpKind::Libm, None),
            (&odd, 7, ExpKind::Fast, Some(0xa602_3984_561a_ba4d)),
        ];
        let mut wrong = Vec::new();
        for &(lanes, n_neurons, exp, recorded) in &cases {
            let expected =
                recorded.unwrap_or_else(|| exact_hash(lanes, n_neurons, exp, Isa::Baseline));
            for isa in available_isas() {
                let hash = exact_hash(lanes, n_neurons, exp, isa);
                if hash != expected {
                    wrong.push(format!(
                        "{isa:?}, {} lanes, n = {n_neurons}, {exp:?}: {hash:#018x}",
                        lanes.len()
                    ));
                }
            }
        }
        assert!(wrong.is_empty(), "changed bits:\n{}", wrong.join("\n"));
    }
}
