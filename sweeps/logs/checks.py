"""The checks every log reader applies: one UsageError line naming the file and the field.

    NaN / empty cells    a NaN (or an unparsable cell) in a signal's columns: an error naming the
                         file, the column and the row, unless the map says on_nan = "drop"
                         (a row of a wide CSV whose cells of this signal are all EMPTY is not a
                         sample of it: one wide file may hold signals at different rates)
    timestamps           must increase: a stamp that goes back is an error (row, both times);
                         a repeated stamp is an error too unless duplicates = "first" | "last"
                         (real logs that repeat VALUES at new stamps, like the Hinsdale joint
                         feedback, are kept as they are: their stamps increase)
    missing columns      named, with the closest existing one ("did you mean ...?")
    unknown keys, units, frames, channels   named, with the closest valid one
    quaternions          norms within QUAT_NORM_TOL of 1 (else wrong columns or order); normalised
"""

from __future__ import annotations

import difflib

import numpy as np

from ..errors import UsageError

QUAT_NORM_TOL = 0.05          # |q| - 1 allowed before normalising: a logged unit quaternion
                              # rounded to 4+ digits is within 1e-3; 0.05 catches a wrong column
ON_NAN = ("error", "drop")
DUPLICATES = ("error", "first", "last")


def hint(key, allowed, what="") -> str:
    """'did you mean X?' with the closest of `allowed`, else the list (or `what` of them)."""
    allowed = [str(a) for a in allowed]
    close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.5)
    if close:
        return f"did you mean {close[0]!r}?"
    if len(allowed) > 12:
        return f"{what or 'expected one of'}: {', '.join(allowed[:12])}, ... ({len(allowed)} in all)"
    return f"{what or 'expected one of'}: {', '.join(allowed) or '(none)'}"


def check_keys(table, allowed, where: str) -> None:
    """UsageError for a key of `table` not in `allowed` (with the closest one)."""
    if not isinstance(table, dict):
        raise UsageError(f"{where}: must be a table")
    for k in table:
        if k not in allowed:
            raise UsageError(f"{where}: unknown key {k!r} ({hint(k, allowed, 'keys')})")


def choice(value, allowed, where: str, what: str):
    """`value` when it is one of `allowed`, else a UsageError naming `what`."""
    if value not in allowed:
        raise UsageError(f"{where}: unknown {what} {value!r} ({hint(value, allowed)})")
    return value


def column_index(name, header, where: str) -> int:
    """Index of column `name` in `header`, or a UsageError naming the closest column."""
    try:
        return header.index(name)
    except ValueError:
        raise UsageError(f"{where}: no column {name!r} ({hint(name, header, 'columns')})") from None


def _at(rows, i, label):
    return f"{label} {int(rows[i]) if rows is not None else i + 1}"


def clean(t, y, where: str, columns, on_nan: str = "error", duplicates: str = "error", rows=None, label="row"):
    """(t, y) of one signal checked: no NaN (rows dropped when on_nan = "drop"), strictly
    increasing t (a stamp that goes back is always an error; a repeated one an error unless
    duplicates = "first" | "last", the row kept). `rows` (N,) the rows' numbers in the file
    for the messages ("line 17" of a CSV, "message 17" of a bag: `label`), default 1..N."""
    t, y = np.asarray(t, float), np.asarray(y, float).reshape(len(t), -1)
    rows = None if rows is None else np.asarray(rows)
    bad_t = ~np.isfinite(t)
    if bad_t.any():
        raise UsageError(f"{where}: time is not a number at {_at(rows, int(np.argmax(bad_t)), label)}")
    bad = ~np.isfinite(y)
    nan_rows = bad.any(axis=1)
    if nan_rows.any():
        if on_nan != "drop":
            i = int(np.argmax(nan_rows))
            j = int(np.argmax(bad[i]))
            raise UsageError(f"{where}: {columns[j]!s} is NaN at {_at(rows, i, label)} (t = {t[i]:.6g} s); "
                             'on_nan = "drop" in the map skips such rows')
        keep = ~nan_rows
        t, y, rows = t[keep], y[keep], (None if rows is None else rows[keep])
    if len(t) == 0:
        raise UsageError(f"{where}: no samples")
    dt = np.diff(t)
    back = dt < 0
    if back.any():
        i = int(np.argmax(back)) + 1
        raise UsageError(f"{where}: time goes back at {_at(rows, i, label)} ({t[i]:.6g} s after "
                         f"{t[i - 1]:.6g} s); timestamps must increase")
    same = dt == 0
    if same.any():
        if duplicates not in ("first", "last"):
            i = int(np.argmax(same)) + 1
            raise UsageError(f"{where}: duplicated timestamp {t[i]:.6g} s at {_at(rows, i - 1, label)} and "
                             f"{_at(rows, i, label)}; duplicates = \"first\" or \"last\" in the map keeps one")
        keep = np.ones(len(t), bool)
        if duplicates == "first":
            keep[1:] = ~same
        else:
            keep[:-1] = ~same
        t, y = t[keep], y[keep]
    return t, y


def unit_quaternions(q, where: str):
    """Rows q (N, 4) normalised; a UsageError when a norm is off by more than QUAT_NORM_TOL."""
    q = np.asarray(q, float)
    n = np.linalg.norm(q, axis=1)
    off = np.abs(n - 1.0) > QUAT_NORM_TOL
    if off.any():
        i = int(np.argmax(off))
        raise UsageError(f"{where}: quaternion norm {n[i]:.4g} at row {i + 1} is not 1 "
                         "(wrong columns, or order \"wxyz\" / \"xyzw\"?)")
    return q / n[:, None]
