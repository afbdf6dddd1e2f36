"""A batched line search along each optimiser update: bigger steps where they pay, never a
step that raises the loss.

The optimiser proposes θ' = θ + u (Adam's update u). The line search evaluates the loss at
K points along it in ONE vmapped forward call (the population program of the baselines,
`baselines.make_batch_loss`),

    θ_j = θ + s α_j u,     α = ALPHAS = (0.5, 1, 2, 4),     s the current scale,

and moves to the best θ_j only if its loss is below L(θ) (known from the gradient step at θ);
otherwise it stays at θ. The scale adapts: doubled when the longest step was the best
(capped at S_MAX), halved when the shortest was, divided by 4 when no point improved
(floored at S_MIN). A step into a chattering region, where the loss jumps, is therefore never
taken, and in a smooth valley the steps grow to what the loss allows.

    search = LineSearch(batch_loss, dtype=jnp.float32)
    theta_next, info = search(theta, theta_proposed, L_theta, data, w, l_ref, m0)
    # info = {"alpha": s α_j taken (0: stayed), "loss": its loss, "scale": the next s}
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

ALPHAS = (0.5, 1.0, 2.0, 4.0)
S_MIN, S_MAX = 1.0 / 64.0, 8.0


def choose(L0: float, losses, alphas, scale: float) -> tuple:
    """(index of the accepted point or None, the next scale) of candidate losses (K,) at
    s α_j against L0 = L(θ): the lowest finite loss below L0 (module notes)."""
    L = np.where(np.isfinite(losses), np.asarray(losses, np.float64), math.inf)
    j = int(np.argmin(L))
    if not (L[j] < L0):
        return None, max(scale / 4.0, S_MIN)
    if j == len(alphas) - 1:
        scale = min(scale * 2.0, S_MAX)
    elif j == 0:
        scale = max(scale / 2.0, S_MIN)
    return j, scale


@dataclasses.dataclass
class LineSearch:
    """The line search's state (the scale s) around a compiled population program
    `batch_loss(Θ (B, P), data, w, l_ref, m0) -> L (B,)` with B = len(alphas)."""
    batch_loss: object
    alphas: tuple = ALPHAS
    scale: float = 1.0
    dtype: object = np.float32

    def __call__(self, theta, proposed, L0, data, w, l_ref, m0):
        """(θ_next (P,), info) from θ, the optimiser's proposal θ + u and L0 = L(θ)."""
        th = np.asarray(theta, np.float64)
        u = np.asarray(proposed, np.float64) - th
        steps = self.scale * np.asarray(self.alphas)
        cand = th[None, :] + steps[:, None] * u[None, :]                  # θ_j = θ + s α_j u
        losses = np.asarray(self.batch_loss(np.asarray(cand, self.dtype), data, w, l_ref, m0), np.float64)
        j, self.scale = choose(float(L0), losses, self.alphas, self.scale)
        if j is None:
            return np.asarray(theta), {"alpha": 0.0, "loss": float(L0), "scale": self.scale}
        return cand[j].astype(np.asarray(theta).dtype), {"alpha": float(steps[j]), "loss": float(losses[j]),
                                                        "scale": self.scale}
