"""The Monte Carlo engine: the samples of a study through one jitted program, chunk by chunk."""

from __future__ import annotations

import numpy as np

from ..columns import J_NAMES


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
    spec, sensors spec or None) -> (J (B, 8), diverged (B,), health (B, n_act + 2)), the B
    samples vmapped. The gains and the sensors spec are not batched (the sensor noise follows
    each sample's key), so the switch picks one controller per call as a real branch; one
    program serves every controller (one per planner structure in the process; jit traces
    once per sensor structure)."""
    key = planner is not None
    if key in _PROGRAMS:
        return _PROGRAMS[key]
    import jax
    from uvms_jax import scenarios
    from uvms_jax.rollout import simulate
    from uvms_jax.uncertainty import perturb_plant
    from .mission import switch_controller
    controller = switch_controller()

    def one(v, k, gains, scn, model, nominal, q0, planner_params, spec, sensors):
        d = scenarios.draw(scn, k, spec)
        model, sensors = perturb_plant(model, sensors, v)            # this sample's plant and noise level
        J, carry, _ = simulate(model, controller, gains, nominal, scn, d, q0=q0, planner=planner,
                               planner_params=planner_params, sensors=sensors)
        return J, carry.diverged, carry.health
    _PROGRAMS[key] = jax.jit(jax.vmap(one, in_axes=(0, 0) + (None,) * 8))
    return _PROGRAMS[key]


def chunks(study, missions, values, spec, chunk, done, dtype):
    """Yield (controller, lo, hi, J (b, 8), diverged (b,), health (b, n_act + 2)) per chunk of
    samples not yet among the `done` rows, every controller in turn on the same draws."""
    import jax
    import jax.numpy as jnp
    from .devices import shard_leading
    from .devices import batch_mesh, fetch, replicate
    from .mission import switch_gains
    samples = study.samples
    keys = np.asarray(jax.random.split(jax.random.PRNGKey(study.seed), samples))
    mesh = batch_mesh(chunk)          # the samples of a chunk are sharded over the devices
    m = missions[study.controllers[0]]
    prog = program(m.planner)         # one program for every controller (the gains pick it)
    shared = replicate((m.scenario, m.model, m.nominal, m.q0, m.planner_params, spec, m.sensors), mesh)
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
