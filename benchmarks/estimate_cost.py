"""What the adaptive estimate's health rows (`uvms_jax.health.finish`: the true Θ_g by forward
kinematics at the final joint angles) cost in lowering and compile time of one mission program.

    python benchmarks/estimate_cost.py --repeats 2

Alternates, in fresh processes, the S2 mission of the proposed controller (default preset,
float32, 1 s, no persistent cache) with the rows (`on`) and without them (`off`:
`health.estimate` patched to None), and prints each run's lowering and compile seconds and the
medians per arm.
"""

import argparse
import statistics
import subprocess
import sys
import time


def one(arm: str) -> tuple:
    """(lower_s, compile_s) of the program, in this process."""
    import jax.numpy as jnp
    import uvms_jax as u
    import uvms_jax.health as health
    from sweeps.config.job import build
    from sweeps.engine import cache, mission
    cache.configure(no_cache=True)
    if arm == "off":
        health.estimate = lambda gains, ctrl: None
    m = build(u.load_preset(), "S2", "proposed", None, 1.0, jnp.float32)
    fn = mission.runner(m, False)
    args = (m.gains, m.scenario, m.model, m.nominal, m.q0, m.planner_params, None, m.sensors)
    t0 = time.perf_counter()
    lowered = fn.lower(*args)
    t1 = time.perf_counter()
    lowered.compile()
    return t1 - t0, time.perf_counter() - t1


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--arm", choices=("on", "off"), help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.arm:
        print(*one(a.arm))
        return
    runs = {"on": [], "off": []}
    for _ in range(a.repeats):
        for arm in ("on", "off"):
            out = subprocess.run([sys.executable, __file__, "--arm", arm], capture_output=True, text=True, check=True)
            lo, co = map(float, out.stdout.split()[-2:])
            runs[arm].append((lo, co))
            print(f"{arm:>3}: lower {lo:.2f} s, compile {co:.2f} s", flush=True)
    for arm, r in runs.items():
        print(f"median {arm}: lower {statistics.median(x for x, _ in r):.2f} s, "
              f"compile {statistics.median(y for _, y in r):.2f} s")


if __name__ == "__main__":
    main()
