//! `real train`: one run, or several seeds trained together in one batched network stack.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use real_agent::{Agent, BackendKind, build_agent, flush_denormals};
use real_env::{DbsEnv, Env, NChain};
use real_robust::{
    AdversarySetup, Attacker, Event, Stimulation, TimelineStep, Trainer, TrainerState, agent_seeds,
    dbs_timelines,
};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use crate::config::{EnvConfig, RunConfig};
use crate::eval::{ATTACKER, attack_outcomes, outcomes_csv, train_fresh_attacker};
use crate::output::{Summary, delays_csv, evals_csv, final_return, process_usage, write_atomic};
use crate::timeline::{TimelineReport, attack_label};

pub(crate) const CHECKPOINT: &str = "checkpoint.bin";
pub(crate) const CONFIG: &str = "config.toml";

#[derive(clap::Args)]
pub struct TrainArgs {
    /// The run config (TOML).
    #[arg(long, required_unless_present = "resume")]
    config: Option<PathBuf>,
    /// Seed of the run (overrides the config's `seed`).
    #[arg(long, conflicts_with = "seeds")]
    seed: Option<u64>,
    /// Several seeds trained together, e.g. `1..10` (inclusive) or `1,4,7`. Each seed's results
    /// are identical to running it alone.
    #[arg(long)]
    seeds: Option<String>,
    /// Output folder (default results/runs/<name>-seed<N>; with --seeds, the parent folder of
    /// the per-seed folders, default results/runs).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override a config key by its dotted path, e.g. `--set env.n=50 --set agent.lr=3e-4`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Continue a killed run from the checkpoint in this folder.
    #[arg(long, conflicts_with_all = ["config", "seed", "seeds", "out", "set"])]
    resume: Option<PathBuf>,
}

/// The resumable record of a run: the loop's state plus where its results go.
#[derive(Serialize, Deserialize)]
pub struct Checkpoint<E> {
    pub seeds: Vec<u64>,
    pub seed_dirs: Vec<PathBuf>,
    /// Wall and CPU seconds spent before this checkpoint (earlier sessions of the run).
    wall_s: f64,
    cpu_s: f64,
    pub state: TrainerState<E>,
}

impl<E: Env + DeserializeOwned> Checkpoint<E> {
    /// Reads `dir/checkpoint.bin`.
    pub fn read(dir: &Path) -> Result<Self> {
        let path = dir.join(CHECKPOINT);
        let bytes = std::fs::read(&path)
            .with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        let ckpt: Self = postcard::from_bytes(&bytes).with_context(|| {
            format!(
                "checkpoint {} is damaged or from another version",
                path.display()
            )
        })?;
        // postcard is not self-describing: bytes of another version can decode into a
        // nonsensical state instead of failing. One env per seed is the cheap check.
        if ckpt.state.side.envs.len() != ckpt.seeds.len() || ckpt.seeds.is_empty() {
            bail!(
                "checkpoint {} is damaged or from another version ({} seeds, {} envs)",
                path.display(),
                ckpt.seeds.len(),
                ckpt.state.side.envs.len()
            );
        }
        Ok(ckpt)
    }
}

/// REAL's adversary, when the config asks for adversarial training.
fn adversary_setup(
    config: &RunConfig,
    obs_dim: usize,
    n_actions: usize,
    seeds: &[u64],
) -> Result<Option<AdversarySetup>> {
    let Some(robust) = config.robust.as_ref().filter(|r| r.adversarial_training) else {
        return Ok(None);
    };
    let agent = build_agent(
        &config.adversary_config(),
        obs_dim,
        n_actions,
        &agent_seeds(seeds, "adversary"),
        config.backend,
    )?;
    Ok(Some(AdversarySetup {
        config: robust.clone(),
        agent,
    }))
}

/// Where a run writes.
struct Layout {
    seeds: Vec<u64>,
    seed_dirs: Vec<PathBuf>,
    /// Holds config.toml and checkpoint.bin: the seed folder for one seed, a group folder for
    /// several.
    checkpoint_dir: PathBuf,
}

pub fn run(args: TrainArgs) -> Result<()> {
    flush_denormals();
    if let Some(dir) = &args.resume {
        let config = RunConfig::load(&dir.join(CONFIG), &[])?;
        return match &config.env {
            EnvConfig::Nchain(_) => resume::<NChain>(&config, dir),
            EnvConfig::Dbs(_) => resume::<DbsEnv>(&config, dir),
        };
    }
    let path = args
        .config
        .as_ref()
        .expect("clap requires --config without --resume");
    let mut config = RunConfig::load(path, &args.set)?;
    let seeds = match (&args.seeds, args.seed) {
        (Some(spec), _) => parse_seeds(spec)?,
        (None, Some(seed)) => vec![seed],
        (None, None) => vec![config.seed],
    };
    config.seed = seeds[0];
    let layout = layout(&config, &seeds, args.out.as_deref());
    for (dir, &seed) in layout.seed_dirs.iter().zip(&seeds) {
        let seed_config = RunConfig {
            seed,
            ..config.clone()
        };
        write_atomic(&dir.join(CONFIG), seed_config.to_toml()?.as_bytes())?;
    }
    write_atomic(
        &layout.checkpoint_dir.join(CONFIG),
        config.to_toml()?.as_bytes(),
    )?;
    match &config.env {
        EnvConfig::Nchain(c) => start(&config, NChain::new(c)?, &seeds, layout),
        EnvConfig::Dbs(c) => start(&config, crate::dbs::calibrated_env(c)?, &seeds, layout),
    }
}

/// A fresh run on `env`, one lane per seed.
fn start<E: RunEnv>(config: &RunConfig, env: E, seeds: &[u64], layout: Layout) -> Result<()> {
    let agent = build_agent(
        &config.agent,
        env.observation_dim(),
        env.n_actions(),
        seeds,
        config.backend,
    )?;
    let adversary = adversary_setup(config, env.observation_dim(), env.n_actions(), seeds)?;
    let trainer = Trainer::new(
        config.train.clone(),
        config.delay,
        agent,
        adversary,
        env,
        seeds,
    )?;
    drive(config, trainer, layout, 0.0, 0.0)
}

fn resume<E: RunEnv>(config: &RunConfig, dir: &Path) -> Result<()> {
    let ckpt: Checkpoint<E> = Checkpoint::read(dir)?;
    let env = ckpt.state.env();
    let (obs_dim, n_actions) = (env.observation_dim(), env.n_actions());
    let agent = build_agent(
        &config.agent,
        obs_dim,
        n_actions,
        &ckpt.seeds,
        config.backend,
    )?;
    let adversary = adversary_setup(config, obs_dim, n_actions, &ckpt.seeds)?;
    let trainer = Trainer::resume(config.train.clone(), agent, adversary, ckpt.state)?;
    let layout = Layout {
        seeds: ckpt.seeds,
        seed_dirs: ckpt.seed_dirs,
        checkpoint_dir: dir.to_path_buf(),
    };
    drive(config, trainer, layout, ckpt.wall_s, ckpt.cpu_s)
}

/// Runs the loop to the end, writing evals, checkpoints and summaries as it goes.
fn drive<E: RunEnv>(
    config: &RunConfig,
    mut trainer: Trainer<E>,
    layout: Layout,
    wall_before: f64,
    cpu_before: f64,
) -> Result<()> {
    let started = Instant::now();
    let (cpu_start, _) = process_usage();
    let spent = |started: &Instant| {
        let (cpu_now, _) = process_usage();
        (
            wall_before + started.elapsed().as_secs_f64(),
            cpu_before + cpu_now - cpu_start,
        )
    };
    let total = config.train.env_steps;
    let progress = Progress::new(total, trainer.env_step(), &config.name, layout.seeds.len());
    let save_checkpoint = |state: &TrainerState<E>, started: &Instant| -> Result<()> {
        let (wall_s, cpu_s) = spent(started);
        let ckpt = Checkpoint {
            seeds: layout.seeds.clone(),
            seed_dirs: layout.seed_dirs.clone(),
            wall_s,
            cpu_s,
            state: state.clone(),
        };
        let bytes = postcard::to_stdvec(&ckpt).context("cannot serialise checkpoint")?;
        write_atomic(&layout.checkpoint_dir.join(CHECKPOINT), &bytes)
    };
    let mut on_event = |event: Event<'_, E>| -> Result<(), String> {
        match event {
            Event::Progress { env_step } => progress.step(env_step),
            Event::Eval { evals } => {
                for (dir, lane_evals) in layout.seed_dirs.iter().zip(evals) {
                    write_atomic(&dir.join("evals.csv"), evals_csv(lane_evals).as_bytes())
                        .map_err(|e| format!("{e:#}"))?;
                }
                let latest: Vec<f64> = evals
                    .iter()
                    .filter_map(|e| e.last().map(|r| r.mean_return()))
                    .collect();
                progress.eval(evals[0].last().map_or(0, |r| r.env_step), &latest);
            }
            Event::Checkpoint(state) => {
                save_checkpoint(state, &started).map_err(|e| format!("{e:#}"))?
            }
        }
        Ok(())
    };
    trainer.run(&mut on_event).map_err(anyhow::Error::from)?;
    progress.finish();

    // The final state is kept too: `real eval` and adversary training start from it.
    let state = trainer.state()?;
    save_checkpoint(&state, &started)?;
    // Wall and CPU time of training only: the attack test that follows is not counted.
    let (wall_s, cpu_s) = spent(&started);
    let env = trainer.env().clone();
    let mut attacker = match &config.robust {
        Some(robust) => train_fresh_attacker(
            config,
            trainer.agent_mut(),
            &env,
            &layout.seeds,
            robust.attack_train_p(),
            robust.attack_env_steps,
        )?,
        None => None,
    };
    if let Some(attacker) = &attacker {
        let bytes =
            postcard::to_stdvec(&attacker.snapshot()?).context("cannot serialise the attacker")?;
        write_atomic(&layout.checkpoint_dir.join(ATTACKER), &bytes)?;
    }
    let attack = match &config.robust {
        Some(robust) => {
            let outcomes = attack_outcomes(
                trainer.agent_mut(),
                attacker.as_deref_mut(),
                &env,
                &layout.seeds,
                robust.p,
                robust.test_episodes,
            )?;
            write_atomic(
                &layout.checkpoint_dir.join("attack.csv"),
                outcomes_csv(&layout.seeds, &outcomes).as_bytes(),
            )?;
            Some(outcomes)
        }
        None => None,
    };
    let lane_tests = env.final_test(
        config,
        trainer.agent_mut(),
        attacker.as_deref_mut(),
        &layout.seeds,
    )?;
    let (_, peak_rss_mb) = process_usage();
    let counters = trainer.agent().counters();
    let n = match &config.env {
        EnvConfig::Nchain(c) => Some(c.n),
        EnvConfig::Dbs(_) => None,
    };
    for (lane, ((dir, &seed), evals)) in layout
        .seed_dirs
        .iter()
        .zip(&layout.seeds)
        .zip(trainer.evals())
        .enumerate()
    {
        let lane_attack = attack.as_ref().map(|o| o[lane].clone()).unwrap_or_default();
        if !lane_attack.is_empty() {
            write_atomic(
                &dir.join("attack.csv"),
                outcomes_csv(&[seed], std::slice::from_ref(&lane_attack)).as_bytes(),
            )?;
        }
        let mut timeline = Vec::new();
        for test in lane_tests.get(lane).into_iter().flatten() {
            test.report
                .write(dir, &[seed], std::slice::from_ref(&test.steps))?;
            timeline.push(test.report.brief());
        }
        let delay_log = trainer.delay_log(lane);
        if !delay_log.is_empty() {
            write_atomic(&dir.join("delays.csv"), delays_csv(&delay_log).as_bytes())?;
        }
        let summary = Summary {
            name: config.name.clone(),
            algo: config.agent.algo.name().to_string(),
            env: config.env.label(),
            n,
            seed,
            backend: backend_name(config.backend),
            lanes: layout.seeds.len(),
            env_steps: trainer.env_step(),
            grad_steps: counters.grad_steps,
            wall_s,
            cpu_s,
            env_steps_per_s: trainer.env_step() as f64 / wall_s,
            env_steps_per_cpu_s: (trainer.env_step() * layout.seeds.len() as u64) as f64 / cpu_s,
            final_return: final_return(evals, config.train.final_window),
            peak_rss_mb,
            training: trainer.lane_report(lane),
            attack: lane_attack.iter().map(Into::into).collect(),
            timeline,
        };
        let json = serde_json::to_string_pretty(&summary)? + "\n";
        write_atomic(&dir.join("summary.json"), json.as_bytes())?;
        if layout.seeds.len() == 1 {
            println!("{json}");
        } else {
            println!(
                "seed {seed}: final_return {:.4}  ({})",
                summary.final_return,
                dir.display()
            );
        }
    }
    Ok(())
}

/// One lane's time lines of one test: its report and its steps, per episode.
pub struct LaneTimelines {
    pub report: TimelineReport,
    pub steps: Vec<Vec<TimelineStep>>,
}

/// An environment a run can train on, with what it adds to the final test.
pub trait RunEnv: Env + Clone + Serialize + DeserializeOwned {
    /// Per lane, the env's own tests of the final protagonist (none by default).
    fn final_test(
        &self,
        _config: &RunConfig,
        _protagonist: &mut dyn Agent,
        _attacker: Option<&mut (dyn Agent + 'static)>,
        _seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>> {
        Ok(Vec::new())
    }
}

impl RunEnv for NChain {}

/// DBS: the Fig. 3 time lines of the final controller, unattacked and, for a run with an
/// attack test, under its trained attacker at `robust.p`.
impl RunEnv for DbsEnv {
    fn final_test(
        &self,
        config: &RunConfig,
        protagonist: &mut dyn Agent,
        mut attacker: Option<&mut (dyn Agent + 'static)>,
        seeds: &[u64],
    ) -> Result<Vec<Vec<LaneTimelines>>> {
        let spec = config.timeline_spec();
        let p = config.robust.as_ref().map_or(0.0, |r| r.p);
        let mut per_lane: Vec<Vec<LaneTimelines>> = (0..seeds.len()).map(|_| Vec::new()).collect();
        let mut tests = vec![Attacker::None];
        if attacker.is_some() {
            tests.push(Attacker::Trained);
        }
        for who in tests {
            let timelines = dbs_timelines(
                Stimulation::Controller(&mut *protagonist),
                who,
                attacker.as_deref_mut(),
                self,
                seeds,
                &spec,
                p,
            )?;
            let (adversary, p) = attack_label(who, who.name(), p);
            for (lane, steps) in timelines.into_iter().enumerate() {
                let report = TimelineReport::new(
                    "agent",
                    &adversary,
                    p,
                    &seeds[lane..=lane],
                    std::slice::from_ref(&steps),
                    &spec,
                    self.config().ei_window_ms,
                );
                eprintln!("seed {}: {}", seeds[lane], report.line());
                per_lane[lane].push(LaneTimelines { report, steps });
            }
        }
        Ok(per_lane)
    }
}

/// Backend of a run, as the summary spells it.
pub fn backend_name(backend: BackendKind) -> String {
    format!("{backend:?}").to_lowercase()
}

/// Folder name of one seed's results.
pub(crate) fn seed_dir_name(name: &str, seed: u64) -> String {
    format!("{name}-seed{seed}")
}

/// Folder name of the shared config and checkpoint of seeds trained together.
pub(crate) fn group_dir_name(name: &str, seeds: &[u64]) -> String {
    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
    format!("{name}-seeds{}", list.join("_"))
}

fn layout(config: &RunConfig, seeds: &[u64], out: Option<&Path>) -> Layout {
    let seed_dir = |parent: &Path, seed: u64| parent.join(seed_dir_name(&config.name, seed));
    if let [seed] = seeds {
        let dir = out
            .map(Path::to_path_buf)
            .unwrap_or_else(|| seed_dir(Path::new("results/runs"), *seed));
        return Layout {
            seeds: seeds.to_vec(),
            seed_dirs: vec![dir.clone()],
            checkpoint_dir: dir,
        };
    }
    let parent = out
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("results/runs"));
    Layout {
        seeds: seeds.to_vec(),
        seed_dirs: seeds.iter().map(|&s| seed_dir(&parent, s)).collect(),
        checkpoint_dir: parent.join(group_dir_name(&config.name, seeds)),
    }
}

/// `1..10` (inclusive), `1..=10`, or `1,4,7`.
pub(crate) fn parse_seeds(spec: &str) -> Result<Vec<u64>> {
    let bad =
        || anyhow::anyhow!("--seeds {spec:?}: expected a range like 1..10 or a list like 1,4,7");
    let seeds: Vec<u64> = if let Some((a, b)) = spec.split_once("..") {
        let a: u64 = a.trim().parse().map_err(|_| bad())?;
        let b: u64 = b
            .trim()
            .trim_start_matches('=')
            .parse()
            .map_err(|_| bad())?;
        if b < a {
            return Err(bad());
        }
        (a..=b).collect()
    } else {
        spec.split(',')
            .map(|s| s.trim().parse().map_err(|_| bad()))
            .collect::<Result<_>>()?
    };
    let mut unique = seeds.clone();
    unique.sort_unstable();
    unique.dedup();
    if seeds.is_empty() || unique.len() != seeds.len() {
        bail!("--seeds {spec:?}: seeds must be distinct and at least one");
    }
    Ok(seeds)
}

/// An indicatif bar on a terminal, plain log lines otherwise.
struct Progress {
    bar: Option<ProgressBar>,
    total: u64,
    started: Instant,
    first_step: u64,
}

impl Progress {
    fn new(total: u64, done: u64, name: &str, lanes: usize) -> Self {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = ProgressBar::new(total).with_position(done);
            bar.set_style(
                ProgressStyle::with_template(
                    "{prefix} [{elapsed_precise}] {wide_bar} {pos}/{len} steps {per_sec} {msg}",
                )
                .expect("valid template"),
            );
            bar.set_prefix(format!("{name} x{lanes}"));
            bar
        });
        Self {
            bar,
            total,
            started: Instant::now(),
            first_step: done,
        }
    }

    fn step(&self, env_step: u64) {
        if let Some(bar) = &self.bar {
            bar.set_position(env_step);
        }
    }

    fn eval(&self, env_step: u64, latest: &[f64]) {
        let mean = latest.iter().sum::<f64>() / latest.len().max(1) as f64;
        match &self.bar {
            Some(bar) => bar.set_message(format!("test return {mean:.3}")),
            None => {
                let rate = (env_step - self.first_step) as f64
                    / self.started.elapsed().as_secs_f64().max(1e-9);
                eprintln!(
                    "step {env_step}/{}  test return {mean:.3}  {rate:.0} steps/s",
                    self.total
                );
            }
        }
    }

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::parse_seeds;

    #[test]
    fn seed_ranges_are_inclusive() {
        assert_eq!(parse_seeds("1..3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("1..=3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("4,2").unwrap(), vec![4, 2]);
        assert!(parse_seeds("3..1").is_err());
        assert!(parse_seeds("1,1").is_err());
    }
}
