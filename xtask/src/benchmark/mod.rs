//! `cargo xtask benchmark`: every strategy that has a config `configs/classic/<algo>-<env>.toml`
//! on Gymnasium's classic control tasks (CartPole-v1, Acrobot-v1, MountainCar-v0), each over
//! the same training seeds, against the published numbers.
//!
//! Two scores per seed, because published tables use both:
//! - **greedy**: the run's final return (`summary.json`): the mean over its last
//!   `train.final_window` evaluations of the greedy policy's return over
//!   `train.eval_episodes` test episodes;
//! - **training**: the mean return of the training episodes (exploring, as they were played;
//!   `episodes.csv`) that ended in the last tenth of the run, which is what CleanRL's
//!   benchmark reports (its `charts/episodic_return`).
//!
//! Over seeds: the mean with Student's t 95% interval, and the interquartile mean with
//! rliable's stratified percentile-bootstrap interval (a bootstrap of 10 values covers less
//! than its nominal 95%; the t interval is the covering one). Writes
//! `<results>/benchmark.csv`, `<results>/benchmark-seeds.csv`, `<results>/benchmark.png`
//! (greedy and training learning curves with t bands over seeds) and `<results>/README.md`.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_results::layout::{EPISODES, EVALS, SUMMARY};
use real_results::stats::{mean_ci, pooled_iqm};

use crate::figures::{Panel, Style};
use crate::plots::{OrderedX, line_of, strategy_label};
use crate::protocol::Protocol;
use crate::tables::{column_pairs, dirs_with, write_table};
use crate::{repo, run_plan};

mod robust;
mod tuning;

/// A classic control task: `kind` in configs, Gymnasium's id, the return a solved run
/// reaches (Gymnasium's `reward_threshold` for CartPole and Acrobot; MountainCar's -110 is
/// beyond DQN's published numbers, so the bar there is the issue's -200, CleanRL's level).
struct ClassicTask {
    kind: &'static str,
    gym_id: &'static str,
    bar: f64,
}

const TASKS: [ClassicTask; 3] = [
    ClassicTask {
        kind: "cartpole",
        gym_id: "CartPole-v1",
        bar: 475.0,
    },
    ClassicTask {
        kind: "acrobot",
        gym_id: "Acrobot-v1",
        bar: -100.0,
    },
    ClassicTask {
        kind: "mountaincar",
        gym_id: "MountainCar-v0",
        bar: -200.0,
    },
];

/// A published score: strategy, task, where from, mean and standard deviation over its seeds.
struct Published {
    algo: &'static str,
    kind: &'static str,
    source: &'static str,
    mean: f64,
    sd: Option<f64>,
}

const CLEANRL: &str = "CleanRL dqn.py, 3 seeds, 500k steps, training episodes";
const CLEANRL_JAX: &str = "CleanRL dqn_jax.py, 3 seeds, 500k steps, training episodes";

const PUBLISHED: [Published; 6] = [
    Published {
        algo: "dqn",
        kind: "cartpole",
        source: CLEANRL,
        mean: 488.69,
        sd: Some(16.11),
    },
    Published {
        algo: "dqn",
        kind: "acrobot",
        source: CLEANRL,
        mean: -91.54,
        sd: Some(7.20),
    },
    Published {
        algo: "dqn",
        kind: "mountaincar",
        source: CLEANRL,
        mean: -194.95,
        sd: Some(8.48),
    },
    Published {
        algo: "dqn",
        kind: "cartpole",
        source: CLEANRL_JAX,
        mean: 498.38,
        sd: None,
    },
    Published {
        algo: "dqn",
        kind: "acrobot",
        source: CLEANRL_JAX,
        mean: -88.89,
        sd: None,
    },
    Published {
        algo: "dqn",
        kind: "mountaincar",
        source: CLEANRL_JAX,
        mean: -188.90,
        sd: None,
    },
];

#[derive(clap::Args, Debug, Clone)]
pub struct BenchmarkArgs {
    /// Runs at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Training seeds of every (strategy, task).
    #[arg(long, default_value = "1..10")]
    seeds: String,
    /// Only these configs (`<algo>-<env>`, repeatable); default every one.
    #[arg(long = "only")]
    only: Vec<String>,
    /// Only write the tables, figure and README from the runs that exist.
    #[arg(long)]
    no_run: bool,
    /// Run the tuning sweeps of the strategies that have a grid (see `tuning.rs`) instead,
    /// and write `tuning.csv`.
    #[arg(long)]
    tune: bool,
    /// Run REAL against standard DQN on CartPole-v1, each attacked after training (see
    /// `robust.rs`), instead of the benchmark's runs.
    #[arg(long, conflicts_with = "tune")]
    robust: bool,
    /// The benchmark's folder (sweeps, tables, figure, README).
    #[arg(long, default_value = "results/benchmarks")]
    results: PathBuf,
}

/// One benchmark config: its strategy, its task and its file.
struct Entry {
    algo: String,
    task: &'static ClassicTask,
    config: PathBuf,
}

impl Entry {
    fn name(&self) -> String {
        format!("{}-{}", self.algo, self.task.kind)
    }

    /// The folder of its seeds (the sweep's one combination, with no grid).
    fn runs(&self, results: &Path) -> PathBuf {
        results.join("sweeps").join(self.name()).join("runs/base")
    }
}

/// Every `configs/classic/<algo>-<env>.toml`, by task then strategy.
fn entries(root: &Path, only: &[String]) -> Result<Vec<Entry>> {
    let dir = root.join("configs/classic");
    let mut out = Vec::new();
    for task in &TASKS {
        let mut found: Vec<Entry> = std::fs::read_dir(&dir)
            .with_context(|| format!("cannot read {}", dir.display()))?
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_string_lossy().to_string();
                let stem = name.strip_suffix(".toml")?;
                let (algo, kind) = stem.split_once('-')?;
                (kind == task.kind).then(|| Entry {
                    algo: algo.to_string(),
                    task,
                    config: e.path(),
                })
            })
            .filter(|e| only.is_empty() || only.contains(&e.name()))
            .collect();
        found.sort_by(|a, b| a.algo.cmp(&b.algo));
        out.extend(found);
    }
    if out.is_empty() {
        bail!("no config under {} matches", dir.display());
    }
    Ok(out)
}

pub fn benchmark(args: &BenchmarkArgs) -> Result<()> {
    let root = repo();
    let results = root.join(&args.results);
    let entries = entries(&root, &args.only)?;
    let protocol = Protocol::load(&root)?;
    if !args.no_run {
        let mut plan = String::new();
        if args.robust {
            plan = robust::plan(&root, &results, &protocol);
        }
        for e in entries.iter().filter(|_| !args.robust) {
            let (grid, seeds, out) = match (args.tune, tuning::tuning_of(&e.algo)) {
                (false, _) => (
                    Vec::new(),
                    args.seeds.as_str(),
                    results.join("sweeps").join(e.name()),
                ),
                (true, Some(t)) => (
                    t.grid(),
                    tuning::TUNING_SEEDS,
                    tuning::sweep_dir(&results, e),
                ),
                (true, None) => continue,
            };
            let _ = write!(
                plan,
                "[[sweep]]\nconfig = {:?}\ngrid = {grid:?}\nseeds = {seeds:?}\nout = {:?}\n\n",
                e.config.display().to_string(),
                out.display().to_string()
            );
        }
        let complete = run_plan(&root, &results.join("sweeps/plan.toml"), &plan, args.jobs)?;
        if !complete {
            bail!(
                "some benchmark runs did not complete: see the tables under {}",
                results.join("sweeps").display()
            );
        }
    }
    match args.tune {
        true => tuning::write(&results, &entries),
        false => write(&results, &entries, &protocol),
    }
}

/// One finished seed: its greedy and training scores and its two learning curves.
struct SeedRun {
    seed: u64,
    greedy: f64,
    training: f64,
    /// `(env_step, mean greedy return)` per evaluation.
    evals: Vec<(f64, f64)>,
    /// `(env_step, return)` per training episode.
    episodes: Vec<(f64, f64)>,
}

/// Every finished seed under `runs`.
fn seed_runs(runs: &Path) -> Result<Vec<SeedRun>> {
    let mut out = Vec::new();
    for dir in dirs_with(runs, SUMMARY) {
        let path = dir.join(SUMMARY);
        let text = std::fs::read_to_string(&path)?;
        let json: serde_json::Value = serde_json::from_str(&text)
            .with_context(|| format!("{} is not a run summary", path.display()))?;
        let (Some(seed), Some(greedy), Some(env_steps)) = (
            json["seed"].as_u64(),
            json["final_return"].as_f64(),
            json["env_steps"].as_f64(),
        ) else {
            continue; // a failed run's summary
        };
        let episodes = column_pairs(&dir.join(EPISODES), "return")?;
        let last: Vec<f64> = episodes
            .iter()
            .filter(|(step, _)| *step > 0.9 * env_steps)
            .map(|&(_, r)| r)
            .collect();
        out.push(SeedRun {
            seed,
            greedy,
            training: real_results::stats::mean(&last),
            evals: column_pairs(&dir.join(EVALS), "mean_return")?,
            episodes,
        });
    }
    out.sort_by_key(|s| s.seed);
    Ok(out)
}

/// `mean,low,high,iqm,iqm_low,iqm_high` cells of `values`.
fn score_cells(values: &[f64]) -> String {
    let (m, lo, hi) = mean_ci(values).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    let (q, qlo, qhi) = pooled_iqm(&[values]).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    format!("{m},{lo},{hi},{q},{qlo},{qhi}")
}

/// The tables, the figure and the README from the runs that exist.
fn write(results: &Path, entries: &[Entry], protocol: &Protocol) -> Result<()> {
    let mut rows = vec![
        "algo,env,gym_id,seeds,greedy_mean,greedy_low,greedy_high,greedy_iqm,greedy_iqm_low,\
         greedy_iqm_high,training_mean,training_low,training_high,training_iqm,\
         training_iqm_low,training_iqm_high,bar,greedy_meets_bar,training_meets_bar"
            .to_string(),
    ];
    let mut per_seed = vec!["algo,env,seed,greedy,training".to_string()];
    let mut readme_rows = Vec::new();
    let mut curves: BTreeMap<&str, [Vec<crate::figures::Line>; 2]> = BTreeMap::new();
    for e in entries {
        let seeds = seed_runs(&e.runs(results))?;
        if seeds.is_empty() {
            continue;
        }
        let greedy: Vec<f64> = seeds.iter().map(|s| s.greedy).collect();
        let training: Vec<f64> = seeds.iter().map(|s| s.training).collect();
        let meets = |v: &[f64]| real_results::stats::mean(v) >= e.task.bar;
        rows.push(format!(
            "{},{},{},{},{},{},{},{},{}",
            e.algo,
            e.task.kind,
            e.task.gym_id,
            seeds.len(),
            score_cells(&greedy),
            score_cells(&training),
            e.task.bar,
            meets(&greedy),
            meets(&training)
        ));
        for s in &seeds {
            per_seed.push(format!(
                "{},{},{},{},{}",
                e.algo, e.task.kind, s.seed, s.greedy, s.training
            ));
        }
        readme_rows.push(readme_row(e, &greedy, &training));
        let [greedy_curves, training_curves] = curves.entry(e.task.gym_id).or_default();
        greedy_curves.push(line_of(
            strategy_label(&e.algo),
            &by_step(&seeds, |s| s.evals.clone()),
        ));
        training_curves.push(line_of(
            strategy_label(&e.algo),
            &by_step(&seeds, |s| binned(&s.episodes, 10_000.0)),
        ));
    }
    // The robustness tables first: a folder of robustness runs alone still gets them.
    let robust = robust::write(results, protocol)?;
    if readme_rows.is_empty() {
        bail!(
            "no finished benchmark run under {}{}",
            results.join("sweeps").display(),
            match robust {
                Some(_) => " (robust.csv and robust-seeds.csv are written)",
                None => "",
            }
        );
    }
    write_table(&results.join("benchmark.csv"), &rows)?;
    write_table(&results.join("benchmark-seeds.csv"), &per_seed)?;
    let mut panels = Vec::new();
    for (gym_id, [greedy, training]) in curves {
        for (lines, what) in [
            (greedy, "greedy test return"),
            (training, "training-episode return (10k-step bins)"),
        ] {
            panels.push(Panel {
                title: format!("{gym_id}: {what}"),
                x_label: "env steps".into(),
                y_label: "return".into(),
                style: Style::Band,
                lines,
                marker: None,
                secondary: None,
            });
        }
    }
    crate::figures::render(&results.join("benchmark.png"), &panels, 2)?;
    write_readme(results, &readme_rows, robust.as_deref())
}

/// Per x, the samples over seeds of what `points` reads of each seed.
fn by_step(
    seeds: &[SeedRun],
    points: impl Fn(&SeedRun) -> Vec<(f64, f64)>,
) -> BTreeMap<OrderedX, Vec<f64>> {
    let mut out: BTreeMap<OrderedX, Vec<f64>> = BTreeMap::new();
    for s in seeds {
        for (x, y) in points(s) {
            out.entry(OrderedX(x)).or_default().push(y);
        }
    }
    out
}

/// The mean return of the episodes that ended in each `width`-step bin, at the bin's end.
fn binned(episodes: &[(f64, f64)], width: f64) -> Vec<(f64, f64)> {
    let mut bins: BTreeMap<u64, (f64, usize)> = BTreeMap::new();
    for &(step, r) in episodes {
        let bin = bins
            .entry(((step - 1.0) / width).floor() as u64)
            .or_default();
        bin.0 += r;
        bin.1 += 1;
    }
    bins.into_iter()
        .map(|(b, (sum, n))| ((b + 1) as f64 * width, sum / n as f64))
        .collect()
}

/// A README table row: strategy, task, seeds, both scores, the bar, the published numbers.
fn readme_row(e: &Entry, greedy: &[f64], training: &[f64]) -> String {
    let score = |v: &[f64]| {
        let (m, lo, hi) = mean_ci(v).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        let (q, _, _) = pooled_iqm(&[v]).unwrap_or((f64::NAN, f64::NAN, f64::NAN));
        format!("{m:.1} [{lo:.1}, {hi:.1}] (IQM {q:.1})")
    };
    let published: Vec<String> = PUBLISHED
        .iter()
        .filter(|p| p.algo == e.algo && p.kind == e.task.kind)
        .map(|p| match p.sd {
            Some(sd) => format!("{} ± {sd} ({})", p.mean, p.source),
            None => format!("{} ({})", p.mean, p.source),
        })
        .collect();
    let mark = |v: &[f64]| {
        if real_results::stats::mean(v) >= e.task.bar {
            "yes"
        } else {
            "no"
        }
    };
    format!(
        "| {} | {} | {} | {} | {} | {} ({} / {}) | {} |",
        strategy_label(&e.algo),
        e.task.gym_id,
        greedy.len(),
        score(greedy),
        score(training),
        e.task.bar,
        mark(greedy),
        mark(training),
        if published.is_empty() {
            "-".into()
        } else {
            published.join("; ")
        }
    )
}

fn write_readme(results: &Path, rows: &[String], robust: Option<&str>) -> Result<()> {
    let mut out = String::from(
        "# Classic control benchmark\n\nGenerated by `cargo xtask benchmark` from \
         `configs/classic/<algo>-<env>.toml` (runs under `sweeps/`, not committed). Per \
         strategy and task, over its training seeds: the **greedy** score (each seed's mean \
         greedy test return over its last evaluations, `train.final_window` of them, \
         `train.eval_episodes` episodes each) and the **training** score (each seed's mean \
         return of the exploring training episodes that ended in the last tenth of the run, \
         what CleanRL's benchmark reports), as mean [Student's t 95% interval] and \
         interquartile mean. `bar`: the mean a solved run reaches, and whether each score's \
         mean reaches it (greedy / training).\n\n\
         | strategy | task | seeds | greedy | training | bar (meets: greedy / training) | published |\n\
         |---|---|---|---|---|---|---|\n",
    );
    for r in rows {
        out.push_str(r);
        out.push('\n');
    }
    out.push_str(
        "\n![Learning curves](benchmark.png)\n\nTables: `benchmark.csv` (both scores with t \
         and IQM intervals; the IQM interval is rliable's stratified percentile bootstrap, \
         which covers less than 95% at 10 seeds), `benchmark-seeds.csv` (every seed).\n",
    );
    if results.join("tuning.csv").is_file() {
        let _ = write!(
            out,
            "\nAdam LMCDQN, Bootstrapped DQN and NoisyNet DQN share DQN's settings but their \
             exploration: they act uniformly at random until learning starts (where DQN's \
             epsilon is near 1), then by their own exploration; each one's learning rate and \
             one exploration knob come from `tuning.csv` (`cargo xtask benchmark --tune`: a 2 x 2 grid per strategy and task \
             over seeds {}, apart from the benchmark's; the pick has the highest mean greedy \
             score).\n",
            tuning::TUNING_SEEDS.replace("..", "-")
        );
    }
    if let Some(sentence) = robust {
        let _ = write!(
            out,
            "\n## REAL on CartPole-v1\n\nBy `cargo xtask benchmark --robust` (`{}`), judged by \
             the verdict protocol (`results/PROTOCOL.md`). Tables: `robust.csv` (per arm), \
             `robust-seeds.csv` (every protagonist).\n\n{sentence}\n",
            robust::CONFIG
        );
    }
    crate::tables::write_text(&results.join("README.md"), &out)
}
