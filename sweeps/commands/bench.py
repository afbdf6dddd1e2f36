"""`uvms bench`: open-loop plant throughput, compile time, and the NumPy + Pinocchio baseline.

One step = one control period (dt = 0.01 s) with all its plant sub-steps. The batch is
laid out with trailing batch axes (see `uvms_jax.spatial`) and run as one `lax.scan`
under one `jit`, sharded over every device (on a CPU: one host device per core). Compile
time is measured separately (lower + compile); throughput is the median of `--repeats`
timed runs after compilation.

The baseline (`sweeps/baseline.py`) steps the same model one state at a time in NumPy with
Pinocchio's C++ for the rigid terms, with the SAME integrator and sub-steps as the JAX
rows, single-threaded, in the same process; it is checked to agree with the JAX dynamics
(float64) before it is timed. `pinocchio.aba` on the dry rigid model, one Python call per
evaluation, bounds any Pinocchio-based loop from above: evals/s, and steps/s = evals/s /
(stages x sub-steps). Ratios are reported in total and per core (JAX rows: the process's
cores on a CPU; baseline and aba: 1 core).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time

import numpy as np

from ..config.models import resolve_model
from ..errors import UsageError
from .flags import DEFAULT_METHOD, DEFAULT_SUBSTEPS, METHODS, common, current_model_flag
from ..engine.baseline import NAMES, STAGES      # NumPy only at import; Pinocchio is imported when used
from ..output import device, out_dir, write_json, write_manifest
from ..progress import Progress, cache_hint

DT = 0.01
CURRENT = (0.3, 0.1, 0.5)     # m/s, inertial: exercises the relative-velocity terms
CHECK_ACC = (0.05, -0.02, 0.04)   # m/s², the agreement check only: exercises the flow-acceleration terms
CL_SPREAD = {"current_scale": 0.2, "current_phase": 0.5}   # closed-loop seeds: σ of log-scale, phase [rad]


def add_parser(sub):
    """The `uvms bench` subparser (its defaults stated in --help)."""
    b = sub.add_parser("bench", help="plant steps per second vs batch size; writes bench.json",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=f"Open-loop plant throughput (one step = one control period of {DT} s with\n"
                                   "all its sub-steps) after compilation, median of --repeats runs, compile\n"
                                   "time reported separately, against a per-step NumPy loop of the same model\n"
                                   "with Pinocchio for the rigid-body terms (same integrator and sub-steps,\n"
                                   "single-threaded, same process) and against pinocchio.aba on the dry model\n"
                                   "(a bound on any Pinocchio loop). Ratios in total and per core. Writes\n"
                                   "bench.json to --out (default runs/bench).",
                       epilog="Example (a quick run: batches 1 and 64, float32, no baseline):\n"
                              "  uvms bench --batches 1,64 --dtypes float32 --steps 20 --repeats 1 "
                              "--baseline-steps 0 --aba-evals 0 --out runs/example-bench\n\n"
                              "Model files: docs/formats.md")
    b.add_argument("--batches", default="1,64,1024,8192",
                   help="comma-separated batch sizes (default 1,64,1024,8192; '' skips the plant rows)")
    b.add_argument("--dtypes", default="float32,float64",
                   help="comma-separated: float32, float64 (default float32,float64)")
    b.add_argument("--steps", type=int, default=200, help="control periods per timed run (default 200)")
    b.add_argument("--repeats", type=int, default=5, help="timed runs per point, the median reported (default 5)")
    b.add_argument("--integrator", default=DEFAULT_METHOD, choices=METHODS,
                   help=f"integrator of the JAX rows and of the baseline: rk4, rk2 (Heun), euler "
                        f"(semi-implicit) (default {NAMES[DEFAULT_METHOD]})")
    b.add_argument("--substeps", type=int, default=DEFAULT_SUBSTEPS,
                   help=f"plant sub-steps per control period, JAX rows and baseline (default {DEFAULT_SUBSTEPS})")
    b.add_argument("--baseline-steps", type=int, default=500,
                   help="control periods per timed run of the NumPy + Pinocchio baseline, median of 3 "
                        "(default 500; 0 skips it)")
    b.add_argument("--aba-evals", type=int, default=20000,
                   help="pinocchio.aba calls per timed loop, median of 3 (default 20000; 0 skips it)")
    current_model_flag(b)
    b.add_argument("--closed-loop", action="store_true",
                   help="also time closed-loop S2 missions (proposed) through the sweep engine vs one by one "
                        "(default off)")
    b.add_argument("--cl-sets", type=int, default=1000, help="closed loop: gain sets (default 1000)")
    b.add_argument("--cl-seeds", type=int, default=4,
                   help="closed loop: seeds per set, each a different draw of the current (amplitude "
                        "log-scale σ 0.2, phase σ 0.5 rad) (default 4)")
    b.add_argument("--cl-duration", type=float, default=50.0, help="closed loop: mission length [s] (default 50)")
    b.add_argument("--cl-single", type=int, default=4, help="closed loop: missions timed one by one (default 4)")
    common(b)
    return b


def _ints(text, flag):
    try:
        vals = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{flag} must be comma-separated integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise UsageError(f"{flag} needs positive integers, got {text!r}")
    return vals


def host_cores() -> int:
    """CPU cores this process may use."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def jax_cores() -> int | None:
    """Cores behind the JAX rows: the process's cores on a CPU platform, None on an accelerator."""
    import jax
    return host_cores() if jax.devices()[0].platform == "cpu" else None


def _initial_states(model, batch, dtype, seed=0):
    """A batch of nearby initial states (trailing batch axis), so lanes are not identical."""
    import jax.numpy as jnp
    import uvms_jax as u
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q0 = np.asarray(model.arm.q0, float)                 # the model file's nominal pose
    cast = lambda a: jnp.asarray(a, dtype)
    return u.State(p=cast(rng.normal(0, 0.1, (3, batch))), quat=cast(np.tile([[1.0], [0], [0], [0]], batch)),
                   nu=cast(rng.normal(0, 0.05, (6, batch))), q=cast(q0[:, None] + rng.normal(0, 0.1, (n, batch))),
                   qd=cast(rng.normal(0, 0.05, (n, batch))))


def measure_plant(model, batch, dtype, steps, repeats, method=DEFAULT_METHOD, substeps=1, flow=1.0):
    """(steps_per_s, compile_s, finite, devices) of `steps` open-loop control periods at `batch`."""
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import integrators
    from ..engine.devices import batch_mesh, replicate, shard_trailing
    mesh = batch_mesh(batch)
    m = replicate(u.broadcast_model(u.cast(model, dtype), 1), mesh)
    s0 = shard_trailing(_initial_states(model, batch, dtype), mesh)
    tau = shard_trailing(jnp.zeros((model.nv, batch), dtype), mesh)
    current = replicate(u.Current(velocity=jnp.asarray(CURRENT, dtype)[:, None], acceleration=jnp.zeros((3, 1), dtype),
                                  flow_forces=jnp.asarray(flow, dtype)), mesh)

    def run(m, s, tau, current):
        return integrators.rollout(m, s, tau, DT, steps, current, method, substeps)

    t0 = time.perf_counter()
    compiled = jax.jit(run).lower(m, s0, tau, current).compile()
    compile_s = time.perf_counter() - t0
    out = compiled(m, s0, tau, current)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(m, s0, tau, current)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    finite = bool(np.all(np.isfinite(np.asarray(out.p))))
    return batch * steps / statistics.median(times), compile_s, finite, mesh.size


def baseline_state(model):
    """Lane 0 of `_initial_states` as the baseline's x = (p, quat, ζ, q) (float64), and the JAX State."""
    import jax
    s = jax.tree_util.tree_map(lambda a: a[..., 0], _initial_states(model, 1, np.float64))
    x = (np.asarray(s.p, float), np.asarray(s.quat, float),
         np.concatenate([np.asarray(s.nu, float), np.asarray(s.qd, float)]), np.asarray(s.q, float))
    return x, s


def agreement(model, plant, flow=1.0):
    """max |ζ̇_jax − ζ̇_baseline| / max |ζ̇_baseline| at the initial state under the bench
    current plus an acceleration CHECK_ACC (float64 JAX: x64 must be on)."""
    import jax.numpy as jnp
    import uvms_jax as u
    x, s = baseline_state(model)
    tau = np.linspace(-5.0, 5.0, model.nv)
    vc, ac = np.asarray(CURRENT), np.asarray(CHECK_ACC)
    ours = np.asarray(u.forward_dynamics(u.cast(model, jnp.float64), s, jnp.asarray(tau),
                                         u.Current(jnp.asarray(vc), jnp.asarray(ac), jnp.asarray(flow))))
    base = plant.forward_dynamics(*x, tau, vc, ac, flow)
    return float(np.abs(ours - base).max() / max(np.abs(base).max(), 1e-300))


def measure_baseline(model, steps, method=DEFAULT_METHOD, substeps=1, flow=1.0, repeats=3):
    """The NumPy + Pinocchio loop, one state, float64, single-threaded: a dict with
    steps_per_s, evals_per_s, agreement_rel (checked before timing), integrator, cores."""
    from ..engine.baseline import NumpyPinocchioPlant
    plant = NumpyPinocchioPlant(model)
    agree = agreement(model, plant, flow)
    x, _ = baseline_state(model)
    tau, current = np.zeros(model.nv), (np.asarray(CURRENT), np.zeros(3), flow)
    times = []
    for _ in range(repeats):
        y = x
        t0 = time.perf_counter()
        for k in range(steps):
            y = plant.step(y, tau, DT, current, method, substeps, k * DT)
        times.append(time.perf_counter() - t0)
    sps = steps / statistics.median(times)
    return {"what": f"numpy+pinocchio plant loop, {NAMES[method]} x{substeps}, batch 1, float64",
            "integrator": method, "substeps": substeps, "cores": 1, "steps_per_s": sps,
            "evals_per_s": sps * STAGES[method] * substeps, "agreement_rel": agree,
            "finite": bool(all(np.all(np.isfinite(a)) for a in y))}


def measure_aba(model, evals, method=DEFAULT_METHOD, substeps=1):
    """pinocchio.aba on the dry rigid model: evals/s and the steps/s it bounds."""
    from ..engine.baseline import aba_evals_per_s
    eps = aba_evals_per_s(model, evals)
    return {"what": "pinocchio.aba on the dry rigid model (vacuum, gravity), one Python call per "
                    "evaluation: a bound on any Pinocchio-based loop", "cores": 1, "evals_per_s": eps,
            "integrator": method, "substeps": substeps, "steps_per_s": eps / (STAGES[method] * substeps)}


def cl_spec():
    """The closed-loop seeds' disturbance spread (distinct current draws per seed)."""
    from uvms_jax import scenarios
    return scenarios.DisturbanceSpec(**CL_SPREAD)


def measure_closed_loop(model, sets, seeds, duration, single, dtype=np.float32, current_model=None):
    """Closed-loop S2 missions with the proposed controller: `sets` gain sets (K_s spread
    over 1000..4000) x `seeds` distinct disturbance draws (`CL_SPREAD`) through the batch
    engine of `uvms sweep`, start-up and compilation included, against `single` of the same
    missions run one by one through the single-run path (`uvms simulate`'s jitted runner;
    compile excluded, extrapolated per mission). Returns a dict of the figures."""
    import jax
    import jax.numpy as jnp
    from ..engine import batch
    from ..engine.mission import run as run_mission, runner
    from ..config.job import build
    t0 = time.perf_counter()
    m = build(model, "S2", "proposed", None, duration, dtype, current_model)
    table = np.linspace(1000.0, 4000.0, sets)[:, None]
    spec = cl_spec()
    for _ in batch.evaluate(m, table, ["K_s"], seeds, min(sets, 256), spec=spec):
        pass
    wall = time.perf_counter() - t0
    steps = int(m.scenario.steps)
    dists = batch.draws(m, seeds, 0, spec)
    dist = lambda i: jax.tree_util.tree_map(lambda a: a[i % seeds], dists)
    fn = runner(m, record=False)
    jax.block_until_ready(run_mission(m, record=False, dist=dist(0), fn=fn)[0])        # compile
    t1 = time.perf_counter()
    for i, k in enumerate(table[:single, 0]):
        g = dataclasses.replace(m.gains, vehicle=dataclasses.replace(m.gains.vehicle, K_s=jnp.full(6, k, dtype)))
        jax.block_until_ready(fn(g, m.scenario, m.model, m.nominal, m.q0, m.planner_params, dist(i))[0])
    per_mission = (time.perf_counter() - t1) / single
    batch_sps = sets * seeds * steps / wall
    single_sps = steps / per_mission
    return {"sets": sets, "seeds": seeds, "seed_spread": dict(CL_SPREAD), "duration": duration, "wall_s": wall,
            "steps_per_s": batch_sps, "single_steps_per_s": single_sps, "ratio": batch_sps / single_sps,
            "single_estimated_wall_s": per_mission * sets * seeds}


def _ratios(sps, cores, ref, key):
    """{speedup_vs_<key>, speedup_vs_<key>_per_core} of a JAX row against a 1-core reference."""
    if not ref:
        return {}
    r = sps / ref["steps_per_s"]
    return {f"speedup_vs_{key}": r, f"speedup_vs_{key}_per_core": r / cores if cores else None}


def _check(args):
    """Validated (batches, dtypes) of the arguments (UsageError otherwise)."""
    batches = _ints(args.batches, "--batches") if args.batches else []
    dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    for d in dtypes:
        if d not in ("float32", "float64"):
            raise UsageError(f"--dtypes: unknown dtype {d!r} (float32 or float64)")
    for flag in ("steps", "repeats", "substeps"):
        if getattr(args, flag) < 1:
            raise UsageError(f"--{flag} must be >= 1")
    if args.baseline_steps < 0 or args.aba_evals < 0:
        raise UsageError("--baseline-steps and --aba-evals must be >= 0")
    if args.closed_loop and (min(args.cl_sets, args.cl_seeds, args.cl_single) < 1 or not args.cl_duration > 0):
        raise UsageError("--cl-sets, --cl-seeds, --cl-single must be >= 1 and --cl-duration > 0")
    return batches, dtypes


def _references(model, args, flow, say):
    """(baseline, pinocchio_aba) dicts, or None each when skipped (Pinocchio missing: one line);
    each timed inside a progress phase."""
    from ..engine.baseline import pinocchio_missing
    if args.baseline_steps == 0 and args.aba_evals == 0:
        return None, None
    missing = pinocchio_missing()
    if missing:
        say(f"  baseline and pinocchio.aba rows skipped: {missing}")
        return None, None
    baseline = aba = None
    method, sub = args.integrator, args.substeps
    if args.baseline_steps > 0:
        with Progress(say).phase(f"baseline NumPy + Pinocchio: agreement check, then 3 x {args.baseline_steps} steps"):
            baseline = measure_baseline(model, args.baseline_steps, method, sub, flow)
        say(f"  baseline NumPy + Pinocchio, {NAMES[method]} x{sub}, batch 1, float64, 1 core: "
            f"{baseline['steps_per_s']:10.4g} steps/s ({baseline['evals_per_s']:.4g} evals/s; "
            f"agrees with uvms_jax to {baseline['agreement_rel']:.1e})")
    if args.aba_evals > 0:
        with Progress(say).phase(f"pinocchio.aba: 3 x {args.aba_evals} calls"):
            aba = measure_aba(model, args.aba_evals, method, sub)
        say(f"  pinocchio.aba, dry model, 1 core: {aba['evals_per_s']:.4g} evals/s = "
            f"{aba['steps_per_s']:.4g} steps/s at {STAGES[method] * sub} evals/step (bound on any Pinocchio loop)")
    return baseline, aba


def _row_line(row):
    """The printed line of one plant row."""
    line = (f"  {row['dtype']} batch {row['batch']:6d}: {row['steps_per_s']:10.4g} steps/s   "
            f"compile {row['compile_s']:5.1f} s")
    for key, name in (("baseline", "baseline"), ("aba", "aba")):
        if f"speedup_vs_{key}" in row:
            pc = row[f"speedup_vs_{key}_per_core"]
            line += f"   x{row[f'speedup_vs_{key}']:.3g} {name}" + (f" (x{pc:.3g} per core)" if pc else "")
    return line + ("" if row["finite"] else "   NON-FINITE")


def run(args) -> int:
    import jax
    from uvms_jax.types import flow_forces_of
    batches, dtypes = _check(args)
    # float64 is needed for the float64 rows and for the baseline agreement check (a runtime
    # choice of this command, never an import side effect; the library never does it); every
    # array of the float32 rows is cast explicitly, so they stay float32
    if "float64" in dtypes or args.baseline_steps > 0:
        jax.config.update("jax_enable_x64", True)
    model = resolve_model(args)
    flow = flow_forces_of(args.current_model or "fossen")
    out = out_dir(args, "runs/bench")
    say = (lambda *a: None) if args.quiet else print
    cores = jax_cores()
    say(f"uvms bench: {model.name}, {NAMES[args.integrator]} x{args.substeps} sub-steps, dt {DT} s, "
        f"{args.steps} steps x {args.repeats} repeats, device {device()}"
        + (f" ({cores} cores)" if cores else ""))
    baseline, aba = _references(model, args, flow, say)
    meta = {"device": device(), "dtype": ",".join(dtypes), "model": model.name, "integrator": args.integrator,
            "substeps": args.substeps, "current_model": args.current_model or "fossen", "jax_cores": cores,
            "baseline": baseline, "pinocchio_aba": aba}
    results = []
    for d in dtypes:
        dtype = np.float32 if d == "float32" else np.float64
        for b in batches:
            with Progress(say).phase(f"{d} batch {b}: compiling the plant program, then {args.repeats} timed "
                                     f"runs of {args.steps} steps", cache_hint()):
                sps, cs, finite, ndev = measure_plant(model, b, dtype, args.steps, args.repeats,
                                                      args.integrator, args.substeps, flow)
            row = {"what": "plant", "dtype": d, "batch": b, "steps_per_s": sps, "compile_s": cs,
                   "devices": ndev, "cores": cores, "finite": finite,
                   **_ratios(sps, cores, baseline, "baseline"), **_ratios(sps, cores, aba, "aba")}
            results.append(row)
            write_json(out / "bench.json", {**meta, "results": results})
            say(_row_line(row))
    if args.closed_loop:
        with Progress(say).phase(f"closed loop: {args.cl_sets} sets x {args.cl_seeds} seeds x {args.cl_duration:g} s "
                                 f"of S2 through the sweep engine, then {args.cl_single} one by one", cache_hint()):
            cl = measure_closed_loop(model, args.cl_sets, args.cl_seeds, args.cl_duration, args.cl_single,
                                     current_model=args.current_model)
        results.append({"what": "closed_loop", "dtype": "float32", "batch": cl["sets"] * cl["seeds"],
                        "steps_per_s": cl["steps_per_s"], "compile_s": None, **cl})
        say(f"  closed loop S2/proposed {cl['sets']} sets x {cl['seeds']} distinct seeds x {cl['duration']} s: "
            f"{cl['wall_s']:.1f} s wall incl. start-up and compile, {cl['steps_per_s']:.3g} steps/s; "
            f"one by one {cl['single_steps_per_s']:.3g} steps/s (would take {cl['single_estimated_wall_s']:.0f} s); "
            f"ratio x{cl['ratio']:.0f}")
    write_json(out / "bench.json", {**meta, "results": results})
    write_manifest(out, args)
    say(f"wrote {out}/bench.json")
    return 0
