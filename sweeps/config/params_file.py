"""ArduPilot parameter files (`.params`, `.param`, `.parm`): read a vehicle's dump, write tuned values.

Three layouts are read, line by line (a file may mix them; `#` starts a comment, blank lines
are skipped):

    Mission Planner   NAME,VALUE                                   ATC_ANG_RLL_P,6
    MAVProxy          NAME VALUE        (spaces or tabs)           ATC_ANG_RLL_P    6.000000
    QGroundControl    VEHICLE COMPONENT NAME VALUE TYPE (tabs)     1	1	ATC_ANG_RLL_P	6.000000000000000000	9

A name is ArduPilot's: upper-case letters, digits and `_`, at most 16 characters (MAVLink's
param_id). Every name is kept (`ParamsFile.values`); the controller takes those it knows
(`ardusub_values`: ArduSub 4.5 names, and 4.7 names converted back with the rename table of
`uvms_jax.controllers.ardusub.params`), the rest are ignored. A line that is none of the three,
a value that is not a finite number, or a name given twice with different values is a
`UsageError` naming the file and the line.

Written files (`write`): the values sorted by name, a `#` header (tool, mission, loss, date,
firmware), names as the chosen firmware spells them (`--firmware 4.5 | 4.7`: 4.7 renames and
rescales PSC_* gains), and each value as the shortest decimal that float32 reads back to the
same float32 (the firmware stores parameters as float32). Values outside the range ArduSub
declares come back as warnings (the firmware accepts them; a tuner should not be surprised).

    pf = read("vehicle.params")                      # ParamsFile(path, values, lines, layouts)
    gains = ardusub_values(pf)                       # {ArduSub 4.5 name: value} for the controller
    warnings = write("tuned.params", gains, fmt="qgc", firmware="4.7", mission="station_keeping", loss=0.42)
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import math
import re
from pathlib import Path

import numpy as np

from ..errors import UsageError

FORMATS = ("mp", "mavproxy", "qgc")
NAME_MAX = 16                                   # MAVLink param_id length
_NAME = re.compile(r"^[A-Z][A-Z0-9_]*$")
QGC_REAL32 = 9                                  # MAV_PARAM_TYPE_REAL32


@dataclasses.dataclass(frozen=True)
class ParamsFile:
    """A parsed parameter file: values {name: float} in file order, the line of each name, and
    the layouts seen ("mp", "mavproxy", "qgc")."""
    path: str
    values: dict
    lines: dict
    layouts: tuple
    where: str = ""                             # how messages name the file ("--params PATH")


def _number(text: str):
    try:
        v = float(text)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _split(line: str):
    """(layout, name, value text) of a data line, or None when it is none of the layouts."""
    if "," in line:
        parts = [p.strip() for p in line.split(",")]
        return ("mp", parts[0], parts[1]) if len(parts) == 2 else None
    fields = line.split("\t") if "\t" in line else line.split()
    fields = [f.strip() for f in fields if f.strip()]
    if len(fields) == 5:
        veh, comp, name, value, typ = fields
        if not (veh.isdigit() and comp.isdigit() and typ.isdigit()):
            return None
        return "qgc", name, value
    if len(fields) == 2:
        return "mavproxy", fields[0], fields[1]
    return None


def parse(text: str, path="<text>", where: str | None = None) -> ParamsFile:
    """A ParamsFile of `text` (module notes); UsageError '{where} line N: ...' on a bad line
    (`where` defaults to the path)."""
    where = where or str(path)
    values, lines, layouts = {}, {}, []
    for i, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        got = _split(line)
        if got is None:
            raise UsageError(f"{where} line {i}: {raw.strip()!r} is not NAME,VALUE (Mission Planner), NAME VALUE "
                             "(MAVProxy) or VEHICLE COMPONENT NAME VALUE TYPE (QGroundControl)")
        layout, name, value_text = got
        if len(name) > NAME_MAX or not _NAME.match(name):
            raise UsageError(f"{where} line {i}: {name!r} is not an ArduPilot parameter name "
                             f"(A-Z, 0-9 and _, at most {NAME_MAX} characters)")
        value = _number(value_text)
        if value is None:
            raise UsageError(f"{where} line {i}: {name} = {value_text!r} is not a finite number")
        if name in values and values[name] != value:
            raise UsageError(f"{where} line {i}: {name} = {value_text} contradicts line {lines[name]} "
                             f"({name} = {values[name]:g})")
        values[name] = value
        lines.setdefault(name, i)
        if layout not in layouts:
            layouts.append(layout)
    return ParamsFile(str(path), values, lines, tuple(layouts), where)


def read(path, flag: str = "--params") -> ParamsFile:
    """The ParamsFile at `path`; UsageError (one line, naming `flag` and the file) when it is
    missing, a directory, not text, holds no parameter, or has a bad line."""
    from .files import read_text
    text = read_text(path, "params", flag).lstrip("\ufeff")      # a directory, missing, empty, binary: one line
    pf = parse(text, path, f"{flag} {path}")
    if not pf.values:
        raise UsageError(f"{flag} {path}: holds no parameters")
    return pf


def ardusub_values(pf: ParamsFile) -> dict:
    """{ArduSub 4.5 name: value} of the parameters of `pf` that the `ardusub` controller reads
    (4.7 names converted back); the others are ignored. UsageError naming the line when a gain
    appears under both its 4.5 and its 4.7 name, or lies outside the gain's bounds."""
    from uvms_jax.controllers.ardusub import params as P
    out, seen = {}, {}
    for name, value in pf.values.items():
        old, v = P.from_firmware(name, value)
        if old not in P.BY_NAME:
            continue
        if old in out:
            raise UsageError(f"{pf.where} line {pf.lines[name]}: {name} is {old} under its "
                             f"{'4.7' if name != old else '4.5'} name, already given on line {seen[old]}")
        lo, hi = P.BY_NAME[old].bounds
        if not lo <= v <= hi:
            raise UsageError(f"{pf.where} line {pf.lines[name]}: {name} = {value:g} lies outside {lo:g} .. {hi:g} "
                             "(the range ArduSub declares, widened to hold its Sub default)")
        out[old], seen[old] = v, pf.lines[name]
    return out


def check_firmware(firmware) -> str:
    """The firmware version string, or UsageError naming the known ones."""
    from uvms_jax.controllers.ardusub import params as P
    fw = str(firmware)
    if fw not in P.FIRMWARES:
        raise UsageError(f"--firmware {firmware}: unknown ArduSub version (choose from {', '.join(P.FIRMWARES)})")
    return fw


def check_format(fmt) -> str:
    if fmt not in FORMATS:
        raise UsageError(f"--params-format {fmt}: unknown layout (choose from {', '.join(FORMATS)})")
    return fmt


def float32_text(value: float) -> str:
    """The shortest decimal that reads back to float32(value) exactly."""
    x = np.float32(value)
    if not np.isfinite(x):
        raise UsageError(f"{value!r} does not fit a float32 parameter")
    return np.format_float_positional(x, unique=True, trim="-")


def render(values: dict, fmt: str = "mp", firmware: str = "4.5", tool: str = "uvms tune", mission: str = "",
           loss=None, date: str | None = None) -> tuple:
    """(text, warnings) of a parameter file of `values` {ArduSub 4.5 name: value} (module notes)."""
    from uvms_jax.controllers.ardusub import params as P
    fmt, firmware = check_format(fmt), check_firmware(firmware)
    warnings, rows = [], {}
    for name, value in values.items():
        v = float(value)
        if not math.isfinite(v):
            raise UsageError(f"{name} = {value!r}: a parameter value must be finite")
        if name in P.BY_NAME and P.outside_range(name, v):
            lo, hi = P.BY_NAME[name].range
            warnings.append(f"warning: {name} = {v:g} lies outside the range ArduSub declares ({lo:g} .. {hi:g})")
        out_name, out_v = P.to_firmware(name, v, firmware)
        if len(out_name) > NAME_MAX or not _NAME.match(out_name):
            raise UsageError(f"{out_name}: not an ArduPilot parameter name (A-Z, 0-9, _, at most {NAME_MAX} characters)")
        rows[out_name] = float32_text(out_v)
    date = date or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()
    head = [f"# written by {tool} (uvms-jax)", f"# firmware: ArduSub {firmware}"]
    if mission:
        head.append(f"# mission: {mission}")
    if loss is not None:
        head.append(f"# loss: {float(loss):.6g}")
    head.append(f"# date: {date}")
    if fmt == "qgc":
        head.append("# Vehicle-Id Component-Id Name Value Type")
    body = []
    for name in sorted(rows):
        v = rows[name]
        if fmt == "mp":
            body.append(f"{name},{v}")
        elif fmt == "mavproxy":
            body.append(f"{name:<16} {v}")
        else:
            body.append(f"1\t1\t{name}\t{v}\t{QGC_REAL32}")
    return "\n".join(head + body) + "\n", warnings


def write(path, values: dict, fmt: str = "mp", firmware: str = "4.5", **header) -> list:
    """Write `values` {ArduSub 4.5 name: value} to `path` (`render`); returns the warnings."""
    text, warnings = render(values, fmt, firmware, **header)
    try:
        Path(path).write_text(text)
    except OSError as e:
        raise UsageError(f"--export-params {path}: cannot be written ({e.strerror or e})") from None
    return warnings


def ardusub_gains(pf: ParamsFile, n_joints: int):
    """The `ardusub` controller's Gains: its Sub defaults with the values of `pf` in their place
    (`ardusub_values`, checked against the spec by `gains.gains_from_table`)."""
    from uvms_jax.controllers.ardusub import params as P
    from .gains import gains_from_table
    return gains_from_table("ardusub", ardusub_values(pf), n_joints, pf.where, P.SPEC)


def export_values(gains, names) -> dict:
    """{name: float} of the scalar gains `names` of a Gains pytree (what `write` takes); the
    names sorted and checked against the ArduSub table (UsageError on one it does not hold)."""
    from uvms_jax.controllers.ardusub import params as P
    out = {}
    for name in sorted(names):
        if name not in P.BY_NAME:
            raise UsageError(f"--export-params: {name} is not an ArduSub parameter of the ardusub controller")
        out[name] = float(np.asarray(getattr(gains, name)))
    return out
