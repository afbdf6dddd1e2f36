"""PID on the vehicle pose (paper eq. 18; paper-method §5):

    τ_v = K_1 e + K_2 ∫e dt + K_3 ė,    e = [R η̃_1; ε̃]

(position error in the body frame, attitude error ε̃ from the quaternion, as the proposed
controller's sliding surface).

The integral K_2 ∫e dt has several readings (paper-method §7), a structural option
`integral` (see `common.integrate`):

* "k2dt" (default): an effective integral gain K_2·dt, K_2 (dt ∫e dt). This is the reading
  paper-method §7 calls "stable on both vehicles" ("an effective K_2·dt"). It is the only
  one of the three under which the paper's gains keep the Phoenix upright; even so the
  paper's PD part is very lightly damped there (K_3 = 200 against M = 4 000–49 000:
  damping ratios ≈ 0.01), so the vehicle swings in a bounded, slowly decaying way.
* "dt": the continuous-time ∫e dt (K_2 as printed). Per axis M s³ + (K_3 + D) s² + K_1 s
  + K_2 needs (K_3 + D) K_1 > M K_2, i.e. M ≲ 240: the Phoenix capsizes.
* "sum": I_k = I_{k−1} + e_k, the running sum of e without dt. NOTE: that is an effective
  gain K_2 / dt, not K_2·dt as paper-method §7 says (Σe = (1/dt) ∫e dt); it capsizes the
  Phoenix faster than "dt".

ė: "analytic" (default) the exact rate `common.pose_error_rate`; "difference"
(e_k − e_{k−1}) / dt (0 at the first call).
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
    """K1, K2, K3 (6): proportional, integral, derivative diagonals."""
    K1: jax.Array
    K2: jax.Array
    K3: jax.Array


@_pytree
class State:
    """integral (6) the running integral of e; e_prev (6) e at the last call; started ()."""
    integral: jax.Array
    e_prev: jax.Array
    started: jax.Array


# paper §4: K_1 = 2000 diag(3 I4, 5 I2), K_2 = 5000 diag(I4, 3 I2), K_3 = 200 I6
SPEC = GainSpec((
    Gain("K1", "axis", (6000.0,) * 4 + (10000.0,) * 2, unit="N/m, N m/rad", doc="proportional gain on e"),
    Gain("K2", "axis", (5000.0,) * 4 + (15000.0,) * 2, unit="N/(m s), N m/(rad s)",
         doc="integral gain on ∫e (reading: the `integral` option)"),
    Gain("K3", "axis", (200.0,) * 6, unit="N s/m, N m s/rad", doc="derivative gain on ė"),
), cls=Gains)


def paper_gains(dtype=None) -> Gains:
    """Paper §4 (`SPEC`'s defaults)."""
    return SPEC.defaults(dtype=dtype)


def make(integral: str = "k2dt", derivative: str = "analytic") -> Controller:
    """Vehicle PID. `integral` 'k2dt' | 'dt' | 'sum' (see the module notes), `derivative`
    'analytic' | 'difference'."""
    c.check_option("integral", integral, c.INTEGRAL_READINGS)
    c.check_option("derivative", derivative, c.DERIVATIVES)

    def init(gains, nominal, meas, ref):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        e, _ = c.pose_error(meas.state, ref)
        return State(integral=jnp.zeros_like(e), e_prev=e, started=jnp.zeros_like(e[0]))

    def step(gains, cs, nominal, meas, ref, dt):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        G = c.lead_gains(gains, c.batch_ndim(meas))
        x = meas.state
        e, _ = c.pose_error(x, ref)                                   # e = [R η̃_1; ε̃]
        if derivative == "analytic":
            e_dot = c.pose_error_rate(x, ref)                         # ė (exact)
        else:
            e_dot = cs.started * (e - cs.e_prev) / dt                 # ė ≈ Δe / dt
        I = c.integrate(cs.integral, e, dt, integral)                 # ∫e dt in the chosen reading
        tau = G.K1 * e + G.K2 * I + G.K3 * e_dot                      # τ_v = K_1 e + K_2 ∫e + K_3 ė
        return tau, State(integral=I, e_prev=e, started=jnp.ones_like(cs.started))

    return Controller(init, step, spec=SPEC, kind="vehicle", name="pid", doc="PID on the pose (paper eq. 18)")
