"""ArduSub's position controller in guided mode (libraries/AC_AttitudeControl/AC_PosControl.cpp,
ArduSub/mode_guided.cpp Guided_PosVelAccel, Sub::translate_pos_control_rp), one control period.

The mission's reference (position, velocity, acceleration) is what guided mode receives as a
SET_POSITION_TARGET stream: each period `input_pos_vel_accel_xy/_z` moves the controller's own
target along a jerk-limited path toward it (`shaping`; WPNAV_* speeds and accelerations,
PSC_JERK_*), then `update_xy/z_controller` run on that target. ArduPilot's units and frame
inside: NEU in cm (up positive), cm/s, cm/s²; the caller passes them converted.

Depth (update_z_controller):
    e_z   = constrain(z_t − z, e_min, e_max),   e_min/max = inv_sqrt_controller(−v_dn / v_up, POSZ_P, a_z),
            z_t ← z + e_z                        (AC_P_1D pulls a clamped target to the vehicle)
    v_t   = sqrt_controller(e_z, PSC_POSZ_P, a_z, dt) + v_d       a_z = WPNAV_ACCEL_Z
    a_t   = AC_PID_Basic(v_t, v; PSC_VELZ_*) + a_d                 held at the throttle limits
    thr   = 0.001 (AC_PID(a_t, a; PSC_ACCZ_*) + FF) + hover        IMAX raised to 1000 hover
Horizontal (update_xy_controller; ArduSub does not tilt to translate):
    e_xy  = limit_length(p_t − p, e_max),  e_max = inv_sqrt_controller(WPNAV_SPEED, POSXY_P, a_xy)
    v_t   = sqrt_controller(e_xy, PSC_POSXY_P, a_xy, dt) + v_d     a_xy = WPNAV_ACCEL
    a_t   = AC_PID_2D(v_t, v; PSC_VELXY_*) + a_d, limited to g tan(angle_max) cross-track first
    pitch = atan(−a_fwd/g),  roll = atan(a_right cos(pitch)/g)       (accel_to_lean_angles)
    forward, lateral = constrain(−pitch, roll; ±ANGLE_MAX) / ANGLE_MAX  (translate_pos_control_rp)

Simplifications: the measured vertical acceleration is the backward difference of the measured
vertical velocity (ArduSub reads the IMU); the lean limit is PSC_ANGLE_MAX or ANGLE_MAX (the
throttle-based althold lean limit, ~51° at hover, is looser); no overspeed gain on the vertical
shaping; the EKF's control scalers are 1.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from . import ac_pid, shaping
from .attitude import CD, RAD
from .control import inv_sqrt_controller, limit_accel_xy, limit_length, sqrt_controller, sqrt_controller_vec
from .params import HOVER

GRAVITY = 9.80665                   # GRAVITY_MSS (AP_Math/definitions.h)


def init(alt, climb, pos, vel):
    """The targets at the vehicle (init_z_controller, init_xy_controller) and the PIDs at rest."""
    z = jnp.zeros_like(alt)
    z2 = jnp.zeros_like(pos)
    return {"z_pos": alt, "z_vel": climb, "z_acc": z, "z_err": z,
            "velz": ac_pid.pid_init((), alt.dtype), "accz": ac_pid.pid_init((), alt.dtype),
            "xy_pos": pos, "xy_vel": vel, "xy_acc": z2, "xy_err": z2,
            "velxy": ac_pid.pid_init((2,), pos.dtype), "limit": z2}


def jerk_xy(p):
    """The horizontal shaping jerk [cm/s³] (set_max_speed_accel_xy): PSC_JERK_XY, no more than
    the roll/pitch rate limits allow (g ω_max) nor 0.5 sqrt(a_max s_max) with the angular
    acceleration limits (s_max = g α_max), those two only with ATC_RATE_FF_ENAB."""
    g = GRAVITY * 100.0
    j = p.PSC_JERK_XY * 100.0
    ff = p.ATC_RATE_FF_ENAB > 0.5
    w = jnp.minimum(p.ATC_RATE_R_MAX, p.ATC_RATE_P_MAX) * RAD * g
    j = jnp.where(ff & (w > 0), jnp.minimum(j, w), j)
    snap = jnp.minimum(p.ATC_ACCEL_R_MAX, p.ATC_ACCEL_P_MAX) * CD * g
    root = 0.5 * jnp.sqrt(jnp.where(snap > 0, p.WPNAV_ACCEL * snap, 1.0))
    return jnp.where(ff & (snap > 0), jnp.minimum(root, j), j)


def depth(p, s, alt_in, vel_in, acc_in, alt, climb, accel_up, dt, limit_lower, limit_upper, reset, smooth=False):
    """The depth loop -> (throttle before the motors' filter, new state): the target shaped toward
    (alt_in, vel_in, acc_in) [cm, cm/s, cm/s², up], then the PSC cascade on the measured alt, climb,
    accel_up; limit_* the mixer's throttle flags of the last period."""
    v_dn, v_up, a_z = p.WPNAV_SPEED_DN, p.WPNAV_SPEED_UP, p.WPNAV_ACCEL_Z
    jerk = p.PSC_JERK_Z * 100.0
    lim = jnp.where(limit_upper, 1.0, jnp.where(limit_lower, -1.0, 0.0))      # _limit_vector.z
    # input_pos_vel_accel_z
    z_t, v_d = shaping.update_pos_vel_accel(s["z_pos"], s["z_vel"], s["z_acc"], dt, lim, s["z_err"],
                                            s["velz"]["error"])
    a_d = shaping.shape_pos_vel_accel(alt_in, vel_in, acc_in, z_t, v_d, s["z_acc"], -v_dn, v_up,
                                      -jnp.clip(a_z, 0.0, 750.0), a_z, jerk, dt, True, smooth)
    # update_z_controller
    e_min, e_max = inv_sqrt_controller(-v_dn, p.PSC_POSZ_P, a_z), inv_sqrt_controller(v_up, p.PSC_POSZ_P, a_z)
    e = jnp.clip(z_t - alt, e_min, e_max)                             # AC_P_1D error limits
    v_t = sqrt_controller(e, p.PSC_POSZ_P, a_z, dt, smooth) + v_d     # v_t = sqrt(e) + v_d
    a_v, velz = ac_pid.basic_update(s["velz"], v_t, climb, dt, limit_lower, limit_upper, p.PSC_VELZ_P,
                                    p.PSC_VELZ_I, p.PSC_VELZ_D, p.PSC_VELZ_FF, p.PSC_VELZ_IMAX,
                                    p.PSC_VELZ_FLTE, p.PSC_VELZ_FLTD, reset, smooth)
    a_t = a_v + a_d                                                   # + acceleration feed-forward
    imax = jnp.maximum(p.PSC_ACCZ_IMAX, HOVER * 1000.0)              # "imax always large enough to overpower hover"
    out, accz = ac_pid.pid_update(s["accz"], a_t, accel_up, dt, limit_lower | limit_upper, p.PSC_ACCZ_P,
                                  p.PSC_ACCZ_I, p.PSC_ACCZ_D, imax, p.PSC_ACCZ_FLTT, p.PSC_ACCZ_FLTE,
                                  p.PSC_ACCZ_FLTD, 0.0, reset, smooth)
    thr = 0.001 * (out + p.PSC_ACCZ_FF * accz["target"]) + HOVER     # throttle around the fixed hover
    return thr, {"z_pos": alt + e, "z_vel": v_d, "z_acc": a_d, "z_err": e, "velz": velz, "accz": accz}


def lean_angle_max(p):
    """The lean limit of the horizontal loop [cdeg]: PSC_ANGLE_MAX (deg) if set, else ANGLE_MAX."""
    return jnp.where(p.PSC_ANGLE_MAX > 0, p.PSC_ANGLE_MAX * 100.0, p.ANGLE_MAX)


def horizontal(p, s, pos_in, vel_in, acc_in, pos, vel, yaw, dt, reset, smooth=False):
    """The horizontal loop -> (forward, lateral efforts in [−1, 1], new state): the target shaped
    toward (pos_in, vel_in, acc_in) [cm, cm/s, cm/s², NE (2,)], then the PSC cascade on the
    measured pos, vel; yaw [rad] the measured heading."""
    v_max, a_xy = p.WPNAV_SPEED, p.WPNAV_ACCEL
    # input_pos_vel_accel_xy
    p_t, v_d = shaping.update_pos_vel_accel_xy(s["xy_pos"], s["xy_vel"], s["xy_acc"], dt, s["limit"], s["xy_err"],
                                               s["velxy"]["error"])
    a_d = shaping.shape_pos_vel_accel_xy(pos_in, vel_in, acc_in, p_t, v_d, s["xy_acc"], v_max, a_xy, jerk_xy(p),
                                         dt, True, smooth)
    # update_xy_controller
    e_max = inv_sqrt_controller(v_max, p.PSC_POSXY_P, a_xy)
    e, _ = limit_length(p_t - pos, e_max)                             # AC_P_2D error limit
    v_t = sqrt_controller_vec(e, p.PSC_POSXY_P, a_xy, dt, smooth) + v_d
    a_v, velxy = ac_pid.pid2d_update(s["velxy"], v_t, vel, dt, s["limit"], p.PSC_VELXY_P, p.PSC_VELXY_I,
                                     p.PSC_VELXY_D, p.PSC_VELXY_FF, p.PSC_VELXY_IMAX, p.PSC_VELXY_FLTE,
                                     p.PSC_VELXY_FLTD, reset)
    a_t = a_v + a_d
    angle_cd = lean_angle_max(p)
    a_max = GRAVITY * jnp.tan(angle_cd * (math.pi / 18000.0)) * 100.0   # angle_to_accel [cm/s²]
    a_lim, limited = limit_accel_xy(v_d, a_t, a_max)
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
    return forward, lateral, {"xy_pos": pos + e, "xy_vel": v_d, "xy_acc": a_d, "xy_err": e, "velxy": velxy,
                              "limit": limit}
