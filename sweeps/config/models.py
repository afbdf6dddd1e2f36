"""The model a command runs: a preset, or a model file (TOML in the preset format, or URDF)."""

from __future__ import annotations

from ..errors import UsageError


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
