"""The tuning loss: weighted smooth J-indices over disturbance seeds and scenarios, plus a
smooth hinge on the paper's stability margins (paper-method §4).

For parameters θ, per scenario p and seed s (rollout with smooth metrics and smooth
saturation, `rollout.simulate(smooth=True)`):

    L_ps   = Σ_i w_i J_i(θ; p, s)                       (default w: J1..J6 = 1, J7 = J8 = 0,
                                                         the `loss` of every other command)
    L_ps  := D · L_ref,p   if the rollout diverged       (large and finite, never NaN)
    L_p    = mean_s L_ps   or  CVaR_α = mean of the ⌈α S⌉ largest L_ps   (risk="cvar")
    L      = Σ_p L_p + μ · (Σ_p L_ref,p) · Σ_j hinge(v_j)

with L_ref,p the mean seed loss at the starting gains (so μ is dimensionless) and the
violations (positive when violated; m_i0 the margins at the starting gains)

    v_i = ρ − m_i / m_i0        (i = 1, 2, 3: each margin keeps at least ρ of its start)
    v_r = r* / r_max − 1        (the ultimate bound)
    hinge(v) = softplus(k v) / k          (k = `sharpness`; ≈ max(v, 0) off a width 1/k)

Inside the penalty every min of the margins (over K_s entries, eigenvalues, K_Θ entries) is
a soft-min of relative width `SOFTNESS` (smooth gradients where entries tie, as tied gains
do); the margins reported are exact.

Why r_max defaults to 2 sqrt(ε_Θ): since min(m_1, m_2, m_3) ≤ m_3 = 2β λ_min(K_Θ),
r*² = 2β λ_max(K_Θ) ε_Θ / min(m) ≥ cond(K_Θ) ε_Θ ≥ ε_Θ for every gain set; r* = sqrt(ε_Θ)
exactly when K_Θ is isotropic and m_3 is the smallest margin. The default bound keeps r*
within twice that floor: it limits β (m_3 must not overtake m_1, m_2 by much) and the
anisotropy of K_Θ. The penalty applies to the proposed controller only (the others have
no such certificate).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp

from uvms_jax import stability
from uvms_jax.controllers import common
from uvms_jax.rollout import simulate
from uvms_jax.types import _pytree
from uvms_jax.uncertainty import perturb_plant

from .params import GainSpace, TuningError

DEFAULT_WEIGHTS = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0)
RISKS = ("mean", "cvar")
# "auto" adjoint clip: the adjoint norm allowed per unit of a rollout's loss cotangent ‖w‖₁/S.
# At the paper's gains on S2 ‖λ‖ stays within 2.4-78 per seed with unit weights on J1..J6
# (‖w‖₁ = 6): at most 13 per unit (benchmarks/adjoint_norm.py). 10x that leaves the healthy
# range exact and bounds the exponential growth where the loop chatters (docs/howto/tune.md);
# on S2 with 8 seeds it is 97.5, the --adjoint-clip 100 measured there.
AUTO_ADJOINT = 130.0
SOFTNESS = 0.01       # relative soft-min width of the margins inside the penalty (reports are exact)


@dataclasses.dataclass(frozen=True)
class Objective:
    """Settings of the loss (module notes). weights (8,) of J1..J8; risk 'mean' | 'cvar'
    with cvar_alpha; stability_weight μ, margin_fraction ρ, r_max (None: 2 sqrt(ε_Θ)),
    eps_theta ε_Θ, sharpness k of the hinge; divergence_factor D. adjoint_clip: a bound on
    the norm of each rollout's adjoint per period in reverse mode (`uvms_jax.adjoint`; it
    changes the gradient where it acts, never the loss; None: the exact gradient; "auto":
    scaled from each rollout's loss cotangent, `adjoint_bound`)."""
    weights: tuple = DEFAULT_WEIGHTS
    risk: str = "mean"
    cvar_alpha: float = 0.25
    stability_weight: float = 10.0
    margin_fraction: float = 0.1
    r_max: float | None = None
    eps_theta: float = stability.DEFAULT_EPS_THETA
    sharpness: float = 20.0
    divergence_factor: float = 10.0
    adjoint_clip: float | None = None

    def __post_init__(self):
        w = tuple(float(x) for x in self.weights)
        if len(w) != 8 or not all(math.isfinite(x) and x >= 0 for x in w) or not any(x > 0 for x in w):
            raise TuningError(f"weights must be 8 finite numbers >= 0, not all zero, got {self.weights}")
        object.__setattr__(self, "weights", w)
        if self.risk not in RISKS:
            raise TuningError(f"unknown risk {self.risk!r} (choose from {', '.join(RISKS)})")
        if not 0 < self.cvar_alpha <= 1:
            raise TuningError(f"cvar_alpha must be in (0, 1], got {self.cvar_alpha}")
        for name in ("stability_weight", "eps_theta", "sharpness", "divergence_factor"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0) and not (name == "stability_weight" and v == 0):
                raise TuningError(f"{name} must be a positive number, got {v}")
        if not 0 <= self.margin_fraction < 1:
            raise TuningError(f"margin_fraction must be in [0, 1), got {self.margin_fraction}")
        if self.r_max is not None and not (math.isfinite(self.r_max) and self.r_max > 0):
            raise TuningError(f"r_max must be a positive number, got {self.r_max}")
        clip = self.adjoint_clip
        if clip is not None and clip != "auto" and not (isinstance(clip, (int, float)) and not isinstance(clip, bool)
                                                        and math.isfinite(clip) and clip > 0):
            raise TuningError(f"adjoint_clip must be a positive number or 'auto', got {clip!r}")

    def adjoint_bound(self, weights, seeds: int):
        """The bound on a rollout's adjoint norm per period: `adjoint_clip` itself, None (the
        exact gradient), or for "auto" AUTO_ADJOINT · ‖w‖₁ / S_eff. A rollout's adjoint starts
        from its loss cotangent ∂L/∂J_s = w / S_eff (S_eff = S seeds for the mean, ⌈α S⌉ for
        CVaR: the most a tail seed gets), and the whole backward pass scales with it, so the
        bound follows the weights, the seed count and the risk. weights (8,) may be traced."""
        if self.adjoint_clip != "auto":
            return self.adjoint_clip
        s_eff = seeds if self.risk == "mean" else max(math.ceil(self.cvar_alpha * seeds), 1)
        return AUTO_ADJOINT * jnp.sum(jnp.abs(jnp.asarray(weights))) / s_eff

    @property
    def r_bound(self) -> float:
        return 2.0 * math.sqrt(self.eps_theta) if self.r_max is None else float(self.r_max)


@_pytree
class ProblemData:
    """The traced pieces of one scenario's rollouts: model, joint gains, nominal model,
    scenario, q0 (n,), planner parameters, the seeds' disturbances (leading axis S), the
    sensors spec (`uvms_jax.sensors.Sensors`, shared by the seeds: its noise follows each
    seed's Disturbance key; None: ideal sensors) and the seeds' model draws for robust
    tuning ({name: (S,) or (S, 3)}, `uvms_jax.uncertainty.perturb`'s quantities, applied
    to the plant only: the controller keeps the nominal model; None: every seed runs the
    nominal plant)."""
    model: Any
    joints: Any
    nominal: Any
    scenario: Any
    q0: Any
    planner_params: Any
    dists: Any
    sensors: Any = None
    model_draws: Any = None


@dataclasses.dataclass(frozen=True)
class Problem:
    """One scenario to tune on: the static structure (controller, planner) and its data."""
    name: str
    controller: Any
    planner: Any
    data: ProblemData


def problem_from_mission(mission, dists, model_draws=None) -> Problem:
    """A Problem from a `sweeps.engine.mission.Mission`-like object (duck typed; its `sensors`,
    when it has one), the seeds' disturbances (a Disturbance with leading axis S) and, for
    robust tuning, the seeds' model draws ({name: (S, ...)}; None: the nominal plant)."""
    return Problem(name=mission.name, controller=mission.controller, planner=mission.planner,
                   data=ProblemData(model=mission.model, joints=mission.gains.joints, nominal=mission.nominal,
                                    scenario=mission.scenario, q0=mission.q0,
                                    planner_params=mission.planner_params, dists=dists,
                                    sensors=getattr(mission, "sensors", None), model_draws=model_draws))


def rollouts(space: GainSpace, prob: Problem, theta, data: ProblemData, *, smooth=True, checkpoint=0,
             adjoint_clip=None):
    """J (S, 8) and diverged (S,) of the gains at θ over the seeds of `data.dists` (each
    seed on its own plant draw with `data.model_draws`)."""
    vehicle = space.gains(theta)
    g = common.Combined(vehicle=vehicle, joints=data.joints)

    def one(dist, v):
        model, sensors = perturb_plant(data.model, data.sensors, v)
        J, carry, _ = simulate(model, prob.controller, g, data.nominal, data.scenario, dist, q0=data.q0,
                               planner=prob.planner, planner_params=data.planner_params, smooth=smooth,
                               checkpoint=checkpoint, sensors=sensors, adjoint_clip=adjoint_clip)
        return J, carry.diverged
    return jax.vmap(one)(data.dists, data.model_draws)


def seed_losses(J, diverged, weights, l_ref, divergence_factor):
    """L_s = Σ w_i J_i, replaced by D · L_ref where diverged or non-finite (S,)."""
    L = J @ jnp.asarray(weights, J.dtype)
    ok = ~diverged & jnp.isfinite(L)
    return jnp.where(ok, jnp.where(ok, L, 0.0), divergence_factor * l_ref)


def aggregate(L, risk: str, alpha: float):
    """Mean, or CVaR_α (mean of the ⌈α S⌉ largest), of per-seed losses (S,)."""
    if risk == "mean":
        return jnp.mean(L)
    k = max(1, math.ceil(alpha * L.shape[0]))
    return jnp.mean(jnp.sort(L)[-k:])


def margins_of(space: GainSpace, theta, M_hat, eps_theta, softness=None):
    """(m_1, m_2, m_3, r*) of the proposed-controller gains at θ (4,); exact, or with the
    relative soft-min of width `softness` (`stability.margins`) for the penalty."""
    mg = stability.margins(space.gains(theta), M_hat, eps_theta, softness=softness, relative=True)
    return jnp.stack([mg.m_1, mg.m_2, mg.m_3, mg.r_star])


def hinge(v, k):
    """softplus(k v) / k."""
    return jax.nn.softplus(k * v) / k


def penalty_terms(margins, m0, obj: Objective):
    """Hinge violations (4,) of margins (m_1, m_2, m_3, r*) against their starts m0."""
    scale = jnp.where(m0[:3] > 0, m0[:3], 1.0)
    v = obj.margin_fraction - margins[:3] / scale                        # v_i = ρ − m_i / m_i0
    v_r = margins[3] / obj.r_bound - 1.0                                  # v_r = r* / r_max − 1
    return hinge(jnp.concatenate([v, v_r[None]]), obj.sharpness)


@dataclasses.dataclass(frozen=True)
class Tuning:
    """A tuning problem: the gain space, the scenarios and the objective. `certified`:
    whether the stability penalty applies (the proposed controller)."""
    space: GainSpace
    problems: tuple
    objective: Objective
    certified: bool

    def data(self):
        return tuple(p.data for p in self.problems)

    def loss(self, theta, data, weights, l_ref, m0, *, checkpoint=1):
        """(L, aux) at θ (module notes). data: tuple of ProblemData (one per problem);
        weights (8,); l_ref (n_problems,); m0 (4,) starting margins (ignored if not
        certified). aux: J_mean (n_problems, 8) over the non-diverged seeds, diverged
        (n_problems,) counts, tracking (the loss less the penalty), penalty, margins (4,)."""
        obj = self.objective
        total, Jm, div = 0.0, [], []
        for j, (prob, d) in enumerate(zip(self.problems, data)):
            seeds = jax.tree_util.tree_leaves(d.dists)[0].shape[0]
            J, dv = rollouts(self.space, prob, theta, d, smooth=True, checkpoint=checkpoint,
                             adjoint_clip=obj.adjoint_bound(weights, seeds))
            L = seed_losses(J, dv, weights, l_ref[j], obj.divergence_factor)
            total = total + aggregate(L, obj.risk, obj.cvar_alpha)
            ok = (~dv)[:, None]
            n_ok = jnp.maximum(jnp.sum(ok), 1)
            Jm.append(jnp.sum(jnp.where(ok, J, 0.0), axis=0) / n_ok)
            div.append(jnp.sum(dv))
        if self.certified:
            M_hat = data[0].nominal.M_hat
            soft = margins_of(self.space, theta, M_hat, obj.eps_theta, SOFTNESS)
            pen = obj.stability_weight * jnp.sum(l_ref) * jnp.sum(penalty_terms(soft, m0, obj))
            mg = margins_of(self.space, theta, M_hat, obj.eps_theta)
        else:
            mg = jnp.full(4, jnp.nan, total.dtype)
            pen = jnp.zeros((), total.dtype)
        aux = {"J_mean": jnp.stack(Jm), "diverged": jnp.stack(div), "tracking": total, "penalty": pen,
               "margins": mg}
        return total + pen, aux
