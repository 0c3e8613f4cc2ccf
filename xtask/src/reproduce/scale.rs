//! The scale of a reproduction (its profile: seeds per arm, chain lengths, overrides) and
//! where its runs go (the executor).

use crate::protocol::{Protocol, Seeds};

/// The scale of a reproduction.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Profile {
    /// The same pipeline on a reduced scale, in minutes: short chains, 2 seeds, few steps,
    /// into results/quick/.
    Quick,
    /// The paper's scale: 10 seeds, N in {25, 50, 75}, every strategy, into results/.
    Full,
}

/// What a profile runs.
pub struct Scale {
    /// Where the sweeps, tables, figures and README go, relative to the repository.
    pub results: &'static str,
    pub ns: Vec<usize>,
    /// Training seeds per arm: every N-Chain cell, the headline strategy's cells
    /// ([`Seeds::headline_algo`]), every DBS controller (batched in one process per C), every
    /// delay; where each arm's seeds start comes from the protocol.
    pub arm_seeds: ArmSeeds,
    pub first_seeds: Seeds,
    /// Extra overrides of every N-Chain run.
    pub nchain_set: Vec<&'static str>,
    /// Extra overrides of every DBS run.
    pub dbs_set: Vec<&'static str>,
    pub costs: &'static str,
    pub lambdas: &'static str,
    pub delay_n: usize,
    /// The arguments of `real dbs-landscape` (its test networks and time lines).
    pub landscape: Vec<&'static str>,
    /// The protocol the scale's seeds come from, whose rules stage 2 chooses C by.
    pub protocol: Protocol,
}

/// Seeds per arm.
pub struct ArmSeeds {
    pub nchain: u64,
    pub nchain_headline: u64,
    pub dbs: u64,
    pub delay: u64,
}

impl Scale {
    /// The seeds of the N-Chain arm of `algo`, standard or REAL training.
    pub(super) fn nchain_seeds(&self, algo: &str, real: bool) -> String {
        let n = match algo == self.first_seeds.headline_algo {
            true => self.arm_seeds.nchain_headline,
            false => self.arm_seeds.nchain,
        };
        Seeds::range(self.first(real), n)
    }

    /// The seeds of a DBS controller arm, standard or REAL training.
    pub(super) fn dbs_seeds(&self, real: bool) -> String {
        Seeds::range(self.first(real), self.arm_seeds.dbs)
    }

    /// The seeds of a delay arm, standard or REAL training.
    pub(super) fn delay_seeds(&self, real: bool) -> String {
        let first = match real {
            true => self.first_seeds.delay_real_first,
            false => self.first_seeds.delay_standard_first,
        };
        Seeds::range(first, self.arm_seeds.delay)
    }

    pub(super) fn first(&self, real: bool) -> u64 {
        match real {
            true => self.first_seeds.real_first,
            false => self.first_seeds.standard_first,
        }
    }
}

impl Profile {
    /// The scale of the profile; the full profile's seeds per arm are the protocol's, the
    /// quick profile's two per arm (a smoke test of the pipeline, no evidence either way).
    pub fn scale(self, protocol: &Protocol) -> Scale {
        let seeds = &protocol.seeds;
        match self {
            Profile::Full => Scale {
                results: "results",
                ns: vec![25, 50, 75],
                arm_seeds: ArmSeeds {
                    nchain: seeds.nchain,
                    nchain_headline: seeds.nchain_headline,
                    dbs: seeds.dbs,
                    delay: seeds.delay,
                },
                first_seeds: seeds.clone(),
                nchain_set: vec![],
                dbs_set: vec![],
                costs: "0.09,0.13,0.17",
                lambdas: "1,2,5,10",
                delay_n: 25,
                // 10 test networks, one time line each, simulated as one batch; the config's
                // time lines (4000 ms off, 6000 ms on).
                landscape: vec!["--seeds", "1..10", "--episodes", "1"],
                protocol: protocol.clone(),
            },
            Profile::Quick => Scale {
                results: "results/quick",
                ns: vec![5, 8],
                // Two DBS seeds, so that the statistics over training seeds run; each with
                // one test network (`timeline.episodes=1` below).
                arm_seeds: ArmSeeds {
                    nchain: 2,
                    nchain_headline: 2,
                    dbs: 2,
                    delay: 2,
                },
                first_seeds: seeds.clone(),
                nchain_set: vec![
                    "train.env_steps=2000",
                    "train.eval_every=500",
                    "train.eval_episodes=5",
                    "train.final_window=2",
                    "robust.attack_env_steps=500",
                    "robust.attack_eval_every=250",
                    "robust.attack_eval_episodes=10",
                    "robust.test_episodes=10",
                ],
                dbs_set: vec![
                    "train.env_steps=200",
                    "train.eval_every=200",
                    "train.eval_episodes=1",
                    "train.final_window=1",
                    "env.steps_per_episode=20",
                    "agent.random_steps=100",
                    "agent.learning_starts=100",
                    "robust.attack_env_steps=100",
                    "robust.attack_eval_every=50",
                    "robust.attack_eval_episodes=1",
                    "robust.test_episodes=1",
                    "robust.episodes_per_phase=2",
                    "timeline.episodes=1",
                ],
                costs: "0.09,0.17",
                lambdas: "1,5",
                delay_n: 5,
                landscape: vec![
                    "--seeds",
                    "1..2",
                    "--episodes",
                    "1",
                    "--set",
                    "timeline.off_ms=1500",
                    "--set",
                    "timeline.on_ms=1500",
                ],
                protocol: protocol.clone(),
            },
        }
    }
}

/// Where the runs of the sweeps go: `real sweep`'s `--executor`, and for SLURM the options of
/// its arrays (`real sweep`'s `--partition`, `--time` and `--cpus-per-task` are shorthands
/// for three of them).
#[derive(clap::Args, Debug, Clone)]
pub struct ExecutorArgs {
    /// `local`: processes on this machine, `--jobs` at once; `slurm`: SLURM job arrays,
    /// `--jobs` tasks running at once if given (README: "On a SLURM cluster").
    #[arg(long, default_value = "local", value_parser = ["local", "slurm"])]
    executor: String,
    /// With `--executor slurm`: an `sbatch` option of every array (repeatable), e.g.
    /// `--sbatch-arg=--partition=long --sbatch-arg=--time=04:00:00`.
    #[arg(long = "sbatch-arg", value_name = "ARG", allow_hyphen_values = true)]
    sbatch_args: Vec<String>,
}

impl ExecutorArgs {
    /// The arguments of `real sweep` that say where its runs go, `jobs` at once if given
    /// (the local executor's default: the number of cores).
    pub(super) fn sweep_args(&self, jobs: Option<usize>) -> Vec<String> {
        let local = self.executor == "local";
        let jobs = match (jobs, local) {
            (Some(j), _) => Some(j.max(1)),
            (None, true) => Some(std::thread::available_parallelism().map_or(1, |n| n.get())),
            (None, false) => None,
        };
        let mut out = vec![format!("--executor={}", self.executor)];
        out.extend(jobs.map(|j| format!("--jobs={j}")));
        out.extend(self.sbatch_args.iter().map(|a| format!("--sbatch-arg={a}")));
        out
    }
}
