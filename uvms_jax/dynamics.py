"""Floating-base serial-chain dynamics of the UVMS (Featherstone's spatial algebra).

Equation of motion, generalised velocity ζ = [ν; q̇] (6 + n):

    M(q) ζ̇ + h(q, ζ, η, current) = τ

Each body (index 0 = vehicle, i = 1..n links) carries its rigid-body inertia and
its added mass (both 6x6 about the body origin); the bias force of a body is

    p_i = v_i ×* (I_RB v_i) + v_r ×* (M_A v_r) − M_A a_flow − f_restoring − f_drag

(Kirchhoff form for added mass, drag and added mass on the relative twist v_r).
Algorithms: RNEA (inverse dynamics, bias forces), CRBA (mass matrix) and the
articulated-body algorithm ABA (forward dynamics, O(n), no global solve). All
functions follow the leading-component layout of `spatial` and work with or
without trailing batch axes.

Derivatives of the forward dynamics (a `jax.custom_jvp`) come from the implicit-function
theorem on RNEA(bodies, ζ̇) = τ instead of differentiating the ABA:

    dζ̇ = M⁻¹ (dτ − ∂RNEA/∂bodies · dbodies)      (ζ̇ held at its value)

M⁻¹ is applied by the ABA's own force passes, reusing its articulated inertias. The
tangent map then holds RNEA's 6-vector algebra instead of the ABA's 6x6 inertia
updates, so its transpose (reverse mode) costs much less; values are unchanged.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from jax.custom_derivatives import SymbolicZero

from . import hydro
from . import spatial as sp
from .types import Current, Model, State


@jax.tree_util.register_dataclass
@dataclass
class _Body:
    """Per-body kinematics and inertia of one evaluation (a pytree: `_forward` differentiates
    through it; absent entries are None)."""
    R: object        # (3, 3) parent -> this frame rotation (vehicle: inertial -> body)
    p: object        # (3,) this origin in parent coordinates (vehicle: unused)
    v: object        # (6,) twist in body coordinates
    c: object        # (6,) velocity-product acceleration v ×_m (S q̇) (zero for the vehicle)
    S: object        # (6,) joint motion subspace [0; axis]; None means e_6 (revolute z)
    I: object        # (6, 6) total inertia I_RB + M_A
    bias: object     # (6,) p_i
    tau_f: object    # () joint friction torque (links only)


def _S_dot(S, f):
    """Sᵀ f for a motion subspace S (None = e_6)."""
    return f[5] if S is None else sp.dot(S, f)


def _S_times(S, x, like):
    """S x for a scalar x (*b) -> (6, *b) (None = e_6)."""
    if S is None:
        return jnp.concatenate([jnp.zeros_like(like[:5]), (x * jnp.ones_like(like[0]))[None]])
    return S * x[None]


def _I_S(I, S):
    """I S for a 6x6 inertia (None = e_6: the last column)."""
    return I[:, 5] if S is None else sp.matvec(I, S)


def _barrier(x):
    """Materialise x here. XLA otherwise re-fuses (and recomputes) cheap producers into every
    consumer; fencing each body's results cut forward-dynamics time by ~30 % on CPU."""
    return jax.lax.optimization_barrier(x)


def _body_bias(I_RB, M_A, v, vc, ac, wrench_ext, wet):
    """p = v ×* (I_RB v) + [v_r ×* (M_A v_r) − M_A a_flow] − f_ext."""
    bias = sp.force_cross(v, sp.matvec(I_RB, v)) - wrench_ext
    if wet:
        lin, ang = sp.halves(v)
        v_r = jnp.concatenate([lin - vc, ang])
        # body-frame rate of the flow twist [R^T v_c; 0]:  −ω × (R^T v_c) + R^T v̇_c
        a_flow = jnp.concatenate([-sp.cross(ang, vc) + ac, jnp.zeros_like(vc)])
        bias = bias + hydro.added_mass_force(M_A, v_r, a_flow)
    return bias


def _bodies(model: Model, state: State, current: Current | None):
    """Outward pass: frames, twists, inertias and bias forces of every body."""
    veh, arm, wet = model.vehicle, model.arm, model.wet
    g = model.gravity
    R_IB = sp.quat_to_rot(state.quat)
    k = R_IB[2]                                   # R^T [0,0,1]: 'down' in body coordinates
    if current is None:
        vc = jnp.zeros_like(state.nu[:3])
        ac = vc
    else:
        vc = sp.matTvec(R_IB, current.velocity * jnp.ones_like(state.nu[:3]))
        ac = sp.matTvec(R_IB, current.acceleration * jnp.ones_like(state.nu[:3]))

    v = state.nu
    I_RB = sp.rigid_inertia(veh.mass, veh.com, veh.inertia)
    ext = hydro.restoring(veh.weight, veh.com, model.rho * g * veh.volume, veh.cob, k)
    if wet:
        lin, ang = sp.halves(v)
        nu_r = jnp.concatenate([lin - vc, ang])
        ext = ext + hydro.vehicle_damping(veh.damping_linear, veh.damping_quadratic, nu_r)
    zero6 = jnp.zeros_like(v)
    bodies = [_Body(R=R_IB, p=None, v=v, c=zero6, S=None, I=I_RB + veh.added_mass,
                    bias=_body_bias(I_RB, veh.added_mass, v, vc, ac, ext, wet), tau_f=None)]

    qs, qds = (sp.parts(state.q), sp.parts(state.qd)) if model.n_joints else ((), ())
    for i in range(model.n_joints):
        qi, qdi = qs[i], qds[i]
        if model.joint_axes_z:       # revolute-z joint (every loaded model): S = e_6, cheaper
            S = None
            R = sp.matmul(arm.joint_R[i] * jnp.ones_like(R_IB), sp.rot_z(qi))
        else:
            axis = arm.axis[i] * jnp.ones_like(v[:3])
            S = jnp.concatenate([jnp.zeros_like(axis), axis])
            R = sp.matmul(arm.joint_R[i] * jnp.ones_like(R_IB), sp.axis_angle(axis, qi))
        p = arm.joint_p[i] * jnp.ones_like(v[:3])
        vJ = _S_times(S, qdi, v)
        v = sp.motion_to_child(R, p, bodies[-1].v) + vJ
        c = sp.motion_cross(v, vJ)
        k = sp.matTvec(R, k)
        vc, ac = sp.matTvec(R, vc), sp.matTvec(R, ac)
        R, v, c, k, vc, ac = _barrier((R, v, c, k, vc, ac))

        I_RB = sp.rigid_inertia(arm.mass[i], arm.com[i], arm.inertia[i])
        M_A = arm.added_mass[i]
        ext = hydro.restoring(arm.mass[i] * g, arm.com[i], model.rho * g * arm.volume[i], arm.cob[i], k)
        tau_f = arm.friction_viscous[i] * qdi
        if wet:
            lin, ang = sp.halves(v)
            v_r = jnp.concatenate([lin - vc, ang])
            ext = ext + hydro.link_drag(arm.drag_linear[i], arm.drag_quadratic[i],
                                        arm.drag_quadratic_norm[i], arm.drag_point[i], v_r)
            tau_f = tau_f + arm.friction_coulomb[i] * jnp.tanh(qdi / model.coulomb_width)
        bias, tau_f, k, vc, ac = _barrier((_body_bias(I_RB, M_A, v, vc, ac, ext, wet), tau_f, k, vc, ac))
        bodies.append(_Body(R=R, p=p, v=v, c=c, S=S, I=I_RB + M_A, bias=bias, tau_f=tau_f))
    return bodies


def _rnea(bodies, zeta_dot):
    """RNEA over given bodies: τ = M ζ̇ + h, ζ̇ (6 + n, *b) -> (6 + n, *b)."""
    n = len(bodies) - 1
    a0, a_j = jnp.split(zeta_dot, [6])
    qdd = (None,) + (sp.parts(a_j) if n else ())            # qdd[i]: joint i's acceleration
    a = [a0]
    f = [sp.matvec(bodies[0].I, a0) + bodies[0].bias]        # f_0 = I_0 a_0 + p_0
    for i, b in enumerate(bodies[1:], start=1):
        ai = sp.motion_to_child(b.R, b.p, a[-1]) + _S_times(b.S, qdd[i], a[-1]) + b.c   # a_i = X a_λ + S q̈ + c
        a.append(ai)
        f.append(sp.matvec(b.I, ai) + b.bias)                # f_i = I_i a_i + p_i
    tau_q = [None] * n
    for i in range(n, 0, -1):
        b = bodies[i]
        tau_q[i - 1] = _S_dot(b.S, f[i]) + b.tau_f           # τ_i = Sᵀ f_i + τ_f
        f[i - 1] = f[i - 1] + sp.force_to_parent(b.R, b.p, f[i])
    return jnp.concatenate([f[0]] + [t[None] for t in tau_q])


def inverse_dynamics(model: Model, state: State, zeta_dot, current: Current | None = None):
    """RNEA: τ = M ζ̇ + h for a given ζ̇ (6 + n, *b) -> (6 + n, *b)."""
    return _rnea(_bodies(model, state, current), zeta_dot)


def bias_forces(model: Model, state: State, current: Current | None = None):
    """h(q, ζ, η): Coriolis/centripetal, restoring, damping, added-mass and friction terms,
    so that M ζ̇ + h = τ; (6 + n, *b)."""
    return inverse_dynamics(model, state, jnp.zeros_like(state.zeta), current)


def mass_matrix(model: Model, state: State):
    """CRBA: whole-body mass matrix M(q) incl. added mass, (6 + n, 6 + n, *b), symmetric."""
    bodies = _bodies(model, state, None)
    n = model.n_joints
    Ic = [b.I for b in bodies]
    for i in range(n, 0, -1):
        Ic[i - 1] = Ic[i - 1] + sp.inertia_to_parent(Ic[i], bodies[i].R, bodies[i].p)
    zero = jnp.zeros_like(state.nu[0])
    M = [[zero] * (6 + n) for _ in range(6 + n)]
    for r in range(6):
        for c in range(6):
            M[r][c] = Ic[0][r, c]
    for j in range(n, 0, -1):
        F = _I_S(Ic[j], bodies[j].S)
        M[5 + j][5 + j] = _S_dot(bodies[j].S, F)
        i = j
        while i > 0:
            F = sp.force_to_parent(bodies[i].R, bodies[i].p, F)
            i -= 1
            if i > 0:
                M[5 + i][5 + j] = M[5 + j][5 + i] = _S_dot(bodies[i].S, F)
        for r in range(6):
            M[r][5 + j] = M[5 + j][r] = F[r]
    shape = jnp.broadcast_shapes(*[jnp.shape(x) for row in M for x in row])
    return jnp.stack([jnp.stack([jnp.broadcast_to(x, shape) for x in row]) for row in M])


def _aba(bodies, tau, art=None):
    """ABA passes 2–3 over given bodies.

    art None: the full ABA, ζ̇ = M⁻¹ (τ − h); returns (ζ̇, art) with art = (I^A_0, U, D),
    the articulated inertias that M⁻¹ needs. art given (from a call at the same bodies):
    the linear solve ζ̇ = M⁻¹ τ (bias forces, velocity products and friction dropped),
    reusing them. τ (6 + n, *b) -> ζ̇ (6 + n, *b).
    """
    n = len(bodies) - 1
    linear = art is not None
    if linear:
        IA0, U, D = art
    else:
        IA = [b.I for b in bodies]
        U, D = [None] * (n + 1), [None] * (n + 1)
    pA = [None if linear else b.bias for b in bodies]      # None: zero (linear solve)
    tau_v, tau_j = jnp.split(tau, [6])
    tau_q = (None,) + (sp.parts(tau_j) if n else ())        # tau_q[i]: joint i's torque (1-based)
    u = [None] * (n + 1)
    for i in range(n, 0, -1):
        b = bodies[i]
        if not linear:
            U[i] = _I_S(IA[i], b.S)                        # U = I^A S
            D[i] = _S_dot(b.S, U[i])                       # D = S^T U
            Ia = IA[i] - sp.outer(U[i], U[i]) / D[i]       # I^a = I^A − U U^T / D
            IA[i - 1] = IA[i - 1] + sp.inertia_to_parent(Ia, b.R, b.p)
        u[i] = tau_q[i]                                    # u = τ − τ_f − S^T p^A
        if not linear:
            u[i] = u[i] - b.tau_f
        if pA[i] is not None:
            u[i] = u[i] - _S_dot(b.S, pA[i])
        pa = U[i] * (u[i] / D[i])[None]                    # p^a = p^A + I^a c + U u / D
        if not linear:
            pa = pa + pA[i] + sp.matvec(Ia, b.c)
        elif pA[i] is not None:
            pa = pa + pA[i]
        up = sp.force_to_parent(b.R, b.p, pa)
        pA[i - 1] = up if pA[i - 1] is None else pA[i - 1] + up
        if linear:
            pA[i - 1], u[i] = _barrier((pA[i - 1], u[i]))
        else:
            IA[i - 1], pA[i - 1], U[i], D[i], u[i] = _barrier((IA[i - 1], pA[i - 1], U[i], D[i], u[i]))
    if not linear:
        IA0 = IA[0]
    a = sp.solve_spd(IA0, tau_v if pA[0] is None else tau_v - pA[0])   # a_0 = (I^A_0)^-1 (τ_v − p^A_0)
    out = [a]
    for i in range(1, n + 1):
        b = bodies[i]
        a_p = sp.motion_to_child(b.R, b.p, a)              # a' = X a_λ + c
        if not linear:
            a_p = a_p + b.c
        qdd = (u[i] - sp.dot(U[i], a_p)) / D[i]            # q̈ = (u − U^T a') / D
        a, qdd = _barrier((a_p + _S_times(b.S, qdd, a_p), qdd))
        out.append(qdd[None])
    return jnp.concatenate(out), (IA0, U, D)


@jax.custom_jvp
def _forward(bodies, tau):
    """ζ̇ = M⁻¹ (τ − h) over given bodies (ABA), differentiated by `_forward_jvp`."""
    return _aba(bodies, tau)[0]


@functools.partial(_forward.defjvp, symbolic_zeros=True)
def _forward_jvp(primals, tangents):
    """Implicit-function theorem on RNEA(bodies, ζ̇) = τ:
    dζ̇ = M⁻¹ (dτ − ∂RNEA/∂bodies · dbodies), M⁻¹ by the ABA's force passes (module notes)."""
    bodies, tau = primals
    d_bodies, d_tau = tangents
    zd, art = _aba(bodies, tau)
    leaves, tree = jax.tree_util.tree_flatten(bodies)
    d_leaves = tree.flatten_up_to(d_bodies)
    live = [i for i, t in enumerate(d_leaves) if not isinstance(t, SymbolicZero)]
    rhs = None if isinstance(d_tau, SymbolicZero) else d_tau
    if live:
        def rnea_of(*xs):                                  # RNEA at ζ̇ = zd, varying the live leaves
            ls = list(leaves)
            for i, x in zip(live, xs):
                ls[i] = x
            return _rnea(tree.unflatten(ls), zd)
        _, d_rnea = jax.jvp(rnea_of, tuple(leaves[i] for i in live), tuple(d_leaves[i] for i in live))
        rhs = -d_rnea if rhs is None else rhs - d_rnea
    if rhs is None:
        return zd, jnp.zeros_like(zd)
    return zd, _aba(bodies, rhs, art)[0]


def forward_dynamics(model: Model, state: State, tau, current: Current | None = None):
    """ABA: ζ̇ = M⁻¹ (τ − h), τ (6 + n, *b) applied as given -> ζ̇ (6 + n, *b).
    Derivatives by the implicit-function theorem (module notes)."""
    bodies = [dataclasses.replace(b, v=None) for b in _bodies(model, state, current)]   # twists: in bias, c
    return _forward(bodies, tau)
