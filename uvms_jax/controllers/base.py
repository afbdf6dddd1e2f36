"""The controller interface: `(init, step)` pairs with gains as a pytree argument.

    ctrl_state = init(gains, nominal, meas, ref)
    tau, ctrl_state = step(gains, ctrl_state, nominal, meas, ref, dt)

* `gains` is a pytree of arrays (a frozen dataclass per controller): an argument, never
  captured in a closure, so one compiled program serves every gain value and gains can
  be vmapped, swept and differentiated.
* `nominal` is what the controller believes about the plant (`Nominal`): never the
  true disturbance.
* `meas` is what a real controller sees (`Measurement`): the measured state and the
  generalised force that was actually applied over the last period (after the
  actuator limits) — observers use the applied force.
* `ref` is the reference (`Reference`) at the current time.

All arrays follow the leading-component layout of `uvms_jax.spatial` (trailing axes
are batch).

A `Controller` carries, beside its two functions, its gain specification (`spec`:
names, shapes, defaults, bounds, units, scales: `uvms_jax.controllers.spec`) and its
`kind`, which says what `step` returns:

* "vehicle": the body wrench τ_v (6,) [N, N m], FRD body axes X Y Z K M N; the commands
  run it beside a joint controller (`common.combine`, the joint PID by default);
* "joints": the joint torques τ_q (n,) [N m];
* "whole": τ = [τ_v; τ_q] (6 + n,), vehicle and arm together;
* "thrusters": the thrusts f (m,) [N] of the model's m thrusters, in its allocation order;
  the commands turn them into the body wrench τ_v = T f (`thrusters.as_wrench`) and run it
  beside the joint controller like a "vehicle" controller.

What a controller may know of the plant beyond `nominal` is static (`Facts`: the number of
joints and thrusters, the allocation matrix, the control period): a factory
`make(facts) -> Controller` receives it once, before tracing. The full protocol, with a
worked example, is docs/controllers.md.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Optional

import jax

from ..types import State, _pytree
from .spec import GainSpec

KINDS = ("vehicle", "joints", "whole", "thrusters")


@_pytree
class Nominal:
    """The controller's model of the vehicle: M̂ (6, 6) about the origin of B, and scales
    c_hat, d_hat (0 or 1) of the Kirchhoff Coriolis and the damping it compensates, with
    its damping matrices D_L_hat, D_Q_hat (6, 6). Paper: M̂ = 0.9 M_v, Ĉ = D̂ = 0.

    theta_g (4,) optional: the nominal restoring parameters Θ_g = [B − W, W r_g − B r_b]
    of the vehicle alone (the SMC's ĝ(η) = Φ_g θ_g; `controllers.common.nominal_from_model`
    fills it). None where a controller does not need it."""
    M_hat: jax.Array
    c_hat: jax.Array
    d_hat: jax.Array
    D_L_hat: jax.Array
    D_Q_hat: jax.Array
    theta_g: Optional[jax.Array] = None


@_pytree
class Measurement:
    """state: the measured `State`; tau_applied (6 + n,): force applied over the last period."""
    state: State
    tau_applied: jax.Array


@_pytree
class Reference:
    """Vehicle and joint references at time t (inertial NED frame for positions).

    p (3,), quat (4,) desired pose; nu (6,) desired body velocity; nu_dot (6,) its rate;
    p_dot (3,) desired inertial velocity; q, qd, qdd (n,) joint references.
    """
    p: jax.Array
    quat: jax.Array
    nu: jax.Array
    nu_dot: jax.Array
    p_dot: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


@dataclasses.dataclass(frozen=True)
class Controller:
    """A controller: two pure functions (optax GradientTransformation style), its gain
    specification and the kind of force it returns (module notes). Hashable, static."""
    init: Callable[..., Any]
    step: Callable[..., Any]
    spec: Optional[GainSpec] = None
    kind: str = "vehicle"
    name: str = ""
    doc: str = ""

    def out_size(self, n_joints: int, n_thrusters: int = 0) -> int:
        """Length of the τ that `step` returns (6, n, 6 + n or m)."""
        return {"vehicle": 6, "joints": int(n_joints), "whole": 6 + int(n_joints),
                "thrusters": int(n_thrusters)}[self.kind]


@dataclasses.dataclass(frozen=True)
class Facts:
    """Static facts of the plant a controller factory may use (never traced):
    n_joints, n_thrusters (m, 0 without thrusters), allocation (6 × m nested tuples, τ_v = T f),
    dt the control period [s]."""
    n_joints: int
    n_thrusters: int = 0
    allocation: tuple = ()
    dt: float = 0.01
