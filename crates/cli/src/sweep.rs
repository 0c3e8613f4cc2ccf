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
mod slurm;

use std::collections::VecDeque;
use std::ffi::OsString;
use std::fmt::Write as _;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use real_results::layout::{
    self, CHECKPOINT, CONFIG, RUNS, SUMMARY, SWEEP, TABLE, attack_columns, columns, group_dir_name,
    seed_dir_name,
};
use real_results::stats::{MeanSe, SeedStats};
use real_robust::{ExactAttack, TimelineReport};
use serde::{Deserialize, Serialize};

use crate::config::RunConfig;
use crate::output::{RunFailure, SeedSummary, Summary, write_atomic};
use crate::train::parse_seeds;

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
    /// Several sweeps as one queue of jobs, `--jobs` at once: a TOML file of `[[sweep]]`
    /// tables with the keys `config`, `grid`, `set`, `seeds` and `out` of the flags above
    /// (paths relative to the current folder), and optionally `priority` (an integer,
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

/// One sweep: what the flags (or one `[[sweep]]` table of a plan) say.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepSpec {
    config: PathBuf,
    #[serde(default)]
    grid: Vec<String>,
    seeds: String,
    #[serde(default)]
    set: Vec<String>,
    out: Option<PathBuf>,
    /// The queue starts jobs of higher priority first.
    #[serde(default)]
    priority: i64,
}

/// `--plan`: several sweeps.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Plan {
    sweep: Vec<SweepSpec>,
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
            }]);
        };
        read_plan(path)
    }
}

/// The sweeps of a plan file.
fn read_plan(path: &Path) -> Result<Vec<SweepSpec>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read plan {}", path.display()))?;
    let plan: Plan =
        toml::from_str(&text).map_err(|e| anyhow!("plan {}: {}", path.display(), e.message()))?;
    if plan.sweep.is_empty() {
        bail!("plan {}: no [[sweep]] table", path.display());
    }
    Ok(plan.sweep)
}

/// A sweep ready to run: its seeds, axes, output folder and combinations.
struct Sweep {
    spec: SweepSpec,
    seeds: Vec<u64>,
    axes: Vec<Axis>,
    root: PathBuf,
    combos: Vec<Combination>,
}

/// One grid axis: a dotted config key and its values (as written, TOML syntax).
#[derive(Debug, Clone, PartialEq)]
struct Axis {
    key: String,
    values: Vec<String>,
}

/// One point of the grid and what became of it.
struct Combination {
    /// `(key, value)` per axis, in axis order.
    assignment: Vec<(String, String)>,
    /// Folder of its runs: `<out>/runs/<label>`.
    dir: PathBuf,
    /// The resolved config, or why there is none.
    config: Result<RunConfig, String>,
    /// Set when its process fails.
    failure: Option<String>,
}

impl Combination {
    fn label(&self) -> String {
        layout::combination_label(&self.assignment)
    }

    fn overrides(&self, base: &[String]) -> Vec<String> {
        let mut all = base.to_vec();
        all.extend(self.assignment.iter().map(|(k, v)| format!("{k}={v}")));
        all
    }
}

/// What one combination still needs.
enum Work {
    Complete,
    /// Train these seeds from scratch.
    Fresh(Vec<u64>),
    /// Continue from the checkpoint in this folder.
    Resume(PathBuf),
}

/// Provenance of a sweep, written next to its table.
#[derive(Serialize)]
struct SweepRecord<'a> {
    config: String,
    grid: &'a [String],
    set: &'a [String],
    seeds: &'a [u64],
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
    let exe = std::env::current_exe().context("cannot find the running `real` binary")?;
    let mut executor: Box<dyn Executor> = match args.executor {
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
    };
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

/// The sweeps of a run and the jobs not started yet.
struct Scheduler {
    sweeps: Vec<Sweep>,
    /// In arrival order; [`Scheduler::next`] picks by priority.
    queue: Vec<Job>,
    /// Per sweep, its jobs queued or running: its table is written when none is left.
    outstanding: Vec<usize>,
    /// Several sweeps share the queue: progress lines name the sweep.
    named: bool,
    /// The progress bars, which lines on stdout must not tear.
    multi: MultiProgress,
    /// Plans read from stdin that could not be queued, with their errors.
    failed_plans: Vec<String>,
}

/// One `real train` process to start: a combination of a sweep and what it needs.
struct Job {
    priority: i64,
    sweep: usize,
    combo: usize,
    work: Work,
}

impl Scheduler {
    /// Prepares the sweep of `spec` and queues what its combinations still need; a sweep
    /// with nothing to do writes its table at once.
    fn add(&mut self, spec: SweepSpec) -> Result<()> {
        let sweep = prepare(spec)?;
        let s = self.sweeps.len();
        let mut queued = 0;
        for (c, combo) in sweep.combos.iter().enumerate() {
            let label = sweep.label(combo, self.named);
            match &combo.config {
                Err(e) => eprintln!("{label}: invalid config: {e}"),
                Ok(config) => match work(config, &combo.dir, &sweep.seeds)? {
                    Work::Complete => eprintln!("{label}: complete, skipped"),
                    work => {
                        self.queue.push(Job {
                            priority: sweep.spec.priority,
                            sweep: s,
                            combo: c,
                            work,
                        });
                        queued += 1;
                    }
                },
            }
        }
        self.sweeps.push(sweep);
        self.outstanding.push(queued);
        if queued == 0 {
            self.write_table(s)?;
        }
        Ok(())
    }

    /// The next job to start: the first queued of the highest priority.
    fn next(&mut self) -> Option<Job> {
        let best = self.queue.iter().map(|j| j.priority).max()?;
        let i = self.queue.iter().position(|j| j.priority == best)?;
        Some(self.queue.remove(i))
    }

    /// A job of sweep `s` has ended: once it was the last, the sweep's table is written.
    fn job_ended(&mut self, s: usize) -> Result<()> {
        self.outstanding[s] -= 1;
        match self.outstanding[s] {
            0 => self.write_table(s),
            _ => Ok(()),
        }
    }

    /// Writes sweep `s`'s table and announces it on stdout ([`layout::TABLE_WRITTEN`]).
    fn write_table(&self, s: usize) -> Result<()> {
        let sweep = &self.sweeps[s];
        let table = table_csv(&sweep.axes, &sweep.combos, &sweep.recorded(), &sweep.seeds);
        let path = sweep.root.join(TABLE);
        write_atomic(&path, table.as_bytes())?;
        self.multi
            .suspend(|| println!("{}{}", layout::TABLE_WRITTEN, path.display()));
        Ok(())
    }
}

/// Reads plan paths from stdin, one a line, and sends each plan's sweeps (or why it cannot
/// be read) until stdin closes.
fn read_plans_from_stdin(tx: mpsc::Sender<Report>) {
    std::thread::spawn(move || {
        for line in std::io::stdin().lines() {
            let Ok(line) = line else { break };
            let path = line.trim();
            if path.is_empty() {
                continue;
            }
            let plan = read_plan(Path::new(path)).map_err(|e| format!("{e:#}"));
            if tx.send(Report::Plan(plan)).is_err() {
                return;
            }
        }
        let _ = tx.send(Report::PlansEnd);
    });
}

/// Parses a sweep's flags, resolves every combination's config and writes `sweep.json`.
fn prepare(spec: SweepSpec) -> Result<Sweep> {
    let seeds = parse_seeds(&spec.seeds)?;
    let axes = spec
        .grid
        .iter()
        .map(|g| parse_axis(g))
        .collect::<Result<Vec<_>>>()?;
    // The base config must be sound on its own; each combination is then checked by itself.
    let base = RunConfig::load(&spec.config, &spec.set)?;
    let root = spec
        .out
        .clone()
        .unwrap_or_else(|| Path::new("results/sweeps").join(&base.name));
    let combos: Vec<Combination> = product(&axes)
        .into_iter()
        .map(|assignment| {
            let mut c = Combination {
                assignment,
                dir: PathBuf::new(),
                config: Err(String::new()),
                failure: None,
            };
            c.dir = root
                .join(RUNS)
                .join(layout::combination_dir_name(&c.label()));
            c.config = RunConfig::load(&spec.config, &c.overrides(&spec.set))
                .map_err(|e| format!("{e:#}"));
            c
        })
        .collect();
    let record = SweepRecord {
        config: spec.config.display().to_string(),
        grid: &spec.grid,
        set: &spec.set,
        seeds: &seeds,
    };
    write_atomic(
        &root.join(SWEEP),
        (serde_json::to_string_pretty(&record)? + "\n").as_bytes(),
    )?;
    Ok(Sweep {
        spec,
        seeds,
        axes,
        root,
        combos,
    })
}

impl Sweep {
    /// Per combination, the summaries its seeds have recorded.
    fn recorded(&self) -> Vec<Vec<Option<SeedSummary>>> {
        self.combos
            .iter()
            .map(|c| seed_summaries(c, &self.seeds))
            .collect()
    }

    /// How a combination is named in progress lines: prefixed by the sweep's folder name
    /// when several sweeps share the queue.
    fn label(&self, combo: &Combination, named: bool) -> String {
        match named {
            false => combo.label(),
            true => {
                let name = self.root.file_name().map_or_else(
                    || self.root.display().to_string(),
                    |n| n.to_string_lossy().to_string(),
                );
                format!("{name}/{}", combo.label())
            }
        }
    }
}

/// `key=v1,v2,...`; commas inside brackets or quotes belong to the value (`hidden=[32,32]`).
fn parse_axis(spec: &str) -> Result<Axis> {
    let (key, values) = spec
        .split_once('=')
        .ok_or_else(|| anyhow!("--grid {spec:?}: expected key=v1,v2,..."))?;
    let key = key.trim();
    if key.is_empty() || key.split('.').any(str::is_empty) {
        bail!("--grid {spec:?}: bad key {key:?}");
    }
    let mut out = Vec::new();
    let (mut depth, mut quoted, mut current) = (0i32, false, String::new());
    for ch in values.chars() {
        match ch {
            '"' => quoted = !quoted,
            '[' if !quoted => depth += 1,
            ']' if !quoted => depth -= 1,
            ',' if !quoted && depth == 0 => {
                out.push(std::mem::take(&mut current).trim().to_string());
                continue;
            }
            _ => {}
        }
        current.push(ch);
    }
    out.push(current.trim().to_string());
    if out.iter().any(String::is_empty) {
        bail!("--grid {spec:?}: empty value");
    }
    Ok(Axis {
        key: key.to_string(),
        values: out,
    })
}

/// Every combination of the axes' values, the last axis varying fastest.
fn product(axes: &[Axis]) -> Vec<Vec<(String, String)>> {
    let mut out = vec![Vec::new()];
    for axis in axes {
        out = out
            .into_iter()
            .flat_map(|prefix| {
                axis.values.iter().map(move |v| {
                    let mut next = prefix.clone();
                    next.push((axis.key.clone(), v.clone()));
                    next
                })
            })
            .collect();
    }
    out
}

/// Folder of `seed` in a combination's folder (what `real train` makes of `--out`).
fn seed_dir(dir: &Path, config: &RunConfig, seed: u64) -> PathBuf {
    dir.join(seed_dir_name(&config.name, seed))
}

/// Which seeds still need training, and whether a checkpoint of exactly them can resume.
/// A seed counts as done only if its summary exists and its recorded config is this one, so
/// editing the base config never silently reuses stale results.
fn work(config: &RunConfig, dir: &Path, seeds: &[u64]) -> Result<Work> {
    let mut missing = Vec::new();
    for &seed in seeds {
        let sdir = seed_dir(dir, config, seed);
        // A recorded failure counts as done: the run is a function of its config and seed,
        // so it would fail again.
        let done = sdir.join(SUMMARY).exists() && records(&sdir, config, seed);
        if !done {
            missing.push(seed);
        }
    }
    if missing.is_empty() {
        return Ok(Work::Complete);
    }
    let ckpt_dir = match missing.as_slice() {
        [seed] => seed_dir(dir, config, *seed),
        many => dir.join(group_dir_name(&config.name, many)),
    };
    if ckpt_dir.join(CHECKPOINT).exists() && records(&ckpt_dir, config, missing[0]) {
        return Ok(Work::Resume(ckpt_dir));
    }
    Ok(Work::Fresh(missing))
}

/// Whether `dir/config.toml` records `config` with `seed`: compared as parsed, resolved
/// configs, so a file written by an older version that lacked a sub-table it did not use
/// (filled with its default when read) still counts, and any changed value does not.
fn records(dir: &Path, config: &RunConfig, seed: u64) -> bool {
    let expected = RunConfig {
        seed,
        ..config.clone()
    }
    .resolved();
    RunConfig::load(&dir.join(CONFIG), &[]).is_ok_and(|recorded| recorded.resolved() == expected)
}

/// What the main loop hears from its threads.
enum Report {
    /// An executor: a task's process ended.
    Done {
        sweep: usize,
        combo: usize,
        result: Result<(), String>,
        seconds: f64,
    },
    /// `--plans-from-stdin`: the sweeps of one more plan, or why it cannot be read.
    Plan(Result<Vec<SweepSpec>, String>),
    /// `--plans-from-stdin`: stdin is closed.
    PlansEnd,
}

/// One `real train` process for an executor to run: which combination it serves, how
/// progress lines name it, and its arguments after the binary (paths relative to the
/// current folder).
struct Task {
    sweep: usize,
    combo: usize,
    label: String,
    args: Vec<OsString>,
}

impl Task {
    /// Its end, for the main loop.
    fn done(&self, result: Result<(), String>, seconds: f64) -> Report {
        Report::Done {
            sweep: self.sweep,
            combo: self.combo,
            result,
            seconds,
        }
    }
}

/// Where tasks run. The main loop hands an executor the queue's next tasks (highest priority
/// first) while fewer than [`Executor::slots`] are running, and hears each one's end as a
/// [`Report::Done`].
trait Executor {
    /// How many tasks may be started and not yet ended at once.
    fn slots(&self) -> usize;
    /// Starts `tasks` (in priority order); each one's end is sent on `tx`. An error here is
    /// the sweep's; a task that cannot start is that task's failed `Done`.
    fn start(&mut self, tasks: Vec<Task>, tx: &mpsc::Sender<Report>, ui: &Ui) -> Result<()>;
}

/// What executors draw and print on: the progress bars, or plain lines when stderr is not a
/// terminal.
struct Ui {
    terminal: bool,
    multi: MultiProgress,
    /// The sweep's bar over all tasks (on a terminal).
    overall: Option<ProgressBar>,
}

impl Ui {
    /// A line that does not tear the bars.
    fn say(&self, line: String) {
        match &self.overall {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
}

/// The arguments of the `real train` that does `work` for `combo` of `sweep`.
fn train_args(sweep: &Sweep, combo: &Combination, work: &Work) -> Vec<OsString> {
    let config = combo.config.as_ref().expect("only valid combos are queued");
    let mut args: Vec<OsString> = vec!["train".into()];
    match work {
        Work::Resume(dir) => {
            args.push("--resume".into());
            args.push(dir.into());
        }
        Work::Fresh(seeds) => {
            let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
            let out = match seeds.as_slice() {
                [seed] => seed_dir(&combo.dir, config, *seed),
                _ => combo.dir.clone(),
            };
            args.push("--config".into());
            args.push(sweep.spec.config.clone().into());
            args.extend(["--seeds".into(), list.join(",").into(), "--out".into()]);
            args.push(out.into());
            // A resumed run reads its recorded config instead.
            for item in combo.overrides(&sweep.spec.set) {
                args.extend(["--set".into(), item.into()]);
            }
        }
        Work::Complete => unreachable!("complete combinations are not queued"),
    }
    args
}

/// Runs the queued jobs on `executor`, and while `plans_open` the sweeps of the plans that
/// arrive; a failed job's error goes to its combination.
fn execute(
    scheduler: &mut Scheduler,
    rx: &mpsc::Receiver<Report>,
    tx: &mpsc::Sender<Report>,
    executor: &mut dyn Executor,
    mut plans_open: bool,
) -> Result<()> {
    let mut total = scheduler.queue.len();
    if total == 0 && !plans_open {
        return Ok(());
    }
    let terminal = std::io::stderr().is_terminal();
    let overall = terminal.then(|| {
        let bar = scheduler
            .multi
            .add(ProgressBar::new(total as u64 * PER_JOB));
        bar.set_style(
            ProgressStyle::with_template(
                "sweep [{elapsed_precise}] {wide_bar} {percent}% eta {eta} {msg}",
            )
            .expect("valid template"),
        );
        bar
    });
    let ui = Ui {
        terminal,
        multi: scheduler.multi.clone(),
        overall,
    };
    let (mut running, mut finished, mut failed) = (0, 0, 0);
    loop {
        let mut tasks = Vec::new();
        while running < executor.slots() {
            let Some(job) = scheduler.next() else {
                break;
            };
            let sweep = &scheduler.sweeps[job.sweep];
            let combo = &sweep.combos[job.combo];
            tasks.push(Task {
                sweep: job.sweep,
                combo: job.combo,
                label: sweep.label(combo, scheduler.named),
                args: train_args(sweep, combo, &job.work),
            });
            running += 1;
        }
        if !tasks.is_empty() {
            executor.start(tasks, tx, &ui)?;
        }
        if running == 0 && !plans_open {
            break;
        }
        match rx.recv().expect("the loop holds a sender") {
            Report::Done {
                sweep,
                combo,
                result,
                seconds,
            } => {
                running -= 1;
                finished += 1;
                let label = scheduler.sweeps[sweep]
                    .label(&scheduler.sweeps[sweep].combos[combo], scheduler.named);
                match result {
                    Ok(()) => ui.say(format!("{label}: done in {seconds:.0} s")),
                    Err(e) => {
                        failed += 1;
                        ui.say(format!("{label}: FAILED: {e}"));
                        scheduler.sweeps[sweep].combos[combo].failure = Some(e);
                    }
                }
                scheduler.job_ended(sweep)?;
            }
            Report::Plan(Ok(specs)) => {
                let before = scheduler.queue.len();
                for spec in specs {
                    let config = spec.config.display().to_string();
                    if let Err(e) = scheduler.add(spec) {
                        ui.say(format!("plan sweep of {config}: not queued: {e:#}"));
                        scheduler.failed_plans.push(format!("{config}: {e:#}"));
                    }
                }
                total += scheduler.queue.len() - before;
                if let Some(bar) = &ui.overall {
                    bar.set_length(total as u64 * PER_JOB);
                }
            }
            Report::Plan(Err(e)) => {
                ui.say(format!("plan not queued: {e}"));
                scheduler.failed_plans.push(e);
            }
            Report::PlansEnd => plans_open = false,
        }
        if let Some(bar) = &ui.overall {
            bar.set_position(finished as u64 * PER_JOB);
            bar.set_message(format!("{finished}/{total} jobs, {failed} failed"));
        }
    }
    if let Some(bar) = ui.overall {
        bar.finish_and_clear();
    }
    Ok(())
}

/// Progress units per job on the overall bar.
const PER_JOB: u64 = 1000;

/// The last lines a `real train` printed that are not progress lines: what its row says
/// when it fails.
#[derive(Default)]
struct Tail(VecDeque<String>);

impl Tail {
    const LINES: usize = 20;

    /// Keeps `line` unless it is a progress line (returned parsed instead).
    fn keep(&mut self, line: String) -> Option<(u64, u64, f64)> {
        let progress = parse_progress(&line);
        if progress.is_none() {
            if self.0.len() == Self::LINES {
                self.0.pop_front();
            }
            self.0.push_back(line);
        }
        progress
    }

    /// The kept lines that are not blank, as one line.
    fn text(self) -> String {
        let lines: Vec<String> = self
            .0
            .into_iter()
            .filter(|l| !l.trim().is_empty())
            .collect();
        lines.join(" | ")
    }
}

/// `step 3000/100000  test return 1.234  2100 steps/s` (the plain progress line of `real
/// train`) -> (3000, 100000, 1.234).
fn parse_progress(line: &str) -> Option<(u64, u64, f64)> {
    let rest = line.strip_prefix("step ")?;
    let mut words = rest.split_whitespace();
    let (step, total) = words.next()?.split_once('/')?;
    let (step, total) = (step.parse().ok()?, total.parse().ok()?);
    if (words.next()?, words.next()?) != ("test", "return") {
        return None;
    }
    Some((step, total, words.next()?.parse().ok()?))
}

/// Per-seed summaries of a combination that exist, finished or failed.
fn seed_summaries(combo: &Combination, seeds: &[u64]) -> Vec<Option<SeedSummary>> {
    let Ok(config) = &combo.config else {
        return vec![None; seeds.len()];
    };
    seeds
        .iter()
        .map(|&seed| SeedSummary::read(&seed_dir(&combo.dir, config, seed)))
        .collect()
}

/// The finished runs' summaries among `all`, per seed.
fn finished(all: &[Option<SeedSummary>]) -> Vec<Option<&Summary>> {
    all.iter()
        .map(|s| match s {
            Some(SeedSummary::Finished(summary)) => Some(summary.as_ref()),
            _ => None,
        })
        .collect()
}

/// The first failure recorded among `all`.
fn recorded_failure(all: &[Option<SeedSummary>]) -> Option<&RunFailure> {
    all.iter().find_map(|s| match s {
        Some(SeedSummary::Failed(failed)) => Some(&failed.as_ref().failure),
        _ => None,
    })
}

fn status(combo: &Combination, summaries: &[Option<SeedSummary>], seeds: usize) -> String {
    let done = finished(summaries).iter().flatten().count();
    match (&combo.config, recorded_failure(summaries), &combo.failure) {
        (Err(e), _, _) => format!("invalid: {e}"),
        (_, Some(failure), _) => format!("failed: {}", failure.message),
        (_, None, Some(e)) => format!("failed: {e}"),
        _ if done < seeds => format!("incomplete: {done} of {seeds} seeds"),
        _ => "ok".into(),
    }
}

/// The sweep's table: one row per combination, its axis values, status, statistics of the
/// seeds' final returns, throughput; for runs with an attack test (a `[robust]` section), the
/// statistics over seeds of the protagonist's test return under each attacker; for DBS runs,
/// the Fig. 3 time lines' EI, frequency (Hz), P_beta and reward after switch-on, mean and
/// standard error over all time lines of all seeds, per attacker; then every seed's final
/// return.
fn table_csv(
    axes: &[Axis],
    combos: &[Combination],
    recorded: &[Vec<Option<SeedSummary>>],
    seeds: &[u64],
) -> String {
    let all: Vec<Vec<Option<&Summary>>> = recorded.iter().map(|r| finished(r)).collect();
    let mut attackers: Vec<String> = Vec::new();
    for summary in all.iter().flatten().flatten() {
        for a in &summary.attack {
            if !attackers.contains(&a.attacker) {
                attackers.push(a.attacker.clone());
            }
        }
    }
    // DBS runs: each time-line test (by adversary) gets its metrics, over all time lines of
    // all seeds.
    let mut timelines: Vec<String> = Vec::new();
    for summary in all.iter().flatten().flatten() {
        for t in &summary.timeline {
            if !timelines.contains(&t.adversary) {
                timelines.push(t.adversary.clone());
            }
        }
    }
    let mut out = String::new();
    for axis in axes {
        let _ = write!(out, "{},", csv_field(&axis.key));
    }
    let header = [
        columns::STATUS,
        columns::SEEDS,
        columns::MEAN,
        columns::SE,
        columns::CI95_LOW,
        columns::CI95_HIGH,
        columns::IQM,
        columns::ENV_STEPS_PER_CPU_S,
    ];
    out.push_str(&header.join(","));
    for name in &attackers {
        for stat in [
            columns::MEAN,
            columns::SE,
            columns::CI95_LOW,
            columns::CI95_HIGH,
        ] {
            let _ = write!(out, ",{}", columns::attack(name, stat));
        }
    }
    // N-Chain runs: the oracle's exact values of the attack test.
    let exact = all
        .iter()
        .flatten()
        .flatten()
        .any(|summary| summary.exact.is_some());
    if exact {
        for (name, _) in EXACT_VALUES {
            for stat in [columns::MEAN, columns::SE] {
                let _ = write!(out, ",{}", columns::exact(name, stat));
            }
        }
        for stat in [columns::MEAN, columns::MIN] {
            let _ = write!(
                out,
                ",{}",
                columns::exact(attack_columns::DAMAGE_RATIO, stat)
            );
        }
    }
    for name in &timelines {
        for (metric, _) in TIMELINE_METRICS {
            for stat in [columns::MEAN, columns::SE] {
                let _ = write!(out, ",{}", columns::timeline(name, metric, stat));
            }
        }
    }
    for &seed in seeds {
        let _ = write!(out, ",{}", columns::seed(seed));
    }
    out.push('\n');
    for ((combo, sums), recorded) in combos.iter().zip(&all).zip(recorded) {
        let values: Vec<f64> = sums.iter().flatten().map(|s| s.final_return).collect();
        for (_, value) in &combo.assignment {
            let _ = write!(out, "{},", csv_field(value));
        }
        let _ = write!(
            out,
            "{},{}",
            csv_field(&status(combo, recorded, seeds.len())),
            values.len()
        );
        match SeedStats::of(&values) {
            Some(s) => {
                let _ = write!(
                    out,
                    ",{},{},{},{},{}",
                    s.mean, s.standard_error, s.ci95.0, s.ci95.1, s.iqm
                );
            }
            None => out.push_str(",,,,,"),
        }
        // Seeds trained together share one process: its throughput counts all of them.
        let speeds: Vec<f64> = sums
            .iter()
            .flatten()
            .map(|s| s.env_steps_per_cpu_s)
            .collect();
        match speeds.is_empty() {
            true => out.push(','),
            false => {
                let _ = write!(out, ",{:.0}", real_results::stats::mean(&speeds));
            }
        }
        for name in &attackers {
            let returns: Vec<f64> = sums
                .iter()
                .flatten()
                .filter_map(|s| s.attack.iter().find(|a| &a.attacker == name))
                .map(|a| a.mean_return)
                .collect();
            match SeedStats::of(&returns) {
                Some(s) => {
                    let _ = write!(
                        out,
                        ",{},{},{},{}",
                        s.mean, s.standard_error, s.ci95.0, s.ci95.1
                    );
                }
                None => out.push_str(",,,,"),
            }
        }
        if exact {
            let values: Vec<&ExactAttack> = sums
                .iter()
                .flatten()
                .filter_map(|s| s.exact.as_ref())
                .collect();
            for (_, value) in EXACT_VALUES {
                let xs: Vec<f64> = values.iter().filter_map(|e| value(e)).collect();
                match xs.is_empty() {
                    true => out.push_str(",,"),
                    false => {
                        let m = MeanSe::of(&xs);
                        let _ = write!(out, ",{},{}", m.mean, m.se);
                    }
                }
            }
            let ratios: Vec<f64> = values.iter().filter_map(|e| e.damage_ratio()).collect();
            match ratios.is_empty() {
                true => out.push_str(",,"),
                false => {
                    let min = ratios.iter().copied().fold(f64::INFINITY, f64::min);
                    let _ = write!(out, ",{},{min}", real_results::stats::mean(&ratios));
                }
            }
        }
        for name in &timelines {
            let reports: Vec<&TimelineReport> = sums
                .iter()
                .flatten()
                .filter_map(|s| s.timeline.iter().find(|t| &t.adversary == name))
                .collect();
            for (_, value) in TIMELINE_METRICS {
                let groups: Vec<(usize, MeanSe)> = reports
                    .iter()
                    .filter_map(|r| value(r).map(|m| (r.timelines, m)))
                    .collect();
                match groups.is_empty() {
                    true => out.push_str(",,"),
                    false => {
                        let m = MeanSe::pooled(&groups);
                        let _ = write!(out, ",{},{}", m.mean, m.se);
                    }
                }
            }
        }
        for s in sums {
            match s {
                Some(s) => {
                    let _ = write!(out, ",{}", s.final_return);
                }
                None => out.push(','),
            }
        }
        out.push('\n');
    }
    out
}

/// The exact values of the attack test in the table: column name, value.
type ExactValue = (&'static str, fn(&ExactAttack) -> Option<f64>);
const EXACT_VALUES: [ExactValue; 4] = [
    (attack_columns::EXACT_UNATTACKED, |e| {
        Some(e.unattacked_return)
    }),
    (attack_columns::EXACT_BEST_RESPONSE, |e| {
        Some(e.best_response_return)
    }),
    (attack_columns::EXACT_TRAINED_ATTACKER, |e| {
        e.trained_attacker_return
    }),
    (attack_columns::ROBUST_OPTIMUM, |e| {
        Some(e.robust_optimum_return)
    }),
];

/// The time-line metrics of the table: column name, value.
type TimelineMetric = (&'static str, fn(&TimelineReport) -> Option<MeanSe>);
const TIMELINE_METRICS: [TimelineMetric; 4] = [
    (columns::EI, |r| r.error_index),
    (columns::HZ, |r| Some(r.frequency_hz)),
    (columns::BETA, |r| Some(r.beta_normalised)),
    (columns::REWARD, |r| Some(r.reward)),
];

/// The table for a reader: label, mean +- se, CI, IQM.
fn table_text(
    combos: &[Combination],
    recorded: &[Vec<Option<SeedSummary>>],
    seeds: usize,
) -> String {
    let width = combos
        .iter()
        .map(|c| c.label().len())
        .max()
        .unwrap_or(4)
        .max(11);
    let mut out = format!(
        "{:width$}  {:>16}  {:>17}  {:>7}  seeds\n",
        "combination", "mean +- se", "95% CI", "IQM"
    );
    for (combo, recorded) in combos.iter().zip(recorded) {
        let values: Vec<f64> = finished(recorded)
            .iter()
            .flatten()
            .map(|s| s.final_return)
            .collect();
        let label = combo.label();
        match SeedStats::of(&values) {
            Some(s) if values.len() == seeds => {
                let _ = writeln!(
                    out,
                    "{label:width$}  {:>8.3} +- {:<5.3}  [{:>6.3}, {:>6.3}]  {:>7.3}  {}",
                    s.mean, s.standard_error, s.ci95.0, s.ci95.1, s.iqm, s.n
                );
            }
            _ => {
                let _ = writeln!(out, "{label:width$}  {}", status(combo, recorded, seeds));
            }
        }
    }
    out
}

/// A CSV field, quoted when it holds a comma, quote or newline.
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_values_split_on_top_level_commas_only() {
        let axis = parse_axis("agent.hidden=[32,32],[64, 64]").unwrap();
        assert_eq!(axis.key, "agent.hidden");
        assert_eq!(axis.values, vec!["[32,32]", "[64, 64]"]);
        let axis = parse_axis("agent.lr = 1e-3, 3e-4").unwrap();
        assert_eq!(axis.values, vec!["1e-3", "3e-4"]);
        assert!(parse_axis("agent.lr").is_err());
        assert!(parse_axis("agent.lr=1e-3,").is_err());
        assert!(parse_axis(".lr=1").is_err());
    }

    #[test]
    fn the_product_has_every_combination_last_axis_fastest() {
        let axes = [parse_axis("a=1,2").unwrap(), parse_axis("b=x,y,z").unwrap()];
        let p = product(&axes);
        assert_eq!(p.len(), 6);
        assert_eq!(
            p[0],
            vec![("a".into(), "1".into()), ("b".into(), "x".into())]
        );
        assert_eq!(
            p[5],
            vec![("a".into(), "2".into()), ("b".into(), "z".into())]
        );
        assert_eq!(product(&[]), vec![Vec::<(String, String)>::new()]);
    }

    #[test]
    fn progress_lines_parse_and_others_do_not() {
        assert_eq!(
            parse_progress("step 3000/100000  test return 1.234  2100 steps/s"),
            Some((3000, 100000, 1.234))
        );
        assert_eq!(parse_progress("error: `agent.lr`: must be > 0"), None);
        assert_eq!(parse_progress("step 12 of 40"), None);
    }

    #[test]
    fn csv_fields_with_commas_are_quoted() {
        assert_eq!(csv_field("ok"), "ok");
        assert_eq!(csv_field("[32,32]"), "\"[32,32]\"");
        assert_eq!(csv_field("say \"x\", y"), "\"say \"\"x\"\", y\"");
        assert_eq!(
            layout::combination_dir_name("agent.hidden=[32,32],env.n=5"),
            "agent.hidden=_32_32__env.n=5"
        );
    }
}
