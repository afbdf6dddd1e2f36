"""`ardusub`: ArduSub 4.5's vehicle controller on the BlueROV2 Heavy (vectored-6DOF, 8 T200s).

    ctrl = make(facts)            # facts: uvms_jax.controllers.Facts of the plant (kind "vehicle")
    --controller ardusub          # the registry entry; its gains are ArduSub's parameters by name

One control period (ArduSub's fast loop, ArduSub/ArduSub.cpp `fast_loop`, in its order):

 1. rate_controller_run: roll, pitch, yaw thrust from the rate PIDs (ATC_RAT_*) on the rate
    target of the last period and the measured body rates (`attitude`);
 2. motors: the throttle through its 2 Hz filter, the vectored-6DOF mixer with its two
    normalised groups, PWM 1100-1900 µs, and the T200 curve: thrusts f (8,) [N] (`mixer`,
    `t200`);
 3. the flight mode: the attitude controller (input shaping with ATC_INPUT_TC, quaternion
    error split into thrust vector and heading, the angle loops through the square-root
    controller, rate feed-forward and limits: `attitude`) toward the reference attitude, and
    the position controller as in guided mode (Guided_PosVelAccel): the reference position,
    velocity and acceleration are its input, shaped into a jerk-limited target (WPNAV_*,
    PSC_JERK_*: `shaping`), then depth: PSC_POSZ -> PSC_VELZ -> PSC_ACCZ -> throttle around the
    fixed hover 0.5; horizontal: PSC_POSXY -> PSC_VELXY -> lean-angle-equivalent forward/lateral
    efforts scaled by ANGLE_MAX, no tilting (`position`); the next period's step 2 mixes them.

What `step` returns: τ_v = T f (6,) [N, N m], the wrench of the mixer's thrusts through the
model's allocation T (facts.allocation; the BlueROV2 Heavy's own, `mixer.HEAVY_ALLOCATION`, on
a model without thrusters). The plant's actuator stage re-allocates that wrench, f' = T⁺ τ_v
(then its deadband, thrust limits and lag): f' equals f up to f's component in the null space
of T (2-dimensional for 8 thrusters), which produces no wrench, so the applied wrench is the
mixer's as long as f' stays inside the thrust limits. Where ArduSub would drive a thruster to
its limit while another pair cancels, the plant sees the same wrench from smaller thrusts.

The loop rate is the mission's control period (`--control-dt`; ArduSub runs at 400 Hz:
`--control-dt 0.0025`); the plant sub-steps under it. Every gain is an ArduSub parameter in its
own units (`params.PARAMS`: names, Sub defaults, declared ranges, the 4.7 renames). The carry
holds the target attitude and rates, the shaped position targets, every PID's filters and
integrator, the throttle filter, the position loops' outputs for the next mix, the
acceleration limit vector, and the previous vertical velocity. The mixer's throttle limit
flags feed the depth loop's anti-windup in the same period (ArduSub mixes before it runs the
flight mode).

`smooth=True` (a factory option) replaces the square-root controllers' last clamp and the PID
integrator clamps by smooth ones for gradient tuning; the default is exact. Both are free of
NaN gradients. What is reproduced and what is simplified: the module docstrings of `control`,
`ac_pid`, `attitude`, `shaping`, `position`, `mixer` and `t200`.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ... import spatial as sp
from ..base import Controller, Facts
from . import ac_pid, attitude, control, mixer, params, position, shaping, t200
from .params import HOVER, PARAMS, SPEC, THROTTLE_CUTOFF_HZ

NAME = "ardusub"
DOC = "ArduSub 4.5 attitude + position controller, vectored-6DOF mixer, T200 curve (BlueROV2 Heavy)"


def _allocation(facts: Facts) -> np.ndarray:
    if int(getattr(facts, "n_thrusters", 0) or 0) == 0 or not facts.allocation:
        return mixer.HEAVY_ALLOCATION
    return np.asarray(facts.allocation, float)


def _ned_velocity(x):
    """v (3,) NED [m/s] of the measured state."""
    return sp.matvec(sp.quat_to_rot(x.quat), x.nu[:3])


def make(facts: Facts = None, smooth: bool = False) -> Controller:
    """The ArduSub controller for a plant's static facts (module notes); ValueError (one
    line) if the model's thrusters are not the BlueROV2 Heavy's vectored-6DOF layout."""
    T_np = _allocation(facts if facts is not None else Facts(n_joints=0))
    directions_np = mixer.directions_from(T_np)

    def init(gains, nominal, meas, ref):
        """The carry at t = 0: the attitude target at the measured attitude and rates
        (relax_attitude_controllers), PIDs reset on their first call, throttle at hover."""
        x = meas.state
        dt_ = x.p.dtype
        z = jnp.zeros((), dt_)
        gyro = x.nu[3:]
        rate = ac_pid.pid_init((3,), dt_)
        rate = {**rate, "target": gyro}                               # T = ω_target = gyro: the reset values
        v_ned = _ned_velocity(x)
        climb = -v_ned[2] * 100.0
        return {
            "q_t": x.quat, "w_t": gyro, "w_body": gyro,               # attitude target, its rate, the rate loops' target
            "rate": rate,
            **position.init(-x.p[2] * 100.0, climb, x.p[:2] * 100.0, v_ned[:2] * 100.0),
            "throttle_in": jnp.asarray(HOVER, dt_), "throttle_f": jnp.asarray(HOVER, dt_),
            "forward": z, "lateral": z,
            "climb_prev": climb, "first": jnp.asarray(True),
        }

    def step(gains, s, nominal, meas, ref, dt):
        """τ_v (6,) and the new carry (module notes)."""
        p, x = gains, meas.state
        T = jnp.asarray(T_np, x.p.dtype)
        directions = jnp.asarray(directions_np, x.p.dtype)
        gyro = x.nu[3:]
        first = s["first"]
        # 1. rate controllers on last period's target (AC_AttitudeControl_Sub::rate_controller_run)
        g = attitude.rate_gains(p)
        rpy, rate = ac_pid.pid_update(s["rate"], s["w_body"], gyro, dt, jnp.zeros(3, bool), g["P"], g["I"],
                                      g["D"], g["IMAX"], g["FLTT"], g["FLTE"], g["FLTD"], g["PDMX"], False, smooth)
        # 2. motors: throttle filter (update_throttle_filter), mixer, PWM, T200
        a_thr = control.lowpass_alpha(dt, THROTTLE_CUTOFF_HZ)
        thr_f = jnp.clip(s["throttle_f"] + a_thr * (s["throttle_in"] - s["throttle_f"]), 0.0, 1.0)
        thr_bi = jnp.clip(2.0 * (thr_f - 0.5), -1.0, 1.0)             # get_throttle_bidirectional
        u, lim = mixer.mix(rpy[0], rpy[1], rpy[2], thr_bi, s["forward"], s["lateral"], directions)
        pwm = mixer.thrust_to_pwm(u, p.MOT_PWM_MIN, p.MOT_PWM_MAX)
        f = t200.t200_thrust(pwm)
        tau = sp.matvec(T, f)                                         # τ_v = T f
        # 3a. attitude controller toward the reference (input_quaternion, attitude_controller_run_quat)
        q_t, w_t = attitude.input_quaternion(p, s["q_t"], s["w_t"], ref.quat, ref.nu[3:], dt, smooth)
        w_body, q_t = attitude.run_quat(p, q_t, w_t, x.quat, gyro, dt, smooth)
        # 3b. the reference as guided mode's position/velocity/acceleration target, NEU cm
        R_d = sp.quat_to_rot(ref.quat)
        a_ref = sp.matvec(R_d, ref.nu_dot[:3] + sp.cross(ref.nu[3:], ref.nu[:3]))   # d/dt (R_d v_d) [m/s²] NED
        v_ned = _ned_velocity(x)
        climb = -v_ned[2] * 100.0
        dts = jnp.where(dt > 0, dt, 1.0)
        accel_up = jnp.where(first, 0.0, (climb - s["climb_prev"]) / dts)
        # 3c. depth (input_pos_vel_accel_z, update_z_controller)
        thr, z_state = position.depth(p, s, -ref.p[2] * 100.0, -ref.p_dot[2] * 100.0, -a_ref[2] * 100.0,
                                      -x.p[2] * 100.0, climb, accel_up, dt, lim["throttle_lower"],
                                      lim["throttle_upper"], first, smooth)
        # 3d. horizontal (input_pos_vel_accel_xy, update_xy_controller, translate_pos_control_rp)
        yaw = sp.quat_to_euler(x.quat)[2]
        fwd, lat, xy_state = position.horizontal(p, s, ref.p[:2] * 100.0, ref.p_dot[:2] * 100.0, a_ref[:2] * 100.0,
                                                 x.p[:2] * 100.0, v_ned[:2] * 100.0, yaw, dt, first, smooth)
        new = {
            "q_t": q_t, "w_t": w_t, "w_body": w_body, "rate": rate, **z_state, **xy_state,
            "throttle_in": thr, "throttle_f": thr_f, "forward": fwd, "lateral": lat,
            "climb_prev": climb, "first": jnp.asarray(False),
        }
        return tau, new

    return Controller(init, step, spec=SPEC, kind="vehicle", name=NAME, doc=DOC)


make.spec = SPEC            # the gains table a registry reader can see without plant facts
make.name = NAME

__all__ = ["make", "SPEC", "PARAMS", "params", "control", "ac_pid", "attitude", "position", "shaping", "mixer", "t200"]
