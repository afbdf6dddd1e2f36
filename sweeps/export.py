"""`uvms export-urdf`: the model as a URDF file."""

from __future__ import annotations

from pathlib import Path

from .cli import UsageError, resolve_model


def run(args) -> int:
    if not args.out:
        raise UsageError("export-urdf needs --out FILE.urdf")
    from uvms_jax import urdf
    model = resolve_model(args)
    out = Path(args.out)
    if out.is_dir():
        out = out / f"{model.name or 'model'}.urdf"
    out.parent.mkdir(parents=True, exist_ok=True)
    urdf.export_urdf(model, out, hydro=not args.no_hydro)
    if not args.quiet:
        print(f"wrote {out} ({model.name}, {model.n_joints} joints)")
    return 0
