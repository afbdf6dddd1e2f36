"""Output directories: manifest.json (command, config, versions, device) and JSON helpers."""

from __future__ import annotations

import json
import math
import platform
import sys
import time
from importlib import metadata
from pathlib import Path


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


def out_dir(args, default: str) -> Path:
    path = Path(args.out or default)
    path.mkdir(parents=True, exist_ok=True)
    return path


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
    cfg = {k: v for k, v in vars(args).items()}
    data = {"command": " ".join(["uvms"] + sys.argv[1:]), "config": cfg, "versions": versions(),
            "device": device(), "time": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    if extra:
        data.update(extra)
    write_json(path / "manifest.json", data)
