"""The project's statistics against independent implementations.

Every Fig. 1 table that `cargo xtask` wrote (the committed full profile's under
`results/tables/`, and the quick profile's under `results/quick/tables/` once CI has run it)
is recomputed from its per-protagonist table with SciPy, statsmodels and rliable: Fisher's
p-values, their Holm adjustment, the exact stratified test, the Cochran-Mantel-Haenszel
statistic, the sign test, the paired and Welch t intervals (to 1e-10), and the pooled
interquartile mean with its stratified-bootstrap interval (to rliable's Monte-Carlo error).

Run: python -m pytest tests/python (needs numpy, scipy, statsmodels, rliable; rliable 1.2
needs arch < 8, which needs pandas < 3).
"""

import csv
import math
import pathlib

import numpy as np
import pytest
from rliable import library as rly
from rliable import metrics
from scipy import stats
from statsmodels.stats.contingency_tables import StratifiedTable
from statsmodels.stats.multitest import multipletests

ROOT = pathlib.Path(__file__).resolve().parents[2]
TOLERANCE = 1e-10
# Relative tolerance under which two outcomes count as equally probable in an exact
# two-sided p-value (the project's and R's choice; it only absorbs rounding).
TIE = 1e-7


def experiments():
    """Every (summary table, per-protagonist table) pair that exists."""
    found = []
    for tables in [ROOT / "results" / "tables", ROOT / "results" / "quick" / "tables"]:
        for prefix in ["fig1", "fig1-p0.1"]:
            summary, seeds = tables / f"{prefix}.csv", tables / f"{prefix}-seeds.csv"
            if summary.is_file() and seeds.is_file():
                found.append(pytest.param(summary, seeds, id=f"{tables.parent.name}/{prefix}"))
    return found


def read(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def number(row, column):
    cell = row[column]
    return float(cell) if cell != "" else None


def cells(seeds_rows):
    """Per (algo, n): {'standard': [rows], 'real': [rows]}, rows in seed order."""
    out = {}
    for r in seeds_rows:
        key = (r["algo"], int(r["n"]))
        out.setdefault(key, {"standard": [], "real": []})[r["training"]].append(r)
    for arms in out.values():
        for rows in arms.values():
            rows.sort(key=lambda r: int(r["seed"]))
    return out


def solved(rows):
    known = [r for r in rows if r["solved"] != ""]
    return sum(int(r["solved"]) for r in known), len(known)


def table(arm, comparison):
    """A 2x2 table, the arm of interest in the first row."""
    (x1, n1), (x0, n0) = arm, comparison
    return [[x1, n1 - x1], [x0, n0 - x0]]


def exact_stratified(tables):
    """The exact conditional test of a common odds ratio of 1: each stratum's
    hypergeometric (scipy) convolved, two-sided over outcomes no more probable."""
    distribution, low, observed = np.array([1.0]), 0, 0
    for t in tables:
        (a, b), (c, d) = t
        n1, n0, successes = a + b, c + d, a + c
        if n1 == 0 or n0 == 0:
            continue
        support = np.arange(max(0, successes - n0), min(successes, n1) + 1)
        pmf = stats.hypergeom.pmf(support, n1 + n0, n1, successes)
        distribution = np.convolve(distribution, pmf)
        low += support[0]
        observed += a
    p_observed = distribution[observed - low]
    return min(1.0, distribution[distribution <= p_observed * (1 + TIE)].sum())


@pytest.mark.parametrize("summary_path,seeds_path", experiments())
def test_fig1_tables_match_scipy_statsmodels_and_rliable(summary_path, seeds_path):
    summary = read(summary_path)
    by_cell = cells(read(seeds_path))
    rows = [r for r in summary if r["algo"] != "pooled"]
    pooled = [r for r in summary if r["algo"] == "pooled"]
    assert len(pooled) == 1 and len(rows) == len(by_cell)
    tables, fisher = [], []
    for r in rows:
        arms = by_cell[(r["algo"], int(r["n"]))]
        t = table(solved(arms["real"]), solved(arms["standard"]))
        assert [t[0][0], t[1][0]] == [number(r, "real_solved"), number(r, "standard_solved")]
        p = stats.fisher_exact(t).pvalue
        assert abs(p - number(r, "p_value")) < TOLERANCE, r
        tables.append(t)
        fisher.append(p)

        # The attack's effect on each standard protagonist: sign test and paired t.
        a = np.array([float(x["unattacked"]) for x in arms["standard"]])
        b = np.array([float(x["attacked"]) for x in arms["standard"]])
        d = b - a
        downs, ups = int((d < 0).sum()), int((d > 0).sum())
        assert (downs, ups) == (number(r, "attack_drops"), number(r, "attack_rises"))
        sign = stats.binomtest(min(downs, ups), downs + ups, 0.5).pvalue if downs + ups else 1.0
        assert abs(sign - number(r, "attack_sign_p")) < TOLERANCE, r
        if len(d) >= 2 and d.std() > 0:
            ci = stats.ttest_1samp(d, 0.0).confidence_interval(0.95)
            assert abs(ci.low - number(r, "b_minus_a_low")) < TOLERANCE, r
            assert abs(ci.high - number(r, "b_minus_a_high")) < TOLERANCE, r
        c = np.array([float(x["attacked"]) for x in arms["real"]])
        if len(b) >= 2 and len(c) >= 2 and (b.std() > 0 or c.std() > 0):
            ci = stats.ttest_ind(c, b, equal_var=False).confidence_interval(0.95)
            assert abs(ci.low - number(r, "c_minus_b_low")) < TOLERANCE, r
            assert abs(ci.high - number(r, "c_minus_b_high")) < TOLERANCE, r

    holm = multipletests(fisher, method="holm")[1]
    for r, h in zip(rows, holm):
        assert abs(h - number(r, "holm_p_cells")) < TOLERANCE, r

    p = pooled[0]
    assert abs(exact_stratified(tables) - number(p, "p_value")) < TOLERANCE
    informative = [t for t in tables if 0 < t[0][0] + t[1][0] < sum(map(sum, t))]
    if informative:
        cmh = StratifiedTable(np.array(informative, dtype=float).transpose(1, 2, 0))
        result = cmh.test_null_odds(correction=False)
        assert abs(result.statistic - number(p, "cmh_statistic")) < TOLERANCE * max(1, result.statistic)
        assert abs(result.pvalue - number(p, "cmh_p")) < TOLERANCE

    # The pooled IQM of the attacked returns: every cell a task, its first k seeds.
    for arm, prefix in [("standard", "b"), ("real", "c")]:
        runs = [[float(x["attacked"]) for x in arms[arm]] for arms in by_cell.values() if arms[arm]]
        k = min(len(r) for r in runs)
        scores = np.array([r[:k] for r in runs]).T  # runs x tasks
        iqm = metrics.aggregate_iqm(scores)
        assert abs(iqm - number(p, f"{prefix}_iqm_mean")) < TOLERANCE
        point, interval = rly.get_interval_estimates(
            {"x": scores},
            lambda s: np.array([metrics.aggregate_iqm(s)]),
            reps=20000,
            random_state=np.random.RandomState(5),
        )
        spread = max(scores.std(), 1e-9)
        low, high = interval["x"][0][0], interval["x"][1][0]
        # Two bootstraps of 20 000 resamples: their 2.5% and 97.5% points differ by a small
        # part of the scores' spread (measured here under 2%; 5% allowed).
        assert abs(low - number(p, f"{prefix}_iqm_low")) < 0.05 * spread, (low, p)
        assert abs(high - number(p, f"{prefix}_iqm_high")) < 0.05 * spread, (high, p)


def test_the_exact_stratified_reference_is_fisher_for_one_table():
    t = [[8, 2], [1, 5]]
    assert math.isclose(exact_stratified([t]), stats.fisher_exact(t).pvalue, rel_tol=1e-12)


def robust_tables():
    """The CartPole robustness tables (`cargo xtask benchmark --robust`), where they exist."""
    tables = ROOT / "results" / "benchmarks"
    summary, seeds = tables / "robust.csv", tables / "robust-seeds.csv"
    if summary.is_file() and seeds.is_file():
        return [pytest.param(summary, seeds, id="benchmarks/robust")]
    return []


@pytest.mark.parametrize("summary_path,seeds_path", robust_tables())
def test_cartpole_robustness_table_matches_scipy(summary_path, seeds_path):
    seeds = read(seeds_path)
    arms = {row["training"]: row for row in read(summary_path)}
    values = {
        arm: {
            k: [float(r[k]) for r in seeds if r["training"] == arm]
            for k in ["none", "trained", "strongest"]
        }
        for arm in ["standard", "real"]
    }
    for arm, row in arms.items():
        for k, v in values[arm].items():
            ci = stats.ttest_1samp(v, 0.0).confidence_interval(0.95)
            assert int(row["seeds"]) == len(v)
            assert math.isclose(number(row, f"{k}_mean"), np.mean(v), abs_tol=TOLERANCE)
            assert math.isclose(number(row, f"{k}_low"), ci.low, abs_tol=1e-8)
            assert math.isclose(number(row, f"{k}_high"), ci.high, abs_tol=1e-8)
    # REAL - standard under the strongest attacker, Welch's t.
    real, standard = values["real"]["strongest"], values["standard"]["strongest"]
    test = stats.ttest_ind(real, standard, equal_var=False)
    ci = test.confidence_interval(0.95)
    row = arms["real"]
    assert math.isclose(number(row, "welch_diff"), np.mean(real) - np.mean(standard), abs_tol=1e-9)
    assert math.isclose(number(row, "welch_low"), ci.low, abs_tol=1e-8)
    assert math.isclose(number(row, "welch_high"), ci.high, abs_tol=1e-8)
    assert math.isclose(number(row, "welch_p"), test.pvalue, rel_tol=1e-8, abs_tol=1e-12)
