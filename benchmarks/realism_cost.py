"""What the realistic plant costs a sweep: actuator lag, a slower controller with plant
sub-steps, command delay and full sensors, against the paper's plant, on the same batch.

    python benchmarks/realism_cost.py [--sets 1000] [--seeds 4] [--duration 50] [--repeats 3]
                                      [--control-dt 0.05] [--substeps 5] [--delay 1]
                                      [--lag 0.2] [--motor-lag 0.05]
                                      [--sensors docs/examples/sensors_bluerov2.toml]

Both programs are the `uvms sweep` batch program (sweeps/engine/batch.py: gain sets × seeds
of S2 with the proposed controller on the default preset, float32, the sweep's default
disturbance seeds), over one chunk of --sets gain sets (K_s spread log-uniformly over
500..8000) × --seeds seeds, sharded over one host device per core as the CLI does. Baseline: the paper's plant (0.01 s control, one Heun step per
period, no lag, delay or sensors); realistic: every actuator lagged (--lag on the vehicle
wrench, --motor-lag on the joints), control every --control-dt s with --substeps plant
steps, --delay periods of delay, the sensors of --sensors. Both integrate with the same
plant step (0.01 s by default), so the sweep covers the same simulated time. Prints one JSON
object: compile_s and the median run_s of --repeats calls of each, the ratio, the cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _lagged(model, lag, motor_lag):
    import jax.numpy as jnp
    a = model.actuators
    return dataclasses.replace(model, actuators=dataclasses.replace(
        a, time_constant=jnp.full_like(a.time_constant, lag),
        motor_time_constant=jnp.full_like(a.motor_time_constant, motor_lag)))


def _time(mission, table, seeds, repeats):
    """(compile seconds, [run seconds] of `repeats` calls) of the sweep program over `table`."""
    import jax
    import numpy as np
    from sweeps.engine import batch
    from sweeps.engine.devices import batch_mesh, replicate, shard_leading
    chunk = table.shape[0]
    mesh = batch_mesh(chunk)
    prog = batch.program(mission, chunk, seeds, False)
    rep = replicate((mission.gains.joints, batch.draws(mission, seeds), mission.scenario, mission.model,
                     mission.nominal, mission.q0, mission.planner_params, mission.sensors), mesh)
    vehicle = shard_leading(batch.gains_chunk(mission.gains.vehicle, table, ["K_s"]), mesh)
    t0 = time.perf_counter()
    exe = prog.lower(vehicle, *rep).compile()
    compile_s = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = exe(vehicle, *rep)
        jax.block_until_ready(out)
        runs.append(time.perf_counter() - t0)
    diverged = int(np.asarray(out[1]).sum())
    return compile_s, runs, diverged


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sets", type=int, default=1000)
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--control-dt", type=float, default=0.05)
    ap.add_argument("--substeps", type=int, default=5)
    ap.add_argument("--delay", type=int, default=1)
    ap.add_argument("--lag", type=float, default=0.2)
    ap.add_argument("--motor-lag", type=float, default=0.05)
    ap.add_argument("--sensors", default=str(ROOT / "docs" / "examples" / "sensors_bluerov2.toml"))
    a = ap.parse_args()
    from sweeps.engine.devices import configure_host_devices
    configure_host_devices()              # as the CLI: one host device per core, the batch sharded
    import jax
    import jax.numpy as jnp
    import numpy as np
    import uvms_jax as U
    from sweeps.config.job import build

    table = np.exp(np.linspace(np.log(500.0), np.log(8000.0), a.sets))[:, None]
    base = build(U.load_preset(), "S2", "proposed", None, a.duration, jnp.float32)
    real = build(_lagged(U.load_preset(), a.lag, a.motor_lag), "S2", "proposed", None, a.duration, jnp.float32,
                 control_dt=a.control_dt, substeps=a.substeps, delay=a.delay, sensors=a.sensors)
    result = {"what": f"S2 sweep program, {a.sets} gain sets x {a.seeds} seeds, {a.duration:g} s, proposed, "
                      "default preset, float32", "cores": os.cpu_count(), "jax_devices": jax.device_count(),
              "realistic_plant": {"control_dt": a.control_dt, "substeps": a.substeps, "delay": a.delay,
                            "lag_s": a.lag, "motor_lag_s": a.motor_lag, "sensors": a.sensors}}
    for name, m in (("baseline", base), ("realistic", real)):
        c, runs, div = _time(m, table, a.seeds, a.repeats)
        result[name] = {"compile_s": round(c, 2), "run_s": [round(r, 2) for r in runs],
                        "median_run_s": round(statistics.median(runs), 2), "diverged_lanes": div}
    result["ratio"] = round(result["realistic"]["median_run_s"] / result["baseline"]["median_run_s"], 3)
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
