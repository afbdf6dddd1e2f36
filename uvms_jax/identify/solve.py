"""Levenberg–Marquardt on the multiple-shooting residuals, and what the final Jacobian says.

    res  = solve.fit(pb, u0)                 # pure JAX (lax.while_loop): the caller jits it
    res  = solve.multistart(pb, U0)          # U0 (n, P): vmapped starts, the best kept
    unc  = solve.uncertainty(pb, res)        # numpy: std errors, 95 % intervals, correlations
    fits = solve.fit_percent(pb, layout, solve.predicted_samples(pb, res))   # 100 (1 − NRMSE) per channel

LM (Marquardt's scaling D = diag(N), Nielsen's damping update) on z = [u_θ; δ]:

    (N + λ D) Δz = −g,   z⁺ = Π(z + Δz),   ρ = (c − c⁺) / (−gᵀΔz − ½ Δzᵀ N Δz)

with N = JᵀWJ, g = JᵀWr (`shooting.normal_equations`), Π the projection on the box bounds
of the linear parameters (log-scale ones are unbounded in u), W the IRLS weights of a robust
loss. Held parameters (`Problem.free` = 0) get Δz = 0.

Covariance: the information about θ with the segment starts marginalised is the Schur
complement S = N_θθ − N_θδ N_δδ⁻¹ N_δθ, and cov(u) = s² S⁻¹ with s² = Σ r² / (m − p).
S is scaled to unit diagonal and decomposed; eigenvalues below RCOND × the largest are null
directions, and every parameter with a component above NULL_TOUCH in one of them gets an
infinite standard error (the data cannot tell it). Log-scale parameters map by the delta
method, σ_x = (x − offset) σ_u, and their intervals are offset + exp(u ± 1.96 σ_u).
"""

from __future__ import annotations

import numpy as np

import jax
import jax.numpy as jnp

from ..types import _pytree
from . import shooting

RCOND = 1e-10         # a scaled-information eigenvalue below RCOND × the largest is a null direction
NULL_TOUCH = 0.05     # ... and touches the parameters with |component| above this
CORR_FLAG = 0.95      # |correlation| above this is flagged
WIDE = 0.5            # a relative standard error above this: "not determined by the data"
Z95 = 1.959963984540054


@_pytree
class Result:
    """z (D,) the solution [u_θ; δ]; cost (); iterations (); N (D, D), g (D,) at z;
    converged () (bool); history (max_iter + 1, 2): cost and λ after each iteration (NaN after
    the last); r (S, R), c (S, dc) the standardised measurement and continuity residuals at z."""
    z: jax.Array
    cost: jax.Array
    iterations: jax.Array
    N: jax.Array
    g: jax.Array
    converged: jax.Array
    history: jax.Array
    r: jax.Array
    c: jax.Array


def _bounds(pb: shooting.Problem):
    lo, hi = pb.spec().u_bounds()
    pad = jnp.full(pb.n_segments * pb.n_local, jnp.inf)
    return jnp.concatenate([jnp.asarray(lo), -pad]), jnp.concatenate([jnp.asarray(hi), pad])


def fit(pb: shooting.Problem, u0, loss="l2", k=1.345, max_iter=60, xtol=1e-12, ftol=1e-15, lam0=1e-3,
        warmup=0, max_log_step=1.0, ptol=1e-12, iter_limit=None) -> Result:
    """LM from θ = u0 (P,) (unconstrained) and δ = 0; stops when a step moves no entry of z by
    more than xtol (1 + |z|), or an accepted step lowers the cost by less than ftol × cost, or,
    after an accepted step with λ ≤ 1 (a near Gauss–Newton step), the next step's predicted
    decrease is below ptol × cost (at cost c the optimum is then within √(2 ptol c) standard
    errors: the iterations after that only move the last digits, and each costs a Jacobian).
    iter_limit: a traced cap ≤ max_iter on the iterations (one compiled program serves fits
    with different caps; max_iter, static, sizes the history).
    The first `warmup` iterations move only the segment starts δ (θ held) (0: none; measured
    on the test model it doubled the iterations); a step that would change a log-scale parameter by
    more than max_log_step (a factor e) is shortened to that (the log scale has no gradient
    left once a parameter has run towards 0)."""
    P, D = pb.n_params, pb.n_params + pb.n_segments * pb.n_local
    lo, hi = _bounds(pb)
    z0 = jnp.clip(jnp.concatenate([u0, jnp.zeros(D - P, u0.dtype)]), lo, hi)
    fm_all = jnp.concatenate([pb.free, jnp.ones(D - P, u0.dtype)]) > 0
    fm_delta = jnp.concatenate([jnp.zeros(P, bool), jnp.ones(D - P, bool)])
    is_log = jnp.concatenate([jnp.asarray(pb.log, bool), jnp.zeros(D - P, bool)])

    # One evaluation of the normal equations per iteration (one copy in the program): at the
    # candidate z_c, which is accepted (or rejected) against the current z; the first
    # candidate is the start itself, accepted against an infinite cost.
    def body(s):
        z, N, g, c, r, cr, z_c, pred, lam, nu, it, done, hist = s
        N2, g2, c2, r2, cr2 = shooting.normal_equations(pb, z_c, loss, k)
        first = it == 0
        ok = first | (jnp.isfinite(c2) & (c2 < c))
        ratio = (c - c2) / jnp.where(pred > 0, pred, 1.0)          # actual / predicted decrease
        step = z_c - z
        warm = it <= warmup
        small = ~first & ~warm & (jnp.max(jnp.abs(step) / (1 + jnp.abs(z))) <= xtol)
        flat = ~first & ~warm & ok & (c - c2 <= ftol * c)
        lam = jnp.where(first, lam, jnp.where(ok, lam * jnp.maximum(1 / 3, 1 - (2 * ratio - 1) ** 3), lam * nu))
        nu = jnp.where(ok, 2.0, 2.0 * nu)
        z, N, g, c, r, cr = (jnp.where(ok, a, b) for a, b in ((z_c, z), (N2, N), (g2, g), (c2, c), (r2, r), (cr2, cr)))
        # (N + λ D) Δz = −g, solved Jacobi-scaled: columns of J differ by many decades (log
        # inertias, damping in N s/m, continuity rows 1e4-weighted), and with D = diag(N)
        # the scaled system (D^-½ N D^-½ + λ 1) y = −D^-½ g has a unit diagonal
        fm = jnp.where(it < warmup, fm_delta, fm_all)
        both = fm[:, None] & fm[None, :]
        d = jnp.diagonal(N)
        d = jnp.where(fm, jnp.maximum(d, 1e-30 * jnp.max(d)), 1.0)
        sc = 1.0 / jnp.sqrt(d)
        Ns = jnp.where(both, sc[:, None] * N * sc[None, :], jnp.eye(D, dtype=N.dtype))
        gs = jnp.where(fm, sc * g, 0.0)
        eye = jnp.eye(D, dtype=N.dtype)
        solve = lambda lam: -sc * jnp.linalg.solve(Ns + jnp.where(both, lam * eye, 0.0), gs)
        too_big = lambda dz: jnp.max(jnp.where(is_log, jnp.abs(dz), 0.0)) > max_log_step

        def damp(t):                      # raise λ until no log-scale parameter moves by > max_log_step
            lam, dz, i = t
            return 4.0 * lam, solve(4.0 * lam), i + 1
        if pb.log_scale:
            lam, dz, _ = jax.lax.while_loop(lambda t: too_big(t[1]) & (t[2] < 30), damp, (lam, solve(lam), 0))
        else:                             # no log-scale parameter: the plain step
            dz = solve(lam)
        z_next = jnp.clip(z + dz, lo, hi)
        st = z_next - z
        pred = -(g @ st + 0.5 * st @ (N @ st))                    # predicted decrease
        tiny = ~first & ~warm & ok & (lam <= 1.0) & (pred <= ptol * c)
        done = small | flat | tiny | (lam > 1e16)
        hist = hist.at[it].set(jnp.stack([c, lam]))
        return z, N, g, c, r, cr, z_next, pred, lam, nu, it + 1, done, hist

    limit = max_iter if iter_limit is None else jnp.minimum(iter_limit, max_iter)
    cond = lambda s: (~s[11]) & (s[10] < limit + 1)
    one = jnp.ones((), u0.dtype)
    R = sum(o.weight.shape[1] * o.weight.shape[2] for o in pb.obs.values())     # shooting.residuals' shapes
    r0, c0 = jnp.zeros((pb.n_segments, R), u0.dtype), jnp.zeros((pb.n_segments, pb.cont_weight.shape[0]), u0.dtype)
    s = jax.lax.while_loop(cond, body, (z0, jnp.zeros((D, D), u0.dtype), jnp.zeros(D, u0.dtype), jnp.inf * one, r0,
                                        c0, z0, one, lam0 * one, 2.0 * one, jnp.zeros((), jnp.int32),
                                        jnp.zeros((), bool), jnp.full((max_iter + 1, 2), jnp.nan, u0.dtype)))
    return Result(z=s[0], cost=s[3], iterations=s[10], N=s[1], g=s[2], converged=s[11], history=s[12],
                  r=s[4], c=s[5])


def multistart(pb: shooting.Problem, U0, **kw) -> Result:
    """`fit` from every row of U0 (n, P) (vmapped), the lowest cost kept."""
    res = jax.vmap(lambda u: fit(pb, u, **kw))(U0)
    best = jnp.argmin(jnp.where(jnp.isfinite(res.cost), res.cost, jnp.inf))
    return jax.tree_util.tree_map(lambda a: a[best], res)


def starts(pb: shooting.Problem, n: int, seed=0, spread=0.3, typical=None):
    """(n, P) starts in u: the prior, then n − 1 perturbations: log-scale parameters × e^{±spread·N(0,1)},
    linear ones + spread·typical·N(0,1) (typical (P,): scale of each; default `params.typical`)."""
    from . import params
    spec = pb.spec()
    u0 = np.asarray(spec.to_u(jnp.asarray(pb.prior)))
    typ = params.typical(pb.model, pb.names) if typical is None else np.asarray(typical, float)
    rng = np.random.default_rng(seed)
    lo, hi = (np.asarray(b) for b in spec.u_bounds())
    out = [u0]
    for _ in range(n - 1):
        e = rng.normal(size=u0.shape)
        out.append(np.clip(np.where(np.asarray(pb.log), u0 + spread * e, u0 + spread * typ * e), lo, hi))
    return np.stack(out)


def uncertainty(pb: shooting.Problem, res: Result, m=None) -> dict:
    """Standard errors, 95 % intervals and correlations of θ from the final N (module notes).
    m: the number of measurement residuals (default: the unpadded ones of pb)."""
    P, d, S = pb.n_params, pb.n_local, pb.n_segments
    N = np.asarray(res.N, float)
    z = np.asarray(res.z, float)
    r, c = np.asarray(res.r), np.asarray(res.c)
    if m is None:
        m = int(sum(np.count_nonzero(np.asarray(o.weight)) for o in pb.obs.values()))
    n_exp = len(pb.experiments)
    dof = max(m - P - d * n_exp, 1)           # the starts join into one initial state per experiment
    s2 = float(np.sum(r * r) + np.sum(c * c)) / dof
    A, B, C = N[:P, :P], N[:P, P:], N[P:, P:]
    Schur = A - B @ np.linalg.solve(C, B.T) if S * d else A
    Schur = 0.5 * (Schur + Schur.T)
    free = np.asarray(pb.free) > 0
    diag = np.diag(Schur)
    dead = (diag <= 1e-300) | ~free
    scale = np.where(dead, 1.0, np.sqrt(np.where(dead, 1.0, diag)))
    Sn = Schur / np.outer(scale, scale)
    Sn[dead, :] = 0.0
    Sn[:, dead] = 0.0
    w, V = np.linalg.eigh(Sn)
    null = w <= RCOND * max(w.max(), 1e-300)
    touched = dead.copy()
    for j in np.flatnonzero(null):
        touched |= (np.abs(V[:, j]) > NULL_TOUCH) & free
    keep = ~null
    inv = (V[:, keep] / w[keep]) @ V[:, keep].T                     # pseudo-inverse on the rest
    cov_u = s2 * inv / np.outer(scale, scale)
    std_u = np.sqrt(np.maximum(np.diag(cov_u), 0.0))
    std_u = np.where(touched, np.inf, std_u)
    std_u = np.where(free, std_u, 0.0)
    spec = pb.spec()
    u = z[:P]
    x = np.asarray(spec.to_x(jnp.asarray(u)))
    log = np.asarray(pb.log)
    off = np.asarray(pb.offset)
    std_x = np.where(log, np.abs(x - off) * std_u, std_u)
    with np.errstate(over="ignore", invalid="ignore"):
        lo95 = np.where(log, off + np.exp(u - Z95 * std_u), x - Z95 * std_x)
        hi95 = np.where(log, off + np.exp(u + Z95 * std_u), x + Z95 * std_x)
    lo95 = np.where(np.isfinite(std_u), lo95, -np.inf)
    lo95 = np.where(log & ~np.isfinite(std_u), off, lo95)
    hi95 = np.where(np.isfinite(std_u), hi95, np.inf)
    sd = np.sqrt(np.maximum(np.diag(cov_u), 1e-300))
    corr = cov_u / np.outer(sd, sd)
    corr[touched, :] = np.nan
    corr[:, touched] = np.nan
    np.fill_diagonal(corr, 1.0)
    rel = np.where(x != 0, std_x / np.maximum(np.abs(x), 1e-300), np.where(std_x > 0, np.inf, 0.0))
    if np.any(log):
        rel = np.where(log, np.where(np.isfinite(std_u), np.expm1(std_u), np.inf), rel)
    pairs = [(pb.names[i], pb.names[j], float(corr[i, j])) for i in range(P) for j in range(i + 1, P)
             if np.isfinite(corr[i, j]) and abs(corr[i, j]) > CORR_FLAG]
    determined = free & np.isfinite(std_u) & (rel <= WIDE)
    return {"names": pb.names, "value": x, "std": std_x, "lo95": lo95, "hi95": hi95, "rel_std": rel,
            "infinite": touched & free, "determined": determined, "corr": corr, "correlated": pairs,
            "s2": s2, "dof": dof, "m": m, "null_directions": int(np.count_nonzero(null & ~np.all(Sn == 0, 0)))}


def _euler(q):
    """Roll, pitch, yaw rows (N, 3) of unit quaternion rows (N, 4), yaw unwrapped."""
    w, x, y, z = q.T
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1, 1))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([np.unwrap(roll), pitch, np.unwrap(yaw)], axis=1)


COMPONENTS = {"position": ("x", "y", "z"), "quat": ("roll", "pitch", "yaw"), "nu": tuple("uvwpqr"),
              "omega": ("p", "q", "r"), "depth": ("z",)}


def predicted_samples(pb: shooting.Problem, res: Result) -> dict:
    """channel -> the simulated values (S, M, k) at the samples, recovered from the final
    residuals (no second program): ŷ = y + r σ, and for the attitude q̂ = y ⊗ [√(1 − |e/2|²), e/2]
    with e = 2 vec(y* ⊗ q̂) the residual times σ."""
    out = {}
    for ch, r in shooting.split_residuals(pb, np.asarray(res.r)).items():
        o = pb.obs[ch]
        w = np.asarray(o.weight)
        e = np.where(w > 0, np.asarray(r) / np.where(w > 0, w, 1.0), 0.0)
        y = np.asarray(o.y)
        if ch.split(".")[0] == "quat":
            v = 0.5 * e
            half = np.concatenate([np.sqrt(np.maximum(1.0 - np.sum(v * v, -1, keepdims=True), 0.0)), v], -1)
            aw, av, bw, bv = y[..., :1], y[..., 1:], half[..., :1], half[..., 1:]
            out[ch] = np.concatenate([aw * bw - np.sum(av * bv, -1, keepdims=True),
                                      aw * bv + bw * av + np.cross(av, bv)], -1)
        else:
            out[ch] = y + e
    return out


def fit_percent(pb: shooting.Problem, layout, pred: dict, experiment=None) -> dict:
    """{"channel.component": 100 (1 − ‖y − ŷ‖ / ‖y − ȳ‖)} over the real samples (of one
    experiment, or all); attitude compared as roll, pitch, yaw [rad]."""
    seg_ok = np.ones(pb.n_segments, bool) if experiment is None else np.array(
        [e == experiment for e in layout.seg_experiment])
    out = {}
    for ch, o in pb.obs.items():
        ok = layout.valid[ch] & seg_ok[:, None]
        y, yh = np.asarray(o.y)[ok], np.asarray(pred[ch])[ok]
        if len(y) < 2:
            continue
        base = ch.split(".")[0]
        if base == "quat":
            y, yh = _euler(y / np.linalg.norm(y, axis=1, keepdims=True)), _euler(yh)
        names = COMPONENTS.get(base, tuple(str(i + 1) for i in range(y.shape[1])))
        for j, nm in enumerate(names):
            den = np.linalg.norm(y[:, j] - y[:, j].mean())
            out[f"{ch}.{nm}"] = float(100.0 * (1.0 - np.linalg.norm(y[:, j] - yh[:, j]) / den)) if den > 0 else float("nan")
    return out
