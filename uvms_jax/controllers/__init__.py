"""Controllers as `(init, step)` pairs; see `base`.

Vehicle controllers (τ_v (6,)): `proposed` (adaptive law + disturbance observer), `pid`,
`smc`, `robust`; arm: `joint_pid` (τ_q (n,)); `combine(vehicle, joints)` runs both; `switch.make([...])` holds several, one
chosen per mission by an integer leaf (one program for missions of different controllers).
Each module has `Gains`, `SPEC` (its gain specification, `spec`), `paper_gains()` and
`make(...)`, which returns a `Controller` carrying the spec.

`REGISTRY` is the one registry of controllers, the paper's and the joint PID: every entry is
what a user's file provides too (a `Controller`, or a factory `make(facts) -> Controller`),
and the commands resolve built-ins and user controllers through the same path
(`instantiate`).
"""

from .base import KINDS, Controller, Facts, Measurement, Nominal, Reference
from . import ardusub, common, joint_pid, pid, proposed, robust, smc, spec, switch, thrusters
from .spec import Gain, GainSpec
from .common import Combined, combine, nominal_from_model, pose_error, restoring_params, restoring_regressor

# the one registry of vehicle controllers, in the order of the paper's Table 1 (the order of
# the members of a `switch` over all of them, and of the commands' rows)
VEHICLE = {"pid": pid, "smc": smc, "robust": robust, "proposed": proposed}
NAMES = tuple(VEHICLE)

# every built-in as a user's file would provide it; "joints" is the arm's controller
REGISTRY = {**{name: module.make() for name, module in VEHICLE.items()}, "joints": joint_pid.make(), "ardusub": ardusub.make}


def instantiate(entry, facts: Facts) -> Controller:
    """The Controller of a registry entry or a user's attribute: a `Controller` itself, or
    a factory called with the plant's static `facts`. TypeError if it is neither."""
    if isinstance(entry, Controller):
        return entry
    if callable(entry):
        out = entry(facts)
        if not isinstance(out, Controller):
            raise TypeError(f"the factory returned {type(out).__name__}, not a uvms_jax.controllers.Controller")
        return out
    raise TypeError(f"expected a uvms_jax.controllers.Controller or a factory make(facts), got {type(entry).__name__}")
