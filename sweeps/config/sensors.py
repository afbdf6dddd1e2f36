"""Sensors files (TOML, `--sensors FILE`): `[sensors.CHANNEL]` tables -> a
`uvms_jax.sensors.Sensors` spec, and the spec back as plain numbers (manifests).

    [sensors.position]      # CHANNEL: position | attitude | velocity | rate | joints
    noise = [0.2, 0.2, 0.02]    # σ of white noise per sample, per axis (or one number)
    bias = 0.0                  # σ of a constant bias drawn once per run
    period = 1.0                # s, sample and hold (0: every control period)
    delay = 0.3                 # s, rounded to whole control periods

Top-level keys other than `sensors` and an optional `notes` string are errors; so are an
unknown channel or key, a negative or non-finite value, a wrong array length and a period
shorter than the control period. Every error is a `UsageError` naming the file and the
field. The format: docs/formats.md#sensors.
"""

from __future__ import annotations

from ..errors import UsageError
from .files import read_toml

TOP_KEYS = ("sensors", "notes")


def _number_or_list(v) -> bool:
    ok = lambda x: isinstance(x, (int, float)) and not isinstance(x, bool)
    return ok(v) or (isinstance(v, list) and all(ok(x) for x in v))


def read_tables(path) -> dict:
    """{channel: {key: value}} of a sensors file (structure and types checked; values are
    checked by `spec`)."""
    from uvms_jax.sensors import CHANNELS, KEYS
    data = read_toml(path, "sensors")
    for k in data:
        if k not in TOP_KEYS:
            raise UsageError(f"{path}: unknown top-level key {k!r} (expected [sensors.CHANNEL] tables "
                             "and an optional notes)")
    if "notes" in data and not isinstance(data["notes"], str):
        raise UsageError(f"{path}: notes must be a string")
    tables = data.get("sensors", {})
    if not isinstance(tables, dict):
        raise UsageError(f"{path}: sensors must be tables [sensors.CHANNEL]")
    for name, table in tables.items():
        if name not in CHANNELS:
            raise UsageError(f"{path}: sensors.{name}: unknown channel (choose from {', '.join(CHANNELS)})")
        if not isinstance(table, dict):
            raise UsageError(f"{path}: sensors.{name}: expected a table [sensors.{name}]")
        for k, v in table.items():
            if k not in KEYS:
                raise UsageError(f"{path}: sensors.{name}.{k}: unknown key (choose from {', '.join(KEYS)})")
            if not _number_or_list(v):
                raise UsageError(f"{path}: sensors.{name}.{k}: expected a number or a list of numbers, got {v!r}")
            if k in ("period", "delay") and isinstance(v, list):
                raise UsageError(f"{path}: sensors.{name}.{k}: expected one number [s], got a list")
    return tables


def spec(tables: dict, n_joints: int, dtype=None, control_dt: float = 0.01, where: str = "sensors"):
    """The Sensors spec of `read_tables`' channels (UsageError '<where>: sensors.CHANNEL.KEY: ...')."""
    from uvms_jax import sensors
    try:
        s = sensors.make(n_joints, dtype, **tables)
        sensors.check_rates(s, control_dt)
    except ValueError as e:
        raise UsageError(f"{where}: {e}" + (" (--control-dt)" if "control period" in str(e) else "")) from None
    return s


def load(path, n_joints: int, dtype=None, control_dt: float = 0.01):
    """The Sensors spec of a sensors file for a model of n_joints joints and this control period."""
    return spec(read_tables(path), n_joints, dtype, control_dt, where=str(path))


def as_plain(s, dt: float):
    """{channel: {noise: [...], bias: [...], period, delay, delay_periods}} of a spec (plain
    numbers, for manifest.json), or None without sensors."""
    if s is None:
        return None
    import numpy as np
    from uvms_jax.sensors import CHANNELS, delays
    from .gains import _shortest
    d = dict(zip(CHANNELS, delays(s, dt)))
    short = lambda a: [_shortest(x, np.asarray(a).dtype) for x in np.asarray(a).ravel()]
    out = {}
    for name in CHANNELS:
        c = getattr(s, name)
        out[name] = {"noise": short(c.noise), "bias": short(c.bias), "period": short(c.period)[0],
                     "delay": short(np.asarray(c.delay, np.asarray(c.period).dtype))[0],
                     "delay_periods": int(d[name])}
    return out
