"""N-Chain (Osband et al. 2016) as a Gymnasium `Env`, as the `real` command's
`[env] kind = "nchain"` runs it: states 0..n-1, start in state 1; action 1 moves right, 0
left; reward 1 for pushing right at the right end, 0.001 for pushing left at the left end;
the observation is the thermometer code of the state (`obs[i] = 1` for `i <= state`); the
episode is truncated after `horizon` steps (default n + 8, where the optimal return is
exactly 10). Deterministic: the seed changes nothing."""

from __future__ import annotations

import operator
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _core


class NChainEnv(gymnasium.Env):
    """The chain of `n` states (the keyword arguments are the `[env]` keys, `n` and
    `horizon`; a bad one is a `ValueError` naming it). A step after the episode ended raises
    `RuntimeError`."""

    metadata = {"render_modes": []}

    def __init__(self, n: int = 25, **config: Any):
        self._env = _core.NChainEnv({"n": n, **config})
        self.observation_space = spaces.Box(0.0, 1.0, shape=(self._env.n,), dtype=np.float32)
        self.action_space = spaces.Discrete(2)

    @property
    def horizon(self) -> int:
        """The episode length in steps."""
        return self._env.horizon

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        return self._env.reset(), {}

    def step(self, action):
        observation, reward, terminated, truncated = self._env.step(operator.index(action))
        return observation, reward, terminated, truncated, {}
