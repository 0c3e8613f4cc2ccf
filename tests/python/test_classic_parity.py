"""Step parity of `real`'s classic control environments with the `gymnasium` package.

For each of CartPole-v1, Acrobot-v1 and MountainCar-v0, `real classic-trace` writes 10,000
steps over many episodes (random actions, and for Acrobot and MountainCar every other episode
mostly pushing along the velocity, so that their goals are reached too) with the exact f64
state before every step.
Gymnasium replays each step from that state (`env.unwrapped.state` set before the step; its
own reset draws come from NumPy's PCG64 and cannot match) and must return the same next
observation (as float32), reward, terminated and truncated; its `TimeLimit` counts the steps
of each episode from the reset that begins it.

Observations are compared bit for bit. The one allowed difference is 1 ulp of float32 on a
step where NumPy's `sin` or `cos` of that step's angles differs from the C library's (which
Rust calls): NumPy may evaluate them with its own SIMD code, whose last bit can differ.
MountainCar calls `math.cos`, the C library's, so it must match exactly everywhere.

Run: REAL_BIN=target/release/real python -m pytest tests/python (needs gymnasium, numpy).
"""

import csv
import math
import os
import pathlib
import subprocess

import gymnasium
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
STEPS = 10_000
ENVS = [
    # (real's name, Gymnasium's id, the angles NumPy takes sin/cos of, from the state)
    ("cartpole", "CartPole-v1", lambda s: [s[2]]),
    ("acrobot", "Acrobot-v1", None),
    ("mountaincar", "MountainCar-v0", lambda s: []),
]


def real_bin():
    path = pathlib.Path(os.environ.get("REAL_BIN", ROOT / "target" / "release" / "real"))
    if not path.is_file():
        pytest.fail(f"no `real` binary at {path}: build it (cargo build --release) or set REAL_BIN")
    return path


def trace(name, tmp_path):
    out = tmp_path / f"{name}.csv"
    subprocess.run(
        [str(real_bin()), "classic-trace", "--env", name, "--steps", str(STEPS), "--seed", "1",
         "--out", str(out)],
        check=True,
    )
    with open(out, newline="") as f:
        return list(csv.DictReader(f))


def numpy_trig_differs(values):
    """Whether NumPy's sin or cos of any of `values` differs from the C library's."""
    return any(
        np.sin(np.float64(v)) != math.sin(v) or np.cos(np.float64(v)) != math.cos(v)
        for v in values
    )


def acrobot_angles(state, action):
    """Every angle Acrobot takes sin/cos of in one step: the RK4 stages' and the result's."""
    env = gymnasium.make("Acrobot-v1").unwrapped
    angles = []
    torque = env.AVAIL_TORQUE[action]

    def derivs(s):
        angles.extend([s[1], s[0] + s[1] - math.pi / 2.0, s[0] - math.pi / 2])
        return env._dsdt(s)

    from gymnasium.envs.classic_control.acrobot import rk4, wrap

    ns = rk4(derivs, np.append(np.array(state), torque), [0, env.dt])
    angles.extend([wrap(ns[0], -math.pi, math.pi), wrap(ns[1], -math.pi, math.pi)])
    t0, t1 = angles[-2], angles[-1]
    angles.append(t0 + t1)
    return angles


def ulps(a, b):
    """Distance in float32 ulps (same sign assumed near equality)."""
    ia = np.array([a], dtype=np.float32).view(np.int32)[0]
    ib = np.array([b], dtype=np.float32).view(np.int32)[0]
    return abs(int(ia) - int(ib))


@pytest.mark.parametrize("name,gym_id,trig_of", ENVS, ids=[e[0] for e in ENVS])
def test_every_step_matches_gymnasium_from_the_same_state(name, gym_id, trig_of, tmp_path):
    rows = trace(name, tmp_path)
    assert len(rows) == STEPS
    env = gymnasium.make(gym_id)
    n_state = sum(1 for k in rows[0] if k.startswith("state"))
    n_obs = sum(1 for k in rows[0] if k.startswith("obs"))
    episodes, off_by_one_ulp, ends = 0, 0, {"terminated": 0, "truncated": 0}
    for i, row in enumerate(rows):
        if row["step"] == "0":
            env.reset(seed=i)
            episodes += 1
        state = [float(row[f"state{k}"]) for k in range(n_state)]
        action = int(row["action"])
        env.unwrapped.state = np.array(state, dtype=np.float64)
        obs, reward, terminated, truncated, _ = env.step(action)
        where = f"{name} row {i} (episode {row['episode']}, step {row['step']})"
        assert obs.dtype == np.float32, where
        assert reward == float(row["reward"]), where
        assert terminated == (row["terminated"] == "true"), where
        assert truncated == (row["truncated"] == "true"), where
        ends["terminated"] += terminated
        ends["truncated"] += truncated
        ours = np.array([float(row[f"obs{k}"]) for k in range(n_obs)], dtype=np.float32)
        if np.array_equal(ours.view(np.int32), obs.view(np.int32)):
            continue
        angles = acrobot_angles(state, action) if name == "acrobot" else trig_of(state)
        assert numpy_trig_differs(angles), f"{where}: {ours} != {obs} with the same sin/cos"
        assert all(ulps(a, b) <= 1 for a, b in zip(ours, obs)), f"{where}: {ours} != {obs}"
        off_by_one_ulp += 1
    # Many episodes, ending both ways: the pole falls or the goal is reached
    # (terminated), and the time limit cuts (truncated; CartPole's random episodes fall first).
    assert episodes >= 20, episodes
    assert ends["terminated"] >= 5, ends
    assert name == "cartpole" or ends["truncated"] >= 5, ends
    print(f"{name}: {STEPS} steps, {episodes} episodes, {ends}, {off_by_one_ulp} steps 1 ulp off")
