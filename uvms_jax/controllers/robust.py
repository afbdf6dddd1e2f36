"""Adaptive robust controller (paper eqs. 19–20, the paper's ref. [20]; our reading of
the garbled text, paper-method §5):

    ν_r = J⁻¹(η) (η̇_d + K_4 η̃) → ν_d + K_4 [R η̃_1; ε̃],   ν̃ = ν_r − ν
    τ_v = K_5 ν̃ + M̂ ν̇_r + b,    db/dt = ν̃

J⁻¹(η) η̇_d is the desired body velocity ν_d (`ref.nu`), and J⁻¹ η̃ the body-frame pose
error e = [R η̃_1; ε̃] (the attitude error from the quaternion, as everywhere here). b
integrates with explicit Euler over dt (b(0) = 0); τ_v(t_k) uses b(t_k).

ν̇_r: "analytic" (default) ν̇_d + K_4 ė with the exact ė; "difference" Δν_r / dt.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import spatial as sp
from ..types import _pytree
from . import common as c
from .base import Controller
from .spec import Gain, GainSpec


@_pytree
class Gains:
    """K4 (6) error-to-velocity gain, K5 (6) velocity-error gain."""
    K4: jax.Array
    K5: jax.Array


@_pytree
class State:
    """b (6) the integral disturbance estimate; nu_r_prev (6); started ()."""
    b: jax.Array
    nu_r_prev: jax.Array
    started: jax.Array


# paper §4: K_4 = 0.1 I6, K_5 = 1000 I6
SPEC = GainSpec((
    Gain("K4", "axis", 0.1, unit="1/s", doc="error-to-velocity gain"),
    Gain("K5", "axis", 1000.0, unit="N s/m, N m s/rad", doc="velocity-error gain"),
), cls=Gains)


def paper_gains(dtype=None) -> Gains:
    """Paper §4 (`SPEC`'s defaults)."""
    return SPEC.defaults(dtype=dtype)


def make(derivative: str = "analytic") -> Controller:
    """Adaptive robust controller; `derivative` 'analytic' | 'difference' (ν̇_r)."""
    c.check_option("derivative", derivative, c.DERIVATIVES)

    def reference_velocity(G, state, ref):
        e, _ = c.pose_error(state, ref)
        return ref.nu + G.K4 * e                                      # ν_r = ν_d + K_4 e

    def init(gains, nominal, meas, ref):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        G = c.lead_gains(gains, c.batch_ndim(meas))
        nu_r = reference_velocity(G, meas.state, ref)
        return State(b=jnp.zeros_like(nu_r), nu_r_prev=nu_r, started=jnp.zeros_like(nu_r[0]))

    def step(gains, cs, nominal, meas, ref, dt):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        nb = c.batch_ndim(meas)
        G = c.lead_gains(gains, nb)
        N = c.lead_nominal(nominal, nb)
        x = meas.state
        nu_r = reference_velocity(G, x, ref)
        nu_t = nu_r - x.nu                                            # ν̃ = ν_r − ν
        if derivative == "analytic":
            nu_r_dot = ref.nu_dot + G.K4 * c.pose_error_rate(x, ref)  # ν̇_r = ν̇_d + K_4 ė
        else:
            nu_r_dot = cs.started * (nu_r - cs.nu_r_prev) / dt
        tau = G.K5 * nu_t + sp.matvec(N.M_hat, nu_r_dot) + cs.b      # τ_v = K_5 ν̃ + M̂ ν̇_r + b
        b = cs.b + dt * nu_t                                          # ḃ = ν̃  (explicit Euler)
        return tau, State(b=b, nu_r_prev=nu_r, started=jnp.ones_like(cs.started))

    return Controller(init, step, spec=SPEC, kind="vehicle", name="robust", doc="adaptive robust controller (paper eq. 21)")
