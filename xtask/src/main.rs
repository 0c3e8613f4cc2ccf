//! `cargo xtask`: repository tasks that drive the `real` binary.

mod benchmark;
mod claims;
mod dbs_study;
mod experiments;
mod fig1;
mod fig3;
mod figures;
mod landscape;
mod ledger;
mod plots;
mod protocol;
mod records;
mod reproduce;
mod speed;
mod tables;
mod verdict;

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "xtask", about = "Repository tasks for REAL")]
struct Cli {
    #[command(subcommand)]
    command: Task,
}

#[derive(Subcommand)]
enum Task {
    /// Measure training speed (env steps per CPU second, peak RSS) of `real train` on N-Chain
    /// for each backend and strategy, one seed and ten seeds batched, optionally side by
    /// side with a JAX peer (`--against-jax`); writes results/speed.csv.
    Speed(speed::SpeedArgs),
    /// Collect the paper's Fig. 1 table from the sweeps `results/sweeps/fig1b-<algo>` (trained
    /// without adversary: its final return is setting (a), its return under the trained
    /// attacker setting (b)) and `fig1c-<algo>` (REAL training, under the trained attacker:
    /// setting (c)); where fig1b lacks an N, (a) comes from a plain `fig1a-<algo>` sweep (the
    /// same training: a (b) run trains exactly as a standard run). Writes
    /// results/tables/fig1.csv.
    Fig1Table {
        /// Strategies, comma-separated.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "dqn,bootstrapped,noisynet,lmcdqn,phe"
        )]
        algos: Vec<String>,
    },
    /// Collect the DBS results (paper Fig. 3) over training seeds: the C-tuning sweeps
    /// `results/sweeps/dbs-c-<algo>` (trained without adversary at several C; each seed's final
    /// controller recorded on the Fig. 3 time lines, unattacked and under an attacker trained
    /// against it) into results/tables/dbs-c.csv; per strategy the C with the lowest mean
    /// frequency whose mean EI stays below 0.1 (else the lowest EI), means over seeds; at that
    /// C, those runs and the REAL runs of `results/sweeps/fig3-<algo>`, unattacked and
    /// attacked, plus the baselines (untreated, healthy, open-loop 130 Hz, recorded with `real
    /// eval --timeline` on the test networks of every seed of the first chosen run if missing) into
    /// results/tables/fig3.csv and, one row per seed, fig3-seeds.csv.
    Fig3Table {
        /// Strategies, comma-separated.
        #[arg(long, value_delimiter = ',', default_value = "dqn,bootstrapped,lmcdqn")]
        algos: Vec<String>,
    },
    /// Write the Fig. 1 and Fig. 3 tables and render every figure (Fig. 1 a-c with learning
    /// curves, Fig. 3 a-d, the delay experiment) as PNG into <results>/figures from the
    /// sweeps under <results>/sweeps.
    Figures {
        /// The results folder.
        #[arg(long, default_value = "results")]
        results: PathBuf,
    },
    /// The DBS configuration study: DQN and Adam LMCDQN at C = 0.09 over 5 seeds under
    /// several training lengths, discounts, target syncs, learning rates, exploration,
    /// replay sizes and histories, each controller's final reward against the best constant
    /// stimulation; writes results/tables/dbs-study.csv and results/figures/dbs-study.png.
    DbsStudy(dbs_study::StudyArgs),
    /// Every strategy with a `configs/classic/<algo>-<env>.toml` on Gymnasium's classic
    /// control, over 10 seeds, against published numbers (`results/benchmarks/`).
    Benchmark(benchmark::BenchmarkArgs),
    /// Run every experiment of the paper through the `real` binary (finished runs are
    /// skipped, interrupted ones resume), then write the tables, the figures and the results
    /// README: `full` into results/, `quick` (the same pipeline, reduced) into results/quick/.
    ReproduceFigures {
        #[arg(long, value_enum, default_value = "quick")]
        profile: reproduce::Profile,
        /// Runs at once (default: the number of cores; with `--executor slurm`, no limit).
        #[arg(long)]
        jobs: Option<usize>,
        /// Run only one experiment (the figures of the others are still drawn from what
        /// exists).
        #[arg(long, value_enum)]
        only: Option<experiments::Only>,
        #[command(flatten)]
        executor: reproduce::ExecutorArgs,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Task::Speed(args) => speed::speed(&args),
        Task::DbsStudy(args) => dbs_study::study(&args),
        Task::Benchmark(args) => benchmark::benchmark(&args),
        Task::Fig1Table { algos } => {
            let results = repo().join("results");
            let protocol = protocol::Protocol::load(&repo())?;
            for (prefix, _, _) in experiments::FIG1_SETTINGS {
                fig1_tables(&results, prefix, &algos, &FIG1_NS, &protocol)?;
            }
            Ok(())
        }
        Task::Figures { results } => {
            let results = repo().join(results);
            records::restore(&results)?;
            render_figures(&results, &FIG1_NS).map(drop)
        }
        Task::ReproduceFigures {
            profile,
            jobs,
            only,
            executor,
        } => reproduce::reproduce(profile, jobs, only, &executor),
        Task::Fig3Table { algos } => {
            let protocol = protocol::Protocol::load(&repo())?;
            let results = repo().join("results");
            records::restore(&results)?;
            fig3::fig3_table(&results, &algos, &protocol)?;
            records::save(&results).map(drop)
        }
    }
}

/// The strategies of each figure (the paper's Fig. 3 leaves out NoisyNet and PHE).
pub const FIG1_ALGOS: [&str; 5] = ["dqn", "bootstrapped", "noisynet", "lmcdqn", "phe"];
pub const FIG3_ALGOS: [&str; 3] = ["dqn", "bootstrapped", "lmcdqn"];
const FIG1_NS: [usize; 3] = [25, 50, 75];
/// Switch-on time of the Fig. 3 time lines, ms (`[timeline] off_ms` default).
const SWITCH_ON_MS: f64 = 4000.0;

/// Writes `tables/<prefix>-seeds.csv` and `tables/<prefix>.csv` from the sweeps of the Fig. 1
/// experiment `prefix` ([`experiments::FIG1_SETTINGS`]); none when none of its runs exist, so
/// tables committed from another machine's runs stay.
fn fig1_tables(
    results: &Path,
    prefix: &str,
    algos: &[String],
    ns: &[usize],
    protocol: &protocol::Protocol,
) -> Result<()> {
    let fig1 = fig1::Fig1::from_sweeps(&results.join("sweeps"), prefix, algos, ns)?;
    if fig1.is_empty() {
        println!(
            "no {prefix} runs under {}: its tables stay as they are",
            results.display()
        );
        return Ok(());
    }
    fig1.write(&results.join("tables"), prefix, protocol)
}

/// The tables, then every figure whose runs exist; returns the PNGs written.
pub fn render_figures(results: &Path, ns: &[usize]) -> Result<Vec<PathBuf>> {
    let owned = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let (fig1_algos, fig3_algos) = (owned(&FIG1_ALGOS), owned(&FIG3_ALGOS));
    let protocol = protocol::Protocol::load(&repo())?;
    for (prefix, _, _) in experiments::FIG1_SETTINGS {
        fig1_tables(results, prefix, &fig1_algos, ns, &protocol)?;
    }
    let choices = fig3::fig3_table(results, &fig3_algos, &protocol)?;
    let sweeps = results.join("sweeps");
    let mut figures = plots::fig1(&sweeps, &fig1_algos, ns)?;
    // The baselines were recorded in the first chosen run's folder of the most seeds.
    if let Some(first) = choices.first().and_then(|c| c.group.as_ref()) {
        let baselines: Vec<(String, PathBuf)> = fig3::BASELINES
            .iter()
            .map(|(name, label)| {
                let stem = tables::baseline_stem(name);
                (label.to_string(), first.join(format!("{stem}.csv")))
            })
            .collect();
        let mut controllers = Vec::new();
        for c in &choices {
            controllers.push((
                format!("{} (C = {})", plots::strategy_label(&c.algo), c.cost),
                fig3::timeline_csvs(&c.standard, tables::UNATTACKED)?,
                fig3::timeline_csvs(&c.real, tables::TRAINED)?,
            ));
        }
        figures.extend(plots::fig3(&baselines, &controllers, SWITCH_ON_MS)?);
    }
    figures.extend(plots::delay(
        &[
            ("standard training".into(), sweeps.join("delay-lmcdqn")),
            ("REAL".into(), sweeps.join("delay-real-lmcdqn")),
        ],
        "Adam LMCDQN under Poisson episodic delays",
    )?);
    figures.extend(landscape::figure(results)?);
    let dir = results.join("figures");
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut written = Vec::new();
    for (stem, panels, columns) in figures {
        let path = dir.join(format!("{stem}.png"));
        figures::render(&path, &panels, columns)?;
        println!("wrote {}", path.display());
        written.push(path);
    }
    // The baselines the Fig. 3 tables recorded on a chosen run.
    records::save(results)?;
    Ok(written)
}

pub fn repo() -> PathBuf {
    let xtask = Path::new(env!("CARGO_MANIFEST_DIR"));
    xtask.parent().unwrap_or(xtask).to_path_buf()
}

/// Builds the `real` binary (release, with the cargo `features` of real-cli) and returns its
/// path.
/// Writes `plan` (a `real sweep --plan` file) to `path` and runs it with `jobs` processes at
/// once (default: the number of cores); true if every combination completed.
pub fn run_plan(root: &Path, path: &Path, plan: &str, jobs: Option<usize>) -> Result<bool> {
    std::fs::create_dir_all(path.parent().unwrap_or(root))?;
    std::fs::write(path, plan).with_context(|| format!("cannot write {}", path.display()))?;
    let jobs = jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let status = Command::new(real_binary(root, &[])?)
        .args(["sweep", "--jobs", &jobs.to_string(), "--plan"])
        .arg(path)
        .current_dir(root)
        .status()
        .context("cannot start `real sweep`")?;
    Ok(status.success())
}

pub fn real_binary(root: &Path, features: &[&str]) -> Result<PathBuf> {
    let mut cargo = Command::new("cargo");
    cargo.args(["build", "--release", "-p", "real-cli"]);
    if !features.is_empty() {
        cargo.arg("--features").arg(features.join(","));
    }
    let status = cargo.current_dir(root).status()?;
    if !status.success() {
        bail!("building real failed");
    }
    let target = std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("target"));
    Ok(target.join("release/real"))
}
