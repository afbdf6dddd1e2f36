"""Floating-base serial-chain dynamics of the UVMS (Featherstone's spatial algebra).

Equation of motion, generalised velocity ζ = [ν; q̇] (6 + n):

    M(q) ζ̇ + h(q, ζ, η, current) = τ

Each body (index 0 = vehicle, i = 1..n links) carries its rigid-body inertia and
its added mass (both 6x6 about the body origin); the bias force of a body is

    p_i = v_i ×* (I_RB v_i) + v_r ×* (M_A v_r) − w (M_A a_flow + f_FK) − f_restoring − f_drag

(Kirchhoff form for added mass, drag and added mass on the relative twist v_r; f_FK the
Froude–Krylov wrench ρ V a_c at the centre of buoyancy; w = Current.flow_forces, 1 for the
current model "fossen", 0 for "relative").
Algorithms: RNEA (inverse dynamics, bias forces), CRBA (mass matrix) and the
articulated-body algorithm ABA (forward dynamics, O(n), no global solve). All
functions follow the leading-component layout of `spatial` and work with or
without trailing batch axes. The link bodies are stacked on a leading axis and every
pass over them (outward kinematics, RNEA's two passes, ABA's two) is a `lax.scan`
over the links, rolled or unrolled (`UNROLL_BATCHED`).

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


def _body_bias(I_RB, M_A, v, vc, ac, wrench_ext, wet, flow, rho_volume, cob):
    """p = v ×* (I_RB v) + [v_r ×* (M_A v_r) − w M_A a_flow] − w f_FK − f_ext, w = flow."""
    bias = sp.force_cross(v, sp.matvec(I_RB, v)) - wrench_ext
    if wet:
        lin, ang = sp.halves(v)
        v_r = jnp.concatenate([lin - vc, ang])
        # body-frame rate of the flow twist [R^T v_c; 0]:  −ω × (R^T v_c) + R^T v̇_c
        a_flow = flow * jnp.concatenate([-sp.cross(ang, vc) + ac, jnp.zeros_like(vc)])
        bias = bias + hydro.added_mass_force(M_A, v_r, a_flow)
        bias = bias - hydro.froude_krylov(flow * rho_volume, cob, ac)      # f_FK = ρ V a_c at r_b
    return bias


# The passes over the links are `lax.scan`s. Unbatched (single runs, and every vmapped
# program: simulate, table, sweep, Monte Carlo, tuning) they stay ROLLED: the program holds
# one copy of the link code, which cuts compile time ~3x and runs as fast or faster. With
# trailing batch axes (the elementwise layout of `uvms bench`, arrays of thousands of lanes)
# they are UNROLLED (a Python loop), where XLA fusing across links is worth ~2x in throughput
# (`benchmarks/compile_cost.py`), and so are eager calls. Same arithmetic either way.
UNROLL_BATCHED = True


def _unroll(x) -> bool:
    """Unroll the link scans when x (k, *b) has trailing batch axes (see above), and when
    called eagerly (x concrete): an eager `lax.scan` compiles a new program at every call."""
    return (UNROLL_BATCHED and jnp.ndim(x) > 1) or not isinstance(x, jax.core.Tracer)


# Reverse mode through a rolled scan stores each residual of its body per link, one small
# kernel (a dynamic-update-slice) apiece: ~140 a link in the outward pass, most of the ~12,000
# kernels of one period of the tuning gradient. The differentiated passes (outward pass,
# RNEA) are rolled with `remat`: each link body in `jax.checkpoint`, so reverse mode keeps
# only a link's inputs and recomputes the body in the backward loop over the links (S2
# gradient, 10 s, 8 seeds: 1.14 -> 0.83 s). Undifferentiated, a checkpoint is its body.


def _scan(f, carry, xs, reverse=False, unroll=False, remat=False):
    """`lax.scan(f, carry, xs, reverse=reverse)` (with `remat`, of `jax.checkpoint(f)`), or
    with `unroll` the same as a Python loop over the leading axis (outputs stacked)."""
    if not unroll:
        if remat:                        # inside a scan: no recomputation to keep apart (prevent_cse)
            f = jax.checkpoint(f, prevent_cse=False)
        return jax.lax.scan(f, carry, xs, reverse=reverse)
    n = jax.tree_util.tree_leaves(xs)[0].shape[0]
    ys = [None] * n
    for i in (reversed(range(n)) if reverse else range(n)):
        carry, ys[i] = f(carry, jax.tree_util.tree_map(lambda x: x[i], xs))
    return carry, jax.tree_util.tree_map(lambda *y: jnp.stack(y), *ys)


_LINK_FIELDS = ("joint_R", "joint_p", "axis", "mass", "com", "inertia", "volume", "cob", "added_mass",
                "drag_linear", "drag_quadratic", "drag_quadratic_norm", "drag_point", "friction_viscous",
                "friction_coulomb")


def _link(links: _Body, i: int) -> _Body:
    """Body i (0-based) of the stacked links."""
    return jax.tree_util.tree_map(lambda x: x[i], links)


def _bodies(model: Model, state: State, current: Current | None):
    """Outward pass: frames, twists, inertias and bias forces of every body, as
    (vehicle, links): `links` holds the n link bodies stacked on a leading axis (None
    without an arm). The pass over the links is one `lax.scan` (rolled: the compiled
    program holds one copy of the link code whatever n is)."""
    veh, arm, wet = model.vehicle, model.arm, model.wet
    g = model.gravity
    R_IB = sp.quat_to_rot(state.quat)
    k = R_IB[2]                                   # R^T [0,0,1]: 'down' in body coordinates
    if current is None:
        vc = jnp.zeros_like(state.nu[:3])
        ac, flow = vc, jnp.zeros_like(state.nu[0])
    else:
        vc = sp.matTvec(R_IB, current.velocity * jnp.ones_like(state.nu[:3]))
        ac = sp.matTvec(R_IB, current.acceleration * jnp.ones_like(state.nu[:3]))
        flow = current.flow_forces * jnp.ones_like(state.nu[0])

    v = state.nu
    I_RB = sp.rigid_inertia(veh.mass, veh.com, veh.inertia)
    ext = hydro.restoring(veh.weight, veh.com, model.rho * g * veh.volume, veh.cob, k)
    if wet:
        lin, ang = sp.halves(v)
        nu_r = jnp.concatenate([lin - vc, ang])
        ext = ext + hydro.vehicle_damping(veh.damping_linear, veh.damping_quadratic, nu_r)
    vehicle = _Body(R=R_IB, p=None, v=v, c=jnp.zeros_like(v), S=None, I=I_RB + veh.added_mass,
                    bias=_body_bias(I_RB, veh.added_mass, v, vc, ac, ext, wet, flow, model.rho * veh.volume,
                                    veh.cob), tau_f=None)
    if model.n_joints == 0:
        return vehicle, None

    def link(carry, x):
        """Body i from its parent's twist v, the down axis k and the flow (vc, ac) in the
        parent's frame; x: link i's parameters, q_i, q̇_i."""
        v, k, vc, ac = carry
        qi, qdi = x["q"], x["qd"]
        if model.joint_axes_z:       # revolute-z joint (every loaded model): S = e_6, cheaper
            S = None
            R = sp.matmul(x["joint_R"] * jnp.ones_like(R_IB), sp.rot_z(qi))
        else:
            axis = x["axis"] * jnp.ones_like(v[:3])
            S = jnp.concatenate([jnp.zeros_like(axis), axis])
            R = sp.matmul(x["joint_R"] * jnp.ones_like(R_IB), sp.axis_angle(axis, qi))
        p = x["joint_p"] * jnp.ones_like(v[:3])
        vJ = _S_times(S, qdi, v)
        v = sp.motion_to_child(R, p, v) + vJ                          # v_i = X_i v_λ + S q̇_i
        c = sp.motion_cross(v, vJ)                                    # c_i = v_i × S q̇_i
        k = sp.matTvec(R, k)
        vc, ac = sp.matTvec(R, vc), sp.matTvec(R, ac)
        R, v, c, k, vc, ac = _barrier((R, v, c, k, vc, ac))

        I_RB = sp.rigid_inertia(x["mass"], x["com"], x["inertia"])
        M_A = x["added_mass"]
        ext = hydro.restoring(x["mass"] * g, x["com"], model.rho * g * x["volume"], x["cob"], k)
        tau_f = x["friction_viscous"] * qdi
        if wet:
            lin, ang = sp.halves(v)
            v_r = jnp.concatenate([lin - vc, ang])
            ext = ext + hydro.link_drag(x["drag_linear"], x["drag_quadratic"], x["drag_quadratic_norm"],
                                        x["drag_point"], v_r)
            tau_f = tau_f + x["friction_coulomb"] * jnp.tanh(qdi / model.coulomb_width)
        bias = _body_bias(I_RB, M_A, v, vc, ac, ext, wet, flow, model.rho * x["volume"], x["cob"])
        bias, tau_f, k, vc, ac = _barrier((bias, tau_f, k, vc, ac))
        return (v, k, vc, ac), _Body(R=R, p=p, v=v, c=c, S=S, I=I_RB + M_A, bias=bias, tau_f=tau_f)

    xs = {f: getattr(arm, f) for f in _LINK_FIELDS}
    xs["q"], xs["qd"] = state.q, state.qd * jnp.ones_like(state.q)
    one = jnp.ones_like(state.nu[0])
    carry0 = (v, k * one, vc * one, ac * one)
    _, links = _scan(link, carry0, xs, unroll=_unroll(state.nu), remat=True)
    return vehicle, links


def _zeros(shape_like, lead):
    """Zeros of shape lead + the batch shape of shape_like (a (k, *b) array)."""
    return jnp.zeros(tuple(lead) + shape_like.shape[1:], shape_like.dtype)


def _rnea(bodies, zeta_dot):
    """RNEA over given bodies: τ = M ζ̇ + h, ζ̇ (6 + n, *b) -> (6 + n, *b)."""
    vehicle, links = bodies
    a0, a_j = jnp.split(zeta_dot, [6])
    f0 = sp.matvec(vehicle.I, a0) + vehicle.bias             # f_0 = I_0 a_0 + p_0
    if links is None:
        return f0

    def outward(a_parent, x):
        b, qdd = x
        a = sp.motion_to_child(b.R, b.p, a_parent) + _S_times(b.S, qdd, a_parent) + b.c   # a_i = X a_λ + S q̈ + c
        return a, sp.matvec(b.I, a) + b.bias                 # f_i = I_i a_i + p_i

    def inward(f_child, x):
        b, f = x
        f = f + f_child                                      # f_i += X* f_{i+1}
        return sp.force_to_parent(b.R, b.p, f), _S_dot(b.S, f) + b.tau_f    # τ_i = Sᵀ f_i + τ_f

    a0b = a0 * jnp.ones_like(f0)
    unroll = _unroll(zeta_dot)
    _, f = _scan(outward, a0b, (links, a_j), unroll=unroll, remat=True)
    f_up, tau_q = _scan(inward, jnp.zeros_like(f[0]), (links, f), reverse=True, unroll=unroll, remat=True)
    return jnp.concatenate([f0 + f_up, tau_q * jnp.ones_like(f_up[:1])])


def inverse_dynamics(model: Model, state: State, zeta_dot, current: Current | None = None):
    """RNEA: τ = M ζ̇ + h for a given ζ̇ (6 + n, *b) -> (6 + n, *b)."""
    return _rnea(_bodies(model, state, current), zeta_dot)


def bias_forces(model: Model, state: State, current: Current | None = None):
    """h(q, ζ, η): Coriolis/centripetal, restoring, damping, added-mass and friction terms,
    so that M ζ̇ + h = τ; (6 + n, *b)."""
    return inverse_dynamics(model, state, jnp.zeros_like(state.zeta), current)


def mass_matrix(model: Model, state: State):
    """CRBA: whole-body mass matrix M(q) incl. added mass, (6 + n, 6 + n, *b), symmetric."""
    vehicle, links = _bodies(model, state, None)
    n = model.n_joints
    bodies = [vehicle] + [_link(links, i) for i in range(n)]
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
    """ABA passes 2–3 over given bodies, each pass over the links one `lax.scan`.

    art None: the full ABA, ζ̇ = M⁻¹ (τ − h); returns (ζ̇, art) with art = (I^A_0, U, D),
    the articulated inertias that M⁻¹ needs (U (n, 6, *b), D (n, *b)). art given (from a
    call at the same bodies): the linear solve ζ̇ = M⁻¹ τ (bias forces, velocity products
    and friction dropped), reusing them. τ (6 + n, *b) -> ζ̇ (6 + n, *b).
    """
    vehicle, links = bodies
    linear = art is not None
    tau_v, tau_j = jnp.split(tau, [6])
    if links is None:
        IA0 = art[0] if linear else vehicle.I
        a = sp.solve_spd(IA0, tau_v if linear else tau_v - vehicle.bias)
        return a, (IA0, None, None)
    batch = jnp.ones_like(tau_v[0] * links.bias[0, 0] * links.R[0, 0, 0])       # (*b) of every operand
    unroll = _unroll(tau)

    if not linear:
        def inward(carry, x):
            """Articulated inertia and bias of link i from its child's contributions."""
            IA_c, pA_c = carry
            b, tq = x
            IA, pA = b.I + IA_c, b.bias + pA_c
            U = _I_S(IA, b.S)                                  # U = I^A S
            D = _S_dot(b.S, U)                                 # D = Sᵀ U
            Ia = IA - sp.outer(U, U) / D                       # I^a = I^A − U Uᵀ / D
            u = tq - b.tau_f - _S_dot(b.S, pA)                 # u = τ − τ_f − Sᵀ p^A
            pa = pA + sp.matvec(Ia, b.c) + U * (u / D)[None]   # p^a = p^A + I^a c + U u / D
            up = _barrier((sp.inertia_to_parent(Ia, b.R, b.p), sp.force_to_parent(b.R, b.p, pa)))
            return up, (U, D, u)
        init = (jnp.zeros((6, 6) + batch.shape, batch.dtype), jnp.zeros((6,) + batch.shape, batch.dtype))
        (IA_up, pA_up), (U, D, u) = _scan(inward, init, (links, tau_j), reverse=True, unroll=unroll)
        IA0, pA0 = vehicle.I + IA_up, vehicle.bias + pA_up
    else:
        IA0, U, D = art

        def inward(pA_c, x):
            b, tq, U_i, D_i = x
            u = tq - _S_dot(b.S, pA_c)                         # u = τ − Sᵀ p^A
            pa = pA_c + U_i * (u / D_i)[None]                  # p^a = p^A + U u / D
            return _barrier(sp.force_to_parent(b.R, b.p, pa)), u
        pA0, u = _scan(inward, jnp.zeros((6,) + batch.shape, batch.dtype), (links, tau_j, U, D),
                       reverse=True, unroll=unroll)
    a0 = sp.solve_spd(IA0, tau_v - pA0)                        # a_0 = (I^A_0)^-1 (τ_v − p^A_0)

    def outward(a_parent, x):
        b, U_i, D_i, u_i = x
        a_p = sp.motion_to_child(b.R, b.p, a_parent)           # a' = X a_λ + c
        if not linear:
            a_p = a_p + b.c
        qdd = (u_i - sp.dot(U_i, a_p)) / D_i                   # q̈ = (u − Uᵀ a') / D
        return _barrier((a_p + _S_times(b.S, qdd, a_p), qdd))
    _, qdd = _scan(outward, a0 * batch, (links, U, D, u), unroll=unroll)
    return jnp.concatenate([a0 * batch, qdd]), (IA0, U, D)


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
    vehicle, links = _bodies(model, state, current)
    # twists are not needed (they are in bias and c)
    bodies = (dataclasses.replace(vehicle, v=None), None if links is None else dataclasses.replace(links, v=None))
    return _forward(bodies, tau)
