//! `real`: train, evaluate and sweep REAL agents from TOML configs.

mod bgm;
mod calibrate;
mod checkpoint;
mod classic_trace;
mod config;
mod dbs;
mod eval;
mod landscape;
mod output;
mod show_config;
mod sweep;
mod train;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

// Burn allocates a few small buffers for every tensor op; on the tiny networks of this project
// that makes allocation a tenth of a training step; with mimalloc, N-Chain training runs about
// 12% more env steps per CPU-second than with the system allocator.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "real",
    version,
    about = "Robust Exploration with Adversary via Langevin Monte Carlo"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Train an agent from a TOML config (or resume a killed run).
    Train(train::TrainArgs),
    /// Test a saved run's protagonist, without or under a PR-MDP adversary (paper Fig. 1).
    Eval(eval::EvalArgs),
    /// Run every combination of a grid of config values over a set of seeds, in parallel
    /// processes, and tabulate the final returns.
    Sweep(sweep::SweepArgs),
    /// Recompute and cache the P_beta normalisation of a DBS config's model (untreated
    /// Parkinsonian or healthy runs, as `env.beta_normalisation` says); `real train`
    /// computes it on first use.
    CalibrateDbs(calibrate::CalibrateArgs),
    /// Simulate the basal-ganglia model open loop and print EI, beta power and firing rates.
    Bgm(bgm::BgmArgs),
    /// Map the DBS reward: P_beta and EI of every constant frequency and the reward-optimal
    /// one for each C, under every reading of P_beta (source x normalisation).
    DbsLandscape(landscape::LandscapeArgs),
    /// Write a random-action trajectory of a Gymnasium classic control environment with its
    /// exact state before every step, for replay in Gymnasium.
    ClassicTrace(classic_trace::ClassicTraceArgs),
    /// Print a config as a run would use it (its `extends` and overrides applied, every
    /// default filled in), or the error that names what is wrong with it.
    ShowConfig(show_config::ShowConfigArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Train(args) => train::run(args),
        Command::Eval(args) => eval::run(args),
        Command::Sweep(args) => sweep::run(args),
        Command::CalibrateDbs(args) => calibrate::run(args),
        Command::Bgm(args) => bgm::run(args),
        Command::DbsLandscape(args) => landscape::run(args),
        Command::ClassicTrace(args) => classic_trace::run(args),
        Command::ShowConfig(args) => show_config::run(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err}");
            for cause in err.chain().skip(1) {
                eprintln!("  caused by: {cause}");
            }
            ExitCode::from(2)
        }
    }
}
