"""The float32 fast path: same dynamics as float64 within named tolerances, and no float64
leaking into any output (conftest turns x64 on, so a stray float64 constant would
silently promote results)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from uvms_jax import energy, integrators, kinematics

F32 = jnp.float32
EPS32 = float(np.finfo(np.float32).eps)          # 1.2e-7

# --- named tolerances (relative to the largest entry of the float64 result) ----------------
# M and h: sums of O(10..100) float32 products per entry (CRBA/RNEA over <= 8 bodies);
# measured <= 7e-8 (M) and <= 3.3e-7 (h) over the presets: 20 eps leaves ~10x margin.
TOL_M = 20 * EPS32
TOL_H = 40 * EPS32
# ζ̇ = ABA: cond(M) reaches 4e5 (romeo_maris, bluerov2), so a generic solve could lose up
# to eps·cond ~ 5e-2 in its weakest direction; the recursive ABA factorisation stays near
# eps per body (measured <= 6e-7 of max |ζ̇|). 1e-5 leaves ~15x margin.
TOL_ZD = 1e-5
# Backward error: the float32 ζ̇ satisfies the float64 equation M ζ̇ + h = τ to this
# fraction of |h| + |τ| (measured <= 7.5e-7).
TOL_RESIDUAL = 5e-6
# Free motion over 2.5 s (250 RK4 steps of 0.01): per-step round-off ~eps of the state
# accumulates (random walk plus the dynamics' own growth); measured <= 9e-7 of the largest
# value for every state component.
TOL_TRAJ = 2e-5
# Energy (½ ζᵀ M ζ, V) relative to |E|: one quadratic form in float32.
TOL_ENERGY = 20 * EPS32
# Renormalised quaternions in float32.
QUAT_UNIT32 = 10 * EPS32

B = 5
CHUNK = 250
_rollout = jax.jit(integrators.rollout, static_argnames=("steps", "method", "substeps", "record"))

PRESETS = list(U.PRESETS)          # every shipped preset: one that does not load fails here


def random_batch(rng, n):
    """B random states and currents in the trailing-batch layout (float64)."""
    quat = rng.normal(size=(4, B))
    state = U.State(p=jnp.asarray(rng.normal(size=(3, B))), quat=jnp.asarray(quat / np.linalg.norm(quat, axis=0)),
                    nu=jnp.asarray(rng.normal(size=(6, B)) * np.array([0.6] * 3 + [0.4] * 3)[:, None]),
                    q=jnp.asarray(rng.uniform(-np.pi, np.pi, (n, B))), qd=jnp.asarray(rng.normal(size=(n, B)) * 0.8))
    cur = U.Current(velocity=jnp.asarray(rng.normal(size=(3, B)) * 0.5),
                    acceleration=jnp.asarray(rng.normal(size=(3, B)) * 0.1))
    return state, cur


def assert_f32(tree, what):
    for leaf in jax.tree_util.tree_leaves(tree):       # arrays or jax.ShapeDtypeStruct
        assert leaf.dtype == F32, f"{what}: {leaf.dtype} leaked"


def rel(a32, a64, axis=None):
    a32, a64 = np.asarray(a32, np.float64), np.asarray(a64)
    return np.max(np.abs(a32 - a64), axis=axis) / np.max(np.abs(a64), axis=axis)


@pytest.fixture(scope="module", params=PRESETS)
def pair(request):
    m64 = U.load_preset(request.param)
    m32 = U.cast(m64, F32)
    assert_f32(m32, "cast model")
    return m64, m32


def test_model_terms_agree(pair):
    m64, m32 = pair
    rng = np.random.default_rng(0)
    s64, c64 = random_batch(rng, m64.n_joints)
    s32, c32 = U.cast(s64, F32), U.cast(c64, F32)
    b64, b32 = U.broadcast_model(m64, 1), U.broadcast_model(m32, 1)
    tau64 = jnp.asarray(rng.normal(size=(m64.nv, B)) * 200.0)
    tau32 = tau64.astype(F32)

    M32, M64 = U.mass_matrix(b32, s32), U.mass_matrix(b64, s64)
    h32, h64 = U.bias_forces(b32, s32, c32), U.bias_forces(b64, s64, c64)
    zd32, zd64 = U.forward_dynamics(b32, s32, tau32, c32), U.forward_dynamics(b64, s64, tau64, c64)
    id32 = U.inverse_dynamics(b32, s32, zd32, c32)
    assert_f32((M32, h32, zd32, id32), "dynamics")

    assert np.all(rel(M32, M64, axis=(0, 1)) < TOL_M)
    assert np.all(rel(h32, h64, axis=0) < TOL_H)
    assert np.all(rel(zd32, zd64, axis=0) < TOL_ZD)
    M, h, tau = np.asarray(M64), np.asarray(h64), np.asarray(tau64)
    resid = np.einsum("ijb,jb->ib", M, np.asarray(zd32, np.float64)) + h - tau
    assert np.all(np.max(np.abs(resid), axis=0) / (np.max(np.abs(h), axis=0) + np.max(np.abs(tau), axis=0))
                  < TOL_RESIDUAL)

    E32, E64 = energy.total_energy(b32, s32), energy.total_energy(b64, s64)
    R32, p32 = kinematics.end_effector_pose(b32, s32)
    R64, p64 = kinematics.end_effector_pose(b64, s64)
    assert_f32((E32, energy.kinetic_energy(b32, s32), R32, p32), "energy/kinematics")
    E_scale = np.abs(np.asarray(energy.kinetic_energy(b64, s64))) + np.abs(np.asarray(energy.potential_energy(b64, s64)))
    assert np.all(np.abs(np.asarray(E32, np.float64) - np.asarray(E64)) < TOL_ENERGY * E_scale)
    assert rel(R32, R64) < 10 * EPS32 and rel(p32, p64) < 10 * EPS32


def _initial(model, dtype):
    n = model.n_joints
    rng = np.random.default_rng(7)
    return U.State.make(p=[0.0, 0.0, 10.0], quat=np.asarray(U.spatial.euler_to_quat(jnp.array([0.3, -0.2, 0.5]))),
                        nu=[0.5, -0.2, 0.3, 0.1, -0.15, 0.2], q=rng.uniform(-1.0, 1.0, n),
                        qd=rng.normal(size=n) * 0.6, dtype=dtype)


def test_rollout_agrees_and_stays_float32():
    """2.5 s of free motion (RK4, dt 0.01) in float32 against float64 (currents are covered
    term by term above; still water here shares the float64 program with the other files)."""
    m64 = U.load_preset()
    m32 = U.cast(m64, F32)
    s64, s32 = _initial(m64, jnp.float64), _initial(m64, F32)
    x32, tr32 = _rollout(m32, s32, jnp.zeros(m64.nv, F32), 0.01, steps=CHUNK, method="rk4", substeps=1, record=True)
    x64, tr64 = _rollout(m64, s64, jnp.zeros(m64.nv), 0.01, steps=CHUNK, method="rk4", substeps=1, record=True)
    assert_f32((x32, tr32), "rollout")
    for name in ("p", "quat", "nu", "q", "qd"):
        e = rel(getattr(tr32, name), getattr(tr64, name))
        print(f"float32 vs float64 over 2.5 s, {name}: max error / max value = {e:.1e}")
        assert e < TOL_TRAJ, name
    assert np.max(np.abs(np.linalg.norm(np.asarray(tr32.quat, np.float64), axis=1) - 1.0)) < QUAT_UNIT32


@pytest.mark.parametrize("method", integrators.METHODS)
def test_step_stays_float32(method):
    """Every integrator keeps every state leaf float32 over a control period with sub-steps and
    a current (checked on the traced program: jax.eval_shape, no compile)."""
    m32 = U.cast(U.load_preset(), F32)
    s32 = _initial(m32, F32)
    cur32 = U.cast(U.Current.still(), F32)
    out = jax.eval_shape(lambda m, s, c: integrators.step(m, s, jnp.zeros(m.nv, F32), 0.01, c, method=method,
                                                          substeps=2), m32, s32, cur32)
    assert_f32(out, f"{method} step")
    out = jax.eval_shape(lambda m, s: energy.total_energy(m, s), m32, s32)
    assert_f32(out, "energy")
