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

from .cli import UsageError, resolve_model
from .output import out_dir, write_json, write_manifest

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
J_NAMES = [f"J{i}" for i in range(1, 9)]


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
    spec) -> (J (B, 8), diverged (B,)), the B samples vmapped. The gains are not batched, so
    the switch picks one controller per call as a real branch; one program serves every
    controller (one per planner structure in the process)."""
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
        return J, carry.diverged
    _PROGRAMS[key] = jax.jit(jax.vmap(one, in_axes=(0, 0) + (None,) * 7))
    return _PROGRAMS[key]


def run(args) -> int:
    import jax
    import jax.numpy as jnp
    from uvms_jax import scenarios
    from .batch import shard_leading
    from .devices import batch_mesh, fetch, replicate
    from .mission import CONTROLLERS, build, switch_gains
    unc, mc = read_spec(args.uncertainty)
    samples = args.samples if args.samples is not None else mc.get("samples", 64)
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise UsageError(f"--samples must be a positive integer, got {samples!r}")
    failure = dict(DEFAULT_FAILURE if args.uncertainty is None else mc.get("failure", {}))
    for k, thr in failure.items():
        if k not in J_NAMES or isinstance(thr, bool) or not isinstance(thr, (int, float)) or not math.isfinite(thr):
            raise UsageError(f"[montecarlo.failure].{k}: expected J1..J8 = a finite threshold")
    ctrls = controllers_of(args, CONTROLLERS)
    seed = args.seed if args.seed is not None else int(mc.get("seed", 0))
    if args.chunk < 1:
        raise UsageError(f"--chunk must be >= 1, got {args.chunk}")
    dtype = jnp.float64 if args.x64 else jnp.float32
    base = resolve_model(args)
    out = out_dir(args, "runs/montecarlo")
    say = (lambda *a: None) if args.quiet else print

    rng = np.random.default_rng(seed)
    values = draw_model_values(unc, samples, rng)
    spec = scenarios.DisturbanceSpec(**{k: unc[k][1]["value"] for k in DIST_KEYS if k in unc})
    keys = jax.random.split(jax.random.PRNGKey(seed), samples)
    header = ["sample", "controller"] + value_columns(values) + J_NAMES + ["loss", "diverged", "failed"]
    resolved = {"scenario": args.scenario, "controllers": ctrls, "gains": args.gains, "duration": args.duration,
                "samples": samples, "seed": seed, "model": base.name, "x64": bool(args.x64),
                "current_model": args.current_model or "fossen",
                "failure": failure, "uncertainty": {k: [v[0], v[1]] for k, v in unc.items()}}
    csv_path, man_path = out / "samples.csv", out / "manifest.json"
    done = _resume(csv_path, man_path, resolved, header)
    write_manifest(out, args, {"resolved": resolved, "chunk": args.chunk, "complete": False})
    if done == 0:
        _append(csv_path, [",".join(header)])
    chunk = min(args.chunk, samples)
    mesh = batch_mesh(chunk)          # the samples of a chunk are sharded over the devices
    missions = {c: build(base, args.scenario, c, args.gains, args.duration, dtype, args.current_model)
                for c in CONTROLLERS}
    m = missions[ctrls[0]]
    prog = program(m.planner)         # one program for every controller (the gains pick it)
    shared = replicate((m.scenario, m.model, m.nominal, m.q0, m.planner_params, spec), mesh)
    row = 0
    for c in ctrls:
        if row + samples <= done:            # this controller is already complete
            row += samples
            continue
        gains = replicate(switch_gains(missions, c), mesh)
        for lo in range(0, samples, chunk):
            hi = min(lo + chunk, samples)
            if row + hi <= done:
                continue
            idx = np.minimum(np.arange(lo, lo + chunk), samples - 1)   # pad to one program size
            vals_c = shard_leading({k: np.asarray(v[idx], jnp.dtype(dtype)) for k, v in values.items()}, mesh)
            J, div = fetch(prog(vals_c, shard_leading(np.asarray(keys)[idx], mesh), gains, *shared))
            J, div = np.asarray(J, float)[: hi - lo], np.asarray(div, bool)[: hi - lo]
            _, failed, loss = summarise(J, div, failure)
            lines = [",".join(_cell(x) for x in [i, c] + value_cells(values, i) + list(J[i - lo])
                              + [float(loss[i - lo]), bool(div[i - lo]), bool(failed[i - lo])])
                     for i in range(lo, hi) if row + i >= done]
            _append(csv_path, lines)
            say(f"  {c}: samples {hi}/{samples}")
        row += samples
    rows = _read(csv_path)
    by_ctrl = {}
    for c in ctrls:
        sel = [r for r in rows if r["controller"] == c]
        J = np.array([[float(r[n]) for n in J_NAMES] for r in sel])
        div = np.array([r["diverged"] == "true" for r in sel])
        by_ctrl[c], _, _ = summarise(J, div, failure)
        s_ = by_ctrl[c]
        say(f"  {c}: failure rate {s_['failure_rate']:.3f}, diverged {s_['diverged']}/{samples}, "
            f"loss q50 {s_['loss']['q50']}, J7 q95 {s_['J7']['q95']}")
    write_json(out / "summary.json", {**by_ctrl[ctrls[0]], "controller": ctrls[0], "by_controller": by_ctrl})
    write_manifest(out, args, {"resolved": resolved, "chunk": args.chunk, "complete": True})
    _boxplots(out, rows, ctrls)
    say(f"wrote {out}/samples.csv, summary.json, boxplots.png")
    return 0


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


def _cell(x):
    if isinstance(x, bool):
        return str(x).lower()
    if isinstance(x, (float, np.floating)):
        return repr(float(x))
    return str(x)


def _append(path, lines):
    """Append whole lines and flush them to disk (a kill loses at most the chunk in flight)."""
    import os
    if not lines:
        return
    with open(path, "a") as f:
        f.write("\n".join(lines) + "\n")
        f.flush()
        os.fsync(f.fileno())


def _read(path):
    import csv
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _resume(csv_path, man_path, resolved, header) -> int:
    """Rows already written by an identical earlier run (0: start afresh). A different run
    in the same directory is an error, so nothing partial is trusted."""
    import json
    if not csv_path.exists():
        return 0
    try:
        old = json.loads(man_path.read_text()).get("resolved")
    except (FileNotFoundError, ValueError):
        old = None
    if old != json.loads(json.dumps(resolved)):
        raise UsageError(f"{csv_path.parent}: holds a different Monte Carlo run; use a new --out")
    text = csv_path.read_text()
    lines = text.split("\n")
    complete = lines[:-1]      # the text after the last newline is empty or a half-written line
    if not complete or complete[0] != ",".join(header):
        raise UsageError(f"{csv_path}: unexpected header; use a new --out")
    csv_path.write_text("\n".join(complete) + "\n")
    return len(complete) - 1


def _boxplots(out, rows, ctrls):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 4, figsize=(13, 3.5))
    for ax, name in zip(axes, ["loss", "J3", "J7", "J8"]):
        data = [[float(r[name]) for r in rows if r["controller"] == c and r["diverged"] != "true"] for c in ctrls]
        ax.boxplot(data, tick_labels=ctrls)
        ax.set_title(name)
        ax.grid(alpha=0.3)
    fig.suptitle("Monte Carlo: distributions over samples (diverged samples left out)")
    fig.tight_layout()
    fig.savefig(out / "boxplots.png", dpi=110)
    plt.close(fig)
