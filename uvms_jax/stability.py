"""Stability margins of the proposed controller (paper eqs. 15–17, paper-method §4).

With V = ½ sᵀ M s + ½ Θ̃ᵀ K_Θ Θ̃ + ½ τ̃ᵀ K_d τ̃ the paper derives

    V̇ ≤ −sᵀ K_s s − τ̃ᵀ K_d K_w M̂⁻¹ τ̃ − Θ̃ᵀ (2 β K_Θ) Θ̃ + 2 β λ_max(K_Θ) ε_Θ,   ‖Θ_g‖² ≤ ε_Θ

(K_Θ = diag(1 / K_theta_inv)). Margins and the ultimate bound:

    m_1 = λ_min(K_s),  m_2 = λ_min(sym(K_d K_w M̂⁻¹)),  m_3 = 2 β λ_min(K_Θ)
    r*  = sqrt(2 β λ_max(K_Θ) ε_Θ / min(m_1, m_2, m_3))

r* is computed as sqrt(λ_max(K_Θ) ε_Θ / min(m_1/(2β), m_2/(2β), λ_min(K_Θ))), the same
number for β > 0 and its continuous limit for β → 0⁺, sqrt(cond(K_Θ) ε_Θ): with β = 0
V̇ ≤ 0 but nothing makes Θ̃ decay, so the guaranteed radius is the a-priori bound on Θ̃.

ε_Θ is a user setting; `DEFAULT_EPS_THETA` = 1e8 = (10 kN)², about twice the largest
‖Θ_g‖ of phoenix_smart3s over arm configurations (≈ 5.2e3; vehicle alone 3.3e3), see
`controllers.common.system_restoring_params`.

Leading-component layout (trailing batch axes); λ_min of the symmetric 6x6 by an
unrolled cyclic Jacobi iteration (elementwise over the batch, differentiable).
`softness` (None: exact) replaces every min by a soft-min −w log Σ exp(−x / w) for
gradient tuning, of width w = softness (absolute) or, with `relative=True`,
w = softness · mean_i |x_i| (smooth in x, and the same relative width for K_s ≈ 2000 and
eigenvalues ≈ 0.5; the soft-min lies below the min by at most w log k); the min inside r*,
over quantities spanning decades, is then taken on their logarithms.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from . import spatial as sp
from .types import _pytree

DEFAULT_EPS_THETA = 1.0e8
JACOBI_SWEEPS = 8          # cyclic sweeps; quadratic convergence, 6x6 float64 converges in ~5


@_pytree
class Margins:
    """m_1, m_2, m_3, r_star (each (*b))."""
    m_1: object
    m_2: object
    m_3: object
    r_star: object


def _min(xs, softness, relative=False):
    """min over a list of (*b) arrays; soft-min with width `softness` if given (times the
    mean |x| with `relative`)."""
    x = jnp.stack(xs)
    if softness is None:
        return jnp.min(x, axis=0)
    w = softness * jnp.mean(jnp.sqrt(x * x + 1e-30), axis=0) if relative else softness
    m = jnp.min(x, axis=0)          # shift for stability (gradient flows through the rest)
    return m - w * jnp.log(jnp.sum(jnp.exp(-(x - m) / w), axis=0))


def _min_positive(xs, softness, relative=False):
    """min over positive quantities that may span decades (entries <= 0 count as tiny); with
    `relative` the soft-min acts on log x (a power mean (Σ x^(−1/s))^(−s), s = softness: at
    most a factor k^s below the min)."""
    if softness is None or not relative:
        return _min(xs, softness)
    tiny = jnp.finfo(jnp.result_type(xs[0])).tiny
    logs = jnp.log(jnp.maximum(jnp.stack(xs), tiny))
    return jnp.exp(_min(list(logs), softness))


def _jacobi_sweep(A):
    """One cyclic sweep of Jacobi rotations over all pairs (p < q), written entrywise.

    Rotation (p, q): t = tan φ = 2 sgn(d) a_pq / (|d| + sqrt(d² + 4 a_pq²)), d = a_qq − a_pp
    (the small root of t² + 2 cot(2φ) t − 1 = 0, without dividing by a_pq)."""
    k = A.shape[0]
    a = [[A[i, j] for j in range(k)] for i in range(k)]
    for p in range(k - 1):
        for q in range(p + 1, k):
            apq, app, aqq = a[p][q], a[p][p], a[q][q]
            d = aqq - app
            r2 = d * d + 4.0 * apq * apq
            ok = r2 > 0
            root = jnp.sqrt(jnp.where(ok, r2, 1.0))                   # double where: finite gradients
            sgn = jnp.where(d >= 0, 1.0, -1.0)
            t = jnp.where(ok, 2.0 * sgn * apq / (jnp.abs(d) + root), 0.0)
            cs = 1.0 / jnp.sqrt(t * t + 1.0)
            sn = t * cs
            new_p = [cs * a[r][p] - sn * a[r][q] for r in range(k)]
            new_q = [sn * a[r][p] + cs * a[r][q] for r in range(k)]
            for r in range(k):
                if r not in (p, q):
                    a[r][p] = a[p][r] = new_p[r]
                    a[r][q] = a[q][r] = new_q[r]
            a[p][p] = app - t * apq
            a[q][q] = aqq + t * apq
            a[p][q] = a[q][p] = jnp.zeros_like(apq)
    return jnp.stack([jnp.stack(row) for row in a])


def eigvalsh_jacobi(A, sweeps: int = JACOBI_SWEEPS):
    """Eigenvalues (k, *b) of a small symmetric matrix A (k, k, *b), unsorted, by cyclic
    Jacobi sweeps (no jnp.linalg, so trailing axes batch; a fori_loop over sweeps keeps the
    compiled program to one sweep)."""
    A = jax.lax.fori_loop(0, sweeps, lambda _, X: _jacobi_sweep(X), A)
    return jnp.stack([A[i, i] for i in range(A.shape[0])])


def _lead(x, base, nb):
    x = jnp.asarray(x)
    return x.reshape(x.shape + (1,) * (base + nb - x.ndim))


def observer_matrix(K_d, K_w, M_hat):
    """sym(K_d K_w M̂⁻¹) (6, 6, *b) for diagonal K_d, K_w (6, *b) and M̂ (6, 6, *b)."""
    K_d, K_w, M_hat = jnp.asarray(K_d), jnp.asarray(K_w), jnp.asarray(M_hat)
    nb = max(K_d.ndim - 1, K_w.ndim - 1, M_hat.ndim - 2)
    D = _lead(K_d, 1, nb) * _lead(K_w, 1, nb)                          # K_d K_w (diagonal)
    M = _lead(M_hat, 2, nb)
    one = jnp.ones(jnp.broadcast_shapes(D.shape[1:], M.shape[2:]), D.dtype)
    M = M * one
    I = sp.eye_like(one[None], 6)
    Minv = sp.solve_spd(M, I)            # M̂⁻¹: one factorisation, the 6 columns e_j as a trailing axis
    DM = (D * one)[:, None] * Minv                                    # K_d K_w M̂⁻¹ (rows scaled)
    return 0.5 * (DM + sp.transpose(DM))                              # sym(·)


def margins(gains, M_hat, eps_theta=DEFAULT_EPS_THETA, softness=None, relative=False) -> Margins:
    """m_1, m_2, m_3 and r* (paper-method §4) of proposed-controller gains
    (`controllers.proposed.Gains`, diagonals as vectors, optional trailing batch axes) for
    a nominal mass matrix M̂ (6, 6) and the bound ε_Θ ≥ ‖Θ_g‖². softness / relative: see
    the module notes (soft-min for smooth gradients)."""
    mn = lambda xs: _min(xs, softness, relative)
    K_s, K_ti, beta = gains.K_s, gains.K_theta_inv, jnp.asarray(gains.beta)
    m_1 = mn(list(K_s))                                               # λ_min(K_s)
    m_2 = mn(list(eigvalsh_jacobi(observer_matrix(gains.K_d, gains.K_w, M_hat))))
    K_theta = 1.0 / K_ti                                              # K_Θ = diag(1 / K_Θ⁻¹)
    lam_min = mn(list(K_theta))                                       # λ_min(K_Θ)
    lam_max = -mn(list(-K_theta))                                     # λ_max(K_Θ)
    m_3 = 2.0 * beta * lam_min                                        # 2 β λ_min(K_Θ)
    pos = beta > 0
    two_beta = jnp.where(pos, 2.0 * beta, 1.0)
    d = _min_positive([m_1 / two_beta, m_2 / two_beta, lam_min * jnp.ones_like(m_1 / two_beta)], softness, relative)
    d = jnp.where(pos, d, lam_min)                                    # min(m_1, m_2, m_3) / (2β)
    r_star = jnp.sqrt(lam_max * eps_theta / d)                        # r* = sqrt(2βλ_max ε_Θ / min m)
    return Margins(m_1=m_1, m_2=m_2, m_3=m_3, r_star=r_star)
