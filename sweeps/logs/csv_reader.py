"""CSV logs: one wide file, or one file per sensor with its own (irregular) timestamps.

Through a map file (sweeps.logs.mapfile) any header names work: a [files.NAME] table names the
time column (`time`, default "time", else "t", else "time_secs") and each signal its columns.
Lines starting with "#" are comments; the first other line is the header; the delimiter is
sniffed (comma, semicolon, tab) unless given.

In a wide file, signals sampled at different rates share the rows: a row whose cells of one
signal are all EMPTY is not a sample of that signal; a partly empty row, or a "nan", is a NaN
(an error unless on_nan = "drop").

The canonical wide CSV (`read_wide`, written by `experiment_to_csv`) needs no map: a time
column `t` [s] and columns `<key>_<component>` in SI units, world NED, body FRD, e.g.

    t, position_x, position_y, position_z, quat_w, quat_x, quat_y, quat_z, q_1, q_2, quat.imu_w, ...

(components: position x y z; quat w x y z; nu u v w p q r; omega, accel x y z; wrench X Y Z K M N;
depth alone; q, qd, thrust, pwm, tau_q 1..n; a key is a channel or <channel>.<label>).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from uvms_jax.identify.data import CHANNELS, Experiment

from ..errors import UsageError
from . import checks
from .spec import FileSpec, Raw, SignalSpec, convert

TIME_NAMES = ("time", "t", "time_secs", "timestamp")
COMPONENTS = {"position": "xyz", "quat": "wxyz", "nu": "uvwpqr", "omega": "xyz", "accel": "xyz",
              "wrench": "XYZKMN", "depth": None}


def _read(path: Path) -> str:
    """The text of a log file (missing, directory, binary or empty: a UsageError of one line)."""
    from uvms_jax.files import read_text
    try:
        return read_text(path, "a CSV log")
    except ValueError as e:
        raise UsageError(str(e)) from None


class Table:
    """A CSV file's header and cells (strings), with each data row's line number."""

    def __init__(self, path: Path, delimiter: str | None = None):
        text = _read(path)
        lines, numbers = [], []
        for i, line in enumerate(text.splitlines(), start=1):
            if line.strip() and not line.lstrip().startswith("#"):
                lines.append(line)
                numbers.append(i)
        if not lines:
            raise UsageError(f"{path}: holds only comments, not a CSV log")
        if delimiter is None:
            try:
                delimiter = csv.Sniffer().sniff(lines[0], delimiters=",;\t").delimiter
            except csv.Error:
                delimiter = ","
        rows = list(csv.reader(io.StringIO("\n".join(lines)), delimiter=delimiter))
        self.path = path
        self.header = [h.strip() for h in rows[0]]
        self.rows = rows[1:]
        self.lines = np.asarray(numbers[1:])
        if not self.rows:
            raise UsageError(f"{path}: has a header but no data rows")
        dup = {h for h in self.header if self.header.count(h) > 1}
        if dup:
            raise UsageError(f"{path}: column {sorted(dup)[0]!r} appears twice in the header")
        for r, n in zip(self.rows, self.lines):
            if len(r) != len(self.header):
                raise UsageError(f"{path}: line {n} has {len(r)} cells, the header {len(self.header)}")
        self._cols = {}

    def column(self, name: str, where: str):
        """(values with NaN for empty cells, empty mask) of a column."""
        if name not in self._cols:
            j = checks.column_index(name, self.header, where)
            cells = [r[j].strip() for r in self.rows]
            empty = np.array([c == "" for c in cells])
            try:                                    # the common case: every cell a number
                vals = np.asarray(cells, dtype=float)
                self._cols[name] = (vals, empty)
                return self._cols[name]
            except ValueError:
                pass
            vals = np.empty(len(cells))
            for i, c in enumerate(cells):
                if c == "":
                    vals[i] = np.nan
                    continue
                try:
                    vals[i] = float(c)
                except ValueError:
                    raise UsageError(f"{where}: {name} at line {self.lines[i]} is not a number ({c[:20]!r})") from None
            self._cols[name] = (vals, empty)
        return self._cols[name]


def time_column(table: Table, given, where: str) -> str:
    if given is not None:
        checks.column_index(given, table.header, where)
        return given
    for n in TIME_NAMES:
        if n in table.header:
            return n
    raise UsageError(f"{where}: no time column ({', '.join(TIME_NAMES)}); name it with time = \"...\" "
                     f"in its [files.NAME] table (columns: {', '.join(table.header[:8])})")


def read(path: Path, fspec, specs, m_thrusters=None) -> dict:
    """{key: Raw} of the map's signals `specs` from the CSV file `path` ([files.NAME] `fspec`)."""
    table = Table(Path(path), fspec.delimiter)
    out = {}
    for s in specs:
        where = f"{path}: signal {s.key}"
        if s.columns is None:
            raise UsageError(f"{s.where}: a CSV signal needs columns = [...] (or column = \"...\")")
        tname = time_column(table, s.time or fspec.time, f"{path} (time of {s.key})")
        cols = list(s.columns) + ([s.per] if s.per else [])
        vals, empty = zip(*(table.column(str(c), where) for c in cols))
        y = np.stack(vals, axis=1)
        present = ~np.all(np.stack(empty, axis=1), axis=1)
        t, t_empty = table.column(tname, where)
        bad = present & t_empty
        if bad.any():
            raise UsageError(f"{path}: {tname} is empty at line {table.lines[int(np.argmax(bad))]}")
        out[s.key] = Raw(t=t[present], y=y[present], columns=[str(c) for c in cols],
                         source=f"{path}:{','.join(map(str, s.columns))}", rows=table.lines[present],
                         label="line", time_unit=s.time_unit or fspec.time_unit or "s")
    return out


def component_names(key: str, channel: str, width: int) -> list:
    comps = COMPONENTS.get(channel, "")
    if channel == "depth":
        return [key]
    if comps:
        return [f"{key}_{c}" for c in comps]
    return [f"{key}_{i + 1}" for i in range(width)]


def _split(col: str):
    """(key, component) of a canonical column name, None when it is not one."""
    if "_" not in col:
        return (col, None) if col.split(".")[0] == "depth" else None
    key, comp = col.rsplit("_", 1)
    if key.split(".")[0] not in CHANNELS:
        return None
    return key, comp


def read_wide(path, n_joints=None, m_thrusters=None) -> Experiment:
    """The canonical wide CSV (module notes) as an Experiment named after the file."""
    path = Path(path)
    table = Table(path)
    tname = time_column(table, "t" if "t" in table.header else None, str(path))
    groups = {}
    for c in table.header:
        if c == tname:
            continue
        kc = _split(c)
        if kc is None:
            raise UsageError(f"{path}: column {c!r} is not <channel>_<component> "
                             f"({checks.hint(c.split('_')[0], CHANNELS, 'channels')}); a CSV of another "
                             "layout needs a map file (docs/formats.md#logs)")
        groups.setdefault(kc[0], []).append(c)
    sigs = {}
    for key, cols in groups.items():
        ch = key.split(".", 1)[0]
        width = CHANNELS[ch][0] or len(cols)
        expect = component_names(key, ch, width)
        if sorted(cols) != sorted(expect):
            missing = [c for c in expect if c not in cols]
            raise UsageError(f"{path}: signal {key} " + (f"lacks column {missing[0]!r}" if missing else
                             f"has unexpected columns {', '.join(c for c in cols if c not in expect)}"))
        spec = SignalSpec(key=key, channel=ch, file=path.name, where=f"{path}: signal {key}")
        spec.columns = expect
        raw = read(path, FileSpec(name=path.name, time=tname), [spec])[key]
        sigs[key] = convert(spec, raw, n_joints, m_thrusters)
    if not sigs:
        raise UsageError(f"{path}: no signal columns besides {tname}")
    return Experiment(path.stem, sigs, source=str(path))


def _fmt(v: float) -> str:
    return repr(float(v))


def experiment_to_csv(exp: Experiment, path) -> Path:
    """Write `exp` as the canonical wide CSV (rows at the union of its signals' times; a
    signal's cells empty where it has no sample). Returns the path."""
    path = Path(path)
    keys = list(exp.signals)
    t_all = np.unique(np.concatenate([exp.signals[k].t for k in keys]))
    header = ["t"]
    for k in keys:
        s = exp.signals[k]
        header += component_names(k, s.name, s.y.shape[1])
    lines = ["# uvms-jax wide log: SI units, world NED, body FRD (docs/formats.md#logs)", ",".join(header)]
    cells = {}
    for k in keys:
        s = exp.signals[k]
        idx = np.searchsorted(t_all, s.t)
        cells[k] = dict(zip(idx.tolist(), s.y))
    for i, t in enumerate(t_all):
        row = [_fmt(t)]
        for k in keys:
            y = cells[k].get(i)
            w = exp.signals[k].y.shape[1]
            row += ([""] * w) if y is None else [_fmt(v) for v in y]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")
    return path
