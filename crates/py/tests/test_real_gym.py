"""The `real_gym` package as a user relies on it: Gymnasium's checker, determinism, the
golden BGM fixtures, the vector env against single envs, config errors, episode ends."""

import csv
import json
import os
import subprocess
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import AutoresetMode

import real_gym
from real_gym import _core

REPO = Path(__file__).resolve().parents[3]
FIXTURES = REPO / "tests" / "fixtures" / "bgm"

#: Short episodes keep the DBS tests quick; the calibration does not depend on their length.
SHORT = {"steps_per_episode": 4}


def dbs(cache_dir, **config):
    return gymnasium.make("real/DBS-v0", cache_dir=cache_dir, **{**SHORT, **config})


def rollout(env, seed, actions):
    """Observations, rewards, flags and infos of one episode from reset(seed)."""
    observation, info = env.reset(seed=seed)
    trace = [(observation, 0.0, False, False, info)]
    for action in actions:
        trace.append(env.step(action))
    return trace


def assert_same_trace(a, b):
    assert len(a) == len(b)
    for (obs_a, *rest_a, info_a), (obs_b, *rest_b, info_b) in zip(a, b):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert rest_a == rest_b
        assert info_a.keys() == info_b.keys()
        np.testing.assert_array_equal(list(info_a.values()), list(info_b.values()))


def test_check_env_passes_for_dbs(cache_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # Raw P_beta has no upper bound, and the Box says so; the checker finds that odd.
        warnings.filterwarnings("ignore", message=".*maximum value is infinity")
        check_env(dbs(cache_dir).unwrapped)


def test_check_env_passes_for_quantised_dbs_without_warnings(cache_dir):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = dbs(cache_dir, observation_levels=9, observation_max=2.0)
        assert env.observation_space.high.tolist() == [2.0] * 8
        check_env(env.unwrapped)


def test_check_env_passes_for_nchain_without_warnings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gymnasium.make("real/NChain-v0", n=25).unwrapped)


def test_dbs_spaces_and_info(cache_dir):
    env = dbs(cache_dir, history_len=6)
    assert env.action_space == gymnasium.spaces.Discrete(12)
    assert env.observation_space.shape == (6,)
    assert env.observation_space.dtype == np.float32
    observation, info = env.reset(seed=3)
    assert observation.dtype == np.float32 and observation.shape == (6,)
    assert info["frequency_hz"] == 0.0
    _, _, _, _, info = env.step(8)
    assert info["frequency_hz"] == 135.0
    assert 0.0 <= info["ei"] <= 1.0
    assert info["beta"] == pytest.approx(info["beta_power"] / env.unwrapped.beta_reference)


def test_same_seed_same_episode_and_other_seeds_differ(cache_dir):
    actions = np.random.default_rng(5).integers(0, 12, size=SHORT["steps_per_episode"])
    first = rollout(dbs(cache_dir), 11, actions)
    again = rollout(dbs(cache_dir), 11, actions)
    assert_same_trace(first, again)
    other = rollout(dbs(cache_dir), 12, actions)
    assert not np.array_equal(first[-1][0], other[-1][0])


def test_reset_without_seed_continues_the_stream(cache_dir):
    env = dbs(cache_dir)
    env.reset(seed=4)
    second = env.reset()[1]["episode_seed"]
    fresh = dbs(cache_dir)
    fresh.reset(seed=4)
    assert fresh.reset()[1]["episode_seed"] == second
    assert env.reset(seed=4)[1]["episode_seed"] != second


def test_golden_fixture_error_indices():
    with open(FIXTURES / "expected_ei.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 8
    for row in rows:
        seed = row["seed"]
        report = real_gym.bgm.simulate(
            condition="pd" if row["pd"] == "1" else "healthy",
            dbs_hz=float(row["dbs_hz"]),
            init=FIXTURES / f"init_seed{seed}.csv",
            smc=FIXTURES / f"smc_seed{seed}.csv",
        )
        assert f"{report['ei']:.6f}" == row["ei"], row


def real_binary():
    """The `real` binary: `$REAL_BIN` (which must exist: CI sets it), else the workspace's
    release build if there is one."""
    if "REAL_BIN" in os.environ:
        return Path(os.environ["REAL_BIN"])
    path = REPO / "target" / "release" / "real"
    return path if path.is_file() else None


@pytest.mark.skipif(real_binary() is None, reason="no `real` binary (set REAL_BIN or build real-cli)")
def test_bgm_simulate_equals_real_bgm():
    args = ["bgm", "--condition", "pd", "--dbs-hz", "130", "--tmax-ms", "1000", "--seed", "1"]
    out = subprocess.run([str(real_binary()), *args], check=True, capture_output=True, text=True)
    expected = json.loads(out.stdout)
    report = real_gym.bgm.simulate(condition="pd", dbs_hz=130, tmax_ms=1000, seed=1)
    for key in ["ei", "beta_power", "sim_ms", "firing_rates_hz"]:
        assert report[key] == expected[key], key


def test_bgm_potentials_on_request():
    report = real_gym.bgm.simulate(condition="healthy", tmax_ms=50, seed=2, n_neurons=5)
    assert "potentials" not in report
    report = real_gym.bgm.simulate(condition="healthy", tmax_ms=50, seed=2, n_neurons=5, potentials=True)
    assert report["potentials"].shape == (501, 4, 5)
    assert report["time_ms"][-1] == pytest.approx(50.0)
    assert np.isfinite(report["potentials"]).all()


def test_make_vec_builds_one_batched_env_with_next_step_autoreset(cache_dir):
    envs = gymnasium.make_vec("real/DBS-v0", num_envs=16, cache_dir=cache_dir, **SHORT)
    assert isinstance(envs.unwrapped, real_gym.DbsVectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.observation_space.shape == (16, 8)
    assert envs.action_space == gymnasium.spaces.MultiDiscrete([12] * 16)
    observations, infos = envs.reset(seed=1)
    assert observations.shape == (16, 8) and infos["ei"].shape == (16,) and infos["_ei"].all()


def test_vector_lane_k_equals_a_single_env_with_its_seed_across_autoresets(cache_dir):
    lanes, steps = 3, 2 * SHORT["steps_per_episode"] + 3
    actions = np.random.default_rng(9).integers(0, 12, size=(steps, lanes))
    envs = real_gym.DbsVectorEnv(num_envs=lanes, cache_dir=cache_dir, **SHORT)
    observations, infos = envs.reset(seed=20)
    vector = [(observations, np.zeros(lanes), np.zeros(lanes, bool), np.zeros(lanes, bool), infos)]
    for t in range(steps):
        vector.append(envs.step(actions[t]))
    for lane in range(lanes):
        env = real_gym.DbsEnv(cache_dir=cache_dir, **SHORT)
        observation, info = env.reset(seed=20 + lane)
        single = [(observation, 0.0, False, False, info)]
        done = False
        for t in range(steps):
            if done:  # NEXT_STEP: the step after the end is the reset
                observation, info = env.reset()
                single.append((observation, 0.0, False, False, info))
                done = False
            else:
                single.append(env.step(actions[t, lane]))
                done = single[-1][2] or single[-1][3]
        for (obs, reward, term, trunc, info), (v_obs, v_reward, v_term, v_trunc, v_info) in zip(single, vector):
            np.testing.assert_array_equal(obs, v_obs[lane])
            assert (reward, term, trunc) == (v_reward[lane], v_term[lane], v_trunc[lane])
            for key, value in info.items():
                np.testing.assert_array_equal(value, v_info[key][lane])
        assert sum(s[3] for s in single) == 2  # two episodes ended in the window


def test_vector_reset_mask_resets_only_the_masked_lanes(cache_dir):
    envs = real_gym.DbsVectorEnv(num_envs=2, cache_dir=cache_dir, **SHORT)
    envs.reset(seed=[5, 6])
    before, *_ = envs.step([0, 0])
    after, _ = envs.reset(seed=[7, None], options={"reset_mask": np.array([True, False])})
    np.testing.assert_array_equal(after[1], before[1])
    single = real_gym.DbsEnv(cache_dir=cache_dir, **SHORT)
    np.testing.assert_array_equal(after[0], single.reset(seed=7)[0])


@pytest.mark.parametrize(
    "config, key",
    [
        ({"foo": 1}, "foo"),
        ({"step_ms": -100.0}, "step_ms"),
        ({"warmup_ms": 300.0}, "warmup_ms"),
        ({"history_len": 0}, "history_len"),
        ({"stimulation_cost": "high"}, "stimulation_cost"),
        ({"steps_per_episode": 2.5}, "steps_per_episode"),
        ({"beta_source": "lfp"}, "beta_source"),
        ({"condition": "mild"}, "condition"),
        ({"observation_levels": 1}, "observation_levels"),
    ],
)
def test_bad_dbs_keyword_raises_value_error_naming_the_key(cache_dir, config, key):
    with pytest.raises(ValueError, match=key):
        gymnasium.make("real/DBS-v0", cache_dir=cache_dir, **config)
    with pytest.raises(ValueError, match=key):
        gymnasium.make_vec("real/DBS-v0", num_envs=2, cache_dir=cache_dir, **config)


@pytest.mark.parametrize(
    "config, key",
    [({"n": 1}, "n"), ({"horizon": 0}, "horizon"), ({"length": 5}, "length"), ({"n": "25"}, "n")],
)
def test_bad_nchain_keyword_raises_value_error_naming_the_key(config, key):
    with pytest.raises(ValueError, match=f"`{key}`"):
        gymnasium.make("real/NChain-v0", **config)


def test_bad_num_envs_raises_value_error(cache_dir):
    with pytest.raises(ValueError, match="num_envs"):
        gymnasium.make_vec("real/DBS-v0", num_envs=0, cache_dir=cache_dir)


def test_every_key_of_the_dbs_configs_is_a_keyword(cache_dir):
    import tomllib

    keys = set()
    for path in (REPO / "configs" / "dbs").glob("*.toml"):
        keys |= set(tomllib.loads(path.read_text()).get("env", {})) - {"kind"}
    env = dbs(cache_dir)
    assert keys and keys <= set(env.unwrapped.config)


def test_step_after_the_episode_ended_raises_and_reset_recovers(cache_dir):
    env = dbs(cache_dir)
    env.reset(seed=1)
    for _ in range(SHORT["steps_per_episode"] - 1):
        assert not env.step(0)[3]
    assert env.step(0)[3]
    with pytest.raises(RuntimeError, match="finished episode"):
        env.step(0)
    env.reset()
    env.step(0)

    chain = gymnasium.make("real/NChain-v0", n=3, horizon=2)
    chain.reset()
    chain.step(1)
    assert chain.step(1)[3]
    with pytest.raises(RuntimeError, match="finished episode"):
        chain.step(1)


def test_an_action_out_of_range_raises_value_error(cache_dir):
    env = dbs(cache_dir)
    env.reset(seed=1)
    with pytest.raises(ValueError, match="out of range"):
        env.step(12)
    with pytest.raises(ValueError, match="out of range"):
        env.step(-1)


def test_nchain_episode_returns_the_optimum_going_right():
    env = gymnasium.make("real/NChain-v0", n=10)
    observation, _ = env.reset(seed=0)
    np.testing.assert_array_equal(observation, [1, 1] + [0] * 8)
    total, done = 0.0, False
    while not done:
        observation, reward, terminated, truncated, _ = env.step(1)
        total += reward
        done = terminated or truncated
    assert total == pytest.approx(10.0)


def test_the_calibration_is_cached_once_and_reused(cache_dir):
    env = dbs(cache_dir)
    config = env.unwrapped.config
    path = Path(_core.calibration_file(config, cache_dir))
    stamp = path.stat().st_mtime_ns
    assert json.loads(path.read_text())["beta_reference"] == env.unwrapped.beta_reference
    # C, the episode length and the history do not change the model: same file, not rewritten.
    dbs(cache_dir, stimulation_cost=0.17, history_len=3)
    assert path.stat().st_mtime_ns == stamp
    assert env.unwrapped.beta_reference == pytest.approx(1.775e-3, rel=1e-3)


def test_step_hz_runs_the_untreated_baseline_and_equals_the_action_at_its_frequency(cache_dir):
    by_action, by_hz = dbs(cache_dir), dbs(cache_dir)
    by_action.reset(seed=2)
    by_hz.reset(seed=2)
    assert_same_trace([by_action.step(8)], [by_hz.unwrapped.step_hz(135.0)])
    observation, reward, _, _, info = by_hz.unwrapped.step_hz(0.0)
    assert info["frequency_hz"] == 0.0
    assert reward == -info["beta"]  # no stimulation, no cost
    with pytest.raises(ValueError, match="DBS frequency"):
        by_hz.unwrapped.step_hz(-5.0)
