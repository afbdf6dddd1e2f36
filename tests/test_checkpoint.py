"""Nested checkpointing: the same values, outputs and gradients at every level."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uvms_jax.checkpoint import checkpointed_scan, segment_sizes


@pytest.mark.parametrize("steps, levels", [(37, 2), (37, 3), (100, 2), (5000, 3), (1, 3), (8, 4)])
def test_segment_sizes_cover_the_horizon(steps, levels):
    s = segment_sizes(steps, levels)
    assert len(s) == levels and np.prod(s) >= steps
    assert np.prod(s) - steps < np.prod(s[:-1])          # less than one outermost segment of padding


def _loss(theta, steps, levels):
    """A damped, driven oscillator with a running cost: carry (x, v, J), ys = x."""
    def body(c, xs):
        k, t = xs
        x, v, J = c
        a = -theta[0] * x - theta[1] * v + jnp.sin(t)
        x, v = x + 0.05 * v, v + 0.05 * a
        return (x, v, J + 0.05 * x ** 2 + 0.0 * k), x
    xs = (jnp.arange(steps, dtype=jnp.int32), jnp.arange(steps, dtype=theta.dtype) * 0.05)
    (x, v, J), ys = checkpointed_scan(body, (theta[2], 0.0 * theta[2], 0.0 * theta[2]), xs, levels)
    return J + jnp.sum(ys) * 1e-3, ys


@pytest.mark.parametrize("steps", [37, 64])
def test_levels_agree_in_value_outputs_and_gradient(steps):
    theta = jnp.asarray([2.0, 0.3, 1.0], jnp.float32)
    ref_L, ref_ys = _loss(theta, steps, 0)
    ref_g = jax.grad(lambda th: _loss(th, steps, 0)[0])(theta)
    assert ref_ys.shape == (steps,)
    for levels in (1, 2, 3, 4):
        L, ys = jax.jit(_loss, static_argnums=(1, 2))(theta, steps, levels)
        g = jax.jit(jax.grad(lambda th: _loss(th, steps, levels)[0]))(theta)
        np.testing.assert_allclose(float(L), float(ref_L), rtol=1e-6)
        np.testing.assert_allclose(np.asarray(ys), np.asarray(ref_ys), rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(np.asarray(g), np.asarray(ref_g), rtol=1e-5)
