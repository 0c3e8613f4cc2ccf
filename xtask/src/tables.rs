//! Reading results: `real sweep` tables by column, run summaries, and the names of the
//! sweeps' axes and attackers (the Fig. 1 tables are [`crate::fig1`]'s, the DBS ones
//! [`crate::fig3`]'s).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_results::layout::{
    self, RUNS, SUMMARY, TABLE, columns, combination_dir_name, combination_label, seed_dir_name,
};

/// The attackers of the attack test as `real` names them (in `attack_<attacker>_*` and
/// `timeline_<adversary>_*` columns and in the time lines of summary.json): no attacker, the
/// one trained against the frozen protagonist, and per seed the strongest found.
pub use real_results::layout::attackers::{NONE as UNATTACKED, STRONGEST, TRAINED};

/// The config keys the experiments sweep over (their values name the combination folders).
pub const CHAIN_LENGTH: &str = "env.n";
pub const STIMULATION_COST: &str = "env.stimulation_cost";
pub const ADVERSARIAL_TRAINING: &str = "robust.adversarial_training";
pub const DELAY_LAMBDA: &str = "delay.lambda";

/// The name of the DBS runs of `algo` (`name` in `configs/dbs/real-<algo>.toml`).
pub fn dbs_run_name(algo: &str) -> String {
    format!("dbs-real-{algo}")
}

/// The table of sweep `name` under `sweeps`.
pub fn sweep_table(sweeps: &Path, name: &str) -> PathBuf {
    sweeps.join(name).join(TABLE)
}

/// The folder of the combination `key = value` of a one-axis sweep whose folder is `sweep`.
pub fn combination_dir(sweep: &Path, key: &str, value: &str) -> PathBuf {
    sweep
        .join(RUNS)
        .join(combination_dir_name(&combination_label(&[(key, value)])))
}

/// The folder of seed `seed` of run `run` in the combination `key = value` of `sweep`.
pub fn seed_dir(sweep: &Path, key: &str, value: &str, run: &str, seed: u64) -> PathBuf {
    combination_dir(sweep, key, value).join(seed_dir_name(run, seed))
}

/// The columns of one quantity: statistic (`columns::MEAN`, ...) -> column name.
pub type Columns = fn(&str) -> String;

/// Column of a statistic (`columns::MEAN`, ...) of the seeds' final returns.
pub fn final_return(stat: &str) -> String {
    stat.to_string()
}

/// Column of a statistic of the attack test's return under the trained attacker.
pub fn trained_attack(stat: &str) -> String {
    columns::attack(TRAINED, stat)
}

/// The file stem ([`layout::timeline_stem`]) of the time lines a finished DBS run in `run`
/// wrote for its controller under `adversary` ([`UNATTACKED`] or [`TRAINED`]), as its
/// summary.json records them; `None` if it has no summary.json or no such time line.
pub fn timeline_stem_of(run: &Path, adversary: &str) -> Result<Option<String>> {
    let path = run.join(SUMMARY);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(None);
    };
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a run summary", path.display()))?;
    let Some(timelines) = json["timeline"].as_array() else {
        return Ok(None);
    };
    let Some(test) = timelines.iter().find(|t| t["adversary"] == adversary) else {
        return Ok(None);
    };
    match (test["stimulation"].as_str(), test["p"].as_f64()) {
        (Some(stimulation), Some(p)) => Ok(Some(layout::timeline_stem(stimulation, adversary, p))),
        _ => bail!(
            "{}: a time line without stimulation or p: {test}",
            path.display()
        ),
    }
}

/// The file stem of a baseline's time lines (`real eval --timeline --stimulation <name>`,
/// unattacked).
pub fn baseline_stem(stimulation: &str) -> String {
    layout::timeline_stem(stimulation, UNATTACKED, 0.0)
}

/// Writes `rows` as lines through a temp file and a rename: an interrupted task never leaves
/// a half-written table.
pub fn write_table(path: &Path, rows: &[String]) -> Result<()> {
    write_rows(path, rows)?;
    println!("wrote {}", path.display());
    Ok(())
}

/// [`write_table`] without saying so: for the ledger, which a running reproduction rewrites
/// every minute.
pub fn write_rows(path: &Path, rows: &[String]) -> Result<()> {
    write_atomically(path, &(rows.join("\n") + "\n"))
}

/// Writes a README (any text file) through a temp file and a rename, and says so.
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_atomically(path, text)?;
    eprintln!("wrote {}", path.display());
    Ok(())
}

/// `text` into `path` through `<path>.tmp` and a rename, so that an interrupted task never
/// leaves a half-written file.
fn write_atomically(path: &Path, text: &str) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::create_dir_all(path.parent().expect("results live in a folder"))?;
    std::fs::write(&tmp, text).with_context(|| format!("cannot write {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("cannot move {} into place", path.display()))?;
    Ok(())
}

/// One `real sweep` table.csv: header and rows, by column name. The values this task reads
/// hold no commas (a status with one is quoted and only compared to "ok").
pub struct SweepTable {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl SweepTable {
    pub fn read(path: &Path) -> Result<Option<Self>> {
        let Ok(text) = std::fs::read_to_string(path) else {
            return Ok(None);
        };
        let mut lines = text.lines().map(split_csv_line);
        let header = lines
            .next()
            .with_context(|| format!("{} is empty", path.display()))?;
        Ok(Some(Self {
            header,
            rows: lines.collect(),
        }))
    }

    /// The row whose `key` column equals `value`, if it completed.
    pub fn row(&self, key: &str, value: &str) -> Option<&Vec<String>> {
        let (k, status) = (self.col(key)?, self.col(columns::STATUS)?);
        self.rows
            .iter()
            .find(|r| r.get(k).map(String::as_str) == Some(value) && r[status] == "ok")
    }

    pub fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// The cell of `row` in column `name`; an error names a missing column.
    pub fn cell<'a>(&self, row: &'a [String], name: &str) -> Result<&'a str> {
        self.col(name)
            .and_then(|c| row.get(c))
            .map(String::as_str)
            .with_context(|| format!("no column `{name}`"))
    }

    /// The number in column `name` of `row`; `None` for an empty cell.
    pub fn number(&self, row: &[String], name: &str) -> Result<Option<f64>> {
        let cell = self.cell(row, name)?;
        if cell.is_empty() {
            return Ok(None);
        }
        cell.parse()
            .map(Some)
            .with_context(|| format!("`{name}` = {cell:?} is not a number"))
    }

    /// `mean,se` of a quantity whose statistic `stat` is in column `column(stat)` (e.g.
    /// [`final_return`], [`trained_attack`]); a missing column is an empty cell.
    pub fn mean_se(&self, row: &[String], column: impl Fn(&str) -> String) -> String {
        let get = |stat: &str| self.col(&column(stat)).map_or("", |c| row[c].as_str());
        format!("{},{}", get(columns::MEAN), get(columns::SE))
    }
}

/// Splits a CSV line, honouring double-quoted fields.
pub fn split_csv_line(line: &str) -> Vec<String> {
    let (mut fields, mut field, mut quoted) = (Vec::new(), String::new(), false);
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted && chars.peek() == Some(&'"') => {
                field.push('"');
                chars.next();
            }
            '"' => quoted = !quoted,
            ',' if !quoted => fields.push(std::mem::take(&mut field)),
            _ => field.push(c),
        }
    }
    fields.push(field);
    fields
}

/// Column of a statistic of the attack test's return without attacker: the final
/// protagonist's greedy test, setting (a).
pub fn unattacked_test(stat: &str) -> String {
    columns::attack(UNATTACKED, stat)
}

/// What one seed's summary.json records of its attack test: its return without and under
/// the trained attacker, and the exact values where the env has an oracle (N-Chain).
#[derive(Debug, Clone, PartialEq)]
pub struct SeedAttack {
    pub seed: u64,
    pub unattacked: f64,
    pub trained: f64,
    /// `[unattacked, best response, trained attacker, robust optimum]`, exact.
    pub exact: Option<[f64; 4]>,
}

/// `(first column, column `column`)` of every row of a CSV file, `column` found by its header
/// name.
pub fn column_pairs(path: &Path, column: &str) -> Result<Vec<(f64, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut lines = text.lines();
    let header = split_csv_line(lines.next().unwrap_or_default());
    let k = header
        .iter()
        .position(|h| h == column)
        .with_context(|| format!("{}: no column {column}", path.display()))?;
    lines
        .map(|line| {
            let row = split_csv_line(line);
            let value = |i: usize| row.get(i).and_then(|v| v.parse::<f64>().ok());
            value(0)
                .zip(value(k))
                .with_context(|| format!("{}: bad row {line:?}", path.display()))
        })
        .collect()
}

/// The folders under `dir` that hold a file `name` (one level down), sorted.
pub fn dirs_with(dir: &Path, name: &str) -> Vec<PathBuf> {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return Vec::new();
    };
    let mut dirs: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.join(name).is_file())
        .collect();
    dirs.sort();
    dirs
}

/// The summary.json of every seed folder of the sweep combination folder `combination`,
/// parsed, with its path.
pub fn seed_summaries(combination: &Path) -> Result<Vec<(PathBuf, serde_json::Value)>> {
    dirs_with(combination, SUMMARY)
        .into_iter()
        .map(|dir| {
            let path = dir.join(SUMMARY);
            let text = std::fs::read_to_string(&path)
                .with_context(|| format!("cannot read {}", path.display()))?;
            let json = serde_json::from_str(&text)
                .with_context(|| format!("{} is not a run summary", path.display()))?;
            Ok((path, json))
        })
        .collect()
}

/// Every finished seed of the sweep combination folder `combination` with an attack test,
/// by seed.
pub fn seed_attacks(combination: &Path) -> Result<Vec<SeedAttack>> {
    let mut out = Vec::new();
    for (_, json) in seed_summaries(combination)? {
        let (Some(seed), Some(attack)) = (json["seed"].as_u64(), json["attack"].as_array()) else {
            continue;
        };
        let mean_under = |who: &str| {
            attack
                .iter()
                .find(|a| a["attacker"] == who)
                .and_then(|a| a["mean_return"].as_f64())
        };
        let (Some(unattacked), Some(trained)) = (mean_under(UNATTACKED), mean_under(TRAINED))
        else {
            continue;
        };
        let exact = &json["exact"];
        let exact = [
            "unattacked_return",
            "best_response_return",
            "trained_attacker_return",
            "robust_optimum_return",
        ]
        .map(|k| exact[k].as_f64());
        out.push(SeedAttack {
            seed,
            unattacked,
            trained,
            exact: match exact {
                [Some(u), Some(b), Some(t), Some(r)] => Some([u, b, t, r]),
                _ => None,
            },
        });
    }
    out.sort_by_key(|s| s.seed);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::{TRAINED, UNATTACKED, split_csv_line, timeline_stem_of};

    #[test]
    fn a_runs_time_lines_are_named_by_its_summary() {
        let tmp = tempfile::tempdir().unwrap();
        let run = tmp.path();
        assert_eq!(timeline_stem_of(run, UNATTACKED).unwrap(), None);
        let summary = run.join(real_results::layout::SUMMARY);
        // A failed run's summary has no time lines.
        std::fs::write(
            &summary,
            r#"{"name": "dbs", "failure": {"kind": "diverged"}}"#,
        )
        .unwrap();
        assert_eq!(timeline_stem_of(run, UNATTACKED).unwrap(), None);
        std::fs::write(
            &summary,
            r#"{"name": "dbs", "timeline": [
                {"stimulation": "agent", "adversary": "none", "p": 0.0, "timelines": 10},
                {"stimulation": "agent", "adversary": "trained", "p": 0.25, "timelines": 10}]}"#,
        )
        .unwrap();
        let stem = |adversary| timeline_stem_of(run, adversary).unwrap();
        assert_eq!(stem(UNATTACKED).as_deref(), Some("timeline-agent"));
        assert_eq!(
            stem(TRAINED).as_deref(),
            Some("timeline-agent-trained-p0.25")
        );
        assert_eq!(stem("saved"), None);
        std::fs::write(&summary, "{").unwrap();
        assert!(timeline_stem_of(run, UNATTACKED).is_err());
    }

    #[test]
    fn quoted_csv_fields_keep_their_commas_and_quotes() {
        assert_eq!(
            split_csv_line(r#"25,"failed: a, b ""c""",3"#),
            vec!["25", r#"failed: a, b "c""#, "3"]
        );
        assert_eq!(split_csv_line("a,,b"), vec!["a", "", "b"]);
    }
}
