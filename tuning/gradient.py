"""Gradient tuning with optax: value-and-grad and the update in one `jit`.

    opt  = optimizer(lr=0.1, steps=60)                  # clip → Adam → schedule, NaN-guarded
    step = make_step(tuning, opt, mode="reverse")       # jitted (θ, opt_state, data, w, l_ref, m0)
    for rec in run(tuning, opt, step, theta0, ...):     # one dict per step (history row)
        ...
    multi = make_multistep(tuning, opt)                 # K starts in one vmapped program:
    for rec in run(tuning, opt, multi, thetas0, ...):   # θ0 (K, P), per-start arrays in rec

Modes. "reverse": `jax.value_and_grad` through the whole `lax.scan`, with `checkpoint`
levels of `jax.checkpoint` (`uvms_jax.checkpoint`): 1 (the default) wraps each control
period, so the backward pass keeps only the scan carry per step and recomputes the period
(memory T × carry instead of T × every intermediate); L ≥ 2 nests segments (about
L·T^(1/L) carries, one more forward sweep per level); 0 keeps everything. Each period
keeps its measurement-noise draws (a checkpoint policy) instead of rerunning the random
generator, and the forward dynamics are differentiated by the implicit-function theorem
on RNEA (`uvms_jax.dynamics`), not through the ABA; inside a period the arm's link bodies
are checkpointed too. At 50 s, 8 seeds, on the 2-core CPU one level costs 4.78× the
loss-only forward pass in time and 235× in memory (benchmarks/results/tune_cost_reverse.json;
`python benchmarks/tune_cost.py` measures every level).
"forward": P Jacobian-vector products (one per parameter, vmapped, `jax.jvp`) — no
stored trajectory at all; cheaper than reverse only for a handful of parameters (tied
gains).

NaN guards: a step whose loss or gradient is not finite leaves the optimiser state unchanged
(`optax.apply_if_finite`) and is counted in the record (`skipped`); `run` then backs off,
θ ← θ_ok + ½ (θ − θ_ok) with θ_ok the last point whose step was finite (a point with a
non-finite gradient stays one: retrying it would skip forever, and apply_if_finite applies
its update after `max_skips` consecutive skips). Early
stopping: `patience` steps without the loss improving on the best by more than `rel_tol`
(the best θ is the lowest loss seen, however small the improvement).
Checkpoint / resume: `save_state` / `load_state` write θ, the best θ, the optimiser state
and the step count to one .npz (atomic replace); the loop resumes from them.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .objective import Tuning
from .params import TuningError

OPTIMIZERS = ("adam", "sgd")
SCHEDULES = ("constant", "cosine", "exponential")
MODES = ("reverse", "forward")


def optimizer(lr: float = 0.1, steps: int = 60, name: str = "adam", schedule: str = "cosine",
              clip: float = 1.0, max_skips: int = 10) -> optax.GradientTransformation:
    """clip_by_global_norm(clip) → adam | sgd(momentum 0.9) with a learning-rate schedule
    (cosine decay to lr/10 over `steps`, exponential to lr/10, or constant), wrapped in
    apply_if_finite (at most `max_skips` consecutive non-finite steps are skipped)."""
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise TuningError(f"learning rate must be a positive number, got {lr}")
    if name not in OPTIMIZERS:
        raise TuningError(f"unknown optimizer {name!r} (choose from {', '.join(OPTIMIZERS)})")
    if schedule not in SCHEDULES:
        raise TuningError(f"unknown schedule {schedule!r} (choose from {', '.join(SCHEDULES)})")
    if not (math.isfinite(clip) and clip > 0):
        raise TuningError(f"gradient clip must be a positive number, got {clip}")
    n = max(int(steps), 1)
    if schedule == "cosine":
        sched = optax.cosine_decay_schedule(lr, n, alpha=0.1)
    elif schedule == "exponential":
        sched = optax.exponential_decay(lr, n, 0.1)
    else:
        sched = optax.constant_schedule(lr)
    core = optax.adam(sched) if name == "adam" else optax.sgd(sched, momentum=0.9)
    return optax.apply_if_finite(optax.chain(optax.clip_by_global_norm(clip), core), max_skips)


def value_and_grad(tuning: Tuning, mode: str = "reverse", checkpoint: int = 1):
    """f(θ, data, w, l_ref, m0) -> ((L, aux), ∂L/∂θ) in the chosen mode (not jitted)."""
    if mode not in MODES:
        raise TuningError(f"unknown gradient mode {mode!r} (choose from {', '.join(MODES)})")

    def loss(theta, data, w, l_ref, m0):
        return tuning.loss(theta, data, w, l_ref, m0, checkpoint=checkpoint)

    if mode == "reverse":
        return jax.value_and_grad(loss, has_aux=True)

    def fwd(theta, data, w, l_ref, m0):
        f = lambda th: loss(th, data, w, l_ref, m0)
        basis = jnp.eye(theta.shape[0], dtype=theta.dtype)
        (val, aux), (dval, _) = jax.vmap(lambda v: jax.jvp(f, (theta,), (v,)), out_axes=((None, None), 0))(basis)
        return (val, aux), dval
    return fwd


def _step(tuning: Tuning, opt: optax.GradientTransformation, mode: str, checkpoint: int):
    """(θ, opt_state, data, w, l_ref, m0) -> (θ_new, opt_state_new, L, aux, |g|, finite), not jitted;
    aux["grad"] is the gradient ∂L/∂θ (P,) itself."""
    vg = value_and_grad(tuning, mode, checkpoint)

    def step(theta, opt_state, data, w, l_ref, m0):
        (L, aux), g = vg(theta, data, w, l_ref, m0)
        updates, opt_state = opt.update(g, opt_state, theta)
        finite = jnp.isfinite(L) & jnp.all(jnp.isfinite(g))
        return optax.apply_updates(theta, updates), opt_state, L, {**aux, "grad": g}, jnp.linalg.norm(g), finite
    return step


def make_step(tuning: Tuning, opt: optax.GradientTransformation, mode: str = "reverse", checkpoint: int = 1,
              compiler_options: dict | None = None):
    """jit(θ, opt_state, data, w, l_ref, m0) -> (θ_new, opt_state_new, L, aux, |g|, finite)
    (aux: the loss's, and "grad" ∂L/∂θ); `compiler_options` go to `jax.jit`."""
    return jax.jit(_step(tuning, opt, mode, checkpoint), compiler_options=compiler_options)


def make_multistep(tuning: Tuning, opt: optax.GradientTransformation, mode: str = "reverse", checkpoint: int = 1,
                   compiler_options: dict | None = None):
    """Multi-start: jit(Θ (K, P), opt states (leading K), data, w, l_ref (K, n_problems),
    m0 (K, 4)) -> the outputs of `make_step` with a leading axis K. K starts descend in one
    vmapped program (K × seeds lanes per rollout), each with its own optimiser state, NaN
    guard and stability hinge; lane k is the single-start step from Θ[k]."""
    return jax.jit(jax.vmap(_step(tuning, opt, mode, checkpoint), in_axes=(0, 0, None, None, 0, 0)),
                   compiler_options=compiler_options)


def make_loss(tuning: Tuning, checkpoint: int = 0, compiler_options: dict | None = None):
    """jit(θ, data, w, l_ref, m0) -> (L, aux): the loss alone (no gradient)."""
    return jax.jit(lambda th, d, w, l, m: tuning.loss(th, d, w, l, m, checkpoint=checkpoint),
                   compiler_options=compiler_options)


def save_state(path, theta, best_theta, best_loss, opt_state, step, stale):
    """θ, best θ, best loss, optimiser state leaves, step and stale count to an .npz (atomic)."""
    leaves = jax.tree_util.tree_leaves(opt_state)
    arrays = {f"opt_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, theta=np.asarray(theta), best_theta=np.asarray(best_theta), best_loss=np.asarray(best_loss, float),
             step=int(step), stale=int(stale), n_opt=len(leaves), **arrays)
    tmp.replace(path)


def load_state(path, opt_state_like):
    """(θ, best θ, best loss, optimiser state, step, stale) from `save_state`'s file."""
    with np.load(path) as z:
        leaves, treedef = jax.tree_util.tree_flatten(opt_state_like)
        if int(z["n_opt"]) != len(leaves):
            raise TuningError(f"{path}: optimiser state does not match this run (delete it to start over)")
        new = [jnp.asarray(z[f"opt_{i}"], jnp.asarray(l).dtype) for i, l in enumerate(leaves)]
        return (np.asarray(z["theta"]), np.asarray(z["best_theta"]), _value(np.asarray(z["best_loss"])),
                jax.tree_util.tree_unflatten(treedef, new), int(z["step"]), int(z["stale"]))


def run(tuning: Tuning, opt, step_fn, theta0, data, weights, l_ref, m0, *, steps: int, patience: int = 15,
        rel_tol: float = 1e-4, time_limit: float | None = None, state_path=None, resume: bool = False,
        dtype=None, line_search=None):
    """Run up to `steps` optimiser steps; yield one record per step:

        {"step", "loss", "tracking", "penalty", "J" (n_problems, 8), "diverged", "margins" (4,),
         "grad_norm", "skipped", "time_s", "theta" (P,), "best_loss", "best_theta", "stop"}

    (loss etc. at θ_k before its update). Multi-start: with θ0 (K, P) and `step_fn` from
    `make_multistep`, every per-start entry gains a leading axis K (loss (K,), J (K, n, 8),
    theta and best_theta (K, P), best_loss (K,) per start); l_ref and m0 may be given once
    for all starts. best_loss / best_theta: the lowest finite loss seen and its θ. Stops early
    after `patience` steps in which no start's loss improved on its best by a relative
    `rel_tol`, or when the steps after the first have taken `time_limit`
    seconds (the first step of a process compiles; it is not counted). "stop" is None while
    the run goes on, and on the last record the reason it ends: "steps", "patience" or
    "time_limit". With `state_path` the state is saved after every step, once its record has
    been consumed (so a record written by the caller is never lost or repeated on resume: a
    kill between the two leaves one record more than the state's step, and the caller keeps
    the state's count); `resume` continues from it. `line_search` (a `linesearch.LineSearch`,
    single start only): each finite update is searched along (records gain "alpha", the
    multiple of the update taken, 0 where the loss rose at every point and θ stayed); its scale
    restarts at 1 on resume."""
    dtype = dtype or jnp.zeros(()).dtype
    theta = jnp.asarray(theta0, dtype)
    starts = theta.shape[0] if theta.ndim == 2 else None
    opt_state = opt.init(theta) if starts is None else jax.vmap(opt.init)(theta)
    best_theta, best_loss, k0, stale = np.asarray(theta0, np.float64), np.full(starts or (), math.inf), 0, 0
    if resume and state_path is not None and Path(state_path).exists():
        th, best_theta, best_loss, opt_state, k0, stale = load_state(state_path, opt_state)
        theta = jnp.asarray(th, dtype)
    w = jnp.asarray(weights, dtype)
    l_ref, m0 = jnp.asarray(l_ref, dtype), jnp.asarray(m0, dtype)
    if starts is not None:
        l_ref = jnp.broadcast_to(l_ref, (starts, l_ref.shape[-1]))
        m0 = jnp.broadcast_to(m0, (starts, m0.shape[-1]))
    ok_theta = theta                     # the last point whose step was finite (the back-off anchor;
                                         # a resumed run starts it afresh)
    t_start = None                       # set after the first step (which compiles)
    for k in range(k0, steps):
        if stale >= patience:
            break
        t0 = time.perf_counter()
        new_theta, new_state, L, aux, gnorm, finite = step_fn(theta, opt_state, data, w, l_ref, m0)
        L = np.asarray(L, np.float64)
        dt = time.perf_counter() - t0
        t_start = time.perf_counter() if t_start is None else t_start
        th_np = np.asarray(theta, np.float64)
        finite = np.asarray(finite, bool)
        significant = finite & (L < best_loss * (1 - rel_tol))        # what patience counts
        better = finite & (L < best_loss)                             # the best: the lowest loss seen
        best_loss = np.where(better, L, best_loss)
        best_theta = np.where(better[..., None], th_np, best_theta)
        stale = 0 if np.any(significant) else stale + 1
        over = time_limit is not None and time.perf_counter() - t_start > time_limit
        stop = "steps" if k + 1 >= steps else "patience" if stale >= patience else "time_limit" if over else None
        rec = {"step": k, "loss": _value(L), "tracking": _value(aux["tracking"]), "penalty": _value(aux["penalty"]),
               "J": np.asarray(aux["J_mean"], np.float64), "diverged": np.asarray(aux["diverged"]),
               "margins": np.asarray(aux["margins"], np.float64), "grad_norm": _value(gnorm),
               "skipped": _value(~finite), "time_s": dt, "theta": th_np,
               "best_loss": _value(best_loss), "best_theta": best_theta, "stop": stop}
        if line_search is not None:
            if starts is not None:
                raise TuningError("the line search takes a single start")
            alpha = 0.0
            if bool(finite):
                proposed, info = line_search(theta, new_theta, float(L), data, w, l_ref, m0)
                new_theta, alpha = jnp.asarray(proposed, dtype), info["alpha"]
            rec["alpha"] = alpha
        next_theta = _advance(theta, new_theta, ok_theta, finite)
        ok_theta = jnp.where(_lanes(finite), theta, ok_theta)          # θ_k's step was finite
        theta, opt_state = next_theta, new_state
        yield rec
        if state_path is not None:
            save_state(state_path, theta, best_theta, best_loss, opt_state, k + 1, stale)
        if stop is not None:
            break


def _lanes(flag):
    """A per-start flag (K,) broadcast against θ (K, P); a scalar flag as it is."""
    flag = jnp.asarray(flag)
    return flag[..., None] if flag.ndim else flag


def _advance(theta, new_theta, ok_theta, finite):
    """θ after a step: its update where the step was finite, else halfway back to the last
    finite point, θ_ok + ½ (θ − θ_ok) (per start)."""
    return jnp.where(_lanes(finite), new_theta, ok_theta + 0.5 * (theta - ok_theta))


def _value(x):
    """A 0-d result as a Python scalar (float or bool), a per-start one as a NumPy array."""
    x = np.asarray(x)
    if x.ndim:
        return x.astype(np.float64) if x.dtype.kind == "f" else x
    return bool(x) if x.dtype == bool else float(x)
