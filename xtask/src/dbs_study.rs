//! `cargo xtask dbs-study`: why the DBS controllers fail to find the stimulation their
//! reward pays for, and which configuration learns it.
//!
//! DQN and Adam LMCDQN at C = 0.09 over the same 5 training seeds, standard training, one
//! sweep per (strategy, configuration). Stage 1 changes one thing at a time from the base:
//! discount, target sync, learning rate, exploration, replay size, observation history.
//! Stage 2 trains longer, on its own and with stage 1's discounts, and builds on the
//! learning rate that helped most in stage 1 (3e-4): with a slower target, with less
//! Langevin noise (Adam LMCDQN), for longer, and lower still (1e-4: on its own, with the
//! slower target, for longer). A controller has converged when its final test reward per
//! step (the Fig. 3 time lines after switch-on, 10 test networks) is within the protocol's
//! `converged_share` of the best constant stimulation's (the reward landscape at the same C
//! and reading); the goal is 4 of 5 seeds per strategy.
//! Writes `results/tables/dbs-study.csv` (a row per strategy and configuration) and
//! `results/figures/dbs-study.png` (each configuration's learning curve: the greedy test
//! reward per step over training, mean and t 95% band over seeds, the best constant
//! stimulation's reward as a line).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_results::layout::EVALS;
use real_results::means::t_interval;
use real_results::proportions::{Count, wilson_cc};

use crate::fig3::{reading_of, seed_tests, seed_values};
use crate::figures::{Line, Panel, Style};
use crate::landscape::Reference;
use crate::plots::{OrderedX, line_of, strategy_label};
use crate::protocol::Protocol;
use crate::tables::{
    STIMULATION_COST, SweepTable, UNATTACKED, combination_dir, dirs_with, split_csv_line,
    write_table,
};
use crate::{repo, run_plan};

/// The strategies of the study and the stimulation cost it is run at.
const ALGOS: [&str; 2] = ["dqn", "lmcdqn"];
const COST: &str = "0.09";
const SEEDS: &str = "1..5";

/// The settings of `configs/dbs/{dqn,lmcdqn}.toml` the study started from and varies, set on
/// every run: the configs' adopting a result of the study changes none of its rows.
const STARTED_FROM: [&str; 2] = ["agent.lr=1e-3", "agent.target_sync_every=100"];

/// One configuration: its name, the stage it belongs to, and its overrides of
/// `configs/dbs/<algo>.toml` (for both strategies, then per strategy).
struct Variant {
    name: &'static str,
    stage: u8,
    set: &'static [&'static str],
    dqn: &'static [&'static str],
    lmcdqn: &'static [&'static str],
}

/// Evaluations every 2000 env steps for 20k, every 5000 beyond.
const LONG: [&str; 2] = ["train.eval_every=5000", "train.checkpoint_every=5000"];

/// The study's configurations, stage by stage as the module's doc lists them. A
/// configuration that is, for one strategy, an earlier one's (less noise, for DQN) is not
/// run twice.
const VARIANTS: [Variant; 18] = [
    Variant {
        name: "base",
        stage: 1,
        set: &[],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "gamma0.9",
        stage: 1,
        set: &["agent.gamma=0.9"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "gamma0.5",
        stage: 1,
        set: &["agent.gamma=0.5"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "sync1000",
        stage: 1,
        set: &["agent.target_sync_every=1000"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr3e-4",
        stage: 1,
        set: &["agent.lr=3e-4"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "explore",
        stage: 1,
        set: &[],
        dqn: &["agent.random_steps=5000", "agent.learning_starts=5000"],
        lmcdqn: &["agent.lmcdqn.noise_scale=1e-3", "agent.lmcdqn.a=0.1"],
    },
    Variant {
        name: "replay50k",
        stage: 1,
        set: &["agent.replay_capacity=50000"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "history2",
        stage: 1,
        set: &["env.history_len=2"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "50k",
        stage: 2,
        set: &["train.env_steps=50000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "gamma0.9-50k",
        stage: 2,
        set: &["agent.gamma=0.9", "train.env_steps=50000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "gamma0.5-50k",
        stage: 2,
        set: &["agent.gamma=0.5", "train.env_steps=50000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "100k",
        stage: 2,
        set: &["train.env_steps=100000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr3e-4-sync1000",
        stage: 2,
        set: &["agent.lr=3e-4", "agent.target_sync_every=1000"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr1e-4",
        stage: 2,
        set: &["agent.lr=1e-4"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr3e-4-noise1e-3",
        stage: 2,
        set: &["agent.lr=3e-4"],
        dqn: &[],
        lmcdqn: &["agent.lmcdqn.noise_scale=1e-3"],
    },
    Variant {
        name: "lr3e-4-50k",
        stage: 2,
        set: &["agent.lr=3e-4", "train.env_steps=50000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr1e-4-sync1000",
        stage: 2,
        set: &["agent.lr=1e-4", "agent.target_sync_every=1000"],
        dqn: &[],
        lmcdqn: &[],
    },
    Variant {
        name: "lr1e-4-50k",
        stage: 2,
        set: &["agent.lr=1e-4", "train.env_steps=50000", LONG[0], LONG[1]],
        dqn: &[],
        lmcdqn: &[],
    },
];

#[derive(clap::Args, Debug, Clone)]
pub struct StudyArgs {
    /// Runs at once (default: the number of cores).
    #[arg(long)]
    jobs: Option<usize>,
    /// Run only this stage's configurations (1 or 2); the table and figure show every
    /// configuration that has runs.
    #[arg(long)]
    stage: Option<u8>,
    /// Run only this configuration (repeatable, e.g. `--variant gamma0.5`), so that a study
    /// on few cores can run its likeliest configurations first.
    #[arg(long = "variant", value_name = "NAME")]
    variants: Vec<String>,
    /// Run only this strategy's sweeps (`dqn` or `lmcdqn`), e.g. once the other has reached
    /// the goal.
    #[arg(long)]
    algo: Option<String>,
    /// Only write the table and figure from the runs that exist.
    #[arg(long)]
    no_run: bool,
    /// A further override of every run (repeatable), e.g. `--set train.env_steps=200` for
    /// a smoke test.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// The results folder (its sweeps, tables and figures; its landscape is the yardstick).
    #[arg(long, default_value = "results")]
    results: PathBuf,
}

fn sweep_dir(results: &Path, algo: &str, variant: &str) -> PathBuf {
    results
        .join("sweeps/dbs-study")
        .join(format!("{algo}-{variant}"))
}

pub fn study(args: &StudyArgs) -> Result<()> {
    let root = repo();
    let results = root.join(&args.results);
    let protocol = Protocol::load(&root)?;
    if let Some(unknown) = args
        .variants
        .iter()
        .find(|n| !VARIANTS.iter().any(|v| v.name == n.as_str()))
    {
        let names: Vec<&str> = VARIANTS.iter().map(|v| v.name).collect();
        bail!(
            "--variant {unknown:?}: no such configuration (one of {})",
            names.join(", ")
        );
    }
    if let Some(algo) = args.algo.as_deref().filter(|a| !ALGOS.contains(a)) {
        bail!(
            "--algo {algo:?}: not a strategy of the study (one of {})",
            ALGOS.join(", ")
        );
    }
    if !args.no_run {
        let mut plan = String::new();
        for v in VARIANTS
            .iter()
            .filter(|v| args.stage.is_none_or(|s| s == v.stage))
            .filter(|v| args.variants.is_empty() || args.variants.iter().any(|n| n == v.name))
        {
            for algo in ALGOS
                .iter()
                .copied()
                .filter(|a| args.algo.as_deref().is_none_or(|x| x == *a))
                .filter(|a| !repeats_an_earlier(a, v))
            {
                let set: Vec<String> = run_settings(algo, v, &args.set)
                    .iter()
                    .map(|s| format!("{s:?}"))
                    .collect();
                plan += &format!(
                    "[[sweep]]\nconfig = {:?}\ngrid = [\"{STIMULATION_COST}={COST}\"]\nset = [{}]\nseeds = \"{SEEDS}\"\nout = {:?}\npriority = {}\n\n",
                    root.join(format!("configs/dbs/{algo}.toml"))
                        .display()
                        .to_string(),
                    set.join(", "),
                    sweep_dir(&results, algo, v.name).display().to_string(),
                    // Longer runs first, so that the queue does not end on one.
                    if v.set.iter().any(|s| s.starts_with("train.env_steps=")) {
                        1
                    } else {
                        0
                    }
                );
            }
        }
        let path = results.join("sweeps/dbs-study/plan.toml");
        let complete = run_plan(&root, &path, &plan, args.jobs)?;
        if !complete {
            bail!(
                "some study runs did not complete: see the tables under {}",
                path.parent().unwrap().display()
            );
        }
    }
    write(&results, &protocol)
}

/// The study table's columns.
const HEADER: &str = "algo,variant,stage,overrides,seeds,converged,converged_low,converged_high,\
                      reward_mean,reward_low,reward_high,regret_mean,ei_mean,hz_mean,effective,\
                      best_constant_hz,best_constant_reward,rewards";
/// The learning curves' table: per configuration and evaluation, every seed's greedy test
/// reward per step, so that the figure can be drawn again without the runs.
const CURVES_HEADER: &str = "algo,variant,env_step,rewards";

/// The study's table and figure. A configuration with runs under `results` is computed
/// from them; one without keeps its row and curve from the committed tables, if their
/// overrides are still the configuration's: a study spread over machines or sessions adds
/// to its table instead of losing what ran elsewhere.
fn write(results: &Path, protocol: &Protocol) -> Result<()> {
    let reference = Reference::find(results)?.context(
        "the study needs the reward landscape (`cargo xtask reproduce-figures --only landscape`)",
    )?;
    let tables = results.join("tables");
    let earlier = Earlier::read(&tables)?;
    let (mut rows, mut curves) = (vec![HEADER.to_string()], vec![CURVES_HEADER.to_string()]);
    let (mut panels, mut without_curve) = (Vec::new(), Vec::new());
    for (algo, stage) in ALGOS.iter().flat_map(|a| [(*a, 1), (*a, 2)]) {
        let mut lines = Vec::new();
        let mut best_line = None;
        for v in VARIANTS.iter().filter(|v| v.stage == stage) {
            let dir = combination_dir(&sweep_dir(results, algo, v.name), STIMULATION_COST, COST);
            let result = match variant_result(&dir, &reference, protocol, algo, v)? {
                Some(result) => result,
                None => match earlier.result(algo, v)? {
                    Some(result) => {
                        eprintln!("{algo} {}: no runs here, kept from {TABLE}", v.name);
                        result
                    }
                    None => continue,
                },
            };
            if result.curve.is_empty() {
                without_curve.push(format!("{algo} {}", v.name));
            }
            for (x, rewards) in &result.curve {
                curves.push(format!("{algo},{},{},{}", v.name, x.0, joined(rewards)));
            }
            lines.push(line_of(
                &format!(
                    "{} ({} of {} converged)",
                    v.name, result.converged, result.seeds
                ),
                &result.curve,
            ));
            rows.push(result.row);
            best_line = Some(result.best);
        }
        if let Some(best) = best_line {
            panels.push(learning_panel(algo, stage, lines, best));
        }
    }
    write_table(&tables.join(TABLE), &rows)?;
    write_table(&tables.join(CURVES), &curves)?;
    let path = results.join("figures/dbs-study.png");
    if !without_curve.is_empty() {
        // A figure without them would drop configurations the table has.
        eprintln!(
            "{} not rewritten: no learning curve for {} (rerun them)",
            path.display(),
            without_curve.join(", ")
        );
    } else if !panels.is_empty() {
        crate::figures::render(&path, &panels, 2)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

const TABLE: &str = "dbs-study.csv";
const CURVES: &str = "dbs-study-curves.csv";

/// Values as the table holds them: 4 decimals, space-separated.
fn joined(values: &[f64]) -> String {
    values
        .iter()
        .map(|r| format!("{r:.4}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// A configuration's table row, learning curve (per evaluation step, every seed's reward
/// per step), converged and trained seeds, and the best constant `(Hz, reward per step)` it
/// is judged against.
struct VariantResult {
    row: String,
    curve: BTreeMap<OrderedX, Vec<f64>>,
    converged: u64,
    seeds: u64,
    best: (f64, f64),
}

/// The committed study tables, for the configurations with no runs here.
struct Earlier {
    table: Option<SweepTable>,
    curves: Option<SweepTable>,
}

impl Earlier {
    fn read(tables: &Path) -> Result<Self> {
        Ok(Self {
            table: SweepTable::read(&tables.join(TABLE))?,
            curves: SweepTable::read(&tables.join(CURVES))?,
        })
    }

    /// `v`'s committed row and curve for `algo`, if the table has it with `v`'s overrides.
    fn result(&self, algo: &str, v: &Variant) -> Result<Option<VariantResult>> {
        let Some(table) = &self.table else {
            return Ok(None);
        };
        let of = |t: &SweepTable, r: &[String]| -> Result<bool> {
            Ok(t.cell(r, "algo")? == algo && t.cell(r, "variant")? == v.name)
        };
        let mut found = None;
        for row in &table.rows {
            if of(table, row).with_context(|| format!("tables/{TABLE}"))? {
                found = Some(row);
            }
        }
        let Some(row) = found else {
            return Ok(None);
        };
        let context = || format!("tables/{TABLE}, {algo} {}", v.name);
        if table.cell(row, "overrides").with_context(context)? != overrides(algo, v).join(" ") {
            eprintln!(
                "{algo} {}: the committed row has other overrides; dropped (rerun it)",
                v.name
            );
            return Ok(None);
        }
        let number = |name: &str| -> Result<f64> {
            table
                .number(row, name)
                .with_context(context)?
                .with_context(|| format!("{}: `{name}` is empty", context()))
        };
        let mut curve = BTreeMap::new();
        if let Some(curves) = &self.curves {
            for r in &curves.rows {
                if of(curves, r).with_context(|| format!("tables/{CURVES}"))? {
                    let x = curves.number(r, "env_step")?.unwrap_or(f64::NAN);
                    let rewards = curves.cell(r, "rewards")?.split(' ');
                    let rewards: Result<Vec<f64>, _> = rewards.map(str::parse).collect();
                    let rewards =
                        rewards.with_context(|| format!("tables/{CURVES}, {algo} {}", v.name))?;
                    curve.insert(OrderedX(x), rewards);
                }
            }
        }
        Ok(Some(VariantResult {
            row: row.join(","),
            curve,
            converged: number("converged")? as u64,
            seeds: number("seeds")? as u64,
            best: (number("best_constant_hz")?, number("best_constant_reward")?),
        }))
    }
}

/// The `--set` overrides of `v`'s runs for `algo`, in order (a later one wins): where the
/// study started from, `v`'s own, then `extra`.
fn run_settings<'a>(algo: &str, v: &Variant, extra: &'a [String]) -> Vec<&'a str> {
    STARTED_FROM
        .into_iter()
        .chain(overrides(algo, v))
        .chain(extra.iter().map(String::as_str))
        .collect()
}

/// Whether `v` is, for `algo`, a configuration listed before it.
fn repeats_an_earlier(algo: &str, v: &Variant) -> bool {
    VARIANTS
        .iter()
        .take_while(|e| e.name != v.name)
        .any(|e| overrides(algo, e) == overrides(algo, v))
}

/// The overrides of `v` for `algo`: the shared ones, then the strategy's own.
fn overrides(algo: &str, v: &Variant) -> Vec<&'static str> {
    let own = if algo == "dqn" { v.dqn } else { v.lmcdqn };
    v.set.iter().chain(own).copied().collect()
}

/// One configuration's row of the study table, its learning curve and the best constant
/// stimulation it is judged against; `None` without runs.
fn variant_result(
    dir: &Path,
    reference: &Reference,
    protocol: &Protocol,
    algo: &str,
    v: &Variant,
) -> Result<Option<VariantResult>> {
    let seeds = seed_tests(dir)?;
    if seeds.is_empty() {
        return Ok(None);
    }
    let reading = reading_of(dir)?.context("a study run without its config.toml")?;
    let best = reference
        .best(&reading, COST.parse().expect("a number"))
        .with_context(|| format!("the landscape has no reading {reading:?} at C = {COST}"))?;
    let threshold = best.1 - protocol.dbs.converged_share * best.1.abs();
    let metric = |m: usize| -> Vec<f64> {
        seed_values(&seeds, UNATTACKED, m)
            .into_iter()
            .map(|(_, v)| v)
            .collect()
    };
    let (ei, hz, rewards) = (metric(0), metric(1), metric(3));
    let converged = Count::of(rewards.iter().map(|&r| r >= threshold));
    let effective = Count::of(ei.iter().map(|&e| e < protocol.dbs.effective_ei));
    let level = 1.0 - protocol.alpha;
    let (low, high) = wilson_cc(converged, level);
    let reward = t_interval(&rewards, level);
    let mean = |v: &[f64]| real_results::stats::mean(v);
    let row = format!(
        "{algo},{},{},{},{},{},{low},{high},{},{},{},{},{},{},{},{},{},{}",
        v.name,
        v.stage,
        overrides(algo, v).join(" "),
        rewards.len(),
        converged.successes,
        mean(&rewards),
        reward.map_or(String::new(), |t| t.low.to_string()),
        reward.map_or(String::new(), |t| t.high.to_string()),
        best.1 - mean(&rewards),
        mean(&ei),
        mean(&hz),
        effective.successes,
        best.0,
        best.1,
        joined(&rewards),
    );
    Ok(Some(VariantResult {
        row,
        curve: reward_curve(dir)?,
        converged: converged.successes,
        seeds: converged.trials,
        best,
    }))
}

/// One strategy and stage's panel: each configuration's learning curve (its legend says how
/// many seeds converged) and the best constant stimulation's reward as a flat line.
fn learning_panel(algo: &str, stage: u8, mut lines: Vec<Line>, (hz, reward): (f64, f64)) -> Panel {
    let last = lines
        .iter()
        .flat_map(|l| l.x.last().copied())
        .fold(0.0, f64::max);
    lines.push(Line {
        label: format!("best constant ({hz} Hz)"),
        x: vec![0.0, last],
        mean: vec![reward; 2],
        low: vec![reward; 2],
        high: vec![reward; 2],
    });
    Panel {
        title: format!(
            "{} at C = {COST}, stage {stage}: mean and t 95% band over seeds",
            strategy_label(algo)
        ),
        x_label: "env steps".into(),
        y_label: "greedy test reward per step".into(),
        style: Style::Band,
        lines,
        marker: None,
        secondary: None,
    }
}

/// The greedy test reward per step of every seed's evaluations in a combination folder: the
/// episode's mean return over its steps (`evals.csv`, `mean_return` / the episode length of
/// the run's config).
fn reward_curve(combination: &Path) -> Result<BTreeMap<OrderedX, Vec<f64>>> {
    let mut points: BTreeMap<OrderedX, Vec<f64>> = BTreeMap::new();
    let steps = episode_steps(combination)?;
    for run in dirs_with(combination, EVALS) {
        let path = run.join(EVALS);
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let mut lines = text.lines();
        let header = split_csv_line(lines.next().unwrap_or_default());
        let col = |name: &str| header.iter().position(|h| h == name);
        let (Some(step), Some(ret)) = (col("env_step"), col("mean_return")) else {
            bail!("{} has no env_step or mean_return", path.display());
        };
        for line in lines {
            let fields = split_csv_line(line);
            if let (Ok(x), Ok(y)) = (fields[step].parse::<f64>(), fields[ret].parse::<f64>()) {
                points.entry(OrderedX(x)).or_default().push(y / steps);
            }
        }
    }
    Ok(points)
}

/// `env.steps_per_episode` of the runs in a combination folder.
fn episode_steps(combination: &Path) -> Result<f64> {
    for dir in dirs_with(combination, real_results::layout::CONFIG) {
        let path = dir.join(real_results::layout::CONFIG);
        let text = std::fs::read_to_string(&path)?;
        let config: toml::Value =
            toml::from_str(&text).with_context(|| format!("{} is not TOML", path.display()))?;
        if let Some(steps) = config["env"]
            .get("steps_per_episode")
            .and_then(|v| v.as_integer())
        {
            return Ok(steps as f64);
        }
    }
    bail!(
        "no config.toml with env.steps_per_episode under {}",
        combination.display()
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_variant_has_its_own_name_and_overrides_a_known_stage() {
        let mut names: Vec<&str> = VARIANTS.iter().map(|v| v.name).collect();
        names.sort_unstable();
        names.dedup();
        assert_eq!(names.len(), VARIANTS.len());
        assert!(VARIANTS.iter().all(|v| v.stage == 1 || v.stage == 2));
        // Each configuration runs for at least one strategy; less noise is LMCDQN's alone.
        assert!(
            VARIANTS
                .iter()
                .all(|v| ALGOS.iter().any(|a| !repeats_an_earlier(a, v)))
        );
        let quiet = VARIANTS
            .iter()
            .find(|v| v.name == "lr3e-4-noise1e-3")
            .unwrap();
        assert!(repeats_an_earlier("dqn", quiet) && !repeats_an_earlier("lmcdqn", quiet));
    }

    #[test]
    fn runs_start_from_the_pinned_settings_and_the_variant_wins() {
        let variant = VARIANTS.iter().find(|v| v.name == "lr1e-4").unwrap();
        let extra = ["train.env_steps=200".to_string()];
        assert_eq!(
            run_settings("lmcdqn", variant, &extra),
            [
                "agent.lr=1e-3",
                "agent.target_sync_every=100",
                "agent.lr=1e-4",
                "train.env_steps=200"
            ]
        );
    }

    /// A configuration with no runs here keeps its committed row and curve, unless its
    /// overrides have changed since.
    #[test]
    fn a_committed_row_is_kept_only_for_the_same_overrides() {
        let dir = tempfile::tempdir().unwrap();
        let row = "lmcdqn,lr1e-4,2,agent.lr=1e-4,5,3,0.1,0.9,-0.9,-1,-0.8,0.1,0.2,90,2,120,-0.8,\
                   -0.8 -0.9 -1.0 -0.8 -0.9";
        std::fs::write(dir.path().join(TABLE), format!("{HEADER}\n{row}\n")).unwrap();
        std::fs::write(
            dir.path().join(CURVES),
            format!(
                "{CURVES_HEADER}\nlmcdqn,lr1e-4,2000,-1 -1.1\nlmcdqn,lr1e-4,4000,-0.9 -0.8\n\
                 dqn,lr1e-4,2000,-5 -5\n"
            ),
        )
        .unwrap();
        let earlier = Earlier::read(dir.path()).unwrap();
        let variant = |name| VARIANTS.iter().find(|v| v.name == name).unwrap();
        let kept = earlier
            .result("lmcdqn", variant("lr1e-4"))
            .unwrap()
            .unwrap();
        assert_eq!(kept.row, row);
        assert_eq!(
            (kept.converged, kept.seeds, kept.best),
            (3, 5, (120.0, -0.8))
        );
        let curve: Vec<(f64, Vec<f64>)> = kept.curve.into_iter().map(|(x, r)| (x.0, r)).collect();
        assert_eq!(
            curve,
            [(2000.0, vec![-1.0, -1.1]), (4000.0, vec![-0.9, -0.8])]
        );
        assert!(earlier.result("dqn", variant("lr1e-4")).unwrap().is_none());
        // The same name with other overrides is another configuration.
        let other = Variant {
            set: &["agent.lr=2e-4"],
            ..*variant("lr1e-4")
        };
        assert!(earlier.result("lmcdqn", &other).unwrap().is_none());
    }
}
