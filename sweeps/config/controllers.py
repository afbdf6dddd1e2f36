"""--controller REF -> a registry entry: a built-in name, a user's file or module, or an
installed package's entry point (docs/controllers.md).

    --controller proposed                                    a built-in (uvms_jax.controllers.REGISTRY)
    --controller docs/examples/controllers/cascade_pid.py:controller   a Python file and an attribute
    --controller mypkg.control:cascade                       an importable module and an attribute
    --controller cascade                                     an entry point of the group
                                                             `uvms_jax.controllers` (installed packages)

The attribute is what a built-in entry is: a `uvms_jax.controllers.Controller`, or a factory
`make(facts) -> Controller`. `resolve` imports it (once per process and reference) and says
in one line what is wrong: a missing file, an import error (its type, message and line), a
missing attribute, an attribute of the wrong type. Nothing is traced or compiled here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

from ..errors import UsageError

GROUP = "uvms_jax.controllers"          # the entry-point group of installed controllers
_LOADED: dict = {}


@dataclasses.dataclass(frozen=True)
class Entry:
    """A resolved --controller: `ref` as given, `name` (its table in gains files and its label
    in outputs), `entry` (a Controller or a factory), `source` (where it came from)."""
    ref: str
    name: str
    entry: Any
    source: str

    @property
    def builtin(self) -> bool:
        return self.source == "built-in"


def builtin_names() -> tuple:
    """The built-in vehicle controllers, in Table 1's order."""
    from uvms_jax.controllers import NAMES
    return NAMES


def _where_in(e: BaseException, path: str) -> str:
    """' (line N)' of the innermost frame of traceback e in file `path`, if any."""
    tb, line = e.__traceback__, None
    while tb is not None:
        if Path(tb.tb_frame.f_code.co_filename).resolve() == Path(path).resolve():
            line = tb.tb_lineno
        tb = tb.tb_next
    lineno = getattr(e, "lineno", None) if isinstance(e, SyntaxError) else line
    return f" (line {lineno})" if lineno else ""


def _import_file(path: Path):
    """The module of a Python file, imported under a private name (cached per resolved path)."""
    key = str(path.resolve())
    if key in _LOADED:
        return _LOADED[key]
    if not path.is_file():
        raise UsageError(f"--controller {path}: no such file" if not path.exists()
                         else f"--controller {path}: not a file (give FILE.py:ATTRIBUTE)")
    name = "uvms_user_" + path.stem + "_" + hashlib.sha1(key.encode()).hexdigest()[:8]
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as e:
        del sys.modules[name]
        raise UsageError(f"--controller {path}: importing it failed{_where_in(e, str(path))}: "
                         f"{type(e).__name__}: {e}") from None
    _LOADED[key] = module
    return module


def _import_module(name: str, ref: str):
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as e:
        if e.name and name.startswith(e.name):
            raise UsageError(f"--controller {ref}: no module named {e.name!r} (a file needs the .py suffix)") from None
        raise UsageError(f"--controller {ref}: importing {name} failed: {type(e).__name__}: {e}") from None
    except Exception as e:
        raise UsageError(f"--controller {ref}: importing {name} failed: {type(e).__name__}: {e}") from None


def _entry_point(name: str):
    """The loaded entry point `name` of GROUP, or None."""
    for ep in metadata.entry_points(group=GROUP):
        if ep.name == name:
            try:
                return ep.load(), f"entry point {ep.value}"
            except Exception as e:
                raise UsageError(f"--controller {name}: loading entry point {ep.value} failed: "
                                 f"{type(e).__name__}: {e}") from None
    return None


def installed_names() -> tuple:
    """The controllers installed packages provide (entry points of GROUP)."""
    return tuple(sorted(ep.name for ep in metadata.entry_points(group=GROUP)))


def _check_entry(obj, ref: str, what: str):
    from uvms_jax.controllers import Controller
    if isinstance(obj, Controller) or (callable(obj) and not isinstance(obj, type)):
        return obj
    raise UsageError(f"--controller {ref}: {what} is a {type(obj).__name__}, not a uvms_jax.controllers.Controller "
                     "or a factory make(facts) -> Controller (docs/controllers.md)")


def _name_of(obj, fallback: str) -> str:
    from uvms_jax.controllers import Controller
    name = obj.name if isinstance(obj, Controller) and obj.name else fallback
    return name


def resolve(ref: str) -> Entry:
    """The registry entry that --controller REF names (module notes); UsageError in one line."""
    from uvms_jax.controllers import REGISTRY
    if not isinstance(ref, str) or not ref.strip():
        raise UsageError("--controller: give a name, FILE.py:ATTRIBUTE or package.module:ATTRIBUTE")
    ref = ref.strip()
    if ref in REGISTRY and ref != "joints":
        return Entry(ref, ref, REGISTRY[ref], "built-in")
    if ":" in ref:
        target, _, attr = ref.rpartition(":")
        if not attr.isidentifier():
            raise UsageError(f"--controller {ref}: {attr!r} is not an attribute name (FILE.py:ATTRIBUTE)")
        if target.endswith(".py") or "/" in target or "\\" in target:
            module, source = _import_file(Path(target)), str(Path(target))
        else:
            module, source = _import_module(target, ref), target
        if not hasattr(module, attr):
            public = [k for k, v in vars(module).items() if not k.startswith("_") and _is_controller(v)]
            hint = f" (it has {', '.join(public)})" if public else ""
            raise UsageError(f"--controller {ref}: {source} has no attribute {attr!r}{hint}")
        obj = _check_entry(getattr(module, attr), ref, f"{source}:{attr}")
        return Entry(ref, _name_of(obj, attr), obj, f"{source}:{attr}")
    found = _entry_point(ref)
    if found is not None:
        obj = _check_entry(found[0], ref, found[1])
        return Entry(ref, _name_of(obj, ref), obj, found[1])
    known = list(builtin_names()) + list(installed_names())
    raise UsageError(f"unknown controller {ref!r} (choose from {', '.join(known)}, or give "
                     "FILE.py:ATTRIBUTE or package.module:ATTRIBUTE)")


def _is_controller(v) -> bool:
    from uvms_jax.controllers import Controller
    return isinstance(v, Controller)


def facts_of(model, dt: float):
    """The static `Facts` of a model and control period."""
    import numpy as np
    from uvms_jax.controllers import Facts
    T = np.asarray(model.actuators.allocation, float)
    return Facts(n_joints=int(model.n_joints), n_thrusters=int(T.shape[-1]),
                 allocation=tuple(tuple(float(x) for x in row) for row in T), dt=float(dt))


def instantiate(entry: Entry, facts):
    """The entry's Controller for the plant's facts, its gain spec checked; UsageError
    naming the reference on a factory that fails or returns something else, a missing spec,
    a kind other than vehicle/whole/thrusters (thrusters on a model without them), or a bad
    gain entry."""
    from uvms_jax import controllers as C
    try:
        ctrl = C.instantiate(entry.entry, facts)
    except TypeError as e:
        raise UsageError(f"--controller {entry.ref}: {e}") from None
    except Exception as e:
        raise UsageError(f"--controller {entry.ref}: its factory failed: {type(e).__name__}: {e}") from None
    if ctrl.spec is None:
        raise UsageError(f"--controller {entry.ref}: the Controller has no gain spec (Controller(init, step, "
                         "spec=GainSpec(...)); docs/controllers.md)")
    if ctrl.kind not in ("vehicle", "whole", "thrusters"):
        raise UsageError(f"--controller {entry.ref}: kind must be 'vehicle' (τ_v (6,)), 'whole' (τ (6 + n,)) or "
                         f"'thrusters' (f (m,)), got {ctrl.kind!r}")
    if ctrl.kind == "thrusters" and facts.n_thrusters == 0:
        raise UsageError(f"--controller {entry.ref}: a 'thrusters' controller needs a model with thrusters "
                         "([actuators] allocation; e.g. --preset bluerov2_heavy_alpha5)")
    try:
        ctrl.spec.check(facts.n_joints)
    except ValueError as e:
        raise UsageError(f"--controller {entry.ref}: spec: {e}") from None
    return ctrl


def out_label(ref: str) -> str:
    """A --controller reference as a directory-name part: a built-in's name, 'stem-attr' of
    FILE.py:ATTR or module:ATTR, an entry point's name."""
    import re
    target, _, attr = str(ref).rpartition(":")
    text = f"{Path(target).stem if target.endswith('.py') else target.rsplit('.', 1)[-1]}-{attr}" if target else str(ref)
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def spec_of(ref: str, n_joints: int = 6):
    """The GainSpec of the vehicle controller that --controller REF names (a factory is
    called with `n_joints` and no thrusters: enough to name its gains)."""
    from uvms_jax.controllers import Facts
    return instantiate(resolve(ref), Facts(n_joints=int(n_joints))).spec
