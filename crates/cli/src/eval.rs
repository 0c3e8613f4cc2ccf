//! `real eval`: the attack test of paper Fig. 1 on any saved run, and the pieces `real train`
//! shares with it (train an attacker, test under each attacker, write the table).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use real_agent::{Agent, AgentSnapshot, build_agent, flush_denormals};
use real_env::bgm::Condition;
use real_env::{DbsConfig, DbsVecEnv, VecEnv};
use real_results::layout::{ATTACKER, CONFIG, attackers};
use real_robust::{
    Adversary, Attacker, FinalTestSetup, RobustConfig, RunEnv, Stimulation, TestOutcome,
    TimelineReport, TimelineSpec, dbs_timelines, test_protagonist, train_fresh_attacker,
};
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::checkpoint::{Checkpoint, RunLayout};
use crate::config::{EnvConfig, EnvTask, RunConfig};
use crate::output::{AttackSummary, outcomes_csv, write_atomic, write_timelines};
use crate::train::attack_progress;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// A run folder: the one holding config.toml and checkpoint.bin (for several seeds
    /// trained together, the group folder).
    #[arg(long)]
    run: PathBuf,
    /// `none`, `random`, `constant-<action>` (that action on every attacked step), `trained`
    /// (train a fresh attacker against the run's protagonist, with the run's `[adversary]`
    /// config and `robust.attack_env_steps`, at `robust.attack_train_p` if set, else at the
    /// test p), or a run folder whose saved attacker.bin to use (same seeds).
    #[arg(long, default_value = "none")]
    adversary: String,
    /// Adversary probability (default: the run's `robust.p`, else 0.01).
    #[arg(long)]
    p: Option<f64>,
    /// Test episodes per seed (default: the run's `robust.test_episodes`, else 100; with
    /// --timeline, time lines per seed: the run's `timeline.episodes`, else 10).
    #[arg(long)]
    episodes: Option<usize>,
    /// Override a key of the run's config for this evaluation, e.g.
    /// `--set robust.attack_env_steps=50000 --set robust.attack_train_p=0.5`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// DBS runs: record the time lines of paper Fig. 3 (`--off-ms` without stimulation, then
    /// `--stimulation` on for `--on-ms`, P_beta and EI at every control step) instead of
    /// the return test; writes timeline-<stimulation>[-<adversary>-p<P>].{csv,json}.
    #[arg(long)]
    timeline: bool,
    /// With --timeline, what stimulates after switch-on: `agent` (the run's controller),
    /// `untreated`, `healthy` (the healthy model, unstimulated), or an open-loop frequency in
    /// Hz (e.g. 130). An adversary can only attack `agent`; the others need only the run's
    /// config.toml and seeds.json, not its checkpoint.
    #[arg(long, default_value = "agent", requires = "timeline")]
    stimulation: String,
    /// With --timeline: time from the network's start to switch-on, ms (the env's warm-up
    /// included; the rest is recorded at 0 Hz; default: the run's `timeline.off_ms`, else
    /// 4000).
    #[arg(long, requires = "timeline")]
    off_ms: Option<f64>,
    /// With --timeline: time with the stimulation on, ms (default: the run's
    /// `timeline.on_ms`, else 6000).
    #[arg(long, requires = "timeline")]
    on_ms: Option<f64>,
}

pub fn run(args: EvalArgs) -> Result<()> {
    flush_denormals();
    let config = RunConfig::load(&args.run.join(CONFIG), &args.set)?;
    match (&config.env, args.timeline) {
        (EnvConfig::Dbs(dbs), true) => timeline(&config, dbs, &args),
        (other, true) => bail!(
            "--timeline: only DBS runs (`env.kind = \"dbs\"`) have one; this run's env is {}",
            other.label()
        ),
        (_, false) => {
            /// The attack test of the saved run on its env type.
            struct Evaluate<'a>(&'a RunConfig, &'a EvalArgs);
            impl EnvTask for Evaluate<'_> {
                type Output = ();
                fn run<E: RunEnv>(self, _: &dyn Fn(usize) -> Result<E>) -> Result<()> {
                    evaluate::<E>(self.0, self.1)
                }
            }
            config.env.with_env(Evaluate(&config, &args))
        }
    }
}

/// The test probability and episodes per seed: the flags, else the run's `[robust]`.
fn test_settings(config: &RunConfig, args: &EvalArgs) -> Result<(f64, usize)> {
    let defaults = config.robust.clone().unwrap_or_default();
    let p = args.p.unwrap_or(defaults.p);
    if !(0.0..=1.0).contains(&p) {
        bail!("--p {p}: must be in [0, 1]");
    }
    let episodes = args.episodes.unwrap_or(defaults.test_episodes);
    if episodes == 0 {
        bail!("--episodes: must be >= 1");
    }
    Ok((p, episodes))
}

/// The run's final protagonist, restored from its checkpoint.
fn restored_protagonist<E: VecEnv>(
    config: &RunConfig,
    ckpt: Checkpoint<E>,
    env: &E,
) -> Result<Box<dyn Agent>> {
    let mut protagonist = build_agent(
        &config.agent,
        env.observation_dim(),
        env.n_actions(),
        &ckpt.seeds,
        config.backend,
    )?;
    protagonist.restore(ckpt.state.agent)?;
    Ok(protagonist)
}

/// An attacker, its trained agent if it has one, and its label.
type NamedAttacker = (Attacker, Option<Box<dyn Agent>>, String);

/// The attacker `--adversary` names, its trained agent if it has one, and its label.
fn attacker_of<E: VecEnv + Clone>(
    config: &RunConfig,
    args: &EvalArgs,
    protagonist: &mut dyn Agent,
    env: &E,
    seeds: &[u64],
    p: f64,
) -> Result<NamedAttacker> {
    Ok(match args.adversary.as_str() {
        attackers::NONE => (Attacker::None, None, attackers::NONE.to_string()),
        attackers::RANDOM => (Attacker::Random, None, attackers::RANDOM.to_string()),
        name if attackers::constant_action(name).is_some() => {
            let action = attackers::constant_action(name).expect("checked");
            if action >= env.n_actions() {
                bail!(
                    "--adversary {name}: the env has actions 0..{}",
                    env.n_actions() - 1
                );
            }
            (Attacker::Constant(action), None, name.to_string())
        }
        attackers::TRAINED => {
            let robust = config.robust.clone().unwrap_or_default();
            if robust.attack_env_steps == 0 {
                bail!("--adversary trained: the run's `robust.attack_env_steps` is 0");
            }
            let adversary = config.adversary_config();
            let setup = FinalTestSetup {
                robust: Some(&robust),
                adversary: &adversary,
                backend: config.backend,
                bootstrap_on_truncation: config.train.bootstrap_on_truncation,
                timeline: config.timeline_spec(),
            };
            // The attacker trains for (and is evaluated at) the p of this test.
            let robust = RobustConfig { p, ..robust };
            let trained = train_fresh_attacker(
                &setup,
                &robust,
                protagonist,
                env,
                seeds,
                &[],
                &mut attack_progress(config),
            )?;
            let trained = trained.map(|t| t.agent);
            (Attacker::Trained, trained, attackers::TRAINED.to_string())
        }
        dir => {
            let dir = Path::new(dir);
            let saved = load_attacker(dir, env, seeds.len())?;
            let name = dir
                .file_name()
                .map_or("saved".into(), |n| n.to_string_lossy().to_string());
            (Attacker::Trained, Some(saved), format!("from-{name}"))
        }
    })
}

/// A saved run ready to test: its env, seeds, final protagonist and the `--adversary`.
struct LoadedRun<E> {
    env: E,
    seeds: Vec<u64>,
    protagonist: Box<dyn Agent>,
    attacker: Attacker,
    trained: Option<Box<dyn Agent>>,
    label: String,
}

fn load_run<E: VecEnv + Clone + Serialize + DeserializeOwned>(
    config: &RunConfig,
    args: &EvalArgs,
    p: f64,
) -> Result<LoadedRun<E>> {
    let ckpt: Checkpoint<E> = Checkpoint::read(&args.run)?;
    let env = ckpt.state.env().clone();
    let seeds = ckpt.seeds.clone();
    let mut protagonist = restored_protagonist(config, ckpt, &env)?;
    let (attacker, trained, label) =
        attacker_of(config, args, protagonist.as_mut(), &env, &seeds, p)?;
    Ok(LoadedRun {
        env,
        seeds,
        protagonist,
        attacker,
        trained,
        label,
    })
}

fn evaluate<E: VecEnv + Clone + Serialize + DeserializeOwned>(
    config: &RunConfig,
    args: &EvalArgs,
) -> Result<()> {
    let (p, episodes) = test_settings(config, args)?;
    let LoadedRun {
        env,
        seeds,
        mut protagonist,
        attacker,
        mut trained,
        label,
    } = load_run::<E>(config, args, p)?;
    let outcomes = test_protagonist(
        protagonist.as_mut(),
        Adversary::of(attacker, trained.as_deref_mut()),
        &env,
        &seeds,
        p,
        episodes,
    )?;
    let per_lane: Vec<Vec<TestOutcome>> = outcomes.into_iter().map(|o| vec![o]).collect();
    let stem = format!("eval-{label}-p{p}");
    write_atomic(
        &args.run.join(format!("{stem}.csv")),
        outcomes_csv(&seeds, &per_lane).as_bytes(),
    )?;
    let summaries: Vec<_> = seeds
        .iter()
        .zip(&per_lane)
        .map(|(&seed, o)| (seed, AttackSummary::from(&o[0])))
        .map(|(seed, s)| serde_json::json!({ "seed": seed, "adversary": label, "result": s }))
        .collect();
    let json = serde_json::to_string_pretty(&summaries)? + "\n";
    write_atomic(&args.run.join(format!("{stem}.json")), json.as_bytes())?;
    print!("{}", outcomes_csv(&seeds, &per_lane));
    Ok(())
}

/// `real eval --timeline`: the Fig. 3 time lines of a DBS run's controller or a baseline, on
/// the run's model and seeds.
fn timeline(config: &RunConfig, dbs: &DbsConfig, args: &EvalArgs) -> Result<()> {
    let (p, _) = test_settings(config, args)?;
    if args.stimulation == "agent" {
        let LoadedRun {
            env,
            seeds,
            mut protagonist,
            attacker,
            mut trained,
            label,
        } = load_run::<DbsVecEnv>(config, args, p)?;
        let tested = TimelineTest {
            stimulation: Stimulation::Controller(protagonist.as_mut()),
            adversary: Adversary::of(attacker, trained.as_deref_mut()),
            attacker_label: &label,
            model: &env,
        };
        return record_timelines(config, args, tested, &env, &seeds, p);
    }
    // A baseline stimulates without the trained network, and the run's config and seeds fix
    // its model and test networks: it reads neither checkpoint nor attacker, so a run kept
    // without its weights (a DBS run record) can still have its baselines recorded.
    if args.adversary != attackers::NONE {
        bail!(
            "--adversary {}: an adversary attacks only `--stimulation agent`, not {}",
            args.adversary,
            args.stimulation
        );
    }
    let seeds = RunLayout::recorded(&args.run, &config.name, config.seed)?.seeds;
    let env = crate::dbs::calibrated_env(dbs, seeds.len())?;
    let healthy = DbsConfig {
        condition: Condition::Healthy,
        ..dbs.clone()
    };
    let (stimulation, model) = match args.stimulation.as_str() {
        "untreated" => (Stimulation::Off, env.clone()),
        // Normalised by the Parkinsonian reference, so that healthy reads below 1.
        "healthy" => (
            Stimulation::Off,
            DbsVecEnv::new(&healthy, env.beta_reference(), seeds.len())?,
        ),
        other => match other.parse::<f64>() {
            Ok(hz) if hz > 0.0 => (Stimulation::Constant(hz), env.clone()),
            _ => bail!(
                "--stimulation {other}: expected agent, untreated, healthy or a frequency in \
                 Hz above 0"
            ),
        },
    };
    let tested = TimelineTest {
        stimulation,
        adversary: Adversary::none(),
        attacker_label: attackers::NONE,
        model: &model,
    };
    record_timelines(config, args, tested, &env, &seeds, p)
}

/// What a time-line test stimulates with, who attacks it, and on which model.
struct TimelineTest<'a> {
    stimulation: Stimulation<'a>,
    adversary: Adversary<'a>,
    attacker_label: &'a str,
    model: &'a DbsVecEnv,
}

/// Runs `test` on the test networks of `seeds` and writes its time lines and report into
/// the run folder; `env` is the run's (Parkinsonian) env.
fn record_timelines(
    config: &RunConfig,
    args: &EvalArgs,
    test: TimelineTest,
    env: &DbsVecEnv,
    seeds: &[u64],
    p: f64,
) -> Result<()> {
    let attacker = test.adversary.attacker;
    let run_spec = config.timeline_spec();
    let spec = TimelineSpec {
        off_ms: args.off_ms.unwrap_or(run_spec.off_ms),
        on_ms: args.on_ms.unwrap_or(run_spec.on_ms),
        episodes: args.episodes.unwrap_or(run_spec.episodes),
    };
    let timelines = dbs_timelines(
        test.stimulation,
        test.adversary,
        test.model,
        seeds,
        &spec,
        p,
    )?;
    let report = TimelineReport::new(
        &args.stimulation,
        attacker,
        test.attacker_label,
        p,
        seeds,
        &timelines,
        &spec,
        env.config().ei_window_ms,
    );
    write_timelines(&args.run, &report, seeds, &timelines)?;
    println!("{}", report.line());
    Ok(())
}

/// The attacker saved in `dir` (its config.toml says which strategy built it).
fn load_attacker<E: VecEnv>(dir: &Path, env: &E, lanes: usize) -> Result<Box<dyn Agent>> {
    let config = RunConfig::load(&dir.join(CONFIG), &[])?;
    let path = dir.join(ATTACKER);
    let bytes =
        std::fs::read(&path).with_context(|| format!("cannot read attacker {}", path.display()))?;
    let snapshot: AgentSnapshot = postcard::from_bytes(&bytes)
        .with_context(|| format!("attacker {} is damaged", path.display()))?;
    if snapshot.lanes != lanes {
        bail!(
            "attacker {} has {} seeds, the run has {lanes}",
            path.display(),
            snapshot.lanes
        );
    }
    // The seeds only initialise weights that the snapshot then replaces.
    let seeds: Vec<u64> = (0..lanes as u64).collect();
    let mut agent = build_agent(
        &config.adversary_config(),
        env.observation_dim(),
        env.n_actions(),
        &seeds,
        config.backend,
    )?;
    agent.restore(snapshot)?;
    Ok(agent)
}
