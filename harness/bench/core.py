"""What every bench figure shares: its settings, its table row, the timing (interleaved repeats,
medians) and the table and CSV it is written to."""

from __future__ import annotations

import csv
import importlib.metadata
import io
import math
import os
import statistics
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_OUT = Path("results") / "bench.csv"
COLUMNS = ("id", "figure", "value", "unit", "baseline", "baseline_what", "ratio", "target",
           "result", "repeats", "note")
SEED = 2025
F1_DIM, F1_BUDGET, POP = 30, 18030, 30
STUDY, STUDY_RUNS = "paper-table2", 10


@dataclass
class Settings:
    quick: bool
    cores: int
    repeats: int
    exo_batch: int
    ref_episodes: int
    env_steps: int
    vec_envs: int
    vec_steps: int
    mealpy_repeats: int
    study_args: tuple[str, ...]
    fresh_repeats: int

    @classmethod
    def make(cls, quick: bool, repeats: int | None, study_runs: int | None = None) -> Settings:
        cores = usable_cores()
        if quick:
            return cls(quick, cores, repeats or 3, 128, 1, 2000, 64, 40, 1,
                       ("--runs", str(study_runs or 1), "--problems", "F1", "--methods", "izoa",
                        "pso"), repeats or 1)
        return cls(quick, cores, repeats or 5, 512, 3, 10000, 64, 1000, 3,
                   ("--runs", str(study_runs or STUDY_RUNS)), repeats or 3)


@dataclass
class Row:
    id: str
    figure: str
    value: float | None
    unit: str
    baseline: float | None = None
    baseline_what: str = ""
    ratio: float | None = None
    target: str = ""
    result: str = "INFO"  # PASS, FAIL, INFO (no target) or ERROR (could not be measured)
    repeats: str = ""
    note: str = ""
    baseline_unit: str | None = None  # (None: the value's unit)


@dataclass
class Bench:
    settings: Settings
    rows: list[Row] = field(default_factory=list)

    def add(self, row: Row) -> None:
        self.rows.append(row)
        print(f"  {row.figure}: {fmt(row.value)} {row.unit}"
              + (f" vs {fmt(row.baseline)} -> {fmt(row.ratio)}x" if row.ratio is not None else "")
              + f"  [{row.result}]", file=sys.stderr, flush=True)



# ------------------------------------------------------------------------------------ timing


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def median(values: Sequence[float]) -> float:
    return float(statistics.median(values))


def fmt(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    ax = abs(x)
    if ax >= 100:
        return f"{x:,.0f}"
    if ax >= 10:
        return f"{x:.1f}"
    if ax >= 0.1:
        return f"{x:.2f}"
    return f"{x:.3g}"


def spread(values: Sequence[float]) -> str:
    return f"{len(values)}: {fmt(min(values))}..{fmt(max(values))}"


def judge(ok: bool) -> str:
    return "PASS" if ok else "FAIL"


def timed(fn: Callable[[], Any]) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def interleaved(fns: dict[str, Callable[[], Any]], repeats: int) -> dict[str, list[float]]:
    """Wall times of each function, ``repeats`` rounds of A B C ..."""
    times: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(repeats):
        for name, fn in fns.items():
            times[name].append(timed(fn))
    return times


def version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def loadavg() -> str:
    try:
        return " ".join(f"{v:.2f}" for v in os.getloadavg())
    except OSError:
        return "unknown"



# ------------------------------------------------------------------------------------- output


def table(rows: Sequence[Row]) -> str:
    header = ("figure", "value", "baseline", "ratio", "target", "result")
    lines = [(r.figure, f"{fmt(r.value)} {r.unit}",
              f"{fmt(r.baseline)} {_baseline_unit(r) if r.baseline is not None else ''}".strip(),
              f"{fmt(r.ratio)}x" if r.ratio is not None else "-", r.target, r.result)
             for r in rows]
    widths = [max(len(h), *(len(line[i]) for line in lines)) if lines else len(h)
              for i, h in enumerate(header)]
    line = " | ".join(f"{{:<{w}}}" for w in widths)
    out = [line.format(*header), "-+-".join("-" * w for w in widths)]
    out += [line.format(*cells) for cells in lines]
    return "\n".join(out)


def _baseline_unit(row: Row) -> str:
    return row.unit if row.baseline_unit is None else row.baseline_unit


def _num(x: float | None) -> str:
    return "" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.6g}"


def write_csv(path: Path, rows: Sequence[Row], info: dict[str, str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    buffer = io.StringIO()
    buffer.write("# python -m harness bench: each figure a ratio against a baseline measured in "
                 "the same run\n")
    for key, value in info.items():
        buffer.write(f"# {key}: {value}\n")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow([r.id, r.figure, _num(r.value), r.unit, _num(r.baseline), r.baseline_what,
                         _num(r.ratio), r.target, r.result, r.repeats,
                         r.note.replace("#", "no.")])
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(buffer.getvalue())
    tmp.replace(path)


def read_csv(path: str | Path) -> list[dict[str, str]]:
    """The rows of a bench CSV (the ``#`` lines skipped)."""
    lines = [line for line in Path(path).read_text().splitlines() if not line.startswith("#")]
    return list(csv.DictReader(lines))
