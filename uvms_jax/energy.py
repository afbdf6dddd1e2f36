"""Mechanical energy of the UVMS (still water), for conservation and dissipation checks.

    E = T + V,   T = ½ ζᵀ M(q) ζ   (M includes added mass),
    V = Σ_bodies (−W_i z_com,i + B_i z_cob,i)   (NED: z points down, so gravity's
        potential is −W z and buoyancy's is +B z)

with W_0 = model.vehicle.weight, W_i = m_i g for link i, and B_i = ρ g V_i. Restoring
forces are conservative (uniform gravity), so without input, current and dissipation
E is constant; damping, drag and joint friction only remove energy. Leading-component
layout: results have shape (*b) for states with trailing batch axes.
"""

from __future__ import annotations

from . import kinematics
from . import spatial as sp
from .dynamics import mass_matrix
from .types import Model, State


def kinetic_energy(model: Model, state: State):
    """T = ½ ζᵀ M(q) ζ [J], (*b); no current (energy in still water)."""
    zeta = state.zeta
    return 0.5 * sp.dot(zeta, sp.matvec(mass_matrix(model, state), zeta))


def potential_energy(model: Model, state: State):
    """V = Σ_i (−W_i z_com,i + B_i z_cob,i) [J], (*b), zero at z = 0 (NED, z down)."""
    g = model.gravity
    coms = kinematics.coms_world(model, state)
    cobs = kinematics.cobs_world(model, state)
    weights = [model.vehicle.weight] + [model.arm.mass[i] * g for i in range(model.n_joints)]
    buoyancies = [model.rho * g * model.vehicle.volume] + \
                 [model.rho * g * model.arm.volume[i] for i in range(model.n_joints)]
    return sum(-W * c[2] + B * b[2] for W, B, c, b in zip(weights, buoyancies, coms, cobs))


def total_energy(model: Model, state: State):
    """E = T + V [J], (*b)."""
    return kinetic_energy(model, state) + potential_energy(model, state)
