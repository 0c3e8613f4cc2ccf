"""The DBS tables of Fig. 3 recomputed with NumPy and SciPy.

`tables/fig3.csv` and `tables/dbs-c.csv` give, per controller and test, each training seed's
value (its mean over its test networks) and the mean, standard error and Student's t 95%
interval over those seeds; `tables/fig3-seeds.csv` gives the same seed values a row each.
Every statistic is recomputed here from the seed values its row lists, and those values are
checked against the per-seed table: the committed full profile's tables, and the quick
profile's under `results/quick/tables/` once CI has run it.
"""

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = [ROOT / "results" / "tables", ROOT / "results" / "quick" / "tables"]
STATISTICS = ("_mean", "_se", "_ci95_low", "_ci95_high")
# The metrics of a time-line test, as fig3-seeds.csv names its columns.
METRICS = ("ei", "hz", "beta", "reward", "regret", "regret_130")
KEY = ("stimulation", "training", "stimulation_cost", "test")


def read(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        return reader.fieldnames, list(reader)


def tables(name):
    found = [
        pytest.param(folder / name, id=f"{folder.parent.name}/{name}")
        for folder in FOLDERS
        if (folder / name).is_file()
    ]
    return found or [pytest.param(None, marks=pytest.mark.skip(reason=f"no {name}"))]


def prefixes(header):
    """The quantities a row gives over seeds: those with all four statistics."""
    return [
        c[: -len("_mean")]
        for c in header
        if c.endswith("_mean") and all(c[: -len("_mean")] + s in header for s in STATISTICS)
    ]


def seed_values(row, header, prefix):
    """The seed values of `prefix` in `row`, by seed."""
    tag = prefix + "_seed_"
    return {
        int(c[len(tag) :]): float(row[c])
        for c in header
        if c.startswith(tag) and c[len(tag) :].isdigit() and row[c] != ""
    }


def close(a, b):
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)


@pytest.mark.parametrize("path", tables("fig3.csv") + tables("dbs-c.csv"))
def test_every_statistic_over_seeds_matches_scipy(path):
    header, rows = read(path)
    checked = 0
    for row in rows:
        n = int(row["n_seeds"])
        if n == 0:
            # An untrained baseline: its statistics are over test networks, not seeds.
            continue
        for prefix in prefixes(header):
            if row[prefix + "_mean"] == "":
                continue
            values = seed_values(row, header, prefix)
            assert len(values) == n, (path.name, row, prefix)
            x = np.array(list(values.values()))
            mean = float(np.mean(x))
            assert close(float(row[prefix + "_mean"]), mean), (prefix, row)
            if n < 2:
                continue
            se = float(np.std(x, ddof=1) / math.sqrt(n))
            assert close(float(row[prefix + "_se"]), se), (prefix, row)
            low, high = (mean, mean)
            if se > 0.0:
                low, high = stats.t.interval(0.95, n - 1, loc=mean, scale=se)
            assert close(float(row[prefix + "_ci95_low"]), low), (prefix, row)
            assert close(float(row[prefix + "_ci95_high"]), high), (prefix, row)
            checked += 1
    assert checked > 0, f"{path} holds no statistic over seeds"


@pytest.mark.parametrize("path", tables("fig3-seeds.csv"))
def test_the_per_seed_table_holds_the_seed_values_of_fig3(path):
    _, seeds = read(path)
    header, rows = read(path.parent / "fig3.csv")
    by_key = {tuple(r[k] for k in KEY): r for r in rows}
    for seed_row in seeds:
        row = by_key[tuple(seed_row[k] for k in KEY)]
        seed = int(seed_row["seed"])
        for metric in METRICS:
            if seed_row[metric] == "":
                continue
            value = seed_values(row, header, metric).get(seed)
            assert value is not None, (metric, seed_row)
            assert close(value, float(seed_row[metric])), (metric, seed_row)
    # Every trained controller of fig3.csv has a row per seed here.
    for key, row in by_key.items():
        n = int(row["n_seeds"])
        listed = [s for s in seeds if tuple(s[k] for k in KEY) == key]
        assert len(listed) == n, (key, n, len(listed))
