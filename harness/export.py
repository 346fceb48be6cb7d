"""``harness export DIR --format iohprofiler``: the stored curves in IOHprofiler's data format.

The layout is the one the ``ioh`` package's ``Analyzer`` logger writes (format version 0.4) and
IOHanalyzer reads: one folder per method (IOHanalyzer's "algorithm"), in it, per problem, a meta
file ``IOHprofiler_f<id>_<name>.json`` and the data file
``data_f<id>_<name>/IOHprofiler_f<id>_DIM<d>.dat``, in which every run is a block headed
``evaluations raw_y`` with one line per improvement of the best-so-far value.

Problems get ids 1, 2, ... in the study's order (BBOB problems keep their own function id). The
improvements are those visible at the stored checkpoints (log-spaced, ~10 per decade, and the
budget), so fixed-target plots are as fine as those checkpoints; every run ends with a line at
its last evaluation. Failed and refused runs are left out, as in the report.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pandas as pd

from harness import stats
from harness.plots import safe_name
from harness.store import Store, atomic_write_text, read_runs

FORMATS = ("iohprofiler",)
FORMAT_VERSION = "0.4.2"


def export(folder: str | Path, *, fmt: str = "iohprofiler", out: str | Path | None = None) -> Path:
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; valid choices: {', '.join(FORMATS)}")
    folder = Path(folder)
    out = Path(out) if out is not None else folder / "iohprofiler"
    runs, curves = read_runs(folder)
    settings = Store(folder).read_settings()
    usable, _, _ = stats.split_runs(runs)
    problem_order = [p["name"] for p in settings.get("problems", [])]
    problems = problem_order + sorted(set(usable["problem"]) - set(problem_order))
    kinds = {p["name"]: p for p in settings.get("problems", [])}
    for method, by_method in usable.groupby("method", sort=False):
        for index, problem in enumerate(problems, start=1):
            sel = by_method[by_method["problem"] == problem].sort_values("run")
            if sel.empty:
                continue
            spec = kinds.get(problem, {})
            fid = spec.get("options", {}).get("fid", index) if spec.get("kind") == "bbob" \
                else index
            instance = spec.get("options", {}).get("instance", 1)
            _write_problem(out / safe_name(method), method, problem, int(fid), int(instance),
                           sel, curves, settings.get("name", folder.name))
    return out


def _write_problem(root: Path, method: str, problem: str, fid: int, instance: int,
                   sel: pd.DataFrame, curves: pd.DataFrame, study: str) -> None:
    name = safe_name(problem)
    dim = int(sel["dim"].iloc[0])
    data_rel = f"data_f{fid}_{name}/IOHprofiler_f{fid}_DIM{dim}.dat"
    blocks, run_meta = [], []
    mine = curves[(curves["problem"] == problem) & (curves["method"] == method)]
    for rec in sel.itertuples():
        curve = mine[mine["run"] == rec.run].sort_values("evaluations")
        lines, best = ["evaluations raw_y"], math.inf
        for evals, value in zip(curve["evaluations"], curve["best"].astype(float)):
            if value < best:
                lines.append(f"{int(evals)} {value:.10e}")
                best = value
        last = int(rec.evaluations)
        if not lines[-1].startswith(f"{last} "):
            lines.append(f"{last} {float(rec.best):.10e}")
        blocks.append("\n".join(lines))
        first_hit = curve[curve["best"].astype(float) <= float(rec.best)]["evaluations"]
        run_meta.append({
            "instance": instance, "evals": last,
            "best": {"evals": int(first_hit.iloc[0]) if len(first_hit) else last,
                     "y": float(rec.best), "x": json.loads(rec.best_x)},
        })
    meta = {
        "version": FORMAT_VERSION, "suite": f"harness:{study}", "function_id": fid,
        "function_name": problem, "maximization": False,
        "algorithm": {"name": method, "info": f"exo-admittance-toolkit study {study}"},
        "attributes": ["evaluations", "raw_y"],
        "scenarios": [{"dimension": dim, "path": data_rel, "runs": run_meta}],
    }
    atomic_write_text(root / f"IOHprofiler_f{fid}_{name}.json", json.dumps(meta, indent=1) + "\n")
    atomic_write_text(root / data_rel, "\n".join(blocks) + "\n")
