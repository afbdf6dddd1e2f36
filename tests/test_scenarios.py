"""Scenarios as data (registry, overrides, references, currents) and the seeded disturbance
model (float64; conftest enables x64)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from uvms_jax import scenarios as S
from uvms_jax import spatial as sp

# Analytic derivatives vs forward-mode AD of the same float64 expressions: both are exact
# up to round-off of a few dozen flops on O(1..10) values.
REL_AD = 1e-12
# Sample statistics of N = 20000 Gaussian draws: 5 standard errors of a variance / mean.
N_MC = 20000
MC_TOL = 5.0 * math.sqrt(2.0 / N_MC)

Q0 = jnp.array([0.0, -math.pi / 4, 0.0, 0.0, 0.0, 0.0])


# --- registry --------------------------------------------------------------------------

def test_registry_defaults():
    s1, s2, s3 = S.make("S1"), S.make("S2"), S.make("S3")
    assert (s1.name, s1.kind, s1.dt, s1.duration, s1.steps) == ("S1", "vehicle", 0.01, 50.0, 5000)
    np.testing.assert_array_equal(s1.p_offset, [1.0, 1.0, 1.0])
    np.testing.assert_array_equal(s1.p0, [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(s1.cur_amp, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(s1.q_amp, [0, 2 * math.pi / 3, math.pi, 0, 0, 0])
    np.testing.assert_allclose(s1.q_freq, [0, 0.1, 0.2, 0, 0, 0])
    assert float(s2.hold_time) == 25.0 and float(s1.hold_time) == math.inf
    np.testing.assert_allclose(s2.p_amp, [1.0, 1.5, 2.0])
    np.testing.assert_allclose(s2.p_freq, [0.03, 0.02, 0.01])
    np.testing.assert_allclose(s2.att_offset, [0.0, 0.0, math.pi / 9])
    np.testing.assert_allclose(s2.cur_amp, [0.3, 0.1, 0.5])
    np.testing.assert_allclose(s2.cur_phase, [1.0, 3.0, 5.0])
    assert s3.kind == "tip"
    np.testing.assert_allclose(s3.tip_offset, [0, 0, 0.5])
    np.testing.assert_allclose(s3.tip_amp, [1.0, 1.5, 0.5])
    np.testing.assert_allclose(s3.tip_freq, [0.025, 0.02, 0.033])
    np.testing.assert_array_equal(s3.q_amp, np.zeros(6))        # joints held until IK exists
    np.testing.assert_array_equal(s3.cur_amp, s2.cur_amp)
    assert s1.p0.dtype == jnp.float64


def test_overrides():
    s = S.make("s2", hold_time=30.0, p_amp=[2.0, 2.0, 2.0], cur_freq=0.2, duration=10.0, dt=0.005)
    assert s.name == "S2" and s.steps == 2000 and s.dt == 0.005
    assert float(s.hold_time) == 30.0
    np.testing.assert_array_equal(s.p_amp, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(s.cur_freq, [0.2, 0.2, 0.2])          # scalar broadcast
    np.testing.assert_allclose(s.p_freq, [0.03, 0.02, 0.01])            # untouched
    assert S.make("S1", dtype=jnp.float32).p_offset.dtype == jnp.float32


@pytest.mark.parametrize("call, word", [
    (lambda: S.make("S4"), "S4"),
    (lambda: S.make("S2", amplitude=1.0), "amplitude"),
    (lambda: S.make("S2", p_amp=[1.0, 2.0]), "p_amp"),
    (lambda: S.make("S1", kind="joint"), "joint"),
    (lambda: S.make("S1", dt=0.0), "dt"),
])
def test_bad_names(call, word):
    with pytest.raises(ValueError) as e:
        call()
    msg = str(e.value)
    assert word in msg and "\n" not in msg


def test_scenario_is_a_pytree():
    """Every number is a leaf: jit traces once across values, vmap over a leaf works."""
    traces = []

    @jax.jit
    def f(scn):
        traces.append(1)
        return S.reference(scn, 10.0, Q0).p

    a = f(S.make("S2"))
    b = f(S.make("S2", p_amp=[3.0, 3.0, 3.0]))
    assert len(traces) == 1 and not np.allclose(a, b)
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), S.make("S2"), S.make("S2", p_amp=[3.0, 3.0, 3.0]))
    np.testing.assert_allclose(jax.vmap(f)(stacked), np.stack([a, b]), rtol=1e-14)


# --- references ---------------------------------------------------------------------

def test_s2_reference_values_and_hold():
    scn = S.make("S2")
    for t in (0.0, 3.7, 25.0):
        ref = S.reference(scn, t, Q0)
        w = 2 * np.pi * np.array([0.03, 0.02, 0.01])
        np.testing.assert_allclose(ref.p, np.array([1.0, 1.5, 2.0]) * np.sin(w * t), rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(ref.p_dot, np.array([1.0, 1.5, 2.0]) * w * np.cos(w * t), rtol=1e-14)
        np.testing.assert_allclose(ref.quat, [np.cos(np.pi / 18), 0, 0, np.sin(np.pi / 18)], atol=1e-15)
        R = np.asarray(sp.quat_to_rot(ref.quat))
        np.testing.assert_allclose(ref.nu[:3], R.T @ np.asarray(ref.p_dot), rtol=1e-13)   # ν_d = R_dᵀ ṗ_d
        np.testing.assert_allclose(ref.nu[3:], 0.0)
    late, at25 = S.reference(scn, 40.0, Q0), S.reference(scn, 25.0, Q0)
    np.testing.assert_array_equal(late.p, at25.p)
    np.testing.assert_array_equal(late.p_dot, np.zeros(3))
    np.testing.assert_array_equal(late.nu, np.zeros(6))
    np.testing.assert_array_equal(late.nu_dot, np.zeros(6))
    # joints keep moving after the hold (q_hold = inf), centred on q0
    np.testing.assert_allclose(late.q, Q0 + np.array([0, 2 * np.pi / 3, np.pi, 0, 0, 0])
                               * np.sin(2 * np.pi * np.array([0, 0.1, 0.2, 0, 0, 0]) * 40.0), atol=1e-14)
    np.testing.assert_array_equal(S.reference(S.make("S1"), 7.0, Q0).p, [1.0, 1.0, 1.0])


def test_reference_derivatives_are_exact():
    """ṗ, ν̇, q̇, q̈ equal the forward-mode time derivatives; ω_d is the body rate of q_d(t)."""
    scn = S.make("S2", att_amp=[0.3, 0.2, 0.5], att_freq=[0.05, 0.07, 0.04], att_phase=[0.1, 0.2, 0.3],
                 p_phase=[0.4, 0.5, 0.6])
    for t in (1.3, 17.0):
        ref = S.reference(scn, t, Q0)
        f = lambda t: S.reference(scn, t, Q0)
        _, d = jax.jvp(f, (jnp.asarray(t),), (jnp.asarray(1.0),))
        np.testing.assert_allclose(ref.p_dot, d.p, rtol=REL_AD)
        np.testing.assert_allclose(ref.nu_dot, d.nu, rtol=REL_AD, atol=1e-15)
        np.testing.assert_allclose(ref.qd, d.q, rtol=REL_AD, atol=1e-15)
        np.testing.assert_allclose(ref.qdd, d.qd, rtol=REL_AD, atol=1e-15)
        np.testing.assert_allclose(sp.quat_rate(ref.quat, ref.nu[3:]), d.quat, rtol=1e-11, atol=1e-15)


def test_joint_arrays_fit_the_arm():
    scn = S.make("S1")
    assert S.reference(scn, 1.0, jnp.zeros(0)).q.shape == (0,)
    r3 = S.reference(scn, 1.0, jnp.zeros(3))
    np.testing.assert_allclose(r3.q, [0, 2 * np.pi / 3 * np.sin(0.2 * np.pi), np.pi * np.sin(0.4 * np.pi)])
    r8 = S.reference(scn, 1.0, jnp.zeros(8))
    assert r8.q.shape == (8,) and float(jnp.abs(r8.q[6:]).max()) == 0.0
    x0 = S.initial_state(S.make("S1", dq0=0.1), jnp.zeros(8))
    np.testing.assert_allclose(x0.q, np.r_[np.full(6, 0.1), 0, 0])


def test_currents():
    scn = S.make("S2")
    for t in (0.0, 12.3):
        c = S.current(scn, t)
        arg = 2 * np.pi * 0.1 * t + np.array([1.0, 3.0, 5.0])
        np.testing.assert_allclose(c.velocity, np.array([0.3, 0.1, 0.5]) * np.sin(arg), rtol=1e-14)
        np.testing.assert_allclose(c.acceleration, np.array([0.3, 0.1, 0.5]) * 0.2 * np.pi * np.cos(arg),
                                   rtol=1e-13)
    c1 = S.current(S.make("S1"), 5.0)
    np.testing.assert_array_equal(c1.velocity, np.zeros(3))
    np.testing.assert_array_equal(c1.acceleration, np.zeros(3))


def test_tip_reference():
    scn = S.make("S3")
    t = 4.0
    f = np.array([0, 0, 0.5]) + np.array([1.0, 1.5, 0.5]) * np.sin(2 * np.pi * np.array([0.025, 0.02, 0.033]) * t)
    np.testing.assert_allclose(S.tip_reference(scn, t).p, f, rtol=1e-14)
    p_tip0 = jnp.array([2.0, 0.1, 1.2])
    np.testing.assert_allclose(S.tip_reference(scn, 0.0, p_tip0).p, p_tip0, rtol=1e-15)          # anchored
    np.testing.assert_allclose(S.tip_reference(scn, t, p_tip0).p, f + np.asarray(p_tip0) - [0, 0, 0.5], rtol=1e-14)
    np.testing.assert_allclose(S.tip_reference(S.make("S3", tip_relative=0.0), t, p_tip0).p, f, rtol=1e-14)
    _, d = jax.jvp(lambda t: S.tip_reference(scn, t), (jnp.asarray(t),), (jnp.asarray(1.0),))
    r = S.tip_reference(scn, t)
    np.testing.assert_allclose(r.p_dot, d.p, rtol=REL_AD)
    np.testing.assert_allclose(r.p_ddot, d.p_dot, rtol=REL_AD)


# --- disturbances -------------------------------------------------------------------------

def _bitwise_equal(a, b):
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    return len(la) == len(lb) and all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(la, lb))


@pytest.mark.parametrize("name", ["S1", "S2", "S3"])
def test_default_disturbance_is_the_deterministic_case(name):
    scn = S.make(name, p0=[0.1, -0.2, 0.3], att0=[0.01, 0.02, 0.3])
    dist = S.draw(scn, jax.random.PRNGKey(7))
    assert float(dist.current_scale) == 1.0
    for t in (0.0, 2.5, 31.0):
        assert _bitwise_equal(S.current(scn, t, dist, dist.gm_x0), S.current(scn, t))
    x0 = S.initial_state(scn, Q0, dist)
    assert _bitwise_equal(x0, S.initial_state(scn, Q0))
    assert _bitwise_equal(S.measure(x0, dist, jax.random.PRNGKey(3)), x0)
    gm = S.gm_step(dist, dist.gm_x0, jax.random.PRNGKey(4), 0.01)
    assert _bitwise_equal(gm, jnp.zeros(3))


SPEC = S.DisturbanceSpec(current_scale=0.2, current_phase=0.5, gm_sigma=[0.05, 0.05, 0.02], gm_tau=20.0,
                         noise_pos=0.01, noise_att=0.002, noise_lin_vel=0.01, noise_ang_vel=0.001,
                         noise_q=0.001, noise_qd=0.001, init_pos=0.2, init_att=0.05)


def test_draws_are_seeded():
    scn = S.make("S2")
    a, b = S.draw(scn, jax.random.PRNGKey(1), SPEC), S.draw(scn, jax.random.PRNGKey(1), SPEC)
    c = S.draw(scn, jax.random.PRNGKey(2), SPEC)
    assert _bitwise_equal(a, b)
    for f in ("current_scale", "current_phase", "gm_x0", "init_dp", "init_datt", "key"):
        assert not np.array_equal(getattr(a, f), getattr(c, f)), f
    np.testing.assert_array_equal(a.noise_nu, [0.01] * 3 + [0.001] * 3)
    x = S.initial_state(scn, Q0)
    m1, m2 = S.measure(x, a, jax.random.PRNGKey(5)), S.measure(x, a, jax.random.PRNGKey(6))
    assert not np.array_equal(m1.p, m2.p) and not np.array_equal(m1.quat, x.quat)
    np.testing.assert_allclose(float(jnp.linalg.norm(m1.quat)), 1.0, rtol=1e-14)
    assert not np.array_equal(S.current(scn, 3.0, a, a.gm_x0).velocity, S.current(scn, 3.0).velocity)


def test_gauss_markov_statistics():
    """Exact discretisation: a stationary state stays stationary (variance σ²) and the lag-1
    correlation is exp(−dt/τ), here with a large dt so it is far from 1."""
    scn = S.make("S2")
    dt = 5.0
    keys = jax.random.split(jax.random.PRNGKey(0), N_MC)
    dists = jax.vmap(lambda k: S.draw(scn, k, SPEC))(keys)
    x1 = jax.vmap(lambda d, k: S.gm_step(d, d.gm_x0, k, dt))(dists, jax.random.split(keys[0], N_MC))
    x0 = np.asarray(dists.gm_x0)
    sigma = np.array([0.05, 0.05, 0.02])
    np.testing.assert_allclose(np.var(np.asarray(x1), axis=0) / sigma ** 2, 1.0, atol=MC_TOL)
    corr = np.mean(x0 * np.asarray(x1), axis=0) / sigma ** 2
    np.testing.assert_allclose(corr, np.exp(-dt / 20.0), atol=MC_TOL)
    # a random constant current with tau = inf
    d_inf = S.draw(scn, jax.random.PRNGKey(3), S.DisturbanceSpec(gm_sigma=0.1, gm_tau=math.inf))
    np.testing.assert_array_equal(S.gm_step(d_inf, d_inf.gm_x0, jax.random.PRNGKey(1), 0.01), d_inf.gm_x0)
