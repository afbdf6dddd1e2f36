"""Parameterisation of controller gains for tuning: an unconstrained vector θ (P,) <-> a
Gains dataclass of positive diagonals.

    space = GainSpace.make(initial_gains, {"K_s": GainOption(tie="block", lower=100.0)})
    theta0 = space.theta0                  # (P,) at the initial gains (clipped into bounds)
    gains  = space.gains(theta)            # the controller's Gains dataclass (pure JAX)

Each gain (a diagonal of length k, or a scalar such as β) has

* a tie: "axis" (every entry free), "block" (linear / angular halves of a 6-vector;
  force / moment parts [1, 3] of K_theta_inv (4)), "identity" (one value times the
  identity), "fixed" (not tuned), or an explicit list of k group labels (entries with the
  same label share one parameter, e.g. [0, 0, 1, 1, 1, 1]). A tied group starts at the
  geometric mean of its initial entries.
* bounds lower ≥ 0, upper > lower (may be inf), and a transform of one parameter u:

      "log"       g = exp(u)                            (lower = 0, upper = inf)
                  g = lower + exp(u)                    (lower > 0, upper = inf)
                  g = exp(log lo + (log hi − log lo) σ(u))  (lower > 0, upper < inf)
                  g = upper σ(u)                        (lower = 0, upper < inf)
      "softplus"  g = lower + s softplus(u),  s = (g0 − lower) / log 2   (u = 0 at g0; upper: clip)

  so every gain stays positive (within its bounds) for any θ, and a step in u is a
  relative change of the gain for "log" — Adam's step size then means the same for
  K_s ≈ 2000 and β ≈ 1e-3.

A gain of 0 cannot be represented in log space: an initial entry ≤ lower is lifted to
`lower + ZERO_LIFT × scale` (`ZERO_LIFT_BETA` = 1e-3 for β = 0, the paper's unstated
leakage). Everything here is pure and differentiable; errors are `TuningError` (one line).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np

TIES = ("axis", "block", "identity", "fixed")
TRANSFORMS = ("log", "softplus")
ZERO_LIFT = 1e-3           # initial entries at the lower bound start this far above it (relative)
ZERO_LIFT_BETA = 1e-3      # β = 0 (the paper does not give it) starts at 1e-3


class TuningError(ValueError):
    """Bad tuning input (a bound, tie, name or setting): reported as one line."""


@dataclasses.dataclass(frozen=True)
class GainOption:
    """How one gain is tuned: tie (see module notes), bounds, transform. A bound or transform
    left None comes from the controller's gain spec (`Gain.lower`, `upper`, and "log" for
    scale "log", "softplus" for "linear"), else 0, inf and "log"."""
    tie: Any = "axis"
    lower: float | None = None
    upper: float | None = None
    transform: str | None = None


def _filled(opt: GainOption, gain) -> GainOption:
    """opt with its None fields from the spec's `gain` (None: 0, inf, "log")."""
    lo = 0.0 if gain is None else float(gain.lower)
    hi = math.inf if gain is None else float(gain.upper)
    tr = "log" if gain is None or gain.scale == "log" else "softplus"
    return dataclasses.replace(opt, lower=lo if opt.lower is None else opt.lower,
                               upper=hi if opt.upper is None else opt.upper,
                               transform=tr if opt.transform is None else opt.transform)


def block_labels(k: int) -> list:
    """Group labels of the "block" tie for a diagonal of length k."""
    if k == 6:
        return [0, 0, 0, 1, 1, 1]          # linear | angular
    if k == 4:
        return [0, 1, 1, 1]                # force (B − W) | moment (W r_g − B r_b)
    return [0] * k


def _labels(name: str, tie, k: int) -> list | None:
    """Group labels (k,) of a tie, or None for "fixed"."""
    if isinstance(tie, str):
        if tie not in TIES:
            raise TuningError(f"gain {name}: unknown tie {tie!r} (choose from {', '.join(TIES)} or a list of labels)")
        if tie == "fixed":
            return None
        if tie == "axis":
            return list(range(k))
        if tie == "block":
            return block_labels(k)
        return [0] * k
    if isinstance(tie, (list, tuple)) and all(isinstance(t, int) and not isinstance(t, bool) for t in tie):
        if len(tie) != k:
            raise TuningError(f"gain {name}: tie has {len(tie)} labels, the gain has {k} entries")
        return list(tie)
    raise TuningError(f"gain {name}: tie must be one of {', '.join(TIES)} or a list of {k} integer labels, got {tie!r}")


def _check_option(name: str, opt: GainOption):
    lo, hi = opt.lower, opt.upper
    for what, v in (("lower", lo), ("upper", hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or math.isnan(v):
            raise TuningError(f"gain {name}: {what} bound must be a number, got {v!r}")
    if not math.isfinite(lo) or lo < 0:
        raise TuningError(f"gain {name}: lower bound must be finite and >= 0, got {lo}")
    if not hi > lo:
        raise TuningError(f"gain {name}: upper bound must be > lower bound ({lo}), got {hi}")
    if opt.transform not in TRANSFORMS:
        raise TuningError(f"gain {name}: unknown transform {opt.transform!r} (choose from {', '.join(TRANSFORMS)})")


@dataclasses.dataclass(frozen=True)
class _Group:
    """One free parameter: gain `name`, entries `index` of its diagonal (None: a scalar gain)."""
    name: str
    index: tuple | None
    lower: float
    upper: float
    transform: str
    g0: float             # the initial (lifted, clipped) value


def _forward(u, grp: _Group):
    """u () -> gain value () for one group (module notes)."""
    lo, hi = grp.lower, grp.upper
    if grp.transform == "softplus":
        s = (grp.g0 - lo) / math.log(2.0)
        g = lo + s * jax.nn.softplus(u)
        return g if math.isinf(hi) else jnp.minimum(g, hi)
    if math.isinf(hi):
        return jnp.exp(u) if lo == 0 else lo + jnp.exp(u)
    if lo == 0:
        return hi * jax.nn.sigmoid(u)
    a, b = math.log(lo), math.log(hi)
    return jnp.clip(jnp.exp(a + (b - a) * jax.nn.sigmoid(u)), lo, hi)      # clip: exp(log hi) rounds


def _inverse(g: float, grp: _Group) -> float:
    """gain value -> u (the inverse of `_forward`; g strictly inside the bounds)."""
    lo, hi = grp.lower, grp.upper
    if grp.transform == "softplus":
        s = (grp.g0 - lo) / math.log(2.0)
        y = (g - lo) / s
        return float(y + math.log(-math.expm1(-y)))        # softplus⁻¹(y) = log(eʸ − 1)
    if math.isinf(hi):
        return math.log(g) if lo == 0 else math.log(g - lo)
    if lo == 0:
        p = g / hi
    else:
        p = (math.log(g) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return math.log(p) - math.log1p(-p)                       # logit


def _lift(name: str, g: float, lo: float, hi: float) -> float:
    """A starting value strictly inside (lo, hi)."""
    if g <= lo:
        g = lo + (ZERO_LIFT_BETA if name == "beta" and lo == 0 else ZERO_LIFT * max(lo, 1.0))
    if math.isfinite(hi) and g >= hi:
        g = hi - ZERO_LIFT * (hi - lo)
    if math.isfinite(hi) and g <= lo:
        g = 0.5 * (lo + hi)
    return g


@dataclasses.dataclass(frozen=True)
class GainSpace:
    """The free parameters of one controller's gains (see the module notes)."""
    initial: Any                 # the Gains dataclass tuning starts from (values as given)
    groups: tuple                # _Group per parameter, in θ order
    names: tuple                 # the gains' field names

    @staticmethod
    def make(initial, options: dict | None = None, free: Sequence[str] | None = None,
             default: GainOption | None = None, spec=None) -> "GainSpace":
        """`options` {gain name: GainOption}; `free` the gains tuned (None: those the spec
        marks tuned, or all; the others are tie "fixed"); `default` the option of a free gain
        not in `options`; `spec` the controller's GainSpec (bounds and transforms)."""
        options = dict(options or {})
        names = tuple(f.name for f in dataclasses.fields(initial))
        if free is None and spec is not None:
            free = [g.name for g in spec.gains if g.tuned]
        for n in list(options) + list(free or []):
            if n not in names:
                raise TuningError(f"unknown gain {n!r} (the controller's gains are {', '.join(names)})")
        default = default or GainOption()
        groups = []
        for n in names:
            opt = _filled(options.get(n, default), spec[n] if spec is not None and n in spec else None)
            if free is not None and n not in free:
                opt = dataclasses.replace(opt, tie="fixed")
            _check_option(n, opt)
            v = np.asarray(getattr(initial, n), np.float64)
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise TuningError(f"gain {n}: initial values must be finite and >= 0, got {v.tolist()}")
            if v.ndim == 0:
                if opt.tie == "fixed":
                    continue
                if not (isinstance(opt.tie, str) and opt.tie in TIES):
                    raise TuningError(f"gain {n} is a scalar: tie must be 'axis', 'identity' or 'fixed', got {opt.tie!r}")
                g0 = _lift(n, float(v), opt.lower, opt.upper)
                groups.append(_Group(n, None, opt.lower, opt.upper, opt.transform, g0))
                continue
            labels = _labels(n, opt.tie, v.shape[0])
            if labels is None:
                continue
            for lab in dict.fromkeys(labels):
                idx = tuple(i for i, l in enumerate(labels) if l == lab)
                vals = [_lift(n, float(v[i]), opt.lower, opt.upper) for i in idx]
                g0 = float(np.exp(np.mean(np.log(vals))))                # geometric mean of the group
                groups.append(_Group(n, idx, opt.lower, opt.upper, opt.transform, g0))
        if not groups:
            raise TuningError("no free gain to tune (every gain is fixed)")
        return GainSpace(initial=initial, groups=tuple(groups), names=names)

    @property
    def size(self) -> int:
        return len(self.groups)

    @property
    def theta0(self) -> np.ndarray:
        """θ (P,) of the starting gains (float64)."""
        return np.array([_inverse(g.g0, g) for g in self.groups])

    def labels(self) -> list:
        """A readable name per parameter: 'K_s' (the whole diagonal), 'K_s[0,1,2]', 'K_s[3]', 'beta'."""
        out = []
        for g in self.groups:
            size = jnp.size(getattr(self.initial, g.name))
            if g.index is None or (size > 1 and tuple(g.index) == tuple(range(size))):
                out.append(g.name)
            elif len(g.index) == 1:
                out.append(f"{g.name}[{g.index[0]}]")
            else:
                out.append(f"{g.name}[{','.join(map(str, g.index))}]")
        return out

    def gains(self, theta):
        """The Gains dataclass at θ (P,): free entries from θ, the rest as `initial`.
        Pure JAX (jit/grad/vmap over θ); dtype of the initial gains."""
        new = {}
        for n in self.names:
            new[n] = jnp.asarray(getattr(self.initial, n))
        for j, grp in enumerate(self.groups):
            x = new[grp.name]
            val = _forward(theta[j], grp).astype(x.dtype)
            if grp.index is None:
                new[grp.name] = val
            else:
                new[grp.name] = x.at[jnp.asarray(grp.index)].set(val)
        return dataclasses.replace(self.initial, **new)

    def theta_of(self, gains) -> np.ndarray:
        """θ of a gains dataclass (the group's geometric mean, clipped inside the bounds)."""
        out = []
        for grp in self.groups:
            v = np.asarray(getattr(gains, grp.name), np.float64)
            vals = [float(v)] if grp.index is None else [float(v[i]) for i in grp.index]
            vals = [_lift(grp.name, x, grp.lower, grp.upper) for x in vals]
            out.append(_inverse(float(np.exp(np.mean(np.log(vals)))), grp))
        return np.array(out)

    def sample_box(self, rng: np.random.Generator, n: int, spread: float = 1.0) -> np.ndarray:
        """n random θ (n, P): each group's gain log-uniform within a factor exp(±spread·log 10)
        of its starting value, then clipped into its bounds (random search)."""
        return self._thetas_at(rng.uniform(-spread, spread, (n, self.size)) * math.log(10.0))

    def starts(self, k: int, sigma: float = 0.5, seed: int = 0) -> np.ndarray:
        """k starting points θ (k, P) for multi-start descent: θ0 first, then k − 1 with each
        group's gain log-normal around its start, g = g0·exp(σ z), z ~ N(0, 1), clipped into
        its bounds (σ = 0.5: a factor 1.65 at one standard deviation)."""
        z = np.random.default_rng(seed).normal(0.0, 1.0, (max(k - 1, 0), self.size))
        return np.concatenate([self.theta0[None], self._thetas_at(sigma * z)])[:k]

    def _thetas_at(self, log_factors) -> np.ndarray:
        """θ (n, P) of the gains g0·exp(log_factors) (n, P), each lifted into its bounds."""
        g0 = np.array([g.g0 for g in self.groups])
        gains = np.exp(np.log(g0)[None] + log_factors)
        out = np.empty(gains.shape)
        for j, grp in enumerate(self.groups):
            out[:, j] = [_inverse(_lift(grp.name, float(x), grp.lower, grp.upper), grp) for x in gains[:, j]]
        return out
