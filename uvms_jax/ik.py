"""Inverse kinematics for end-effector tasks (paper Fig. 2, scenario S3): a planner that turns
a tip reference into vehicle and joint references.

A kinematic reference configuration x_r = (p_r, quat_r, q_r) is integrated with a
whole-body velocity ζ_r built by task priority:

    1. attitude hold (strict):  ω_r = K_att e_o(quat_r, quat_d)  (body; zero when level)
    2. tip position:  J_tip ζ = ṗ_d + K_tip (p_d − p_tip(x_r)), solved for the vehicle's
       linear and the joint velocities by a weighted damped pseudo-inverse
           ζ = W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹ (ẋ_tip − J_tip,ω ω_r)
    3. joint centering in the null space of 2:  + (I − J⁺J) [0; K_null (q_nom − q_r)]

with W⁻¹ = diag(I3 / w_lin, 0, I_n / w_q) (the angular columns are taken by task 1;
w_lin > w_q makes the heavy vehicle costlier to move than the arm) and
J_tip = I_R_n [I, −S(tool_p)] J_n from the body Jacobian of the last link. The reference sent to the controllers is x_r with
ν_r = ζ_r[:6], q̇_r = ζ_r[6:]; ν̇_r and q̈_r are backward differences over dt
(documented choice: ζ_r has no closed form). The planner follows the `rollout.Planner`
interface: init(params, model, meas, ref, tip_ref), step(params, pstate, model, meas,
ref, tip_ref, dt) -> (ref, pstate); it uses the reference configuration, never the
measured one, so references stay smooth under tracking errors.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import kinematics
from . import spatial as sp
from .controllers.base import Reference
from .types import State, _pytree


@_pytree
class IKParams:
    """K_tip (3,) [1/s], K_att (3,) [1/s], damping λ [-], weights w_lin, w_q (scalars),
    K_null [1/s] and q_nominal (n,) [rad] of the null-space joint-centering task."""
    K_tip: jax.Array
    K_att: jax.Array
    damping: jax.Array
    w_lin: jax.Array
    w_q: jax.Array
    K_null: jax.Array
    q_nominal: jax.Array

    @staticmethod
    def default(q_nominal, dtype=None):
        dtype = dtype or jnp.asarray(q_nominal).dtype
        f = lambda x: jnp.asarray(x, dtype)
        return IKParams(K_tip=f([2.0, 2.0, 2.0]), K_att=f([2.0, 2.0, 2.0]), damping=f(0.05),
                        w_lin=f(4.0), w_q=f(1.0), K_null=f(0.2), q_nominal=f(q_nominal))


@_pytree
class IKState:
    """The kinematic reference configuration and its last whole-body velocity ζ_r (6 + n,)."""
    p: jax.Array
    quat: jax.Array
    q: jax.Array
    zeta: jax.Array


def _tip_jacobian(model, x: State):
    """Inertial tip position p_tip (3,) and J_tip (3, 6 + n) with ṗ_tip = J_tip ζ, by the
    geometric Jacobian (O(n), one pass over the link poses):

        ṗ_tip = R_IB ν_1 + (R_IB ω) × (p_tip − p) + Σ_i (R_i a_i q̇_i) × (p_tip − p_i)

    (joint i turns about a_i through the origin p_i of link i's frame, R_i = I_R_i)."""
    R_list, p_list = kinematics.link_poses(model, x)
    tool_p = model.arm.tool_p * jnp.ones_like(x.p)
    p_tip = p_list[-1] + sp.matvec(R_list[-1], tool_p)
    R_IB = R_list[0]
    r0 = p_tip - p_list[0]
    cols = [R_IB, -sp.matmul(sp.skew(r0), R_IB)]                        # ν_1 and ω columns (3, 3)
    for i in range(model.n_joints):
        axis = model.arm.axis[i] * jnp.ones_like(x.p)
        a_I = sp.matvec(R_list[i + 1], axis)                              # joint axis in I
        cols.append(sp.cross(a_I, p_tip - p_list[i + 1])[:, None])        # (3, 1)
    return p_tip, jnp.concatenate(cols, axis=1)


def _weighted_dls(J, W_inv, xdot, damping):
    """W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹ ẋ for J (m, nv), W_inv (nv,)."""
    JW = J * W_inv[None]
    A = sp.matmul(JW, sp.transpose(J)) + damping ** 2 * sp.eye_like(J[:, 0], J.shape[0])
    return sp.matTvec(JW, sp.solve_spd(A, xdot))


def _attitude_error(quat, quat_d):
    """Vector part ε̃ of quat⁻¹ ⊗ quat_d (body frame), sign-fixed to the short way round."""
    conj = quat * jnp.array([1.0, -1.0, -1.0, -1.0], quat.dtype).reshape((4,) + (1,) * (quat.ndim - 1))
    dq = sp.quat_multiply(conj, quat_d)
    return jnp.where(dq[0] < 0, -1.0, 1.0)[None] * dq[1:]


def _zeta_ref(params: IKParams, model, xs: IKState, ref: Reference, tip_ref):
    x = State(p=xs.p, quat=xs.quat, nu=jnp.zeros_like(xs.zeta[:6]), q=xs.q, qd=jnp.zeros_like(xs.q))
    p_tip, J = _tip_jacobian(model, x)                                    # (3,), (3, nv)
    omega = params.K_att * _attitude_error(xs.quat, ref.quat)            # task 1 (strict)
    xdot = tip_ref.p_dot + params.K_tip * (tip_ref.p - p_tip) - sp.matvec(J[:, 3:6], omega)
    W_inv = jnp.concatenate([jnp.ones_like(xs.zeta[:3]) / params.w_lin, jnp.zeros_like(xs.zeta[3:6]),
                             jnp.ones_like(xs.zeta[6:]) / params.w_q])
    zeta = _weighted_dls(J, W_inv, xdot, params.damping)                 # task 2
    z_null = jnp.concatenate([jnp.zeros_like(xs.zeta[:6]), params.K_null * (params.q_nominal - xs.q)])
    zeta = zeta + z_null - _weighted_dls(J, W_inv, sp.matvec(J, z_null), params.damping)   # task 3
    return jnp.concatenate([zeta[:3], omega, zeta[6:]])


def make():
    """The IK planner as an (init, step) pair (see module doc and `rollout.Planner`)."""
    from .rollout import Planner

    def _out(xs, zeta, zeta_prev, dt):
        R = sp.quat_to_rot(xs.quat)
        nu_dot = (zeta[:6] - zeta_prev[:6]) / dt
        return Reference(p=xs.p, quat=xs.quat, nu=zeta[:6], nu_dot=nu_dot, p_dot=sp.matvec(R, zeta[:3]),
                         q=xs.q, qd=zeta[6:], qdd=(zeta[6:] - zeta_prev[6:]) / dt)

    def init(params: IKParams, model, meas, ref: Reference, tip_ref):
        s = meas.state
        xs = IKState(p=ref.p * jnp.ones_like(s.p), quat=ref.quat * jnp.ones_like(s.quat),
                     q=s.q, zeta=jnp.zeros_like(s.zeta))
        return IKState(p=xs.p, quat=xs.quat, q=xs.q, zeta=_zeta_ref(params, model, xs, ref, tip_ref))

    def step(params: IKParams, xs: IKState, model, meas, ref: Reference, tip_ref, dt):
        zeta = _zeta_ref(params, model, xs, ref, tip_ref)
        out = _out(xs, zeta, xs.zeta, dt)
        R = sp.quat_to_rot(xs.quat)
        nxt = IKState(p=xs.p + dt * sp.matvec(R, zeta[:3]),
                      quat=sp.quat_normalize(sp.quat_multiply(xs.quat, sp.quat_exp(dt * zeta[3:6]))),
                      q=xs.q + dt * zeta[6:], zeta=zeta)
        return out, nxt

    return Planner(init=init, step=step)
