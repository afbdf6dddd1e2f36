"""A command's inputs resolved into the engine's `Mission`: the model (given), the scenario
or mission file's Scenario with the plant flags (--control-dt, --substeps, --delay,
--current-model, --duration), the controller (--controller: a built-in or a user's,
`config.controllers`), its gains (defaults, then --gains FILE), the sensors (--sensors FILE),
the nominal model and the IK planner of tip tasks. Every file is read and every check is
made here, before anything compiles; the engine (`sweeps.engine`) reads no file.

    mission = build(model, "S2", "proposed", "gains.toml", duration=10.0, dtype=jnp.float32)
"""

from __future__ import annotations

import math

from ..engine.mission import SCENARIOS, Mission, make_controller, q0_for
from ..errors import UsageError
from .controllers import facts_of, instantiate, resolve
from .gains import read_gains_file


def params_gains(path, entry, spec, n_joints):
    """The ardusub controller's gains from the ArduPilot parameter file `path` (its Sub defaults
    where the file is silent; `config.params_file`); UsageError for another controller."""
    from uvms_jax.controllers.ardusub import params as P
    from . import params_file
    pf = params_file.read(path)
    if set(spec.names) != set(P.NAMES):
        raise UsageError(f"--params {path}: ArduPilot parameters seed the ardusub controller's gains; "
                         f"--controller {entry.ref} has gains of other names (use --gains FILE)")
    return params_file.ardusub_gains(pf, n_joints)


def check_contract(ctrl, label, model, scn, q0, nominal, gains, dtype):
    """The controller contract (`uvms_jax.controllers.contract`) on the mission's initial
    state and reference, by abstract evaluation (nothing compiled); UsageError in one line.
    Returns the abstract (τ, state) of the first step."""
    import jax.numpy as jnp
    from uvms_jax import scenarios
    from uvms_jax.controllers import Measurement, contract
    x0 = scenarios.initial_state(scn, q0)
    meas = Measurement(state=x0, tau_applied=jnp.zeros(6 + model.n_joints, dtype))
    ref = scenarios.reference(scn, jnp.asarray(0.0, dtype), q0)
    try:
        return contract.check(ctrl, gains, nominal, meas, ref, scn.dt, model.n_joints, label=label,
                              n_thrusters=int(model.actuators.allocation.shape[-1]))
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
    from .sensors import load
    return load(sensors, n_joints, dtype, dt)


def build(model, scenario: str, controller: str, gains_file=None, duration=None, dtype=None,
          current_model=None, control_dt=None, substeps=None, delay=None, sensors=None, params=None,
          gain_tables=None) -> Mission:
    """A Mission from names (UsageError on unknown names or bad gains); controller: a
    --controller reference (a built-in name, FILE.py:ATTR, module:ATTR or an entry point:
    `config.controllers`) or a resolved `Entry`; current_model
    "fossen" (None: the default) | "relative" (`uvms_jax.types.Current`); control_dt [s],
    substeps, delay [control periods] (`plant_settings`; None: the scenario's 0.01 s, 1, 0);
    sensors: a sensors TOML path (docs/formats.md#sensors) or a `uvms_jax.sensors.Sensors`
    (None: ideal sensors); params: an ArduPilot parameter file (--params, docs/formats.md#params)
    whose values seed the ardusub controller's gains (the gains file then sets the joints only);
    gain_tables {table: GainSpec}: the tables of other controllers that the gains file may hold
    (the users' controllers of a command that runs several)."""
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
            from .mission_args import with_overrides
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
        tables = read_gains_file(gains_file, n, {**(gain_tables or {}), entry.name: vehicle.spec})
        if params is not None and entry.name in tables:
            raise UsageError(f"--params {params} and the [{entry.name}] table of --gains {gains_file} both set the "
                             "controller's gains: give them in one of the two")
        vehicle_gains = tables.get(entry.name, vehicle_gains)
        joint_gains = tables.get("joints", joint_gains)
    if params is not None:
        vehicle_gains = params_gains(params, entry, vehicle.spec, n)
    gains = u.cast(common.Combined(vehicle=vehicle_gains, joints=joint_gains), dtype)
    q0 = jnp.asarray(q0_for(model), dtype)
    planner = planner_params = None
    if scn.kind == "tip":
        planner, planner_params = ik.make(), ik.IKParams.default(q0, dtype)
    nominal = u.cast(common.nominal_from_model(model), dtype)
    check_contract(vehicle, f"--controller {entry.ref}", model, scn, q0, nominal, gains.vehicle, dtype)
    if vehicle.kind == "thrusters":                 # f (m,) -> τ_v = T f, run as a vehicle controller
        from uvms_jax.controllers import thrusters
        vehicle = thrusters.as_wrench(vehicle, facts_of(model, scn.dt).allocation)
    return Mission(model=model, scenario=scn, controller=make_controller(vehicle), gains=gains,
                   nominal=nominal, q0=q0, planner=planner, planner_params=planner_params,
                   name=scenario, controller_name=entry.name, sensors=spec,
                   controller_source=entry.source, spec=vehicle.spec, vehicle=vehicle)


def table_job(model, scen, ctrls, betas, gains_file, duration, dtype, current_model=None, **plant):
    """The `uvms table` job (`sweeps.engine.table.Job`) of these scenarios, controllers and β
    values; `plant`: the control_dt, substeps, delay and sensors keywords of `build`, the same
    for every lane."""
    from ..engine.mission import CONTROLLERS
    from ..engine.table import Job
    lanes, shown = Job.plan(scen, ctrls, betas)
    missions = {(s, c): build(model, s, c, gains_file, duration, dtype, current_model, **plant)
                for s in shown for c in CONTROLLERS}
    return Job.make(lanes, missions)
