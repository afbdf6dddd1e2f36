"""`uvms tune`: gradient tuning of a controller's gains under the stability condition.

Writes to --out (default runs/tune-S2-proposed):

    gains.toml      the tuned gains ([controller] and [joints] tables; readable by every command)
    history.csv     one row per optimiser step: loss, tracking, penalty, J1..J8 (smooth, mean over
                    the tuning seeds and scenarios), margin_1..3, r_star, grad_norm, skipped,
                    time_s, rollouts, and the parameters (--starts K: of the start with the
                    lowest loss at that step)
    starts.csv      (--starts K > 1) one row per step and start: loss, tracking, penalty, diverged,
                    grad_norm, skipped and the parameters
    report.json     initial vs tuned gains on HELD-OUT seeds (exact metrics): each J, loss,
                    diverged, margins m_1..m_3 and r*, wall time and rollouts spent; report.md
    loss.png, margins.png
    baselines.csv, baselines.png   (--baselines random,cmaes) best loss vs rollouts, same loss
    pareto.csv, pareto.png         (--pareto K) tracking vs J8 on held-out seeds
    checkpoint.npz, manifest.json  rerunning the same command resumes from the last step

A config TOML (--config) may hold a [tune] table with the flags' names (dashes as
underscores) and [tune.gains.NAME] tables: tie, min, max, transform (docs/formats.md#tune).
Flags given on the command line win over the file.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ..config.models import resolve_model
from ..errors import UsageError
from ..config.tune import DEFAULTS, resolve  # noqa: F401  (DEFAULTS: the [tune] keys)
from .tune_flags import add_parser  # noqa: F401  (the command's parser: commands.REGISTRY)
from ..columns import J_NAMES, MARGINS, param_columns
from ..output import write_json

HOLDOUT_OFFSET = 1_000_000       # held-out seeds: seed + HOLDOUT_OFFSET + i (never used in tuning)
STOPS = {"steps": "reached --steps", "patience": "no improvement in --patience steps",
         "time_limit": "--time-limit reached (the steps after the first, which compiles)",
         None: "no steps left (this --out holds the state of a finished loop)"}


def run(args) -> int:
    cfg = resolve(args)
    from ..store import Store, check_out
    from ..config.controllers import out_label
    out = check_out(args.out or f"runs/tune-{'-'.join(cfg['scenarios'])}-{out_label(cfg['controller'])}")
    with Store.open(out, "tune") as store:
        return _run(args, cfg, store)


def _setup(args, cfg, say):
    """(missions, space, objective, optimiser, tuning, holdout, base model) of the run (UsageError on bad input)."""
    import jax.numpy as jnp
    from tuning import gradient
    from tuning.objective import Objective, Tuning, problem_from_mission
    from tuning.params import GainSpace, GainOption, TuningError
    from ..engine.batch import draws
    from ..config.job import build
    from ..config.uncertainty import robust_spec
    dtype = jnp.float64 if args.x64 else jnp.float32
    base = resolve_model(args)
    plant = {k: cfg[k] for k in ("control_dt", "substeps", "delay", "sensors")}
    from ..config.mission_args import scenario_for
    missions = [build(base, scenario_for(cfg, s, dtype), cfg["controller"], cfg["gains"], cfg["duration"], dtype,
                      cfg["current_model"], params=cfg["params"], **plant)
                for s in cfg["scenarios"]]
    spec, model_unc = robust_spec(cfg["uncertainty"])
    try:
        space = GainSpace.make(missions[0].gains.vehicle, cfg["gain_options"], cfg["free"],
                               GainOption(tie=cfg["tie"]), spec=missions[0].spec)
        objective = Objective(weights=tuple(cfg["weights"]), risk=cfg["risk"], cvar_alpha=cfg["cvar_alpha"],
                              stability_weight=cfg["stability_weight"], margin_fraction=cfg["margin_fraction"],
                              r_max=cfg["r_max"], eps_theta=cfg["eps_theta"],
                              adjoint_clip=None if cfg["adjoint_clip"] == "auto" and cfg["mode"] != "reverse"
                              else cfg["adjoint_clip"])             # auto: reverse mode's default
        opt = gradient.optimizer(cfg["lr"], cfg["steps"], cfg["optimizer"], cfg["schedule"], cfg["clip"])
        if cfg["mode"] not in gradient.MODES:
            raise TuningError(f"unknown gradient mode {cfg['mode']!r} (choose from {', '.join(gradient.MODES)})")
        if cfg["adjoint_clip"] not in (None, "auto") and cfg["mode"] != "reverse":
            raise TuningError("--adjoint-clip bounds the adjoint of reverse mode: drop it or use --mode reverse")
    except TuningError as e:
        raise UsageError(str(e)) from None
    certified = cfg["controller"] == "proposed"
    plants = lambda n, seed0: plant_draws(model_unc, n, seed0, dtype)
    problems = tuple(problem_from_mission(m, draws(m, cfg["seeds"], cfg["seed"], spec),
                                          plants(cfg["seeds"], cfg["seed"])) for m in missions)
    held = cfg["seed"] + HOLDOUT_OFFSET
    holdout = tuple(problem_from_mission(m, draws(m, cfg["holdout"], held, spec), plants(cfg["holdout"], held))
                    for m in missions)
    tuning = Tuning(space, problems, objective, certified)
    robust = f", one plant draw per seed ({', '.join(model_unc)})" if model_unc else ""
    say(f"tuning {space.size} parameters of {cfg['controller']} on {', '.join(cfg['scenarios'])} "
        f"({base.name}), {cfg['seeds']} seeds{robust}, {cfg['mode']} mode")
    return missions, space, objective, opt, tuning, holdout, base, dtype


def plant_draws(model_unc, n, seed0, dtype):
    """Robust tuning: n model draws {name: (n,) or (n, 3)} of the uncertainty file's model
    quantities (numpy's generator seeded with seed0: the tuning seeds' draws are fixed over
    the run, the held-out seeds' are others); None without model quantities."""
    if not model_unc:
        return None
    import jax.numpy as jnp
    from ..config.uncertainty import draw_model_values
    values = draw_model_values(model_unc, n, np.random.default_rng(seed0))
    return {k: jnp.asarray(v, dtype) for k, v in values.items()}


def _run(args, cfg, store) -> int:
    import jax.numpy as jnp
    from tuning.objective import margins_of
    from ..config.describe import describe, print_or_go
    from ..config.gains import write_gains_file
    from ..engine import tuning_programs as programs
    from ..output import model_info, plant_info, run_info
    from ..progress import Progress, cache_hint
    from .tune_report import start_changes, start_note
    say = (lambda *a: None) if args.quiet or args.print_job else (lambda *a: print(*a, flush=True))
    t_all = time.perf_counter()
    out = store.path
    missions, space, objective, opt, tuning, holdout, base, dtype = _setup(args, cfg, say)
    data, theta0, certified = tuning.data(), space.theta0, tuning.certified
    m0 = np.asarray(margins_of(space, jnp.asarray(theta0, dtype), missions[0].nominal.M_hat,
                               objective.eps_theta)) if certified else np.zeros(4)
    resolved = {k: v for k, v in cfg.items() if k != "gain_options"}
    resolved["gain_options"] = {k: dataclasses.asdict(v) for k, v in cfg["gain_options"].items()}
    draws0 = tuning.problems[0].data.model_draws
    resolved.update(model=base.name, x64=bool(args.x64), parameters=param_columns(space.labels()),
                    model_uncertainty=sorted(draws0) if draws0 else [])
    store.resolved = resolved
    job = describe("tune", args, base, {m.name: m for m in missions}, tune=resolved,
                   mission_file={"files": cfg["mission_files"], "content": cfg["mission_content"]} or None)
    print_or_go(job, args)
    t_method = time.perf_counter()          # the gradient method's clock starts here (tune_report.run_baselines)
    step_ready = _compile_step_early(cfg, missions, tuning, opt, data, theta0, m0, dtype)
    w = jnp.asarray(cfg["weights"], dtype)
    with Progress(say).phase("compiling the tuning loss and evaluating the starting gains", cache_hint()):
        _, aux0 = programs.loss(missions, tuning)(jnp.asarray(theta0, dtype), data, w,
                                                  jnp.ones(len(tuning.problems), dtype), jnp.asarray(m0, dtype))
        J0 = np.asarray(aux0["J_mean"], np.float64)
    l_ref = J0 @ np.asarray(cfg["weights"])
    if np.any(np.asarray(aux0["diverged"]) >= cfg["seeds"]) or not np.all(np.isfinite(l_ref)) or np.any(l_ref <= 0):
        raise UsageError("the starting gains diverge on every tuning seed (or give a zero loss): start from gains that run")
    say(f"  start: loss {float(np.sum(l_ref)):.5g} (smooth J, tuning seeds); "
        + ("margins " + ", ".join(f"{x:.3g}" for x in m0) if certified else "no stability certificate"))
    start = space.gains(jnp.asarray(theta0, dtype))             # the tuner's start: history.csv's step 0
    given = missions[0].gains.vehicle
    note = start_note(start_changes(given, start))
    if note:
        say("  " + note)
    if cfg["pareto"]:
        from .tune_report import pareto
        return pareto(cfg, tuning, opt, data, missions, holdout, l_ref, J0, m0, out, args, say, dtype, resolved,
                      job)
    manifest = {"job": job.as_dict(), **model_info(args, base), **plant_info(missions[0]), **run_info(args),
                "complete": False}
    pre = _presearch(store, cfg, missions, tuning, data, theta0, l_ref, m0, dtype, say, step_ready)
    manifest["presearch"] = pre
    starts = space.starts(cfg["starts"], cfg["start_spread"], cfg["seed"]) if cfg["starts"] > 1 else (
        np.asarray(pre["theta"]) if pre and pre["improved"] else theta0)
    rollouts0 = pre["rollouts"] if pre else 0
    pre_s = time.perf_counter() - t_method          # the starting loss (and the presearch) before the loop
    history, stopped, loop_s = _loop(store, cfg, missions, tuning, opt, data, starts, l_ref, m0, dtype, say,
                                     manifest, rollouts0)
    per_eval = _rollouts_per_step(cfg, tuning)                                 # rollouts per step
    state_path = out / "checkpoint.npz"
    best_theta = _best_from(state_path) if state_path.exists() else theta0     # best loss seen, not the last
    tuned = space.gains(jnp.asarray(best_theta, dtype))
    _write_gains(out / "gains.toml", missions[0].controller_name, tuned, missions[0].gains.joints, write_gains_file)
    from .tune_report import final_report, plot_history
    plot_history(out, history, certified)
    report = final_report(cfg, tuning, missions, holdout, start, tuned, objective, out, say, given=given,
                          rollouts=len(history) * per_eval + rollouts0, loop_s=loop_s, t_start=t_all,
                          steps=len(history), stopped=stopped)
    if cfg["baselines"]:
        from .tune_report import run_baselines
        report["baselines"] = run_baselines(cfg, missions, tuning, holdout, data, w, l_ref, m0, history, per_eval,
                                            out, say, dtype, pre_s=pre_s, rollouts0=rollouts0)
        tuned_held = [v["tuned"] for v in report["scenarios"].values()]       # the same held-out seeds
        report["baselines"]["gradient"].update(holdout_loss=float(sum(v["loss"] for v in tuned_held)),
                                               holdout_diverged=int(sum(v["diverged"] for v in tuned_held)))
        write_json(out / "report.json", report)
    exported = _export_params(cfg, space, tuned, history, say)
    store.write_manifest({**manifest, "complete": True, "export_params": exported})
    say(f"wrote {out}/gains.toml, history.csv, report.json, report.md, loss.png"
        + (", margins.png" if certified else "") + (f", {exported['file']}" if exported else ""))
    return 0


def _loop(store, cfg, missions, tuning, opt, data, theta0, l_ref, m0, dtype, say, manifest, rollouts0=0):
    """The gradient loop from θ0 (P,) or K starts (K, P), with history.csv (and starts.csv)
    appended per step through the store, resumed from checkpoint.npz; returns (history rows,
    {"reason", "message"}, loop seconds). rollouts0: spent before the loop (--presearch)."""
    from tuning import gradient
    from ..columns import TUNE_UNITS, write_units
    from ..engine import tuning_programs as programs
    from ..progress import Eta, Progress, cache_hint
    state_path = store.path / "checkpoint.npz"
    resume = _resume(store, state_path)
    store.write_manifest(manifest)
    space, K = tuning.space, cfg["starts"]
    header = (["step", "loss", "tracking", "penalty"] + J_NAMES + MARGINS
              + ["diverged", "grad_norm", "skipped", "time_s", "rollouts"] + ["step_taken"] * bool(cfg["line_search"])
              + param_columns(space.labels()))
    tables = {"history.csv": header}
    if K > 1:
        tables["starts.csv"] = STARTS_HEADER + param_columns(space.labels())
    for name, cols in tables.items():
        if not resume:
            (store.path / name).unlink(missing_ok=True)
        store.table(name, cols, keep=_state_step(state_path) * (1 if name == "history.csv" else K) if resume else 0)
    write_units(store.path, tables, TUNE_UNITS)
    history = _read_history(store.path / "history.csv")
    per_step = _rollouts_per_step(cfg, tuning)
    step_fn = programs.step(missions, tuning, opt, programs.opt_settings(cfg), cfg["mode"], cfg["checkpoint"],
                            multi=K > 1)
    reason, t_loop, eta = None, time.perf_counter(), Eta(cfg["steps"] - len(history), cfg["time_limit"])
    search = None
    if cfg["line_search"]:
        from tuning.linesearch import LineSearch
        search = LineSearch(programs.batch_loss(missions, tuning), dtype=dtype)
    records = gradient.run(tuning, opt, step_fn, theta0, data, cfg["weights"], l_ref, m0, steps=cfg["steps"],
                           patience=cfg["patience"], time_limit=cfg["time_limit"], state_path=state_path,
                           resume=resume, dtype=dtype, line_search=search)
    first = f"step {len(history)}: tracing and compiling the tuning gradient and taking the step"
    note = f"{cfg['mode']} mode, {cfg['seeds']} seeds x {len(tuning.problems)} scenario(s); {cache_hint()}"
    for rec in Progress(say).first(records, first, note):
        lane = _lanes(rec, K)
        best = lane[int(np.argmin([np.nan_to_num(r["loss"], nan=np.inf) for r in lane]))]   # lowest loss now
        J = best["J"].mean(0) if len(tuning.problems) == 1 else best["J"].sum(0)
        row = ([rec["step"], best["loss"], best["tracking"], best["penalty"]] + list(J) + list(best["margins"])
               + [int(np.sum(best["diverged"])), best["grad_norm"], best["skipped"], rec["time_s"],
                  (rec["step"] + 1) * per_step + rollouts0] + ([rec["alpha"]] if "alpha" in rec else [])
               + _param_values(space, best["theta"]))
        if K > 1:
            store.append("starts.csv", [[rec["step"], k, r["loss"], r["tracking"], r["penalty"],
                                         int(np.sum(r["diverged"])), r["grad_norm"], r["skipped"]]
                                        + _param_values(space, r["theta"]) for k, r in enumerate(lane)])
        store.append("history.csv", [row])
        history.append(dict(zip(header, row)))
        reason = rec["stop"]
        say(f"  step {rec['step']:4d}  loss {best['loss']:.5g}  penalty {best['penalty']:.3g}  "
            f"|g| {best['grad_norm']:.3g}  {rec['time_s']:.2f} s{'  (skipped: non-finite)' if best['skipped'] else ''}"
            + (f"  step x{rec['alpha']:g}" if "alpha" in rec else "")
            + (f"  (best of {K} starts)" if K > 1 else "") + f"  {eta.tick()}".rstrip())
    stopped = {"reason": reason, "message": STOPS[reason] + f" after {len(history)} steps"}
    say(f"  stopped: {stopped['message']}")
    return history, stopped, time.perf_counter() - t_loop


STARTS_HEADER = ["step", "start", "loss", "tracking", "penalty", "diverged", "grad_norm", "skipped"]
LANE_KEYS = ("loss", "tracking", "penalty", "J", "diverged", "margins", "grad_norm", "skipped", "theta")


def _lanes(rec, K):
    """A step record of `gradient.run` as K per-start records (the record itself when K = 1)."""
    if K == 1:
        return [rec]
    return [{key: (rec[key][k].item() if np.ndim(rec[key][k]) == 0 else rec[key][k]) for key in LANE_KEYS}
            for k in range(K)]


def _param_values(space, theta):
    import jax.numpy as jnp
    g = space.gains(jnp.asarray(theta))
    vals = []
    for grp in space.groups:
        v = np.asarray(getattr(g, grp.name), np.float64)
        vals.append(float(v) if grp.index is None else float(v[grp.index[0]]))
    return vals


def _best_from(state_path):
    """The best θ (P,) of the loop's state (of the start with the lowest best loss, multi-start)."""
    with np.load(state_path) as z:
        theta, loss = np.asarray(z["best_theta"]), np.asarray(z["best_loss"])
    return theta if theta.ndim == 1 else theta[int(np.argmin(np.nan_to_num(loss, nan=np.inf)))]


def _compile_step_early(cfg, missions, tuning, opt, data, theta0, m0, dtype):
    """Start compiling the gradient step in a background thread (`tuning_programs.Prepared`),
    for the arguments `gradient.run` will give it, while the starting loss compiles and runs:
    the two compiles share the machine's cores instead of following each other. One start only
    (the multi-start program keeps its compile at the first step). Returns a function that
    says whether that compile is done (None where nothing was started)."""
    if cfg["starts"] > 1 or cfg["pareto"]:
        return None
    import jax
    import jax.numpy as jnp
    from ..engine import tuning_programs as programs
    theta = jnp.asarray(theta0, dtype)
    l_ref = jax.ShapeDtypeStruct((len(tuning.problems),), jnp.dtype(dtype))      # J0·w: known after the loss
    step_fn = programs.step(missions, tuning, opt, programs.opt_settings(cfg), cfg["mode"], cfg["checkpoint"])
    start = getattr(step_fn, "start", None)                     # a Prepared program (a stand-in may be a function)
    if start is None:
        return None
    example = (theta, opt.init(theta), data, jnp.asarray(cfg["weights"], dtype), l_ref, jnp.asarray(m0, dtype))
    start(*example)
    return lambda: step_fn.ready(*example)


def _presearch(store, cfg, missions, tuning, data, theta0, l_ref, m0, dtype, say, step_ready):
    """--presearch: CMA-ES generations with the batched forward loss while the gradient step
    compiles (`tuning.presearch`); its record (theta, loss, improved, generations, rollouts,
    time_s), kept in the manifest. None when off; on resume, the record of the interrupted run
    (its descent's state is in checkpoint.npz)."""
    if not cfg["presearch"]:
        return None
    if store.previous is not None and (store.path / "checkpoint.npz").exists() and store.same_run() \
            and not store.previous.get("complete") and store.previous.get("presearch"):
        return store.previous["presearch"]
    import jax.numpy as jnp
    from tuning.presearch import presearch
    from ..config.tune import PRESEARCH_AUTO_CAP
    from ..engine import tuning_programs as programs
    from ..progress import Progress, cache_hint
    w, lr, m = jnp.asarray(cfg["weights"], dtype), jnp.asarray(l_ref, dtype), jnp.asarray(m0, dtype)
    auto = cfg["presearch"] == "auto"
    L0 = float(programs.loss(missions, tuning)(jnp.asarray(theta0, dtype), data, w, lr, m)[0])
    with Progress(say).phase("population search (CMA-ES) while the gradient compiles", cache_hint()):
        found = presearch(tuning, programs.batch_loss(missions, tuning), data, w, lr, m, L0,
                          generations=PRESEARCH_AUTO_CAP if auto else cfg["presearch"],
                          until=step_ready if auto else None, pop=cfg["population"], seed=cfg["seed"],
                          dtype=dtype)
    say(f"  presearch: {found['generations']} generations, {found['rollouts']} rollouts, "
        f"{found['time_s']:.1f} s: loss {L0:.5g} -> {found['loss']:.5g}"
        + ("" if found["improved"] else " (no better point: the descent starts from the given gains)"))
    return {**found, "theta": [float(x) for x in found["theta"]], "start_loss": L0}


def _rollouts_per_step(cfg, tuning) -> int:
    """Rollouts one step costs: seeds x problems per start, and the line search's points."""
    from tuning import baselines
    from tuning.linesearch import ALPHAS
    return baselines.rollouts_per_eval(tuning) * (cfg["starts"] + (len(ALPHAS) if cfg["line_search"] else 0))


def _export_params(cfg, space, tuned, history, say):
    """--export-params: the tuned gains (the free ones) as an ArduPilot parameter file
    (`config.params_file`); the manifest's record of it, or None without the flag."""
    if cfg["export_params"] is None:
        return None
    from ..config import params_file
    names = sorted({g.name for g in space.groups})
    values = params_file.export_values(tuned, names)
    best = min((r["loss"] for r in history if math.isfinite(r["loss"])), default=None)
    warnings = params_file.write(cfg["export_params"], values, cfg["params_format"], cfg["firmware"],
                                 mission=",".join(cfg["scenarios"]), loss=best)
    for w in warnings:
        say("  " + w)
    return {"file": str(cfg["export_params"]), "format": cfg["params_format"], "firmware": cfg["firmware"],
            "parameters": names, "warnings": warnings}


def _write_gains(path, controller, vehicle, joints, writer):
    writer(path, {controller: vehicle, "joints": joints})


def _read_history(path):
    """The rows of history.csv kept on resume, as numbers and flags."""
    from ..store import read_csv
    return [{k: (float(v) if v not in ("true", "false") else v == "true") for k, v in r.items()}
            for r in read_csv(path)]


def _resume(store, state_path) -> bool:
    """True when --out holds an unfinished run of the same settings (continue it); a
    different run's directory is refused, a finished one of the same settings restarts."""
    if store.previous is None or not state_path.exists():
        state_path.unlink(missing_ok=True)
        return False
    if not store.same_run():
        raise UsageError(f"{store.path} holds a different tuning run: use another --out or delete it")
    if store.previous.get("complete"):
        state_path.unlink()
        return False
    return True


def _state_step(state_path) -> int:
    """The number of steps the saved state has taken (history.csv keeps as many rows)."""
    with np.load(state_path) as z:
        return int(z["step"])
