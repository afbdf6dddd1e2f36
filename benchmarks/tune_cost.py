"""Cost of a tuning gradient step against a forward rollout of the same batch, and the
peak memory of the compiled programs (XLA's memory analysis: arguments + outputs + temporaries).

    python benchmarks/tune_cost.py [--duration 50] [--seeds 8[,16,...]] [--starts 1] [--repeats 3]
                                   [--tie axis] [--x64]
                                   [--modes forward_loss,reverse_ckpt,reverse_ckpt2,reverse,forward_mode,reverse_clip]

Prints one JSON object with one entry of "runs" per --seeds value (a comma-separated list
measures the curve of a step's cost against the seeds): per program (forward loss; reverse
without checkpoint, with one checkpoint per period (reverse_ckpt) or L nested levels
(reverse_ckptL); reverse_ckpt with `uvms tune`'s default --adjoint-clip auto (reverse_clip);
forward mode), compile_s, median run_s over --repeats, ratio to the
forward loss, and peak_bytes with its ratio to the forward loss; "per_rollout_s" is run_s
over the rollouts of one evaluation (seeds x starts). --starts K evaluates K starting
points in one vmapped program (multi-start descent: `tuning.gradient.make_multistep`). All
programs run in this process on the same inputs (default preset, S2, proposed, the tuning
seeds' default disturbances), one host device, compiled as `uvms tune` compiles its step
(`sweeps/engine/compile_options.py`; UVMS_DEFAULT_EMITTERS=1: XLA's defaults).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--seeds", default="8", help="seeds per evaluation; a comma-separated list for the curve")
    ap.add_argument("--starts", type=int, default=1, help="starting points evaluated in one program (vmap)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tie", default="axis")
    ap.add_argument("--modes", default="forward_loss,reverse_ckpt,reverse_ckpt2,reverse_ckpt3,forward_mode")
    ap.add_argument("--x64", action="store_true")
    a = ap.parse_args()
    import jax
    if a.x64:
        jax.config.update("jax_enable_x64", True)
    res = {"device": str(jax.devices()[0]), "dtype": "float64" if a.x64 else "float32", "duration": a.duration,
           "starts": a.starts, "runs": []}
    for seeds in (int(x) for x in a.seeds.split(",")):
        res["runs"].append(measure(a, seeds))
    print(json.dumps(res, indent=2))


def measure(a, seeds):
    """{"seeds", "parameters", "programs": {name: compile_s, run_s, per_rollout_s, peak_bytes, ratios}}."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    import uvms_jax as U
    from sweeps.engine.batch import draws
    from sweeps.engine.compile_options import fast
    from sweeps.config.job import build
    from sweeps.config.uncertainty import disturbance_spec
    from tuning import gradient
    from tuning.objective import Objective, Tuning, margins_of, problem_from_mission
    from tuning.params import GainOption, GainSpace

    dtype = jnp.float64 if a.x64 else jnp.float32
    m = build(U.load_preset(), "S2", "proposed", None, a.duration, dtype)
    space = GainSpace.make(m.gains.vehicle, default=GainOption(tie=a.tie))
    dists = draws(m, seeds, 0, disturbance_spec(None, "tune_cost"))
    tun = Tuning(space, (problem_from_mission(m, dists),), Objective(), True)
    clipped = Tuning(space, tun.problems, Objective(adjoint_clip="auto"), True)     # uvms tune's default
    th = jnp.asarray(space.starts(a.starts, 0.5) if a.starts > 1 else space.theta0, dtype)
    args = (tun.data(), jnp.asarray(tun.objective.weights, dtype), jnp.ones(1, dtype),
            margins_of(space, jnp.asarray(space.theta0, dtype), m.nominal.M_hat, 1e8))

    def program(name):
        if name == "forward_loss":
            f = lambda t, *r: tun.loss(t, *r, checkpoint=False)[0]
        elif name == "forward_mode":
            f = gradient.value_and_grad(tun, "forward", False)
        elif name == "reverse":
            f = gradient.value_and_grad(tun, "reverse", 0)
        elif name == "reverse_clip":                         # reverse_ckpt with --adjoint-clip auto
            f = gradient.value_and_grad(clipped, "reverse", 1)
        elif name.startswith("reverse_ckpt"):                # reverse_ckpt = 1 level, reverse_ckptL = L levels
            f = gradient.value_and_grad(tun, "reverse", int(name[len("reverse_ckpt"):] or 1))
        else:
            raise SystemExit(f"unknown program {name!r} (forward_loss, forward_mode, reverse, reverse_ckpt[L], "
                             "reverse_clip)")
        return jax.jit(f if a.starts == 1 else jax.vmap(f, in_axes=(0,) + (None,) * 4), compiler_options=fast())

    run = {"seeds": seeds, "parameters": space.size, "programs": {}}
    for name in a.modes.split(","):
        f = program(name)
        t0 = time.perf_counter()
        comp = f.lower(th, *args).compile()
        compile_s = time.perf_counter() - t0
        mem = comp.memory_analysis()
        peak = None
        if mem is not None:
            peak = int(mem.argument_size_in_bytes + mem.output_size_in_bytes + mem.temp_size_in_bytes)
        jax.block_until_ready(comp(th, *args))
        ts = []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(comp(th, *args))
            ts.append(time.perf_counter() - t0)
        run_s = float(np.median(ts))
        run["programs"][name] = {"compile_s": compile_s, "run_s": run_s, "per_rollout_s": run_s / (seeds * a.starts),
                                 "peak_bytes": peak}
        print(seeds, name, run["programs"][name], file=sys.stderr, flush=True)
    base = run["programs"].get("forward_loss")
    if base:
        for p in run["programs"].values():
            p["time_ratio"] = p["run_s"] / base["run_s"]
            p["memory_ratio"] = (p["peak_bytes"] / base["peak_bytes"]) if p["peak_bytes"] and base["peak_bytes"] else None
    return run


if __name__ == "__main__":
    main()
