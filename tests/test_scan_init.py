"""`uvms_jax.scan_init.depends_on`: the same values, and scan fixpoints that converge at once."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.custom_batching import custom_vmap

from uvms_jax.scan_init import depends_on


def test_values_are_untouched_bit_for_bit():
    tree = {"x": jnp.array([-0.0, 0.0, 1.5, -jnp.inf, jnp.nan]), "k": jnp.arange(3), "b": jnp.array([True, False]),
            "key": jax.random.key(0), "c": 2.0}
    for inputs in ((jnp.array([1.0, -2.0]),), (jnp.array([jnp.inf, jnp.nan]),), ()):
        out = depends_on(tree, inputs)
        x = np.asarray(out["x"])
        np.testing.assert_array_equal(x.view(np.uint32), np.asarray(tree["x"]).view(np.uint32))   # −0 and NaN too
        assert out["k"].dtype == tree["k"].dtype and np.array_equal(out["k"], tree["k"])
        assert np.array_equal(out["b"], tree["b"]) and out["c"] == 2.0
        assert out["key"] is tree["key"]


def _chain(theta, ds, seed, g=jnp.sin):
    """d after 5 periods of a ← g(a) + θ + ds, b ← b + a, d ← d + b from zeros: a carry whose
    parts become batched / differentiable one per fixpoint iteration."""
    c0 = (jnp.zeros(()), jnp.zeros(()), jnp.zeros(()))
    if seed:
        c0 = depends_on(c0, (theta, ds))

    def body(c, _):
        a, b, d = c
        return (g(a) + theta + ds, b + a, d + b), None
    (_, _, d), _ = jax.lax.scan(body, c0, jnp.arange(5.0))
    return d


def test_vmap_traces_the_body_once():
    """vmap's fixpoint over the carry: a custom_vmap rule in the body runs once per batching
    of the body (three times from constant zeros, once with depends_on)."""
    calls = []

    @custom_vmap
    def g(x):
        return jnp.cos(x)

    @g.def_vmap
    def _rule(axis_size, in_batched, x):
        calls.append(1)
        return jnp.cos(x), in_batched[0]

    ds = jnp.arange(3.0)
    counts, values = [], []
    for seed in (False, True):
        calls.clear()
        values.append(jax.vmap(_chain, in_axes=(None, 0, None, None))(0.3, ds, seed, g))
        counts.append(len(calls))
    assert counts[1] == 1 < counts[0]
    np.testing.assert_array_equal(values[0], values[1])


def test_linearize_traces_the_body_once_and_the_gradient_is_the_same():
    """The tangent fixpoint: scan linearizes its body once (four times from constant zeros;
    counted with a JAX internal, skipped where it moved), and the gradient is unchanged."""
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
            grads.append(jax.grad(_chain)(0.3, jnp.float32(0.1), seed))
        finally:
            ad.linearize_jaxpr = orig
        counts.append(n[0])
    assert counts[1] == 1 < counts[0]
    np.testing.assert_array_equal(grads[0], grads[1])
