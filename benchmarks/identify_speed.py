"""Speed of `uvms identify` (the issue's bar: 10 free parameters from 2 × 60 s of 100 Hz data in
≤ 2 min on the 2-core machine, compilation included, median of 3).

    python benchmarks/identify_speed.py [--repeats 3] [--preset bluerov2_heavy_alpha5] [--keep DIR]

1. Synthetic logs: the preset with 10 perturbed parameters (the "true" plant) driven by
   `identify.excitation` (per-DOF steps, doublets and chirps at 50 % of the actuator limits,
   the arm's four joints swinging) for 2 × 60 s on a 0.01 s grid; mocap position (1 cm) and
   attitude (0.002 rad) at 100 Hz, joint angles at 50 Hz, thrusts logged at 100 Hz; written
   with `sweeps.logs.experiment_to_npz` (the logs are made once, outside the timing).
2. `uvms identify --logs e1.npz e2.npz --preset ... --free <10> --no-cache --quiet` in a fresh
   process per repeat (UVMS_NO_CACHE=1 too: nothing persists between runs), wall clock from
   outside; the command's own breakdown from its report.json (`timing`: read, build, trace +
   compile, LM iterations, the rest).

Prints one JSON object and writes benchmarks/results/identify_speed.json with the load
average (`os.getloadavg`) before and after every run: the machine is shared.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FREE = ("added_mass.u", "added_mass.v", "added_mass.w", "added_mass.r", "damping_linear.u",
        "damping_quadratic.u", "damping_quadratic.v", "damping_quadratic.w", "buoyancy", "thrust_gain")
SCALE = (1.3, 0.8, 1.2, 1.4, 1.5, 0.7, 1.3, 0.8, None, 0.9)     # truth = prior × scale
NET_WEIGHT = 4.0                                                  # truth of W − B [N]
SENSORS = {"position": {"rate": 100.0, "noise": 0.01}, "quat": {"rate": 100.0, "noise": 0.002},
           "q": {"rate": 50.0, "noise": 0.0}}


def make_logs(folder: Path, preset: str, duration=60.0, h=0.01, seed=0):
    """(paths of the two npz logs, the true values (10,)) in `folder`."""
    import jax
    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp
    import numpy as np

    from sweeps.logs import experiment_to_npz
    from uvms_jax import io
    from uvms_jax.identify import excitation, params, replay
    model = io.load_preset(preset)
    prior = np.array([params.prior_value(model, n) for n in FREE])
    truth = np.array([NET_WEIGHT if s is None else p * s for p, s in zip(prior, SCALE)])
    true_model = params.apply(model, FREE[:-1], jnp.asarray(truth[:-1]))
    run = jax.jit(replay.simulate, static_argnames="arm")
    paths = []
    for i in range(2):
        sch = excitation.schedule(model, duration=duration, h=h, level=0.5, seed=seed + i, arm_amplitude=0.3)
        sch = excitation.Schedule(u=sch.u * truth[-1], kind=sch.kind, h=sch.h, q_t=sch.q_t, q=sch.q)
        exp = excitation.synthesize(true_model, sch, SENSORS, seed=100 + i, name=f"e{i + 1}", run=run)
        # the log carries the commanded thrust; the plant produced truth[-1] × that
        exp.signals[sch.kind] = type(exp[sch.kind])(sch.kind, exp[sch.kind].t, exp[sch.kind].y / truth[-1],
                                                    source=exp[sch.kind].source)
        paths.append(experiment_to_npz(exp, folder / f"e{i + 1}.npz"))
    return paths, truth


def run_once(paths, preset, out: Path, extra=(), free=FREE):
    """(wall s, report.json, command) of one `uvms identify` in a fresh process, no compilation
    cache; exit status 1 (no better than the prior on --holdout) is a result."""
    cmd = [sys.executable, "-m", "sweeps.cli", "identify", "--logs", *map(str, paths), "--preset", preset,
           "--free", ",".join(free), "--no-cache", "--quiet", "--out", str(out), *extra]
    env = dict(os.environ, UVMS_NO_CACHE="1")
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        raise SystemExit(f"uvms identify failed ({p.returncode}): {p.stderr[-2000:]}")
    return wall, json.loads((out / "report.json").read_text()), " ".join(cmd)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--preset", default="bluerov2_heavy_alpha5")
    ap.add_argument("--keep", default=None, help="folder for the logs and outputs (default: a temporary one)")
    ap.add_argument("--extra", default="", help="more flags for uvms identify (quoted)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "identify_speed.json"))
    a = ap.parse_args(argv)
    import numpy as np
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(a.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        paths, truth = make_logs(folder, a.preset)
        print(f"logs: {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
        runs = []
        for i in range(a.repeats):
            load0 = os.getloadavg()
            wall, rep, cmd = run_once(paths, a.preset, folder / f"run{i}", a.extra.split())
            x = np.array([rep["parameters"][n]["value"] for n in FREE])
            row = {"wall_s": wall, "load_before": load0, "load_after": os.getloadavg(),
                   "timing": rep["info"].get("timing"), "iterations": rep["info"].get("iterations"),
                   "max_rel_error": float(np.max(np.abs(x - truth) / np.abs(truth)))}
            runs.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    out = {"command": cmd.replace(str(folder), "<logs>").replace(sys.executable, "python"), "free": FREE, "repeats": a.repeats,
           "median_wall_s": statistics.median(r["wall_s"] for r in runs), "runs": runs,
           "cpus": os.cpu_count()}
    print(json.dumps(out, indent=2))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
