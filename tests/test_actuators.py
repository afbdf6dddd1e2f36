"""The actuator stage: the smooth saturation agrees with the exact one where it matters.

`saturate_smooth` (gradient tuning) must see the same plant as `saturate` (every reported
run): from the limit on they agree to ≤ 1 % of τ_max (the default gap at the limit is
0.5 %), and well inside the range the smooth clip is the identity. Checked on the box limits
(Phoenix) and on the thruster allocation (BlueROV2 Heavy: 8 thrusters, f ∈ [f_min, f_max]).
float64 (conftest), eager.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from uvms_jax.actuators import SMOOTH_WIDTH

AGREE_AT_LIMIT = 0.01        # the bound: ≤ 1 % of τ_max at the limit and above


def test_smooth_box_saturation_agrees_at_and_beyond_the_limit():
    model = U.load_preset("phoenix_smart3s")
    tau_max = np.asarray(model.actuators.tau_max)
    finite = np.isfinite(tau_max)
    lim = np.where(finite, tau_max, 1.0)
    for scale in (1.0, 1.001, 1.05, 1.5, 10.0, -1.0, -3.0):
        tau = jnp.asarray(scale * lim)
        gap = np.abs(np.asarray(U.saturate_smooth(model, tau)) - np.asarray(U.saturate(model, tau)))[finite]
        assert np.max(gap / lim[finite]) <= AGREE_AT_LIMIT
    # the gap at the limit is the documented width (not much tighter: still smooth)
    at = np.asarray(U.saturate_smooth(model, jnp.asarray(lim)))[finite]
    np.testing.assert_allclose(1.0 - at / lim[finite], SMOOTH_WIDTH, rtol=1e-6)
    # well inside the range: the identity
    inside = jnp.asarray(0.5 * lim)
    np.testing.assert_allclose(U.saturate_smooth(model, inside), inside, rtol=1e-12)
    # differentiable everywhere, slope 1/2 at the corner
    d = jax.jacfwd(lambda t: U.saturate_smooth(model, t))(jnp.asarray(lim))
    np.testing.assert_allclose(np.diag(np.asarray(d))[finite], 0.5, rtol=1e-6)


@pytest.mark.parametrize("scale", [1.0, 2.0, 20.0])
def test_smooth_thruster_saturation_agrees_beyond_the_limit(scale):
    """A vehicle wrench that drives thrusters to and past their limits: the applied wrench of
    the smooth and the exact allocation agree to ≤ 1 % of the largest wrench the thrusters
    can give along each axis (Σ |T_ij| f_max,j)."""
    model = U.load_preset("bluerov2_heavy_alpha5")
    T = np.asarray(model.actuators.allocation)
    f_max = np.maximum(np.abs(np.asarray(model.actuators.f_min)), np.asarray(model.actuators.f_max))
    reach = np.abs(T) @ f_max
    f = np.asarray(model.actuators.f_max) * np.array([1, -1, 1, 1, -1, 1, -1, 1])[: T.shape[1]]
    tau = np.concatenate([scale * (T @ f), np.zeros(model.n_joints)])
    smooth = np.asarray(U.saturate_smooth(model, jnp.asarray(tau)))[:6]
    exact = np.asarray(U.saturate(model, jnp.asarray(tau)))[:6]
    assert np.max(np.abs(smooth - exact) / reach) <= AGREE_AT_LIMIT
