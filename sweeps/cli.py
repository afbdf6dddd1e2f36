"""`uvms`: the command line of uvms-jax.

    uvms simulate      one closed-loop mission of the paper: J1..J8, trajectory, figures
    uvms table         the paper's Table 1: 4 controllers x S1-S3 beside the paper's values
    uvms sweep         gain sets x seeds from a design: results.csv, manifest.json, heat map
    uvms montecarlo    one gain set under sampled uncertainty, controllers on the same draws
    uvms tune          gradient tuning under the stability condition: gains.toml, history, report
    uvms bench         plant throughput and compile time vs a NumPy + Pinocchio loop
    uvms export-urdf   the model as URDF with hydrodynamic parameters
    uvms cache         the persistent compilation cache: info | clear

Compiled programs are kept on disk (~/.cache/uvms-jax, or $XDG_CACHE_HOME/uvms-jax, or
$JAX_COMPILATION_CACHE_DIR), so a second run of a command skips compilation; --no-cache
or UVMS_NO_CACHE=1 turns that off. Input errors exit with status 2 and one line on standard error, never a traceback.
The input files (model, URDF, gains, sweep design, uncertainty, tune config) are described in
docs/formats.md, with an example each; runnable examples are in docs/examples/.
"""

from __future__ import annotations

import argparse
import sys

EXIT_USAGE = 2
# the integrator defaults, without importing JAX before the host devices are configured
METHODS = ("rk4", "rk2", "euler")
DEFAULT_METHOD = "rk2"
DEFAULT_SUBSTEPS = 1


from .errors import UsageError  # noqa: F401  (re-exported: the commands' one error type)


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of the usage dump."""

    def error(self, message):
        prog = self.prog
        raise UsageError(f"{prog}: {message} (see '{prog} --help')")


def _common(p: argparse.ArgumentParser, model=True):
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


CURRENT_MODELS = ("fossen", "relative")      # = uvms_jax.types.CURRENT_MODELS (no jax import here)


def current_model_flag(p: argparse.ArgumentParser):
    """--current-model, on every mission command."""
    p.add_argument("--current-model", default=None, choices=CURRENT_MODELS,
                   help="how the water current acts: fossen (default: relative velocity in damping and "
                        "Coriolis, plus the added-mass and Froude-Krylov forces of the flow's "
                        "acceleration) | relative (the paper's and Simurv's reading: through the relative "
                        "velocity only)")


def _mission_flags(p: argparse.ArgumentParser, controller_help="proposed (default) | pid | smc | robust"):
    p.add_argument("--scenario", default="S2", help="S1 | S2 | S3 (default S2)")
    p.add_argument("--controller", default="proposed", help=controller_help)
    p.add_argument("--gains", default=None, metavar="FILE",
                   help="gains TOML: tables [proposed] [pid] [smc] [robust] [joints]; "
                        "missing gains keep the paper's values (docs/formats.md#gains)")
    p.add_argument("--duration", type=float, default=None, help="mission length [s] (default: the scenario's 50 s)")
    current_model_flag(p)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="uvms", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    s = sub.add_parser("simulate", help="one closed-loop mission: metrics.json, trajectory.npz, figures",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run one of the paper's scenarios (S1 dynamic positioning, S2 trajectory\n"
                                   "tracking with currents, S3 end-effector tracking with currents) with one\n"
                                   "vehicle controller (+ the joint PID) and write J1..J8 (metrics.json), the\n"
                                   "recorded trajectory and figures like the paper's Figs. 4-7 to --out (default\n"
                                   "runs/simulate-SCENARIO-CONTROLLER). Gains default to the paper's.",
                       epilog="Example (S1, 2 s, the default preset; then with a gains file):\n"
                              "  uvms simulate --scenario S1 --duration 2 --out runs/example-simulate\n"
                              "  uvms simulate --scenario S1 --duration 2 --gains docs/examples/gains.toml "
                              "--out runs/example-gains\n\n"
                              "Input files (model, gains, disturbance spreads): docs/formats.md")
    _common(s)
    _mission_flags(s)
    s.add_argument("--uncertainty", default=None, metavar="FILE",
                   help="disturbance spreads TOML ([uncertainty.NAME] value = x, the disturbance quantities "
                        "of uvms montecarlo, as uvms tune reads them: docs/formats.md#disturbances); without "
                        "it the paper's deterministic disturbances")
    s.add_argument("--seed", type=int, default=None,
                   help="disturbance seed of the --uncertainty draw (default 0; needs --uncertainty): "
                        "jax.random.PRNGKey(seed), as uvms sweep draws its disturbance seed s")

    t = sub.add_parser("table", help="the paper's Table 1: 4 controllers x S1-S3; table1.csv, table1.md",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run every controller on every scenario with the paper's gains (or --gains\n"
                                   "FILE), beside the paper's Table 1, and report for each column whether our\n"
                                   "best controller is the paper's. β, which the paper does not give, is chosen\n"
                                   "by a small sweep on S1 and S2 (--beta-grid). Writes table1.csv and table1.md\n"
                                   "to --out (default runs/table).",
                       epilog="Example (one scenario, two controllers, 2 s missions, β fixed):\n"
                              "  uvms table --scenarios S1 --controllers pid,proposed --duration 2 --beta 0 "
                              "--out runs/example-table\n\n"
                              "Input files (model, gains): docs/formats.md")
    _common(t)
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

    from .bench import add_parser as add_bench          # bench's flags and their defaults live there
    _common(add_bench(sub))

    w = sub.add_parser("sweep", help="gain sets x seeds from a design TOML: results.csv, manifest.json, heat map",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Evaluate every gain set of a design (grid, random or Latin hypercube over\n"
                                   "the controller's gains) on N seeds of the scenario's disturbances in one\n"
                                   "compiled, sharded program, chunk by chunk, into --out DIR (required).\n"
                                   "results.csv is appended and flushed per chunk; rerunning the same command\n"
                                   "resumes.",
                       epilog="Example (4 gain sets x 2 seeds, 2 s missions):\n"
                              "  uvms sweep docs/examples/sweep_small.toml --duration 2 --out runs/example-sweep\n\n"
                              "Design format: docs/formats.md#design")
    w.add_argument("design", metavar="DESIGN.toml",
                   help="sweep design TOML (docs/formats.md#design; an example: docs/examples/sweep_small.toml)")
    _common(w)
    w.add_argument("--chunk", type=int, default=None, help="gain sets per compiled batch (default 256)")
    w.add_argument("--seeds", type=int, default=None, help="seeds per gain set (default: the design's)")
    current_model_flag(w)
    w.add_argument("--duration", type=float, default=None, help="mission length [s] (default: the scenario's 50 s)")
    w.add_argument("--distributed", action="store_true",
                   help="several hosts: call jax.distributed.initialize() first (auto-detected on a "
                        "cluster, or --coordinator/--num-processes/--process-id); run the same "
                        "command on every host, process 0 writes --out")
    w.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="with --distributed")
    w.add_argument("--num-processes", type=int, default=None, help="with --distributed")
    w.add_argument("--process-id", type=int, default=None, help="with --distributed")

    mc = sub.add_parser("montecarlo", help="one gain set under sampled uncertainty: samples.csv, summary.json",
                        formatter_class=argparse.RawDescriptionHelpFormatter,
                        description="Stress the controllers' gains (the paper's, or --gains FILE) under sampled\n"
                                    "model errors (mass, added mass, damping, COM/COB, an end-effector payload)\n"
                                    "and disturbances (current amplitude and phase, Gauss-Markov current, sensor\n"
                                    "noise, initial pose), every controller on the same draws. --uncertainty FILE\n"
                                    "names a distribution per quantity (docs/formats.md#uncertainty); without it\n"
                                    "the default spec listed there. Writes samples.csv, summary.json and\n"
                                    "boxplots.png to --out (default runs/montecarlo).",
                        epilog="Example (8 samples on S1, 2 s missions):\n"
                               "  uvms montecarlo --uncertainty docs/examples/uncertainty.toml --scenario S1 "
                               "--duration 2 --out runs/example-mc\n\n"
                               "Input files (model, gains, uncertainty): docs/formats.md")
    _common(mc)
    _mission_flags(mc, controller_help="synonym of --controllers")
    mc.set_defaults(controller=None)           # --controller / --controllers: see controllers_of
    mc.add_argument("--controllers", default=None,
                    help="comma-separated controllers on the same draws (default proposed; "
                         "--controller is a synonym)")
    mc.add_argument("--uncertainty", default=None, metavar="FILE",
                    help="uncertainty spec TOML (docs/formats.md#uncertainty; default: the spec listed there)")
    mc.add_argument("--samples", type=int, default=None, help="number of samples (default: the spec's, or 64)")
    mc.add_argument("--seed", type=int, default=None, help="seed of the draws (default: the spec's, or 0)")
    mc.add_argument("--chunk", type=int, default=64, help="samples per compiled batch and per flush (default 64)")

    from .tune import add_parser as add_tune
    _common(add_tune(sub))

    e = sub.add_parser("export-urdf", help="write the model as URDF (with hydrodynamic parameters)",
                       conflict_handler="resolve",      # its own --out help below
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Write a URDF of the model that round-trips through `--model FILE.urdf` bit\n"
                                   "for bit (numbers at float64, shortest exact decimals) and loads in rigid-body\n"
                                   "tools (Pinocchio, ROS). Hydrodynamic parameters go in <uvms:...> extension\n"
                                   "elements that other parsers ignore (docs/formats.md#urdf). --out DIR writes\n"
                                   "DIR/<model>.urdf (DIR is created, as for every command); an --out ending in\n"
                                   ".urdf is the file itself.",
                       epilog="Example (a preset as URDF, then a mission on it):\n"
                              "  uvms export-urdf --preset phoenix_smart3s --out runs/urdf\n"
                              "  uvms simulate --model runs/urdf/phoenix_smart3s.urdf --scenario S1 "
                              "--duration 2 --out runs/example-urdf\n\n"
                              "URDF format: docs/formats.md#urdf")
    _common(e)
    e.add_argument("--out", default=None, metavar="DIR|FILE.urdf",
                   help="output directory (created): writes DIR/<model>.urdf; a path ending in .urdf "
                        "is the file to write. A path that exists as the other kind is an error (exit 2)")
    e.add_argument("--no-hydro", action="store_true", help="omit the hydrodynamic extension elements")

    c = sub.add_parser("cache", help="the persistent compilation cache: info | clear",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Compiled programs are kept on disk so that a second run skips compilation.\n"
                                   "Directory: $JAX_COMPILATION_CACHE_DIR if set, else $XDG_CACHE_HOME/uvms-jax\n"
                                   "(default ~/.cache/uvms-jax). 'info' prints the directory, entry count and\n"
                                   "size; 'clear' deletes the entries.",
                       epilog="Example:\n  uvms cache info")
    c.add_argument("action", choices=("info", "clear"), help="info | clear")
    return p


def resolve_model(args):
    """The Model named by --preset / --model (ModelError on bad input)."""
    import uvms_jax
    if args.preset and args.model:
        raise UsageError("give --preset or --model, not both")
    if args.model:
        if args.model.endswith(".urdf"):
            from uvms_jax import urdf
            return urdf.load_urdf(args.model, hydro=args.hydro)
        if args.hydro:
            raise UsageError("--hydro goes with --model FILE.urdf")
        return uvms_jax.load_model_file(args.model)
    return uvms_jax.load_preset(args.preset or uvms_jax.DEFAULT_PRESET)


def main(argv=None) -> int:
    from .devices import configure_host_devices
    configure_host_devices()          # before JAX starts: one host device per core
    parser = build_parser()
    from .output import set_command
    set_command(argv)
    try:
        args = parser.parse_args(argv)
        if args.version:
            import uvms_jax
            print(uvms_jax.__version__)
            return 0
        if args.command is None:
            parser.print_help()
            return 0
        if getattr(args, "distributed", False):
            given = [args.coordinator, args.num_processes, args.process_id]
            if any(g is not None for g in given) and not all(g is not None for g in given):
                raise UsageError("--distributed needs all of --coordinator, --num-processes, --process-id, or none")
            from .devices import initialize_distributed
            initialize_distributed(args.coordinator, args.num_processes, args.process_id)
        if args.command == "cache":
            from .cache import run_command
            return run_command(args)
        from .cache import configure
        configure(getattr(args, "no_cache", False))
        if args.x64:
            import jax
            jax.config.update("jax_enable_x64", True)
        from uvms_jax import ModelError
        try:
            if args.command == "simulate":
                from .simulate import run
            elif args.command == "table":
                from .table import run
            elif args.command == "montecarlo":
                from .montecarlo import run
            elif args.command == "bench":
                from .bench import run
            elif args.command == "sweep":
                from .sweep import run
            elif args.command == "tune":
                from .tune import run
            else:
                from .export import run
            return run(args) or 0
        except ModelError as e:
            raise UsageError(str(e)) from None
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
