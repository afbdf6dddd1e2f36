"""`uvms sweep DESIGN.toml --out DIR`: gain sets x seeds of a scenario from a design.

Writes results.csv (one row per gain set, appended and fsync'ed after every chunk; columns
in units.json), manifest.json (command, resolved design, seeds, settle tolerance, versions,
device, timings, chunk) and figures: a heat map of loss_mean over the first two swept
parameters (grid designs with >= 2 parameters; the min over any further parameters), else
loss_mean against the first; parallel coordinates and the best sets.

DIR is a `sweeps.store.Store`: locked while the sweep runs (a second sweep into it exits 2),
and resumed by rerunning the same command: the complete rows already written are kept and
the sweep continues after them (a partly written last line is dropped). A different design
in DIR is an error.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

from ..config.models import resolve_model
from ..errors import UsageError
from ..config.design import parse
from ..plots import read_results, sweep_figure as figure, sweep_figures_extra as figures_extra  # noqa: F401
from .flags import common, current_model_flag, distributed_flags, mission_file_flag, params_flag, plant_args, plant_flags, print_job_flag


def add_parser(sub):
    """The `uvms sweep` subcommand and its flags."""
    w = sub.add_parser("sweep", help="gain sets x seeds from a design TOML: results.csv, manifest.json, heat map",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Evaluate every gain set of a design (grid, random or Latin hypercube over\n"
                                   "the controller's gains) on N seeds of the scenario's disturbances in one\n"
                                   "compiled, sharded program, chunk by chunk, into --out DIR (required).\n"
                                   "results.csv is appended and flushed per chunk; rerunning the same command\n"
                                   "resumes.",
                       epilog="Example (4 gain sets x 2 seeds, 2 s missions):\n"
                              "  uvms sweep docs/examples/sweep_small.toml --duration 2 --out runs/example-sweep\n"
                              "The same with noisy, delayed sensors (noise follows each seed):\n"
                              "  uvms sweep docs/examples/sweep_small.toml --duration 2 "
                              "--sensors docs/examples/sensors_bluerov2.toml --out runs/example-sweep-sensors\n\n"
                              "Design format: docs/formats.md#design; sensors: docs/formats.md#sensors")
    w.add_argument("design", metavar="DESIGN.toml",
                   help="sweep design TOML (docs/formats.md#design; an example: docs/examples/sweep_small.toml)")
    common(w)
    w.add_argument("--chunk", type=int, default=None, help="gain sets per compiled batch (default 256)")
    w.add_argument("--seeds", type=int, default=None, help="seeds per gain set (default: the design's)")
    current_model_flag(w)
    mission_file_flag(w)                       # wins over the design's scenario / mission
    w.add_argument("--duration", type=float, default=None, help="mission length [s] (default: the scenario's 50 s)")
    plant_flags(w)
    params_flag(w)
    print_job_flag(w)
    distributed_flags(w)
    return w

DEFAULT_CHUNK = 256


def _check(args) -> None:
    if args.chunk is not None and args.chunk < 1:
        raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
    if args.seeds is not None and args.seeds < 1:
        raise UsageError(f"--seeds must be >= 1, got {args.seeds}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number, got {args.duration}")
    if not args.out and args.print_job:      # nothing is written: a scratch path, removed on the way out
        import tempfile
        args.out = os.path.join(tempfile.gettempdir(), f"uvms-print-job-{os.getpid()}")
    if not args.out:
        raise UsageError("sweep needs --out DIR")
    return plant_args(args)


def seeds_of(design, args, say, noisy=False) -> int:
    """Seeds per gain set: --seeds or the design's; 1 (with a warning) when the design has no
    disturbance spreads and the mission no noise of its own (`noisy`: a mission file's
    Gauss-Markov current), since every seed would then be the same mission."""
    seeds = args.seeds or design.seeds
    spreads = {k: v for k, v in design.disturbance.items() if k != "gm_tau"}
    if seeds > 1 and not noisy and not any(np.any(np.asarray(v) != 0) for v in spreads.values()):
        say(f"warning: the design has no [sweep.disturbance] spreads, so its {seeds} seeds would all be "
            "the same mission: running 1 seed (add [sweep.disturbance] spreads to vary them)")
        return 1
    return seeds


def _resolved(design, model, dtype, seeds, duration, current_model, plant=None):
    r = design.resolved()
    r.update({"seeds": seeds, "duration": duration, "model": model.name, "dtype": dtype,
              "current_model": current_model, **(plant or {}),
              "disturbance_seeds": list(range(design.seed, design.seed + seeds))})
    return r


class _Progress:
    """Progress lines on stderr: 'compiling ...', then per chunk the rate and ETA of run time only."""

    def __init__(self, say, n_rows, seeds, chunks):
        self.say, self.N, self.seeds, self.K = say, n_rows, seeds, chunks
        self.missions = 0
        self.t_run = 0.0
        self.compile_s = None

    def compiling(self, seconds):
        from ..progress import Progress, cache_hint
        if seconds is None:                  # the phase is open while the program compiles
            self._phase = Progress(self.say).phase("compiling the batch program", cache_hint())
            self._phase.__enter__()
        else:
            self.compile_s = seconds
            self._phase.__exit__(None, None, None)

    def chunk(self, i, hi, n, seconds):
        self.missions += n * self.seeds
        self.t_run += seconds
        rate = self.missions / max(self.t_run, 1e-9)
        self.say(f"  chunk {i + 1}/{self.K}  rows {hi}/{self.N}  {rate:.1f} missions/s  "
                 f"ETA {(self.N - hi) * self.seeds / max(rate, 1e-9):.0f} s")


def run(args) -> int:
    import jax
    import jax.numpy as jnp
    from uvms_jax import health, scenarios
    from ..engine import batch
    from ..columns import SWEEP_UNITS, drift_tolerance, settle_tolerance, write_units
    from ..config.design import check_params
    from ..config.gains import as_tables
    from ..config.describe import describe, print_or_go
    from ..config.job import build
    from ..output import model_info, plant_info, run_info
    from ..store import Store, check_out, process_out
    t_start = time.perf_counter()
    say = (lambda s: None) if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    plant = _check(args)
    check_out(args.out)
    design = parse(args.design)
    from ..config.mission_args import for_design, info
    mf = for_design(design, args.mission)          # parsed and checked before anything compiles
    with Store.open(process_out(args.out), "sweep") as store:
        seeds = seeds_of(design, args, say, mf is not None and mf.noisy)
        dtype = jnp.float64 if args.x64 else jnp.float32
        model = resolve_model(args)
        mission = build(model, mf.scenario(dtype) if mf else design.scenario, design.controller, None,
                        args.duration, dtype, args.current_model, params=args.params, **plant)
        check_params(design.params, mission.spec, mission.model.n_joints, str(args.design))
        N = design.table.shape[0]
        chunk = min(args.chunk or DEFAULT_CHUNK, N)
        store.resolved = {**_resolved(design, model, jnp.dtype(dtype).name, seeds, float(mission.scenario.duration),
                                      scenarios.current_model_of(mission.scenario), plant_info(mission)),
                          **(info(mf) if mf else {})}
        job = describe("sweep", args, model, [mission], design_file=str(args.design), design=store.resolved)
        print_or_go(job, args)
        header = design.columns + batch.stat_columns(design.controller, health.actuator_names(mission.model))
        done = store.table("results.csv", header)
        if done > N:
            raise UsageError(f"{store.path / 'results.csv'}: more rows than the design has; use a new --out")
        manifest = {"job": job.as_dict(), "design_file": str(args.design), "seeds": seeds, "chunk": chunk, **model_info(args, model),
                    "gains": as_tables({mission.controller_name: mission.gains.vehicle, "joints": mission.gains.joints}),
                    "gains_note": "the gains of every set but the swept columns",
                    "settle_tolerance": settle_tolerance(), "drift_tolerance": drift_tolerance(),
                    "devices": jax.device_count(),
                    "resumed_from_row": done, **plant_info(mission), **info(mf), **run_info(args)}
        store.write_manifest(manifest)
        write_units(store.path, {"results.csv": header}, SWEEP_UNITS)
        K = math.ceil((N - done) / chunk)
        say(f"uvms sweep: {N} gain sets x {seeds} seeds of {design.scenario}/{design.controller}, "
            f"chunk {chunk}, {jax.device_count()} device(s)" + (f"; resuming after row {done}" if done else ""))
        progress = _Progress(say, N, seeds, K)
        throttle = float(os.environ.get("UVMS_SWEEP_THROTTLE_S", "0") or 0)   # test hook: slow chunks
        spec = scenarios.DisturbanceSpec(**design.disturbance) if design.disturbance else None
        t0 = time.perf_counter()
        chunks = batch.evaluate(mission, design.table, design.columns, seeds, chunk, spec=spec,
                                seed0=design.seed, start=done, on_compile=progress.compiling)
        for i, (lo, rows) in enumerate(chunks):
            store.append("results.csv", [[r[c] for c in header] for r in rows])
            now = time.perf_counter()
            progress.chunk(i, lo + len(rows), len(rows), now - t0 - (progress.compile_s if i == 0 else 0.0))
            if throttle:
                time.sleep(throttle)
            t0 = time.perf_counter()
        fig, extra = figure(store.path, design), figures_extra(store.path, design)
        manifest.update(timings={"compile_s": progress.compile_s, "run_s": progress.t_run,
                                 "total_s": time.perf_counter() - t_start},
                        figure=fig, figures=[fig] + extra, complete=True)
        store.write_manifest(manifest)
        _print_best(args, store.path / "results.csv", design, N, seeds, progress.t_run, done)
    return 0


def _print_best(args, results, design, N, seeds, t_run, done):
    """The best set and what this run did: a resumed run (`done` rows there before it) says
    how many sets it added and how many of the N the file now holds."""
    if args.quiet:
        return
    best = read_results(results)
    if best["loss_mean"].size and np.isfinite(best["loss_mean"]).any():
        b = int(np.nanargmin(best["loss_mean"]))
        sets = ", ".join(f"{c} = {best[c][b]:.4g}" for c in design.columns)
        print(f"best loss_mean {best['loss_mean'][b]:.4g} at {sets}")
    if done:
        print(f"resumed: {N - done} new sets x {seeds} seeds in {t_run:.1f} s (run time); "
              f"{results.name} now holds {best['loss_mean'].size} of {N} sets -> {results}")
    else:
        print(f"{N} sets x {seeds} seeds in {t_run:.1f} s (run time) -> {results}")

