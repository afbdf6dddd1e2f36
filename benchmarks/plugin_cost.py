"""What a user's controller file costs against the same controller inside the library.

    python benchmarks/plugin_cost.py [--sets 1000] [--duration 5] [--repeats 3] [--runs 3]
                                     [--phases mission,sweep] [--out FILE.json]

The acceptance line of the plugin issue: "the same cascaded PID as a user file and as code
inside the library run within 5 % of each other's steps/s and compile time (median of 3); a
user controller in a 1 000-set sweep keeps the sweep engine's throughput". Two arms, one
controller (`docs/examples/controllers/cascade_pid.py:controller`, the docs' worked example):

    user   --controller docs/examples/controllers/cascade_pid.py:controller: the file loaded
           by path through `sweeps.config.controllers.resolve` (imported under a private
           module name; Entry.source is the file), exactly as every command loads it
    lib    the same file imported as an ordinary module
           (`importlib.import_module("docs.examples.controllers.cascade_pid")`, a second,
           independent module object) and its `controller` put into
           `uvms_jax.controllers.REGISTRY["cascade_lib"]` for the run, then built by the name
           "cascade_lib" (resolve gives Entry.source "built-in"), as a built-in of the
           library is registered and resolved

Both arms then go through the same engine (`sweeps.config.job.build`, `sweeps.engine.mission.runner`,
`sweeps.engine.batch.evaluate`): the default preset (phoenix_smart3s), float32, one device,
no persistent compilation cache (`sweeps.engine.cache.configure(no_cache=True)`), and the
in-process caches (`jax.clear_caches()`, `mission._RUNNERS`, `batch._PROGRAMS`) cleared
before every measurement, so each repeat traces and compiles from nothing.

    mission   one closed-loop 50 s S2 mission, `runner(mission, record=False)` as `uvms
              simulate` compiles it (fast-compiling emitters): lower_s (trace + lower) and
              compile_s (`.lower()` then `.compile()`); then one warm-up call and --runs
              timed calls (block_until_ready), steps/s = control periods / median wall
    sweep     the sweep engine as `uvms sweep` runs it: --sets gain sets (K_vel, K_i drawn
              uniformly in [1, 4] x [0.1, 1], the same table for both arms) x 1 seed of S2,
              --duration s, chunk min(256, sets) (the command's default), one
              `batch.evaluate` pass; compile_s from its on_compile hook, steps/s =
              sets x control periods / (wall - compile_s) (the padding of the last chunk is
              run but not counted); also the first chunk's run time (it carries the
              executable's first call) and the steps/s of the chunks after it ("later": their
              sets x control periods over their wall, padding not counted; NaN with one chunk)

Each phase also says whether the two arms lowered to the same program: the sha1 of the
StableHLO text (`Lowered.as_text()`) of the mission program (every repeat) and of the batch
program (lowered once per arm before the sweep phase, not timed). The same text is the same
compiled program (for the mission, the compiled executables' HLO text is compared too), so
any difference in the timings is the machine's noise. Beside each wall time (what the
acceptance line is about) the table gives the process's CPU time over the same interval
(`time.process_time`, every thread): it leaves out the time spent waiting for a core on a
shared machine, so a compile's CPU time (one thread) is the steadier figure there; a run's
CPU time counts XLA's worker threads, spinning ones included, and is no steadier than its
wall time.

The arms alternate (user, lib, user, lib, ...) within each phase so the noise of a shared
machine falls on both (--order abba swaps the first arm every other repeat: user, lib, lib,
user, ..., to cancel an advantage of going first); every figure is the median over
--repeats, "user/lib" is the ratio of the medians and "pairs" the median of the ratios
of each repeat's two neighbouring runs (less sensitive to load that drifts between repeats);
1.00 = the same, within 0.95-1.05 passes the 5 % line. Prints a table (with
os.cpu_count() and the JAX device) and, with --out, writes the same results as JSON;
progress on stderr.
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import importlib
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FILE = ROOT / "docs" / "examples" / "controllers" / "cascade_pid.py"
LIB_MODULE = "docs.examples.controllers.cascade_pid"
LIB_NAME = "cascade_lib"
ARMS = ("user", "lib")


def _clear():
    """Empty every in-process cache of compiled or traced programs."""
    import jax
    from sweeps.engine import batch, mission
    mission._RUNNERS.clear()
    batch._PROGRAMS.clear()
    jax.clear_caches()
    gc.collect()


def _entries():
    """{arm: Entry} of the two arms (module notes); the lib arm's registry entry is added
    here and removed by the caller."""
    from uvms_jax.controllers import REGISTRY
    from sweeps.config.controllers import resolve
    user = resolve(f"{FILE}:controller")
    lib_module = importlib.import_module(LIB_MODULE)
    REGISTRY[LIB_NAME] = lib_module.controller
    lib = resolve(LIB_NAME)
    assert lib.builtin and not user.builtin and user.entry is not lib.entry, (user, lib)
    return {"user": user, "lib": lib}


def mission_once(model, entry, runs, dtype):
    """{lower_s, compile_s, run_s, steps_per_s} of the 50 s S2 mission of `entry`."""
    import jax
    from sweeps.engine.mission import runner
    from sweeps.config.job import build
    mis = build(model, "S2", entry, None, 50.0, dtype)
    args = (mis.gains, mis.scenario, mis.model, mis.nominal, mis.q0, mis.planner_params, None, mis.sensors)
    _clear()
    fn = runner(mis, record=False)
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    lower_s = time.perf_counter() - t0
    program = hashlib.sha1(lowered.as_text().encode()).hexdigest()
    t0, c0 = time.perf_counter(), time.process_time()
    comp = lowered.compile()
    compile_s, compile_cpu_s = time.perf_counter() - t0, time.process_time() - c0
    jax.block_until_ready(comp(*args))                   # warm-up
    ts, cs = [], []
    for _ in range(runs):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(comp(*args))
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    run_s = statistics.median(ts)
    steps = int(mis.scenario.steps)
    return {"lower_s": lower_s, "compile_s": compile_s, "compile_cpu_s": compile_cpu_s, "run_s": run_s,
            "run_cpu_s": statistics.median(cs), "steps": steps, "steps_per_s": steps / run_s,
            "program_sha1": program, "executable_sha1": hashlib.sha1(comp.as_text().encode()).hexdigest()}


def sweep_program_sha1(model, entry, table, columns, duration, dtype):
    """sha1 of the StableHLO text of the sweep engine's batch program (`batch.program`,
    lowered on the first chunk as `batch.evaluate` lowers it; not compiled)."""
    from sweeps.engine import batch
    from sweeps.engine.devices import batch_mesh, replicate, shard_leading
    from sweeps.config.job import build
    mis = build(model, "S2", entry, None, duration, dtype)
    chunk = min(256, table.shape[0])
    _clear()
    mesh = batch_mesh(chunk)
    rep = replicate((mis.gains.joints, batch.draws(mis, 1, 0, None), mis.scenario, mis.model, mis.nominal,
                     mis.q0, mis.planner_params, mis.sensors), mesh)
    vehicle = shard_leading(batch.gains_chunk(mis.gains.vehicle, table[:chunk], columns), mesh)
    text = batch.program(mis, chunk, 1).lower(vehicle, *rep).as_text()
    _clear()
    return hashlib.sha1(text.encode()).hexdigest()


def sweep_once(model, entry, table, columns, duration, dtype):
    """{compile_s, run_s, steps_per_s, missions_per_s} of one sweep-engine pass."""
    from sweeps.engine import batch
    from sweeps.config.job import build
    mis = build(model, "S2", entry, None, duration, dtype)
    n = table.shape[0]
    chunk = min(256, n)
    _clear()
    comp = {"s": 0.0, "cpu0": 0.0, "cpu_s": 0.0}

    def on_compile(s):
        if s is None:
            comp["cpu0"] = time.process_time()
        else:
            comp["s"], comp["cpu_s"] = s, time.process_time() - comp["cpu0"]
    t0, c0 = time.perf_counter(), time.process_time()
    rows, marks = 0, []                       # (rows so far, time) after each chunk
    for _, r in batch.evaluate(mis, table, columns, 1, chunk, on_compile=on_compile):
        rows += len(r)
        marks.append((rows, time.perf_counter()))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert rows == n, (rows, n)
    run_s = wall - comp["s"]
    steps = int(mis.scenario.steps)
    first_s = marks[0][1] - t0 - comp["s"]
    later = (n - marks[0][0]) * steps / (marks[-1][1] - marks[0][1]) if len(marks) > 1 else float("nan")
    return {"compile_s": comp["s"], "compile_cpu_s": comp["cpu_s"], "run_s": run_s, "run_cpu_s": cpu - comp["cpu_s"],
            "chunk": chunk, "chunks": len(marks), "steps": steps, "steps_per_s": n * steps / run_s,
            "missions_per_s": n / run_s, "first_chunk_s": first_s, "later_steps_per_s": later}


def _order(order, i):
    """The arms of repeat i: (user, lib) always (abab), or swapped on odd repeats (abba)."""
    return ARMS[::-1] if order == "abba" and i % 2 else ARMS


def _median(reps, key):
    return statistics.median(r[key] for r in reps)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=1000, help="gain sets of the sweep (1 seed each)")
    ap.add_argument("--duration", type=float, default=5.0, help="the sweep's mission length [s] (the mission phase is 50 s)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats per arm and phase (medians over them)")
    ap.add_argument("--runs", type=int, default=3, help="timed mission calls per repeat (their median)")
    ap.add_argument("--phases", default="mission,sweep")
    ap.add_argument("--order", choices=("abab", "abba"), default="abab",
                    help="abab: user first in every repeat; abba: the first arm swaps each repeat")
    ap.add_argument("--out", type=Path, default=None, help="write the results as JSON too")
    a = ap.parse_args()
    if a.sets < 1 or a.repeats < 1 or a.runs < 1 or not a.duration > 0:
        raise SystemExit("--sets, --repeats and --runs must be >= 1, --duration > 0")
    phases = a.phases.split(",")
    if set(phases) - {"mission", "sweep"}:
        raise SystemExit(f"--phases: mission and/or sweep, got {a.phases!r}")
    import jax
    from sweeps.engine import cache
    cache.configure(no_cache=True)
    import jax.numpy as jnp
    import numpy as np
    import uvms_jax as U
    from uvms_jax.controllers import REGISTRY
    from sweeps.engine.compile_options import fast
    fast()                                   # its one-off probe compile, outside the measurements
    dtype = jnp.float32
    model = U.load_preset()
    rng = np.random.default_rng(0)
    table = np.stack([rng.uniform(1.0, 4.0, a.sets), rng.uniform(0.1, 1.0, a.sets)], axis=1)
    columns = ["K_vel", "K_i"]
    res = {"benchmark": "plugin_cost", "cpu_count": os.cpu_count(), "device": str(jax.devices()[0]),
           "devices": jax.device_count(), "jax": jax.__version__, "model": model.name, "dtype": "float32",
           "repeats": a.repeats, "arms": {"user": f"{FILE.relative_to(ROOT)}:controller (resolve by path)",
                                          "lib": f"{LIB_MODULE}.controller as REGISTRY[{LIB_NAME!r}]"},
           "order": a.order}
    try:
        entries = _entries()
        if "mission" in phases:
            reps = {arm: [] for arm in ARMS}
            for i in range(a.repeats):
                for arm in _order(a.order, i):
                    r = mission_once(model, entries[arm], a.runs, dtype)
                    reps[arm].append(r)
                    print(f"mission {i + 1}/{a.repeats} {arm}: lower {r['lower_s']:.2f} s  compile "
                          f"{r['compile_s']:.2f} s  {r['steps_per_s']:.0f} steps/s", file=sys.stderr, flush=True)
            res["mission"] = _summary(reps, ("lower_s", "compile_s", "compile_cpu_s", "run_s", "run_cpu_s", "steps_per_s"),
                                      {"scenario": "S2", "duration_s": 50.0, "runs": a.runs,
                                       "steps": reps["user"][0]["steps"],
                                       "same_program": len({r["program_sha1"] for arm in ARMS for r in reps[arm]}) == 1,
                                       "same_executable": len({r["executable_sha1"] for arm in ARMS
                                                               for r in reps[arm]}) == 1})
        if "sweep" in phases:
            sha = {arm: sweep_program_sha1(model, entries[arm], table, columns, a.duration, dtype) for arm in ARMS}
            reps = {arm: [] for arm in ARMS}
            for i in range(a.repeats):
                for arm in _order(a.order, i):
                    r = sweep_once(model, entries[arm], table, columns, a.duration, dtype)
                    reps[arm].append(r)
                    print(f"sweep {i + 1}/{a.repeats} {arm}: compile {r['compile_s']:.2f} s  run {r['run_s']:.2f} s  "
                          f"{r['steps_per_s']:.0f} steps/s", file=sys.stderr, flush=True)
            res["sweep"] = _summary(reps, ("compile_s", "compile_cpu_s", "run_s", "run_cpu_s", "steps_per_s",
                                           "first_chunk_s", "later_steps_per_s"),
                                    {"scenario": "S2", "sets": a.sets, "seeds": 1, "duration_s": a.duration,
                                     "columns": columns, "chunk": reps["user"][0]["chunk"],
                                     "steps": reps["user"][0]["steps"], "program_sha1": sha,
                                     "same_program": sha["user"] == sha["lib"]})
    finally:
        REGISTRY.pop(LIB_NAME, None)
    _print(res)
    if a.out:
        a.out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"-> {a.out}")


def _summary(reps, keys, info):
    out = dict(info)
    out["repeats"] = reps
    out["median"] = {arm: {k: _median(reps[arm], k) for k in keys} for arm in ARMS}
    out["ratio_user_over_lib"] = {k: out["median"]["user"][k] / out["median"]["lib"][k] for k in keys}
    out["pair_ratio_median"] = {k: statistics.median(u[k] / l[k] for u, l in zip(reps["user"], reps["lib"]))
                                for k in keys}
    return out


def _print(res):
    print(f"plugin_cost: {res['model']}, {res['dtype']}, device {res['device']} "
          f"(x{res['devices']}), {res['cpu_count']} cores, jax {res['jax']}, median of {res['repeats']}, "
          f"order {res['order']}")
    print(f"  user = {res['arms']['user']}\n  lib  = {res['arms']['lib']}")
    print(f"  {'':18s} {'user':>10s} {'lib':>10s} {'user/lib':>9s} {'pairs':>7s}")
    sections = []
    if "mission" in res:
        m = res["mission"]
        sections.append((f"mission S2 {m['duration_s']:g} s ({m['steps']} steps, median of {m['runs']} runs):", m,
                         (("lower [s]", "lower_s", ".2f"), ("compile [s]", "compile_s", ".2f"),
                          ("  cpu [s]", "compile_cpu_s", ".2f"), ("run [s]", "run_s", ".3f"),
                          ("  cpu [s]", "run_cpu_s", ".3f"), ("steps/s", "steps_per_s", ".0f"))))
    if "sweep" in res:
        s = res["sweep"]
        sections.append((f"sweep {s['sets']} sets x 1 seed, S2 {s['duration_s']:g} s ({s['steps']} steps, "
                         f"chunk {s['chunk']}):", s,
                         (("compile [s]", "compile_s", ".2f"), ("  cpu [s]", "compile_cpu_s", ".2f"),
                          ("run [s]", "run_s", ".2f"), ("  cpu [s]", "run_cpu_s", ".2f"),
                          ("steps/s", "steps_per_s", ".0f"), ("  1st chunk [s]", "first_chunk_s", ".2f"),
                          ("  later steps/s", "later_steps_per_s", ".0f"))))
    for head, d, rows in sections:
        same = "yes" if d["same_program"] else "NO"
        if "same_executable" in d:
            same += ", same compiled HLO: " + ("yes" if d["same_executable"] else "NO")
        print(f"  {head}\n    same StableHLO program: {same}")
        for label, k, fmt in rows:
            u, l, r = d["median"]["user"][k], d["median"]["lib"][k], d["ratio_user_over_lib"][k]
            print(f"    {label:16s} {u:>10{fmt}} {l:>10{fmt}} {r:>9.3f} {d['pair_ratio_median'][k]:>7.3f}")


if __name__ == "__main__":
    main()
