"""Mission health beside J_1..J_8: how long each actuator saturates, and whether the mission settled.

A mission can keep every state finite (not `diverged`) and still fail: a vehicle that sinks
steadily, or a heave loop in a bang-bang limit cycle at the thrust limit. The rollout keeps
one accumulator h (n_act + 2, *b) in its carry:

    h[i]      = Σ_k [actuator i saturated at t_k]    control periods  (i < n_act)
    h[n_act]  = max over the tail of ‖e_pos(t_k)‖                  [m]
    h[n_act+1]= max over the tail of max_j |e_att,j(t_k)|          [rad]

Actuators, in order: the 6 + n box-limited generalised forces (X, Y, Z, K, M, N of the
vehicle in SNAME names, then the joints q1..qn), then the m thrusters f1..fm. A box channel
is saturated when the commanded |τ_i| exceeds τ_max,i (never when the limit is infinite); a
thruster when its allocated thrust f = T⁺ τ_v (`actuators.thrust_command`) is outside
[f_min, f_max]. The tail is the last TAIL_FRACTION of the mission's control periods (at
least one); e_pos is the position error of the metrics (the tip's in S3). A mission is
settled when it did not diverge and both tail maxima are within SETTLE_POS, SETTLE_ATT.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from .actuators import _trail, thrust_command
from .types import Model

TAIL_FRACTION = 0.1     # the tail: the last 10 % of the control periods
SETTLE_POS = 0.1        # [m] tolerance on ‖e_pos‖ over the tail
SETTLE_ATT = 0.05       # [rad] tolerance on max |e_att| over the tail (≈ 2.9°)
VEHICLE_AXES = ("X", "Y", "Z", "K", "M", "N")


def actuator_names(model: Model) -> list:
    """Names of the n_act actuators of the accumulator, in its order."""
    m = model.actuators.allocation.shape[-1]
    return list(VEHICLE_AXES) + [f"q{i + 1}" for i in range(model.n_joints)] + [f"f{j + 1}" for j in range(m)]


def tail_start(steps: int) -> int:
    """First control period of the tail of a mission of `steps` periods."""
    return steps - max(1, math.ceil(TAIL_FRACTION * steps))


def saturated(model: Model, tau_cmd):
    """bool (n_act, *b): which actuators the command τ_cmd (6 + n, *b) drives past their limits."""
    act, nb = model.actuators, tau_cmd.ndim - 1
    box = jnp.abs(tau_cmd) > _trail(act.tau_max, 1, nb)          # False for an infinite limit
    f = thrust_command(model, tau_cmd[:6])
    thr = (f < _trail(act.f_min, 1, nb)) | (f > _trail(act.f_max, 1, nb))
    return jnp.concatenate([box, thr * jnp.ones_like(box[:1])])


def init(model: Model, like):
    """A zero accumulator (n_act + 2, *b), dtype and batch shape from `like` (e.g. state.p (3, *b))."""
    n_act = len(actuator_names(model))
    return jnp.zeros((n_act + 2,) + jnp.shape(like)[1:], like.dtype)


def update(h, model: Model, tau_cmd, e_pose, in_tail):
    """Add one control period: command τ_cmd (6 + n, *b), pose error e_pose (6, *b) of the
    metrics; `in_tail` () bool: whether this period is in the tail. (Counts, not seconds:
    exact in float32 up to 2^24 periods.)"""
    sat = saturated(model, tau_cmd).astype(h.dtype)
    e_pos = jnp.sqrt(jnp.sum(e_pose[:3] ** 2, axis=0))
    e_att = jnp.max(jnp.abs(e_pose[3:]), axis=0)
    n = h.shape[0] - 2
    tail = jnp.stack([e_pos, e_att])
    tail = jnp.where(in_tail, jnp.maximum(h[n:], tail), h[n:])
    return jnp.concatenate([h[:n] + sat, tail])


def saturation_fraction(h, steps):
    """Fraction of the mission's `steps` control periods each actuator was saturated (n_act, *b)."""
    return h[:-2] / steps


def tail_errors(h):
    """(max ‖e_pos‖ [m], max |e_att| [rad]) over the tail, each (*b)."""
    return h[-2], h[-1]


def settled(h, diverged, tol_pos=SETTLE_POS, tol_att=SETTLE_ATT):
    """bool (*b): not diverged and the tail errors within the tolerances."""
    e_pos, e_att = tail_errors(h)
    return ~diverged & (e_pos <= tol_pos) & (e_att <= tol_att)
