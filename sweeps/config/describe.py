"""The job description: every input of a command resolved into one frozen, printable record.

    job = describe("sweep", args, model, [mission], design=..., seeds=4)
    print_or_go(job, args)         # --print-job: print it and stop here, before anything compiles
    store.write_manifest({"job": job.as_dict(), ...})    # the manifest records the same record

`commands/` parse the flags, `config/` turns flags and files (model, mission, controller,
gains, sensors, uncertainty, design, tune config) into `Mission`s and this description, and
`engine/` runs the Missions. The description holds what decides the results — the model (its
source and a digest of its values), per mission the scenario or mission file, the plant
settings, the controller (reference, source, kind, gain names) and every gain value, and
the command's own inputs — and nothing of the run (wall times, versions, the device: the
manifest's other keys). Its JSON text is fixed when it is made (`JobDescription.text`), so
what is printed, what is recorded and what ran are one value.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json

import numpy as np

from ..errors import UsageError


class JobPrinted(Exception):
    """Raised by `print_or_go` under --print-job; `sweeps.cli.main` prints the job and exits 0
    (an output directory made for the run and still empty is removed on the way out)."""

    def __init__(self, job: "JobDescription"):
        super().__init__(job.command)
        self.job = job


@dataclasses.dataclass(frozen=True)
class JobDescription:
    """command: the `uvms` command; text: the description as canonical JSON (sorted keys)."""
    command: str
    text: str

    def as_dict(self) -> dict:
        return json.loads(self.text)


def model_digest(model) -> str:
    """sha256 of the model's values (every leaf in float64, in tree order) and its name: the
    same digest means the same plant, whether it came from a preset, a TOML or a URDF."""
    import jax
    h = hashlib.sha256(str(model.name).encode())
    for leaf in jax.tree_util.tree_leaves(model):
        a = np.ascontiguousarray(np.asarray(leaf, np.float64))
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def model_entry(args, model) -> dict:
    """The model: its name, the preset or file it came from (the file's sha256) and the digest of its values."""
    from ..output import model_info
    out = dict(model_info(args, model))
    for key in ("model_file", "hydro"):
        path = getattr(args, key, None) if key == "hydro" else out.get(key)
        if path:
            try:
                out[f"{key}_sha256"] = hashlib.sha256(open(path, "rb").read()).hexdigest()
            except OSError as e:
                raise UsageError(f"{path}: cannot read ({e.strerror})") from None
    out["values_sha256"] = model_digest(model)
    return out


def mission_entry(mission) -> dict:
    """One Mission: scenario (name, kind, duration, periods, current model), plant settings,
    controller (reference, name, source, kind, gain names) and its gains with the joint PID's."""
    from uvms_jax import scenarios
    from ..output import plant_info
    from .gains import as_tables
    scn = mission.scenario
    vehicle = mission.vehicle
    return {
        "scenario": {"name": mission.name, "kind": scn.kind, "duration": float(scn.duration),
                     "steps": int(scn.steps), "current_model": scenarios.current_model_of(scn)},
        "plant": plant_info(mission),
        "controller": {"name": mission.controller_name, "source": mission.controller_source,
                       "kind": None if vehicle is None else vehicle.kind,
                       "gains": [g.name for g in mission.spec.gains] if mission.spec is not None else None},
        "gains": as_tables({mission.controller_name: mission.gains.vehicle, "joints": mission.gains.joints}),
    }


def describe(command: str, args, model, missions, **inputs) -> JobDescription:
    """The description of `command` with these inputs: model (`model_entry`), missions (a list,
    or a {label: Mission} dict, of `mission_entry`), the --mission file's content when given,
    and the command's own `inputs` (plain data: numbers, strings, lists, dicts)."""
    from ..output import _clean
    from .mission_args import mission_info
    if isinstance(missions, dict):
        entries = {str(k): mission_entry(m) for k, m in missions.items()}
    else:
        entries = [mission_entry(m) for m in missions]
    if "mission_file" in inputs:                  # given by the command (uvms tune: several, in its config)
        mission_file = inputs.pop("mission_file")
    else:
        mission_file = mission_info(args) if getattr(args, "mission", None) else None
    data = {"command": command, "model": model_entry(args, model), "missions": entries,
            "mission_file": mission_file,
            "precision": "float64" if getattr(args, "x64", False) else "float32", **inputs}
    return JobDescription(command, json.dumps(_clean(data), sort_keys=True, default=_plain))


def _plain(x):
    """JSON for numpy scalars and arrays, tuples as lists; anything else is a programming error."""
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return dataclasses.asdict(x)
    raise TypeError(f"not plain data in a job description: {type(x).__name__}")


def print_or_go(job: JobDescription, args) -> None:
    """Under --print-job stop here (JobPrinted: the CLI prints `job`); otherwise return."""
    if getattr(args, "print_job", False):
        raise JobPrinted(job)
