"""``python -m harness compare A B``: do two folders of the same study reach the same conclusions?

A rerun of a study on another machine gives bit-identical values only with the same CPU and the
same library versions (docs/reproducibility.md); elsewhere the last digits of some runs differ,
and a chaotic method (PPO) may differ beyond them. What must not change are the conclusions:
the marks (each method against the reference, per problem) and the ranks (the leaderboard's
positions). This command recomputes both, from each folder's stored runs, with the report's own
statistics, and shows, per cell (problem x method), how the runs differ:

* ``runs_differ``: how many runs (paired by run number) have a different compared value (the
  value the report's statistics use: ``best``, or ``best_clean`` on noisy problems), of ``runs``;
  ``unpaired``: runs usable in one folder only (failed or refused in the other);
* ``mean_a``, ``mean_b``, ``mean_diff`` (b - a), ``median_diff`` (b - a);
* ``max_rel_diff``: the largest |b - a| / max(|a|, |b|) over the paired runs (0 if all equal).

Exit status: 0 the marks and ranks agree, 1 they do not, 2 bad input (a folder without runs, or
two folders that are not the same study: other problems, methods, runs, budgets or reference).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from harness import stats
from harness.report import compared_runs
from harness.store import Store, StoreError, read_runs

KEY = ["problem", "method", "run"]
CELL_COLUMNS = ["problem", "method", "runs", "runs_differ", "unpaired", "mean_a", "mean_b",
                "mean_diff", "median_diff", "max_rel_diff", "mark_a", "mark_b"]


class CompareError(ValueError):
    """The two folders cannot be compared (the message says why)."""


@dataclass
class Conclusions:
    """One folder's compared values and what the report concludes from them."""

    folder: Path
    reference: str
    methods: list[str]
    problems: list[str]
    runs: pd.DataFrame  # every stored run of the selection: problem, method, run, budget
    values: pd.DataFrame  # usable runs: problem, method, run, value
    marks: dict[tuple[str, str], str]  # (problem, method) -> "+", "=", "-" or "n/a"
    positions: dict[str, int]  # method -> leaderboard position (equal ranks share one)
    avg_ranks: dict[str, float]


def conclusions(folder: str | Path) -> Conclusions:
    """The marks and ranks of the study in ``folder``, computed as its report computes them."""
    folder = Path(folder)
    if not folder.is_dir():
        raise CompareError(f"{str(folder)!r} is not a folder")
    try:
        runs, _ = read_runs(folder)
        settings = Store(folder).read_settings()
    except (FileNotFoundError, StoreError) as exc:
        raise CompareError(str(exc)) from None
    if runs.empty:
        raise CompareError(f"{str(folder)!r} holds no runs")
    compared = compared_runs(runs, settings)
    methods, problems, reference = compared.methods, compared.problems, compared.reference
    usable = compared.usable
    pairs = stats.pairwise(usable, reference)
    wtl = stats.win_tie_loss(pairs)
    fried = stats.friedman(usable, methods)
    board = stats.leaderboard(usable, wtl, fried, methods, reference, {})
    return Conclusions(
        folder=folder, reference=reference, methods=methods, problems=problems,
        runs=runs[[*KEY, "budget"]].copy(),
        values=usable[[*KEY, "value"]].astype({"value": float}),
        marks={(r.problem, r.method): r.mark for r in pairs.itertuples()},
        positions={r.method: int(r.position) for r in board.itertuples()},
        avg_ranks={r.method: float(r.avg_rank) for r in board.itertuples()},
    )


def check_same_study(a: Conclusions, b: Conclusions) -> None:
    """CompareError unless ``a`` and ``b`` hold the same selection of the same study."""
    for what, x, y in (("problems", a.problems, b.problems), ("methods", a.methods, b.methods)):
        if set(x) != set(y):
            only_a, only_b = sorted(set(x) - set(y)), sorted(set(y) - set(x))
            raise CompareError(f"not the same study: {what} differ (only in A: "
                               f"{', '.join(only_a) or 'none'}; only in B: "
                               f"{', '.join(only_b) or 'none'})")
    if a.reference != b.reference:
        raise CompareError(f"not the same study: reference method {a.reference!r} in A, "
                           f"{b.reference!r} in B")
    keys_a = set(map(tuple, a.runs[KEY].to_numpy().tolist()))
    keys_b = set(map(tuple, b.runs[KEY].to_numpy().tolist()))
    if keys_a != keys_b:
        raise CompareError(f"not the same study: {len(keys_a - keys_b)} runs only in A, "
                           f"{len(keys_b - keys_a)} only in B (compare folders of the same "
                           "selection: the same problems, methods and --runs)")
    budgets = a.runs.merge(b.runs, on=KEY, suffixes=("_a", "_b"))
    differ = budgets[budgets["budget_a"] != budgets["budget_b"]]
    if len(differ):
        r = differ.iloc[0]
        raise CompareError(f"not the same study: budget {r['budget_a']} in A, {r['budget_b']} "
                           f"in B on {r['problem']}")


def cells(a: Conclusions, b: Conclusions) -> pd.DataFrame:
    """Per problem x method, how the runs of ``b`` differ from those of ``a`` (module
    docstring), in the order of ``a``'s problems and methods."""
    both = a.values.merge(b.values, on=KEY, how="outer", suffixes=("_a", "_b"))
    rows = []
    for problem in a.problems:
        for method in a.methods:
            sel = both[(both["problem"] == problem) & (both["method"] == method)]
            if sel.empty:
                continue
            x, y = sel["value_a"].to_numpy(float), sel["value_b"].to_numpy(float)
            paired = ~np.isnan(x) & ~np.isnan(y)
            xa, yb = x[~np.isnan(x)], y[~np.isnan(y)]
            rows.append({
                "problem": problem, "method": method, "runs": int(paired.sum()),
                "runs_differ": int((x[paired] != y[paired]).sum()),
                "unpaired": int((~paired).sum()),
                "mean_a": _mean(xa), "mean_b": _mean(yb),
                "mean_diff": _mean(yb) - _mean(xa),
                "median_diff": _median(yb) - _median(xa),
                "max_rel_diff": _max_relative(x[paired], y[paired]),
                "mark_a": a.marks.get((problem, method), ""),
                "mark_b": b.marks.get((problem, method), ""),
            })
    return pd.DataFrame(rows, columns=CELL_COLUMNS)


def compare(folder_a: str | Path, folder_b: str | Path) -> tuple[bool, pd.DataFrame, list[str]]:
    """(conclusions agree, per-cell differences, lines of text saying what differs)."""
    a, b = conclusions(folder_a), conclusions(folder_b)
    check_same_study(a, b)
    table = cells(a, b)
    lines = []
    mark_changes = table[table["mark_a"] != table["mark_b"]]
    rank_changes = [m for m in a.methods if a.positions.get(m) != b.positions.get(m)]
    runs, differ = int(table["runs"].sum()), int(table["runs_differ"].sum())
    unpaired = int(table["unpaired"].sum())
    lines.append(f"A: {a.folder}\nB: {b.folder}")
    lines.append(f"{len(table)} cells (problem x method), {runs} paired runs: {differ} differ "
                 f"in value" + (f", {unpaired} usable in one folder only" if unpaired else ""))
    marked = table["mark_a"] != ""
    if not marked.any() and mark_changes.empty:
        lines.append("marks: none (the reference is the only method)")
    elif mark_changes.empty:
        lines.append(f"marks: the same in all {int(marked.sum())} cells (against "
                     f"{a.reference})")
    else:
        lines.append(f"marks: {len(mark_changes)} of {int(marked.sum())} differ: " + "; ".join(
            f"{r.problem} {r.method} {r.mark_a} -> {r.mark_b}"
            for r in mark_changes.itertuples()))
    ranks = ", ".join(f"{m} {a.positions.get(m)}" for m in sorted(a.methods,
                                                                  key=lambda m: a.positions[m]))
    if not rank_changes:
        lines.append(f"ranks: the same ({ranks})")
    else:
        lines.append("ranks: differ: " + "; ".join(
            f"{m} {a.positions.get(m)} -> {b.positions.get(m)} (average rank "
            f"{a.avg_ranks.get(m, math.nan):.3g} -> {b.avg_ranks.get(m, math.nan):.3g})"
            for m in rank_changes))
    agree = mark_changes.empty and not rank_changes
    lines.append("conclusions agree" if agree else "conclusions differ")
    return agree, table, lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m harness compare",
        description="Compare two folders of the same study: the same marks and ranks? and "
                    "the differences per cell (problem x method). Exit status 0: the "
                    "conclusions agree; 1: they do not; 2: bad input.")
    parser.add_argument("a", metavar="A", help="a study folder (e.g. results/default)")
    parser.add_argument("b", metavar="B", help="another folder of the same study")
    parser.add_argument("--all", action="store_true",
                        help="list every cell, not only those whose runs differ")
    parser.add_argument("--csv", metavar="FILE", help="also write the per-cell table here")
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse printed the message (status 2 for a bad flag)
        return int(exc.code or 0)
    try:
        agree, table, lines = compare(args.a, args.b)
    except CompareError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    shown = table if args.all else table[(table["runs_differ"] > 0) | (table["unpaired"] > 0)
                                         | (table["mark_a"] != table["mark_b"])]
    print("\n".join(lines[:-1]))
    if len(shown):
        print()
        print(_text_table(shown))
    print()
    print(lines[-1])
    if args.csv:
        table.to_csv(args.csv, index=False)
    return 0 if agree else 1


def _text_table(table: pd.DataFrame) -> str:
    header = ["problem", "method", "differ", "mean A", "mean B", "mean diff", "median diff",
              "max rel diff", "marks"]
    rows = [[r.problem, r.method, f"{r.runs_differ}/{r.runs}" + (f" +{r.unpaired}"
                                                                 if r.unpaired else ""),
             _g(r.mean_a), _g(r.mean_b), _g(r.mean_diff), _g(r.median_diff),
             _g(r.max_rel_diff), f"{r.mark_a or '·'} {r.mark_b or '·'}"]
            for r in table.itertuples()]
    widths = [max(len(str(x)) for x in column) for column in zip(header, *rows)]
    return "\n".join("  ".join(str(x).ljust(w) for x, w in zip(row, widths))
                     for row in [header, *rows])


def _g(value: float) -> str:
    return f"{value:.4g}"


def _mean(values: np.ndarray) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def _median(values: np.ndarray) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _max_relative(x: np.ndarray, y: np.ndarray) -> float:
    """max |y - x| / max(|x|, |y|) over the pairs; equal values (infinite ones too) count 0."""
    if not len(x):
        return math.nan
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.maximum(np.abs(x), np.abs(y))
        rel = np.where(x == y, 0.0, np.abs(y - x) / scale)
    rel = np.where(np.isnan(rel), np.inf, rel)  # (inf against a finite value)
    return float(rel.max())
