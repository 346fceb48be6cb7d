"""The figures of the README and docs/results.md that combine committed studies.

    python docs/figures.py rl-curves   # docs/figures/rl_curves.png

Reads only ``results/<study>/curves.csv`` and ``harness/best_known.json`` (through the
stored runs' ``f_opt``): what it draws is what the studies stored.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "results"
FIGURES = Path(__file__).resolve().parent / "figures"

#: (study, method, label, line style) of the RL learning-curve figure, on exo
RL_LINES = (
    ("rl-admittance", "ppo-admittance", "PPO, 3 030 walks", "-"),
    ("rl-admittance-long", "ppo-admittance", "PPO, 9 090 walks", "-"),
    ("rl-admittance", "sac-admittance", "SAC, 3 030 walks", "--"),
    ("rl-admittance-long", "pso", "PSO (constant), 9 090 walks", ":"),
    ("rl-admittance-long", "cmaes", "CMA-ES (constant), 9 090 walks", ":"),
)


def _runs_on_grid(curves: pd.DataFrame, grid: np.ndarray) -> np.ndarray:
    """Each run's best so far (rows) at the walks of ``grid`` (columns); NaN before its first
    point."""
    rows = []
    for _, run in curves.groupby("run"):
        run = run.sort_values("evaluations")
        at = np.searchsorted(run["evaluations"].to_numpy(), grid, side="right") - 1
        values = run["best"].to_numpy()[np.maximum(at, 0)]
        rows.append(np.where(at >= 0, values, np.nan))
    return np.array(rows)


def rl_curves() -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.5, 4.2), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    colours = {"ppo-admittance": "tab:blue", "sac-admittance": "tab:orange", "pso": "tab:green",
               "cmaes": "tab:red"}
    for study, method, label, style in RL_LINES:
        curves = pd.read_csv(RESULTS / study / "curves.csv")
        curves = curves[(curves["problem"] == "exo") & (curves["method"] == method)]
        j_star = float(pd.read_csv(RESULTS / study / "runs.csv").query("problem == 'exo'")
                       ["f_opt"].iloc[0])
        grid = np.arange(100, int(curves["evaluations"].max()) + 1, 10)
        gap = 100 * (_runs_on_grid(curves, grid) - j_star) / j_star
        colour = colours[method]
        width = 2.2 if study == "rl-admittance-long" else 1.4
        ax.plot(grid, np.nanmedian(gap, axis=0), style, color=colour, lw=width,
                label=f"{label}: median of {len(gap)} runs")
        if method == "ppo-admittance":
            low, high = np.nanpercentile(gap, [25, 75], axis=0)
            ax.fill_between(grid, low, high, color=colour,
                            alpha=0.25 if study == "rl-admittance-long" else 0.12, lw=0)
    ax.axhline(0.0, color="black", lw=0.8)
    ax.text(3200, 0.25, "J*: the best constant admittance", fontsize=8, va="bottom")
    ax.set_xlabel("simulated walks (the budget, every training walk counted)")
    ax.set_ylabel("best J so far, % from J*")
    ax.set_ylim(-6, 3)
    ax.set_xlim(0, 9090)
    ax.set_title("exo (one wearer): a learned variable admittance against the best constant",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper right")
    ax.text(0.01, 0.02, "PPO bands: quartiles over runs", transform=ax.transAxes, fontsize=7)
    FIGURES.mkdir(exist_ok=True)
    out = FIGURES / "rl_curves.png"
    fig.savefig(out, format="png")
    return out


FIGURES_BY_NAME = {"rl-curves": rl_curves}

if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in FIGURES_BY_NAME:
        sys.exit(f"usage: python docs/figures.py {{{','.join(FIGURES_BY_NAME)}}}")
    print(FIGURES_BY_NAME[sys.argv[1]]())
