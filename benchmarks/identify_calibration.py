"""Interval calibration of `uvms_jax.identify` (a benchmark, not a CI test): over many noise
seeds, how often the 95 % intervals contain the truth, and the parameter errors.

    python benchmarks/identify_calibration.py --seeds 50        # ~3-6 s a seed after one compile

Last run (benchmarks/results/identify_calibration.json, load average 6.5-7.7 on the shared 2-core
machine): 50 seeds, 95.0 % of the 95 % intervals contain the truth (per parameter 92-98 %), 5.8 s a
seed, 170 s for the first (compile included).

The structure is tests/test_identify.py's (2-link test model, 8 free parameters, two 10 s
experiments, mocap 10 Hz 1 cm, attitude 25 Hz 0.002 rad): one compiled fit for every seed.
Prints per parameter the coverage of the 95 % interval, the median and maximum relative error
and the median relative standard error; writes benchmarks/results/identify_calibration.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import uvms_jax as U  # noqa: E402
from uvms_jax.identify import params, solve  # noqa: E402

import test_identify as T  # noqa: E402  (the test's structure, truth and sensors)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=50)
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "identify_calibration.json"))
    a = ap.parse_args(argv)
    model = U.load_model_file(str(T.MODEL))
    truth = params.apply(model, T.NAMES, jnp.asarray(T.TRUTH))
    inside, err, rel, times = [], [], [], []
    for s in range(a.seeds):
        t0 = time.perf_counter()
        exps = T._experiments(model, truth, noise_seed=1000 + 2 * s)
        pb, layout, res, x = T._fit(model, exps)
        unc = solve.uncertainty(pb, res)
        times.append(time.perf_counter() - t0)
        inside.append((unc["lo95"] <= T.TRUTH) & (T.TRUTH <= unc["hi95"]))
        err.append(np.abs(x - T.TRUTH) / np.abs(T.TRUTH))
        rel.append(unc["rel_std"])
        print(f"seed {s}: {int(np.sum(inside[-1]))}/{len(T.NAMES)} inside, {times[-1]:.1f} s", flush=True)
    inside, err, rel = np.array(inside), np.array(err), np.array(rel)
    rows = {n: {"coverage95": float(inside[:, i].mean()), "median_rel_error": float(np.median(err[:, i])),
                "max_rel_error": float(err[:, i].max()), "median_rel_std": float(np.median(rel[:, i]))}
            for i, n in enumerate(T.NAMES)}
    out = {"seeds": a.seeds, "coverage95_all": float(inside.mean()), "parameters": rows,
           "seconds_per_seed_median": float(np.median(times[1:] if len(times) > 1 else times)),
           "first_seed_s (compile included)": times[0]}
    print(json.dumps(out, indent=2))
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    Path(a.out).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
