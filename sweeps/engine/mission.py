"""One closed-loop mission as the commands build it: model, scenario (with the control
period, plant substeps and command delay of --control-dt/--substeps/--delay), controller,
gains, nominal model, sensors (--sensors) and (for tip tasks) the inverse-kinematics
planner, resolved from CLI arguments; and the jitted runner of one mission, shared by every
command in the process."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from uvms_jax.controllers import NAMES as CONTROLLERS          # the one registry of controllers
from uvms_jax.scenarios import REGISTRY as _SCENARIOS

from ..config.controllers import facts_of, instantiate, resolve
from ..config.gains import read_gains_file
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


def check_contract(ctrl, label, model, scn, q0, nominal, gains, dtype):
    """The controller contract (`uvms_jax.controllers.contract`) on the mission's initial
    state and reference, by abstract evaluation (nothing compiled); UsageError in one line."""
    import jax.numpy as jnp
    from uvms_jax import scenarios
    from uvms_jax.controllers import Measurement, contract
    x0 = scenarios.initial_state(scn, q0)
    meas = Measurement(state=x0, tau_applied=jnp.zeros(6 + model.n_joints, dtype))
    ref = scenarios.reference(scn, jnp.asarray(0.0, dtype), q0)
    try:
        contract.check(ctrl, gains, nominal, meas, ref, scn.dt, model.n_joints, label=label)
    except contract.ContractError as e:
        raise UsageError(str(e)) from None


def plant_settings(control_dt=None, substeps=None, delay=None, duration=None) -> dict:
    """The scenario overrides {dt, substeps, delay} of --control-dt S, --substeps N and
    --delay K (None: the scenario's default, left out); UsageError naming the flag on a
    non-positive or non-finite control period, substeps < 1, delay < 0, or a control period
    longer than `duration` (when given). A duration that is not a whole number of control
    periods is rounded (`Scenario.steps`)."""
    out = {}
    if control_dt is not None:
        if isinstance(control_dt, bool) or not isinstance(control_dt, (int, float)) or not (
                math.isfinite(control_dt) and control_dt > 0):
            raise UsageError(f"--control-dt must be a positive number of seconds, got {control_dt!r}")
        out["dt"] = float(control_dt)
    for flag, key, v, lo in (("--substeps", "substeps", substeps, 1), ("--delay", "delay", delay, 0)):
        if v is None:
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or int(v) != v or v < lo:
            raise UsageError(f"{flag} must be a whole number >= {lo}, got {v!r}")
        out[key] = int(v)
    if duration is not None and control_dt is not None and float(control_dt) > float(duration):
        raise UsageError(f"--control-dt {control_dt:g} s is longer than the mission (--duration {duration:g} s)")
    return out


def _sensors_of(sensors, n_joints, dtype, dt):
    """The Sensors spec of `sensors`: None, a sensors TOML path, or a `uvms_jax.sensors.Sensors`
    (cast to dtype, its periods checked against the control period dt)."""
    if sensors is None:
        return None
    import uvms_jax as u
    from uvms_jax import sensors as S
    if isinstance(sensors, S.Sensors):
        if sensors.joints.noise.shape != (n_joints,):
            raise UsageError(f"sensors.joints: the spec has {sensors.joints.noise.shape[0]} joints, "
                             f"the model {n_joints}")
        try:
            S.check_rates(sensors, dt)
        except ValueError as e:
            raise UsageError(str(e)) from None
        return u.cast(sensors, dtype)
    from ..config.sensors import load
    return load(sensors, n_joints, dtype, dt)


def build(model, scenario: str, controller: str, gains_file=None, duration=None, dtype=None,
          current_model=None, control_dt=None, substeps=None, delay=None, sensors=None) -> Mission:
    """A Mission from names (UsageError on unknown names or bad gains); controller: a
    --controller reference (a built-in name, FILE.py:ATTR, module:ATTR or an entry point:
    `config.controllers`) or a resolved `Entry`; current_model
    "fossen" (None: the default) | "relative" (`uvms_jax.types.Current`); control_dt [s],
    substeps, delay [control periods] (`plant_settings`; None: the scenario's 0.01 s, 1, 0);
    sensors: a sensors TOML path (docs/formats.md#sensors) or a `uvms_jax.sensors.Sensors`
    (None: ideal sensors)."""
    import jax.numpy as jnp
    import uvms_jax as u
    from uvms_jax import ik, scenarios
    from uvms_jax.controllers import common
    entry = resolve(controller) if isinstance(controller, str) else controller
    ready = None if isinstance(scenario, str) else scenario     # a ready Scenario: a --mission file's
    if ready is None and scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario {scenario!r} (choose from {', '.join(SCENARIOS)})")
    dtype = dtype or jnp.zeros(()).dtype
    model = u.cast(model, dtype)
    n = model.n_joints
    overrides = {} if duration is None else {"duration": float(duration)}
    overrides.update(plant_settings(control_dt, substeps, delay, duration))
    if current_model is not None:
        overrides["current_model"] = current_model
    try:
        if ready is not None:
            from ..config.mission_args import with_overrides
            scn, scenario = with_overrides(ready, n, dtype, **overrides), ready.name
        else:
            scn = scenarios.make(scenario, dtype=dtype, **overrides)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if scn.dt > scn.duration:
        raise UsageError(f"--control-dt {scn.dt:g} s is longer than the mission ({scn.duration:g} s; --duration)")
    spec = _sensors_of(sensors, n, dtype, scn.dt)
    from uvms_jax.controllers import REGISTRY
    vehicle = instantiate(entry, facts_of(model, scn.dt))
    joints = REGISTRY["joints"]
    vehicle_gains, joint_gains = vehicle.spec.defaults(n, dtype), joints.spec.defaults(n, dtype)
    if gains_file:
        tables = read_gains_file(gains_file, n, {entry.name: vehicle.spec})
        vehicle_gains = tables.get(entry.name, vehicle_gains)
        joint_gains = tables.get("joints", joint_gains)
    gains = u.cast(common.Combined(vehicle=vehicle_gains, joints=joint_gains), dtype)
    q0 = jnp.asarray(q0_for(model), dtype)
    planner = planner_params = None
    if scn.kind == "tip":
        planner, planner_params = ik.make(), ik.IKParams.default(q0, dtype)
    nominal = u.cast(common.nominal_from_model(model), dtype)
    check_contract(vehicle, f"--controller {entry.ref}", model, scn, q0, nominal, gains.vehicle, dtype)
    return Mission(model=model, scenario=scn, controller=make_controller(vehicle), gains=gains,
                   nominal=nominal, q0=q0, planner=planner, planner_params=planner_params,
                   name=scenario, controller_name=entry.name, sensors=spec,
                   controller_source=entry.source, spec=vehicle.spec, vehicle=vehicle)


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
