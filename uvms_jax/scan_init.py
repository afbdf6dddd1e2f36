"""Initial scan carries that depend on the loop's inputs by an exact zero, so that JAX traces
the loop body once per transformation instead of once per fixpoint iteration.

    carry0 = depends_on(carry0, (gains, dist))     # the same values; batched and
                                                   # differentiable wherever the inputs are

Under `vmap` and under differentiation, `lax.scan` finds by a fixpoint which parts of its
carry are batched (vary per lane) and which have non-zero tangents: it starts from the
initial carry and re-traces the whole body after every iteration that promotes a part. A
carry that starts as constants (zeros, the scenario's initial state) while the body makes
it depend on the gains or on a lane's disturbance costs one more trace of the body per
iteration: for the tuning gradient's 50 s S2 loop that was about 8 s of its 20 s trace.
`depends_on` makes every leaf depend on every input from the start, so each fixpoint
converges at its first iteration. The values are untouched bit for bit (floating leaves
x − z with z = +0 exactly, so −0 stays −0 and inf stays inf; other leaves where(False, x, x));
what changes is only which leaves the compiled program batches or differentiates, and those
are the ones the fixpoint would have promoted anyway (plus, at most, a scalar clock).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def _dtype(x):
    """The dtype of an array leaf (None for Python numbers and the like: constants)."""
    return getattr(x, "dtype", None)


def _is_float(x) -> bool:
    return _dtype(x) is not None and jnp.issubdtype(_dtype(x), jnp.floating)


def _is_plain(x) -> bool:
    """An integer or boolean array (not a PRNG key)."""
    return _dtype(x) is not None and (jnp.issubdtype(_dtype(x), jnp.integer) or _dtype(x) == jnp.bool_)


def exact_zero(inputs, dtype):
    """+0 (0-d, `dtype`) that is batched and has a tangent wherever any floating leaf of
    `inputs` is or has: 0 · |Σ finite entries|."""
    total = sum((jnp.sum(jnp.asarray(x, dtype)) for x in jax.tree_util.tree_leaves(inputs) if _is_float(x)),
                jnp.zeros((), dtype))
    return 0 * jnp.abs(jnp.where(jnp.isfinite(total), total, 0))


def depends_on(tree, inputs):
    """`tree` with every leaf made to depend on `inputs` (module notes); the same values."""
    floats = [x for x in jax.tree_util.tree_leaves(tree) if _is_float(x)]
    z = exact_zero(inputs, _dtype(floats[0]) if floats else jnp.float32)
    never = z != 0                                           # False, batched like z

    def one(x):
        if _is_float(x):
            return x - z.astype(x.dtype)                     # x − (+0) = x, signed zeros kept
        return jnp.where(never, x, x) if _is_plain(x) else x
    return jax.tree_util.tree_map(one, tree)
