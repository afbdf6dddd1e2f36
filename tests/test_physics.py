"""Physical properties of the whole-body model (float64; conftest enables x64).

* M(q) symmetric positive definite.
* Passivity of the velocity-product terms: ζᵀ c(ζ) = ½ ζᵀ Ṁ ζ, and a full C(ζ) with
  C ζ = c and Ṁ − 2C skew (body-Jacobian construction, floating base included).
* Energy: never grows in damped free motion; conserved to integrator accuracy without
  dissipation (20 s, RK4 at dt 0.01 and 0.005).
* Vehicle quadratic damping and the whole-body dissipation are dissipative.
* M ζ̇ + h = τ for the ABA forward dynamics, with a current; its implicit-function
  derivatives (custom_jvp) equal automatic differentiation of the ABA, forward and reverse.
* A body drifting with the water feels no drag.
* Forward kinematics (link poses, COMs/COBs, end effector) against a NumPy chain.

Property checks run eagerly on a small trailing batch of random states: every primitive
then works on (B,)-shaped arrays and its kernel is cached across calls and presets, which
on CPU is much cheaper than compiling each whole function per preset. Only the 20 s
rollouts are compiled (one program for every dt and model variant).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as U
from conftest import slow
from uvms_jax import energy, integrators, kinematics

# --- named tolerances --------------------------------------------------------------
# Algebraic identities evaluated in float64: round-off of O(10^2..10^3) flops on values
# spanning ~5 decades (vehicle 5e4 kg m^2 vs. link 1e-1) stays far below this.
REL_IDENTITY = 1e-10
# Energy increase allowed per step, relative to the initial kinetic energy T0: RK4's own
# per-step energy error at dt = 0.01, measured in the conservative run (where T grows to
# 5 T0) as 1.8e-9 T0. In the damped run dissipation removes >= 6e-4 T0 per step, so only
# this noise could ever show up as an increase.
ENERGY_STEP_NOISE = 1e-8
# Conservative run, 20 s: max |E - E0| / T0 measured 2.3e-8 (dt 0.01) and 1.5e-9 (dt 0.005).
ENERGY_DRIFT = {0.01: 1e-7, 0.005: 1e-8}

B = 5                      # random states per check
CHUNK = 250                # steps per compiled rollout call (dt is traced: one compile for all)


PRESETS = list(U.PRESETS)          # every shipped preset: one that does not load fails here

_rollout = jax.jit(integrators.rollout, static_argnames=("steps", "method", "substeps", "record"))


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
    M = np.asarray(U.mass_matrix(U.broadcast_model(model, 1), s))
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




def test_skew_symmetry_scalar(model):
    """ζᵀ (Ṁ − 2C) ζ = 0, i.e. ζᵀ c(ζ) = ½ ζᵀ Ṁ ζ with c the velocity-product part of h."""
    rng = np.random.default_rng(1)
    s = random_states(rng, model.n_joints)
    mb = U.broadcast_model(conservative(model, gravity=False), 1)
    c = np.asarray(U.bias_forces(mb, s, still()))
    Md = np.asarray(_mdot(mb, s))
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


def _np_rodrigues(a, q):
    S = _np_skew(a)
    return np.eye(3) + np.sin(q) * S + (1.0 - np.cos(q)) * S @ S


def _np_jacobians(model, q, qd):
    """Independent NumPy body Jacobians J_i (6, 6+n) and their rates J̇_i = dJ_i/dt:

        J_0 = [I 0],  J_i = X_i J_{i-1} + S_i e_{6+i}ᵀ,  J̇_i = −(S_i q̇_i)× X_i J_{i-1} + X_i J̇_{i-1},

    X_i = [[Rᵀ, −Rᵀ S(p)], [0, Rᵀ]] (parent -> child motion), R = joint_R Rot(axis, q_i)."""
    arm, n = model.arm, model.n_joints
    nv = 6 + n
    J = np.zeros((6, nv))
    J[:, :6] = np.eye(6)
    Jd = np.zeros((6, nv))
    Js, Jds = [J], [Jd]
    for k in range(n):
        a = np.asarray(arm.axis[k])
        R = np.asarray(arm.joint_R[k]) @ _np_rodrigues(a, q[k])
        p = np.asarray(arm.joint_p[k])
        X = np.block([[R.T, -R.T @ _np_skew(p)], [np.zeros((3, 3)), R.T]])
        w = a * qd[k]
        crm = np.block([[_np_skew(w), np.zeros((3, 3))], [np.zeros((3, 3)), _np_skew(w)]])
        Jd = -crm @ X @ J + X @ Jd
        J = X @ J
        J[3:, 6 + k] += a
        Js.append(J)
        Jds.append(Jd)
    return Js, Jds


def test_skew_symmetry_matrix(model):
    """Full C(ζ) = Σ_i J_iᵀ (I_i J̇_i + C_i(v_i) J_i), C_i Fossen's skew Kirchhoff matrix of body i
    (I_i = rigid body + added mass), J_i from an independent NumPy recursion. Checks:
    kinematics.link_jacobians = J_i, Σ J_iᵀ I_i J_i = M (CRBA), C ζ = c(ζ) (RNEA) and
    Ṁ − 2C skew-symmetric as a matrix (Ṁ from the jvp of the package's mass_matrix)."""
    rng = np.random.default_rng(2)
    n = model.n_joints
    mc = conservative(model, gravity=False)
    veh, arm = model.vehicle, model.arm
    I_list = [_np_spatial_inertia(float(veh.mass), np.asarray(veh.com), np.asarray(veh.inertia))
              + np.asarray(veh.added_mass)]
    I_list += [_np_spatial_inertia(float(arm.mass[i]), np.asarray(arm.com[i]), np.asarray(arm.inertia[i]))
               + np.asarray(arm.added_mass[i]) for i in range(n)]
    s_all = random_states(rng, n)
    mb = U.broadcast_model(mc, 1)
    M_all = np.asarray(U.mass_matrix(mb, s_all))
    Md_all = np.asarray(_mdot(mb, s_all))
    c_all = np.asarray(U.bias_forces(mb, s_all, still()))
    J_pkg = [np.asarray(x) for x in kinematics.link_jacobians(mb, s_all)]
    for j in range(B):
        s = column(s_all, j)
        J, Jd = _np_jacobians(mc, s.q, s.qd)
        z = np.asarray(s.zeta)
        for Ji, Jp in zip(J, J_pkg):
            assert rel_err(Jp[..., j], Ji, scale=1.0) < REL_IDENTITY
        M_sum = sum(Ji.T @ Ii @ Ji for Ji, Ii in zip(J, I_list))
        C = sum(Ji.T @ (Ii @ Jdi + _np_kirchhoff_C(Ii, Ji @ z) @ Ji) for Ji, Jdi, Ii in zip(J, Jd, I_list))
        M, Md, c = M_all[..., j], Md_all[..., j], c_all[:, j]
        assert rel_err(M_sum, M) < REL_IDENTITY
        assert rel_err(C @ z, c) < REL_IDENTITY
        N = Md - 2.0 * C
        resid = rel_err(N + N.T, 0.0 * N, scale=np.max(np.abs(Md)) + 2 * np.max(np.abs(C)))
        print(f"skew residual (matrix) state {j}: {resid:.2e}")
        assert resid < REL_IDENTITY


def test_forward_kinematics_numpy(model):
    """link_poses, COM/COB positions and the end-effector pose against a NumPy chain
    I_T_i = I_T_{i-1} (joint_R, joint_p) Rot(axis, q_i), I_T_E = I_T_n (tool_R, tool_p)."""
    rng = np.random.default_rng(9)
    s_all = random_states(rng, model.n_joints)
    mb = U.broadcast_model(model, 1)
    R_pkg, p_pkg = kinematics.link_poses(mb, s_all)
    coms, cobs = kinematics.coms_world(mb, s_all), kinematics.cobs_world(mb, s_all)
    R_E, p_E = kinematics.end_effector_pose(mb, s_all)
    arm = model.arm
    for j in range(B):
        s = column(s_all, j)
        R = np.asarray(U.spatial.quat_to_rot(jnp.asarray(s.quat)))
        p = np.asarray(s.p)
        chain = [(R, p)]
        for k in range(model.n_joints):
            p = p + R @ np.asarray(arm.joint_p[k])
            R = R @ np.asarray(arm.joint_R[k]) @ _np_rodrigues(np.asarray(arm.axis[k]), s.q[k])
            chain.append((R, p))
        for i, (Ri, pi) in enumerate(chain):
            assert np.max(np.abs(np.asarray(R_pkg[i])[..., j] - Ri)) < REL_IDENTITY
            assert np.max(np.abs(np.asarray(p_pkg[i])[..., j] - pi)) < REL_IDENTITY * (1 + np.max(np.abs(pi)))
            com = np.asarray(model.vehicle.com if i == 0 else arm.com[i - 1])
            cob = np.asarray(model.vehicle.cob if i == 0 else arm.cob[i - 1])
            np.testing.assert_allclose(np.asarray(coms[i])[..., j], pi + Ri @ com, rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.asarray(cobs[i])[..., j], pi + Ri @ cob, rtol=0, atol=1e-12)
        if model.n_joints:
            np.testing.assert_allclose(np.asarray(R_E)[..., j], R @ np.asarray(arm.tool_R), rtol=0, atol=1e-12)
            np.testing.assert_allclose(np.asarray(p_E)[..., j], p + R @ np.asarray(arm.tool_p), rtol=0, atol=1e-12)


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
    return np.asarray(energy.kinetic_energy(mb, traj)), np.asarray(energy.potential_energy(mb, traj)), traj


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


def test_energy_conserved_without_dissipation(default_model):
    """No damping, drag or friction: E = T + V is conserved to RK4 accuracy; the drift falls
    with dt^4. The arm is heavier than the water it displaces, so the system sinks and V
    turns into T (T grows five-fold) while E stays put."""
    model = conservative(default_model)
    s0 = _initial_state(model.n_joints)
    drifts = {}
    for dt in (0.01, 0.005):
        T, V, traj = energy_history(model, s0, dt, 20.0)
        E = T + V
        drifts[dt] = np.max(np.abs(E - E[0])) / T[0]
        step = np.max(np.abs(np.diff(E))) / T[0]
        print(f"conservative, RK4 dt={dt}: max |E - E0| / T0 = {drifts[dt]:.2e}, max per-step {step:.2e}, "
              f"T: {T[0]:.1f} -> {T[-1]:.1f} J, V: {V[0]:.1f} -> {V[-1]:.1f} J, "
              f"z: {float(traj.p[2, 0]):.3f} -> {float(traj.p[2, -1]):.3f} m")
        assert drifts[dt] < ENERGY_DRIFT[dt]
        assert step < ENERGY_STEP_NOISE
        net_weight = float(model.vehicle.weight + jnp.sum(model.arm.mass) * model.gravity
                           - model.rho * model.gravity * (model.vehicle.volume + jnp.sum(model.arm.volume)))
        if net_weight > 0:                      # sinks: z grows in NED, V falls, T grows
            assert float(traj.p[2, -1]) > float(traj.p[2, 0]) and V[-1] < V[0] and T[-1] > T[0]
    # fourth order: halving dt divides the drift by ~16
    assert drifts[0.01] / drifts[0.005] > 8.0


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
    h = np.asarray(U.bias_forces(U.broadcast_model(model, 1), s, still()))
    hc = np.asarray(U.bias_forces(U.broadcast_model(conservative(model), 1), s, still()))
    z = np.asarray(s.zeta)
    P = np.sum(z * (h - hc), axis=0)
    assert np.all(P > 0), P


# --- forward dynamics and currents ---------------------------------------------------------

def random_current(rng, batch=B):
    return U.Current(velocity=jnp.asarray(rng.normal(size=(3, batch)) * 0.5),
                     acceleration=jnp.asarray(rng.normal(size=(3, batch)) * 0.1),
                     flow_forces=jnp.asarray((np.arange(batch) % 2 == 0).astype(float)))   # both models


def test_forward_dynamics_inverts_mass_matrix(model):
    """M ζ̇ + h = τ for ζ̇ = forward_dynamics(τ), with a current (and in still water)."""
    rng = np.random.default_rng(6)
    s = random_states(rng, model.n_joints)
    mb = U.broadcast_model(model, 1)
    tau = jnp.asarray(rng.normal(size=(model.nv, B)) * 200.0)
    for cur in (random_current(rng), still()):
        zd = np.asarray(U.forward_dynamics(mb, s, tau, cur))
        M = np.asarray(U.mass_matrix(mb, s))
        h = np.asarray(U.bias_forces(mb, s, cur))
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
    h_moving = np.asarray(U.bias_forces(mb, moving, cur))
    h_rest = np.asarray(U.bias_forces(mb, rest, still()))
    assert rel_err(h_moving, h_rest) < REL_IDENTITY
    # not vacuous: the same motion in still water is damped
    h_still = np.asarray(U.bias_forces(mb, moving, still()))
    assert np.max(np.abs(h_still - h_rest)) > 1e3 * REL_IDENTITY * np.max(np.abs(h_rest))


@pytest.mark.parametrize("preset", [
    pytest.param(U.DEFAULT_PRESET, marks=slow("~80 s of CI, eager (jit is slower: XLA's compile of the "
                                               "unrolled ABA's derivatives took 600 s); the same rule and code "
                                               "as the BlueROV2 case, which runs")),
    "bluerov2_heavy_alpha5"])
def test_forward_dynamics_derivatives_match_the_aba(preset):
    """The implicit-function derivatives of forward_dynamics (custom_jvp: dζ̇ = M⁻¹ (dτ −
    ∂RNEA/∂bodies · dbodies)) equal plain automatic differentiation of the ABA, in forward
    (jvp) and reverse (vjp) mode, along random directions of the state, τ and the current.
    The rule is the same code for every model: two presets (the default's 6-link arm, the
    BlueROV2's thrusters and 4-link arm; ~60-80 s of CI each, eager), not every one; the
    default's with UVMS_SLOW_TESTS=1 only."""
    from uvms_jax import dynamics
    model = U.load_preset(preset)
    rng = np.random.default_rng(11)
    s = random_states(rng, model.n_joints)
    cur = random_current(rng)
    mb = U.broadcast_model(model, 1)
    tau = jnp.asarray(rng.normal(size=(model.nv, B)) * 200.0)

    def ours(s, tau, cur):
        return U.forward_dynamics(mb, s, tau, cur)

    def plain(s, tau, cur):                       # the ABA itself, differentiated by JAX
        bodies = [dataclasses.replace(b, v=None) for b in dynamics._bodies(mb, s, cur)]
        return dynamics._aba(bodies, tau)[0]

    primals = (s, tau, cur)
    direction = jax.tree_util.tree_map(lambda x: jnp.asarray(rng.normal(size=x.shape)), primals)
    z, dz = jax.jvp(ours, primals, direction)
    z0, dz0 = jax.jvp(plain, primals, direction)
    assert rel_err(z, z0) == 0.0                  # same primal code
    assert rel_err(dz, dz0) < REL_IDENTITY
    w = jnp.asarray(rng.normal(size=z.shape))
    grads = jax.vjp(ours, *primals)[1](w)
    grads0 = jax.vjp(plain, *primals)[1](w)
    for g, g0 in zip(jax.tree_util.tree_leaves(grads), jax.tree_util.tree_leaves(grads0)):
        assert rel_err(g, g0, scale=np.max(np.abs(np.asarray(g0))) + 1e-12) < REL_IDENTITY
    # τ alone (the state held fixed: its tangents are symbolic zeros inside the rule)
    dz_tau = jax.jvp(lambda t: ours(s, t, cur), (tau,), (direction[1],))[1]
    dz_tau0 = jax.jvp(lambda t: plain(s, t, cur), (tau,), (direction[1],))[1]
    assert rel_err(dz_tau, dz_tau0) < REL_IDENTITY


# --- an accelerating current: added mass and Froude–Krylov ---------------------------------
# Closed forms at an instant where every body moves with the water (ν_r = 0, ω = 0, q̇ = 0),
# so damping, drag and every velocity product vanish and only the flow's acceleration a_c acts:
#   (m + M_A) a = (ρV + M_A) a_c + (W − B) k          (a body whose COM and COB coincide)
# float64 linear algebra on 6x6 (vehicle) or (6+n)x(6+n) systems: round-off ~1e-14.
REL_CLOSED_FORM = 1e-6


def _sphere(m, rho_V, added, gravity=0.0):
    """A vehicle-only model: a sphere of mass m, displaced mass ρV, isotropic added mass, COM
    and COB at the origin (gravity 0: no weight or buoyancy, the flow forces alone)."""
    rho = 1000.0
    spec = {"model": {"name": "sphere", "rho": rho, "gravity": gravity},
            "vehicle": {"mass": m, "inertia_com": [0.4 * m * 0.01] * 3, "volume": rho_V / rho,
                        "added_mass": [added] * 3 + [0.0] * 3}}
    return U.build_model(spec)


def _moving_with_the_water(model, rng, v_c, att=(0.4, -0.3, 1.1)):
    """State whose every body moves with a uniform current v_c: ν = [Rᵀ v_c; 0], q̇ = 0."""
    quat = U.spatial.euler_to_quat(jnp.asarray(att))
    R = np.asarray(U.spatial.quat_to_rot(quat))
    n = model.n_joints
    return U.State(p=jnp.asarray(rng.normal(size=3)), quat=quat,
                   nu=jnp.asarray(np.concatenate([R.T @ v_c, np.zeros(3)])),
                   q=jnp.asarray(rng.uniform(-1.0, 1.0, n)), qd=jnp.zeros(n)), R


@pytest.mark.parametrize("m, rho_V", [(1000.0, 1000.0), (1400.0, 1000.0), (600.0, 1000.0)])
@pytest.mark.parametrize("current_model", ["fossen", "relative"])
def test_sphere_in_an_accelerating_current(m, rho_V, current_model):
    """A sphere (M_A = ½ ρV) at rest in water at rest that starts to accelerate: under
    "fossen" (m + ½ρV) a = (ρV + ½ρV) a_c, so a neutrally buoyant one moves with the water
    (a = a_c, not a_c / 3 as with added mass alone); under "relative" nothing acts (a = 0)."""
    model = _sphere(m, rho_V, 0.5 * rho_V)
    rng = np.random.default_rng(21)
    a_c = np.array([0.3, -0.2, 0.5])
    s, R = _moving_with_the_water(model, rng, np.zeros(3))
    cur = U.Current(velocity=jnp.zeros(3), acceleration=jnp.asarray(a_c),
                    flow_forces=jnp.asarray(U.types.flow_forces_of(current_model)))
    nu_dot = np.asarray(U.forward_dynamics(model, s, jnp.zeros(6), cur))
    gain = (1.5 * rho_V) / (m + 0.5 * rho_V) if current_model == "fossen" else 0.0
    expected = np.concatenate([gain * (R.T @ a_c), np.zeros(3)])
    assert np.max(np.abs(nu_dot - expected)) <= REL_CLOSED_FORM * np.max(np.abs(a_c))


def _neutral(model, rng):
    """The model with every body neutrally buoyant (ρV = m, and W = B for the vehicle) and its
    COB at its COM; anisotropic added mass with off-diagonal coupling on the vehicle."""
    v, a = model.vehicle, model.arm
    A = rng.normal(size=(6, 6))
    M_A = np.asarray(v.added_mass) + 0.05 * float(v.mass) * (A @ A.T)
    v = dataclasses.replace(v, volume=v.mass / model.rho, weight=v.mass * model.gravity, cob=v.com,
                            added_mass=jnp.asarray(M_A))
    a = dataclasses.replace(a, volume=a.mass / model.rho, cob=a.com)
    return dataclasses.replace(model, vehicle=v, arm=a)


@pytest.mark.parametrize("name", ["phoenix_smart3s", "bluerov2_heavy_alpha5"])
def test_neutral_uvms_moves_with_an_accelerating_current(name):
    """Every body neutrally buoyant with COB = COM, tilted, moving with a uniform current that
    accelerates at a_c: the whole UVMS moves with the water, ζ̇ = [Rᵀ a_c; 0; 0] for the
    vehicle and every link (each link's Froude–Krylov and added-mass forces exactly carry
    it); under "relative" it lags (the test can fail)."""
    rng = np.random.default_rng(22)
    model = _neutral(U.load_preset(name), rng)
    v_c, a_c = np.array([0.4, -0.3, 0.2]), np.array([0.25, 0.15, -0.35])
    s, R = _moving_with_the_water(model, rng, v_c)
    expected = np.concatenate([R.T @ a_c, np.zeros(3 + model.n_joints)])
    tau = jnp.zeros(model.nv)
    for current_model in ("fossen", "relative"):
        cur = U.Current(velocity=jnp.asarray(v_c), acceleration=jnp.asarray(a_c),
                        flow_forces=jnp.asarray(U.types.flow_forces_of(current_model)))
        zeta_dot = np.asarray(U.forward_dynamics(model, s, tau, cur))
        err = np.max(np.abs(zeta_dot - expected)) / np.max(np.abs(a_c))
        if current_model == "fossen":
            assert err <= REL_CLOSED_FORM
        else:
            assert err > 0.1
