"""`uvms table`: the paper's Table 1 — four controllers x S1-S3 — beside the paper's values.

Writes table1.csv (long: scenario, controller, J1..J8, diverged), table1.md (ours and
the paper's side by side, the best controller per column in each, and whether they
agree) and manifest.json. Every mission of the table is a lane of ONE compiled program
(`Job`): the controllers as members of a `controllers.switch`, the scenarios stacked.

β, which the paper does not give, is chosen by a small sweep (`--beta-grid`) on S1 and
S2 (the proposed controller, lanes of the same program): the value with the smallest
sum of J1..J6 over both, each normalised by its β = 0 value.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from .cli import UsageError, resolve_model
from .mission import CONTROLLERS, SCENARIOS, build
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


BETA_SCENARIOS = ("S1", "S2")          # β is chosen on these (the paper's set-point and tracking)
_PROGRAM: dict = {}


@dataclasses.dataclass
class Job:
    """Every mission of the table as lanes of ONE compiled program.

    A lane is (scenario, controller, β): the three baselines once per scenario, the proposed
    controller once per β of the grid (on S1 and S2 for the choice of β, and on every
    scenario shown). The controllers are members of one `controllers.switch` (the lane's
    index picks one), the scenarios one `scenarios.stack` (kind "mixed": S3's lanes run
    the IK planner and score the tip), and the lanes are vmapped and sharded over the
    devices. The program depends on the model's structure, dtype, dt, duration and the
    number of lanes only: every gain value and scenario number is an argument."""
    lanes: list            # [(scenario, controller, beta or None)]
    missions: dict         # (scenario, controller) -> Mission (host-side data of the lane)
    steps: int

    @staticmethod
    def make(model, scen, ctrls, betas, gains_file, duration, dtype, current_model=None) -> "Job":
        lanes = []
        shown = list(scen)
        if "proposed" in ctrls and len(betas) > 1:
            shown += [s for s in BETA_SCENARIOS if s not in shown]
        for s in shown:
            for c in ctrls:
                if c != "proposed":
                    if s in scen:
                        lanes.append((s, c, None))
                else:
                    lanes += [(s, c, b) for b in betas]
        missions = {(s, c): build(model, s, c, gains_file, duration, dtype, current_model)
                    for s in shown for c in CONTROLLERS}
        return Job(lanes=lanes, missions=missions, steps=next(iter(missions.values())).scenario.steps)

    def _lane_data(self):
        """Per lane: the switch controller's gains (Combined) and the scenario, stacked."""
        import jax
        import jax.numpy as jnp
        from uvms_jax import scenarios
        from .mission import switch_gains
        rows = []
        for s, c, beta in self.lanes:
            by_ctrl = {name: self.missions[(s, name)] for name in CONTROLLERS}
            g = by_ctrl[c].gains.vehicle
            if c == "proposed" and beta is not None:
                g = dataclasses.replace(g, beta=jnp.asarray(beta, g.beta.dtype))
            rows.append((switch_gains(by_ctrl, c, g), by_ctrl[c].scenario))
        rows += [rows[-1]] * (-len(rows) % jax.device_count())   # pad to a multiple of the devices
        gains = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *[r[0] for r in rows])
        return gains, scenarios.stack([r[1] for r in rows])

    def program(self):
        """The jitted table program (one per process)."""
        if "fn" in _PROGRAM:
            return _PROGRAM["fn"]
        import jax
        from uvms_jax import ik
        from uvms_jax.rollout import simulate
        from .mission import switch_controller
        controller, planner = switch_controller(), ik.make()

        def fn(gains, scn, model, nominal, q0, planner_params):
            def one(g, sc):
                J, carry, _ = simulate(model, controller, g, nominal, sc, None, q0=q0, planner=planner,
                                       planner_params=planner_params)
                return J, carry.diverged
            return jax.vmap(one)(gains, scn)
        _PROGRAM["fn"] = jax.jit(fn)
        return _PROGRAM["fn"]

    def arguments(self):
        """The program's arguments, lanes sharded over the devices."""
        from uvms_jax import ik
        from .batch import shard_leading
        from .devices import batch_mesh, replicate
        gains, scn = self._lane_data()
        mesh = batch_mesh(scn.tip_task.shape[0])
        m = next(iter(self.missions.values()))               # model, nominal, q0: the same in every lane
        params = ik.IKParams.default(m.q0, m.q0.dtype)
        return (shard_leading(gains, mesh), shard_leading(scn, mesh),
                *replicate((m.model, m.nominal, m.q0, params), mesh))

    @property
    def n_lanes(self) -> int:
        return len(self.lanes)

    def run(self, compiled=None, arguments=None):
        """{lane: (J (8,) float, diverged bool)} of every lane (`compiled`: the program's
        executable for `arguments`, as `program().lower(*arguments).compile()` gives it)."""
        arguments = self.arguments() if arguments is None else arguments
        J, div = (compiled or self.program())(*arguments)
        J, div = np.asarray(J, float), np.asarray(div, bool)
        return {lane: (J[i], bool(div[i])) for i, lane in enumerate(self.lanes)}


def choose_beta(results, betas, say):
    """β minimising Σ_S Σ_i J_i(β)/J_i(β_0) over S1, S2 (i = 1..6), from the job's lanes."""
    if len(betas) == 1:
        return betas[0], {}
    scores = np.zeros(len(betas))
    table = {}
    for scn_name in BETA_SCENARIOS:
        J = np.stack([results[(scn_name, "proposed", b)][0] for b in betas])   # (len(betas), 8)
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
    job = Job.make(model, scen, ctrls, betas, args.gains, args.duration, dtype, args.current_model)
    say(f"  {job.n_lanes} missions as one program (compiled once, or loaded from the cache)")
    t0 = time.perf_counter()
    inputs = job.arguments()
    compiled = job.program().lower(*inputs).compile()
    compile_s = time.perf_counter() - t0
    lanes = job.run(compiled, inputs)
    beta, beta_sweep = choose_beta(lanes, betas, say) if "proposed" in ctrls else (None, {})
    results = {}
    for s_ in scen:
        for c in ctrls:
            results[(s_, c)] = lanes[(s_, c, beta if c == "proposed" else None)]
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
