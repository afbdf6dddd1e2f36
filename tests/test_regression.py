"""Pinned closed-loop results: the proposed controller on S2 (full 50 s, default preset,
paper gains, β = 0), and batching of whole missions over gains and seeds."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import uvms_jax as u
from uvms_jax import scenarios
from uvms_jax.rollout import simulate
from sweeps.mission import build, run

# Measured on 2026-12-12 in float64 (commit of this test). The tolerance allows for
# floating-point reassociation across XLA versions and CPUs over 5000 steps; a change of
# the model, controller or integrator moves these by far more.
S2_PROPOSED_J = [1.37569672e+00, 2.12474966e+00, 2.12081414e+01, 4.76265363e-01,
                 7.28177403e-01, 3.26999286e+00, 9.82509397e-01, 2.32773166e+05]
REL_TOL = 1e-6


def test_s2_proposed_regression():
    m = build(u.load_preset(), "S2", "proposed", dtype=jnp.float64)
    J, carry, _ = run(m, record=False)
    assert not bool(carry.diverged)
    np.testing.assert_allclose(np.asarray(J), S2_PROPOSED_J, rtol=REL_TOL)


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
