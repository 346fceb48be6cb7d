"""The tables of docs/results.md that are computed from a committed study's CSV files.

    python docs/tables.py hilo            # gap to J* / unsafe trials per budget, per problem
    python docs/tables.py rl-admittance   # training and held-out J, unsafe trials, per problem
    python docs/tables.py rl-admittance-long   # the same, at three times the budget
    python docs/tables.py rl-curves       # median best J so far at points of the budget, both
    python docs/tables.py bench           # results/bench.csv as docs/performance.md shows it

Reads only ``results/<study>/`` (runs.csv, safety.csv): what it prints is what the study stored.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pandas as pd

RESULTS = Path(__file__).resolve().parent.parent / "results"


def _final_values(runs: pd.DataFrame) -> pd.Series:
    """Each run's compared value: noise-free at the recommendation on a noisy problem."""
    noisy = runs["noisy"].astype(str).str.lower() == "true"
    return runs["best_clean"].where(noisy, runs["best"]).astype(float)


def hilo(folder: Path) -> str:
    runs = pd.read_csv(folder / "runs.csv")
    runs = runs[runs["status"] == "ok"].assign(value=_final_values)
    runs["gap"] = 100 * (runs["value"] - runs["f_opt"]) / runs["f_opt"]
    safety = pd.read_csv(folder / "safety.csv").set_index(["problem", "method"])
    runs[["base", "trials"]] = runs["problem"].str.split("@", expand=True)
    settings = json.loads((folder / "study.json").read_text())
    methods = settings["methods"]
    out = []
    for base in dict.fromkeys(p["name"].split("@")[0] for p in settings["problems"]):
        sel = runs[runs["base"] == base]
        budgets = sorted(set(sel["trials"].astype(int)))
        out += [f"{base}: median gap to J* (%) / unsafe trials per run (mean)", "",
                "| method | " + " | ".join(f"{b} trials" for b in budgets) + " |",
                "| --- |" + " --- |" * len(budgets)]
        for method in methods:
            cells = []
            for b in budgets:
                cell = sel[(sel["trials"] == str(b)) & (sel["method"] == method)]
                unsafe = safety.loc[(f"{base}@{b}", method), "unsafe_per_run"]
                cells.append(f"{cell['gap'].median():.2f} / {unsafe:.1f}")
            out.append(f"| {method} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def rl_admittance(folder: Path) -> str:
    runs = pd.read_csv(folder / "runs.csv")
    runs = runs[runs["status"] == "ok"]
    settings = json.loads((folder / "study.json").read_text())
    out = ["| problem | method | J (mean ± std) | best / median / worst | held-out J (mean ± std) "
           "| unsafe trials per run |", "| --- | --- | --- | --- | --- | --- |"]
    cells = [(p["name"], m) for p in settings["problems"] for m in settings["methods"]]
    for problem, method in cells:
        g = runs[(runs["problem"] == problem) & (runs["method"] == method)]
        best, held = g["best"].astype(float), g["best_held_out"].astype(float)
        held_text = f"{held.mean():.3f} ± {held.std():.3f}" if held.notna().all() else "–"
        out.append(f"| {problem} | {method} | {best.mean():.4f} ± {best.std():.4f} | "
                   f"{best.min():.4f} / {best.median():.4f} / {best.max():.4f} | "
                   f"{held_text} | {g['unsafe_trials'].mean():.1f} |")
    return "\n".join(out)


def rl_curves(folder: Path) -> str:
    """The median over runs of the best J so far on exo, at points of the budget that the
    studies' curves store (and at each study's budget), for each method of ``rl-admittance``
    and ``rl-admittance-long``."""
    out = ["| study | method | " + " | ".join(f"{w:,} walks".replace(",", " ") for w in CHECKPOINTS)
           + " | at the budget |", "| --- | --- |" + " --- |" * (len(CHECKPOINTS) + 1)]
    for name in ("rl-admittance", "rl-admittance-long"):
        curves = pd.read_csv(folder / name / "curves.csv")
        curves = curves[curves["problem"] == "exo"]
        for method, g in curves.groupby("method", sort=False):
            budget = int(g["evaluations"].max())
            cells = []
            for walks in (*CHECKPOINTS, budget):
                at = g[g["evaluations"] == walks]
                cells.append(f"{at['best'].median():.4f}" if len(at) == g["run"].nunique()
                             else "–")  # (a point this study's curves do not store)
            cells[-1] += f" ({budget:,})".replace(",", " ")
            out.append(f"| {name} | {method} | " + " | ".join(cells) + " |")
    return "\n".join(out)


#: the points of rl_curves, in walks (evaluations of exo): points the studies' curves store
#: (checkpoints_per_decade = 10: 10^(k/10), rounded)
CHECKPOINTS = (1000, 1995, 2512, 5012, 6310, 7943)


def bench(path: Path) -> str:
    rows = pd.read_csv(path, comment="#", keep_default_na=False)

    def number(value) -> str:
        if value == "":
            return "—"
        v = float(value)
        return f"{v:,.0f}" if abs(v) >= 100 else f"{v:.3g}"

    out = ["| figure | value | baseline (same run) | ratio | target | result |",
           "| --- | --- | --- | --- | --- | --- |"]
    for r in rows.itertuples():
        base = (f"{r.baseline_what}: {number(r.baseline)}"
                if r.baseline_what not in ("", "-") else "—")
        ratio = (f"{float(r.ratio):,.0f}×" if abs(float(r.ratio)) >= 1000 else
                 f"{float(r.ratio):.3g}×") if r.ratio not in ("", "-") else "—"
        out.append(f"| {r.figure} | {number(r.value)} {r.unit} | {base} | {ratio} | {r.target} "
                   f"| {r.result} |")
    return "\n".join(out)


TABLES = {"hilo": hilo, "rl-admittance": rl_admittance, "rl-admittance-long": rl_admittance,
          "rl-curves": rl_curves, "bench": bench}

if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1] not in TABLES:
        sys.exit(f"usage: python docs/tables.py {{{','.join(TABLES)}}}")
    name = sys.argv[1]
    where = {"bench": RESULTS / "bench.csv", "rl-curves": RESULTS}.get(name, RESULTS / name)
    print(TABLES[name](where))
