"""Mission files (TOML, `--mission FILE.toml`; every key in docs/missions.md) -> a
`uvms_jax.scenarios.Scenario`.

    mf = load("docs/examples/missions/lawnmower.toml")    # parsed and checked (UsageError)
    scn = mf.scenario(dtype)                              # the Scenario, its paths built in dtype

Tables: [mission] (name, duration, frame NED | ENU, current_model), [vehicle] (a sinusoid,
waypoints or a CSV of samples), [tip] (the end-effector task), [joints], [current]
(constant, sinusoid, Gauss–Markov), [initial], and [notes] (free text, ignored). An unknown
key names the closest valid one; ENU data are converted to NED on load (`uvms_jax.frames`);
the CSV path is relative to the mission file. Waypoint values are the traced leaves of the
scenario's paths (`uvms_jax.missions`): only counts and kinds shape the compiled program.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import math
import tomllib
from pathlib import Path

import numpy as np

from uvms_jax import frames
from uvms_jax.types import CURRENT_MODELS

from ..errors import UsageError
from .waypoints import knots, number, read_csv, timed, unwrap, values, vector

TOP = ("mission", "vehicle", "tip", "joints", "current", "initial", "notes")
SCHEMA = {
    "mission": ("name", "duration", "frame", "current_model"),
    "vehicle": ("sinusoid", "waypoints", "csv", "interpolation", "speed", "heading", "roll", "pitch"),
    "vehicle.sinusoid": ("offset", "amp", "freq", "phase", "att_offset", "att_amp", "att_freq", "att_phase", "hold"),
    "vehicle.waypoints": ("p", "t", "speed", "hold", "heading"),
    "tip": ("sinusoid", "waypoints", "interpolation", "speed", "relative"),
    "tip.sinusoid": ("offset", "amp", "freq", "phase"),
    "tip.waypoints": ("p", "t", "speed", "hold"),
    "joints": ("sinusoid", "waypoints", "interpolation", "speed"),
    "joints.sinusoid": ("amp", "freq", "phase", "hold"),
    "joints.waypoints": ("q", "dq", "t", "speed", "hold"),
    "current": ("constant", "sinusoid", "gauss_markov"),
    "current.sinusoid": ("amp", "freq", "phase"),
    "current.gauss_markov": ("mean", "sigma", "tau", "min", "max"),
    "initial": ("p", "euler", "nu", "dq", "qd"),
}
INTERPOLATIONS = ("linear", "cubic", "min_jerk")
N_JOINT = 6                     # per-joint sinusoid arrays (scenarios.N_JOINT_PARAMS)
DEFAULT_DURATION = 50.0


def _check_keys(table, section, where):
    if not isinstance(table, dict):
        raise UsageError(f"{where}: [{section}] must be a table")
    valid = SCHEMA[section]
    for k in table:
        if k not in valid:
            close = difflib.get_close_matches(k, valid, n=1, cutoff=0.5)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise UsageError(f"{where}: [{section}] unknown key {k!r} ({hint}keys: {', '.join(valid)})")


def _sub(table, key, section, where):
    sub = table.get(key, {})
    _check_keys(sub, section, where)
    return sub


def _waypoints(table, section, where):
    wps = table["waypoints"]
    if not isinstance(wps, list) or not wps or not all(isinstance(w, dict) for w in wps):
        raise UsageError(f"{where}: {section}.waypoints must be [[{section}.waypoints]] tables")
    for w in wps:
        _check_keys(w, f"{section}.waypoints", where)
    return wps


def _one_of(table, keys, section, where):
    given = [k for k in keys if k in table]
    if len(given) > 1:
        raise UsageError(f"{where}: [{section}] give one of {', '.join(keys)}, not {' and '.join(given)}")
    return given[0] if given else None


def _interp(table, section, where, path_keys=("waypoints", "csv")):
    kind = table.get("interpolation", "cubic")
    if kind not in INTERPOLATIONS:
        raise UsageError(f"{where}: [{section}] interpolation {kind!r}: choose from {', '.join(INTERPOLATIONS)}")
    for k in ("interpolation", "speed", "heading", "roll", "pitch"):
        if k in table and not any(p in table for p in path_keys):
            raise UsageError(f"{where}: [{section}] {k} is for waypoints" + (" or csv" if "csv" in path_keys else ""))
    return kind


@dataclasses.dataclass
class MissionFile:
    """A parsed, checked mission file: the Scenario fields (NED, plain numbers), the paths'
    knots (Knots per route part) and the Gauss–Markov parameters; `scenario(dtype)` builds it."""
    path: str
    name: str
    frame: str
    kind: str
    duration: float
    current_model: str | None
    fields: dict
    pose: tuple | None = None           # (interpolation, Knots of [x, y, z, φ, θ, ψ], along_path)
    tip: tuple | None = None            # (interpolation, Knots of the tip position)
    joints: tuple | None = None         # (interpolation, Knots, absolute)
    gm: dict | None = None              # GaussMarkov fields {sigma, tau, lo, hi}
    content: dict = dataclasses.field(default_factory=dict)
    csv_sha256: str | None = None

    @property
    def noisy(self) -> bool:
        """True when its Gauss–Markov current has a σ > 0 (its runs follow the seed)."""
        return self.gm is not None and any(s > 0 for s in self.gm["sigma"])

    def scenario(self, dtype=None):
        """The Scenario in dtype (default: JAX's default float); its leaves equal `scenarios.make`'s
        for the same numbers, so S1–S3 as files are bit-identical to the registry's."""
        import jax.numpy as jnp
        from uvms_jax import missions, scenarios
        dtype = dtype or jnp.zeros(()).dtype
        f = lambda a: jnp.asarray(a, dtype)
        route, fields = None, dict(self.fields)
        if self.pose or self.tip or self.joints:
            route = missions.Route()
            if self.pose:
                kind, k, along = self.pose
                route, att = _builders()["pose"](kind, f(k.t), f(k.y), f(k.fixed), along)
                fields.setdefault("p0", [float(x) for x in k.y[0, :3]])
                fields.setdefault("att0", [float(x) for x in np.asarray(att)])    # the reference at t = 0
            if self.tip:
                kind, k = self.tip
                route = dataclasses.replace(route, tip=_builders()["path"](kind, f(k.t), f(k.y), f(k.fixed)))
            if self.joints:
                kind, k, absolute = self.joints
                route = dataclasses.replace(route, joints=_builders()["path"](kind, f(k.t), f(k.y), f(k.fixed)),
                                            q_absolute=f(1.0 if absolute else 0.0))
        gm = None if self.gm is None else missions.GaussMarkov(**{k: f(v) for k, v in self.gm.items()})
        cm = self.current_model or scenarios.DEFAULT_CURRENT_MODEL
        # `make`'s construction (casts, shapes), every field given: nothing of the base "S1" remains
        scn = scenarios.make("S1", dtype=dtype, current_model=cm, kind=self.kind, duration=self.duration,
                             **{**scenarios._defaults(), **fields}, route=route, gm=gm)
        return dataclasses.replace(scn, name=self.name)

    def manifest(self) -> dict:
        """What the manifests record: the file, the parsed content and the arrival times."""
        arrive = {part: [float(x) for x in v[1].arrival]
                  for part, v in (("vehicle", self.pose), ("tip", self.tip), ("joints", self.joints)) if v}
        return {"mission_file": self.path,
                "mission": {"name": self.name, "frame": self.frame, "kind": self.kind, "duration": self.duration,
                            "content": self.content, "csv_sha256": self.csv_sha256, "arrivals": arrive}}


_BUILDERS: dict = {}


def _builders() -> dict:
    """The paths' constructions under jax.jit (one small program per mission structure, cached
    in the process; op by op they would compile each operation): "pose" (interpolation, t, y,
    fixed, along_path) -> (Route, Θ_d(0)), "path" (interpolation, t, y, fixed) -> Path."""
    if not _BUILDERS:
        import jax
        from uvms_jax import missions, paths

        def pose(kind, t, y, fixed, along):
            route = missions.vehicle_route(kind, t, y, fixed, along)
            return route, missions.pose(route, t[0] * 0.0, None)[1][0]
        _BUILDERS.update(pose=jax.jit(pose, static_argnums=(0, 4)), path=jax.jit(paths.make, static_argnums=0))
    return _BUILDERS


# --- sections -----------------------------------------------------------------------------

def _vehicle_sinusoid(s, enu, where, out):
    c = lambda k, n=3: vector(s.get(k, 0.0), n, f"{where}: vehicle.sinusoid.{k}")
    pos = [c("offset"), c("amp"), c("freq", 3), c("phase")]
    att = [c("att_offset"), c("att_amp"), c("att_freq"), c("att_phase")]
    if enu:
        pos = [frames.world_vector(pos[0]), frames.world_vector(pos[1]), frames.world_axes(pos[2]),
               frames.world_axes(pos[3])]
        att = [frames.euler(att[0]), frames.euler_rates(att[1]), att[2], att[3]]
    for name, v in zip(("p_offset", "p_amp", "p_freq", "p_phase", "att_offset", "att_amp", "att_freq", "att_phase"),
                       pos + att):
        out[name] = [float(x) for x in v]
    out["hold_time"] = number(s.get("hold", math.inf), f"{where}: vehicle.sinusoid.hold", 0.0, allow_inf=True)


def _pose_path(v, enu, where, base):
    """(interpolation, Knots of [x, y, z, φ, θ, ψ], along_path, csv sha256 or None) of waypoints or a CSV."""
    kind = _interp(v, "vehicle", where)
    roll = number(v.get("roll", 0.0), f"{where}: vehicle.roll")
    pitch = number(v.get("pitch", 0.0), f"{where}: vehicle.pitch")
    heading = v.get("heading")
    if heading is not None and heading != "path":
        heading = number(heading, f"{where}: vehicle.heading (\"path\" or an angle [rad])")
    digest = None
    if "waypoints" in v:
        wps = _waypoints(v, "vehicle", where)
        k = timed(wps, "p", v.get("speed"), f"{where}: vehicle.waypoints", width=3)
        given = ["heading" in w for w in wps]
        if any(given) and (not all(given) or heading is not None):
            raise UsageError(f"{where}: give heading on every vehicle waypoint, or [vehicle] heading, not a mix")
        psi = [number(w["heading"], f"{where}: vehicle.waypoints[{i}].heading") for i, w in enumerate(wps)] \
            if all(given) else None
        P, arrive, holds = np.asarray([w["p"] for w in wps], float), k.arrival, k.hold
        cols = {"roll": np.full(len(P), roll), "pitch": np.full(len(P), pitch)}
    else:
        path = (Path(base) / v["csv"]).resolve()
        cols = read_csv(path, f"{where}: vehicle.csv")
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        for c in ("roll", "pitch"):
            if c in cols and c in v:
                raise UsageError(f"{where}: vehicle.{c}: the CSV has a {c} column; give one of them")
            cols.setdefault(c, np.full(len(cols["t"]), roll if c == "roll" else pitch))
        if "yaw" in cols and heading is not None:
            raise UsageError(f"{where}: vehicle.heading: the CSV has a yaw column; give one of them")
        psi = cols.get("yaw")
        P, arrive, holds = np.stack([cols["x"], cols["y"], cols["z"]], 1), cols["t"], np.zeros(len(cols["t"]))
    att = np.stack([cols["roll"], cols["pitch"], np.zeros(len(P)) if psi is None else np.asarray(psi, float)], 1)
    if enu:
        P, att = frames.world_vector(P), frames.euler(att)
    moves = bool(np.any(np.abs(np.diff(P[:, :2], axis=0)) > 0))
    along = heading == "path" or (psi is None and heading is None and moves)
    if heading == "path" and not moves:
        raise UsageError(f"{where}: vehicle.heading = \"path\": the path has no horizontal motion; give an angle")
    if psi is None and not along:
        att[:, 2] = frames.heading(heading) if (enu and heading is not None) else (heading or 0.0)
    att[:, 2] = unwrap(att[:, 2])
    return kind, knots(np.concatenate([P, att], 1), arrive, holds), along, digest


def _tip(data, enu, where, out):
    t = data["tip"]
    _check_keys(t, "tip", where)
    form = _one_of(t, ("sinusoid", "waypoints"), "tip", where)
    _interp(t, "tip", where, ("waypoints",))
    rel = t.get("relative", True)
    if not isinstance(rel, bool):
        raise UsageError(f"{where}: [tip] relative must be true or false")
    out["tip_relative"] = 1.0 if rel else 0.0
    if form == "sinusoid":
        s = _sub(t, "sinusoid", "tip.sinusoid", where)
        c = lambda k: vector(s.get(k, 0.0), 3, f"{where}: tip.sinusoid.{k}")
        vals = [c("offset"), c("amp"), c("freq"), c("phase")]
        if enu:
            vals = [frames.world_vector(vals[0]), frames.world_vector(vals[1]), frames.world_axes(vals[2]),
                    frames.world_axes(vals[3])]
        for name, v in zip(("tip_offset", "tip_amp", "tip_freq", "tip_phase"), vals):
            out[name] = [float(x) for x in v]
        return None
    if form is None:
        raise UsageError(f"{where}: [tip] needs a [tip.sinusoid] or [[tip.waypoints]]")
    k = timed(_waypoints(t, "tip", where), "p", t.get("speed"), f"{where}: tip.waypoints", width=3)
    if enu:
        k = dataclasses.replace(k, y=frames.world_vector(k.y))
    return t.get("interpolation", "cubic"), k


def _joints(data, where, out):
    j = data.get("joints", {})
    _check_keys(j, "joints", where)
    form = _one_of(j, ("sinusoid", "waypoints"), "joints", where)
    _interp(j, "joints", where, ("waypoints",))
    if form == "sinusoid":
        s = _sub(j, "sinusoid", "joints.sinusoid", where)
        for k in ("amp", "freq", "phase"):
            v = values(s.get(k, [0.0]), f"{where}: joints.sinusoid.{k}", N_JOINT)
            out[f"q_{k}"] = v + [0.0] * (N_JOINT - len(v))
        out["q_hold"] = number(s.get("hold", math.inf), f"{where}: joints.sinusoid.hold", 0.0, allow_inf=True)
    if form != "waypoints":
        return None
    wps = _waypoints(j, "joints", where)
    keys = {("q" in w, "dq" in w) for w in wps}
    if len(keys) != 1 or keys.pop() not in ((True, False), (False, True)):
        raise UsageError(f"{where}: every joint waypoint gives q (absolute angles) or every one dq (offsets "
                         "from the model's nominal pose), one of them")
    absolute = "q" in wps[0]
    k = timed(wps, "q" if absolute else "dq", j.get("speed"), f"{where}: joints.waypoints")
    return j.get("interpolation", "cubic"), k, absolute


def _current(data, enu, where, out):
    """cur_bias, cur_amp/freq/phase of [current]; the GaussMarkov fields of [current.gauss_markov] or None."""
    c = data.get("current", {})
    _check_keys(c, "current", where)
    s = _sub(c, "sinusoid", "current.sinusoid", where)
    g = c.get("gauss_markov")
    if g is not None:
        _check_keys(g, "current.gauss_markov", where)
        if "mean" in g and "constant" in c:
            raise UsageError(f"{where}: the current's mean is [current] constant or gauss_markov.mean: give one")
    mean = vector((g or {}).get("mean", c.get("constant", 0.0)), 3,
                  f"{where}: current.{'gauss_markov.mean' if g and 'mean' in g else 'constant'}")
    amp, freq, phase = (vector(s.get(k, 0.0), 3, f"{where}: current.sinusoid.{k}") for k in ("amp", "freq", "phase"))
    if enu:
        mean, amp, freq, phase = (frames.world_vector(mean), frames.world_vector(amp), frames.world_axes(freq),
                                  frames.world_axes(phase))
    out.update(cur_bias=[float(x) for x in mean], cur_amp=[float(x) for x in amp],
               cur_freq=[float(x) for x in freq], cur_phase=[float(x) for x in phase])
    if g is None:
        return None
    at = f"{where}: current.gauss_markov"
    sigma = vector(g.get("sigma", 0.0), 3, f"{at}.sigma", 0.0)
    tau = number(g.get("tau", 10.0), f"{at}.tau", 0.0, strict=True)
    lo = vector(g.get("min", -math.inf), 3, f"{at}.min", allow_inf=True)
    hi = vector(g.get("max", math.inf), 3, f"{at}.max", allow_inf=True)
    if enu:
        sigma, (lo, hi) = frames.world_axes(sigma), frames.world_bounds(lo, hi)
    for i in range(3):
        if not lo[i] < hi[i] or not lo[i] <= out["cur_bias"][i] <= hi[i]:
            raise UsageError(f"{at}: axis {i}: need min < max with the mean between them, got "
                             f"min {lo[i]:g}, mean {out['cur_bias'][i]:g}, max {hi[i]:g} (NED)")
    return {"sigma": [float(x) for x in sigma], "tau": tau, "lo": [float(x) for x in lo],
            "hi": [float(x) for x in hi]}


def _initial(data, enu, where, out):
    i = data.get("initial", {})
    _check_keys(i, "initial", where)
    conv = {"p": ("p0", 3, frames.world_vector), "euler": ("att0", 3, frames.euler),
            "nu": ("nu0", 6, frames.body_velocity)}
    for key, (field, n, f) in conv.items():
        if key in i:
            v = vector(i[key], n, f"{where}: initial.{key}")
            out[field] = [float(x) for x in (f(v) if enu else v)]
    for key, field in (("dq", "dq0"), ("qd", "qd0")):
        if key in i:
            v = values(i[key], f"{where}: initial.{key}", N_JOINT)
            out[field] = v + [0.0] * (N_JOINT - len(v))


def _header(data, where, stem):
    m = data.get("mission", {})
    _check_keys(m, "mission", where)
    name = m.get("name", stem)
    if not isinstance(name, str) or not name.strip():
        raise UsageError(f"{where}: [mission] name must be a non-empty string")
    frame = m.get("frame", "NED")
    if not isinstance(frame, str) or frame.upper() not in frames.FRAMES:
        raise UsageError(f"{where}: [mission] frame {frame!r}: choose NED (default) or ENU")
    cm = m.get("current_model")
    if cm is not None and cm not in CURRENT_MODELS:
        raise UsageError(f"{where}: [mission] current_model {cm!r}: choose from {', '.join(CURRENT_MODELS)}")
    dur = None if "duration" not in m else number(m["duration"], f"{where}: [mission] duration", 0.0, strict=True)
    return name.strip(), frame.upper(), cm, dur


def parse_text(text: str, where: str = "mission", base: str = ".") -> MissionFile:
    """A MissionFile from TOML text (`base`: the directory a CSV path is relative to)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise UsageError(f"{where}: malformed TOML ({e})") from None
    return parse_data(data, where, base)


def parse_data(data: dict, where: str = "mission", base: str = ".") -> MissionFile:
    """A MissionFile from a parsed mission TOML (`base`: the directory a CSV path is relative to)."""
    for k in data:
        if k not in TOP:
            close = difflib.get_close_matches(k, TOP, n=1, cutoff=0.5)
            raise UsageError(f"{where}: unknown table [{k}] ({f'did you mean [{close[0]}]? ' if close else ''}"
                             f"tables: {', '.join(TOP)})")
    if "notes" in data and not isinstance(data["notes"], (dict, str)):
        raise UsageError(f"{where}: notes must be a table [notes] or a string")
    name, frame, cm, dur = _header(data, where, Path(where).stem)
    enu, out = frame == "ENU", {}
    v = data.get("vehicle", {})
    _check_keys(v, "vehicle", where)
    form = _one_of(v, ("sinusoid", "waypoints", "csv"), "vehicle", where)
    kind = "tip" if "tip" in data else "vehicle"
    if kind == "tip" and form not in (None, "sinusoid"):
        raise UsageError(f"{where}: a [tip] mission's vehicle follows the inverse kinematics: [vehicle] may give a "
                         "sinusoid (set-point, attitude), not waypoints or a csv")
    pose = digest = None
    if form == "sinusoid":
        _interp(v, "vehicle", where)
        _vehicle_sinusoid(_sub(v, "sinusoid", "vehicle.sinusoid", where), enu, where, out)
    elif form is not None:
        if form == "csv" and not isinstance(v["csv"], str):
            raise UsageError(f"{where}: vehicle.csv must be a file name (relative to the mission file)")
        interp, k, along, digest = _pose_path(v, enu, where, base)
        pose = (interp, k, along)
    else:
        _interp(v, "vehicle", where)
    tip = _tip(data, enu, where, out) if kind == "tip" else None
    joints = _joints(data, where, out)
    gm = _current(data, enu, where, out)
    _initial(data, enu, where, out)
    ends = [p[1].t[-1] for p in (pose, tip, joints) if p]
    duration = dur if dur is not None else (float(max(ends)) if ends else DEFAULT_DURATION)
    return MissionFile(path=where, name=name, frame=frame, kind=kind, duration=duration, current_model=cm,
                       fields=out, pose=pose, tip=tip, joints=joints, gm=gm, content=data, csv_sha256=digest)


_LOADED: dict = {}


def load(path, flag: str = "--mission") -> MissionFile:
    """The MissionFile of a mission TOML given to `flag` (read by `files.read_toml`: a missing,
    binary or other-kind file is refused there; parsed once per file version in the process)."""
    from .files import read_toml
    p = Path(path)
    key = (str(p.resolve()), *((p.stat().st_mtime_ns, p.stat().st_size) if p.is_file() else ()))
    if key not in _LOADED or len(key) == 1:
        _LOADED[key] = parse_data(read_toml(path, "mission", flag), str(path), str(p.resolve().parent))
    return _LOADED[key]
