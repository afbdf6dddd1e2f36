"""The flags several commands share: the model, the output directory, the mission, the current
model and the plant flags (control rate, substeps, command delay, sensors)."""

from __future__ import annotations

import argparse

# the one list of each (re-exported for the commands' flags): integrators, current models
from uvms_jax.integrators import DEFAULT_METHOD, DEFAULT_SUBSTEPS, METHODS  # noqa: F401
from uvms_jax.types import CURRENT_MODELS  # noqa: F401


def common(p: argparse.ArgumentParser, model=True):
    """--preset/--model/--hydro (model=True), --x64, --out, --quiet, --no-cache."""
    if model:
        g = p.add_argument_group("model")
        g.add_argument("--preset", default=None,
                       help="built-in model: phoenix_smart3s (default), romeo_maris, bluerov2_heavy_alpha5")
        g.add_argument("--model", default=None, metavar="FILE",
                       help="a model file instead of a preset: TOML in the preset format "
                            "(docs/formats.md#model), or a URDF ending in .urdf (docs/formats.md#urdf)")
        g.add_argument("--hydro", default=None, metavar="FILE",
                       help="TOML side file of hydrodynamic parameters for --model FILE.urdf "
                            "(docs/formats.md#hydro)")
    p.add_argument("--x64", action="store_true", help="run in float64 (validation path; default float32)")
    p.add_argument("--out", default=None, metavar="DIR", help="output directory")
    p.add_argument("--quiet", action="store_true", help="print only errors")
    p.add_argument("--no-cache", action="store_true",
                   help="do not use the persistent compilation cache (also UVMS_NO_CACHE=1)")


def params_flag(p: argparse.ArgumentParser):
    """--params, on simulate, sweep, montecarlo and tune."""
    p.add_argument("--params", default=None, metavar="FILE",
                   help="an ArduPilot parameter file (Mission Planner NAME,VALUE, MAVProxy NAME VALUE or "
                        "QGroundControl's tab-separated dump; ArduSub 4.5 or 4.7 names) seeding the ardusub "
                        "controller's gains: the vehicle's own parameters, its Sub defaults where the file is "
                        "silent; names the controller does not use are ignored (docs/formats.md#params)")


def print_job_flag(p: argparse.ArgumentParser):
    """--print-job, on every mission command (simulate, table, sweep, montecarlo, tune)."""
    p.add_argument("--print-job", action="store_true",
                   help="resolve every input (model, mission, controller, gains, plant, sensors, the command's "
                        "own files), print the job description as JSON and exit without compiling or writing; "
                        "a run's manifest.json records the same description under \"job\"")


def current_model_flag(p: argparse.ArgumentParser):
    """--current-model, on every mission command."""
    p.add_argument("--current-model", default=None, choices=CURRENT_MODELS,
                   help="how the water current acts: fossen (default: relative velocity in damping and "
                        "Coriolis, plus the added-mass and Froude-Krylov forces of the flow's "
                        "acceleration) | relative (the paper's and Simurv's reading: through the relative "
                        "velocity only)")


def mission_file_flag(p: argparse.ArgumentParser):
    """--mission, on every mission command (the table excepted: it is the paper's S1-S3)."""
    p.add_argument("--mission", default=None, metavar="MISSION",
                   help="a mission file (TOML) instead of --scenario: waypoints (times or speeds, holds, "
                        "heading, linear | cubic | min_jerk) or a CSV reference, tip waypoints, joint "
                        "references, currents (constant, sinusoid, Gauss-Markov following --seed), initial "
                        "state, NED or ENU (docs/missions.md; S1-S3 and examples: docs/examples/missions/)")


CONTROLLER_HELP = ("proposed (default) | pid | smc | robust, or your own: FILE.py:ATTR, package.module:ATTR "
                   "or an installed entry point (docs/controllers.md; check it with uvms check-controller)")


def mission_flags(p: argparse.ArgumentParser, controller_help=CONTROLLER_HELP):
    """--scenario, --mission, --controller, --gains, --duration, --current-model."""
    from ..config.mission_args import DefaultScenario
    p.add_argument("--scenario", default=DefaultScenario("S2"), help="S1 | S2 | S3 (default S2)")
    mission_file_flag(p)
    p.add_argument("--controller", default="proposed", help=controller_help)
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="gains TOML: tables [proposed] [pid] [smc] [robust] [joints]; "
                        "missing gains keep the paper's values (docs/formats.md#gains)")
    p.add_argument("--duration", type=float, default=None, help="mission length [s] (default: the scenario's 50 s)")
    current_model_flag(p)


def distributed_flags(p: argparse.ArgumentParser):
    """--distributed and its --coordinator/--num-processes/--process-id (sweep, montecarlo)."""
    p.add_argument("--distributed", action="store_true",
                   help="several hosts: call jax.distributed.initialize() first (auto-detected on a "
                        "cluster, or --coordinator/--num-processes/--process-id); run the same "
                        "command on every host, process 0 writes --out")
    p.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="with --distributed")
    p.add_argument("--num-processes", type=int, default=None, help="with --distributed")
    p.add_argument("--process-id", type=int, default=None, help="with --distributed")


def plant_flags(p: argparse.ArgumentParser):
    """--control-dt, --substeps, --delay, --sensors: the control rate, the plant's time step,
    the command delay and the sensor models, on every mission command."""
    g = p.add_argument_group("control rate, delay and sensors (defaults: the paper's ideal 100 Hz loop)")
    g.add_argument("--control-dt", type=float, default=None, metavar="S",
                   help="controller period [s] (default 0.01 s = 100 Hz): the controller runs and its "
                        "command is held (zero-order hold) once per period; the mission has "
                        "round(duration / S) periods and every recorded array one row per period")
    g.add_argument("--substeps", type=int, default=None, metavar="N",
                   help="plant integration steps per control period (default 1): the plant steps at "
                        "S / N; more substeps resolve fast actuator and body dynamics under a slow "
                        "controller")
    g.add_argument("--delay", type=int, default=None, metavar="K",
                   help="command delay in whole control periods (default 0): the command computed "
                        "from the measurement at t_k acts over period k + K (computation and "
                        "communication latency of K x S seconds)")
    g.add_argument("--sensors", default=None, metavar="FILE.toml",
                   help="sensor models TOML: [sensors.position|attitude|velocity|rate|joints] with "
                        "noise (σ per sample), bias (σ per run), period (s, sample and hold) and delay "
                        "(s); noise follows the run's seed (docs/formats.md#sensors; an example: "
                        "docs/examples/sensors_bluerov2.toml). Default: ideal sensors")


def check_plant(control_dt=None, substeps=None, delay=None, duration=None) -> dict:
    """The scenario overrides of the plant flags (`config.job.plant_settings`): a
    UsageError naming the flag before anything is compiled."""
    from ..config.job import plant_settings
    return plant_settings(control_dt, substeps, delay, duration)


def plant_args(args) -> dict:
    """The build() keywords of the plant flags of `args` (checked)."""
    check_plant(args.control_dt, args.substeps, args.delay, getattr(args, "duration", None))
    if args.sensors is not None:
        from ..config.sensors import read_tables
        read_tables(args.sensors)           # a missing or malformed file fails here, before the model
    return {"control_dt": args.control_dt, "substeps": args.substeps, "delay": args.delay,
            "sensors": args.sensors}
