"""One closed-loop mission as the commands build it: model, scenario, controller, gains,
nominal model and (for tip tasks) the inverse-kinematics planner, resolved from CLI
arguments; and the jitted runner of one mission, shared by every command in the process."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from uvms_jax.controllers import NAMES as CONTROLLERS          # the one registry of controllers
from uvms_jax.scenarios import REGISTRY as _SCENARIOS

from ..config.gains import controller_module, paper_gains, read_gains_file
from ..errors import UsageError

SCENARIOS = tuple(_SCENARIOS)


@dataclasses.dataclass
class Mission:
    """Everything one run needs (host-side container; the pytrees inside are traced)."""
    model: Any
    scenario: Any
    controller: Any
    gains: Any
    nominal: Any
    q0: Any
    planner: Any
    planner_params: Any
    name: str
    controller_name: str


def q0_for(model):
    """The model's nominal joint angles (`Arm.q0`, from its model file)."""
    return np.asarray(model.arm.q0, float)


def make_controller(name: str):
    from uvms_jax.controllers import common, joint_pid
    return common.combine(controller_module(name).make(), joint_pid.make())


def build(model, scenario: str, controller: str, gains_file=None, duration=None, dtype=None,
          current_model=None) -> Mission:
    """A Mission from names (UsageError on unknown names or bad gains); current_model
    "fossen" (None: the default) | "relative" (`uvms_jax.types.Current`)."""
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import ik, scenarios
    from uvms_jax.controllers import common
    if controller not in CONTROLLERS:
        raise UsageError(f"unknown controller {controller!r} (choose from {', '.join(CONTROLLERS)})")
    if scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
    dtype = dtype or jnp.zeros(()).dtype
    model = u.cast(model, dtype)
    n = model.n_joints
    overrides = {} if duration is None else {"duration": float(duration)}
    if current_model is not None:
        overrides["current_model"] = current_model
    try:
        scn = scenarios.make(scenario, dtype=dtype, **overrides)
    except ValueError as e:
        raise UsageError(str(e)) from None
    vehicle_gains, joint_gains = paper_gains(controller, n), paper_gains("joints", n)
    if gains_file:
        tables = read_gains_file(gains_file, n)
        vehicle_gains = tables.get(controller, vehicle_gains)
        joint_gains = tables.get("joints", joint_gains)
    gains = u.cast(common.Combined(vehicle=vehicle_gains, joints=joint_gains), dtype)
    q0 = jnp.asarray(q0_for(model), dtype)
    planner = planner_params = None
    if scn.kind == "tip":
        planner, planner_params = ik.make(), ik.IKParams.default(q0, dtype)
    nominal = u.cast(common.nominal_from_model(model), dtype)
    return Mission(model=model, scenario=scn, controller=make_controller(controller), gains=gains,
                   nominal=nominal, q0=q0, planner=planner, planner_params=planner_params,
                   name=scenario, controller_name=controller)


_RUNNERS: dict = {}
_SWITCH: dict = {}


def switch_controller():
    """Every vehicle controller of CONTROLLERS as members of one `controllers.switch`, with
    the joint PID: the controller of programs that run several controllers (one per process)."""
    if not _SWITCH:
        from uvms_jax.controllers import common, joint_pid, switch
        _SWITCH["controller"] = common.combine(switch.make([controller_module(c).make() for c in CONTROLLERS]),
                                               joint_pid.make())
    return _SWITCH["controller"]


def switch_gains(missions: dict, controller: str, vehicle=None):
    """`Combined` gains of `switch_controller()` acting as `controller`: every member's gains
    from `missions` {controller: Mission} (same scenario), `vehicle` replacing the acting
    member's vehicle gains when given, the acting mission's joint gains."""
    import jax.numpy as jnp
    from uvms_jax.controllers import common, switch
    members = tuple(vehicle if (c == controller and vehicle is not None) else missions[c].gains.vehicle
                    for c in CONTROLLERS)
    return common.Combined(vehicle=switch.Gains(index=jnp.asarray(CONTROLLERS.index(controller), jnp.int32),
                                                members=members),
                           joints=missions[controller].gains.joints)


def runner(mission: Mission, record: bool):
    """A jitted function (gains, scenario, model, nominal, q0, planner_params, dist) ->
    (J, carry, traj) for this mission's structure; gains and every number are arguments
    (no recompiles across values). One per (controller, planner, record) in the process,
    so every command and test that runs the same structure shares its compiled programs."""
    key = (mission.controller_name, mission.planner is not None, bool(record))
    if key in _RUNNERS:
        return _RUNNERS[key]
    import jax
    from uvms_jax.rollout import simulate
    controller, planner = mission.controller, mission.planner

    def run(gains, scn, model, nominal, q0, planner_params, dist):
        return simulate(model, controller, gains, nominal, scn, dist, record=record, q0=q0,
                        planner=planner, planner_params=planner_params)
    _RUNNERS[key] = jax.jit(run)
    return _RUNNERS[key]


def run(mission: Mission, record: bool = True, dist=None, fn=None):
    fn = fn or runner(mission, record)
    return fn(mission.gains, mission.scenario, mission.model, mission.nominal, mission.q0,
              mission.planner_params, dist)
