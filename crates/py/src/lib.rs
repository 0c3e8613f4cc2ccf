//! `real_gym._core`: the Rust half of the Python package `real_gym` (its Gymnasium classes are
//! Python, in `python/real_gym/`). It holds the environments and hands NumPy arrays across:
//!
//! - [`DbsLanes`]: a [`DbsVecEnv`] (one batched simulator for every lane) behind both the
//!   single DBS env (one lane) and the vector env (one lane per sub-env);
//! - [`NChainEnv`], over [`NChain`];
//! - the P_beta calibration cache ([`BetaReferenceCache`], the one the `real` command uses);
//! - [`bgm_simulate`]: the open-loop run of `real bgm`.
//!
//! Configs arrive as the keyword arguments of the Python constructors, a dict, and are
//! deserialised exactly as a TOML `[env]` table is (same fields, defaults, unknown-key check)
//! and validated by the config's own `validate`, so a bad value is a `ValueError` with the
//! Rust message that names the key. The simulation runs with the GIL released.

use std::path::PathBuf;
use std::time::Instant;

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::exceptions::{PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use pythonize::Depythonizer;
use real_env::bgm::{Condition, Nucleus, RunInputs, RunSpec, simulate};
use real_env::{
    BetaReferenceCache, DbsConfig, DbsVecEnv, Env, EnvError, FREQUENCY_STEP_HZ, LaneStep,
    N_FREQUENCIES, NChain, NChainConfig, VecEnv,
};
use serde::de::DeserializeOwned;

/// The Python exception for an environment error: a bad config value or action is a
/// `ValueError`, a step on a finished episode a `RuntimeError`, a file problem an `OSError`;
/// the message is the Rust one (it names the key, the value, the file).
fn py_error(error: EnvError) -> PyErr {
    match error {
        EnvError::EpisodeOver => PyRuntimeError::new_err(error.to_string()),
        EnvError::ReadFile { .. } | EnvError::WriteFile { .. } => {
            PyOSError::new_err(error.to_string())
        }
        _ => PyValueError::new_err(error.to_string()),
    }
}

/// `object` (a dict of keyword arguments, or a single value) as `T`, as serde reads the TOML
/// config; a type error or an unknown key is a `ValueError` naming the key, prefixed with
/// `what` when it is a single value.
fn deserialize<T: DeserializeOwned>(object: &Bound<'_, PyAny>, what: Option<&str>) -> PyResult<T> {
    let mut input = Depythonizer::from_object(object);
    serde_path_to_error::deserialize(&mut input).map_err(|error| {
        let path = error.path().to_string();
        let message = error.into_inner().to_string();
        PyValueError::new_err(match (what, path.as_str()) {
            (Some(key), _) => format!("`{key}`: {message}"),
            (None, ".") => message,
            (None, key) => format!("`{key}`: {message}"),
        })
    })
}

/// The DBS config of these keyword arguments, validated.
fn dbs_config(kwargs: &Bound<'_, PyDict>) -> PyResult<DbsConfig> {
    let config: DbsConfig = deserialize(kwargs.as_any(), None)?;
    config.validate().map_err(py_error)?;
    Ok(config)
}

/// The N-Chain config of these keyword arguments, validated.
fn nchain_config(kwargs: &Bound<'_, PyDict>) -> PyResult<NChainConfig> {
    let config: NChainConfig = deserialize(kwargs.as_any(), None)?;
    config.validate().map_err(py_error)?;
    Ok(config)
}

/// An action from Python: a non-negative integer below `n_actions`.
fn action_index(action: i64, n_actions: usize) -> PyResult<usize> {
    usize::try_from(action)
        .ok()
        .filter(|&a| a < n_actions)
        .ok_or_else(|| {
            PyValueError::new_err(format!(
                "action {action} is out of range: the environment has {n_actions} actions"
            ))
        })
}

/// The closed-loop DBS gym for a batch of lanes: one [`DbsVecEnv`], stepped in one call
/// (a lane left out sits the step out, exactly as it was). Lane `k` computes exactly what a
/// one-lane batch computes with lane `k`'s seeds and actions.
#[pyclass(module = "real_gym._core")]
struct DbsLanes {
    env: DbsVecEnv,
    /// Per-step scratch: the lanes' actions and outcomes.
    actions: Vec<Option<usize>>,
    steps: Vec<LaneStep>,
    /// See [`DbsLanes::step_seconds`].
    step_seconds: f64,
}

#[pymethods]
impl DbsLanes {
    /// `lanes` lanes of the DBS env of `config` (its keyword arguments), normalised by
    /// `beta_reference` (see `cached_beta_reference`).
    #[new]
    fn new(config: &Bound<'_, PyDict>, beta_reference: f64, lanes: usize) -> PyResult<Self> {
        let config = dbs_config(config)?;
        let env = DbsVecEnv::new(&config, beta_reference, lanes).map_err(py_error)?;
        Ok(Self {
            env,
            actions: vec![None; lanes],
            steps: vec![LaneStep::default(); lanes],
            step_seconds: 0.0,
        })
    }

    /// Number of lanes.
    #[getter]
    fn lanes(&self) -> usize {
        self.env.lanes()
    }

    /// The config, every key resolved, as a dict.
    #[getter]
    fn config<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        pythonize::pythonize(py, self.env.config())
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    /// The P_beta that normalises observation and reward.
    #[getter]
    fn beta_reference(&self) -> f64 {
        self.env.beta_reference()
    }

    /// Starts a new episode in each `(lane, seed)`: a seed restarts the lane's stream of
    /// episodes at it, `None` takes the stream's next episode. The lanes are warmed up
    /// together, in one batch.
    fn reset(&mut self, py: Python<'_>, resets: Vec<(usize, Option<u64>)>) -> PyResult<()> {
        let lanes = self.env.lanes();
        if let Some(&(lane, _)) = resets.iter().find(|(lane, _)| *lane >= lanes) {
            return Err(PyValueError::new_err(format!(
                "lane {lane} is out of range: the environment has {lanes} lanes"
            )));
        }
        let env = &mut self.env;
        py.detach(|| env.reset(&resets)).map_err(py_error)
    }

    /// Steps every lane whose `active` entry is true (every lane if `active` is None) with
    /// its action; the others sit the step out and report reward 0, not done. Returns the
    /// rewards, terminated and truncated flags, one per lane (the observations and infos:
    /// `observations`, `infos`).
    #[pyo3(signature = (actions, active=None))]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: PyReadonlyArray1<'py, i64>,
        active: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<StepArrays<'py>> {
        let actions = actions.as_slice()?;
        let active = self.active_lanes(actions.len(), active.as_ref())?;
        let mut chosen = std::mem::take(&mut self.actions);
        let filled = actions.iter().zip(&active).zip(&mut chosen).try_for_each(
            |((&action, &steps), slot)| {
                *slot = steps
                    .then(|| action_index(action, N_FREQUENCIES))
                    .transpose()?;
                PyResult::Ok(())
            },
        );
        let result = filled.and_then(|()| self.run_step(py, |env, steps| env.step(&chosen, steps)));
        self.actions = chosen;
        result
    }

    /// [`DbsLanes::step`] at any frequencies in Hz, 0 meaning no stimulation (the untreated
    /// and open-loop baselines); the cost is `C f / 15 Hz`.
    #[pyo3(signature = (frequencies_hz, active=None))]
    fn step_hz<'py>(
        &mut self,
        py: Python<'py>,
        frequencies_hz: PyReadonlyArray1<'py, f64>,
        active: Option<PyReadonlyArray1<'py, bool>>,
    ) -> PyResult<StepArrays<'py>> {
        let frequencies_hz = frequencies_hz.as_slice()?;
        let active = self.active_lanes(frequencies_hz.len(), active.as_ref())?;
        let frequencies: Vec<Option<f64>> = frequencies_hz
            .iter()
            .zip(&active)
            .map(|(&hz, &steps)| steps.then_some(hz))
            .collect();
        self.run_step(py, |env, steps| env.step_hz(&frequencies, steps))
    }

    /// Wall time spent simulating in `step` and `step_hz` since the env was built, seconds:
    /// what the same steps cost in Rust, against which the binding's overhead is measured.
    #[getter]
    fn step_seconds(&self) -> f64 {
        self.step_seconds
    }

    /// Every lane's observation, `(lanes, history_len)` float32: a new array, so an
    /// observation kept by the caller never changes under it.
    fn observations<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let (lanes, dim) = (self.env.lanes(), self.env.observation_dim());
        let array = PyArray2::<f32>::zeros(py, [lanes, dim], false);
        {
            let mut view = array.readwrite();
            let out = view.as_slice_mut()?;
            for (lane, row) in out.chunks_exact_mut(dim).enumerate() {
                row.copy_from_slice(self.env.observation(lane));
            }
        }
        Ok(array)
    }

    /// What each lane's last step (or reset) measured, one array per key: `ei` (the
    /// sliding-window Error Index, NaN if no SMC pulse fell in the window), `frequency_hz`
    /// (the stimulation in force during the step), `beta` (the observed, normalised
    /// P_beta), `beta_power` (raw), `time_ms` (the episode's simulated time, warm-up
    /// included), `episode_seed` (the seed the episode's network was drawn from).
    fn infos<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let infos: Vec<_> = (0..self.env.lanes())
            .map(|lane| *self.env.info(lane))
            .collect();
        let column = |value: fn(&real_env::DbsStepInfo) -> f64| {
            PyArray1::from_iter(py, infos.iter().map(value))
        };
        let dict = PyDict::new(py);
        dict.set_item("ei", column(|i| i.error_index.unwrap_or(f64::NAN)))?;
        dict.set_item("frequency_hz", column(|i| i.frequency_hz))?;
        dict.set_item("beta", column(|i| i.beta_normalised))?;
        dict.set_item("beta_power", column(|i| i.beta_power))?;
        dict.set_item("time_ms", column(|i| i.time_ms))?;
        let seeds = (0..self.env.lanes()).map(|lane| self.env.episode_seed(lane));
        dict.set_item("episode_seed", PyArray1::from_iter(py, seeds))?;
        Ok(dict)
    }
}

/// A step's rewards, terminated and truncated flags, one per lane.
type StepArrays<'py> = (
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<bool>>,
    Bound<'py, PyArray1<bool>>,
);

impl DbsLanes {
    /// Which lanes step: `active`'s entries, or every lane; `entries` is the length of the
    /// actions (or frequencies).
    fn active_lanes(
        &self,
        entries: usize,
        active: Option<&PyReadonlyArray1<'_, bool>>,
    ) -> PyResult<Vec<bool>> {
        let lanes = self.env.lanes();
        let active = match active {
            Some(active) => active.as_slice()?.to_vec(),
            None => vec![true; lanes],
        };
        for (name, found) in [("actions", entries), ("active", active.len())] {
            if found != lanes {
                return Err(PyValueError::new_err(format!(
                    "`{name}` has {found} entries for {lanes} lanes"
                )));
            }
        }
        Ok(active)
    }

    /// Runs one step of the env with the GIL released and returns its outcome per lane;
    /// lanes that sit it out report reward 0, not done.
    fn run_step<'py>(
        &mut self,
        py: Python<'py>,
        step: impl FnOnce(&mut DbsVecEnv, &mut [LaneStep]) -> Result<(), EnvError> + Send,
    ) -> PyResult<StepArrays<'py>> {
        self.steps.fill(LaneStep::default());
        let (env, steps) = (&mut self.env, &mut self.steps);
        let started = Instant::now();
        let result = py.detach(|| step(env, steps));
        self.step_seconds += started.elapsed().as_secs_f64();
        result.map_err(py_error)?;
        Ok((
            PyArray1::from_iter(py, self.steps.iter().map(|s| s.reward)),
            PyArray1::from_iter(py, self.steps.iter().map(|s| s.terminated)),
            PyArray1::from_iter(py, self.steps.iter().map(|s| s.truncated)),
        ))
    }
}

/// N-Chain (Osband et al. 2016), deterministic: start in state 1, action 1 moves right,
/// 0 left; the observation is the thermometer code of the state.
#[pyclass(module = "real_gym._core")]
struct NChainEnv {
    env: NChain,
}

#[pymethods]
impl NChainEnv {
    /// The chain of `config` (its keyword arguments: `n`, `horizon`).
    #[new]
    fn new(config: &Bound<'_, PyDict>) -> PyResult<Self> {
        let env = NChain::new(&nchain_config(config)?).map_err(py_error)?;
        Ok(Self { env })
    }

    /// Number of states.
    #[getter]
    fn n(&self) -> usize {
        self.env.observation_dim()
    }

    /// The episode length in steps.
    #[getter]
    fn horizon(&self) -> usize {
        self.env.config().horizon()
    }

    /// Starts an episode; returns the first observation.
    fn reset<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        Ok(PyArray1::from_slice(
            py,
            self.env.reset(None).map_err(py_error)?,
        ))
    }

    /// Applies `action`; returns (observation, reward, terminated, truncated).
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: i64,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, f64, bool, bool)> {
        let action = action_index(action, self.env.n_actions())?;
        let step = self.env.step(action).map_err(py_error)?;
        Ok((
            PyArray1::from_slice(py, step.observation),
            step.reward,
            step.terminated,
            step.truncated,
        ))
    }
}

/// The cached P_beta reference of the DBS config `config` in `cache_dir`, or None.
#[pyfunction]
fn cached_beta_reference(config: &Bound<'_, PyDict>, cache_dir: PathBuf) -> PyResult<Option<f64>> {
    BetaReferenceCache::new(cache_dir)
        .cached(&dbs_config(config)?)
        .map_err(py_error)
}

/// Computes the P_beta reference of `config` and stores it in `cache_dir`.
#[pyfunction]
fn calibrate_beta_reference(
    py: Python<'_>,
    config: &Bound<'_, PyDict>,
    cache_dir: PathBuf,
) -> PyResult<f64> {
    let config = dbs_config(config)?;
    py.detach(|| BetaReferenceCache::new(cache_dir).calibrate(&config))
        .map_err(py_error)
}

/// The file that holds (or will hold) the P_beta reference of `config` in `cache_dir`.
#[pyfunction]
fn calibration_file(config: &Bound<'_, PyDict>, cache_dir: PathBuf) -> PyResult<PathBuf> {
    Ok(BetaReferenceCache::new(cache_dir).file(&dbs_config(config)?))
}

/// One open-loop run of the basal-ganglia model, as `real bgm` runs it (see
/// `real_gym.bgm.simulate`).
#[pyfunction]
#[pyo3(signature = (condition, dbs_hz, tmax_ms, seed, n_neurons, init, smc, trace_every_ms))]
#[allow(clippy::too_many_arguments)]
fn bgm_simulate<'py>(
    py: Python<'py>,
    condition: &Bound<'py, PyAny>,
    dbs_hz: f64,
    tmax_ms: f64,
    seed: Option<u64>,
    n_neurons: usize,
    init: Option<PathBuf>,
    smc: Option<PathBuf>,
    trace_every_ms: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let condition: Condition = deserialize(condition, Some("condition"))?;
    let inputs = match (init, smc, seed) {
        (Some(init), Some(smc), None) => RunInputs::from_files(&init, &smc).map_err(py_error)?,
        (None, None, seed) => RunInputs::Seeded {
            seed: seed.unwrap_or(1),
            n_neurons,
        },
        (Some(_), Some(_), Some(_)) => {
            return Err(PyValueError::new_err(
                "`seed`: the inputs come from `init` and `smc`; give either a seed or the files",
            ));
        }
        _ => return Err(PyValueError::new_err("`init` and `smc` go together")),
    };
    let spec = RunSpec {
        dbs_hz,
        tmax_ms,
        trace_every_ms,
        ..RunSpec::new(condition, inputs)
    };
    let report = py.detach(|| simulate(&spec)).map_err(py_error)?;
    let dict = PyDict::new(py);
    dict.set_item("ei", report.ei)?;
    dict.set_item("beta_power", report.beta_power)?;
    dict.set_item("sim_ms", report.sim_ms)?;
    let rates = PyDict::new(py);
    let r = report.firing_rates_hz;
    for (name, rate) in [("th", r.th), ("stn", r.stn), ("gpe", r.gpe), ("gpi", r.gpi)] {
        rates.set_item(name, rate)?;
    }
    dict.set_item("firing_rates_hz", rates)?;
    if let Some(trace) = &report.trace {
        let rows = trace.time_ms().len();
        let n = trace.potentials(Nucleus::Thalamus, 0).len();
        let potentials = PyArray1::from_iter(
            py,
            (0..rows).flat_map(|row| {
                Nucleus::ALL
                    .into_iter()
                    .flat_map(move |nucleus| trace.potentials(nucleus, row).iter().copied())
            }),
        )
        .reshape([rows, Nucleus::ALL.len(), n])?;
        dict.set_item("time_ms", PyArray1::from_slice(py, trace.time_ms()))?;
        dict.set_item("potentials", potentials)?;
    }
    Ok(dict)
}

#[pymodule]
fn _core(module: &Bound<'_, PyModule>) -> PyResult<()> {
    module.add_class::<DbsLanes>()?;
    module.add_class::<NChainEnv>()?;
    module.add_function(wrap_pyfunction!(cached_beta_reference, module)?)?;
    module.add_function(wrap_pyfunction!(calibrate_beta_reference, module)?)?;
    module.add_function(wrap_pyfunction!(calibration_file, module)?)?;
    module.add_function(wrap_pyfunction!(bgm_simulate, module)?)?;
    module.add("N_FREQUENCIES", N_FREQUENCIES)?;
    module.add("FREQUENCY_STEP_HZ", FREQUENCY_STEP_HZ)?;
    Ok(())
}
