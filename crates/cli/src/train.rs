//! `real train`: one run, or several seeds trained together in one batched network stack.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use indicatif::{ProgressBar, ProgressStyle};
use real_agent::{BackendKind, build_agent, flush_denormals};
use real_results::layout::{
    ATTACK, ATTACKER, ATTACKER_EVALS, CHECKPOINT, CONFIG, DELAYS, EPISODES, EVALS, SUMMARY,
};
use real_robust::{
    AdversarySetup, Event, FinalTestSetup, FinalTests, RobustError, RunEnv, Trainer, TrainerState,
    agent_seeds, final_tests,
};

use crate::checkpoint::{Checkpoint, RunLayout};
use crate::config::{EnvTask, RunConfig};
use crate::output::{
    FailedSummary, RunFailure, RunIdentity, Summary, attack_csv, attacker_evals_csv, delays_csv,
    episodes_csv, evals_csv, final_return, process_usage, write_atomic, write_postcard,
    write_timelines,
};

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

pub fn run(args: TrainArgs) -> Result<()> {
    flush_denormals();
    if let Some(dir) = &args.resume {
        return resume(dir);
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
    let layout = RunLayout::new(&config.name, &seeds, args.out.as_deref());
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
    layout.write_seeds()?;
    start_on_env(&config, layout)
}

/// `--resume DIR`: from its checkpoint, or, if the run was killed before its first one, from
/// the start with its recorded config.
fn resume(dir: &Path) -> Result<()> {
    let config_path = dir.join(CONFIG);
    if !config_path.exists() {
        bail!(
            "cannot resume {}: it holds no {CONFIG} (not a run folder, or the run never started)",
            dir.display()
        );
    }
    let config = RunConfig::load(&config_path, &[])?;
    if dir.join(CHECKPOINT).exists() {
        /// Resumes the run in `dir` on its env type (the checkpoint holds the env).
        struct Resume<'a>(&'a RunConfig, &'a Path);
        impl EnvTask for Resume<'_> {
            type Output = ();
            fn run<E: RunEnv>(self, _: &dyn Fn(usize) -> Result<E>) -> Result<()> {
                resume_from_checkpoint::<E>(self.0, self.1)
            }
        }
        return config.env.with_env(Resume(&config, dir));
    }
    let layout = RunLayout::recorded(dir, &config.name, config.seed)?;
    eprintln!(
        "{} holds no checkpoint yet: starting the run over from its recorded config {}",
        dir.display(),
        config_path.display()
    );
    start_on_env(&config, layout)
}

/// A fresh run of `config` on its env, one lane per seed of `layout`.
fn start_on_env(config: &RunConfig, layout: RunLayout) -> Result<()> {
    /// Starts the run of `layout` on a fresh env.
    struct Start<'a>(&'a RunConfig, RunLayout);
    impl EnvTask for Start<'_> {
        type Output = ();
        fn run<E: RunEnv>(self, build: &dyn Fn(usize) -> Result<E>) -> Result<()> {
            let env = build(self.1.seeds.len())?;
            start(self.0, env, self.1)
        }
    }
    config.env.with_env(Start(config, layout))
}

/// A fresh run on `env`, which has a lane per seed.
fn start<E: RunEnv>(config: &RunConfig, env: E, layout: RunLayout) -> Result<()> {
    let seeds = &layout.seeds;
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

fn resume_from_checkpoint<E: RunEnv>(config: &RunConfig, dir: &Path) -> Result<()> {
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
    let layout = RunLayout {
        seeds: ckpt.seeds,
        seed_dirs: ckpt.seed_dirs,
        checkpoint_dir: dir.to_path_buf(),
    };
    drive(config, trainer, layout, ckpt.wall_s, ckpt.cpu_s)
}

/// Runs the loop and the tests after it to the end, writing evals, checkpoints and summaries
/// as it goes. A divergence is recorded in every seed's summary.json (the evals and the last
/// checkpoint stay as they were: nothing diverged was written) and returned as the error.
fn drive<E: RunEnv>(
    config: &RunConfig,
    trainer: Trainer<E>,
    layout: RunLayout,
    wall_before: f64,
    cpu_before: f64,
) -> Result<()> {
    let result = train_and_test(config, trainer, &layout, wall_before, cpu_before);
    let Err(err) = result else { return Ok(()) };
    let Some(RobustError::Diverged {
        learner,
        env_step,
        lane,
        quantity,
    }) = err.downcast_ref::<RobustError>()
    else {
        return Err(err);
    };
    let seed = lane.map(|l| layout.seeds[l]);
    let message = format!(
        "training diverged at env step {env_step} of the {}, {}: non-finite {quantity}",
        learner.name(),
        seed.map_or("seed unknown (every seed's loss is summed)".into(), |s| {
            format!("seed {s}")
        }),
    );
    let failure = RunFailure {
        kind: "diverged".into(),
        message: message.clone(),
        learner: learner.name().into(),
        env_step: *env_step,
        seed,
        quantity: (*quantity).into(),
    };
    for (dir, &run_seed) in layout.seed_dirs.iter().zip(&layout.seeds) {
        let summary = FailedSummary {
            run: RunIdentity::of(config, run_seed),
            failure: failure.clone(),
        };
        let json = serde_json::to_string_pretty(&summary)? + "\n";
        write_atomic(&dir.join(SUMMARY), json.as_bytes())?;
    }
    bail!(
        "{message}; the last good checkpoint and {EVALS} are kept, the failure is recorded in \
         each seed's {SUMMARY} (try a smaller `agent.lr`)"
    )
}

/// Trains, keeps the final state, runs the final tests and writes every seed's results.
fn train_and_test<E: RunEnv>(
    config: &RunConfig,
    mut trainer: Trainer<E>,
    layout: &RunLayout,
    wall_before: f64,
    cpu_before: f64,
) -> Result<()> {
    let clock = RunClock::start(wall_before, cpu_before);
    train(config, &mut trainer, layout, &clock)?;
    // Wall and CPU time of training only: the tests that follow are not counted.
    let (wall_s, cpu_s) = clock.spent();
    let tests = test(config, &mut trainer, layout)?;
    let (_, peak_rss_mb) = process_usage();
    let cost = RunCost {
        wall_s,
        cpu_s,
        peak_rss_mb,
    };
    for lane in 0..layout.seeds.len() {
        write_lane(config, &trainer, layout, &tests, lane, &cost)?;
    }
    Ok(())
}

/// Wall and CPU time of a run, counting what it spent before it was resumed.
struct RunClock {
    started: Instant,
    cpu_start: f64,
    wall_before: f64,
    cpu_before: f64,
}

impl RunClock {
    fn start(wall_before: f64, cpu_before: f64) -> Self {
        Self {
            started: Instant::now(),
            cpu_start: process_usage().0,
            wall_before,
            cpu_before,
        }
    }

    /// (wall, CPU) seconds so far.
    fn spent(&self) -> (f64, f64) {
        (
            self.wall_before + self.started.elapsed().as_secs_f64(),
            self.cpu_before + process_usage().0 - self.cpu_start,
        )
    }
}

/// What a run cost: training's wall and CPU time, and the process's peak memory.
struct RunCost {
    wall_s: f64,
    cpu_s: f64,
    peak_rss_mb: f64,
}

/// The training loop: progress lines, every evaluation's `evals.csv`, every checkpoint, and
/// the final state kept as the last checkpoint (`real eval` and adversary training start from
/// it).
fn train<E: RunEnv>(
    config: &RunConfig,
    trainer: &mut Trainer<E>,
    layout: &RunLayout,
    clock: &RunClock,
) -> Result<()> {
    let total = config.train.env_steps;
    let progress = Progress::new(total, trainer.env_step(), &config.name, layout.seeds.len());
    let save_checkpoint = |state: &TrainerState<E>| -> Result<()> {
        let (wall_s, cpu_s) = clock.spent();
        let ckpt = Checkpoint {
            seeds: layout.seeds.clone(),
            seed_dirs: layout.seed_dirs.clone(),
            wall_s,
            cpu_s,
            state: state.clone(),
        };
        ckpt.write(&layout.checkpoint_dir)
    };
    let metric_names = trainer.metric_names();
    let mut on_event = |event: Event<'_, E>| -> Result<(), String> {
        match event {
            Event::Progress { env_step } => progress.step(env_step),
            Event::Eval { evals } => {
                for (dir, lane_evals) in layout.seed_dirs.iter().zip(evals) {
                    let csv = evals_csv(lane_evals, metric_names);
                    write_atomic(&dir.join(EVALS), csv.as_bytes()).map_err(|e| format!("{e:#}"))?;
                }
                let latest: Vec<f64> = evals
                    .iter()
                    .filter_map(|e| e.last().map(|r| r.mean_return()))
                    .collect();
                progress.eval(evals[0].last().map_or(0, |r| r.env_step), &latest);
            }
            Event::Checkpoint(state) => save_checkpoint(state).map_err(|e| format!("{e:#}"))?,
        }
        Ok(())
    };
    trainer.run(&mut on_event)?;
    progress.finish();
    trainer.check_finite()?;
    save_checkpoint(&trainer.state()?)
}

/// The final tests of the trained protagonists; the trained attacker and the attack test of
/// all lanes go beside the checkpoint.
fn test<E: RunEnv>(
    config: &RunConfig,
    trainer: &mut Trainer<E>,
    layout: &RunLayout,
) -> Result<FinalTests> {
    let env = trainer.env().clone();
    let adversary = config.adversary_config();
    let setup = FinalTestSetup {
        robust: config.robust.as_ref(),
        adversary: &adversary,
        backend: config.backend,
        bootstrap_on_truncation: config.train.bootstrap_on_truncation,
        timeline: config.timeline_spec(),
    };
    let tests = final_tests(
        &setup,
        trainer.agent_mut(),
        &env,
        &layout.seeds,
        &mut attack_progress(config),
    )?;
    if let Some(attacker) = &tests.attacker {
        write_postcard(
            &layout.checkpoint_dir.join(ATTACKER),
            &attacker.agent.snapshot()?,
        )?;
    }
    if config.robust.is_some() {
        write_atomic(
            &layout.checkpoint_dir.join(ATTACK),
            attack_csv(&layout.seeds, &tests.attack, tests.exact.as_deref()).as_bytes(),
        )?;
    }
    Ok(tests)
}

/// Lane `lane`'s files: its attack test, its attacker's training, its time lines, its
/// delays, and last its `summary.json` (whose presence marks the seed done).
fn write_lane<E: RunEnv>(
    config: &RunConfig,
    trainer: &Trainer<E>,
    layout: &RunLayout,
    tests: &FinalTests,
    lane: usize,
    cost: &RunCost,
) -> Result<()> {
    let (dir, seed) = (&layout.seed_dirs[lane], layout.seeds[lane]);
    let lane_attack = tests.attack.get(lane).cloned().unwrap_or_default();
    let lane_exact = tests.exact.as_ref().map(|e| e[lane]);
    if !lane_attack.is_empty() {
        let csv = attack_csv(
            &[seed],
            std::slice::from_ref(&lane_attack),
            lane_exact.as_ref().map(std::slice::from_ref),
        );
        write_atomic(&dir.join(ATTACK), csv.as_bytes())?;
    }
    let attacker_training = tests.attacker.as_ref().map(|a| &a.training[lane]);
    if let Some(training) = attacker_training {
        write_atomic(
            &dir.join(ATTACKER_EVALS),
            attacker_evals_csv(training).as_bytes(),
        )?;
    }
    let mut timeline = Vec::new();
    for test in tests.env_tests.get(lane).into_iter().flatten() {
        eprintln!("seed {seed}: {}", test.report.line());
        write_timelines(
            dir,
            &test.report,
            &[seed],
            std::slice::from_ref(&test.steps),
        )?;
        timeline.push(test.report.brief());
    }
    write_atomic(
        &dir.join(EPISODES),
        episodes_csv(trainer.training_episodes(lane)).as_bytes(),
    )?;
    let delay_log = trainer.delay_log(lane);
    if !delay_log.is_empty() {
        write_atomic(&dir.join(DELAYS), delays_csv(&delay_log).as_bytes())?;
    }
    let lanes = layout.seeds.len();
    let summary = Summary {
        run: RunIdentity::of(config, seed),
        backend: backend_name(config.backend),
        lanes,
        env_steps: trainer.env_step(),
        grad_steps: trainer.agent().counters().grad_steps,
        wall_s: cost.wall_s,
        cpu_s: cost.cpu_s,
        env_steps_per_s: trainer.env_step() as f64 / cost.wall_s,
        env_steps_per_cpu_s: (trainer.env_step() * lanes as u64) as f64 / cost.cpu_s,
        final_return: final_return(&trainer.evals()[lane], config.train.final_window),
        peak_rss_mb: cost.peak_rss_mb,
        training: trainer.lane_report(lane),
        attack: lane_attack.iter().map(Into::into).collect(),
        attacker: attacker_training.map(Into::into),
        exact: lane_exact,
        timeline,
    };
    let json = serde_json::to_string_pretty(&summary)? + "\n";
    write_atomic(&dir.join(SUMMARY), json.as_bytes())?;
    match lanes {
        1 => println!("{json}"),
        _ => println!(
            "seed {seed}: final_return {:.4}  ({})",
            summary.final_return,
            dir.display()
        ),
    }
    Ok(())
}

/// The attacker's progress line, every 10 000 of its env steps.
pub fn attack_progress(config: &RunConfig) -> impl FnMut(u64) {
    let budget = config
        .robust
        .as_ref()
        .map_or(0, |robust| robust.attack_env_steps);
    move |step: u64| {
        if step.is_multiple_of(10_000) {
            eprintln!("attack: {step}/{budget} adversary steps");
        }
    }
}

/// Backend of a run, as the summary spells it.
pub fn backend_name(backend: BackendKind) -> String {
    format!("{backend:?}").to_lowercase()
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
