"""Output directories: manifest.json (command, version, config, versions, device) and JSON helpers."""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from .errors import UsageError


_ARGV: list = []


def set_command(argv) -> None:
    """Record the command's arguments (what `uvms` was given, from the shell or `cli.main(argv)`)."""
    _ARGV[:] = [str(a) for a in (sys.argv[1:] if argv is None else argv)]


def command_line() -> str:
    """'uvms ARGS...' of the running command."""
    return " ".join(["uvms"] + (_ARGV or sys.argv[1:]))


def versions() -> dict:
    out = {"python": platform.python_version()}
    for pkg in ("uvms-jax", "jax", "jaxlib", "numpy", "optax", "pin"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            pass
    return out


def device() -> str:
    import jax
    d = jax.devices()[0]
    return f"{d.platform}:{getattr(d, 'device_kind', '')} x{jax.device_count()}"


def check_out(out) -> Path:
    """--out as a directory path: UsageError when it, or its nearest existing ancestor, is not a directory."""
    path = Path(out)
    for p in (path, *path.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                what = "exists and is a file" if p == path else f"is below {p}, which is a file"
                raise UsageError(f"--out {out}: {what}; --out names a directory (use a new path)")
            break
    return path


def out_dir(args, default: str) -> Path:
    """--out (or `default`) as a created directory; UsageError when it exists as a file."""
    path = check_out(args.out or default)
    path.mkdir(parents=True, exist_ok=True)
    return path


def model_info(args, model) -> dict:
    """What the manifests record of the model: its name and the preset or file it came from."""
    import uvms_jax
    preset = None if args.model else (args.preset or uvms_jax.DEFAULT_PRESET)
    return {"model": model.name, "preset": preset, "model_file": args.model}


def plant_info(mission) -> dict:
    """What every mission command's manifest records of the plant flags: control_dt [s],
    substeps, delay [control periods] and sensors (the parsed spec as plain numbers, or None)."""
    from .config.sensors import as_plain
    scn = mission.scenario
    return {"control_dt": float(scn.dt), "substeps": int(scn.substeps), "delay": int(scn.delay),
            "sensors": as_plain(mission.sensors, float(scn.dt))}


def version() -> str:
    """uvms-jax's version (`uvms --version`; the "version" key of every manifest)."""
    import uvms_jax
    return uvms_jax.__version__


def run_info(args) -> dict:
    """The parts of every manifest after the command: version (uvms-jax's), config (the parsed
    flags), versions (of every package that matters), device and time."""
    return {"version": version(), "config": dict(vars(args)), "versions": versions(), "device": device(),
            "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}


def _clean(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_json(path: Path, data) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(_clean(data), indent=2) + "\n")
    tmp.replace(path)


def write_manifest(path: Path, args, extra=None) -> None:
    data = {"command": command_line(), **run_info(args)}
    if extra:
        data.update(extra)
    write_json(path / "manifest.json", data)
