"""Vehicle dynamics with the arm in prescribed motion (q, q̇, q̈ given), in compact matrix form.

The first six rows of M ζ̇ + h = τ, solved for the vehicle's acceleration:

    M_vv(q) ν̇ = τ_v − [M_vq(q) q̈ + h_v(q, ζ, η, current)]

The bracket is the RNEA with a_0 = 0 and the prescribed q̈ (outward: twists and
accelerations of the links; inward: their wrenches summed onto the vehicle), and M_vv the
composite inertia of the whole system about B. The terms are those of `uvms_jax.dynamics`
(rigid bodies, added mass in Kirchhoff form on the relative twist, restoring, vehicle damping,
link drag, a current through the relative velocity and the flow-acceleration forces), written
with 6x6 matrix products: the same numbers (tests/test_identify.py checks them against
`inverse_dynamics` and `forward_dynamics`), about ten times fewer operations in the traced
program than the component-wise `spatial` layout, which is what a forward-mode Jacobian
through thousands of steps has to compile. Single sample, no batch axes (vmap it).

Frames and order as in `types`: Fossen order [linear; angular]; X_i (6, 6) maps the parent's
motion vectors to link i's frame, X_iᵀ maps link i's forces to its parent.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..types import Current, Model, State


def mv(A, x):
    """A x for a small matrix, as a multiply and a sum: XLA's CPU backend compiles a dot per
    product, ~2.5x slower to compile than the fused elementwise form (measured)."""
    return jnp.sum(A * x[None, :], axis=1)


def mm(A, B):
    """A B for small matrices (elementwise form, as `mv`)."""
    return jnp.sum(A[:, :, None] * B[None, :, :], axis=1)


def skew(a):
    """S(a) (3, 3), S(a) b = a × b."""
    z = jnp.zeros_like(a[0])
    return jnp.array([[z, -a[2], a[1]], [a[2], z, -a[0]], [-a[1], a[0], z]])


def quat_to_rot(q):
    """Body-to-inertial rotation (3, 3) of a unit quaternion [w, x, y, z]."""
    w, x, y, z = q
    return jnp.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rigid_inertia(mass, com, inertia_com):
    """M_RB = [[m 1, −m S(c)], [m S(c), I_c − m S(c)²]] (6, 6) about the frame origin."""
    S = skew(com)
    return jnp.block([[mass * jnp.eye(3, dtype=S.dtype), -mass * S], [mass * S, inertia_com - mass * mm(S, S)]])


def motion_transform(R, p):
    """X = [[Rᵀ, −Rᵀ S(p)], [0, Rᵀ]] (6, 6): parent motion -> child, child at p with axes R."""
    Rt = R.T
    return jnp.block([[Rt, -mm(Rt, skew(p))], [jnp.zeros_like(Rt), Rt]])


def force_cross(v, f):
    """v ×* f = [ω × F; ω × M + v × F]."""
    return jnp.concatenate([jnp.cross(v[3:], f[:3]), jnp.cross(v[3:], f[3:]) + jnp.cross(v[:3], f[:3])])


def motion_cross(v, m):
    """v ×_m m = [ω × m_v + v × m_ω; ω × m_ω]."""
    return jnp.concatenate([jnp.cross(v[3:], m[:3]) + jnp.cross(v[:3], m[3:]), jnp.cross(v[3:], m[3:])])


def _wrench_at(F, r):
    """[F; r × F] of a force F at the point r."""
    return jnp.concatenate([F, jnp.cross(r, F)])


def _safe_norm(x):
    s = jnp.dot(x, x)
    return jnp.where(s > 0, jnp.sqrt(jnp.where(s > 0, s, 1.0)), 0.0)


def _bias(model, I_RB, M_A, v, k, vc, ac, flow, rho_volume, cob, ext):
    """p = v ×* (I_RB v) − f_ext + [v_r ×* (M_A v_r) − w M_A a_flow − w f_FK] (wet), as
    `dynamics._body_bias`: v_r = [v − v_c; ω], a_flow = w [−ω × v_c + a_c; 0]; vc None: still
    water (v_r = v, no flow terms)."""
    bias = force_cross(v, mv(I_RB, v)) - ext
    if model.wet and vc is None:                                      # still water: v_r = v, a_flow = 0
        bias = bias + force_cross(v, mv(M_A, v))
    elif model.wet:
        v_r = jnp.concatenate([v[:3] - vc, v[3:]])
        a_flow = flow * jnp.concatenate([-jnp.cross(v[3:], vc) + ac, jnp.zeros_like(vc)])
        bias = bias + force_cross(v_r, mv(M_A, v_r)) - mv(M_A, a_flow)
        bias = bias - _wrench_at(flow * rho_volume * ac, cob)          # f_FK = ρ V a_c at r_b
    return bias


def _restoring(weight, com, buoyancy, cob, k):
    """[(W − B) k; r_g × W k − r_b × B k], k = 'down' in body coordinates."""
    return _wrench_at(weight * k, com) + _wrench_at(-buoyancy * k, cob)


def link_transform(model: Model, i: int, q_i):
    """(R, p, X) of joint i at angle q_i: R = joint_R Rot(axis, q_i), p = joint_p."""
    arm = model.arm
    a = arm.axis[i]
    c, s = jnp.cos(q_i), jnp.sin(q_i)
    Rq = c * jnp.eye(3, dtype=a.dtype) + s * skew(a) + (1 - c) * jnp.outer(a, a)      # Rodrigues
    R = mm(arm.joint_R[i], Rq)
    return R, arm.joint_p[i], motion_transform(R, arm.joint_p[i])


def vehicle_acceleration(model: Model, state: State, tau_v, qdd, current: Current | None = None):
    """ν̇ (6,) with the joints following q̈ (n,) at state.q, state.qd (module notes)."""
    veh, arm, g, rho = model.vehicle, model.arm, model.gravity, model.rho
    R_IB = quat_to_rot(state.quat)
    k = R_IB[2]                                                    # Rᵀ e_z
    if current is None:              # still water: the current's terms are left out of the program
        vc = ac = flow = None        # (exact: they are zeros), which saves their tangents
    else:
        vc, ac, flow = mv(R_IB.T, current.velocity), mv(R_IB.T, current.acceleration), current.flow_forces
    v = state.nu
    I_RB = rigid_inertia(veh.mass, veh.com, veh.inertia)
    ext = _restoring(veh.weight, veh.com, rho * g * veh.volume, veh.cob, k)
    if model.wet:
        nu_r = v if vc is None else jnp.concatenate([v[:3] - vc, v[3:]])
        ext = ext - (mv(veh.damping_linear, nu_r) + mv(veh.damping_quadratic, jnp.abs(nu_r) * nu_r))
    f0 = _bias(model, I_RB, veh.added_mass, v, k, vc, ac, flow, rho * veh.volume, veh.cob, ext)   # a_0 = 0
    Xs, fs, Is = [], [], []
    a = jnp.zeros_like(v)
    for i in range(model.n_joints):
        R, p, X = link_transform(model, i, state.q[i])
        S = jnp.concatenate([jnp.zeros(3, v.dtype), arm.axis[i]])
        vJ = S * state.qd[i]
        v = mv(X, v) + vJ                                             # v_i = X_i v_λ + S q̇_i
        a = mv(X, a) + S * qdd[i] + motion_cross(v, vJ)               # a_i = X_i a_λ + S q̈_i + v_i × S q̇_i
        k = mv(R.T, k)
        if vc is not None:
            vc, ac = mv(R.T, vc), mv(R.T, ac)
        I_RB = rigid_inertia(arm.mass[i], arm.com[i], arm.inertia[i])
        ext = _restoring(arm.mass[i] * g, arm.com[i], rho * g * arm.volume[i], arm.cob[i], k)
        if model.wet:
            d = arm.drag_point[i]
            v_d = v[:3] + jnp.cross(v[3:], d)                       # relative velocity at the drag point
            v_d = v_d if vc is None else v_d - vc
            F = -(arm.drag_linear[i] * v_d + arm.drag_quadratic[i] * jnp.abs(v_d) * v_d
                  + arm.drag_quadratic_norm[i] * _safe_norm(v_d) * v_d)
            ext = ext + _wrench_at(F, d)
        I = I_RB + arm.added_mass[i]
        fs.append(mv(I, a) + _bias(model, I_RB, arm.added_mass[i], v, k, vc, ac, flow, rho * arm.volume[i],
                                arm.cob[i], ext))                   # f_i = I_i a_i + p_i
        Xs.append(X)
        Is.append(I)
    F, Ic = None, None
    for i in reversed(range(model.n_joints)):                      # inward: X_iᵀ onto the parent
        Fi = fs[i] if F is None else fs[i] + F
        Ii = Is[i] if Ic is None else Is[i] + Ic
        F, Ic = mv(Xs[i].T, Fi), mm(Xs[i].T, mm(Ii, Xs[i]))
    h_v = f0 if F is None else f0 + F                              # M_vq q̈ + h_v
    M_vv = veh.added_mass + rigid_inertia(veh.mass, veh.com, veh.inertia) + (0.0 if Ic is None else Ic)
    return jnp.linalg.solve(M_vv, tau_v - h_v)
