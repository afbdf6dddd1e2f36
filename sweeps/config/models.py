"""The model a command runs: a preset, or a model file (TOML in the preset format, or URDF)."""

from __future__ import annotations

from ..errors import UsageError
from .files import check_inputs, read_toml


def resolve_model(args):
    """The Model named by --preset / --model / --hydro, once every input file of the command line
    has been read (`files.check_inputs`; UsageError on a bad file, ModelError on bad content)."""
    import uvms_jax
    if args.preset and args.model:
        raise UsageError("give --preset or --model, not both")
    if args.hydro and not (args.model or "").endswith(".urdf"):
        raise UsageError("--hydro goes with --model FILE.urdf")
    check_inputs(args)                    # every input file of the command, before anything is built
    if not args.model:
        return uvms_jax.load_preset(args.preset or uvms_jax.DEFAULT_PRESET)
    if args.model.endswith(".urdf"):
        from uvms_jax import urdf
        return urdf.load_urdf(args.model, hydro=args.hydro)
    return uvms_jax.build_model(read_toml(args.model, "model"), source=args.model)
