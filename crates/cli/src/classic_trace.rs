//! `real classic-trace`: a trajectory of random actions through one of Gymnasium's classic
//! control environments, with the exact `f64` state before every step, so that Gymnasium
//! can replay each step from the same state and compare what it returns
//! (`tests/python/test_classic_parity.py`).

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Result, bail};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use real_env::{
    AcrobotConfig, CartPoleConfig, Env, EnvSpec, MountainCarConfig, PhysicalState, write_atomic,
};

#[derive(clap::Args)]
pub struct ClassicTraceArgs {
    /// `cartpole` (CartPole-v1), `acrobot` (Acrobot-v1) or `mountaincar` (MountainCar-v0).
    #[arg(long)]
    env: String,
    /// Steps in all, over as many episodes as they take.
    #[arg(long, default_value_t = 10_000)]
    steps: usize,
    /// Seeds the first reset and the actions.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// The CSV to write: one row per step (episode, step in it, state before, action,
    /// observation after, reward, terminated, truncated), numbers as shortest round-trip
    /// decimals.
    #[arg(long)]
    out: PathBuf,
}

pub fn run(args: ClassicTraceArgs) -> Result<()> {
    let csv = match args.env.as_str() {
        "cartpole" => trace(
            CartPoleConfig::default().build()?,
            args.steps,
            args.seed,
            None,
        ),
        "acrobot" => trace(
            AcrobotConfig::default().build()?,
            args.steps,
            args.seed,
            Some(3),
        ),
        "mountaincar" => trace(
            MountainCarConfig::default().build()?,
            args.steps,
            args.seed,
            Some(1),
        ),
        other => bail!("--env {other:?}: expected cartpole, acrobot or mountaincar"),
    }?;
    write_atomic(&args.out, csv.as_bytes())?;
    eprintln!("wrote {}", args.out.display());
    Ok(())
}

/// `steps` steps through `env`, reset (with `seed`, then continuing its stream) whenever an
/// episode ends. Even episodes take uniformly random actions; odd ones push along the
/// velocity `pump` reads off the state (index into the state, if the task has one), with a
/// random action one step in five, so that the trace also reaches the goals random actions
/// almost never reach (MountainCar's flag, Acrobot's line).
fn trace<E: Env + PhysicalState>(
    mut env: E,
    steps: usize,
    seed: u64,
    pump: Option<usize>,
) -> Result<String> {
    let dim = env.state().len();
    let obs_dim = env.observation_dim();
    let mut out = String::from("episode,step");
    (0..dim).for_each(|k| write!(out, ",state{k}").unwrap_or(()));
    out.push_str(",action");
    (0..obs_dim).for_each(|k| write!(out, ",obs{k}").unwrap_or(()));
    out.push_str(",reward,terminated,truncated\n");
    let mut actions = Xoshiro256PlusPlus::seed_from_u64(seed);
    env.reset(Some(seed))?;
    let (mut episode, mut step) = (0, 0);
    for _ in 0..steps {
        let _ = write!(out, "{episode},{step}");
        for x in env.state() {
            let _ = write!(out, ",{x:?}");
        }
        let random = actions.random_range(0..env.n_actions());
        let action = match pump {
            Some(v) if episode % 2 == 1 && actions.random::<f64>() >= 0.2 => {
                if env.state()[v] >= 0.0 {
                    env.n_actions() - 1
                } else {
                    0
                }
            }
            _ => random,
        };
        let _ = write!(out, ",{action}");
        let s = env.step(action)?;
        for x in s.observation {
            let _ = write!(out, ",{x:?}");
        }
        let _ = writeln!(out, ",{:?},{},{}", s.reward, s.terminated, s.truncated);
        step += 1;
        if s.done() {
            env.reset(None)?;
            (episode, step) = (episode + 1, 0);
        }
    }
    Ok(out)
}
