"""Sweep designs (TOML, docs/formats.md#design) -> a table of gain sets.

    [sweep]
    scenario = "S2"            # or mission = "path/to/mission.toml" (docs/missions.md; CWD-relative)
    controller = "proposed"
    seeds = 4
    method = "grid"            # grid | random | lhs
    samples = 64               # random and lhs only (ignored by grid)
    seed = 0                   # sampling seed and first disturbance seed
    [sweep.gains.K_s]          # a canonical gain: scalar x identity over its diagonal
    values = [500, 1000, 2000, 4000]           # or: min = 500, max = 4000, n = 8, scale = "log"
    [sweep.gains."K_d[2]"]     # one diagonal entry (0-based)
    min = 1.0
    max = 10.0
    [sweep.disturbance]        # spreads of the seeded disturbance model (DisturbanceSpec fields);
    current_scale = 0.2        # absent: the paper's deterministic case, every seed identical
    noise_pos = 0.005

`parse(path)` / `parse_text(text)` -> Design with `table` (N, P) float64 and `columns` (P names as
written). Grid: Cartesian product (first parameter slowest). random / lhs: `samples`
points from numpy's default_rng(seed) in [min, max]; log scale is sampled in log space;
lhs stratifies each dimension into `samples` bins (one point per bin, bins permuted
independently per dimension). Every input error is a one-line UsageError.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import re
import tomllib

import numpy as np

from ..errors import UsageError
from .files import read_toml

METHODS = ("grid", "random", "lhs")
SWEEP_KEYS = ("scenario", "mission", "controller", "seeds", "method", "samples", "seed", "gains", "disturbance")
PARAM_KEYS = ("values", "min", "max", "n", "scale")
SCALES = ("linear", "log")
_NAME = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


@dataclasses.dataclass
class Param:
    column: str          # as written in the design ("K_s", "K_d[2]")
    gain: str            # canonical gain name
    index: int | None    # diagonal entry, or None: every entry (scalar x identity)
    scale: str
    values: list | None
    lo: float | None
    hi: float | None
    n: int | None


@dataclasses.dataclass
class Design:
    scenario: str
    controller: str
    seeds: int
    method: str
    samples: int | None
    seed: int
    params: list
    table: np.ndarray    # (N, P)
    disturbance: dict = dataclasses.field(default_factory=dict)   # DisturbanceSpec spreads
    mission: str | None = None         # a mission file (docs/missions.md) instead of the scenario

    @property
    def columns(self):
        return [p.column for p in self.params]

    def resolved(self) -> dict:
        """A JSON-able description that identifies the design (resume checks compare it)."""
        return {"scenario": self.scenario, "controller": self.controller, "seeds": self.seeds,
                "method": self.method, "samples": self.samples, "seed": self.seed,
                "gains": {p.column: {"gain": p.gain, "index": p.index, "scale": p.scale,
                                     "values": p.values, "min": p.lo, "max": p.hi, "n": p.n}
                          for p in self.params},
                "disturbance": dict(self.disturbance),
                "sets": int(self.table.shape[0]),
                "table": [[float(x) for x in row] for row in self.table],
                **({"mission": self.mission} if self.mission is not None else {})}


def _num(v, where):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise UsageError(f"{where}: expected a number, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise UsageError(f"{where}: must be finite, got {v}")
    if v < 0:
        raise UsageError(f"{where}: gains must be >= 0, got {v}")
    return v


def _int(v, where, lo):
    if isinstance(v, bool) or not isinstance(v, int):
        raise UsageError(f"{where}: expected an integer, got {v!r}")
    if v < lo:
        raise UsageError(f"{where}: must be >= {lo}, got {v}")
    return v


def gain_shapes(controller: str, n_joints: int = 6) -> dict:
    """{gain name: shape} of a vehicle controller (a --controller reference: a built-in, or
    a user's, whose spec names its gains); per-joint gains with `n_joints` entries."""
    from .controllers import spec_of
    spec = spec_of(controller, n_joints)
    return {g.name: (() if g.length(n_joints) is None else (g.length(n_joints),)) for g in spec.gains}


def check_params(params, spec, n_joints: int, where: str) -> None:
    """Re-check the swept entries against the controller's spec on the model's n joints
    (a per-joint gain's index range): UsageError."""
    shapes = {g.name: g.length(n_joints) for g in spec.gains}
    for p in params:
        k = shapes.get(p.gain)
        if p.index is not None and k is not None and p.index >= k:
            raise UsageError(f"{where}: [sweep.gains.{p.column}] index {p.index} out of range for {p.gain} "
                             f"({k} entries on this model, 0-based)")


def _param(column, body, shapes, method, where):
    m = _NAME.match(column)
    known = ", ".join(f"{k}[i]" if s else k for k, s in shapes.items())
    if not m or m.group(1) not in shapes:
        raise UsageError(f"{where}: unknown parameter {column!r} (gains of this controller: {known})")
    gain, index = m.group(1), (None if m.group(2) is None else int(m.group(2)))
    shape = shapes[gain]
    if index is not None:
        if not shape:
            raise UsageError(f"{where}: {gain} is a scalar gain, write {gain!r} without an index")
        if index >= shape[0]:
            raise UsageError(f"{where}: index {index} out of range for {gain} ({shape[0]} entries, 0-based)")
    if not isinstance(body, dict):
        raise UsageError(f"{where}: expected a table with values = [...] or min/max")
    for k in body:
        if k not in PARAM_KEYS:
            raise UsageError(f"{where}: unknown key {k!r} (expected {', '.join(PARAM_KEYS)})")
    scale = body.get("scale", "linear")
    if scale not in SCALES:
        raise UsageError(f"{where}.scale: unknown scale {scale!r} (expected linear or log)")
    if "values" in body:
        if any(k in body for k in ("min", "max", "n")):
            raise UsageError(f"{where}: give values or min/max, not both")
        if method != "grid":
            raise UsageError(f"{where}: method {method!r} needs min and max, not values")
        vals = body["values"]
        if not isinstance(vals, list):
            raise UsageError(f"{where}.values: expected a list of numbers")
        if not vals:
            raise UsageError(f"{where}.values: empty range")
        vals = [_num(v, f"{where}.values") for v in vals]
        if scale == "log" and min(vals) <= 0:
            raise UsageError(f"{where}.values: log scale needs values > 0")
        return Param(column, gain, index, scale, vals, None, None, None)
    if "min" not in body or "max" not in body:
        raise UsageError(f"{where}: give values = [...] or both min and max")
    lo, hi = _num(body["min"], f"{where}.min"), _num(body["max"], f"{where}.max")
    if lo >= hi:
        raise UsageError(f"{where}: min must be < max, got min = {lo}, max = {hi}")
    if scale == "log" and lo <= 0:
        raise UsageError(f"{where}.min: log scale needs min > 0, got {lo}")
    n = None
    if method == "grid":
        if "n" not in body:
            raise UsageError(f"{where}: a grid over min/max needs n")
        n = _int(body["n"], f"{where}.n", 1)
    elif "n" in body:
        raise UsageError(f"{where}.n: n is for method 'grid' (random and lhs use samples)")
    return Param(column, gain, index, scale, None, lo, hi, n)


def _axis(p: Param):
    if p.values is not None:
        return np.asarray(p.values, float)
    if p.n == 1:
        return np.asarray([p.lo])
    if p.scale == "log":
        return np.geomspace(p.lo, p.hi, p.n)
    return np.linspace(p.lo, p.hi, p.n)


def _unit_to(p: Param, u):
    if p.scale == "log":
        a, b = math.log(p.lo), math.log(p.hi)
        return np.exp(a + u * (b - a))
    return p.lo + u * (p.hi - p.lo)


def sample(params, method, samples, seed) -> np.ndarray:
    if method == "grid":
        axes = [_axis(p) for p in params]
        return np.array(list(itertools.product(*axes)), float).reshape(-1, len(params))
    rng = np.random.default_rng(seed)
    P = len(params)
    if method == "random":
        u = rng.random((samples, P))
    else:  # lhs: one point per stratum, strata permuted independently per dimension
        u = np.empty((samples, P))
        for j in range(P):
            u[:, j] = (rng.permutation(samples) + rng.random(samples)) / samples
    return np.stack([_unit_to(p, u[:, j]) for j, p in enumerate(params)], axis=1)


def parse(path) -> Design:
    """A Design from a TOML file (read by `files.read_toml`; UsageError on any bad input)."""
    return _design(read_toml(path, "design"), str(path))


def parse_text(text: str, where: str = "design") -> Design:
    """A Design from TOML text (UsageError on any bad input)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"{where}: malformed TOML ({e})") from None
    return _design(data, where)


def _design(data: dict, where: str) -> Design:
    for k in data:
        if k != "sweep":
            raise UsageError(f"{where}: unknown table [{k}] (expected [sweep])")
    if "sweep" not in data or not isinstance(data["sweep"], dict):
        raise UsageError(f"{where}: missing table [sweep]")
    sw = data["sweep"]
    for k in sw:
        if k not in SWEEP_KEYS:
            raise UsageError(f"{where}: [sweep] unknown key {k!r} (expected {', '.join(SWEEP_KEYS)})")
    from uvms_jax.scenarios import REGISTRY as SCENARIOS
    scenario, mission = sw.get("scenario", "S2"), sw.get("mission")
    if mission is not None and (not isinstance(mission, str) or "scenario" in sw):
        raise UsageError(f"{where}: [sweep] mission must be a mission file's path, given instead of scenario")
    if scenario not in SCENARIOS:
        raise UsageError(f"{where}: [sweep] unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
    controller = sw.get("controller", "proposed")
    if not isinstance(controller, str):
        raise UsageError(f"{where}: [sweep] controller must be a string (a name, FILE.py:ATTR or module:ATTR)")
    try:
        from .controllers import resolve
        resolve(controller)
    except UsageError as e:
        raise UsageError(f"{where}: [sweep] {e}") from None
    method = sw.get("method", "grid")
    if method not in METHODS:
        raise UsageError(f"{where}: [sweep] unknown method {method!r} (choose from {', '.join(METHODS)})")
    seeds = _int(sw.get("seeds", 1), f"{where}: [sweep] seeds", 1)
    seed = _int(sw.get("seed", 0), f"{where}: [sweep] seed", 0)
    samples = None
    if method != "grid":
        if "samples" not in sw:
            raise UsageError(f"{where}: [sweep] method {method!r} needs samples")
        samples = _int(sw["samples"], f"{where}: [sweep] samples", 1)
    gains = sw.get("gains")
    if not isinstance(gains, dict) or not gains:
        raise UsageError(f"{where}: no parameters: add [sweep.gains.NAME] tables")
    shapes = gain_shapes(controller)
    params = [_param(name, body, shapes, method, f"{where}: [sweep.gains.{name}]")
              for name, body in gains.items()]
    table = sample(params, method, samples, seed)
    return Design(scenario, controller, seeds, method, samples, seed, params, table,
                  _disturbance(sw.get("disturbance", {}), f"{where}: [sweep.disturbance]"), mission)


def _disturbance(body, where) -> dict:
    """Validated DisturbanceSpec spreads {field: float >= 0}."""
    from uvms_jax.scenarios import DisturbanceSpec
    if not isinstance(body, dict):
        raise UsageError(f"{where}: expected a table")
    fields = [f.name for f in dataclasses.fields(DisturbanceSpec)]
    out = {}
    for k, v in body.items():
        if k not in fields:
            raise UsageError(f"{where}.{k}: unknown field (expected {', '.join(fields)})")
        out[k] = _num(v, f"{where}.{k}")                # finite and >= 0
    return out
