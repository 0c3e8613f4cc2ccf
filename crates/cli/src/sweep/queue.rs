//! The queue of `real train` jobs: the scheduler that orders them by priority and writes a
//! sweep's table when its last job ends, the [`Executor`] interface, and the main loop.

use std::collections::VecDeque;
use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::Path;
use std::sync::mpsc;

use anyhow::Result;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use real_results::layout::{self, TABLE};

use super::plan::{Combination, Sweep, SweepSpec, Work, prepare, read_plan, seed_dir, work};
use super::table::table_csv;
use crate::output::write_atomic;

/// The sweeps of a run and the jobs not started yet.
pub(super) struct Scheduler {
    pub(super) sweeps: Vec<Sweep>,
    /// In arrival order; [`Scheduler::next`] picks by priority.
    pub(super) queue: Vec<Job>,
    /// Per sweep, its jobs queued or running: its table is written when none is left.
    pub(super) outstanding: Vec<usize>,
    /// Several sweeps share the queue: progress lines name the sweep.
    pub(super) named: bool,
    /// The progress bars, which lines on stdout must not tear.
    pub(super) multi: MultiProgress,
    /// Plans read from stdin that could not be queued, with their errors.
    pub(super) failed_plans: Vec<String>,
}

/// One `real train` process to start: a combination of a sweep and what it needs.
pub(super) struct Job {
    pub(super) priority: i64,
    pub(super) sweep: usize,
    pub(super) combo: usize,
    pub(super) work: Work,
}

impl Scheduler {
    /// Prepares the sweep of `spec` and queues what its combinations still need; a sweep
    /// with nothing to do writes its table at once.
    pub(super) fn add(&mut self, spec: SweepSpec) -> Result<()> {
        let sweep = prepare(spec)?;
        let s = self.sweeps.len();
        let mut queued = 0;
        for (c, combo) in sweep.combos.iter().enumerate() {
            let label = sweep.label(combo, self.named);
            match &combo.config {
                Err(e) => eprintln!("{label}: invalid config: {e}"),
                Ok(config) => {
                    let jobs = work(config, &combo.dir, &sweep.seeds, sweep.spec.seeds_per_run);
                    if jobs.is_empty() {
                        eprintln!("{label}: complete, skipped");
                    }
                    for work in jobs {
                        self.queue.push(Job {
                            priority: sweep.spec.priority,
                            sweep: s,
                            combo: c,
                            work,
                        });
                        queued += 1;
                    }
                }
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
    pub(super) fn next(&mut self) -> Option<Job> {
        let best = self.queue.iter().map(|j| j.priority).max()?;
        let i = self.queue.iter().position(|j| j.priority == best)?;
        Some(self.queue.remove(i))
    }

    /// A job of sweep `s` has ended: once it was the last, the sweep's table is written.
    pub(super) fn job_ended(&mut self, s: usize) -> Result<()> {
        self.outstanding[s] -= 1;
        match self.outstanding[s] {
            0 => self.write_table(s),
            _ => Ok(()),
        }
    }

    /// Writes sweep `s`'s table and announces it on stdout ([`layout::TABLE_WRITTEN`]).
    pub(super) fn write_table(&self, s: usize) -> Result<()> {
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
pub(super) fn read_plans_from_stdin(tx: mpsc::Sender<Report>) {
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

/// What the main loop hears from its threads.
pub(super) enum Report {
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
pub(super) struct Task {
    pub(super) sweep: usize,
    pub(super) combo: usize,
    pub(super) label: String,
    pub(super) args: Vec<OsString>,
}

impl Task {
    /// Its end, for the main loop.
    pub(super) fn done(&self, result: Result<(), String>, seconds: f64) -> Report {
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
pub(super) trait Executor {
    /// How many tasks may be started and not yet ended at once.
    fn slots(&self) -> usize;
    /// Starts `tasks` (in priority order); each one's end is sent on `tx`. An error here is
    /// the sweep's; a task that cannot start is that task's failed `Done`.
    fn start(&mut self, tasks: Vec<Task>, tx: &mpsc::Sender<Report>, ui: &Ui) -> Result<()>;
}

/// What executors draw and print on: the progress bars, or plain lines when stderr is not a
/// terminal.
pub(super) struct Ui {
    pub(super) terminal: bool,
    pub(super) multi: MultiProgress,
    /// The sweep's bar over all tasks (on a terminal).
    pub(super) overall: Option<ProgressBar>,
}

impl Ui {
    /// A line that does not tear the bars.
    pub(super) fn say(&self, line: String) {
        match &self.overall {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }
}

/// The arguments of the `real train` that does `work` for `combo` of `sweep`.
pub(super) fn train_args(sweep: &Sweep, combo: &Combination, work: &Work) -> Vec<OsString> {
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
    }
    args
}

/// Runs the queued jobs on `executor`, and while `plans_open` the sweeps of the plans that
/// arrive; a failed job's error goes to its combination.
pub(super) fn execute(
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
    let ui = Ui {
        terminal,
        multi: scheduler.multi.clone(),
        overall: terminal.then(|| overall_bar(&scheduler.multi, total)),
    };
    let (mut running, mut finished, mut failed) = (0, 0, 0);
    loop {
        let tasks = next_tasks(scheduler, executor.slots().saturating_sub(running));
        running += tasks.len();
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
                failed += usize::from(result.is_err());
                job_done(scheduler, &ui, (sweep, combo), result, seconds)?;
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

/// The bar of the whole queue, `total` jobs long.
fn overall_bar(multi: &MultiProgress, total: usize) -> ProgressBar {
    let bar = multi.add(ProgressBar::new(total as u64 * PER_JOB));
    bar.set_style(
        ProgressStyle::with_template(
            "sweep [{elapsed_precise}] {wide_bar} {percent}% eta {eta} {msg}",
        )
        .expect("valid template"),
    );
    bar
}

/// Up to `free` jobs from the queue, as tasks for the executor.
fn next_tasks(scheduler: &mut Scheduler, free: usize) -> Vec<Task> {
    let mut tasks = Vec::new();
    while tasks.len() < free {
        let Some(job) = scheduler.next() else {
            break;
        };
        let sweep = &scheduler.sweeps[job.sweep];
        let combo = &sweep.combos[job.combo];
        let mut label = sweep.label(combo, scheduler.named);
        if sweep.spec.seeds_per_run.is_some() {
            // A combination has several processes: say which.
            label += &match &job.work {
                Work::Fresh(seeds) => {
                    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
                    format!(" (seeds {})", list.join(","))
                }
                Work::Resume(dir) => format!(" ({})", dir.display()),
            };
        }
        tasks.push(Task {
            sweep: job.sweep,
            combo: job.combo,
            label,
            args: train_args(sweep, combo, &job.work),
        });
    }
    tasks
}

/// A job has ended: says how, keeps its failure for the table, and lets its sweep
/// finish once it was the last.
fn job_done(
    scheduler: &mut Scheduler,
    ui: &Ui,
    (sweep, combo): (usize, usize),
    result: Result<(), String>,
    seconds: f64,
) -> Result<()> {
    let label =
        scheduler.sweeps[sweep].label(&scheduler.sweeps[sweep].combos[combo], scheduler.named);
    match result {
        Ok(()) => ui.say(format!("{label}: done in {seconds:.0} s")),
        Err(e) => {
            ui.say(format!("{label}: FAILED: {e}"));
            scheduler.sweeps[sweep].combos[combo].failure = Some(e);
        }
    }
    scheduler.job_ended(sweep)
}

/// Progress units per job on the overall bar.
pub(super) const PER_JOB: u64 = 1000;

/// The last lines a `real train` printed that are not progress lines: what its row says
/// when it fails.
#[derive(Default)]
pub(super) struct Tail(VecDeque<String>);

impl Tail {
    pub(super) const LINES: usize = 20;

    /// Keeps `line` unless it is a progress line (returned parsed instead).
    pub(super) fn keep(&mut self, line: String) -> Option<(u64, u64, f64)> {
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
    pub(super) fn text(self) -> String {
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
pub(super) fn parse_progress(line: &str) -> Option<(u64, u64, f64)> {
    let rest = line.strip_prefix("step ")?;
    let mut words = rest.split_whitespace();
    let (step, total) = words.next()?.split_once('/')?;
    let (step, total) = (step.parse().ok()?, total.parse().ok()?);
    if (words.next()?, words.next()?) != ("test", "return") {
        return None;
    }
    Some((step, total, words.next()?.parse().ok()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn progress_lines_parse_and_others_do_not() {
        assert_eq!(
            parse_progress("step 3000/100000  test return 1.234  2100 steps/s"),
            Some((3000, 100000, 1.234))
        );
        assert_eq!(parse_progress("error: `agent.lr`: must be > 0"), None);
        assert_eq!(parse_progress("step 12 of 40"), None);
    }
}
