"""The basal-ganglia model (So, Kent & Grill 2012) as `real bgm` runs it: one open-loop run,
its Error Index, GPi beta power and firing rates."""

from __future__ import annotations

import os
from typing import Any

from . import _core


def simulate(
    condition: str = "pd",
    dbs_hz: float = 0.0,
    tmax_ms: float = 1000.0,
    seed: int | None = None,
    n_neurons: int = 10,
    init: str | os.PathLike | None = None,
    smc: str | os.PathLike | None = None,
    potentials: bool = False,
    trace_every_ms: float = 0.1,
) -> dict[str, Any]:
    """Runs the Parkinsonian (`"pd"`) or `"healthy"` model for `tmax_ms` with open-loop DBS
    at `dbs_hz` (0: none) on the STN, from the initial state and SMC pulses drawn from `seed`
    (default 1) for `n_neurons` per nucleus, or loaded from the CSV files `init` and `smc`
    (the fixtures' format, as `real bgm --init --smc`). Equal to `real bgm` on the same
    inputs. Returns a dict:

    - `ei`: the Error Index over [200 ms, end] (None if no SMC pulse falls in it);
    - `beta_power`: raw GPi beta-band power over [200 ms, end), (spikes/ms)^2 (None if that
      is shorter than 100 ms);
    - `sim_ms`: the simulated time;
    - `firing_rates_hz`: the mean rate of each nucleus, `{"th", "stn", "gpe", "gpi"}`;
    - with `potentials=True`, every membrane potential every `trace_every_ms` (0.1, as
      `real bgm --trace` writes them): `time_ms` (rows,) and `potentials`, a float64 array
      (rows, 4, n_neurons), nuclei in the order th, stn, gpe, gpi, mV.
    """
    return _core.bgm_simulate(
        condition,
        dbs_hz,
        tmax_ms,
        seed,
        n_neurons,
        init,
        smc,
        trace_every_ms if potentials else None,
    )
