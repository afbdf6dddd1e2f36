"""Physical properties of the whole-body model (float64; conftest enables x64).

* M(q) symmetric positive definite.
* Passivity of the velocity-product terms: ζᵀ c(ζ) = ½ ζᵀ Ṁ ζ, and a full C(ζ) with
  C ζ = c and Ṁ − 2C skew (body-Jacobian construction, floating base included).
* Energy: never grows in damped free motion; conserved to integrator accuracy without
  dissipation (20 s, RK4 at dt 0.01 and 0.005).
* Vehicle quadratic damping and the whole-body dissipation are dissipative.
* M ζ̇ + h = τ for the ABA forward dynamics, with a current.
* A body drifting with the water feels no drag.

Random states are evaluated in the trailing-batch layout (one compiled call per check).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from uvms_jax import energy, integrators, kinematics

# --- named tolerances --------------------------------------------------------------
# Algebraic identities evaluated in float64: round-off of O(10^2..10^3) flops on values
# spanning ~5 decades (vehicle 5e4 kg m^2 vs. link 1e-1) stays far below this.
REL_IDENTITY = 1e-10
# Energy increments allowed per step in damped free motion, relative to the energy scale
# (initial kinetic energy): RK4's own per-step energy error at dt = 0.01, measured in the
# conservative run as < 3e-11 (and at points where dissipation vanishes the true decrease
# is ~0, so only this noise can show up).
ENERGY_STEP_NOISE = 1e-9
# Conservative run, 20 s: max |E - E0| / T0 measured 2.6e-8 (dt 0.01) and 1.6e-9 (dt 0.005).
ENERGY_DRIFT = {0.01: 2e-7, 0.005: 2e-8}

B = 5                      # random states per check
CHUNK = 250                # steps per compiled rollout call (dt is traced: one compile for all)


def _loads(name):
    try:
        U.load_preset(name)
        return True
    except Exception:      # a preset whose data file is not shipped yet
        return False


PRESETS = [p for p in U.PRESETS if _loads(p)]

_M = jax.jit(U.mass_matrix)
_h = jax.jit(U.bias_forces)
_fd = jax.jit(U.forward_dynamics)
_rollout = jax.jit(integrators.rollout, static_argnames=("steps", "method", "substeps", "record"))
_T = jax.jit(energy.kinetic_energy)
_V = jax.jit(energy.potential_energy)


# --- helpers -------------------------------------------------------------------------

def conservative(model, gravity=True):
    """The model without damping, drag and friction (and, with gravity=False, without
    weight and buoyancy): what remains of h is the velocity-product (Coriolis) part."""
    v, a = model.vehicle, model.arm
    z = jnp.zeros_like
    v = dataclasses.replace(v, damping_linear=z(v.damping_linear), damping_quadratic=z(v.damping_quadratic))
    a = dataclasses.replace(a, drag_linear=z(a.drag_linear), drag_quadratic=z(a.drag_quadratic),
                            drag_quadratic_norm=z(a.drag_quadratic_norm),
                            friction_viscous=z(a.friction_viscous), friction_coulomb=z(a.friction_coulomb))
    if not gravity:
        v = dataclasses.replace(v, weight=z(v.weight))
    m = dataclasses.replace(model, vehicle=v, arm=a)
    return dataclasses.replace(m, gravity=z(m.gravity)) if not gravity else m


def random_quat(rng):
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def random_states(rng, n, batch=B, lin=0.6, ang=0.4, qd=0.8):
    """`batch` random states stacked along a trailing axis (leading-component layout)."""
    cols = [dict(p=rng.normal(size=3) * 2.0, quat=random_quat(rng),
                 nu=np.concatenate([rng.normal(size=3) * lin, rng.normal(size=3) * ang]),
                 q=rng.uniform(-np.pi, np.pi, n), qd=rng.normal(size=n) * qd) for _ in range(batch)]
    return U.State(**{k: jnp.asarray(np.stack([c[k] for c in cols], axis=-1)) for k in cols[0]})


def column(tree, j):
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[..., j], tree)


def still(batch=B):
    return U.Current(velocity=jnp.zeros((3, batch)), acceleration=jnp.zeros((3, batch)))


def rel_err(a, b, scale=None):
    a, b = np.asarray(a), np.asarray(b)
    s = np.max(np.abs(b)) if scale is None else scale
    return np.max(np.abs(a - b)) / s


@pytest.fixture(scope="module", params=PRESETS)
def model(request):
    return U.load_preset(request.param)


# --- mass matrix -----------------------------------------------------------------------

def test_mass_matrix_spd(model):
    rng = np.random.default_rng(0)
    s = random_states(rng, model.n_joints)
    M = np.asarray(_M(U.broadcast_model(model, 1), s))
    for j in range(B):
        Mj = M[..., j]
        assert rel_err(Mj, Mj.T) < 1e-14
        ev = np.linalg.eigvalsh(Mj)
        assert ev[0] > 0, ev


# --- passivity: Ṁ − 2C ------------------------------------------------------------------

def _mdot(model, s):
    """Ṁ = dM/dq · q̇ (the base pose does not enter M)."""
    def M_of_q(q):
        return U.mass_matrix(model, dataclasses.replace(s, q=q))
    return jax.jvp(M_of_q, (s.q,), (s.qd,))[1]


_mdot_j = jax.jit(_mdot)


def test_skew_symmetry_scalar(model):
    """ζᵀ (Ṁ − 2C) ζ = 0, i.e. ζᵀ c(ζ) = ½ ζᵀ Ṁ ζ with c the velocity-product part of h."""
    rng = np.random.default_rng(1)
    s = random_states(rng, model.n_joints)
    mb = U.broadcast_model(conservative(model, gravity=False), 1)
    c = np.asarray(_h(mb, s, still()))
    Md = np.asarray(_mdot_j(mb, s))
    z = np.asarray(s.zeta)
    for j in range(B):
        lhs = z[:, j] @ c[:, j]
        rhs = 0.5 * z[:, j] @ Md[..., j] @ z[:, j]
        scale = np.abs(z[:, j]) @ np.abs(c[:, j]) + 0.5 * np.abs(z[:, j]) @ np.abs(Md[..., j]) @ np.abs(z[:, j])
        resid = abs(lhs - rhs) / scale
        print(f"skew residual (scalar) state {j}: {resid:.2e}")
        assert resid < REL_IDENTITY


def _np_spatial_inertia(m, c, I_c):
    S = _np_skew(c)
    return np.block([[m * np.eye(3), -m * S], [m * S, I_c - m * S @ S]])


def _np_skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def _np_kirchhoff_C(I6, v):
    """Fossen's skew-symmetric C(v) of a 6x6 inertia: [[0, -S(a1)], [-S(a1), -S(a2)]], a = I v."""
    a = I6 @ v
    Z = np.zeros((3, 3))
    return np.block([[Z, -_np_skew(a[:3])], [-_np_skew(a[:3]), -_np_skew(a[3:])]])


def _jac_and_rate(model, s):
    """Body Jacobians J_i(q) and J̇_i = dJ_i/dq · q̇ of every body."""
    def J_of_q(q):
        return kinematics.link_jacobians(model, dataclasses.replace(s, q=q))
    return jax.jvp(J_of_q, (s.q,), (s.qd,))


_jac_and_rate_j = jax.jit(_jac_and_rate)


def test_skew_symmetry_matrix(model):
    """Full C(ζ) = Σ_i J_iᵀ (I_i J̇_i + C_i(v_i) J_i), C_i Fossen's skew Kirchhoff matrix of body i
    (I_i = rigid body + added mass). Checks: Σ J_iᵀ I_i J_i = M (CRBA), C ζ = c(ζ) (RNEA) and
    Ṁ − 2C skew-symmetric as a matrix."""
    rng = np.random.default_rng(2)
    n = model.n_joints
    mc = conservative(model, gravity=False)
    veh, arm = model.vehicle, model.arm
    I_list = [_np_spatial_inertia(float(veh.mass), np.asarray(veh.com), np.asarray(veh.inertia))
              + np.asarray(veh.added_mass)]
    I_list += [_np_spatial_inertia(float(arm.mass[i]), np.asarray(arm.com[i]), np.asarray(arm.inertia[i]))
               + np.asarray(arm.added_mass[i]) for i in range(n)]
    s_all = random_states(rng, n, batch=3)
    mb = U.broadcast_model(mc, 1)
    M_all = np.asarray(_M(mb, s_all))
    Md_all = np.asarray(_mdot_j(mb, s_all))
    c_all = np.asarray(_h(mb, s_all, still(3)))
    for j in range(3):
        s = column(s_all, j)
        s = jax.tree_util.tree_map(jnp.asarray, s)
        J, Jd = _jac_and_rate_j(mc, s)
        J, Jd = [np.asarray(x) for x in J], [np.asarray(x) for x in Jd]
        z = np.asarray(s.zeta)
        M_sum = sum(Ji.T @ Ii @ Ji for Ji, Ii in zip(J, I_list))
        C = sum(Ji.T @ (Ii @ Jdi + _np_kirchhoff_C(Ii, Ji @ z) @ Ji) for Ji, Jdi, Ii in zip(J, Jd, I_list))
        M, Md, c = M_all[..., j], Md_all[..., j], c_all[:, j]
        assert rel_err(M_sum, M) < REL_IDENTITY
        assert rel_err(C @ z, c) < REL_IDENTITY
        N = Md - 2.0 * C
        resid = rel_err(N + N.T, 0.0 * N, scale=np.max(np.abs(Md)) + 2 * np.max(np.abs(C)))
        print(f"skew residual (matrix) state {j}: {resid:.2e}")
        assert resid < REL_IDENTITY


# --- energy ------------------------------------------------------------------------------

def _initial_state(n):
    rng = np.random.default_rng(7)
    return U.State.make(p=[0.0, 0.0, 10.0], quat=U.spatial.euler_to_quat(jnp.array([0.3, -0.2, 0.5])),
                        nu=[0.5, -0.2, 0.3, 0.1, -0.15, 0.2], q=rng.uniform(-1.0, 1.0, n),
                        qd=[0.4, -0.3, 0.5, -0.6, 0.7, -0.8][:n] + [0.3] * max(0, n - 6))


def energy_history(model, state, dt, duration):
    """(T, V) at every step of a free (τ = 0, still water) RK4 run, initial state included."""
    tau = jnp.zeros(model.nv)
    chunks = int(round(duration / (dt * CHUNK)))
    trajs = [jax.tree_util.tree_map(lambda x: x[None], state)]
    x = state
    for _ in range(chunks):
        x, tr = _rollout(model, x, tau, dt, steps=CHUNK, method="rk4", substeps=1, record=True)
        trajs.append(tr)
    traj = jax.tree_util.tree_map(lambda *a: jnp.moveaxis(jnp.concatenate(a), 0, -1), *trajs)
    mb = U.broadcast_model(model, 1)
    return np.asarray(_T(mb, traj)), np.asarray(_V(mb, traj)), traj


@pytest.fixture(scope="module")
def default_model():
    return U.load_preset()


def test_energy_nonincreasing_with_damping(default_model):
    model = default_model
    s0 = _initial_state(model.n_joints)
    T, V, _ = energy_history(model, s0, 0.01, 20.0)
    E = T + V
    dE = np.diff(E) / T[0]
    print(f"damped: E0 = {E[0]:.3f} J, T0 = {T[0]:.3f} J, E(20 s) - E0 = {E[-1] - E[0]:.3f} J, "
          f"max relative step increase {dE.max():.2e}")
    assert dE.max() < ENERGY_STEP_NOISE
    assert E[-1] < E[0] - 0.5 * T[0]          # and it really dissipates


@pytest.mark.parametrize("dt", [0.01, 0.005])
def test_energy_conserved_without_dissipation(default_model, dt):
    model = conservative(default_model)
    s0 = _initial_state(model.n_joints)
    T, V, traj = energy_history(model, s0, dt, 20.0)
    E = T + V
    drift = np.max(np.abs(E - E[0])) / T[0]
    step = np.max(np.abs(np.diff(E))) / T[0]
    print(f"conservative, RK4 dt={dt}: max |E - E0| / T0 = {drift:.2e}, max per-step {step:.2e}, "
          f"T: {T[0]:.1f} -> {T[-1]:.1f} J, V: {V[0]:.1f} -> {V[-1]:.1f} J, "
          f"z: {float(traj.p[2, 0]):.3f} -> {float(traj.p[2, -1]):.3f} m")
    assert drift < ENERGY_DRIFT[dt]
    assert step < ENERGY_STEP_NOISE
    # the arm is heavier than the water it displaces: the system sinks (z grows in NED)
    net_weight = float(model.vehicle.weight + jnp.sum(model.arm.mass) * model.gravity
                       - model.rho * model.gravity * (model.vehicle.volume + jnp.sum(model.arm.volume)))
    if net_weight > 0:
        assert float(traj.p[2, -1]) > float(traj.p[2, 0])


def test_potential_energy_matches_restoring_wrench(default_model):
    """−∂V/∂(pose) along a body twist equals the power of the restoring forces: for a small
    rigid motion of the whole system with ν, the rate dV/dt = −ζᵀ g_restoring, where the
    restoring generalised force is −h at ζ = 0."""
    model = conservative(default_model)
    rng = np.random.default_rng(3)
    s = column(random_states(rng, model.n_joints, batch=1), 0)
    s = jax.tree_util.tree_map(jnp.asarray, s)
    zeta = np.asarray(s.zeta)

    def V_along(t):
        st = U.State(p=s.p + t * U.spatial.matvec(U.spatial.quat_to_rot(s.quat), s.nu[:3]),
                               quat=U.spatial.quat_normalize(s.quat + t * U.spatial.quat_rate(s.quat, s.nu[3:])),
                               nu=s.nu, q=s.q + t * s.qd, qd=s.qd)
        return energy.potential_energy(model, st)

    dV = float(jax.jvp(V_along, (0.0,), (1.0,))[1])
    s0 = dataclasses.replace(s, nu=jnp.zeros(6), qd=jnp.zeros(model.n_joints))
    h0 = np.asarray(U.bias_forces(model, s0))          # = −(restoring generalised force)
    assert abs(dV - zeta @ h0) < REL_IDENTITY * np.abs(zeta) @ np.abs(h0)


# --- dissipation -------------------------------------------------------------------------

def test_vehicle_quadratic_damping_dissipative(model):
    """νᵀ D_Q (|ν| ∘ ν) ≥ 0 for random ν, D_Q with its cross couplings (and νᵀ D_L ν ≥ 0)."""
    rng = np.random.default_rng(4)
    D_Q = np.asarray(model.vehicle.damping_quadratic)
    D_L = np.asarray(model.vehicle.damping_linear)
    nu = rng.normal(size=(20000, 6)) * rng.lognormal(0.0, 1.0, size=(20000, 6))
    P_Q = np.einsum("ki,ij,kj->k", nu, D_Q, np.abs(nu) * nu)
    P_L = np.einsum("ki,ij,kj->k", nu, D_L, nu)
    scale = np.einsum("ki,ij,kj->k", np.abs(nu), np.abs(D_Q), nu ** 2) + 1e-300
    print(f"min νᵀ D_Q(|ν|∘ν) / scale = {np.min(P_Q / scale):.3e}")
    assert np.all(P_Q >= -1e-14 * scale)
    assert np.all(P_L >= -1e-12 * np.einsum("ki,ij,kj->k", np.abs(nu), np.abs(D_L), np.abs(nu)) - 1e-300)


def test_whole_body_dissipation(model):
    """ζᵀ (h − h_conservative) ≥ 0: vehicle damping, link drag and joint friction together
    only remove power (still water)."""
    rng = np.random.default_rng(5)
    s = random_states(rng, model.n_joints)
    h = np.asarray(_h(U.broadcast_model(model, 1), s, still()))
    hc = np.asarray(_h(U.broadcast_model(conservative(model), 1), s, still()))
    z = np.asarray(s.zeta)
    P = np.sum(z * (h - hc), axis=0)
    assert np.all(P > 0), P


# --- forward dynamics and currents ---------------------------------------------------------

def random_current(rng, batch=B):
    return U.Current(velocity=jnp.asarray(rng.normal(size=(3, batch)) * 0.5),
                     acceleration=jnp.asarray(rng.normal(size=(3, batch)) * 0.1))


def test_forward_dynamics_inverts_mass_matrix(model):
    """M ζ̇ + h = τ for ζ̇ = forward_dynamics(τ), with a current (and in still water)."""
    rng = np.random.default_rng(6)
    s = random_states(rng, model.n_joints)
    mb = U.broadcast_model(model, 1)
    tau = jnp.asarray(rng.normal(size=(model.nv, B)) * 200.0)
    for cur in (random_current(rng), still()):
        zd = np.asarray(_fd(mb, s, tau, cur))
        M = np.asarray(_M(mb, s))
        h = np.asarray(_h(mb, s, cur))
        lhs = np.einsum("ijb,jb->ib", M, zd) + h
        scale = np.max(np.abs(np.einsum("ijb,jb->ib", np.abs(M), np.abs(zd)))) + np.max(np.abs(h))
        assert rel_err(lhs, np.asarray(tau), scale=scale) < REL_IDENTITY
        tau_id = np.asarray(U.inverse_dynamics(mb, s, jnp.asarray(zd), cur))
        assert rel_err(tau_id, np.asarray(tau), scale=scale) < REL_IDENTITY


def test_moving_with_the_current_feels_no_drag(model):
    """ν_1 = Rᵀ v_c, ω = 0, q̇ = 0 in a constant current: every body is at rest relative to the
    water, so h is the restoring part only (same as at rest in still water), and the forward
    dynamics are those of a body at rest."""
    rng = np.random.default_rng(8)
    s = random_states(rng, model.n_joints)
    vc = rng.normal(size=(3, B)) * 0.8
    R = np.asarray(U.spatial.quat_to_rot(s.quat))
    nu1 = np.einsum("jib,jb->ib", R, vc)                    # Rᵀ v_c
    moving = dataclasses.replace(s, nu=jnp.concatenate([jnp.asarray(nu1), jnp.zeros((3, B))]),
                                 qd=jnp.zeros_like(s.qd))
    rest = dataclasses.replace(moving, nu=jnp.zeros_like(moving.nu))
    cur = U.Current(velocity=jnp.asarray(vc), acceleration=jnp.zeros((3, B)))
    mb = U.broadcast_model(model, 1)
    h_moving = np.asarray(_h(mb, moving, cur))
    h_rest = np.asarray(_h(mb, rest, still()))
    assert rel_err(h_moving, h_rest) < REL_IDENTITY
    # not vacuous: the same motion in still water is damped
    h_still = np.asarray(_h(mb, moving, still()))
    assert np.max(np.abs(h_still - h_rest)) > 1e3 * REL_IDENTITY * np.max(np.abs(h_rest))
