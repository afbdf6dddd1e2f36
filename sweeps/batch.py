"""The batch engine: gain sets x seeds of one mission in one compiled program.

    for rows in evaluate(mission, table, columns, seeds, chunk, spec=None, seed0=0):
        ...   # a list of dicts, one per gain set of the chunk (padding dropped)

A chunk's gains pytree is `mission.gains` with the swept columns written into the vehicle
gains (leading batch axis of size `chunk`); the last chunk is padded to `chunk` by
repeating its last set, so one program serves every chunk. The program is

    jit(vmap(vmap(run_one, in_axes=(None, 0)), in_axes=(0, None)))   # gain sets x seeds

with running metrics only (record=False); seed s is `scenarios.draw(scn, PRNGKey(seed0 + s),
spec)` (default spec: the deterministic case). The gain axis is sharded over the devices
(`Mesh` + `NamedSharding`, the largest device count dividing the chunk). Compiled
programs are cached per mission structure, chunk and seed count within the process.

Statistics per gain set are over the NON-diverged seeds (NaN when all diverged):
J{i}_mean/std/worst (worst = max), loss = J1 + ... + J6 likewise, `diverged` = count of
diverged seeds, and for the proposed controller margin_1..3, r_star of stability.margins
with the mission's nominal M̂.
"""

from __future__ import annotations

import dataclasses
import re

import numpy as np

J_NAMES = [f"J{i}" for i in range(1, 9)]
MARGINS = ["margin_1", "margin_2", "margin_3", "r_star"]
TRACES = {"count": 0}          # incremented each time the batch program is traced (tests)
_PROGRAMS: dict = {}
_COL = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def stat_columns(controller: str) -> list:
    cols = [f"{j}_mean" for j in J_NAMES] + [f"{j}_std" for j in J_NAMES] + [f"{j}_worst" for j in J_NAMES]
    cols += ["loss_mean", "loss_std", "loss_worst", "diverged"]
    if controller == "proposed":
        cols += MARGINS
    return cols


def shard_leading(tree, mesh):
    """Place every leaf with its FIRST axis split over the mesh's 'batch' axis."""
    import jax
    from jax.sharding import NamedSharding, PartitionSpec as P

    from .devices import place

    def put(x):
        ok = np.ndim(x) and x.shape[0] % mesh.size == 0
        return place(x, NamedSharding(mesh, P("batch") if ok else P()))
    return jax.tree_util.tree_map(put, tree)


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
    return (mission.model.name, mission.model.n_joints, mission.name, mission.controller_name,
            scn.kind, float(scn.dt), float(scn.duration), dtype, chunk, n_seeds, has_spec,
            jax.device_count(), jax.tree_util.tree_structure(mission.gains),
            mission.planner is not None)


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

    def fn(vehicle, joints, dists, scn, model, nominal, q0, planner_params):
        TRACES["count"] += 1

        def run_one(v, dist):
            g = common.Combined(vehicle=v, joints=joints)
            J, carry, _ = simulate(model, controller, g, nominal, scn, dist, record=False, q0=q0,
                                   planner=planner, planner_params=planner_params)
            return J, carry.diverged
        J, div = jax.vmap(jax.vmap(run_one, in_axes=(None, 0)), in_axes=(0, None))(vehicle, dists)
        if proposed:
            mg = jax.vmap(lambda v: stability.margins(v, nominal.M_hat))(vehicle)
            marg = jax.numpy.stack([mg.m_1, mg.m_2, mg.m_3, mg.r_star], axis=1)
        else:
            marg = jax.numpy.zeros((J.shape[0], 0), J.dtype)
        return J, div, marg

    prog = jax.jit(fn)
    _PROGRAMS[key] = prog
    return prog


def draws(mission, seeds: int, seed0: int = 0, spec=None):
    import jax
    from uvms_jax import scenarios
    keys = jax.vmap(jax.random.PRNGKey)(np.arange(seed0, seed0 + seeds))
    return jax.vmap(lambda k: scenarios.draw(mission.scenario, k, spec))(keys)


def stats(J: np.ndarray, div: np.ndarray) -> dict:
    """Per-gain-set statistics of J (B, S, 8), div (B, S) over the non-diverged seeds."""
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
    return out


def evaluate(mission, gain_table, columns, seeds: int, chunk: int, spec=None, seed0: int = 0,
             start: int = 0):
    """Yield (first_row_index, rows) per chunk from row `start` on; rows is a list of dicts
    (swept columns, then `stat_columns`)."""
    from .devices import batch_mesh, fetch, replicate
    table = np.asarray(gain_table, np.float64)
    N = table.shape[0]
    mesh = batch_mesh(chunk)
    prog = program(mission, chunk, seeds, spec is not None)
    rep = replicate((mission.gains.joints, draws(mission, seeds, seed0, spec), mission.scenario,
                     mission.model, mission.nominal, mission.q0, mission.planner_params), mesh)
    cols = stat_columns(mission.controller_name)
    for lo in range(start, N, chunk):
        rows = table[lo:lo + chunk]
        b = rows.shape[0]
        if b < chunk:
            rows = np.concatenate([rows, np.repeat(rows[-1:], chunk - b, axis=0)])
        vehicle = shard_leading(gains_chunk(mission.gains.vehicle, rows, columns), mesh)
        J, div, marg = fetch(prog(vehicle, *rep))
        st = stats(J[:b], div[:b])
        marg = np.asarray(marg[:b], np.float64)
        out = []
        for r in range(b):
            row = {c: float(table[lo + r, j]) for j, c in enumerate(columns)}
            for c in cols:
                if c in st:
                    row[c] = int(st[c][r]) if c == "diverged" else float(st[c][r])
                else:
                    row[c] = float(marg[r, MARGINS.index(c)])
            out.append(row)
        yield lo, out
