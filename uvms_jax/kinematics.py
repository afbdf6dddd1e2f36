"""Forward kinematics of the UVMS in the leading-component layout of `spatial`.

Frames: I is the inertial NED frame, B the vehicle body frame, link i's frame the
child frame of joint i,

    T_{parent}^{i} = (joint_R[i], joint_p[i]) x Rot(axis[i], q_i),   parent of joint 1 = B,

and the end-effector frame E sits at (arm.tool_R, arm.tool_p) in the last link frame.
Every function takes `(model, state)` with components on the leading axes and any
trailing axes as a batch (use `broadcast_model` for an unbatched model and batched
states); rotations are (3, 3, *b), points (3, *b), twists (6, *b) in Fossen order.
"""

from __future__ import annotations

import jax.numpy as jnp

from . import spatial as sp
from .types import Model, State


def joint_transform(model: Model, state: State, i: int):
    """(R, p) of link i's frame in its parent's frame (0-based joint index i):
    R = joint_R[i] Rot(axis[i], q_i) (3, 3, *b), p = joint_p[i] (3, *b)."""
    arm = model.arm
    one3 = jnp.ones_like(state.nu[:3])
    rot = sp.rot_z(state.q[i]) if model.joint_axes_z else sp.axis_angle(arm.axis[i] * one3, state.q[i])
    R = sp.matmul(arm.joint_R[i] * jnp.ones_like(sp.outer(one3, one3)), rot)
    return R, arm.joint_p[i] * one3


def link_poses(model: Model, state: State):
    """World poses of every body: lists `R_list`, `p_list` of length n + 1.

    Entry 0 is the vehicle frame B (R_IB from the quaternion, p = state.p); entry i is
    link i. `R_list[i]` (3, 3, *b) maps body-i coordinates to inertial coordinates and
    `p_list[i]` (3, *b) is the position of frame i's origin in I (NED).
    """
    R = sp.quat_to_rot(state.quat)
    p = state.p
    R_list, p_list = [R], [p]
    for i in range(model.n_joints):
        R_j, p_j = joint_transform(model, state, i)
        # I_p_i = I_p_parent + I_R_parent p_j;  I_R_i = I_R_parent R_j
        p = p + sp.matvec(R, p_j)
        R = sp.matmul(R, R_j)
        R_list.append(R)
        p_list.append(p)
    return R_list, p_list


def points_world(R_list, p_list, points):
    """Inertial positions I_p = I_R_i r_i + I_p_i of one body-fixed point per body.

    points: a list of (3, *b) (or (3,)) points, each in its body's frame; returns a list of
    (3, *b) positions in I.
    """
    return [p + sp.matvec(R, r * jnp.ones_like(p)) for R, p, r in zip(R_list, p_list, points)]


def com_points(model: Model):
    """Body-frame centres of mass [r_g, link COMs...] (each (3, *b))."""
    return [model.vehicle.com] + [model.arm.com[i] for i in range(model.n_joints)]


def cob_points(model: Model):
    """Body-frame centres of buoyancy [r_b, link COBs...] (each (3, *b))."""
    return [model.vehicle.cob] + [model.arm.cob[i] for i in range(model.n_joints)]


def coms_world(model: Model, state: State):
    """Inertial positions of the COM of the vehicle and of every link: list of (3, *b)."""
    R_list, p_list = link_poses(model, state)
    return points_world(R_list, p_list, com_points(model))


def cobs_world(model: Model, state: State):
    """Inertial positions of the COB of the vehicle and of every link: list of (3, *b)."""
    R_list, p_list = link_poses(model, state)
    return points_world(R_list, p_list, cob_points(model))


def end_effector_pose(model: Model, state: State):
    """End-effector frame E in I: R (3, 3, *b) with R = I_R_n tool_R, p (3, *b) with
    p = I_p_n + I_R_n tool_p (n = last link; the vehicle frame when there is no arm)."""
    R_list, p_list = link_poses(model, state)
    R_n, p_n = R_list[-1], p_list[-1]
    if model.n_joints == 0:
        return R_n, p_n
    tool_R = model.arm.tool_R * jnp.ones_like(R_n)
    tool_p = model.arm.tool_p * jnp.ones_like(p_n)
    return sp.matmul(R_n, tool_R), p_n + sp.matvec(R_n, tool_p)


def link_twists(model: Model, state: State):
    """Body twists of every body, each in its own frame: list of n + 1 (6, *b).

    v_0 = ν;  v_i = X_i v_{i-1} + [0; axis_i] q̇_i  with X_i the parent -> child motion transform.
    """
    v = state.nu
    out = [v]
    for i in range(model.n_joints):
        R_j, p_j = joint_transform(model, state, i)
        axis = model.arm.axis[i] * jnp.ones_like(v[:3])
        v = sp.motion_to_child(R_j, p_j, v) + jnp.concatenate([jnp.zeros_like(axis), axis]) * state.qd[i][None]
        out.append(v)
    return out


def link_jacobians(model: Model, state: State):
    """Body Jacobians J_i (6, 6 + n, *b) with v_i = J_i ζ, each in body i's coordinates.

    Depends on q only (the base pose does not enter); J_0 = [I_6, 0].
    """
    nv = model.nv
    one = jnp.ones_like(state.nu[0])
    zero = jnp.zeros_like(one)
    # columns of J_0: unit base twists
    cols = [jnp.stack([one if r == c else zero for r in range(6)]) for c in range(nv)]
    out = [jnp.stack(cols, axis=1)]
    for i in range(model.n_joints):
        R_j, p_j = joint_transform(model, state, i)
        axis = model.arm.axis[i] * jnp.ones_like(state.nu[:3])
        S = jnp.concatenate([jnp.zeros_like(axis), axis])
        cols = [sp.motion_to_child(R_j, p_j, c) for c in cols]
        cols[6 + i] = cols[6 + i] + S
        out.append(jnp.stack(cols, axis=1))
    return out
