"""Controllers as `(init, step)` pairs; see `base`.

Vehicle controllers (τ_v (6,)): `proposed` (adaptive law + disturbance observer), `pid`,
`smc`, `robust`; arm: `joint_pid` (τ_q (n,)); `combine(vehicle, joints)` runs both; `switch.make([...])` holds several, one
chosen per mission by an integer leaf (one program for missions of different controllers).
Each module has `Gains`, `paper_gains()` and `make(...)`.
"""

from .base import Controller, Measurement, Nominal, Reference
from . import common, joint_pid, pid, proposed, robust, smc, switch
from .common import Combined, combine, nominal_from_model, pose_error, restoring_params, restoring_regressor

# the one registry of vehicle controllers, in the order of the paper's Table 1 (the order of
# the members of a `switch` over all of them, and of the commands' rows)
VEHICLE = {"pid": pid, "smc": smc, "robust": robust, "proposed": proposed}
NAMES = tuple(VEHICLE)
