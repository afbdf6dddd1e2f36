"""How the commands take a mission file: --mission beside --scenario (simulate, montecarlo),
a sweep design's or tune config's `mission`, the manifest entries, and build()'s overrides
on a ready Scenario. The format itself: `sweeps.config.mission` (docs/missions.md)."""

from __future__ import annotations

import dataclasses

from ..errors import UsageError
from .mission import MissionFile, load


class DefaultScenario(str):
    """The --scenario default, as no flag gave it: a --mission replaces it."""


class _FromMission(str):
    """--scenario as a --mission file named it."""


def from_args(args) -> MissionFile | None:
    """The --mission of a command with --scenario (None without one); giving both is a
    UsageError. args.scenario becomes the mission's name (output names, messages)."""
    path = getattr(args, "mission", None)
    if path is None:
        return None
    given = getattr(args, "scenario", None)
    if given is not None and not isinstance(given, (DefaultScenario, _FromMission)):
        raise UsageError("give --scenario or --mission, not both")
    mf = load(path)
    args.scenario = _FromMission(mf.name)
    return mf


def for_design(design, path=None) -> MissionFile | None:
    """A sweep's mission: --mission (wins) or the design's `mission` (None: its scenario); the
    design then names it (design.scenario = the mission's name, design.mission = the path)."""
    path = path or design.mission
    if path is None:
        return None
    mf = load(path)
    design.scenario, design.mission = mf.name, str(path)
    return mf


def scenario_of(args, dtype=None):
    """What build() takes as the scenario: the --mission's Scenario in dtype, or --scenario's name."""
    mf = from_args(args)
    return args.scenario if mf is None else mf.scenario(dtype)


def info(mf: MissionFile | None) -> dict:
    """The manifest entries of a mission file (None without one)."""
    return mf.manifest() if mf is not None else {"mission_file": None, "mission": None}


def mission_info(args) -> dict:
    """The manifest entries of a command's --mission."""
    return info(from_args(args))


def tune_missions(cfg: dict, scenario_given: bool) -> None:
    """uvms tune's missions: cfg["mission"] (comma-separated or a list of files) adds them to
    cfg["scenarios"] (by name; the scenarios only when --scenario or [tune] scenario was
    given) with cfg["mission_files"] {name: path} and cfg["mission_content"] (manifest)."""
    given = cfg.get("mission")
    paths = given if isinstance(given, list) else [p.strip() for p in str(given or "").split(",") if p.strip()]
    cfg["mission_files"], cfg["mission_content"] = {}, {}
    if not paths:
        return
    mfs = [load(p) for p in paths]
    names = (cfg["scenarios"] if scenario_given else []) + [m.name for m in mfs]
    if len(set(names)) != len(names):
        raise UsageError(f"--mission: two missions are named alike ({', '.join(names)}): give them distinct "
                         "[mission] names")
    cfg["scenarios"], cfg["mission"] = names, ",".join(map(str, paths))
    cfg["mission_files"] = {m.name: str(p) for m, p in zip(mfs, paths)}
    cfg["mission_content"] = {m.name: m.manifest()["mission"] for m in mfs}


def scenario_for(cfg: dict, name: str, dtype=None):
    """What build() takes for one of uvms tune's scenarios: a mission file's Scenario or the name."""
    path = cfg.get("mission_files", {}).get(name)
    return name if path is None else load(path).scenario(dtype)


def with_overrides(scn, n_joints: int, dtype=None, current_model=None, **static):
    """A ready Scenario (a mission file's) with build()'s overrides, in dtype: duration, dt,
    substeps, delay (static fields) and current_model (its flow_forces leaf); UsageError when
    its absolute joint path does not fit the arm's n_joints."""
    import jax.numpy as jnp
    from uvms_jax.types import cast, flow_forces_of
    r = scn.route
    if r is not None and r.joints is not None and r.joints.b.shape[-1] != n_joints and float(r.q_absolute) > 0.5:
        raise UsageError(f"mission {scn.name}: its joint waypoints give {r.joints.b.shape[-1]} absolute angles, "
                         f"the model has {n_joints} joints")
    if current_model is not None:
        try:
            scn = dataclasses.replace(scn, flow_forces=jnp.asarray(flow_forces_of(current_model)))
        except ValueError as e:
            raise UsageError(str(e)) from None
    conv = {"dt": float, "duration": float, "substeps": int, "delay": int}
    scn = dataclasses.replace(scn, **{k: conv[k](v) for k, v in static.items()})
    return cast(scn, dtype or jnp.zeros(()).dtype)
