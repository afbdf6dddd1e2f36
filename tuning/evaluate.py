"""Exact evaluation of gain sets (reporting): the paper's J-indices with the exact metrics
and the exact actuator limits, for B gain sets × S seeds in one program.

    fn = jax.jit(functools.partial(evaluate, prob))          # the caller jits
    J, diverged = fn(vehicle_gains_with_leading_B, data)     # (B, S, 8), (B, S)
"""

from __future__ import annotations

import jax

from uvms_jax.controllers import common
from uvms_jax.rollout import simulate
from uvms_jax.uncertainty import perturb_plant

from .objective import Problem, ProblemData


def evaluate(prob: Problem, vehicle, data: ProblemData):
    """J (B, S, 8) and diverged (B, S) of vehicle gains with a leading axis B over the seeds
    of data.dists (exact metrics, exact saturation; data.sensors shared by every lane; seed s
    on its plant draw data.model_draws[s] when there are draws)."""
    def one(v, dist, draw):
        g = common.Combined(vehicle=v, joints=data.joints)
        model, sensors = perturb_plant(data.model, data.sensors, draw)
        J, carry, _ = simulate(model, prob.controller, g, data.nominal, data.scenario, dist, q0=data.q0,
                               planner=prob.planner, planner_params=data.planner_params, sensors=sensors)
        return J, carry.diverged
    return jax.vmap(jax.vmap(one, in_axes=(None, 0, 0)), in_axes=(0, None, None))(vehicle, data.dists,
                                                                                 data.model_draws)


def stack_gains(gain_sets):
    """A list of Gains dataclasses -> one with a leading axis."""
    import jax.numpy as jnp
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *gain_sets)
