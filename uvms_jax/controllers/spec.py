"""Gain specifications: what a controller's gains are called, their shapes, defaults,
bounds, units and scales (MATLAB `systune`'s tunable blocks, as static data).

    SPEC = GainSpec((
        Gain("K_p", "axis", default=(1, 1, 1, 2, 2, 2), lower=0.0, unit="1/s", doc="pose gain"),
        Gain("i_max", "scalar", default=0.5, unit="m/s", scale="linear", tuned=False),
        Gain("K_q", "joint", default=100.0, unit="N m/rad"),
    ))
    g = SPEC.defaults(n_joints=4)          # the gains pytree: g.K_p (6,), g.i_max (), g.K_q (4,)

A `Gain`'s shape is "scalar" (a 0-d array), "axis" (6: X Y Z K M N, or the body axes
u v w p q r), "joint" (one per arm joint, n) or a given length. Defaults are a number (that
number on every entry), a sequence of the right length, or a function n_joints -> sequence.
`scale` says how a gain is swept and tuned: "log" (relative steps; the gain stays > lower)
or "linear". `tuned = False` keeps a gain out of `uvms tune` unless named in --free.

The gains pytree of a spec is a frozen dataclass with one field per gain, in the spec's
order (`GainSpec.cls`: the built-ins give their own `Gains`; otherwise one is made and
cached per field list, so the same spec always gives the same pytree type and programs are
reused). Everything here is static: nothing is traced.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Optional, Union

import jax.numpy as jnp
import numpy as np

from ..types import _pytree

SHAPES = ("scalar", "axis", "joint")
SCALES = ("log", "linear")
AXES = 6


@dataclasses.dataclass(frozen=True)
class Gain:
    """One gain of a controller (see the module notes)."""
    name: str
    shape: Union[str, int] = "axis"
    default: Union[float, tuple, Callable[[int], Any]] = 1.0
    lower: float = 0.0
    upper: float = math.inf
    unit: str = ""
    scale: str = "log"
    tuned: bool = True
    doc: str = ""

    def length(self, n_joints: int) -> Optional[int]:
        """Entries of the gain (None: a scalar)."""
        if self.shape == "scalar":
            return None
        if self.shape == "axis":
            return AXES
        if self.shape == "joint":
            return int(n_joints)
        return int(self.shape)

    def default_values(self, n_joints: int) -> np.ndarray:
        """The default as float64, shape () or (length,)."""
        k = self.length(n_joints)
        d = self.default(n_joints) if callable(self.default) else self.default
        d = np.asarray(d, np.float64)
        if k is None:
            if d.ndim != 0:
                raise ValueError(f"gain {self.name}: a scalar gain needs a scalar default, got shape {d.shape}")
            return d
        if d.ndim == 0:
            return np.full(k, float(d))
        if d.shape != (k,):
            raise ValueError(f"gain {self.name}: default has {d.size} entries, the gain has {k}")
        return d


def check_gain(g: Gain, n_joints: int) -> None:
    """ValueError (one line naming the gain) on a bad entry of a spec: name, shape, scale,
    bounds, or a default that is not finite or lies outside [lower, upper]."""
    if not isinstance(g.name, str) or not g.name.isidentifier():
        raise ValueError(f"gain name {g.name!r} must be a Python identifier")
    if isinstance(g.shape, bool) or not (g.shape in SHAPES or (isinstance(g.shape, int) and g.shape > 0)):
        raise ValueError(f"gain {g.name}: shape must be one of {', '.join(SHAPES)} or a positive length, got {g.shape!r}")
    if g.scale not in SCALES:
        raise ValueError(f"gain {g.name}: scale must be one of {', '.join(SCALES)}, got {g.scale!r}")
    for what, v in (("lower", g.lower), ("upper", g.upper)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise ValueError(f"gain {g.name}: {what} bound must be a number, got {v!r}")
    if not math.isfinite(g.lower) or g.lower < 0 or not g.upper > g.lower:
        raise ValueError(f"gain {g.name}: bounds must satisfy 0 <= lower < upper, got [{g.lower}, {g.upper}]")
    d = g.default_values(n_joints)
    if not np.all(np.isfinite(d)):
        raise ValueError(f"gain {g.name}: default must be finite, got {d.tolist()}")
    if np.any(d < g.lower) or np.any(d > g.upper):
        raise ValueError(f"gain {g.name}: default {d.tolist()} lies outside its bounds [{g.lower}, {g.upper}]")


_CLASSES: dict = {}


def gains_class(names: tuple, label: str = "Gains") -> type:
    """A frozen pytree dataclass with one array field per name (cached: the same names give
    the same class)."""
    key = (tuple(names), label)
    if key not in _CLASSES:
        cls = type(label, (), {"__annotations__": {n: Any for n in names}, "__module__": __name__,
                               "__doc__": f"Gains {', '.join(names)} (made from a GainSpec)."})
        _CLASSES[key] = _pytree(cls)
    return _CLASSES[key]


@dataclasses.dataclass(frozen=True)
class GainSpec:
    """The gains of a controller: a tuple of `Gain`, and the pytree class that holds them
    (None: made from the names)."""
    gains: tuple
    cls: Optional[type] = None

    def __post_init__(self):
        object.__setattr__(self, "gains", tuple(self.gains))
        names = self.names
        if len(set(names)) != len(names):
            dup = next(n for n in names if names.count(n) > 1)
            raise ValueError(f"gain {dup!r} is specified twice")

    @property
    def names(self) -> tuple:
        return tuple(g.name for g in self.gains)

    def __getitem__(self, name: str) -> Gain:
        for g in self.gains:
            if g.name == name:
                return g
        raise KeyError(name)

    def __contains__(self, name) -> bool:
        return name in self.names

    @property
    def gains_cls(self) -> type:
        return self.cls if self.cls is not None else gains_class(self.names)

    def scalars(self) -> tuple:
        """Names of the scalar gains (no component axis)."""
        return tuple(g.name for g in self.gains if g.shape == "scalar")

    def check(self, n_joints: int) -> None:
        """ValueError on the first bad gain (`check_gain`), or a pytree class whose fields
        differ from the names."""
        for g in self.gains:
            check_gain(g, n_joints)
        if self.cls is not None:
            fields = tuple(f.name for f in dataclasses.fields(self.cls))
            if fields != self.names:
                raise ValueError(f"the gains class {self.cls.__name__} has fields {', '.join(fields)}, "
                                 f"the spec names {', '.join(self.names)}")

    def make(self, values: dict, dtype=None):
        """The gains pytree of {name: array-like} (every name of the spec)."""
        dtype = dtype or jnp.zeros(()).dtype
        return self.gains_cls(**{n: jnp.asarray(values[n], dtype) for n in self.names})

    def defaults(self, n_joints: int = 6, dtype=None):
        """The gains pytree at the spec's defaults."""
        return self.make({g.name: g.default_values(n_joints) for g in self.gains}, dtype)
