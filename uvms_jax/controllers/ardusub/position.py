"""ArduSub's position controller (libraries/AC_AttitudeControl/AC_PosControl.cpp, ArduSub's
mode_althold / mode_poshold and Sub::translate_pos_control_rp), one control period.

ArduPilot's units and frame inside: NEU in cm (up positive), cm/s, cm/s²; the caller passes
NED metres and the functions convert.

Depth (update_z_controller):
    e_z   = constrain(z_t − z, e_min, e_max),  e_min/max = inv_sqrt_controller(−v_dn / v_up, POSZ_P, a_z)
    v_t   = sqrt_controller(e_z, PSC_POSZ_P, a_z, dt) + v_d          a_z = PILOT_ACCEL_Z
    a_t   = AC_PID_Basic(v_t, v; PSC_VELZ_*)                           held at the throttle limits
    thr   = 0.001 (AC_PID(a_t, a; PSC_ACCZ_*) + FF) + hover           IMAX raised to 1000 hover
Horizontal (update_xy_controller, ArduSub does not tilt to translate):
    e_xy  = limit_length(p_t − p, e_max),  e_max = inv_sqrt_controller(PILOT_SPEED, POSXY_P, a_z)
    v_t   = sqrt_controller(e_xy, PSC_POSXY_P, a_z, dt) + v_d
    a_t   = AC_PID_2D(v_t, v; PSC_VELXY_*) limited to g tan(angle_max), cross-track first
    pitch = atan(−a_fwd/g),  roll = atan(a_right cos(pitch)/g)        (accel_to_lean_angles)
    forward, lateral = constrain(−pitch, roll; ±ANGLE_MAX) / ANGLE_MAX  (translate_pos_control_rp)

Simplifications (reasons in the docstrings): the targets are the mission's reference each
period (no jerk-limited kinematic shaping of the target: the mission's reference is already a
smooth trajectory); no acceleration feed-forward; the measured vertical acceleration is the
backward difference of the measured vertical velocity (ArduSub reads the IMU); the lean limit
is ANGLE_MAX or PSC_ANGLE_MAX (the throttle-based althold lean limit, ~51° at hover, is looser).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from . import ac_pid
from .control import limit_accel_xy, limit_length, sqrt_controller, sqrt_controller_vec
from .params import HOVER

GRAVITY = 9.80665                   # GRAVITY_MSS (AP_Math/definitions.h)


def descent_speed(p):
    """Sub::get_pilot_speed_dn: |PILOT_SPEED_DN|, or |PILOT_SPEED_UP| when it is 0 [cm/s]."""
    return jnp.where(p.PILOT_SPEED_DN == 0, jnp.abs(p.PILOT_SPEED_UP), jnp.abs(p.PILOT_SPEED_DN))


def depth(p, s, alt_t, vel_d, alt, climb, accel_up, dt, limit_lower, limit_upper, reset, smooth=False):
    """The depth loop -> (throttle in [0, 1] before the motors' filter, new state {velz, accz}).
    alt_t, alt [cm] up; vel_d, climb [cm/s] up; accel_up [cm/s²]; limit_* the mixer's
    throttle flags of the last period."""
    from .control import inv_sqrt_controller
    a_z = p.PILOT_ACCEL_Z
    e_min = inv_sqrt_controller(-descent_speed(p), p.PSC_POSZ_P, a_z)
    e_max = inv_sqrt_controller(jnp.abs(p.PILOT_SPEED_UP), p.PSC_POSZ_P, a_z)
    e = jnp.clip(alt_t - alt, e_min, e_max)                           # AC_P_1D error limits
    v_t = sqrt_controller(e, p.PSC_POSZ_P, a_z, dt, smooth) + vel_d   # v_t = sqrt(e) + v_d
    a_t, velz = ac_pid.basic_update(s["velz"], v_t, climb, dt, limit_lower, limit_upper, p.PSC_VELZ_P,
                                    p.PSC_VELZ_I, p.PSC_VELZ_D, p.PSC_VELZ_FF, p.PSC_VELZ_IMAX,
                                    p.PSC_VELZ_FLTE, p.PSC_VELZ_FLTD, reset, smooth)
    imax = jnp.maximum(p.PSC_ACCZ_IMAX, HOVER * 1000.0)              # "imax always large enough to overpower hover"
    out, accz = ac_pid.pid_update(s["accz"], a_t, accel_up, dt, limit_lower | limit_upper, p.PSC_ACCZ_P,
                                  p.PSC_ACCZ_I, p.PSC_ACCZ_D, imax, p.PSC_ACCZ_FLTT, p.PSC_ACCZ_FLTE,
                                  p.PSC_ACCZ_FLTD, 0.0, reset, smooth)
    thr = 0.001 * (out + p.PSC_ACCZ_FF * accz["target"]) + HOVER     # throttle around the fixed hover
    return thr, {"velz": velz, "accz": accz}


def lean_angle_max(p):
    """The lean limit of the horizontal loop [cdeg]: PSC_ANGLE_MAX (deg) if set, else ANGLE_MAX."""
    return jnp.where(p.PSC_ANGLE_MAX > 0, p.PSC_ANGLE_MAX * 100.0, p.ANGLE_MAX)


def horizontal(p, s, pos_t, vel_d, pos, vel, yaw, dt, reset, smooth=False):
    """The horizontal loop -> (forward, lateral efforts in [−1, 1], new state {velxy, limit}).
    pos_t, pos [cm] (NE, 2,); vel_d, vel [cm/s]; yaw [rad] the measured heading."""
    from .control import inv_sqrt_controller
    a_xy = p.PILOT_ACCEL_Z                                            # poshold: set_max_speed_accel_xy(pilot_speed, pilot_accel_z)
    e_max = inv_sqrt_controller(p.PILOT_SPEED, p.PSC_POSXY_P, a_xy)
    e, _ = limit_length(pos_t - pos, e_max)                           # AC_P_2D error limit
    v_t = sqrt_controller_vec(e, p.PSC_POSXY_P, a_xy, dt, smooth) + vel_d
    a_t, velxy = ac_pid.pid2d_update(s["velxy"], v_t, vel, dt, s["limit"], p.PSC_VELXY_P, p.PSC_VELXY_I,
                                     p.PSC_VELXY_D, p.PSC_VELXY_FF, p.PSC_VELXY_IMAX, p.PSC_VELXY_FLTE,
                                     p.PSC_VELXY_FLTD, reset)
    angle_cd = lean_angle_max(p)
    a_max = GRAVITY * jnp.tan(angle_cd * (math.pi / 18000.0)) * 100.0   # angle_to_accel [cm/s²]
    a_lim, limited = limit_accel_xy(vel_d, a_t, a_max)
    limit = jnp.where(limited, a_t, jnp.zeros_like(a_t))             # _limit_vector: the unlimited demand
    c, sn = jnp.cos(yaw), jnp.sin(yaw)
    a_fwd = a_lim[0] * c + a_lim[1] * sn
    a_right = -a_lim[0] * sn + a_lim[1] * c
    g = GRAVITY * 100.0
    pitch = jnp.arctan(-a_fwd / g)                                    # accel_to_lean_angles [rad]
    roll = jnp.arctan(a_right * jnp.cos(pitch) / g)
    amax = p.ANGLE_MAX                                                # aparm.angle_max [cdeg]
    to_cd = 18000.0 / math.pi
    forward = jnp.clip(-pitch * to_cd, -amax, amax) / amax           # translate_pos_control_rp
    lateral = jnp.clip(roll * to_cd, -amax, amax) / amax
    return forward, lateral, {"velxy": velxy, "limit": limit}
