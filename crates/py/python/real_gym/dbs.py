"""The closed-loop DBS gym (paper section 3.2) as a Gymnasium `Env` and `VectorEnv`.

Every 100 ms control step the agent picks a stimulation frequency, action `a` meaning
`15 (a + 1)` Hz (Discrete(12): 15-180 Hz), and sees the last `history_len` normalised GPi
beta powers (a float32 Box); the reward is `-P_beta - C i` for stimulation at `15 i` Hz.
Episodes are `steps_per_episode` steps after an unseen untreated warm-up; the last step is a
truncation. Every `[env]` key of the `real` command's DBS configs is a keyword argument
(`configs/dbs/*.toml`; `kind` excepted), checked by the Rust config's own validation: a bad
key or value is a `ValueError` that names it.

P_beta is normalised by a reference computed once per model configuration: 16 untreated
episodes of 6 simulated seconds (warm-up included) run as one batch, about 4.5 s of CPU time
(the first `make` of a new configuration waits for it; see the README). It is cached in `cache_dir` (default `default_cache_dir()`), one
small JSON file per configuration, named by the hash of every parameter it depends on, with
that key inside, checked on read; the `real` command keeps the same files in
`results/cache/`. Only the model and read-out keys matter (not C, the episode length or the
history), so changing those reuses the cached value.
"""

from __future__ import annotations

import logging
import operator
import os
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from . import _core

logger = logging.getLogger(__name__)

#: The environment variable that overrides the default cache folder.
CACHE_DIR_VARIABLE = "REAL_GYM_CACHE_DIR"


def default_cache_dir() -> Path:
    """Where P_beta references are cached unless `cache_dir` says otherwise:
    `$REAL_GYM_CACHE_DIR`, else `$XDG_CACHE_HOME/real_gym`, else `~/.cache/real_gym`."""
    if os.environ.get(CACHE_DIR_VARIABLE):
        return Path(os.environ[CACHE_DIR_VARIABLE])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "real_gym"


def beta_reference(config: dict[str, Any], cache_dir: str | os.PathLike | None = None) -> float:
    """The P_beta reference of the DBS config `config` (keyword arguments as the envs take
    them), read from `cache_dir`, or computed (see the module documentation) and cached."""
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    value = _core.cached_beta_reference(config, cache_dir)
    if value is None:
        logger.info(
            "calibrating P_beta into %s (once per model configuration)",
            _core.calibration_file(config, cache_dir),
        )
        value = _core.calibrate_beta_reference(config, cache_dir)
    return value


def _observation_space(config: dict[str, Any]) -> spaces.Box:
    """The P_beta history: non-negative, and at most `observation_max` when quantised."""
    quantised = config["observation_levels"] is not None
    high = config["observation_max"] if quantised else np.inf
    return spaces.Box(low=0.0, high=high, shape=(config["history_len"],), dtype=np.float32)


def _lanes(num_envs: int, cache_dir, config: dict[str, Any]) -> _core.DbsLanes:
    return _core.DbsLanes(config, beta_reference(config, cache_dir), num_envs)


def _single_info(infos: dict[str, np.ndarray]) -> dict[str, Any]:
    return {key: values[0].item() for key, values in infos.items()}


class DbsEnv(gymnasium.Env):
    """One DBS network. `reset(seed=s)` starts the stream of episodes `s` (each episode a
    fresh network drawn from (s, episode index)); `reset()` takes the stream's next episode,
    and a first `reset()` without a seed draws the stream from `np_random`, as Gymnasium
    does. `info` after reset and step: `ei` (the Error Index over the last `ei_window_ms`,
    NaN if no SMC pulse fell in it), `frequency_hz` (the stimulation in force during the
    step, 0 after a reset), `beta` (the observed normalised P_beta), `beta_power` (raw),
    `time_ms`, `episode_seed`. A step after the episode ended raises `RuntimeError`."""

    metadata = {"render_modes": []}

    def __init__(self, cache_dir: str | os.PathLike | None = None, **config: Any):
        self._lanes = _lanes(1, cache_dir, config)
        #: The resolved config, every key.
        self.config = self._lanes.config
        self.observation_space = _observation_space(self.config)
        self.action_space = spaces.Discrete(_core.N_FREQUENCIES)
        self._stream_seeded = False

    @property
    def beta_reference(self) -> float:
        """The P_beta that normalises observation and reward, in the source's units."""
        return self._lanes.beta_reference

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is None and not self._stream_seeded:
            seed = int(self.np_random.integers(2**63))
        self._stream_seeded = True
        self._lanes.reset([(0, seed)])
        return self._lanes.observations()[0], _single_info(self._lanes.infos())

    def step(self, action):
        actions = np.array([operator.index(action)], dtype=np.int64)
        return self._outcome(*self._lanes.step(actions))

    def step_hz(self, frequency_hz: float):
        """`step` at any frequency from 0 Hz (no stimulation) to 3333 Hz (where the 0.3 ms
        pulses would touch): the untreated and open-loop baselines, outside the action
        space. The cost is `C f / 15 Hz`."""
        return self._outcome(*self._lanes.step_hz(np.array([frequency_hz], dtype=np.float64)))

    @property
    def step_seconds(self) -> float:
        """Wall time spent simulating in Rust by `step` and `step_hz` so far, seconds: the
        steps' cost without the binding."""
        return self._lanes.step_seconds

    def _outcome(self, rewards, terminated, truncated):
        return (
            self._lanes.observations()[0],
            float(rewards[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            _single_info(self._lanes.infos()),
        )


class DbsVectorEnv(gymnasium.vector.VectorEnv):
    """`num_envs` DBS networks simulated as one batch (one `DbsVecEnv` in Rust, not Python
    copies); lane `k` computes exactly what a `DbsEnv` computes with lane `k`'s seeds and
    actions. `reset(seed=s)` seeds lane `k` with `s + k` (a list gives one seed per lane);
    `options={"reset_mask": mask}` resets only the masked lanes.

    Autoreset is Gymnasium 1.x's default, `AutoresetMode.NEXT_STEP`: the step that ends a
    lane's episode returns its last observation; on the next step that lane ignores its
    action, starts its stream's next episode and returns the first observation with reward 0
    and both flags false. Infos are arrays per key (as `DbsEnv`'s), each with its `_key`
    mask (all true: every lane reports every key)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self, num_envs: int = 1, cache_dir: str | os.PathLike | None = None, **config: Any
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"invalid value for `num_envs`: must be an integer >= 1, got {num_envs!r}")
        self._lanes = _lanes(num_envs, cache_dir, config)
        self.config = self._lanes.config
        self.num_envs = num_envs
        self.single_observation_space = _observation_space(self.config)
        self.single_action_space = spaces.Discrete(_core.N_FREQUENCIES)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.render_mode = None
        self._autoreset = np.zeros(num_envs, dtype=np.bool_)
        self._stream_seeded = np.zeros(num_envs, dtype=np.bool_)

    @property
    def beta_reference(self) -> float:
        """See `DbsEnv.beta_reference`."""
        return self._lanes.beta_reference

    @property
    def step_seconds(self) -> float:
        """See `DbsEnv.step_seconds`."""
        return self._lanes.step_seconds

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict[str, Any] | None = None):
        # np_random (which seeds the lanes reset without a seed for the first time) takes
        # an int seed; a list seeds the lanes themselves.
        super().reset(seed=seed if isinstance(seed, int) else None)
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + lane for lane in range(self.num_envs)]
        else:
            seeds = list(seed)
            if len(seeds) != self.num_envs:
                raise ValueError(
                    f"invalid value for `seed`: {len(seeds)} seeds for {self.num_envs} lanes"
                )
        mask = np.ones(self.num_envs, dtype=np.bool_)
        if options and "reset_mask" in options:
            mask = np.asarray(options["reset_mask"])
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_:
                raise ValueError(
                    f"invalid value for `reset_mask`: a bool array of shape ({self.num_envs},) "
                    f"is needed, got {mask.dtype} of shape {mask.shape}"
                )
        resets = []
        for lane in np.flatnonzero(mask):
            lane_seed = seeds[lane]
            if lane_seed is None and not self._stream_seeded[lane]:
                lane_seed = int(self.np_random.integers(2**63))
            resets.append((int(lane), lane_seed))
        self._stream_seeded[mask] = True
        self._lanes.reset(resets)
        self._autoreset[mask] = False
        return self._lanes.observations(), self._infos()

    def step(self, actions):
        actions = np.asarray(actions, dtype=np.int64).reshape(self.num_envs)
        autoreset = self._autoreset
        if autoreset.any():
            self._lanes.reset([(int(lane), None) for lane in np.flatnonzero(autoreset)])
        rewards, terminated, truncated = self._lanes.step(actions, ~autoreset)
        self._autoreset = terminated | truncated
        return self._lanes.observations(), rewards, terminated, truncated, self._infos()

    def _infos(self) -> dict[str, np.ndarray]:
        infos = self._lanes.infos()
        masks = {f"_{key}": np.ones(self.num_envs, dtype=np.bool_) for key in infos}
        return {**infos, **masks}
