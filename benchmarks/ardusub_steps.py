"""ArduSub's default parameters on the BlueROV2 Heavy + Alpha 5: a 1 m depth step and a 2 m
lateral step (issue 29's acceptance), at ArduSub's 400 Hz loop rate.

Each step is a mission file (docs/examples/missions/bluerov2_{depth,lateral}_step.toml): the
reference holds still and the vehicle starts 1 m above it / 2 m beside it, so the controller
shapes its own target as a pilot's hold change does. For each step the script runs
`uvms simulate` (float32, the preset's T200 thrusters and their lag) and reports, from its
metrics.json and trajectory.npz:

- the 2 % settle time of the stepped axis (the last time its error leaves 2 % of the step)
  and its overshoot;
- the time any thruster spends at its limit (|thrust| ≥ 99.5 % of the T200's bound, per
  thruster, the worst one) and whether the command's `settled` flag is set;
- the largest roll/pitch excursion on the way.

    python benchmarks/ardusub_steps.py [--out runs/ardusub-steps]

Writes steps.json and steps.md in --out. Exit status 1 when a step does not settle or a
thruster is pinned (at its limit for more than 10 % of the run): the acceptance reads
"settle without thrusters pinned at their limits".
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "docs" / "examples" / "missions"
STEPS = {"depth": ("bluerov2_depth_step.toml", 2, 1.0), "lateral": ("bluerov2_lateral_step.toml", 1, 2.0)}
PINNED = 0.10            # a thruster at its limit for more than this fraction of the run is pinned


def run_step(name: str, out: Path) -> dict:
    """One step through `uvms simulate`; the figures of the module's docstring."""
    mission, axis, size = STEPS[name]
    d = out / name
    argv = [sys.executable, "-m", "sweeps.cli", "simulate", "--preset", "bluerov2_heavy_alpha5",
            "--controller", "ardusub", "--control-dt", "0.0025", "--mission", str(MISSIONS / mission),
            "--out", str(d), "--quiet"]
    subprocess.run(argv, check=True, cwd=ROOT)
    metrics = json.loads((d / "metrics.json").read_text())
    tr = np.load(d / "trajectory.npz")
    t, p, ref = tr["t"], tr["p"], tr["ref_p"]
    e = p[:, axis] - ref[:, axis]                        # [m] error of the stepped axis (NED)
    outside = np.nonzero(np.abs(e) > 0.02 * size)[0]
    settle = float(t[outside[-1] + 1]) if outside.size and outside[-1] + 1 < t.size else (
        float("inf") if outside.size else 0.0)
    sign = -np.sign(e[0])                                 # the direction of travel
    overshoot = float(max(0.0, np.max(sign * e)) / size)
    thrust = tr["thrust"]                                 # (T, m) [N] the thrusts applied
    f_min, f_max = thruster_bounds()
    at_limit = np.mean((thrust >= 0.995 * f_max) | (thrust <= 0.995 * f_min), axis=0)
    euler = np.degrees(tr["euler"])
    return {"step": name, "size_m": size, "settle_2pct_s": settle, "overshoot": overshoot,
            "final_error_m": float(e[-1]), "settled": bool(metrics["settled"]),
            "diverged": bool(metrics["diverged"]), "worst_thruster_at_limit": float(np.max(at_limit)),
            "max_abs_roll_deg": float(np.max(np.abs(euler[:, 0]))),
            "max_abs_pitch_deg": float(np.max(np.abs(euler[:, 1]))),
            "sat": {k: v for k, v in metrics.items() if k.startswith("sat_")}}


def thruster_bounds():
    """The preset's per-thruster force limits f_min, f_max (m,) [N] (the T200's, asymmetric)."""
    import uvms_jax as u
    model = u.load_preset("bluerov2_heavy_alpha5")
    return np.asarray(model.actuators.f_min), np.asarray(model.actuators.f_max)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="runs/ardusub-steps")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = [run_step(name, out) for name in STEPS]
    (out / "steps.json").write_text(json.dumps(rows, indent=2))
    lines = ["| step | 2 % settle [s] | overshoot | final error [m] | settled | worst thruster at limit | max roll / pitch [deg] |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['size_m']:g} m {r['step']} | {r['settle_2pct_s']:.2f} | {100 * r['overshoot']:.1f} % | "
                     f"{r['final_error_m']:+.4f} | {r['settled']} | {100 * r['worst_thruster_at_limit']:.1f} % | "
                     f"{r['max_abs_roll_deg']:.2f} / {r['max_abs_pitch_deg']:.2f} |")
    (out / "steps.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    ok = all(r["settled"] and r["worst_thruster_at_limit"] <= PINNED and np.isfinite(r["settle_2pct_s"]) for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    os.environ.setdefault("PYTHONPATH", str(ROOT))
    sys.exit(main())
