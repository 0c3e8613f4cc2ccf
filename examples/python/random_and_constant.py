"""The DBS gym from Python: three simple policies, then the step throughput.

    pip install ./crates/py
    python examples/python/random_and_constant.py [--episodes 3] [--steps 100]

1. Untreated (no stimulation, `step_hz(0)`), constant 130 Hz (`step_hz(130)`, the clinical
   setting, between actions 7 and 8) and a uniformly random policy over the 12 actions, on
   the same `--episodes` networks (seeds 1, 2, ...): per policy the mean normalised P_beta
   and EI over all steps and the mean episode return.
2. Throughput in simulated seconds per wall second: one `DbsEnv`, 16 `DbsEnv`s stepped one
   after another, and one `DbsVectorEnv` of 16 lanes (one batched simulator); and the
   binding's overhead per step: the wall time of `env.step` in Python minus the time the
   simulator spent in Rust during it (`step_seconds`), against that Rust time.
"""

import argparse
import time

import gymnasium
import numpy as np

import real_gym

LANES = 16


def run_policies(episodes: int, steps: int) -> None:
    env = gymnasium.make("real/DBS-v0", steps_per_episode=steps).unwrapped
    rng = np.random.default_rng(0)
    policies = {
        "untreated": lambda: env.step_hz(0.0),
        "130 Hz": lambda: env.step_hz(130.0),
        "random": lambda: env.step(int(rng.integers(env.action_space.n))),
    }
    print(f"{episodes} episodes of {steps} steps ({steps * env.config['step_ms'] / 1000:g} s) each")
    print(f"{'policy':<10} {'mean P_beta':>11} {'mean EI':>8} {'mean return':>12}")
    for name, step in policies.items():
        betas, eis, returns = [], [], []
        for seed in range(1, episodes + 1):
            env.reset(seed=seed)
            total, done = 0.0, False
            while not done:
                _, reward, terminated, truncated, info = step()
                betas.append(info["beta"])
                eis.append(info["ei"])
                total += reward
                done = terminated or truncated
            returns.append(total)
        print(f"{name:<10} {np.mean(betas):>11.3f} {np.nanmean(eis):>8.3f} {np.mean(returns):>12.2f}")


def throughput(steps: int) -> None:
    """Steps `steps` control steps of random actions; reports simulated s per wall s."""
    rng = np.random.default_rng(1)
    step_s = gymnasium.make("real/DBS-v0").unwrapped.config["step_ms"] / 1000

    single = gymnasium.make("real/DBS-v0", steps_per_episode=steps).unwrapped
    single.reset(seed=1)
    started, rust_before = time.perf_counter(), single.step_seconds
    for _ in range(steps):
        single.step(int(rng.integers(12)))
    single_wall = time.perf_counter() - started
    single_rust = single.step_seconds - rust_before

    envs = [gymnasium.make("real/DBS-v0", steps_per_episode=steps).unwrapped for _ in range(LANES)]
    for lane, env in enumerate(envs):
        env.reset(seed=lane)
    started = time.perf_counter()
    for _ in range(steps):
        for env in envs:
            env.step(int(rng.integers(12)))
    separate_wall = time.perf_counter() - started

    vector = gymnasium.make_vec("real/DBS-v0", num_envs=LANES, steps_per_episode=steps).unwrapped
    vector.reset(seed=0)
    started, rust_before = time.perf_counter(), vector.step_seconds
    for _ in range(steps):
        vector.step(rng.integers(12, size=LANES))
    vector_wall = time.perf_counter() - started
    vector_rust = vector.step_seconds - rust_before

    print(f"\nthroughput, {steps} control steps of {step_s * 1000:g} ms per env (random actions)")
    print(f"{'':<24} {'sim s / wall s':>14} {'ms / env-step':>13}")
    rows = [
        ("1 DbsEnv", steps, single_wall),
        (f"{LANES} DbsEnvs in turn", LANES * steps, separate_wall),
        (f"DbsVectorEnv, {LANES} lanes", LANES * steps, vector_wall),
    ]
    for name, env_steps, wall in rows:
        print(f"{name:<24} {env_steps * step_s / wall:>14.1f} {1000 * wall / env_steps:>13.2f}")
    print(f"vector env vs {LANES} single envs, per env-step: {separate_wall / vector_wall:.2f}x faster")
    for name, wall, rust, calls in [
        ("DbsEnv.step", single_wall, single_rust, steps),
        ("DbsVectorEnv.step", vector_wall, vector_rust, steps),
    ]:
        overhead = (wall - rust) / calls
        print(
            f"{name}: {1000 * wall / calls:.3f} ms a call, {1000 * rust / calls:.3f} ms of it in the "
            f"simulator; binding overhead {1e6 * overhead:.0f} us = {100 * overhead / (rust / calls):.2f}% "
            f"of the Rust step"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--steps", type=int, default=100, help="control steps per episode")
    args = parser.parse_args()
    run_policies(args.episodes, args.steps)
    throughput(args.steps)


if __name__ == "__main__":
    main()
