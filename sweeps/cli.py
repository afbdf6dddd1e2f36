"""`uvms`: the command line of uvms-jax.

    uvms simulate      one closed-loop mission of the paper: J1..J8, trajectory, figures
    uvms table         the paper's Table 1: 4 controllers x S1-S3 beside the paper's values
    uvms sweep         gain sets x seeds from a design: results.csv, manifest.json, heat map
    uvms montecarlo    one gain set under sampled uncertainty, controllers on the same draws
    uvms tune          gradient tuning under the stability condition: gains.toml, history, report
    uvms bench         plant throughput and compile time vs a NumPy + Pinocchio loop
    uvms identify      the plant's parameters from recorded logs: model file, report, error bars
    uvms export-urdf   the model as URDF with hydrodynamic parameters
    uvms cache         the persistent compilation cache: info | clear

Compiled programs are kept on disk (~/.cache/uvms-jax, or $XDG_CACHE_HOME/uvms-jax, or
$JAX_COMPILATION_CACHE_DIR), so a second run of a command skips compilation; --no-cache
or UVMS_NO_CACHE=1 turns that off. Single missions, the table and tuning compile with XLA's
faster-compiling loop emitters (UVMS_DEFAULT_EMITTERS=1: XLA's defaults).
Input errors exit with status 2 and one line on standard error, never a traceback.
The input files (model, URDF, gains, sweep design, uncertainty, tune config, sensors) are
described in docs/formats.md, with an example each; runnable examples are in docs/examples/.
Every mission command takes the plant flags --control-dt, --substeps, --delay and --sensors
(defaults: the paper's ideal 100 Hz loop).
"""

from __future__ import annotations

import argparse
import json
import sys

from .errors import UsageError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error instead of the usage dump."""

    def error(self, message):
        prog = self.prog
        raise UsageError(f"{prog}: {message} (see '{prog} --help')")


def build_parser() -> argparse.ArgumentParser:
    """`uvms` and one subparser per command of `commands.REGISTRY`."""
    from . import commands
    p = _Parser(prog="uvms", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="store_true", help="print the version and exit")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in commands.REGISTRY:
        commands.module(name).add_parser(sub)
    return p


def main(argv=None) -> int:
    from .engine.devices import configure_host_devices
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
            from .engine.devices import initialize_distributed
            initialize_distributed(args.coordinator, args.num_processes, args.process_id)
        from . import commands
        if args.command == "cache":
            return commands.module("cache").run(args)
        from .engine.cache import configure
        configure(getattr(args, "no_cache", False))
        if args.x64:
            import jax
            jax.config.update("jax_enable_x64", True)
        from uvms_jax import ModelError
        from .config.describe import JobPrinted
        try:
            run = commands.module(args.command).run
            return run(args) or 0
        except ModelError as e:
            raise UsageError(str(e)) from None
        except JobPrinted as e:           # --print-job: every input resolved, nothing compiled
            print(json.dumps(e.job.as_dict(), indent=2, sort_keys=True))
            return 0
    except UsageError as e:
        print(f"error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
