"""`uvms table`: the paper's Table 1 — four controllers x S1-S3 — beside the paper's values.

Writes table1.csv (long: scenario, controller, J1..J8, diverged, settled, sat_<actuator>,
tail errors, the proposed controller's theta_error_1..4, theta_drift, theta_drifted (empty in
the other rows), paper_J1..paper_J8; units in units.json), table1.md (ours and the paper's side
by side, the best controller per column in each, whether they agree, and per run whether it
settled, its most saturated actuator and whether its adaptive estimate drifted) and manifest.json. Every mission of the table is a lane of ONE compiled program
(`Job`): the controllers as members of a `controllers.switch`, the scenarios stacked.

β, which the paper does not give, is fixed with `--beta` or chosen by a small sweep
(`--beta-grid`) on S1 and S2 (the proposed controller, lanes of the same program): the
value with the smallest sum of J1..J6 over both, each normalised by its β = 0 value. The
sweep runs on perturbed missions (`BETA_SEEDS` draws of `BETA_SPREAD`: initial pose,
current amplitude and phase, as scenario numbers), not on the deterministic missions the
table reports, so that β is not chosen on the numbers it is judged by.

A diverged run is never the best of a column: it is marked (†) and left out of the ranking.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np

from ..config.models import resolve_model
from ..columns import J_NAMES, TAIL, THETA, drift_tolerance, health_cells, sat_columns, settle_tolerance, write_units
from ..errors import UsageError
from ..config.paper import PAPER
from ..engine.mission import CONTROLLERS, SCENARIOS
from ..config.describe import describe, print_or_go
from ..config.job import table_job
from ..engine.table import BETA_SCENARIOS, BETA_SEEDS, BETA_SPREAD, Job  # noqa: F401  (the job and its β draws)
from ..output import model_info, plant_info, run_info
from ..progress import Progress, cache_hint
from ..store import Store, cell, check_out
from .flags import common, current_model_flag, plant_args, plant_flags, print_job_flag


def add_parser(sub):
    """The `uvms table` subcommand and its flags."""
    t = sub.add_parser("table", help="the paper's Table 1: 4 controllers x S1-S3; table1.csv, table1.md",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run every controller on every scenario with the paper's gains (or --gains\n"
                                   "FILE), beside the paper's Table 1, and report for each column whether our\n"
                                   "best controller is the paper's. β, which the paper does not give, is chosen\n"
                                   "by a small sweep on S1 and S2 (--beta-grid). Writes table1.csv and table1.md\n"
                                   "to --out (default runs/table).",
                       epilog="Example (one scenario, two controllers, 2 s missions, β fixed):\n"
                              "  uvms table --scenarios S1 --controllers pid,proposed --duration 2 --beta 0 "
                              "--out runs/example-table\n"
                              "The same at a 20 Hz control rate with one period of command delay:\n"
                              "  uvms table --scenarios S1 --controllers pid,proposed --duration 2 --beta 0 "
                              "--control-dt 0.05 --delay 1 --out runs/example-table-20hz\n\n"
                              "Input files (model, gains, sensors): docs/formats.md")
    common(t)
    t.add_argument("--scenarios", default="S1,S2,S3", help="comma-separated (default S1,S2,S3)")
    t.add_argument("--controllers", default="pid,smc,robust,proposed", help="comma-separated (default all four)")
    t.add_argument("--gains", default=None, metavar="FILE",
                   help="gains TOML (missing gains: the paper's; docs/formats.md#gains)")
    t.add_argument("--duration", type=float, default=None, help="mission length [s] (default 50)")
    t.add_argument("--beta-grid", default="0,0.001,0.01,0.1",
                   help="β values to choose from on perturbed draws of S1 and S2 (default 0,0.001,0.01,0.1; "
                        "one value skips the sweep)")
    t.add_argument("--beta", type=float, default=None, help="fix β (no sweep; wins over --beta-grid)")
    current_model_flag(t)
    plant_flags(t)
    print_job_flag(t)
    return t


# Paper Table 1 (Zheng et al. 2024). The text extraction ran the digits together; this
# is our reading of it. J7 of S1 and S3 is not recorded in the paper (None).
def _floats(text, flag):
    try:
        vals = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise UsageError(f"{flag} must be comma-separated numbers, got {text!r}") from None
    if not vals or any(not (math.isfinite(v) and v >= 0) for v in vals):
        raise UsageError(f"{flag} needs finite numbers >= 0, got {text!r}")
    return vals


def _names(text, allowed, flag):
    vals = [x.strip() for x in text.split(",") if x.strip()]
    for v in vals:
        if v not in allowed:
            raise UsageError(f"{flag}: unknown name {v!r} (choose from {', '.join(allowed)})")
    if not vals:
        raise UsageError(f"{flag} is empty")
    return vals


def choose_beta(results, betas, say):
    """β minimising Σ_S,seed Σ_i J_i(β)/J_i(β_0) over S1, S2 × BETA_SEEDS (i = 1..6), from the
    job's β-choice lanes (perturbed missions); a β that diverges on any of them is never chosen."""
    if len(betas) == 1:
        return betas[0], {}
    scores = np.zeros(len(betas))
    table = {}
    for scn_name in BETA_SCENARIOS:
        for seed in BETA_SEEDS:
            runs = [results[(scn_name, "proposed", b, seed)] for b in betas]
            J = np.stack([r[0] for r in runs])                           # (len(betas), 8)
            base = np.maximum(J[0, :6], 1e-12)
            scores += np.sum(J[:, :6] / base, axis=1)
            scores[[r[1] for r in runs]] = np.inf                        # diverged: never chosen
            table[f"{scn_name} seed {seed}"] = J[:, :6].sum(axis=1).tolist()
    if not np.isfinite(scores).any():
        say(f"  warning: every β of {betas} diverges on the β-choice draws; reporting β = {betas[0]} "
            f"(give --beta to choose)")
        best = betas[0]
    else:
        best = betas[int(np.argmin(scores))]
    say(f"  beta sweep {betas} on S1, S2 x seeds {list(BETA_SEEDS)}: normalised score "
        f"{np.round(scores, 3).tolist()} -> beta = {best}")
    return best, {"betas": betas, "seeds": list(BETA_SEEDS), "spread": BETA_SPREAD,
                  "score": [float(x) if np.isfinite(x) else None for x in scores], "sum_J1_J6": table}


AXES = ("x", "y", "z", "φ", "θ", "ψ")


def loop_gains(mission):
    """Linearised per-axis loop of a vehicle controller about its reference: stiffness k
    (6,) [N/m, N m per unit of the attitude error ε̃ ≈ half the angle] and damping c (6,)
    [N s/m, N m s/rad], from the mission's gains and nominal M̂ (integral and switching
    terms left out):  pid k = K_1, c = K_3;  smc k = M̂_ii K_6 λ_s, c = M̂_ii K_6;
    robust k = K_5 K_4, c = K_5;  proposed k = K_s K_Λ, c = K_s."""
    g = mission.gains.vehicle
    a = lambda x: np.asarray(x, float) * np.ones(6)
    M = np.diag(np.asarray(mission.nominal.M_hat, float))
    name = mission.controller_name
    if name == "pid":
        return a(g.K1), a(g.K3)
    if name == "smc":
        return M * a(g.K6) * a(g.lambda_s), M * a(g.K6)
    if name == "robust":
        return a(g.K5) * a(g.K4), a(g.K5)
    return a(g.K_s) * a(g.K_lambda), a(g.K_s)


def _cause(job, s, j, ours_best, paper_best, ours):
    """One measured line on why our best controller of column J_{j+1} of scenario s is not the paper's."""
    o, p = ours_best[0], paper_best[0]
    vo, vp = ours[o][j], ours[p][j]
    gap = f"here {o} {_fmt(vo)} vs {p} {_fmt(vp)} ({(vp / vo - 1) * 100:+.0f} %)" if vo > 0 else ""
    if j == 7:
        pos = lambda c: sum(ours[c][:3])
        return (f"J8: {gap}; a whole-run index: {o} spends the least thrust while its position errors "
                f"J1+J2+J3 are {pos(o) / pos(p):.2g}× {p}'s ({_fmt(pos(o))} vs {_fmt(pos(p))}).")
    if j == 6:
        k_o, k_p = (loop_gains(job.missions[(s, c)])[0][:3].min() for c in (o, p))
        return (f"J7: {gap}; the peak position error; the softest position axis of {o} has "
                f"k = {k_o:.3g}, of {p} k = {k_p:.3g} (linearised loops).")
    from uvms_jax.types import vehicle_mass_matrix
    M = np.diag(np.asarray(vehicle_mass_matrix(job.missions[(s, o)].model), float))   # the plant: M_RB + M_A
    parts = []
    for c in (o, p):
        k, d = loop_gains(job.missions[(s, c)])
        wn = np.sqrt(k[j] / M[j])
        parts.append(f"{c} k = {k[j]:.3g}, c = {d[j]:.3g} (ω_n = {wn:.2g} rad/s, ζ = {d[j] / (2 * np.sqrt(k[j] * M[j])):.2g})")
    task = "tip; the vehicle's " if job.missions[(s, o)].scenario.kind == "tip" and j < 3 else ""
    return f"J{j + 1}: {gap}; {task}{AXES[j]} loop on this model (M_ii = {M[j]:.3g}): " + "; ".join(parts) + "."


def _best(rows, j, diverged=None):
    """The controllers with the smallest finite value of column j; diverged runs never count."""
    diverged = diverged or {}
    vals = {c: v[j] for c, v in rows.items() if v is not None and v[j] is not None and np.isfinite(v[j])
            and not diverged.get(c, False)}
    if not vals:
        return None
    lo = min(vals.values())
    return sorted(c for c, v in vals.items() if v <= lo * (1 + 1e-9))


def run(args) -> int:
    import jax.numpy as jnp
    say = (lambda *a: None) if args.quiet else print
    scen = _names(args.scenarios, SCENARIOS, "--scenarios")
    ctrls = _names(args.controllers, CONTROLLERS, "--controllers")
    betas = _floats(args.beta_grid, "--beta-grid")
    if args.beta is not None:
        if not (math.isfinite(args.beta) and args.beta >= 0):
            raise UsageError(f"--beta must be a finite number >= 0, got {args.beta}")
        betas = [float(args.beta)]
    current_model = args.current_model or "fossen"
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    plant = plant_args(args)
    dtype = jnp.float64 if args.x64 else jnp.float32
    out = check_out(args.out or "runs/table")
    with Store.open(out, "table") as store:
        model = resolve_model(args)
        t_start = time.perf_counter()
        job = table_job(model, scen, ctrls, betas, args.gains, args.duration, dtype, args.current_model, **plant)
        described = describe("table", args, model, {f"{s_}/{c}": m for (s_, c), m in job.missions.items()},
                             scenarios=scen, controllers=ctrls, beta_grid=betas)
        print_or_go(described, args)
        say(f"uvms table: {model.name}, scenarios {','.join(scen)}, controllers {','.join(ctrls)}, "
            f"current model {current_model}")
        progress = Progress(say)
        t0 = time.perf_counter()
        with progress.phase(f"compiling the table program of {job.n_lanes} missions", cache_hint()):
            inputs = job.arguments()
            compiled = job.program().lower(*inputs).compile()
        compile_s = time.perf_counter() - t0
        with progress.phase(f"running the {job.n_lanes} missions ({job.steps} control periods each)"):
            lanes = job.run(compiled, inputs)
        beta, beta_sweep = choose_beta(lanes, betas, say) if "proposed" in ctrls else (None, {})
        results = {(s_, c): lanes[(s_, c, beta if c == "proposed" else None)] for s_ in scen for c in ctrls}
        total = time.perf_counter() - t_start
        header = write_csv(out, results, job)
        md, agree, compared = _markdown(model.name, scen, ctrls, results, beta, beta_sweep, current_model, job)
        (out / "table1.md").write_text(md)
        store.write_manifest({"job": described.as_dict(), **model_info(args, model), "beta": beta, "beta_sweep": beta_sweep,
                              "current_model": current_model, "gains": _gains_used(job, ctrls, beta),
                              **plant_info(next(iter(job.missions.values()))),
                              "settle_tolerance": settle_tolerance(), "drift_tolerance": drift_tolerance(),
                              "compile_s": compile_s, "wall_s": total,
                              "best_agreement": {"agree": agree, "compared": compared}, **run_info(args)})
        write_units(out, {"table1.csv": header})
    if not args.quiet:
        print(md)
        print(f"best controller agrees with the paper in {agree} of {compared} columns; "
              f"{total:.1f} s wall ({compile_s:.1f} s compiling); wrote {out}/table1.csv, table1.md")
    return 0


def write_csv(out, results, job) -> list:
    """table1.csv, long: a row per (scenario, controller): ours J1..J8, the flags and health
    columns (THETA with the proposed controller: empty in the other rows), then the paper's
    values paper_J1..paper_J8 (empty where the paper has none)."""
    from uvms_jax import health
    m = next(iter(job.missions.values()))
    actuators, steps = health.actuator_names(m.model), int(m.scenario.steps)
    flags = (["diverged", "settled"] + sat_columns(actuators) + TAIL
             + THETA * any(c == "proposed" for _, c in results))
    header = ["scenario", "controller"] + J_NAMES + flags + [f"paper_{j}" for j in J_NAMES]
    lines = [",".join(header)]
    for (s, c), (J, div, h) in results.items():
        cells = {"diverged": div, **health_cells(h, div, steps, actuators, adaptive=c == "proposed")}
        paper = PAPER.get((s, c))
        lines.append(",".join([s, c] + [f"{v:.6g}" for v in J] + [cell(cells.get(k, "")) for k in flags]
                              + [("" if v is None else f"{v:.6g}") for v in (paper or [None] * len(J_NAMES))]))
    (out / "table1.csv").write_text("\n".join(lines) + "\n")
    return header


def _gains_used(job, ctrls, beta):
    """{scenario: gains tables} the table ran (the paper's, or --gains; β as chosen)."""
    from ..config.gains import as_tables
    out = {}
    for (s, c), m in job.missions.items():
        if c in ctrls:
            g = m.gains.vehicle
            if c == "proposed" and beta is not None:
                g = dataclasses.replace(g, beta=np.asarray(beta, np.asarray(g.beta).dtype))
            out.setdefault(s, {}).update(as_tables({c: g}))
        out.setdefault(s, {}).update(as_tables({"joints": m.gains.joints}))
    return out


def _fmt(v):
    if v is None:
        return "–"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


def _health_md(result, job, controller) -> str:
    """'settled | Z 62 % | drifted (1.23)' cells of a run: whether it settled, its most saturated
    actuator, and (the proposed controller) whether its adaptive estimate drifted, with the drift."""
    from uvms_jax import health
    if job is None or len(result) < 3:
        return "– | – | –"
    m = next(iter(job.missions.values()))
    names = health.actuator_names(m.model)
    adaptive = controller == "proposed"
    h = health_cells(result[2], result[1], int(m.scenario.steps), names, adaptive=adaptive)
    sat = {n: h[f"sat_{n}"] for n in names}
    worst = max(sat, key=sat.get)
    drift = (f"{'**drifted**' if h['theta_drifted'] else 'ok'} ({h['theta_drift']:.2f})" if adaptive else "–")
    return (f"{cell(h['settled'])} | " + (f"{worst} {100 * sat[worst]:.0f} %" if sat[worst] > 0 else "none")
            + f" | {drift}")


def _markdown(model_name, scen, ctrls, results, beta, beta_sweep, current_model="fossen", job=None):
    from uvms_jax.health import DRIFT_TOL, SETTLE_ATT, SETTLE_POS, TAIL_FRACTION
    lines = [f"# Table 1: {model_name}, current model {current_model}", "",
             "Ours / paper (Zheng et al. 2024, Simurv). J1–J6: ∫|e| dt per axis [m s, rad s] (S3: J1–J3 on "
             "the tip), J7: max ‖η̃₁‖ [m], J8: ∫‖τ_v‖ dt [N s] (the paper's J8 units are not stated). "
             "Absolute values differ (different model); compare rankings. ✔ = our best controller in the "
             "column is the paper's best; † = the run diverged (never counted as best). settled: over the "
             f"last {100 * TAIL_FRACTION:.0f} % of the mission ‖e_pos‖ ≤ {SETTLE_POS} m and |e_att| ≤ "
             f"{SETTLE_ATT} rad; saturated: the actuator at its limit the longest, and for what fraction "
             "of the mission; Θ̂_g drift (the proposed controller): the error of its adaptive estimate's "
             "restoring wrench at the mission's end over the true one (`uvms_jax.health`), **drifted** above "
             f"{DRIFT_TOL:g}: the estimate ended farther from the plant's restoring forces than Θ̂_g = 0, "
             "where it starts.", ""]
    if beta is not None:
        how = (f"chosen by the sweep {beta_sweep['betas']} on perturbed draws of S1 and S2 (seeds "
               f"{beta_sweep['seeds']}), not on the missions below" if beta_sweep else "fixed")
        lines += [f"β (not given in the paper) = {beta}, {how}.", ""]
    agree = compared = 0
    causes = []
    for s in scen:
        lines += [f"## {s}", "", "| controller | " + " | ".join(J_NAMES)
                  + " | diverged | settled | saturated | Θ̂_g drift |", "|---" * (len(J_NAMES) + 5) + "|"]
        ours = {c: results[(s, c)][0].tolist() for c in ctrls}
        diverged = {c: results[(s, c)][1] for c in ctrls}
        paper = {c: PAPER.get((s, c)) for c in ctrls}
        for c in ctrls:
            dag = "†" if diverged[c] else ""
            cells = [f"{_fmt(ours[c][j])}{dag} / {_fmt(paper[c][j] if paper[c] else None)}" for j in range(8)]
            lines.append(f"| {c} | " + " | ".join(cells) + f" | {str(diverged[c]).lower()} | "
                         + _health_md(results[(s, c)], job, c) + " |")
        marks = []
        for j in range(8):
            bo, bp = _best(ours, j, diverged), _best(paper, j)
            if bo is None or bp is None:
                marks.append("–")
                continue
            compared += 1
            ok = bool(set(bo) & set(bp))
            agree += ok
            marks.append(f"{'✔' if ok else '✘'} {','.join(bo)} / {','.join(bp)}")
            if not ok and job is not None and not diverged[bp[0]]:
                causes.append(f"- {s} " + _cause(job, s, j, bo, bp, ours))
        lines.append("| best (ours / paper) | " + " | ".join(marks) + " | | | | |")
        lines.append("")
    lines.append(f"Best controller per column agrees with the paper in **{agree} of {compared}** columns.")
    lines.append("")
    if causes:
        lines += ["## Where our best differs from the paper's", "",
                  "Measured on this model and these gains: each axis's linearised loop about the reference "
                  "(stiffness k per unit error and damping c; `sweeps.commands.table.loop_gains`), and the two "
                  "controllers' values of the column.", ""] + causes + [""]
    return "\n".join(lines), agree, compared
