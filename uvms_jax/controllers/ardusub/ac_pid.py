"""ArduPilot's PID objects (libraries/AC_PID/): AC_PID, AC_PID_Basic, AC_PID_2D, AC_P_1D, AC_P_2D.

AC_PID.update_all(target, measurement, dt, limit)  (AC_PID.cpp, the rate loops and PSC_ACCZ):

    first call (reset):  T = target,  E = T − y,  D = 0
    else:                T ← T + α_T (target − T)                          α_X = calc_lowpass_alpha_dt(dt, FLTX)
                         E ← E + α_E ((T − y) − E)
                         D ← D + α_D ((E − E_last)/dt − D)
    update_i:            I ← constrain(I + KI E dt, −IMAX, IMAX)   unless `limit` and the step would grow |I|
                         (I = 0 when KI = 0)
    out = P + D + I,     P = KP E, D_out = KD D, scaled together to |P + D| <= PDMX when PDMX > 0
    FF  = KFF T          (get_ff: added by the caller where the source does)

AC_PID_Basic (PSC_VELZ): the error filter only, no target filter; the integrator is held when
the limit on the side of the error's sign is set; out = KP E + I + KD D + KFF target.
AC_PID_2D (PSC_VELXY): AC_PID_Basic on NE vectors; the integrator step is dropped when it
points along the limit vector; |I| <= IMAX.

State is a dict of arrays (the carry); `reset` (a 0-d bool) selects the first-call branch.
The slew-rate limiter (SMAX), the notch filters and D_FF are not modelled (their Sub defaults
are off).
"""

from __future__ import annotations

import jax.numpy as jnp

from .control import clamp, limit_length, lowpass_alpha


def pid_init(shape=(), dtype=None):
    """AC_PID state: filtered target T, error E, derivative D, integrator I (shape each)."""
    z = jnp.zeros(shape, dtype)
    return {"target": z, "error": z, "derivative": z, "integrator": z}


def _integrate(I, E, ki, imax, dt, limit, smooth=False):
    """AC_PID::update_i: I + KI E dt clamped to ±IMAX, only shrinking while `limit` is set;
    0 when KI = 0."""
    may = (~limit) | ((I > 0) & (E < 0)) | ((I < 0) & (E > 0))          # grow only when not limited
    grown = clamp(I + E * ki * dt, -imax, imax, smooth)
    I_new = jnp.where(may & (dt > 0), grown, I)
    return jnp.where(ki != 0, I_new, jnp.zeros_like(I))


def pid_update(state, target, measurement, dt, limit, kp, ki, kd, imax, fltt, flte, fltd, pdmax=0.0,
               reset=False, smooth=False):
    """AC_PID::update_all (module notes) -> (P + D + I, new state). `limit` (bool, broadcast)
    is the motors' saturation flag for the integrator."""
    T0, E0, D0 = state["target"], state["error"], state["derivative"]
    T = T0 + lowpass_alpha(dt, fltt) * (target - T0)                # T ← T + α_T (target − T)
    E = E0 + lowpass_alpha(dt, flte) * ((T - measurement) - E0)     # E ← E + α_E ((T − y) − E)
    dts = jnp.where(dt > 0, dt, 1.0)
    D = jnp.where(dt > 0, D0 + lowpass_alpha(dt, fltd) * ((E - E0) / dts - D0), D0)   # D ← D + α_D (Ė − D)
    T = jnp.where(reset, target, T)
    E = jnp.where(reset, target - measurement, E)
    D = jnp.where(reset, jnp.zeros_like(D), D)
    I = _integrate(state["integrator"], E, ki, imax, dt, jnp.asarray(limit), smooth)
    P_out, D_out = E * kp, D * kd
    pd = jnp.abs(P_out + D_out)
    over = (pdmax > 0) & (pd > pdmax)
    scale = jnp.where(over, pdmax / jnp.where(over, pd, 1.0), 1.0)  # |P + D| <= PDMX
    out = (P_out + D_out) * scale + I
    return out, {"target": T, "error": E, "derivative": D, "integrator": I}


def basic_update(state, target, measurement, dt, limit_neg, limit_pos, kp, ki, kd, kff, imax, flte, fltd,
                 reset=False, smooth=False):
    """AC_PID_Basic::update_all (PSC_VELZ) -> (KP E + I + KD D + KFF target, new state)."""
    E0, D0 = state["error"], state["derivative"]
    E = E0 + lowpass_alpha(dt, flte) * ((target - measurement) - E0)   # E ← E + α_E ((r − y) − E)
    dts = jnp.where(dt > 0, dt, 1.0)
    D = jnp.where(dt > 0, D0 + lowpass_alpha(dt, fltd) * ((E - E0) / dts - D0), D0)
    E = jnp.where(reset, target - measurement, E)
    D = jnp.where(reset, jnp.zeros_like(D), D)
    I0 = state["integrator"]
    hold = (limit_neg & (E < 0)) | (limit_pos & (E > 0))              # saturated on the error's side
    I = jnp.where(hold, I0, clamp(I0 + E * ki * dt, -imax, imax, smooth))
    I = jnp.where(ki != 0, I, jnp.zeros_like(I))
    out = E * kp + I + D * kd + target * kff
    return out, {"target": jnp.asarray(target) * jnp.ones_like(E), "error": E, "derivative": D, "integrator": I}


def pid2d_update(state, target, measurement, dt, limit, kp, ki, kd, kff, imax, flte, fltd, reset=False):
    """AC_PID_2D::update_all (PSC_VELXY) on NE vectors (2,) -> (KP E + I + KD D + KFF target, state);
    `limit` (2,) is the limit vector (0: none)."""
    E0, D0 = state["error"], state["derivative"]
    E = E0 + lowpass_alpha(dt, flte) * ((target - measurement) - E0)
    dts = jnp.where(dt > 0, dt, 1.0)
    D = jnp.where(dt > 0, D0 + lowpass_alpha(dt, fltd) * ((E - E0) / dts - D0), D0)
    E = jnp.where(reset, target - measurement, E)
    D = jnp.where(reset, jnp.zeros_like(D), D)
    dI = E * ki * dt                                                  # ΔI = KI E dt
    along = (jnp.sum(limit * limit) > 0) & (jnp.sum(dI * limit) > 0)  # would push into the limit
    I, _ = limit_length(state["integrator"] + jnp.where(along, jnp.zeros_like(dI), dI), imax)
    out = E * kp + I + D * kd + target * kff
    return out, {"target": target, "error": E, "derivative": D, "integrator": I}


def p1d_error_limits(kp, d1_max, out_min, out_max):
    """AC_P_1D::set_limits: the error band [inv_sqrt(out_min), inv_sqrt(out_max)] that keeps the
    output inside [out_min, out_max] (out_min <= 0 <= out_max; 0 = no limit on that side)."""
    from .control import inv_sqrt_controller
    return inv_sqrt_controller(out_min, kp, d1_max), inv_sqrt_controller(out_max, kp, d1_max)
