"""Bounding the adjoint of a long rollout: an identity whose backward pass clips the norm
of the cotangent.

    c = clip_cotangent(c, max_norm)      # forward: c;  backward: λ ← λ · min(1, max_norm / ‖λ‖)

Reverse mode through a closed loop carries the adjoint of the scan carry backward, period by
period, λ_k = (∂c_k+1/∂c_k)ᵀ λ_k+1: its norm grows like the product of the period
Jacobians. Where the loop is locally expanding (high gains chattering at the actuator
limits) it grows exponentially: at a point of S2 that `--lr 0.5` reaches, ‖λ‖ is 2.4 at
the end, 2·10⁶ 5 s earlier and 10³³ 20 s earlier; then an entry overflows float32 and
inf − inf gives NaN (`benchmarks/adjoint_norm.py`; docs/howto/tune.md, "Tuners on the clock"). Clipping ‖λ‖ at every
period keeps it finite. Where the clip acts the result is not the gradient (a biased
descent direction, as in truncated backpropagation through time); where ‖λ‖ stays below
`max_norm` it is exact. ‖λ‖ is the 2-norm over every floating leaf of the carry, per lane
under vmap; integer and boolean leaves (float0 cotangents) pass through.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp


def _is_float(x) -> bool:
    return jnp.issubdtype(x.dtype, jnp.floating)


def cotangent_norm(tree):
    """2-norm over the floating leaves of `tree`, scaled by its largest entry first (so a
    norm above sqrt(float max) does not overflow)."""
    leaves = [x for x in jax.tree_util.tree_leaves(tree) if _is_float(x) and x.size]
    if not leaves:
        return jnp.zeros(())
    m = functools.reduce(jnp.maximum, [jnp.max(jnp.abs(x)) for x in leaves])
    s = jnp.where(m > 0, m, 1.0)
    return m * jnp.sqrt(sum(jnp.sum(jnp.square(x / s)) for x in leaves))


@jax.custom_vjp
def clip_cotangent(tree, max_norm):
    """`tree` itself; in reverse mode its cotangent λ is scaled to norm ≤ max_norm
    (λ · min(1, max_norm / ‖λ‖), `cotangent_norm`). max_norm: a number or a 0-d array
    (it may be traced; it gets no gradient)."""
    return tree


def _fwd(tree, max_norm):
    return tree, max_norm


def _bwd(max_norm, ct):
    n = cotangent_norm(ct)
    scale = jnp.where(n > max_norm, max_norm / jnp.where(n > 0, n, 1.0), 1.0)
    clipped = jax.tree_util.tree_map(lambda x: (x * scale).astype(x.dtype) if _is_float(x) else x, ct)
    return clipped, jnp.zeros_like(max_norm)


clip_cotangent.defvjp(_fwd, _bwd)
