"""`uvms montecarlo`: one gain set (per controller) under sampled uncertainty.

The uncertainty spec (`--uncertainty FILE`, docs/formats.md#uncertainty; parsed and drawn by
`sweeps.config.uncertainty`, applied by `uvms_jax.uncertainty.perturb`) names a
distribution per model quantity and a spread per disturbance quantity; without a file
the documented default is used. All controllers see the same draws. --controllers (or its
synonym --controller) names the controllers, comma-separated (default proposed);
--gains A.toml,B.toml compares gain sets: each set a lane beside the others in one
compiled program, on the same draws.

Writes samples.csv (one row per sample, controller and gain set: the drawn values and
J1..J8, loss, diverged, failed; with several gain sets a `gains` column names the set),
appended and flushed per chunk of --chunk samples so a rerun of the same command
resumes; summary.json (the contract layout for the first controller, and `by_controller`
for all; with several gain sets that of the first set, and `by_gains` {set: the same
layout}; diverged samples are counted, never averaged) and boxplots.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..columns import J_NAMES
from ..config.files import read_toml
from ..config.models import resolve_model
from ..config.uncertainty import (DEFAULT_FAILURE, DIST_KEYS, draw_model_values, read_spec, value_cells,
                                  value_columns)
from ..engine import montecarlo as engine
from ..errors import UsageError
from ..plots import montecarlo_boxplots as _boxplots
from .flags import common, distributed_flags, mission_flags, params_flag, plant_args, plant_flags, print_job_flag


def add_parser(sub):
    """The `uvms montecarlo` subcommand and its flags."""
    mc = sub.add_parser("montecarlo", help="one gain set under sampled uncertainty: samples.csv, summary.json",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="Stress the controllers' gains (the paper's, or --gains FILE; --gains A.toml,B.toml\n"
                                    "compares gain sets side by side on the same draws) under sampled\n"
                                    "model errors (mass, added mass, damping, COM/COB, an end-effector payload)\n"
                                    "and disturbances (current amplitude and phase, Gauss-Markov current, sensor\n"
                                    "noise, initial pose), every controller on the same draws. --uncertainty FILE\n"
                                    "names a distribution per quantity (docs/formats.md#uncertainty); without it\n"
                                    "the default spec listed there. Writes samples.csv, summary.json and\n"
                                    "boxplots.png to --out (default runs/montecarlo).",
                        epilog="Example (8 samples on S1, 2 s missions):\n"
                               "  uvms montecarlo --uncertainty docs/examples/uncertainty.toml --scenario S1 "
                               "--duration 2 --out runs/example-mc\n"
                               "The same with a BlueROV2-class sensor suite (noise drawn per sample):\n"
                               "  uvms montecarlo --uncertainty docs/examples/uncertainty.toml --scenario S1 "
                               "--duration 2 --sensors docs/examples/sensors_bluerov2.toml --out runs/example-mc-sensors\n"
                               "Several gain sets on the same draws: add --gains A.toml,B.toml (samples.csv's gains\n"
                               "column names each set: its file's stem, or its path where stems collide)\n\n"
                               "Input files (model, gains, uncertainty, sensors): docs/formats.md")
    common(mc)
    mission_flags(mc, controller_help="synonym of --controllers")
    plant_flags(mc)
    params_flag(mc)
    print_job_flag(mc)
    mc.set_defaults(controller=None)           # --controller / --controllers: see controllers_of
    mc.add_argument("--controllers", default=None,
                    help="comma-separated controllers on the same draws (default proposed; "
                         "--controller is a synonym)")
    mc.add_argument("--uncertainty", default=None, metavar="FILE",
                    help="uncertainty spec TOML (docs/formats.md#uncertainty; default: the spec listed there)")
    mc.add_argument("--samples", type=int, default=None, help="number of samples (default: the spec's, or 64)")
    mc.add_argument("--seed", type=int, default=None, help="seed of the draws (default: the spec's, or 0)")
    mc.add_argument("--chunk", type=int, default=64, help="samples per compiled batch and per flush (default 64)")
    distributed_flags(mc)
    return mc

@dataclasses.dataclass
class Study:
    """A Monte Carlo study as the flags and the spec define it (host-side, validated)."""
    unc: dict                 # {quantity: (distribution, parameters)}
    samples: int
    seed: int
    failure: dict             # {J name: threshold}
    controllers: list         # names (a user's controller: its name; `refs` maps it to its --controller)
    plant: dict = dataclasses.field(default_factory=dict)     # build()'s control_dt, substeps, delay, sensors
    gain_files: list = dataclasses.field(default_factory=lambda: [None])    # --gains, one per gain set
    gain_names: list = dataclasses.field(default_factory=lambda: [""])      # the sets' names (gain_sets_of)
    refs: dict = dataclasses.field(default_factory=dict)    # {name: --controller reference} of users' controllers

    @staticmethod
    def from_args(args) -> "Study":
        from ..engine.mission import CONTROLLERS
        from ..config.mission_args import from_args as mission_of
        mission_of(args)                       # --mission: parsed and checked before anything compiles
        unc, mc = read_spec(args.uncertainty)
        samples = args.samples if args.samples is not None else mc.get("samples", 64)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise UsageError(f"--samples must be a positive integer, got {samples!r}")
        failure = dict(DEFAULT_FAILURE if args.uncertainty is None else mc.get("failure", {}))
        for k, thr in failure.items():
            if k not in J_NAMES or isinstance(thr, bool) or not isinstance(thr, (int, float)) or not math.isfinite(thr):
                raise UsageError(f"[montecarlo.failure].{k}: expected J1..J8 = a finite threshold")
        if args.chunk < 1:
            raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
        if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
            raise UsageError(f"--duration must be a positive number, got {args.duration}")
        seed = args.seed if args.seed is not None else int(mc.get("seed", 0))
        files, names = gain_sets_of(args.gains)
        for f in filter(None, files):
            read_toml(f, "gains")           # a missing or bad file exits here, before any work
        ctrls, refs = controllers_of(args, CONTROLLERS)
        return Study(unc, samples, seed, failure, ctrls, plant_args(args), files, names, refs)

    def resolved(self, args, model, plant=None) -> dict:
        return {**(plant or {}), "scenario": args.scenario, "controllers": self.controllers, "gains": args.gains,
                "duration": args.duration, "samples": self.samples, "seed": self.seed, "model": model.name,
                "x64": bool(args.x64), "current_model": args.current_model or "fossen", "failure": self.failure,
                "uncertainty": {k: [v[0], v[1]] for k, v in self.unc.items()}, **_mission(args)}


def _mission(args) -> dict:
    """The manifest entries of --mission (none without one: older run directories resume)."""
    from ..config.mission_args import mission_info
    return mission_info(args) if args.mission else {}


def run(args) -> int:
    import jax.numpy as jnp
    from ..config.mission_args import scenario_of
    from uvms_jax import health, scenarios
    from ..columns import TAIL, THETA, drift_tolerance, health_cells, sat_columns, settle_tolerance, write_units
    from ..progress import Eta, Progress
    from ..config.gains import as_tables
    from ..engine.mission import CONTROLLERS
    from ..config.describe import describe, print_or_go
    from ..config.job import build
    from ..output import model_info, plant_info, run_info
    from ..store import Store, check_out, process_out
    study = Study.from_args(args)
    out = check_out(args.out or "runs/montecarlo")
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    with Store.open(process_out(out), "montecarlo") as store:
        dtype = jnp.float64 if args.x64 else jnp.float32
        base = resolve_model(argparse.Namespace(**{**vars(args), "gains": None}))   # gain files: gain_sets_of
        values = draw_model_values(study.unc, study.samples, np.random.default_rng(study.seed))
        spec = scenarios.DisturbanceSpec(**{k: study.unc[k][1]["value"] for k in DIST_KEYS if k in study.unc})
        scn = scenario_of(args, dtype)                          # --scenario's name or --mission's Scenario
        if args.params is not None and "ardusub" not in study.controllers:
            raise UsageError(f"--params {args.params} seeds the ardusub controller: add it to --controllers")
        from ..config.controllers import spec_of
        tables = {c: spec_of(ref, base.n_joints) for c, ref in study.refs.items()}   # the users' gains tables
        sets = [{c: build(base, scn, study.refs.get(c, c), f, args.duration, dtype, args.current_model,
                          params=args.params if c == "ardusub" else None, gain_tables=tables, **study.plant)
                 for c in CONTROLLERS + tuple(study.refs)} for f in study.gain_files]
        for c in study.refs:
            if sets[0][c].vehicle.kind != "vehicle":
                raise UsageError(f"--controllers {study.refs[c]}: uvms montecarlo runs vehicle controllers "
                                 f"(kind 'vehicle', beside the joint PID), not kind {sets[0][c].vehicle.kind!r}")
        missions, multi = sets[0], len(sets) > 1
        plant = plant_info(missions[study.controllers[0]])
        actuators = health.actuator_names(missions[study.controllers[0]].model)
        flags = ["settled"] + sat_columns(actuators) + TAIL + THETA        # empty but for the proposed controller
        header = ["sample", "controller"] + ["gains"] * multi + value_columns(values) + J_NAMES + ["loss", "diverged", "failed"] + flags
        store.resolved = study.resolved(args, base, plant)
        lanes = {(f"{g}/{c}" if multi else c): m[c] for g, m in zip(study.gain_names, sets) for c in study.controllers}
        job = describe("montecarlo", args, base, lanes, study=store.resolved)
        print_or_go(job, args)
        done = store.table("samples.csv", header)
        gains = [{c: as_tables({c: m[c].gains.vehicle, "joints": m[c].gains.joints}) for c in study.controllers}
                 for m in sets]
        gains = dict(zip(study.gain_names, gains)) if multi else gains[0]
        manifest = {"job": job.as_dict(), **model_info(args, base), "gains": gains, "chunk": args.chunk,
                    "settle_tolerance": settle_tolerance(), "drift_tolerance": drift_tolerance(), **plant, **_mission(args),
                    **run_info(args), "complete": False}
        store.write_manifest(manifest)
        write_units(store.path, {"samples.csv": header})
        steps = int(missions[study.controllers[0]].scenario.steps)
        say(f"uvms montecarlo: {study.samples} samples x {', '.join(study.controllers)}"
            + (f" x gains {', '.join(study.gain_names)}" if multi else "") + f" on {args.scenario}"
            + (f"; resuming after row {done}" if done else ""))
        eta = Eta(len(study.controllers) * study.samples * len(sets) - done)        # rows left
        for c, sample, gset, J, div, h in Progress(say).first(
                engine.chunks(study, sets, values, spec, min(args.chunk, study.samples), done, dtype),
                "compiling the Monte Carlo program and running its first chunk"):
            _, failed, loss = engine.summarise(J, div, study.failure)
            rows = []
            for i, (n, g) in enumerate(zip(sample.tolist(), gset.tolist())):
                hc = health_cells(h[i], div[i], steps, actuators, adaptive=c == "proposed")
                rows.append([n, c] + [study.gain_names[g]] * multi + value_cells(values, n) + list(J[i])
                            + [float(loss[i]), bool(div[i]), bool(failed[i])] + [hc.get(k, "") for k in flags])
            store.append("samples.csv", rows)
            say(f"  {c}: samples {sample[-1] + 1}/{study.samples}  {eta.tick(len(rows))}".rstrip())
        _finish(store, study, manifest, say)
    return 0


def _finish(store, study, manifest, say):
    """summary.json, boxplots.png and the complete manifest from samples.csv."""
    from ..output import write_json
    from ..store import read_csv
    out = store.path
    rows = read_csv(out / "samples.csv")
    multi, c0, N = len(study.gain_names) > 1, study.controllers[0], study.samples
    why = engine.criterion(study.failure)
    by_gains = {}
    for g in study.gain_names:
        by_ctrl = {}
        for c in study.controllers:
            sel = [r for r in rows if r["controller"] == c and (not multi or r["gains"] == g)]
            J = np.array([[float(r[n]) for n in J_NAMES] for r in sel])
            div = np.array([r["diverged"] == "true" for r in sel])
            by_ctrl[c], _, _ = engine.summarise(J, div, study.failure)
            by_ctrl[c]["settled"] = int(sum(r["settled"] == "true" for r in sel))
            s_ = by_ctrl[c]
            say(f"  {c}{f' / {g}' if multi else ''}: failure rate {s_['failure_rate']:.3g} "
                f"({round(s_['failure_rate'] * N)}/{N} {why}), diverged {s_['diverged']}/{N}, "
                f"settled {s_['settled']}/{N}, loss q50 {_g(s_['loss']['q50'])}, J7 q95 {_g(s_['J7']['q95'])} m")
        by_gains[g] = {**by_ctrl[c0], "controller": c0, "by_controller": by_ctrl}
    first = by_gains[study.gain_names[0]]
    write_json(out / "summary.json", {**first, "gains": study.gain_names[0], "by_gains": by_gains} if multi else first)
    manifest["complete"] = True
    store.write_manifest(manifest)
    _boxplots(out, rows, study.controllers, study.failure, study.gain_names if multi else None)
    say(f"wrote {out}/samples.csv, summary.json, boxplots.png")


def _g(x):
    """A statistic for the console: 4 significant digits, or n/a (every sample diverged)."""
    return "n/a" if x is None else f"{x:.4g}"


def gain_sets_of(text):
    """(gain files, names) of --gains FILE[,FILE...]: the files in order, each named by its
    stem, or by its path where two stems collide; ([None], [""]) without --gains. An empty
    element or a file named twice is a UsageError."""
    if text is None:
        return [None], [""]
    files = [f.strip() for f in text.split(",")]
    if not all(files):
        raise UsageError(f"--gains: empty element in {text!r} (expected FILE or FILE,FILE,...)")
    real = [Path(f).resolve() for f in files]
    for f, r in zip(files, real):
        if real.count(r) > 1:
            raise UsageError(f"--gains: {f} is named twice ({text})")
    stems = [Path(f).stem for f in files]
    return files, [f if stems.count(st) > 1 else st for f, st in zip(files, stems)]


def controllers_of(args, known):
    """(names, {name: reference} of the users' controllers) named by --controllers or its
    synonym --controller (comma-separated; default proposed): built-ins by name, a user's by
    FILE.py:ATTR, module:ATTR or entry point (`config.controllers`); giving both, naming none,
    an unknown name or a repeat is a UsageError."""
    from ..config.controllers import resolve
    given = [(f, getattr(args, f.lstrip("-").replace("-", "_"), None)) for f in ("--controllers", "--controller")]
    given = [(f, v) for f, v in given if v is not None]
    if len(given) == 2:
        raise UsageError("give --controllers or --controller (the same flag), not both")
    flag, text = given[0] if given else ("--controllers", "proposed")
    ctrls = [c.strip() for c in text.split(",") if c.strip()]
    if not ctrls:
        raise UsageError(f"{flag}: name at least one controller (choose from {', '.join(known)})")
    names, refs = [], {}
    for c in ctrls:
        try:
            entry = resolve(c)
        except UsageError as e:
            text_e = str(e)
            raise UsageError(f"{flag} {text_e[len('--controller '):]}" if text_e.startswith("--controller ")
                             else f"{flag}: {text_e}") from None
        if not entry.builtin or entry.name not in known:       # a user's, or a built-in beyond the paper's (ardusub)
            if entry.name in known or entry.name in refs:
                raise UsageError(f"{flag}: the controller {c} is named {entry.name!r}, as another one; "
                                 "give it another Controller.name")
            refs[entry.name] = c
        names.append(entry.name)
    if len(set(names)) != len(names):
        raise UsageError(f"{flag}: a controller is named twice ({text})")
    return names, refs
