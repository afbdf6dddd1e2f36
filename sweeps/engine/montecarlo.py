"""The Monte Carlo engine: the samples of a study through one jitted program, chunk by chunk."""

from __future__ import annotations

import numpy as np

from ..columns import J_NAMES
from .mission import CONTROLLERS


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


def criterion(failure):
    """What counts as a failure, in words: 'diverged or J7 > 2 m' for {"J7": 2.0}."""
    from ..columns import unit
    return " or ".join(["diverged"] + [f"{n} > {thr:g} {unit(n)}" for n, thr in failure.items()])


_PROGRAMS: dict = {}


def program(planner, extra=()):
    """The jitted Monte Carlo program: (model values (B, ...), keys (B, 2), gains of
    `mission.switch_controller(extra)` (the built-ins and the users' controllers) with every member's gains and the joint gains per lane
    (B, ...) and one switch index, scenario, model, nominal, q0, planner params, disturbance
    spec, sensors spec or None) -> (J (B, 8), diverged (B,), health (B, n_act + 2)), the B
    lanes (a sample under one gain set each) vmapped. The switch index and the sensors spec
    are not batched (the sensor noise follows each lane's key), so the switch picks one
    controller per call as a real branch; one program serves every controller and gain set
    (one per planner structure in the process; jit traces once per sensor structure)."""
    key = (planner is not None, tuple(m.controller_key for m in extra))
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    import jax
    from uvms_jax import scenarios
    from uvms_jax.controllers import common, switch
    from uvms_jax.rollout import simulate
    from uvms_jax.uncertainty import perturb_plant
    from .mission import switch_controller
    controller = switch_controller(extra)

    def one(v, k, gains, scn, model, nominal, q0, planner_params, spec, sensors):
        d = scenarios.draw(scn, k, spec)
        model, sensors = perturb_plant(model, sensors, v)            # this sample's plant and noise level
        J, carry, _ = simulate(model, controller, gains, nominal, scn, d, q0=q0, planner=planner,
                               planner_params=planner_params, sensors=sensors)
        return J, carry.diverged, carry.health
    lanes = common.Combined(vehicle=switch.Gains(index=None, members=0), joints=0)
    _PROGRAMS[key] = jax.jit(jax.vmap(one, in_axes=(0, 0, lanes) + (None,) * 7))
    return _PROGRAMS[key]


def _lane_gains(gain_sets, c, lanes_of):
    """The switch gains acting as controller c, every member's and the joint gains of gain set
    lanes_of[l] on lane l (numpy, leading axis), one switch index."""
    import dataclasses
    import jax
    from .mission import switch_gains
    sets = [switch_gains(missions, c) for missions in gain_sets]
    lanes = jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x])[lanes_of], *sets)
    return dataclasses.replace(lanes, vehicle=dataclasses.replace(lanes.vehicle, index=sets[0].vehicle.index))


def chunks(study, gain_sets, values, spec, chunk, done, dtype):
    """Yield (controller, sample (b,), gain set (b,), J (b, 8), diverged (b,), health (b, n_act + 2))
    per chunk of samples, the rows not yet among the `done` rows of samples.csv (controller by
    controller, sample by sample, gain set by gain set): every controller in turn on the same
    draws, every gain set of gain_sets ([{controller: Mission}] per set) a lane beside the others
    in one call."""
    import jax
    import jax.numpy as jnp
    from .devices import batch_mesh, fetch, replicate, shard_leading
    samples, S = study.samples, len(gain_sets)
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(study.seed), samples))
    mesh = batch_mesh(chunk * S)      # the lanes of a chunk are sharded over the devices
    m = gain_sets[0][study.controllers[0]]
    extra = tuple(mm for c, mm in gain_sets[0].items() if c not in CONTROLLERS)      # users' controllers
    prog = program(m.planner, extra)  # one program for every controller and gain set
    shared = replicate((m.scenario, m.model, m.nominal, m.q0, m.planner_params, spec, m.sensors), mesh)
    block = samples * S               # the rows of one controller
    set_of = np.tile(np.arange(S), chunk)
    for row, c in zip(range(0, block * len(study.controllers), block), study.controllers):
        if row + block <= done:              # this controller is already complete
            continue
        gains = shard_leading(_lane_gains(gain_sets, c, set_of), mesh)
        for lo in range(0, samples, chunk):
            hi = min(lo + chunk, samples)
            if row + hi * S <= done:
                continue
            idx = np.repeat(np.minimum(np.arange(lo, lo + chunk), samples - 1), S)   # pad to one program size
            vals = shard_leading({k: np.asarray(v[idx], jnp.dtype(dtype)) for k, v in values.items()}, mesh)
            J, div, h = fetch(prog(vals, shard_leading(keys[idx], mesh), gains, *shared))
            sl = slice(max(0, done - row - lo * S), (hi - lo) * S)
            yield c, idx[sl], set_of[sl], np.asarray(J, float)[sl], np.asarray(div, bool)[sl], np.asarray(h, float)[sl]
