"""The reporting half of `uvms tune`: held-out evaluation of initial vs tuned gains, the
history plots, the gradient-free baselines at equal budget and the tracking-vs-energy
Pareto front. Files as listed in `sweeps/tune.py`."""

from __future__ import annotations

import dataclasses
import functools
import math
import time

import numpy as np

from ..columns import J_NAMES, param_columns
from ..output import write_json
from ..plots import baselines_figure, pareto_figure, tune_history
from ..progress import Progress

plot_history = tune_history      # loss.png, margins.png; sweeps/tune.py imports it from here


def _gains_dict(g) -> dict:
    """{gain: number or list} at the gains' own precision (as gains.toml writes them)."""
    from ..config.gains import as_tables
    return as_tables({"g": g})["g"]


def holdout_eval(missions, holdout, gain_sets):
    """{scenario: (J (B, H, 8), diverged (B, H))} of a list of vehicle gain sets on the
    held-out seeds, exact metrics, one program per scenario."""
    from tuning.evaluate import stack_gains
    from ..engine import tuning_programs
    out = {}
    for m, prob in zip(missions, holdout):
        J, div = tuning_programs.holdout(m, prob)(stack_gains(gain_sets), prob.data)
        out[m.name] = (np.asarray(J, np.float64), np.asarray(div, bool))
    return out


def summarise(J, div, weights):
    """Mean J (8,) and loss over the non-diverged seeds, the diverged count."""
    ok = ~div
    Jm = J[ok].mean(0) if ok.any() else np.full(8, np.nan)
    loss = float(Jm @ np.asarray(weights)) if ok.any() else math.nan
    return {**{n: float(x) for n, x in zip(J_NAMES, Jm)}, "loss": loss, "diverged": int(div.sum())}


@functools.cache
def _margins():
    """jit(`stability.margins`): one compiled program per process (eagerly, its Jacobi loop
    compiles anew at every call)."""
    import jax
    from uvms_jax import stability
    return jax.jit(stability.margins)


def exact_margins(vehicle, M_hat, eps_theta):
    mg = _margins()(vehicle, M_hat, eps_theta)
    return {"m_1": float(mg.m_1), "m_2": float(mg.m_2), "m_3": float(mg.m_3), "r_star": float(mg.r_star)}


START_WHY = ("the tuner works on log gains: a gain at its lower bound (β = 0) starts just above it (β at "
             "1e-3), a tied group at the geometric mean of its entries, a value outside its bounds inside them")


def start_changes(given, start) -> dict:
    """{gain: {"given": values, "start": values}} of the gains whose value at the tuner's start
    point (`GainSpace.gains(theta0)`) is not the one given (beyond float32 rounding): START_WHY."""
    out = {}
    for f in dataclasses.fields(given):
        a, b = (np.asarray(getattr(g, f.name), np.float64) for g in (given, start))
        if not np.allclose(a, b, rtol=1e-5, atol=0.0):
            out[f.name] = {"given": a.tolist(), "start": b.tolist()}
    return out


def start_note(changes) -> str:
    """One line on where the tuner starts when that is not at the given gains ('' when it is)."""
    if not changes:
        return ""
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    moved = "; ".join(f"{k} {fmt(v['given'])} -> {fmt(v['start'])}" for k, v in changes.items())
    return f"the tuner starts at {moved} (given -> start: {START_WHY})"


def final_report(cfg, tuning, missions, holdout, initial, tuned, objective, out, say, *, given, rollouts, loop_s,
                 t_start, steps, stopped=None):
    """report.json / report.md: the tuner's start point `initial` (history.csv's step 0) vs tuned
    on the held-out seeds, and the gains as `given` beside them where the start moved them
    (`start_changes`). wall_s runs from t_start (the start of the command, after imports) to
    the end of the held-out evaluation; `stopped`: why the gradient loop ended ({"reason", "message"})."""
    changes = start_changes(given, initial)
    with Progress(say).phase(f"held-out evaluation of the {'given, ' if changes else ''}starting and tuned gains "
                             f"on {cfg['holdout']} seeds (exact metrics; its program compiles on first use)"):
        res = holdout_eval(missions, holdout, [initial, tuned])
        res_given = holdout_eval(missions, holdout, [given, given]) if changes else {}
    wall_s = time.perf_counter() - t_start
    rep = {"scenarios": {}, "weights": cfg["weights"], "holdout_seeds": cfg["holdout"],
           "tuning_seeds": cfg["seeds"], "steps": steps, "stopped": stopped, "rollouts": rollouts,
           "loop_s": loop_s, "wall_s": wall_s,
           "initial_gains": _gains_dict(initial), "tuned_gains": _gains_dict(tuned),
           "given_gains": _gains_dict(given), "start_changes": changes,
           "initial_is": "the tuner's start point: history.csv's step 0 (--starts K: start 0)"
                         + (f"; {START_WHY}" if changes else ", the gains as given")}
    for name, (J, div) in res.items():
        a, b = summarise(J[0], div[0], cfg["weights"]), summarise(J[1], div[1], cfg["weights"])
        rep["scenarios"][name] = {"initial": a, "tuned": b,
                                  "loss_change": (b["loss"] - a["loss"]) / a["loss"] if a["loss"] else math.nan}
    if changes:
        rep["given"] = {"scenarios": {name: summarise(J[0], div[0], cfg["weights"]) for name, (J, div) in res_given.items()}}
    if tuning.certified:
        M_hat = missions[0].nominal.M_hat
        rep["margins"] = {"initial": exact_margins(initial, M_hat, objective.eps_theta),
                          "tuned": exact_margins(tuned, M_hat, objective.eps_theta),
                          "r_max": objective.r_bound, "margin_fraction": objective.margin_fraction}
        if changes:
            rep["given"]["margins"] = exact_margins(given, M_hat, objective.eps_theta)
        rep["certified"] = bool(all(rep["margins"]["tuned"][k] > 0 for k in ("m_1", "m_2", "m_3"))
                                and rep["margins"]["tuned"]["r_star"] <= objective.r_bound)
    write_json(out / "report.json", rep)
    lines = [f"# uvms tune: {cfg['controller']} on {', '.join(cfg['scenarios'])}", "",
             f"{steps} steps, {rollouts} rollouts, {loop_s:.1f} s in the gradient loop, {wall_s:.1f} s in all; "
             f"{cfg['holdout']} held-out seeds (exact metrics)"
             + (f"; stopped: {stopped['message']}" if stopped else ""), "",
             "initial: the tuner's start point, history.csv's step 0"
             + (f"; it is not the gains as given (the row 'given'): {start_note(changes)}." if changes else
                ", the gains as given."), "",
             "| scenario | gains | " + " | ".join(J_NAMES) + " | loss | diverged |",
             "|---" * 12 + "|"]
    for name, r in rep["scenarios"].items():
        rows = ([("given", rep["given"]["scenarios"][name])] if changes else []) + [(w, r[w]) for w in ("initial", "tuned")]
        for which, s in rows:
            lines.append(f"| {name} | {which} | " + " | ".join(f"{s[j]:.4g}" for j in J_NAMES)
                         + f" | {s['loss']:.4g} | {s['diverged']} |")
        lines.append(f"| {name} | change | | | | | | | | | {100 * r['loss_change']:+.1f} % | |")
    if tuning.certified:
        mg = {**({"given": rep["given"]["margins"]} if changes else {}), **rep["margins"]}
        lines += ["", "| margins | m_1 | m_2 | m_3 | r* |", "|---|---|---|---|---|"]
        for which in ("given",) * bool(changes) + ("initial", "tuned"):
            x = mg[which]
            lines.append(f"| {which} | {x['m_1']:.4g} | {x['m_2']:.4g} | {x['m_3']:.4g} | {x['r_star']:.4g} |")
        lines.append(f"\nr* bound {mg['r_max']:.4g}; tuned gains certified: {rep['certified']}")
    (out / "report.md").write_text("\n".join(lines) + "\n")
    for name, r in rep["scenarios"].items():
        given_loss = f" (given gains {rep['given']['scenarios'][name]['loss']:.5g})" if changes else ""
        say(f"  held-out {name}: loss {r['initial']['loss']:.5g}{given_loss} -> {r['tuned']['loss']:.5g} "
            f"({100 * r['loss_change']:+.1f} %), diverged {r['initial']['diverged']} -> {r['tuned']['diverged']}")
    if tuning.certified:
        t = rep["margins"]["tuned"]
        say(f"  tuned margins m_1 {t['m_1']:.4g}, m_2 {t['m_2']:.4g}, m_3 {t['m_3']:.4g}, r* {t['r_star']:.4g}"
            f" (bound {rep['margins']['r_max']:.4g})")
    return rep


def best_so_far(history) -> np.ndarray:
    """The gradient run's best loss after each step (history rows): the lowest loss of the
    steps whose gradient was finite, as `tuning.gradient.run` keeps it for the gains it writes
    (a skipped step's loss, or a NaN one, does not count; NaN until a step counts)."""
    losses = [math.nan if h["skipped"] else h["loss"] for h in history]
    return np.fmin.accumulate(np.asarray(losses, float))


def run_baselines(cfg, missions, tuning, holdout, data, w, l_ref, m0, history, per_eval, out, say, dtype,
                  pre_s=0.0, rollouts0=0):
    """Random search and CMA-ES on the same loss with budget_factor x the gradient's
    rollouts; baselines.csv (method, generation, rollouts, best_loss, time_s: seconds from
    the method's start, its compilation included), baselines.png (against rollouts and
    wall time) and a summary per method: final best loss, rollouts, wall time, the held-out
    loss of its best gains (exact metrics, the report's seeds) and the rollouts and seconds
    the gradient run needed to reach its final best loss. The gradient method's clock starts
    where its first compile does: pre_s seconds (the starting loss, its compile, and
    --presearch with its rollouts0) before its first step."""
    import jax.numpy as jnp
    from ..engine import tuning_programs
    from ..store import write_csv
    grad_best = best_so_far(history)
    grad_x = [(h["step"] + 1) * per_eval + rollouts0 for h in history]
    grad_t = pre_s + np.cumsum([h["time_s"] for h in history])  # from the method's start, every compile included
    curves, summary = {"gradient": (grad_x, list(grad_best), list(grad_t))}, {}
    rows = [["gradient", int(h["step"]), x, float(b), float(t)]
            for h, x, b, t in zip(history, grad_x, grad_best, grad_t)]
    batch_loss = tuning_programs.batch_loss(missions, tuning)
    args = (tuning, batch_loss, data, w, jnp.asarray(l_ref, dtype), jnp.asarray(m0, dtype))
    best, timed = {}, {"gradient": _gradient_timed(tuning.space, history, grad_t)}
    for method in cfg["baselines"]:
        budget = int(cfg["budget_factor"] * (len(history) * per_eval + rollouts0))
        with Progress(say).phase(f"{method}: {budget} rollouts of the same loss (the population program "
                                 "compiles on first use)"):
            every, wall = _baseline(method, args, budget, cfg, dtype)
        rows += [[method, r["generation"], r["rollouts"], r["best_loss"], r["time_s"]] for r in every]
        curves[method] = tuple([r[k] for r in every] for k in ("rollouts", "best_loss", "time_s"))
        timed[method] = [(r["time_s"], r["best_loss"], r["best_theta"]) for r in every]
        recs = [r for r in every if r["rollouts"] <= budget]         # the rollout budget's run
        xs, ys = [r["rollouts"] for r in recs], [r["best_loss"] for r in recs]
        final = ys[-1] if ys else math.nan
        i = next((i for i, b in enumerate(grad_best) if b <= final), None)
        hit, hit_t = (grad_x[i], float(grad_t[i])) if i is not None else (None, None)
        summary[method] = {"final_best_loss": final, "rollouts": xs[-1] if xs else 0, "wall_s": wall,
                           "gradient_rollouts_to_reach": hit,
                           "gradient_fraction": (hit / xs[-1]) if (hit and xs) else None,
                           "gradient_time_to_reach": hit_t, "gradient_time_fraction": hit_t / wall if hit else None}
        best[method] = recs[-1]["best_theta"] if recs else tuning.space.theta0
        say(f"  {method}: best loss {final:.5g} after {xs[-1] if xs else 0} rollouts, {wall:.1f} s; gradient reached "
            + (f"it after {hit} ({100 * hit / xs[-1]:.0f} % of the rollouts), {hit_t:.1f} s "
               f"({100 * hit_t / wall:.0f} % of the time)" if hit else "it never"))
    held = heldout_losses(missions, holdout, [tuning.space.gains(jnp.asarray(th, dtype)) for th in best.values()],
                          cfg["weights"])
    for method, h in zip(best, held):
        summary[method]["holdout_loss"], summary[method]["holdout_diverged"] = h
    summary["gradient"] = {"final_best_loss": float(grad_best[-1]) if len(grad_best) else math.nan,
                           "rollouts": len(history) * per_eval + rollouts0,
                           "wall_s": float(grad_t[-1]) if len(grad_t) else 0.0, "before_first_step_s": pre_s}
    if cfg["baseline_seconds"]:
        summary["budgets"] = equal_budgets(cfg, missions, holdout, tuning.space, timed, dtype)
    write_csv(out / "baselines.csv", ["method", "generation", "rollouts", "best_loss", "time_s"], rows)
    baselines_figure(out, curves)
    return summary


def _gradient_timed(space, history, grad_t):
    """[(seconds from the method's start, best loss so far, best θ so far)] per gradient step
    (θ rebuilt from history's gain columns: the point whose loss the row records)."""
    from tuning.params import _inverse
    labels = param_columns(space.labels())
    out, best, best_theta = [], math.inf, None
    for h, t in zip(history, grad_t):
        if math.isfinite(h["loss"]) and h["loss"] < best:
            best = h["loss"]
            best_theta = np.array([_inverse(float(h[c]), g) for c, g in zip(labels, space.groups)])
        out.append((float(t), best, best_theta))
    return out


def equal_budgets(cfg, missions, holdout, space, timed, dtype) -> dict:
    """{budget seconds: {method: {"time_s", "best_loss", "holdout_loss", "holdout_diverged"}}}
    at budgets S/4, S/2, S (S = --baseline-seconds): each method's best gains when the budget
    ran out (its last record by then; null before its first), held out on the report's seeds."""
    import jax.numpy as jnp
    S = float(cfg["baseline_seconds"])
    picks = []                                              # (budget, method, time, best loss, θ)
    for b in (S / 4, S / 2, S):
        for method, recs in timed.items():
            done = [r for r in recs if r[0] <= b and r[2] is not None]
            picks.append((b, method) + (done[-1] if done else (None, None, None)))
    found = [p for p in picks if p[4] is not None]
    held = heldout_losses(missions, holdout, [space.gains(jnp.asarray(p[4], dtype)) for p in found], cfg["weights"])
    scores = dict(zip([(p[0], p[1]) for p in found], held))
    out = {}
    for b, method, t, loss, _ in picks:
        h = scores.get((b, method))
        out.setdefault(f"{b:g}", {})[method] = {"time_s": t, "best_loss": loss,
                                                "holdout_loss": h[0] if h else None,
                                                "holdout_diverged": h[1] if h else None}
    return out


def _baseline(method, args, budget, cfg, dtype):
    """(records, wall seconds) of one gradient-free method run from the start (the first
    generation compiles the population program unless this process has it). With
    --baseline-seconds S it goes on past the rollout budget until S seconds; the wall time is
    then the rollout budget's (its last record's time)."""
    from tuning import baselines
    gen = baselines.random_search if method == "random" else baselines.cma_es
    seconds = cfg["baseline_seconds"]
    t0, recs = time.perf_counter(), []
    for rec in gen(*args, budget=budget if not seconds else 2 ** 62, pop=cfg["population"], seed=cfg["seed"],
                   dtype=dtype):
        recs.append(rec)
        if seconds and rec["rollouts"] >= budget and rec["time_s"] >= seconds:
            break
    within = [r for r in recs if r["rollouts"] <= budget]
    wall = within[-1]["time_s"] if seconds and within else time.perf_counter() - t0
    return recs, wall


def heldout_losses(missions, holdout, gain_sets, weights):
    """[(held-out loss summed over the scenarios, diverged seeds)] per gain set, evaluated
    two at a time (the report's compiled [initial, tuned] program)."""
    out = []
    for k in range(0, len(gain_sets), 2):
        pair = gain_sets[k:k + 2]
        res = holdout_eval(missions, holdout, pair + pair[-1:] * (2 - len(pair)))
        for i in range(len(pair)):
            s = [summarise(J[i], div[i], weights) for J, div in res.values()]
            out.append((float(sum(x["loss"] for x in s)), int(sum(x["diverged"] for x in s))))
    return out


def pareto(cfg, tuning, opt, data, missions, holdout, l_ref, J0, m0, out, args, say, dtype, resolved, job=None):
    """K runs of L = (1 − λ) T / T_0 + λ J8 / J8_0 (T = the tracking terms of --weights, T_0 and
    J8_0 at the start), λ = (k + ½) / K ascending, each warm-started from the last, all in
    one compiled step program (weights are arguments). Held-out tracking and J8 of every
    point, the starting and the paper's gains -> pareto.csv, pareto.png."""
    import jax.numpy as jnp
    from tuning import gradient
    from ..config.gains import paper_gains
    from ..engine import tuning_programs
    from ..store import write_csv
    from ..output import plant_info, write_manifest
    K = cfg["pareto"]
    w_track = np.asarray(cfg["weights"], np.float64).copy()
    w_track[7] = 0.0
    T0 = float(np.sum(J0 @ w_track))
    E0 = float(np.sum(J0[:, 7]))
    if T0 <= 0 or E0 <= 0:
        from ..errors import UsageError
        raise UsageError("--pareto needs a positive tracking loss and J8 at the starting gains")
    step_fn = tuning_programs.step(missions, tuning, opt, tuning_programs.opt_settings(cfg), cfg["mode"],
                                   cfg["checkpoint"])
    theta = tuning.space.theta0
    points = []
    t0 = time.perf_counter()
    for k in range(K):
        lam = (k + 0.5) / K
        w = (1 - lam) * w_track / T0
        w[7] += lam / E0
        ones = np.ones(len(tuning.problems))
        best = None
        for rec in gradient.run(tuning, opt, step_fn, theta, data, w, ones, m0, steps=cfg["steps"],
                                patience=cfg["patience"], time_limit=cfg["time_limit"], dtype=dtype):
            best = rec
        theta = best["best_theta"]
        points.append((lam, theta))
        say(f"  pareto λ = {lam:.3f}: loss {best['best_loss']:.4g} after {best['step'] + 1} steps")
    space = tuning.space
    sets = [missions[0].gains.vehicle] + [space.gains(jnp.asarray(th, dtype)) for _, th in points]
    paper = paper_gains(missions[0].controller_name, missions[0].model.n_joints, missions[0].spec)
    import uvms_jax as u
    sets.append(u.cast(paper, dtype))
    res = holdout_eval(missions, holdout, sets)
    rows = []
    labels = ["initial"] + [f"lambda={lam:.3f}" for lam, _ in points] + ["paper"]
    for i, lab in enumerate(labels):
        T = E = 0.0
        ndiv = 0
        for J, div in res.values():
            s = summarise(J[i], div[i], w_track)
            T, E, ndiv = T + s["loss"], E + s["J8"], ndiv + s["diverged"]
        rows.append({"point": lab, "lambda": points[i - 1][0] if 0 < i <= K else None, "tracking": T, "J8": E,
                     "diverged": ndiv})
    write_csv(out / "pareto.csv", list(rows[0]), [list(r.values()) for r in rows])
    pareto_figure(out, rows, K, bool(cfg["gains"]))
    write_json(out / "pareto.json", {"points": rows, "wall_s": time.perf_counter() - t0})
    write_manifest(out, args, {"job": None if job is None else job.as_dict(), "resolved": resolved, **plant_info(missions[0]), "complete": True})
    say(f"wrote {out}/pareto.csv, pareto.png")
    return 0
