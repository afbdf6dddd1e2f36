"""Controllers that command thrusters: a "thrusters" controller returns the thrust f (m,) [N]
of each of the model's m thrusters (in its allocation order, e.g. an autopilot's motor mixer);
`as_wrench` runs it as a "vehicle" controller,

    τ_v = T f                                  T: the allocation matrix (6 × m), FRD body axes,

so that every command (and `common.combine` with the joint controller) takes it unchanged.
The plant then allocates τ_v to its thrusters again (`actuators.command`: f' = T⁺ τ_v, with
the deadband, the limits and the lag): the wrench is the same (T T⁺ = I), and f' = f
wherever f has no part in the null space of T (always with m = 6 independent thrusters).
With more thrusters than axes (the BlueROV2 Heavy: m = 8) a null-space part of f, which
moves nothing, is dropped, and the limits act on f' — the least-norm thrusts of the same
wrench — rather than on f.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp

from .base import Controller


def as_wrench(ctrl: Controller, allocation) -> Controller:
    """The kind "vehicle" controller τ_v = T f of a kind "thrusters" one; `allocation`: T as
    nested tuples (6 × m, static: `Facts.allocation`). Same gains, state, spec and name."""
    if ctrl.kind != "thrusters":
        raise ValueError(f"as_wrench takes a 'thrusters' controller, got kind {ctrl.kind!r}")
    T_rows = tuple(tuple(float(x) for x in row) for row in allocation)

    def step(gains, state, nominal, meas, ref, dt):
        f, state = ctrl.step(gains, state, nominal, meas, ref, dt)
        T = jnp.asarray(T_rows, f.dtype)
        return T @ f, state                                          # τ_v = T f

    return dataclasses.replace(ctrl, step=step, kind="vehicle",
                               doc=(ctrl.doc + " " if ctrl.doc else "") + "(thrusts f -> wrench T f)")
