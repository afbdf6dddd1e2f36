"""Accuracy of `uvms identify` on noisy synthetic logs of a realistic sensor suite (issue 28's
acceptance: the well-excited parameters within 5 % median and 15 % maximum error, held-out fit
>= 90 % on the excited channels).

    python benchmarks/identify_accuracy.py [--duration 60] [--keep DIR] [--extra "--starts 2"]

1. The "true" vehicle: docs/examples/identify_study/bluerov2_true.toml (the BlueROV2 Heavy +
   Alpha 5 with added mass x1.3 (heave x0.7), linear and quadratic damping x0.6 / x1.6, W - B
   4.33 N, thruster lag 0.15 s) whose thrusters produce 0.92 x the logged command.
2. Three open-loop excitation runs (`identify.excitation.schedule`: per-DOF steps, doublets and
   chirps at 50 % of the thrusters' limits, the arm's joints swinging; seeds 0, 1, 2) of
   --duration s each on a 0.01 s grid, sampled as docs/examples/sensors_bluerov2.toml's suite
   reports (stamped at the measurement time, so its delays drop out): USBL + depth 1 Hz
   (0.2, 0.2, 0.02 m) with a per-run offset drawn from N(0, (0.05, 0.05, 0.01) m), AHRS 100 Hz
   (0.01, 0.01, 0.02 rad), DVL 5 Hz (0.01 m/s, with the gyro's rates), gyro 100 Hz (0.005
   rad/s) with a per-run bias from N(0, 0.001 rad/s), joint encoders 50 Hz (0.001 rad); the
   thrust commands at 100 Hz. Written with `sweeps.logs.experiment_to_npz`.
3. `uvms identify --logs e1.npz e2.npz e3.npz --holdout e3 --preset bluerov2_heavy_alpha5
   --free <18>` from the unchanged preset (the prior).

Reports per parameter the truth, the estimate, its error and whether the 95 % interval holds
the truth; the lumped inertia M_RB + M_A and the combined drag d_l + d_q |v|_rms at each
axis's RMS speed in the training runs; and the held-out fit % per channel beside an estimate
of its noise ceiling, 100 (1 - sigma / std(y)). Writes benchmarks/results/identify_accuracy.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

TRUE_MODEL = ROOT / "docs" / "examples" / "identify_study" / "bluerov2_true.toml"
PRIOR = "bluerov2_heavy_alpha5"
AXES = "uvwpqr"
FREE = ([f"added_mass.{a}" for a in AXES] + ["damping_linear.u", "damping_linear.w", "damping_linear.q"]
        + [f"damping_quadratic.{a}" for a in AXES] + ["buoyancy", "thrust_gain", "time_constant"])
GAIN = 0.92                            # the true thrusters' gain on the logged command
SENSORS = {"position": {"rate": 1.0, "noise": [0.2, 0.2, 0.02]},
           "quat": {"rate": 100.0, "noise": [0.01, 0.01, 0.02]},
           "nu": {"rate": 5.0, "noise": [0.01, 0.01, 0.01, 0.005, 0.005, 0.005]},
           "omega": {"rate": 100.0, "noise": 0.005},
           "q": {"rate": 50.0, "noise": 0.001}}
BIAS = {"position": [0.05, 0.05, 0.01], "omega": [0.001] * 3}
# the acceptance's "well-excited" set: lumped inertia and combined drag of the translations and
# yaw, W - B and the thrust gain (roll and pitch are reported beside them)
WELL = [f"inertia.{a}" for a in "uvwr"] + [f"drag.{a}" for a in "uvwr"] + ["buoyancy", "thrust_gain"]


def make_logs(folder: Path, duration: float, h=0.01):
    """(paths of the three npz logs, the true model, the training runs' RMS body speeds (6,))."""
    import dataclasses

    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np

    from sweeps.logs import experiment_to_npz
    from uvms_jax import io
    from uvms_jax.identify import excitation, replay
    true = io.load_model_file(str(TRUE_MODEL))
    run = jax.jit(replay.simulate, static_argnames="arm")
    paths, speeds = [], []
    for i in range(3):
        sch = excitation.schedule(true, duration=duration, h=h, level=0.5, seed=i, arm_amplitude=0.3)
        plant = dataclasses.replace(sch, u=sch.u * GAIN)            # what the thrusters produce
        exp = excitation.synthesize(true, plant, SENSORS, seed=200 + i, name=f"e{i + 1}", run=run)
        rng = np.random.default_rng(300 + i)
        sig = dict(exp.signals)
        sig[sch.kind] = dataclasses.replace(sig[sch.kind], y=sch.u)  # the log carries the command
        for ch, b in BIAS.items():
            sig[ch] = dataclasses.replace(sig[ch], y=sig[ch].y + rng.normal(size=3) * np.asarray(b))
        if i < 2:                                                    # the noise-free speeds of training
            ref = excitation.synthesize(true, plant, {"nu": {"rate": 100.0}}, seed=None, run=run)
            speeds.append(ref["nu"].y)
        paths.append(experiment_to_npz(dataclasses.replace(exp, signals=sig), folder / f"e{i + 1}.npz"))
    return paths, true, np.sqrt(np.mean(np.concatenate(speeds) ** 2, axis=0))


def derived(values, rigid, v_rms) -> dict:
    """Lumped inertia and combined drag per axis; values(name) -> a parameter's value."""
    return {**{f"inertia.{a}": rigid[i] + values(f"added_mass.{a}") for i, a in enumerate(AXES)},
            **{f"drag.{a}": values(f"damping_linear.{a}") + values(f"damping_quadratic.{a}") * v_rms[i]
               for i, a in enumerate(AXES)}}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--keep", default=None, help="folder for the logs and the fit (default: a temporary one)")
    ap.add_argument("--extra", default="", help="more flags for uvms identify (quoted)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "identify_accuracy.json"))
    a = ap.parse_args(argv)
    import numpy as np

    from uvms_jax import io
    from uvms_jax.identify import params
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(a.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        t0 = time.perf_counter()
        paths, true, v_rms = make_logs(folder, a.duration)
        t_logs = time.perf_counter() - t0
        from identify_speed import run_once                 # the same fresh-process run
        wall, rep, cmd = run_once(paths, PRIOR, folder / "fit", ["--holdout", "e3", *a.extra.split()], free=FREE)
        from sweeps import logs
        held = logs.read_file(paths[2], n_joints=true.n_joints, m_thrusters=8)
    prior = io.load_preset(PRIOR)
    truth = {n: params.prior_value(true, n) for n in FREE if n != "thrust_gain"} | {"thrust_gain": GAIN}
    est = {n: rep["parameters"][n]["value"] for n in FREE}
    rigid = np.asarray(params.rigid_diagonal(prior))
    d_true = derived(lambda n: truth[n] if n in truth else params.prior_value(true, n), rigid, v_rms)
    d_est = derived(lambda n: est[n] if n in est else params.prior_value(prior, n), rigid, v_rms)
    rows = {}
    for n in FREE:
        r = rep["parameters"][n]
        lo, hi = r["ci95"]
        rows[n] = {"truth": truth[n], "value": r["value"], "std": r["std"],
                   "rel_error": abs(r["value"] - truth[n]) / abs(truth[n]), "inside95": bool(lo <= truth[n] <= hi)}
    for k in d_true:
        rows[k] = {"truth": float(d_true[k]), "value": float(d_est[k]),
                   "rel_error": float(abs(d_est[k] - d_true[k]) / abs(d_true[k]))}
    errs = np.array([rows[k]["rel_error"] for k in WELL])
    ceiling = {}
    for ch in ("nu", "omega", "quat", "position"):
        if ch in held:
            s = held[ch]
            y = s.y if ch != "quat" else None
            if y is not None:
                sig = np.broadcast_to(np.asarray(SENSORS[ch]["noise"], float), (y.shape[1],))
                for j, nm in enumerate({"nu": AXES, "omega": "pqr", "position": "xyz"}[ch]):
                    ceiling[f"{ch}.{nm}"] = float(100 * (1 - sig[j] / np.std(y[:, j])))
    out = {"command": cmd.replace(str(folder), "<logs>").replace(sys.executable, "python"),
           "duration_s": a.duration, "free": FREE, "well_excited": WELL,
           "median_rel_error_well": float(np.median(errs)), "max_rel_error_well": float(np.max(errs)),
           "inside95": float(np.mean([rows[n]["inside95"] for n in FREE])), "parameters": rows,
           "v_rms": v_rms.tolist(), "fit_holdout": rep["fit"].get("holdout"),
           "fit_holdout_prior": rep["fit"].get("holdout_prior"), "fit_noise_ceiling": ceiling,
           "iterations": rep["info"]["iterations"], "converged": rep["info"]["converged"], "s2": rep["s2"],
           "identify_wall_s": wall, "logs_s": t_logs, "cpus": os.cpu_count(),
           "load": os.getloadavg()}
    print(json.dumps({k: v for k, v in out.items() if k != "parameters"}, indent=1))
    for k in FREE + list(d_true):
        r = rows[k]
        print(f"{k:22s} truth {r['truth']:10.4g}  value {r['value']:10.4g}  error {100 * r['rel_error']:6.2f} %"
              + (f"  {'inside' if r['inside95'] else 'OUTSIDE'}" if "inside95" in r else ""))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
