"""A study's statistics from its stored runs, with scipy, statsmodels and scikit-posthocs.

Definitions (also printed in report.md):

- A run is *usable* if it finished (status "ok") and used exactly its budget; a run that used a
  different number of evaluations is *refused*: it is listed, never compared.
- The value compared for each run (``value``, with ``value_of`` naming it) is its final best
  value ``best``, except on a noisy problem (F3), where it is ``best_clean``: the objective
  without the noise at the run's best point. A noisy best is mostly the run's luckiest noise
  draw, so ranking methods on it ranks their luck. A noisy problem some of whose usable runs
  lack ``best_clean`` (stored by an older version) is compared on ``best`` for every run, so
  that one problem is never judged on two measures; :func:`comparison_basis` says so.
- Values within 1e-8 of the optimum tie. The tests and ranks below use the compared value
  floored at f_opt + 1e-8 (``ranked``, :data:`TIE_TOL`) where the optimum f_opt is known: a
  value at or below it counts as f_opt + 1e-8, so that two methods whose runs all reached the
  optimum tie, however far below each went (1e-150 against 1e-130 is round-off, not a result;
  the CEC benchmark reports count errors below 1e-8 as 0 for the same reason). It is the default
  success target, but not a target a study sets itself (``target``, ``target_tol``): that one
  only decides success. A study turns the ties off with ``ties_at_target = false``; problems
  without a known optimum are compared as they are. On the exoskeleton problems f_opt is the
  best-known J*, the best constant admittance's: it bounds the tuners, not a learned policy,
  so the runs of a method whose answer is not a point of the box (``untied``) are ranked on
  their values as they are. The summary statistics are those of the values themselves.
- Per problem x method: mean, std (ddof = 1), best, median and worst of the compared values;
  on noisy problems also ``noisy_mean`` ... ``noisy_worst``, the same of the noisy ``best``
  (what the paper reports). The success rate (final best <= target) and, where a target
  exists, the mean evaluations to reach it over the successful runs and the expected running
  time ERT = (sum of evaluations to target, or the budget for unsuccessful runs) / successes;
  these use the values the method saw (``best``, ``evals_to_target``), noisy or not.
- Per problem, each method against the reference: two-sided Wilcoxon rank-sum test
  (``scipy.stats.mannwhitneyu``; ``statistic`` is its U of the method against the reference),
  p-values Holm-corrected across problems for each method
  (``statsmodels.stats.multitest.multipletests``); the Vargha-Delaney effect size
  A12 = P(method's value < reference's) + P(equal)/2, so A12 > 0.5 means the method is better;
  the mark is "+" (method significantly better than the reference), "-" (significantly worse) or
  "=" (no significant difference), at alpha = 0.05. W/T/L count the +, = and - of a method.
- Friedman test over problems (blocks) on each method's mean ``ranked`` value
  (``scipy.stats.friedmanchisquare``), with Iman and Davenport's F beside its χ²
  (:func:`iman_davenport`), average ranks (1 = best), and the Nemenyi post-hoc test
  (``scikit_posthocs.posthoc_nemenyi_friedman``). Only problems on which every method has usable
  runs take part.
"""

from __future__ import annotations

import contextlib
import gc
import math
from collections.abc import Collection

import numpy as np
import pandas as pd

ALPHA = 0.05
#: Values within this of a known optimum tie in the tests and ranks (see the module docstring).
TIE_TOL = 1e-8


def split_runs(runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(usable, failed, refused) runs; see the module docstring."""
    ok = runs["status"] == "ok"
    exact = runs["evaluations"].astype(float) == runs["budget"].astype(float)
    return runs[ok & exact].copy(), runs[~ok].copy(), runs[ok & ~exact].copy()


BEST, BEST_CLEAN = "best", "best_clean"  # the two values ``value_of`` can name


def comparison_basis(usable: pd.DataFrame) -> pd.DataFrame:
    """Per problem: ``noisy``, ``value_of`` (the record field compared: "best" or "best_clean")
    and ``missing_clean`` (usable runs of a noisy problem without a ``best_clean``).

    Works on any frame with ``problem`` and ``best``; missing ``noisy`` / ``best_clean`` columns
    (hand-made frames, old runs.csv files) mean deterministic problems.
    """
    noisy = flag_column(usable["noisy"]) if "noisy" in usable else np.zeros(len(usable), bool)
    clean = _floats(usable, BEST_CLEAN)
    frame = pd.DataFrame({"problem": usable["problem"].to_numpy(), "noisy": noisy,
                          "missing": noisy & np.isnan(clean)})
    basis = frame.groupby("problem", sort=False).agg(noisy=("noisy", "any"),
                                                      missing_clean=("missing", "sum"))
    basis["value_of"] = np.where(basis["noisy"] & (basis["missing_clean"] == 0), BEST_CLEAN, BEST)
    basis["missing_clean"] = basis["missing_clean"].astype(int)
    return basis.reset_index()[["problem", "noisy", "value_of", "missing_clean"]]


def compared_values(usable: pd.DataFrame, ties_at_target: bool = True,
                    untied: Collection[str] = ()) -> pd.DataFrame:
    """``usable`` with the columns ``value`` (the number compared), ``value_of`` (its name) and
    ``ranked`` (what the tests and ranks use: ``value``, or f_opt + :data:`TIE_TOL` where the
    value is at or below it and ``ties_at_target``; see the module docstring). The runs of the
    methods ``untied`` are ranked on their values as they are: f_opt is no optimum for them
    (a learned policy against the best constant's J*; :func:`harness.methods.policy_methods`).
    The functions below that take ``usable`` call this with the default, tying every run, unless
    they are given its result: pass them this function's frame when a study has such methods.

    Idempotent: a frame that already has ``value`` and ``ranked`` is returned as it is.
    """
    if {"value", "ranked"} <= set(usable.columns):
        return usable
    basis = comparison_basis(usable).set_index("problem")["value_of"]
    value_of = usable["problem"].map(basis).to_numpy()
    value = np.where(value_of == BEST_CLEAN, _floats(usable, BEST_CLEAN), _floats(usable, BEST))
    ranked = value
    if ties_at_target:
        tie = _floats(usable, "f_opt") + TIE_TOL  # NaN where the optimum is unknown
        bounded = ~usable["method"].isin(list(untied)).to_numpy()
        ranked = np.where((value <= tie) & bounded, tie, value)
    return usable.assign(value=value, value_of=value_of, ranked=ranked)


def flag_column(series: pd.Series) -> np.ndarray:
    """Booleans from a column that may hold bools, "True"/"False" strings or blanks (False)."""
    if series.dtype == bool:
        return series.to_numpy()
    return series.map(lambda v: str(v).strip().lower() == "true").to_numpy(dtype=bool)


def _floats(frame: pd.DataFrame, column: str) -> np.ndarray:
    """A numeric column as floats, NaN where absent or blank."""
    if column not in frame.columns:
        return np.full(len(frame), math.nan)
    return pd.to_numeric(frame[column], errors="coerce").to_numpy(dtype=float)


def summary(usable: pd.DataFrame, runs: pd.DataFrame) -> pd.DataFrame:
    """One row per problem x method: the statistics of the module docstring."""
    usable = compared_values(usable)
    rows = []
    positions = usable.groupby(["problem", "method"], sort=False).indices
    none = np.empty(0, dtype=np.intp)
    u_value = usable["value"].to_numpy(dtype=float)
    u_value_of = dict(zip(usable["problem"], usable["value_of"]))
    noisy_problem = comparison_basis(usable).set_index("problem")["noisy"].to_dict()
    u_best = usable["best"].to_numpy(dtype=float)
    u_hit = usable["evals_to_target"].to_numpy(dtype=float)
    u_budget = usable["budget"].to_numpy(dtype=float)
    r_ok = (runs["status"] == "ok").to_numpy()
    r_target = runs["target"].to_numpy(dtype=float)
    r_budget = runs["budget"].to_numpy(dtype=float)
    for (problem, method), where in runs.groupby(["problem", "method"], sort=False).indices.items():
        sel = positions.get((problem, method), none)
        best = u_best[sel]
        failed = int((~r_ok[where]).sum())
        target = _first_value(r_target[where])
        row = {
            "problem": problem, "method": method, "runs": len(sel), "failed": failed,
            "refused": int(len(where) - len(sel) - failed),
            "budget": _count(_first_value(r_budget[where])),
            "value_of": u_value_of.get(problem, BEST),
            **_five(u_value[sel]),
            **{f"noisy_{k}": v
               for k, v in _five(best if noisy_problem.get(problem) else ()).items()},
            "target": target,
            "success_rate": math.nan, "mean_evals_to_target": math.nan, "ert": math.nan,
        }
        if not math.isnan(target) and len(sel):
            hit = u_hit[sel]
            success = ~np.isnan(hit) & (best <= target)
            row["success_rate"] = float(success.mean())
            if success.any():  # evaluation counts: integer sums, exact in any order
                row["mean_evals_to_target"] = float(hit[success].mean())
                spent = np.where(success, hit, u_budget[sel]).sum()
                row["ert"] = float(spent / success.sum())
        rows.append(row)
    table = pd.DataFrame(rows)
    held_out = _floats(usable, "best_held_out")
    if np.isfinite(held_out).any():  # only studies with held-out scenarios get the columns
        five = {key: _five(held_out[positions.get(key, none)])
                for key in zip(table["problem"], table["method"])}
        for stat in ("mean", "std", "median"):
            table[f"held_out_{stat}"] = [five[key][stat] for key in five]
    return table


def _five(values) -> dict[str, float]:
    """mean, std (ddof = 1), best (min), median and worst (max); NaN where undefined (the std
    of fewer than two values, or of values one of which is infinite)."""
    values = np.asarray(values, dtype=float)
    return {"mean": _stat(np.mean, values), "std": _stat(_std, values, 2),
            "best": _stat(np.min, values), "median": _stat(np.median, values),
            "worst": _stat(np.max, values)}


def vargha_delaney(method: np.ndarray, reference: np.ndarray) -> float:
    """A12: probability that a method run beats (is lower than) a reference run, ties half."""
    from scipy.stats import mannwhitneyu

    u = mannwhitneyu(reference, method, alternative="two-sided").statistic
    return float(u) / (len(method) * len(reference))


def pairwise(usable: pd.DataFrame, reference: str, alpha: float = ALPHA) -> pd.DataFrame:
    """Each method against the reference on each problem (rank-sum, Holm, A12, mark), on the
    ``ranked`` values (noise-free on noisy problems, tied near the optimum:
    :func:`compared_values`)."""
    from statsmodels.stats.multitest import multipletests

    usable = compared_values(usable)
    rows, samples = [], []
    for problem, sel in usable.groupby("problem", sort=False):
        ref = sel.loc[sel["method"] == reference, "ranked"].astype(float).to_numpy()
        for method, group in sel.groupby("method", sort=False):
            if method == reference:
                continue
            values = group["ranked"].astype(float).to_numpy()
            samples.append((values, ref))
            rows.append({"problem": problem, "method": method, "reference": reference,
                         "n": len(values), "n_reference": len(ref)})
    p_values, a12, u = rank_sum_tests(samples)
    table = pd.DataFrame(rows, columns=["problem", "method", "reference", "n", "n_reference"])
    table["statistic"], table["p_value"], table["a12"] = u, p_values, a12
    table["p_holm"] = math.nan
    with _cheap_gc_collect():
        for _method, idx in table.groupby("method", sort=False).groups.items():
            p = table.loc[idx, "p_value"]
            valid = p.notna()
            if valid.any():
                table.loc[p[valid].index, "p_holm"] = multipletests(p[valid], method="holm")[1]
    table["mark"] = [_mark(p, a, alpha) for p, a in zip(table["p_holm"], table["a12"])]
    return table


def smallest_holm_p(pairs: pd.DataFrame) -> float:
    """The smallest Holm-corrected p-value any pair of ``pairs`` (:func:`pairwise`) could have
    had, whatever its values: the smaller p of :func:`rank_sum_tests` on two samples of its
    sizes wholly apart, all values distinct (the exact test, for small samples) or each sample
    one value (ties: the normal approximation, which can go lower), times the number of tests
    of its method (Holm's factor for the smallest). At or above alpha, no mark could have been
    + or − (too few runs); NaN if no pair was tested."""
    tested = pairs[pairs["p_value"].notna()]
    floor = math.nan
    for _method, sel in tested.groupby("method", sort=False):
        for n, m in set(zip(sel["n"], sel["n_reference"])):
            n, m = int(n), int(m)
            distinct = (np.arange(n, dtype=float), np.arange(n, n + m, dtype=float))
            tied = (np.zeros(n), np.ones(m))
            p, _, _ = rank_sum_tests([distinct, tied])
            floor = np.fmin(floor, min(1.0, float(p.min()) * len(sel)))
    return float(floor)


def rank_sum_tests(samples: list[tuple[np.ndarray, np.ndarray]]
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two-sided Wilcoxon rank-sum p-values, A12 and the Mann-Whitney U statistic (of the method
    against the reference, as ``mannwhitneyu(method, reference).statistic``) of each (method,
    reference) sample pair.

    The same numbers as one ``scipy.stats.mannwhitneyu(method, reference)`` call per pair
    (and :func:`vargha_delaney`), computed with one vectorised call per batch of pairs that have
    the same sizes and the same method: scipy's ``method="auto"`` picks "exact" or
    "asymptotic" from the ties of the *whole* array it is given, so each pair's choice is made
    here, per pair, by the same rule, and passed explicitly. NaN (fewer than two values on
    either side) where a pair cannot be tested; p = 1 where both samples hold one same value.
    """
    from scipy.stats import mannwhitneyu

    p_values = np.full(len(samples), math.nan)
    a12 = np.full(len(samples), math.nan)
    u = np.full(len(samples), math.nan)
    batches: dict[tuple[int, int, str], list[int]] = {}
    for i, (values, ref) in enumerate(samples):
        n, m = len(values), len(ref)
        if n < 2 or m < 2:
            continue
        both = np.concatenate([values, ref])
        if np.isnan(both).any():  # scipy's own NaN handling, pair by pair
            result = mannwhitneyu(values, ref, alternative="two-sided")
            p_values[i], a12[i] = float(result.pvalue), vargha_delaney(values, ref)
            u[i] = float(result.statistic)
            continue
        ties = np.unique(both).size < both.size
        method = "asymptotic" if (n > 8 and m > 8) or ties else "exact"
        batches.setdefault((n, m, method), []).append(i)
    for (n, m, method), index in batches.items():
        x = np.vstack([samples[i][0] for i in index])
        y = np.vstack([samples[i][1] for i in index])
        result = mannwhitneyu(x, y, alternative="two-sided", axis=1, method=method)
        p_values[index] = result.pvalue
        u[index] = result.statistic
        # A12 = U(reference, method) / (n m), and U(reference, method) = n m - U(method, reference)
        a12[index] = (n * m - result.statistic) / (n * m)
        identical = np.all(x == x[:, :1], axis=1) & np.all(y == x[:, :1], axis=1)
        p_values[np.asarray(index)[identical]] = 1.0  # identical samples: nothing to test
    return p_values, a12, u


@contextlib.contextmanager
def _cheap_gc_collect():
    """Keep statsmodels' ``gc.collect()`` (one per Holm correction) cheap.

    ``multipletests(method="holm")`` runs a full garbage collection every call, which costs
    tens of milliseconds once pandas, scipy and matplotlib are loaded. Freezing the objects that
    exist now (``gc.freeze``) leaves that collection only the few objects made since; they are
    unfrozen afterwards, so nothing escapes later collections. Left alone if something else has
    frozen objects already.
    """
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _mark(p_holm: float, a12: float, alpha: float) -> str:
    if math.isnan(p_holm):
        return "n/a"
    if p_holm < alpha and a12 > 0.5:
        return "+"
    if p_holm < alpha and a12 < 0.5:
        return "-"
    return "="


def win_tie_loss(pairs: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for method, group in pairs.groupby("method", sort=False):
        rows.append({"method": method, "wins": int((group["mark"] == "+").sum()),
                     "ties": int((group["mark"] == "=").sum()),
                     "losses": int((group["mark"] == "-").sum())})
    return pd.DataFrame(rows, columns=["method", "wins", "ties", "losses"])


def _means(values: pd.DataFrame, column: str) -> pd.Series:
    """The mean of ``column`` per (problem, method), with np.mean, as summary.csv's (pandas' own
    mean sums in another order: the last digits differ)."""
    return values.groupby(["problem", "method"], sort=False)[column].agg(
        lambda v: float(np.mean(v.to_numpy(dtype=float))))


def mean_matrix(usable: pd.DataFrame, methods: list[str] | None = None) -> pd.DataFrame:
    """Problems x methods of mean ``ranked`` values, complete rows only (the Friedman blocks)."""
    values = compared_values(usable)
    matrix = _means(values, "ranked").unstack("method")
    matrix = matrix.reindex(index=list(dict.fromkeys(values["problem"])),
                            columns=list(dict.fromkeys(values["method"])))
    if methods is not None:
        matrix = matrix.reindex(columns=[m for m in methods if m in matrix.columns])
    return matrix.dropna(axis=0, how="any")


def friedman(usable: pd.DataFrame, methods: list[str] | None = None) -> dict:
    """Friedman test, average ranks and Nemenyi post-hoc p-values over complete problems."""
    from scipy.stats import friedmanchisquare, rankdata

    matrix = mean_matrix(usable, methods)
    out = {"problems": list(matrix.index), "statistic": math.nan, "p_value": math.nan,
           "iman_davenport": math.nan, "iman_davenport_p": math.nan,
           "ranks": pd.Series(dtype=float), "posthoc": pd.DataFrame(),
           "note": ""}
    if matrix.shape[1] < 2 or matrix.shape[0] < 1:
        out["note"] = "fewer than two methods with usable runs on a common problem"
        return out
    ranks = rankdata(matrix.to_numpy(), axis=1)
    out["ranks"] = pd.Series(ranks.mean(axis=0), index=matrix.columns).sort_values()
    if matrix.shape[1] < 3 or matrix.shape[0] < 2:
        out["note"] = "the Friedman test needs at least three methods and two problems"
        return out
    if np.all(ranks == ranks.mean(axis=1, keepdims=True)):
        # every method ties with every other on every problem: no evidence at all (scipy's
        # statistic would divide by zero)
        out.update(statistic=0.0, p_value=1.0)
    else:
        result = friedmanchisquare(*[matrix[c].to_numpy() for c in matrix.columns])
        out.update(statistic=float(result.statistic), p_value=float(result.pvalue))
    out["iman_davenport"], out["iman_davenport_p"] = iman_davenport(
        out["statistic"], *matrix.shape)
    import scikit_posthocs as sp

    posthoc = sp.posthoc_nemenyi_friedman(matrix.reset_index(drop=True))
    posthoc.index = posthoc.columns = list(matrix.columns)
    out["posthoc"] = posthoc
    return out


def iman_davenport(chi2: float, n: int, k: int) -> tuple[float, float]:
    """Iman and Davenport's F = (N − 1) χ² / (N (k − 1) − χ²) from Friedman's χ² over N
    problems and k methods, and its p-value (F distribution, k − 1 and (k − 1)(N − 1) degrees
    of freedom): less conservative than χ² with few problems (Demšar 2006, JMLR 7:1-30, sec.
    3.2.2). χ² = N (k − 1), every problem ranking the methods alike, gives F = inf, p = 0."""
    from scipy.stats import f as f_dist

    room = n * (k - 1) - chi2
    if room <= 0:
        return math.inf, 0.0
    statistic = (n - 1) * chi2 / room
    return float(statistic), float(f_dist.sf(statistic, k - 1, (k - 1) * (n - 1)))


def tests_table(pairs: pd.DataFrame, wtl: pd.DataFrame, fried: dict,
                reference: str) -> pd.DataFrame:
    """Everything tests.csv holds, in one long table with a ``section`` column:

    ``pairwise`` (problem, method, statistic: the Mann-Whitney U of the method's values against
    the reference's, p_value, p_holm, a12, mark), ``wtl`` (method, wins/ties/losses
    in ``value`` as "W/T/L"), ``friedman`` (statistic and p_value), ``iman_davenport`` (its F
    and p_value: :func:`iman_davenport`), ``rank`` (method, average
    rank in ``value``) and ``posthoc`` (method vs other, Nemenyi p in ``p_value``).
    """
    rows = []
    for rec in pairs.to_dict("records"):
        rows.append({"section": "pairwise", **rec})
    for rec in wtl.to_dict("records"):
        rows.append({"section": "wtl", "method": rec["method"], "reference": reference,
                     "value": f"{rec['wins']}/{rec['ties']}/{rec['losses']}"})
    rows.append({"section": "friedman", "statistic": fried["statistic"],
                 "p_value": fried["p_value"], "n": len(fried["problems"]),
                 "value": fried["note"] or "problems: " + " ".join(fried["problems"])})
    rows.append({"section": "iman_davenport", "statistic": fried["iman_davenport"],
                 "p_value": fried["iman_davenport_p"], "n": len(fried["problems"])})
    for method, rank in fried["ranks"].items():
        rows.append({"section": "rank", "method": method, "value": rank})
    posthoc = fried["posthoc"]
    for i, a in enumerate(posthoc.index):
        for b in posthoc.columns[i + 1:]:
            rows.append({"section": "posthoc", "method": a, "reference": b,
                         "p_value": float(posthoc.loc[a, b])})
    columns = ["section", "problem", "method", "reference", "n", "n_reference", "statistic",
               "p_value", "p_holm", "a12", "mark", "value"]
    table = pd.DataFrame(rows).reindex(columns=columns)
    for name in ("n", "n_reference"):
        table[name] = table[name].astype("Int64")
    return table


def leaderboard(usable: pd.DataFrame, wtl: pd.DataFrame, fried: dict, methods: list[str],
                reference: str, settings: dict) -> pd.DataFrame:
    """Methods by Friedman average rank (equal ranks share a position: 1, 2, 2, 4), with W/T/L,
    the mean compared value per problem (``mean:<problem>``, as in summary.csv; noise-free on
    noisy problems) and the settings."""
    values = compared_values(usable)
    means = _means(values, "value").unstack("problem").reindex(
        columns=list(dict.fromkeys(values["problem"])))
    ranks = fried["ranks"]
    order = sorted(methods, key=lambda m: (ranks.get(m, math.inf), methods.index(m)))
    rows = []
    for i, method in enumerate(order):
        rank = ranks.get(method, math.nan)
        tied = i > 0 and rank == ranks.get(order[i - 1], math.nan)  # (NaN never ties)
        position = rows[-1]["position"] if tied else i + 1
        row = {"position": position, "method": method, "avg_rank": rank}
        record = wtl[wtl["method"] == method]
        if method == reference:
            row.update(wins="", ties="", losses="", vs="reference")
        elif len(record):
            row.update(wins=int(record["wins"].iloc[0]), ties=int(record["ties"].iloc[0]),
                       losses=int(record["losses"].iloc[0]), vs=reference)
        for problem in means.columns:
            row[f"mean:{problem}"] = means.loc[method, problem] if method in means.index \
                else math.nan
        row.update(settings)
        rows.append(row)
    return pd.DataFrame(rows)


def _std(values: np.ndarray) -> float:
    """The sample std (ddof = 1); NaN, without numpy's "invalid value" warning, if a value is
    infinite (inf − inf is undefined). Values beyond 1e±100 are scaled first: the squares of
    deviations of 1e-223 underflow to 0, of 1e200 overflow."""
    if np.isinf(values).any():
        return math.nan
    scale = float(np.max(np.abs(values))) if len(values) else 0.0
    if 0.0 < scale < 1e-100 or scale > 1e100:
        return scale * float(np.std(values / scale, ddof=1))
    return float(np.std(values, ddof=1))


def _stat(fn, values: np.ndarray, minimum: int = 1) -> float:
    return float(fn(values)) if len(values) >= minimum else math.nan


def _count(value: float) -> int | float:
    """An evaluation count as the integer it is (NaN stays NaN): 3030, not 3030.0, in CSVs."""
    return int(value) if math.isfinite(value) else value


def _first_value(values: np.ndarray) -> float:
    """The first value that is not NaN (NaN if none)."""
    present = values[~np.isnan(values)]
    return float(present[0]) if present.size else math.nan
