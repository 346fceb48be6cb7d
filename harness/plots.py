"""Figures of a study, drawn headless with matplotlib's object API (no pyplot, no display).

- ``convergence_<problem>.png``: best-so-far against evaluations, the median over runs with the
  interquartile band, per method; log-log where it suits (the distance to the optimum when the
  optimum is known, the raw value otherwise).
- ``final_values.png``: box plots of the final best values per problem and method.
- ``critical_difference.png``: the Friedman average ranks with the Nemenyi cliques
  (``scikit_posthocs.critical_difference_diagram``).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 110


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _colours(methods: list[str]) -> dict[str, tuple]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {m: cmap(i % 10) for i, m in enumerate(methods)}


def convergence(curves: pd.DataFrame, problem: str, methods: list[str], f_opt: float,
                path: Path) -> Path:
    """Median and interquartile band of best-so-far per method on one problem."""
    sel = curves[curves["problem"] == problem]
    offset = 0.0 if math.isnan(f_opt) else f_opt
    values = sel["best"].astype(float) - offset
    use_log_y = bool(len(values)) and bool((values > 0).all()) and not math.isnan(f_opt)
    if not math.isnan(f_opt) and bool(len(values)) and not use_log_y:
        use_log_y = bool((values >= 0).all())  # exact hits of the optimum: symlog below
    fig = _figure(6.4, 4.2)
    ax = fig.add_subplot()
    colours = _colours(methods)
    for method in methods:
        part = sel[sel["method"] == method]
        if part.empty:
            continue
        wide = part.pivot_table(index="evaluations", columns="run", values="best",
                                aggfunc="first").astype(float) - offset
        q = wide.quantile([0.25, 0.5, 0.75], axis=1).T
        ax.plot(q.index, q[0.5], label=method, color=colours[method], lw=1.6)
        ax.fill_between(q.index, q[0.25], q[0.75], color=colours[method], alpha=0.18, lw=0)
    ax.set_xscale("log")
    if use_log_y:
        positive = values[values > 0]
        floor = float(positive.min()) if len(positive) else 1e-300
        if (values == 0).any():  # some runs hit the optimum exactly: log is undefined at 0
            ax.set_yscale("symlog", linthresh=max(floor, 1e-300))
            ax.set_ylim(bottom=0)  # values are >= 0: no negative half
        else:
            ax.set_yscale("log")
    ax.set_xlabel("evaluations")
    ax.set_ylabel("best-so-far - f_opt" if not math.isnan(f_opt) else "best-so-far")
    ax.set_title(f"{problem}: median and interquartile range over runs")
    ax.grid(True, which="major", alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8, ncol=2)
    else:
        ax.text(0.5, 0.5, "no usable runs", ha="center", va="center", transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path)
    return path


def final_boxplots(usable: pd.DataFrame, problems: list[str], methods: list[str],
                   path: Path) -> Path:
    """One panel per problem: the final best value of every run, per method."""
    n = max(1, len(problems))
    cols = min(3, n)
    rows = math.ceil(n / cols)
    fig = _figure(4.2 * cols, 3.2 * rows)
    for i, problem in enumerate(problems):
        ax = fig.add_subplot(rows, cols, i + 1)
        sel = usable[usable["problem"] == problem]
        present = [m for m in methods if (sel["method"] == m).any()]
        data = [sel.loc[sel["method"] == m, "best"].astype(float).to_numpy() for m in present]
        if data:
            ax.boxplot(data, tick_labels=present, showfliers=True)
            flat = np.concatenate(data)
            if (flat > 0).all() and flat.max() / max(flat.min(), 1e-300) > 1e3:
                ax.set_yscale("log")
        ax.set_title(problem, fontsize=10)
        ax.tick_params(axis="x", labelrotation=45, labelsize=8)
        ax.tick_params(axis="y", labelsize=8)
    fig.suptitle("final best values (one point per run)")
    fig.tight_layout()
    fig.savefig(path)
    return path


def critical_difference(ranks: pd.Series, posthoc: pd.DataFrame, path: Path) -> Path | None:
    """The critical-difference diagram; None when there is no post-hoc matrix to draw."""
    if posthoc.empty or len(ranks) < 2:
        return None
    import scikit_posthocs as sp

    fig = _figure(7.0, 0.6 + 0.32 * len(ranks))
    ax = fig.add_subplot()
    sp.critical_difference_diagram(ranks, posthoc, ax=ax)
    ax.set_title("average rank over problems (lower is better); "
                 "bars join methods the Nemenyi test cannot tell apart", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    return path
