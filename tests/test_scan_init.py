"""`uvms_jax.scan_init.with_tangents`: the same values, and a scan linearized once."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uvms_jax.scan_init import with_tangents


def test_values_are_untouched_bit_for_bit():
    tree = {"x": jnp.array([-0.0, 0.0, 1.5, -jnp.inf, jnp.nan]), "k": jnp.arange(3), "b": jnp.array([True, False])}
    for f in (with_tangents, jax.jit(with_tangents)):
        out = f(tree, (jnp.array([1.0, jnp.nan]), jnp.arange(2)))
        np.testing.assert_array_equal(np.asarray(out["x"]).view(np.uint32), np.asarray(tree["x"]).view(np.uint32))
        assert out["k"].dtype == tree["k"].dtype and np.array_equal(out["k"], tree["k"])
        assert np.array_equal(out["b"], tree["b"])


def _chain(theta, seed):
    """d after 5 periods of a ← sin(a) + θ, b ← b + a, d ← d + b from zeros: a carry whose
    parts get a tangent one per fixpoint iteration."""
    c0 = (jnp.zeros(()), jnp.zeros(()), jnp.zeros(()), jnp.zeros((), jnp.int32))
    if seed:
        c0 = with_tangents(c0, theta)

    def body(c, _):
        a, b, d, k = c
        return (jnp.sin(a) + theta, b + a, d + b, k + 1), None
    (_, _, d, _), _ = jax.lax.scan(body, c0, jnp.arange(5.0))
    return d


def test_linearize_traces_the_body_once_and_the_gradient_is_the_same():
    """scan linearizes its body once (four times from constant zeros; counted with a JAX
    internal, skipped where it moved); the value, gradient and Jacobian of a vmapped run
    are unchanged."""
    ad = pytest.importorskip("jax._src.interpreters.ad")
    if not hasattr(ad, "linearize_jaxpr"):
        pytest.skip("this JAX has no ad.linearize_jaxpr")
    counts, grads = [], []
    for seed in (False, True):
        orig, n = ad.linearize_jaxpr, [0]

        def counted(jaxpr, *a, _orig=orig, **k):
            n[0] += any(e.primitive.name == "sin" for e in jaxpr.jaxpr.eqns)      # the scan body
            return _orig(jaxpr, *a, **k)
        ad.linearize_jaxpr = counted
        try:
            grads.append(jax.value_and_grad(_chain)(jnp.float32(0.3), seed))
        finally:
            ad.linearize_jaxpr = orig
        counts.append(n[0])
    assert counts[1] == 1 < counts[0]
    np.testing.assert_array_equal(grads[0], grads[1])
    th = jnp.linspace(0.1, 0.5, 3)
    np.testing.assert_array_equal(jax.vmap(jax.grad(_chain), (0, None))(th, True),
                                  jax.vmap(jax.grad(_chain), (0, None))(th, False))
