"""`uvms bench`: open-loop plant throughput, compile time, and the NumPy + Pinocchio baseline.

One step = one control period (dt = 0.01 s) with all its plant sub-steps. The batch is
laid out with trailing batch axes (see `uvms_jax.spatial`) and run as one `lax.scan`
under one `jit`. Compile time is measured separately (lower + compile); throughput is
the median of `--repeats` timed runs after compilation. The baseline loop runs in the
same process on the same model (it is checked to agree with the JAX dynamics first).
"""

from __future__ import annotations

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


def run(args) -> int:
    import jax
    batches = _ints(args.batches, "--batches")
    dtypes = [d.strip() for d in args.dtypes.split(",") if d.strip()]
    for d in dtypes:
        if d not in ("float32", "float64"):
            raise UsageError(f"--dtypes: unknown dtype {d!r} (float32 or float64)")
    # float64 is needed for the float64 rows and for the baseline agreement check; every array
    # of the float32 rows is cast explicitly, so they stay float32 (the CLI may do this; the
    # library never does)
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
    write_manifest(out, args)
    say(f"wrote {out}/bench.json")
    return 0
