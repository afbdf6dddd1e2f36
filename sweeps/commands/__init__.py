"""The `uvms` commands: one module each, with `add_parser(sub)` (its flags) and `run(args)`.

A command parses its flags into a job, calls the engine (`sweeps.engine`) and writes its
files through `sweeps.store` / `sweeps.output`; it holds no maths of its own.
"""

from __future__ import annotations

import importlib

# command name -> module, in the order `uvms --help` lists them
REGISTRY = {
    "simulate": "simulate",
    "table": "table",
    "bench": "bench",
    "sweep": "sweep",
    "montecarlo": "montecarlo",
    "tune": "tune",
    "check-controller": "check_controller",
    "identify": "identify",
    "export-urdf": "export",
    "cache": "cache",
}


def module(name: str):
    """The module of command `name` (a key of REGISTRY)."""
    return importlib.import_module(f"{__name__}.{REGISTRY[name]}")
