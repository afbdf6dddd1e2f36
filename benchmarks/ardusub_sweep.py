"""A 1 000-set sweep of the ArduSub controller at 400 Hz on the BlueROV2, against the paper's.

    python benchmarks/ardusub_sweep.py [--sets 1000] [--duration 2] [--repeats 3]
                                       [--control-dt 0.0025] [--substeps 1]
                                       [--mission docs/examples/missions/bluerov2_station.toml]
                                       [--sensors docs/examples/sensors_bluerov2.toml | --sensors none]
                                       [--controllers ardusub,proposed] [--out FILE.json]

The speed line of issue 29's acceptance: "a 1 000-set sweep of the ArduSub controller at
400 Hz on the BlueROV2 through the sweep engine, steps/s reported against the paper's
controller at the same rate". Both arms run the same plant and the same mission through the
same engine as `uvms sweep` (`sweeps.config.job.build`, `sweeps.engine.batch.evaluate`):

    plant      the bluerov2_heavy_alpha5 preset (BlueROV2 Heavy + Reach Alpha 5: 8 T200s with
               the preset's 0.05 s thruster lag and 0.27 N deadband), float32, one device, the
               control period --control-dt (0.0025 s: ArduSub's 400 Hz), --substeps plant
               steps under it, the sensors file (USBL + depth, DVL, AHRS, gyro, encoders)
    mission    the first --duration seconds of the study's station-keeping mission (a move
               to the station point under a Gauss-Markov current), 1 seed (seed 0: its
               current's noise and the sensors' noise)
    ardusub    --sets parameter sets: ATC_ANG_RLL_P, ATC_ANG_PIT_P, ATC_RAT_RLL_P, ATC_RAT_PIT_P,
               PSC_POSZ_P, PSC_VELXY_P each drawn log-uniformly in [0.5, 2] x its Sub default,
               clipped to the source's declared range
    proposed   the paper's controller: --sets sets of K_s and K_d (every entry of each, as a
               sweep column without an index sets it) drawn log-uniformly in [0.5, 2] x the
               paper's values

Each repeat starts from nothing: no persistent compilation cache
(`sweeps.engine.cache.configure(no_cache=True)`) and the in-process caches (`jax.clear_caches()`,
`mission._RUNNERS`, `batch._PROGRAMS`) cleared, so compile_s (the `on_compile` hook of
`batch.evaluate`: lower + compile of the batch program) is a cold compile, reported apart
from the run. chunk = min(256, sets) (the command's default); steps/s = sets x control
periods / (wall - compile_s): the padding of the last chunk runs but is not counted. The arms
alternate (ardusub, proposed, ardusub, ...) so a shared machine's noise falls on both;
every figure is the median over --repeats. Prints a table (os.cpu_count(), the JAX device)
and one JSON line of the medians; --out writes the whole results as JSON; progress on stderr.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _rel(path) -> str:
    """A path as the results file records it: relative to the repository when inside it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)
sys.path.insert(0, str(ROOT))

PRESET = "bluerov2_heavy_alpha5"
MISSION = ROOT / "docs" / "examples" / "missions" / "bluerov2_station.toml"
SENSORS = ROOT / "docs" / "examples" / "sensors_bluerov2.toml"
ARDUSUB_COLUMNS = ("ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_RAT_RLL_P", "ATC_RAT_PIT_P", "PSC_POSZ_P", "PSC_VELXY_P")
PROPOSED_COLUMNS = ("K_s", "K_d")


def _clear():
    """Empty every in-process cache of compiled or traced programs."""
    import jax
    from sweeps.engine import batch, mission
    mission._RUNNERS.clear()
    batch._PROGRAMS.clear()
    jax.clear_caches()
    gc.collect()


def _mission(model, controller, a, dtype):
    from sweeps.config.job import build
    from sweeps.config.mission import load
    scn = load(a.mission).scenario(dtype)
    return build(model, scn, controller, None, a.duration, dtype, control_dt=a.control_dt, substeps=a.substeps,
                 sensors=None if a.sensors is None else _rel(a.sensors))


def _table(mission, columns, sets, rng):
    """(sets, len(columns)) values log-uniform in [0.5, 2] x the mission's gain (its first
    entry for an array gain), clipped to the controller's declared bounds."""
    import numpy as np
    vehicle = mission.gains.vehicle
    cols = []
    for c in columns:
        base = float(np.asarray(getattr(vehicle, c)).reshape(-1)[0])
        v = base * np.exp(rng.uniform(np.log(0.5), np.log(2.0), sets))
        lo_hi = _bounds(mission, c)
        if lo_hi is not None:
            v = np.clip(v, *lo_hi)
        cols.append(v)
    return np.stack(cols, axis=1)


def _bounds(mission, name):
    """The ardusub parameter's declared range (None for the other controllers)."""
    if mission.controller_name != "ardusub":
        return None
    from uvms_jax.controllers.ardusub.params import PARAMS
    lo, hi = next(p for p in PARAMS if p.name == name).range
    return float(lo), float(hi)


def sweep_once(mission_fn, table, columns):
    """{compile_s, run_s, steps_per_s, ...} of one cold sweep-engine pass."""
    from sweeps.engine import batch
    _clear()
    mis = mission_fn()
    n = table.shape[0]
    chunk = min(256, n)
    comp = {"s": 0.0, "cpu0": 0.0, "cpu_s": 0.0}

    def on_compile(s):
        if s is None:
            comp["cpu0"] = time.process_time()
        else:
            comp["s"], comp["cpu_s"] = s, time.process_time() - comp["cpu0"]
    t0 = time.perf_counter()
    rows, marks, diverged = 0, [], 0
    for _, r in batch.evaluate(mis, table, list(columns), 1, chunk, on_compile=on_compile):
        rows += len(r)
        diverged += sum(bool(x.get("diverged_seeds", x.get("diverged", 0))) for x in r)
        marks.append((rows, time.perf_counter()))
    wall = time.perf_counter() - t0
    assert rows == n, (rows, n)
    run_s = wall - comp["s"]
    steps = int(mis.scenario.steps)
    later = (n - marks[0][0]) * steps / (marks[-1][1] - marks[0][1]) if len(marks) > 1 else float("nan")
    return {"compile_s": comp["s"], "compile_cpu_s": comp["cpu_s"], "run_s": run_s, "chunk": chunk,
            "chunks": len(marks), "steps": steps, "steps_per_s": n * steps / run_s, "sets_per_s": n / run_s,
            "later_steps_per_s": later, "diverged_sets": diverged}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=2.0, help="mission length [s]")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--control-dt", type=float, default=0.0025, help="control period [s] (400 Hz)")
    ap.add_argument("--substeps", type=int, default=1)
    ap.add_argument("--mission", type=Path, default=MISSION)
    ap.add_argument("--sensors", default=str(SENSORS), help="a sensors TOML, or 'none' (ideal sensors)")
    ap.add_argument("--controllers", default="ardusub,proposed")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    a.sensors = None if a.sensors.lower() == "none" else Path(a.sensors)
    arms = a.controllers.split(",")
    if a.sets < 1 or a.repeats < 1 or not a.duration > 0 or set(arms) - {"ardusub", "proposed"}:
        raise SystemExit("--sets, --repeats >= 1, --duration > 0, --controllers from ardusub,proposed")
    import jax
    from sweeps.engine import cache
    cache.configure(no_cache=True)
    import jax.numpy as jnp
    import numpy as np
    import uvms_jax as U
    from sweeps.engine.compile_options import fast
    fast()                                   # its one-off probe compile, outside the measurements
    dtype = jnp.float32
    model = U.load_preset(PRESET)
    rng = np.random.default_rng(0)
    columns = {"ardusub": ARDUSUB_COLUMNS, "proposed": PROPOSED_COLUMNS}
    tables = {arm: _table(_mission(model, arm, a, dtype), columns[arm], a.sets, rng) for arm in arms}
    res = {"benchmark": "ardusub_sweep", "cpu_count": os.cpu_count(),
           "affinity": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
           "device": str(jax.devices()[0]), "devices": jax.device_count(), "jax": jax.__version__,
           "model": model.name, "dtype": "float32", "mission": str(a.mission.relative_to(ROOT))
           if a.mission.is_absolute() and ROOT in a.mission.parents else str(a.mission),
           "sensors": None if a.sensors is None else str(a.sensors), "duration_s": a.duration,
           "control_dt": a.control_dt, "rate_hz": 1.0 / a.control_dt, "substeps": a.substeps, "sets": a.sets,
           "seeds": 1, "repeats": a.repeats, "columns": {k: list(columns[k]) for k in arms},
           "table_ranges": {arm: {c: [float(tables[arm][:, j].min()), float(tables[arm][:, j].max())]
                                  for j, c in enumerate(columns[arm])} for arm in arms}}
    reps = {arm: [] for arm in arms}
    for i in range(a.repeats):
        for arm in arms:
            r = sweep_once(lambda arm=arm: _mission(model, arm, a, dtype), tables[arm], columns[arm])
            reps[arm].append(r)
            print(f"sweep {i + 1}/{a.repeats} {arm}: compile {r['compile_s']:.2f} s  run {r['run_s']:.2f} s  "
                  f"{r['steps_per_s']:.0f} steps/s  ({r['diverged_sets']} diverged)", file=sys.stderr, flush=True)
    keys = ("compile_s", "compile_cpu_s", "run_s", "steps_per_s", "sets_per_s", "later_steps_per_s")
    res["repeats_detail"] = reps
    res["median"] = {arm: {k: statistics.median(r[k] for r in reps[arm]) for k in keys} for arm in arms}
    res["steps"] = reps[arms[0]][0]["steps"]
    res["chunk"] = reps[arms[0]][0]["chunk"]
    if len(arms) == 2:
        res["ratio_steps_per_s"] = res["median"][arms[0]]["steps_per_s"] / res["median"][arms[1]]["steps_per_s"]
    print(f"ardusub_sweep: {res['model']}, {res['dtype']}, device {res['device']} (x{res['devices']}), "
          f"{res['cpu_count']} cores, jax {res['jax']}; {a.sets} sets x 1 seed, {res['mission']} {a.duration:g} s at "
          f"{res['rate_hz']:g} Hz ({res['steps']} periods, substeps {a.substeps}), chunk {res['chunk']}, "
          f"median of {a.repeats}")
    print(f"  {'':12s} {'compile [s]':>12s} {'run [s]':>9s} {'steps/s':>10s} {'sets/s':>8s}")
    for arm in arms:
        m = res["median"][arm]
        print(f"  {arm:12s} {m['compile_s']:12.2f} {m['run_s']:9.2f} {m['steps_per_s']:10.0f} {m['sets_per_s']:8.1f}")
    if "ratio_steps_per_s" in res:
        print(f"  {arms[0]}/{arms[1]} steps/s: {res['ratio_steps_per_s']:.3f}")
    print(json.dumps({"benchmark": "ardusub_sweep", "cpu_count": res["cpu_count"], "rate_hz": res["rate_hz"],
                      "sets": a.sets, "steps": res["steps"],
                      **{f"{arm}_{k}": round(res["median"][arm][k], 3) for arm in arms
                         for k in ("steps_per_s", "compile_s", "run_s")},
                      "ratio_steps_per_s": round(res.get("ratio_steps_per_s", float("nan")), 4)}))
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"-> {a.out}")


if __name__ == "__main__":
    main()
