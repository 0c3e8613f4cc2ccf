//! `real dbs-landscape`: what a perfect constant controller would do on the DBS gym, for
//! each reading of P_beta (source x normalisation; the paper states neither).
//!
//! For every constant frequency 0, 15, ..., 180 Hz, clinical 130 Hz and the healthy model, the Fig. 3
//! time lines (`real eval --timeline`'s protocol: the same test networks for every
//! stimulation, switched on after `timeline.off_ms`) give the mean P_beta and EI after
//! switch-on, per test network. Each source is simulated once, raw; the normalisations only
//! divide by their constant. Then, for each C on a grid, the reward of constant stimulation
//! at f is `-P_beta(f) - C f / 15 Hz` (the env's reward, averaged over the on period), and
//! the reward-optimal action frequency (15-180 Hz: the controller has no "off") is what a
//! controller that learns the reward perfectly ends with.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Result, bail};
use real_env::{
    BetaNormalisation, BetaSource, DbsConfig, DbsVecEnv, FREQUENCY_STEP_HZ, N_FREQUENCIES,
    action_frequency_hz,
};
use real_results::means::paired_t;
use real_results::stats::MeanSe;
use real_robust::{Adversary, Stimulation, TimelineSpec, TimelineSummary, dbs_timelines};

use crate::config::{EnvConfig, RunConfig};
use crate::dbs::beta_reference;
use crate::output::write_atomic;
use crate::train::parse_seeds;

/// The C grid: 0 to 0.3 in steps of 0.01 (the paper tunes C in [0.09, 0.17]).
const C_GRID_STEPS: usize = 30;
const C_GRID_STEP: f64 = 0.01;
/// The paper's range of C.
const PAPER_C: (f64, f64) = (0.09, 0.17);
/// Open-loop clinical DBS, Hz (not an action: 130 lies between 120 and 135).
const CLINICAL_HZ: f64 = 130.0;
/// The EI below which a policy counts as effective (the paper's rule for choosing C).
const EFFECTIVE_EI: f64 = 0.1;

#[derive(clap::Args)]
pub struct LandscapeArgs {
    /// A run config with a `[env] kind = "dbs"` section; its `[timeline]` sets the time
    /// lines (off_ms, on_ms; `--episodes` their number per seed).
    #[arg(long)]
    config: PathBuf,
    /// Override a config key, e.g. `--set timeline.on_ms=2000`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// The test networks' seeds (`a..b` or a list), simulated as one batch.
    #[arg(long, default_value = "1..10")]
    seeds: String,
    /// Time lines per seed.
    #[arg(long, default_value_t = 1)]
    episodes: usize,
    /// Where the tables go.
    #[arg(long, default_value = "results/dbs-landscape")]
    out: PathBuf,
}

/// One stimulation's time lines under one source: the raw P_beta and the EI of each.
struct Measured {
    /// `None`: the healthy model, unstimulated; else the constant frequency (0: untreated).
    frequency_hz: Option<f64>,
    beta_raw: Vec<f64>,
    ei: Vec<Option<f64>>,
}

/// A reading: a source, a normalisation and its constant.
struct Reading {
    source: BetaSource,
    normalisation: BetaNormalisation,
    reference: f64,
}

pub fn run(args: LandscapeArgs) -> Result<()> {
    let config = RunConfig::load(&args.config, &args.set)?;
    let EnvConfig::Dbs(base) = &config.env else {
        bail!(
            "`env.kind`: `real dbs-landscape` needs a DBS config, got {}",
            config.env.label()
        );
    };
    let seeds = parse_seeds(&args.seeds)?;
    if args.episodes == 0 {
        bail!("--episodes: must be >= 1");
    }
    let spec = TimelineSpec {
        episodes: args.episodes,
        ..config.timeline_spec()
    };
    let mut landscape = String::from(
        "beta_source,beta_normalisation,stimulation,frequency_hz,timelines,beta_mean,beta_se,\
         ei_mean,ei_se\n",
    );
    let mut optima = String::from(
        "beta_source,beta_normalisation,stimulation_cost,optimal_hz,optimal_beta,optimal_ei,\
         optimal_reward\n",
    );
    let mut verdicts = String::from(
        "beta_source,beta_normalisation,separates_healthy_pd,orders_130_45_untreated,\
         optimum_moves_in_paper_c,effective_optimum_in_paper_c\n",
    );
    for source in [BetaSource::Spikes, BetaSource::Potential] {
        let raw = DbsConfig {
            beta_source: source,
            beta_normalisation: BetaNormalisation::None,
            ..base.clone()
        };
        let measured = measure(&raw, &seeds, &spec)?;
        for normalisation in [
            BetaNormalisation::Untreated,
            BetaNormalisation::Healthy,
            BetaNormalisation::None,
        ] {
            let reading = Reading {
                source,
                normalisation,
                reference: beta_reference(&DbsConfig {
                    beta_normalisation: normalisation,
                    ..raw.clone()
                })?,
            };
            landscape_rows(&reading, &measured, &mut landscape);
            let best = optimum_per_c(&reading, &measured, &mut optima);
            let verdict = Verdict::of(&reading, &measured, &best);
            let _ = writeln!(
                verdicts,
                "{},{},{},{},{},{}",
                source.name(),
                normalisation.name(),
                verdict.separates_healthy_pd,
                verdict.orders_130_45_untreated,
                verdict.optimum_moves_in_paper_c,
                verdict.effective_optimum_in_paper_c
            );
            println!("{}", verdict.line(&reading));
        }
    }
    std::fs::create_dir_all(&args.out)?;
    write_atomic(&args.out.join("dbs-landscape.csv"), landscape.as_bytes())?;
    write_atomic(
        &args.out.join("dbs-landscape-optima.csv"),
        optima.as_bytes(),
    )?;
    write_atomic(
        &args.out.join("dbs-landscape-readings.csv"),
        verdicts.as_bytes(),
    )?;
    eprintln!("tables in {}", args.out.display());
    Ok(())
}

/// The time lines of the healthy model and of every constant frequency on `config`'s raw
/// reading, all on the same test networks.
fn measure(config: &DbsConfig, seeds: &[u64], spec: &TimelineSpec) -> Result<Vec<Measured>> {
    let healthy = DbsConfig {
        condition: real_env::bgm::Condition::Healthy,
        ..config.clone()
    };
    let mut stimulations: Vec<(Option<f64>, &DbsConfig)> =
        vec![(None, &healthy), (Some(0.0), config)];
    stimulations.extend((0..N_FREQUENCIES).map(|a| (Some(action_frequency_hz(a)), config)));
    // The clinical open-loop frequency, between two actions: the ordering's reference.
    stimulations.push((Some(CLINICAL_HZ), config));
    let mut measured = Vec::with_capacity(stimulations.len());
    for (frequency_hz, model) in stimulations {
        eprintln!(
            "{}: {}",
            config.beta_source.name(),
            frequency_hz.map_or("healthy".to_string(), |hz| format!("{hz} Hz"))
        );
        let env = DbsVecEnv::new(model, 1.0, seeds.len())?;
        let stimulation = match frequency_hz {
            Some(hz) if hz > 0.0 => Stimulation::Constant(hz),
            _ => Stimulation::Off,
        };
        let timelines = dbs_timelines(stimulation, Adversary::none(), &env, seeds, spec, 0.0)?;
        let summaries: Vec<TimelineSummary> = timelines
            .iter()
            .flatten()
            .map(|steps| TimelineSummary::of(steps, spec.off_ms, config.ei_window_ms))
            .collect();
        measured.push(Measured {
            frequency_hz,
            beta_raw: summaries.iter().map(|s| s.beta_normalised).collect(),
            ei: summaries.iter().map(|s| s.error_index).collect(),
        });
    }
    Ok(measured)
}

impl Measured {
    /// Each time line's P_beta under `reading`.
    fn beta(&self, reading: &Reading) -> Vec<f64> {
        self.beta_raw
            .iter()
            .map(|b| b / reading.reference)
            .collect()
    }

    fn ei(&self) -> Option<MeanSe> {
        let ei: Vec<f64> = self.ei.iter().flatten().copied().collect();
        (!ei.is_empty()).then(|| MeanSe::of(&ei))
    }

    fn at(measured: &[Measured], hz: Option<f64>) -> &Measured {
        measured
            .iter()
            .find(|m| m.frequency_hz == hz)
            .expect("every stimulation is measured")
    }
}

fn landscape_rows(reading: &Reading, measured: &[Measured], out: &mut String) {
    for m in measured {
        let beta = MeanSe::of(&m.beta(reading));
        let (stimulation, hz) = match m.frequency_hz {
            None => ("healthy".to_string(), 0.0),
            Some(0.0) => ("untreated".to_string(), 0.0),
            Some(hz) => ("constant".to_string(), hz),
        };
        let ei = m.ei();
        let _ = writeln!(
            out,
            "{},{},{stimulation},{hz},{},{},{},{},{}",
            reading.source.name(),
            reading.normalisation.name(),
            m.beta_raw.len(),
            beta.mean,
            beta.se,
            ei.map_or(String::new(), |e| e.mean.to_string()),
            ei.map_or(String::new(), |e| e.se.to_string()),
        );
    }
}

/// The reward-optimal constant action frequency at one C.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Optimum {
    stimulation_cost: f64,
    frequency_hz: f64,
    beta: f64,
    ei: Option<f64>,
    reward: f64,
}

/// The optimum at every C of the grid, written as rows of `out`.
fn optimum_per_c(reading: &Reading, measured: &[Measured], out: &mut String) -> Vec<Optimum> {
    let actions: Vec<(f64, f64, Option<f64>)> = (0..N_FREQUENCIES)
        .map(|a| {
            let hz = action_frequency_hz(a);
            let m = Measured::at(measured, Some(hz));
            (
                hz,
                MeanSe::of(&m.beta(reading)).mean,
                m.ei().map(|e| e.mean),
            )
        })
        .collect();
    (0..=C_GRID_STEPS)
        .map(|k| {
            let c = k as f64 * C_GRID_STEP;
            let best = reward_optimum(c, &actions);
            let _ = writeln!(
                out,
                "{},{},{c},{},{},{},{}",
                reading.source.name(),
                reading.normalisation.name(),
                best.frequency_hz,
                best.beta,
                best.ei.map_or(String::new(), |e| e.to_string()),
                best.reward
            );
            best
        })
        .collect()
}

/// The action frequency with the highest mean reward `-beta - C f / 15` at cost `c`, of
/// `(frequency, mean beta, mean EI)` per action; ties go to the lower frequency.
fn reward_optimum(c: f64, actions: &[(f64, f64, Option<f64>)]) -> Optimum {
    actions
        .iter()
        .map(|&(hz, beta, ei)| Optimum {
            stimulation_cost: c,
            frequency_hz: hz,
            beta,
            ei,
            reward: -beta - c * (hz / FREQUENCY_STEP_HZ),
        })
        .fold(None, |best: Option<Optimum>, o| match best {
            Some(b) if b.reward >= o.reward => Some(b),
            _ => Some(o),
        })
        .expect("at least one action")
}

/// What a reading makes of the gym.
struct Verdict {
    /// Healthy reads clearly below untreated PD (paired over the test networks: the 95%
    /// interval of the difference excludes 0).
    separates_healthy_pd: bool,
    /// 130 Hz < 45 Hz < untreated, each clearly (paired).
    orders_130_45_untreated: bool,
    /// The optimal frequency differs between two Cs of the paper's range.
    optimum_moves_in_paper_c: bool,
    /// Some C in the paper's range makes a policy with EI < 0.1 optimal.
    effective_optimum_in_paper_c: bool,
}

impl Verdict {
    fn of(reading: &Reading, measured: &[Measured], optima: &[Optimum]) -> Self {
        let beta = |hz: Option<f64>| Measured::at(measured, hz).beta(reading);
        let clearly_below =
            |low: &[f64], high: &[f64]| paired_t(low, high, 0.95).is_some_and(|d| d.low > 0.0);
        let untreated = beta(Some(0.0));
        let (at_45, at_130) = (beta(Some(45.0)), beta(Some(CLINICAL_HZ)));
        let in_paper: Vec<&Optimum> = optima
            .iter()
            .filter(|o| {
                o.stimulation_cost >= PAPER_C.0 - 1e-9 && o.stimulation_cost <= PAPER_C.1 + 1e-9
            })
            .collect();
        Self {
            separates_healthy_pd: clearly_below(&beta(None), &untreated),
            orders_130_45_untreated: clearly_below(&at_130, &at_45)
                && clearly_below(&at_45, &untreated),
            optimum_moves_in_paper_c: in_paper
                .windows(2)
                .any(|w| w[0].frequency_hz != w[1].frequency_hz),
            effective_optimum_in_paper_c: in_paper
                .iter()
                .any(|o| o.ei.is_some_and(|ei| ei < EFFECTIVE_EI)),
        }
    }

    fn line(&self, reading: &Reading) -> String {
        let yes = |b: bool| if b { "yes" } else { "no" };
        format!(
            "{} / {} (reference {:e}): healthy < PD {}, 130 < 45 Hz < untreated {}, optimum \
             moves with C in [0.09, 0.17] {}, an EI < 0.1 optimum there {}",
            reading.source.name(),
            reading.normalisation.name(),
            reading.reference,
            yes(self.separates_healthy_pd),
            yes(self.orders_130_45_untreated),
            yes(self.optimum_moves_in_paper_c),
            yes(self.effective_optimum_in_paper_c),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_optimum_trades_beta_against_cost() {
        // Per action (Hz, beta, EI); values exact in binary, so ties are exact.
        let actions = [
            (15.0, 0.75, Some(0.4)),
            (30.0, 0.5, Some(0.3)),
            (135.0, 0.125, Some(0.001)),
        ];
        let free = reward_optimum(0.0, &actions);
        assert_eq!((free.frequency_hz, free.reward), (135.0, -0.125));
        // At C = 0.1: -0.85, -0.7, -1.025: 30 Hz.
        let mid = reward_optimum(0.1, &actions);
        assert_eq!(mid.frequency_hz, 30.0);
        assert!((mid.reward + 0.7).abs() < 1e-12);
        assert_eq!(reward_optimum(1.0, &actions).frequency_hz, 15.0);
        // A tie goes to the lower frequency: at C = 0.25, 15 and 30 Hz both earn -1.
        assert_eq!(reward_optimum(0.25, &actions).frequency_hz, 15.0);
    }
}
