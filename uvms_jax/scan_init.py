"""An initial scan carry with tangents wherever the loop's inputs have them, so that
differentiating the loop traces its body once instead of once per fixpoint iteration.

    carry0 = with_tangents(carry0, (gains, model, ...))     # the same carry (no operation)

Under differentiation, `lax.scan` finds by a fixpoint which parts of its carry have
non-zero tangents: it starts from the initial carry's tangents and linearizes the whole body
again after every iteration that promotes a part. A carry that starts as constants (zeros,
the scenario's initial state) while the body makes it depend on the gains costs one more
linearization of the body per iteration: for the tuning gradient's S2 loop that was about
10 s of its 27–33 s trace (`benchmarks/compile_cost.py --programs grad`, 10 s missions).
`with_tangents` is an identity whose JVP gives every floating leaf the tangent ẋ + 0 · Σ u̇
(u: the inputs; a tangent that did not depend on the input tangents would be known to be
zero), so the fixpoint converges at its first iteration. It adds no operation to a program
that is not differentiated, and a few at t = 0 to one that is. (vmap's fixpoint over which
parts are batched is left as it is: an exact arithmetic zero on every leaf of the carry,
which settles both fixpoints, added 0.5–0.8 s to the compile of one S2 or S3 mission and
saved nothing measurable in `uvms table`'s trace.)
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


@jax.custom_jvp
def with_tangents(tree, inputs):
    """`tree` itself; under JVP / linearization every floating leaf of `tree` has a tangent
    (its own plus 0 · Σ of the inputs' tangents) whenever a leaf of `inputs` has one."""
    del inputs
    return tree


def _is_float(x) -> bool:
    return jnp.issubdtype(x.dtype, jnp.floating)


@with_tangents.defjvp
def _jvp(primals, tangents):
    tree, _ = primals
    d_tree, d_inputs = tangents              # custom_jvp gives zeros where a tangent is symbolic
    # a tangent that does not depend on the input tangents is known to be zero (linearity):
    # each leaf gets 0 · Σ d_inputs, which does
    d = [jnp.sum(t) for t in jax.tree_util.tree_leaves(d_inputs) if _is_float(t)]
    if not d:
        return tree, d_tree
    z = 0 * sum(d[1:], d[0])
    return tree, jax.tree_util.tree_map(lambda t: t + z.astype(t.dtype) if _is_float(t) else t, d_tree)
