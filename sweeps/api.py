"""The commands from Python: the public API of the notebooks and the README.

    m = api.mission(scenario="S2", controller="proposed", duration=20)   # a sweeps.engine.mission.Mission
    m = api.mission(scenario="S1", control_dt=0.05, delay=1, sensors="docs/examples/sensors_bluerov2.toml")
    J, diverged, traj = api.run(m)                   # J (8,) numpy; traj: numpy Trajectory (T, ...)
    t = api.table(scenarios="S2", out="runs/t")      # t.out, t.rows (table1.csv as dicts)

`simulate`, `table`, `sweep`, `montecarlo`, `tune` and `identify` run the `uvms` command of the same name
in this process (`sweeps.cli.main`): keyword arguments are its flags with underscores
(`beta_grid=0` is `--beta-grid 0`; True is a bare flag, False and None leave the flag out,
lists and tuples are comma-joined, a dict is `k=v,...`, paths are strings). Each returns
a frozen dataclass with the output directory `out` and the files it wrote, loaded: JSON as
dicts, CSV as lists of row dicts (every column, numbers as int/float, true/false as bool).
Bad input raises `CommandError` (a `sweeps.cli.UsageError`) with the command's one-line
message; nothing is compiled before the input is checked. The compiled programs are shared
with every other call in the process and kept in the persistent cache, as for the CLI.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import dataclasses
import io
import json
import math
import sys
from pathlib import Path
from typing import Any, NamedTuple

from .errors import UsageError

__all__ = ["CommandError", "RunResult", "SimulateResult", "TableResult", "SweepResult", "MonteCarloResult",
           "TuneResult", "IdentifyResult", "argv", "mission", "run", "simulate", "table", "sweep", "montecarlo", "tune",
           "identify"]


class CommandError(UsageError):
    """A command exited non-zero: `str(e)` is its one-line message (standard error's last
    line), `e.argv` the arguments it was given, `e.returncode` its exit status."""

    def __init__(self, message: str, argv=(), returncode: int = 2):
        super().__init__(message)
        self.argv, self.returncode = tuple(argv), returncode


# --- one mission -------------------------------------------------------------------------

def _start(no_cache: bool = False, x64: bool = False):
    """As `uvms` does before its first compile: one host device per core (only effective
    before JAX starts), the persistent compilation cache, float64 on request."""
    from .engine.devices import configure_host_devices
    configure_host_devices()
    import jax
    from .engine.cache import configure
    configure(no_cache)
    if x64:
        jax.config.update("jax_enable_x64", True)


def mission(preset=None, model=None, scenario="S2", controller="proposed", gains=None, duration=None,
            current_model=None, x64=False, hydro=None, no_cache=False, control_dt=None, substeps=None,
            delay=None, sensors=None):
    """The `sweeps.engine.mission.Mission` that `uvms simulate` runs with these flags: the model
    (`preset` name, or `model` a TOML/URDF file path (+ `hydro` for a URDF) or a
    `uvms_jax.Model`), the scenario S1|S2|S3, the controller proposed|pid|smc|robust with
    the paper's gains or those of `gains` (a gains TOML path), `duration` [s],
    `current_model` fossen|relative; `control_dt` [s] (default 0.01), `substeps` (plant
    steps per control period, default 1), `delay` (command delay in control periods,
    default 0), `sensors` (a sensors TOML path, docs/formats.md#sensors, or a
    `uvms_jax.sensors.Sensors`; default ideal sensors) as --control-dt, --substeps, --delay,
    --sensors; float32 (`x64=True`: float64). Builds, compiles nothing."""
    _start(no_cache, x64)
    import jax.numpy as jnp
    import uvms_jax
    from .config.models import resolve_model
    from .config.job import build
    if isinstance(model, uvms_jax.Model):
        if preset is not None:
            raise UsageError("give preset or model, not both")
        resolved = model
    else:
        names = argparse.Namespace(preset=preset, model=None if model is None else str(model),
                                   hydro=None if hydro is None else str(hydro))
        try:
            resolved = resolve_model(names)
        except uvms_jax.ModelError as e:
            raise UsageError(str(e)) from None
    if duration is not None and not (math.isfinite(float(duration)) and float(duration) > 0):
        raise UsageError(f"duration must be a positive number, got {duration}")
    from uvms_jax.sensors import Sensors
    if sensors is not None and not isinstance(sensors, Sensors):
        sensors = str(sensors)
    return build(resolved, scenario, controller, None if gains is None else str(gains), duration,
                 jnp.float64 if x64 else jnp.float32, current_model, control_dt=control_dt, substeps=substeps,
                 delay=delay, sensors=sensors)


class RunResult(NamedTuple):
    """J (8,) numpy J1..J8; diverged; trajectory: the recorded `uvms_jax.Trajectory` as
    numpy arrays, time-major (T, ...) (None with record=False)."""
    J: Any
    diverged: bool
    trajectory: Any


def run(mission, record=True, seed=None, uncertainty=None) -> RunResult:
    """Run one mission (compiled once per controller structure and process, as the
    commands do). Without `uncertainty`, the paper's deterministic disturbances; with it
    (a spreads TOML path as `uvms simulate --uncertainty`, or a
    `uvms_jax.scenarios.DisturbanceSpec`) the draw of `seed` (default 0:
    jax.random.PRNGKey(seed), as `uvms sweep` draws its seed s). A mission with sensors
    (`mission(sensors=...)`) draws its sensor noise from the same seed."""
    import jax
    import numpy as np
    from uvms_jax import scenarios
    from .engine.mission import run as run_mission
    if seed is not None and uncertainty is None and getattr(mission, "sensors", None) is None:
        raise UsageError("seed needs uncertainty (or a mission with sensors): without spreads or sensor noise "
                         "every seed is the same (deterministic) mission")
    spec = uncertainty
    if uncertainty is not None and not isinstance(uncertainty, scenarios.DisturbanceSpec):
        from .config.uncertainty import disturbance_spec
        spec = disturbance_spec(str(uncertainty), "api.run")
    dist = scenarios.draw(mission.scenario, jax.random.PRNGKey(0 if seed is None else int(seed)), spec)
    J, carry, traj = run_mission(mission, record=record, dist=dist)
    traj = jax.tree_util.tree_map(np.asarray, traj) if record else None
    return RunResult(J=np.asarray(J), diverged=bool(carry.diverged), trajectory=traj)


# --- the commands ------------------------------------------------------------------------

def _flag_value(v) -> str:
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, dict):
        return ",".join(f"{k}={_flag_value(x)}" for k, x in v.items())
    if isinstance(v, (list, tuple)):
        return ",".join(_flag_value(x) for x in v)
    return str(v)


def argv(command: str, *positional, **flags) -> list:
    """The `uvms` argument list of `command` with these flags (see the module's docstring):
    argv("table", scenarios=["S1", "S2"], beta_grid=0, quiet=True)
    == ["table", "--scenarios", "S1,S2", "--beta-grid", "0", "--quiet"]; a value that starts
    with "-" goes as "--flag=value"."""
    out = [command] + [_flag_value(p) for p in positional]
    for name, v in flags.items():
        if v is None or v is False:
            continue
        flag = "--" + name.replace("_", "-")
        if v is True:
            out.append(flag)
            continue
        text = _flag_value(v)
        out += [f"{flag}={text}"] if text.startswith("-") else [flag, text]
    return out


class _Tee(io.TextIOBase):
    def __init__(self, stream):
        self.stream, self.buffer_ = stream, io.StringIO()

    def write(self, s):
        self.buffer_.write(s)
        if self.stream is not None:
            self.stream.write(s)
        return len(s)

    def flush(self):
        if self.stream is not None:
            self.stream.flush()


def _default_out(command: str, args):
    """The directory the command writes when --out is not given (as the commands name it)."""
    if command == "simulate":
        from .config.controllers import out_label
        return f"runs/simulate-{args.scenario}-{out_label(args.controller)}"
    if command == "table":
        return "runs/table"
    if command == "montecarlo":
        return "runs/montecarlo"
    if command == "tune":
        from .commands.tune import resolve
        cfg = resolve(args)                       # UsageError: reported by the command itself
        from .config.controllers import out_label
        return f"runs/tune-{'-'.join(cfg['scenarios'])}-{out_label(cfg['controller'])}"
    return None                                   # sweep: --out is required


@contextlib.contextmanager
def _keep_matplotlib_backend():
    """The commands draw their figures on matplotlib's Agg backend; give pyplot back the
    caller's backend and rcParams afterwards (a notebook's inline figures keep showing)."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is None:
        yield
        return
    import matplotlib
    before = plt.get_backend()
    with matplotlib.rc_context():
        try:
            yield
        finally:
            if plt.get_backend() != before:
                ip = sys.modules["IPython"].get_ipython() if "IPython" in sys.modules else None
                if ip is not None and "inline" in before:
                    ip.run_line_magic("matplotlib", "inline")     # also its figure formatters
                else:
                    plt.switch_backend(before)


def _call(command: str, *positional, ok=(0,), **flags):
    """Run `uvms command ...` in process; returns (out Path, argv, exit status). CommandError
    on an exit status not in `ok` (KeyboardInterrupt on 130)."""
    from . import cli
    args_ = argv(command, *positional, **flags)
    if flags.get("out") is None:
        try:
            parsed = cli.build_parser().parse_args(args_)
            default = _default_out(command, parsed)
        except UsageError:
            default = None                        # the command reports it below
        if default is not None:
            args_ += ["--out", default]
    tee = _Tee(sys.stderr)
    with contextlib.redirect_stderr(tee), _keep_matplotlib_backend():
        rc = cli.main(args_)
    if rc == 130:
        raise KeyboardInterrupt
    if rc not in ok:
        lines = [line for line in tee.buffer_.getvalue().splitlines() if line.strip()]
        msg = lines[-1] if lines else f"uvms {command} exited with status {rc}"
        raise CommandError(msg.removeprefix("error: "), args_, rc)
    return Path(cli.build_parser().parse_args(args_).out), tuple(args_), rc


def _value(text):
    if text is None:
        return None
    low = text.strip().lower()
    if low in ("true", "false"):
        return low == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_csv(path) -> list:
    """A CSV file as a list of {column: value} (int, float, bool or str), every column."""
    with open(path, newline="") as f:
        return [{k: _value(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _json(path):
    path = Path(path)
    return json.loads(path.read_text()) if path.exists() else None


def _units(out: Path) -> dict:
    return _json(out / "units.json") or {}


@dataclasses.dataclass(frozen=True)
class SimulateResult:
    """out: the directory; metrics: metrics.json (J1..J8, loss, diverged, ...); units;
    argv. Also in out: trajectory.npz, manifest.json, figures (PNG)."""
    out: Path
    metrics: dict
    units: dict
    argv: tuple


@dataclasses.dataclass(frozen=True)
class TableResult:
    """out; rows: table1.csv (one row per scenario and controller: J1..J8, diverged, ...);
    markdown: table1.md (ours beside the paper's); units; argv."""
    out: Path
    rows: list
    markdown: str
    units: dict
    argv: tuple


@dataclasses.dataclass(frozen=True)
class SweepResult:
    """out; rows: results.csv (one row per gain set: the gains, mean/std/worst of every J,
    loss, margins, ...); manifest: manifest.json; units; argv."""
    out: Path
    rows: list
    manifest: dict
    units: dict
    argv: tuple


@dataclasses.dataclass(frozen=True)
class MonteCarloResult:
    """out; summary: summary.json (failure rate, quantiles of every J and loss, per
    controller under "by_controller"); samples: samples.csv (one row per sample and
    controller: drawn values, J1..J8); units; argv."""
    out: Path
    summary: dict
    samples: list
    units: dict
    argv: tuple


@dataclasses.dataclass(frozen=True)
class TuneResult:
    """out; report: report.json (initial vs tuned gains on held-out seeds, margins, ...);
    gains: the path of gains.toml (pass it as gains= to any command); history:
    history.csv (one row per optimiser step); units; argv."""
    out: Path
    report: dict
    gains: Path
    history: list
    units: dict
    argv: tuple


@dataclasses.dataclass(frozen=True)
class IdentifyResult:
    """out; report: report.json (each parameter's prior, value, standard error and 95 %
    interval, correlations above 0.95, fit % per channel on the training and held-out
    experiments); model: the path of identified.toml (pass it as model= to any command);
    better_than_prior: whether the identified model predicts the held-out experiments better
    than the prior (the command's exit status 0 or 1; None without holdout=); units; argv."""
    out: Path
    report: dict
    model: Path
    better_than_prior: bool | None
    units: dict
    argv: tuple


def simulate(**flags) -> SimulateResult:
    """`uvms simulate` (scenario=, controller=, gains=, duration=, uncertainty=, seed=, control_dt=,
    substeps=, delay=, sensors= (a path), out=, ...)."""
    out, a, _ = _call("simulate", **flags)
    return SimulateResult(out=out, metrics=_json(out / "metrics.json"), units=_units(out), argv=a)


def table(**flags) -> TableResult:
    """`uvms table` (scenarios=, controllers=, gains=, duration=, beta_grid=, beta=, out=, ...)."""
    out, a, _ = _call("table", **flags)
    md = out / "table1.md"
    return TableResult(out=out, rows=read_csv(out / "table1.csv"), markdown=md.read_text() if md.exists() else "",
                       units=_units(out), argv=a)


def sweep(design, **flags) -> SweepResult:
    """`uvms sweep DESIGN.toml` (out= required; seeds=, chunk=, duration=, ...); rerunning
    the same call resumes."""
    out, a, _ = _call("sweep", design, **flags)
    return SweepResult(out=out, rows=read_csv(out / "results.csv"), manifest=_json(out / "manifest.json"),
                       units=_units(out), argv=a)


def montecarlo(**flags) -> MonteCarloResult:
    """`uvms montecarlo` (scenario=, controllers=, gains=, uncertainty=, samples=, seed=, out=, ...)."""
    out, a, _ = _call("montecarlo", **flags)
    return MonteCarloResult(out=out, summary=_json(out / "summary.json"), samples=read_csv(out / "samples.csv"),
                            units=_units(out), argv=a)


def tune(**flags) -> TuneResult:
    """`uvms tune` (scenario=, controller=, seeds=, steps=, lr=, free=, tie=, holdout=, out=, ...)."""
    out, a, _ = _call("tune", **flags)
    hist = out / "history.csv"
    return TuneResult(out=out, report=_json(out / "report.json"), gains=out / "gains.toml",
                      history=read_csv(hist) if hist.exists() else [], units=_units(out), argv=a)


def identify(**flags) -> IdentifyResult:
    """`uvms identify` (logs= a map file or log paths, model= or preset=, free=, fix=, holdout=,
    arm=, dt=, segment=, loss=, starts=, max_iter=, channels=, out= required); a fit no better
    than the prior on holdout= is a result (better_than_prior False), not an error."""
    out, a, rc = _call("identify", ok=(0, 1), **flags)
    return IdentifyResult(out=out, report=_json(out / "report.json"), model=out / "identified.toml",
                          better_than_prior=(rc == 0) if flags.get("holdout") else None, units=_units(out),
                          argv=a)
