"""ArduPilot's shared control maths (libraries/AP_Math/control.cpp, AP_Math.cpp), traced.

    sqrt_controller(e, p, a, dt)     the square-root controller: linear p e near 0, sqrt(2 a (|e| - a/(2 p²)))
                                     beyond the linear distance a/p², limited to |e|/dt
    inv_sqrt_controller(v, p, a)     the error that gives the output v
    input_shaping_ang_vel, input_shaping_angle    AC_AttitudeControl's input shapers (ATC_INPUT_TC)
    lowpass_alpha(dt, f)             calc_lowpass_alpha_dt: dt / (dt + 1/(2π f)), 1 when f <= 0
    limit_length, limit_accel_xy     Vector2f::limit_length and limit_accel_xy (cross-track first)

All functions take arrays that broadcast (scalars, or the three body axes at once) and are
free of NaN gradients: every square root and division of an unused branch sees a safe
argument (the double-`where` idiom). `smooth=True` replaces the last clamps by smooth
ones (`smooth_clip`) for gradient tuning; the exact forms are the default and are what the
golden tests check. ArduPilot's C++ is float32; the functions here run in the dtype given.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

SMOOTH_WIDTH = 1e-3     # relative width of the smooth clamp's corners


def smooth_clip(x, lo, hi, width=SMOOTH_WIDTH):
    """A differentiable clip: lo + s(x − lo) − s(x − hi), s(z) = w log(1 + e^{z/w}),
    w = width (hi − lo) (ties to `actuators._clip`'s form)."""
    w = jnp.maximum(width * (hi - lo), 1e-12)
    s = lambda z: w * jnp.logaddexp(0.0, z / w)
    return lo + s(x - lo) - s(x - hi)


def clamp(x, lo, hi, smooth=False):
    """constrain_float(x, lo, hi) (AP_Math.h), or its smooth form."""
    return smooth_clip(x, lo, hi) if smooth else jnp.clip(x, lo, hi)


def safe_sqrt(x):
    """safe_sqrt (AP_Math.cpp): sqrt(max(x, 0)); the gradient at x <= 0 is 0, not inf."""
    pos = x > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, x, 1.0)), 0.0)


def wrap_pi(a):
    """wrap_PI: the angle in (−π, π]."""
    return a - 2.0 * math.pi * jnp.floor((a + math.pi) / (2.0 * math.pi))


def lowpass_alpha(dt, cutoff_hz):
    """calc_lowpass_alpha_dt (AP_Math.cpp): α = dt / (dt + RC), RC = 1/(2π f_c); α = 1 (no
    filter) for f_c <= 0 or dt <= 0."""
    on = (jnp.asarray(cutoff_hz) > 0) & (jnp.asarray(dt) > 0)
    rc = 1.0 / (2.0 * math.pi * jnp.where(on, cutoff_hz, 1.0))
    return jnp.where(on, dt / (dt + rc), 1.0)


def sqrt_controller(error, p, second_ord_lim, dt, smooth=False):
    """The square-root controller (control.cpp sqrt_controller): the correction rate for an
    error, its second derivative (acceleration) limited to `second_ord_lim`:

        lim <= 0:          r = p e
        p == 0:            r = sign(e) sqrt(2 lim |e|)
        otherwise:         l = lim / p²
                           r = p e                                   for |e| <= l
                           r = sign(e) sqrt(2 lim (|e| − l/2))       for |e| >  l
        dt > 0:            r = constrain(r, −|e|/dt, |e|/dt)           (no overshoot in one step)

    The hybrid is C¹ in e (value and slope agree at |e| = l). Broadcasts over its arguments."""
    e = jnp.asarray(error)
    sgn = jnp.sign(e)
    mag = jnp.abs(e)
    has_lim = second_ord_lim > 0
    has_p = p != 0
    lim = jnp.where(has_lim, second_ord_lim, 1.0)
    p_s = jnp.where(has_p, p, 1.0)
    linear_dist = lim / (p_s * p_s)                                  # l = lim / p²
    pure_sqrt = sgn * safe_sqrt(2.0 * lim * mag)                    # sqrt(2 lim |e|)
    hyb_sqrt = sgn * safe_sqrt(2.0 * lim * (mag - 0.5 * linear_dist))   # sqrt(2 lim (|e| − l/2))
    hybrid = jnp.where(mag > linear_dist, hyb_sqrt, e * p)
    rate = jnp.where(has_lim, jnp.where(has_p, hybrid, pure_sqrt), e * p)
    bound = mag / jnp.where(dt > 0, dt, 1.0)                         # |e| / dt
    limited = smooth_clip(rate, -bound, bound) if smooth else jnp.clip(rate, -bound, bound)
    return jnp.where(dt > 0, limited, rate)


def inv_sqrt_controller(output, p, d_max):
    """inv_sqrt_controller (control.cpp): the error e that makes sqrt_controller give `output`:

        d_max > 0, p == 0:   e = v² / (2 d_max)
        d_max <= 0, p != 0:  e = v / p
        both 0:              e = 0
        |v| < d_max / p:     e = v / p
        otherwise:           e = sign(v) (d_max/(2 p²) + v²/(2 d_max))"""
    v = jnp.asarray(output)
    has_d = jnp.asarray(d_max) > 0
    has_p = jnp.asarray(p) != 0
    d = jnp.where(has_d, d_max, 1.0)
    p_s = jnp.where(has_p, p, 1.0)
    linear = v / p_s
    stopping = 0.5 * d / (p_s * p_s) + v * v / (2.0 * d)
    both = jnp.where(jnp.abs(v) < d / p_s, linear, jnp.sign(v) * stopping)
    out = jnp.where(has_d & ~has_p, v * v / (2.0 * d), both)
    out = jnp.where(~has_d & has_p, linear, out)
    return jnp.where(~has_d & ~has_p, jnp.zeros_like(v), out)


def input_shaping_ang_vel(target_ang_vel, desired_ang_vel, accel_max, dt, input_tc, smooth=False):
    """AC_AttitudeControl::input_shaping_ang_vel: the rate target moved toward the desired rate,

        tc > 0:          desired ← target + dt sqrt_controller(desired − target, 1/max(tc, 0.01), 0, dt)
        accel_max > 0:   result = constrain(desired, target − accel_max dt, target + accel_max dt)"""
    tc_on = input_tc > 0
    kp = 1.0 / jnp.maximum(input_tc, 0.01)
    shaped = target_ang_vel + sqrt_controller(desired_ang_vel - target_ang_vel, kp, 0.0, dt, smooth) * dt
    desired = jnp.where(tc_on, shaped, desired_ang_vel)
    step = accel_max * dt                                             # Δω = α_max dt
    limited = clamp(desired, target_ang_vel - step, target_ang_vel + step, smooth)
    return jnp.where(accel_max > 0, limited, desired)


def input_shaping_angle(error_angle, input_tc, accel_max, target_ang_vel, desired_ang_vel, max_ang_vel, dt,
                        smooth=False):
    """AC_AttitudeControl::input_shaping_angle: the rate target that brings an angle error to 0
    with deceleration accel_max and an exponential tail of time constant tc:

        desired = ω_ff + sqrt_controller(e, 1/max(tc, 0.01), accel_max, dt)
        desired = constrain(desired, ±ω_max)               (ω_max > 0)
        result  = input_shaping_ang_vel(target, desired, accel_max, dt, 0)"""
    desired = desired_ang_vel + sqrt_controller(error_angle, 1.0 / jnp.maximum(input_tc, 0.01), accel_max, dt, smooth)
    desired = jnp.where(max_ang_vel > 0, clamp(desired, -max_ang_vel, max_ang_vel, smooth), desired)
    return input_shaping_ang_vel(target_ang_vel, desired, accel_max, dt, 0.0, smooth)


def norm(v, axis=0):
    """|v| along `axis` with a finite gradient at 0."""
    n2 = jnp.sum(v * v, axis=axis)
    pos = n2 > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, n2, 1.0)), 0.0)


def limit_length(v, max_length):
    """Vector2f::limit_length: v scaled to |v| <= max_length (max_length > 0), and whether it was."""
    n = norm(v)
    over = (n > max_length) & (max_length > 0)
    scale = jnp.where(over, max_length / jnp.where(over, n, 1.0), 1.0)
    return v * scale, over


def sqrt_controller_vec(error, p, second_ord_lim, dt, smooth=False):
    """The vector form (control.cpp): sqrt_controller on |e| along e's direction; 0 for e = 0."""
    n = norm(error)
    pos = n > 0
    n_s = jnp.where(pos, n, 1.0)
    r = sqrt_controller(n_s, p, second_ord_lim, dt, smooth)
    return jnp.where(pos, error * (r / n_s), jnp.zeros_like(error))


def limit_accel_xy(vel, accel, accel_max):
    """limit_accel_xy (control.cpp): accel (2,) limited to |a| <= accel_max, keeping the
    cross-track part (perpendicular to vel) first. Returns (accel, limited)."""
    too_big = (jnp.sum(accel * accel) > accel_max * accel_max) & (accel_max > 0)
    vn = norm(vel)
    moving = vn > 0
    u = vel / jnp.where(moving, vn, 1.0)                              # unit direction of travel
    a_dir = jnp.sum(u * accel)                                        # along-track
    a_cross = accel - u * a_dir                                       # cross-track
    a_cross_l, cross_over = limit_length(a_cross, accel_max)
    room = safe_sqrt(accel_max * accel_max - jnp.sum(a_cross_l * a_cross_l))
    a_dir_l = jnp.where(cross_over, 0.0, jnp.clip(a_dir, -room, room))
    along = a_cross_l + u * a_dir_l
    plain, _ = limit_length(accel, accel_max)
    limited = jnp.where(moving, along, plain)
    return jnp.where(too_big, limited, accel), too_big


__all__ = ["sqrt_controller", "inv_sqrt_controller", "input_shaping_ang_vel", "input_shaping_angle",
           "lowpass_alpha", "safe_sqrt", "limit_length", "limit_accel_xy", "sqrt_controller_vec", "wrap_pi", "clamp",
           "smooth_clip", "norm"]
