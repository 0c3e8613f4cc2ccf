//! One call per simulation: build the networks, drive them with open-loop DBS, and report the
//! read-outs. This is the API behind `real bgm`.

use std::io::Write;
use std::path::Path;

use serde::Serialize;

use super::Nucleus;
use super::fast_exp::ExpKind;
use super::inputs::{DbsTrain, InitialState, SmcPulses, sample_of};
use super::io::{load_initial_state, load_smc_pulses};
use super::metrics::{BetaPowerEstimator, TRANSIENT_MS, TimeWindow, error_index, firing_rate_hz};
use super::network::{BatchedNetwork, LaneSetup};
use super::params::{Condition, DT_MS};
use crate::EnvError;

/// Where a run's initial state and SMC pulses come from.
#[derive(Debug, Clone, PartialEq)]
pub enum RunInputs {
    /// Drawn from `seed` ([`InitialState::from_seed`], [`SmcPulses::from_seed`]).
    Seeded { seed: u64, n_neurons: usize },
    /// Given, e.g. loaded from fixture files.
    Given {
        initial: InitialState,
        smc: SmcPulses,
    },
}

impl RunInputs {
    /// Loads an initial-state file and an SMC file (see [`super::io`]).
    pub fn from_files(initial: &Path, smc: &Path) -> Result<Self, EnvError> {
        Ok(Self::Given {
            initial: load_initial_state(initial)?,
            smc: load_smc_pulses(smc)?,
        })
    }
}

/// One simulation.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Healthy or Parkinsonian.
    pub condition: Condition,
    /// Open-loop DBS frequency on the STN, Hz; 0 is no stimulation.
    pub dbs_hz: f64,
    /// Simulated time, ms (rounded to a whole number of 0.01 ms steps).
    pub tmax_ms: f64,
    /// Initial state and SMC pulses.
    pub inputs: RunInputs,
    /// Record every membrane potential every this many ms (a multiple of 0.01), or not.
    pub trace_every_ms: Option<f64>,
    /// The exponential of the simulator.
    pub exp: ExpKind,
}

impl RunSpec {
    /// 1000 ms without DBS, no trace, the fast exponential.
    pub fn new(condition: Condition, inputs: RunInputs) -> Self {
        Self {
            condition,
            dbs_hz: 0.0,
            tmax_ms: 1000.0,
            inputs,
            trace_every_ms: None,
            exp: ExpKind::Fast,
        }
    }
}

/// What a run reports.
#[derive(Debug, Clone, PartialEq)]
pub struct RunReport {
    /// Error Index over [200 ms, end]; `None` if no SMC pulse falls in it.
    pub ei: Option<f64>,
    /// Raw GPi beta-band power over [200 ms, end) (whole ms), (spikes/ms)^2; `None` if that
    /// is shorter than 100 ms.
    pub beta_power: Option<f64>,
    /// Simulated time, ms.
    pub sim_ms: f64,
    /// Mean firing rate of each nucleus over the whole run.
    pub firing_rates_hz: FiringRates,
    /// The SMC onsets the run used, ms.
    pub smc_onsets_ms: Vec<f64>,
    /// Every spike of the run.
    pub spikes: SpikeTrains,
    /// The membrane potentials, if asked for.
    pub trace: Option<Trace>,
}

/// Mean firing rate per nucleus, Hz.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FiringRates {
    pub th: f64,
    pub stn: f64,
    pub gpe: f64,
    pub gpi: f64,
}

/// The spike samples of every neuron (see [`BatchedNetwork::spike_samples`]).
#[derive(Debug, Clone, PartialEq)]
pub struct SpikeTrains {
    by_nucleus: [Vec<Vec<u64>>; 4],
}

impl SpikeTrains {
    /// The spike samples of each neuron of `nucleus`; sample k is at `k * DT_MS`.
    pub fn samples(&self, nucleus: Nucleus) -> &[Vec<u64>] {
        &self.by_nucleus[nucleus as usize]
    }

    /// The spike times of one neuron, ms.
    pub fn times_ms(&self, nucleus: Nucleus, neuron: usize) -> impl Iterator<Item = f64> + '_ {
        self.by_nucleus[nucleus as usize][neuron]
            .iter()
            .map(|&k| k as f64 * DT_MS)
    }
}

/// Membrane potentials of every neuron at regular times.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    n_neurons: usize,
    time_ms: Vec<f64>,
    /// Per nucleus, row-major: row r, neuron j at `r * n_neurons + j`.
    potentials: [Vec<f64>; 4],
}

impl Trace {
    /// The times of the rows, ms.
    pub fn time_ms(&self) -> &[f64] {
        &self.time_ms
    }

    /// The potentials of every neuron of `nucleus` at row `row`, mV.
    pub fn potentials(&self, nucleus: Nucleus, row: usize) -> &[f64] {
        &self.potentials[nucleus as usize][row * self.n_neurons..(row + 1) * self.n_neurons]
    }

    /// Writes the trace as CSV: `t_ms`, then `v_th0..`, `v_stn0..`, `v_gpe0..`, `v_gpi0..`.
    pub fn write_csv<W: Write>(&self, mut out: W) -> std::io::Result<()> {
        write!(out, "t_ms")?;
        for nucleus in Nucleus::ALL {
            for neuron in 0..self.n_neurons {
                write!(out, ",v_{}{neuron}", nucleus.name())?;
            }
        }
        writeln!(out)?;
        for (row, time_ms) in self.time_ms.iter().enumerate() {
            write!(out, "{time_ms}")?;
            for nucleus in Nucleus::ALL {
                for value in self.potentials(nucleus, row) {
                    write!(out, ",{value}")?;
                }
            }
            writeln!(out)?;
        }
        Ok(())
    }

    fn record(&mut self, network: &BatchedNetwork, lane: usize) {
        self.time_ms.push(network.time_ms(lane));
        for nucleus in Nucleus::ALL {
            let potentials = &mut self.potentials[nucleus as usize];
            let row_start = potentials.len();
            potentials.resize(row_start + self.n_neurons, 0.0);
            network.potentials_into(nucleus, lane, &mut potentials[row_start..]);
        }
    }
}

/// Runs one simulation.
pub fn simulate(spec: &RunSpec) -> Result<RunReport, EnvError> {
    let mut reports = simulate_batch(std::slice::from_ref(spec))?;
    Ok(reports.remove(0))
}

/// Runs several simulations as one batch (one lane each), which is faster than one by one
/// and gives the same results. They must share `tmax_ms`, `trace_every_ms`, `exp` and the
/// network size.
pub fn simulate_batch(specs: &[RunSpec]) -> Result<Vec<RunReport>, EnvError> {
    let Some(first) = specs.first() else {
        return Ok(Vec::new());
    };
    let (n_samples, trace_every) = batch_timing(specs)?;
    let sim_ms = n_samples as f64 * DT_MS;
    let setups: Vec<LaneSetup> = specs
        .iter()
        .map(|spec| {
            let (initial, smc) = match &spec.inputs {
                RunInputs::Seeded { seed, n_neurons } => (
                    InitialState::from_seed(*seed, *n_neurons),
                    SmcPulses::from_seed(*seed, sim_ms),
                ),
                RunInputs::Given { initial, smc } => (initial.clone(), smc.clone()),
            };
            LaneSetup {
                condition: spec.condition,
                initial,
                smc,
            }
        })
        .collect();
    let mut dbs_trains = specs
        .iter()
        .map(|spec| DbsTrain::new(spec.dbs_hz))
        .collect::<Result<Vec<_>, _>>()?;
    let mut network = BatchedNetwork::new(&setups, first.exp)?;
    let n_neurons = network.n_neurons();
    let mut traces: Vec<Option<Trace>> = specs
        .iter()
        .map(|_| {
            trace_every.map(|every| Trace {
                n_neurons,
                time_ms: Vec::with_capacity((n_samples / every + 1) as usize),
                potentials: std::array::from_fn(|_| Vec::new()),
            })
        })
        .collect();
    let record = |traces: &mut [Option<Trace>], network: &BatchedNetwork| {
        for (lane, trace) in traces.iter_mut().enumerate() {
            if let Some(trace) = trace {
                trace.record(network, lane);
            }
        }
    };
    record(&mut traces, &network);

    let mut dbs_current = vec![0.0; specs.len()];
    for sample in 1..=n_samples {
        for (current, train) in dbs_current.iter_mut().zip(&mut dbs_trains) {
            *current = train.current_at(sample);
        }
        network.step(&dbs_current)?;
        if trace_every.is_some_and(|every| sample % every == 0) {
            record(&mut traces, &network);
        }
    }

    let beta_window_ms = (sim_ms - TRANSIENT_MS).floor();
    let mut beta = BetaPowerEstimator::new(beta_window_ms).ok();
    let reports = setups
        .into_iter()
        .zip(traces)
        .enumerate()
        .map(|(lane, (setup, trace))| report(&network, lane, setup, trace, beta.as_mut(), sim_ms))
        .collect();
    Ok(reports)
}

/// A batch's shared length in samples and trace spacing (`None`: no trace), checked: every
/// spec must share `tmax_ms`, `trace_every_ms` and `exp`.
fn batch_timing(specs: &[RunSpec]) -> Result<(u64, Option<u64>), EnvError> {
    let first = &specs[0];
    for (index, spec) in specs.iter().enumerate() {
        if spec.tmax_ms != first.tmax_ms
            || spec.trace_every_ms != first.trace_every_ms
            || spec.exp != first.exp
        {
            return Err(EnvError::InvalidConfig {
                key: format!("specs[{index}]"),
                message: "a batch shares tmax_ms, trace_every_ms and exp".into(),
            });
        }
    }
    if !(first.tmax_ms.is_finite() && first.tmax_ms >= DT_MS) {
        return Err(EnvError::InvalidConfig {
            key: "tmax_ms".into(),
            message: format!("{} is not a positive duration", first.tmax_ms),
        });
    }
    let trace_every = match first.trace_every_ms {
        None => None,
        Some(every_ms) => {
            let every = sample_of(every_ms);
            if every == 0 || (every as f64 * DT_MS - every_ms).abs() > 1e-9 {
                return Err(EnvError::InvalidConfig {
                    key: "trace_every_ms".into(),
                    message: format!("{every_ms} is not a positive multiple of {DT_MS} ms"),
                });
            }
            Some(every)
        }
    };
    Ok((sample_of(first.tmax_ms), trace_every))
}

/// One lane's report at the end of its simulation: spikes, EI, beta power after the
/// transient, firing rates, and its trace.
fn report(
    network: &BatchedNetwork,
    lane: usize,
    setup: LaneSetup,
    trace: Option<Trace>,
    beta: Option<&mut BetaPowerEstimator>,
    sim_ms: f64,
) -> RunReport {
    let n_neurons = network.n_neurons();
    let spikes = SpikeTrains {
        by_nucleus: Nucleus::ALL.map(|nucleus| {
            (0..n_neurons)
                .map(|neuron| network.spike_samples(lane, nucleus, neuron).to_vec())
                .collect()
        }),
    };
    let rate = |nucleus| firing_rate_hz(spikes.samples(nucleus), sim_ms);
    RunReport {
        ei: error_index(
            spikes.samples(Nucleus::Thalamus),
            setup.smc.onsets_ms(),
            TimeWindow::after_transient(sim_ms),
        ),
        beta_power: beta
            .and_then(|estimator| estimator.beta_power(spikes.samples(Nucleus::Gpi), TRANSIENT_MS)),
        sim_ms,
        firing_rates_hz: FiringRates {
            th: rate(Nucleus::Thalamus),
            stn: rate(Nucleus::Stn),
            gpe: rate(Nucleus::Gpe),
            gpi: rate(Nucleus::Gpi),
        },
        smc_onsets_ms: setup.smc.onsets_ms().to_vec(),
        spikes,
        trace,
    }
}

/// The mean raw beta power of the untreated Parkinsonian model over `seeds` (one batch): the
/// constant that normalises beta power so that untreated PD reads about 1. Compute it once
/// per configuration (`n_neurons`, `tmax_ms`) and keep it.
pub fn parkinsonian_beta_reference(
    seeds: &[u64],
    n_neurons: usize,
    tmax_ms: f64,
) -> Result<f64, EnvError> {
    let specs: Vec<RunSpec> = seeds
        .iter()
        .map(|&seed| RunSpec {
            tmax_ms,
            ..RunSpec::new(
                Condition::Parkinsonian,
                RunInputs::Seeded { seed, n_neurons },
            )
        })
        .collect();
    let powers = simulate_batch(&specs)?
        .into_iter()
        .map(|report| report.beta_power)
        .collect::<Option<Vec<f64>>>()
        .filter(|powers| !powers.is_empty())
        .ok_or_else(|| EnvError::InvalidConfig {
            key: "tmax_ms".into(),
            message: format!(
                "{tmax_ms} ms leaves under 100 ms after the {TRANSIENT_MS} ms transient (or no seeds)"
            ),
        })?;
    Ok(powers.iter().sum::<f64>() / powers.len() as f64)
}
