"""`uvms check-controller REF`: load a controller and check its contract without compiling.

Resolves --controller's reference (a built-in, FILE.py:ATTR, module:ATTR or an entry point),
checks its gain spec (names, shapes, finite defaults within bounds) and traces init and
step abstractly (`jax.eval_shape`) on the chosen model and scenario: τ's shape, a state that
keeps its tree, shapes and dtypes. Prints the gain table and the state; exit 2 with one
line on the first violation.
"""

from __future__ import annotations

import argparse

from ..config.models import resolve_model
from .flags import common


def add_parser(sub):
    """The `uvms check-controller` subcommand and its flags."""
    c = sub.add_parser("check-controller", help="load a controller and check its contract (nothing compiled)",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Load a controller as every mission command would (--controller REF) and\n"
                                   "check it before anything is compiled: its gain spec, and init/step traced\n"
                                   "abstractly on the model's first period. The protocol: docs/controllers.md.",
                       epilog="Examples:\n"
                              "  uvms check-controller docs/examples/controllers/cascade_pid.py:controller\n"
                              "  uvms check-controller proposed --model tests/models/phoenix_2link.toml")
    c.add_argument("controller", metavar="REF",
                   help="a built-in (proposed | pid | smc | robust), FILE.py:ATTR, package.module:ATTR, "
                        "or an installed entry point (group uvms_jax.controllers)")
    c.add_argument("--scenario", default="S1", help="the scenario whose first period is traced (default S1)")
    c.add_argument("--gains", default=None, metavar="FILE", help="a gains TOML to check as well (docs/formats.md#gains)")
    common(c)
    return c


def _shape(g, n):
    k = g.length(n)
    return "()" if k is None else f"({k},)"


def run(args) -> int:
    import jax
    import jax.numpy as jnp
    from ..config.job import build
    model = resolve_model(args)
    dtype = jnp.float64 if args.x64 else jnp.float32
    m = build(model, args.scenario, args.controller, args.gains, 1.0, dtype)   # checks spec and contract
    if args.quiet:
        return 0
    n = m.model.n_joints
    print(f"{args.controller}: {m.controller_name} ({m.controller_source}), contract holds on "
          f"{m.model.name} ({n} joints), {args.scenario}")
    w = max([len(g.name) for g in m.spec.gains] + [4]) + 2                 # the names' column
    print(f"  {'gain':<{w}}{'shape':<7}{'default':<28}{'bounds':<18}{'scale':<8}{'tuned':<7}unit: doc")
    for g in m.spec.gains:
        d = g.default_values(n)
        text = f"{float(d):g}" if d.ndim == 0 else ("[" + ", ".join(f"{x:g}" for x in d) + "]")
        print(f"  {g.name:<{w}}{_shape(g, n):<7}{text[:27]:<28}{f'[{g.lower:g}, {g.upper:g}]':<18}"
              f"{g.scale:<8}{str(g.tuned).lower():<7}{g.unit}: {g.doc}")
    from ..config.job import check_contract
    _, state = check_contract(m.vehicle, args.controller, m.model, m.scenario, m.q0, m.nominal,
                              m.gains.vehicle, dtype)
    leaves = jax.tree_util.tree_flatten_with_path(state)[0]
    print("  state: " + (", ".join(f"{jax.tree_util.keystr(k)} {tuple(v.shape)}" for k, v in leaves) or "(none)"))
    return 0
