"""The batch engine: gain sets x seeds of one mission in one compiled program.

    for rows in evaluate(mission, table, columns, seeds, chunk, spec=None, seed0=0):
        ...   # a list of dicts, one per gain set of the chunk (padding dropped)

A chunk's gains pytree is `mission.gains` with the swept columns written into the vehicle
gains (leading batch axis of size `chunk`); the last chunk is padded to `chunk` by
repeating its last set, so one program serves every chunk. The program is

    jit(vmap(vmap(run_one, in_axes=(None, 0)), in_axes=(0, None)))   # gain sets x seeds

with running metrics only (record=False); seed s is `scenarios.draw(scn, PRNGKey(seed0 + s),
spec)` (default spec: the deterministic case). The mission's sensors spec (`Mission.sensors`)
is an argument shared by every lane (not vmapped): its noise follows each lane's seed. The gain axis is sharded over the devices
(`Mesh` + `NamedSharding`, the largest device count dividing the chunk). Compiled
programs are cached per mission structure, chunk and seed count within the process.

Statistics per gain set are over the NON-diverged seeds (NaN when all diverged):
J{i}_mean/std/worst (worst = max), loss = J1 + ... + J6 likewise, `diverged` = count of
diverged seeds, `settled` = count of settled seeds (`uvms_jax.health`), sat_<actuator>_mean
= the mean fraction of the mission each actuator was saturated, and for the proposed
controller margin_1..3, r_star of stability.margins with the mission's nominal M̂ and its
estimate's health: theta_error_<i>_mean (Θ̂_g − Θ_g at the end), theta_drift_mean/_worst and
theta_drifted = count of seeds whose estimate drifted (`uvms_jax.health`).
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

from ..columns import J_NAMES, MARGINS
TRACES = {"count": 0}          # incremented each time the batch program is traced (tests)
_PROGRAMS: dict = {}
_COL = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


THETA_STATS = [f"theta_error_{i}_mean" for i in range(1, 5)] + ["theta_drift_mean", "theta_drift_worst",
                                                                 "theta_drifted"]     # the proposed controller's


def stat_columns(controller: str, actuators=()) -> list:
    """The statistics columns of a gain set's row; `actuators`: `health.actuator_names(model)`."""
    cols = [f"{j}_mean" for j in J_NAMES] + [f"{j}_std" for j in J_NAMES] + [f"{j}_worst" for j in J_NAMES]
    cols += ["loss_mean", "loss_std", "loss_worst"] + THETA_STATS * (controller == "proposed") + ["diverged", "settled"]
    cols += [f"sat_{a}_mean" for a in actuators]
    if controller == "proposed":
        cols += MARGINS
    return cols


def gains_chunk(vehicle, rows: np.ndarray, columns):
    """`vehicle` gains with a leading batch axis len(rows), the columns written in order."""
    import jax.numpy as jnp
    B = rows.shape[0]
    new = {}
    for f in dataclasses.fields(vehicle):
        v = np.asarray(getattr(vehicle, f.name))
        new[f.name] = np.array(np.broadcast_to(v, (B,) + v.shape), dtype=np.float64)
    for j, col in enumerate(columns):
        m = _COL.match(col)
        name, idx = m.group(1), m.group(2)
        a = new[name]
        if idx is None:
            a[...] = rows[:, j].reshape((B,) + (1,) * (a.ndim - 1))
        else:
            a[:, int(idx)] = rows[:, j]
    dt = {f.name: jnp.asarray(getattr(vehicle, f.name)).dtype for f in dataclasses.fields(vehicle)}
    return dataclasses.replace(vehicle, **{k: jnp.asarray(a, dt[k]) for k, a in new.items()})


def _key(mission, chunk, n_seeds, has_spec):
    import jax
    scn = mission.scenario
    dtype = str(np.asarray(mission.model.vehicle.mass).dtype)
    from .mission import sensor_structure
    return (mission.model.name, mission.model.n_joints, mission.name, mission.controller_name,
            scn.kind, float(scn.dt), float(scn.duration), int(scn.substeps), int(scn.delay), dtype, chunk,
            n_seeds, has_spec, jax.device_count(), jax.tree_util.tree_structure(mission.gains),
            mission.planner is not None, sensor_structure(mission.sensors, scn.dt))


def program(mission, chunk, n_seeds, has_spec=False):
    """The jitted batch program of this mission's structure (cached)."""
    key = _key(mission, chunk, n_seeds, has_spec)
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    import jax
    from uvms_jax import stability
    from uvms_jax.controllers import common
    from uvms_jax.rollout import simulate
    controller, planner = mission.controller, mission.planner
    proposed = mission.controller_name == "proposed"

    def fn(vehicle, joints, dists, scn, model, nominal, q0, planner_params, sensors):
        TRACES["count"] += 1

        def run_one(v, dist):
            g = common.Combined(vehicle=v, joints=joints)
            J, carry, _ = simulate(model, controller, g, nominal, scn, dist, record=False, q0=q0,
                                   planner=planner, planner_params=planner_params, sensors=sensors)
            return J, carry.diverged, carry.health
        J, div, h = jax.vmap(jax.vmap(run_one, in_axes=(None, 0)), in_axes=(0, None))(vehicle, dists)
        if proposed:
            mg = jax.vmap(lambda v: stability.margins(v, nominal.M_hat))(vehicle)
            marg = jax.numpy.stack([mg.m_1, mg.m_2, mg.m_3, mg.r_star], axis=1)
        else:
            marg = jax.numpy.zeros((J.shape[0], 0), J.dtype)
        return J, div, marg, h

    prog = jax.jit(fn)
    _PROGRAMS[key] = prog
    return prog


def draws(mission, seeds: int, seed0: int = 0, spec=None):
    import jax
    from uvms_jax import scenarios
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(seed0, seed0 + seeds))
    return jax.vmap(lambda k: scenarios.draw(mission.scenario, k, spec))(keys)


def stats(J: np.ndarray, div: np.ndarray, h=None, steps=1, actuators=(), adaptive=False) -> dict:
    """Per-gain-set statistics of J (B, S, 8), div (B, S) over the non-diverged seeds; with
    the health accumulators h (B, S, n_act + 7) also `settled` and sat_<actuator>_mean, and
    with `adaptive` (the proposed controller) THETA_STATS."""
    J = np.asarray(J, np.float64)
    ok = ~np.asarray(div, bool)
    vals = np.concatenate([J, J[..., :6].sum(-1, keepdims=True)], axis=-1)      # (B, S, 9)
    masked = np.where(ok[..., None], vals, np.nan)
    n = ok.sum(1)[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.where(ok[..., None], vals, 0.0).sum(1)
        mean = np.where(n > 0, s / np.maximum(n, 1), np.nan)
        var = np.where(ok[..., None], (vals - mean[:, None]) ** 2, 0.0).sum(1) / np.maximum(n, 1)
        std = np.where(n > 0, np.sqrt(var), np.nan)
        worst = np.where(n > 0, np.nanmax(np.where(ok[..., None], masked, -np.inf), axis=1), np.nan)
    out = {}
    for i, j in enumerate(J_NAMES + ["loss"]):
        out[f"{j}_mean"], out[f"{j}_std"], out[f"{j}_worst"] = mean[:, i], std[:, i], worst[:, i]
    out["diverged"] = (~ok).sum(1)
    if h is not None:
        from uvms_jax import health
        h = np.moveaxis(np.asarray(h, np.float64), -1, 0)                    # (n_act + 2, B, S)
        out["settled"] = health.settled(h, ~ok).sum(1)
        sat = health.saturation_fraction(h, steps)                         # (n_act, B, S)
        with np.errstate(invalid="ignore"):
            sat_mean = np.where(ok, sat, 0.0).sum(-1) / np.where(n[:, 0] > 0, n[:, 0], np.nan)
        for a, v in zip(actuators, sat_mean):
            out[f"sat_{a}_mean"] = v
        if adaptive:
            err, drift = health.estimate_error(h)                              # (4, B, S), (B, S)
            with np.errstate(invalid="ignore"):
                mean = lambda x: np.where(ok, x, 0.0).sum(-1) / np.where(n[:, 0] > 0, n[:, 0], np.nan)
                for i, e in enumerate(err):
                    out[f"theta_error_{i + 1}_mean"] = mean(e)
                out["theta_drift_mean"] = mean(drift)
                out["theta_drift_worst"] = np.where(n[:, 0] > 0, np.where(ok, drift, -np.inf).max(-1), np.nan)
            out["theta_drifted"] = (ok & health.drifted(h)).sum(1)
    return out


def evaluate(mission, gain_table, columns, seeds: int, chunk: int, spec=None, seed0: int = 0,
             start: int = 0, on_compile=None):
    """Yield (first_row_index, rows) per chunk from row `start` on; rows is a list of dicts
    (swept columns, then `stat_columns`). The program is compiled (or loaded from the
    cache) before the first chunk: `on_compile(None)` is called before, `on_compile(seconds)`
    after, so progress can tell compiling from running."""
    import time
    from .devices import batch_mesh, fetch, replicate, shard_leading
    table = np.asarray(gain_table, np.float64)
    N = table.shape[0]
    mesh = batch_mesh(chunk)
    prog = program(mission, chunk, seeds, spec is not None)
    rep = replicate((mission.gains.joints, draws(mission, seeds, seed0, spec), mission.scenario,
                     mission.model, mission.nominal, mission.q0, mission.planner_params, mission.sensors), mesh)
    from uvms_jax import health
    actuators = health.actuator_names(mission.model)
    cols = stat_columns(mission.controller_name, actuators)
    steps = int(mission.scenario.steps)
    exe = None
    for lo in range(start, N, chunk):
        rows = table[lo:lo + chunk]
        b = rows.shape[0]
        if b < chunk:
            rows = np.concatenate([rows, np.repeat(rows[-1:], chunk - b, axis=0)])
        vehicle = shard_leading(gains_chunk(mission.gains.vehicle, rows, columns), mesh)
        if exe is None:
            on_compile and on_compile(None)
            t0 = time.perf_counter()
            exe = prog.lower(vehicle, *rep).compile()
            on_compile and on_compile(time.perf_counter() - t0)
        J, div, marg, h = fetch(exe(vehicle, *rep))
        st = stats(J[:b], div[:b], h[:b], steps, actuators, mission.controller_name == "proposed")
        marg = np.asarray(marg[:b], np.float64)
        out = []
        for r in range(b):
            row = {c: float(table[lo + r, j]) for j, c in enumerate(columns)}
            for c in cols:
                if c in st:
                    row[c] = int(st[c][r]) if c in ("diverged", "settled", "theta_drifted") else float(st[c][r])
                else:
                    row[c] = float(marg[r, MARGINS.index(c)])
            out.append(row)
        yield lo, out
