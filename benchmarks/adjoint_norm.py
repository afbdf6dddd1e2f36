"""The adjoint of a tuning rollout, period by period: where reverse mode's NaN comes from.

    python benchmarks/adjoint_norm.py [--gains FILE] [--scenario S2] [--seed 0] [--every 250]
                                      [--adjoint-clip X]

One rollout of the tuning loss (default preset, proposed controller, float32, smooth
metrics, J1..J6 = 1, tuning seed --seed of `uvms tune`'s default disturbances) from
--gains (a gains TOML; default the paper's). The forward scan stores every period's carry;
then the reverse pass runs as a Python loop of jitted one-period VJPs from the cotangent
of the loss, λ_k = (∂c_k+1/∂c_k)ᵀ λ_k+1, so that every λ_k can be looked at (the one
program `uvms tune` compiles does the same arithmetic in one scan). Prints one JSON
object: the loss, ‖λ_k‖ (2-norm over the carry's floating leaves, `uvms_jax.adjoint`)
every --every periods from the end, the first period whose λ is not finite (null if none)
and the carry fields that are not finite there. With --adjoint-clip X each period's λ is
clipped as `uvms tune --adjoint-clip X` clips it. The loss here is one seed's; `uvms tune`
averages over S seeds, so each of its lanes' λ is 1/S of this one.

`benchmarks/gains_lr05_step9.toml` holds the gains `uvms tune --scenario S2 --lr 0.5`
reached after 9 steps, where the exact gradient is NaN (docs/howto/tune.md, "Tuners on the clock").
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--gains", default=None, help="gains TOML (default: the paper's)")
    ap.add_argument("--scenario", default="S2")
    ap.add_argument("--seed", type=int, default=0, help="tuning seed of the disturbances (default 0)")
    ap.add_argument("--every", type=int, default=250, help="report ‖λ‖ every N periods (default 250)")
    ap.add_argument("--adjoint-clip", type=float, default=None)
    a = ap.parse_args()
    print(json.dumps(measure(a), indent=1))


def measure(a) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np
    import uvms_jax as U
    from uvms_jax import rollout as R
    from uvms_jax.adjoint import clip_cotangent, cotangent_norm
    from uvms_jax.controllers import common
    from uvms_jax.metrics import metrics_final
    from sweeps.config.uncertainty import disturbance_spec
    from sweeps.engine.batch import draws
    from sweeps.config.job import build
    from tuning.objective import DEFAULT_WEIGHTS

    m = build(U.load_preset(), a.scenario, "proposed", a.gains, None, jnp.float32)
    dist = jax.tree.map(lambda x: x[0], draws(m, 1, a.seed, disturbance_spec(None, "adjoint_norm")))
    w = jnp.asarray(DEFAULT_WEIGHTS, jnp.float32)
    gains = common.Combined(vehicle=m.gains.vehicle, joints=m.gains.joints)
    lp, x0, steps = R._setup(m.model, m.scenario, dist, None, m.q0, None, m.planner, None, controller=m.controller,
                             gains=gains, nominal=m.nominal, planner_params=m.planner_params,
                             method=R.DEFAULT_METHOD, record=False, smooth=True, sat_width=R.SAT_WIDTH,
                             delta=R.DELTA, width_max=R.WIDTH_MAX, bound=R.DIVERGE_BOUND)
    body = R._scan_body(lp, steps)
    if a.adjoint_clip is not None:
        period, clip = body, jnp.float32(a.adjoint_clip)
        body = lambda c, x: period(clip_cotangent(c, clip), x)
    xs = (jnp.arange(steps, dtype=jnp.int32), jnp.arange(steps, dtype=jnp.float32) * lp.dt)

    @jax.jit
    def forward(c0):
        return jax.lax.scan(lambda c, x: (body(c, x)[0], c), c0, xs)

    final, carries = forward(R._initial_carry(lp, x0, steps))
    loss = lambda acc: metrics_final(acc, smooth=True) @ w
    lam = dataclasses.replace(jax.tree.map(jnp.zeros_like, final), acc=jax.jit(jax.grad(loss))(final.acc))
    vjp = jax.jit(lambda c, x, ct: jax.vjp(lambda c: body(c, x)[0], c)[1](ct)[0])
    norms, bad, fields = {}, None, []
    for k in range(steps - 1, -1, -1):
        lam = vjp(jax.tree.map(lambda v: v[k], carries), (xs[0][k], xs[1][k]), lam)
        n = float(cotangent_norm(lam))
        if (steps - 1 - k) % a.every == 0 or k == 0:
            norms[k] = n
        if not np.isfinite(n):
            bad = k
            fields = [jax.tree_util.keystr(p) for p, v in jax.tree_util.tree_leaves_with_path(lam)
                      if v.dtype != jax.dtypes.float0 and not bool(jnp.all(jnp.isfinite(v)))]
            break
    return {"scenario": a.scenario, "gains": a.gains or "paper", "seed": a.seed, "adjoint_clip": a.adjoint_clip,
            "loss": float(loss(final.acc)), "periods": steps, "adjoint_norm": norms,
            "first_non_finite_period": bad, "non_finite_fields": fields}


if __name__ == "__main__":
    main()
