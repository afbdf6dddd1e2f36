"""Our own npz logs, read without a map (or through one, `field` naming an array):

* `trajectory.npz` of `uvms simulate` (one time base `t`, the control periods, SI, NED/FRD).
  The channels are what a logger on the vehicle would have recorded: the measurements the
  controller was given (meas_p, meas_euler -> quat, meas_nu, meas_q) and the commands that act
  over the period [t, t + dt) (actuator_cmd, the --delay already applied: thrust with
  thrusters, else wrench; tau_q the joint torques applied over the period, tau_applied). When
  the run had sensors (a measurement differs from the state), the true state comes as well, as
  `position.true`, `quat.true`, `nu.true`, `q.true` (not compared by `uvms identify` unless
  --channels names them); without sensors the measurements are the state and come once. What
  the actuators applied comes as `<channel>.applied` (thrust: the thrusters' lagged state at
  t; wrench: the mean over the period).
* an `experiment_to_npz` file: each signal with its own times, `t.<key>`, `y.<key>` (and
  `noise.<key>`), with `__experiment__` (JSON: name, source, per key its channel and source).

Through a map: [files.NAME] format = "npz", time = "t" (the time array); a signal's `field`
names its array and `columns` (indices) picks columns of it.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from uvms_jax.identify.data import Experiment, Signal

from ..errors import UsageError
from . import checks
from .spec import Raw, SignalSpec, channel_of, convert

FORMAT_KEY = "__experiment__"


def _load(path: Path):
    """The arrays of an npz file (a UsageError of one line when it is not one)."""
    if path.is_dir():
        raise UsageError(f"{path}: is a directory, not an npz log")
    if not path.exists():
        raise UsageError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise UsageError(f"{path}: is empty, not an npz log")
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError) as e:
        raise UsageError(f"{path}: is not an npz file ({type(e).__name__}: {str(e)[:60]})") from None


def experiment_to_npz(exp: Experiment, path) -> Path:
    """Write `exp` (any signals, own time bases) as an npz log that `read_file` reads back."""
    path = Path(path)
    meta = {"name": exp.name, "source": exp.source, "signals": {}}
    arrays = {}
    for k, s in exp.signals.items():
        meta["signals"][k] = {"channel": s.name, "source": s.source}
        arrays[f"t.{k}"] = np.asarray(s.t, np.float64)
        arrays[f"y.{k}"] = np.asarray(s.y, np.float64)
        if s.noise is not None:
            arrays[f"noise.{k}"] = np.asarray(s.noise, np.float64)
    arrays[FORMAT_KEY] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    return path


def _from_experiment_npz(path, z, n_joints, m_thrusters) -> Experiment:
    try:
        meta = json.loads(str(z[FORMAT_KEY]))
        entries = meta["signals"]
    except (ValueError, KeyError, TypeError):
        raise UsageError(f"{path}: {FORMAT_KEY} is not the metadata experiment_to_npz writes") from None
    sigs = {}
    for k, m in entries.items():
        where = f"{path}: signal {k}"
        ch = m.get("channel", channel_of(k, where))
        for part in ("t", "y"):
            if f"{part}.{k}" not in z:
                raise UsageError(f"{path}: no array {part}.{k} for signal {k}")
        y = np.asarray(z[f"y.{k}"], float)
        y = y[:, None] if y.ndim == 1 else y
        spec = SignalSpec(key=k, channel=ch, file=path.name, where=where)
        raw = Raw(t=z[f"t.{k}"], y=y, columns=[f"y.{k}[{j}]" for j in range(y.shape[1])],
                  source=m.get("source") or f"{path}:{k}")
        s = convert(spec, raw, n_joints, m_thrusters)
        if f"noise.{k}" in z:
            s = Signal(s.name, s.t, s.y, s.source, np.asarray(z[f"noise.{k}"], float))
        sigs[k] = s
    return Experiment(meta.get("name") or path.stem, sigs, source=str(path))


# trajectory.npz of `uvms simulate`: key -> (array, its columns: a slice, or "thrusters" /
# "wrench" / "joints" for the actuator blocks of a model with or without thrusters)
MEASURED = {"position": "meas_p", "quat": "meas_euler", "nu": "meas_nu", "q": "meas_q"}
TRUE = {"position": "p", "quat": "quat", "nu": "nu", "q": "q"}
INPUTS = {"thrust": ("actuator_cmd", "thrusters"), "wrench": ("actuator_cmd", "wrench"),
          "tau_q": ("tau_applied", slice(6, None)),
          "thrust.applied": ("actuator", "thrusters"), "wrench.applied": ("tau_applied", slice(0, 6))}
_TRUTH_OF = {"meas_p": "p", "meas_nu": "nu", "meas_q": "q", "meas_euler": "euler"}


def _had_sensors(z) -> bool:
    """Whether a measurement of the run differs from the true state (sensors or noise on)."""
    return any(m in z and t in z and not np.array_equal(z[m], z[t]) for m, t in _TRUTH_OF.items())


def _columns(cols, z, m_thrusters):
    """The slice of its array a key takes (None: the key does not apply to this model)."""
    if not isinstance(cols, str):
        return cols
    m = m_thrusters if m_thrusters is not None else (z["thrust"].shape[1] if "thrust" in z else 0)
    if cols == "thrusters":
        return slice(0, m) if m else None
    if cols == "wrench":
        return None if m else slice(0, 6)
    return slice(m if m else 6, None)


def _from_trajectory(path, z, n_joints, m_thrusters) -> Experiment:
    for need in ("t", "p", "quat"):
        if need not in z:
            raise UsageError(f"{path}: no array {need!r}: neither a trajectory.npz of uvms simulate "
                             f"nor an experiment_to_npz file (arrays: {', '.join(sorted(z)[:8])})")
    t = np.asarray(z["t"], float)
    sensed = _had_sensors(z)
    keys = {k: (a, None) for k, a in (MEASURED if sensed else TRUE).items()}
    if sensed:
        keys.update({f"{k}.true": (a, None) for k, a in TRUE.items()})
    keys["qd"] = ("qd", None)
    keys.update({k: (a, _columns(c, z, m_thrusters)) for k, (a, c) in INPUTS.items()})
    sigs = {}
    for key, (name, cols) in keys.items():
        if name not in z or (key in INPUTS and cols is None):
            continue
        y = np.asarray(z[name], float)
        y = y[:, None] if y.ndim == 1 else y
        if cols is not None:
            y = y[:, cols]
        if y.shape[1] == 0 or y.shape[0] != len(t):
            continue
        ch = key.split(".")[0]
        spec = SignalSpec(key=key, channel=ch, file=path.name, where=f"{path}: {name}",
                          form="euler" if name == "meas_euler" else "quaternion")
        raw = Raw(t=t, y=y, columns=[f"{name}[{j}]" for j in range(y.shape[1])], source=f"{path}:{name}")
        sigs[key] = convert(spec, raw, n_joints, m_thrusters)
    return Experiment(path.parent.name or path.stem, sigs, source=str(path))


def read_npz(path, n_joints=None, m_thrusters=None) -> Experiment:
    """A trajectory.npz or an experiment_to_npz file (module notes) as an Experiment."""
    path = Path(path)
    z = _load(path)
    if FORMAT_KEY in z:
        return _from_experiment_npz(path, z, n_joints, m_thrusters)
    return _from_trajectory(path, z, n_joints, m_thrusters)


def read(path: Path, fspec, specs, m_thrusters=None) -> dict:
    """{key: Raw} of the map's signals from the npz file `path` (module notes)."""
    z = _load(Path(path))
    out = {}
    for s in specs:
        tname = s.time or fspec.time or "t"
        if tname not in z:
            raise UsageError(f"{path}: no time array {tname!r} for {s.key} ({checks.hint(tname, list(z), 'arrays')})")
        if s.field is None:
            raise UsageError(f"{s.where}: an npz signal needs field = \"<array name>\"")
        if s.field not in z:
            raise UsageError(f"{path}: no array {s.field!r} for {s.key} ({checks.hint(s.field, list(z), 'arrays')})")
        t = np.asarray(z[tname], float).reshape(-1)
        y = np.asarray(z[s.field], float)
        y = y[:, None] if y.ndim == 1 else y.reshape(len(y), -1)
        if y.shape[0] != len(t):
            raise UsageError(f"{path}: {s.field} has {y.shape[0]} rows, {tname} {len(t)}")
        names = [f"{s.field}[{j}]" for j in range(y.shape[1])]
        if s.columns is not None:
            idx = []
            for c in s.columns:
                if not isinstance(c, int) or not 0 <= c < y.shape[1]:
                    raise UsageError(f"{s.where}: columns of an npz array are indices 0..{y.shape[1] - 1}, got {c!r}")
                idx.append(c)
            y, names = y[:, idx], [names[j] for j in idx]
        if s.per is not None:
            if s.per not in z:
                raise UsageError(f"{path}: no array {s.per!r} (per of {s.key})")
            y = np.concatenate([y, np.asarray(z[s.per], float).reshape(len(t), 1)], axis=1)
            names.append(s.per)
        out[s.key] = Raw(t=t, y=y, columns=names, source=f"{path}:{s.field}",
                         time_unit=s.time_unit or fspec.time_unit or "s")
    return out
