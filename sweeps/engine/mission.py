"""One closed-loop mission as the engine runs it (`Mission`: model, scenario, controller,
gains, nominal model, sensors and the inverse-kinematics planner of tip tasks, all resolved:
`sweeps.config.job.build` makes it from the flags and files), the jitted runner of one
mission, shared by every command in the process, and the switch over several controllers.
Nothing here reads a file."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from uvms_jax.controllers import NAMES as CONTROLLERS          # the one registry of controllers
from uvms_jax.scenarios import REGISTRY as _SCENARIOS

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
    controller_name: str      # the vehicle controller's name (its gains table, its label)
    sensors: Any = None       # a `uvms_jax.sensors.Sensors` spec, or None (ideal sensors)
    controller_source: str = "built-in"   # where the controller came from (`config.controllers.Entry`)
    spec: Any = None          # the vehicle controller's GainSpec
    vehicle: Any = None       # the vehicle controller (a `uvms_jax.controllers.Controller`)

    @property
    def controller_key(self) -> tuple:
        """What identifies the vehicle controller in a process: (name, source)."""
        return (self.controller_name, self.controller_source)


def q0_for(model):
    """The model's nominal joint angles (`Arm.q0`, from its model file)."""
    return np.asarray(model.arm.q0, float)


def make_controller(vehicle):
    """The vehicle controller (a Controller, or a built-in's name) with the joint PID."""
    from uvms_jax.controllers import REGISTRY, common
    vehicle = REGISTRY[vehicle] if isinstance(vehicle, str) else vehicle
    return common.combine(vehicle, REGISTRY["joints"])


_RUNNERS: dict = {}
_SWITCH: dict = {}


def switch_controller(extra=()):
    """Every vehicle controller of CONTROLLERS, then the users' of `extra` (Missions of
    vehicle controllers of kind "vehicle", in order), as members of one `controllers.switch`,
    with the joint PID: the controller of programs that run several controllers (one per
    process and member list)."""
    key = tuple(m.controller_key for m in extra)
    if key not in _SWITCH:
        from uvms_jax.controllers import REGISTRY, common, switch
        members = [REGISTRY[c] for c in CONTROLLERS] + [m.vehicle for m in extra]
        _SWITCH[key] = common.combine(switch.make(members), REGISTRY["joints"])
    return _SWITCH[key]


def switch_members(extra=()) -> tuple:
    """The names of the members of `switch_controller(extra)`, in order."""
    return CONTROLLERS + tuple(m.controller_name for m in extra)


def switch_gains(missions: dict, controller: str, vehicle=None):
    """`Combined` gains of `switch_controller(extra)` acting as `controller`: every member's
    gains from `missions` {controller: Mission} (same scenario; the built-ins, then the users'
    controllers in the order of `missions`: `extra`), `vehicle` replacing the acting member's
    vehicle gains when given, the acting mission's joint gains."""
    import jax.numpy as jnp
    from uvms_jax.controllers import common, switch
    names = switch_members(tuple(m for c, m in missions.items() if c not in CONTROLLERS))
    members = tuple(vehicle if (c == controller and vehicle is not None) else missions[c].gains.vehicle
                    for c in names)
    return common.Combined(vehicle=switch.Gains(index=jnp.asarray(names.index(controller), jnp.int32),
                                                members=members),
                           joints=missions[controller].gains.joints)


def sensor_structure(spec, dt) -> tuple:
    """What of a sensors spec shapes the compiled program: () without sensors, else
    ("sensors", the channels' delays in control periods)."""
    if spec is None:
        return ()
    from uvms_jax import sensors
    return ("sensors",) + sensors.delays(spec, dt)


def runner(mission: Mission, record: bool):
    """A jitted function (gains, scenario, model, nominal, q0, planner_params, dist, sensors)
    -> (J, carry, traj) for this mission's structure; gains, the sensors spec and every
    number are arguments (no recompiles across values). One per (controller, planner,
    record, sensors present and their delays) in the process, so every command and test
    that runs the same structure shares its compiled programs."""
    key = (mission.controller_name, mission.controller_source, mission.planner is not None, bool(record),
           sensor_structure(mission.sensors, mission.scenario.dt))
    if key in _RUNNERS:
        return _RUNNERS[key]
    import jax
    from uvms_jax.rollout import simulate
    from .compile_options import fast
    controller, planner = mission.controller, mission.planner

    def run(gains, scn, model, nominal, q0, planner_params, dist, sensors=None):
        return simulate(model, controller, gains, nominal, scn, dist, record=record, q0=q0,
                        planner=planner, planner_params=planner_params, sensors=sensors)
    _RUNNERS[key] = jax.jit(run, compiler_options=fast())      # compile-bound: compile_options
    return _RUNNERS[key]


def run(mission: Mission, record: bool = True, dist=None, fn=None):
    fn = fn or runner(mission, record)
    return fn(mission.gains, mission.scenario, mission.model, mission.nominal, mission.q0,
              mission.planner_params, dist, mission.sensors)
