//! The DBS reward landscape (issue 16): `real dbs-landscape` run once per results folder
//! alongside the sweeps, its tables copied into `tables/`, a figure (reward of constant
//! stimulation vs frequency, per C, one panel per reading of P_beta, and EI vs frequency per
//! source) and one sentence per reading.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};

use anyhow::{Context, Result, bail};

use crate::figures::{Line, Panel, SecondaryAxis, Style};
use crate::tables::SweepTable;

/// The tables `real dbs-landscape` writes, as they are named under `tables/`.
pub const TABLES: [&str; 3] = [
    "dbs-landscape.csv",
    "dbs-landscape-optima.csv",
    "dbs-landscape-readings.csv",
];
/// The DBS model it maps (C, the only key that differs between the DBS configs' models, is
/// the landscape's own axis).
const CONFIG: &str = "configs/dbs/dqn.toml";
/// The Cs drawn in the figure: the paper's range and its middle.
const DRAWN_C: [f64; 3] = [0.09, 0.13, 0.17];
/// Records the arguments of the run in its folder: a rerun with the same ones is skipped.
const ARGS_FILE: &str = "args.txt";

/// A reading of P_beta (`beta_source`, `beta_normalisation`) at a stimulation cost C.
type ReadingAt = (String, String, f64);

/// What a perfect constant controller earns, from the landscape's tables: the yardstick of
/// every trained DBS controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// `(beta_source, beta_normalisation, C)` -> the reward-optimal constant frequency and
    /// its mean reward per step.
    best: Vec<(ReadingAt, (f64, f64))>,
    /// `(beta_source, beta_normalisation)` -> P_beta of open-loop 130 Hz.
    open_loop: Vec<((String, String), f64)>,
}

/// The clinical open-loop frequency the controllers are also measured against, Hz.
pub const OPEN_LOOP_HZ: f64 = 130.0;
/// The DBS gym's frequency step: action a stimulates at `15 (a + 1)` Hz and costs
/// `C (a + 1)`, so a frequency f costs `C f / 15`.
const HZ_PER_ACTION: f64 = 15.0;

/// The frequency of the DBS gym's action `action`, Hz.
pub fn action_hz(action: usize) -> f64 {
    HZ_PER_ACTION * (action + 1) as f64
}

impl Reference {
    /// The landscape of the results folder `results`, or of the folder it is a reading of
    /// (its parent, for `fig3-potential/`); `None` if neither has one.
    pub fn find(results: &Path) -> Result<Option<Self>> {
        for tables in [results.join("tables"), results.join("../tables")] {
            let (Some(optima), Some(landscape)) = (
                SweepTable::read(&tables.join(TABLES[1]))?,
                SweepTable::read(&tables.join(TABLES[0]))?,
            ) else {
                continue;
            };
            let mut best = Vec::new();
            for row in &optima.rows {
                let key = (
                    optima.cell(row, "beta_source")?.to_string(),
                    optima.cell(row, "beta_normalisation")?.to_string(),
                    optima.number(row, "stimulation_cost")?.unwrap_or(f64::NAN),
                );
                if let (Some(hz), Some(reward)) = (
                    optima.number(row, "optimal_hz")?,
                    optima.number(row, "optimal_reward")?,
                ) {
                    best.push((key, (hz, reward)));
                }
            }
            let mut open_loop = Vec::new();
            for row in &landscape.rows {
                let at_open_loop = landscape.cell(row, "stimulation")? == "constant"
                    && landscape.number(row, "frequency_hz")? == Some(OPEN_LOOP_HZ);
                if let (true, Some(beta)) = (at_open_loop, landscape.number(row, "beta_mean")?) {
                    open_loop.push((
                        (
                            landscape.cell(row, "beta_source")?.to_string(),
                            landscape.cell(row, "beta_normalisation")?.to_string(),
                        ),
                        beta,
                    ));
                }
            }
            return Ok(Some(Self { best, open_loop }));
        }
        Ok(None)
    }

    /// The best constant frequency and its reward per step under a reading at cost `cost`.
    pub fn best(&self, reading: &(String, String), cost: f64) -> Option<(f64, f64)> {
        self.best
            .iter()
            .find(|((s, n, c), _)| (s, n) == (&reading.0, &reading.1) && (c - cost).abs() < 1e-9)
            .map(|(_, v)| *v)
    }

    /// Open-loop 130 Hz's reward per step under a reading at cost `cost`: `-P_beta - C f / 15`.
    pub fn open_loop(&self, reading: &(String, String), cost: f64) -> Option<f64> {
        self.open_loop
            .iter()
            .find(|(r, _)| r == reading)
            .map(|(_, beta)| -beta - cost * OPEN_LOOP_HZ / HZ_PER_ACTION)
    }
}

/// A landscape run in the background, or nothing to do.
pub struct LandscapeRun {
    child: Option<Child>,
    dir: PathBuf,
    tables: PathBuf,
    /// The arguments, as `ARGS_FILE` records them.
    recorded: String,
}

/// Starts `real dbs-landscape` with `args` into `results/sweeps/dbs-landscape/`, unless that
/// folder already holds its tables from the same arguments.
pub fn start(real: &Path, root: &Path, results: &Path, args: &[&str]) -> Result<LandscapeRun> {
    let dir = results.join("sweeps").join("dbs-landscape");
    let recorded = args.join(" ");
    let done = std::fs::read_to_string(dir.join(ARGS_FILE)).is_ok_and(|a| a.trim() == recorded)
        && TABLES.iter().all(|t| dir.join(t).exists());
    let tables = results.join("tables");
    if done {
        eprintln!("dbs-landscape: complete, skipped");
        return Ok(LandscapeRun {
            child: None,
            dir,
            tables,
            recorded,
        });
    }
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    // The arguments are recorded only once the run succeeded (see `finish`).
    let _ = std::fs::remove_file(dir.join(ARGS_FILE));
    eprintln!("dbs-landscape: started");
    let child = Command::new(real)
        .arg("dbs-landscape")
        .arg("--config")
        .arg(root.join(CONFIG))
        .args(args)
        .arg("--out")
        .arg(&dir)
        .current_dir(root)
        .stdout(std::fs::File::create(dir.join("stdout.txt"))?)
        .stderr(std::fs::File::create(dir.join("stderr.txt"))?)
        .stdin(Stdio::null())
        .spawn()
        .with_context(|| format!("cannot start {}", real.display()))?;
    Ok(LandscapeRun {
        child: Some(child),
        dir,
        tables,
        recorded,
    })
}

impl LandscapeRun {
    /// Waits for the run and copies its tables into `tables/`.
    pub fn finish(self) -> Result<()> {
        if let Some(mut child) = self.child {
            let status = child.wait()?;
            if !status.success() {
                bail!(
                    "real dbs-landscape failed ({status}): see {}",
                    self.dir.join("stderr.txt").display()
                );
            }
            std::fs::write(self.dir.join(ARGS_FILE), self.recorded + "\n")?;
            eprintln!("dbs-landscape: done");
        }
        std::fs::create_dir_all(&self.tables)?;
        for table in TABLES {
            let (from, to) = (self.dir.join(table), self.tables.join(table));
            let tmp = self.tables.join(format!(".{table}.tmp"));
            std::fs::copy(&from, &tmp)
                .with_context(|| format!("cannot copy {}", from.display()))?;
            std::fs::rename(&tmp, &to)?;
        }
        Ok(())
    }
}

/// A reading as the tables name it.
type Reading = (String, String);
/// One constant stimulation: (frequency, P_beta mean, P_beta se, EI mean).
type ConstantPoint = (f64, f64, f64, Option<f64>);
/// The optimum at one C: (C, frequency, reward, EI).
type OptimumPoint = (f64, f64, f64, Option<f64>);

/// Per reading, the constant stimulations' (frequency, beta mean, beta se, EI mean) from
/// `tables/dbs-landscape.csv`.
fn constants(table: &SweepTable) -> Result<BTreeMap<Reading, Vec<ConstantPoint>>> {
    let mut out: BTreeMap<Reading, Vec<_>> = BTreeMap::new();
    for row in &table.rows {
        if table.cell(row, "stimulation")? != "constant" {
            continue;
        }
        let reading = (
            table.cell(row, "beta_source")?.to_string(),
            table.cell(row, "beta_normalisation")?.to_string(),
        );
        let value = |c: &str| -> Result<f64> {
            table
                .number(row, c)?
                .with_context(|| format!("`{c}` is empty"))
        };
        out.entry(reading).or_default().push((
            value("frequency_hz")?,
            value("beta_mean")?,
            value("beta_se")?,
            table.number(row, "ei_mean")?,
        ));
    }
    // Clinical 130 Hz comes after the actions in the table; lines are drawn in frequency order.
    for points in out.values_mut() {
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    Ok(out)
}

/// Per reading, the optimum (C, frequency, reward, EI) at each drawn C, from
/// `tables/dbs-landscape-optima.csv`.
fn optimum_points(optima: &SweepTable) -> Result<BTreeMap<Reading, Vec<OptimumPoint>>> {
    let mut out: BTreeMap<Reading, Vec<_>> = BTreeMap::new();
    for row in &optima.rows {
        let value = |c: &str| -> Result<f64> {
            optima
                .number(row, c)?
                .with_context(|| format!("`{c}` is empty"))
        };
        let c = value("stimulation_cost")?;
        if DRAWN_C.iter().any(|&d| (d - c).abs() < 1e-9) {
            let reading = (
                optima.cell(row, "beta_source")?.to_string(),
                optima.cell(row, "beta_normalisation")?.to_string(),
            );
            out.entry(reading).or_default().push((
                c,
                value("optimal_hz")?,
                value("optimal_reward")?,
                optima.number(row, "optimal_ei")?,
            ));
        }
    }
    Ok(out)
}

/// The landscape figure, if its table exists: one panel per reading, the mean reward of
/// constant stimulation vs frequency at each drawn C (95% bands from P_beta's standard error
/// over test networks) with each C's optimum marked, and the EI of each frequency on a
/// second axis.
pub fn figure(results: &Path) -> Result<Vec<(String, Vec<Panel>, usize)>> {
    let Some(table) = SweepTable::read(&results.join("tables").join(TABLES[0]))? else {
        return Ok(Vec::new());
    };
    let readings = constants(&table)?;
    let optima = match SweepTable::read(&results.join("tables").join(TABLES[1]))? {
        Some(optima) => optimum_points(&optima)?,
        None => BTreeMap::new(),
    };
    let mut panels = Vec::new();
    for ((source, normalisation), points) in &readings {
        let x: Vec<f64> = points.iter().map(|p| p.0).collect();
        let mut lines: Vec<Line> = DRAWN_C
            .iter()
            .map(|&c| {
                let reward = |p: &ConstantPoint| -p.1 - c * p.0 / 15.0;
                Line {
                    label: format!("C = {c}"),
                    x: x.clone(),
                    mean: points.iter().map(reward).collect(),
                    low: points.iter().map(|p| reward(p) - 1.96 * p.2).collect(),
                    high: points.iter().map(|p| reward(p) + 1.96 * p.2).collect(),
                }
            })
            .collect();
        // The optimum at each drawn C, as a point of its own.
        for (c, hz, reward, ei) in optima
            .get(&(source.clone(), normalisation.clone()))
            .into_iter()
            .flatten()
        {
            let ei = ei.map_or("-".to_string(), |ei| format!("{ei:.3}"));
            lines.push(Line {
                label: format!("optimum at C = {c}: {hz} Hz, EI {ei}"),
                x: vec![*hz],
                mean: vec![*reward],
                low: vec![*reward],
                high: vec![*reward],
            });
        }
        let ei: Vec<f64> = points.iter().map(|p| p.3.unwrap_or(f64::NAN)).collect();
        panels.push(Panel {
            title: format!("P_beta from {source}, normalised by {normalisation}"),
            x_label: "constant stimulation (Hz)".into(),
            y_label: "mean reward per step".into(),
            style: Style::ErrorBars,
            lines,
            marker: None,
            secondary: Some(SecondaryAxis {
                y_label: "EI after switch-on".into(),
                lines: vec![Line {
                    label: "EI (right axis)".into(),
                    x,
                    mean: ei.clone(),
                    low: ei.clone(),
                    high: ei,
                }],
            }),
        });
    }
    Ok(vec![("dbs-landscape".to_string(), panels, 3)])
}

/// One sentence per reading: its verdicts and its reward-optimal frequency and EI at the
/// paper's Cs.
pub fn sentences(results: &Path) -> Result<Vec<String>> {
    let tables = results.join("tables");
    let (Some(readings), Some(optima)) = (
        SweepTable::read(&tables.join(TABLES[2]))?,
        SweepTable::read(&tables.join(TABLES[1]))?,
    ) else {
        return Ok(vec![
            "DBS reward landscape: not run in this results folder yet (`cargo xtask \
             reproduce-figures --only landscape`)."
                .to_string(),
        ]);
    };
    let yes = |cell: &str| cell == "true";
    let mut out = Vec::new();
    for row in &readings.rows {
        let (source, normalisation) = (
            readings.cell(row, "beta_source")?,
            readings.cell(row, "beta_normalisation")?,
        );
        let mut at_paper_c = Vec::new();
        for o in &optima.rows {
            let c = optima.number(o, "stimulation_cost")?.unwrap_or(f64::NAN);
            if optima.cell(o, "beta_source")? == source
                && optima.cell(o, "beta_normalisation")? == normalisation
                && DRAWN_C.iter().any(|&d| (d - c).abs() < 1e-9)
            {
                let hz = optima.number(o, "optimal_hz")?.unwrap_or(f64::NAN);
                let ei = optima
                    .number(o, "optimal_ei")?
                    .map_or("no EI".to_string(), |e| format!("EI {e:.3}"));
                at_paper_c.push(format!("{hz} Hz ({ei}) at C = {c}"));
            }
        }
        let says = |column: &str, affirmed: &'static str, denied: &'static str| {
            readings
                .cell(row, column)
                .map(|cell| if yes(cell) { affirmed } else { denied })
        };
        out.push(format!(
            "DBS reward landscape, P_beta from {source} normalised by {normalisation} \
             (tables/dbs-landscape*.csv, figures/dbs-landscape.png): it {} and {}; the \
             reward-optimal constant frequency is {}; the optimum {} with C in [0.09, 0.17], \
             and {} there.",
            says(
                "separates_healthy_pd",
                "separates healthy from untreated PD",
                "does not separate healthy from untreated PD",
            )?,
            says(
                "orders_130_45_untreated",
                "orders 130 Hz < 45 Hz < untreated",
                "does not order 130 Hz < 45 Hz < untreated",
            )?,
            at_paper_c.join(", "),
            if yes(readings.cell(row, "optimum_moves_in_paper_c")?) {
                "moves"
            } else {
                "does not move"
            },
            if yes(readings.cell(row, "effective_optimum_in_paper_c")?) {
                "an effective (EI < 0.1) policy is optimal for some C"
            } else {
                "no effective (EI < 0.1) policy is optimal for any C"
            },
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A results folder with the tables of one reading: 15, 30 Hz and clinical 130 Hz.
    fn results_with_tables(dir: &Path) {
        let tables = dir.join("tables");
        std::fs::create_dir_all(&tables).unwrap();
        let write = |name: &str, text: &str| std::fs::write(tables.join(name), text).unwrap();
        write(
            TABLES[0],
            "beta_source,beta_normalisation,stimulation,frequency_hz,timelines,beta_mean,beta_se,\
             ei_mean,ei_se\n\
             spikes,untreated,healthy,0,2,0.2,0.01,0.01,0.01\n\
             spikes,untreated,untreated,0,2,1,0.1,0.4,0.02\n\
             spikes,untreated,constant,15,2,0.9,0.1,0.4,0.02\n\
             spikes,untreated,constant,30,2,0.8,0.1,,\n\
             spikes,untreated,constant,130,2,0.1,0.01,0.001,0.001\n",
        );
        write(
            TABLES[1],
            "beta_source,beta_normalisation,stimulation_cost,optimal_hz,optimal_beta,optimal_ei,\
             optimal_reward\n\
             spikes,untreated,0.09,15,0.9,0.4,-0.99\n\
             spikes,untreated,0.13,15,0.9,0.4,-1.03\n\
             spikes,untreated,0.17,15,0.9,0.4,-1.07\n\
             spikes,untreated,0.3,15,0.9,0.4,-1.2\n",
        );
        write(
            TABLES[2],
            "beta_source,beta_normalisation,separates_healthy_pd,orders_130_45_untreated,\
             optimum_moves_in_paper_c,effective_optimum_in_paper_c\n\
             spikes,untreated,true,false,false,false\n",
        );
    }

    #[test]
    fn the_figure_and_sentences_follow_the_tables() {
        let dir = tempfile::tempdir().unwrap();
        assert!(
            figure(dir.path()).unwrap().is_empty(),
            "no table, no figure"
        );
        assert!(sentences(dir.path()).unwrap()[0].contains("not run"));
        results_with_tables(dir.path());
        let figures = figure(dir.path()).unwrap();
        let panels = &figures[0].1;
        assert_eq!(panels.len(), 1, "one reading");
        let c_009 = &panels[0].lines[0];
        assert_eq!(c_009.x, [15.0, 30.0, 130.0], "in frequency order");
        // -beta - C f / 15 at C = 0.09: 15 Hz -0.99, 30 Hz -0.98.
        assert!((c_009.mean[0] + 0.99).abs() < 1e-12 && (c_009.mean[1] + 0.98).abs() < 1e-12);
        assert!((c_009.high[0] - c_009.mean[0] - 0.196).abs() < 1e-12);
        assert_eq!(panels[0].lines.len(), 3 + 3, "three Cs and their optima");
        assert!(
            panels[0].lines[5].label.ends_with(": 15 Hz, EI 0.400"),
            "{}",
            panels[0].lines[5].label
        );
        let ei = &panels[0]
            .secondary
            .as_ref()
            .expect("EI on a second axis")
            .lines[0];
        assert_eq!(ei.x, c_009.x);
        assert!(ei.mean[1].is_nan(), "30 Hz had no EI");
        let sentence = &sentences(dir.path()).unwrap()[0];
        assert!(
            sentence.contains("it separates healthy from untreated PD"),
            "{sentence}"
        );
        assert!(sentence.contains("does not order 130 Hz"), "{sentence}");
        assert!(
            sentence.contains("15 Hz (EI 0.400) at C = 0.13"),
            "{sentence}"
        );
        assert!(!sentence.contains("C = 0.3"), "{sentence}");
    }
}
