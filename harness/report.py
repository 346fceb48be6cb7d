"""Tables, figures and report.md, rebuilt from a study folder's stored runs alone.

``python -m harness report DIR`` and the end of ``harness run`` both call :func:`build`; nothing
here depends on the process that ran the study, so a report can be rebuilt (or re-styled) at any
time from ``runs.jsonl`` (or, failing that, ``runs.csv`` and ``curves.csv``).

The figures are drawn from plain-data jobs (:mod:`harness.plots`) handed to ``map_async``: the
runner passes its executor's, so that the worker processes draw the figures while this process
computes the statistics; alone, they are drawn here. The files are the same either way.

Noisy problems (F3) are compared on the noise-free value at each run's best point
(``best_clean``), not on the best noisy value, which mostly measures the luckiest noise draw
(:mod:`harness.stats`); the report names the value compared on each such problem and shows the
noisy values beside it, and its convergence curves show the noise-free value at each run's
incumbent (``curve_clean``, see :mod:`harness.worker`; runs stored before it existed keep the
noisy best-so-far, and the report says which).

The report is about the study of ``study.json``: a store that lacks some of its runs (a run cut
short, a log cut in half), or has unreadable lines, is :class:`Incomplete` -- it names what is
missing -- unless ``partial=True`` (``report --partial``), which builds the report anyway and
says so at its top. A report only removes figures it drew itself (listed in the folder's marker,
:func:`harness.store.remove_figures`), and holds the folder's lock while it writes.

One exception, stated in the report: the paper's
Table 2 layout sets the paper's F3 numbers beside our *noisy* ones, since that is what the paper
reports.

BBOB problems are reported as f - f_opt, the distance to the optimum (their f_opt is an arbitrary
offset, and BBOB data are read that way), in ``summary.csv`` (its ``reported_as`` column says
which, per row), ``leaderboard.csv``'s means, the tables and the box plots; every other problem
as f. The tests and ranks do
not depend on it (they compare the runs' values, and an offset changes no order).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pandas as pd

from harness import paper, plots, profiles, stats
from harness import store as store_mod
from harness.methods import policy_methods
from harness.store import Store, atomic_write_csv, atomic_write_text, outside_selection, read_runs
from harness.study import default_reference


class ReportError(RuntimeError):
    """The stored runs cannot be compared fairly (e.g. two budgets on one problem)."""


class Incomplete(ReportError):
    """The store lacks runs of its study (``study.json``) or has unreadable lines."""


def build(folder: str | Path, map_async=None, *, partial: bool = False) -> Path:
    """Write summary.csv, tests.csv, leaderboard.csv, figures/ and report.md into ``folder``.

    ``map_async(fn, items)`` starts ``fn`` over ``items`` (elsewhere, say) and returns a function
    that waits for the results in order (:meth:`harness.executors.ProcessExecutor.map_async`);
    by default the figures are drawn in this process. A store missing runs of its study is
    :class:`Incomplete`, unless ``partial`` (then the report says what is missing).
    """
    folder = Path(folder)
    store_mod.check_folder(folder, new_ok=False)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ReportError(f"the results folder {str(folder)!r} is read-only: the report cannot "
                          "be written there (copy the folder, then report the copy)")
    with store_mod.locked(folder):
        return _build(folder, map_async, partial)


def _missing_text(missing: list, unreadable: list[int], planned: int) -> str:
    """What the store lacks, in one sentence: the runs missing (the first few by name) and the
    log's unreadable lines."""
    parts = []
    if missing:
        shown = ", ".join(f"{p}/{m}/run {r}" for p, m, r in missing[:8])
        more = f" and {len(missing) - 8} more" if len(missing) > 8 else ""
        parts.append(f"{len(missing)} of the {planned} planned runs are missing ({shown}{more})")
    if unreadable:
        parts.append(f"runs.jsonl line(s) {', '.join(map(str, unreadable[:8]))} cannot be read")
    return "; ".join(parts)


def _cell_counts(runs: pd.DataFrame, problems: list[str], methods: list[str],
                 planned: object) -> str:
    """The header's "runs per problem x method", over every cell the study plans (a problem
    with no stored run counts 0): one number if every cell has the study's runs, else the range
    found, beside the number planned."""
    counts = runs.groupby(["problem", "method"]).size()
    cells = [int(counts.get((p, m), 0)) for p in problems for m in methods]
    low, high = (min(cells), max(cells)) if cells else (0, 0)
    if low == high and str(low) == str(planned):
        return str(low)
    found = str(low) if low == high else f"{low}–{high}"
    return f"{found} (planned: {planned})"


def _build(folder: Path, map_async, partial: bool) -> Path:
    from harness.executors import in_process

    runs, curves = read_runs(folder)
    settings = Store(folder).read_settings()
    outside = outside_selection(folder)
    if runs.empty:
        raise ReportError(
            f"{str(folder)!r} holds no runs yet" if not outside else
            f"{str(folder)!r}: none of its {outside} stored runs belongs to the selection of "
            "its last run (study.json); run that selection, or the wider one again")
    missing, unreadable, planned = store_mod.completeness(folder)
    if missing and not partial:
        raise Incomplete(f"{str(folder)!r} is incomplete: "
                         f"{_missing_text(missing, unreadable, planned)}. Run the study again "
                         "to complete it, or build the report anyway with --partial")
    _check_equal_budgets(runs)
    compared = compared_runs(runs, settings)
    methods, problems, reference = compared.methods, compared.problems, compared.reference
    usable, failed, refused = compared.usable, compared.failed, compared.refused
    absent = [p["name"] for p in settings.get("problems", []) if p["name"] not in problems]
    basis = stats.comparison_basis(usable)
    figures = folder / "figures"
    figures.mkdir(exist_ok=True)
    absent += [m for m in settings.get("methods", []) if m not in methods]
    f_opt = {p: _first_float(runs.loc[runs["problem"] == p, "f_opt"]) for p in problems}
    good_curves = curves[_usable_rows(curves, usable)]
    curve_of = _curve_columns(good_curves, basis)
    convergence = {p: figures / f"convergence_{plots.safe_name(p)}.png" for p in problems}
    boxes = figures / "final_values.png"
    jobs = [plots.convergence_job(good_curves, p, methods, f_opt[p],
                                  column=curve_of.get(p, stats.BEST)) for p in problems]
    relative = _relative_to_optimum(settings, problems, f_opt)
    jobs.append(plots.boxplot_job(*_final_values(usable, basis, problems, relative), methods))
    anytime = _anytime(settings, runs, usable, good_curves, curve_of, problems, methods, f_opt,
                       figures)
    jobs += anytime["jobs"]
    drawn = (map_async or in_process)(plots.render, jobs)  # drawn meanwhile, with workers

    summary = stats.summary(usable, runs)
    summary = _sort(_shift_summary(summary, relative), problems, methods)
    pairs = _sort(stats.pairwise(usable, reference), problems, methods)
    wtl = stats.win_tie_loss(pairs)
    fried = stats.friedman(usable, methods)
    lb_settings = {
        "study": settings.get("name", folder.name), "runs": settings.get("runs", ""),
        "budget": _budgets_text(runs), "pop_size": settings.get("pop_size", ""),
        "seed": settings.get("seed", ""), "reference": reference,
        "version": _distinct_text(runs["version"]), "commit": _distinct_text(runs["commit"]),
    }
    board = stats.leaderboard(usable, wtl, fried, methods, reference, lb_settings)
    board = board.assign(**{f"mean:{p}": board[f"mean:{p}"] - f for p, f in relative.items()
                            if f"mean:{p}" in board})
    board = _with_safety(board, anytime["safety"])

    atomic_write_csv(folder / "summary.csv", summary)
    atomic_write_csv(folder / "tests.csv", stats.tests_table(pairs, wtl, fried, reference))
    atomic_write_csv(folder / "leaderboard.csv", board)
    for name in ("targets", "fixed_budget", "safety"):
        path = folder / f"{name}.csv"
        if len(anytime[name]):
            atomic_write_csv(path, anytime[name])
        elif path.exists():  # of an earlier report whose problems had some
            path.unlink()

    table2 = None
    if settings.get("paper_table2"):
        table2 = paper_table2(summary, methods)
        atomic_write_csv(folder / "paper_table2.csv", table2)

    cd_png = plots.critical_difference(fried["ranks"], fried["posthoc"])
    cd = plots.write(figures / "critical_difference.png", cd_png) if cd_png else None
    for path, png in zip([*convergence.values(), boxes, *anytime["paths"]], drawn()):
        plots.write(path, png)
    written = [p for p in (*convergence.values(), boxes, cd, *anytime["paths"])
               if p is not None]
    # (of an earlier, wider selection: not this report's; only figures a report drew)
    store_mod.remove_figures(folder, keep=written)
    store_mod.write_marker(folder, figures=sorted(p.name for p in written))

    note = ""
    if missing or unreadable:
        note = _partial_note(_missing_text(missing, unreadable, planned), absent, bool(missing))
    text = _Report(
        settings=settings, folder=folder, runs=runs, usable=usable, failed=failed,
        refused=refused, summary=summary, pairs=pairs, wtl=wtl, fried=fried, board=board,
        reference=reference, methods=methods, problems=problems, untied=compared.untied,
        basis=basis,
        curve_of=curve_of, relative=relative, targets=anytime["targets"],
        fixed_budget=anytime["fixed_budget"], safety=anytime["safety"],
        convergence=convergence, boxes=boxes, cd=cd, ecdfs=anytime["paths"], table2=table2,
        outside=outside, note=note).markdown()
    atomic_write_text(folder / "report.md", text)
    return folder / "report.md"


def _partial_note(notes: str, absent: list[str], partial: bool) -> str:
    """The warning at the top of a report built from an incomplete store (``partial``), or of
    one whose log has unreadable lines although every run of the study is stored (the runs on
    them were run again)."""
    if not partial:
        return (f"**Note: {notes}**; every run of the study is stored all the same (the runs "
                "on those lines were run again).")
    text = f"**Partial report: {notes}.**"
    if absent:
        text += f" Without any stored run: {', '.join(absent)}."
    return text + " The tables and figures below cover the stored runs only."


def _anytime(settings, runs, usable, curves, curve_of, problems, methods, f_opt,
             figures) -> dict:
    """The anytime tables (targets, fixed budgets), the safety table and the ECDF figures'
    jobs and paths (:mod:`harness.profiles`)."""
    kinds = {p["name"]: p.get("kind", "") for p in settings.get("problems", [])}
    targets, fixed = [], []
    study_best = {}
    for problem in problems:
        final = usable[usable["problem"] == problem]
        column = curve_of.get(problem, stats.BEST)
        sel = curves[curves["problem"] == problem]
        study_best[problem] = float(final["value"].min()) if len(final) else math.nan
        targets.append(profiles.target_table(sel, problem, kinds.get(problem, ""),
                                             f_opt[problem], final, column, methods))
        budget = runs.loc[runs["problem"] == problem, "budget"]
        if len(budget):
            fixed.append(profiles.fixed_budget_table(sel, problem, int(budget.iloc[0]),
                                                     kinds.get(problem, ""), f_opt[problem],
                                                     column, methods))
    jobs, paths = [], []
    for group, title in ([[p], f"{p}: ECDF of (run, target) pairs"] for p in problems):
        profile = profiles.ecdf_series(curves, group, kinds, f_opt, study_best, curve_of,
                                       methods)
        if profile["series"]:
            jobs.append(plots.ecdf_job(title, profile, methods))
            paths.append(figures / f"ecdf_{plots.safe_name(group[0])}.png")
    if len(paths) > 1:
        profile = profiles.ecdf_series(curves, problems, kinds, f_opt, study_best, curve_of,
                                       methods)
        jobs.append(plots.ecdf_job("all problems: ECDF of (run, target) pairs", profile,
                                   methods))
        paths.append(figures / "ecdf_all.png")
    frames = [t for t in targets if len(t)]
    fixed_frames = [t for t in fixed if len(t)]
    return {"targets": pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(),
            "fixed_budget": (pd.concat(fixed_frames, ignore_index=True) if fixed_frames
                             else pd.DataFrame()),
            "safety": profiles.safety_table(usable, methods, problems),
            "jobs": jobs, "paths": paths}


def _with_safety(board: pd.DataFrame, safety: pd.DataFrame) -> pd.DataFrame:
    """The leaderboard with each method's unsafe and saturated trials (per run and in total,
    over the problems that count them) after its mean values."""
    if safety.empty:
        return board
    overall = safety[safety["problem"] == "all"].set_index("method")
    columns = ["unsafe_per_run", "unsafe_total", "saturated_per_run", "saturated_total"]
    means = [c for c in board.columns if str(c).startswith("mean:")]
    at = list(board.columns).index(means[-1]) + 1 if means else len(board.columns)
    board = board.copy()
    for i, column in enumerate(columns):
        board.insert(at + i, column, board["method"].map(overall[column]))
    return board


def _final_values(usable: pd.DataFrame, basis: pd.DataFrame, problems: list[str],
                  relative: dict[str, float] | None = None) -> tuple[pd.DataFrame, list[str]]:
    """The box plots' runs and panel names: compared values, panels of noisy problems that are
    compared on the noise-free value titled "<problem> (noise-free)", and of the problems in
    ``relative`` (problem -> f_opt) as f - f_opt, titled "<problem> (f − f_opt)"."""
    relative = relative or {}
    clean = set(basis.loc[basis["value_of"] == stats.BEST_CLEAN, "problem"])
    label = {p: f"{p} (noise-free)" for p in clean}
    label.update({p: f"{p} (f − f_opt)" for p in relative})
    offset = usable["problem"].map(relative).fillna(0.0).to_numpy(dtype=float)
    frame = usable.assign(best=usable["value"].to_numpy(dtype=float) - offset,
                          problem=usable["problem"].map(lambda p: label.get(p, p)))
    return frame, [label.get(p, p) for p in problems]


def _relative_to_optimum(settings: dict, problems: list[str],
                         f_opt: dict[str, float]) -> dict[str, float]:
    """Problem -> f_opt of the problems reported as f - f_opt: the BBOB ones (kind ``bbob`` in
    study.json) whose optimum is known."""
    kinds = {p.get("name"): p.get("kind") for p in settings.get("problems", [])}
    return {p: f_opt[p] for p in problems if kinds.get(p) == "bbob" and math.isfinite(f_opt[p])}


REPORTED_COLUMNS = ("mean", "best", "median", "worst", "noisy_mean", "noisy_best",
                    "noisy_median", "noisy_worst", "target")


def _shift_summary(summary: pd.DataFrame, relative: dict[str, float]) -> pd.DataFrame:
    """The summary with the rows of the problems in ``relative`` as f - f_opt (stds are the
    same), and a ``reported_as`` column: "f - f_opt" or "f"."""
    offset = summary["problem"].map(relative).fillna(0.0).to_numpy(dtype=float)
    columns = [c for c in REPORTED_COLUMNS if c in summary]
    shifted = summary.assign(**{c: summary[c].to_numpy(dtype=float) - offset for c in columns})
    reported = summary["problem"].map(lambda p: "f - f_opt" if p in relative else "f")
    return shifted.assign(reported_as=reported)


def _curve_columns(curves: pd.DataFrame, basis: pd.DataFrame) -> dict[str, str]:
    """Per problem, the curves.csv column its convergence figure draws: ``best_clean`` (the
    noise-free value at the incumbent) for a noisy problem compared noise-free whose curves all
    have it, else ``best`` (the best-so-far the methods saw)."""
    clean = set(basis.loc[basis["value_of"] == stats.BEST_CLEAN, "problem"])
    known = curves.groupby("problem")[stats.BEST_CLEAN].apply(
        lambda v: bool(v.notna().all()))  # (NaN: unknown; inf is a value)
    return {p: stats.BEST_CLEAN if p in clean and known.get(p, False) else stats.BEST
            for p in basis["problem"]}


def _noise_note(noisy: list[str], value_of: dict, basis: pd.DataFrame) -> str:
    """The paragraph that says which value is compared on the noisy problems, and why."""
    clean = [p for p in noisy if value_of.get(p) == stats.BEST_CLEAN]
    text = ""
    if clean:
        text += (f"Noisy problems ({', '.join(clean)}): the value compared is the objective "
                 "without its noise at each run's best point (`best_clean`), not the best noisy "
                 "value seen, which mostly measures the run's luckiest noise draw; the noisy "
                 "values are in the next table and in summary.csv.")
    missing = basis.set_index("problem")["missing_clean"]
    for problem in (p for p in noisy if value_of.get(p) != stats.BEST_CLEAN):
        text += (f"{' ' if text else ''}**{problem} is noisy but compared on its noisy best "
                 f"value**: {int(missing[problem])} of its runs were stored without the "
                 "noise-free value (by an older version); re-run them into a fresh folder to "
                 "compare it fairly.")
    return text


def _noisy_section(noisy: list[str], value_of: dict, summary: pd.DataFrame,
                   methods: list[str]) -> list[str]:
    """Noise-free beside noisy mean ± std, per noisy problem and method."""
    rows = []
    for problem in noisy:
        compared = "noise-free" if value_of.get(problem) == stats.BEST_CLEAN else "noisy"
        for method in methods:
            sel = summary[(summary["problem"] == problem) & (summary["method"] == method)]
            if not len(sel) or sel["runs"].iloc[0] == 0:
                continue
            r = sel.iloc[0]
            rows.append([problem, method, compared,
                         f"{fmt(r['mean'])} ± {fmt(r['std'])}" if compared == "noise-free" else "–",
                         f"{fmt(r['noisy_mean'])} ± {fmt(r['noisy_std'])}"])
    return ["Noisy problems, the compared value beside the noisy best value (mean ± std):", "",
            markdown_table(["problem", "method", "compared", "noise-free at best x",
                            "noisy best"], rows), ""]


def _usable_rows(curves: pd.DataFrame, usable: pd.DataFrame):
    """Which rows of ``curves`` belong to a usable run (a boolean array)."""
    keys = pd.MultiIndex.from_arrays([usable["problem"], usable["method"],
                                      usable["run"].astype(int)])
    rows = pd.MultiIndex.from_arrays([curves["problem"], curves["method"],
                                      curves["run"].astype(int)])
    return rows.isin(keys)


# --------------------------------------------------------------------------------------------


def _held_out_section(usable: pd.DataFrame, summary: pd.DataFrame, methods: list[str],
                      reference: str) -> list[str]:
    """Per problem with held-out scenarios (``best_held_out``, e.g. ``exo-patients``' unseen
    patients): each method's answer scored on them, beside its training J, marked against the
    reference by the same tests as the table above."""
    if "held_out_mean" not in summary:
        return []
    held = pd.to_numeric(usable["best_held_out"], errors="coerce")
    scored = usable[held.notna()]
    if scored.empty:
        return []
    # the held-out J as the compared value (no known optimum there: no ties at a target)
    frame = scored.drop(columns=["value", "value_of", "ranked"], errors="ignore").assign(
        best=held[held.notna()], best_clean=math.nan, noisy=False, f_opt=math.nan)
    marks = {(r.problem, r.method): r.mark for r in stats.pairwise(frame, reference).itertuples()}
    rows = []
    for problem in scored["problem"].unique():
        for method in methods:
            sel = summary[(summary["problem"] == problem) & (summary["method"] == method)]
            if not len(sel) or sel["runs"].iloc[0] == 0:
                continue
            r = sel.iloc[0]
            mark = marks.get((problem, method))
            cell = f"{fmt(r['held_out_mean'])} ± {fmt(r['held_out_std'])}"
            if method == reference:
                cell += " (reference)"
            elif mark and mark != "n/a":
                cell += f" ({mark.replace('-', '−')})"
            rows.append([problem, method, f"{fmt(r['mean'])} ± {fmt(r['std'])}", cell,
                         fmt(r["held_out_median"])])
    return ["**Held-out scenarios.** Each run's answer scored on scenarios it never trained on "
            "(`best_held_out` in `runs.csv`, outside the budget; on `exo-patients` the held-out "
            "patients), beside the J it was tuned on; marks against the reference as above:", "",
            markdown_table(["problem", "method", "training J", "held-out J (mean ± std)",
                            "held-out median"], rows), ""]


def _unstable_lines(usable: pd.DataFrame) -> list[str]:
    """A warning naming the (problem, method) cells whose runs recommend a point that fails the
    exoskeleton's long validation walk (``best_stable`` false; see :mod:`harness.worker`)."""
    if "best_stable" not in usable:
        return []
    judged = usable[usable["best_stable"].notna()]
    bad = judged[judged["best_stable"] == False]  # noqa: E712 (a column of objects)
    if bad.empty:
        return []
    runs = judged.groupby(["problem", "method"], sort=False).size()
    counts = [f"{p} / {m}: {len(g)} of {runs[(p, m)]}"
              for (p, m), g in bad.groupby(["problem", "method"], sort=False)]
    return ["**Unstable recommendations.** These runs' best points score a J over the 2-stride "
            "walk but are stopped by the supervisor within the 10-stride validation walk "
            "(`best_stable` false in `runs.csv`): " + "; ".join(counts) + ". Their J is no "
            "result: such an admittance diverges on a longer walk.", ""]


def paper_table2(summary: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """The paper's Table 2 layout (best, mean, std per function), its numbers beside ours.

    Like for like: on a noisy function (F3) "ours" is the statistic of the noisy best values
    (``noisy_mean`` ...), because that is what the paper reports: its F3 best of 1.96e-6 is
    about the lowest of 30 x 18 030 U[0, 1) draws (1 / 540 900), not a noise-free quartic.
    """
    rows = []
    for function, published in paper.TABLE2.items():
        for statistic, index in (("best", 0), ("mean", 1), ("std", 2)):
            row = {"function": function, "statistic": statistic}
            for method in methods:
                if method in published:
                    row[f"{method} (paper)"] = published[method][index]
                sel = summary[(summary["problem"] == function) & (summary["method"] == method)]
                column = statistic
                if len(sel) and f"noisy_{statistic}" in sel and \
                        not math.isnan(float(sel[f"noisy_{statistic}"].iloc[0])):
                    column = f"noisy_{statistic}"
                row[f"{method} (ours)"] = float(sel[column].iloc[0]) if len(sel) else math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _check_equal_budgets(runs: pd.DataFrame) -> None:
    for problem, sel in runs.groupby("problem"):
        budgets = sorted(set(sel["budget"].astype(int)))
        if len(budgets) > 1:
            raise ReportError(
                f"problem {problem!r} has runs with different budgets {budgets}: the methods "
                "would not be compared at equal budgets; re-run into a fresh folder")


@dataclass
class ComparedRuns:
    """What a study's marks and ranks are computed from (:func:`compared_runs`)."""

    methods: list[str]  # the study's order, then any other stored method
    problems: list[str]
    reference: str
    usable: pd.DataFrame  # with stats.compared_values' value, value_of and ranked
    failed: pd.DataFrame
    refused: pd.DataFrame
    untied: list[str]  # the methods answering with a policy: not tied at the optimum


def compared_runs(runs: pd.DataFrame, settings: dict) -> ComparedRuns:
    """The runs of a study folder (``runs``, its ``settings``) as the report compares them;
    ``harness compare`` reads a folder through this too, so that both conclude alike."""
    methods = _ordered(settings.get("methods", []), runs["method"])
    problems = _ordered([p["name"] for p in settings.get("problems", [])], runs["problem"])
    reference = settings.get("reference")
    if reference not in methods:
        reference = default_reference(methods)
    free = policy_methods(methods, settings.get("method"))
    untied = [m for m in methods if m in free]
    usable, failed, refused = stats.split_runs(runs)
    usable = stats.compared_values(usable, bool(settings.get("ties_at_target", True)), untied)
    return ComparedRuns(methods, problems, reference, usable, failed, refused, untied)


def _ordered(preferred: list[str], present: pd.Series) -> list[str]:
    seen = list(dict.fromkeys(present))
    return [p for p in preferred if p in seen] + [p for p in seen if p not in preferred]


def _sort(frame: pd.DataFrame, problems: list[str], methods: list[str]) -> pd.DataFrame:
    if frame.empty:
        return frame
    order = frame.assign(_p=frame["problem"].map(problems.index),
                         _m=frame["method"].map(methods.index))
    return order.sort_values(["_p", "_m"]).drop(columns=["_p", "_m"]).reset_index(drop=True)


def _budgets_text(runs: pd.DataFrame) -> str:
    budgets = runs.groupby("problem", sort=False)["budget"].first().astype(int)
    if budgets.nunique() == 1:
        return str(int(budgets.iloc[0]))
    return "; ".join(f"{p}={b}" for p, b in budgets.items())


def _distinct_text(series: pd.Series) -> str:
    """The distinct non-empty values, in order of first appearance, comma-separated (the
    versions or commits that the stored runs were made with)."""
    return ", ".join(dict.fromkeys(str(v) for v in series.dropna() if str(v)))


def _first_float(series: pd.Series) -> float:
    values = series.astype(float).dropna()
    return float(values.iloc[0]) if len(values) else math.nan


def fmt(value, digits: int = 3) -> str:
    """Numbers as a researcher reads them: 3 significant digits, exponents for tiny or huge."""
    if value is None or value == "":
        return ""
    if isinstance(value, str):
        return value
    value = float(value)
    if math.isnan(value):
        return "–"
    if value == 0:
        return "0"
    if 1e3 <= abs(value) < 1e6:  # -12554 rather than -1.26e+04, as the paper prints F4
        return f"{value:.0f}"
    if 1e-3 <= abs(value) < 1e3:
        return f"{value:.{digits}g}"
    return f"{value:.{max(digits - 1, 1)}e}"


def _run_counts(pairs) -> str:
    """The numbers of runs in the tests of ``pairs``: "2", or "2–5"."""
    tested = pairs[pairs["p_value"].notna()]
    counts = sorted({*tested["n"], *tested["n_reference"]})
    return str(counts[0]) if len(counts) == 1 else f"{counts[0]}–{counts[-1]}"


def markdown_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in row) + " |"
              for row in rows]
    return "\n".join(lines)


@dataclass
class _Report:
    """What report.md says, computed by :func:`_build`; :meth:`markdown` prints its sections in
    order, each a method returning its lines."""

    settings: dict  # study.json
    folder: Path
    runs: pd.DataFrame  # every stored run of the selection
    usable: pd.DataFrame  # the compared ones (stats.compared_values: value, value_of, ranked)
    failed: pd.DataFrame
    refused: pd.DataFrame
    summary: pd.DataFrame  # as summary.csv
    pairs: pd.DataFrame  # each method against the reference (stats.pairwise)
    wtl: pd.DataFrame
    fried: dict  # stats.friedman
    board: pd.DataFrame  # as leaderboard.csv
    reference: str
    methods: list[str]
    problems: list[str]
    untied: list[str]  # the methods whose runs are not tied at the optimum (ComparedRuns)
    basis: pd.DataFrame  # stats.comparison_basis: the value compared on each problem
    curve_of: dict[str, str]  # problem -> the curves.csv column its convergence figure draws
    relative: dict[str, float]  # problem -> f_opt of the problems reported as f - f_opt
    targets: pd.DataFrame  # the tables of _anytime
    fixed_budget: pd.DataFrame
    safety: pd.DataFrame
    convergence: dict[str, Path]  # problem -> its figure
    boxes: Path
    cd: Path | None  # the critical-difference diagram, if drawn
    ecdfs: list[Path]
    table2: pd.DataFrame | None  # the paper's Table 2 beside ours, if the study asks
    outside: int = 0  # stored runs outside the selection
    note: str = ""  # the warning of an incomplete store, under the title

    def markdown(self) -> str:
        sections = (self.header, self.stored_runs, self.final_values, self.success,
                    self.ranking, self.paper_table, self.unsafe_trials, self.target_rates,
                    self.fixed_budgets, self.ecdf_figures, self.figure_links, self.files)
        return "\n".join(line for section in sections for line in section())

    @cached_property
    def value_of(self) -> dict[str, str]:
        return dict(zip(self.basis["problem"], self.basis["value_of"]))

    @cached_property
    def noisy(self) -> list[str]:
        noisy = set(self.basis.loc[self.basis["noisy"], "problem"])
        return [p for p in self.problems if p in noisy]

    @cached_property
    def known_optimum(self) -> list[str]:
        """The compared runs' problems with a known optimum (one entry per run)."""
        if "f_opt" not in self.usable:
            return []
        known = pd.to_numeric(self.usable["f_opt"], errors="coerce").notna()
        return list(self.usable.loc[known, "problem"])

    @cached_property
    def tied(self) -> bool:
        """Whether values near a known optimum tie in the marks and ranks (stats.TIE_TOL)."""
        return bool(self.settings.get("ties_at_target", True) and len(self.known_optimum) > 0)

    def _path(self, path: Path) -> str:
        return path.relative_to(self.folder).as_posix()

    def header(self) -> list[str]:
        settings, runs = self.settings, self.runs
        out = [f"# Study `{settings.get('name', self.folder.name)}`", ""]
        if self.note:
            out += [self.note, ""]
        if settings.get("description"):
            out += [settings["description"], ""]
        planned_problems = [p["name"] for p in settings.get("problems", [])] or self.problems
        return out + [
            markdown_table(["setting", "value"], [
                ["methods", ", ".join(self.methods)],
                ["problems", ", ".join(self.problems)],
                ["runs per problem x method", _cell_counts(
                    runs, planned_problems, settings.get("methods") or self.methods,
                    settings.get("runs", "?"))],
                ["budget (evaluations per run)", _budgets_text(runs)],
                ["population", str(settings.get("pop_size", "?"))],
                ["study seed", str(settings.get("seed", "?"))],
                ["reference method", self.reference],
                ["executor of the last run", str(settings.get("executor", "?"))],
                ["version / commit", f"{_distinct_text(runs['version'])} / "
                                     f"{_distinct_text(runs['commit']) or 'unknown'}"],
            ]),
            ""]

    def stored_runs(self) -> list[str]:
        failed, refused = self.failed, self.refused
        out = ["## Runs", "",
               f"{len(self.runs)} runs stored, {len(self.usable)} compared, "
               f"**{len(failed)} failed**, {len(refused)} refused (they used a number of "
               "evaluations other than the budget).", ""]
        if self.outside:
            out += [f"The folder also stores {self.outside} runs outside this selection (from an "
                    "earlier, wider `run` into it): `runs.jsonl` keeps them, to be reused if "
                    "asked for again; they are in no table or figure here.", ""]
        if len(failed):
            rows = [[r.problem, r.method, str(int(r.run)), str(r.error)[:160]]
                    for r in failed.head(20).itertuples()]
            out += [markdown_table(["problem", "method", "run", "error"], rows), ""]
            if len(failed) > 20:
                out += [f"... and {len(failed) - 20} more (see runs.csv).", ""]
        if len(refused):
            rows = [[r.problem, r.method, str(int(r.run)), str(int(r.evaluations)),
                     str(int(r.budget))] for r in refused.head(20).itertuples()]
            out += [markdown_table(["problem", "method", "run", "evaluations", "budget"], rows),
                    ""]
        return out

    def final_values(self) -> list[str]:
        """The main table (mean ± std, marked against the reference), the notes it needs
        before it, and the tables that qualify it (unstable points, held-out, noisy values)."""
        problems, methods, pairs = self.problems, self.methods, self.pairs
        out = ["## Final best value per problem", "",
               f"Mean ± std over runs; the mark compares each method with the reference "
               f"(`{self.reference}`): **+** significantly better, **−** significantly worse, "
               "**=** no significant difference (two-sided Wilcoxon rank-sum, Holm-corrected "
               "across problems, α = 0.05).", ""]
        if self.tied:
            known = sorted(set(self.known_optimum), key=problems.index)
            out += [f"Values within {stats.TIE_TOL:g} of the optimum tie: the marks and ranks "
                    f"count a run's value at or below f_opt + {stats.TIE_TOL:g} as f_opt + "
                    f"{stats.TIE_TOL:g}, so methods whose runs all reached the optimum tie, "
                    "however far below each went (the table's means and stds are of the values "
                    "themselves; the study file's `ties_at_target = false` turns this off). "
                    f"Problems with a known optimum: {', '.join(known)}."
                    + (f" The runs of {', '.join(f'`{m}`' for m in self.untied)} are not tied: "
                       "their answer is a policy, not a point of the box, and the "
                       "exoskeleton's f_opt, the best constant's J*, does not bound it."
                       if self.untied else ""), ""]
        floor = stats.smallest_holm_p(pairs)
        if floor >= stats.ALPHA and (pairs["mark"].isin(["=", "n/a"])).all():
            out += [f"With {_run_counts(pairs)} runs per method, no mark can be + or −: the "
                    f"smallest Holm-corrected p-value samples of these sizes can give is "
                    f"{floor:.2g} (more runs: `--runs`).", ""]
        if self.noisy:
            out += [_noise_note(self.noisy, self.value_of, self.basis), ""]
        if self.relative:
            out += [f"BBOB problems ({', '.join(p for p in problems if p in self.relative)}) "
                    "are reported as f − f_opt, the distance to their optimum, here, in the box "
                    "plots and in `summary.csv` (column `reported_as`); every other problem as "
                    "f.", ""]
        out += [markdown_table(["problem", *methods], self._value_rows() + [self._wtl_row()]), ""]
        out += _unstable_lines(self.usable)
        out += _held_out_section(self.usable, self.summary, methods, self.reference)
        if self.noisy:
            out += _noisy_section(self.noisy, self.value_of, self.summary, methods)
        return out

    def _value_rows(self) -> list[list[str]]:
        marks = {(r.problem, r.method): r.mark for r in self.pairs.itertuples()}
        summary, rows = self.summary, []
        for problem in self.problems:
            row = [f"{problem} (noise-free)" if self.value_of.get(problem) == stats.BEST_CLEAN
                   else f"{problem} (f − f_opt)" if problem in self.relative else problem]
            for method in self.methods:
                sel = summary[(summary["problem"] == problem) & (summary["method"] == method)]
                if not len(sel) or sel["runs"].iloc[0] == 0:
                    row.append("–")
                    continue
                cell = f"{fmt(sel['mean'].iloc[0])} ± {fmt(sel['std'].iloc[0])}"
                mark = marks.get((problem, method))
                if mark and mark != "n/a":
                    cell += f" ({mark.replace('-', '−')})"
                row.append(cell)
            rows.append(row)
        return rows

    def _wtl_row(self) -> list[str]:
        row = ["W/T/L"]
        for method in self.methods:
            rec = self.wtl[self.wtl["method"] == method]
            row.append("reference" if method == self.reference else
                       (f"{rec['wins'].iloc[0]}/{rec['ties'].iloc[0]}/{rec['losses'].iloc[0]}"
                        if len(rec) else "–"))
        return row

    def success(self) -> list[str]:
        detail = self.summary[["problem", "method", "runs", "best", "median", "worst",
                               "success_rate", "mean_evals_to_target", "ert"]]
        if not detail["success_rate"].notna().any():
            return []
        rows = [[r.problem, r.method, fmt(r.best), fmt(r.median), fmt(r.worst),
                 fmt(r.success_rate), fmt(r.mean_evals_to_target), fmt(r.ert)]
                for r in detail.itertuples() if not math.isnan(r.success_rate)]
        return ["Success (final best ≤ target, target = f_opt + 1e-8 where the optimum is known, "
                "J* + 0.1 % on the exoskeleton problems, J* their best-known J) and evaluations "
                "to the target:", "",
                markdown_table(["problem", "method", "best", "median", "worst", "success rate",
                                "mean evals to target", "ERT"], rows), ""]

    def ranking(self) -> list[str]:
        fried = self.fried
        out = ["## Ranking", ""]
        if not math.isnan(fried["p_value"]):
            near = "; tied near the optimum, as the marks" if self.tied else ""
            text = (f"Friedman test over {len(fried['problems'])} problems on the mean values "
                    f"of the table above (noise-free on noisy problems{near}): "
                    f"χ² = {fmt(fried['statistic'])}, p = {fmt(fried['p_value'])}; "
                    f"Iman–Davenport F = {fmt(fried['iman_davenport'])}, "
                    f"p = {fmt(fried['iman_davenport_p'])}. Post-hoc: Nemenyi.")
            if not fried["p_value"] < stats.ALPHA:
                text += (" The Friedman test finds no significant difference at α = 0.05, so "
                         "the post-hoc comparisons below are not evidence of one.")
            out += [text, ""]
        elif fried["note"]:
            out += [f"Friedman test: not computed ({fried['note']}).", ""]
        rows = [[str(r["position"]), r["method"], fmt(r["avg_rank"]),
                 *(str(r.get(c, "")) for c in ("wins", "ties", "losses"))]
                for r in self.board.to_dict("records")]
        out += [markdown_table(["#", "method", "average rank", "W", "T", "L"], rows), ""]
        if self.cd is not None:
            out += [f"![critical-difference diagram]({self._path(self.cd)})", ""]
        posthoc = fried["posthoc"]
        if not posthoc.empty:
            rows = [[a, *[fmt(posthoc.loc[a, b]) for b in posthoc.columns]]
                    for a in posthoc.index]
            out += ["Nemenyi post-hoc p-values:", "",
                    markdown_table(["", *posthoc.columns], rows), ""]
        return out

    def paper_table(self) -> list[str]:
        if self.table2 is None:
            return []
        cols = [c for c in self.table2.columns if c not in ("function", "statistic")]
        rows = [[r["function"], r["statistic"], *[fmt(r[c]) for c in cols]]
                for r in self.table2.to_dict("records")]
        return ["## The paper's Table 2 beside ours", "",
                f"Published numbers: {paper.CITATION} (30 runs, population 30, 300 iterations = "
                "18 030 evaluations). \"ours\" is this study's result with the same budget; on "
                "F3, as in the paper, it is the *noisy* best value (the noise-free values are in "
                "the tables above).", "",
                markdown_table(["F", "", *cols], rows), ""]

    def unsafe_trials(self) -> list[str]:
        if not len(self.safety):
            return []
        rows = [[r.problem, r.method, str(r.runs), fmt(r.mean_value),
                 f"{fmt(r.unsafe_per_run)} ({r.unsafe_total})",
                 f"{fmt(r.saturated_per_run)} ({r.saturated_total})"]
                for r in self.safety.itertuples()]
        return ["## Unsafe trials", "",
                "Per run, the trials the safety supervisor stopped as unstable (`unsafe`) and "
                "those whose actuator command reached its torque limit (`saturated`): on a "
                "wearer, trials a patient would have walked. Mean per run (total over runs); "
                "`all`: over every problem that counts them (also in `leaderboard.csv`, "
                "`safety.csv`).", "",
                markdown_table(["problem", "method", "runs", "mean value", "unsafe per run",
                                "saturated per run"], rows), ""]

    def target_rates(self) -> list[str]:
        if not len(self.targets):
            return []
        out = ["## Targets: success rates and ERT", "",
               "Per target: success rate (final compared value at or below it) / expected "
               "running time ERT (evaluations of all runs until they reached the target, or "
               "their budget, divided by the successes; Hansen and Auger), from the stored "
               "curves (`targets.csv`; `harness.profiles` defines the targets: relative, "
               "J* (1 + r), on the exoskeleton problems, to their best-known J* (`f_opt`) or, "
               "without one, to the best value any run of this study reached; f_opt + Δ on "
               "functions with a known optimum).", ""]
        for problem, sel in self.targets.groupby("problem", sort=False):
            first = sel.iloc[0]
            steps = list(dict.fromkeys(sel["step"]))
            label = "r" if first["targets"] == "relative" else "Δ"
            rows = [[method, *[f"{fmt(r.success_rate)} / {fmt(r.ert)}" for r in m.itertuples()]]
                    for method, m in sel.groupby("method", sort=False)]
            out += [f"{problem}: targets {first['targets']} to {first['basis']} "
                    f"({fmt(first['reference'])}).", "",
                    markdown_table(["method", *[f"{label} = {s}" for s in steps]], rows), ""]
        return out

    def fixed_budgets(self) -> list[str]:
        if not len(self.fixed_budget):
            return []
        tables = []
        for problem, sel in self.fixed_budget.groupby("problem", sort=False):
            budgets = sorted(set(sel["evaluations"]))
            rows = []
            for method, m in sel.groupby("method", sort=False):
                by = {int(r.evaluations): r for r in m.itertuples()}
                rows.append([method, *[
                    (f"{fmt(by[b].median)}" + (f" ({fmt(by[b].gap)})" if by[b].gap_kind else ""))
                    if b in by else "–" for b in budgets]])
            tables += [f"{problem}:", "", markdown_table(["method", *map(str, budgets)], rows), ""]
        return ["## Fixed budgets", "",
                "Median (and its gap to the optimum, where known: relative on the exoskeleton "
                "problems, f − f_opt otherwise) of the runs' best-so-far after each number of "
                "evaluations (noise-free at the incumbent on noisy problems; `fixed_budget.csv` "
                "has means and quartiles).", "", *tables]

    def ecdf_figures(self) -> list[str]:
        if not self.ecdfs:
            return []
        return ["## ECDFs", "",
                "Fraction of (run, target) pairs reached against evaluations (log axis), one "
                "line per method, as COCO and IOHprofiler draw them, with the denser target "
                "sets of `harness.profiles`.", "",
                *(f"![ECDF]({self._path(p)})" for p in self.ecdfs), ""]

    def figure_links(self) -> list[str]:
        out = ["## Figures", ""]
        if self.noisy:
            noisy = self.noisy
            drawn_clean = [p for p in noisy if self.curve_of.get(p) == stats.BEST_CLEAN]
            drawn_noisy = [p for p in noisy if p not in drawn_clean]
            text = (f"On noisy problems ({', '.join(noisy)}) the final values are the compared "
                    "ones (noise-free where the table says so).")
            if drawn_clean:
                text += (f" The convergence curves of {', '.join(drawn_clean)} show the "
                         "objective without its noise at each run's incumbent (the point of its "
                         "best noisy value so far; `best_clean` in `curves.csv`), which need not "
                         "decrease.")
            if drawn_noisy:
                text += (f" Those of {', '.join(drawn_noisy)} are the noisy best-so-far, the "
                         "values the methods saw: some of their runs were stored without "
                         "noise-free curves (before they were recorded, or with a failing "
                         "`noise_free`; `run --fresh` records them).")
            out += [text, ""]
        out += [f"![final values]({self._path(self.boxes)})", ""]
        for problem, path in self.convergence.items():
            out += [f"![convergence on {problem}]({self._path(path)})", ""]
        return out

    def files(self) -> list[str]:
        table2 = ", `paper_table2.csv`" if self.table2 is not None else ""
        return ["## Files", "",
                "- `runs.csv`: one row per run (seed, evaluations used, best value and point, "
                "status and error, wall time, version, commit; `noisy`, and `best_clean`: the "
                "objective without noise at the best point, equal to `best` on deterministic "
                "problems); `runs.jsonl` is the store it is built from.",
                "- `curves.csv`: best-so-far at log-spaced evaluation checkpoints and at the "
                "budget (`best_clean`: the objective without noise at the incumbent there, equal "
                "to `best` on deterministic problems).",
                "- `summary.csv` (`value_of` names the value its mean ... worst describe; "
                "`noisy_mean` ... `noisy_worst` are those of the noisy best on noisy problems), "
                "`tests.csv` (section column: pairwise, wtl, friedman, iman_davenport, rank, "
                f"posthoc), `leaderboard.csv`{table2}.",
                "- Rebuild with `python -m harness report DIR` (DIR: this folder); export for "
                "IOHanalyzer with `python -m harness export DIR --format iohprofiler`.", ""]
