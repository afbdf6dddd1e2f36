"""The BlueROV2 Heavy's motor mixer: ArduSub's SUB_FRAME_VECTORED_6DOF, 8 thrusters
(libraries/AP_Motors/AP_Motors6DOF.cpp, setup_motors and output_armed_stabilizing_vectored_6dof).

Factors per motor (roll, pitch, yaw, throttle, forward, lateral), motors 1-4 horizontal
(front-right, front-left, rear-right, rear-left), 5-8 vertical (same order):

    1  ( 0,  0,  1,  0, -1,  1)      5  ( 1, -1,  0, -1,  0,  0)
    2  ( 0,  0, -1,  0, -1, -1)      6  (-1, -1,  0, -1,  0,  0)
    3  ( 0,  0, -1,  0,  1,  1)      7  ( 1,  1,  0, -1,  0,  0)
    4  ( 0,  0,  1,  0,  1, -1)      8  (-1,  1,  0, -1,  0,  0)

Two groups are normalised separately so that saturating one does not steal from the other:

    rpt_i = roll R_i + pitch P_i + throttle Th_i,      m_rpt = max(1, max_i |rpt_i|)
    yfl_i = yaw Y_i + forward F_i + lateral L_i,       m_yfl = max(1, max_i |yfl_i|)
    u_i   = constrain(d_i (rpt_i / m_rpt + yfl_i / m_yfl), −1, 1)       d_i = MOT_i_DIRECTION
    pwm_i = constrain(1500 + 400 u_i, MOT_PWM_MIN, MOT_PWM_MAX)          (calc_thrust_to_pwm)

The throttle input is bidirectional, 2 (throttle − 0.5), clipped to ±1; the clip sets the
limit flags throttle_lower / throttle_upper (the depth loop's anti-windup). This mixer never
sets the roll/pitch/yaw limit flags (the source leaves them false).

Motor directions: ArduSub's MOT_i_DIRECTION says which way a thruster pushes for a positive
command on the real vehicle's wiring; here it is whatever makes the model's thruster i push
the way ArduSub's factors expect, read off the allocation matrix T (6 × 8, `directions_from`):
d_i = sign(w_i · T_i) with w_i = (F_i, L_i, −Th_i, R_i, P_i, Y_i), the motor's intended effect
in X Y Z K M N (throttle is up, −Z in FRD). The frame must match the vectored-6DOF layout:
every nonzero component of d_i w_i must agree in sign with T_i.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

# (roll, pitch, yaw, throttle, forward, lateral) per motor, AP_Motors6DOF.cpp SUB_FRAME_VECTORED_6DOF
FACTORS = np.array([
    [0.0, 0.0, 1.0, 0.0, -1.0, 1.0],
    [0.0, 0.0, -1.0, 0.0, -1.0, -1.0],
    [0.0, 0.0, -1.0, 0.0, 1.0, 1.0],
    [0.0, 0.0, 1.0, 0.0, 1.0, -1.0],
    [1.0, -1.0, 0.0, -1.0, 0.0, 0.0],
    [-1.0, -1.0, 0.0, -1.0, 0.0, 0.0],
    [1.0, 1.0, 0.0, -1.0, 0.0, 0.0],
    [-1.0, 1.0, 0.0, -1.0, 0.0, 0.0],
])
N_MOTORS = 8
PWM_TRIM = 1500.0            # neutral pulse [µs]
PWM_SPAN = 400.0             # µs per unit thrust command

# The BlueROV2 Heavy's own allocation (docs/models.md §4.2, the bluerov2_heavy_alpha5 preset), rows
# X Y Z K M N: used when the plant has no thruster model (its wrench box then limits τ).
_C = 0.7071067811865476
HEAVY_ALLOCATION = np.array([
    [_C, _C, -_C, -_C, 0.0, 0.0, 0.0, 0.0],
    [-_C, _C, -_C, _C, 0.0, 0.0, 0.0, 0.0],
    [0.0, 0.0, 0.0, 0.0, -1.0, 1.0, 1.0, -1.0],
    [0.085 * _C, -0.085 * _C, 0.085 * _C, -0.085 * _C, -0.218, -0.218, 0.218, 0.218],
    [0.085 * _C, 0.085 * _C, -0.085 * _C, -0.085 * _C, 0.12, -0.12, 0.12, -0.12],
    [-0.267 * _C, 0.267 * _C, 0.267 * _C, -0.267 * _C, 0.0, 0.0, 0.0, 0.0],
])


def intended_effects():
    """w (8, 6): each motor's intended wrench direction in X Y Z K M N (module notes)."""
    R, P, Y, Th, F, L = FACTORS.T
    return np.stack([F, L, -Th, R, P, Y], axis=1)


def directions_from(allocation) -> np.ndarray:
    """MOT_i_DIRECTION (8,) of ±1 that make the model's thrusters (T, 6 × 8) push as ArduSub's
    vectored-6DOF factors expect; ValueError (one line) if T is not that frame."""
    T = np.asarray(allocation, float)
    if T.shape != (6, N_MOTORS):
        raise ValueError(f"the ardusub controller mixes for the BlueROV2 Heavy's 8 thrusters (SUB_FRAME_VECTORED_6DOF); "
                         f"the model has an allocation of shape {T.shape}")
    w = intended_effects()
    d = np.sign(np.sum(w * T.T, axis=1))
    for i in range(N_MOTORS):
        want = d[i] * w[i]
        bad = (want != 0) & (np.sign(T[:, i]) != np.sign(want))
        if d[i] == 0 or bad.any():
            axes = ", ".join(np.array(["X", "Y", "Z", "K", "M", "N"])[bad]) if d[i] else "all"
            raise ValueError(f"thruster {i + 1} of the model does not act as ArduSub's vectored-6DOF motor {i + 1} "
                             f"(mismatch in {axes}): order the thrusters 1-4 horizontal FR, FL, RR, RL, "
                             f"5-8 vertical FR, FL, RR, RL")
    return d


def mix(roll, pitch, yaw, throttle, forward, lateral, directions):
    """AP_Motors6DOF::output_armed_stabilizing_vectored_6dof: thrust commands u (8,) in [−1, 1]
    from the six inputs (each ±1; `throttle` bidirectional) and the motor directions (8,);
    returns (u, limit) with limit = {"throttle_lower", "throttle_upper"} (bools)."""
    fac = jnp.asarray(FACTORS, jnp.asarray(roll).dtype)
    R, P, Y, Th, F, L = (fac[:, k] for k in range(6))
    lower = throttle <= -1.0
    upper = throttle >= 1.0
    thr = jnp.clip(throttle, -1.0, 1.0)                               # |throttle| <= _throttle_thrust_max = 1
    rpt = roll * R + pitch * P + thr * Th                             # roll, pitch, throttle group
    yfl = yaw * Y + forward * F + lateral * L                         # yaw, forward, lateral group
    m_rpt = jnp.maximum(1.0, jnp.max(jnp.abs(rpt)))
    m_yfl = jnp.maximum(1.0, jnp.max(jnp.abs(yfl)))
    u = jnp.clip(directions * (rpt / m_rpt + yfl / m_yfl), -1.0, 1.0)   # u_i = d_i (rpt_i/m_rpt + yfl_i/m_yfl)
    return u, {"throttle_lower": lower, "throttle_upper": upper}


def thrust_to_pwm(u, pwm_min=1100.0, pwm_max=1900.0):
    """AP_Motors6DOF::calc_thrust_to_pwm: 1500 + 400 u, constrained to [MOT_PWM_MIN, MOT_PWM_MAX]
    (kept real: the firmware truncates to whole µs)."""
    return jnp.clip(PWM_TRIM + PWM_SPAN * u, pwm_min, pwm_max)
