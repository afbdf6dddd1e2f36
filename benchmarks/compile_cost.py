"""Compile time and steady-state speed of the programs a user waits for, one table.

    python benchmarks/compile_cost.py [--programs plant1,plant1024,s2,s3,sweep,table,grad] [--repeats 3]
                                      [--duration 50] [--grad-duration 10] [--default-emitters]

Per program: trace + lower time, XLA compile time (`jax.stages`: `.lower()` then
`.compile()`, no persistent cache), and the median of --repeats timed runs after
compilation, as steps/s (plant: batch × 200 steps / s; missions: control periods / s).

    plant1, plant1024   open-loop Heun plant, default preset, float32, batch 1 / 1024, one device
    s2, s3              one closed-loop 50 s mission (proposed), as `uvms simulate` builds it
    sweep               the sweep engine, 256 gain sets x 4 seeds of 10 s S2 (compile_s: first
                        call less a second one)
    table               the whole of `uvms table` as one program (every lane of the table)
    grad                the tuning gradient (S2, 8 seeds, --checkpoint 1), --grad-duration s

Each program is compiled with the options the commands use (`sweeps/engine/compile_options.py`:
the missions, the table and the gradient with the fast-compiling emitters, the plant and the
sweep with XLA's defaults); --default-emitters compiles every one with XLA's defaults (to
measure what those options buy, run it with and without, one after the other).

Run it at two commits to compare (the machine is shared: compare runs made back to back).
Prints one JSON object; progress on stderr.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def _timed(fn, args, repeats):
    import jax
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    lower_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    comp = lowered.compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(comp(*args))
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(comp(*args))
        ts.append(time.perf_counter() - t0)
    return lower_s, compile_s, statistics.median(ts)


def _grad_program(model, duration):
    """(jitted value-and-grad, its arguments, seeds x periods) of the tuning gradient: S2,
    proposed, 8 seeds, --checkpoint 1, compiled as `uvms tune` compiles its step."""
    import jax
    import jax.numpy as jnp
    from sweeps.engine.batch import draws
    from sweeps.config.job import build
    try:                                     # older commits kept it in sweeps.commands.tune
        from sweeps.commands.tune import disturbance_spec
    except ImportError:
        from sweeps.config.uncertainty import disturbance_spec as _spec
        disturbance_spec = lambda path: _spec(path, "compile_cost")     # noqa: E731
    try:
        from sweeps.engine.compile_options import fast
    except ImportError:                      # older commits: XLA's defaults
        fast = dict
    from tuning import gradient
    from tuning.objective import Objective, Tuning, margins_of, problem_from_mission
    from tuning.params import GainOption, GainSpace
    f32 = jnp.float32
    mis = build(model, "S2", "proposed", None, duration, f32)
    space = GainSpace.make(mis.gains.vehicle, default=GainOption(tie="axis"))
    tun = Tuning(space, (problem_from_mission(mis, draws(mis, 8, 0, disturbance_spec(None))),), Objective(), True)
    th = jnp.asarray(space.theta0, f32)
    args = (th, tun.data(), jnp.asarray(tun.objective.weights, f32), jnp.ones(1, f32),
            margins_of(space, th, mis.nominal.M_hat, 1e8))
    fn = jax.jit(gradient.value_and_grad(tun, "reverse", 1), compiler_options=fast())
    return fn, args, 8 * mis.scenario.steps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--programs", default="plant1,plant1024,s2,s3,sweep,table,grad")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--grad-duration", type=float, default=10.0)
    ap.add_argument("--default-emitters", action="store_true", help="XLA's default compiler options everywhere")
    a = ap.parse_args()
    if a.default_emitters:
        import os
        os.environ["UVMS_DEFAULT_EMITTERS"] = "1"
    import jax
    jax.config.update("jax_enable_compilation_cache", False)
    import jax.numpy as jnp
    import uvms_jax as U
    from sweeps.commands import bench
    from sweeps.engine.mission import runner
    from sweeps.config.job import build

    f32 = jnp.float32
    model = U.load_preset()
    res = {"device": f"{jax.devices()[0].platform} x{jax.device_count()}", "programs": {}}
    for name in a.programs.split(","):
        if name.startswith("plant"):
            batch, steps = int(name[len("plant"):]), 200
            m = U.broadcast_model(U.cast(model, f32), 1)
            s0 = bench._initial_states(model, batch, f32)
            tau = jnp.zeros((model.nv, batch), f32)
            cur = U.Current(velocity=jnp.asarray(bench.CURRENT, f32)[:, None], acceleration=jnp.zeros((3, 1), f32))
            fn = jax.jit(lambda m, s, t, c: U.integrators.rollout(m, s, t, bench.DT, steps, c, "rk2", 1))
            lo, co, run = _timed(fn, (m, s0, tau, cur), a.repeats)
            rate = batch * steps / run
        elif name in ("s2", "s3"):
            mis = build(model, name.upper(), "proposed", None, a.duration, f32)
            fn = runner(mis, record=False)
            lo, co, run = _timed(fn, (mis.gains, mis.scenario, mis.model, mis.nominal, mis.q0,
                                      mis.planner_params, None), a.repeats)
            rate = mis.scenario.steps / run
        elif name == "table":
            from sweeps.config.job import table_job
            job = table_job(model, ("S1", "S2", "S3"), ("pid", "smc", "robust", "proposed"),
                            [0.0, 0.001, 0.01, 0.1], None, a.duration, f32)
            fn, args = job.program(), job.arguments()
            lo, co, run = _timed(fn, args, a.repeats)
            rate = job.n_lanes * job.steps / run
        elif name == "sweep":                  # the sweep engine: 256 gain sets x 4 seeds, S2, 10 s
            import numpy as np
            from sweeps.engine import batch as B
            mis = build(model, "S2", "proposed", None, 10.0, f32)
            k_s = np.asarray(mis.gains.vehicle.K_s)[0]
            rows = np.linspace(0.5, 2.0, 256)[:, None] * k_s
            t0 = time.perf_counter()
            list(B.evaluate(mis, rows, ["K_s"], 4, 256))            # compile + first chunk
            first = time.perf_counter() - t0
            t0 = time.perf_counter()
            list(B.evaluate(mis, rows, ["K_s"], 4, 256))
            run = time.perf_counter() - t0
            lo, co, rate = 0.0, first - run, 1024 * mis.scenario.steps / run
        elif name == "grad":
            fn, args, lanes = _grad_program(model, a.grad_duration)
            lo, co, run = _timed(fn, args, a.repeats)
            rate = lanes / run
        else:
            raise SystemExit(f"unknown program {name!r}")
        res["programs"][name] = {"lower_s": round(lo, 2), "compile_s": round(co, 2), "run_s": run,
                                 "steps_per_s": rate}
        print(name, res["programs"][name], file=sys.stderr, flush=True)
    print(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
