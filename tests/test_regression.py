"""Pinned closed-loop results: the proposed controller on S2 (full 50 s, default preset,
paper gains, β = 0), and batching of whole missions over gains and seeds."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from uvms_jax import scenarios
from uvms_jax.rollout import simulate
from sweeps.engine.mission import run
from sweeps.config.job import build

# Measured on 2026-12-15 in float64 (commit of this change), one pin per current model. The
# tolerance allows for floating-point reassociation across XLA versions and CPUs over 5000
# steps; a change of the model, controller or integrator moves these by far more.
# Re-pinned from the values of 2026-12-12 ([1.3757, 2.1247, 21.208, 0.47627, 0.72818, 3.2700,
# 0.98251, 2.3277e5]) because the physics changed: (1) the Froude–Krylov force ρV v̇_c of the
# accelerating S2 current now acts on every body (up to ~1.7 kN in heave on the Phoenix),
# (2) the current is evaluated at each Heun stage's time instead of held over the period,
# (3) the current model is now explicit: "fossen" has both flow-acceleration forces (added
# mass and Froude–Krylov), "relative" neither (the old code had the added-mass one only,
# which is why neither pin equals the old values).
S2_PROPOSED_J = {
    "fossen": [2.878860470e+00, 2.625688424e+00, 3.698244472e+01, 4.582520076e-01,
               7.989224819e-01, 3.267868187e+00, 1.609856268e+00, 2.540428122e+05],
    "relative": [1.182648955e+00, 2.059069455e+00, 1.816975345e+00, 4.624034058e-01,
                 5.231401588e-01, 3.267637582e+00, 1.915475342e-01, 1.164336727e+05],
}
REL_TOL = 1e-6


@pytest.mark.parametrize("current_model", ["fossen", "relative"])
def test_s2_proposed_regression(current_model):
    m = build(u.load_preset(), "S2", "proposed", dtype=jnp.float64, current_model=current_model)
    J, carry, _ = run(m, record=False)
    assert not bool(carry.diverged)
    np.testing.assert_allclose(np.asarray(J), S2_PROPOSED_J[current_model], rtol=REL_TOL)


def test_vmap_over_gains_and_seeds_equals_single_runs():
    m = build(u.load_preset(), "S2", "proposed", duration=0.5, dtype=jnp.float64)
    spec = scenarios.DisturbanceSpec(noise_pos=0.01, current_scale=0.2)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    dists = jax.vmap(lambda k: scenarios.draw(m.scenario, k, spec))(keys)
    ks = jnp.asarray([1500.0, 2500.0])
    gains = jax.vmap(lambda k: dataclasses.replace(m.gains, vehicle=dataclasses.replace(
        m.gains.vehicle, K_s=k * jnp.ones(6))))(ks)

    def one(g, d):
        return simulate(m.model, m.controller, g, m.nominal, m.scenario, d, q0=m.q0)[0]
    batched = jax.jit(jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None)))(gains, dists)
    single = jax.jit(one)
    for i in range(2):
        for j in range(2):
            g = jax.tree_util.tree_map(lambda x: x[i], gains)
            d = jax.tree_util.tree_map(lambda x: x[j], dists)
            np.testing.assert_allclose(np.asarray(batched[i, j]), np.asarray(single(g, d)), rtol=1e-10, atol=1e-12)
    # seeds and gains really change the result
    assert not np.allclose(batched[0, 0], batched[0, 1]) and not np.allclose(batched[0, 0], batched[1, 0])
