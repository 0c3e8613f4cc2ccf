//! `cargo xtask speed`: env steps per CPU-second and peak RSS of `real train` per strategy and
//! backend, one seed and ten seeds batched: on N-Chain (`configs/nchain/<algo>.toml`, into
//! `results/speed.csv`) or on CartPole-v1 (`--task cartpole`,
//! `configs/classic/<algo>-cartpole.toml`, into `results/benchmarks/speed.csv`). With
//! `--against-jax <script>`, each run of the strategy the peer implements (Adam LMCDQN on
//! N-Chain, DQN on CartPole) runs side by side with a JAX implementation of the same agent
//! on the same task (N-Chain: `<script> --n N --steps S --seeds K --lr --a --noise`;
//! CartPole: `<script> --steps S --seeds K --lr`; both printing `env steps/s (summed over
//! seeds): W per wall-s, C per cpu-s` and `mean score X`), both started at once and each
//! pinned to its own core with `taskset`, so that both see the same machine load; the table
//! then holds both rates and their ratio in the same row.
//!
//! Absolute rates drift on a shared machine from one run to the next; the ratio of two
//! processes measured at the same time on two cores of one machine is what can be compared.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use real_results::layout::{SUMMARY, seed_dir_name};

use crate::{real_binary, repo, tables};

/// A task `speed` measures on.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Task {
    Nchain,
    Cartpole,
}

impl Task {
    fn name(self) -> &'static str {
        match self {
            Task::Nchain => "nchain",
            Task::Cartpole => "cartpole",
        }
    }

    /// The strategy its JAX peer implements.
    fn jax_algo(self) -> &'static str {
        match self {
            Task::Nchain => "lmcdqn",
            Task::Cartpole => "dqn",
        }
    }

    fn config(self, root: &Path, algo: &str) -> PathBuf {
        match self {
            Task::Nchain => root.join(format!("configs/nchain/{algo}.toml")),
            Task::Cartpole => root.join(format!("configs/classic/{algo}-cartpole.toml")),
        }
    }

    fn table(self, root: &Path) -> PathBuf {
        match self {
            Task::Nchain => root.join("results/speed.csv"),
            Task::Cartpole => root.join("results/benchmarks/speed.csv"),
        }
    }

    /// Env steps per run unless given: N-Chain's config length, CleanRL's 500k on CartPole.
    fn env_steps(self) -> u64 {
        match self {
            Task::Nchain => 100_000,
            Task::Cartpole => 500_000,
        }
    }
}

/// The cores the two sides of a comparison run on.
const REAL_CORE: &str = "0";
const PEER_CORE: &str = "1";

#[derive(clap::Args)]
pub struct SpeedArgs {
    /// The task: N-Chain or CartPole-v1.
    #[arg(long, value_enum, default_value = "nchain")]
    task: Task,
    /// Chain length (N-Chain).
    #[arg(long, default_value_t = 25)]
    n: usize,
    /// Env steps per run (per seed); default 100k on N-Chain, 500k on CartPole.
    #[arg(long)]
    env_steps: Option<u64>,
    /// Strategies (their configs of the task), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lmcdqn,dqn,bootstrapped,noisynet,phe"
    )]
    algos: Vec<String>,
    /// Backends, comma-separated (flex builds `real` with its `flex` feature).
    #[arg(long, value_delimiter = ',', default_value = "ndarray,flex")]
    backends: Vec<String>,
    /// A JAX implementation of the task's peer strategy to run beside each of its runs
    /// (see the module documentation for its interface).
    #[arg(long, value_name = "SCRIPT")]
    against_jax: Option<PathBuf>,
    /// The Python that runs the JAX script (one with `jax` installed).
    #[arg(long, default_value = "python3", requires = "against_jax")]
    python: PathBuf,
}

/// One `real train` run's figures, from its summary.
struct RealRun {
    lanes: u64,
    env_steps: u64,
    cpu_s: f64,
    per_cpu_s: f64,
    peak_rss_mb: f64,
    final_return: f64,
}

/// One run of the JAX peer: its rate (compile excluded, as it reports it), peak RSS and mean
/// score.
struct PeerRun {
    per_cpu_s: f64,
    peak_rss_mb: f64,
    mean_score: f64,
}

pub fn speed(args: &SpeedArgs) -> Result<()> {
    let root = repo();
    // The flex backend is a cargo feature of real-cli, off by default.
    let features: &[&str] = match args.backends.iter().any(|b| b == "flex") {
        true => &["flex"],
        false => &[],
    };
    if let Some(script) = &args.against_jax
        && !script.is_file()
    {
        bail!("--against-jax {}: no such file", script.display());
    }
    let real = real_binary(&root, features)?;
    let machine = crate::ledger::machine();
    let mut rows = vec![
        "machine,algo,backend,lanes,env_steps,cpu_s,env_steps_per_cpu_s,peak_rss_mb,\
         final_return,jax_env_steps_per_cpu_s,jax_peak_rss_mb,jax_mean_score,ratio_to_jax"
            .to_string(),
    ];
    let env_steps = args.env_steps.unwrap_or(args.task.env_steps());
    for algo in &args.algos {
        for backend in &args.backends {
            for lanes in [1, 10] {
                let config = args.task.config(&root, algo);
                let peer = match &args.against_jax {
                    Some(script) if algo == args.task.jax_algo() => {
                        Some(start_peer(args, script, &config, env_steps, lanes)?)
                    }
                    _ => None,
                };
                let run = Run {
                    algo,
                    backend,
                    lanes,
                    env_steps,
                };
                let ours = run_real(&real, &config, &run, args, peer.is_some());
                // Wait for the peer even if ours failed, so that no process is left behind.
                let theirs = peer.map(finish_peer).transpose()?;
                let ours = ours?;
                let cell = |v: Option<f64>, digits: usize| {
                    v.map_or(String::new(), |v| format!("{v:.digits$}"))
                };
                let row = format!(
                    "{machine},{algo},{backend},{},{},{:.2},{:.0},{:.1},{:.3},{},{},{},{}",
                    ours.lanes,
                    ours.env_steps,
                    ours.cpu_s,
                    ours.per_cpu_s,
                    ours.peak_rss_mb,
                    ours.final_return,
                    cell(theirs.as_ref().map(|t| t.per_cpu_s), 0),
                    cell(theirs.as_ref().map(|t| t.peak_rss_mb), 1),
                    cell(theirs.as_ref().map(|t| t.mean_score), 3),
                    cell(theirs.as_ref().map(|t| ours.per_cpu_s / t.per_cpu_s), 2),
                );
                println!("{row}");
                rows.push(row);
            }
        }
    }
    // Temp file and rename: an interrupted task never leaves a half-written table.
    tables::write_table(&args.task.table(&root), &rows)
}

/// One measured run: strategy, backend, seeds batched, env steps per seed.
struct Run<'a> {
    algo: &'a str,
    backend: &'a str,
    lanes: u64,
    env_steps: u64,
}

/// `real train` of `run`, pinned to its core when `pinned`.
fn run_real(
    real: &Path,
    config: &Path,
    run: &Run,
    args: &SpeedArgs,
    pinned: bool,
) -> Result<RealRun> {
    let Run {
        algo,
        backend,
        lanes,
        env_steps,
    } = *run;
    let seeds = match lanes {
        1 => "1".to_string(),
        k => format!("1..{k}"),
    };
    let out = std::env::temp_dir().join(format!("real-speed-{algo}-{backend}-{lanes}"));
    let _ = std::fs::remove_dir_all(&out);
    let mut command = match pinned {
        true => {
            let mut c = Command::new("taskset");
            c.args(["-c", REAL_CORE]).arg(real);
            c
        }
        false => Command::new(real),
    };
    command
        .arg("train")
        .arg("--config")
        .arg(config)
        .args(["--seeds", &seeds, "--out"])
        .arg(&out)
        .args(["--set", &format!("train.env_steps={env_steps}")])
        .args(["--set", &format!("backend={backend}")]);
    if args.task == Task::Nchain {
        command.args(["--set", &format!("{}={}", tables::CHAIN_LENGTH, args.n)]);
    }
    let output = command.output().context("cannot start `real train`")?;
    if !output.status.success() {
        bail!(
            "real train failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let summary_dir = match lanes {
        1 => out.clone(),
        _ => out.join(seed_dir_name(&format!("{}-{algo}", args.task.name()), 1)),
    };
    let path = summary_dir.join(SUMMARY);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    let s: serde_json::Value = serde_json::from_str(&text)?;
    let number = |key: &str| s[key].as_f64().unwrap_or(f64::NAN);
    Ok(RealRun {
        lanes: s["lanes"].as_u64().unwrap_or(lanes),
        env_steps: s["env_steps"].as_u64().unwrap_or(0),
        cpu_s: number("cpu_s"),
        per_cpu_s: number("env_steps_per_cpu_s"),
        peak_rss_mb: number("peak_rss_mb"),
        final_return: number("final_return"),
    })
}

/// Starts the JAX peer on the agent of `config` (its learning rate; on N-Chain also the
/// bias factor and noise scale), pinned to its core.
fn start_peer(
    args: &SpeedArgs,
    script: &Path,
    config: &Path,
    env_steps: u64,
    lanes: u64,
) -> Result<Child> {
    let text = std::fs::read_to_string(config)
        .with_context(|| format!("cannot read {}", config.display()))?;
    let toml: toml::Table =
        toml::from_str(&text).with_context(|| format!("{} is not TOML", config.display()))?;
    let number = |path: &[&str]| -> Result<f64> {
        let mut value = toml.get(path[0]);
        for key in &path[1..] {
            value = value.and_then(|v| v.get(key));
        }
        value
            .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
            .with_context(|| format!("{}: no number at `{}`", config.display(), path.join(".")))
    };
    let mut flags = vec![("--lr", number(&["agent", "lr"])?.to_string())];
    if args.task == Task::Nchain {
        flags.extend([
            ("--n", args.n.to_string()),
            ("--a", number(&["agent", "lmcdqn", "a"])?.to_string()),
            (
                "--noise",
                number(&["agent", "lmcdqn", "noise_scale"])?.to_string(),
            ),
        ]);
    }
    let mut command = Command::new("taskset");
    command
        .args(["-c", PEER_CORE])
        .arg(&args.python)
        .arg(script)
        .args(["--steps", &env_steps.to_string()])
        .args(["--seeds", &lanes.to_string()]);
    for (flag, value) in flags {
        command.args([flag, &value]);
    }
    command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| {
            format!(
                "cannot start {} {}",
                args.python.display(),
                script.display()
            )
        })
}

/// Waits for the peer, following its peak RSS, and reads its rate and score.
fn finish_peer(mut child: Child) -> Result<PeerRun> {
    let status_file = PathBuf::from(format!("/proc/{}/status", child.id()));
    let mut stdout = child.stdout.take().expect("stdout is piped");
    let reader = std::thread::spawn(move || {
        let mut text = String::new();
        stdout.read_to_string(&mut text).map(|_| text)
    });
    // The high-water mark only grows, so its last reading before the exit is the peak.
    let mut peak_kb = 0.0_f64;
    let status = loop {
        if let Some(kb) = std::fs::read_to_string(&status_file)
            .ok()
            .and_then(|s| vm_hwm_kb(&s))
        {
            peak_kb = peak_kb.max(kb);
        }
        if let Some(status) = child.try_wait()? {
            break status;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let text = reader
        .join()
        .map_err(|_| anyhow::anyhow!("the JAX peer's output reader panicked"))??;
    if !status.success() {
        let mut err = String::new();
        if let Some(mut e) = child.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        bail!("the JAX peer failed ({status}): {}", err.trim());
    }
    let (per_cpu_s, mean_score) = parse_peer(&text)?;
    Ok(PeerRun {
        per_cpu_s,
        peak_rss_mb: peak_kb / 1024.0,
        mean_score,
    })
}

/// `VmHWM` of a `/proc/<pid>/status`, kB.
fn vm_hwm_kb(status: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// (env steps per CPU-second, mean score) from the peer's output.
fn parse_peer(text: &str) -> Result<(f64, f64)> {
    let rate = text
        .lines()
        .find_map(|l| {
            let rest = l.strip_prefix("env steps/s (summed over seeds):")?;
            let (_, cpu) = rest.split_once(',')?;
            cpu.trim().strip_suffix("per cpu-s")?.trim().parse().ok()
        })
        .with_context(|| format!("no `env steps/s ... per cpu-s` line in:\n{text}"))?;
    let score = text
        .lines()
        .find_map(|l| {
            let rest = l.strip_prefix("mean score ")?;
            rest.split(';').next()?.trim().parse().ok()
        })
        .with_context(|| format!("no `mean score` line in:\n{text}"))?;
    Ok((rate, score))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_peers_rate_and_score_are_read_from_its_report() {
        let report = "N=25 H=32 steps=100000 seeds=10 lr=0.01 a=1.0 noise=0.01\n\
            mean score 9.012; seeds reaching 10: 9/10\n\
            run (excl. compile): wall 171.50s  cpu(process_time) 171.49s\n\
            env steps/s (summed over seeds): 5831 per wall-s, 5830 per cpu-s\n";
        assert_eq!(parse_peer(report).unwrap(), (5830.0, 9.012));
        let cartpole = "CartPole-v1 DQN steps=500000 seeds=10 lr=0.00025\n\
            mean score 487.310; mean training return 451.220\n\
            env steps/s (summed over seeds): 20011 per wall-s, 19987 per cpu-s\n";
        assert_eq!(parse_peer(cartpole).unwrap(), (19987.0, 487.31));
        let e = parse_peer("mean score 9.0; x\n").unwrap_err().to_string();
        assert!(e.contains("per cpu-s"), "{e}");
    }

    #[test]
    fn the_peak_rss_is_the_high_water_mark() {
        let status = "Name:\tpython3\nVmPeak:\t  900000 kB\nVmHWM:\t  645120 kB\nVmRSS:\t 1 kB\n";
        assert_eq!(vm_hwm_kb(status), Some(645120.0));
        assert_eq!(vm_hwm_kb("Name:\tx\n"), None);
    }
}
