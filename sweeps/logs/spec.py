"""A log signal between the map file and a reader: what to read (`FileSpec`, `SignalSpec`),
what a reader returns (`Raw`: times and values as logged), and `convert`, the one path from a
raw signal to a `Signal` of uvms_jax.identify.data (units, Euler form, quaternion order, frames,
the checks).

    raw (columns as listed) -> raw / per (when `per` names an increment's duration column, last)
        -> raw * scale + offset -> SI by the unit -> Euler -> quaternion, xyzw -> wxyz
        -> NED/FRD -> NaN and time-order checks, unit quaternions (sweeps.logs.checks)
"""

from __future__ import annotations

import dataclasses

import numpy as np

from uvms_jax.identify.data import CHANNELS, Signal

from ..errors import UsageError
from . import checks, units


@dataclasses.dataclass
class FileSpec:
    name: str
    format: str | None = None
    path: str | None = None
    time: str | None = None
    time_unit: str | None = None
    delimiter: str | None = None


@dataclasses.dataclass
class SignalSpec:
    """One signal of the map, as a reader needs it (`selector`: the columns / field / topic /
    message that hold it) and as the conversion needs it (units, frames, scale, offset)."""
    key: str
    channel: str
    file: str
    where: str
    columns: list | None = None            # CSV / DataFlash column names, npz column indices
    field: str | None = None               # npz array, ROS message field path
    topic: str | None = None
    message: str | None = None             # DataFlash message name
    instance: int | None = None            # DataFlash instance (field I)
    joints: list | None = None             # JointState names, in the model's order
    unit: list | str | None = None
    world: str = "NED"
    body: str = "FRD"
    order: str = "wxyz"
    form: str = "quaternion"
    scale: object = 1.0
    offset: object = 0.0
    per: str | None = None
    noise: list | None = None
    on_nan: str = "error"
    duplicates: str = "error"
    time: str | None = None
    time_unit: str | None = None


@dataclasses.dataclass
class Raw:
    """What a reader returns for one signal: times in the file's unit, values as logged
    (N, k), the row numbers and their label for messages, and the columns' names."""
    t: np.ndarray
    y: np.ndarray
    columns: list
    source: str
    rows: np.ndarray | None = None
    label: str = "row"
    time_unit: str | None = None           # a reader that knows it (ROS: ns -> already s)


def channel_of(key: str, where: str) -> str:
    """The channel of a signal key "<channel>" or "<channel>.<label>"."""
    ch = key.split(".", 1)[0]
    if ch not in CHANNELS:
        raise UsageError(f"{where}: unknown channel {ch!r} ({checks.hint(ch, CHANNELS, 'channels')}); "
                         "a signal's key is a channel or <channel>.<label>")
    return ch


def _factors(spec: SignalSpec, width: int, columns):
    """Per column, the factor to SI of the signal's unit(s); a UsageError when a unit is unknown
    or of the wrong kind for the channel."""
    dims = units.dims_of(spec.channel, width, spec.form)
    if len(dims) != width:
        raise UsageError(f"{spec.where}: channel {spec.channel}"
                         + (" from Euler angles" if spec.form == "euler" else "")
                         + f" has {len(dims)} columns, got {width} ({', '.join(map(str, columns))})")
    given = spec.unit
    if given is None:
        given = [units.DEFAULT_UNIT[d[0]] for d in dims]
    elif isinstance(given, str):
        given = [given] * width
    if len(given) != width:
        raise UsageError(f"{spec.where}: {len(given)} units for {width} columns")
    out = []
    for u, d, c in zip(given, dims, columns):
        f = units.factor(u, d)
        if f is None:
            known = units.canonical_unit(u) is not None or ("pwm" in d and u in units.PWM_UNITS)
            names = units.unit_names(d)
            why = (f"is not a {' or '.join(d)} unit" if known else f"is an unknown unit ({checks.hint(u, names)})")
            if known:
                why += f" (use {', '.join(names[:6])})"
            raise UsageError(f"{spec.where}: unit {u!r} of {c} {why}")
        out.append(f)
    return np.asarray(out)


def _per_column(v, width, where, what):
    v = np.asarray(v, float)
    if v.ndim == 0:
        return np.full(width, float(v))
    if v.shape != (width,):
        raise UsageError(f"{where}: {what} has {v.size} values for {width} columns")
    return v


def convert(spec: SignalSpec, raw: Raw, n_joints=None, m_thrusters=None) -> Signal:
    """The Signal of one raw signal: units, form, order, frames and the checks (module notes)."""
    y = np.asarray(raw.y, float)
    t = np.asarray(raw.t, float)
    cols = list(raw.columns)
    if spec.per is not None:                         # increments over a duration column (last)
        y, dur, cols = y[:, :-1], y[:, -1:], cols[:-1]
        with np.errstate(divide="ignore", invalid="ignore"):
            y = np.where(dur > 0, y / dur, np.nan)
    width = y.shape[1]
    time_unit = raw.time_unit or spec.time_unit or "s"
    tf = units.factor(time_unit, ("time",))
    if tf is None:
        raise UsageError(f"{spec.where}: unknown time unit {time_unit!r} "
                         f"({checks.hint(time_unit, units.unit_names(('time',)))})")
    t = t * tf
    f = _factors(spec, width, cols)
    scale = _per_column(spec.scale, width, spec.where, "scale")
    offset = _per_column(spec.offset, width, spec.where, "offset")
    t, y = checks.clean(t, y, f"{raw.source} ({spec.key})", cols, spec.on_nan, spec.duplicates, raw.rows, raw.label)
    y = (y * scale + offset) * f
    if spec.channel == "quat":
        if spec.form == "euler":
            y = units.euler_to_quat(y)
        elif spec.order == "xyzw":
            y = y[:, [3, 0, 1, 2]]
        y = checks.unit_quaternions(y, raw.source)
    y = units.convert(spec.channel, y, spec.world, spec.body)
    if spec.channel == "quat":
        y = units.continuous(y / np.linalg.norm(y, axis=1, keepdims=True))
    width = y.shape[1]
    want = {"q": n_joints, "qd": n_joints, "tau_q": n_joints, "thrust": m_thrusters, "pwm": m_thrusters}
    if want.get(spec.channel) is not None and width != want[spec.channel]:
        what = "joints" if spec.channel in ("q", "qd", "tau_q") else "thrusters"
        raise UsageError(f"{spec.where}: {spec.channel} has {width} columns but the model has "
                         f"{want[spec.channel]} {what}")
    noise = None
    if spec.noise is not None:
        noise = spec.noise if spec.noise.size == width else (
            np.full(width, spec.noise[0]) if spec.noise.size == 1 else None)
        if noise is None:
            raise UsageError(f"{spec.where}: noise has {spec.noise.size} values for {width} columns")
    return Signal(spec.channel, t, y, source=raw.source, noise=noise)
