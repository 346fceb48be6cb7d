"""Passive against active training, and a slice of the fitness landscape — the README's figures.

    python -m exo_env.demo [--scenario nominal] [--params 2 12 52] [--out results/exo]

Prints the interaction-torque ranges and tracking errors of passive training (no admittance)
and active training at the given parameters (default: the seed's optimum M_d = 2, B_d = 12,
K_d = 52) beside the seed's Fig. 6 ranges, and writes to ``--out``:

* ``passive_vs_active.png`` — hip and knee interaction torque and joint trajectories;
* ``landscape.png`` — log-spaced 2-D slice of J over (M_d, B_d) at the given K_d, and over
  (B_d, K_d) at the given M_d; unstable points are marked;
* ``passive_vs_active.csv`` and ``landscape.csv`` — the numbers behind them, with the version.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from . import SCENARIOS, SEED_OPTIMUM, AdmittanceTask, __version__

#: The seed's Fig. 6 interaction-torque ranges (N·m), passive -> optimised active training.
SEED_RANGES = {"hip": ((38, 74), (7, 54)), "knee": ((56, 93), (12, 56))}


def compare(task: AdmittanceTask, params) -> list[dict]:
    rows = []
    for label, run in (("passive", task.rollout(None)), ("active", task.rollout(params))):
        m = run.metrics
        row = {"training": label, "J": m["J"], "J_error": m["J_error"],
               "J_torque": m["J_torque"], "stable": m["stable"]}
        for joint in ("hip", "knee"):
            row[f"T_int_{joint}_min"] = m[f"min_T_int_{joint}"]
            row[f"T_int_{joint}_max"] = m[f"max_T_int_{joint}"]
            row[f"T_int_{joint}_rms"] = m[f"rms_T_int_{joint}"]
            row[f"error_{joint}_rms_deg"] = float(np.degrees(m[f"rms_error_{joint}"]))
        rows.append(row)
    return rows


def landscape(task: AdmittanceTask, fixed: dict, axes: tuple[str, str], n: int = 41):
    """J on an n×n log-spaced grid over two of (M_d, B_d, K_d), the third held at ``fixed``."""
    names = list(task.names)
    i, j = names.index(axes[0]), names.index(axes[1])
    gi = np.geomspace(*task.bounds[i], n)
    gj = np.geomspace(*task.bounds[j], n)
    P = np.empty((n * n, 3))
    for k, name in enumerate(names):
        if name in fixed:
            P[:, k] = fixed[name]
    A, B = np.meshgrid(gi, gj, indexing="ij")
    P[:, i], P[:, j] = A.ravel(), B.ravel()
    rows = task.evaluate(P)
    J = np.array([r["J"] for r in rows]).reshape(n, n)
    stable = np.array([r["stable"] for r in rows]).reshape(n, n)
    return gi, gj, J, stable


def plot(task, params, out: Path, grids):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    passive, active = task.rollout(None), task.rollout(params)
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    for j, joint in enumerate(("hip", "knee")):
        ax = axes[0, j]
        ax.plot(passive.t, passive.T_int[:, j], color="tab:red", label="passive training")
        ax.plot(active.t, active.T_int[:, j], color="tab:blue", label="active (admittance)")
        ax.set_title(f"{joint}: interaction torque T_int")
        ax.set_ylabel("N·m")
        ax.legend(loc="upper right", fontsize=8)
        ax = axes[1, j]
        ax.plot(active.t, np.degrees(active.q_d[:, j]), "k--", label="prescribed q_d")
        ax.plot(active.t, np.degrees(active.q_int[:, j]), color="tab:green", lw=1,
                label="wearer's intent q_int")
        ax.plot(active.t, np.degrees(active.q_r[:, j]), color="tab:orange", label="reference q_r")
        ax.plot(active.t, np.degrees(active.q_e[:, j]), color="tab:blue", lw=1,
                label="exoskeleton q_e")
        ax.set_title(f"{joint}: joint angles, active training")
        ax.set_ylabel("deg")
        ax.set_xlabel("time (s)")
        ax.legend(loc="upper right", fontsize=8)
    p = ", ".join(f"{n}={v:g}" for n, v in zip(task.names, params))
    fig.suptitle(f"{task.scenarios[0].name}: passive vs active training at {p}")
    fig.tight_layout()
    fig.savefig(out / "passive_vs_active.png", dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(grids), figsize=(6 * len(grids), 4.8))
    for ax, (axes_names, (gi, gj, J, stable)) in zip(np.atleast_1d(axes), grids.items()):
        shown = np.where(stable, J, np.nan)
        mesh = ax.pcolormesh(gi, gj, shown.T, shading="auto", cmap="viridis",
                             norm=matplotlib.colors.LogNorm())
        ax.contourf(gi, gj, (~stable).T.astype(float), levels=[0.5, 1.5], colors="lightgray")
        k = np.nanargmin(shown)
        ax.plot(gi[k // len(gj)], gj[k % len(gj)], "r*", ms=12, label="best on the slice")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(axes_names[0])
        ax.set_ylabel(axes_names[1])
        ax.legend(loc="upper right", fontsize=8)
        fig.colorbar(mesh, ax=ax, label="J (grey: unstable, penalised)")
    fig.suptitle(f"{task.scenarios[0].name}: fitness landscape slices")
    fig.tight_layout()
    fig.savefig(out / "landscape.png", dpi=110)
    plt.close(fig)


def main(argv=None):
    import pandas as pd

    parser = argparse.ArgumentParser(prog="python -m exo_env.demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="nominal", choices=sorted(SCENARIOS))
    parser.add_argument("--params", type=float, nargs=3, default=list(SEED_OPTIMUM),
                        metavar=("M_d", "B_d", "K_d"))
    parser.add_argument("--out", type=Path, default=Path("results/exo"))
    parser.add_argument("--grid", type=int, default=41, help="landscape points per axis")
    parser.add_argument("--no-plots", action="store_true")
    args = parser.parse_args(argv)

    t0 = time.perf_counter()
    task = AdmittanceTask(args.scenario)
    params = np.asarray(args.params)
    rows = compare(task, params)
    print(f"exo_env {__version__} — scenario {args.scenario!r}, active training at "
          f"M_d={params[0]:g}, B_d={params[1]:g}, K_d={params[2]:g}")
    print(f"{'':9s}{'hip T_int (N·m)':>22s}{'knee T_int (N·m)':>22s}{'RMS error hip/knee':>22s}"
          f"{'J':>8s}")
    for r in rows:
        print(f"{r['training']:9s}"
              f"{r['T_int_hip_min']:>10.1f} .. {r['T_int_hip_max']:<8.1f}"
              f"{r['T_int_knee_min']:>10.1f} .. {r['T_int_knee_max']:<8.1f}"
              f"{r['error_hip_rms_deg']:>12.2f}° /{r['error_knee_rms_deg']:.2f}°"
              f"{r['J']:>9.3f}")
    print("seed (Fig. 6, ranges of |T_int|): hip 38–74 -> 7–54 N·m, knee 56–93 -> 12–56 N·m")
    args.out.mkdir(parents=True, exist_ok=True)
    meta = {"version": __version__, "scenario": args.scenario, "params": params.tolist()}
    frame = pd.DataFrame(rows)
    frame.insert(0, "meta", json.dumps(meta))
    frame.to_csv(args.out / "passive_vs_active.csv", index=False)

    fixed = dict(zip(task.names, params))
    grids = {}
    for axes in (("M_d", "B_d"), ("B_d", "K_d")):
        grids[axes] = landscape(task, fixed, axes, n=args.grid)
    records = []
    for axes, (gi, gj, J, stable) in grids.items():
        for a, x in enumerate(gi):
            for b, y in enumerate(gj):
                records.append({"x_name": axes[0], "x": x, "y_name": axes[1], "y": y,
                                "J": J[a, b], "stable": bool(stable[a, b])})
        k = np.argmin(np.where(stable, J, np.inf))
        print(f"landscape {axes[0]}×{axes[1]}: {stable.size} points, "
              f"{(~stable).sum()} unstable, best J={J.flat[k]:.3f} at "
              f"{axes[0]}={gi[k // len(gj)]:.3g}, {axes[1]}={gj[k % len(gj)]:.3g}")
    land = pd.DataFrame(records)
    land.insert(0, "meta", json.dumps(meta))
    land.to_csv(args.out / "landscape.csv", index=False)
    if not args.no_plots:
        plot(task, params, args.out, grids)
    print(f"wrote {args.out}/ in {time.perf_counter() - t0:.1f} s")


if __name__ == "__main__":
    main()
