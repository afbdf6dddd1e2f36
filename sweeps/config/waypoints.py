"""The waypoint lists and sampled references of mission files (docs/missions.md) -> knots:
arrival times from times or speeds, holds, headings, and CSV samples, checked (UsageError
naming the file and the entry). Frames are converted by the caller (sweeps.config.mission).

    knots = timed(waypoints, "p", default_speed, where)    # Knots: t (K+1,), y (K+1, m), fixed
"""

from __future__ import annotations

import csv
import dataclasses
import math

import numpy as np

from ..errors import UsageError

CSV_COLUMNS = ("t", "x", "y", "z", "roll", "pitch", "yaw")
CSV_REQUIRED = ("t", "x", "y", "z")


@dataclasses.dataclass
class Knots:
    """t (K+1,) knot times [s], y (K+1, m) values, fixed (K+1,) 1 where the path rests;
    arrival (N,) and hold (N,) each waypoint's arrival time and rest [s]."""
    t: np.ndarray
    y: np.ndarray
    fixed: np.ndarray
    arrival: np.ndarray
    hold: np.ndarray


def number(v, where, lo=None, strict=False, allow_inf=False):
    """v as a float (UsageError unless a finite number [> or ≥ lo])."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UsageError(f"{where}: expected a number, got {v!r}")
    v = float(v)
    if math.isnan(v) or (math.isinf(v) and not allow_inf):
        raise UsageError(f"{where}: must be finite, got {v}")
    if lo is not None and (v <= lo if strict else v < lo):
        raise UsageError(f"{where}: must be {'>' if strict else '>='} {lo:g}, got {v:g}")
    return v


def vector(v, n, where, lo=None, allow_inf=False):
    """v as a list of n floats: a list of n numbers, or one number for all n."""
    if not isinstance(v, list):
        return [number(v, where, lo, allow_inf=allow_inf)] * n
    if len(v) != n:
        raise UsageError(f"{where}: expected {n} numbers, got {len(v)}")
    return [number(x, where, lo, allow_inf=allow_inf) for x in v]


def values(v, where, most=None):
    """v as a non-empty list of floats (at most `most`)."""
    if not isinstance(v, list) or not v:
        raise UsageError(f"{where}: expected a list of numbers")
    if most is not None and len(v) > most:
        raise UsageError(f"{where}: at most {most} entries, got {len(v)}")
    return [number(x, where) for x in v]


def timed(wps, key, speed, where, width=None) -> Knots:
    """Knots of a waypoint list (dicts with `key`, t or speed, hold): each waypoint's arrival
    is its t, or the previous arrival + hold + |Δ`key`| / speed (its own speed, else the
    section's `speed`); a hold adds a resting knot; the first and last knots rest."""
    if not isinstance(wps, list) or not wps or not all(isinstance(w, dict) for w in wps):
        raise UsageError(f"{where}: expected [[...waypoints]] tables, one per waypoint")
    ys, arrive, holds = [], [], []
    for i, w in enumerate(wps):
        at = f"{where}[{i}]"
        if key not in w:
            raise UsageError(f"{at}: missing {key} = [...]")
        y = values(w[key], f"{at}.{key}")
        if (width or len(y)) != len(y) or (ys and len(ys[0]) != len(y)):
            raise UsageError(f"{at}.{key}: expected {width or len(ys[0])} numbers, got {len(y)}")
        hold = number(w.get("hold", 0.0), f"{at}.hold", 0.0)
        if "t" in w and "speed" in w:
            raise UsageError(f"{at}: give t (arrival time) or speed (to reach it), not both")
        if i == 0:
            if "speed" in w:
                raise UsageError(f"{at}.speed: the first waypoint starts the path: give t (default 0)")
            t = number(w.get("t", 0.0), f"{at}.t", 0.0)
        elif "t" in w:
            t = number(w["t"], f"{at}.t")
            if t <= arrive[-1] + holds[-1]:
                raise UsageError(f"{at}.t = {t:g} s goes backwards: the previous waypoint is left at "
                                 f"{arrive[-1] + holds[-1]:g} s (its t plus hold); times must increase")
        else:
            v = w.get("speed", speed)
            if v is None:
                raise UsageError(f"{at}: give t (arrival time) or speed, or a default speed for the waypoints")
            v = number(v, f"{at}.speed" if "speed" in w else f"{where} (the default speed)", 0.0, strict=True)
            dist = float(np.linalg.norm(np.subtract(y, ys[-1])))
            if dist == 0.0:
                raise UsageError(f"{at}: the same {key} as the previous waypoint: give t or a hold instead of speed")
            t = arrive[-1] + holds[-1] + dist / v
        ys.append(y)
        arrive.append(t)
        holds.append(hold)
    return knots(np.asarray(ys, float), np.asarray(arrive), np.asarray(holds))


def knots(y, arrive, holds) -> Knots:
    """Knots of waypoints y (N, m) arriving at `arrive` (N,) and resting `holds` (N,) [s]
    there; a single waypoint is a path resting there for max(hold, 1) s."""
    if len(y) == 1:
        holds = np.maximum(holds, 1.0)
    t, out, fixed = [], [], []
    n = len(y)
    for i in range(n):
        t.append(arrive[i])
        out.append(y[i])
        fixed.append(1.0 if i in (0, n - 1) or holds[i] > 0 else 0.0)
        if holds[i] > 0:
            t.append(arrive[i] + holds[i])
            out.append(y[i])
            fixed.append(1.0)
    return Knots(np.asarray(t), np.asarray(out), np.asarray(fixed), np.asarray(arrive), np.asarray(holds))


def unwrap(psi):
    """Headings [rad] with each change taken the shorter way round (|Δψ| ≤ π)."""
    psi = np.asarray(psi, float)
    if psi.size < 2:
        return psi
    d = np.mod(np.diff(psi) + math.pi, 2 * math.pi) - math.pi
    return np.concatenate([psi[:1], psi[0] + np.cumsum(d)])


def read_csv(path, where) -> dict:
    """{column: (N,) float} of a sampled reference: a header naming t, x, y, z (m, s) and
    optionally roll, pitch, yaw (rad); every value finite, t strictly increasing, N ≥ 2."""
    try:
        with open(path, newline="") as f:
            lines = [(i, ln) for i, ln in enumerate(f, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    except FileNotFoundError:
        raise UsageError(f"{where}: no such CSV file {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"{where}: cannot read {path} ({type(e).__name__})") from None
    rows, line = list(csv.reader([ln for _, ln in lines])), [i for i, _ in lines]
    if not rows:
        raise UsageError(f"{where}: {path} is empty (expected a header t,x,y,z[,roll,pitch,yaw] and rows)")
    head = [c.strip() for c in rows[0]]
    for c in head:
        if c not in CSV_COLUMNS:
            raise UsageError(f"{where}: {path}: unknown column {c!r} (columns: {', '.join(CSV_COLUMNS)})")
    missing = [c for c in CSV_REQUIRED if c not in head]
    if missing or len(set(head)) != len(head):
        raise UsageError(f"{where}: {path}: the header needs t, x, y, z once each (got {', '.join(head)})")
    data = []
    for j, row in enumerate(rows[1:], start=1):
        i = line[j]
        if len(row) != len(head):
            raise UsageError(f"{where}: {path} line {i}: {len(row)} values for {len(head)} columns")
        try:
            vals = [float(x) for x in row]
        except ValueError:
            raise UsageError(f"{where}: {path} line {i}: not a number in {row}") from None
        bad = [c for c, x in zip(head, vals) if not math.isfinite(x)]
        if bad:
            raise UsageError(f"{where}: {path} line {i}: {bad[0]} is {vals[head.index(bad[0])]} (values must be finite)")
        data.append(vals)
    if len(data) < 2:
        raise UsageError(f"{where}: {path}: a sampled reference needs at least 2 rows")
    cols = {c: np.asarray([r[j] for r in data]) for j, c in enumerate(head)}
    dt = np.diff(cols["t"])
    if np.any(dt <= 0):
        j = int(np.argmax(dt <= 0)) + 1
        raise UsageError(f"{where}: {path} line {line[j + 1]}: t = {cols['t'][j]:g} does not increase "
                         f"(t must be strictly increasing)")
    return cols
