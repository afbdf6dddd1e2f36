"""Actuator stage: what the actuators can really apply of a commanded generalised force.

* Box limits: |τ_i| ≤ τ_max,i on the 6 vehicle forces and the n joint torques.
* Thrusters (when the model has an allocation matrix T, 6 x m): the vehicle part is
  allocated as f = T⁺ τ_v, each thrust clipped to [f_min, f_max], and τ_v = T f
  is what is applied (then the box limits still hold).

`saturate` is exact (a clip); `saturate_smooth` replaces the clip by a smooth one for
gradient tuning: softplus corners whose `width` is the gap the smooth clip leaves AT the
limit, relative to the limit (half the range): with the default 0.005 it gives 99.5 % of
τ_max at τ = τ_max, and above the limit the gap closes exponentially, so the smooth and the
exact plant agree to ≤ 0.5 % of τ_max from the limit on.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp
from .types import Model


SMOOTH_WIDTH = 0.005     # gap of the smooth clip at the limit, relative to the limit


def _clip(x, lo, hi, width=None):
    """clip(x, lo, hi), or its smooth version lo + s_w(x − lo) − s_w(x − hi) with the softplus
    s_w(z) = w log(1 + e^{z/w}). At x = hi it gives hi − w log 2 (+ a term of order e^{−2r/w}),
    so w = width · r / log 2 with r = (hi − lo)/2 puts the gap at `width` of the limit."""
    if width is None:
        return jnp.clip(x, lo, hi)
    w = width * 0.5 * (hi - lo) / jnp.log(2.0)
    sp_ = lambda z: w * jnp.logaddexp(0.0, z / w)
    return lo + sp_(x - lo) - sp_(x - hi)


def _trail(x, base_ndim, batch_ndim):
    """Append singleton axes so a model leaf broadcasts against `batch_ndim` trailing axes."""
    return x.reshape(x.shape + (1,) * (base_ndim + batch_ndim - x.ndim))


def _finite_box(tau, tau_max, width):
    finite = jnp.isfinite(tau_max)
    lim = jnp.where(finite, tau_max, 1.0)
    return jnp.where(finite, _clip(tau, -lim, lim, width), tau)


def thrust_command(model: Model, tau_v):
    """Thrusts f (m, *b) that produce the vehicle wrench τ_v (6, *b) before their limits:
    f = T⁺ τ_v with T⁺ = Tᵀ (T Tᵀ)⁻¹ (T has full row rank); (0, *b) without thrusters."""
    batch_ndim = tau_v.ndim - 1
    T = _trail(model.actuators.allocation, 2, batch_ndim)
    if T.shape[1] == 0:
        return jnp.zeros((0,) + tau_v.shape[1:], tau_v.dtype)
    TTt = sp.matmul(T, sp.transpose(T)) * jnp.ones_like(tau_v[0])
    return sp.matTvec(T, sp.solve_spd(TTt, tau_v))


def saturate(model: Model, tau, width=None):
    """Applied generalised force (6 + n, *b) for a commanded τ (6 + n, *b)."""
    batch_ndim = tau.ndim - 1
    act = model.actuators
    tau_max = _trail(act.tau_max, 1, batch_ndim)
    T = _trail(act.allocation, 2, batch_ndim)
    if T.shape[1] > 0:
        tau_v = tau[:6]
        f = _clip(thrust_command(model, tau_v), _trail(act.f_min, 1, batch_ndim),
                  _trail(act.f_max, 1, batch_ndim), width)
        tau = jnp.concatenate([sp.matvec(T, f) * jnp.ones_like(tau_v), tau[6:]])
    return _finite_box(tau, tau_max, width)


def saturate_smooth(model: Model, tau, width=SMOOTH_WIDTH):
    """Smooth (differentiable everywhere) version of `saturate`."""
    return saturate(model, tau, width=width)
