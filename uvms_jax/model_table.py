"""Typed, checked access to the tables of a model file, for `uvms_jax.io` and `uvms_jax.urdf`.

`_Table` reads numbers and arrays of one TOML table and raises a `ModelError` whose one
line names the file, the table and the field; given the table's keys it refuses any other
(`unknown_key`: the closest valid key named; a `notes` entry, free text, is allowed in every
table). `_check_inertia` and `_check_spd` are the physical checks of inertia tensors and of
added-mass / damping matrices. `ModelError` is
re-exported by `uvms_jax.io` (and `uvms_jax`), where users import it from.
"""

from __future__ import annotations

import difflib
import math

import numpy as np

NOTES = "notes"          # free text (a string or a table), allowed in every table of a model file


class ModelError(ValueError):
    """A model file or preset that cannot be turned into a physical model."""


def closest(key, allowed, show=str) -> str:
    """'did you mean X?' with the valid name closest to `key`, or the list of valid names."""
    close = difflib.get_close_matches(key, allowed, n=1)
    return f"did you mean {show(close[0])}?" if close else f"expected one of {', '.join(map(show, allowed))}"


def unknown_key(where, key, allowed, why="unknown key", table=False) -> ModelError:
    """The error for `key` (a table's key, or with table=True a top-level table), not one of
    `allowed`, in `where`: the closest valid one named."""
    show = (lambda k: f"[{k}]") if table else str
    text = f"{where}: unknown table [{key}]" if table else f"{where}.{key}: {why}"
    return ModelError(f"{text} ({closest(key, allowed, show)}; free text goes in {show(NOTES)})")


def check_keys(data: dict, where, allowed, misplaced=None):
    """Every key of `data` is in `allowed` or is `notes` (a string or a table); `misplaced`:
    {key: why} for keys that are valid elsewhere (said instead of the closest key)."""
    for key in data:
        if key == NOTES:
            if not isinstance(data[key], (str, dict)):
                raise ModelError(f"{where}.{NOTES}: expected a string or a table of free text")
        elif key in (misplaced or {}):
            raise ModelError(f"{where}.{key}: {misplaced[key]}")
        elif key not in allowed:
            raise unknown_key(where, key, allowed)


class _Table:
    """Typed access to one TOML table, with errors that name the field; `keys`: the table's
    valid keys (any other is an error, `check_keys`)."""

    def __init__(self, data, where, keys=None, misplaced=None):
        if not isinstance(data, dict):
            raise ModelError(f"{where}: expected a table")
        if keys is not None:
            check_keys(data, where, keys, misplaced)
        self.data, self.where = data, where

    def has(self, key):
        return key in self.data

    def _fail(self, key, msg):
        raise ModelError(f"{self.where}.{key}: {msg}")

    def number(self, key, default=None, positive=False, nonneg=False):
        if key not in self.data:
            if default is None:
                self._fail(key, "missing")
            return float(default)
        x = self.data[key]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
            self._fail(key, f"expected a finite number, got {x!r}")
        if positive and not x > 0:
            self._fail(key, f"must be > 0, got {x!r}")
        if nonneg and x < 0:
            self._fail(key, f"must be >= 0, got {x!r}")
        return float(x)

    def array(self, key, shapes, default=None, nonneg=False):
        """An array of one of `shapes` (tuples); a scalar fills a vector shape."""
        if key not in self.data:
            if default is None:
                self._fail(key, "missing")
            return np.array(default, dtype=float)
        try:
            a = np.array(self.data[key], dtype=float)
        except (TypeError, ValueError):
            self._fail(key, "expected a number or a list of numbers")
        if a.ndim == 0 and any(len(s) == 1 for s in shapes):
            a = np.full(next(s for s in shapes if len(s) == 1), float(a))
        if a.shape not in [tuple(s) for s in shapes]:
            want = " or ".join("x".join(map(str, s)) for s in shapes)
            self._fail(key, f"expected shape {want}, got {'x'.join(map(str, a.shape)) or 'scalar'}")
        if not np.all(np.isfinite(a)):
            self._fail(key, "contains a non-finite value")
        if nonneg and np.any(a < 0):
            self._fail(key, "entries must be >= 0")
        return a

    def vector(self, key, size, what, default=0.0):
        """A vector (size,) of finite values >= 0 (a scalar fills it), default `default`;
        `what` says what one entry is for in the error message (e.g. "one per thruster")."""
        if key not in self.data:
            return np.full(size, float(default))
        x = self.data[key]
        if isinstance(x, list) and len(x) != size:
            self._fail(key, f"expected a number or {size} entries ({what}), got {len(x)}")
        a = self.array(key, [(size,)])
        if np.any(a < 0):
            self._fail(key, f"must be >= 0, got {a[np.argmax(a < 0)]:g}")
        return a

    def matrix6(self, key, default_zero=True):
        a = self.array(key, [(6,), (6, 6)], default=np.zeros(6) if default_zero else None)
        return np.diag(a) if a.ndim == 1 else a

    def inertia(self, key):
        a = self.array(key, [(3,), (3, 3)])
        I = np.diag(a) if a.ndim == 1 else a
        _check_inertia(I, f"{self.where}.{key}")
        return 0.5 * (I + I.T)            # symmetric to the last bit (a URDF stores 6 entries)


def _check_inertia(I, where):
    if not np.allclose(I, I.T, rtol=1e-9, atol=1e-12):
        raise ModelError(f"{where}: inertia must be symmetric")
    ev = np.linalg.eigvalsh(I)
    if ev[0] <= 0:
        raise ModelError(f"{where}: inertia must be positive definite (eigenvalues {ev.round(6).tolist()})")
    s = np.sort(ev)
    if s[0] + s[1] < s[2] * (1 - 1e-9):
        raise ModelError(f"{where}: principal moments {s.round(6).tolist()} violate the triangle inequality")


def _check_spd(M, where, allow_zero=True):
    if not np.allclose(M, M.T, rtol=1e-6, atol=1e-9):
        raise ModelError(f"{where}: must be symmetric")
    ev = np.linalg.eigvalsh(M)
    if ev[0] < -1e-9 * max(1.0, abs(ev[-1])) or (not allow_zero and ev[0] <= 0):
        raise ModelError(f"{where}: must be positive semi-definite (smallest eigenvalue {ev[0]:.4g})")
