"""Gains files (TOML): one table per controller, diagonals as lists, a scalar meaning that
scalar times identity. Canonical names:

    [proposed]   K_lambda (6), K_s (6), K_theta_inv (4), beta (scalar), K_d (6), K_w (6)
    [pid]        K1 (6), K2 (6), K3 (6)
    [robust]     K4 (6), K5 (6)
    [smc]        lambda_s (6), K6 (6), K7 (6)
    [joints]     Kp_q (n), Ki_q (n), Kd_q (n)

and for a user's controller (--controller FILE.py:ATTR) a table named after it, with the
gains of its specification. A table may give any subset of its gains; the rest keep their
defaults (the paper's values for the built-ins). Every gain must be finite and within its
spec's bounds (>= 0 for the built-ins). Errors name the file, the table and the field (one line).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..errors import UsageError
from .files import read_toml

TABLES = ("proposed", "pid", "robust", "smc", "joints")


def builtin_specs() -> dict:
    """{table: GainSpec} of the built-in controllers and the joint PID."""
    from uvms_jax.controllers import REGISTRY
    return {name: c.spec for name, c in REGISTRY.items()}


def paper_gains(table: str, n_joints: int, spec=None):
    """The defaults of a table's gains (the paper's for the built-ins; `spec` for another);
    UsageError on an unknown built-in."""
    if spec is None:
        specs = builtin_specs()
        if table not in specs:
            from uvms_jax.controllers import NAMES
            raise UsageError(f"unknown controller {table!r} (choose from {', '.join(NAMES)})")
        spec = specs[table]
    return spec.defaults(n_joints)


def _coerce(value, length, where, lower=0.0, upper=math.inf):
    """A TOML value -> float vector of `length` (None: a scalar gain)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, list)):
        raise UsageError(f"{where}: expected a number or a list of numbers, got {value!r}")
    if isinstance(value, list):
        if any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
            raise UsageError(f"{where}: expected a list of numbers")
        if length is None:
            raise UsageError(f"{where}: expected a scalar, got a list of {len(value)}")
        if len(value) != length:
            raise UsageError(f"{where}: expected {length} values (or one scalar), got {len(value)}")
        arr = np.asarray(value, dtype=float)
    else:
        arr = np.full(length, float(value)) if length is not None else np.asarray(float(value))
    if not np.all(np.isfinite(arr)):
        raise UsageError(f"{where}: gains must be finite, got {value!r}")
    if np.any(arr < lower) or np.any(arr > upper):
        bounds = ">= 0" if (lower, upper) == (0.0, math.inf) else f"within [{lower:g}, {upper:g}] (the controller's spec)"
        raise UsageError(f"{where}: gains must be {bounds}, got {value!r}")
    return arr


def gains_from_table(table: str, data: dict, n_joints: int, where: str, spec=None):
    """The Gains of `table` (its `spec`, default the built-in's) with the fields of `data`
    replacing the defaults."""
    spec = spec or builtin_specs()[table]
    base = paper_gains(table, n_joints, spec)
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    if not isinstance(data, dict):
        raise UsageError(f"{where}: expected a table")
    new = {}
    for key, value in data.items():
        if key not in fields:
            raise UsageError(f"{where}.{key}: unknown gain (expected {', '.join(fields)})")
        shape = np.shape(fields[key])
        new[key] = _coerce(value, shape[0] if shape else None, f"{where}.{key}", spec[key].lower, spec[key].upper)
    import jax.numpy as jnp
    return dataclasses.replace(base, **{k: jnp.asarray(v, jnp.asarray(fields[k]).dtype) for k, v in new.items()})


def read_gains_file(path, n_joints: int, specs: dict | None = None) -> dict:
    """{table: Gains} for every table of the file (others are absent); `specs` {table:
    GainSpec} adds the tables of other controllers (a user's) to the built-ins'."""
    specs = {**builtin_specs(), **(specs or {})}
    path = Path(path)
    data = read_toml(path, "gains")
    out = {}
    for table, body in data.items():
        if table not in specs:
            raise UsageError(f"{path}: unknown table [{table}] (expected {', '.join(specs)})")
        out[table] = gains_from_table(table, body, n_joints, f"{path}: [{table}]", specs[table])
    return out


def _shortest(x, dtype) -> float:
    """x as the shortest decimal that round-trips at its own precision (float32 gains are
    written as float32 decimals: 2000.0002, not 2000.000244140625)."""
    if np.dtype(dtype) == np.float32:
        return float(str(np.float32(x)))
    return float(x)


def as_tables(gains_by_table: dict) -> dict:
    """{table: {gain: number or list}} of {table: Gains}, numbers at their own precision (the
    gains file's content as data: manifests record it)."""
    out = {}
    for table, g in gains_by_table.items():
        out[table] = {}
        for f in dataclasses.fields(g):
            a = np.asarray(getattr(g, f.name))
            v = [_shortest(x, a.dtype) for x in a.ravel()]
            out[table][f.name] = v[0] if a.ndim == 0 else v
    return out


def write_gains_file(path, gains_by_table: dict) -> None:
    """Write {table: Gains} in the same format (readable by every command)."""
    lines = []
    for table, body in as_tables(gains_by_table).items():
        lines.append(f"[{table}]")
        for name, v in body.items():
            text = repr(v) if not isinstance(v, list) else "[" + ", ".join(repr(x) for x in v) + "]"
            lines.append(f"{name} = {text}")
        lines.append("")
    tmp = Path(str(path) + ".tmp")
    tmp.write_text("\n".join(lines))
    tmp.replace(path)


def check_positive_float(name, value):
    if not (math.isfinite(value) and value > 0):
        raise UsageError(f"--{name} must be a positive number, got {value}")
