"""Performance indices J_1..J_8 of the paper (eqs. 27–28) as running sums for a scan carry.

    J_1..J_6 = ∫ |e_i| dt     e = [x, y, z, φ, θ, ψ] errors (S3: x, y, z of the tip)
    J_7      = max_t ‖e_pos(t)‖_2
    J_8      = ∫ ‖τ_v‖_2 dt

Integrals are left Riemann sums Σ_k f(t_k) dt over the samples t_k = k dt, k < N.
The pose error is e = η_d − η: position in the inertial frame, attitude as differences of
zyx Euler angles wrapped to (−π, π] (`wrap_angle`), so a heading error of 350° counts as
−10°. The wrap is smooth away from ±π, so the smooth form uses it too.

Exact form (reporting) and smooth form (gradient tuning, `smooth=True`):

    |x|        ->  sqrt(x² + δ²) − δ        (0 at 0, within δ of |x|)
    ‖v‖        ->  sqrt(‖v‖² + δ²) − δ
    max_k x_k  ->  w · log Σ_k exp(x_k / w)  (log-sum-exp, accumulated with logaddexp;
                                              max ≤ it ≤ max + w ln N)

The accumulator is one array (9, *b): [∫|e_1|, …, ∫|e_6|, running max ‖e_pos‖,
running log-sum-exp of ‖e_pos‖/w, ∫‖τ_v‖]; both the exact max and the log-sum-exp are
kept, `metrics_final(acc, smooth)` picks one. Trailing axes are batch.
"""

from __future__ import annotations

import math

import jax.numpy as jnp

from . import spatial as sp

NAMES = ("J1", "J2", "J3", "J4", "J5", "J6", "J7", "J8")
N_ACC = 9
DELTA = 1e-3        # smoothing width of |x| and of the norms [m, rad, N]: bias <= δ per sample
WIDTH_MAX = 1e-3    # soft-max temperature w [m]: J_7 bias <= w ln N (8.5 mm for N = 5000)


def wrap_angle(x):
    """x wrapped to (−π, π]."""
    return math.pi - jnp.mod(math.pi - x, 2.0 * math.pi)


def pose_error(p_d, quat_d, p, quat):
    """e = [p_d − p ; wrap(Θ(quat_d) − Θ(quat))] (6, *b) with zyx Euler angles Θ."""
    e_att = wrap_angle(sp.quat_to_euler(quat_d) - sp.quat_to_euler(quat))
    return jnp.concatenate([p_d - p, e_att])


def _norm(v):
    """‖v‖ over the leading axis, zero (not NaN) gradient at 0."""
    s = sp.dot(v, v)
    pos = s > 0
    return jnp.where(pos, jnp.sqrt(jnp.where(pos, s, 1.0)), 0.0)


def smooth_abs(x, delta=DELTA):
    """sqrt(x² + δ²) − δ."""
    return jnp.sqrt(x * x + delta * delta) - delta


def metrics_init(dtype=None, like=None):
    """A zero accumulator (9, *b): dtype and trailing batch shape from `like` (e.g. state.p
    (3, *b)) when given."""
    if like is not None:
        dtype, batch = like.dtype, jnp.shape(like)[1:]
    else:
        dtype, batch = dtype or jnp.zeros(()).dtype, ()
    acc = jnp.zeros((N_ACC,) + tuple(batch), dtype)
    # log-sum-exp of no samples: a finite stand-in for −inf
    return acc.at[7].set(jnp.finfo(dtype).min / 4)


def metrics_update(acc, e_pose, e_pos_norm, tau_v, dt, smooth=False, delta=DELTA, width_max=WIDTH_MAX):
    """Add one sample: pose error e_pose (6, *b), its position norm (None: from e_pose[:3]),
    vehicle force τ_v (6, *b), over dt. `smooth` picks the smooth |·| and norms."""
    if e_pos_norm is None:
        e_pos_norm = _norm(e_pose[:3])
    if smooth:
        a = smooth_abs(e_pose, delta)
        n_e = smooth_abs(e_pos_norm, delta)
        n_tau = jnp.sqrt(sp.dot(tau_v, tau_v) + delta * delta) - delta
    else:
        a, n_e, n_tau = jnp.abs(e_pose), e_pos_norm, _norm(tau_v)
    return jnp.concatenate([
        acc[:6] + a * dt,
        jnp.maximum(acc[6], n_e)[None],
        jnp.logaddexp(acc[7], n_e / width_max)[None],
        (acc[8] + n_tau * dt)[None],
    ])


def metrics_final(acc, smooth=False, width_max=WIDTH_MAX):
    """J_1..J_8 (8, *b): J_7 the exact running max, or w · log-sum-exp when smooth."""
    j7 = width_max * acc[7] if smooth else acc[6]
    return jnp.concatenate([acc[:6], j7[None], acc[8:9]])


def as_dict(J):
    """{"J1": …, …, "J8": …} of an (8,) array as Python floats."""
    return {n: float(v) for n, v in zip(NAMES, J)}
