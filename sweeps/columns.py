"""Output columns: their names (one list per concept), units, and the health columns of a run.

Every CSV a command writes (through `sweeps.store`) has a `units.json` beside it ({file: {column: unit}}), made
from `units_of(columns)`; metrics.json carries the same under "units". The J names are
`uvms_jax.metrics.NAMES`; the health quantities are `uvms_jax.health`'s.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from uvms_jax import health
from uvms_jax.metrics import NAMES

J_NAMES = list(NAMES)
MARGINS = ["margin_1", "margin_2", "margin_3", "r_star"]
TAIL = ["tail_pos_error", "tail_att_error"]
# the adaptive estimate's health (the proposed controller only; other rows leave them empty)
THETA = ["theta_error_1", "theta_error_2", "theta_error_3", "theta_error_4", "theta_drift", "theta_drifted"]

UNITS = {
    "J1": "m s", "J2": "m s", "J3": "m s",          # S3: the tip's x, y, z
    "J4": "rad s", "J5": "rad s", "J6": "rad s",
    "J7": "m", "J8": "N s", "loss": "m s + rad s (J1 + ... + J6)",
    "margin_1": "1 (eigenvalue of the stability condition; > 0 holds)",
    "margin_2": "1 (eigenvalue of the stability condition; > 0 holds)",
    "margin_3": "1 (eigenvalue of the stability condition; > 0 holds)",
    "r_star": "ultimate bound of the composite error (stability.margins)",
    "tail_pos_error": "m", "tail_att_error": "rad",
    "theta_error_1": "N (Θ̂_1 − Θ_1: the estimate of B − W less the true value, at the mission's end)",
    "theta_error_2": "N m", "theta_error_3": "N m", "theta_error_4": "N m",
    "theta_drift": "1 (restoring-wrench error of Θ̂_g over the true one; > 1 drifted: uvms_jax.health)",
    "theta_drifted": "true/false",
    "diverged": "true/false", "settled": "true/false", "failed": "true/false",
    "sample": "index", "controller": "name", "gains": "name (of the gains file)", "scenario": "name", "seed": "index",
    "com_shift_x": "m", "com_shift_y": "m", "com_shift_z": "m",
    "cob_shift_x": "m", "cob_shift_y": "m", "cob_shift_z": "m", "payload": "kg",
    "mass_scale": "1 (factor)", "added_mass_scale": "1 (factor)", "damping_scale": "1 (factor)",
}
STATS = ("_mean", "_std", "_worst", "_q05", "_q50", "_q95")   # suffixes of a statistic
SAT_UNIT = "1 (fraction of the mission's control periods at the limit)"


def param_columns(labels) -> list:
    """The columns of tuning parameters (`GainSpace.labels()`): a whole gain or a scalar by its
    name (K_s, beta), one entry as NAME[i] (K_w[5]), the entries of a tied group joined by
    "|" (K_s[0|1|2]): no column name holds a comma (docs/formats.md#tune)."""
    return [label.replace(",", "|") for label in labels]


def sat_columns(names) -> list:
    """sat_<actuator> for the actuator names of `health.actuator_names`."""
    return [f"sat_{n}" for n in names]


def unit(column: str) -> str:
    """The unit of one output column ('' when it has none to state)."""
    if column == "paper_J8":
        return "not stated by the paper"
    if column.startswith("paper_"):                 # table1.csv: the paper's values of the same index
        return unit(column[len("paper_"):])
    if column.startswith("sat_"):                   # sat_<actuator>, sat_<actuator>_mean
        return SAT_UNIT
    for suffix in STATS:                            # J3_mean, loss_worst, ...: the quantity's unit
        if column.endswith(suffix) and column[: -len(suffix)] in UNITS:
            return UNITS[column[: -len(suffix)]]
    return UNITS.get(column, "")


def units_of(columns) -> dict:
    return {c: unit(c) for c in columns}


# uvms sweep's results.csv: a row aggregates the seeds of a gain set
SWEEP_UNITS = {"diverged": "count of seeds", "settled": "count of seeds", "theta_drifted": "count of seeds"}
# uvms tune's history.csv: its loss is normalised (each J by its value at the starting gains)
TUNE_UNITS = {"step": "index", "start": "index (0: the starting gains)", "loss": "1 (tracking + penalty)",
              "tracking": "1 (Σ_i w_i J_i / J_i at the starting gains, smooth J, mean over seeds)",
              "penalty": "1 (stability hinge)", "diverged": "count of tuning seeds", "grad_norm": "1 (log-gain space)",
              "skipped": "true/false", "time_s": "s", "rollouts": "count",
              "step_taken": "1 (multiple of the optimiser's update the line search took; 0: stayed)"}


def write_units(out: Path, files: dict, overrides=None) -> None:
    """units.json in `out`: {file name: {column: unit}} for `files` {file name: columns}, merged
    with what is there; `overrides` {column: unit} win."""
    path = Path(out) / "units.json"
    data = json.loads(path.read_text()) if path.exists() else {}
    data.update({name: {**units_of(cols), **{c: u for c, u in (overrides or {}).items() if c in cols}}
                 for name, cols in files.items()})
    path.write_text(json.dumps(data, indent=2, ensure_ascii=False) + "\n")


def health_cells(h, diverged, steps, names, adaptive=False) -> dict:
    """One run's health columns from its accumulator h (n_act + 7,) over `steps` control
    periods: sat_<name> (fraction), tail_pos_error, tail_att_error, settled (bool), and with
    `adaptive` (a controller with an estimate Θ̂_g: the proposed one) the THETA columns."""
    h = np.asarray(h, np.float64)
    out = {f"sat_{n}": float(v) for n, v in zip(names, health.saturation_fraction(h, steps))}
    out["tail_pos_error"], out["tail_att_error"] = (float(x) for x in health.tail_errors(h))
    out["settled"] = bool(health.settled(h, np.bool_(diverged)))
    if adaptive:
        err, drift = health.estimate_error(h)
        out.update({f"theta_error_{i + 1}": float(e) for i, e in enumerate(err)})
        out["theta_drift"], out["theta_drifted"] = float(drift), bool(health.drifted(h))
    return out


def settle_tolerance() -> dict:
    """The settled criterion, as the manifests record it."""
    return {"position_m": health.SETTLE_POS, "attitude_rad": health.SETTLE_ATT,
            "tail_fraction": health.TAIL_FRACTION,
            "rule": "not diverged, and over the last tail_fraction of the mission max ||e_pos|| <= "
                    "position_m and max |e_att| <= attitude_rad"}


def drift_tolerance() -> dict:
    """The drifted criterion of an adaptive estimate (theta_drifted), as the manifests record it."""
    return {"drift": health.DRIFT_TOL, "force_floor_of_weight": health.DRIFT_FORCE,
            "moment_floor_lever_m": health.DRIFT_ARM,
            "rule": "at the mission's end, max(|Θ̂_1 − Θ_1| / max(|Θ_1|, force_floor_of_weight W), "
                    "|k × (Θ̂_m − Θ_m)| / max(|k × Θ_m|, moment_floor_lever_m W)) > drift (k the down axis "
                    "in the body frame, Θ_m the moment part, W the whole UVMS's weight): the estimate's "
                    "restoring wrench is farther from the true one than Θ̂ = 0 is"}
