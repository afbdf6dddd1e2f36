"""The position controller's kinematic input shaping (libraries/AP_Math/control.cpp, ArduPilot 4.5):
a jerk-limited target trajectory (pos, vel, accel) that chases the commanded one.

Single axis (update_pos_vel_accel, shape_pos_vel_accel, shape_vel_accel, shape_accel):

    advance     Δp = v dt + ½ a dt² (dropped when it pushes into the limit direction with the
                position error), Δv = a dt (dropped likewise, or cut to −v when v points away)
    position    v_t = constrain(sqrt_controller(p_in − p, K_v, a_tc, dt), v_min, v_max) + v_in
                K_v = ½ j_max / a_lim, a_tc = ½ a_lim (a_lim: the braking side's acceleration limit)
    velocity    a_t = constrain(sqrt_controller(v_t − v, K_a, j_max, dt), a_min, a_max) + a_in
                K_a = j_max / a_lim (the side of the velocity error)
    jerk        a ← a + constrain(a_t − a, ±j_max dt)
    limit_total also constrains the totals v_t and a_t (AC_PosControl passes true).

Two axes (the _xy forms): the same on NE vectors with length limits; the velocity-correction
acceleration keeps at least 1/√2 of a_max for its part across the input velocity
(CORNER_ACCELERATION_RATIO). Shapes: scalars for z, (2,) for NE; all units as the caller's
(cm, cm/s, cm/s², cm/s³).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from .control import safe_sqrt, limit_length, sqrt_controller, sqrt_controller_vec

CORNER_ACCELERATION_RATIO = 1.0 / math.sqrt(2.0)


def update_pos_vel_accel(pos, vel, accel, dt, limit, pos_error, vel_error):
    """(pos, vel) moved forward by dt under accel, not into `limit` (±1 or 0) where that would
    grow the position / velocity error."""
    dp = vel * dt + accel * 0.5 * dt * dt                              # Δp = v dt + ½ a dt²
    dp = jnp.where((dp * limit > 0) & (pos_error * limit > 0), 0.0, dp)
    dv = accel * dt                                                    # Δv = a dt
    into = (dv * limit > 0) & (vel_error * limit > 0)
    dv = jnp.where(into, jnp.where(vel * limit < 0, jnp.clip(dv, -jnp.abs(vel), jnp.abs(vel)), 0.0), dv)
    return pos + dp, vel + dv


def update_pos_vel_accel_xy(pos, vel, accel, dt, limit, pos_error, vel_error):
    """The NE form (2,): Δp zeroed when it and the position error point along a nonzero limit;
    Δv zeroed when it and the velocity error do and v does not point against it."""
    has = jnp.sum(limit * limit) > 0
    dp = vel * dt + accel * 0.5 * dt * dt
    dp = jnp.where(has & (jnp.sum(dp * limit) > 0) & (jnp.sum(pos_error * limit) > 0), jnp.zeros_like(dp), dp)
    dv = accel * dt
    stop = has & (jnp.sum(dv * limit) > 0) & (jnp.sum(vel_error * limit) > 0) & ~(jnp.sum(vel * limit) < 0)
    dv = jnp.where(stop, jnp.zeros_like(dv), dv)
    return pos + dp, vel + dv


def shape_accel(accel_in, accel, jerk_max, dt):
    """a + constrain(a_in − a, ±j_max dt)."""
    step = jerk_max * dt
    return accel + jnp.clip(accel_in - accel, -step, step)


def shape_vel_accel(vel_in, accel_in, vel, accel, accel_min, accel_max, jerk_max, dt, limit_total=True,
                    smooth=False):
    """The new acceleration of the shaped trajectory toward vel_in (module notes)."""
    v_err = vel_in - vel
    kpa = jnp.where(v_err > 0, jerk_max / accel_max, jerk_max / (-accel_min))   # K_a = j / a_lim
    a_t = jnp.clip(sqrt_controller(v_err, kpa, jerk_max, dt, smooth), accel_min, accel_max) + accel_in
    if limit_total:
        a_t = jnp.clip(a_t, accel_min, accel_max)
    return shape_accel(a_t, accel, jerk_max, dt)


def shape_pos_vel_accel(pos_in, vel_in, accel_in, pos, vel, accel, vel_min, vel_max, accel_min, accel_max,
                        jerk_max, dt, limit_total=True, smooth=False):
    """The new acceleration of the shaped trajectory toward (pos_in, vel_in, accel_in)."""
    e = pos_in - pos
    a_lim = jnp.where(e > 0, -accel_min, accel_max)                    # braking side
    v_t = sqrt_controller(e, 0.5 * jerk_max / a_lim, 0.5 * a_lim, dt, smooth)   # K_v = ½ j / a, a_tc = ½ a
    v_t = jnp.clip(v_t, vel_min, vel_max) + vel_in
    if limit_total:
        v_t = jnp.clip(v_t, vel_min, vel_max)
    return shape_vel_accel(v_t, accel_in, vel, accel, accel_min, accel_max, jerk_max, dt, limit_total, smooth)


def shape_vel_accel_xy(vel_in, accel_in, vel, accel, accel_max, jerk_max, dt, limit_total=True, smooth=False):
    """The NE form of shape_vel_accel (2,), with the cross-track share of the correction kept."""
    a_t = sqrt_controller_vec(vel_in - vel, jerk_max / accel_max, jerk_max, dt, smooth)
    vn2 = jnp.sum(vel_in * vel_in)
    moving = vn2 > 0
    u = vel_in / jnp.sqrt(jnp.where(moving, vn2, 1.0))
    a_dir = jnp.sum(u * a_t)
    a_cross = a_t - u * a_dir
    simple, _ = limit_length(a_t, accel_max)
    cross_l, _ = limit_length(a_cross, CORNER_ACCELERATION_RATIO * accel_max)
    room = safe_sqrt(accel_max * accel_max - jnp.sum(cross_l * cross_l))
    cornered = cross_l + u * jnp.clip(a_dir, -room, room)
    use_simple = ~moving | (a_dir * a_dir <= jnp.sum(a_cross * a_cross))
    a_t = jnp.where(use_simple, simple, cornered) + accel_in
    if limit_total:
        a_t, _ = limit_length(a_t, accel_max)
    step, _ = limit_length(a_t - accel, jerk_max * dt)                 # jerk-limited change
    return accel + step


def shape_pos_vel_accel_xy(pos_in, vel_in, accel_in, pos, vel, accel, vel_max, accel_max, jerk_max, dt,
                           limit_total=True, smooth=False):
    """The NE form of shape_pos_vel_accel (2,)."""
    v_t = sqrt_controller_vec(pos_in - pos, 0.5 * jerk_max / accel_max, 0.5 * accel_max, dt, smooth)
    v_t, _ = limit_length(v_t, vel_max)
    v_t = v_t + vel_in
    if limit_total:
        v_t, _ = limit_length(v_t, vel_max)
    return shape_vel_accel_xy(v_t, accel_in, vel, accel, accel_max, jerk_max, dt, limit_total, smooth)
