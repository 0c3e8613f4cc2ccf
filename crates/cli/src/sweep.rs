//! `real sweep`: every combination of a grid of config values, each over a set of seeds, run
//! as parallel `real train` processes; then one table row of final returns per combination.
//!
//! Each combination is one process that trains its seeds together in one batched stack (the
//! cheapest way to run seeds, and each seed's result equals it alone). A seed whose folder
//! already holds a `summary.json` written for the same resolved config is not run again; an
//! interrupted combination resumes from its checkpoint. Runs are separate processes, so one
//! that fails (bad value, crash) is reported with its error and the others go on.
//!
//! Where the processes run is the [`Executor`]'s business: [`local::Local`] starts them as
//! children, `--jobs` at once; [`slurm::Slurm`] submits them as the tasks of a SLURM job
//! array. The scheduler (what to run, in which order, when a table is due) is the same.

mod local;
mod plan;
mod queue;
mod slurm;
mod table;

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use anyhow::{Context, Result, bail};
use indicatif::MultiProgress;
use real_results::layout::TABLE;

use plan::{SweepSpec, read_plan};
use queue::{Executor, Report, Scheduler, execute, read_plans_from_stdin};
use table::{status, table_text};

#[derive(clap::Args)]
pub struct SweepArgs {
    /// The base run config (TOML).
    #[arg(long, required_unless_present = "plan", conflicts_with = "plan")]
    config: Option<PathBuf>,
    /// A grid axis, `key=v1,v2,...` (repeatable): every combination of all axes is run.
    #[arg(long = "grid", value_name = "KEY=V1,V2,...", conflicts_with = "plan")]
    grid: Vec<String>,
    /// Seeds of every combination, e.g. `1..10` (inclusive) or `1,4,7`.
    #[arg(long, required_unless_present = "plan", conflicts_with = "plan")]
    seeds: Option<String>,
    /// Processes at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Override a config key in every combination, e.g. `--set train.env_steps=20000`.
    #[arg(long = "set", value_name = "KEY=VALUE", conflicts_with = "plan")]
    set: Vec<String>,
    /// Output folder (default results/sweeps/<name>).
    #[arg(long, conflicts_with = "plan")]
    out: Option<PathBuf>,
    /// At most N seeds of a combination per `real train` process (default: all its seeds
    /// in one batched process): shorter processes, so that a machine that goes away loses
    /// less. Each seed computes the same either way.
    #[arg(long, value_name = "N", conflicts_with = "plan", value_parser = clap::value_parser!(u64).range(1..))]
    seeds_per_run: Option<u64>,
    /// Several sweeps as one queue of jobs, `--jobs` at once: a TOML file of `[[sweep]]`
    /// tables with the keys `config`, `grid`, `set`, `seeds`, `out` and `seeds_per_run` of
    /// the flags above (paths relative to the current folder), and optionally `priority` (an integer,
    /// default 0: the queue always starts a job of the highest priority next, in plan order
    /// among equals). Each sweep writes its own table as soon as its last job ends, and
    /// prints `table: <path>` on stdout.
    #[arg(long)]
    plan: Option<PathBuf>,
    /// With `--plan`: read further plan files from stdin, one path per line, while the
    /// queue runs; their sweeps join the queue as they arrive (by priority), and the sweep
    /// ends when stdin is closed and every job has ended. A driver uses it to queue work
    /// that depends on a table written earlier in the same run.
    #[arg(long, requires = "plan")]
    plans_from_stdin: bool,
    /// Where the `real train` processes run: `local` (child processes, `--jobs` at once) or
    /// `slurm` (the tasks of one `sbatch --array` job per batch of queued work, `--jobs`
    /// running at once if given; each array's script, logs and exit statuses in
    /// `<out>/slurm/array-<k>/`, or for a plan in `slurm/array-<k>/` beside the plan file).
    #[arg(long, value_enum, default_value_t = ExecutorKind::Local)]
    executor: ExecutorKind,
    #[command(flatten)]
    slurm: slurm::SlurmArgs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum ExecutorKind {
    Local,
    Slurm,
}

impl SweepArgs {
    fn specs(&self) -> Result<Vec<SweepSpec>> {
        let Some(path) = &self.plan else {
            return Ok(vec![SweepSpec {
                config: self
                    .config
                    .clone()
                    .expect("clap requires --config without --plan"),
                grid: self.grid.clone(),
                seeds: self
                    .seeds
                    .clone()
                    .expect("clap requires --seeds without --plan"),
                set: self.set.clone(),
                out: self.out.clone(),
                priority: 0,
                seeds_per_run: self.seeds_per_run.map(|n| n as usize),
            }]);
        };
        read_plan(path)
    }
}

/// The executor `args` ask for: local processes, or SLURM jobs whose scripts go beside
/// the plan file (xtask's results folder) or in the one sweep's folder.
fn executor(args: &SweepArgs, scheduler: &Scheduler) -> Result<Box<dyn Executor>> {
    let exe = std::env::current_exe().context("cannot find the running `real` binary")?;
    Ok(match args.executor {
        ExecutorKind::Local => {
            let jobs = args
                .jobs
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
                .max(1);
            Box::new(local::Local::new(exe, jobs))
        }
        ExecutorKind::Slurm => {
            // Beside the plan file (xtask's results folder), or in the one sweep's folder.
            let dir = match &args.plan {
                Some(plan) => plan.parent().unwrap_or(Path::new("")).join(slurm::DIR),
                None => scheduler.sweeps[0].root.join(slurm::DIR),
            };
            Box::new(slurm::Slurm::new(exe, args.slurm.clone(), args.jobs, &dir)?)
        }
    })
}

pub fn run(args: SweepArgs) -> Result<()> {
    if args.executor == ExecutorKind::Local
        && let Some(flag) = args.slurm.first_given()
    {
        bail!("{flag} needs --executor slurm");
    }
    let specs = args.specs()?;
    let mut scheduler = Scheduler {
        sweeps: Vec::new(),
        queue: Vec::new(),
        outstanding: Vec::new(),
        named: specs.len() > 1 || args.plans_from_stdin,
        multi: MultiProgress::new(),
        failed_plans: Vec::new(),
    };
    for spec in specs {
        scheduler.add(spec)?;
    }
    let mut executor = executor(&args, &scheduler)?;
    let (tx, rx) = mpsc::channel::<Report>();
    if args.plans_from_stdin {
        read_plans_from_stdin(tx.clone());
    }
    execute(
        &mut scheduler,
        &rx,
        &tx,
        executor.as_mut(),
        args.plans_from_stdin,
    )?;

    // Invalid, failed now, or failed before (a recorded divergence is not run again).
    let mut not_ok = 0;
    for sweep in &scheduler.sweeps {
        let recorded = sweep.recorded();
        print!(
            "{}",
            table_text(&sweep.combos, &recorded, sweep.seeds.len())
        );
        not_ok += sweep
            .combos
            .iter()
            .zip(&recorded)
            .filter(|(c, r)| status(c, r, sweep.seeds.len()) != "ok")
            .count();
    }
    if !scheduler.failed_plans.is_empty() {
        bail!(
            "plans read from stdin could not be queued: {}",
            scheduler.failed_plans.join("; ")
        );
    }
    let total: usize = scheduler.sweeps.iter().map(|s| s.combos.len()).sum();
    if not_ok > 0 {
        let tables: Vec<String> = scheduler
            .sweeps
            .iter()
            .map(|s| s.root.join(TABLE).display().to_string())
            .collect();
        bail!(
            "{} of {} combinations did not complete (see the status column of {})",
            not_ok,
            total,
            tables.join(", ")
        );
    }
    Ok(())
}
