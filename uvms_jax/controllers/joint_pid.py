"""PID on the arm joints (paper eq. 22; paper-method §5):

    τ_q = K_pq q_e + K_iq ∫q_e dt + K_dq q̇_e,   q_e = q_d − q,  q̇_e = q̇_d − q̇

`integral` as the vehicle PID (`pid`, `common.integrate`, paper-method §7): 'k2dt'
(default, effective K_iq·dt, the same reading as the vehicle PID), 'dt' (∫q_e dt) or 'sum'
(Σq_e, effective K_iq / dt). With the paper's gains all three are stable on the Smart 3S
joints (K_dq K_pq ≫ I K_iq); they differ in how much integral action there is. Returns τ_q (n,).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..types import _pytree
from . import common as c
from .base import Controller
from .spec import Gain, GainSpec


@_pytree
class Gains:
    """Kp_q, Ki_q, Kd_q (n) diagonals."""
    Kp_q: jax.Array
    Ki_q: jax.Array
    Kd_q: jax.Array


@_pytree
class State:
    """integral (n) the running integral of q_e."""
    integral: jax.Array


def paper_gains(n: int = 6, dtype=None) -> Gains:
    """Paper §4 (6 joints): K_pq = 200 diag(10 I3, I3), K_iq = I6, K_dq = 100 diag(5 I3, 2 I3).
    For n ≠ 6 the first min(n, 3) joints get the 'proximal' values, the rest the 'distal'."""
    return SPEC.defaults(n, dtype)


def _proximal(proximal: float, distal: float):
    """A per-joint default: `proximal` on the first min(n, 3) joints, `distal` on the rest."""
    return lambda n: [proximal if i < 3 else distal for i in range(n)]


SPEC = GainSpec((
    Gain("Kp_q", "joint", _proximal(2000.0, 200.0), unit="N m/rad", doc="proportional gain on q_e"),
    Gain("Ki_q", "joint", 1.0, unit="N m/(rad s)", doc="integral gain on ∫q_e (reading: `integral`)"),
    Gain("Kd_q", "joint", _proximal(500.0, 200.0), unit="N m s/rad", doc="derivative gain on q̇_e"),
), cls=Gains)


def make(integral: str = "k2dt") -> Controller:
    """Joint PID; `integral` 'k2dt' | 'dt' | 'sum'."""
    c.check_option("integral", integral, c.INTEGRAL_READINGS)

    def init(gains, nominal, meas, ref):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        return State(integral=jnp.zeros_like(meas.state.q))

    def step(gains, cs, nominal, meas, ref, dt):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        G = c.lead_gains(gains, c.batch_ndim(meas))
        x = meas.state
        q_e = ref.q - x.q                                              # q_e = q_d − q
        qd_e = ref.qd - x.qd                                           # q̇_e = q̇_d − q̇
        I = c.integrate(cs.integral, q_e, dt, integral)                # ∫q_e dt
        tau = G.Kp_q * q_e + G.Ki_q * I + G.Kd_q * qd_e                # τ_q = K_pq q_e + K_iq ∫q_e + K_dq q̇_e
        return tau, State(integral=I)

    return Controller(init, step, spec=SPEC, kind="joints", name="joints", doc="joint PID (paper eq. 22)")
