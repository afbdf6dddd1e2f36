"""ArduSub's attitude controller (libraries/AC_AttitudeControl/AC_AttitudeControl.cpp and
AC_AttitudeControl_Sub.cpp), one control period, traced.

Quaternions are scalar first and map body (FRD) to NED, as ArduPilot's `get_quat_body_to_ned`;
rates are body rates [rad/s]. ArduPilot's `Quaternion * Vector3f` rotates a vector by the
quaternion (R(q) v).

    input_quaternion            the target attitude q_t moved toward the desired q_d:
                                q_t ← q_t ⊗ exp(ω_t dt); with ATC_RATE_FF_ENAB the rate target
                                ω_t follows input_shaping_angle of the error rotation
                                e = axis_angle(q_t⁻¹ ⊗ q_d) (ATC_INPUT_TC, ATC_ACCEL_*_MAX,
                                ATC_RATE_*_MAX); without it q_t = q_d and ω_t = ω_d
    thrust_heading_rotation_angles   the error from q_b to q_t as a thrust-vector rotation (x, y)
                                followed by a heading rotation (z); the heading error limited to
                                min(inv_sqrt_controller(1/ATC_RAT_YAW_P, ATC_ANG_YAW_P, a_y), 45°)
    attitude_controller_run_quat    ω_body = sqrt_controller(e, ATC_ANG_*_P, a/2) + R(q_b⁻¹ q_t) ω_t,
                                the feed-forward faded out between 30° and 60° of thrust error
    rate_controller_run (Sub)   roll, pitch, yaw thrust = AC_PID(ω_body, gyro) per axis (no FF term)

Simplification: ArduSub rotates the desired body rate into NED (`attitude_desired_quat *
ang_vel`) before shaping it against an error expressed in the target frame; we express ω_d in the
target frame (R(q_t)ᵀ R(q_d) ω_d), which is the same for yaw-only rates.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from ... import spatial as sp
from .control import clamp, input_shaping_angle, inv_sqrt_controller, sqrt_controller, wrap_pi

RAD = math.pi / 180.0
CD = RAD / 100.0                                  # rad per centidegree
ACCEL_RP_MIN, ACCEL_RP_MAX = 40.0 * RAD, 720.0 * RAD     # AC_ATTITUDE_ACCEL_RP_CONTROLLER_MIN/MAX_RADSS
ACCEL_Y_MIN, ACCEL_Y_MAX = 10.0 * RAD, 120.0 * RAD       # AC_ATTITUDE_ACCEL_Y_CONTROLLER_MIN/MAX_RADSS
THRUST_ERROR_ANGLE = 30.0 * RAD                           # AC_ATTITUDE_THRUST_ERROR_ANGLE_RAD
YAW_MAX_ERROR_ANGLE = 45.0 * RAD                          # AC_ATTITUDE_YAW_MAX_ERROR_ANGLE_RAD
UP = (0.0, 0.0, -1.0)                                     # thrust direction in any body frame (FRD)


def quat_conj(q):
    """q⁻¹ of a unit quaternion."""
    return q * jnp.asarray([1.0, -1.0, -1.0, -1.0], q.dtype)


def rotate(q, v):
    """R(q) v (ArduPilot's `q * v`)."""
    return sp.matvec(sp.quat_to_rot(q), v)


def to_axis_angle(q):
    """Quaternion::to_axis_angle: the rotation vector v = axis · wrap_PI(2 atan2(|q_v|, q_w)),
    with its limit 2 q_v / q_w at |q_v| = 0 (finite gradient)."""
    w, xyz = q[0], q[1:]
    l2 = jnp.sum(xyz * xyz)
    small = l2 < 1e-20
    l = jnp.sqrt(jnp.where(small, 1.0, l2))
    k = jnp.where(small, 2.0 / jnp.where(w == 0, 1.0, w), wrap_pi(2.0 * jnp.arctan2(l, w)) / l)
    return xyz * k


def from_axis_angle(v):
    """Quaternion::from_axis_angle(Vector3f) of a rotation vector (exp map)."""
    return sp.quat_exp(v)


def thrust_vector_rotation_angles(q_t, q_b):
    """AC_AttitudeControl::thrust_vector_rotation_angles -> (attitude_error (3,), thrust
    correction quaternion, thrust error angle):

        t = R(q_t) up,  b = R(q_b) up,  up = (0, 0, −1)
        θ = angle(b, t) = atan2(|b × t|, b·t)       (acos(b·t) in the source; same value)
        c = R(q_b)ᵀ (b × t)/|b × t|  (up when |b × t| = 0)
        q_c = exp(θ c):   e_x, e_y = axis_angle(q_c)_{x,y}
        e_z = axis_angle(q_c⁻¹ ⊗ q_b⁻¹ ⊗ q_t)_z"""
    up = jnp.asarray(UP, q_t.dtype)
    t = rotate(q_t, up)
    b = rotate(q_b, up)
    cross = sp.cross(b, t)
    s2 = jnp.sum(cross * cross)
    c = jnp.sum(b * t)
    small = s2 < 1e-24
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    theta = jnp.arctan2(jnp.where(small, 0.0, s), c)                  # thrust error angle
    # rotation vector θ c / |c|: θ/s -> 1/c as s -> 0 (c ≈ 1); the inverted case keeps up·π
    k = jnp.where(small, jnp.where(c > 0, 1.0 / jnp.where(c > 0, c, 1.0), 0.0), theta / s)
    rv_ned = jnp.where(small & (c <= 0), up * math.pi, cross * k)
    rv_body = sp.matTvec(sp.quat_to_rot(q_b), rv_ned)
    q_c = from_axis_angle(rv_body)
    e_xy = to_axis_angle(q_c)
    heading = sp.quat_multiply(quat_conj(q_c), sp.quat_multiply(quat_conj(q_b), q_t))
    e_z = to_axis_angle(heading)[2]
    return jnp.stack([e_xy[0], e_xy[1], e_z]), q_c, theta


def heading_error_max(p):
    """The largest heading error the controller acts on (thrust_heading_rotation_angles):
    min(inv_sqrt_controller(1/ATC_RAT_YAW_P, ATC_ANG_YAW_P, a_h), 45°),
    a_h = constrain(ATC_ACCEL_Y_MAX/2, 10°/s², 120°/s²)."""
    a_h = jnp.clip(p.ATC_ACCEL_Y_MAX * CD / 2.0, ACCEL_Y_MIN, ACCEL_Y_MAX)
    kp = jnp.where(p.ATC_RAT_YAW_P != 0, p.ATC_RAT_YAW_P, 1.0)
    return jnp.minimum(inv_sqrt_controller(1.0 / kp, p.ATC_ANG_YAW_P, a_h), YAW_MAX_ERROR_ANGLE)


def thrust_heading_rotation_angles(p, q_t, q_b):
    """AC_AttitudeControl::thrust_heading_rotation_angles -> (attitude_error (3,), q_t, θ): the
    heading part limited to ±heading_error_max, the target attitude moved to match it
    (q_t = q_b ⊗ q_c ⊗ exp(e_z ẑ)) when it was."""
    e, q_c, theta = thrust_vector_rotation_angles(q_t, q_b)
    e_max = heading_error_max(p)
    active = (p.ATC_RAT_YAW_P != 0) & (p.ATC_ANG_YAW_P != 0) & (jnp.abs(e[2]) > e_max)
    e_z = jnp.where(active, jnp.clip(wrap_pi(e[2]), -e_max, e_max), e[2])
    zero = jnp.zeros_like(e_z)
    q_h = from_axis_angle(jnp.stack([zero, zero, e_z]))
    q_lim = sp.quat_multiply(q_b, sp.quat_multiply(q_c, q_h))
    return jnp.stack([e[0], e[1], e_z]), jnp.where(active, q_lim, q_t), theta


def accel_max(p):
    """ATC_ACCEL_R/P/Y_MAX as rad/s² (3,)."""
    return jnp.stack([p.ATC_ACCEL_R_MAX, p.ATC_ACCEL_P_MAX, p.ATC_ACCEL_Y_MAX]) * CD


def rate_max(p):
    """ATC_RATE_R/P/Y_MAX as rad/s (3,) (0: no limit)."""
    return jnp.stack([p.ATC_RATE_R_MAX, p.ATC_RATE_P_MAX, p.ATC_RATE_Y_MAX]) * RAD


def ang_vel_limit(w, w_max):
    """AC_AttitudeControl::ang_vel_limit: roll and pitch limited together on the ellipse
    (x/r_max)² + (y/p_max)² <= 1 when both limits are set, each alone otherwise; yaw alone."""
    rx, ry, rz = w_max[0], w_max[1], w_max[2]
    both = (rx != 0) & (ry != 0)
    sx = w[0] / jnp.where(rx != 0, rx, 1.0)
    sy = w[1] / jnp.where(ry != 0, ry, 1.0)
    n2 = sx * sx + sy * sy
    over = both & (n2 > 1.0)
    n = jnp.sqrt(jnp.where(over, n2, 1.0))
    x_e = jnp.where(over, sx * rx / n, w[0])
    y_e = jnp.where(over, sy * ry / n, w[1])
    x_s = jnp.where(rx != 0, jnp.clip(w[0], -rx, rx), w[0])
    y_s = jnp.where(ry != 0, jnp.clip(w[1], -ry, ry), w[1])
    z = jnp.where(rz != 0, jnp.clip(w[2], -rz, rz), w[2])
    return jnp.stack([jnp.where(both, x_e, x_s), jnp.where(both, y_e, y_s), z])


def ang_vel_from_att_error(p, e, dt, smooth=False):
    """update_ang_vel_target_from_att_error: per axis sqrt_controller(e_i, ATC_ANG_i_P, a_i, dt)
    with a_i = constrain(ATC_ACCEL_i_MAX/2, min_i, max_i) when ATC_ACCEL_i_MAX != 0, else P e_i."""
    kp = jnp.stack([p.ATC_ANG_RLL_P, p.ATC_ANG_PIT_P, p.ATC_ANG_YAW_P])
    acc = accel_max(p)
    lo = jnp.asarray([ACCEL_RP_MIN, ACCEL_RP_MIN, ACCEL_Y_MIN], e.dtype)
    hi = jnp.asarray([ACCEL_RP_MAX, ACCEL_RP_MAX, ACCEL_Y_MAX], e.dtype)
    a = jnp.clip(acc / 2.0, lo, hi)
    return jnp.where(acc != 0, sqrt_controller(e, kp, a, dt, smooth), kp * e)


def input_quaternion(p, q_t, w_t, q_d, w_d, dt, smooth=False):
    """AC_AttitudeControl::input_quaternion -> (q_t, ω_t): the target attitude and its rate
    (target frame) after one period, toward q_d with body rate ω_d (module notes)."""
    q_t = sp.quat_normalize(sp.quat_multiply(q_t, from_axis_angle(w_t * dt)))   # q_t ← q_t ⊗ exp(ω_t dt)
    w_d = ang_vel_limit(w_d, rate_max(p))
    q_td = sp.quat_multiply(quat_conj(q_t), q_d)                                 # q_t⁻¹ ⊗ q_d
    w_ff = rotate(q_td, w_d)                                                     # ω_d in the target frame
    e = wrap_pi(to_axis_angle(q_td))
    shaped = input_shaping_angle(e, p.ATC_INPUT_TC, accel_max(p), w_t, w_ff, rate_max(p), dt, smooth)
    on = p.ATC_RATE_FF_ENAB > 0.5
    return jnp.where(on, q_t, q_d), jnp.where(on, shaped, w_ff)


def run_quat(p, q_t, w_t, q_b, gyro, dt, smooth=False):
    """AC_AttitudeControl::attitude_controller_run_quat -> (ω_body target (3,), q_t):

        ω = ang_vel_limit(sqrt_controller(e, ANG_P, a), RATE_MAX)
        ff = R(q_b⁻¹ ⊗ q_t) ω_t,   s = constrain(2 − θ/30°, 0, 1)
        ω_xy += s ff_xy;   ω_z = (1 − s) gyro_z + s (ω_z + ff_z)
    (s = 1 below 30° of thrust error, 0 above 60°: the source's three branches in one)."""
    e, q_t, theta = thrust_heading_rotation_angles(p, q_t, q_b)
    w = ang_vel_limit(ang_vel_from_att_error(p, e, dt, smooth), rate_max(p))
    ff = rotate(sp.quat_multiply(quat_conj(q_b), q_t), w_t)
    s = clamp(2.0 - theta / THRUST_ERROR_ANGLE, 0.0, 1.0)
    wz = (1.0 - s) * gyro[2] + s * (w[2] + ff[2])
    return jnp.stack([w[0] + s * ff[0], w[1] + s * ff[1], wz]), q_t


def rate_gains(p):
    """The three rate PIDs' gains as (3,) stacks, roll pitch yaw."""
    g = lambda suffix: jnp.stack([getattr(p, f"ATC_RAT_{a}_{suffix}") for a in ("RLL", "PIT", "YAW")])
    return {k: g(k) for k in ("P", "I", "D", "IMAX", "FLTT", "FLTE", "FLTD", "PDMX")}
