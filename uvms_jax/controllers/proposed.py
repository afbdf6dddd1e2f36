"""The paper's controller: adaptive law with damping + nonlinear disturbance observer
(paper eqs. 4–14; paper-method §2–§3, signs as fixed there).

    s     = ν̃ + K_Λ [R η̃_1; ε̃],   ν_a = ν_d + K_Λ [R η̃_1; ε̃]   (s = ν_a − ν)
    τ_v   = K_s s + M̂ ν̇_a + Ĉν + D̂ν + Φ_g Θ̂_g − τ̂_d
    dΘ̂_g/dt = K_Θ⁻¹ Φ_gᵀ s − 2 β Θ̂_g
    dh/dt = −K_w M̂⁻¹ h − K_w (M̂⁻¹ w + f(ν) + M̂⁻¹ τ_v) − K_d⁻¹ s,   w = K_w ν
    f(ν)  = −M̂⁻¹ (Ĉν + D̂ν + Φ_g Θ̂_g),   τ̂_d = h + w
    ⇒ dτ̃_d/dt = −K_w M̂⁻¹ τ̃_d + K_d⁻¹ s   (paper eq. 14, exact model)

Discrete time (control period dt). Θ̂_g and h integrate with explicit Euler. The τ_v in
the observer is the force ACTUALLY APPLIED over the period (after the actuator limits),
`meas.tau_applied`, which is only known at the next call: step k therefore completes the
Euler step of h over [t_{k−1}, t_k] with the rate stored at t_{k−1} (`h_rate`, everything
but the τ_v term) plus −K_w M̂⁻¹ τ_applied, then computes τ_v(t_k) with the new h, and
stores the rate at t_k. The first call (started = 0) adds nothing. The observer starts at
τ̂_d(0) = 0 (h(0) = −K_w ν(0)), Θ̂_g(0) = 0 (or the nominal θ_g: `theta_init`).

ν̇_a: `derivative="analytic"` (default) uses ν̇_d + K_Λ ė with the exact ė of
`common.pose_error_rate` (measured ν, reference ṗ_d, ω_d); "difference" uses
(ν_a(t_k) − ν_a(t_{k−1})) / dt (0 at the first call).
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
    """Diagonals as vectors: K_lambda (6), K_s (6), K_theta_inv (4), K_d (6), K_w (6);
    beta () the leakage ("damping") of the adaptive law."""
    K_lambda: jax.Array
    K_s: jax.Array
    K_theta_inv: jax.Array
    beta: jax.Array
    K_d: jax.Array
    K_w: jax.Array


@_pytree
class State:
    """theta_hat (4) Θ̂_g; h (6) observer state; h_rate (6) ḣ at the last call less its
    τ_v term; nu_a_prev (6) ν_a at the last call (difference derivative); started ()."""
    theta_hat: jax.Array
    h: jax.Array
    h_rate: jax.Array
    nu_a_prev: jax.Array
    started: jax.Array


# β: the paper does not give it. Default 0: the plain adaptive law, for which the paper's
# Lyapunov bound gives V̇ ≤ 0 with any other gains, but nothing makes Θ̃ decay: the ultimate
# bound is then r* = sqrt(cond(K_Θ) ε_Θ), the β → 0⁺ limit (one definition of r*, in
# `uvms_jax.stability.margins`, tested at β = 0 and small β). Set β > 0 to fight
# overestimation at large initial errors, at the price of a bias in Θ̂ (m_3 = 2β λ_min(K_Θ)).
PAPER_BETA = 0.0


def paper_gains(dtype=None) -> Gains:
    """Paper §4: K_Λ = diag(I3, 10 I3), K_s = 2000 I6, K_Θ⁻¹ = 50 I4, K_d = 5 I6,
    K_w = 1e4 diag(I3, 0.5 I3); β not given (PAPER_BETA = 0)."""
    return SPEC.defaults(dtype=dtype)


SPEC = GainSpec((
    Gain("K_lambda", "axis", (1.0, 1.0, 1.0, 10.0, 10.0, 10.0), unit="1/s", doc="sliding-surface slope K_Λ"),
    Gain("K_s", "axis", 2000.0, unit="N s/m, N m s/rad", doc="gain on the sliding variable s"),
    Gain("K_theta_inv", 4, 50.0, unit="N/m, N", doc="adaptation gain K_Θ⁻¹ of Θ̂_g"),
    Gain("beta", "scalar", PAPER_BETA, unit="1/s", doc="leakage (damping) β of the adaptive law; not given by the paper"),
    Gain("K_d", "axis", 5.0, unit="m/N", doc="observer coupling K_d (enters as K_d⁻¹ s)"),
    Gain("K_w", "axis", (1e4, 1e4, 1e4, 5e3, 5e3, 5e3), unit="kg/s", doc="observer gain K_w"),
), cls=Gains)


def make(derivative: str = "analytic", observer: bool = True, theta_init: str = "zero") -> Controller:
    """The proposed controller. Structure only: `derivative` 'analytic' | 'difference' (ν̇_a),
    `observer` (False: τ̂_d ≡ 0, the adaptive controller alone), `theta_init` 'zero' |
    'nominal' (Θ̂_g(0) = nominal.theta_g)."""
    c.check_option("derivative", derivative, c.DERIVATIVES)
    c.check_option("theta_init", theta_init, ("zero", "nominal"))

    def surface(G, state, ref):
        e, _ = c.pose_error(state, ref)
        nu_a = ref.nu + G.K_lambda * e                               # ν_a = ν_d + K_Λ [R η̃_1; ε̃]
        return nu_a, nu_a - state.nu                                 # s = ν_a − ν

    def init(gains, nominal, meas, ref):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        nb = c.batch_ndim(meas)
        G = c.lead_gains(gains, nb)
        x = meas.state
        nu_a, _ = surface(G, x, ref)
        if theta_init == "nominal":
            theta = c.lead(nominal.theta_g, 1, nb) * jnp.ones_like(x.nu[:4])
        else:
            theta = jnp.zeros_like(x.nu[:4])
        zero = jnp.zeros_like(x.nu)
        h0 = -(G.K_w * x.nu) if observer else zero                  # τ̂_d(0) = h + K_w ν = 0
        return State(theta_hat=theta, h=h0, h_rate=zero, nu_a_prev=nu_a,
                     started=jnp.zeros_like(x.nu[0]))

    def step(gains, cs, nominal, meas, ref, dt):
        ref = c.lead_ref(ref, c.batch_ndim(meas))
        nb = c.batch_ndim(meas)
        G = c.lead_gains(gains, nb)
        N = c.lead_nominal(nominal, nb)
        x = meas.state
        nu = x.nu
        nu_a, s = surface(G, x, ref)
        if derivative == "analytic":
            nu_a_dot = ref.nu_dot + G.K_lambda * c.pose_error_rate(x, ref)   # ν̇_a = ν̇_d + K_Λ ė
        else:
            nu_a_dot = cs.started * (nu_a - cs.nu_a_prev) / dt               # ν̇_a ≈ Δν_a / dt

        Phi = c.restoring_regressor(x.quat)
        g_hat = sp.matvec(Phi, cs.theta_hat)                         # Φ_g Θ̂_g
        n_hat = c.nominal_forces(N, nu)                              # Ĉν + D̂ν

        if observer:
            tau_applied = meas.tau_applied[:6]
            # finish h's Euler step over the last period: ḣ ∋ −l g_v τ_v = −K_w M̂⁻¹ τ_applied
            h = cs.h + cs.started * dt * (cs.h_rate - G.K_w * c.solve_M(N, tau_applied))
            w = G.K_w * nu                                           # w = K_w ν
            tau_d_hat = h + w                                        # τ̂_d = h + w
        else:
            h = cs.h
            tau_d_hat = jnp.zeros_like(nu)

        # τ_v = K_s s + M̂ ν̇_a + Ĉν + D̂ν + Φ_g Θ̂_g − τ̂_d
        tau = G.K_s * s + sp.matvec(N.M_hat, nu_a_dot) + n_hat + g_hat - tau_d_hat

        if observer:
            # ḣ − (τ_v term) = −K_w M̂⁻¹ h − K_w (M̂⁻¹ w + f(ν)) − K_d⁻¹ s,
            # with f(ν) = −M̂⁻¹ (Ĉν + D̂ν + Φ_g Θ̂_g):  −K_w M̂⁻¹ (h + w − Ĉν − D̂ν − Φ_g Θ̂_g) − s / K_d
            h_rate = -G.K_w * c.solve_M(N, h + w - n_hat - g_hat) - s / G.K_d
        else:
            h_rate = cs.h_rate
        # dΘ̂_g/dt = K_Θ⁻¹ Φ_gᵀ s − 2 β Θ̂_g   (explicit Euler)
        theta = cs.theta_hat + dt * (G.K_theta_inv * sp.matTvec(Phi, s) - 2.0 * G.beta * cs.theta_hat)
        new = State(theta_hat=theta, h=h, h_rate=h_rate, nu_a_prev=nu_a,
                    started=jnp.ones_like(cs.started))
        return tau, new

    return Controller(init, step, spec=SPEC, kind="vehicle", name="proposed",
                      doc="adaptive law + nonlinear disturbance observer (paper eqs. 4-14)")


def disturbance_estimate(gains, cs: State, meas):
    """τ̂_d(t_k) = h_k + K_w ν_k, the estimate step k used: pass the state step k returned
    and the measurement it was given."""
    return cs.h + c.lead(gains.K_w, 1, c.batch_ndim(meas)) * meas.state.nu
