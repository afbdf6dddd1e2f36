"""`uvms montecarlo`: one gain set (per controller) under sampled uncertainty.

An uncertainty spec (TOML) names a distribution per quantity::

    [montecarlo]
    samples = 64            # overridden by --samples
    seed = 0
    [montecarlo.failure]    # a sample fails if it diverged or any listed index exceeds its threshold
    J7 = 1.5
    [uncertainty.mass_scale]          # every mass and rigid inertia (vehicle and links) x s
    dist = "uniform"
    low = 0.95
    high = 1.05

Quantities (model): mass_scale, added_mass_scale, damping_scale (vehicle D_L, D_Q and link
drag), com_shift, cob_shift (vehicle, metres: the distribution is drawn independently
for each of the three axes, samples.csv columns NAME_x, NAME_y, NAME_z), payload (kg at
the end effector, added to the last link); (disturbance, see
`uvms_jax.scenarios.DisturbanceSpec`): current_scale, current_phase, gm_sigma,
noise_pos, noise_att, noise_lin_vel, noise_ang_vel, noise_q, noise_qd, init_pos,
init_att — these are spreads, given as `value = x`. Distributions: uniform(low, high),
normal(mean, std), lognormal(mean, sigma) (of the log), fixed(value). Without a file the
DEFAULT below is used. All controllers see the same draws. --controllers (or its
synonym --controller) names the controllers, comma-separated (default proposed).

Writes samples.csv (one row per sample and controller: the drawn values and J1..J8,
loss, diverged, failed), appended and flushed per chunk of --chunk samples so a rerun
of the same command resumes; summary.json (the contract layout for the first
controller, and `by_controller` for all; diverged samples are counted, never averaged)
and boxplots.png.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from pathlib import Path

import numpy as np

from .cli import resolve_model
from .columns import J_NAMES
from .errors import UsageError
from .plots import montecarlo_boxplots as _boxplots

MODEL_KEYS = ("mass_scale", "added_mass_scale", "damping_scale", "com_shift", "cob_shift", "payload")
VECTOR_KEYS = ("com_shift", "cob_shift")       # drawn per axis: (samples, 3)
DIST_KEYS = ("current_scale", "current_phase", "current_yaw", "gm_sigma", "noise_pos", "noise_att", "noise_lin_vel",
             "noise_ang_vel", "noise_q", "noise_qd", "init_pos", "init_att")

DEFAULT = {
    "mass_scale": {"dist": "uniform", "low": 0.95, "high": 1.05},
    "added_mass_scale": {"dist": "uniform", "low": 0.8, "high": 1.2},
    "damping_scale": {"dist": "uniform", "low": 0.7, "high": 1.3},
    "com_shift": {"dist": "normal", "mean": 0.0, "std": 0.005},
    "payload": {"dist": "uniform", "low": 0.0, "high": 20.0},
    "current_scale": {"value": 0.2},
    "current_phase": {"value": 0.5},
    "current_yaw": {"value": 0.3},
    "noise_pos": {"value": 0.005},
    "noise_att": {"value": 0.002},
    "init_pos": {"value": 0.1},
}
DEFAULT_FAILURE = {"J7": 2.0}


def _dist(name, spec):
    where = f"[uncertainty.{name}]"
    if not isinstance(spec, dict):
        raise UsageError(f"{where}: expected a table")
    kind = spec.get("dist", "fixed")
    keys = {"uniform": ("low", "high"), "normal": ("mean", "std"), "lognormal": ("mean", "sigma"),
            "fixed": ("value",)}
    if kind not in keys:
        raise UsageError(f"{where}.dist: unknown distribution {kind!r} (uniform, normal, lognormal, fixed)")
    for k in spec:
        if k != "dist" and k not in keys[kind]:
            raise UsageError(f"{where}.{k}: unknown key for {kind} (expected {', '.join(keys[kind])})")
    vals = {}
    for k in keys[kind]:
        v = spec.get(k)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise UsageError(f"{where}.{k}: expected a finite number, got {v!r}")
        vals[k] = float(v)
    if kind == "uniform" and not vals["low"] < vals["high"]:
        raise UsageError(f"{where}: low must be < high")
    if kind in ("normal", "lognormal") and vals.get("std", vals.get("sigma")) < 0:
        raise UsageError(f"{where}: the spread must be >= 0")
    if name in DIST_KEYS and (kind != "fixed" or vals["value"] < 0):
        raise UsageError(f"{where}: a disturbance spread is given as value = x >= 0")
    return kind, vals


def read_spec(path):
    """(uncertainty {name: (kind, vals)}, montecarlo settings dict) from a TOML file (or defaults)."""
    if path is None:
        raw, mc = DEFAULT, {}
    else:
        try:
            data = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise UsageError(f"{path}: no such uncertainty file") from None
        except tomllib.TOMLDecodeError as e:
            raise UsageError(f"{path}: malformed TOML ({e})") from None
        for k in data:
            if k not in ("uncertainty", "montecarlo"):
                raise UsageError(f"{path}: unknown table [{k}] (expected uncertainty, montecarlo)")
        raw, mc = data.get("uncertainty", {}), data.get("montecarlo", {})
    out = {}
    for name, spec in raw.items():
        if name not in MODEL_KEYS + DIST_KEYS:
            raise UsageError(f"[uncertainty.{name}]: unknown quantity (expected {', '.join(MODEL_KEYS + DIST_KEYS)})")
        out[name] = _dist(name, spec)
    return out, mc


def draw_model_values(unc, samples, rng):
    """{name: array} for the model quantities: (samples,) for the scalars, (samples, 3) for
    com_shift and cob_shift (each axis an independent draw of the same distribution)."""
    vals = {}
    for name in MODEL_KEYS:
        if name not in unc:
            continue
        kind, v = unc[name]
        shape = (samples, 3) if name in VECTOR_KEYS else (samples,)
        if kind == "uniform":
            vals[name] = rng.uniform(v["low"], v["high"], shape)
        elif kind == "normal":
            vals[name] = rng.normal(v["mean"], v["std"], shape)
        elif kind == "lognormal":
            vals[name] = np.exp(rng.normal(v["mean"], v["sigma"], shape))
        else:
            vals[name] = np.full(shape, v["value"])
    return vals


def value_columns(values):
    """samples.csv column names of the drawn values (NAME_x/_y/_z for the per-axis shifts)."""
    cols = []
    for k, v in values.items():
        cols += [f"{k}_{a}" for a in "xyz"] if np.ndim(v) == 2 else [k]
    return cols


def value_cells(values, i):
    """The drawn values of sample i, in the order of value_columns."""
    return [float(x) for v in values.values() for x in np.ravel(v[i])]


def disturbance_spec(path, command):
    """The DisturbanceSpec of an uncertainty file's disturbance quantities, for commands
    that sample disturbances only (a model quantity in the file is a UsageError); path
    None: the default spec's disturbance spreads."""
    from uvms_jax import scenarios
    unc, _ = read_spec(path)
    model = [k for k in unc if k in MODEL_KEYS]
    if path is not None and model:
        raise UsageError(f"{path}: {command} samples disturbances only; {model[0]} is for uvms montecarlo")
    return scenarios.DisturbanceSpec(**{k: unc[k][1]["value"] for k in DIST_KEYS if k in unc})


def perturb(model, v):
    """The model with one draw `v` ({name: scalar}; com_shift, cob_shift: scalar or (3,),
    a vehicle-frame offset) applied; pure JAX (vmappable)."""
    import jax.numpy as jnp
    veh, arm = model.vehicle, model.arm
    ms = v.get("mass_scale", 1.0)
    am = v.get("added_mass_scale", 1.0)
    ds = v.get("damping_scale", 1.0)
    veh = dataclasses.replace(
        veh, mass=veh.mass * ms, inertia=veh.inertia * ms, weight=veh.weight * ms,
        added_mass=veh.added_mass * am, damping_linear=veh.damping_linear * ds,
        damping_quadratic=veh.damping_quadratic * ds,
        com=veh.com + jnp.broadcast_to(jnp.asarray(v.get("com_shift", 0.0), veh.com.dtype), (3,)),
        cob=veh.cob + jnp.broadcast_to(jnp.asarray(v.get("cob_shift", 0.0), veh.cob.dtype), (3,)))
    mass = arm.mass * ms
    inertia = arm.inertia * ms
    com = arm.com
    if model.n_joints and "payload" in v:
        # a point payload at the tool point, folded into the last link (parallel axes)
        mp = v["payload"]
        m_last, c_last = mass[-1], com[-1]
        r = arm.tool_p
        m_new = m_last + mp
        c_new = (m_last * c_last + mp * r) / m_new
        def pa(m, d):     # point-mass inertia about a point at offset d: m (|d|² I − d dᵀ)
            return m * (jnp.dot(d, d) * jnp.eye(3, dtype=d.dtype) - jnp.outer(d, d))
        I_new = inertia[-1] + pa(m_last, c_last - c_new) + pa(mp, r - c_new)
        mass, com, inertia = mass.at[-1].set(m_new), com.at[-1].set(c_new), inertia.at[-1].set(I_new)
    arm = dataclasses.replace(arm, mass=mass, inertia=inertia, com=com, added_mass=arm.added_mass * am,
                              drag_linear=arm.drag_linear * ds, drag_quadratic=arm.drag_quadratic * ds,
                              drag_quadratic_norm=arm.drag_quadratic_norm * ds)
    return dataclasses.replace(model, vehicle=veh, arm=arm)


def _stats(x):
    x = np.asarray(x, float)
    if x.size == 0:
        return {k: None for k in ("mean", "std", "q05", "q50", "q95", "worst")}
    return {"mean": float(x.mean()), "std": float(x.std()), "q05": float(np.quantile(x, 0.05)),
            "q50": float(np.quantile(x, 0.5)), "q95": float(np.quantile(x, 0.95)), "worst": float(x.max())}


def summarise(J, diverged, failure):
    """Contract layout: {J1..J8, loss: stats over non-diverged samples}, failure_rate, samples, diverged."""
    J = np.asarray(J, float)
    ok = ~np.asarray(diverged, bool)
    loss = J[:, :6].sum(axis=1)
    failed = ~ok
    for name, thr in failure.items():
        failed |= J[:, J_NAMES.index(name)] > thr
    out = {n: _stats(J[ok, i]) for i, n in enumerate(J_NAMES)}
    out["loss"] = _stats(loss[ok])
    out.update(failure_rate=float(failed.mean()), samples=int(len(J)), diverged=int((~ok).sum()),
               failure_thresholds=failure)
    return out, failed, loss


_PROGRAMS: dict = {}


def program(planner):
    """The jitted Monte Carlo program: (model values (B, ...), keys (B, 2), gains of
    `mission.switch_controller()`, scenario, model, nominal, q0, planner params, disturbance
    spec) -> (J (B, 8), diverged (B,), health (B, n_act + 2)), the B samples vmapped. The
    gains are not batched, so the switch picks one controller per call as a real branch; one
    program serves every controller (one per planner structure in the process)."""
    key = planner is not None
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    import jax
    from uvms_jax import scenarios
    from uvms_jax.rollout import simulate
    from .mission import switch_controller
    controller = switch_controller()

    def one(v, k, gains, scn, model, nominal, q0, planner_params, spec):
        d = scenarios.draw(scn, k, spec)
        J, carry, _ = simulate(perturb(model, v), controller, gains, nominal, scn, d, q0=q0, planner=planner,
                               planner_params=planner_params)
        return J, carry.diverged, carry.health
    _PROGRAMS[key] = jax.jit(jax.vmap(one, in_axes=(0, 0) + (None,) * 7))
    return _PROGRAMS[key]


@dataclasses.dataclass
class Study:
    """A Monte Carlo study as the flags and the spec define it (host-side, validated)."""
    unc: dict                 # {quantity: (distribution, parameters)}
    samples: int
    seed: int
    failure: dict             # {J name: threshold}
    controllers: list

    @staticmethod
    def from_args(args) -> "Study":
        from .mission import CONTROLLERS
        unc, mc = read_spec(args.uncertainty)
        samples = args.samples if args.samples is not None else mc.get("samples", 64)
        if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
            raise UsageError(f"--samples must be a positive integer, got {samples!r}")
        failure = dict(DEFAULT_FAILURE if args.uncertainty is None else mc.get("failure", {}))
        for k, thr in failure.items():
            if k not in J_NAMES or isinstance(thr, bool) or not isinstance(thr, (int, float)) or not math.isfinite(thr):
                raise UsageError(f"[montecarlo.failure].{k}: expected J1..J8 = a finite threshold")
        if args.chunk < 1:
            raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
        seed = args.seed if args.seed is not None else int(mc.get("seed", 0))
        return Study(unc, samples, seed, failure, controllers_of(args, CONTROLLERS))

    def resolved(self, args, model) -> dict:
        return {"scenario": args.scenario, "controllers": self.controllers, "gains": args.gains,
                "duration": args.duration, "samples": self.samples, "seed": self.seed, "model": model.name,
                "x64": bool(args.x64), "current_model": args.current_model or "fossen", "failure": self.failure,
                "uncertainty": {k: [v[0], v[1]] for k, v in self.unc.items()}}


def _chunks(study, missions, values, spec, chunk, done, dtype):
    """Yield (controller, lo, hi, J (b, 8), diverged (b,), health (b, n_act + 2)) per chunk of
    samples not yet among the `done` rows, every controller in turn on the same draws."""
    import jax
    import jax.numpy as jnp
    from .batch import shard_leading
    from .devices import batch_mesh, fetch, replicate
    from .mission import switch_gains
    samples = study.samples
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(study.seed), samples))
    mesh = batch_mesh(chunk)          # the samples of a chunk are sharded over the devices
    m = missions[study.controllers[0]]
    prog = program(m.planner)         # one program for every controller (the gains pick it)
    shared = replicate((m.scenario, m.model, m.nominal, m.q0, m.planner_params, spec), mesh)
    for row, c in zip(range(0, samples * len(study.controllers), samples), study.controllers):
        if row + samples <= done:            # this controller is already complete
            continue
        gains = replicate(switch_gains(missions, c), mesh)
        for lo in range(0, samples, chunk):
            hi = min(lo + chunk, samples)
            if row + hi <= done:
                continue
            idx = np.minimum(np.arange(lo, lo + chunk), samples - 1)   # pad to one program size
            vals = shard_leading({k: np.asarray(v[idx], jnp.dtype(dtype)) for k, v in values.items()}, mesh)
            J, div, h = fetch(prog(vals, shard_leading(keys[idx], mesh), gains, *shared))
            first = max(lo, done - row)
            yield c, first, hi, (np.asarray(J, float)[first - lo: hi - lo], np.asarray(div, bool)[first - lo: hi - lo],
                                 np.asarray(h, float)[first - lo: hi - lo])


def run(args) -> int:
    import jax.numpy as jnp
    from uvms_jax import health, scenarios
    from .columns import TAIL, health_cells, sat_columns, settle_tolerance, write_units
    from .gains import as_tables
    from .mission import CONTROLLERS, build
    from .output import model_info, run_info
    from .store import Store, check_out
    study = Study.from_args(args)
    out = check_out(args.out or "runs/montecarlo")
    say = (lambda *a: None) if args.quiet else (lambda *a: print(*a, flush=True))
    with Store.open(out, "montecarlo") as store:
        dtype = jnp.float64 if args.x64 else jnp.float32
        base = resolve_model(args)
        values = draw_model_values(study.unc, study.samples, np.random.default_rng(study.seed))
        spec = scenarios.DisturbanceSpec(**{k: study.unc[k][1]["value"] for k in DIST_KEYS if k in study.unc})
        missions = {c: build(base, args.scenario, c, args.gains, args.duration, dtype, args.current_model)
                    for c in CONTROLLERS}
        actuators = health.actuator_names(missions[study.controllers[0]].model)
        flags = ["settled"] + sat_columns(actuators) + TAIL             # health_cells' keys
        header = ["sample", "controller"] + value_columns(values) + J_NAMES + ["loss", "diverged", "failed"] + flags
        store.resolved = study.resolved(args, base)
        done = store.table("samples.csv", header)
        gains = {c: as_tables({c: missions[c].gains.vehicle, "joints": missions[c].gains.joints})
                 for c in study.controllers}
        manifest = {**model_info(args, base), "gains": gains, "chunk": args.chunk,
                    "settle_tolerance": settle_tolerance(),
                    **run_info(args), "complete": False}
        store.write_manifest(manifest)
        write_units(out, {"samples.csv": header})
        steps = int(missions[study.controllers[0]].scenario.steps)
        say(f"uvms montecarlo: {study.samples} samples x {', '.join(study.controllers)} on {args.scenario}"
            + (f"; resuming after row {done}" if done else "") + "; compiling (or loading from the cache) ...")
        for c, lo, hi, (J, div, h) in _chunks(study, missions, values, spec, min(args.chunk, study.samples),
                                              done, dtype):
            _, failed, loss = summarise(J, div, study.failure)
            rows = []
            for i in range(hi - lo):
                hc = health_cells(h[i], div[i], steps, actuators)
                rows.append([lo + i, c] + value_cells(values, lo + i) + list(J[i])
                            + [float(loss[i]), bool(div[i]), bool(failed[i])] + [hc[k] for k in flags])
            store.append("samples.csv", rows)
            say(f"  {c}: samples {hi}/{study.samples}")
        _finish(store, study, manifest, say)
    return 0


def _finish(store, study, manifest, say):
    """summary.json, boxplots.png and the complete manifest from samples.csv."""
    from .output import write_json
    out = store.path
    rows = _read(out / "samples.csv")
    by_ctrl = {}
    for c in study.controllers:
        sel = [r for r in rows if r["controller"] == c]
        J = np.array([[float(r[n]) for n in J_NAMES] for r in sel])
        div = np.array([r["diverged"] == "true" for r in sel])
        by_ctrl[c], _, _ = summarise(J, div, study.failure)
        by_ctrl[c]["settled"] = int(sum(r["settled"] == "true" for r in sel))
        s_ = by_ctrl[c]
        say(f"  {c}: failure rate {s_['failure_rate']:.3f}, diverged {s_['diverged']}/{study.samples}, "
            f"settled {s_['settled']}/{study.samples}, loss q50 {s_['loss']['q50']}, J7 q95 {s_['J7']['q95']}")
    c0 = study.controllers[0]
    write_json(out / "summary.json", {**by_ctrl[c0], "controller": c0, "by_controller": by_ctrl})
    manifest["complete"] = True
    store.write_manifest(manifest)
    _boxplots(out, rows, study.controllers)
    say(f"wrote {out}/samples.csv, summary.json, boxplots.png")


def controllers_of(args, known):
    """The controllers named by --controllers or its synonym --controller (comma-separated;
    default proposed); giving both, naming none, an unknown name or a repeat is a UsageError."""
    given = [(f, getattr(args, f.lstrip("-").replace("-", "_"), None)) for f in ("--controllers", "--controller")]
    given = [(f, v) for f, v in given if v is not None]
    if len(given) == 2:
        raise UsageError("give --controllers or --controller (the same flag), not both")
    flag, text = given[0] if given else ("--controllers", "proposed")
    ctrls = [c.strip() for c in text.split(",") if c.strip()]
    if not ctrls:
        raise UsageError(f"{flag}: name at least one controller (choose from {', '.join(known)})")
    for c in ctrls:
        if c not in known:
            raise UsageError(f"{flag}: unknown controller {c!r} (choose from {', '.join(known)})")
    if len(set(ctrls)) != len(ctrls):
        raise UsageError(f"{flag}: a controller is named twice ({text})")
    return ctrls


def _read(path):
    import csv
    with open(path, newline="") as f:
        return list(csv.DictReader(f))

