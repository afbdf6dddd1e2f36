"""Sliding-mode controller (paper eq. 21; paper-method §5):

    s_2 = ν̃ + λ_s e,   ν̃ = ν_d − ν,   e = [R η̃_1; ε̃]  (body-frame errors)
    τ_v = M̂ (K_6 s_2 + K_7 sign(s_2)) + Ĉν + D̂ν + ĝ(η),   ĝ = Φ_g(R) θ_g

ĝ is the vehicle-only restoring vector (`nominal.theta_g`, paper-method §6). `smooth=True`
replaces sign(s_2) by tanh(s_2 / smooth_width) (differentiable; default False: exact).
Stateless (the state is the empty tuple).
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
    """lambda_s (6) surface slope, K6 (6) linear gain, K7 (6) switching gain."""
    lambda_s: jax.Array
    K6: jax.Array
    K7: jax.Array


# paper §4: λ_s = diag(0.5 I3, 10 I3), K_6 = diag(0.5 I3, I3), K_7 = 0.01 I6
SPEC = GainSpec((
    Gain("lambda_s", "axis", (0.5,) * 3 + (10.0,) * 3, unit="1/s", doc="sliding-surface slope"),
    Gain("K6", "axis", (0.5,) * 3 + (1.0,) * 3, unit="N s/m, N m s/rad (per unit M̂)", doc="linear gain on s"),
    Gain("K7", "axis", (0.01,) * 6, unit="m/s², rad/s² (per unit M̂)", doc="switching gain on sign(s)"),
), cls=Gains)


def paper_gains(dtype=None) -> Gains:
    """Paper §4 (`SPEC`'s defaults)."""
    return SPEC.defaults(dtype=dtype)


def make(smooth: bool = False, smooth_width: float = 0.01) -> Controller:
    """SMC; `smooth` uses tanh(s_2 / smooth_width) for sign(s_2) [s_2 in m/s, rad/s]."""

    def init(gains, nominal, meas, ref):
        return ()

    def step(gains, cs, nominal, meas, ref, dt):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        if nominal.theta_g is None:
            raise ValueError("the SMC needs nominal.theta_g (ĝ); build Nominal with "
                             "controllers.common.nominal_from_model")
        nb = c.batch_ndim(meas)
        G = c.lead_gains(gains, nb)
        N = c.lead_nominal(nominal, nb)
        x = meas.state
        e, _ = c.pose_error(x, ref)
        s2 = (ref.nu - x.nu) + G.lambda_s * e                          # s_2 = ν̃ + λ_s e
        u = G.K6 * s2 + G.K7 * c.sign(s2, smooth, smooth_width)        # K_6 s_2 + K_7 sign(s_2)
        g_hat = sp.matvec(c.restoring_regressor(x.quat), N.theta_g * jnp.ones_like(x.nu[:4]))  # ĝ(η)
        tau = sp.matvec(N.M_hat, u) + c.nominal_forces(N, x.nu) + g_hat  # τ_v = M̂ u + Ĉν + D̂ν + ĝ
        return tau, cs

    return Controller(init, step, spec=SPEC, kind="vehicle", name="smc", doc="sliding-mode controller (paper eq. 19)")
