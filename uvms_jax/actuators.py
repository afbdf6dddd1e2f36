"""Actuator stage: what the actuators can really apply of a commanded generalised force.

* Box limits: |τ_i| ≤ τ_max,i on the 6 vehicle forces and the n joint torques.
* Thrusters (when the model has an allocation matrix T, 6 x m): the vehicle part is
  allocated as f = T⁺ τ_v, each thrust clipped to [f_min, f_max], and τ_v = T f
  is what is applied (then the box limits still hold).

`saturate` is exact (a clip); `saturate_smooth` replaces the clip by a smooth one
(softplus corners of width `width` relative to the limit) for gradient tuning.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp
from .types import Model


def _clip(x, lo, hi, width=None):
    if width is None:
        return jnp.clip(x, lo, hi)
    # smooth clip: lo + softplus_w(x - lo) - softplus_w(x - hi), w scaled by the range
    w = width * (hi - lo)
    sp_ = lambda z: w * jnp.logaddexp(0.0, z / w)
    return lo + sp_(x - lo) - sp_(x - hi)


def _trail(x, base_ndim, batch_ndim):
    """Append singleton axes so a model leaf broadcasts against `batch_ndim` trailing axes."""
    return x.reshape(x.shape + (1,) * (base_ndim + batch_ndim - x.ndim))


def _finite_box(tau, tau_max, width):
    finite = jnp.isfinite(tau_max)
    lim = jnp.where(finite, tau_max, 1.0)
    return jnp.where(finite, _clip(tau, -lim, lim, width), tau)


def saturate(model: Model, tau, width=None):
    """Applied generalised force (6 + n, *b) for a commanded τ (6 + n, *b)."""
    batch_ndim = tau.ndim - 1
    act = model.actuators
    tau_max = _trail(act.tau_max, 1, batch_ndim)
    T = _trail(act.allocation, 2, batch_ndim)
    if T.shape[1] > 0:
        tau_v = tau[:6]
        # f = T⁺ τ_v with T⁺ = Tᵀ (T Tᵀ)⁻¹ (T has full row rank)
        TTt = sp.matmul(T, sp.transpose(T)) * jnp.ones_like(tau_v[0])
        f = sp.matTvec(T, sp.solve_spd(TTt, tau_v))
        f = _clip(f, _trail(act.f_min, 1, batch_ndim), _trail(act.f_max, 1, batch_ndim), width)
        tau = jnp.concatenate([sp.matvec(T, f) * jnp.ones_like(tau_v), tau[6:]])
    return _finite_box(tau, tau_max, width)


def saturate_smooth(model: Model, tau, width=0.05):
    """Smooth (differentiable everywhere) version of `saturate`."""
    return saturate(model, tau, width=width)
