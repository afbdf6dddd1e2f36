"""The persistent compilation cache of the `uvms` commands (on by default).

Compiling a mission is what a user waits for (tens of seconds on a 2-core CPU); running it
afterwards takes about a second. JAX can keep every compiled program on disk, keyed by
the program's text, the compile options and the jax/jaxlib versions, so a second run of
the same command loads its programs instead of compiling them.

Where (first that applies):

    UVMS_NO_CACHE=1 or --no-cache      no cache
    JAX_COMPILATION_CACHE_DIR           that directory (JAX's own variable wins)
    $XDG_CACHE_HOME/uvms-jax            (default ~/.cache/uvms-jax)

Every program is cached, however small or fast to compile (JAX's minimum size and time
thresholds are set to zero). A damaged, foreign or half-written entry is never fatal:
JAX reports it as a warning and compiles (`jax_raise_persistent_cache_errors` stays
False); so is a directory that cannot be written. A cached executable is the same
binary as a freshly compiled one, so results are bit-identical with or without it.

`uvms cache info` shows the directory, entry count and size; `uvms cache clear` empties it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ENV_OFF = "UVMS_NO_CACHE"
ENV_JAX = "JAX_COMPILATION_CACHE_DIR"
SUBDIR = "uvms-jax"
_FALSE = ("", "0", "false", "no", "off")


def directory(no_cache: bool = False) -> Path | None:
    """The cache directory the settings above name, or None when the cache is off."""
    if no_cache or os.environ.get(ENV_OFF, "").strip().lower() not in _FALSE:
        return None
    if os.environ.get(ENV_JAX):
        return Path(os.environ[ENV_JAX]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / SUBDIR


def configure(no_cache: bool = False) -> Path | None:
    """Switch JAX's persistent cache on at `directory(no_cache)` (before the first compile).

    Returns the directory in use, or None (cache off, or the directory cannot be created:
    then one warning line and the run goes on without it). Within one process the first
    directory stays in use (JAX opens its cache once)."""
    import jax
    path = directory(no_cache)
    if path is None:
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"warning: compilation cache off: cannot create {path} ({e.strerror})", file=sys.stderr)
        jax.config.update("jax_enable_compilation_cache", False)
        return None
    current = jax.config.jax_compilation_cache_dir
    if current and Path(current) != path:
        return Path(current)          # already opened elsewhere in this process: keep it
    jax.config.update("jax_enable_compilation_cache", True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)   # cache every entry ...
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)  # ... however fast
    jax.config.update("jax_raise_persistent_cache_errors", False)        # faults: warn, compile
    return path


def entries(path: Path) -> list[Path]:
    """The cached executables under `path` (JAX names them <key>-cache)."""
    if not path.is_dir():
        return []
    return sorted(p for p in path.iterdir() if p.is_file() and p.name.endswith("-cache"))


def info(path: Path | None) -> dict:
    """{"directory", "enabled", "entries", "bytes"} of the cache at `path`."""
    if path is None:
        return {"directory": None, "enabled": False, "entries": 0, "bytes": 0}
    es = entries(path)
    return {"directory": str(path), "enabled": True, "entries": len(es),
            "bytes": sum(p.stat().st_size for p in es)}


def clear(path: Path) -> int:
    """Delete every cache file under `path` (entries and their access times); returns the
    number of entries removed. Files that are not JAX's are left alone."""
    n = 0
    if not path.is_dir():
        return 0
    for p in path.iterdir():
        if p.is_file() and (p.name.endswith("-cache") or p.name.endswith("-atime")):
            p.unlink(missing_ok=True)
            n += p.name.endswith("-cache")
    return n
