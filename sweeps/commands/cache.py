"""`uvms cache info|clear`: the persistent compilation cache (`sweeps.engine.cache`)."""

from __future__ import annotations

import argparse

from ..engine.cache import ENV_OFF, clear, directory, info


def add_parser(sub):
    """The `uvms cache` subcommand and its flags."""
    c = sub.add_parser("cache", help="the persistent compilation cache: info | clear",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Compiled programs are kept on disk so that a second run skips compilation.\n"
                                   "Directory: $JAX_COMPILATION_CACHE_DIR if set, else $XDG_CACHE_HOME/uvms-jax\n"
                                   "(default ~/.cache/uvms-jax). 'info' prints the directory, entry count and\n"
                                   "size; 'clear' deletes the entries.",
                       epilog="Example:\n  uvms cache info")
    c.add_argument("action", choices=("info", "clear"), help="info | clear")
    return c


def run(args) -> int:
    """`uvms cache info|clear`."""
    path = directory()
    if args.action == "info":
        d = info(path)
        if path is None:
            print(f"compilation cache: off ({ENV_OFF} is set)")
        else:
            print(f"compilation cache: {d['directory']}\n  {d['entries']} entries, "
                  f"{d['bytes'] / 1e6:.1f} MB")
        return 0
    if path is None:
        print(f"compilation cache: off ({ENV_OFF} is set); nothing to clear")
        return 0
    print(f"removed {clear(path)} entries from {path}")
    return 0
