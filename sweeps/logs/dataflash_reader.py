"""ArduSub DataFlash logs (.bin) through `pymavlink` (the [logs] extra). A signal names its
`message`; its `columns` (the message's fields) default to the channel's usual ones:

    ATT   quat    Roll, Pitch, Yaw [deg] as zyx Euler angles (NED/FRD: ArduPilot's frames)
    IMU   omega   GyrX, GyrY, GyrZ [rad/s];   accel  AccX, AccY, AccZ [m/s^2]
    RCOU  pwm     C1 .. Cm [us] (m: the model's thrusters, default 8, BlueROV2 Heavy)
    BARO  depth   -Alt [m] (the altitude above the start, so depth from the start)
    VISO  nu      PosDX, PosDY, PosDZ, AngDX, AngDY, AngDZ per dt (the visual odometry /
                  DVL increments over dt seconds: body velocity [m/s, rad/s])

Time: TimeUS [us] since boot (the file's or the signal's time / time_unit change it). A message
logged per instance (IMU, BARO: field I) is read for instance 0 unless instance = N says.
`read_default` reads a log without a map: every message above that the log holds.
`write_dataflash` writes a small DataFlash file (tests, synthetic logs).
"""

from __future__ import annotations

import contextlib
import io
import struct
from pathlib import Path

import numpy as np

from uvms_jax.identify.data import Experiment

from ..errors import UsageError
from . import checks
from .spec import FileSpec, Raw, SignalSpec, convert

EXTRA = "pip install 'uvms-jax[logs]'"
N_RCOU = 8
# (message, channel) -> (columns, unit, extra SignalSpec fields)
DEFAULTS = {
    ("ATT", "quat"): (["Roll", "Pitch", "Yaw"], "deg", {"form": "euler"}),
    ("IMU", "omega"): (["GyrX", "GyrY", "GyrZ"], "rad/s", {}),
    ("IMU", "accel"): (["AccX", "AccY", "AccZ"], "m/s^2", {}),
    ("BARO", "depth"): (["Alt"], "m", {"scale": -1.0}),
    ("VISO", "nu"): (["PosDX", "PosDY", "PosDZ", "AngDX", "AngDY", "AngDZ"], ["m/s"] * 3 + ["rad/s"] * 3,
                     {"per": "dt"}),
}


def need_pymavlink(path):
    try:
        from pymavlink import DFReader
    except ImportError:
        raise UsageError(f"{path}: reading {Path(path).suffix or 'DataFlash'} logs needs the [logs] extra: "
                         f"{EXTRA}") from None
    return DFReader


def defaults(message: str, channel: str, m_thrusters=None):
    """(columns, unit, extra) of a message's channel, None when there is no default."""
    if (message, channel) == ("RCOU", "pwm"):
        return [f"C{i + 1}" for i in range(m_thrusters or N_RCOU)], "us", {}
    return DEFAULTS.get((message, channel))


def _messages(path: Path, types):
    """{type: [message, ...]} of a DataFlash file (UsageError when it is not one)."""
    DFReader = need_pymavlink(path)
    if path.is_dir():
        raise UsageError(f"{path}: is a directory, not a DataFlash log")
    if not path.exists():
        raise UsageError(f"{path}: no such file")
    if path.stat().st_size == 0:
        raise UsageError(f"{path}: is empty, not a DataFlash log")
    with open(path, "rb") as f:
        head = f.read(3)
    if head[:2] != b"\xa3\x95":
        raise UsageError(f"{path}: is not a DataFlash .bin log (no 0xA3 0x95 header)")
    out = {t: [] for t in types}
    sink = io.StringIO()
    try:
        with contextlib.redirect_stdout(sink), contextlib.redirect_stderr(sink):
            log = DFReader.DFReader_binary(str(path), zero_time_base=False)
            names = {fmt.name for fmt in log.formats.values()}
            while types:
                m = log.recv_match(type=list(types))
                if m is None:
                    break
                out[m.get_type()].append(m)
    except Exception as e:
        raise UsageError(f"{path}: cannot be read as a DataFlash log ({type(e).__name__}: {str(e)[:80]})") from None
    return out, names


def read(path: Path, fspec, specs, m_thrusters=None) -> dict:
    """{key: Raw} of the map's signals from the DataFlash file `path` (module notes)."""
    path = Path(path)
    for s in specs:
        if s.message is None:
            raise UsageError(f"{s.where}: a DataFlash signal needs message = \"ATT\" (or IMU, RCOU, ...)")
    msgs, names = _messages(path, {s.message for s in specs})
    out = {}
    for s in specs:
        where = f"{path}: {s.message} ({s.key})"
        if s.message not in names:
            raise UsageError(f"{path}: no message {s.message!r} for {s.key} ({checks.hint(s.message, sorted(names), 'messages')})")
        got = msgs[s.message]
        if s.columns is None:
            d = defaults(s.message, s.channel, m_thrusters)
            if d is None:
                raise UsageError(f"{s.where}: no default columns of {s.message} for {s.channel}: give columns")
            s.columns = d[0]
            if s.unit is None:
                s.unit = d[1]
            for k, v in d[2].items():
                if k == "scale" and s.scale != 1.0:
                    continue
                if k == "form" and s.form != "quaternion":
                    continue
                setattr(s, k, getattr(s, k) if k == "per" and s.per else v)
        if not got:
            raise UsageError(f"{where}: the log has no {s.message} message")
        fields = list(got[0]._fieldnames)
        inst = "I" if "I" in fields else ("Instance" if "Instance" in fields else None)
        if inst is not None:
            want = s.instance if s.instance is not None else 0
            got = [m for m in got if getattr(m, inst) == want]
            if not got:
                raise UsageError(f"{where}: no {s.message} of instance {want}")
        elif s.instance is not None:
            raise UsageError(f"{where}: {s.message} has no instances (remove instance)")
        tname = s.time or fspec.time or "TimeUS"
        cols = list(s.columns) + ([s.per] if s.per else [])
        for c in [tname] + cols:
            if c not in fields:
                raise UsageError(f"{where}: no field {c!r} ({checks.hint(c, fields, 'fields')})")
        t = np.array([float(getattr(m, tname)) for m in got])
        y = np.array([[float(getattr(m, c)) for c in cols] for m in got])
        out[s.key] = Raw(t=t, y=y, columns=cols, source=f"{path}:{s.message}.{','.join(s.columns)}",
                         rows=np.arange(1, len(t) + 1), label=f"{s.message} message",
                         time_unit=s.time_unit or fspec.time_unit or ("us" if tname == "TimeUS" else "s"))
    return out


def read_default(path, n_joints=None, m_thrusters=None):
    """An ArduSub log without a map: quat (ATT), omega and accel (IMU), pwm (RCOU), depth
    (BARO), nu (VISO), each where the log holds the message."""
    path = Path(path)
    _, names = _messages(path, set())
    plan = [("quat", "ATT"), ("omega", "IMU"), ("accel", "IMU"), ("pwm", "RCOU"), ("depth", "BARO"), ("nu", "VISO")]
    specs = [SignalSpec(key=ch, channel=ch, file=path.name, where=f"{path}: {msg}", message=msg)
             for ch, msg in plan if msg in names]
    if not specs:
        raise UsageError(f"{path}: holds none of ATT, IMU, RCOU, BARO, VISO: give a map file")
    raws = read(path, FileSpec(name=path.name), specs, m_thrusters)
    sigs = {s.key: convert(s, raws[s.key], n_joints, m_thrusters) for s in specs}
    return Experiment(path.stem, sigs, source=str(path))


# --- writing (tests, synthetic logs) ---------------------------------------------------

_FMT_ID = 128
_STRUCT = {"Q": "Q", "q": "q", "I": "I", "i": "i", "H": "H", "h": "h", "B": "B", "b": "b", "f": "f", "d": "d"}


def write_dataflash(path, messages: dict) -> Path:
    """Write a DataFlash file: `messages` maps a name (<= 4 characters) to (format, columns,
    rows): format letters of pymavlink (Q uint64, I uint32, H uint16, B uint8, f float32,
    d float64, ...), column names, rows of values; rows of all messages are written in order
    of their first value (TimeUS). Returns the path."""
    path = Path(path)
    out = bytearray()
    fmt_struct = struct.Struct("<BB4s16s64s")
    out += b"\xa3\x95" + bytes([_FMT_ID]) + fmt_struct.pack(_FMT_ID, 3 + fmt_struct.size, b"FMT", b"BBnNZ",
                                                            b"Type,Length,Name,Format,Columns")
    packers, events = {}, []
    for i, (name, (fmt, cols, rows)) in enumerate(messages.items()):
        mid = 129 + i
        st = struct.Struct("<" + "".join(_STRUCT[c] for c in fmt))
        packers[name] = (mid, st)
        out += b"\xa3\x95" + bytes([_FMT_ID]) + fmt_struct.pack(mid, 3 + st.size, name.encode(), fmt.encode(),
                                                                ",".join(cols).encode())
        events += [(row[0], i, name, row) for row in rows]
    for _, _, name, row in sorted(events, key=lambda e: (e[0], e[1])):
        mid, st = packers[name]
        vals = [int(v) if c in "QqIiHhBb" else float(v) for v, c in zip(row, messages[name][0])]
        out += b"\xa3\x95" + bytes([mid]) + st.pack(*vals)
    path.write_bytes(bytes(out))
    return path
