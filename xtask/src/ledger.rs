//! `<results>/ledger.csv`: one row per invocation of `cargo xtask reproduce-figures` into a
//! results folder, with its wall and CPU time, so that a reproduction finished over several
//! invocations (each resuming what the last left) reports what it cost in total.
//!
//! The results a folder holds are those of the invocations since the last one that began
//! with no finished run in it (`fresh`): run folders are not committed, so a fresh clone's
//! first invocation starts a new total. An invocation that is killed writes no row.

use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};

use crate::tables::split_csv_line;

/// The file, in the results folder.
pub const LEDGER: &str = "ledger.csv";

const HEADER: &str = "commit,profile,only,started,wall_s,cpu_s,fresh";

/// One invocation.
#[derive(Debug, Clone, PartialEq)]
pub struct Entry {
    pub commit: String,
    pub profile: String,
    /// The `--only` experiment, empty for all.
    pub only: String,
    /// UTC, ISO 8601 (`2026-12-16T12:03:56Z`).
    pub started: String,
    pub wall_s: f64,
    /// CPU seconds of xtask and of every process it started and waited for (the build of
    /// `real`, the sweeps and their training runs, the baselines' `real eval`).
    pub cpu_s: f64,
    /// It began with no finished run in the results folder.
    pub fresh: bool,
}

impl Entry {
    fn row(&self) -> String {
        format!(
            "{},{},{},{},{:.1},{:.1},{}",
            self.commit, self.profile, self.only, self.started, self.wall_s, self.cpu_s, self.fresh
        )
    }

    fn parse(line: &str, path: &Path) -> Result<Self> {
        let fields = split_csv_line(line);
        let [commit, profile, only, started, wall_s, cpu_s, fresh] = fields.as_slice() else {
            bail!(
                "{}: row {line:?} does not have the columns {HEADER}",
                path.display()
            );
        };
        let number = |name: &str, v: &str| -> Result<f64> {
            v.parse()
                .with_context(|| format!("{}: {name} {v:?} is not a number", path.display()))
        };
        Ok(Self {
            commit: commit.clone(),
            profile: profile.clone(),
            only: only.clone(),
            started: started.clone(),
            wall_s: number("wall_s", wall_s)?,
            cpu_s: number("cpu_s", cpu_s)?,
            fresh: fresh
                .parse()
                .with_context(|| format!("{}: fresh {fresh:?} is not a bool", path.display()))?,
        })
    }
}

/// The rows of `<results>/ledger.csv` (none if it does not exist).
pub fn read(results: &Path) -> Result<Vec<Entry>> {
    let path = results.join(LEDGER);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let mut lines = text.lines();
    if lines.next() != Some(HEADER) {
        bail!("{}: the header is not {HEADER}", path.display());
    }
    lines.map(|line| Entry::parse(line, &path)).collect()
}

/// Appends `entry` to `<results>/ledger.csv` (through a temp file and a rename, so an
/// interrupted write never loses the earlier rows); returns every row.
pub fn append(results: &Path, entry: Entry) -> Result<Vec<Entry>> {
    let mut entries = read(results)?;
    entries.push(entry);
    let mut rows = vec![HEADER.to_string()];
    rows.extend(entries.iter().map(Entry::row));
    crate::tables::write_table(&results.join(LEDGER), &rows)?;
    Ok(entries)
}

/// The invocations behind the current results: from the last fresh one on (all of them if
/// none was fresh).
pub fn current(entries: &[Entry]) -> &[Entry] {
    let start = entries.iter().rposition(|e| e.fresh).unwrap_or(0);
    &entries[start..]
}

/// CPU seconds of this process and of its children that have ended and been waited for
/// (with theirs, recursively: a sweep waits for its training runs).
pub fn cpu_s() -> f64 {
    let usage = |who: libc::c_int| {
        // SAFETY: getrusage writes into the zeroed struct we own.
        let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
        match unsafe { libc::getrusage(who, &mut usage) } {
            0 => {
                let secs = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
                secs(usage.ru_utime) + secs(usage.ru_stime)
            }
            _ => f64::NAN,
        }
    };
    usage(libc::RUSAGE_SELF) + usage(libc::RUSAGE_CHILDREN)
}

/// `time` as UTC ISO 8601, to the second.
pub fn iso8601(time: SystemTime) -> String {
    let secs = time.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rest) = ((secs / 86_400) as i64, secs % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's `civil_from_days`).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02}T{:02}:{:02}:{:02}Z",
        rest / 3600,
        rest / 60 % 60,
        rest % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn entry(wall_s: f64, fresh: bool) -> Entry {
        Entry {
            commit: "abc1234".into(),
            profile: "full".into(),
            only: String::new(),
            started: "2026-12-16T12:03:56Z".into(),
            wall_s,
            cpu_s: 2.0 * wall_s,
            fresh,
        }
    }

    #[test]
    fn rows_append_and_read_back_and_the_current_results_start_at_the_last_fresh_one() {
        let tmp = tempfile::tempdir().unwrap();
        assert_eq!(read(tmp.path()).unwrap(), []);
        append(tmp.path(), entry(100.0, true)).unwrap();
        append(tmp.path(), entry(200.0, true)).unwrap();
        let all = append(tmp.path(), entry(50.5, false)).unwrap();
        assert_eq!(read(tmp.path()).unwrap(), all);
        assert_eq!(all.len(), 3);
        let walls: Vec<f64> = current(&all).iter().map(|e| e.wall_s).collect();
        assert_eq!(walls, [200.0, 50.5]);
        // No fresh invocation: every row counts.
        assert_eq!(current(&[entry(1.0, false), entry(2.0, false)]).len(), 2);
        assert!(!tmp.path().join("ledger.csv.tmp").exists());
        std::fs::write(
            tmp.path().join(LEDGER),
            format!("{HEADER}\nabc,full,,x,1,2\n"),
        )
        .unwrap();
        let e = read(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("does not have the columns"), "{e}");
        std::fs::write(tmp.path().join(LEDGER), "commit,wall\n").unwrap();
        assert!(read(tmp.path()).is_err());
    }

    #[test]
    fn timestamps_are_utc_iso8601() {
        let at = |secs: u64| iso8601(UNIX_EPOCH + Duration::from_secs(secs));
        assert_eq!(at(0), "1970-01-01T00:00:00Z");
        // 2000-02-29 (a leap day of a century leap year) 23:59:59.
        assert_eq!(at(951_868_799), "2000-02-29T23:59:59Z");
        assert_eq!(at(1_797_422_636), "2026-12-16T12:03:56Z");
    }

    #[test]
    fn children_cpu_time_is_counted_once_they_are_waited_for() {
        let before = cpu_s();
        let status = std::process::Command::new("sh")
            .args(["-c", "i=0; while [ $i -lt 200000 ]; do i=$((i+1)); done"])
            .status()
            .unwrap();
        assert!(status.success());
        let spent = cpu_s() - before;
        assert!(
            spent > 0.01,
            "the busy child's CPU time is counted: {spent}"
        );
    }
}
