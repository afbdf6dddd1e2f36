"""The `ardusub` controller against golden vectors worked out by hand from ArduPilot's
formulas (each test states its derivation and the source function), then one closed loop.

Sources (ArduPilot/ardupilot): libraries/AP_Math/control.cpp (sqrt_controller,
inv_sqrt_controller), AP_Math.cpp (calc_lowpass_alpha_dt), libraries/AC_PID/AC_PID.cpp
(update_all, update_i), AC_PID_Basic.cpp, AC_PID_2D.cpp, libraries/AC_AttitudeControl/
AC_AttitudeControl.cpp (input_shaping_*, thrust_vector_rotation_angles,
thrust_heading_rotation_angles, ang_vel_limit), AC_PosControl.cpp (update_z_controller),
libraries/AP_Motors/AP_Motors6DOF.cpp (SUB_FRAME_VECTORED_6DOF,
output_armed_stabilizing_vectored_6dof, calc_thrust_to_pwm).

Everything runs eagerly on tiny arrays in float64 (conftest) and must equal the hand values to
GOLDEN_TOL; the one closed loop (a heave-only point mass, no model compile) is one jit.
"""

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import uvms_jax as u
from uvms_jax import spatial as sp
from uvms_jax.controllers import Facts, Measurement, Reference, ardusub
from uvms_jax.controllers.ardusub import ac_pid, attitude, control, mixer, params, t200

from conftest import slow

ROOT = Path(__file__).resolve().parent.parent
GOLDEN_TOL = 1e-12          # float64 against values computed by hand: rounding only


def close(a, b):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=GOLDEN_TOL)


# --- sqrt controller (control.cpp) --------------------------------------------------

def test_sqrt_controller_regions():
    """p = 2, lim = 4: linear distance l = lim/p² = 1.
    e = 0.1 (|e| <= l): p e = 0.2.   e = 3: sqrt(2·4·(3 − 0.5)) = sqrt(20).   e = −3: −sqrt(20).
    At e = l both forms give 2 (value continuity). p = 0: sqrt(2·4·2) = 4. lim = 0: p e = 6."""
    sc = lambda e, p, a, dt=0.0: control.sqrt_controller(jnp.asarray(e), p, a, dt)
    close(sc(0.1, 2.0, 4.0), 0.2)
    close(sc(3.0, 2.0, 4.0), math.sqrt(20.0))
    close(sc(-3.0, 2.0, 4.0), -math.sqrt(20.0))
    close(sc(1.0, 2.0, 4.0), 2.0)
    close(sc(1.0 + 1e-9, 2.0, 4.0), 2.0 + 2e-9)          # slope p on both sides of l
    close(sc(2.0, 0.0, 4.0), 4.0)
    close(sc(-2.0, 0.0, 4.0), -4.0)
    close(sc(2.0, 3.0, 0.0), 6.0)
    close(sc(0.0, 2.0, 4.0), 0.0)


def test_sqrt_controller_overshoot_clamp_and_inverse():
    """dt > 0 clamps to |e|/dt: e = 0.01, p = 200, no limit, dt = 0.01: p e = 2 -> |e|/dt = 1;
    p = 2: 0.02 (not clamped). inv_sqrt_controller(sqrt(20), 2, 4): |v| >= lim/p = 2, so
    e = lim/(2p²) + v²/(2 lim) = 0.5 + 20/8 = 3 (the input of the sqrt test); v = 0.2 -> 0.1;
    p = 0: v²/(2 lim) = 20/8; lim = 0: v/p."""
    close(control.sqrt_controller(jnp.asarray(0.01), 200.0, 0.0, 0.01), 1.0)
    close(control.sqrt_controller(jnp.asarray(-0.01), 200.0, 0.0, 0.01), -1.0)
    close(control.sqrt_controller(jnp.asarray(0.01), 2.0, 0.0, 0.01), 0.02)
    close(control.inv_sqrt_controller(jnp.asarray(math.sqrt(20.0)), 2.0, 4.0), 3.0)
    close(control.inv_sqrt_controller(jnp.asarray(-math.sqrt(20.0)), 2.0, 4.0), -3.0)
    close(control.inv_sqrt_controller(jnp.asarray(0.2), 2.0, 4.0), 0.1)
    close(control.inv_sqrt_controller(jnp.asarray(math.sqrt(20.0)), 0.0, 4.0), 2.5)
    close(control.inv_sqrt_controller(jnp.asarray(3.0), 2.0, 0.0), 1.5)


def test_sqrt_controller_gradient_is_finite_everywhere():
    """No NaN from the unused branches (sqrt of a negative, 0/0) at e = 0, at l, with p = 0."""
    for e, p, a in ((0.0, 2.0, 4.0), (1.0, 2.0, 4.0), (0.0, 0.0, 4.0), (0.5, 2.0, 0.0)):
        g = jax.grad(lambda x: control.sqrt_controller(x[0], x[1], x[2], 0.01))(jnp.asarray([e, p, a]))
        assert np.all(np.isfinite(np.asarray(g)))


def test_lowpass_alpha_and_input_shaping():
    """calc_lowpass_alpha_dt: dt/(dt + 1/(2π f)): dt = 0.0025, f = 30 Hz -> 0.32030073339329784;
    f = 0 -> 1. input_shaping_ang_vel(0 -> 1, accel 10, dt 0.01, tc 0): the step α dt = 0.1;
    tc = 0.2: 0 + dt · sqrt_controller(1, 1/0.2, 0, dt) = 0.05 (inside ±0.1).
    input_shaping_angle(e = 0.5, tc = 0.15, accel 10): l = 10/(1/0.15)² = 0.225 < 0.5 ->
    sqrt(2·10·(0.5 − 0.1125)) = sqrt(7.75), then the accel step limits it to 0.1."""
    close(control.lowpass_alpha(0.0025, 30.0), 0.32030073339329784)
    close(control.lowpass_alpha(0.0025, 0.0), 1.0)
    close(control.input_shaping_ang_vel(0.0, 1.0, 10.0, 0.01, 0.0), 0.1)
    close(control.input_shaping_ang_vel(0.0, 1.0, 10.0, 0.01, 0.2), 0.05)
    close(control.input_shaping_ang_vel(0.0, 1.0, 0.0, 0.01, 0.0), 1.0)
    close(control.sqrt_controller(jnp.asarray(0.5), 1 / 0.15, 10.0, 0.0), math.sqrt(7.75))
    close(control.input_shaping_angle(0.5, 0.15, 10.0, 0.0, 0.0, 0.0, 0.01), 0.1)
    close(control.input_shaping_angle(0.5, 0.15, 10.0, 0.0, 0.0, 0.05, 0.01), 0.05)   # ATC_RATE_*_MAX


# --- AC_PID (AC_PID.cpp) ----------------------------------------------------------------

F_HALF = 1.0 / (2.0 * math.pi * 0.01)      # the cutoff [Hz] that gives α = 1/2 at dt = 0.01 (RC = dt)


def _pid(state, target, meas, limit=False, kp=0.5, ki=2.0, kd=0.01, imax=1.0, fltt=0.0, flte=0.0, fltd=0.0,
         pdmax=0.0, reset=False, dt=0.01):
    return ac_pid.pid_update(state, jnp.asarray(target), jnp.asarray(meas), dt, jnp.asarray(limit), kp, ki, kd,
                             imax, fltt, flte, fltd, pdmax, reset)


def test_ac_pid_reset_then_update():
    """kp 0.5, ki 2, kd 0.01, no filters, dt 0.01.
    First call (reset), target 1, y 0.2: T = 1, E = 0.8, D = 0, I = 2·0.8·0.01 = 0.016,
    out = 0.5·0.8 + 0.016 = 0.416.  Second, y 0.5: E = 0.5, D = (0.5 − 0.8)/0.01 = −30,
    I = 0.016 + 2·0.5·0.01 = 0.026, out = 0.25 − 0.3 + 0.026 = −0.024."""
    s0 = ac_pid.pid_init((), jnp.float64)
    out, s1 = _pid(s0, 1.0, 0.2, reset=True)
    close(out, 0.416)
    close([s1["target"], s1["error"], s1["derivative"], s1["integrator"]], [1.0, 0.8, 0.0, 0.016])
    out, s2 = _pid(s1, 1.0, 0.5)
    close(out, -0.024)
    close([s2["error"], s2["derivative"], s2["integrator"]], [0.5, -30.0, 0.026])


def test_ac_pid_each_filter():
    """From rest (T = E = D = I = 0), target 1, y 0, dt 0.01, one filter at a time set to the
    cutoff with α = 1/2 (RC = dt):
    FLTT: T = 0.5, E = 0.5, D = 0.5/0.01 = 50.   FLTE: T = 1, E = 0.5, D = 50.
    FLTD: T = 1, E = 1, D = 0.5 · (1/0.01) = 50.   ki = 0 -> I = 0."""
    s0 = ac_pid.pid_init((), jnp.float64)
    _, s = _pid(s0, 1.0, 0.0, ki=0.0, fltt=F_HALF)
    close([s["target"], s["error"], s["derivative"], s["integrator"]], [0.5, 0.5, 50.0, 0.0])
    _, s = _pid(s0, 1.0, 0.0, ki=0.0, flte=F_HALF)
    close([s["target"], s["error"], s["derivative"]], [1.0, 0.5, 50.0])
    _, s = _pid(s0, 1.0, 0.0, ki=0.0, fltd=F_HALF)
    close([s["target"], s["error"], s["derivative"]], [1.0, 1.0, 50.0])
    close(control.lowpass_alpha(0.01, F_HALF), 0.5)


def test_ac_pid_imax_limit_flag_and_pd_max():
    """update_i: I = 0.99 + 2·1·0.01 = 1.01 -> IMAX 1.  With the limit flag, I (0.5) and E (> 0)
    of one sign: held at 0.5; E < 0 (shrinking): 0.5 − 2·1·0.01 = 0.48; I < 0, E > 0: grows back
    toward 0. PDMX 0.5: P = 1·2 = 2 scaled to 0.5 (D = 0), I (0) added after."""
    base = {"target": jnp.asarray(0.0), "error": jnp.asarray(0.0), "derivative": jnp.asarray(0.0)}
    _, s = _pid({**base, "integrator": jnp.asarray(0.99)}, 1.0, 0.0, kd=0.0)
    close(s["integrator"], 1.0)
    _, s = _pid({**base, "integrator": jnp.asarray(0.5)}, 1.0, 0.0, limit=True, kd=0.0)
    close(s["integrator"], 0.5)
    _, s = _pid({**base, "integrator": jnp.asarray(0.5)}, -1.0, 0.0, limit=True, kd=0.0)
    close(s["integrator"], 0.48)
    _, s = _pid({**base, "integrator": jnp.asarray(-0.5)}, 1.0, 0.0, limit=True, kd=0.0)
    close(s["integrator"], -0.48)
    out, s = _pid({**base, "integrator": jnp.asarray(0.0)}, 2.0, 0.0, kp=1.0, ki=0.0, kd=0.0, pdmax=0.5)
    close(out, 0.5)


def test_ac_pid_basic_and_2d_limits():
    """AC_PID_Basic (PSC_VELZ): the integrator holds when the limit on the error's side is set:
    E = 1 > 0 with limit_pos: I stays 0.3; with limit_neg only: 0.3 + 2·1·0.01 = 0.32;
    out = kp E + I + kff target = 0.5 + 0.32 + 0.1·1.
    AC_PID_2D (PSC_VELXY): ΔI = ki E dt = (0.02, 0.02); limit (1, 0): ΔI·limit > 0 -> dropped;
    limit (−1, 0): added; |I| limited to IMAX: (3, 4) -> (0.6, 0.8) for IMAX 1."""
    s = {"target": jnp.asarray(0.0), "error": jnp.asarray(0.0), "derivative": jnp.asarray(0.0),
         "integrator": jnp.asarray(0.3)}
    args = (0.01,)
    _, s1 = ac_pid.basic_update(s, 1.0, 0.0, *args, jnp.asarray(False), jnp.asarray(True), 0.5, 2.0, 0.0, 0.1, 10.0,
                                0.0, 0.0)
    close(s1["integrator"], 0.3)
    out, s2 = ac_pid.basic_update(s, 1.0, 0.0, *args, jnp.asarray(True), jnp.asarray(False), 0.5, 2.0, 0.0, 0.1, 10.0,
                                  0.0, 0.0)
    close(s2["integrator"], 0.32)
    close(out, 0.5 + 0.32 + 0.1)
    s2d = ac_pid.pid_init((2,), jnp.float64)
    one = jnp.asarray([1.0, 1.0])
    _, a = ac_pid.pid2d_update(s2d, one, jnp.zeros(2), 0.01, jnp.asarray([1.0, 0.0]), 0.5, 2.0, 0.0, 0.0, 10.0, 0.0, 0.0)
    close(a["integrator"], [0.0, 0.0])
    _, b = ac_pid.pid2d_update(s2d, one, jnp.zeros(2), 0.01, jnp.asarray([-1.0, 0.0]), 0.5, 2.0, 0.0, 0.0, 10.0, 0.0, 0.0)
    close(b["integrator"], [0.02, 0.02])
    big = {**s2d, "integrator": jnp.asarray([3.0, 4.0])}
    _, c = ac_pid.pid2d_update(big, jnp.zeros(2), jnp.zeros(2), 0.01, jnp.zeros(2), 0.5, 2.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    close(c["integrator"], [0.6, 0.8])


# --- quaternion thrust / heading split (AC_AttitudeControl.cpp) ----------------------------

def _q(rpy):
    return sp.euler_to_quat(jnp.asarray(rpy, jnp.float64))


def test_thrust_heading_split():
    """q_b = I, q_t = Rz(0.3) Rx(0.2) (zyx Euler roll 0.2, yaw 0.3). The target thrust vector
    t = Rz(0.3) Rx(0.2) (0, 0, −1) = (−sin0.3 sin0.2, cos0.3 sin0.2, −cos0.2), b = (0, 0, −1):
    b × t = sin0.2 (cos0.3, sin0.3, 0), θ = 0.2, so e_xy = 0.2 (cos0.3, sin0.3). The rotation
    about that axis is Rz(0.3) Rx(0.2) Rz(−0.3); what remains, R_c⁻¹ R_t = Rz(0.3): e_z = 0.3.
    Pure yaw 0.3: e = (0, 0, 0.3), θ = 0; pure roll 0.2: e = (0.2, 0, 0), θ = 0.2."""
    e, _, th = attitude.thrust_vector_rotation_angles(_q([0.2, 0.0, 0.3]), _q([0.0, 0.0, 0.0]))
    close(e, [0.2 * math.cos(0.3), 0.2 * math.sin(0.3), 0.3])
    close(th, 0.2)
    e, _, th = attitude.thrust_vector_rotation_angles(_q([0.0, 0.0, 0.3]), _q([0.0, 0.0, 0.0]))
    close(e, [0.0, 0.0, 0.3])
    close(th, 0.0)
    e, _, th = attitude.thrust_vector_rotation_angles(_q([0.2, 0.0, 0.0]), _q([0.0, 0.0, 0.0]))
    close(e, [0.2, 0.0, 0.0])
    # the same in a rotated body: q_b = yaw 1.0, q_t = q_b ⊗ Rx(0.2): the error is body roll 0.2
    qb = _q([0.0, 0.0, 1.0])
    e, _, th = attitude.thrust_vector_rotation_angles(sp.quat_multiply(qb, _q([0.2, 0.0, 0.0])), qb)
    close(e, [0.2, 0.0, 0.0])
    close(th, 0.2)


def test_heading_error_limit():
    """Sub defaults: a_h = constrain(110000 cdeg/s² / 2, 10, 120 deg/s²) = 120 deg/s²;
    inv_sqrt_controller(1/0.18, 6, a_h) = a_h/(2·36) + (1/0.18)²/(2 a_h) ≈ 7.4 rad > 45°, so the
    limit is 45° = π/4: a 1 rad heading error is cut to π/4 and the target turned to match
    (q_t = q_b ⊗ exp(π/4 ẑ))."""
    p = params.SPEC.defaults(0)
    close(attitude.heading_error_max(p), math.pi / 4)
    e, q_t, _ = attitude.thrust_heading_rotation_angles(p, _q([0.0, 0.0, 1.0]), _q([0.0, 0.0, 0.0]))
    close(e, [0.0, 0.0, math.pi / 4])
    close(q_t, _q([0.0, 0.0, math.pi / 4]))


def test_ang_vel_limit_and_angle_loop():
    """ang_vel_limit: roll and pitch limits both set: (3, 4)/(1, 1) has length 5 -> (0.6, 0.8);
    yaw clipped to 2; roll limit alone (pitch 0): x clipped, y free.
    Angle loop, Sub defaults: roll accel limit 110000 cdeg/s² / 2 = 550 deg/s² (inside 40..720),
    P = 6: l = a/36; e = 0.01 rad is linear: 0.06 rad/s."""
    close(attitude.ang_vel_limit(jnp.asarray([3.0, 4.0, 5.0]), jnp.asarray([1.0, 1.0, 2.0])), [0.6, 0.8, 2.0])
    close(attitude.ang_vel_limit(jnp.asarray([3.0, 4.0, 5.0]), jnp.asarray([1.0, 0.0, 0.0])), [1.0, 4.0, 5.0])
    p = params.SPEC.defaults(0)
    w = attitude.ang_vel_from_att_error(p, jnp.asarray([0.01, 0.0, 0.0]), 0.0025)
    close(w, [0.06, 0.0, 0.0])
    a = 550.0 * math.pi / 180.0
    e = 1.0                                                # beyond l = a/36 ≈ 0.267
    w = attitude.ang_vel_from_att_error(p, jnp.asarray([e, 0.0, 0.0]), 0.0025)
    close(w[0], math.sqrt(2.0 * a * (e - 0.5 * a / 36.0)))


# --- mixer, PWM, T200 (AP_Motors6DOF.cpp, t200.csv) ----------------------------------------

ONES = jnp.ones(8)


def test_mixer_unit_inputs():
    """Each input alone at +1 (directions +1): u = that input's factor column (no group exceeds
    1, so nothing is normalised); roll -> motors 5-8 (1, −1, 1, −1), throttle -> (−1, −1, −1, −1),
    forward -> motors 1-4 (−1, −1, 1, 1), ..."""
    names = ("roll", "pitch", "yaw", "throttle", "forward", "lateral")
    for k, name in enumerate(names):
        x = [0.0] * 6
        x[k] = 1.0
        u_, lim = mixer.mix(*[jnp.asarray(v) for v in x], ONES)
        close(u_, mixer.FACTORS[:, k])
        assert bool(lim["throttle_upper"]) == (name == "throttle")


def test_mixer_saturation_and_normalisation():
    """roll 1 + throttle 1: rpt = (0, −2, 0, −2) on motors 5-8, m_rpt = 2 -> (0, −1, 0, −1);
    yaw 1 + forward 1: yfl = (0, −2, 0, 2) on 1-4, m_yfl = 2 -> (0, −1, 0, 1). The groups are
    normalised apart: all four inputs together give both results at once. roll 0.5 + throttle
    0.5: max |rpt| = 1 -> no scaling. A reversed motor (d_1 = −1) flips u_1 only. Throttle 1.2
    is clipped to 1 and raises throttle_upper; −1 raises throttle_lower."""
    z = jnp.asarray(0.0)
    u_, _ = mixer.mix(jnp.asarray(1.0), z, z, jnp.asarray(1.0), z, z, ONES)
    close(u_, [0, 0, 0, 0, 0, -1, 0, -1])
    u_, _ = mixer.mix(z, z, jnp.asarray(1.0), z, jnp.asarray(1.0), z, ONES)
    close(u_, [0, -1, 0, 1, 0, 0, 0, 0])
    u_, _ = mixer.mix(jnp.asarray(1.0), z, jnp.asarray(1.0), jnp.asarray(1.0), jnp.asarray(1.0), z, ONES)
    close(u_, [0, -1, 0, 1, 0, -1, 0, -1])
    u_, _ = mixer.mix(jnp.asarray(0.5), z, z, jnp.asarray(0.5), z, z, ONES)
    close(u_, [0, 0, 0, 0, 0, -1, 0, -1])
    d = ONES.at[0].set(-1.0)
    u_, _ = mixer.mix(z, z, z, z, jnp.asarray(0.5), z, d)
    close(u_, [0.5, -0.5, 0.5, 0.5, 0, 0, 0, 0])
    u_, lim = mixer.mix(z, z, z, jnp.asarray(1.2), z, z, ONES)
    close(u_, [0, 0, 0, 0, -1, -1, -1, -1])
    assert bool(lim["throttle_upper"]) and not bool(lim["throttle_lower"])
    _, lim = mixer.mix(z, z, z, jnp.asarray(-1.0), z, z, ONES)
    assert bool(lim["throttle_lower"])


def test_directions_from_the_preset_and_a_wrong_frame():
    """The preset's thrusters (docs/models.md §4.2) against ArduSub's factors: motor 1 (FR)
    has forward −1, lateral +1, yaw +1 but pushes (+X, −Y, −N): direction −1; vertical 6 (FL)
    has throttle −1 (up), roll −1, pitch −1 and pushes +Z (down), −K, −M: direction +1; ...
    A frame with two horizontal thrusters swapped is not the vectored-6DOF layout."""
    T = np.asarray(u.load_preset("bluerov2_heavy_alpha5").actuators.allocation, float)
    np.testing.assert_array_equal(mixer.directions_from(T), [-1, -1, -1, -1, -1, 1, 1, -1])
    np.testing.assert_allclose(mixer.HEAVY_ALLOCATION, T, atol=1e-7)
    with pytest.raises(ValueError, match="thruster 1"):
        mixer.directions_from(T[:, [1, 0, 2, 3, 4, 5, 6, 7]])
    with pytest.raises(ValueError, match="8 thrusters"):
        mixer.directions_from(T[:, :6])


def test_pwm_and_t200():
    """calc_thrust_to_pwm: 1500 + 400 u in [MOT_PWM_MIN, MOT_PWM_MAX]: 0.5 -> 1700, −1 -> 1100,
    1 -> 1900 (1800 with MOT_PWM_MAX 1800). T200 16 V (t200.csv): 1100 µs −9 lbf = −40.03398 N,
    1500 µs 0 (dead band 1480..1520), 1535 µs halfway between 0.13 and 0.25 lbf = 0.19 lbf
    = 0.8451618 N, 1900 µs 11.23 lbf = 49.9535106 N, beyond the table the end value."""
    close(mixer.thrust_to_pwm(jnp.asarray([0.5, -1.0, 1.0, 0.0])), [1700, 1100, 1900, 1500])
    close(mixer.thrust_to_pwm(jnp.asarray(1.0), 1100.0, 1800.0), 1800.0)
    close(t200.t200_thrust(jnp.asarray([1100.0, 1500.0, 1480.0, 1520.0, 1535.0, 1900.0, 2000.0])),
          [-9.0 * 4.44822, 0.0, 0.0, 0.0, 0.19 * 4.44822, 11.23 * 4.44822, 11.23 * 4.44822])


# --- the controller: init, first steps (float64) ----------------------------------------

def _ref(p, quat=(1.0, 0.0, 0.0, 0.0), n=4):
    z = jnp.zeros(n)
    return Reference(p=jnp.asarray(p, jnp.float64), quat=jnp.asarray(quat, jnp.float64), nu=jnp.zeros(6),
                     nu_dot=jnp.zeros(6), p_dot=jnp.zeros(3), q=z, qd=z, qdd=z)


def _meas(p=(0.0, 0.0, 1.0), nu=(0.0,) * 6):
    return Measurement(state=u.State.make(p=p, nu=nu, n=4), tau_applied=jnp.zeros(10))


def _heavy():
    from sweeps.config.controllers import facts_of
    return ardusub.make(facts_of(u.load_preset("bluerov2_heavy_alpha5"), 0.0025))


def test_controller_at_rest_on_its_reference_commands_nothing():
    """Vehicle at its reference, at rest: every error is 0, throttle stays at hover 0.5, the
    thrusters at 1500 µs, τ = 0 exactly."""
    c = _heavy()
    g = c.spec.defaults(4)
    s = c.init(g, None, _meas(), _ref([0.0, 0.0, 1.0]))
    for _ in range(2):
        tau, s = c.step(g, s, None, _meas(), _ref([0.0, 0.0, 1.0]), 0.0025)
        close(tau, np.zeros(6))
    close(s["throttle_in"], 0.5)


def test_controller_first_step_of_a_depth_step():
    """1 m deeper (z_ref = 2 m, z = 1 m: alt_in = −200 cm, alt = −100 cm NEU), Sub defaults,
    dt 0.0025. The shaped target starts at the vehicle (init_z_controller) and does not move in
    the first period (v = a = 0); its new acceleration (shape_pos_vel_accel, WPNAV_SPEED_DN 150,
    WPNAV_SPEED_UP 250, WPNAV_ACCEL_Z 100, PSC_JERK_Z 50 m/s³ = 5000 cm/s³): e = −100 < 0 so
    a_lim = 100, K_v = ½·5000/100 = 25, a_tc = 50, l = 50/625 = 0.08:
    v_t = −sqrt(2·50·(100 − 0.04)) = −sqrt(9996) (inside −150..250); shape_vel_accel: K_a = 50,
    l = 2, −sqrt(2·5000·(sqrt(9996) − 1)) -> constrained to −100; jerk step 5000·0.0025 = 12.5:
    a_d = −12.5. update_z_controller: e_z = 0, v_t = 0, PSC_VELZ (reset): 0; a_t = 0 + a_d;
    PSC_ACCZ (reset, a = 0): E = −12.5, I = 0.1·(−12.5)·0.0025 = −0.003125,
    out = 0.5·(−12.5) − 0.003125 = −6.253125; throttle = 0.5 − 0.006253125 = 0.493746875.
    The next period's throttle filter: 0.5 + α (0.493746875 − 0.5), α = lowpass(0.0025, 2 Hz)."""
    c = _heavy()
    g = c.spec.defaults(4)
    m, r = _meas(), _ref([0.0, 0.0, 2.0])
    s = c.init(g, None, m, r)
    close([s["z_pos"], s["z_vel"], s["z_acc"]], [-100.0, 0.0, 0.0])
    _, s = c.step(g, s, None, m, r, 0.0025)
    close([s["z_pos"], s["z_vel"], s["z_acc"]], [-100.0, 0.0, -12.5])
    close(s["accz"]["error"], -12.5)
    close(s["accz"]["integrator"], -0.003125)
    close(s["throttle_in"], 0.493746875)
    _, s = c.step(g, s, None, m, r, 0.0025)
    close(s["throttle_f"], 0.5 + control.lowpass_alpha(0.0025, 2.0) * (0.493746875 - 0.5))


def test_target_shaping():
    """control.cpp update_pos_vel_accel: p 0, v 10, a 4, dt 0.5: Δp = 5 + 0.5 -> 5.5, v 12; with
    limit +1 and a positive position and velocity error both steps are dropped (0, 10); with
    v = −10 the velocity step 2 is kept (it reduces |v|: −8) and Δp = −4.5 (against the limit).
    shape_accel: the jerk step j dt. shape_pos_vel_accel_xy toward (100, 0) cm from rest,
    WPNAV_SPEED 100, WPNAV_ACCEL 250, jerk 500, dt 0.0025: K_v = ½·500/250 = 1, a_tc = 125,
    |e| = 100 <= l = 125: v_t = 100 (= the speed limit); shape_vel_accel_xy: K_a = 2, l = 125,
    a_t = 200 along x (inside 250); jerk step 500·0.0025 = 1.25: a = (1.25, 0)."""
    from uvms_jax.controllers.ardusub import shaping
    close(shaping.update_pos_vel_accel(0.0, 10.0, 4.0, 0.5, 0.0, 0.0, 0.0), [5.5, 12.0])
    close(shaping.update_pos_vel_accel(0.0, 10.0, 4.0, 0.5, 1.0, 1.0, 1.0), [0.0, 10.0])
    close(shaping.update_pos_vel_accel(0.0, -10.0, 4.0, 0.5, 1.0, 1.0, 1.0), [-4.5, -8.0])
    close(shaping.shape_accel(100.0, 0.0, 5000.0, 0.0025), 12.5)
    close(shaping.shape_pos_vel_accel(-200.0, 0.0, 0.0, -100.0, 0.0, 0.0, -150.0, 250.0, -100.0, 100.0, 5000.0,
                                      0.0025), -12.5)
    z2 = jnp.zeros(2)
    a = shaping.shape_pos_vel_accel_xy(jnp.asarray([100.0, 0.0]), z2, z2, z2, z2, z2, 100.0, 250.0, 500.0, 0.0025)
    close(a, [1.25, 0.0])
    p = params.SPEC.defaults(0)
    from uvms_jax.controllers.ardusub import position
    # jerk_xy: PSC_JERK_XY 5 m/s³ = 500 cm/s³ against 0.5 sqrt(250 · 1100°/s² · g) ≈ 1085: 500
    close(position.jerk_xy(p), 500.0)


def test_registry_entry_and_spec():
    """`ardusub` is a factory in the registry with its spec on it (gains tables read it without
    plant facts); a model without thrusters gets the Heavy's allocation; the gains are ArduSub's
    names with the Sub defaults (PSC_VELXY_P 6 from Sub's defaults table) and FF untuned."""
    from uvms_jax.controllers import REGISTRY, instantiate
    assert REGISTRY["ardusub"] is ardusub.make and ardusub.make.spec is params.SPEC
    c = instantiate(REGISTRY["ardusub"], Facts(n_joints=6))
    assert c.kind == "vehicle" and c.name == "ardusub"
    c.spec.check(6)
    g = params.SPEC.defaults(0)
    assert float(g.PSC_VELXY_P) == 6.0 and float(g.ATC_ANG_RLL_P) == 6.0 and float(g.ATC_ACCEL_Y_MAX) == 110000.0
    assert not params.SPEC["ATC_RAT_RLL_FF"].tuned and params.SPEC["ATC_RAT_RLL_P"].tuned
    assert all(len(n) <= 16 for n in params.NAMES)
    with pytest.raises(ValueError, match="8 thrusters"):
        ardusub.make(Facts(n_joints=0, n_thrusters=6, allocation=tuple(map(tuple, np.eye(6)))))


# --- closed loop: heave of a point mass under a constant weight excess ----------------------

def test_depth_loop_with_and_without_integrator():
    """A heave-only plant (m = 32 kg incl. added mass, linear damping 33 N s/m, 9.6 N net heavy:
    the preset's numbers, docs/models.md §5.3) driven by the controller's Z force, 1 m depth
    step, 20 s at 100 Hz, both gain sets in one vmapped program. With PSC_ACCZ_I (Sub default)
    the depth error goes to ~0; with PSC_ACCZ_I = 0 the 9.6 N stays as an offset: the accel
    loop then needs an acceleration error a_err with 0.001·0.5·a_err·(thrust per unit throttle)
    = 9.6 N, i.e. a steady depth error below the vehicle (positive z error)."""
    c = _heavy()
    g0 = c.spec.defaults(4)
    g1 = jax.tree_util.tree_map(lambda x: x, g0)
    import dataclasses
    g1 = dataclasses.replace(g1, PSC_ACCZ_I=jnp.asarray(0.0))
    gains = jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), g0, g1)
    m, d, w_excess, dt, n = 32.186, 33.0, 9.6, 0.01, 2000
    ref = _ref([0.0, 0.0, 2.0])

    def run(g):
        meas0 = _meas()
        s = c.init(g, None, meas0, ref)

        def body(carry, _):
            z, w, s = carry
            meas = _meas(p=jnp.stack([0.0, 0.0, z]), nu=jnp.stack([0.0, 0.0, w, 0.0, 0.0, 0.0]))
            tau, s = c.step(g, s, None, meas, ref, dt)
            w = w + dt * (tau[2] + w_excess - d * w) / m          # m ẇ = τ_z + (W − B) − d w
            return (z + dt * w, w, s), z
        (z, w, _), zs = jax.lax.scan(body, (jnp.asarray(1.0), jnp.asarray(0.0), s), None, length=n)
        return zs

    zs = np.asarray(jax.jit(jax.vmap(run))(gains))
    with_i, without_i = zs[0], zs[1]
    assert abs(with_i[-1] - 2.0) < 0.01                          # integrator: no offset
    assert without_i[-1] - 2.0 > 0.02                            # no integrator: sits low (heavy)
    assert np.max(with_i) < 2.3                                  # settles without a large overshoot


def test_smooth_variant_is_close_to_the_exact_one():
    """make(facts, smooth=True) replaces the last clamps by smooth ones: on the first period of the
    depth step its throttle is within 1e-3 of the exact 0.493746875 (the clamps it softens are
    the shaping's acceleration limit and the sqrt controllers' |e|/dt bound)."""
    from sweeps.config.controllers import facts_of
    c = ardusub.make(facts_of(u.load_preset("bluerov2_heavy_alpha5"), 0.0025), smooth=True)
    g = c.spec.defaults(4)
    m, r = _meas(), _ref([0.0, 0.0, 2.0])
    _, s = c.step(g, c.init(g, None, m, r), None, m, r, 0.0025)
    assert abs(float(s["throttle_in"]) - 0.493746875) < 1e-3


# --- the whole vehicle: ArduSub's defaults on the BlueROV2 Heavy + Alpha 5 ---------------------

@slow("~80 s of CI: two uvms simulate runs of the BlueROV2 + Alpha 5 at 400 Hz (two compiles); the "
      "depth loop's steady state is checked meanwhile by test_depth_loop_with_and_without_integrator")
def test_default_parameters_settle_a_depth_and_a_lateral_step(tmp_path, monkeypatch):
    """With the Sub defaults, a 1 m depth step and a 2 m lateral step (the mission files
    docs/examples/missions/bluerov2_{depth,lateral}_step.toml, 400 Hz) settle to 2 % within the
    20 s run without any thruster pinned at its limit (benchmarks/ardusub_steps.py, whose
    figures the closing note of issue 29 quotes: measured 9.4 s and 15.6 s, 0.0 % at a limit)."""
    import importlib.util
    monkeypatch.setenv("UVMS_NO_CACHE", "1")                 # the children leave the user's cache alone
    spec = importlib.util.spec_from_file_location("ardusub_steps", ROOT / "benchmarks" / "ardusub_steps.py")
    steps = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(steps)
    for name in steps.STEPS:
        r = steps.run_step(name, tmp_path)
        assert r["settled"] and not r["diverged"], r
        assert r["settle_2pct_s"] < 20.0 and abs(r["final_error_m"]) < 0.02 * r["size_m"], r
        assert r["worst_thruster_at_limit"] <= steps.PINNED, r
