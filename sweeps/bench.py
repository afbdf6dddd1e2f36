"""`uvms bench`: open-loop plant throughput, compile time, and the NumPy + Pinocchio baseline.

One step = one control period (dt = 0.01 s) with all its plant sub-steps. The batch is
laid out with trailing batch axes (see `uvms_jax.spatial`) and run as one `lax.scan`
under one `jit`. Compile time is measured separately (lower + compile); throughput is
the median of `--repeats` timed runs after compilation. The baseline loop runs in the
same process on the same model (it is checked to agree with the JAX dynamics first).
"""

from __future__ import annotations

import dataclasses
import statistics
import time

import numpy as np

from .cli import UsageError, resolve_model
from .output import device, out_dir, write_json, write_manifest

DT = 0.01
CURRENT = (0.3, 0.1, 0.5)     # m/s, inertial: exercises the relative-velocity terms


def _ints(text, flag):
    try:
        vals = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{flag} must be comma-separated integers, got {text!r}") from None
    if not vals or any(v < 1 for v in vals):
        raise UsageError(f"{flag} needs positive integers, got {text!r}")
    return vals


def _initial_states(model, batch, dtype, seed=0):
    """A batch of nearby initial states (trailing batch axis), so lanes are not identical."""
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax.io import preset_spec, q0_of
    rng = np.random.default_rng(seed)
    n = model.n_joints
    q0 = q0_of(preset_spec(model.name)) if model.name in u.PRESETS else np.zeros(n)
    cast = lambda a: jnp.asarray(a, dtype)
    return u.State(p=cast(rng.normal(0, 0.1, (3, batch))), quat=cast(np.tile([[1.0], [0], [0], [0]], batch)),
                   nu=cast(rng.normal(0, 0.05, (6, batch))), q=cast(q0[:, None] + rng.normal(0, 0.1, (n, batch))),
                   qd=cast(rng.normal(0, 0.05, (n, batch))))


def measure_plant(model, batch, dtype, steps, repeats, method="rk4", substeps=1):
    """(steps_per_s, compile_s, finite) of `steps` open-loop control periods at `batch`."""
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import integrators
    from .devices import batch_mesh, replicate, shard_trailing
    mesh = batch_mesh(batch)
    m = replicate(u.broadcast_model(u.cast(model, dtype), 1), mesh)
    s0 = shard_trailing(_initial_states(model, batch, dtype), mesh)
    tau = shard_trailing(jnp.zeros((model.nv, batch), dtype), mesh)
    current = replicate(u.Current(velocity=jnp.asarray(CURRENT, dtype)[:, None],
                                  acceleration=jnp.zeros((3, 1), dtype)), mesh)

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


def measure_baseline(model, steps, repeats=3):
    """(steps_per_s, agreement) of the NumPy + Pinocchio loop, one state, RK4 at DT."""
    import jax
    import jax.numpy as jnp
    import uvms_jax as u
    from .baseline import NumpyPinocchioPlant
    plant = NumpyPinocchioPlant(model)
    s = _initial_states(model, 1, np.float64)
    x = (np.asarray(s.p[:, 0], float), np.asarray(s.quat[:, 0], float),
         np.concatenate([np.asarray(s.nu[:, 0], float), np.asarray(s.qd[:, 0], float)]),
         np.asarray(s.q[:, 0], float))
    tau = np.zeros(model.nv)
    vc = np.asarray(CURRENT)
    # agreement of the two implementations at the initial state (float64 JAX if enabled)
    ours = np.asarray(u.forward_dynamics(model, jax.tree_util.tree_map(lambda a: a[..., 0], s), jnp.asarray(tau),
                                         u.Current(jnp.asarray(vc), jnp.zeros(3))))
    base = plant.forward_dynamics(*x[:2], x[2], x[3], tau, vc)
    agreement = float(np.abs(ours - base).max() / max(np.abs(base).max(), 1e-300))
    times = []
    for _ in range(repeats):
        y = x
        t0 = time.perf_counter()
        for _ in range(steps):
            y = plant.rk4_step(y, tau, DT, vc)
        times.append(time.perf_counter() - t0)
    return steps / statistics.median(times), agreement


def measure_closed_loop(model, sets, seeds, duration, single, dtype=np.float32):
    """Closed-loop S2 missions with the proposed controller: `sets` gain sets (K_s spread
    over 1000..4000) x `seeds` through the batch engine of `uvms sweep`, start-up and
    compilation included, against `single` of the same missions run one by one through
    the single-run path (`uvms simulate`'s jitted runner; compile excluded, extrapolated
    per mission). Returns a dict of the figures."""
    import jax
    import jax.numpy as jnp
    from . import batch
    from .mission import build, run as run_mission, runner
    t0 = time.perf_counter()
    m = build(model, "S2", "proposed", None, duration, dtype)
    table = np.linspace(1000.0, 4000.0, sets)[:, None]
    for _ in batch.evaluate(m, table, ["K_s"], seeds, min(sets, 256)):
        pass
    wall = time.perf_counter() - t0
    steps = int(m.scenario.steps)
    fn = runner(m, record=False)
    jax.block_until_ready(run_mission(m, record=False, fn=fn)[0])        # compile
    t1 = time.perf_counter()
    for k in table[:single, 0]:
        g = dataclasses.replace(m.gains, vehicle=dataclasses.replace(m.gains.vehicle, K_s=jnp.full(6, k, dtype)))
        jax.block_until_ready(fn(g, m.scenario, m.model, m.nominal, m.q0, m.planner_params, None)[0])
    per_mission = (time.perf_counter() - t1) / single
    batch_sps = sets * seeds * steps / wall
    single_sps = steps / per_mission
    return {"sets": sets, "seeds": seeds, "duration": duration, "wall_s": wall, "steps_per_s": batch_sps,
            "single_steps_per_s": single_sps, "ratio": batch_sps / single_sps,
            "single_estimated_wall_s": per_mission * sets * seeds}


def run(args) -> int:
    import jax
    batches = _ints(args.batches, "--batches") if args.batches else []
    dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    for d in dtypes:
        if d not in ("float32", "float64"):
            raise UsageError(f"--dtypes: unknown dtype {d!r} (float32 or float64)")
    # float64 is needed for the float64 rows and for the baseline agreement check (a runtime
    # choice of this command, never an import side effect; the library never does it); every
    # array of the float32 rows is cast explicitly, so they stay float32
    if "float64" in dtypes or args.baseline_steps > 0:
        jax.config.update("jax_enable_x64", True)
    for flag in ("steps", "repeats", "substeps"):
        if getattr(args, flag) < 1:
            raise UsageError(f"--{flag} must be >= 1")
    if args.baseline_steps < 0:
        raise UsageError("--baseline-steps must be >= 0")
    model = resolve_model(args)
    out = out_dir(args, "runs/bench")
    say = (lambda *a: None) if args.quiet else print
    say(f"uvms bench: {model.name}, {args.integrator} x{args.substeps} sub-steps, dt {DT} s, "
        f"{args.steps} steps x {args.repeats} repeats, device {device()}")
    baseline = None
    if args.baseline_steps > 0:
        sps, agree = measure_baseline(model, args.baseline_steps)
        baseline = {"what": "numpy+pinocchio plant loop, RK4, batch 1, float64", "steps_per_s": sps,
                    "agreement_rel": agree}
        say(f"  baseline NumPy + Pinocchio: {sps:10.4g} steps/s   (agrees with uvms_jax to {agree:.1e})")
    results = []
    for d in dtypes:
        dtype = np.float32 if d == "float32" else np.float64
        for b in batches:
            sps, cs, finite, ndev = measure_plant(model, b, dtype, args.steps, args.repeats,
                                                  args.integrator, args.substeps)
            row = {"what": "plant", "dtype": d, "batch": b, "steps_per_s": sps, "compile_s": cs,
                   "devices": ndev, "finite": finite}
            if baseline:
                row["speedup_vs_baseline"] = sps / baseline["steps_per_s"]
            results.append(row)
            write_json(out / "bench.json", {"device": device(), "dtype": ",".join(dtypes), "model": model.name,
                                            "integrator": args.integrator, "substeps": args.substeps,
                                            "results": results, "baseline": baseline})
            say(f"  {d} batch {b:6d}: {sps:10.4g} steps/s   compile {cs:5.1f} s"
                + (f"   x{sps / baseline['steps_per_s']:.0f} baseline" if baseline else "")
                + ("" if finite else "   NON-FINITE"))
    if args.closed_loop:
        if min(args.cl_sets, args.cl_seeds, args.cl_single) < 1 or not args.cl_duration > 0:
            raise UsageError("--cl-sets, --cl-seeds, --cl-single must be >= 1 and --cl-duration > 0")
        cl = measure_closed_loop(model, args.cl_sets, args.cl_seeds, args.cl_duration, args.cl_single)
        results.append({"what": "closed_loop", "dtype": "float32", "batch": cl["sets"] * cl["seeds"],
                        "steps_per_s": cl["steps_per_s"], "compile_s": None, **cl})
        write_json(out / "bench.json", {"device": device(), "dtype": ",".join(dtypes), "model": model.name,
                                        "integrator": args.integrator, "substeps": args.substeps,
                                        "results": results, "baseline": baseline})
        say(f"  closed loop S2/proposed {cl['sets']} sets x {cl['seeds']} seeds x {cl['duration']} s: "
            f"{cl['wall_s']:.1f} s wall incl. start-up and compile, {cl['steps_per_s']:.3g} steps/s; "
            f"one by one {cl['single_steps_per_s']:.3g} steps/s (would take {cl['single_estimated_wall_s']:.0f} s); "
            f"ratio x{cl['ratio']:.0f}")
    write_manifest(out, args)
    say(f"wrote {out}/bench.json")
    return 0
