"""Uncertainty specs (TOML, `--uncertainty FILE`): a distribution per quantity -> draws.

Model quantities are drawn here on the host (numpy, the study's seed) and applied by
`uvms_jax.uncertainty.perturb`; disturbance quantities are spreads of
`uvms_jax.scenarios.DisturbanceSpec`, drawn per seed inside the program. The format, every
key and the default spec: docs/formats.md#uncertainty.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import UsageError
from .files import read_toml

MODEL_KEYS = ("mass_scale", "added_mass_scale", "damping_scale", "com_shift", "cob_shift", "payload",
              "time_constant_scale", "sensor_noise_scale")
VECTOR_KEYS = ("com_shift", "cob_shift")       # drawn per axis: (samples, 3)
DIST_KEYS = ("current_scale", "current_phase", "current_yaw", "gm_sigma", "noise_pos", "noise_att", "noise_lin_vel",
             "noise_ang_vel", "noise_q", "noise_qd", "init_pos", "init_att")

DEFAULT = {
    "mass_scale": {"dist": "uniform", "low": 0.95, "high": 1.05},
    "added_mass_scale": {"dist": "uniform", "low": 0.8, "high": 1.2},
    "damping_scale": {"dist": "uniform", "low": 0.7, "high": 1.3},
    "com_shift": {"dist": "normal", "mean": 0.0, "std": 0.005},
    "payload": {"dist": "uniform", "low": 0.0, "high": 20.0},
    "current_scale": {"value": 0.2},
    "current_phase": {"value": 0.5},
    "current_yaw": {"value": 0.3},
    "noise_pos": {"value": 0.005},
    "noise_att": {"value": 0.002},
    "init_pos": {"value": 0.1},
}
DEFAULT_FAILURE = {"J7": 2.0}


def _dist(name, spec):
    where = f"[uncertainty.{name}]"
    if not isinstance(spec, dict):
        raise UsageError(f"{where}: expected a table")
    kind = spec.get("dist", "fixed")
    keys = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma"),
            "fixed": ("value",)}
    if kind not in keys:
        raise UsageError(f"{where}.dist: unknown distribution {kind!r} (uniform, normal, lognormal, fixed)")
    for k in spec:
        if k != "dist" and k not in keys[kind]:
            raise UsageError(f"{where}.{k}: unknown key for {kind} (expected {', '.join(keys[kind])})")
    vals = {}
    for k in keys[kind]:
        v = spec.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UsageError(f"{where}.{k}: expected a finite number, got {v!r}")
        vals[k] = float(v)
    if kind == "uniform" and not vals["low"] < vals["high"]:
        raise UsageError(f"{where}: low must be < high")
    if kind in ("normal", "lognormal") and vals.get("std", vals.get("sigma")) < 0:
        raise UsageError(f"{where}: the spread must be >= 0")
    if name in DIST_KEYS and (kind != "fixed" or vals["value"] < 0):
        raise UsageError(f"{where}: a disturbance spread is given as value = x >= 0")
    return kind, vals


def read_spec(path):
    """(uncertainty {name: (kind, vals)}, montecarlo settings dict) from a TOML file (or defaults)."""
    if path is None:
        raw, mc = DEFAULT, {}
    else:
        data = read_toml(path, "uncertainty")
        for k in data:
            if k not in ("uncertainty", "montecarlo"):
                raise UsageError(f"{path}: unknown table [{k}] (expected uncertainty, montecarlo)")
        raw, mc = data.get("uncertainty", {}), data.get("montecarlo", {})
    out = {}
    for name, spec in raw.items():
        if name not in MODEL_KEYS + DIST_KEYS:
            raise UsageError(f"[uncertainty.{name}]: unknown quantity (expected {', '.join(MODEL_KEYS + DIST_KEYS)})")
        out[name] = _dist(name, spec)
    return out, mc


def draw_model_values(unc, samples, rng):
    """{name: array} for the model quantities: (samples,) for the scalars, (samples, 3) for
    com_shift and cob_shift (each axis an independent draw of the same distribution)."""
    vals = {}
    for name in MODEL_KEYS:
        if name not in unc:
            continue
        kind, v = unc[name]
        shape = (samples, 3) if name in VECTOR_KEYS else (samples,)
        if kind == "uniform":
            vals[name] = rng.uniform(v["low"], v["high"], shape)
        elif kind == "normal":
            vals[name] = rng.normal(v["mean"], v["std"], shape)
        elif kind == "lognormal":
            vals[name] = np.exp(rng.normal(v["mean"], v["sigma"], shape))
        else:
            vals[name] = np.full(shape, v["value"])
    return vals


def value_columns(values):
    """samples.csv column names of the drawn values (NAME_x/_y/_z for the per-axis shifts)."""
    cols = []
    for k, v in values.items():
        cols += [f"{k}_{a}" for a in "xyz"] if np.ndim(v) == 2 else [k]
    return cols


def value_cells(values, i):
    """The drawn values of sample i, in the order of value_columns."""
    return [float(x) for v in values.values() for x in np.ravel(v[i])]


def disturbance_spec(path, command):
    """The DisturbanceSpec of an uncertainty file's disturbance quantities, for commands
    that sample disturbances only (a model quantity in the file is a UsageError); path
    None: the default spec's disturbance spreads."""
    unc, _ = read_spec(path)
    model = [k for k in unc if k in MODEL_KEYS]
    if path is not None and model:
        raise UsageError(f"{path}: {command} samples disturbances only; {model[0]} is for uvms montecarlo")
    return _disturbances(unc)


def robust_spec(path):
    """(DisturbanceSpec, model quantities {name: (kind, vals)}) of an uncertainty file, for
    robust tuning (`uvms tune`: one model draw per seed); path None: the default spec's
    disturbance spreads and no model quantities (the nominal plant)."""
    unc, _ = read_spec(path)
    model = {} if path is None else {k: v for k, v in unc.items() if k in MODEL_KEYS}
    return _disturbances(unc), model


def _disturbances(unc):
    from uvms_jax import scenarios
    return scenarios.DisturbanceSpec(**{k: unc[k][1]["value"] for k in DIST_KEYS if k in unc})
