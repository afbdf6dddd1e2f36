"""`lax.scan` with nested `jax.checkpoint` for reverse mode through long horizons.

    final, ys = checkpointed_scan(body, carry0, xs, levels=2)

Reverse mode through a scan keeps every period's residuals: memory O(T · residuals).
With `levels` L:

- L = 0: a plain `lax.scan` (all residuals kept);
- L = 1: each period in `jax.checkpoint`: the backward keeps one carry per period (T
  carries) and recomputes the period's residuals from it (one extra forward sweep);
- L ≥ 2: the T periods are split into nested segments of b = ⌈T^(1/L)⌉ periods (the
  outermost level takes what is left, ⌈T / b^(L−1)⌉), each segment a checkpointed inner
  scan (Griewank's recursive checkpointing with a fixed fan-out): the backward keeps
  about L · b carries at a time and runs L forward sweeps in all.

`policy` (a `jax.checkpoint_policies` entry) applies to the checkpoint around each period,
e.g. `save_only_these_names(...)` keeps named values (random draws) instead of recomputing them.
Every checkpoint wraps a scan body, where XLA cannot merge the recomputation into the forward
pass, so they are taken with prevent_cse=False (no optimization barriers around the
recomputed period: the S2 tuning gradient, 10 s, 8 seeds: 1.14 -> 1.01 s).

Padding periods (when the segment sizes multiply to more than T) run the body and
discard its result (the carry passes through unchanged); xs is padded by continuing its
arithmetic progression, so `xs` must be a pytree of arrays whose leading axis is the
period (e.g. the step index and time). Returns what `lax.scan` returns, ys trimmed to T.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp


def segment_sizes(steps: int, levels: int) -> list:
    """Segment lengths, innermost first, whose product covers `steps` (levels ≥ 1)."""
    if levels <= 1:
        return [steps]
    b = max(1, math.ceil(steps ** (1.0 / levels) - 1e-9))
    return [b] * (levels - 1) + [max(1, math.ceil(steps / b ** (levels - 1)))]


def _pad(x, total):
    """Extend a 1-D arithmetic progression (or anything with a leading axis) to `total`."""
    n = x.shape[0]
    if n == total:
        return x
    if n >= 2:
        step = x[1] - x[0]
    else:
        step = jnp.ones((), x.dtype)
    extra = x[-1] + step * jnp.arange(1, total - n + 1, dtype=x.dtype).reshape((-1,) + (1,) * (x.ndim - 1))
    return jnp.concatenate([x, extra.astype(x.dtype)])


def checkpointed_scan(body, carry0, xs, levels: int = 1, policy=None):
    """lax.scan(body, carry0, xs) with `levels` of nested jax.checkpoint (module notes);
    `policy` is the checkpoint policy of each period."""
    levels = int(levels)
    if levels <= 0:
        return jax.lax.scan(body, carry0, xs)
    if levels == 1:
        return jax.lax.scan(jax.checkpoint(body, policy=policy, prevent_cse=False), carry0, xs)
    steps = jax.tree_util.tree_leaves(xs)[0].shape[0]
    sizes = segment_sizes(steps, levels)
    total = math.prod(sizes)
    xs = jax.tree_util.tree_map(lambda x: _pad(x, total), xs)
    index = jnp.arange(total)

    def masked(c, x):
        i, x = x
        new, y = body(c, x)
        keep = i < steps                                               # padding: carry passes through
        return jax.tree_util.tree_map(lambda a, b: jnp.where(keep, a, b), new, c), y

    fn = jax.checkpoint(masked, policy=policy, prevent_cse=False)
    for _ in sizes[:-1]:                                               # one checkpointed scan per level
        fn = jax.checkpoint(lambda c, x, inner=fn: jax.lax.scan(inner, c, x), prevent_cse=False)
    # leading axes, outermost first: (sizes[-1], ..., sizes[0]) periods
    shape = tuple(reversed(sizes))
    nested = jax.tree_util.tree_map(lambda x: x.reshape(shape + x.shape[1:]), (index, xs))
    final, ys = jax.lax.scan(fn, carry0, nested)
    ys = jax.tree_util.tree_map(lambda y: y.reshape((total,) + y.shape[len(sizes):])[:steps], ys)
    return final, ys

