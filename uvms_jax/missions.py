"""A mission's own references and current, as data on a `scenarios.Scenario`: waypoint or
sampled paths for the vehicle pose, the tip and the joints (`Route`), and a bounded
Gauss–Markov current (`GaussMarkov`). Mission files build them (sweeps.config.mission);
`scenarios.reference`, `tip_reference`, `draw` and `gm_step` use them when present.

    route = missions.vehicle_route("cubic", t, y6, fixed, along_path=True)   # pose path
    scn = dataclasses.replace(scenarios.make("S1"), route=route)

Vehicle pose: one `paths.Path` of y = [x, y, z, φ, θ, ψ] (inertial NED position [m], zyx
Euler angles [rad]). Heading along the path (`along_path=True`): on each segment that moves
horizontally ψ_d is the direction of the velocity,

    ψ = atan2(u_y, u_x),   ψ̇ = (u × u̇)/|u|²,   ψ̈ = (u × ü)/|u|² − 2 (u × u̇)(u · u̇)/|u|⁴
    u = ṗ_xy + ε d,   u̇ = p̈_xy,   ü = p⃛_xy      (d = d_0 for σ < 1/2, else d_1)

where d_0, d_1 are the unit directions the segment leaves its first knot and reaches its
last (the first non-zero derivative there, so a segment starting or ending at rest has a
heading) and ε = 1e-9 × the segment's speed scale (it matters only where ṗ vanishes); on segments without horizontal motion
(holds, vertical legs) ψ_d turns rest to rest (a min-jerk quintic) from the heading the
vehicle arrived with to the one it leaves with. With `along_path=False` ψ is the path's
own sixth column (given per waypoint). Where the velocity reverses without a hold, or at
the corners of a linear path, the heading along the path steps.

Joints: a path of joint angles, offsets from the model's nominal pose q0 (`q_absolute` 0)
or absolute angles (1): q_d = path + (1 − q_absolute) q0. Tip: a path of the tip position,
anchored as the sinusoid is (`Scenario.tip_relative`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import paths
from .types import _pytree

HEADING_EPS = 1e-9        # ε of the heading regularisation, relative to the segment's speed scale
MOVE_TOL = 1e-9           # [m] a segment whose horizontal coefficients are below this does not move


@_pytree
class Route:
    """pose: paths.Path of [x, y, z, φ, θ, ψ] (K segments) or None; along (K,) 1 where ψ is
    the direction of travel; d0, d1 (K, 2) the segments' end directions; eps (K,) [m/s];
    tip: paths.Path (3 columns) or None; joints: paths.Path (n columns) or None;
    q_absolute (): 1 when the joint path holds absolute angles."""
    pose: paths.Path | None = None
    along: jax.Array | None = None
    d0: jax.Array | None = None
    d1: jax.Array | None = None
    eps: jax.Array | None = None
    tip: paths.Path | None = None
    joints: paths.Path | None = None
    q_absolute: jax.Array | None = None


@_pytree
class GaussMarkov:
    """A mission's Gauss–Markov current (inertial frame): stationary σ (3,) [m/s], time
    constant τ () [s], and bounds lo, hi (3,) [m/s] on cur_bias + x_gm (the current's mean
    plus the process; ±inf: unbounded). The process itself is `scenarios.gm_step`'s."""
    sigma: jax.Array
    tau: jax.Array
    lo: jax.Array
    hi: jax.Array


def _unit(v):
    n2 = jnp.sum(v * v, axis=-1, keepdims=True)
    ok = n2 > 0
    return jnp.where(ok, v / jnp.sqrt(jnp.where(ok, n2, 1.0)), 0.0)


def _pick(*cands):
    """Per row, the first candidate (…, 2) with a non-negligible norm (else the last)."""
    out = cands[-1]
    for c in reversed(cands[:-1]):
        out = jnp.where(jnp.sum(c * c, -1, keepdims=True) > MOVE_TOL ** 2, c, out)
    return out


def _turns(b, moving):
    """Heading columns (K, 6) of the non-moving segments: rest-to-rest turns from the last
    moving segment's arrival heading to the next one's departure heading; and d0, d1."""
    K = b.shape[0]
    xy = b[:, :, :2]                                           # σ-coefficients of x, y (K, 6, 2)
    j = jnp.arange(paths.DEGREE + 1, dtype=b.dtype)[None, :, None]
    d0 = _unit(_pick(xy[:, 1], xy[:, 2], xy[:, 3]))            # σ-derivatives 1..3 at σ = 0
    v1 = jnp.sum(j * xy, 1)
    a1 = jnp.sum(j * (j - 1) * xy, 1)
    j1 = jnp.sum(j * (j - 1) * (j - 2) * xy, 1)
    d1 = _unit(_pick(v1, -a1, j1))                             # arriving: ṗ, −p̈, p⃛ at σ = 1
    psi0, psi1 = jnp.arctan2(d0[:, 1], d0[:, 0]), jnp.arctan2(d1[:, 1], d1[:, 0])
    idx = jnp.arange(K)
    last = jax.lax.cummax(jnp.where(moving, idx, -1))          # last moving segment <= k
    nxt = jax.lax.cummin(jnp.where(moving, idx, K), reverse=True)     # next moving segment >= k
    first = nxt[0]
    prev = jnp.concatenate([jnp.full((1,), -1), last[:-1]])
    start = jnp.where(prev >= 0, psi1[jnp.clip(prev, 0, K - 1)], psi0[jnp.clip(first, 0, K - 1)])
    end = jnp.where(nxt < K, psi0[jnp.clip(nxt, 0, K - 1)], start)
    start = jnp.where(first < K, start, 0.0)
    end = jnp.where(first < K, end, 0.0)
    turn = jnp.mod(end - start + jnp.pi, 2 * jnp.pi) - jnp.pi  # the shorter way round
    # ψ(σ) = ψ_a + Δ (10σ³ − 15σ⁴ + 6σ⁵): zero rate and acceleration at both ends
    shape = jnp.asarray([0.0, 0.0, 0.0, 10.0, -15.0, 6.0], b.dtype)
    const = jnp.asarray([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], b.dtype)
    turning = start[:, None] * const + turn[:, None] * shape
    travel = psi0[:, None] * const                             # unused: ψ is the direction of travel there
    return jnp.where(moving[:, None], travel, turning), d0, d1


def vehicle_route(kind: str, t, y, fixed=None, along_path: bool = False) -> Route:
    """The Route of a vehicle pose path: values y (K+1, 6) = [x, y, z, φ, θ, ψ] at knot times
    t (K+1,), interpolated by `kind` (`paths.make`); along_path: the heading follows the
    direction of travel (the ψ column is then unused)."""
    path = paths.make(kind, t, y, fixed)
    b, K = path.b, path.b.shape[0]
    h = jnp.diff(path.t)
    scale = jnp.sqrt(jnp.sum(b[:, 1:, :2] ** 2, axis=(1, 2)))  # horizontal motion per segment [m]
    moving = scale > MOVE_TOL
    if not along_path:
        zeros = jnp.zeros((K, 2), b.dtype)
        return Route(pose=path, along=jnp.zeros(K, b.dtype), d0=zeros, d1=zeros, eps=jnp.zeros(K, b.dtype))
    col, d0, d1 = _turns(b, moving)
    path = paths.Path(t=path.t, b=b.at[:, :, 5].set(col))
    return Route(pose=path, along=moving.astype(b.dtype), d0=d0, d1=d1, eps=HEADING_EPS * scale / h)


def _heading(route, k, s, pd, pdd, pddd):
    """ψ, ψ̇, ψ̈ along the direction of travel (module doc) on segment k at σ = s."""
    d = jnp.where(s < 0.5, route.d0[k], route.d1[k])
    u = pd[:2] + route.eps[k] * d                              # ε d: a direction where ṗ vanishes
    ud, udd = pdd[:2], pddd[:2]
    n2 = jnp.sum(u * u)
    n2 = jnp.where(n2 > 0, n2, 1.0)                            # no NaN in the unused branch
    cross = lambda a, b: a[0] * b[1] - a[1] * b[0]
    c1 = cross(u, ud)
    psi = jnp.arctan2(u[1], u[0])
    return psi, c1 / n2, cross(u, udd) / n2 - 2.0 * c1 * jnp.dot(u, ud) / (n2 * n2)


def pose(route, t, default):
    """((p, ṗ, p̈), (Θ, Θ̇, Θ̈)) (3,) each of the route's pose at t, or `default` without a pose path."""
    if route is None or route.pose is None:
        return default
    k, s, h, live = paths.locate(route.pose, t)
    y, yd, ydd, yddd = paths.derivatives(route.pose.b[k], s, h, live)
    psi, psid, psidd = _heading(route, k, s, yd, ydd, yddd)
    on = route.along[k] > 0.5
    att = jnp.where(on, y[3:].at[2].set(psi), y[3:])
    att_d = jnp.where(on, yd[3:].at[2].set(live * psid), yd[3:])
    att_dd = jnp.where(on, ydd[3:].at[2].set(live * psidd), ydd[3:])
    return (y[:3], yd[:3], ydd[:3]), (att, att_d, att_dd)


def tip(route, t, default):
    """(p, ṗ, p̈, p(0)) (3,) of the route's tip path at t (p(0): its value at t = 0, the anchor
    of a relative tip reference), or `default` without a tip path."""
    if route is None or route.tip is None:
        return default
    y, yd, ydd, _ = paths.evaluate(route.tip, t)
    return y, yd, ydd, paths.evaluate(route.tip, 0.0)[0]


def joints(route, t, q0, default):
    """(q, q̇, q̈) (n,) of the route's joint path at t (offsets from q0 or absolute), or `default`."""
    if route is None or route.joints is None:
        return default
    y, yd, ydd, _ = paths.evaluate(route.joints, t)
    n = q0.shape[0]
    fit = lambda a: a[:n] if a.shape[0] >= n else jnp.concatenate([a, jnp.zeros(n - a.shape[0], a.dtype)])
    return fit(y) + (1.0 - route.q_absolute) * q0, fit(yd), fit(ydd)


def gm_clip(gm, bias, x):
    """The Gauss–Markov state x (3,) kept inside the mission's bounds: lo ≤ bias + x ≤ hi
    (x itself without a mission process)."""
    if gm is None:
        return x
    return jnp.clip(x, gm.lo - bias, gm.hi - bias)
