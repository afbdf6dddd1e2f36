"""`uvms export-urdf`: the model as a URDF file.

--out rule: a path ending in ``.urdf`` (no trailing slash) is the file to write; any other
path is a directory, created if needed, that receives ``<model name>.urdf``, as every
command's --out is a directory. A path that exists as the wrong kind (a file where a
directory is needed, or a directory named like the file) is a UsageError (exit 2) before
any work. The model is resolved at float64 (scoped, JAX's default dtype is left alone),
so the file carries its numbers exactly."""

from __future__ import annotations

import argparse
import os
import re
from pathlib import Path

from ..config.models import resolve_model
from ..errors import UsageError
from .flags import common


def add_parser(sub):
    """The `uvms export-urdf` subcommand and its flags."""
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
    common(e)
    e.add_argument("--out", default=None, metavar="DIR|FILE.urdf",
                   help="output directory (created): writes DIR/<model>.urdf; a path ending in .urdf "
                        "is the file to write. A path that exists as the other kind is an error (exit 2)")
    e.add_argument("--no-hydro", action="store_true", help="omit the hydrodynamic extension elements")
    return e


def out_target(out: str) -> tuple[Path, str | None]:
    """(directory, file name, or None for '<model>.urdf') of --out; UsageError when a
    path exists as the wrong kind."""
    as_file = out.lower().endswith(".urdf") and not out.endswith(("/", os.sep))
    path = Path(out)
    if as_file and path.is_dir():
        raise UsageError(f"--out {out}: is a directory (a path ending in .urdf names the file to write)")
    directory = path.parent if as_file else path
    for p in (directory, *directory.parents):      # the nearest existing ancestor must be a directory
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                raise UsageError(f"--out {out}: {p} exists and is not a directory "
                                 "(--out is a directory, or a file name ending in .urdf)")
            break
    return directory, (path.name if as_file else None)


def run(args) -> int:
    if not args.out:
        raise UsageError("export-urdf needs --out DIR (writes DIR/<model>.urdf) or --out FILE.urdf")
    directory, name = out_target(args.out)
    import jax
    from uvms_jax import urdf_export
    with jax.enable_x64(True):          # float64 leaves for this model only (the default is float32)
        model = resolve_model(args)
    out = directory / (name or re.sub(r"[^\w.-]", "_", model.name or "model") + ".urdf")
    if out.is_dir():
        raise UsageError(f"--out {args.out}: {out} is a directory")
    directory.mkdir(parents=True, exist_ok=True)
    urdf_export.export_urdf(model, out, hydro=not args.no_hydro)
    if not args.quiet:
        print(f"wrote {out} ({model.name}, {model.n_joints} joints)")
    return 0
