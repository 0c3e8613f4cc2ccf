//! `<results>/ledger.csv`: one row per invocation of `cargo xtask reproduce-figures` into a
//! results folder, with its wall and CPU time, so that a reproduction finished over several
//! invocations (each resuming what the last left) reports what it cost in total.
//!
//! The results a folder holds are those of the invocations that no later one started over:
//! an invocation that began with no finished run in the folder (`fresh`: run folders are
//! not committed, so a fresh clone's first invocation is one) starts its experiments over,
//! every one without `--only`, its own with it. An invocation writes its row when it starts and
//! rewrites it whenever a sweep ends and every minute, with the CPU time of the runs still
//! going, so one that is killed leaves its time up to then (`ended` false).

use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

use anyhow::{Context, Result, bail};

use crate::tables::split_csv_line;

/// The file, in the results folder.
pub const LEDGER: &str = "ledger.csv";

const HEADER: &str = "commit,profile,only,started,wall_s,cpu_s,fresh,ended";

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
    /// It ran to its end (else it was cut short after its row was last written).
    pub ended: bool,
}

impl Entry {
    fn row(&self) -> String {
        format!(
            "{},{},{},{},{:.1},{:.1},{},{}",
            self.commit,
            self.profile,
            self.only,
            self.started,
            self.wall_s,
            self.cpu_s,
            self.fresh,
            self.ended
        )
    }

    fn parse(line: &str, path: &Path) -> Result<Self> {
        let fields = split_csv_line(line);
        let [commit, profile, only, started, wall_s, cpu_s, fresh, ended] = fields.as_slice()
        else {
            bail!(
                "{}: row {line:?} does not have the columns {HEADER}",
                path.display()
            );
        };
        let number = |name: &str, v: &str| -> Result<f64> {
            v.parse()
                .with_context(|| format!("{}: {name} {v:?} is not a number", path.display()))
        };
        let flag = |name: &str, v: &str| -> Result<bool> {
            v.parse()
                .with_context(|| format!("{}: {name} {v:?} is not true or false", path.display()))
        };
        Ok(Self {
            commit: commit.clone(),
            profile: profile.clone(),
            only: only.clone(),
            started: started.clone(),
            wall_s: number("wall_s", wall_s)?,
            cpu_s: number("cpu_s", cpu_s)?,
            fresh: flag("fresh", fresh)?,
            ended: flag("ended", ended)?,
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

/// Writes `entries` as `<results>/ledger.csv`, through a temp file and a rename, so an
/// interrupted write never loses the earlier rows.
fn write(results: &Path, entries: &[Entry]) -> Result<()> {
    let mut rows = vec![HEADER.to_string()];
    rows.extend(entries.iter().map(Entry::row));
    crate::tables::write_rows(&results.join(LEDGER), &rows)
}

/// This invocation's row of a results folder's ledger, kept up to date.
pub struct Invocation {
    results: PathBuf,
    /// Its row's index among the ledger's rows.
    row: usize,
    entry: Entry,
    started: Instant,
}

impl Invocation {
    /// Appends `entry` to `<results>/ledger.csv`; its wall time counts from now on.
    pub fn start(results: &Path, entry: Entry) -> Result<Self> {
        let mut entries = read(results)?;
        entries.push(entry.clone());
        write(results, &entries)?;
        Ok(Self {
            results: results.to_path_buf(),
            row: entries.len() - 1,
            entry,
            started: Instant::now(),
        })
    }

    /// Rewrites the row with the wall time since [`Invocation::start`] and `cpu_s`, `ended`
    /// once the invocation is done; returns every row, as written.
    pub fn update(&mut self, cpu_s: f64, ended: bool) -> Result<Vec<Entry>> {
        let mut entries = read(&self.results)?;
        let Some(row) = entries.get_mut(self.row) else {
            bail!(
                "{}: row {} of this invocation is gone",
                self.results.join(LEDGER).display(),
                self.row + 1
            );
        };
        *row = Entry {
            wall_s: self.started.elapsed().as_secs_f64(),
            cpu_s,
            ended,
            ..self.entry.clone()
        };
        write(&self.results, &entries)?;
        // As written: times to a tenth of a second.
        read(&self.results)
    }
}

/// The invocations behind the current results: each one that no later fresh invocation
/// started over. A fresh one without `--only` starts every experiment over; one with `--only
/// X` only X, so the invocations of the other experiments still count (and one without
/// `--only` counts until a fresh one without).
pub fn current(entries: &[Entry]) -> Vec<Entry> {
    entries
        .iter()
        .enumerate()
        .filter(|(i, e)| {
            !entries[i + 1..]
                .iter()
                .any(|later| later.fresh && (later.only.is_empty() || later.only == e.only))
        })
        .map(|(_, e)| e.clone())
        .collect()
}

/// CPU seconds of `invocations` per experiment (`only`, empty for all), in order of first
/// appearance.
pub fn cpu_by_experiment(invocations: &[Entry]) -> Vec<(String, f64)> {
    let mut out: Vec<(String, f64)> = Vec::new();
    for e in invocations {
        match out.iter_mut().find(|(only, _)| *only == e.only) {
            Some((_, cpu_s)) => *cpu_s += e.cpu_s,
            None => out.push((e.only.clone(), e.cpu_s)),
        }
    }
    out
}

/// CPU seconds of this process and of its children that have ended and been waited for
/// (with theirs, recursively: a sweep waits for its training runs).
pub fn cpu_s() -> f64 {
    use real_results::stable::usage;
    usage(libc::RUSAGE_SELF).0 + usage(libc::RUSAGE_CHILDREN).0
}

/// CPU seconds of the running process `pid` and of its children that have ended and been
/// waited for (Linux's `/proc/<pid>/stat`; `None` elsewhere or once it is gone).
pub fn running_cpu_s(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // After the command name in parentheses: the state (field 3), ..., then utime, stime,
    // cutime and cstime (fields 14 to 17), in clock ticks.
    let fields: Vec<&str> = stat.rsplit_once(')')?.1.split_whitespace().collect();
    let ticks: f64 = fields
        .get(11..15)?
        .iter()
        .map(|f| f.parse::<f64>().ok())
        .sum::<Option<f64>>()?;
    // SAFETY: sysconf only reads a constant of the system.
    let per_second = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    (per_second > 0).then(|| ticks / per_second as f64)
}

/// CPU seconds of the running process `pid`, of its children that have ended and been
/// waited for, and of its children still running ([`running_cpu_s`] of each): a sweep's and
/// its training runs' so far. `0` once it is gone (its time is then in [`cpu_s`]).
pub fn tree_cpu_s(pid: u32) -> f64 {
    let children: f64 = std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|entry| entry.file_name().to_str()?.parse::<u32>().ok())
        .filter(|&child| parent_of(child) == Some(pid))
        .filter_map(running_cpu_s)
        .sum();
    running_cpu_s(pid).map_or(0.0, |own| own + children)
}

/// The parent of the running process `pid` (field 4 of `/proc/<pid>/stat`).
fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(')')?
        .1
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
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

/// The machine this runs on: its CPU model and core count, without commas (it goes into CSV
/// cells too), e.g. `AMD EPYC 7B13 x2`.
pub fn machine() -> String {
    let model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|c| {
            c.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    format!("{model} x{cores}").replace(',', " ")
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
            ended: true,
        }
    }

    #[test]
    fn an_invocation_appends_its_row_then_rewrites_it() {
        let tmp = tempfile::tempdir().unwrap();
        assert_eq!(read(tmp.path()).unwrap(), []);
        Invocation::start(tmp.path(), entry(100.0, true)).unwrap();
        Invocation::start(tmp.path(), entry(200.0, true)).unwrap();
        let started = Entry {
            ended: false,
            ..entry(0.0, false)
        };
        let mut last = Invocation::start(tmp.path(), started.clone()).unwrap();
        assert_eq!(read(tmp.path()).unwrap()[2], started);
        let all = last.update(7.5, true).unwrap();
        assert_eq!(read(tmp.path()).unwrap(), all);
        assert_eq!(all.len(), 3);
        assert!(all[2].ended && all[2].cpu_s == 7.5 && all[2].wall_s < 60.0);
        assert_eq!(all[..2], [entry(100.0, true), entry(200.0, true)]);
        assert!(!tmp.path().join("ledger.csv.tmp").exists());
        std::fs::write(
            tmp.path().join(LEDGER),
            format!("{HEADER}\nabc,full,,x,1,2,true\n"),
        )
        .unwrap();
        let e = read(tmp.path()).unwrap_err().to_string();
        assert!(e.contains("does not have the columns"), "{e}");
        std::fs::write(tmp.path().join(LEDGER), "commit,wall\n").unwrap();
        assert!(read(tmp.path()).is_err());
    }

    #[test]
    fn the_current_results_start_at_the_last_fresh_invocation() {
        let walls =
            |entries: &[Entry]| -> Vec<f64> { current(entries).iter().map(|e| e.wall_s).collect() };
        let all = [entry(1.0, true), entry(2.0, true), entry(3.0, false)];
        assert_eq!(walls(&all), [2.0, 3.0]);
        // No fresh invocation: every row counts.
        assert_eq!(walls(&all[2..]), [3.0]);
        assert_eq!(walls(&[entry(4.0, false), entry(5.0, false)]), [4.0, 5.0]);
    }

    /// A fresh `--only` invocation starts its own experiment over and no other; a fresh one
    /// without `--only` starts them all over.
    #[test]
    fn a_fresh_only_invocation_starts_over_its_experiment_alone() {
        let only = |only: &str, wall_s: f64, fresh: bool| Entry {
            only: only.into(),
            ..entry(wall_s, fresh)
        };
        let entries = [
            only("", 1.0, true),
            only("fig1", 2.0, true),
            only("fig3", 3.0, true),
            only("fig1", 4.0, false),
            only("fig3", 5.0, true),
            only("fig3", 6.0, false),
        ];
        let kept: Vec<f64> = current(&entries).iter().map(|e| e.wall_s).collect();
        assert_eq!(kept, [1.0, 2.0, 4.0, 5.0, 6.0]);
        let by = cpu_by_experiment(&current(&entries));
        assert_eq!(
            by,
            [
                ("".into(), 2.0),
                ("fig1".into(), 12.0),
                ("fig3".into(), 22.0)
            ]
        );
        let mut again = entries.to_vec();
        again.push(only("", 7.0, true));
        assert_eq!(current(&again).len(), 1);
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

    #[test]
    fn a_process_tree_counts_its_running_children() {
        use std::os::unix::process::CommandExt;
        // The shell waits for a child that never ends, so the child's time can only come
        // from counting it running.
        let mut shell = std::process::Command::new("sh")
            .args(["-c", "sh -c 'while :; do :; done' & wait"])
            .process_group(0)
            .spawn()
            .unwrap();
        let mut spent = 0.0;
        for _ in 0..200 {
            std::thread::sleep(Duration::from_millis(25));
            spent = tree_cpu_s(shell.id());
            if spent > 0.05 {
                break;
            }
        }
        // SAFETY: kill only sends a signal, to the group the shell leads.
        unsafe { libc::kill(-(shell.id() as libc::pid_t), libc::SIGKILL) };
        shell.wait().unwrap();
        assert!(
            spent > 0.05,
            "the running child's CPU time is counted: {spent}"
        );
    }

    #[test]
    fn a_running_process_reports_its_cpu_time_with_its_ended_children() {
        // The shell runs a busy child to its end, then sleeps: the child's time is in.
        let mut shell = std::process::Command::new("sh")
            .args([
                "-c",
                "sh -c 'i=0; while [ $i -lt 200000 ]; do i=$((i+1)); done'; sleep 5",
            ])
            .spawn()
            .unwrap();
        let mut spent = 0.0;
        for _ in 0..100 {
            std::thread::sleep(std::time::Duration::from_millis(100));
            spent = running_cpu_s(shell.id()).unwrap();
            if spent > 0.01 {
                break;
            }
        }
        shell.kill().unwrap();
        shell.wait().unwrap();
        assert!(
            spent > 0.01,
            "the ended child's CPU time is counted: {spent}"
        );
        assert_eq!(running_cpu_s(u32::MAX), None);
    }
}
