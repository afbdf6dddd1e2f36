"""Traced programs kept on disk beside the compilation cache, so that a second run skips tracing.

The persistent compilation cache (`cache.py`) saves XLA's compile, but a run must still trace
and lower a program before it can look the compile up: on the 2-core CPU the S2 gradient step
of `uvms tune` traces and lowers in about 18 s, its loss in 4 s, while loading its compiled
code takes 4 s. So the tuning programs (`tuning_programs.py`) also save the lowered program
itself, `jax.export`'s serialized StableHLO, and a later run that would trace the same program
loads it instead:

    exe = compiled(fn, args, key, compiler_options)   # args: arrays or jax.ShapeDtypeStruct
    out = exe(*args)                                   # the outputs of jit(fn)(*args)

What a trace depends on is the key of its file (`trace-<sha256>-cache` in the compilation
cache's directory, so `uvms cache info` counts it and `uvms cache clear` removes it):

* `key`: the program's kind and the structure it closes over (the controllers by name, the
  gain space, the objective's settings: `tuning_programs.structure`);
* the arguments' tree, their static fields included (the pickled `PyTreeDef`), and every
  leaf's shape, dtype and weak type;
* the source of this project's three packages (every `.py` under `uvms_jax/`, `tuning/` and
  `sweeps/`: an edit is a new key), jax's and jaxlib's versions, x64, the backend and the
  compiler options.

A controller loaded from a user's file or package (a plugin, `Mission.controller_source`
other than "built-in") is outside that source digest, so its programs pass `key=None` and
are traced every time. Either run, the one that saves and the one that loads, compiles
`jit(exported.call)` on the same module, so the compilation cache serves the second; the
program is the jitted function's own, lowered once (`tests/test_trace_cache.py` checks the
outputs agree). A file that cannot be read or written, or a program `jax.export` cannot
serialize (host callbacks), falls back to tracing: never an error.
"""

from __future__ import annotations

import hashlib
import pickle
from pathlib import Path

import numpy as np

PACKAGES = ("uvms_jax", "tuning", "sweeps")
_SOURCE: str | None = None


def source_digest() -> str:
    """sha256 of every .py file of the project's packages (path and content), once per process."""
    global _SOURCE
    if _SOURCE is None:
        root = Path(__file__).resolve().parents[2]
        h = hashlib.sha256()
        for pkg in PACKAGES:
            for p in sorted((root / pkg).rglob("*.py")):
                h.update(str(p.relative_to(root)).encode())
                h.update(p.read_bytes())
        _SOURCE = h.hexdigest()
    return _SOURCE


def directory() -> Path | None:
    """The compilation cache's directory where it is on (`cache.configure`), else None."""
    import jax
    if not jax.config.jax_enable_compilation_cache or not jax.config.jax_compilation_cache_dir:
        return None
    return Path(jax.config.jax_compilation_cache_dir)


def file_key(key, in_tree, leaves, compiler_options) -> str:
    """The hex digest naming a program's file (module notes)."""
    import jax
    import jaxlib
    avals = tuple((tuple(np.shape(x)), str(x.dtype), bool(getattr(x, "weak_type", False))) for x in leaves)
    h = hashlib.sha256()
    for part in (repr(key), repr(avals), repr(sorted((compiler_options or {}).items())), jax.__version__,
                 jaxlib.__version__, str(jax.config.jax_enable_x64), jax.default_backend(), source_digest()):
        h.update(part.encode())
        h.update(b"\0")
    h.update(pickle.dumps(in_tree))
    return h.hexdigest()


class Flat:
    """A compiled executable on an argument tree's leaves, called with the tree."""

    def __init__(self, executable, out_tree):
        self.executable, self.out_tree = executable, out_tree

    def __call__(self, *args):
        import jax
        return jax.tree_util.tree_unflatten(self.out_tree, self.executable(*jax.tree_util.tree_leaves(args)))


def compiled(fn, args, key, compiler_options: dict | None = None):
    """The compiled `jax.jit(fn)` for arguments shaped like `args` (a tuple), from its saved
    trace where one matches, else traced and saved; `key` None: traced, nothing saved. `fn`
    may be jitted already: its wrapped function is traced (`compiler_options` replace its own)."""
    import jax
    fn = getattr(fn, "__wrapped__", fn)          # jit(f) keeps f there; a nested jit takes no options
    folder = directory() if key is not None else None
    if folder is None:
        return jax.jit(fn, compiler_options=compiler_options).lower(*args).compile()
    leaves, in_tree = jax.tree_util.tree_flatten(args)
    path = folder / f"trace-{file_key(key, in_tree, leaves, compiler_options)}-cache"
    loaded = _load(path)
    if loaded is None:
        loaded = _export(fn, in_tree, leaves, path)
        if loaded is None:                                   # not serializable: the plain program
            return jax.jit(fn, compiler_options=compiler_options).lower(*args).compile()
    exported, out_tree = loaded
    executable = jax.jit(exported.call, compiler_options=compiler_options).lower(*leaves).compile()
    return Flat(executable, out_tree)


def _load(path: Path):
    """(Exported, out tree) from a saved file, or None (absent, damaged, foreign)."""
    import jax
    try:
        blob = pickle.loads(path.read_bytes())
        return jax.export.deserialize(bytearray(blob["exported"])), blob["out_tree"]
    except Exception:                                        # noqa: BLE001 - any fault: trace instead
        return None


def _export(fn, in_tree, leaves, path: Path):
    """Trace and lower `fn` on the flat leaves, save it (atomic replace); (Exported, out tree),
    or None where jax.export cannot serialize the program."""
    import jax
    out_trees = []

    def flat(*xs):
        out, tree = jax.tree_util.tree_flatten(fn(*jax.tree_util.tree_unflatten(in_tree, xs)))
        out_trees.append(tree)
        return out
    try:
        exported = jax.export.export(jax.jit(flat))(*leaves)
        blob = pickle.dumps({"exported": bytes(exported.serialize()), "out_tree": out_trees[-1]})
    except Exception:                                        # noqa: BLE001 - callbacks, effects, ...
        return None
    try:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_bytes(blob)
        tmp.replace(path)
    except OSError:
        pass                                                 # a read-only cache: the run goes on
    return exported, out_trees[-1]
