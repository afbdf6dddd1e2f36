"""The map file (TOML, docs/formats.md#logs): which file, column, topic or message holds each
signal, in which unit and frame, for each experiment. `read(map_path)` -> [Experiment].

    [logs]                       # defaults for the whole file (all optional)
    data_root = "../data"        # where the experiments' files are, relative to this map file
                                 # (the data_root argument, `--data-root`, wins)
    time_zero = false            # true: each experiment's times start at its first sample
    on_nan = "error"             # "drop": skip rows with a NaN
    duplicates = "error"         # "first" | "last": keep one of rows with the same stamp

    [files.mocap]                # a source, named for the signals below
    format = "csv"               # csv | npz | rosbag | dataflash (default: from the suffix)
    time = "time_secs"           # its time column (CSV; npz field; ROS: "header" | "log";
    time_unit = "s"              #   DataFlash: "TimeUS" in us)

    [signals.position]           # key: a channel (uvms_jax.identify.data.CHANNELS), or
    file = "mocap"               #   "<channel>.<label>" for a second sensor ("quat.imu")
    columns = ["x_pose", "y_pose", "z_pose"]   # or column = "..." (CSV/DataFlash), field (npz, ROS)
    unit = "m"                   # one for all columns or one per column (units.UNITS)
    frame = "ENU"                # world NED | ENU, body FRD | FLU ("ENU/FLU" for a quaternion)
    order = "xyzw"               # quaternion columns as listed (default wxyz)
    form = "euler"               # quat from zyx Euler angles [roll pitch yaw] (3 columns)
    scale = 1.0                  # y = unit(raw * scale + offset), per column or one for all
    offset = [0.0, 0.0, 0.0]

    [[experiment]]
    name = "trial-1"
    files = { mocap = "trial1_mocap.csv" }
    window = [2.0, 30.0]         # keep only these times [s] (after time_zero)

A signal's conversion: raw (column order as listed) -> raw / per (when `per` names an
increment's duration column) -> raw * scale + offset -> SI by the unit -> the form (Euler ->
quaternion) and the order (xyzw -> wxyz) -> NED/FRD -> checks (NaN, time order, unit quaternion).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from uvms_jax.identify.data import Experiment

from ..errors import UsageError
from . import checks, units
from .spec import FileSpec, SignalSpec, channel_of, convert

TOP_KEYS = ("logs", "files", "signals", "experiment")
LOGS_KEYS = ("data_root", "time_zero", "on_nan", "duplicates", "notes")
FILE_KEYS = ("format", "path", "time", "time_unit", "delimiter", "notes")
SIGNAL_KEYS = ("file", "columns", "column", "field", "topic", "message", "instance", "joints", "unit", "frame",
               "order", "form", "scale", "offset", "per", "noise", "on_nan", "duplicates", "time", "time_unit",
               "notes")
EXPERIMENT_KEYS = ("name", "files", "window", "time_zero", "notes")
FORMATS = ("csv", "npz", "rosbag", "dataflash")
SUFFIXES = {".csv": "csv", ".txt": "csv", ".tsv": "csv", ".npz": "npz", ".db3": "rosbag", ".mcap": "rosbag",
            ".bin": "dataflash"}
FLAG = "--logs"
# the map file is one of the project's input-file kinds ("logs" in sweeps/config/files.py: the
# one reader of input files; its messages name the flag and the kind)


def format_of(path: Path, given: str | None, where: str) -> str:
    if given is not None:
        return checks.choice(given, FORMATS, where, "format")
    if path.is_dir() and (path / "metadata.yaml").exists():
        return "rosbag"
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        raise UsageError(f"{where}: cannot tell the format of {path} from its suffix; "
                         f"give format = one of {', '.join(FORMATS)}")
    return fmt


def _strs(v, where, what):
    if isinstance(v, str):
        return [v]
    if not isinstance(v, list) or not v or not all(isinstance(x, (str, int)) and not isinstance(x, bool) for x in v):
        raise UsageError(f"{where}: {what} must be a name or a list of names")
    return list(v)


def _numbers(v, where, what):
    vals = v if isinstance(v, list) else [v]
    if not vals or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in vals):
        raise UsageError(f"{where}: {what} must be a finite number or a list of them")
    return np.asarray(vals, float) if isinstance(v, list) else float(v)


def _frame(value, channel, where):
    """(world, body) of a frame string: "NED", "ENU", "FRD", "FLU", "ENU/FLU", ..."""
    if not isinstance(value, str):
        raise UsageError(f"{where}: frame must be a string such as \"ENU/FLU\"")
    world, body = "NED", "FRD"
    kind = units.FRAMED.get(channel)
    if kind is None:
        raise UsageError(f"{where}: channel {channel} has no frame (remove frame)")
    for part in value.replace(",", "/").split("/"):
        part = part.strip()
        if part in units.WORLD_FRAMES:
            if kind == "body":
                raise UsageError(f"{where}: {channel} is in the body frame: frame FRD or FLU, not {part}")
            world = part
        elif part in units.BODY_FRAMES:
            if kind == "world":
                raise UsageError(f"{where}: {channel} is in the world frame: frame NED or ENU, not {part}")
            body = part
        else:
            raise UsageError(f"{where}: unknown frame {part!r} "
                             f"({checks.hint(part, units.WORLD_FRAMES + units.BODY_FRAMES)})")
    return world, body


def parse_signal(key, table, defaults, where) -> SignalSpec:
    checks.check_keys(table, SIGNAL_KEYS, where)
    ch = channel_of(key, where)
    if "file" not in table:
        raise UsageError(f"{where}: no file (the name of a [files.NAME] table)")
    s = SignalSpec(key=key, channel=ch, file=str(table["file"]), where=where,
                   on_nan=defaults.get("on_nan", "error"), duplicates=defaults.get("duplicates", "error"))
    if "columns" in table and "column" in table:
        raise UsageError(f"{where}: give columns or column, not both")
    if "columns" in table:
        s.columns = _strs(table["columns"], where, "columns")
    elif "column" in table:
        s.columns = _strs(table["column"], where, "column")
    for k in ("field", "topic", "message", "per", "time", "time_unit"):
        if k in table:
            if not isinstance(table[k], str) or not table[k]:
                raise UsageError(f"{where}: {k} must be a non-empty string")
            setattr(s, k, table[k])
    if "instance" in table:
        if not isinstance(table["instance"], int) or isinstance(table["instance"], bool):
            raise UsageError(f"{where}: instance must be an integer")
        s.instance = table["instance"]
    if "joints" in table:
        s.joints = _strs(table["joints"], where, "joints")
    if "unit" in table:
        u = table["unit"]
        if not (isinstance(u, str) or (isinstance(u, list) and u and all(isinstance(x, str) for x in u))):
            raise UsageError(f"{where}: unit must be a unit name or a list of them")
        s.unit = u
    if "frame" in table:
        s.world, s.body = _frame(table["frame"], ch, where)
    if "order" in table:
        if ch != "quat":
            raise UsageError(f"{where}: order is for a quaternion (channel quat), not {ch}")
        s.order = checks.choice(table["order"], units.QUAT_ORDERS, where, "quaternion order")
    if "form" in table:
        if ch != "quat":
            raise UsageError(f"{where}: form is for the attitude (channel quat), not {ch}")
        s.form = checks.choice(table["form"], units.FORMS, where, "form")
    for k in ("scale", "offset"):
        if k in table:
            setattr(s, k, _numbers(table[k], where, k))
    if "noise" in table:
        s.noise = np.atleast_1d(_numbers(table["noise"], where, "noise"))
        if (s.noise < 0).any():
            raise UsageError(f"{where}: noise must be >= 0")
    for k, allowed in (("on_nan", checks.ON_NAN), ("duplicates", checks.DUPLICATES)):
        if k in table:
            setattr(s, k, checks.choice(table[k], allowed, where, k))
    return s


def parse(data: dict, where: str):
    """(logs defaults, {name: FileSpec}, [SignalSpec], [experiment tables]) of a parsed map."""
    checks.check_keys(data, TOP_KEYS, where)
    logs = data.get("logs", {})
    checks.check_keys(logs, LOGS_KEYS, f"{where}: [logs]")
    for k, allowed in (("on_nan", checks.ON_NAN), ("duplicates", checks.DUPLICATES)):
        if k in logs:
            checks.choice(logs[k], allowed, f"{where}: [logs]", k)
    files = {}
    ftables = data.get("files", {})
    checks.check_keys(ftables, list(ftables), f"{where}: [files]")
    for name, t in ftables.items():
        w = f"{where}: [files.{name}]"
        checks.check_keys(t, FILE_KEYS, w)
        f = FileSpec(name=name)
        for k in ("format", "path", "time", "time_unit", "delimiter"):
            if k in t:
                if not isinstance(t[k], str):
                    raise UsageError(f"{w}: {k} must be a string")
                setattr(f, k, t[k])
        if f.format is not None:
            checks.choice(f.format, FORMATS, w, "format")
        files[name] = f
    stables = data.get("signals", {})
    if not stables:
        raise UsageError(f"{where}: no [signals.<channel>] table (docs/formats.md#logs)")
    checks.check_keys(stables, list(stables), f"{where}: [signals]")
    signals = []
    for key, t in stables.items():
        w = f"{where}: [signals.{key}]" if "." not in key else f"{where}: [signals.\"{key}\"]"
        s = parse_signal(key, t, logs, w)
        if s.file not in files:
            raise UsageError(f"{w}: file {s.file!r} has no [files.{s.file}] table "
                             f"({checks.hint(s.file, files, 'files')})")
        signals.append(s)
    exps = data.get("experiment", None)
    if exps is None:
        if any(f.path is None for f in files.values()):
            raise UsageError(f"{where}: no [[experiment]] tables, and not every [files.NAME] has a path")
        exps = [{"name": Path(where).stem, "files": {}}]
    if not isinstance(exps, list) or not all(isinstance(e, dict) for e in exps):
        raise UsageError(f"{where}: experiment must be [[experiment]] tables")
    names = set()
    for i, e in enumerate(exps):
        w = f"{where}: [[experiment]] {i + 1}"
        checks.check_keys(e, EXPERIMENT_KEYS, w)
        if "name" not in e or not isinstance(e["name"], str) or not e["name"]:
            raise UsageError(f"{w}: no name")
        if e["name"] in names:
            raise UsageError(f"{w}: experiment name {e['name']!r} used twice")
        names.add(e["name"])
        ef = e.get("files", {})
        checks.check_keys(ef, list(files), f"{where}: [[experiment]] {e['name']!r} files")
        for k, v in ef.items():
            if not isinstance(v, str) or not v:
                raise UsageError(f"{where}: [[experiment]] {e['name']!r} files.{k} must be a path")
        for name, f in files.items():
            if name not in ef and f.path is None:
                raise UsageError(f"{where}: [[experiment]] {e['name']!r} has no files.{name} "
                                 f"(and [files.{name}] no path)")
        if "window" in e:
            win = e["window"]
            if (not isinstance(win, list) or len(win) != 2
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in win)
                    or not win[0] < win[1]):
                raise UsageError(f"{w}: window must be [t0, t1] with t0 < t1 [s]")
    return logs, files, signals, exps


def _reader(fmt):
    if fmt == "csv":
        from . import csv_reader as r
    elif fmt == "npz":
        from . import npz_reader as r
    elif fmt == "rosbag":
        from . import rosbag_reader as r
    else:
        from . import dataflash_reader as r
    return r


def _time_zero(value, where):
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)) and np.isfinite(value):
        return float(value)
    raise UsageError(f"{where}: time_zero must be true, false or a time [s]")


def read_map(map_path, data_root=None, n_joints=None, m_thrusters=None) -> list:
    """The experiments of the map file `map_path` (module notes); files relative to `data_root`
    when given, else to [logs] data_root (itself relative to the map file's folder), else to
    the map file's folder."""
    map_path = Path(map_path)
    from ..config.files import read_toml
    data = read_toml(map_path, "logs", FLAG)          # the one reader: missing, empty, malformed, another kind
    where = str(map_path)
    logs, files, signals, exps = parse(data, where)
    if data_root is not None:
        root = Path(data_root)
        if not root.is_dir():
            raise UsageError(f"--data-root {data_root}: no such directory")
    else:
        root = map_path.parent / logs["data_root"] if "data_root" in logs else map_path.parent
        if not root.is_dir():
            raise UsageError(f"{where}: [logs] data_root {logs['data_root']!r} is not a directory "
                             f"(here: {root}); give --data-root")
    out = []
    for e in exps:
        paths = {name: root / e.get("files", {}).get(name, f.path) for name, f in files.items()}
        sigs = {}
        for name, f in files.items():
            reqs = [s for s in signals if s.file == name]
            if not reqs:
                continue
            p = paths[name]
            if not (p.exists() or p.is_symlink()):
                raise UsageError(f"{p}: no such file ([[experiment]] {e['name']!r}, [files.{name}]; files are "
                                 f"found under {root}" + ("" if data_root is not None else
                                                         ": give their folder with --data-root") + ")")
            fmt = format_of(p, f.format, f"{where}: [files.{name}]")
            raws = _reader(fmt).read(p, f, reqs, m_thrusters=m_thrusters)
            for s in reqs:
                sigs[s.key] = convert(s, raws[s.key], n_joints, m_thrusters)
        tz = _time_zero(e.get("time_zero", logs.get("time_zero", False)), f"{where}: [[experiment]] {e['name']!r}")
        sigs = shift(sigs, tz)
        exp = Experiment(e["name"], sigs, source=where)
        if "window" in e:
            exp = exp.window(*map(float, e["window"]))
            for k, s in exp.signals.items():
                if len(s.t) == 0:
                    raise UsageError(f"{where}: [[experiment]] {e['name']!r}: window {e['window']} holds no "
                                     f"sample of {k} ({s.source})")
        out.append(exp)
    return out


def shift(signals: dict, time_zero) -> dict:
    """Signals with time_zero (True: the earliest first stamp; a number: that time) subtracted."""
    if time_zero is False or not signals:
        return signals
    t0 = min(float(s.t[0]) for s in signals.values()) if time_zero is True else float(time_zero)
    return {k: dataclasses.replace(s, t=s.t - t0) for k, s in signals.items()}
