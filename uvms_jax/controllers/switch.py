"""Several controllers in one program, the one that acts chosen by an integer leaf.

    ctrl = switch.make([pid.make(), smc.make(), robust.make(), proposed.make()])
    gains = switch.Gains(index=jnp.asarray(3), members=(g_pid, g_smc, g_robust, g_prop))

so that missions with different controllers are lanes of ONE compiled program (vmap the
gains: `index` and every member's gains get a leading axis). Each member keeps its own
state; the step of member k is `lax.switch(index, ...)`: it updates member k's state and
passes the others through unchanged, so a member that is not selected keeps its initial
state. Under vmap with a batched index every member's step is computed and the selected
result kept (`select`): the price of one program is the other members' arithmetic, which
is small beside the plant's.
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

from ..types import _pytree
from .base import Controller


@_pytree
class Gains:
    """index (): which member acts (0-based, int32; a scalar per mission: batch missions with
    vmap); members: one gains pytree per member."""
    index: jax.Array
    members: tuple


def make(members: Sequence[Controller]) -> Controller:
    """One controller from several (each a `Controller` on the same τ: all vehicle
    controllers, say); the state is a tuple with one state per member."""
    members = tuple(members)

    def init(gains, nominal, meas, ref):
        return tuple(m.init(g, nominal, meas, ref) for m, g in zip(members, gains.members))

    def step(gains, cs, nominal, meas, ref, dt):
        def branch(k):
            def run(cs):
                tau, s = members[k].step(gains.members[k], cs[k], nominal, meas, ref, dt)
                return tau, cs[:k] + (s,) + cs[k + 1:]
            return run
        index = jnp.clip(jnp.asarray(gains.index, jnp.int32), 0, len(members) - 1)
        return jax.lax.switch(index, [branch(k) for k in range(len(members))], cs)

    return Controller(init, step)
