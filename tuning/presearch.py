"""A population search before the descent, while the gradient program compiles.

`uvms tune`'s first gradient step waits for XLA to compile the differentiated mission (tens of
seconds), while the batched forward program of the baselines (`baselines.make_batch_loss`:
the loss of a population, vmap over θ) compiles in about half that time. So the tuner starts
that compile in a background thread (`sweeps.engine.tuning_programs.Prepared`) and meanwhile
runs CMA-ES generations around the starting gains with the forward program, on the same loss
(same seeds, smooth metrics, stability penalty); the descent then starts from the best point
found, if it is better than the start:

    found = presearch(tuning, batch_loss, data, w, l_ref, m0, L0, generations=8, pop=16)
    found = presearch(..., generations=50, until=step_is_compiled)    # "auto": stop when ready
    # found = {"theta": (P,), "loss", "improved", "generations", "rollouts", "time_s"}

A fixed number of generations gives the same point whatever the machine (CMA-ES is seeded);
`until` (a function returning True once the gradient program is ready) trades that for never
keeping the descent waiting: it is checked after each generation, at least one of which runs.
"""

from __future__ import annotations

import math
import time

import numpy as np

from . import baselines

POP = 16               # candidates per generation (CMA-ES's population)
SIGMA = 0.3            # CMA-ES's initial step in θ (log-gains): a factor exp(0.3) ≈ 1.35


def presearch(tuning, batch_loss, data, w, l_ref, m0, L0: float, *, generations: int, until=None,
              pop: int = POP, sigma: float = SIGMA, seed: int = 0, dtype=np.float32) -> dict:
    """Up to `generations` CMA-ES generations from θ0 (module notes); L0 the loss at θ0. Returns
    the best θ (θ0 itself unless a candidate's loss is below L0), its loss, whether it improved,
    and the generations, rollouts and seconds spent."""
    per_eval = baselines.rollouts_per_eval(tuning)
    t0 = time.perf_counter()
    best = {"theta": np.asarray(tuning.space.theta0, np.float64), "loss": float(L0), "improved": False,
            "generations": 0, "rollouts": 0, "time_s": 0.0}
    if generations <= 0:
        return best
    records = baselines.cma_es(tuning, batch_loss, data, w, l_ref, m0, budget=generations * pop * per_eval,
                               pop=pop, sigma=sigma, seed=seed, dtype=dtype)
    for rec in records:
        best.update(generations=rec["generation"] + 1, rollouts=rec["rollouts"])
        if math.isfinite(rec["best_loss"]) and rec["best_loss"] < best["loss"]:
            best.update(theta=np.asarray(rec["best_theta"], np.float64), loss=float(rec["best_loss"]),
                        improved=True)
        if until is not None and until():
            break
    best["time_s"] = time.perf_counter() - t0
    return best
