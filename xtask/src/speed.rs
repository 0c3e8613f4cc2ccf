//! `cargo xtask speed`: env steps per CPU-second and peak RSS of `real train` on N-Chain, per
//! strategy and backend, one seed and ten seeds batched, into `results/speed.csv`; with
//! `--against-jax <script>`, each Adam LMCDQN run side by side with a JAX implementation of
//! the same agent on the same chain (`<script> --n N --steps S --seeds K --lr --a --noise`,
//! printing `env steps/s (summed over seeds): W per wall-s, C per cpu-s`), both started at
//! once and each pinned to its own core with `taskset`, so that both see the same machine
//! load; the table then holds both rates and their ratio in the same row.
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

/// The strategy a JAX peer implements.
const JAX_ALGO: &str = "lmcdqn";

/// The cores the two sides of a comparison run on.
const REAL_CORE: &str = "0";
const PEER_CORE: &str = "1";

#[derive(clap::Args)]
pub struct SpeedArgs {
    /// Chain length.
    #[arg(long, default_value_t = 25)]
    n: usize,
    /// Env steps per run (per seed).
    #[arg(long, default_value_t = 100_000)]
    env_steps: u64,
    /// Strategies (configs/nchain/<algo>.toml), comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "lmcdqn,dqn,bootstrapped,noisynet,phe"
    )]
    algos: Vec<String>,
    /// Backends, comma-separated (flex builds `real` with its `flex` feature).
    #[arg(long, value_delimiter = ',', default_value = "ndarray,flex")]
    backends: Vec<String>,
    /// A JAX implementation of Adam LMCDQN on N-Chain to run beside each Adam LMCDQN run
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
    for algo in &args.algos {
        for backend in &args.backends {
            for lanes in [1, 10] {
                let config = root.join(format!("configs/nchain/{algo}.toml"));
                let peer = match &args.against_jax {
                    Some(script) if algo == JAX_ALGO => Some(start_peer(
                        &args.python,
                        script,
                        &config,
                        args.n,
                        args.env_steps,
                        lanes,
                    )?),
                    _ => None,
                };
                let ours = run_real(&real, &config, algo, backend, lanes, args, peer.is_some());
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
    tables::write_table(&root.join("results/speed.csv"), &rows)
}

/// `real train` of `algo` on `lanes` seeds, pinned to its core when `pinned`.
fn run_real(
    real: &Path,
    config: &Path,
    algo: &str,
    backend: &str,
    lanes: u64,
    args: &SpeedArgs,
    pinned: bool,
) -> Result<RealRun> {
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
    let output = command
        .arg("train")
        .arg("--config")
        .arg(config)
        .args(["--seeds", &seeds, "--out"])
        .arg(&out)
        .args(["--set", &format!("{}={}", tables::CHAIN_LENGTH, args.n)])
        .args(["--set", &format!("train.env_steps={}", args.env_steps)])
        .args(["--set", &format!("backend={backend}")])
        .output()
        .context("cannot start `real train`")?;
    if !output.status.success() {
        bail!(
            "real train failed: {}",
            String::from_utf8_lossy(&output.stderr)
        );
    }
    let summary_dir = match lanes {
        1 => out.clone(),
        _ => out.join(seed_dir_name(&format!("nchain-{algo}"), 1)),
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

/// Starts the JAX peer on the agent of `config` (its SGLD step size, bias factor and noise
/// scale), pinned to its core.
fn start_peer(
    python: &Path,
    script: &Path,
    config: &Path,
    n: usize,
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
    let flags = [
        ("--lr", number(&["agent", "lr"])?),
        ("--a", number(&["agent", "lmcdqn", "a"])?),
        ("--noise", number(&["agent", "lmcdqn", "noise_scale"])?),
    ];
    let mut command = Command::new("taskset");
    command
        .args(["-c", PEER_CORE])
        .arg(python)
        .arg(script)
        .args(["--n", &n.to_string(), "--steps", &env_steps.to_string()])
        .args(["--seeds", &lanes.to_string()]);
    for (flag, value) in flags {
        command.args([flag, &value.to_string()]);
    }
    command
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("cannot start {} {}", python.display(), script.display()))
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
