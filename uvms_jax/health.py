"""Mission health beside J_1..J_8: how long each actuator saturates, whether the mission settled,
and how far an adaptive controller's estimate Θ̂_g ended from the true Θ_g.

A mission can keep every state finite (not `diverged`) and still fail: a vehicle that sinks
steadily, a heave loop in a bang-bang limit cycle at the thrust limit, or an adaptive
estimate that drifts far from the plant's restoring forces. The rollout keeps one
accumulator h (n_act + 2, *b) in its carry, and `finish` inserts the estimate's rows after
the last period (n_act + 7, *b):

    h[i]            = Σ_k [actuator i saturated at t_k]    control periods  (i < n_act)
    h[n_act:n_act+4]= θ̃ = Θ̂_g − Θ_g at the mission's end  [N, N m, N m, N m]  (`finish`)
    h[n_act+4]      = the drift of θ̃ (below)                [1]                (`finish`)
    h[-2]           = max over the tail of ‖e_pos(t_k)‖                  [m]
    h[-1]           = max over the tail of max_j |e_att,j(t_k)|          [rad]

Actuators, in order: the 6 + n box-limited generalised forces (X, Y, Z, K, M, N of the
vehicle in SNAME names, then the joints q1..qn), then the m thrusters f1..fm. A box channel
is saturated when the commanded |τ_i| exceeds τ_max,i (never when the limit is infinite); a
thruster when its allocated thrust f = T⁺ τ_v (`actuators.thrust_command`) is outside
[f_min, f_max]. The tail is the last TAIL_FRACTION of the mission's control periods (at
least one); e_pos is the position error of the metrics (the tip's in S3). A mission is
settled when it did not diverge and both tail maxima are within SETTLE_POS, SETTLE_ATT.

The estimate (`finish`, after the last period): Θ_g = [B − W, W r_g − B r_b] of the whole
UVMS at the final joint angles (`restoring_truth`) against the acting controller's Θ̂_g
(a controller state with a `theta_hat` field: the proposed controller; the rows stay zero
while a controller without one acts).
Its drift is the error of the restoring wrench Φ_g(R) θ̃ at the final attitude (k = Rᵀ e_z,
the down axis in the body frame) over the true one, force and moment apart,

    drift = max(|θ̃_1| / s_F, |k × θ̃_m| / s_M),   s_F = max(|Θ_1|, DRIFT_FORCE · W),
                                                   s_M = max(|k × Θ_m|, DRIFT_ARM · W)

(θ̃_m, Θ_m the moment parts, W the weight of the whole UVMS; the floors keep a nearly
neutral or trimmed vehicle from dividing by ~0). The estimate drifted when drift >
DRIFT_TOL = 1: it ended farther from the true restoring forces than Θ̂_g = 0, where it
starts. Θ̂_g is not bound to converge to Θ_g (with the disturbance observer both integrate
the sliding variable), so a drifted estimate says that Θ̂_g does not represent the plant,
not that the mission failed. The moment part counts only what acts at the final attitude
(at level, k × θ̃_m leaves out θ̃_4, which no restoring moment carries there).
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from . import spatial as sp
from .actuators import _trail, thrust_command
from .types import Model, State

TAIL_FRACTION = 0.1     # the tail: the last 10 % of the control periods
SETTLE_POS = 0.1        # [m] tolerance on ‖e_pos‖ over the tail
SETTLE_ATT = 0.05       # [rad] tolerance on max |e_att| over the tail (≈ 2.9°)
VEHICLE_AXES = ("X", "Y", "Z", "K", "M", "N")
DRIFT_TOL = 1.0         # drift above this: the estimate drifted (module notes)
DRIFT_FORCE = 0.01      # floor of s_F: 1 % of the weight [1]
DRIFT_ARM = 0.01        # floor of s_M: the weight on a 1 cm lever arm [m]
N_THETA = 4             # Θ_g's entries
_TAIL, _EST = 2, N_THETA + 1    # rows of the tail maxima and of the estimate (θ̃, drift)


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
    return jnp.zeros((n_act + _TAIL,) + jnp.shape(like)[1:], like.dtype)


def update(h, model: Model, tau_cmd, e_pose, in_tail):
    """Add one control period: command τ_cmd (6 + n, *b), pose error e_pose (6, *b) of the
    metrics; `in_tail` () bool: whether this period is in the tail. (Counts, not seconds:
    exact in float32 up to 2^24 periods.)"""
    sat = saturated(model, tau_cmd).astype(h.dtype)
    e_pos = jnp.sqrt(jnp.sum(e_pose[:3] ** 2, axis=0))
    e_att = jnp.max(jnp.abs(e_pose[3:]), axis=0)
    n = h.shape[0] - _TAIL
    tail = jnp.stack([e_pos, e_att])
    tail = jnp.where(in_tail, jnp.maximum(h[n:], tail), h[n:])
    return jnp.concatenate([h[:n] + sat, tail])


def restoring_truth(model: Model, q):
    """Θ_g = [B − W, W r_g − B r_b] (4, *b) of the whole UVMS at joint angles q (n, *b), summed
    over the vehicle and every link with their centres in the vehicle frame B (the Θ_g of
    `controllers.common.system_restoring_params`, without the bias forces): Θ_1 = Σ_i B_i − W_i,
    Θ_m = Σ_i W_i r_g,i − B_i r_b,i. Batched q needs a model in the same layout (`broadcast_model`).

    The forward kinematics of `kinematics.link_poses` in matrix form (einsum over whole 3-vectors
    and 3 × 3 matrices, not entry by entry): the same numbers in a tenth of the program, which
    every mission program of an adaptive controller carries (`finish`)."""
    arm, v, g = model.arm, model.vehicle, model.gravity
    b = q.shape[1:]
    eye = jnp.eye(3, dtype=q.dtype).reshape((3, 3) + (1,) * len(b))
    mm = lambda A, B: jnp.einsum("ij...,jk...->ik...", A, B)
    mv = lambda A, x: jnp.einsum("ij...,j...->i...", A, x)
    R, p = eye, jnp.zeros((3,) + b, q.dtype)                        # frame B in B
    W, B = v.weight, model.rho * g * v.volume
    theta_1 = (B - W) * jnp.ones(b, q.dtype)                        # Θ_1 = Σ B_i − W_i
    theta_m = W * v.com - B * v.cob                                 # Θ_m = Σ W_i r_g,i − B_i r_b,i
    for i in range(model.n_joints):
        a, s, c = arm.axis[i], jnp.sin(q[i]), jnp.cos(q[i])
        rot = c * eye + s * sp.skew(a) + (1 - c) * jnp.einsum("i...,j...->ij...", a, a)   # Rodrigues
        p = p + mv(R, arm.joint_p[i])                               # B_p_i = B_p_parent + B_R_parent p_j
        R = mm(R, mm(arm.joint_R[i], rot))                          # B_R_i = B_R_parent R_j Rot(a_i, q_i)
        W_i, B_i = arm.mass[i] * g, model.rho * g * arm.volume[i]
        theta_1 = theta_1 + B_i - W_i
        theta_m = theta_m + W_i * (p + mv(R, arm.com[i])) - B_i * (p + mv(R, arm.cob[i]))
    return jnp.concatenate([theta_1[None], theta_m * jnp.ones((3,) + b, q.dtype)])


def system_weight(model: Model):
    """W of the whole UVMS: the vehicle's weight and every link's m g [N]."""
    return model.vehicle.weight + model.gravity * jnp.sum(model.arm.mass, axis=0)


def estimate(gains, ctrl):
    """(Θ̂_g (4, *b), acting bool) of the vehicle controller's state, or None when no state holds
    one: the state's `theta_hat` (the proposed controller, acting), also as a member of a
    `controllers.switch`, acting where the gains' `index` picks it. `gains`, `ctrl`: the
    controller's gains and state (`Combined` or the vehicle controller's own)."""
    vg, vs = getattr(gains, "vehicle", gains), getattr(ctrl, "vehicle", ctrl)
    if hasattr(vs, "theta_hat"):
        return vs.theta_hat, jnp.asarray(True)
    if not (isinstance(vs, tuple) and hasattr(vg, "index")):
        return None
    hats = [(k, s.theta_hat) for k, s in enumerate(vs) if hasattr(s, "theta_hat")]
    if not hats:
        return None
    k, theta_hat = hats[0]                 # the first member with an estimate (the paper's: one)
    return theta_hat, jnp.asarray(vg.index) == k


def finish(h, model: Model, state: State, gains, ctrl):
    """The accumulator h (n_act + 2, *b) of the last period with the estimate's rows inserted
    (n_act + 7, *b) from the final state and controller state (module notes): θ̃ = Θ̂_g − Θ_g(q)
    and its drift at the final attitude where a controller with an estimate acts, zeros elsewhere."""
    n = h.shape[0] - _TAIL
    zeros = jnp.zeros((_EST,) + h.shape[1:], h.dtype)
    est = estimate(gains, ctrl)
    if est is None:
        return jnp.concatenate([h[:n], zeros, h[n:]])
    theta_hat, acting = est
    truth = restoring_truth(model, state.q)
    err = theta_hat - truth
    k = sp.quat_to_rot(state.quat)[2]                                  # Rᵀ e_z: down, body frame
    W = system_weight(model)
    norm = lambda x: jnp.sqrt(jnp.sum(x ** 2, axis=0))
    s_F = jnp.maximum(jnp.abs(truth[0]), DRIFT_FORCE * W)              # s_F = max(|Θ_1|, 1 % W)
    s_M = jnp.maximum(norm(sp.cross(k, truth[1:])), DRIFT_ARM * W)     # s_M = max(|k × Θ_m|, W · 1 cm)
    drift = jnp.maximum(jnp.abs(err[0]) / s_F, norm(sp.cross(k, err[1:])) / s_M)
    rows = jnp.concatenate([err, drift[None]]).astype(h.dtype)
    return jnp.concatenate([h[:n], jnp.where(acting, rows, zeros), h[n:]])


def saturation_fraction(h, steps):
    """Fraction of the mission's `steps` control periods each actuator was saturated (n_act, *b),
    of a finished accumulator (`finish`)."""
    return h[:-_EST - _TAIL] / steps


def estimate_error(h):
    """(θ̃ = Θ̂_g − Θ_g at the end (4, *b) [N, N m, N m, N m], its drift (*b) [1]) (module notes)."""
    return h[-_EST - _TAIL:-_TAIL - 1], h[-_TAIL - 1]


def drifted(h, tol=DRIFT_TOL):
    """bool (*b): the estimate's drift exceeds the tolerance."""
    return estimate_error(h)[1] > tol


def tail_errors(h):
    """(max ‖e_pos‖ [m], max |e_att| [rad]) over the tail, each (*b)."""
    return h[-2], h[-1]


def settled(h, diverged, tol_pos=SETTLE_POS, tol_att=SETTLE_ATT):
    """bool (*b): not diverged and the tail errors within the tolerances."""
    e_pos, e_att = tail_errors(h)
    return ~diverged & (e_pos <= tol_pos) & (e_att <= tol_att)
