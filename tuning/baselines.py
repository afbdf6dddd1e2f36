"""Gradient-free baselines at an equal simulation budget: random search and CMA-ES.

Both minimise the SAME tuning loss as the gradient method (`Tuning.loss`, same seeds,
smooth metrics, stability penalty) in the same θ space, and count rollouts the same way:
one evaluation of θ costs S × n_problems rollouts (S seeds). A population of candidates is
evaluated in one batched program (`make_batch_loss`: vmap over θ).

    for rec in random_search(tuning, batch_loss, data, w, l_ref, m0, budget=..., pop=16):
    for rec in cma_es(tuning, batch_loss, data, w, l_ref, m0, budget=..., pop=16, sigma=0.5):
        rec = {"rollouts", "best_loss", "best_theta", "generation", "time_s"}

CMA-ES is the `cmaes` package (Hamano et al., a well-kept NumPy implementation), started
at θ0 with step size σ in θ space (log-gains: σ = 0.5 ≈ a factor 1.6).
"""

from __future__ import annotations

import math
import time

import jax
import numpy as np

from .objective import Tuning

METHODS = ("random", "cmaes")


def make_batch_loss(tuning: Tuning):
    """jit(Θ (B, P), data, w, l_ref, m0) -> L (B,): the tuning loss of B candidates."""
    def f(thetas, data, w, l_ref, m0):
        return jax.vmap(lambda th: tuning.loss(th, data, w, l_ref, m0, checkpoint=False)[0])(thetas)
    return jax.jit(f)


def _evaluate(batch_loss, thetas, pop, data, w, l_ref, m0, dtype):
    """Losses of (n, P) candidates, padded to the compiled population size; NaN -> inf."""
    n = thetas.shape[0]
    pad = np.concatenate([thetas, np.repeat(thetas[-1:], pop - n, axis=0)]) if n < pop else thetas
    L = np.asarray(batch_loss(np.asarray(pad, dtype), data, w, l_ref, m0), np.float64)[:n]
    return np.where(np.isfinite(L), L, math.inf)


def random_search(tuning: Tuning, batch_loss, data, w, l_ref, m0, *, budget: int, pop: int = 16,
                  spread: float = 1.0, seed: int = 0, dtype=np.float32):
    """Candidates log-uniform within `spread` decades of the starting gains (the first
    generation includes θ0 itself); yields a record per generation until `budget` rollouts."""
    tuning_rollouts = _rollouts_per_eval(tuning, data)
    rng = np.random.default_rng(seed)
    space = tuning.space
    best, best_theta, used, gen = math.inf, space.theta0, 0, 0
    t0 = time.perf_counter()
    while used + tuning_rollouts <= budget:
        n = min(pop, (budget - used) // tuning_rollouts)
        cand = space.sample_box(rng, n, spread)
        if gen == 0:
            cand[0] = space.theta0
        L = _evaluate(batch_loss, cand, pop, data, w, l_ref, m0, dtype)
        used += n * tuning_rollouts
        i = int(np.argmin(L))
        if L[i] < best:
            best, best_theta = float(L[i]), cand[i].copy()
        yield {"method": "random", "generation": gen, "rollouts": used, "best_loss": best,
               "best_theta": best_theta, "time_s": time.perf_counter() - t0}
        gen += 1


def cma_es(tuning: Tuning, batch_loss, data, w, l_ref, m0, *, budget: int, pop: int = 16,
           sigma: float = 0.5, seed: int = 0, dtype=np.float32):
    """CMA-ES (`cmaes.CMA`) from θ0; yields a record per generation until `budget` rollouts."""
    from cmaes import CMA
    tuning_rollouts = _rollouts_per_eval(tuning, data)
    space = tuning.space
    es = CMA(mean=np.asarray(space.theta0, np.float64), sigma=float(sigma), population_size=int(pop),
             seed=int(seed))
    best, best_theta, used, gen = math.inf, space.theta0, 0, 0
    t0 = time.perf_counter()
    while used + es.population_size * tuning_rollouts <= budget:
        cand = np.stack([es.ask() for _ in range(es.population_size)])
        L = _evaluate(batch_loss, cand, es.population_size, data, w, l_ref, m0, dtype)
        used += cand.shape[0] * tuning_rollouts
        i = int(np.argmin(L))
        if L[i] < best:
            best, best_theta = float(L[i]), cand[i].copy()
        finite = np.where(np.isfinite(L), L, 1e30)
        es.tell([(cand[j], float(finite[j])) for j in range(cand.shape[0])])
        yield {"method": "cmaes", "generation": gen, "rollouts": used, "best_loss": best,
               "best_theta": best_theta, "time_s": time.perf_counter() - t0}
        gen += 1


def _rollouts_per_eval(tuning: Tuning, data) -> int:
    """Rollouts in one loss evaluation: seeds summed over the problems."""
    return int(sum(np.shape(jax.tree_util.tree_leaves(d.dists)[0])[0] for d in data))


def rollouts_per_eval(tuning: Tuning) -> int:
    return _rollouts_per_eval(tuning, tuning.data())
