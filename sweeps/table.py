"""`uvms table`: the paper's Table 1 — four controllers x S1-S3 — beside the paper's values.

Writes table1.csv (long: scenario, controller, J1..J8, diverged), table1.md (ours and
the paper's side by side, the best controller per column in each, and whether they
agree) and manifest.json. The programs (one per controller and scenario) are compiled
on a thread pool, then run.

β, which the paper does not give, is chosen by a small sweep (`--beta-grid`) on S1 and
S2 (the proposed controller, one compiled, vmapped program per scenario): the value
with the smallest sum of J1..J6 over both, each normalised by its β = 0 value.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .cli import UsageError, resolve_model
from .mission import CONTROLLERS, SCENARIOS, build, runner
from .output import out_dir, write_json, write_manifest

J_NAMES = [f"J{i}" for i in range(1, 9)]

# Paper Table 1 (Zheng et al. 2024). The text extraction ran the digits together; this
# is our reading of it. J7 of S1 and S3 is not recorded in the paper (None).
PAPER = {
    ("S1", "pid"): [5.3, 2.4, 11.3, 1.9, 3.0, 1.2, None, 286.3],
    ("S1", "smc"): [6.2, 2.2, 5.6, 0.7, 1.8, 0.9, None, 280.5],
    ("S1", "robust"): [3.1, 2.5, 5.0, 0.7, 1.8, 1.2, None, 217.8],
    ("S1", "proposed"): [2.6, 2.2, 4.9, 0.6, 1.9, 0.8, None, 266.4],
    ("S2", "pid"): [4.5, 4.4, 7.0, 1.5, 2.6, 1.2, 0.4, 197.8],
    ("S2", "smc"): [5.5, 4.0, 2.2, 0.2, 0.3, 0.6, 0.4, 205.0],
    ("S2", "robust"): [4.2, 4.2, 2.8, 0.1, 0.2, 1.2, 0.3, 240.0],
    ("S2", "proposed"): [2.6, 3.3, 0.7, 0.1, 0.1, 0.5, 0.2, 176.9],
    ("S3", "pid"): [5.9, 7.5, 5.6, 2.0, 2.4, 0.5, None, 125.6],
    ("S3", "smc"): [5.3, 6.9, 4.5, 0.8, 0.3, 0.0, None, 294.6],
    ("S3", "robust"): [6.1, 5.1, 3.2, 0.2, 0.03, 0.1, None, 171.6],
    ("S3", "proposed"): [5.1, 4.4, 3.1, 0.1, 0.03, 0.01, None, 174.2],
}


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


def _args_of(m):
    return (m.gains, m.scenario, m.model, m.nominal, m.q0, m.planner_params, None)


def choose_beta(model, betas, duration, dtype, gains_file, say):
    """β minimising Σ_S Σ_i J_i(β)/J_i(β_0) over S1, S2 (i = 1..6), one vmapped run each."""
    import jax
    import jax.numpy as jnp
    from uvms_jax.rollout import simulate
    if len(betas) == 1:
        return betas[0], {}
    scores = np.zeros(len(betas))
    table = {}
    for scn_name in ("S1", "S2"):
        m = build(model, scn_name, "proposed", gains_file, duration, dtype)
        bs = jnp.asarray(betas, dtype)
        gains = jax.vmap(lambda b: dataclasses.replace(m.gains, vehicle=dataclasses.replace(m.gains.vehicle, beta=b)))(bs)

        def run(g, m=m):
            return simulate(m.model, m.controller, g, m.nominal, m.scenario, None, q0=m.q0)[0]
        J = np.asarray(jax.jit(jax.vmap(run))(gains))             # (len(betas), 8)
        base = np.maximum(J[0, :6], 1e-12)
        scores += np.sum(J[:, :6] / base, axis=1)
        table[scn_name] = J[:, :6].sum(axis=1).tolist()
    best = betas[int(np.argmin(scores))]
    say(f"  beta sweep {betas}: normalised score {np.round(scores, 3).tolist()} -> beta = {best}")
    return best, {"betas": betas, "score": scores.tolist(), "sum_J1_J6": table}


def _best(rows, j):
    vals = {c: v[j] for c, v in rows.items() if v is not None and v[j] is not None and np.isfinite(v[j])}
    if not vals:
        return None
    lo = min(vals.values())
    return sorted(c for c, v in vals.items() if v <= lo * (1 + 1e-9))


def run(args) -> int:
    import jax
    import jax.numpy as jnp
    from uvms_jax import metrics
    say = (lambda *a: None) if args.quiet else print
    scen = _names(args.scenarios, SCENARIOS, "--scenarios")
    ctrls = _names(args.controllers, CONTROLLERS, "--controllers")
    betas = _floats(args.beta_grid, "--beta-grid")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    dtype = jnp.float64 if args.x64 else jnp.float32
    model = resolve_model(args)
    out = out_dir(args, "runs/table")
    t_start = time.perf_counter()
    say(f"uvms table: {model.name}, scenarios {','.join(scen)}, controllers {','.join(ctrls)}")
    beta, beta_sweep = choose_beta(model, betas, args.duration, dtype, args.gains, say) \
        if "proposed" in ctrls else (None, {})

    missions = {}
    for s in scen:
        for c in ctrls:
            m = build(model, s, c, args.gains, args.duration, dtype)
            if c == "proposed" and beta is not None:
                m.gains = dataclasses.replace(m.gains, vehicle=dataclasses.replace(
                    m.gains.vehicle, beta=jnp.asarray(beta, dtype)))
            missions[(s, c)] = m

    def compile_one(key):
        m = missions[key]
        return key, runner(m, record=False).lower(*_args_of(m)).compile()

    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, jax.local_device_count())) as pool:
        compiled = dict(pool.map(compile_one, list(missions)))
    compile_s = time.perf_counter() - t0
    results = {}
    for key, m in missions.items():
        J, carry, _ = compiled[key](*_args_of(m))
        results[key] = (np.asarray(J, float), bool(carry.diverged))
    total = time.perf_counter() - t_start

    # table1.csv: long format
    lines = ["scenario,controller," + ",".join(J_NAMES) + ",diverged"]
    for (s, c), (J, div) in results.items():
        lines.append(f"{s},{c}," + ",".join(f"{v:.6g}" for v in J) + f",{str(div).lower()}")
    (out / "table1.csv").write_text("\n".join(lines) + "\n")

    md, agree, compared = _markdown(model.name, scen, ctrls, results, beta, beta_sweep)
    (out / "table1.md").write_text(md)
    write_manifest(out, args, {"beta": beta, "beta_sweep": beta_sweep, "compile_s": compile_s, "wall_s": total,
                               "best_agreement": {"agree": agree, "compared": compared}})
    if not args.quiet:
        print(md)
        print(f"best controller agrees with the paper in {agree} of {compared} columns; "
              f"{total:.1f} s wall ({compile_s:.1f} s compiling); wrote {out}/table1.csv, table1.md")
    return 0


def _fmt(v):
    if v is None:
        return "–"
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.3e}"


def _markdown(model_name, scen, ctrls, results, beta, beta_sweep):
    lines = [f"# Table 1: {model_name}", "",
             "Ours / paper (Zheng et al. 2024, Simurv). J1–J6: ∫|e| dt per axis [m s, rad s] (S3: J1–J3 on "
             "the tip), J7: max ‖η̃₁‖ [m], J8: ∫‖τ_v‖ dt [N s] (the paper's J8 units are not stated). "
             "Absolute values differ (different model); compare rankings. ✔ = our best controller in the "
             "column is the paper's best.", ""]
    if beta is not None:
        lines.append(f"β (not given in the paper) = {beta}, chosen by the sweep {beta_sweep.get('betas', [beta])}.")
        lines.append("")
    agree = compared = 0
    for s in scen:
        lines.append(f"## {s}")
        lines.append("")
        lines.append("| controller | " + " | ".join(J_NAMES) + " | diverged |")
        lines.append("|---" * (len(J_NAMES) + 2) + "|")
        ours = {c: results[(s, c)][0].tolist() for c in ctrls}
        paper = {c: PAPER.get((s, c)) for c in ctrls}
        for c in ctrls:
            cells = [f"{_fmt(ours[c][j])} / {_fmt(paper[c][j] if paper[c] else None)}" for j in range(8)]
            lines.append(f"| {c} | " + " | ".join(cells) + f" | {results[(s, c)][1]} |")
        marks = []
        for j in range(8):
            bo, bp = _best(ours, j), _best(paper, j)
            if bo is None or bp is None:
                marks.append("–")
                continue
            compared += 1
            ok = bool(set(bo) & set(bp))
            agree += ok
            marks.append(f"{'✔' if ok else '✘'} {','.join(bo)} / {','.join(bp)}")
        lines.append("| best (ours / paper) | " + " | ".join(marks) + " | |")
        lines.append("")
    lines.append(f"Best controller per column agrees with the paper in **{agree} of {compared}** columns.")
    lines.append("")
    return "\n".join(lines), agree, compared
