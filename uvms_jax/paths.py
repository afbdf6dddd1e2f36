"""Piecewise-polynomial paths through knots, as data (the references of mission files).

    path = paths.make("cubic", t, y, fixed)          # knots t (K+1,), values y (K+1, m)
    y, y_dot, y_ddot, y_dddot = paths.evaluate(path, t)

A `Path` is K segments, each a quintic in the normalised time σ = (t − t_k)/h_k ∈ [0, 1]
(h_k = t_k+1 − t_k), so that every kind has one layout and a sweep over paths of one knot
count is one program:

    y(t) = Σ_j b_kj σ^j,      d^r y / dt^r = h_k^−r Σ_{j≥r} j!/(j−r)! b_kj σ^(j−r)      (r = 1, 2, 3)

Outside [t_0, t_K] the path is held: y(t_0) before, y(t_K) after, all rates zero.

Kinds (`make`); "fixed" knots are where the path rests (first and last always, and both
ends of a hold): there its velocity (and for min_jerk its acceleration) is zero.

    linear     straight segments through the knots: C⁰ (the velocity steps at every knot,
               the acceleration is zero inside the segments)
    cubic      the cubic spline through the knots, the minimiser of ∫ ÿ² dt among C¹ cubic
               Hermite curves with zero velocity at fixed knots: C² between fixed knots; at
               a fixed knot the velocity is zero and the acceleration may step
    min_jerk   the minimum-jerk spline through the knots, the minimiser of ∫ y⃛² dt among C²
               quintic Hermite curves with zero velocity and acceleration at fixed knots: C⁴
               between fixed knots and C² everywhere (holds included)

The spline's free knot derivatives solve the stationarity conditions of that integral, a
symmetric positive-definite block-tridiagonal system (blocks 1×1 for cubic, 2×2 for
min_jerk), by block elimination under `lax.scan`: O(K), traceable and differentiable in t
and y (a sweep or a gradient over waypoints builds its paths with `make` under vmap/grad).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from .types import _pytree

KINDS = ("linear", "cubic", "min_jerk")
DEGREE = 5                                       # every segment is stored as a quintic in σ


@_pytree
class Path:
    """t (K+1,) increasing knot times [s]; b (K, 6, m) the segments' coefficients in σ."""
    t: jax.Array
    b: jax.Array


def _hermite(order: int):
    """(B⁻¹, Q) of the Hermite segment with `order` derivatives per end (1: cubic, 2: quintic),
    in σ on [0, 1] with data D = [y0, y0', (y0''), y1, y1', (y1'')] (σ-derivatives):
    b = B⁻¹ D (the first 2·(order+1) monomials) and ∫_0^1 (d^r y/dσ^r)² dσ = Dᵀ Q D,
    r = order + 1 (the derivative whose square the spline minimises)."""
    n = 2 * (order + 1)
    fall = lambda j, r: math.factorial(j) // math.factorial(j - r) if j >= r else 0
    B = np.zeros((n, n))
    for end, s in enumerate((0.0, 1.0)):
        for r in range(order + 1):
            B[end * (order + 1) + r] = [fall(j, r) * (s ** (j - r) if j >= r else 0.0) for j in range(n)]
    Binv = np.round(2.0 * np.linalg.inv(B)) / 2.0           # its entries are halves: exact
    r = order + 1
    G = np.array([[fall(i, r) * fall(j, r) / (i + j - 2 * r + 1) if i >= r and j >= r else 0.0
                   for j in range(n)] for i in range(n)])
    return Binv, Binv.T @ G @ Binv


_CUBIC, _QUINTIC = _hermite(1), _hermite(2)


def _block_solve(A, B, C, R):
    """X (n, d, m) of the block-tridiagonal system A_i X_i−1 + B_i X_i + C_i X_i+1 = R_i
    (A_0 = C_n−1 = 0; blocks (n, d, d)), by block elimination (SPD systems: no pivoting)."""
    d, m = R.shape[1], R.shape[2]

    def forward(carry, x):
        Cp, Rp = carry
        a, b, c, r = x
        M = b - a @ Cp                                            # Schur complement of the block
        Cn, Rn = jnp.linalg.solve(M, c), jnp.linalg.solve(M, r - a @ Rp)
        return (Cn, Rn), (Cn, Rn)

    z = (jnp.zeros((d, d), R.dtype), jnp.zeros((d, m), R.dtype))
    _, (Cs, Rs) = jax.lax.scan(forward, z, (A, B, C, R))

    def backward(x_next, cr):
        x = cr[1] - cr[0] @ x_next                                # X_i = R'_i − C'_i X_i+1
        return x, x
    return jax.lax.scan(backward, z[1], (Cs, Rs), reverse=True)[1]


def _spline(order, t, y, fixed):
    """Coefficients b (K, 6, m) of the Hermite spline of `order` (1 cubic, 2 min_jerk)."""
    Binv, Q = (jnp.asarray(a, y.dtype) for a in (_CUBIC if order == 1 else _QUINTIC))
    K, m, d, n = y.shape[0] - 1, y.shape[1], order, 2 * (order + 1)
    h = jnp.diff(t)                                                          # (K,)
    powers = h[:, None] ** jnp.asarray([0] + list(range(1, d + 1)), y.dtype)  # h^0, h^1, (h^2)
    S = jnp.concatenate([powers, powers], axis=1)                            # D = S x (x: t-derivatives)
    # segment cost ∫_0^h (d^r y/dt^r)² dt = h^(1−2r) xᵀ S Q S x,  r = order + 1
    P = h[:, None, None] ** (1 - 2 * (d + 1)) * S[:, :, None] * Q * S[:, None, :]     # (K, n, n)
    y0, u0, y1, u1 = 0, slice(1, d + 1), d + 1, slice(d + 2, n)
    free = 1.0 - jnp.asarray(fixed, y.dtype).at[0].set(1.0).at[-1].set(1.0)  # (K+1,)
    zb = jnp.zeros((1, d, d), y.dtype)
    diag = jnp.concatenate([zb, P[:, u1, u1]]) + jnp.concatenate([P[:, u0, u0], zb])
    upper = jnp.concatenate([P[:, u0, u1], zb])                              # (K+1, d, d): X_j with X_j+1
    lower = jnp.concatenate([zb, P[:, u1, u0]])                              # X_j with X_j−1
    # R_j = −∂/∂X_j of the cost's terms in the known values y
    rin = P[:, u1, y0][:, :, None] * y[:-1, None, :] + P[:, u1, y1][:, :, None] * y[1:, None, :]
    rout = P[:, u0, y0][:, :, None] * y[:-1, None, :] + P[:, u0, y1][:, :, None] * y[1:, None, :]
    zr = jnp.zeros((1, d, m), y.dtype)
    R = -(jnp.concatenate([zr, rin]) + jnp.concatenate([rout, zr]))
    # a fixed knot's derivatives are zero: identity row, no coupling to its neighbours
    f = free[:, None, None]
    eye = jnp.eye(d, dtype=y.dtype)
    diag = f * diag + (1.0 - f) * eye
    upper = f * upper * jnp.concatenate([free[1:], jnp.zeros(1, y.dtype)])[:, None, None]
    lower = f * lower * jnp.concatenate([jnp.zeros(1, y.dtype), free[:-1]])[:, None, None]
    X = _block_solve(lower, diag, upper, f * R)                              # (K+1, d, m)
    D = jnp.concatenate([y[:-1, None, :], X[:-1], y[1:, None, :], X[1:]], axis=1) * S[:, :, None]
    b = jnp.einsum("ij,kjm->kim", Binv, D)                                   # (K, n, m)
    return jnp.concatenate([b, jnp.zeros((K, DEGREE + 1 - n, m), y.dtype)], axis=1)


def make(kind: str, t, y, fixed=None) -> Path:
    """The `kind` path through values y (K+1, m) at knot times t (K+1,) (strictly
    increasing, K ≥ 1); fixed (K+1,) 1 where the path rests (the ends always rest)."""
    if kind not in KINDS:
        raise ValueError(f"unknown interpolation {kind!r} (choose from {', '.join(KINDS)})")
    y = jnp.asarray(y)
    y = y.astype(jnp.result_type(float)) if not jnp.issubdtype(y.dtype, jnp.floating) else y
    t = jnp.asarray(t, y.dtype)
    if y.ndim != 2 or t.shape != (y.shape[0],) or y.shape[0] < 2:
        raise ValueError(f"a path needs knot times (K+1,) and values (K+1, m) with K >= 1, got "
                         f"{t.shape} and {y.shape}")
    fixed = jnp.zeros(t.shape, y.dtype) if fixed is None else jnp.asarray(fixed, y.dtype)
    if kind == "linear":
        K, m = y.shape[0] - 1, y.shape[1]
        b = jnp.stack([y[:-1], y[1:] - y[:-1]], axis=1)                     # y_k + (y_k+1 − y_k) σ
        return Path(t=t, b=jnp.concatenate([b, jnp.zeros((K, DEGREE - 1, m), y.dtype)], axis=1))
    return Path(t=t, b=_spline(1 if kind == "cubic" else 2, t, y, fixed))


def locate(path: Path, t):
    """(k, σ, h, live) at time t: the segment, its normalised time and length, and 1 inside
    [t_0, t_K] (0 outside, where the path is held)."""
    T = path.t
    t = jnp.asarray(t, T.dtype)
    tc = jnp.clip(t, T[0], T[-1])
    k = jnp.clip(jnp.searchsorted(T, tc, side="right") - 1, 0, T.shape[0] - 2)
    h = T[k + 1] - T[k]
    live = ((t >= T[0]) & (t <= T[-1])).astype(T.dtype)
    return k, (tc - T[k]) / h, h, live


def _falling(r):
    return np.array([math.factorial(j) // math.factorial(j - r) if j >= r else 0 for j in range(DEGREE + 1)], float)


def derivatives(b, s, h, live):
    """(y, ẏ, ÿ, y⃛) (m,) of one segment's coefficients b (6, m) at σ = s, length h; the
    rates times `live`."""
    ones = jnp.ones((1,), b.dtype)
    pw = jnp.cumprod(jnp.concatenate([ones, jnp.broadcast_to(s, (DEGREE,)).astype(b.dtype)]))   # σ^j
    out = [pw @ b]
    scale = live
    for r in (1, 2, 3):
        shifted = jnp.concatenate([jnp.zeros((r,), b.dtype), pw[:DEGREE + 1 - r]])              # σ^(j−r)
        scale = scale / h
        out.append(scale * ((jnp.asarray(_falling(r), b.dtype) * shifted) @ b))
    return tuple(out)


def evaluate(path: Path, t):
    """(y, ẏ, ÿ, y⃛) (m,) of the path at time t [s] (held outside [t_0, t_K])."""
    k, s, h, live = locate(path, t)
    return derivatives(path.b[k], s, h, live)
