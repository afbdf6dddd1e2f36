"""`uvms identify`: fit the plant's hydrodynamic parameters to recorded runs, with error bars.

Logs in (`sweeps.logs`: a map file, or self-describing .npz / wide .csv files), the model's
values as priors and starting point, output-error multiple shooting and Levenberg–Marquardt
(`uvms_jax.identify`), then in --out: the identified model file (readable by --model),
report.json / report.md (each parameter with its standard error and 95 % interval,
correlations above 0.95 flagged, fit % per channel on the training and the held-out
experiments) and measured-vs-simulated plots. Exit status 1 when the identified model
predicts the held-out experiments no better than the prior; 2 on an input error.

Identification always runs in float64 (Levenberg–Marquardt on the normal equations needs it).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..errors import UsageError
from .flags import common

DEFAULT_FREE = ("added_mass.u", "added_mass.v", "added_mass.w", "damping_quadratic.u", "damping_quadratic.v",
                "damping_quadratic.w", "buoyancy")
DT_DEFAULT, DT_RANGE = 0.02, (0.02, 0.05)      # --dt without commands; the auto --dt's range [s]
EXAMPLES = """Examples (from the repository root; synthetic logs first, then the fit):
  uvms simulate --model tests/models/phoenix_2link.toml --scenario S1 --duration 8 --out runs/id-logs
  uvms identify --logs runs/id-logs/trajectory.npz --model tests/models/phoenix_2link.toml --free added_mass.u,added_mass.w,damping_quadratic.w,buoyancy --segment 2 --out runs/id
  uvms simulate --model runs/id/identified.toml --scenario S1 --duration 8 --out runs/id-check

Parameters: added_mass.u..r (lumped inertia M_RB + M_A per axis), damping_linear.u..r,
damping_quadratic.u..r, buoyancy (W - B), cob.x|y|z, thrust_gain[.j], thrust_asymmetry[.j] (reverse /
forward gain), time_constant[.j], friction.j, friction_coulomb.j, payload, current.x|y|z@EXPERIMENT.
Log formats: docs/formats.md#logs"""


def add_parser(sub):
    """The `uvms identify` subcommand and its flags."""
    e = sub.add_parser("identify", help="fit the plant's hydrodynamic parameters to recorded logs",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description=__doc__, epilog=EXAMPLES)
    common(e)
    e.add_argument("--logs", nargs="+", default=None, metavar="MAP|LOG",
                   help="a map file (TOML) naming every experiment's files, columns, units and frames, or one "
                        "or more self-describing logs (.npz of uvms simulate, canonical wide .csv), space- or "
                        "comma-separated; "
                        "docs/formats.md#logs")
    e.add_argument("--data-root", default=None, help="where the map file's data files are (overrides its data_root)")
    e.add_argument("--free", default=None, metavar="A,B,...",
                   help=f"parameters to fit (default: {','.join(DEFAULT_FREE)})")
    e.add_argument("--fix", default=None, metavar="NAME[=VALUE],...",
                   help="parameters held: at VALUE, or at the model's value (removes them from --free)")
    e.add_argument("--holdout", default=None, metavar="EXP,...",
                   help="whole experiments kept out of the fit and predicted by it (fit %% vs the prior)")
    e.add_argument("--arm", default="angles", choices=("angles", "torques"),
                   help="the arm follows its logged joint angles (default) or is driven by logged joint torques")
    e.add_argument("--dt", type=float, default=None,
                   help="simulation grid step [s] (default: the logged commands' period, within "
                        f"{DT_RANGE[0]:g}-{DT_RANGE[1]:g} s; {DT_DEFAULT:g} s for unactuated logs); a command "
                        "logged faster enters with its mean over each step")
    e.add_argument("--segment", type=float, default=2.0, help="multiple-shooting segment length [s] (default 2)")
    e.add_argument("--loss", default="l2", choices=("l2", "huber", "cauchy"), help="robust loss (default l2)")
    e.add_argument("--starts", type=int, default=1, help="multi-start: the prior and N-1 perturbations (default 1)")
    e.add_argument("--smoothing", default=None,
                   help="joint-angle spline: none (interpolating, default), gcv, or a smoothing penalty")
    e.add_argument("--max-iter", type=int, default=60, help="Levenberg-Marquardt iterations (default 60)")
    e.add_argument("--compare-iter", type=int, default=10, metavar="N",
                   help="iterations of the comparison fits (the prior on the training logs, the identified "
                        "model and the prior on --holdout): theta held, only the segment starts fitted "
                        "(default 10)")
    e.add_argument("--channels", default=None, metavar="KEY,...",
                   help="the signals compared, by their keys (e.g. position,quat.imu,omega; default: every "
                        "position, quat, nu, omega, depth signal of the logs, labelled ones included)")
    return e


def _names(text):
    return [s.strip() for s in (text or "").split(",") if s.strip()]


def _read_logs(args, model):
    from .. import logs
    if not args.logs:
        raise UsageError("identify needs --logs MAP.toml (or .npz / .csv log files)")
    m = int(model.actuators.allocation.shape[-1]) or None
    paths = [p for a in args.logs for p in _names(a)]               # A B, or A,B (the Python API's lists)
    if len(paths) == 1 and paths[0].lower().endswith(".toml"):
        return list(logs.read(paths[0], data_root=args.data_root, n_joints=model.n_joints, m_thrusters=m))
    if any(p.lower().endswith(".toml") for p in paths):
        raise UsageError("--logs: give one map file, or log files without a map, not both")
    return [logs.read_file(p, n_joints=model.n_joints, m_thrusters=m) for p in paths]


def command_period(exps, model) -> float:
    """The default grid step: the median period of the logged vehicle commands (thrust, or
    wrench without thrusters) rounded to 0.1 ms, within DT_RANGE; DT_DEFAULT without any."""
    import numpy as np
    key = "thrust" if int(model.actuators.allocation.shape[-1]) else "wrench"
    periods = [np.median(np.diff(e[key].t)) for e in exps if key in e and len(e[key].t) > 2]
    if not periods:
        return DT_DEFAULT
    return float(np.clip(round(float(np.median(periods)), 4), *DT_RANGE))


def _parse_fix(text, model):
    """{name: value or None} of --fix."""
    out = {}
    for item in _names(text):
        name, _, value = item.partition("=")
        try:
            out[name.strip()] = float(value) if value.strip() else None
        except ValueError:
            raise UsageError(f"--fix {item}: the value must be a number") from None
    return out


def run(args) -> int:
    if not args.out:
        raise UsageError("identify needs --out DIR")
    if (args.dt is not None and not args.dt > 0) or args.segment < (args.dt or 0.0) or not args.segment > 0:
        raise UsageError("--dt must be > 0 and --segment at least one step")
    if args.starts < 1 or args.max_iter < 1 or getattr(args, "compare_iter", 1) < 1:
        raise UsageError("--starts, --max-iter and --compare-iter must be >= 1")
    import jax
    with jax.enable_x64(True):
        return _run(args)


def _run(args) -> int:
    import dataclasses

    import jax
    import jax.numpy as jnp

    from uvms_jax.identify import problem, solve
    from ..config.models import resolve_model
    from . import identify_report as report

    t_start = time.perf_counter()
    model = resolve_model(args)
    exps = _read_logs(args, model)
    timing = {"read_s": time.perf_counter() - t_start}
    if args.dt is None:
        args.dt = command_period(exps, model)
        if args.segment < args.dt:
            raise UsageError(f"--segment {args.segment:g} is shorter than the grid step {args.dt:g} s")
    model, train, test, free, fix, hold, smoothing = _prepare(args, model, exps)
    t0 = time.perf_counter()
    try:
        pb, layout = problem.build(model, train, free, h=args.dt, segment=args.segment, arm=args.arm,
                                   smoothing=smoothing, channels=_names(getattr(args, "channels", None)))
    except ValueError as e:
        raise UsageError(str(e)) from None
    timing["build_s"] = time.perf_counter() - t0

    program = _Programs(lambda pb, U0, limit: solve.multistart(pb, U0, loss=args.loss, max_iter=args.max_iter,
                                                                  iter_limit=limit),
                        say=None if args.quiet else (lambda m: print(m, flush=True)))
    fit = lambda pb, U0, limit=args.max_iter: program(pb, U0, jnp.asarray(limit, jnp.int32))
    compare = lambda pb, U0: fit(pb, U0, min(getattr(args, "compare_iter", 10), args.max_iter))
    U0 = jnp.asarray(solve.starts(pb, args.starts, seed=getattr(args, "seed", 0) or 0))
    if not args.quiet:
        print(f"identify: {len(free)} parameters from {len(train)} experiment(s), {pb.n_segments} segments of "
              f"{args.segment:g} s; compiling ...", flush=True)
    t0 = time.perf_counter()
    res = fit(pb, U0)
    t_fit = time.perf_counter() - t0
    timing["fit_compile_s"], timing["fit_run_s"] = program.compile_s, program.run_s
    unc = solve.uncertainty(pb, res)
    theta = unc["value"]
    fits = {"training": solve.fit_percent(pb, layout, solve.predicted_samples(pb, res))}
    per_exp = {e.name: solve.fit_percent(pb, layout, solve.predicted_samples(pb, res), e.name) for e in train}

    # the prior on the same data: θ held at the prior, only the segment starts fitted (same program)
    held = dataclasses.replace(pb, free=jnp.zeros(pb.n_params))
    res_prior = compare(held, jnp.asarray(pb.spec().to_u(pb.prior))[None])
    fits["training_prior"] = solve.fit_percent(pb, layout, solve.predicted_samples(pb, res_prior))
    timing["prior_s"] = time.perf_counter() - t0 - t_fit
    status, holdout_pred = 0, None
    if test:
        t1 = time.perf_counter()
        holdout_pred, fits["holdout"], fits["holdout_prior"] = _holdout(args, model, test, free, theta, compare,
                                                                        smoothing)
        status = 0 if _mean(fits["holdout"]) > _mean(fits["holdout_prior"]) else 1
        timing["holdout_s"] = time.perf_counter() - t1

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    info = {"free": free, "fixed": fix, "experiments": [e.name for e in train], "holdout": hold,
            "iterations": int(res.iterations), "converged": bool(res.converged), "cost": float(res.cost),
            "prior_iterations": int(res_prior.iterations), "prior_converged": bool(res_prior.converged),
            "prior_cost": float(res_prior.cost), "compare_iter": getattr(args, "compare_iter", 10),
            "fit_s": t_fit, "wall_s": time.perf_counter() - t_start, "dt": args.dt, "segment": args.segment,
            "arm": args.arm, "loss": args.loss, "starts": args.starts, "logs": args.logs,
            "model": args.model or args.preset, "timing": timing}
    timing["compile_s"], timing["run_s"] = program.compile_s, program.run_s     # every program of the command
    report.write_model(out / "identified.toml", args, model, free, theta, unc, pb, info)
    report.write_reports(out, free, pb, unc, fits, per_exp, info)
    report.plots(out, pb, layout, solve.predicted_samples(pb, res), holdout_pred)
    from ..output import write_manifest
    write_manifest(out, args, {"identify": info})
    if not args.quiet:
        print(report.summary(free, pb, unc, fits, info))
        print(f"wrote {out}/identified.toml, report.json, report.md, plots/")
        if test and status:
            print("the identified model predicts the held-out experiments no better than the prior (exit 1)")
    return status


class _Programs:
    """`fn` jitted, compiled ahead of time once per argument structure (shapes, dtypes and the
    static fields), with the time spent tracing + compiling and running kept apart."""

    def __init__(self, fn, say=None):
        import jax
        self._say = say
        # XLA's default emitters: compile_options.fast() compiles this program ~25 % faster
        # but runs its batched Jacobian ~40 % slower (benchmarks/identify_speed.py, measured)
        self._jit, self._compiled = jax.jit(fn), {}
        self.compile_s = self.run_s = 0.0

    def __call__(self, *args):
        import jax
        leaves, tree = jax.tree_util.tree_flatten(args)
        key = (tree, tuple((getattr(a, "shape", ()), str(getattr(a, "dtype", type(a)))) for a in leaves))
        if key not in self._compiled:
            t0 = time.perf_counter()
            self._compiled[key] = self._jit.lower(*args).compile()
            self.compile_s += time.perf_counter() - t0
            if self._say:          # what the user waits for next is the iterations, not the compiler
                self._say(f"identify: compiled in {time.perf_counter() - t0:.0f} s; iterating ...")
        t0 = time.perf_counter()
        out = jax.block_until_ready(self._compiled[key](*args))
        self.run_s += time.perf_counter() - t0
        return out


def _holdout(args, model, test, free, theta, fit, smoothing):
    """(plot data, fit % of the identified model, fit % of the prior) on the held-out
    experiments: θ held (identified, or the prior), only the segment starts fitted."""
    import dataclasses

    import jax.numpy as jnp

    from uvms_jax.identify import params, problem, solve
    shared = [n for n in free if "@" not in n] or free[:1]       # the held-out runs' currents are not known
    ident = params.apply(model, free, jnp.asarray(theta))
    try:
        channels = _names(getattr(args, "channels", None))
        pb_t, lay_t = problem.build(ident, test, shared, h=args.dt, segment=args.segment, arm=args.arm,
                                    smoothing=smoothing, channels=channels)
        pb_p, _ = problem.build(model, test, shared, h=args.dt, segment=args.segment, arm=args.arm,
                                smoothing=smoothing, channels=channels)
    except ValueError as e:
        raise UsageError(f"--holdout: {e}") from None
    held = lambda p: dataclasses.replace(p, free=jnp.zeros(p.n_params))
    # θ at the identified values: the model carries most of them, the replay's inputs (thrust
    # gains) only θ itself
    theta_t = jnp.asarray([theta[free.index(n)] for n in shared])
    r_t = fit(held(pb_t), jnp.asarray(pb_t.spec().to_u(theta_t))[None])
    r_p = fit(held(pb_p), jnp.asarray(pb_p.spec().to_u(pb_p.prior))[None])
    pred_t = solve.predicted_samples(pb_t, r_t)
    return ((pb_t, lay_t, pred_t), solve.fit_percent(pb_t, lay_t, pred_t),
            solve.fit_percent(pb_p, lay_t, solve.predicted_samples(pb_p, r_p)))


def _prepare(args, model, exps):
    """(model with --fix applied, train, test, free names, smoothing) from the flags."""
    import jax.numpy as jnp

    from uvms_jax.identify import params
    names_all = [e.name for e in exps]
    hold = _names(args.holdout)
    for h in hold:
        if h not in names_all:
            raise UsageError(f"--holdout {h}: no experiment of that name (experiments: {', '.join(names_all)})")
    train = [e for e in exps if e.name not in hold]
    test = [e for e in exps if e.name in hold]
    if not train:
        raise UsageError("--holdout leaves no experiment to fit")
    fix = _parse_fix(args.fix, model)
    free = [n for n in (_names(args.free) or DEFAULT_FREE) if n not in fix]
    if not free:
        raise UsageError("no free parameter left (--free minus --fix)")
    smoothing = None if args.smoothing in (None, "none") else args.smoothing
    if smoothing not in (None, "gcv"):
        try:
            smoothing = float(smoothing)
        except ValueError:
            raise UsageError("--smoothing: none, gcv or a number") from None
    fixed = [n for n, v in fix.items() if v is not None]
    if fixed:
        try:
            params.spec(model, fixed, names_all)
        except ValueError as e:
            raise UsageError(f"--fix: {e}") from None
        model = params.apply(model, fixed, jnp.asarray([fix[n] for n in fixed]))
    return model, train, test, free, fix, hold, smoothing


def _mean(fits: dict) -> float:
    import numpy as np
    v = [x for x in fits.values() if np.isfinite(x)]
    return float(np.mean(v)) if v else float("-inf")
