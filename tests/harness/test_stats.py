"""The statistics (harness/stats.py), against scipy and statsmodels: rank-sum tests, Holm,
Friedman, Iman-Davenport, ties at the target, the leaderboard.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import friedmanchisquare

from harness import stats


def test_pairwise_statistics_against_scipy_and_statsmodels():
    from scipy.stats import mannwhitneyu
    from statsmodels.stats.multitest import multipletests

    rng = np.random.default_rng(0)
    rows = []
    for problem, shift in (("P1", 5.0), ("P2", 0.0), ("P3", -5.0)):
        for method, offset in (("ref", 0.0), ("m", shift)):
            for run, value in enumerate(rng.normal(10 + offset, 1.0, 10)):
                rows.append({"problem": problem, "method": method, "run": run, "best": value})
    frame = pd.DataFrame(rows)
    table = stats.pairwise(frame, "ref").set_index("problem")
    assert table.loc["P1", "mark"] == "-" and table.loc["P1", "a12"] < 0.1
    assert table.loc["P3", "mark"] == "+" and table.loc["P3", "a12"] > 0.9
    assert table.loc["P2", "mark"] == "="
    tests = [mannwhitneyu(frame[(frame.problem == p) & (frame.method == "m")]["best"],
                          frame[(frame.problem == p) & (frame.method == "ref")]["best"])
             for p in ("P1", "P2", "P3")]
    raw = [t.pvalue for t in tests]
    assert np.allclose(table["p_value"], raw)
    assert table["statistic"].tolist() == [t.statistic for t in tests]  # U, method vs reference
    assert np.allclose(table["p_holm"], multipletests(raw, method="holm")[1])
    wtl = stats.win_tie_loss(table.reset_index())
    assert wtl.iloc[0][["wins", "ties", "losses"]].tolist() == [1, 1, 1]


@pytest.mark.parametrize("runs", [2, 3, 4, 6])
def test_no_samples_of_these_sizes_go_below_the_smallest_attainable_holm_p(runs):
    def pairs_of(method, reference):  # three problems with the same samples: Holm's factor 3
        rows = [{"problem": p, "method": m, "run": r, "best": v}
                for p in ("P1", "P2", "P3")
                for m, values in (("ref", reference), ("m", method))
                for r, v in enumerate(values)]
        return stats.pairwise(pd.DataFrame(rows), "ref")

    floor = stats.smallest_holm_p(pairs_of(np.arange(runs) + 0.5, np.arange(runs)))
    # attained, by samples wholly apart (with ties for the smaller sizes: 2 runs, 0.58 < 1)
    apart = min(pairs_of(np.arange(runs) + runs, np.arange(runs))["p_holm"].min(),
                pairs_of(np.ones(runs), np.zeros(runs))["p_holm"].min())
    assert floor == pytest.approx(apart)
    # and no samples of these sizes go lower: a few values (ties) or distinct ones
    rng = np.random.default_rng(runs)
    for _ in range(100):
        levels = int(rng.integers(2, 8))
        a, b = rng.integers(0, levels, (2, runs)).astype(float)
        if rng.random() < 0.5:
            a, b = a + rng.random(runs), b + rng.random(runs)
        assert pairs_of(a, b)["p_holm"].min() >= floor * (1 - 1e-12)
    if floor < stats.ALPHA:  # and then some samples are marked
        assert (pairs_of(np.ones(runs), np.zeros(runs))["mark"] == "-").all()


def test_batched_rank_sum_tests_equal_one_scipy_call_per_pair():
    from scipy.stats import mannwhitneyu

    rng = np.random.default_rng(5)
    samples = []
    for n, m in ((2, 2), (3, 5), (5, 3), (8, 8), (9, 12), (30, 30), (1, 4), (4, 1)):
        for kind in ("distinct", "ties", "identical", "inf"):
            x, y = rng.normal(size=n), rng.normal(0.5, 1.0, size=m)
            if kind == "ties":
                x, y = np.round(x), np.round(y)
            elif kind == "identical":
                x, y = np.full(n, 2.0), np.full(m, 2.0)
            elif kind == "inf":
                x[0] = np.inf
            samples.append((x, y))
    p_values, a12, u = stats.rank_sum_tests(samples)
    for (x, y), p, a, statistic in zip(samples, p_values, a12, u):
        if len(x) < 2 or len(y) < 2:
            assert np.isnan(p) and np.isnan(a) and np.isnan(statistic)
            continue
        assert statistic == mannwhitneyu(x, y, alternative="two-sided").statistic
        expected = 1.0 if np.all(x == x[0]) and np.all(y == x[0]) else \
            mannwhitneyu(x, y, alternative="two-sided").pvalue
        assert p == expected  # exactly: scipy's method choice is made per pair
        assert a == stats.vargha_delaney(x, y)


def test_identical_samples_tie_and_the_friedman_ranks_are_averaged():
    frame = pd.DataFrame([{"problem": p, "method": m, "run": r, "best": v}
                          for p in ("a", "b", "c") for r in range(4)
                          for m, v in (("x", 0.0), ("y", 0.0), ("z", 1.0))])
    pairs = stats.pairwise(frame, "x")
    assert pairs.loc[pairs["method"] == "y", "p_value"].tolist() == [1.0, 1.0, 1.0]
    fried = stats.friedman(frame, ["x", "y", "z"])
    assert fried["ranks"].to_dict() == {"x": 1.5, "y": 1.5, "z": 3.0}
    assert fried["posthoc"].shape == (3, 3)
    expected = friedmanchisquare([0.0] * 3, [0.0] * 3, [1.0] * 3)
    assert fried["p_value"] == pytest.approx(expected.pvalue)


def test_friedman_on_a_consistent_strict_order_is_significant():
    """The same strict order on every problem is the strongest evidence, not 'no difference'."""
    frame = pd.DataFrame([{"problem": p, "method": m, "run": 0, "best": v}
                          for p in ("a", "b", "c", "d")
                          for m, v in (("x", 1.0), ("y", 2.0), ("z", 3.0))])
    fried = stats.friedman(frame, ["x", "y", "z"])
    expected = friedmanchisquare([1.0] * 4, [2.0] * 4, [3.0] * 4)
    assert fried["statistic"] == pytest.approx(expected.statistic)
    assert fried["p_value"] == pytest.approx(expected.pvalue) and fried["p_value"] < 0.05
    frame["best"] = 0.0  # all tied: no evidence
    assert stats.friedman(frame, ["x", "y", "z"])["p_value"] == 1.0


def _solved_runs(values_a, values_b, target=1e-8):
    """Problem P (optimum 0, success target ``target``) and Q (optimum unknown)."""
    return pd.DataFrame([{"problem": p, "method": m, "run": r, "best": v, "target": t,
                          "f_opt": f_opt, "status": "ok", "evaluations": 10, "budget": 10,
                          "evals_to_target": 5}
                         for p, f_opt, t in (("P", 0.0, target), ("Q", math.nan, math.nan))
                         for m, values in (("ref", values_a), ("m", values_b))
                         for r, v in enumerate(values)])


def test_runs_within_1e_8_of_the_optimum_tie_in_the_marks_and_ranks_unless_the_study_says_not():
    # every run of both methods reached P's optimum (1e-150 against 1e-130: round-off)
    runs = _solved_runs(1e-150 * np.arange(1, 9), 1e-130 * np.arange(1, 9))
    values = stats.compared_values(runs)
    solved = values["problem"] == "P"
    assert (values.loc[solved, "ranked"] == 1e-8).all()
    np.testing.assert_array_equal(values["value"], runs["best"])  # the summary's, as they are
    np.testing.assert_array_equal(values.loc[~solved, "ranked"], runs.loc[~solved, "best"])
    pairs = stats.pairwise(values, "ref").set_index("problem")
    assert pairs.loc["P", "mark"] == "=" and pairs.loc["P", "a12"] == 0.5
    assert pairs.loc["Q", "mark"] == "-"  # without a target the same values still differ
    assert stats.mean_matrix(values, ["ref", "m"]).loc["P"].tolist() == [1e-8, 1e-8]
    summary = stats.summary(values, runs).set_index(["problem", "method"])
    assert summary.loc[("P", "m"), "mean"] == np.mean(1e-130 * np.arange(1, 9))

    exact = stats.pairwise(stats.compared_values(runs, ties_at_target=False), "ref")
    assert exact.set_index("problem").loc["P", "mark"] == "-"
    # a run above it is compared as it is: one method solving, the other not
    runs.loc[(runs["problem"] == "P") & (runs["method"] == "m"), "best"] = 1e-3
    assert stats.pairwise(runs, "ref").set_index("problem").loc["P", "mark"] == "-"
    # a study's own success target decides success only, not ties: 1e-3 against 1e-150 differ
    wide = _solved_runs(1e-150 * np.arange(1, 9), 1e-3 * np.arange(1, 9), target=100.0)
    assert stats.pairwise(wide, "ref").set_index("problem").loc["P", "mark"] == "-"


def test_a_learned_policy_below_the_best_constant_is_not_tied_at_it():
    # P's f_opt stands for J*, the best constant's J: the tuner "ref" reaches it in every run,
    # the policy "m" goes below it in every run
    runs = _solved_runs(np.full(8, 1e-9), -0.05 * np.arange(1, 9))
    tied = stats.pairwise(stats.compared_values(runs), "ref").set_index("problem")
    assert tied.loc["P", "mark"] == "="  # floored at the optimum, as the tuners' values are
    values = stats.compared_values(runs, untied={"m"})
    policy = (values["problem"] == "P") & (values["method"] == "m")
    np.testing.assert_array_equal(values.loc[policy, "ranked"], runs.loc[policy, "best"])
    assert (values.loc[(values["problem"] == "P") & ~policy, "ranked"] == 1e-8).all()
    assert stats.pairwise(values, "ref").set_index("problem").loc["P", "mark"] == "+"


def test_the_rl_admittance_methods_are_the_registrys_policy_methods():
    from harness import methods

    names = ["ppo-admittance", "sac-admittance", "pso", "ppo", "cmaes", "mine", "no.such:Thing"]
    variants = {"mine": {"method": "ppo-admittance", "tuner_share": 0.3}}
    assert methods.policy_methods(names, variants) == {"ppo-admittance", "sac-admittance", "mine"}


def test_iman_davenport_from_friedmans_chi2():
    from scipy.stats import f as f_dist

    frame = pd.DataFrame([{"problem": p, "method": m, "run": 0, "best": v}
                          for p, order in (("a", "xyz"), ("b", "xyz"), ("c", "yxz"), ("d", "xzy"))
                          for v, m in enumerate(order)])
    fried = stats.friedman(frame, ["x", "y", "z"])
    n, k, chi2 = 4, 3, fried["statistic"]
    statistic = (n - 1) * chi2 / (n * (k - 1) - chi2)  # Demšar 2006, eq. of sec. 3.2.2
    assert fried["iman_davenport"] == pytest.approx(statistic)
    assert fried["iman_davenport_p"] == pytest.approx(f_dist.sf(statistic, 2, 6))
    assert fried["iman_davenport_p"] < fried["p_value"]  # less conservative than χ²
    assert stats.iman_davenport(0.0, 4, 3) == (0.0, 1.0)
    assert stats.iman_davenport(8.0, 4, 3) == (math.inf, 0.0)  # every problem alike


def test_the_leaderboard_shares_positions_between_equal_ranks():
    frame = pd.DataFrame([{"problem": p, "method": m, "run": 0, "best": v}
                          for p, values in (("a", (0.0, 1.0, 2.0, 3.0)),
                                            ("b", (0.0, 2.0, 1.0, 3.0)))
                          for m, v in zip("wxyz", values)])
    methods = ["w", "x", "y", "z"]
    fried = stats.friedman(frame, methods)
    pairs = stats.pairwise(frame, "w")
    board = stats.leaderboard(frame, stats.win_tie_loss(pairs), fried, methods, "w", {})
    assert board["method"].tolist() == methods
    assert board["position"].tolist() == [1, 2, 2, 4]  # x and y: average rank 2.5 each
    assert board.loc[board["method"] == "y", "mean:a"].item() == 2.0
