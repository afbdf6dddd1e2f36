"""Tuners on the clock: the gradient run against CMA-ES and random search, each curve from
its method's start with its compilation counted, the median of several runs.

    python benchmarks/tune_clock.py [--repeats 3] [--out runs/bench-tune-clock] [-- UVMS TUNE FLAGS ...]

Runs `uvms tune --baselines cmaes,random FLAGS` --repeats times, each in a fresh process with
the persistent compilation cache off (UVMS_NO_CACHE=1), so every method compiles its own
programs; within a run the methods go one after the other (gradient, then the baselines,
`time_s` of baselines.csv counted from each method's start). Writes to --out:

    rep<i>/                one `uvms tune` run each (baselines.csv, report.json, ...)
    clock.csv              method, repeat, generation, rollouts, best_loss, time_s (every run's curve)
    clock.json             per method over the repeats: median and range of the wall time, the
                           final best loss and the held-out loss of its best gains; and, per
                           baseline, the gradient's time to reach its final best loss and that
                           time over the baseline's wall time; with --baseline-seconds S among
                           the flags, "budgets": each method's held-out loss at S/4, S/2 and S
    clock.png              best loss against wall time (median of the repeats, the range
                           shaded) and against rollouts

Example (S2 at the defaults, 3 runs; ~10 min each on the 2-core CPU; with the table at equal
budgets of 60, 120 and 240 s, ~15 min each):
    python benchmarks/tune_clock.py --repeats 3 -- --scenario S2
    python benchmarks/tune_clock.py --repeats 3 -- --scenario S2 --baseline-seconds 240
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
METHODS = ("gradient", "cmaes", "random")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="runs/bench-tune-clock")
    ap.add_argument("tune", nargs=argparse.REMAINDER, help="flags for uvms tune (after --)")
    a = ap.parse_args()
    flags = [f for f in a.tune if f != "--"]
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "UVMS_NO_CACHE": "1", "PYTHONPATH": str(ROOT)}
    runs = []
    for i in range(a.repeats):
        rep = out / f"rep{i}"
        cmd = [sys.executable, "-m", "sweeps.cli", "tune", "--baselines", "cmaes,random", "--out", str(rep),
               "--quiet", *flags]
        t0 = time.perf_counter()
        subprocess.run(cmd, env=env, check=True)
        print(f"run {i}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
        runs.append(read_run(rep))
    write_curves(out / "clock.csv", runs)
    summary = summarise(runs, flags)
    (out / "clock.json").write_text(json.dumps(summary, indent=2))
    figure(out / "clock.png", runs)
    print(json.dumps(summary, indent=2))


def read_run(rep: Path) -> dict:
    """{"curves": {method: rows of baselines.csv}, "report": report.json["baselines"]}."""
    with open(rep / "baselines.csv") as f:
        rows = list(csv.DictReader(f))
    curves = {m: [{k: float(r[k]) for k in ("generation", "rollouts", "best_loss", "time_s")}
                  for r in rows if r["method"] == m] for m in METHODS}
    return {"curves": curves, "report": json.loads((rep / "report.json").read_text())["baselines"]}


def write_curves(path, runs):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["method", "repeat", "generation", "rollouts", "best_loss", "time_s"])
        for i, run in enumerate(runs):
            for m, rows in run["curves"].items():
                w.writerows([m, i, int(r["generation"]), int(r["rollouts"]), r["best_loss"], r["time_s"]]
                            for r in rows)


def _stats(xs):
    xs = [x for x in xs if x is not None]
    return {"median": float(np.median(xs)), "min": float(np.min(xs)), "max": float(np.max(xs))} if xs else None


def summarise(runs, flags) -> dict:
    out = {"flags": flags, "repeats": len(runs), "methods": {}}
    for m in METHODS:
        reps = [r["report"][m] for r in runs]
        out["methods"][m] = {k: _stats([x.get(k) for x in reps])
                             for k in ("wall_s", "final_best_loss", "holdout_loss", "rollouts")}
        if m != "gradient":
            out["methods"][m]["gradient_time_to_reach"] = _stats([x["gradient_time_to_reach"] for x in reps])
            out["methods"][m]["gradient_time_fraction"] = _stats([x["gradient_time_fraction"] for x in reps])
            out["methods"][m]["gradient_reached"] = sum(x["gradient_time_to_reach"] is not None for x in reps)
    if runs and all("budgets" in r["report"] for r in runs):          # --baseline-seconds: equal budgets
        out["budgets"] = {b: {m: {k: _stats([r["report"]["budgets"][b][m][k] for r in runs])
                                  for k in ("holdout_loss", "best_loss", "time_s")} for m in METHODS}
                          for b in runs[0]["report"]["budgets"]}
    return out


def _on_grid(rows, grid, key):
    """The best loss so far at each grid point (inf before the first record)."""
    x = np.array([r[key] for r in rows])
    y = np.array([r["best_loss"] for r in rows])
    idx = np.searchsorted(x, grid, side="right") - 1
    return np.where(idx >= 0, y[np.maximum(idx, 0)], np.inf)


def figure(path, runs):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axs = plt.subplots(1, 2, figsize=(11, 3.8), layout="constrained")
    for j, m in enumerate(METHODS):
        curves = [r["curves"][m] for r in runs if r["curves"][m]]
        if not curves:
            continue
        for ax, key in ((axs[0], "time_s"), (axs[1], "rollouts")):
            grid = np.unique(np.concatenate([[r[key] for r in c] for c in curves]))
            Y = np.array([_on_grid(c, grid, key) for c in curves])
            med = np.median(Y, axis=0)
            ax.plot(grid, med, drawstyle="steps-post", color=f"C{j}", label=f"{m} (median of {len(curves)})")
            if len(curves) > 1:
                ax.fill_between(grid, Y.min(0), Y.max(0), step="post", color=f"C{j}", alpha=0.2)
    axs[0].set_xlabel("wall time from the method's start, compilation included [s]")
    axs[1].set_xlabel("rollouts")
    for ax in axs:
        ax.set_ylabel("best tuning loss")
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
    axs[1].legend(loc="upper right", fontsize=8)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
