"""The whole loop as a study: log a "true" BlueROV2, identify it, tune on it, check on the truth.

    python benchmarks/identify_study.py [--quick] [--out DIR] [--results FILE.json] [--resume]
                                        [--notebook | --no-notebook]

Inputs (docs/examples/identify_study/): the true vehicle `bluerov2_true.toml` (the
`bluerov2_heavy_alpha5` preset, the "prior", with added mass, damping, W - B and the thruster
lag changed), two excitation flights `excitation_a.toml` / `excitation_b.toml`, the map file
`logs.toml`, the task `task.toml` and the Monte Carlo spec `uncertainty.toml`; the sensors
`docs/examples/sensors_bluerov2.toml`. Steps, each a `uvms` command run in this process:

1. logs: `uvms simulate` of the true vehicle flying each excitation mission under ArduSub
   (`--controller ardusub`, 100 Hz, the sensors file, seeds 1 and 2); each run's
   trajectory.npz is then written as a logger's files, one CSV per sensor at its own rate
   (the held repeats dropped, each sample stamped at its measurement time): usbl.csv,
   ahrs.csv, dvl.csv, gyro.csv, joints.csv, thrusters.csv. The true state is not written.
2. identify: `uvms identify --logs logs.toml --preset bluerov2_heavy_alpha5 --free ...
   --holdout excitation_b` (a fit of flight A, flight B predicted).
3. tune: `uvms tune --controller ardusub --mission task.toml` with the same settings on the
   prior (the preset), on the identified model and, as a reference, on the true model.
4. check: `uvms montecarlo` of the Sub defaults and the three tuned sets on the TRUE vehicle,
   one call (`--gains A,B,C,D`: the same draws for every set).
5. closed-loop prediction of the held-out flight: `uvms simulate` of excitation B on the
   prior and on the identified model (the same seed), against the true vehicle's log.

Writes into --out (default runs/identify-study) every command's folder, and --results (default
benchmarks/results/identify_study.json; with --quick, DIR/results.json) with the table, the
parameters, the fit %, the per-sample Monte Carlo losses, the traces of the figure, each
command's argv and wall time; and DIR/results.md. --notebook (the default without --quick)
then executes notebooks/identify_tune.ipynb, which reads that JSON, and saves it with its
outputs. --quick: 8 s flights, 3 identification iterations, 1 tuning step on 2 s, 4 samples of
2 s (a check of the plumbing, about ten minutes on two shared cores; its numbers mean
nothing). --resume reuses every step whose output is already in --out (steps.json records
each step's command and wall time), e.g. to rebuild the results after a change of this script.
--tune-steps N: a longer tuning; the committed 40-step variant reused the flights and the fit:

    cp -r runs/identify-study runs/identify-study-tune40 && rm -r runs/identify-study-tune40/tune-* \
        runs/identify-study-tune40/montecarlo
    python benchmarks/identify_study.py --tune-steps 40 --out runs/identify-study-tune40 \
        --results benchmarks/results/identify_study_tune40.json --resume --no-notebook

Settings, and why: the joints' PID of gains.toml (the defaults make the Alpha 5 chatter, and
a replay cannot follow a chattering arm); --dt 0.01, the commands' period; each command stamped
at the start of the period it acts over, after a row of zeros at t = -1 s (the simulated
thrusters start at rest); the DVL's rows carry the gyro's rates of the DVL's measurement time.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import csv
import io
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "docs" / "examples" / "identify_study"
SENSORS = ROOT / "docs" / "examples" / "sensors_bluerov2.toml"
NOTEBOOK = ROOT / "notebooks" / "identify_tune.ipynb"
RESULTS = ROOT / "benchmarks" / "results" / "identify_study.json"
PRIOR = "bluerov2_heavy_alpha5"
CONTROLLER = "ardusub"
CONTROL_DT = 0.01
# what the true vehicle changes: every axis's lumped inertia and quadratic damping, the linear
# damping where the preset has one (surge, heave, pitch), W - B, the thrusters' lag
FREE = ([f"added_mass.{a}" for a in "uvwpqr"] + ["damping_linear.u", "damping_linear.w", "damping_linear.q"]
        + [f"damping_quadratic.{a}" for a in "uvwpqr"] + ["buoyancy", "time_constant"])
TUNE_FREE = ["ATC_ANG_RLL_P", "ATC_ANG_PIT_P", "ATC_ANG_YAW_P", "ATC_RAT_RLL_P", "ATC_RAT_PIT_P", "ATC_RAT_YAW_P",
             "PSC_POSXY_P", "PSC_VELXY_P", "PSC_POSZ_P", "PSC_VELZ_P"]
SETTINGS = {
    "full": dict(flights={"excitation_a": 1, "excitation_b": 2}, flight_duration=None,
                 identify=dict(segment=2.0, dt=CONTROL_DT, max_iter=60),
                 tune=dict(seeds=4, steps=10, lr=0.1, holdout=8, time_limit=150, adjoint_clip=1000),
                 samples=32),
    "quick": dict(flights={"excitation_a": 1, "excitation_b": 2}, flight_duration=8.0,
                  identify=dict(segment=2.0, dt=CONTROL_DT, max_iter=3),
                  tune=dict(seeds=2, steps=1, holdout=2, mode="forward", free=["PSC_POSXY_P", "PSC_VELXY_P"],
                            duration=2.0),
                  samples=4, mc_duration=2.0),
}
# what each logger file holds: (file, columns, trajectory.npz array, its columns, sensors table
# whose new samples make the rows). dvl.csv: the DVL's u v w with the gyro's p q r at the same
# instants (the `nu` channel is 6 wide); gyro.csv: the gyro at its own rate (`omega`).
LOGGER = [("usbl", ["x", "y", "z"], "meas_p", slice(0, 3), "position"),
          ("ahrs", ["roll", "pitch", "yaw"], "meas_euler", slice(0, 3), "attitude"),
          ("dvl", ["u", "v", "w", "p", "q", "r"], "meas_nu", slice(0, 6), "velocity"),
          ("gyro", ["p", "q", "r"], "meas_nu", slice(3, 6), "rate"),
          ("joints", None, "meas_q", slice(None), "joints"),
          ("thrusters", None, "thrust_cmd", slice(None), None)]
DETECT = {"dvl": slice(0, 3)}              # new DVL samples: where u v w change


class Fail(Exception):
    """A bad input or a failed step: one line, exit 2."""


def _rel(p) -> str:
    p = Path(p).resolve()
    try:
        return str(p.relative_to(ROOT))
    except ValueError:
        return str(p)


def _sensor_delays() -> dict:
    import tomllib
    with open(SENSORS, "rb") as f:
        s = tomllib.load(f)["sensors"]
    return {k: float(v.get("delay", 0.0)) for k, v in s.items()}


def write_logger_files(traj: Path, folder: Path) -> dict:
    """The logger's CSV files of one flight (module notes): {file: samples}."""
    z = np.load(traj)
    t = np.asarray(z["t"], float)
    delays = _sensor_delays()
    folder.mkdir(parents=True, exist_ok=True)
    counts = {}
    for name, cols, array, sl, table in LOGGER:
        y = np.asarray(z[array], float)[:, sl]
        cols = cols or [f"{name[:-1] if name.endswith('s') else name}{j + 1}" for j in range(y.shape[1])]
        if table is None:        # commands, stamped at the start of the period they act over, after
            stamp, keep, y = np.r_[-1.0, t], np.ones(len(t) + 1, bool), np.r_[np.zeros((1, y.shape[1])), y]
        else:                                              # a new sample where the held value changes
            d = y[:, DETECT.get(name, slice(None))]
            keep = np.r_[True, np.any(d[1:] != d[:-1], axis=1)]
            stamp = t - delays.get(table, 0.0)             # its measurement time
            keep &= stamp >= 0.0
            if name == "dvl":                              # the gyro's p q r of that time, not the row's
                lag = int(round(delays.get(table, 0.0) / (t[1] - t[0])))
                y[lag:, 3:] = y[:len(y) - lag, 3:].copy()
        with open(folder / f"{name}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["time"] + cols)
            for tk, row in zip(stamp[keep], y[keep]):
                w.writerow([f"{tk:.4f}"] + [f"{v:.7g}" for v in row])
        counts[name] = int(keep.sum())
    return counts


@contextlib.contextmanager
def _timed(log: dict, name: str, argv=None):
    t0 = time.perf_counter()
    print(f"[{name}] ...", file=sys.stderr, flush=True)
    entry = {"argv": argv}
    yield entry
    entry["wall_s"] = time.perf_counter() - t0
    log[name] = entry
    print(f"[{name}] {entry['wall_s']:.1f} s", file=sys.stderr, flush=True)


def _cli(args: list) -> int:
    from sweeps import cli
    return cli.main([str(a) for a in args])


def _quoted(argv) -> str:
    return "uvms " + " ".join(_rel(a) if str(a).startswith(str(ROOT)) else str(a) for a in argv)


class _Done:
    """A step's earlier result, read back from its folder (--resume)."""

    def __init__(self, out: Path, argv=None):
        from sweeps import api
        self.out, self.argv = Path(out), argv
        self.report = json.loads((self.out / "report.json").read_text()) if (self.out / "report.json").exists() else None
        self.summary = json.loads((self.out / "summary.json").read_text()) if (self.out / "summary.json").exists() else None
        self.samples = api.read_csv(self.out / "samples.csv") if (self.out / "samples.csv").exists() else None
        self.gains = self.out / "gains.toml"


def _step(steps, earlier, name, done: Path, resume, call):
    """Run `call()` (a `sweeps.api` result) as step `name`, or with --resume reuse the folder of
    an earlier run when `done` (the file its command writes last) exists."""
    if resume and done.exists() and name in earlier:
        steps[name] = {**earlier[name], "reused": True}
        print(f"[{name}] reused ({done})", file=sys.stderr, flush=True)
        return _Done(done.parent, earlier[name]["argv"])
    with _timed(steps, name) as e:
        r = call()
        e["argv"] = _quoted(r.argv)
    return r


def run_study(out: Path, quick: bool, resume: bool = False, tune_steps=None) -> dict:
    from sweeps import api
    cfg = json.loads(json.dumps(SETTINGS["quick" if quick else "full"]))
    if tune_steps is not None:                  # a longer (or shorter) tuning: 15 s of steps each
        cfg["tune"].update(steps=tune_steps, time_limit=max(150, 15 * tune_steps))
    out.mkdir(parents=True, exist_ok=True)
    earlier = json.loads((out / "steps.json").read_text()) if (resume and (out / "steps.json").exists()) else {}
    true_model, steps = str(STUDY / "bluerov2_true.toml"), {}
    plant = dict(controller=CONTROLLER, control_dt=CONTROL_DT, sensors=str(SENSORS))
    gains = str(STUDY / "gains.toml")

    def save():
        (out / "steps.json").write_text(json.dumps({**earlier, **steps}, indent=1) + "\n")

    # 1. the true vehicle's logs
    counts = {}
    for name, seed in cfg["flights"].items():
        _step(steps, earlier, f"simulate {name}", out / name / "trajectory.npz", resume,
              lambda: api.simulate(model=true_model, mission=str(STUDY / f"{name}.toml"), seed=seed, gains=gains,
                                   duration=cfg["flight_duration"], out=out / name, quiet=True, **plant))
        counts[name] = write_logger_files(out / name / "trajectory.npz", out / "logs" / name)
    save()

    # 2. identify from flight A, predict flight B
    ident = out / "identify"
    argv = ["identify", "--logs", STUDY / "logs.toml", "--data-root", out / "logs", "--preset", PRIOR,
            "--free", ",".join(FREE), "--holdout", "excitation_b", "--segment", cfg["identify"]["segment"],
            "--dt", cfg["identify"]["dt"], "--max-iter", cfg["identify"]["max_iter"], "--out", ident, "--quiet"]
    if resume and (ident / "report.json").exists() and "identify" in earlier:
        steps["identify"] = {**earlier["identify"], "reused": True}
    else:
        with _timed(steps, "identify", _quoted(argv)) as e:
            rc = _cli(argv)
            e["exit_status"] = rc
        if rc not in (0, 1):
            raise Fail(f"uvms identify exited with status {rc} ({_quoted(argv)})")
    save()
    report = json.loads((ident / "report.json").read_text())

    # 3. the same tuning on the prior, the identified and the true model
    tune_cfg = {"free": TUNE_FREE, **cfg["tune"]}
    models = {"prior": dict(preset=PRIOR), "identified": dict(model=str(ident / "identified.toml")),
              "true": dict(model=true_model)}
    tuned = {}
    for name, m in models.items():
        tuned[name] = _step(steps, earlier, f"tune on {name}", out / f"tune-{name}" / "report.json", resume,
                            lambda: api.tune(mission=str(STUDY / "task.toml"), gains=gains, out=out / f"tune-{name}",
                                             quiet=True, **plant, **m, **tune_cfg))
        save()

    # 4. every set on the true vehicle, the same draws; one file per set, each with its own
    # stem (samples.csv's gains column) and the joints' PID
    joints = Path(gains).read_text().split("[joints]", 1)[1]
    sets = {}
    (out / "gainsets").mkdir(exist_ok=True)
    for label, src in {"defaults": Path(gains), **{k: t.gains for k, t in tuned.items()}}.items():
        text = src.read_text()
        if "[joints]" not in text:
            text = text.rstrip("\n") + "\n\n[joints]" + joints
        stem = label if label == "defaults" else f"tuned_{label}"      # not "true": a bool in samples.csv
        (out / "gainsets" / f"{stem}.toml").write_text(text)
        sets["Sub defaults" if label == "defaults" else f"tuned on {label}"] = out / "gainsets" / f"{stem}.toml"
    mc = _step(steps, earlier, "montecarlo on the true vehicle", out / "montecarlo" / "summary.json", resume,
               lambda: api.montecarlo(model=true_model, mission=str(STUDY / "task.toml"),
                                      gains=[str(p) for p in sets.values()], uncertainty=str(STUDY / "uncertainty.toml"),
                                      samples=cfg["samples"], duration=cfg.get("mc_duration"), out=out / "montecarlo",
                                      quiet=True, **plant))
    save()

    # 5. the held-out flight, closed loop, on each model
    replay = {}
    for name, m in (("prior", dict(preset=PRIOR)), ("identified", dict(model=str(ident / "identified.toml")))):
        r = _step(steps, earlier, f"simulate excitation_b on {name}", out / f"excitation_b-{name}" / "trajectory.npz",
                  resume, lambda: api.simulate(mission=str(STUDY / "excitation_b.toml"), gains=gains,
                                               seed=cfg["flights"]["excitation_b"], duration=cfg["flight_duration"],
                                               out=out / f"excitation_b-{name}", quiet=True, **plant, **m))
        replay[name] = Path(r.out) / "trajectory.npz"
    save()
    return collect(out, quick, cfg, steps, counts, report, tuned, sets, mc, replay)


def _quantiles(x):
    x = np.asarray(x, float)
    return {"q50": float(np.quantile(x, 0.5)), "q90": float(np.quantile(x, 0.9)), "mean": float(np.mean(x))}


def collect(out, quick, cfg, steps, counts, report, tuned, sets, mc, replay) -> dict:
    """The results dictionary (module notes)."""
    names = list(sets)
    by_set = {}
    for row in mc.samples:                      # samples.csv names each set by its file's stem
        by_set.setdefault(str(row["gains"]), []).append(row)
    key_of = {n: Path(p).stem for n, p in sets.items()}
    if set(key_of.values()) != set(by_set):
        raise Fail(f"samples.csv gain sets {sorted(by_set)} are not {sorted(key_of.values())}")
    failure = mc.summary.get("failure_thresholds")
    table = {}
    for n in names:
        rows = by_set[key_of[n]]
        fail = [bool(r["failed"]) for r in rows]
        loss = [float(r["loss"]) for r in rows]
        if abs(float(np.mean(fail)) - mc.summary["by_gains"][key_of[n]]["failure_rate"]) > 1e-12:
            raise Fail(f"{n}: samples.csv's failures disagree with summary.json's failure rate")
        table[n] = {"samples": len(rows), "failures": int(sum(fail)), "failure_rate": float(np.mean(fail)),
                    "diverged": int(sum(bool(r["diverged"]) for r in rows)), "loss": _quantiles(loss),
                    "loss_per_sample": loss, "failed_per_sample": fail,
                    "diverged_per_sample": [bool(r["diverged"]) for r in rows],
                    "J_per_sample": {j: [float(r[j]) for r in rows] for j in ("J1", "J2", "J3", "J4", "J5", "J6")},
                    "J1": _quantiles([r["J1"] for r in rows]), "J3": _quantiles([r["J3"] for r in rows])}
    draws = [[{k: r[k] for k in list(r)[:list(r).index("J1")] if k != "gains"} for r in by_set[key_of[n]]] for n in names]
    fits = report["fit"]
    z_true = np.load(out / "excitation_b" / "trajectory.npz")
    tr = {"t": z_true["t"][::10].tolist(), "measured": {}, "true": {}, "prior": {}, "identified": {}}
    for j, ch in enumerate("uvw"):
        tr["measured"][ch] = z_true["meas_nu"][::10, j].tolist()
        tr["true"][ch] = z_true["nu"][::10, j].tolist()
        for name, path in replay.items():
            tr[name][ch] = np.load(path)["nu"][::10, j].tolist()
    tr["measured"]["z"], tr["true"]["z"] = z_true["meas_p"][::10, 2].tolist(), z_true["p"][::10, 2].tolist()
    for name, path in replay.items():
        tr[name]["z"] = np.load(path)["p"][::10, 2].tolist()
    import uvms_jax
    from uvms_jax.identify.params import prior_value
    true_model = uvms_jax.load_model_file(STUDY / "bluerov2_true.toml")
    params = {k: {**p, "true": float(prior_value(true_model, k))} for k, p in report["parameters"].items()}
    return {
        "study": "identify_tune", "quick": quick, "cpu_count": os.cpu_count(), "settings": cfg,
        "free": FREE, "tune_free": cfg["tune"].get("free", TUNE_FREE),
        "logger_samples": counts, "identify": {"parameters": params, "fit": fits,
                                                "fit_per_experiment": report.get("fit_per_experiment"),
                                                "correlated": report.get("correlated"),
                                                "iterations": report["info"].get("iterations"),
                                                "converged": report["info"].get("converged"),
                                                "fit_s": report["info"].get("fit_s"),
                                                "exit_status": steps["identify"].get("exit_status")},
        "tune": {k: {"held_out_initial": t.report["scenarios"][next(iter(t.report["scenarios"]))]["initial"]["loss"],
                     "held_out_tuned": t.report["scenarios"][next(iter(t.report["scenarios"]))]["tuned"]["loss"],
                     "steps": t.report["steps"], "wall_s": t.report["wall_s"],
                     "gains": {g: t.report["tuned_gains"][g] for g in cfg["tune"].get("free", TUNE_FREE)}}
                 for k, t in tuned.items()},
        "default_gains": {g: next(iter(tuned.values())).report["initial_gains"][g]
                          for g in cfg["tune"].get("free", TUNE_FREE)},
        "montecarlo": {"failure": failure, "same_draws": all(d == draws[0] for d in draws), "sets": table},
        "heldout_trace": tr, "steps": steps,
    }


def markdown(res: dict) -> str:
    fit = res["identify"]["fit"]
    mean = lambda d: float(np.mean([v for v in d.values() if np.isfinite(v)])) if d else float("nan")
    lines = [f"# The identify-then-tune study{' (quick: numbers mean nothing)' if res['quick'] else ''}", "",
             f"Monte Carlo on the true vehicle: {res['montecarlo']['sets'][next(iter(res['montecarlo']['sets']))]['samples']} "
             f"samples, the same draws for every set ({res['montecarlo']['same_draws']}); failure: {res['montecarlo']['failure']}", "",
             "| gains | failure rate | failures | loss median | loss p90 | loss mean |", "|---|---|---|---|---|---|"]
    for n, s in res["montecarlo"]["sets"].items():
        lines.append(f"| {n} | {s['failure_rate']:.3f} | {s['failures']}/{s['samples']} | {s['loss']['q50']:.4g} | "
                     f"{s['loss']['q90']:.4g} | {s['loss']['mean']:.4g} |")
    lines += ["", f"Identification: fit % (mean over channels) training {mean(fit.get('training', {})):.1f} "
              f"(prior {mean(fit.get('training_prior', {})):.1f}), held out {mean(fit.get('holdout', {})):.1f} "
              f"(prior {mean(fit.get('holdout_prior', {})):.1f}); exit status {res['identify']['exit_status']}", "",
              "| step | wall [s] | command |", "|---|---|---|"]
    for k, s in res["steps"].items():
        lines.append(f"| {k} | {s['wall_s']:.0f} | `{s['argv']}` |")
    return "\n".join(lines) + "\n"


def _stream(text):
    return {"name": "stdout", "output_type": "stream", "text": text.splitlines(True)}


def execute_notebook(path: Path, results: Path):
    """Run the notebook's code cells in order in one namespace, in its folder, with
    IDENTIFY_STUDY_RESULTS=results; save each cell's printed output and figures into it."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    nb = json.loads(path.read_text())
    ns, figures = {"__name__": "__notebook__"}, []

    def show(*_, **__):
        for num in plt.get_fignums():
            buf = io.BytesIO()
            plt.figure(num).savefig(buf, format="png", dpi=plt.rcParams["figure.dpi"], bbox_inches="tight")
            figures.append(base64.b64encode(buf.getvalue()).decode())
        plt.close("all")
    plt.show = show
    os.environ["IDENTIFY_STUDY_RESULTS"] = str(results.resolve())
    cwd, count = os.getcwd(), 0
    os.chdir(path.parent)
    try:
        for cell in nb["cells"]:
            if cell["cell_type"] != "code":
                continue
            count += 1
            buf = io.StringIO()
            figures.clear()
            with contextlib.redirect_stdout(buf):
                exec(compile("".join(cell["source"]), f"{path.name}[cell {count}]", "exec"), ns)
            outputs = [_stream(buf.getvalue())] if buf.getvalue() else []
            outputs += [{"output_type": "display_data", "metadata": {},
                         "data": {"image/png": png, "text/plain": ["<Figure>"]}} for png in figures]
            cell["outputs"], cell["execution_count"] = outputs, count
    finally:
        os.chdir(cwd)
        os.environ.pop("IDENTIFY_STUDY_RESULTS", None)
    path.write_text(json.dumps(nb, indent=1, ensure_ascii=False) + "\n")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv=None) -> int:
    ap = _Parser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="a short version (plumbing only)")
    ap.add_argument("--out", type=Path, default=None, help="output folder (default runs/identify-study[-quick])")
    ap.add_argument("--results", type=Path, default=None, help="results JSON (default: module notes)")
    ap.add_argument("--tune-steps", type=int, default=None,
                    help="tuning steps (default 10; the time limit becomes max(150, 15 N) s)")
    ap.add_argument("--resume", action="store_true",
                    help="reuse the steps whose outputs are already in --out (from an earlier run of the same settings)")
    nb = ap.add_mutually_exclusive_group()
    nb.add_argument("--notebook", dest="notebook", action="store_true", default=None,
                    help="execute notebooks/identify_tune.ipynb on the results and save it (default without --quick)")
    nb.add_argument("--no-notebook", dest="notebook", action="store_false")
    a = ap.parse_args(argv)
    out = a.out or Path("runs") / ("identify-study-quick" if a.quick else "identify-study")
    results = a.results or (out / "results.json" if a.quick else RESULTS)
    for bad, why in ((results.suffix != ".json", f"--results {results}: must end in .json"),
                     (a.tune_steps is not None and a.tune_steps < 1, f"--tune-steps {a.tune_steps}: must be at least 1"),
                     (out.exists() and not out.is_dir(), f"--out {out}: exists and is not a folder")):
        if bad:
            print(f"error: {why}", file=sys.stderr)
            return 2
    t0 = time.perf_counter()
    from sweeps.errors import UsageError
    try:
        res = run_study(out, a.quick, a.resume, a.tune_steps)
    except (Fail, UsageError) as e:             # a step's bad input (api.CommandError): its one line
        print(f"error: {e}", file=sys.stderr)
        return 2
    res["run_wall_s"] = time.perf_counter() - t0                   # this invocation (less with --resume)
    res["wall_s"] = sum(s["wall_s"] for s in res["steps"].values())  # the study's commands, each measured once
    res["out"] = _rel(out)
    results.parent.mkdir(parents=True, exist_ok=True)
    results.write_text(json.dumps(res, indent=1) + "\n")
    results.with_suffix(".md").write_text(markdown(res))
    print(markdown(res))
    if a.notebook if a.notebook is not None else not a.quick:
        execute_notebook(NOTEBOOK, results)
        print(f"saved {_rel(NOTEBOOK)} with its outputs", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
